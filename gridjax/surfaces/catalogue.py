"""Ready-made surfaces and curves, and start grids on them (chapter 6).

Surfaces (each a function returning a :class:`~gridjax.surfaces.Surface`
with its parameter rectangle ``uv``): :func:`plane`, :func:`cylinder`,
:func:`sphere_octant`, :func:`torus`, :func:`saddle`, :func:`bump`; tabulated
ones in :mod:`gridjax.surfaces.interpolate` (a height field, a structured
patch of points).  Curves: :func:`ellipse`, :func:`graph_curve` (e.g. y =
tanh(50 x)), :func:`semicircle` (the curve of 6.4).

Start grids: :func:`structured` (a parameter rectangle, boundary nodes equally
spaced in arc length *on the surface*), :func:`on` (any planar mesh of the
parameter plane, e.g. from ``gj.domains``), :func:`octant_grid` (three quad
blocks on the sphere octant, whose parameter domain is a triangle).
"""
from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from ..errors import NonFiniteError, ParameterError, ShapeError, count_arg, real_arg
from ..mesh import MAX_NODES, Mesh, QuadMesh, _check_shape, is_traced
from .mesh import CurveMesh, SurfaceMesh
from .surface import Curve, Surface, _check_uv

#: node counts: a mesh holds fewer than MAX_NODES (int32 ids); an octant block
#: side n gives 3 n^2 nodes
_MOST_NODES = MAX_NODES - 1
_MOST_SIDE = 2 ** 15


def _stack(*c):
    return jnp.stack(jnp.broadcast_arrays(*c), axis=-1)


def _interval(name, t):
    """(t0, t1) as floats: finite numbers with t0 < t1."""
    try:
        t0, t1 = t
    except (TypeError, ValueError):
        raise ShapeError(f"{name} must be an interval (t0, t1), got {t!r}") from None
    t0, t1 = (float(real_arg(f"{name}[{i}]", v)) for i, v in enumerate((t0, t1)))
    if not t0 < t1:
        raise ParameterError(f"{name} must be an interval (t0, t1) with t0 < t1, got {t!r}")
    return t0, t1


def _vector(name, v):
    """A finite real vector parameter (unchecked when traced)."""
    if is_traced(v):
        return v
    try:
        a = np.asarray(v, dtype=np.float64)
    except (TypeError, ValueError):
        a = None
    if a is None or a.ndim != 1 or np.iscomplexobj(v):
        raise ShapeError(f"{name} must be a vector of real numbers, got {v!r}")
    if not np.isfinite(a).all():
        raise NonFiniteError(f"{name} must be finite, got {v!r}")
    return v


# -- the maps: module-level functions, so that every instance of a ready-made
# surface shares one compiled program per grid shape (the numbers are params)
def _plane(p, q):
    return q["o"] + p[..., :1] * q["e1"] + p[..., 1:2] * q["e2"]


def _cylinder(p, q):
    return _stack(q["R"] * jnp.cos(p[..., 0]), q["R"] * jnp.sin(p[..., 0]), p[..., 1])


def _octant(p, q):
    P = _stack(p[..., 0], p[..., 1], 1.0 - p[..., 0] - p[..., 1])
    return q["R"] * P / jnp.sqrt(jnp.sum(P * P, axis=-1, keepdims=True))


def _torus(p, q):
    w = q["a"] + q["b"] * jnp.cos(p[..., 1])
    return _stack(w * jnp.cos(p[..., 0]), w * jnp.sin(p[..., 0]), q["b"] * jnp.sin(p[..., 1]))


def _saddle(p):
    return _stack(p[..., 0], p[..., 1], p[..., 0] ** 2 - p[..., 1] ** 2)


def _bump(p, q):
    z = q["A"] * jnp.exp(-(p[..., 0] ** 2 + p[..., 1] ** 2) / q["sigma"] ** 2)
    return _stack(p[..., 0], p[..., 1], z)


