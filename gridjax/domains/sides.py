"""The four sides of a domain: tabulated and analytic curves.

A domain (:class:`~gridjax.domains.Domain`) is bounded by four sides, the images
of the four sides of the parametric square 0 <= xi, eta <= 1, named
:data:`SIDES` = (bottom, right, top, left):

    bottom(t) = x(t, 0),   right(t) = x(1, t),   top(t) = x(t, 1),   left(t) = x(0, t).

Sides are :class:`Polyline` (tabulated contours, parametrised by normalised arc
length with linear interpolation) or :class:`Curve` (analytic curves, in their own
parameter, with an arc-length table for redistributing nodes).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..errors import BoundaryError, NonFiniteError, ShapeError, count_arg, real_array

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
        q = np.clip(real_array("u", u), 0.0, 1.0) * k
        r = np.rint(q)
        q = np.where(np.abs(q - r) < 1e-9, r, q)      # vertices exactly
        j = np.minimum(np.floor(q).astype(np.int64), k - 1)
        w = (q - j)[..., None]
        return (1.0 - w) * self.points[j] + w * self.points[j + 1]

    def reversed(self) -> "Polyline":
        return Polyline(self.points[::-1])

    def vertices(self) -> np.ndarray:
        return self.points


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
        return self(np.linspace(0.0, 1.0, n))


def _as_side(side):
    if isinstance(side, (Polyline, Curve)):
        return side
    if callable(side):
        return Curve(side)
    return Polyline(side)


def _segment(a, b):
    """The straight side a -> b as a :class:`Polyline`."""
    return Polyline(np.array([a, b], dtype=np.float64))
