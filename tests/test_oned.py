"""1D grids (gridjax.oned): equidistribution (1.2), de Boor (2.3), the harmonic
functional (2.9) with c_a, Example 2.2 and the vector version of 2.4."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gridjax as gj
from gridjax import assemble as asm
from gridjax import oned
from gridjax.errors import FoldedMeshError, GridError, NonFiniteError, ShapeError


def ramp(x, eps):
    """Example 2.2: x / eps on [0, eps), 1 after."""
    return jnp.where(x < eps, x / eps, 1.0)


def layer(x):
    """Example 1's solution shape (1 - e^{-5x}) / (1 - e^{-5}): f_x > 0 everywhere."""
    return (1.0 - jnp.exp(-5.0 * x)) / (1.0 - jnp.exp(-5.0))


def intervals_below(x, t):
    """Fractional number of grid intervals in [x_0, t] (piecewise-linear xi(x) * N)."""
    return float(np.interp(t, x, np.arange(x.size)))


# ---------------------------------------------------------------------------
# the d = 1 path of the assembly is the discretisation of (2.9)
# ---------------------------------------------------------------------------
def test_d1_density_is_the_discrete_2_9():
    """Hand derivation: in 1D the nodal derivative of 5.3.4 is the central
    difference, the line metric is the mean of its two nodal metrics, and the
    cell energy is 1 / (h sqrt(gbar)) -- N^2 times the midpoint rule for (2.9)."""
    rng = np.random.default_rng(1)
    x = np.sort(np.concatenate([[0, 1], rng.uniform(0, 1, 9)]))
    c = 0.7
    mesh = oned.line_mesh(x)
    E, R, B = gj.assemble.assemble(mesh, gj.functionals.adaptive(layer, c, scale=False))
    f = np.asarray(layer(jnp.asarray(x)))
    h = np.diff(x)
    fx = np.empty_like(x)
    fx[1:-1] = (f[2:] - f[:-2]) / (x[2:] - x[:-2])
    fx[0], fx[-1] = (f[1] - f[0]) / h[0], (f[-1] - f[-2]) / h[-1]
    g = 1 + c ** 2 * fx ** 2
    gc = 0.5 * (g[1:] + g[:-1])
    assert np.isclose(E, np.sum(1.0 / (h * np.sqrt(gc))), rtol=1e-13)
    # frozen residual: d/dx_j of sum 1/(h_i w_i) with w frozen
    w = np.sqrt(gc)
    Rh = np.zeros_like(x)
    Rh[1:-1] = 1 / (h[1:] ** 2 * w[1:]) - 1 / (h[:-1] ** 2 * w[:-1])
    np.testing.assert_allclose(R[:, 0], Rh, rtol=1e-12, atol=1e-12 * np.abs(Rh).max())


def test_consistent_gradient_and_banded_hessian():
    """The consistent energy's autodiff gradient against central differences, and
    the 7-band Hessian (coloured probes) against full Hessian-vector products."""
    rng = np.random.default_rng(2)
    n = 15
    x = np.sort(np.concatenate([[0, 1], rng.uniform(0, 1, n - 2)]))
    fun = oned.functional(layer, n, c_a=2.0)
    prob, spec = asm.build(oned.line_mesh(x), fun)
    X = jnp.asarray(x)[:, None]
    E = jax.jit(lambda y: oned.consistent_energy(y, prob, spec))
    gr = jax.jit(lambda y: jnp.where(prob.movable[:, None],
                                     jax.grad(oned.consistent_energy)(y, prob, spec), 0.0))
    g = np.asarray(gr(X))[:, 0]
    d = 1e-6
    for j in (1, 5, n - 2):
        e = np.zeros((n, 1))
        e[j] = d
        fd = (float(E(X + e)) - float(E(X - e))) / (2 * d)
        assert np.isclose(g[j], fd, rtol=1e-6)
    mov = np.asarray(prob.movable)
    v = jnp.asarray(np.where(mov, rng.normal(size=n), 0.0))
    hv = np.asarray(jax.jit(lambda v: jax.jvp(gr, (X,), (v[:, None],))[1])(v))[:, 0]
    bv = jax.jit(lambda v: oned._band_matvec(oned._bands(X, prob, spec), v))(v)
    np.testing.assert_allclose(np.asarray(bv)[mov], hv[mov],
                               rtol=1e-10, atol=1e-10 * np.abs(hv).max())