def _ellipse(p, q):
    return _stack(q["a"] * jnp.cos(p[..., 0]), q["b"] * jnp.sin(p[..., 0]))


def _semicircle(p):
    return _stack(p[..., 0], jnp.sqrt(p[..., 0] * (1.0 - p[..., 0])))


# -- surfaces -----------------------------------------------------------------
def plane(origin=(0.0, 0.0, 0.0), e1=(1.0, 0.0, 0.0), e2=(0.0, 1.0, 0.0),
          uv=((0.0, 1.0), (0.0, 1.0))) -> Surface:
    """r(u, v) = origin + u e1 + v e2 (metric constant: the planar functional);
    origin, e1, e2: finite vectors of one length, e1 and e2 linearly independent."""
    vs = [_vector(k, v) for k, v in (("origin", origin), ("e1", e1), ("e2", e2))]
    if not is_traced(*vs):
        if len({np.shape(v) for v in vs}) > 1:
            raise ShapeError(f"origin, e1, e2 must have one length, got shapes "
                             f"{[np.shape(v) for v in vs]}")
        if np.linalg.matrix_rank(np.array([e1, e2], np.float64)) < 2:
            raise ParameterError(f"e1 and e2 must be linearly independent, got e1 = {e1!r}, "
                                 f"e2 = {e2!r}")
    q = {k: jnp.asarray(v, jnp.float64) for k, v in zip(("o", "e1", "e2"), vs)}
    return Surface(_plane, params=q, name="plane", uv=uv)


def cylinder(radius=1.0, angle=np.pi / 2, height=1.0) -> Surface:
    """A cylinder sector r = (R cos u, R sin u, v), u in [0, angle], v in [0, height]:
    developable (isometric to the rectangle [0, R angle] x [0, height]).  radius,
    angle, height: finite, > 0."""
    radius = real_arg("cylinder radius", radius, positive=True)
    angle = real_arg("cylinder angle", angle, positive=True)
    height = real_arg("cylinder height", height, positive=True)
    return Surface(_cylinder, params={"R": jnp.float64(radius)}, name="cylinder",
                   uv=((0.0, float(angle)), (0.0, float(height))))


def sphere_octant(radius=1.0) -> Surface:
    """The octant x, y, z >= 0 of the sphere |r| = R as the central projection of
    the triangle u, v >= 0, u + v <= 1 (p = (u, v, 1 - u - v), r = R p / |p|):
    smooth and regular up to the corners (a longitude-latitude patch would be
    singular at the pole).  radius: finite, > 0.  Grid it with :func:`octant_grid`."""
    radius = real_arg("sphere_octant radius", radius, positive=True)
    return Surface(_octant, params={"R": jnp.float64(radius)}, name="sphere octant")


def torus(major=2.0, minor=1.0, uv=((0.0, np.pi / 2), (0.0, np.pi))) -> Surface:
    """Torus patch r = ((a + b cos v) cos u, (a + b cos v) sin u, b sin v): positive
    Gaussian curvature outside (v < pi/2), negative inside.  major a, minor b:
    finite, > 0."""
    major = real_arg("torus major", major, positive=True)
    minor = real_arg("torus minor", minor, positive=True)
    if uv is not None and not is_traced(major, minor, uv):
        _check_uv(uv, 2)                   # first: the check below reads uv's v range
        _check_torus_patch(float(major), float(minor), np.asarray(uv, np.float64)[1])
    return Surface(_torus, params={"a": jnp.float64(major), "b": jnp.float64(minor)},
                   name="torus", uv=uv)


def _check_torus_patch(a, b, v_range):
    """ParameterError if the patch meets a + b cos v = 0 (only when a <= b: a
    spindle torus), where r_u = 0 and the surface metric is singular."""
    if a > b:
        return
    c = float(np.arccos(-a / b))
    v0, v1 = v_range
    for v in (c, -c):
        k = np.ceil((v0 - v) / (2 * np.pi))
        if v + 2 * np.pi * k <= v1:
            raise ParameterError(
                f"torus major {a:g} <= minor {b:g}: the patch reaches v = "
                f"{v + 2 * np.pi * k:.6g}, where a + b cos v = 0 and the parametrisation "
                "degenerates (r_u = 0); take major > minor or a v range that avoids it")


