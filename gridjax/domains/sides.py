"""The four sides of a domain: tabulated and analytic curves.

A domain (:class:`~gridjax.domains.Domain`) is bounded by four sides, the images
of the four sides of the parametric square 0 <= xi, eta <= 1, named
:data:`SIDES` = (bottom, right, top, left):

    bottom(t) = x(t, 0),   right(t) = x(1, t),   top(t) = x(t, 1),   left(t) = x(0, t).

Sides are :class:`Polyline` (tabulated contours, parametrised by normalised arc
length with linear interpolation) or :class:`Curve` (analytic curves, in their own
parameter, with an arc-length table for redistributing nodes).

Both give their curvature |K| on their table (:meth:`Polyline.curvature`,
:meth:`Curve.curvature`) and the lifted arc length int sqrt(1 + c^2 K^2) ds
(:meth:`Polyline.lifted_fractions`), with which
:func:`~gridjax.domains.boundary_nodes` places nodes by curvature
(``spacing=("curvature", c)``, book 6.3).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..errors import BoundaryError, NonFiniteError, ShapeError, count_arg, real_array
from ..mesh import MAX_NODES

__all__ = ["SIDES", "Polyline", "Curve"]

SIDES = ("bottom", "right", "top", "left")


# ---------------------------------------------------------------------------
# sides
# ---------------------------------------------------------------------------

def _as_xy(points, what: str) -> np.ndarray:
    arr = np.asarray(points)
    if arr.dtype == object or not (np.issubdtype(arr.dtype, np.floating)
                                   or np.issubdtype(arr.dtype, np.integer)):
        raise ShapeError(f"{what} must be real numbers, got dtype {arr.dtype}")
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ShapeError(f"{what} must have shape (n, 2), got {arr.shape}")
    arr = np.array(arr, dtype=np.float64)
    bad = ~np.isfinite(arr).all(axis=1)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise NonFiniteError(f"{what}: point {k} is not finite: {arr[k].tolist()}"
                             + (f" ({int(bad.sum())} such points)" if bad.sum() > 1 else ""))
    return arr


def _menger(p: np.ndarray) -> np.ndarray:
    """|K| at the points p (k, 2) of a polyline: the curvature of the circle through
    each point and its two neighbours, 2 |a x b| / (|a| |b| |a + b|) with
    a = p_k - p_{k-1}, b = p_{k+1} - p_k (exact on a circle, O(h^2) on a smooth
    curve sampled at smoothly varying steps).  It is capped at 2 / max(|a|, |b|):
    a circumradius is at least half the longest chord, so the cap changes only
    the round-off of a near reversal (a + b ~ 0); coincident points give 0.  The
    end points take their neighbour's value (the circle through the first or
    last three points); a two-point side is straight (K = 0)."""
    K = np.zeros(len(p))
    if len(p) < 3:
        return K
    a, b = p[1:-1] - p[:-2], p[2:] - p[1:-1]
    la, lb, lab = np.hypot(*a.T), np.hypot(*b.T), np.hypot(*(a + b).T)
    cross = np.abs(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])
    den, longest = la * lb * lab, np.maximum(la, lb)
    k = np.divide(2.0 * cross, den, out=np.zeros_like(den), where=den > 0)
    cap = np.divide(2.0, longest, out=np.zeros_like(den), where=longest > 0)
    K[1:-1] = np.minimum(k, cap)
    K[0], K[-1] = K[1], K[-2]
    return K


def _lifted_fractions(s: np.ndarray, K: np.ndarray, c: float) -> np.ndarray:
    """Normalised lifted arc length L = int sqrt(1 + c^2 K^2) ds / total at table
    points of arc-length fractions ``s`` (from 0 to 1) with curvature ``K`` there
    (the trapezoidal rule per table interval; with c = 0 it is ``s`` to
    round-off)."""
    w = np.sqrt(1.0 + (c * K) ** 2)
    L = np.concatenate([[0.0], np.cumsum(np.diff(s) * 0.5 * (w[:-1] + w[1:]))])
    L /= L[-1]
    L[-1] = 1.0
    return L


def _drop_repeats(pts: np.ndarray, tol: float):
    """Drop points equal (within ``tol``) to their predecessor; returns (points, kept ids)."""
    keep = np.ones(len(pts), bool)
    keep[1:] = np.hypot(*np.diff(pts, axis=0).T) > tol
    return pts[keep], np.flatnonzero(keep)


@dataclass(frozen=True, eq=False)
class Polyline:
    """A tabulated side: vertices (k, 2), parametrised by normalised arc length.

    ``p(t)`` interpolates linearly between the vertices at arc-length fraction t
    (vectorised, any shape of t; ``p(0)`` and ``p(1)`` are the end vertices
    exactly).  :meth:`native` parametrises by vertex index instead: the files'
    points are tabulated at equal steps of the published parameter, so
    ``native(u)`` is the published side.  Consecutive repeated vertices are dropped.
    """

    points: np.ndarray
    knots: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        pts = _as_xy(self.points, "polyline")
        scale = float(np.ptp(pts, axis=0).max()) if len(pts) else 0.0
        pts, _ = _drop_repeats(pts, 1e-14 * max(scale, 1e-300))
        if len(pts) < 2:
            raise BoundaryError(f"a side needs two distinct points, got {len(pts)}")
        seg = np.hypot(*np.diff(pts, axis=0).T)
        s = np.concatenate([[0.0], np.cumsum(seg)])
        knots = s / s[-1]
        knots[-1] = 1.0
        for a in (pts, knots):
            a.setflags(write=False)
        object.__setattr__(self, "points", pts)
        object.__setattr__(self, "knots", knots)

    @property
    def length(self) -> float:
        return float(np.hypot(*np.diff(self.points, axis=0).T).sum())

    def __call__(self, t) -> np.ndarray:
        t = real_array("t", t)
        return np.stack([np.interp(t, self.knots, self.points[:, 0]),
                         np.interp(t, self.knots, self.points[:, 1])], axis=-1)

    at_arclength = __call__

    def native(self, u) -> np.ndarray:
        """The side at vertex-index parameter u: vertex k at u = k / (k* - 1)."""
        k = len(self.points) - 1
        q = np.clip(real_array("u", u, finite=True), 0.0, 1.0) * k
        r = np.rint(q)
        q = np.where(np.abs(q - r) < 1e-9, r, q)      # vertices exactly
        j = np.minimum(np.floor(q).astype(np.int64), k - 1)
        w = (q - j)[..., None]
        return (1.0 - w) * self.points[j] + w * self.points[j + 1]

    def reversed(self) -> "Polyline":
        return Polyline(self.points[::-1])

    def vertices(self) -> np.ndarray:
        return self.points

    def curvature(self) -> np.ndarray:
        """|K| at the vertices (at arc-length fractions :attr:`knots`): the
        curvature of the circle through each vertex and its neighbours (the
        polyline taken as samples of a smooth curve; a straight two-point side
        has K = 0)."""
        return _menger(self.points)

    def lifted_fractions(self, c: float):
        """``(s, L)``: the arc-length fractions of the table points and the
        normalised lifted arc length int sqrt(1 + c^2 K^2) ds there (K of
        :meth:`curvature`, trapezoidal rule); ``np.interp(l, L, s)`` is the
        arc-length fraction of lifted fraction l.  ``c``: a length (the
        domain's units), c >= 0."""
        return self.knots, _lifted_fractions(self.knots, self.curvature(), c)


@dataclass(frozen=True, eq=False)
class Curve:
    """An analytic side ``func(t)``, t in [0, 1] -> (..., 2).

    ``c(t)`` is ``func(t)`` (the curve's own parameter); :meth:`at_arclength`
    evaluates it at normalised arc length s, by inverting a table of chord
    lengths on ``samples`` equally spaced parameter values (error O(h^2); the
    nodes always lie exactly on the curve).
    """

    func: Callable
    samples: int = 4097
    _t: np.ndarray = field(init=False, repr=False)
    _s: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        if not callable(self.func):
            raise ShapeError(f"a Curve side needs a callable func(t) -> (n, 2), got "
                             f"{type(self.func).__name__}")
        t = np.linspace(0.0, 1.0, count_arg("Curve samples", self.samples, least=3,
                                            error=ShapeError, most=10 ** 8))
        x = np.asarray(self.func(t), dtype=np.float64)
        if x.shape != (t.size, 2):
            raise ShapeError(f"a side must map t of shape (n,) to (n, 2), got {x.shape}")
        bad = ~np.isfinite(x).all(axis=1)
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise NonFiniteError(f"side is not finite at t = {t[k]:.6g}: {x[k].tolist()}")
        seg = np.hypot(*np.diff(x, axis=0).T)
        total = seg.sum()
        if not total > 0:
            raise BoundaryError("a side has zero length")
        s = np.concatenate([[0.0], np.cumsum(seg)]) / total
        s[-1] = 1.0
        for a in (t, s):
            a.setflags(write=False)
        object.__setattr__(self, "_t", t)
        object.__setattr__(self, "_s", s)
        object.__setattr__(self, "_length", float(total))

    @property
    def length(self) -> float:
        return self._length

    def __call__(self, t) -> np.ndarray:
        t = real_array("t", t)
        return np.asarray(self.func(t), dtype=np.float64)

    native = __call__

    def at_arclength(self, s) -> np.ndarray:
        s = real_array("s", s)
        return self(np.interp(s, self._s, self._t))

    def vertices(self, n: int = 101) -> np.ndarray:
        return self(np.linspace(0.0, 1.0, count_arg("n", n, most=MAX_NODES)))

    def curvature(self) -> np.ndarray:
        """|K| = |x' y'' - y' x''| / |x'|^3 on the arc-length table's parameters
        (``samples`` equally spaced t), the derivatives of ``func`` by
        second-order differences on that table (one-sided at the ends; the
        callable has no derivatives of its own), error O(h^2) with
        h = 1 / (samples - 1).  Where the parametrisation is stationary
        (|x'| < 1e-8 max |x'|, e.g. t -> (t^3, t^2) at 0) the circle through
        neighbouring samples is used instead."""
        x = self(self._t)
        d1 = np.gradient(x, self._t, axis=0, edge_order=2)
        d2 = np.gradient(d1, self._t, axis=0, edge_order=2)
        speed = np.hypot(*d1.T)
        cross = np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0])
        ok = speed > 1e-8 * speed.max()
        K = np.divide(cross, speed ** 3, out=np.zeros_like(speed), where=ok)
        return K if ok.all() else np.where(ok, K, _menger(x))

    def lifted_fractions(self, c: float):
        """``(s, L)`` on the arc-length table, as :meth:`Polyline.lifted_fractions`."""
        return self._s, _lifted_fractions(self._s, self.curvature(), c)


def _as_side(side):
    if isinstance(side, (Polyline, Curve)):
        return side
    if callable(side):
        return Curve(side)
    return Polyline(side)


def _segment(a, b):
    """The straight side a -> b as a :class:`Polyline`."""
    return Polyline(np.array([a, b], dtype=np.float64))