# ---------------------------------------------------------------------------
# Example 2.2
# ---------------------------------------------------------------------------
# Interpretation: N is the number of intervals (x_0..x_N, chapter 2), f is not
# rescaled (on [0, 1] with f from 0 to 1 the 9.5 rule would not change it
# anyway), and N_eps counts intervals in the layer [0, eps] -- measured as the
# fractional index xi(eps) N of the grid.  The formula is the continuous
# equidistribution of arc length on the graph of c_a f: the layer holds arc
# length sqrt(c_a^2 + eps^2) of the total 1 - eps + sqrt(c_a^2 + eps^2).
CASES_2_2 = [(0.1, 1.0), (0.05, 0.3), (0.02, 0.5), (0.1, 3.0)]


def book_n_eps(N, eps, c):
    L = np.sqrt(c ** 2 + eps ** 2)
    return N * L / (1 - eps + L)


@pytest.mark.parametrize("N", [40, pytest.param(100, marks=pytest.mark.slow)])
def test_example_2_2_nodes_in_layer(N):
    for eps, c in CASES_2_2:
        res = oned.harmonic_grid(ramp, N + 1, c_a=c, params=eps)
        x = oned.points(res)
        assert (np.diff(x) > 0).all()
        got = intervals_below(x, eps)
        assert abs(got - book_n_eps(N, eps, c)) <= 1.0, (eps, c, got, book_n_eps(N, eps, c))
        # measured (N = 40): 21.0 / 21.10, 9.0 / 9.70, 13.0 / 13.52, 30.0 / 30.77:
        # a node sits on the kink x = eps (a non-smooth local minimum of I^h:
        # moving it either way shortens a chord), so Newton reports "stalled"
        assert res.converged or "stalled" in res.message
        assert np.isclose(got, round(got), atol=1e-6)


def test_example_2_2_frozen_fixed_point_differs():
    """The book's frozen iteration (5.3.3) through gj.optimize does not give the
    Example 2.2 count: its fixed point has h ~ gbar^(-1/4), i.e. the layer holds
    the fraction eps (1 + c^2/eps^2)^(1/4) / (1 - eps + ...) of the intervals."""
    N, eps, c = 40, 0.1, 1.0
    res = oned.harmonic_grid(lambda x: ramp(x, eps), N + 1, c_a=c, method="frozen")
    assert res.converged and res.solver == "newton"
    got = intervals_below(oned.points(res), eps)
    Lf = eps * (1 + c ** 2 / eps ** 2) ** 0.25
    assert abs(got - N * Lf / (1 - eps + Lf)) <= 1.0          # measured 10.14 / 10.42
    assert book_n_eps(N, eps, c) - got > 10                     # book: 21.10


# ---------------------------------------------------------------------------
# c_a -> oo: x_xi |f_x| -> const (C-norm optimal grid), consistent vs frozen
# ---------------------------------------------------------------------------
def spread(x, fvals):
    """max / min - 1 of x_xi |f_x| = N |f_{i+1} - f_i| over the cells."""
    d = np.abs(np.diff(fvals))
    return d.max() / d.min() - 1.0


def test_c_a_large_gives_c_norm_grid():
    n = 41
    cs = [0.3, 1.0, 3.0, 10.0, 30.0]
    sp = []
    for c in cs:
        res = oned.harmonic_grid(layer, n, c_a=c)
        assert res.converged, res.message
        x = oned.points(res)
        sp.append(spread(x, np.asarray(layer(jnp.asarray(x)))))
    sp = np.array(sp)
    print("spread of x_xi |f_x| per c_a", dict(zip(cs, np.round(sp, 4))))
    # measured: 75.5, 25.4, 7.02, 1.19, 0.46 (uniform grid: 147)
    assert (np.diff(sp) < 0).all() and sp[-1] < 0.6
    # the continuous prediction x_xi sqrt(1 + c^2 f_x^2) = const gives the spread
    # max/min of |f_x| / sqrt(1 + c^2 f_x^2) - 1 on the grid
    x = oned.points(oned.harmonic_grid(layer, n, c_a=cs[-1]))
    fx = 5 * np.exp(-5 * x) / (1 - np.exp(-5))
    r = fx / np.sqrt(1 + cs[-1] ** 2 * fx ** 2)
    assert np.isclose(sp[-1], r.max() / r.min() - 1, rtol=0.2)