def saddle(uv=((-1.0, 1.0), (-1.0, 1.0))) -> Surface:
    """The hyperbolic paraboloid z = u^2 - v^2 over (u, v)."""
    return Surface(_saddle, name="saddle", uv=uv)


def bump(height=0.5, width=0.3, uv=((-1.0, 1.0), (-1.0, 1.0))) -> Surface:
    """A Gaussian bump z = A exp(-(u^2 + v^2) / sigma^2); A = ``params["A"]`` and
    sigma = ``params["sigma"]`` are data (differentiable).  height: finite (< 0 a
    dent); width: finite, > 0."""
    height = real_arg("bump height", height)
    width = real_arg("bump width", width, positive=True)
    return Surface(_bump, params={"A": jnp.float64(height), "sigma": jnp.float64(width)},
                   name="bump", uv=uv)


# -- curves -------------------------------------------------------------------
def ellipse(a=1.0, b=0.1, t=(0.0, np.pi)) -> Curve:
    """r(t) = (a cos t, b sin t); curvature a b / (a^2 sin^2 t + b^2 cos^2 t)^{3/2}.
    a, b: finite, > 0; t: the parameter interval (t0 < t1)."""
    a = real_arg("ellipse a", a, positive=True)
    b = real_arg("ellipse b", b, positive=True)
    return Curve(_ellipse, params={"a": jnp.float64(a), "b": jnp.float64(b)}, name="ellipse",
                 uv=(_interval("t", t),))


def graph_curve(f, t=(-1.0, 1.0), name="graph") -> Curve:
    """The plane curve y = f(x), r(t) = (t, f(t)) (e.g. f = tanh(50 t)); f a
    vectorised JAX callable, t the parameter interval (t0 < t1)."""
    if not callable(f):
        raise ShapeError(f"graph_curve needs a callable f(t), got {type(f).__name__}")
    return Curve(lambda p: _stack(p[..., 0], f(p[..., 0])), name=name,
                 uv=(_interval("t", t),))


def semicircle() -> Curve:
    """The curve of 6.4: (x - 1/2)^2 + y^2 = 1/4, y >= 0, as r(t) = (t, sqrt(t (1 - t)))
    (the book's parametrisation by x; singular slope at the ends)."""
    return Curve(_semicircle, name="semicircle", uv=((0.0, 1.0),))


# -- arc length -----------------------------------------------------------------
_GAUSS = np.polynomial.legendre.leggauss(6)


