"""Boundary curves of the redistribution methods (the book's Appendix).

The curves a boundary :class:`~gridjax.boundary.Segment` slides on:
:class:`Line`, :class:`Implicit` (G(x, y) = 0), :class:`Explicit` (y = g(x)
and/or x = g~(y), the Appendix's two explicit forms), :class:`Parametric`
((x(t), y(t))), :class:`Spline` (tabulated points, a clamped, natural or
periodic cubic spline in chord length, evaluated in JAX), :class:`Circle`.

Each curve hands the jitted block-Jacobi chunk a *kernel* -- a small hashable
dataclass, the static part compiled once per kind of curve -- and its arrays
apart (:meth:`Curve.kernel`, :meth:`Curve.arrays`); what is done with them per
node (projection, parameter search, local charts) is in
:mod:`gridjax.boundary.projection`.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import jax.numpy as jnp
import numpy as np

from ..errors import (BoundaryError, GridError, NonFiniteError, ShapeError, choice_arg, flag_arg,
                      real_arg, real_array)

__all__ = ["Curve", "Line", "Circle", "Implicit", "Explicit", "Parametric", "Spline"]


# ---------------------------------------------------------------------------
# curve kernels: hashable static part (compiled once per kind), arrays apart
# ---------------------------------------------------------------------------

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

def _point(v, what):
    """A finite 2D point as a float array, or a BoundaryError naming ``what``."""
    try:
        a = np.asarray(v)
    except (TypeError, ValueError):
        a = np.zeros(0)
    if a.dtype.kind not in "iuf":         # strings, complex, objects: not coordinates
        raise BoundaryError(f"{what} must be a point (x, y) of real numbers, got {v!r}")
    a = a.astype(np.float64)
    if a.shape != (2,) or not np.isfinite(a).all():
        raise BoundaryError(f"{what} must be a finite point (x, y), got {v!r}")
    return a


def _number(v, what):
    try:
        return float(real_arg(what, v, error=BoundaryError))
    except NonFiniteError:
        raise BoundaryError(f"{what} must be finite, got {v!r}") from None


def _callable(f, what):
    if not callable(f):
        raise BoundaryError(f"{what} must be a JAX function, got {type(f).__name__}")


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

    def __post_init__(self):
        self.arrays()         # checked when made, not when a solver first uses it

    def kernel(self):
        return _LineK()

    def arrays(self):
        a, b = _point(self.a, "Line point a"), _point(self.b, "Line point b")
        if not np.hypot(*(b - a)) > 0:
            raise BoundaryError(f"Line needs two distinct points, got {a} and {b}")
        return {"a": jnp.asarray(a), "b": jnp.asarray(b),
                "t_lo": jnp.asarray(-1e3), "t_hi": jnp.asarray(1e3)}


@dataclass(frozen=True, eq=False)
class Circle(Curve):
    """Circle (or arc) of centre c and radius r, x(t) = c + r (cos t, sin t)."""
    center: Any
    radius: float

    def __post_init__(self):
        self.arrays()

    def kernel(self):
        return _CircleK(periodic=True)

    def arrays(self):
        r = _number(self.radius, "Circle radius")
        if not r > 0:
            raise BoundaryError(f"Circle radius must be positive, got {self.radius}")
        return {"c": jnp.asarray(_point(self.center, "Circle center")),
                "r": jnp.asarray(r),
                "t_lo": jnp.asarray(-np.pi), "t_hi": jnp.asarray(np.pi)}


@dataclass(frozen=True, eq=False)
class Implicit(Curve):
    """The curve G(x, y) = 0 of a JAX function G (vectorised over arrays x, y)."""
    G: Callable

    def __post_init__(self):
        _callable(self.G, "Implicit G")

    def kernel(self):
        return _ImplicitK(self.G)


@dataclass(frozen=True, eq=False)
class Explicit(Curve):
    """y = g(x) and/or x = gt(y) (JAX functions).  With both, each node uses the
    form suited to the local direction of the boundary (the Appendix): y = g(x)
    where |g'(x)| <= 1 (nearly parallel to the x axis), else x = gt(y)."""
    g: Callable | None = None
    gt: Callable | None = None

    def __post_init__(self):
        for name in ("g", "gt"):
            if getattr(self, name) is not None:
                _callable(getattr(self, name), f"Explicit {name}")
        self.kernel()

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

    def __post_init__(self):
        _callable(self.fn, "Parametric fn")
        flag_arg("Parametric periodic", self.periodic)
        t0, t1 = _number(self.t0, "Parametric t0"), _number(self.t1, "Parametric t1")
        if not t1 > t0:
            raise BoundaryError(f"Parametric needs t0 < t1, got t0={t0}, t1={t1}")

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
    usual tridiagonal system (:func:`spline_arrays`, JAX: differentiable in the
    points); evaluation is JAX.
    """
    points: Any
    bc: str = "clamped"
    d0: Any = None
    d1: Any = None
    _arr: dict = field(init=False, repr=False, default=None)

    def __post_init__(self):
        p = real_array("Spline points", self.points)
        if p.ndim != 2 or p.shape[1] != 2:
            raise ShapeError(f"Spline points must have shape (k, 2), got {p.shape}")
        if not np.isfinite(p).all():
            raise BoundaryError(f"Spline point {int(np.flatnonzero(~np.isfinite(p).all(1))[0])}"
                                " is not finite")
        choice_arg("Spline bc", self.bc, ("clamped", "natural", "periodic"), error=GridError)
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
        d0, d1 = (None if d is None else _point(d, f"Spline end derivative {k}")
                  for k, d in (("d0", self.d0), ("d1", self.d1)))
        object.__setattr__(self, "_arr", spline_arrays(jnp.asarray(p), self.bc, d0, d1))

    def kernel(self):
        return _SplineK(periodic=self.bc == "periodic")

    def arrays(self):
        return dict(self._arr)


def _end_tangent(p, t, which):
    """Unit-speed end tangent from the parabola through three end points."""
    if which == 0:
        (a, b, c), (ta, tb, tc) = p[:3], t[:3]
        d = (b - a) / (tb - ta) * (1 + (tb - ta) / (tc - ta)) - (c - a) / (tc - ta) * \
            (tb - ta) / (tc - tb)
    else:
        (a, b, c), (ta, tb, tc) = p[-3:], t[-3:]
        d = (c - b) / (tc - tb) * (1 + (tc - tb) / (tc - ta)) - (c - a) / (tc - ta) * \
            (tc - tb) / (tb - ta)
    return d / jnp.sqrt(jnp.sum(d * d))


def spline_arrays(p, bc, d0=None, d1=None):
    """Knots (chord length), points and moments M_k of the cubic spline through
    ``p`` (K+1, 2) (closed: the first point repeated last), in JAX -- so the
    curve is differentiable in its points.  The moments solve the usual
    tridiagonal system (periodic: cyclic), assembled without a loop."""
    seg = jnp.sqrt(jnp.sum(jnp.diff(p, axis=0) ** 2, axis=1))
    t = jnp.concatenate([jnp.zeros(1, p.dtype), jnp.cumsum(seg)])
    K = p.shape[0] - 1
    h = jnp.diff(t)
    slope = jnp.diff(p, axis=0) / h[:, None]                     # (K, 2)
    k = np.arange(1, K)
    A = jnp.zeros((K + 1, K + 1), p.dtype)
    A = A.at[k, k - 1].set(h[:-1]).at[k, k].set(2 * (h[:-1] + h[1:])).at[k, k + 1].set(h[1:])
    rhs = jnp.zeros((K + 1, 2), p.dtype).at[1:K].set(6 * (slope[1:] - slope[:-1]))
    if bc == "natural":
        A = A.at[0, 0].set(1.0).at[K, K].set(1.0)
    elif bc == "clamped":
        d0 = _end_tangent(p, t, 0) if d0 is None else jnp.asarray(d0, p.dtype)
        d1 = _end_tangent(p, t, 1) if d1 is None else jnp.asarray(d1, p.dtype)
        A = A.at[0, 0].set(2 * h[0]).at[0, 1].set(h[0])
        A = A.at[K, K - 1].set(h[K - 1]).at[K, K].set(2 * h[K - 1])
        rhs = rhs.at[0].set(6 * (slope[0] - d0)).at[K].set(6 * (d1 - slope[K - 1]))
    else:
        A = A.at[0, K - 1].set(h[K - 1]).at[0, 0].set(2 * (h[K - 1] + h[0])).at[0, 1].set(h[0])
        A = A.at[K, 0].set(1.0).at[K, K].set(-1.0)
        rhs = rhs.at[0].set(6 * (slope[0] - slope[K - 1]))
    M = jnp.linalg.solve(A, rhs)
    return {"knots": t, "y": p, "M": M, "t_lo": jnp.zeros((), p.dtype), "t_hi": t[-1]}
