"""Boundary node redistribution (the book's Appendix, after B. Azarenok).

A :class:`Boundary` is a list of :class:`Segment`\\ s -- ordered node ids along
one boundary curve, the end nodes (corners where segments meet) fixed -- and a
method.  The methods, selected per call (``gj.optimize(..., boundary=...)``
with the block-Jacobi solver):

* ``"fixed"``: boundary nodes do not move (the book's "fixed position");
* ``"project"``: a boundary node makes the interior quasi-Newton step (4.14)
  and is projected back onto its curve (end of 4.5, the Appendix's
  "unconstrained minimization");
* ``"oned"``: the 1D functional (2.9) along each curve ("1-D minimization"),
  with its own c_a and tau.  On a curve the discrete (2.9) with the metric of
  the graph surface frozen at the nodes is sum_e 1 / sqrt(e^T gbar e) over the
  boundary edges e (1/(x_xi sqrt(1 + c_a^2 f_s^2)) with x_xi -> |e|);
* ``"constrained"``: minimise (A.1) I^h + sum_l lambda_l G_l by the
  quasi-Newton system (A.3), solved per boundary node as (A.4) (in the
  equivalent tangent/normal form, which needs no division by dG/dy), then the
  node is put back on the curve (G = 0).  G is the implicit curve itself,
  y - g(x) or x - g~(y) for explicit curves (switched by the local direction of
  the boundary, as the Appendix prescribes), and for parametric/tabulated curves
  y - y(t(x)) (or x - x(t(y))) with t(.) the parabola interpolating t at the
  nodes i-1, i, i+1 (the step described after (A.4));
* ``"parametric"``: the quasi-Newton step (A.5) in the curve parameter t,
  R_t = R . x_t, R_tt = x_t^T (dR/dx) x_t + R . x_tt.

Every derivative (of G, of the curve, of the 1D energy) comes from autodiff
(forward-mode jvps, vectorised over the nodes of a segment).  Every step keeps
the barrier: the block-Jacobi line search halves the common step until no cell
folds (boundary cells included).  ``Boundary(..., barrier=False)`` lets the
boundary nodes take their full step whatever happens -- the book's versions,
used to measure how a method folds.

Curves: :class:`Line`, :class:`Implicit` (G(x, y) = 0), :class:`Explicit`
(y = g(x) and/or x = g~(y)), :class:`Parametric` ((x(t), y(t))),
:class:`Spline` (tabulated points, a clamped, natural or periodic cubic spline
in chord length, evaluated in JAX), :class:`Circle`.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import partial
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .errors import BoundaryError, GridError, ShapeError, UnknownMethodError

__all__ = ["Line", "Circle", "Implicit", "Explicit", "Parametric", "Spline", "Segment",
           "Boundary", "METHODS", "from_domain", "from_mesh", "square", "quarter_annulus",
           "nearly_conformal", "resolve", "distance"]
# ``nearly_conformal`` runs the solvers, which sit above this module: it is defined
# in gridjax/conformal.py and ``import gridjax`` attaches it here (tests/test_layers.py).

METHODS = ("fixed", "project", "oned", "constrained", "parametric")
_NEWTON = 8          # Newton iterations of projections and of the parameter search
_SAMPLES = 1024      # samples of a parametric curve searched for a node's parameter


# ---------------------------------------------------------------------------
# curve kernels: hashable static part (compiled once per kind), arrays apart
# ---------------------------------------------------------------------------

def _d1(fn, t):
    """(f(t), f'(t)) for a function vectorised over nodes (independent entries)."""
    return jax.jvp(fn, (t,), (jnp.ones_like(t),))


def _d2(fn, t):
    """(f, f', f'') elementwise by forward over forward."""
    def first(u):
        return jax.jvp(fn, (u,), (jnp.ones_like(u),))[1]
    f, fp = _d1(fn, t)
    fpp = jax.jvp(first, (t,), (jnp.ones_like(t),))[1]
    return f, fp, fpp


@dataclass(frozen=True)
class _ParamK:
    """x(t) = fn(t) (JAX, vectorised) -> (..., 2)."""
    fn: Callable
    periodic: bool = False
    kind: str = "param"

    def point(self, arr, t):
        return jnp.asarray(self.fn(t))


@dataclass(frozen=True)
class _LineK:
    periodic: bool = False
    kind: str = "param"

    def point(self, arr, t):
        return arr["a"] + t[..., None] * (arr["b"] - arr["a"])


@dataclass(frozen=True)
class _CircleK:
    periodic: bool = False
    kind: str = "param"

    def point(self, arr, t):
        return arr["c"] + arr["r"] * jnp.stack([jnp.cos(t), jnp.sin(t)], axis=-1)


@dataclass(frozen=True)
class _SplineK:
    periodic: bool = False
    kind: str = "param"

    def point(self, arr, t):
        k, y, M = arr["knots"], arr["y"], arr["M"]
        if self.periodic:
            t = k[0] + jnp.mod(t - k[0], k[-1] - k[0])
        i = jnp.clip(jnp.searchsorted(k, t, side="right") - 1, 0, k.shape[0] - 2)
        t0, t1 = k[i], k[i + 1]
        h = (t1 - t0)[..., None]
        a, b = (t1 - t)[..., None], (t - t0)[..., None]
        return (M[i] * a ** 3 / (6 * h) + M[i + 1] * b ** 3 / (6 * h)
                + (y[i] / h - M[i] * h / 6) * a + (y[i + 1] / h - M[i + 1] * h / 6) * b)


@dataclass(frozen=True)
class _ImplicitK:
    G: Callable
    kind: str = "implicit"
    periodic: bool = False

    def g(self, arr, x, y):
        return self.G(x, y)


@dataclass(frozen=True)
class _ExplicitK:
    g: Callable | None
    gt: Callable | None
    kind: str = "explicit"
    periodic: bool = False


# ---------------------------------------------------------------------------
# user-facing curves
# ---------------------------------------------------------------------------

class Curve:
    """Base of the boundary descriptions; see the subclasses."""

    def kernel(self):  # pragma: no cover - abstract
        raise NotImplementedError

    def arrays(self) -> dict:
        return {}

    @property
    def parametric(self) -> bool:
        return self.kernel().kind == "param"

    def t_range(self):
        return self.arrays()["t_lo"], self.arrays()["t_hi"]


@dataclass(frozen=True, eq=False)
class Line(Curve):
    """The straight line through a and b, x(t) = a + t (b - a)."""
    a: Any
    b: Any

    def kernel(self):
        return _LineK()

    def arrays(self):
        a, b = np.asarray(self.a, float), np.asarray(self.b, float)
        if a.shape != (2,) or b.shape != (2,) or not np.hypot(*(b - a)) > 0:
            raise BoundaryError(f"Line needs two distinct points, got {a} and {b}")
        return {"a": jnp.asarray(a), "b": jnp.asarray(b),
                "t_lo": jnp.asarray(-1e3), "t_hi": jnp.asarray(1e3)}


@dataclass(frozen=True, eq=False)
class Circle(Curve):
    """Circle (or arc) of centre c and radius r, x(t) = c + r (cos t, sin t)."""
    center: Any
    radius: float

    def kernel(self):
        return _CircleK(periodic=True)

    def arrays(self):
        if not float(self.radius) > 0:
            raise BoundaryError(f"Circle radius must be positive, got {self.radius}")
        return {"c": jnp.asarray(np.asarray(self.center, float)),
                "r": jnp.asarray(float(self.radius)),
                "t_lo": jnp.asarray(-np.pi), "t_hi": jnp.asarray(np.pi)}


@dataclass(frozen=True, eq=False)
class Implicit(Curve):
    """The curve G(x, y) = 0 of a JAX function G (vectorised over arrays x, y)."""
    G: Callable

    def kernel(self):
        return _ImplicitK(self.G)


@dataclass(frozen=True, eq=False)
class Explicit(Curve):
    """y = g(x) and/or x = gt(y) (JAX functions).  With both, each node uses the
    form suited to the local direction of the boundary (the Appendix): y = g(x)
    where |g'(x)| <= 1 (nearly parallel to the x axis), else x = gt(y)."""
    g: Callable | None = None
    gt: Callable | None = None

    def kernel(self):
        if self.g is None and self.gt is None:
            raise BoundaryError("Explicit needs g (y = g(x)) or gt (x = gt(y))")
        return _ExplicitK(self.g, self.gt)


@dataclass(frozen=True, eq=False)
class Parametric(Curve):
    """x = fn(t) -> (..., 2) for t in [t0, t1] (JAX); ``periodic`` for closed curves."""
    fn: Callable
    t0: float = 0.0
    t1: float = 1.0
    periodic: bool = False

    def kernel(self):
        return _ParamK(self.fn, bool(self.periodic))

    def arrays(self):
        return {"t_lo": jnp.asarray(float(self.t0)), "t_hi": jnp.asarray(float(self.t1))}


@dataclass(frozen=True, eq=False)
class Spline(Curve):
    """Cubic spline through tabulated points (k, 2) in the chord-length parameter
    t in [0, L] (t_k = cumulative chord length).

    bc: ``"clamped"`` (end tangents ``d0``, ``d1`` given, default: the
    one-sided 3-point estimates), ``"natural"`` or ``"periodic"`` (closed
    contour; a repeated last point is dropped).  The moments M_k solve the
    usual tridiagonal system (numpy, once); evaluation is JAX.
    """
    points: Any
    bc: str = "clamped"
    d0: Any = None
    d1: Any = None
    _arr: dict = field(init=False, repr=False, default=None)

    def __post_init__(self):
        p = np.asarray(self.points, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 2:
            raise ShapeError(f"Spline points must have shape (k, 2), got {p.shape}")
        if not np.isfinite(p).all():
            raise BoundaryError(f"Spline point {int(np.flatnonzero(~np.isfinite(p).all(1))[0])}"
                                " is not finite")
        if self.bc not in ("clamped", "natural", "periodic"):
            raise GridError(f"Spline bc must be 'clamped', 'natural' or 'periodic', "
                            f"got {self.bc!r}")
        per = self.bc == "periodic"
        if per and np.hypot(*(p[0] - p[-1])) <= 1e-14 * np.ptp(p):
            p = p[:-1]
        if per:
            p = np.concatenate([p, p[:1]])
        seg = np.hypot(*np.diff(p, axis=0).T)
        if (seg <= 0).any():
            raise BoundaryError(f"Spline points {int(np.flatnonzero(seg <= 0)[0])} and "
                                f"{int(np.flatnonzero(seg <= 0)[0]) + 1} coincide")
        if len(p) < 3:
            raise BoundaryError("a Spline needs at least 3 points (use Line for 2)")
        t = np.concatenate([[0.0], np.cumsum(seg)])
        K = len(p) - 1
        h = np.diff(t)
        A = np.zeros((K + 1, K + 1))
        rhs = np.zeros((K + 1, 2))
        for k in range(1, K):      # setup only (numpy, once per curve)
            A[k, k - 1], A[k, k], A[k, k + 1] = h[k - 1], 2 * (h[k - 1] + h[k]), h[k]
            rhs[k] = 6 * ((p[k + 1] - p[k]) / h[k] - (p[k] - p[k - 1]) / h[k - 1])
        if self.bc == "natural":
            A[0, 0] = A[K, K] = 1.0
        elif self.bc == "clamped":
            d0 = self._end(p, t, 0) if self.d0 is None else np.asarray(self.d0, float)
            d1 = self._end(p, t, 1) if self.d1 is None else np.asarray(self.d1, float)
            A[0, 0], A[0, 1] = 2 * h[0], h[0]
            rhs[0] = 6 * ((p[1] - p[0]) / h[0] - d0)
            A[K, K - 1], A[K, K] = h[K - 1], 2 * h[K - 1]
            rhs[K] = 6 * (d1 - (p[K] - p[K - 1]) / h[K - 1])
        else:
            A[0, K - 1], A[0, 0], A[0, 1] = h[K - 1], 2 * (h[K - 1] + h[0]), h[0]
            rhs[0] = 6 * ((p[1] - p[0]) / h[0] - (p[K] - p[K - 1]) / h[K - 1])
            A[K, 0], A[K, K] = 1.0, -1.0
        M = np.linalg.solve(A, rhs)
        object.__setattr__(self, "_arr", {
            "knots": jnp.asarray(t), "y": jnp.asarray(p), "M": jnp.asarray(M),
            "t_lo": jnp.asarray(0.0), "t_hi": jnp.asarray(t[-1])})

    @staticmethod
    def _end(p, t, which):
        """Unit-speed end tangent from the parabola through three end points."""
        if which == 0:
            (a, b, c), (ta, tb, tc) = p[:3], t[:3]
            d = (b - a) / (tb - ta) * (1 + (tb - ta) / (tc - ta)) - (c - a) / (tc - ta) * \
                (tb - ta) / (tc - tb)
        else:
            (a, b, c), (ta, tb, tc) = p[-3:], t[-3:]
            d = (c - b) / (tc - tb) * (1 + (tc - tb) / (tc - ta)) - (c - a) / (tc - ta) * \
                (tc - tb) / (tb - ta)
        return d / np.hypot(*d)

    def kernel(self):
        return _SplineK(periodic=self.bc == "periodic")

    def arrays(self):
        return dict(self._arr)


# ---------------------------------------------------------------------------
# per-node operations on a curve (vectorised over the nodes of a segment)
# ---------------------------------------------------------------------------

def _wrap(K, arr, t):
    lo, hi = arr["t_lo"], arr["t_hi"]
    if K.periodic:
        return lo + jnp.mod(t - lo, hi - lo)
    return jnp.clip(t, lo, hi)


def _locate(K, arr, p):
    """Curve parameter of the point nearest to each p (m, 2): samples, then Newton."""
    lo, hi = arr["t_lo"], arr["t_hi"]
    ts = lo + (hi - lo) * jnp.linspace(0.0, 1.0, _SAMPLES)
    cs = K.point(arr, ts)                                            # (S, 2)
    d2 = (p[:, None, 0] - cs[None, :, 0]) ** 2 + (p[:, None, 1] - cs[None, :, 1]) ** 2
    t = ts[jnp.argmin(d2, axis=1)]
    return _closest_t(K, arr, p, t)


def _closest_t(K, arr, p, t):
    """Newton on |x(t) - p|^2 from t (m,)."""
    def body(_, t):
        c, cp, cpp = _d2(lambda u: K.point(arr, u), t)
        r = c - p
        g = jnp.sum(cp * r, -1)
        hss = jnp.sum(cp * cp, -1) + jnp.sum(cpp * r, -1)
        hss = jnp.where(hss > 0, hss, jnp.sum(cp * cp, -1))
        return _wrap(K, arr, t - g / hss)
    return jax.lax.fori_loop(0, _NEWTON, body, t)


def _implicit_proj(K, arr, p):
    """Newton projection onto G = 0 along grad G: p <- p - G grad G / |grad G|^2."""
    def G(q):
        return K.g(arr, q[:, 0], q[:, 1])

    def body(_, q):
        gx = jax.jvp(G, (q,), (jnp.stack([jnp.ones(q.shape[0]), jnp.zeros(q.shape[0])], 1),))
        gy = jax.jvp(G, (q,), (jnp.stack([jnp.zeros(q.shape[0]), jnp.ones(q.shape[0])], 1),))
        g, a = gx[0], jnp.stack([gx[1], gy[1]], 1)
        n2 = jnp.sum(a * a, 1)
        return q - (g / jnp.where(n2 > 0, n2, 1.0))[:, None] * a
    return jax.lax.fori_loop(0, _NEWTON, body, p)


def _explicit_mode(K, p):
    """True where the node uses y = g(x), False where x = gt(y)."""
    if K.gt is None:
        return jnp.ones(p.shape[0], bool)
    if K.g is None:
        return jnp.zeros(p.shape[0], bool)
    _, gp = _d1(K.g, p[:, 0])
    return jnp.abs(gp) <= 1.0


def _explicit_put(K, p, mode):
    if K.g is None:
        return jnp.stack([K.gt(p[:, 1]), p[:, 1]], 1)
    if K.gt is None:
        return jnp.stack([p[:, 0], K.g(p[:, 0])], 1)
    return jnp.where(mode[:, None], jnp.stack([p[:, 0], K.g(p[:, 0])], 1),
                     jnp.stack([K.gt(p[:, 1]), p[:, 1]], 1))


class _Chart(NamedTuple):
    """A local parametrisation s -> point of the curve near each node (s = 0)."""
    fn: Callable


def _chart(K, arr, p, t):
    """Chart at the nodes p (m, 2): the curve's own parameter for parametric
    curves (x(t + s)); the graph of g or gt for explicit ones; for implicit ones
    the projection of the tangent line (p + s T, T = rot(grad G)/|grad G|)."""
    if K.kind == "param":
        return lambda s: K.point(arr, _wrap(K, arr, t + s))
    if K.kind == "explicit":
        mode = _explicit_mode(K, p)
        def fn(s):
            q = jnp.where(mode[:, None], p + jnp.stack([s, 0 * s], 1),
                          p + jnp.stack([0 * s, s], 1))
            return _explicit_put(K, q, mode)
        return fn
    a = _grad_G(K, arr, p)[1]
    T = jnp.stack([-a[:, 1], a[:, 0]], 1) / jnp.linalg.norm(a, axis=1)[:, None]
    return lambda s: _implicit_proj(K, arr, p + s[:, None] * T)


def _grad_G(K, arr, p, G=None):
    """(G, grad G (m, 2), Hessian (m, 2, 2)) of a per-node constraint G(q)."""
    if G is None:
        G = lambda q: K.g(arr, q[:, 0], q[:, 1])  # noqa: E731
    m = p.shape[0]
    ex = jnp.stack([jnp.ones(m), jnp.zeros(m)], 1)
    ey = jnp.stack([jnp.zeros(m), jnp.ones(m)], 1)

    def dG(v):
        return lambda q: jax.jvp(G, (q,), (v,))[1]
    g, gx = jax.jvp(G, (p,), (ex,))
    gy = jax.jvp(G, (p,), (ey,))[1]
    gxx = jax.jvp(dG(ex), (p,), (ex,))[1]
    gxy = jax.jvp(dG(ex), (p,), (ey,))[1]
    gyy = jax.jvp(dG(ey), (p,), (ey,))[1]
    H = jnp.stack([jnp.stack([gxx, gxy], -1), jnp.stack([gxy, gyy], -1)], -2)
    return g, jnp.stack([gx, gy], 1), H


def _project(K, arr, p, t):
    """Nearest curve point of p (and its parameter for parametric curves)."""
    if K.kind == "param":
        t = _closest_t(K, arr, p, t)
        return K.point(arr, t), t
    if K.kind == "explicit":
        return _explicit_put(K, p, _explicit_mode(K, p)), t
    return _implicit_proj(K, arr, p), t


# ---------------------------------------------------------------------------
# segments and the Boundary
# ---------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class Segment:
    """Node ids (ordered along ``curve``) of one boundary piece.

    Open segments keep their first and last node fixed (the corners where
    segments meet); ``closed=True`` (a whole closed curve, e.g. a circle or a
    periodic spline) moves every node.
    """
    nodes: Any
    curve: Curve
    closed: bool = False

    def __post_init__(self):
        n = np.asarray(self.nodes)
        if n.ndim != 1 or not np.issubdtype(n.dtype, np.integer):
            raise ShapeError(f"Segment nodes must be a 1-D integer array, got {n.shape} "
                             f"{n.dtype}")
        if n.size < (3 if self.closed else 2):
            raise BoundaryError(f"a segment needs at least {3 if self.closed else 2} nodes")
        if not isinstance(self.curve, Curve):
            raise GridError(f"Segment curve must be a gridjax.boundary curve, got "
                            f"{type(self.curve).__name__}")
        object.__setattr__(self, "nodes", n.astype(np.int64).copy())

    @property
    def sliding(self) -> np.ndarray:
        return self.nodes if self.closed else self.nodes[1:-1]


@dataclass(frozen=True, eq=False)
class Boundary:
    """Boundary segments and the redistribution method (see the module docstring).

    segments: list of :class:`Segment` (or (nodes, curve) pairs), or None to
              derive them from the mesh (:func:`from_mesh`);
    method:   one of :data:`METHODS`;
    c_a, tau: ``"oned"`` only -- the 1D functional's own adaptation factor
              (default: the 2D functional's) and iteration parameter (default:
              the 2D step);
    barrier:  False lets boundary nodes take their full step even when it folds
              a cell (the book's methods, for measurements); the interior keeps
              its barrier;
    parabola: ``"constrained"`` on parametric/tabulated curves: ``"nodes"`` is
              the book's parabola t(x) through the nodes i-1, i, i+1;
              ``"osculating"`` (default) the parabola with the exact t', t'' at
              node i.  The three-node parabola's slope is only O(h^2) accurate,
              so its tangent picks up a share of the large normal residual: on
              the quarter annulus with f = const its step was uphill for the
              energy and the solver stalled at residual ~2e-3 (measured).
    """
    segments: Any = None
    method: str = "constrained"
    c_a: float | None = None
    tau: float | None = None
    barrier: bool = True
    parabola: str = "osculating"

    def __post_init__(self):
        if self.method not in METHODS:
            raise UnknownMethodError(f"unknown boundary method {self.method!r}; "
                                     f"known: {', '.join(METHODS)}")
        if self.segments is not None:
            segs = tuple(s if isinstance(s, Segment) else Segment(*s) for s in self.segments)
            object.__setattr__(self, "segments", segs)
        if self.tau is not None and not 0 < float(self.tau) <= 1:
            raise GridError(f"Boundary tau must be in (0, 1], got {self.tau}")
        if self.c_a is not None and not float(self.c_a) >= 0:
            raise GridError(f"Boundary c_a must be >= 0, got {self.c_a}")
        if self.parabola not in ("nodes", "osculating"):
            raise GridError(f"Boundary parabola must be 'nodes' or 'osculating', got "
                            f"{self.parabola!r}")

    def with_method(self, method, **kw) -> "Boundary":
        return Boundary(self.segments, method, kw.get("c_a", self.c_a),
                        kw.get("tau", self.tau), kw.get("barrier", self.barrier),
                        kw.get("parabola", self.parabola))


def resolve(boundary, mesh) -> Boundary:
    """A :class:`Boundary` from a method name (segments from the mesh) or itself."""
    if isinstance(boundary, str):
        if boundary not in METHODS:
            raise UnknownMethodError(f"unknown boundary method {boundary!r}; "
                                     f"known: {', '.join(METHODS)}")
        boundary = Boundary(None, boundary)
    if not isinstance(boundary, Boundary):
        raise GridError(f"boundary must be a method name or gridjax.boundary.Boundary, "
                        f"got {type(boundary).__name__}")
    if boundary.segments is None and boundary.method != "fixed":
        boundary = Boundary(from_mesh(mesh).segments, boundary.method, boundary.c_a,
                            boundary.tau, boundary.barrier, boundary.parabola)
    return boundary


# -- segments from meshes and domains ---------------------------------------

def _structured_sides(mesh):
    if mesh.shape is None or mesh.cell_type != "quad":
        return None
    I, J = mesh.shape
    ids = np.arange(I * J).reshape(J, I).T          # ids[i-1, j-1] = n(i, j) - 1
    return {"bottom": ids[:, 0], "right": ids[-1, :], "top": ids[:, -1], "left": ids[0, :]}


def _curve_through(pts, rtol=1e-12):
    """Line if the points are collinear, else a clamped spline through them."""
    a, b = pts[0], pts[-1]
    d = b - a
    L = np.hypot(*d)
    if not L > 0:                  # a closed side (first node = last): no line
        return Spline(pts, "clamped")
    dev = np.abs(d[0] * (pts[:, 1] - a[1]) - d[1] * (pts[:, 0] - a[0])) / L
    if dev.max() <= rtol * L:
        return Line(a, b)
    return Spline(pts, "clamped")


def from_mesh(mesh, sliding=None) -> Boundary:
    """Default segments: the four sides of a structured quad mesh, each a
    :class:`Line` when its nodes are collinear, else a clamped :class:`Spline`
    through its current nodes.  Other meshes: the boundary loops, split at
    corners (turning angle > 30 degrees).

    ``sliding`` (n,) bool (e.g. the ``"sliding"`` point data of
    ``gj.io.read(..., sliding_groups=...)``): only those nodes slide; every
    other boundary node becomes a fixed end of the pieces it splits.
    """
    sides = _structured_sides(mesh)
    if sides is not None:
        segs = [Segment(n, _curve_through(mesh.points[n])) for n in sides.values()]
    else:
        segs = _loop_segments(mesh)
    if sliding is not None:
        segs = _restrict(segs, np.asarray(sliding, bool).reshape(-1), mesh.n_nodes)
    return Boundary(segs)


def _restrict(segs, sliding, n):
    """Split segments at nodes that must not slide; keep pieces that have a
    sliding interior node (same curve: the pieces lie on it)."""
    if sliding.shape != (n,):
        raise ShapeError(f"sliding mask must have shape ({n},), got {sliding.shape}")
    out = []
    for s in segs:
        ids = np.concatenate([s.nodes, s.nodes[:1]]) if s.closed else s.nodes
        if s.closed and sliding[s.nodes].all():
            out.append(s)
            continue
        stops = np.flatnonzero(~sliding[ids])
        stops = np.union1d(stops, [0, len(ids) - 1]) if not s.closed else stops
        if s.closed:                       # start the loop at a fixed node
            k = stops[0]
            ids = np.concatenate([s.nodes[k:], s.nodes[:k + 1]])
            stops = np.union1d(np.flatnonzero(~sliding[ids]), [0, len(ids) - 1])
        for a, b in zip(stops[:-1], stops[1:]):
            if b - a >= 2:
                out.append(Segment(ids[a:b + 1], s.curve))
    return out


def _loop_segments(mesh, corner_deg=30.0):
    from .mesh import boundary_edges
    if mesh.dim != 2:
        raise GridError("boundary redistribution is implemented for 2D meshes")
    e = boundary_edges(mesh.cells, mesh.facets)
    nxt = {int(a): int(b) for a, b in e}
    segs, seen = [], set()
    for start in list(nxt):
        if start in seen:
            continue
        loop = [start]
        while nxt[loop[-1]] != start:
            loop.append(nxt[loop[-1]])
            if len(loop) > len(nxt):
                raise BoundaryError(f"boundary at node {start} is not a simple loop")
        seen.update(loop)
        loop = np.array(loop)
        p = mesh.points[loop]
        d_in = p - np.roll(p, 1, 0)
        d_out = np.roll(p, -1, 0) - p
        ang = np.degrees(np.abs(np.arctan2(d_in[:, 0] * d_out[:, 1] - d_in[:, 1] * d_out[:, 0],
                                           (d_in * d_out).sum(1))))
        corners = np.flatnonzero(ang > corner_deg)
        if corners.size == 0:
            segs.append(Segment(loop, Spline(p, "periodic"), closed=True))
            continue
        loop = np.roll(loop, -corners[0])
        corners = corners - corners[0]
        bounds = list(corners) + [len(loop)]
        for a, b in zip(bounds[:-1], bounds[1:]):
            ids = np.concatenate([loop[a:b], loop[b % len(loop):b % len(loop) + 1]]) \
                if b < len(loop) else np.concatenate([loop[a:], loop[:1]])
            segs.append(Segment(ids, _curve_through(mesh.points[ids])))
    return segs


def square(mesh, a=(0.0, 0.0), b=(1.0, 1.0)) -> Boundary:
    """Analytic sides of the rectangle [a, b] for a structured quad mesh on it."""
    (x0, y0), (x1, y1) = a, b
    s = _structured_sides(mesh)
    if s is None:
        raise GridError("square() needs a structured QuadMesh")
    curves = {"bottom": Line((x0, y0), (x1, y0)), "right": Line((x1, y0), (x1, y1)),
              "top": Line((x0, y1), (x1, y1)), "left": Line((x0, y0), (x0, y1))}
    return Boundary([Segment(s[k], curves[k]) for k in s])


def quarter_annulus(mesh, r0=1.0, r1=2.0, implicit=False) -> Boundary:
    """Analytic sides of gj.domains' quarter annulus (xi radial, eta angular):
    straight bottom/top, arcs r = r1 (right) and r = r0 (left) as Circles, or as
    Implicit x^2 + y^2 - r^2 with ``implicit=True``."""
    s = _structured_sides(mesh)
    if s is None:
        raise GridError("quarter_annulus() needs a structured QuadMesh")

    def arc(r):
        if implicit:
            return Implicit(lambda x, y: x * x + y * y - r * r)
        return Circle((0.0, 0.0), r)
    curves = {"bottom": Line((r0, 0.0), (r1, 0.0)), "right": arc(r1),
              "top": Line((0.0, r0), (0.0, r1)), "left": arc(r0)}
    return Boundary([Segment(s[k], curves[k]) for k in s])


def from_domain(mesh, domain) -> Boundary:
    """Segments of a structured QuadMesh on a ``gj.domains`` domain (4 sides).

    The unit square and the quarter annulus get their analytic curves; a
    tabulated side (Polyline) becomes a clamped :class:`Spline` through its
    vertices (a :class:`Line` for 2 vertices); an analytic side (numpy Curve)
    is tabulated at 257 points and splined.
    """
    from . import domains as D
    dom = D._as_domain(domain)
    if dom.name == "square":
        return square(mesh)
    if dom.name == "quarter_annulus":
        return quarter_annulus(mesh)
    s = _structured_sides(mesh)
    if s is None:
        raise GridError("from_domain() needs a structured QuadMesh")
    segs = []
    for k in D.SIDES:
        side = getattr(dom, k)
        v = side.vertices() if isinstance(side, D.Polyline) else side.vertices(257)
        segs.append(Segment(s[k], Line(v[0], v[-1]) if len(v) == 2 else Spline(v, "clamped")))
    return Boundary(segs)


# ---------------------------------------------------------------------------
# compiled form: static spec + arrays, used inside the jitted chunk
# ---------------------------------------------------------------------------

@dataclass(frozen=True)
class BSpec:
    """Hashable part of a prepared Boundary (one compile per kind of curve)."""
    kernels: tuple
    method: str
    barrier: bool
    own_tau: bool
    own_c: bool
    parabola: str = "osculating"


def compile_boundary(bnd: Boundary, mesh):
    """(BSpec, data) for the chunk kernel; data holds per-segment arrays."""
    kernels, data = [], []
    for s in bnd.segments:
        n = s.nodes
        if s.closed:
            prev, nxt = np.roll(n, 1), np.roll(n, -1)
            pos = np.arange(n.size)
        else:
            prev, nxt, pos = n[:-2], n[2:], np.arange(1, n.size - 1)
        kernels.append(s.curve.kernel())
        data.append({"all": jnp.asarray(n, jnp.int32), "ids": jnp.asarray(s.sliding, jnp.int32),
                     "prev": jnp.asarray(prev, jnp.int32), "next": jnp.asarray(nxt, jnp.int32),
                     "pos": jnp.asarray(pos, jnp.int32),
                     "closed": s.closed, "curve": s.curve.arrays()})
    # "closed" must be static: move it into the kernel tuple
    kernels = tuple((k, d.pop("closed")) for k, d in zip(kernels, data))
    opts = {"tau": jnp.asarray(1.0 if bnd.tau is None else float(bnd.tau)),
            "c": jnp.asarray(0.0 if bnd.c_a is None else float(bnd.c_a))}
    return BSpec(kernels, bnd.method, bool(bnd.barrier), bnd.tau is not None,
                 bnd.c_a is not None, bnd.parabola), {"segs": data, "opts": opts}


def sliding_mask(bnd: Boundary, n: int) -> np.ndarray:
    m = np.zeros(n, bool)
    for s in bnd.segments:
        m[s.sliding] = True
    return m


@partial(jax.jit, static_argnums=0)
def _snap_points(K, arr, p):
    t = _locate(K, arr, p) if K.kind == "param" else jnp.zeros(p.shape[0], p.dtype)
    return _project(K, arr, p, t)[0]


def snap(bnd: Boundary, points) -> np.ndarray:
    """Points with every segment node moved to the nearest point of its curve
    (corners included); a copy."""
    x = jnp.asarray(points)
    out = np.array(points, dtype=np.float64)
    for s in bnd.segments:
        out[s.nodes] = np.asarray(_snap_points(s.curve.kernel(), s.curve.arrays(),
                                               x[jnp.asarray(s.nodes)]))
    return out


def distance(bnd: Boundary, points) -> np.ndarray:
    """Per segment node, |p - nearest point of its curve| (max over segments: use .max())."""
    x = np.asarray(points)
    return np.concatenate([np.hypot(*(snap(Boundary([s]), x)[s.nodes] - x[s.nodes]).T)
                           for s in bnd.segments])


def init_state(bspec: BSpec, bdata, x):
    """Per segment: curve parameters of all its nodes (parametric curves) and
    Lagrange multipliers of its sliding nodes (NaN: estimate at first use)."""
    st = []
    for (K, closed), d in zip(bspec.kernels, bdata["segs"]):
        p = x[d["all"]]
        t = _locate(K, d["curve"], p) if K.kind == "param" else jnp.zeros(p.shape[0], x.dtype)
        st.append({"t": t, "lam": jnp.full(d["ids"].shape[0], jnp.nan, x.dtype)})
    return st


def _control_metric_c(x, prob, spec, c):
    """Nodal metric I + c^2 grad f grad f^T of the 2D functional's control (n, 2, 2)."""
    from .functionals.metric import control_metric
    n, dd = x.shape
    if not spec.has_control:
        return jnp.broadcast_to(jnp.eye(dd, dtype=x.dtype), (n, dd, dd))
    from .assemble import control_at_nodes
    f = control_at_nodes(x, prob, spec)
    c = jnp.broadcast_to(c, (f.shape[1],))
    return control_metric(x, f, c, prob.deriv_nodes, prob.deriv_owners, n, scale=spec.scale)


class Plan(NamedTuple):
    move: Callable      # (x_trial, factor) -> (x with boundary rows set, new state)
    unit: Any           # (n, d) boundary step at factor 1 (zero elsewhere), for convergence


def plan(bspec: BSpec, bdata, state, x, R, B, delta, prob, spec, t0):
    """The boundary step of one iteration: what each sliding node does for a
    step factor (the block-Jacobi tau after halvings)."""
    method = bspec.method
    opts = bdata["opts"]
    gbar1 = None
    if method == "oned":
        c = opts["c"] if bspec.own_c else prob.c
        gbar1 = _control_metric_c(x, prob, spec, c)
    segfns = []
    unit = jnp.zeros_like(x)
    for (K, closed), d, st in zip(bspec.kernels, bdata["segs"], state):
        arr, ids = d["curve"], d["ids"]
        p = x[ids]
        tall = st["t"]
        t = tall[d["pos"]]
        fn = _segment_plan(method, K, closed, arr, d, tall, t, st["lam"], p, x, R[ids],
                           B[ids], delta[ids], gbar1, opts, bspec, t0)
        p1 = fn(t0 if (method == "oned" and bspec.own_tau) else jnp.asarray(1.0, x.dtype))[0]
        unit = unit.at[ids].set(p1 - p)
        segfns.append(fn)

    def move(xt, fac):
        # barrier=False: the boundary takes its full step whatever the halving
        fac = fac if bspec.barrier else t0
        new_state = []
        for fn, d, st in zip(segfns, bdata["segs"], state):
            pts, t_new, lam_new = fn(fac)
            xt = xt.at[d["ids"]].set(pts)
            new_state.append({"t": st["t"].at[d["pos"]].set(t_new), "lam": lam_new})
        return xt, new_state
    return Plan(move, unit)


def _segment_plan(method, K, closed, arr, d, tall, t, lam, p, x, R, B, dlt, gbar1, opts,
                  bspec, t0):
    """fac -> (new points, new parameters, new multipliers) for one segment."""
    m = p.shape[0]
    if method == "project":
        def fn(fac):
            q, tn = _project(K, arr, p + fac * dlt, t)
            return q, tn, lam
        return fn

    if method in ("parametric", "oned"):
        chart = _chart(K, arr, p, t)
        zero = jnp.zeros(m, x.dtype)
        if method == "parametric":
            # (A.5): R_t = R . x_t, R_tt = x_t^T (dR/dx) x_t + R . x_tt
            _, cp, cpp = _d2(chart, zero)
            Rt = jnp.sum(R * cp, 1)
            Bc = jnp.einsum("mij,mj->mi", B, cp)
            ctbc = jnp.sum(cp * Bc, 1)
            Rtt = ctbc + jnp.sum(R * cpp, 1)
            Rtt = jnp.where(Rtt > 0, Rtt, jnp.where(ctbc > 0, ctbc, 1.0))
            step = -Rt / Rtt
            scale = None
        else:
            # (2.9) on the curve: sum over boundary edges of 1/sqrt(e^T gbar e),
            # gbar frozen at the nodes (mean of the two ends)
            pa, pb = x[d["prev"]], x[d["next"]]
            Ma = 0.5 * (gbar1[d["prev"]] + gbar1[d["ids"]])
            Mb = 0.5 * (gbar1[d["ids"]] + gbar1[d["next"]])

            def e1d(s):
                q = chart(s)
                ea, eb = q - pa, pb - q
                la = jnp.einsum("mi,mij,mj->m", ea, Ma, ea)
                lb = jnp.einsum("mi,mij,mj->m", eb, Mb, eb)
                return 1.0 / jnp.sqrt(la) + 1.0 / jnp.sqrt(lb)
            _, g1, g2 = _d2(e1d, zero)
            cp = _d1(chart, zero)[1]
            h2 = jnp.sum((pb - pa) ** 2, 1)
            fallback = 4.0 / jnp.maximum(h2, 1e-300) ** 1.5 * jnp.sum(cp * cp, 1)
            step = -g1 / jnp.where(g2 > 0, g2, fallback)
            scale = opts["tau"] if bspec.own_tau else None

        def fn(fac):
            # own tau (oned): the boundary step is tau_1d times the halving ratio
            f = fac if scale is None else scale * fac / t0
            q = chart(f * step)
            tn = _wrap(K, arr, t + f * step) if K.kind == "param" else t
            return q, tn, lam
        return fn

    if method == "constrained":
        # the constraint G near each node
        if K.kind == "implicit":
            Gfn = None
            put = lambda q: (_implicit_proj(K, arr, q), t)  # noqa: E731
            Kc = K
        elif K.kind == "explicit":
            mode = _explicit_mode(K, p)

            def Gfn(q):
                if K.g is None:
                    return q[:, 0] - K.gt(q[:, 1])
                if K.gt is None:
                    return q[:, 1] - K.g(q[:, 0])
                return jnp.where(mode, q[:, 1] - K.g(q[:, 0]), q[:, 0] - K.gt(q[:, 1]))
            put = lambda q: (_explicit_put(K, q, mode), t)  # noqa: E731
            Kc = K
        else:
            # the parabola t(u) through (u, t) at nodes i-1, i, i+1, u = x or y
            # by the local direction; G = v - v(t(u)); put back: x(t(u~))
            pos = d["pos"]
            n_all = tall.shape[0]
            if closed:
                ip, inx = jnp.mod(pos - 1, n_all), jnp.mod(pos + 1, n_all)
            else:
                ip, inx = pos - 1, pos + 1
            tp, tn_ = tall[ip], tall[inx]
            if K.periodic:
                per = arr["t_hi"] - arr["t_lo"]
                tp = tp - per * jnp.round((tp - t) / per)
                tn_ = tn_ - per * jnp.round((tn_ - t) / per)
            pa, pb = x[d["prev"]], x[d["next"]]
            if bspec.parabola == "nodes":
                # the book: the parabola through (u, t) at the nodes i-1, i, i+1
                use_x = jnp.abs(pb[:, 0] - pa[:, 0]) >= jnp.abs(pb[:, 1] - pa[:, 1])
            else:
                _, cp1, cpp1 = _d2(lambda u: K.point(arr, u), t)
                use_x = jnp.abs(cp1[:, 0]) >= jnp.abs(cp1[:, 1])
            ua = jnp.where(use_x, pa[:, 0], pa[:, 1])
            ub = jnp.where(use_x, pb[:, 0], pb[:, 1])
            u0 = jnp.where(use_x, p[:, 0], p[:, 1])

            def tpar(u):
                if bspec.parabola != "nodes":
                    # osculating parabola of the inverse t(u) at the node (exact
                    # t' = 1/u_t, t'' = -u_tt/u_t^3 by autodiff of the curve)
                    ut = jnp.where(use_x, cp1[:, 0], cp1[:, 1])
                    utt = jnp.where(use_x, cpp1[:, 0], cpp1[:, 1])
                    du = u - u0
                    return t + du / ut - utt * du * du / (2 * ut ** 3)
                la = (u - u0) * (u - ub) / ((ua - u0) * (ua - ub))
                l0 = (u - ua) * (u - ub) / ((u0 - ua) * (u0 - ub))
                lb = (u - ua) * (u - u0) / ((ub - ua) * (ub - u0))
                return tp * la + t * l0 + tn_ * lb

            def Gfn(q):
                u = jnp.where(use_x, q[:, 0], q[:, 1])
                v = jnp.where(use_x, q[:, 1], q[:, 0])
                c = K.point(arr, _wrap(K, arr, tpar(u)))
                return v - jnp.where(use_x, c[:, 1], c[:, 0])

            def put(q):
                u = jnp.where(use_x, q[:, 0], q[:, 1])
                tt = _wrap(K, arr, tpar(u))
                return K.point(arr, tt), tt
            Kc = K
        g, a, Hg = _grad_G(Kc, arr, p, Gfn)
        a2 = jnp.sum(a * a, 1)
        a2 = jnp.where(a2 > 0, a2, 1.0)
        lam0 = jnp.where(jnp.isnan(lam), -jnp.sum(a * R, 1) / a2, lam)
        Hl = B + lam0[:, None, None] * Hg                      # dR/dx of (A.2)
        # (A.3) with tau = 1, in tangent/normal form: a . D = -G,
        # T^T (H D + R') = 0, a^T (H D) + |a|^2 dlam = -a^T R'
        T = jnp.stack([-a[:, 1], a[:, 0]], 1) / jnp.sqrt(a2)[:, None]
        Dn = -(g / a2)[:, None] * a
        HT = jnp.einsum("mij,mj->mi", Hl, T)
        tht = jnp.sum(T * HT, 1)
        tbt = jnp.sum(T * jnp.einsum("mij,mj->mi", B, T), 1)
        tht = jnp.where(tht > 0, tht, jnp.where(tbt > 0, tbt, 1.0))
        Rl = R + lam0[:, None] * a
        s = -(jnp.sum(T * Rl, 1) + jnp.sum(T * jnp.einsum("mij,mj->mi", Hl, Dn), 1)) / tht
        D = Dn + s[:, None] * T
        dlam = -(jnp.sum(a * Rl, 1) + jnp.sum(a * jnp.einsum("mij,mj->mi", Hl, D), 1)) / a2

        def fn(fac):
            q, tn = put(p + fac * D)
            return q, tn, lam0 + fac * dlam
        return fn
    raise UnknownMethodError(f"unknown boundary method {method!r}")


# ---------------------------------------------------------------------------
# preparation for the solver
# ---------------------------------------------------------------------------

def prepare(boundary, mesh, functional):
    """For the block-Jacobi driver: (mesh to build, problem, spec, (bspec, bdata)),
    the last None for ``None``/``"fixed"``.  Boundary nodes are snapped onto their curves; the
    sliding nodes become movable; corner triangles made of boundary nodes only
    that are not convex at the start (a corner angle >= pi) are dropped, as the
    book drops the terms that depend on no movable node (end of 4.5)."""
    from . import assemble as asm
    from .cells import simplex_jacobians
    if boundary is None or (isinstance(boundary, str) and boundary == "fixed"):
        return (mesh, *asm.build(mesh, functional), None)
    bnd = resolve(boundary, mesh)
    if bnd.method == "fixed":
        return (mesh, *asm.build(mesh, functional), None)
    if mesh.dim != 2:
        raise GridError("boundary redistribution is implemented for 2D meshes")
    seen = np.zeros(mesh.n_nodes, int)
    for k, s in enumerate(bnd.segments):
        if s.nodes.max() >= mesh.n_nodes:
            raise ShapeError(f"segment {k} references node {int(s.nodes.max())}, but the "
                             f"mesh has nodes 0..{mesh.n_nodes - 1}")
        seen[s.sliding] += 1
    if (seen > 1).any():
        raise BoundaryError(f"node {int(np.flatnonzero(seen > 1)[0])} slides on two segments")
    slide = sliding_mask(bnd, mesh.n_nodes)
    onb = np.zeros(mesh.n_nodes, bool)
    onb[mesh.boundary_nodes()] = True
    if (slide & ~onb).any():
        raise BoundaryError(f"segment node {int(np.flatnonzero(slide & ~onb)[0])} is not "
                            "a boundary node of the mesh")
    pts = snap(bnd, mesh.points)
    work = mesh.with_points(pts).with_fixed(mesh.fixed & ~slide)
    prob, spec = asm.build(work, functional)
    J = np.asarray(simplex_jacobians(jnp.asarray(pts), prob.nodes))
    allb = onb[np.asarray(prob.nodes)].all(axis=1)
    drop = allb & (J <= 0)
    if drop.any():
        keep = ~drop
        prob = prob._replace(
            nodes=prob.nodes[keep], weight=prob.weight[keep],
            cinv=None if prob.cinv is None else prob.cinv[keep],
            metric_nodes=prob.metric_nodes[keep], active_idx=prob.active_idx[keep])
    bspec, bdata = compile_boundary(bnd, work)
    return work, prob, spec, (bspec, bdata)


def modulus(mesh) -> float:
    """Mean cell aspect ratio (i* - 1)/(j* - 1)-scaled: the conformal modulus
    m = (mean width / mean height) (i* - 1)/(j* - 1) of a structured quad grid."""
    g = mesh.grid()
    w = np.hypot(*np.diff(g, axis=0).transpose(2, 0, 1)).mean()
    h = np.hypot(*np.diff(g, axis=1).transpose(2, 0, 1)).mean()
    I, J = mesh.shape
    return float(w / h * (I - 1) / (J - 1))