def arc_length_nodes(speed, t0, t1, n, samples=2048):
    """Parameters t_0 = t0 < ... < t_{n-1} = t1 equally spaced in the arc length
    s(t) = int |r'(t)| dt (``speed(t)`` = |r'(t)|, vectorised): cumulative
    6-point Gauss quadrature on ``samples`` intervals, inverted by interpolation
    and two Newton steps (s' = |r'|), so the spacing is equal to ~1e-12.

    t0 < t1 finite, n >= 2 and samples >= 1 integers; the speed must be finite
    and >= 0 on [t0, t1] (zero at some points is fine: the Newton steps are kept
    inside the sample interval that brackets each node), with a positive
    integral.  Bad input is a ParameterError (NonFiniteError for NaN/inf,
    ShapeError for a speed that does not return one number per t)."""
    t0, t1 = float(real_arg("t0", t0)), float(real_arg("t1", t1))
    if not t0 < t1:
        raise ParameterError(f"arc_length_nodes needs t0 < t1, got t0 = {t0}, t1 = {t1}")
    n = count_arg("n (number of nodes)", n, most=_MOST_NODES)
    samples = count_arg("samples", samples, least=1, most=10 ** 7)
    if not callable(speed):
        raise ParameterError(f"speed must be a callable speed(t), got {speed!r}")
    x, w = _GAUSS
    edges = np.linspace(t0, t1, samples + 1)
    h = np.diff(edges)
    mid = 0.5 * (edges[1:] + edges[:-1])
    q = (mid[:, None] + 0.5 * h[:, None] * x[None]).ravel()
    v = np.asarray(speed(q))
    if v.size != q.size or v.dtype.kind not in "iuf":
        raise ShapeError(f"speed(t) must return one real number per t: got dtype {v.dtype}, "
                         f"shape {v.shape} for t of shape {q.shape}")
    v = v.reshape(q.shape)
    bad = np.flatnonzero(~np.isfinite(v))
    if bad.size:
        raise NonFiniteError(f"speed(t) is {v[bad[0]]} at t = {q[bad[0]]:.6g} (NaN or inf)")
    bad = np.flatnonzero(v < 0)
    if bad.size:
        raise ParameterError(f"speed(t) = |r'(t)| must be >= 0, got {v[bad[0]]} at "
                             f"t = {q[bad[0]]:.6g}")
    seg = 0.5 * h * (v.reshape(samples, -1) @ w)
    S = np.concatenate([[0.0], np.cumsum(seg)])
    if not S[-1] > 0:
        raise ParameterError(f"the arc length from t0 = {t0} to t1 = {t1} is 0: speed(t) "
                             f"must be positive somewhere")
    target = np.linspace(0.0, S[-1], n)
    kb = np.clip(np.searchsorted(S, target, side="right") - 1, 0, samples - 1)
    lo, hi = edges[kb], edges[kb + 1]               # brackets the node: S is monotone
    t = np.interp(target, S, edges)
    for _ in range(2):
        k = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, samples - 1)
        a = edges[k]
        qq = 0.5 * (a + t)[:, None] + 0.5 * (t - a)[:, None] * x[None]
        s = S[k] + 0.5 * (t - a) * (np.asarray(speed(qq.ravel())).reshape(qq.shape) @ w)
        d = np.asarray(speed(t), np.float64)
        step = np.divide(s - target, d, out=np.zeros_like(t), where=d > 0)
        t = np.clip(t - step, lo, hi)
    t[0], t[-1] = t0, t1
    return t


@partial(jax.jit, static_argnames=("axis",))
def _tangent_length(surface, p, axis):
    """|dr/du| (axis 0) or |dr/dv| (axis 1) at parameter points p (..., 2), jitted
    (the surface is a pytree argument: one program per surface map and shape)."""
    T = surface.tangents(p)[..., axis]
    return jnp.sqrt(jnp.sum(T * T, axis=-1))


def curvature_nodes(curve: Curve, n: int, curvature=1.0, t=None):
    """n parameters on a curve where s_xi sqrt(1 + c^2 K^2) is constant: the Euler
    equation of the curvature-adapted functional int d xi / (s_xi |r_s|) of 6.3,
    r = (x, y, c n_x, c n_y), solved directly -- equal steps of the arc length of
    the lifted curve, int |r_t| sqrt(1 + c^2 K^2) dt (:func:`arc_length_nodes`).
    The boundary nodes of a planar domain are placed the same way, from each
    side's own geometry, by ``gj.domains.structured(name, shape,
    spacing=("curvature", c))`` (:func:`gridjax.domains.boundary_nodes`; on
    the same curve the nodes agree to ~1e-6).  Use it as the start of
    ``gj.optimize`` on a :class:`CurveMesh` (whose discrete minimiser it
    approximates to O(h^2)).  ``n``: an integer >= 2;
    ``curvature``: c, a finite number >= 0; ``t``: the parameter interval t0 < t1
    (default the curve's)."""
    if not isinstance(curve, Curve):
        raise ShapeError(f"curvature_nodes needs a gridjax.surfaces.Curve, got "
                         f"{type(curve).__name__}")
    n = count_arg("n (number of nodes)", n, most=_MOST_NODES)
    c = float(real_arg("curvature", curvature, nonneg=True))
    if t is None and curve.uv is None:
        raise ShapeError(f"curve {curve.name!r} has no parameter interval: pass t=(t0, t1)")
    t0, t1 = _interval("t", curve.uv[0] if t is None else t)
    base = curve.replace(curvature=None)

    def speed(tt):
        return np.asarray(_lifted_speed(base, np.asarray(tt, np.float64), c))
    return arc_length_nodes(speed, t0, t1, n)