def test_frozen_fixed_point_is_h_squared_w_const():
    """gj.optimize's fixed point: h_i^2 w_i = const with w_i = sqrt(gbar_i) frozen
    at the final grid (the minimiser of sum 1/(h_i w_i) at fixed total length),
    so x_xi |f_x| does not tend to a constant: its spread stays ~ sqrt of the
    slope ratio."""
    sp = []
    for c in (3.0, 30.0):
        res = oned.harmonic_grid(layer, 41, c_a=c, method="frozen", tol=1e-12)
        assert res.converged
        x = oned.points(res)
        fun = oned.functional(layer, 41, c_a=c)
        prob, spec = asm.build(res.mesh, fun)
        gbar = np.asarray(asm.nodal_metric(jnp.asarray(res.mesh.points), prob, spec))[0, 0]
        q = np.diff(x) ** 2 * np.sqrt(gbar)
        assert q.max() / q.min() - 1 < 1e-8
        sp.append(spread(x, np.asarray(layer(jnp.asarray(x)))))
    # measured 9.9 and 11.2: growing towards sqrt(147 + 1) - 1 = 11.2, not 0
    assert sp[1] > 10


@pytest.mark.parametrize("slow", [False, pytest.param(True, marks=pytest.mark.slow)])
def test_consistent_grid_is_second_order_close_to_arclength(slow):
    """The discrete minimiser against equal arc length (the Euler equation of
    (2.9)): the difference falls like h^2."""
    c = 1.0
    w = lambda x: jnp.sqrt(1 + c ** 2 * (5 * jnp.exp(-5 * x) / (1 - jnp.exp(-5.0))) ** 2)  # noqa
    err = []
    for n in (41, 81) if slow else (41,):
        res = oned.harmonic_grid(layer, n, c_a=c, start=np.linspace(0, 1, n))
        assert res.converged
        err.append(np.abs(oned.points(res) - oned.equidistribute(w, n)).max())
    print("max |x_consistent - x_arclength|", err)
    assert err[0] < 1e-3                                   # measured 5.0e-4 (h = 0.025)
    if slow:
        assert 3.5 < err[0] / err[1] < 4.5


# ---------------------------------------------------------------------------
# vector version (end of 2.4)
# ---------------------------------------------------------------------------
def expo(x):
    return jnp.exp(-3.0 * x)


def warc(y, c):
    return jnp.sqrt(1 + c[0] ** 2 * 9 * jnp.exp(-6 * y) + c[1] ** 2 * 81 * jnp.exp(-6 * y))


