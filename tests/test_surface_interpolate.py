"""Surfaces from tabulated data (gridjax.surfaces.interpolate, chapter 6: the
x(u, v), y(u, v), z(u, v) of 6.2.1 known only on a table): the bicubic spline's
exactness, order, smoothness and gradients, and the Surfaces built on it."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gridjax  # noqa: F401  (float64)
from gridjax.errors import NonFiniteError, ShapeError
from gridjax.surfaces.interpolate import (BicubicSpline, bicubic_spline, height_field,
                                          tabulated)

# one non-uniform 7 x 6 table shared by most tests (the compiled shapes are shared)
X = np.array([-1.0, -0.6, -0.1, 0.3, 1.0, 1.4, 2.0])
Y = np.array([0.0, 0.2, 0.45, 0.9, 1.1, 1.5])


def poly(x, y):
    """Degree <= 3 in each variable: in the bicubic spline space."""
    a = 1 + 2 * x - x ** 2 + 0.5 * x ** 3
    b = 0.3 - y + 2 * y ** 2 - 0.7 * y ** 3
    return a * b + x * y - 0.4 * x ** 3 * y ** 2 + 0.2 * x ** 2 * y ** 3


def poly_grad(x, y):
    a, da = 1 + 2 * x - x ** 2 + 0.5 * x ** 3, 2 - 2 * x + 1.5 * x ** 2
    b, db = 0.3 - y + 2 * y ** 2 - 0.7 * y ** 3, -1 + 4 * y - 2.1 * y ** 2
    px = da * b + y - 1.2 * x ** 2 * y ** 2 + 0.4 * x * y ** 3
    py = a * db + x - 0.8 * x ** 3 * y + 0.6 * x ** 2 * y ** 2
    return px, py


def query_points(seed=0, n=40, pad=0.05):
    """Random points, points on the cell boundaries x = x_i and y = y_j, the corners,
    and a few just outside the table (extrapolated with the edge polynomial)."""
    rng = np.random.default_rng(seed)
    inside = np.stack([rng.uniform(X[0], X[-1], n), rng.uniform(Y[0], Y[-1], n)], -1)
    on_x = np.stack([X, rng.uniform(Y[0], Y[-1], X.size)], -1)
    on_y = np.stack([rng.uniform(X[0], X[-1], Y.size), Y], -1)
    knots = np.stack(np.meshgrid(X[[0, 3, -1]], Y[[0, 2, -1]], indexing="ij"), -1).reshape(-1, 2)
    outside = np.array([[X[0] - pad, 0.5], [X[-1] + pad, 0.7], [0.2, Y[0] - pad],
                        [0.5, Y[-1] + pad], [X[-1] + pad, Y[-1] + pad]])
    return np.concatenate([inside, on_x, on_y, knots, outside])


def grid(x, y):
    return np.meshgrid(x, y, indexing="ij")


@jax.jit
def surface_eval(s, p):
    """r, its tangents (jax.jacfwd of r) and the metric g = r_u^T r_u at points p."""
    return s(p), s.tangents(p), s.metric_tensor(p)


@jax.jit
def derivatives(sp, p):
    """Gradient, Hessian and third derivatives of a scalar spline at points (n, 2)."""
    d1 = jax.grad(lambda q: sp(q))
    d2 = jax.jacfwd(d1)
    d3 = jax.jacfwd(d2)
    return tuple(jax.vmap(d)(p) for d in (d1, d2, d3))


def _derivatives(sp, p, rows=64):
    """``derivatives`` on p padded to a fixed number of rows (one compiled shape)."""
    n = len(p)
    assert n <= rows
    p = np.concatenate([p, np.repeat(p[:1], rows - n, axis=0)])
    return [np.asarray(d)[:n] for d in derivatives(sp, jnp.asarray(p))]


# ---------------------------------------------------------------------------
def test_reproduces_bicubic_polynomial_on_nonuniform_grid():
    xx, yy = grid(X, Y)
    p = query_points()
    px, py = poly_grad(p[:, 0], p[:, 1])
    # height field: values and first derivatives (jax.jacfwd of r, via tangents)
    s = height_field(X, Y, poly(xx, yy))
    assert s.uv == ((X[0], X[-1]), (Y[0], Y[-1])) and s.k == 3
    r, t, _ = (np.asarray(a) for a in surface_eval(s, p))
    np.testing.assert_allclose(r[:, :2], p, atol=0)
    np.testing.assert_allclose(r[:, 2], poly(p[:, 0], p[:, 1]), rtol=0, atol=1e-12)
    np.testing.assert_allclose(t[:, 2, 0], px, rtol=0, atol=1e-12)
    np.testing.assert_allclose(t[:, 2, 1], py, rtol=0, atol=1e-12)
    np.testing.assert_allclose(t[:, :2, :], np.broadcast_to(np.eye(2), (len(p), 2, 2)), atol=0)
    # a tabulated patch with three polynomial components on the same parameter axes
    comps = [lambda u, v: u + 0.3 * v ** 2, lambda u, v: v - 0.2 * u ** 3 * v, poly]
    pts = np.stack([f(xx, yy) for f in comps], -1)
    patch = tabulated(pts, u=X, v=Y)
    want = np.stack([f(p[:, 0], p[:, 1]) for f in comps], -1)
    r, jac, _ = (np.asarray(a) for a in surface_eval(patch, p))
    np.testing.assert_allclose(r, want, rtol=0, atol=1e-12)
    np.testing.assert_allclose(jac[:, 0], np.stack([np.ones(len(p)), 0.6 * p[:, 1]], -1),
                               rtol=0, atol=1e-12)
    np.testing.assert_allclose(jac[:, 2], np.stack([px, py], -1), rtol=0, atol=1e-12)


def test_fourth_order_convergence_for_smooth_function():
    def f(x, y):
        return np.sin(x) * np.cos(2 * y)

    def axis(a, b, n):   # a smooth non-uniform map of a uniform grid
        t = np.linspace(0, 1, n)
        return a + (b - a) * (t + 0.1 * np.sin(2 * np.pi * t) / (2 * np.pi))

    rng = np.random.default_rng(1)
    p = np.stack([rng.uniform(0, 2, 300), rng.uniform(0, 1.5, 300)], -1)
    exact = f(p[:, 0], p[:, 1])
    errs = []
    for n in (8, 16, 32):
        x, y = axis(0, 2, n), axis(0, 1.5, n)
        sp = bicubic_spline(x, y, f(*grid(x, y)))
        errs.append(np.abs(np.asarray(sp(p)) - exact).max())
    orders = np.log2(np.array(errs[:-1]) / np.array(errs[1:]))
    assert np.all(orders > 3.5), (errs, orders)
    assert errs[-1] < 1e-5


def test_c2_continuity_across_cell_boundaries():
    rng = np.random.default_rng(2)
    sp = bicubic_spline(X, Y, rng.normal(size=(X.size, Y.size)))
    eps = 1e-9
    for axis, knots, other in ((0, X, 0.63), (1, Y, 0.37)):
        base = np.zeros((knots.size - 2, 2))
        base[:, axis], base[:, 1 - axis] = knots[1:-1], other
        step = np.zeros(2)
        step[axis] = eps
        lo, hi = _derivatives(sp, base - step), _derivatives(sp, base + step)
        for k in (0, 1):   # gradient and Hessian continuous (C^2)
            scale = 1 + np.abs(lo[k]).max()
            assert np.abs(hi[k] - lo[k]).max() < 1e-6 * scale, (axis, k)
        # the third derivative along the axis jumps at the interior knots (so the test
        # would see a jump) -- except at the second and last-but-one: not-a-knot
        idx = (slice(None),) + (axis,) * 3
        jump = np.abs(hi[2][idx] - lo[2][idx])
        scale = np.abs(lo[2][idx]).max()
        assert jump[0] < 1e-6 * scale and jump[-1] < 1e-6 * scale, (axis, jump)
        assert np.all(jump[1:-1] > 1e-3 * scale), (axis, jump)


def test_agrees_with_scipy_splines():
    interp = pytest.importorskip("scipy.interpolate")
    rng = np.random.default_rng(3)
    z = rng.normal(size=(X.size, Y.size, 2))
    sp = bicubic_spline(X, Y, z)
    p = query_points(seed=4)
    inside = (p[:, 0] >= X[0]) & (p[:, 0] <= X[-1]) & (p[:, 1] >= Y[0]) & (p[:, 1] <= Y[-1])
    p = p[inside]   # FITPACK clamps points outside its box; we extrapolate
    d1, d2, _ = _derivatives(bicubic_spline(X, Y, z[..., 0]), p)
    val = np.asarray(sp(p))
    for c in range(2):
        ref = interp.RectBivariateSpline(X, Y, z[..., c], kx=3, ky=3, s=0)
        np.testing.assert_allclose(val[:, c], ref.ev(p[:, 0], p[:, 1]), rtol=0, atol=1e-10)
    ref = interp.RectBivariateSpline(X, Y, z[..., 0], kx=3, ky=3, s=0)
    for got, (dx, dy) in ((d1[:, 0], (1, 0)), (d1[:, 1], (0, 1)), (d2[:, 0, 1], (1, 1)),
                          (d2[:, 0, 0], (2, 0)), (d2[:, 1, 1], (0, 2))):
        want = ref.ev(p[:, 0], p[:, 1], dx=dx, dy=dy)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-10 * (1 + np.abs(want).max()))
    # both end conditions, on a rank-one table a(x) b(y): the product of 1D splines
    a, b = rng.normal(size=X.size), rng.normal(size=Y.size)
    for end, bc in (("not-a-knot", "not-a-knot"), ("natural", "natural")):
        sp = bicubic_spline(X, Y, np.outer(a, b), end=end)
        want = (interp.CubicSpline(X, a, bc_type=bc)(p[:, 0])
                * interp.CubicSpline(Y, b, bc_type=bc)(p[:, 1]))
        np.testing.assert_allclose(np.asarray(sp(p)), want, rtol=0, atol=1e-12)


def test_natural_end_conditions_and_fewest_points():
    # natural: zero second derivative at the ends; two points give the bilinear interpolant
    rng = np.random.default_rng(5)
    sp = bicubic_spline(X, Y, rng.normal(size=(X.size, Y.size)), end="natural")
    ends = np.array([[X[0], 0.3], [X[-1], 0.8]])
    _, d2, _ = _derivatives(sp, ends)
    assert np.abs(d2[:, 0, 0]).max() < 1e-12
    z = np.array([[0.0, 1.0], [2.0, 5.0]])
    lin = bicubic_spline([0.0, 1.0], [0.0, 2.0], z, end="natural")
    np.testing.assert_allclose(float(lin(np.array([0.5, 1.0]))), 2.0, atol=1e-14)
    # not-a-knot on the fewest points (4 x 4): one bicubic through the 16 values
    x4, y4 = X[[0, 2, 3, 6]], Y[[0, 1, 3, 5]]
    sp4 = bicubic_spline(x4, y4, poly(*grid(x4, y4)))
    p = query_points(seed=6)
    np.testing.assert_allclose(np.asarray(sp4(p)), poly(p[:, 0], p[:, 1]), rtol=0, atol=1e-12)


def test_metric_of_tabulated_paraboloid():
    p = query_points(seed=7)
    # height field of z = x^2 + 0.5 y^2 - 0.3 x y: quadratic, so reproduced exactly
    zx = lambda x, y: 2 * x - 0.3 * y  # noqa: E731
    zy = lambda x, y: y - 0.3 * x  # noqa: E731
    xx, yy = grid(X, Y)
    s = height_field(X, Y, xx ** 2 + 0.5 * yy ** 2 - 0.3 * xx * yy)
    a, b = zx(p[:, 0], p[:, 1]), zy(p[:, 0], p[:, 1])
    want = np.stack([np.stack([1 + a * a, a * b], -1), np.stack([a * b, 1 + b * b], -1)], -2)
    np.testing.assert_allclose(np.asarray(surface_eval(s, p)[2]), want, rtol=0, atol=1e-11)
    # with the curvature term of 6.3 (second derivatives of r): g + c^2 n_a . n_b with
    # the unit normal n = N / |N|, N = (-z_x, -z_y, 1)
    c = 0.7
    N = np.stack([-a, -b, np.ones_like(a)], -1)
    Nl = np.linalg.norm(N, axis=-1, keepdims=True)
    dn = []
    for dN in (np.array([-2.0, 0.3, 0.0]), np.array([0.3, -1.0, 0.0])):   # N_x, N_y
        dn.append(dN / Nl - N * (N @ dN)[:, None] / Nl ** 3)
    dn = np.stack(dn, -1)
    want_c = want + c ** 2 * np.einsum("pka,pkb->pab", dn, dn)
    got = np.asarray(surface_eval(s.replace(curvature=c), p)[2])
    np.testing.assert_allclose(got, want_c, rtol=0, atol=1e-11)
    # eager transformed calls (outside jit, the knots then stay numpy) work as well
    np.testing.assert_allclose(np.asarray(jax.vmap(s)(p[:3])), np.asarray(s(p[:3])),
                               rtol=0, atol=0)
    # the paraboloid z = rho^2 in polar parameters (rho, theta): g = diag(1 + 4 rho^2, rho^2);
    # cos/sin are interpolated, so the error is O(h^3) in the tangents
    rng = np.random.default_rng(8)
    q = np.stack([rng.uniform(0.2, 1.0, 67), rng.uniform(0, np.pi / 2, 67)], -1)
    want = np.zeros((67, 2, 2))
    want[:, 0, 0], want[:, 1, 1] = 1 + 4 * q[:, 0] ** 2, q[:, 0] ** 2
    errs = []
    for nj in (8, 16):
        rho, th = np.linspace(0.2, 1.0, 6), np.linspace(0, np.pi / 2, nj)
        R, T = grid(rho, th)
        patch = tabulated(np.stack([R * np.cos(T), R * np.sin(T), R ** 2], -1), u=rho, v=th)
        assert patch.uv == ((0.2, 1.0), (0.0, np.pi / 2))
        errs.append(np.abs(np.asarray(surface_eval(patch, q)[2]) - want).max())
    assert errs[1] < 1e-4 and errs[1] < errs[0] / 7, errs
    # default parameter axes: uniform on [0, 1]
    patch = tabulated(np.stack([R * np.cos(T), R * np.sin(T), R ** 2], -1))
    assert patch.uv == ((0.0, 1.0), (0.0, 1.0))
    np.testing.assert_allclose(np.asarray(patch(np.array([0.0, 1.0]))), [0.0, 0.2, 0.04],
                               atol=1e-14)


def test_gradient_with_respect_to_tabulated_heights():
    rng = np.random.default_rng(9)
    z0 = 0.3 * rng.normal(size=(X.size, Y.size))
    p = jnp.asarray(query_points(seed=10)[:12])
    w = jnp.asarray(rng.normal(size=12))
    traces = []

    def scalar(s):   # nonlinear in the heights: area element and heights at fixed points
        traces.append(1)
        g = s.metric_tensor(p)
        area = jnp.sqrt(g[:, 0, 0] * g[:, 1, 1] - g[:, 0, 1] ** 2)
        return jnp.sum(area) + jnp.sum(w * s(p)[:, 2])

    on_surface = jax.jit(scalar)
    # heights traced through height_field (under jit) ...
    grad = np.asarray(jax.jit(jax.grad(lambda z: scalar(height_field(X, Y, z))))(z0))
    assert np.abs(grad).max() > 1e-2

    def F(z):
        return float(on_surface(height_field(X, Y, z)))

    # ... match central differences along random directions and single entries
    eps = 1e-6
    dirs = [rng.normal(size=z0.shape) for _ in range(3)]
    for idx in ((0, 0), (3, 2), (6, 5)):
        dirs.append(np.zeros_like(z0))
        dirs[-1][idx] = 1.0
    for d in dirs:
        fd = (F(z0 + eps * d) - F(z0 - eps * d)) / (2 * eps)
        assert abs(fd - np.sum(grad * d)) < 1e-7 * (1 + abs(fd)), (fd, np.sum(grad * d))
    # a new table of the same shape reuses the compiled program (params are leaves)
    s = height_field(X, Y, z0)
    n = len(traces)
    on_surface(height_field(X, Y, 2 * z0))
    on_surface(height_field(X, Y, -z0))
    assert len(traces) == n
    # via params: the gradient with respect to the spline pytree is nonzero for the
    # coefficients, zero for the knots; the coefficients are linear in the heights, so
    # <dF/dcoef, coef(d)> is the directional derivative <dF/dz, d>
    gs = jax.grad(lambda sp: on_surface(s.replace(params=sp)))(s.params)
    assert isinstance(gs, BicubicSpline) and float(jnp.abs(gs.x).max()) == 0.0
    for d in dirs[:2]:
        chain = float(jnp.sum(gs.coef * bicubic_spline(X, Y, d).coef))
        assert abs(chain - np.sum(grad * d)) < 1e-10 * (1 + abs(chain))

@pytest.mark.parametrize("call, err, match", [
    (lambda: bicubic_spline(X[[0, 2, 1, 3, 4]], Y, np.zeros((5, 6))), ShapeError,
     r"strictly increasing: x\[2\]"),
    (lambda: bicubic_spline(X, np.r_[Y[:3], Y[2:5]], np.zeros((7, 6))), ShapeError,
     r"strictly increasing: y\[3\]"),
    (lambda: bicubic_spline(X[:3], Y, np.zeros((3, 6))), ShapeError, "at least 4"),
    (lambda: bicubic_spline(X[:1], Y, np.zeros((1, 6)), end="natural"), ShapeError,
     "at least 2"),
    (lambda: bicubic_spline(X, Y, np.zeros((6, 7))), ShapeError, r"\(7, 6\)"),
    (lambda: bicubic_spline(X, Y, np.zeros(42)), ShapeError, "must have shape"),
    (lambda: bicubic_spline(X[None], Y, np.zeros((7, 6))), ShapeError, "one-dimensional"),
    (lambda: bicubic_spline(X, Y, np.zeros((7, 6)), end="clamped"), ShapeError, "end must"),
    (lambda: bicubic_spline(X, Y, np.where(np.arange(42).reshape(7, 6) == 15, np.nan, 0.0)),
     NonFiniteError, r"values\[2, 3\]"),
    (lambda: bicubic_spline(np.r_[X[:4], np.inf], Y, np.zeros((5, 6))), NonFiniteError,
     r"x\[4\]"),
    (lambda: height_field(X, Y, np.zeros((7, 6, 1))), ShapeError, r"\(nx, ny\)"),
    (lambda: height_field(X, Y[:5], np.zeros((7, 6))), ShapeError, "match"),
    (lambda: tabulated(np.zeros((7, 6, 2))), ShapeError, "k >= 3"),
    (lambda: tabulated(np.zeros((7, 6, 3)), u=X[:6]), ShapeError, "match"),
    (lambda: tabulated(np.zeros((7, 3, 3))), ShapeError, "at least 4"),
    (lambda: bicubic_spline(X, Y, np.zeros((7, 6)))(np.zeros((4, 3))), ShapeError,
     r"\(\.\.\., 2\)"),
])
def test_bad_inputs_raise_named_errors(call, err, match):
    with pytest.raises(err, match=match):
        call()