@jax.jit
def _lifted_speed(curve, t, c):
    """|r_t| sqrt(1 + c^2 K^2), jitted (eager vmap of jacfwd is slow to dispatch)."""
    K = curve.curvature_of(t)
    return _tangent_length(curve, t[..., None], 0) * jnp.sqrt(1.0 + c * c * K * K)


def _side_speed(surface, fixed_value, axis):
    """|dr/dt| along the side where parameter ``1 - axis`` equals ``fixed_value``."""
    def speed(t):
        t = np.asarray(t, np.float64)
        other = np.full_like(t, fixed_value)
        p = np.stack([t, other] if axis == 0 else [other, t], axis=-1)
        return np.asarray(_tangent_length(surface, p, axis))
    return speed


def _rectangle(surface, uv):
    uv = surface.uv if uv is None else uv
    if uv is None:
        raise ShapeError(f"surface {surface.name!r} has no parameter rectangle: pass "
                         "uv=((u0, u1), (v0, v1))")
    try:
        (u0, u1), (v0, v1) = uv
        u0, u1, v0, v1 = map(float, (u0, u1, v0, v1))
    except (TypeError, ValueError):
        raise ShapeError(f"uv must be ((u0, u1), (v0, v1)), got {uv!r}") from None
    if not (u1 > u0 and v1 > v0):
        raise ShapeError(f"the parameter rectangle needs u1 > u0 and v1 > v0, got {uv!r}")
    return u0, u1, v0, v1


def structured(surface: Surface, shape=(33, 33), uv=None, *, fixed=None):
    """The start grid on a parameter rectangle: a :class:`SurfaceMesh` (quads).

    The boundary nodes are equally spaced in arc length on the surface along
    each side; the interior is the Coons patch (transfinite interpolation) of
    those boundary parameters in the (u, v) plane.  ``uv`` defaults to the
    surface's own rectangle.  On a :class:`~gridjax.surfaces.Curve`, ``shape``
    is the number of nodes and the grid is equally spaced in arc length.
    """
    from ..domains.transfinite import coons
    if isinstance(surface, Curve):
        n = count_arg("a curve grid's number of nodes (shape)",
                      shape[0] if np.ndim(shape) and np.size(shape) else shape,
                      error=ShapeError, most=_MOST_NODES)
        uv = surface.uv if uv is None else uv
        if uv is None:
            raise ShapeError(f"curve {surface.name!r} has no parameter interval: pass "
                             "uv=((t0, t1),)")
        _check_uv(uv, 1)
        (t0, t1), = uv
        t = arc_length_nodes(_curve_speed(surface), float(t0), float(t1), n)
        cells = np.stack([np.arange(n - 1), np.arange(1, n)], 1)
        return CurveMesh(surface, t[:, None], cells, fixed=fixed)
    if not isinstance(surface, Surface):
        raise ShapeError(f"structured() needs a gridjax.surfaces.Surface, got "
                         f"{type(surface).__name__}")
    istar, jstar = _check_shape(shape)
    u0, u1, v0, v1 = _rectangle(surface, uv)
    ub = arc_length_nodes(_side_speed(surface, v0, 0), u0, u1, istar)
    ut = arc_length_nodes(_side_speed(surface, v1, 0), u0, u1, istar)
    vl = arc_length_nodes(_side_speed(surface, u0, 1), v0, v1, jstar)
    vr = arc_length_nodes(_side_speed(surface, u1, 1), v0, v1, jstar)
    bottom = np.stack([ub, np.full(istar, v0)], 1)
    top = np.stack([ut, np.full(istar, v1)], 1)
    left = np.stack([np.full(jstar, u0), vl], 1)
    right = np.stack([np.full(jstar, u1), vr], 1)
    grid = coons(bottom, right, top, left)
    m = QuadMesh.structured(grid, fixed=fixed)
    return SurfaceMesh(surface, m.points, m.cells, fixed=m.fixed, shape=m.shape,
                       reorient=False)