def test_vector_control_two_factors():
    """(f, f_x) with c_1, c_2 maps onto adaptive()'s vector control: the nodal
    metric is 1 + c_1^2 f_x^2 + c_2^2 f_xx^2 (central differences of each
    component); the grid equidistributes sqrt(1 + c_1^2 f_x^2 + c_2^2 f_xx^2) and
    for c_2 -> oo x_xi |f_xx| -> const (C^1-optimal)."""
    n, c1 = 41, 0.5
    vec = oned.with_derivative(expo)
    x = np.linspace(0, 1, n)
    fv = np.asarray(vec(jnp.asarray(x)))
    np.testing.assert_allclose(fv[:, 1], -3 * np.exp(-3 * x), rtol=1e-14)
    fun = oned.functional(vec, n, c_a=(c1, 2.0))
    prob, spec = asm.build(oned.line_mesh(x), fun)
    g = np.asarray(gj.functionals.metric.control_metric(
        jnp.asarray(x)[:, None], jnp.asarray(fv), prob.c, prob.deriv_nodes,
        prob.deriv_owners, n, scale=False))[:, 0, 0]
    cd = lambda v: (v[2:] - v[:-2]) / (x[2:] - x[:-2])  # noqa: E731
    np.testing.assert_allclose(g[1:-1], 1 + c1 ** 2 * cd(fv[:, 0]) ** 2
                               + 4.0 * cd(fv[:, 1]) ** 2, rtol=1e-13)
    sp, dist = [], []
    for c2 in (0.3, 3.0, 30.0):
        res = oned.harmonic_grid(vec, n, c_a=(c1, c2))
        assert res.converged, res.message
        xg = oned.points(res)
        dist.append(np.abs(xg - oned.equidistribute(warc, n, params=(c1, c2))).max())
        sp.append(spread(xg, -3 * np.exp(-3 * xg)))      # x_xi |f_xx| ~ N |diff f_x|
    print("vector: spread of x_xi |f_xx| per c_2", sp, "distance to arc length", dist)
    # measured spread 4.97, 0.26, 0.10 (uniform: e^3 - 1 = 19); distance to equal
    # arc length 2.6e-4, 5.7e-3, 8.7e-3 (h = 0.025): the f_xx component enters
    # through central differences of f_x, one-sided at the ends
    assert sp[0] > sp[1] > sp[2]
    assert max(dist) < 0.5 / (n - 1)


# ---------------------------------------------------------------------------
# equidistribution (1.2, 10.1)
# ---------------------------------------------------------------------------
def test_equidistribute_linear_weight_exact():
    a = 3.0
    x = oned.equidistribute(lambda y: 1 + a * y, 11)
    t = np.linspace(0, 1, 11) * (1 + a / 2)              # W(x) = x + a x^2 / 2
    np.testing.assert_allclose(x, (-1 + np.sqrt(1 + 2 * a * t)) / a, atol=2e-15)


@pytest.mark.parametrize("d", [0.05, 0.01])
def test_equidistribute_exponential_layer(d):
    """w = e^{-x/d}: W(x) = d (1 - e^{-x/d}), x_k = -d log(1 - s_k + s_k e^{-1/d})."""
    n = 21
    x = oned.equidistribute(lambda y, d: jnp.exp(-y / d), n, params=d)
    s = np.linspace(0, 1, n)
    xe = -d * np.log((1 - s) + s * np.exp(-1 / d))
    np.testing.assert_allclose(x, xe, atol=1e-13)
    assert oned.equidistribution_error(x, lambda y: jnp.exp(-y / d)) < 1e-12


def test_equidistribute_sampled_weight_is_exact():
    xs = np.array([0.0, 0.3, 0.5, 1.0])
    ws = np.array([1.0, 4.0, 0.5, 2.0])
    x, W = oned.equidistribute((xs, ws), 9, return_integral=True)
    assert np.isclose(W, np.sum(0.5 * (ws[1:] + ws[:-1]) * np.diff(xs)), rtol=1e-15)
    # cumulative integral of the piecewise-linear weight at the nodes
    fine = np.union1d(xs, x)
    wf = np.interp(fine, xs, ws)
    cum = np.concatenate([[0], np.cumsum(0.5 * (wf[1:] + wf[:-1]) * np.diff(fine))])
    np.testing.assert_allclose(np.interp(x, fine, cum), np.linspace(0, W, 9), atol=1e-14)


# ---------------------------------------------------------------------------
# de Boor (2.3)
# ---------------------------------------------------------------------------
def test_second_differences_exact_for_quadratics():
    """The corrected D^2 (with 2 / (x_{i+1} - x_{i-1})) is exact for u = x^2 on
    any grid; the printed bracket alone gives x_{i+1} - x_{i-1} instead of 2."""
    x = jnp.asarray(np.sort(np.random.default_rng(3).uniform(0, 1, 12)))
    np.testing.assert_allclose(np.asarray(oned.second_differences(x, 3 * x ** 2 + x)), 6.0,
                               rtol=1e-10)


def u_exp(x, a):
    return (1 - jnp.exp(-a * x)) / (1 - jnp.exp(-a))