def on(surface: Surface, mesh, fixed=None):
    """A :class:`SurfaceMesh` from a planar mesh of the parameter plane (its points
    are the (u, v) of the nodes), e.g. ``on(bump(), gj.domains.structured("swan"))``
    (a gridjax QuadMesh or TriMesh; a LineMesh of t on a Curve)."""
    if not isinstance(mesh, Mesh):
        raise ShapeError(f"on() needs a planar gridjax mesh of the parameter plane "
                         f"(QuadMesh, TriMesh; LineMesh on a curve), got mesh = {mesh!r}")
    fixed = mesh.fixed if fixed is None else fixed
    return SurfaceMesh(surface, mesh.points, mesh.cells, fixed=fixed, shape=mesh.shape)


def octant_grid(surface: Surface | None = None, n: int = 9):
    """A quad grid of the parameter triangle u, v >= 0, u + v <= 1 of
    :func:`sphere_octant`: three n x n blocks (corner, two edge midpoints and the
    centroid), so every cell is a convex quad of the (u, v) plane; the corners
    of the octant are valence-1 nodes and the centroid a valence-3 node."""
    from ..mesh import structured_cells
    surface = sphere_octant() if surface is None else surface
    n = count_arg("octant_grid n", n, error=ShapeError, most=_MOST_SIDE)
    A, B, C = np.array([1.0, 0.0]), np.array([0.0, 1.0]), np.array([0.0, 0.0])
    G = (A + B + C) / 3
    s = np.linspace(0.0, 1.0, n)
    pts, cells = [], []
    for P, Q, R in ((A, B, C), (B, C, A), (C, A, B)):
        # block with corners P, mid(PQ), G, mid(RP), counter-clockwise
        c00, c10, c11, c01 = P, 0.5 * (P + Q), G, 0.5 * (R + P)
        U, V = s[:, None, None], s[None, :, None]
        grid = ((1 - U) * (1 - V) * c00 + U * (1 - V) * c10 + U * V * c11 + (1 - U) * V * c01)
        base = sum(len(p) for p in pts)
        pts.append(grid.transpose(1, 0, 2).reshape(-1, 2))
        cells.append(structured_cells((n, n)) + base)
    pts, cells = np.concatenate(pts), np.concatenate(cells)
    # merge the nodes the blocks share (equal up to rounding)
    key = np.round(pts * (4 * (n - 1)) * 1e6).astype(np.int64)
    _, first, inv = np.unique(key, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first)
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    pts = pts[first[order]]
    cells = rank[inv.ravel()][cells]
    # orient counter-clockwise in (u, v) (the blocks alternate)
    v = pts[cells] - pts[cells][:, :1]
    area = 0.5 * (v[..., 0] * np.roll(v[..., 1], -1, 1) - np.roll(v[..., 0], -1, 1) * v[..., 1]).sum(1)
    cells = np.where(area[:, None] < 0, cells[:, ::-1], cells)
    return SurfaceMesh(surface, pts, cells)


def _curve_speed(curve):
    """|r'(t)| of a curve, vectorised over t."""
    def speed(t):
        return np.asarray(_tangent_length(curve, np.asarray(t, np.float64)[..., None], 0))
    return speed