def test_de_boor_converges_and_equidistributes():
    res = oned.de_boor(u_exp, 41, params=10.0, eps=1e-3)
    assert res.converged and res.iterations < 60               # measured 25
    assert res.equidistribution_error < 1e-8                    # measured 8e-14
    rho_h = res.weight * np.diff(res.x)
    assert rho_h.max() / rho_h.min() - 1 < 1e-8
    # the fixed point reproduces the continuous condition x_xi |u_xx|^(1/2) ~ const
    # away from eps: the layer e^{-10 x} puts the smallest cell at x = 0
    assert np.argmin(np.diff(res.x)) == 0


def test_de_boor_sharp_layer_needs_damping():
    """Measured: for u with e^{-50 x} on 41 nodes the book's undamped iteration
    ends in an oscillation (no convergence in 400 steps); relax = 0.5 converges."""
    und = oned.de_boor(u_exp, 41, params=50.0, eps=1e-3, max_iter=400)
    assert not und.converged and und.equidistribution_error > 1e-3
    dam = oned.de_boor(u_exp, 41, params=50.0, eps=1e-3, relax=0.5, max_iter=400)
    assert dam.converged and dam.equidistribution_error < 1e-8  # measured 68 it., 1e-12


# ---------------------------------------------------------------------------
# bad input
# ---------------------------------------------------------------------------
def test_bad_input_raises_grid_errors():
    w = lambda y: 1 + y  # noqa: E731
    with pytest.raises(oned.ParameterError, match="n"):
        oned.equidistribute(w, 1)
    with pytest.raises(oned.ParameterError, match="a < b"):
        oned.equidistribute(w, 5, 1.0, 1.0)
    with pytest.raises(oned.ParameterError, match="a < b"):
        oned.harmonic_grid(layer, 5, 2.0, 1.0)
    with pytest.raises(NonFiniteError, match="interval end b"):
        oned.equidistribute(w, 5, 0.0, np.inf)
    with pytest.raises(NonFiniteError, match="weight is not finite at x"):
        oned.equidistribute(lambda y: jnp.where(y > 0.5, jnp.nan, 1.0), 5)
    with pytest.raises(oned.WeightError, match="negative at x"):
        oned.equidistribute(lambda y: y - 0.5, 5)
    with pytest.raises(oned.WeightError, match="negative"):
        oned.equidistribute((np.array([0.0, 1.0]), np.array([1.0, -1.0])), 5)
    with pytest.raises(ShapeError, match="samples cover"):
        oned.equidistribute((np.array([0.2, 1.0]), np.array([1.0, 1.0])), 5)
    with pytest.raises(oned.ParameterError, match=">= 3"):
        oned.de_boor(lambda x: x, 2)
    with pytest.raises(oned.ParameterError, match="eps"):
        oned.de_boor(lambda x: x, 5, eps=0.0)
    with pytest.raises(NonFiniteError, match="c_a"):
        oned.harmonic_grid(layer, 5, c_a=np.nan)
    with pytest.raises(ShapeError, match="c_a"):
        oned.harmonic_grid(layer, 5, c_a=(1.0, 2.0))
    with pytest.raises(FoldedMeshError, match="cell 1"):
        oned.harmonic_grid(layer, 4, start=[0.0, 0.6, 0.5, 1.0])
    with pytest.raises(ShapeError, match="nodal values"):
        oned.harmonic_grid(np.ones(3), 5)
    for exc in (oned.ParameterError, oned.WeightError):
        assert issubclass(exc, GridError)


def test_uniform_without_control_and_inputs_not_mutated():
    rng = np.random.default_rng(0)
    x0 = np.linspace(0, 2, 11)
    x0[1:-1] += rng.uniform(-0.05, 0.05, 9)
    keep = x0.copy()
    res = oned.harmonic_grid(None, 11, 0.0, 2.0, start=x0, tol=1e-12)
    assert res.converged
    np.testing.assert_allclose(oned.points(res), np.linspace(0, 2, 11), atol=1e-11)
    x1 = np.linspace(0, 1, 41) ** 1.5
    keep1 = x1.copy()
    r = oned.de_boor(u_exp, 41, params=10.0, eps=1e-3, start=x1)
    assert r.converged
    np.testing.assert_array_equal(x0, keep)
    np.testing.assert_array_equal(x1, keep1)
