"""Domains: four-sided boundaries, transfinite interpolation, named test regions.

A :class:`Domain` is a region of the plane bounded by four sides, the images of
the four sides of the parametric square 0 <= xi, eta <= 1:

    bottom(t) = x(t, 0),   right(t) = x(1, t),   top(t) = x(t, 1),   left(t) = x(0, t),

so bottom runs corner00 -> corner10, right corner10 -> corner11, top
corner01 -> corner11 and left corner00 -> corner01, and the boundary traversed
bottom, right, reversed top, reversed left is counter-clockwise.  This is the
orientation of :meth:`gridjax.QuadMesh.structured` (i along the bottom, j along
the left side), so a grid that does not fold has positive corner Jacobians.

Sides are :class:`Polyline` (tabulated contours, parametrised by normalised arc
length with linear interpolation) or :class:`Curve` (analytic curves, in their own
parameter, with an arc-length table for redistributing nodes).

:func:`tfi` builds the algebraic starting grid by transfinite interpolation (the
bilinearly blended Coons patch), with the boundary nodes at equal arc-length
steps on every side, at given arc-length fractions, or at equal steps of each
side's own parameter (``spacing="native"``; the default of the Roache regions,
whose files tabulate every side at equal steps of its published parameter).  TFI is *not* in the book; it is the standard
algebraic method (Gordon and Hall 1973; Knupp and Steinberg, *Fundamentals of
Grid Generation*, 1993), used here only to make the initial grid, which may fold
on the harder regions (swan3, tie, ...) -- which is what the book's barrier
methods are for.

Named domains (:func:`names`, :func:`get`, :func:`structured`):

* ``square``: the unit square;
* ``prokopov``: the image of the unit square under Prokopov's harmonic map of
  section 4.1 of the book, x = (xi^2 - eta^2)/2 - 2 xi/3, y = xi eta + xi/2 - eta/3,
  whose Jacobian (xi - 2/3)(xi - 1/3) + (eta + 1/2) eta is negative on eta = 0,
  1/3 < xi < 2/3 (Fig. 4.1): a harmonic map of the square that folds;
* ``step``: a backward-facing step channel (L-shaped);
* ``quarter_annulus``: radii 1 and 2;
* the Roache--Steinberg / Knupp--Steinberg test regions, from the UNAMalla
  contour files shipped in ``gridjax/data/regions/roache`` (MIT licence):
  ``swan``, ``swan3`` (the swan with top y = 1 - 3x + 3x^2), ``horseshoe``,
  ``tie``, ``horn``, ``chevron``, ``dome``, ``plow``, ``shell``, ``annulus``,
  ``airfoil``.

Real water-body outlines (``gridjax/data/regions/water_bodies``, the kind of
domain of the book's chapter 13) load with :func:`water_body`; they have no
marked corners, and :func:`from_contour` picks four.
"""
from __future__ import annotations

import functools
import itertools
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Callable

import numpy as np

from .errors import BoundaryError, GridError, NonFiniteError, ShapeError, UnknownNameError
from .mesh import QuadMesh, _check_shape

__all__ = [
    "Domain", "Polyline", "Curve", "tfi", "coons", "boundary_nodes",
    "names", "get", "structured", "mapped", "from_contour", "contour",
    "water_body", "water_bodies", "roache_regions", "prokopov_map",
    "prokopov_jacobian", "corner_jacobians_grid", "UnknownNameError",
]

SIDES = ("bottom", "right", "top", "left")
_CORNER_TOL = 1e-9        # relative (to the domain's size) corner mismatch allowed
_CLOSE_RTOL = 1e-9        # relative gap allowed between a contour's first and last point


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
        t = np.asarray(t, dtype=np.float64)
        return np.stack([np.interp(t, self.knots, self.points[:, 0]),
                         np.interp(t, self.knots, self.points[:, 1])], axis=-1)

    at_arclength = __call__

    def native(self, u) -> np.ndarray:
        """The side at vertex-index parameter u: vertex k at u = k / (k* - 1)."""
        k = len(self.points) - 1
        q = np.clip(np.asarray(u, dtype=np.float64), 0.0, 1.0) * k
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
        t = np.linspace(0.0, 1.0, int(self.samples))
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
        t = np.asarray(t, dtype=np.float64)
        return np.asarray(self.func(t), dtype=np.float64)

    native = __call__

    def at_arclength(self, s) -> np.ndarray:
        s = np.asarray(s, dtype=np.float64)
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


# ---------------------------------------------------------------------------
# the domain
# ---------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class Domain:
    """A four-sided planar region, the image of the parametric unit square.

    bottom(t) = x(t, 0) runs corner00 -> corner10, right(t) = x(1, t) corner10 ->
    corner11, top(t) = x(t, 1) corner01 -> corner11, left(t) = x(0, t)
    corner00 -> corner01.  Sides may be given as callables (wrapped in
    :class:`Curve`) or (k, 2) point arrays (wrapped in :class:`Polyline`).

    mapping:     optional analytic map (xi, eta) -> (..., 2) of the unit square
                 whose boundary the sides are (e.g. Prokopov's map, book 4.1);
    description: one line on where the region comes from;
    spacing:     the default node distribution of :func:`tfi` for this domain,
                 ``"arc"`` (equal arc length) or ``"native"`` (the sides' own
                 parameter: vertex index of a tabulated side).
    """

    name: str
    bottom: Callable
    right: Callable
    top: Callable
    left: Callable
    mapping: Callable | None = None
    description: str = ""
    spacing: str = "arc"

    def __post_init__(self):
        for s in SIDES:
            object.__setattr__(self, s, _as_side(getattr(self, s)))
        if self.spacing not in ("arc", "native"):
            raise GridError(f"Domain.spacing must be 'arc' or 'native', got {self.spacing!r}")
        pts = np.concatenate([getattr(self, s).vertices() for s in SIDES])
        scale = float(np.ptp(pts, axis=0).max())
        if not scale > 0:
            raise BoundaryError(f"domain {self.name!r} is degenerate (all sides at one point)")
        tol = _CORNER_TOL * scale
        checks = [("corner00", "bottom", 0.0, "left", 0.0),
                  ("corner10", "bottom", 1.0, "right", 0.0),
                  ("corner01", "top", 0.0, "left", 1.0),
                  ("corner11", "top", 1.0, "right", 1.0)]
        for corner, a, ta, b, tb in checks:
            pa, pb = getattr(self, a)(ta), getattr(self, b)(tb)
            gap = float(np.hypot(*(pa - pb)))
            if gap > tol:
                raise BoundaryError(
                    f"domain {self.name!r}: sides do not meet at {corner}: "
                    f"{a}({ta:g}) = {pa.tolist()} but {b}({tb:g}) = {pb.tolist()} "
                    f"({gap:.3g} apart)")

    # -- geometry ------------------------------------------------------------
    @property
    def sides(self) -> tuple:
        """(bottom, right, top, left)."""
        return tuple(getattr(self, s) for s in SIDES)

    @property
    def corners(self) -> np.ndarray:
        """(4, 2): corner00, corner10, corner11, corner01 (counter-clockwise)."""
        return np.stack([self.bottom(0.0), self.bottom(1.0), self.top(1.0), self.top(0.0)])

    def boundary(self, n: int = 101) -> np.ndarray:
        """The closed boundary (first point repeated last), counter-clockwise:
        bottom, right, reversed top, reversed left.  Tabulated sides give their
        vertices, analytic sides ``n`` samples."""
        def v(side):
            return side.vertices() if isinstance(side, Polyline) else side.vertices(n)
        parts = [v(self.bottom), v(self.right)[1:], v(self.top)[::-1][1:],
                 v(self.left)[::-1][1:]]
        return np.concatenate(parts)

    def signed_area(self) -> float:
        """Area enclosed by :meth:`boundary` (positive when counter-clockwise)."""
        p = self.boundary(1001)[:-1]
        x, y = p[:, 0], p[:, 1]
        return 0.5 * float((x * np.roll(y, -1) - np.roll(x, -1) * y).sum())

    # -- grids ---------------------------------------------------------------
    def tfi(self, shape=(41, 41), spacing=None) -> QuadMesh:
        """:func:`tfi` of this domain."""
        return tfi(self, shape, spacing)

    def fold_count(self, shape=(41, 41), spacing=None) -> int:
        """Number of folded corner triangles (J_k <= 0) of the TFI grid, measured."""
        from .cells import count_folded
        return count_folded(tfi(self, shape, spacing))

    def folds(self, shape=(41, 41), spacing=None) -> bool:
        """Whether the TFI grid at ``shape`` folds (measured, not stored)."""
        return self.fold_count(shape, spacing) > 0

    def __repr__(self):
        return f"Domain({self.name!r})"


# ---------------------------------------------------------------------------
# transfinite interpolation
# ---------------------------------------------------------------------------

def coons(bottom, right, top, left, u=None, v=None) -> np.ndarray:
    """Bilinearly blended Coons patch of given boundary nodes: (i*, j*, 2) grid.

    bottom, top: (i*, 2) nodes x(., 0), x(., 1); left, right: (j*, 2) nodes x(0, .),
    x(1, .); u (i*,), v (j*,) the blending coordinates (default equally spaced).

        x_ij = (1 - v_j) B_i + v_j T_i + (1 - u_i) L_j + u_i R_j
               - [(1-u_i)(1-v_j) x00 + u_i (1-v_j) x10 + (1-u_i) v_j x01 + u_i v_j x11].

    The boundary rows of the result are the given nodes exactly; the corners are
    bottom[0], bottom[-1], top[0], top[-1].  (Transfinite interpolation is not in
    the book; see the module docstring.)
    """
    B, T = np.asarray(bottom, float), np.asarray(top, float)
    L, R = np.asarray(left, float), np.asarray(right, float)
    istar, jstar = B.shape[0], L.shape[0]
    if T.shape != B.shape or R.shape != L.shape or B.shape[1:] != (2,) or L.shape[1:] != (2,):
        raise ShapeError(f"opposite sides need the same number of nodes: bottom {B.shape}, "
                         f"top {T.shape}, left {L.shape}, right {R.shape}")
    u = np.linspace(0.0, 1.0, istar) if u is None else np.asarray(u, float)
    v = np.linspace(0.0, 1.0, jstar) if v is None else np.asarray(v, float)
    U, V = u[:, None, None], v[None, :, None]
    x00, x10, x01, x11 = B[0], B[-1], T[0], T[-1]
    grid = ((1 - V) * B[:, None] + V * T[:, None] + (1 - U) * L[None] + U * R[None]
            - ((1 - U) * (1 - V) * x00 + U * (1 - V) * x10
               + (1 - U) * V * x01 + U * V * x11))
    grid[0, :], grid[-1, :] = L, R
    grid[:, 0], grid[:, -1] = B, T
    return grid


def _check_spacing_array(s, n, which):
    s = np.asarray(s, dtype=np.float64)
    if s.shape != (n,):
        raise ShapeError(f"spacing along {which} must have shape ({n},), got {s.shape}")
    if not np.isfinite(s).all():
        raise NonFiniteError(f"spacing along {which} is not finite at index "
                             f"{int(np.flatnonzero(~np.isfinite(s))[0])}")
    if abs(s[0]) > 1e-12 or abs(s[-1] - 1) > 1e-12:
        raise ShapeError(f"spacing along {which} must run from 0 to 1, got "
                         f"{s[0]:.6g} .. {s[-1]:.6g}")
    d = np.diff(s)
    if (d <= 0).any():
        k = int(np.flatnonzero(d <= 0)[0])
        raise ShapeError(f"spacing along {which} must increase strictly: "
                         f"s[{k}] = {s[k]:.6g} >= s[{k + 1}] = {s[k + 1]:.6g}")
    s = s.copy()
    s[0], s[-1] = 0.0, 1.0
    return s


def _as_domain(domain_or_sides) -> Domain:
    if isinstance(domain_or_sides, Domain):
        return domain_or_sides
    if isinstance(domain_or_sides, str):
        return get(domain_or_sides)
    try:
        b, r, t, l = domain_or_sides  # noqa: E741
    except (TypeError, ValueError) as exc:
        raise ShapeError("tfi needs a Domain, a domain name or four sides "
                         "(bottom, right, top, left)") from exc
    return Domain("sides", b, r, t, l)


def boundary_nodes(domain_or_sides, shape=(41, 41), spacing=None):
    """Boundary nodes of the (i*, j*) grid and the blending coordinates.

    Returns ``(bottom, right, top, left, u, v)``: (i*, 2), (j*, 2), (i*, 2),
    (j*, 2) nodes and (i*,), (j*,) blending coordinates.  ``spacing``:

    * ``None``: the domain's default (``Domain.spacing``: "arc", except "native"
      for the Roache regions read from files);
    * ``"arc"``: equal arc-length steps on every side (u, v equally spaced);
    * ``"native"``: equal steps of each side's own parameter (vertex index of a
      tabulated side: the published construction of the Roache regions);
    * ``(s_i, s_j)``: arc-length fractions of the nodes along the xi sides
      (bottom, top; length i*) and the eta sides (left, right; length j*),
      strictly increasing from 0 to 1; then u = s_i, v = s_j (the Coons patch of
      the arc-length parametrised sides evaluated at (s_i, s_j)).  Either entry
      may be None for equal arc length.
    """
    dom = _as_domain(domain_or_sides)
    istar, jstar = _check_shape(shape)
    if spacing is None:
        spacing = dom.spacing
    ui, vj = np.linspace(0.0, 1.0, istar), np.linspace(0.0, 1.0, jstar)
    if isinstance(spacing, str):
        if spacing == "arc":
            ev = lambda side, t: side.at_arclength(t)  # noqa: E731
        elif spacing == "native":
            ev = lambda side, t: side.native(t)  # noqa: E731
        else:
            raise GridError(f"spacing must be None, 'arc', 'native' or (s_i, s_j), "
                             f"got {spacing!r}")
        u, v = ui, vj
    else:
        try:
            si, sj = spacing
        except (TypeError, ValueError) as exc:
            raise ShapeError(f"spacing must be None, 'arc', 'native' or a pair "
                             f"(s_i, s_j), got {spacing!r}") from exc
        u = ui if si is None else _check_spacing_array(si, istar, "xi (bottom/top)")
        v = vj if sj is None else _check_spacing_array(sj, jstar, "eta (left/right)")
        ev = lambda side, t: side.at_arclength(t)  # noqa: E731
    return (ev(dom.bottom, u), ev(dom.right, v), ev(dom.top, u), ev(dom.left, v), u, v)


def tfi(domain_or_sides, shape=(41, 41), spacing=None) -> QuadMesh:
    """Transfinite interpolation (bilinearly blended Coons patch) on a domain.

    domain_or_sides: a :class:`Domain`, a name of :func:`names`, or four sides
    (bottom, right, top, left) as callables or (k, 2) point arrays.
    shape: (i*, j*); i runs along the bottom (xi), j along the left side (eta).
    spacing: see :func:`boundary_nodes` (default: the domain's, equal arc length
    unless the domain says otherwise).

    Returns ``QuadMesh.structured(grid)`` with the boundary nodes fixed; the
    boundary nodes lie on their sides and the corners are exact.  The grid may
    fold on non-convex regions.  TFI is not in the book (Knupp and Steinberg
    1993 is a reference); it only provides the starting grid.
    """
    b, r, t, l, u, v = boundary_nodes(domain_or_sides, shape, spacing)  # noqa: E741
    return QuadMesh.structured(coons(b, r, t, l, u, v))


def mapped(domain_or_name, shape=(41, 41)) -> QuadMesh:
    """The grid x(xi_i, eta_j) of a domain's analytic ``mapping`` on equally
    spaced (xi, eta), e.g. Prokopov's folded harmonic grid (book 4.1, Fig. 4.1)."""
    dom = _as_domain(domain_or_name)
    if dom.mapping is None:
        raise GridError(f"domain {dom.name!r} has no analytic mapping")
    istar, jstar = _check_shape(shape)
    xi, eta = np.meshgrid(np.linspace(0, 1, istar), np.linspace(0, 1, jstar), indexing="ij")
    return QuadMesh.structured(np.asarray(dom.mapping(xi, eta), dtype=np.float64))


def corner_jacobians_grid(grid) -> np.ndarray:
    """(i*-1, j*-1, 4) doubled corner-triangle areas J_k of a structured grid
    (numpy; the same numbers as :func:`gridjax.cells.corner_jacobians`)."""
    g = np.asarray(grid, dtype=np.float64)
    p = np.stack([g[:-1, :-1], g[1:, :-1], g[1:, 1:], g[:-1, 1:]], axis=2)  # ccw
    e_next = np.roll(p, -1, axis=2) - p
    e_prev = np.roll(p, 1, axis=2) - p
    return e_next[..., 0] * e_prev[..., 1] - e_next[..., 1] * e_prev[..., 0]


# ---------------------------------------------------------------------------
# analytic domains
# ---------------------------------------------------------------------------

def prokopov_map(xi, eta) -> np.ndarray:
    """Prokopov's harmonic map of the unit square (book 4.1):
    x = (xi^2 - eta^2)/2 - 2 xi/3,  y = xi eta + xi/2 - eta/3.  Returns (..., 2)."""
    xi, eta = np.broadcast_arrays(np.asarray(xi, np.float64), np.asarray(eta, np.float64))
    return np.stack([0.5 * (xi ** 2 - eta ** 2) - 2.0 * xi / 3.0,
                     xi * eta + 0.5 * xi - eta / 3.0], axis=-1)


def prokopov_jacobian(xi, eta):
    """J = x_xi y_eta - x_eta y_xi = (xi - 2/3)(xi - 1/3) + (eta + 1/2) eta (book 4.1);
    negative on eta = 0, 1/3 < xi < 2/3."""
    xi, eta = np.asarray(xi, np.float64), np.asarray(eta, np.float64)
    return (xi - 2.0 / 3.0) * (xi - 1.0 / 3.0) + (eta + 0.5) * eta


def _sides_of_map(f):
    return dict(bottom=Curve(lambda t: f(t, 0.0 * t)), right=Curve(lambda t: f(1.0 + 0.0 * t, t)),
                top=Curve(lambda t: f(t, 1.0 + 0.0 * t)), left=Curve(lambda t: f(0.0 * t, t)))


def _identity_map(xi, eta):
    xi, eta = np.broadcast_arrays(np.asarray(xi, np.float64), np.asarray(eta, np.float64))
    return np.stack([xi, eta], axis=-1)


def _quarter_annulus_map(xi, eta):
    xi, eta = np.broadcast_arrays(np.asarray(xi, np.float64), np.asarray(eta, np.float64))
    r, a = 1.0 + xi, 0.5 * np.pi * eta
    return np.stack([r * np.cos(a), r * np.sin(a)], axis=-1)


def _square():
    c = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    return Domain("square", _segment(c[0], c[1]), _segment(c[1], c[2]),
                  _segment(c[3], c[2]), _segment(c[0], c[3]), mapping=_identity_map,
                  description="the unit square [0, 1]^2")


def _prokopov():
    return Domain("prokopov", mapping=prokopov_map,
                  description="image of the unit square under Prokopov's harmonic map "
                              "(book 4.1, Fig. 4.1); the map folds near eta = 0",
                  **_sides_of_map(prokopov_map))


def _quarter_annulus():
    s = _sides_of_map(_quarter_annulus_map)
    return Domain("quarter_annulus", bottom=_segment([1.0, 0.0], [2.0, 0.0]), right=s["right"],
                  top=_segment([0.0, 1.0], [0.0, 2.0]), left=s["left"],
                  mapping=_quarter_annulus_map,
                  description="quarter annulus 1 <= r <= 2, 0 <= theta <= pi/2; "
                              "xi radial, eta angular")


def _step():
    # inlet [0, 1] x [1, 2] (height 1), step down at x = 1 to the channel
    # [1, 4] x [0, 2] (height 2).  The reflex corner (1, 1) lies inside the
    # bottom side (0,1) -> (1,1) -> (1,0) -> (4,0), not at a grid corner.
    bottom = Polyline(np.array([[0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [4.0, 0.0]]))
    return Domain("step", bottom, _segment([4.0, 0.0], [4.0, 2.0]),
                  _segment([0.0, 2.0], [4.0, 2.0]), _segment([0.0, 1.0], [0.0, 2.0]),
                  description="backward-facing step: inlet height 1 on 0 <= x <= 1, "
                              "channel height 2 on 1 <= x <= 4; the reflex corner "
                              "(1, 1) is inside the bottom side")


# ---------------------------------------------------------------------------
# shipped contour data
# ---------------------------------------------------------------------------

def _data_dir():
    try:
        return resources.files(__package__ or "gridjax").joinpath("data", "regions")
    except (ImportError, TypeError, ModuleNotFoundError):  # pragma: no cover
        return Path(__file__).resolve().parent / "data" / "regions"


def _read_xyz(folder: str, stem: str) -> np.ndarray:
    """Read a UNAMalla .xyz contour: header 'X Y Z', a count, then 'x y "label"' lines."""
    res = _data_dir().joinpath(folder, stem + ".xyz")
    if not res.is_file():
        raise UnknownNameError(f"no contour {folder}/{stem}.xyz in gridjax/data/regions")
    lines = res.read_text().split("\n")
    n = int(lines[1].split()[0])
    rows = [ln.split()[:2] for ln in lines[2:2 + n]]
    pts = np.array(rows, dtype=np.float64)
    if pts.shape != (n, 2):
        raise ShapeError(f"{folder}/{stem}.xyz: header says {n} points, read {pts.shape[0]}")
    return pts


def _list_xyz(folder: str) -> list[str]:
    d = _data_dir().joinpath(folder)
    return sorted(p.name[:-4] for p in d.iterdir() if p.name.endswith(".xyz"))


#: Roache--Steinberg region name -> file stem in data/regions/roache
_ROACHE_FILES = {"swan": "swan", "horseshoe": "nhorseshoe", "tie": "tie", "horn": "horn",
                 "chevron": "chevron", "dome": "dome", "plow": "plow", "shell": "shell",
                 "annulus": "annulus", "airfoil": "airfoil"}

#: corner indices where the file does not follow the 0, m, 2m, 3m convention:
#: airfoil.xyz has 95 points (94 segments) with sides of 38, 9, 38, 9 segments;
#: its corners are the right-angle turns at indices 0, 38, 47, 85 (0 and 38 are
#: the same point (0, 1), the two ends of the cut along y = 1).
_ROACHE_CORNERS = {"airfoil": (0, 38, 47, 85)}

_ROACHE_TEXT = {
    "swan": "Knupp-Steinberg swan: y = 0, x = 1 + 2y - 2y^2, top y = 1 - 2x + 2x^2, x = 0",
    "horseshoe": "horseshoe: half circle r = 1 inside a half ellipse (semi-axes 2, 8)",
    "tie": "bow tie", "horn": "horn", "chevron": "chevron (V-shaped band)",
    "dome": "dome", "plow": "plow", "shell": "shell",
    "annulus": "half annulus, radii 1 and 2",
    "airfoil": "airfoil in the box [0, 4] x [0, 2], cut along y = 1 (C-type grid)",
}

#: default node distribution of the Roache regions: the files tabulate every side at
#: equal steps of its published parameter (swan: equal x or y steps; horseshoe:
#: equal angle on the circle and on the ellipse x = 2 cos a, y = 8 sin a), so
#: "native" is the published construction.  It matters: finite-difference Winslow
#: from the native horseshoe folds, from the arc-length one it does not.
_SPACING_ROACHE = "native"


def roache_regions() -> list[str]:
    """Names of the Roache--Steinberg regions shipped as data (plus swan3)."""
    return list(_ROACHE_FILES) + ["swan3"]


def _roache_corner_ids(name, pts):
    n = len(pts) - 1                     # segments; pts[-1] == pts[0]
    if name in _ROACHE_CORNERS:
        return _ROACHE_CORNERS[name]
    if n % 4:
        raise BoundaryError(f"{name}: {n} segments is not divisible by 4; the corners "
                            "are not at 0, m, 2m, 3m")
    m = n // 4
    return (0, m, 2 * m, 3 * m)


def _split_sides(closed: np.ndarray, ids):
    """Four Polyline sides of a closed counter-clockwise contour with corners
    at ``ids`` (increasing, ids[0] == 0 after rotation is not required)."""
    n = len(closed) - 1
    ring = closed[:-1]
    c0, c1, c2, c3 = ids

    def seg(a, b):          # vertices a..b along the ring (b may wrap past n)
        if b <= a:
            b += n
        return ring[np.arange(a, b + 1) % n]

    return dict(bottom=Polyline(seg(c0, c1)), right=Polyline(seg(c1, c2)),
                top=Polyline(seg(c2, c3)[::-1]), left=Polyline(seg(c3, c0)[::-1]))


def _signed_area(ring):
    x, y = ring[:, 0], ring[:, 1]
    return 0.5 * float((x * np.roll(y, -1) - np.roll(x, -1) * y).sum())


def _roache(name):
    pts = _read_xyz("roache", _ROACHE_FILES[name])
    if np.hypot(*(pts[0] - pts[-1])) > 0:
        raise BoundaryError(f"{name}: contour file is not closed")
    if _signed_area(pts[:-1]) <= 0:    # every shipped file is counter-clockwise
        raise BoundaryError(f"{name}: contour file is not counter-clockwise")
    ids = _roache_corner_ids(name, pts)
    return Domain(name, description=_ROACHE_TEXT[name] + f" (data/regions/roache/"
                  f"{_ROACHE_FILES[name]}.xyz, UNAMalla, MIT)", spacing=_SPACING_ROACHE,
                  **_split_sides(pts, ids))


def _swan3():
    swan = get("swan")
    top = Curve(lambda t: np.stack([t, 1.0 - 3.0 * t + 3.0 * t ** 2], axis=-1))
    return Domain("swan3", swan.bottom, swan.right, top, swan.left, spacing=_SPACING_ROACHE,
                  description="swan with top y = 1 - 3x + 3x^2 (the published swan has "
                              "1 - 2x + 2x^2); sides other than the top from swan.xyz")


_REGISTRY = {
    "square": _square,
    "prokopov": _prokopov,
    "step": _step,
    "quarter_annulus": _quarter_annulus,
    **{k: functools.partial(_roache, k) for k in _ROACHE_FILES},
    "swan3": _swan3,
}


def names() -> list[str]:
    """Names of the built-in domains, for :func:`get` and :func:`structured`."""
    return list(_REGISTRY)


@functools.lru_cache(maxsize=None)
def get(name: str) -> Domain:
    """The named :class:`Domain` (see :func:`names`)."""
    if name not in _REGISTRY:
        raise UnknownNameError(f"unknown domain {name!r}; known: {', '.join(_REGISTRY)}")
    return _REGISTRY[name]()


def structured(name, shape=(41, 41), spacing=None) -> QuadMesh:
    """The TFI grid (:func:`tfi`) of a named domain (or a :class:`Domain`)."""
    return tfi(_as_domain(name), shape, spacing)


def water_bodies() -> list[str]:
    """Names of the shipped water-body outlines (data/regions/water_bodies)."""
    return _list_xyz("water_bodies")


def water_body(name: str) -> np.ndarray:
    """The closed contour (n, 2) of a water body (first point repeated last)."""
    if name not in water_bodies():
        raise UnknownNameError(f"unknown water body {name!r}; known: {', '.join(water_bodies())}")
    return _read_xyz("water_bodies", name)


def contour(name: str) -> np.ndarray:
    """A closed contour (n, 2) by name: a water body, a Roache region's file
    (``horseshoe`` or ``nhorseshoe``, ...), or the sampled boundary of another
    named domain (counter-clockwise, first point repeated last)."""
    if name in water_bodies():
        return water_body(name)
    stem = _ROACHE_FILES.get(name, name)
    if stem in _ROACHE_FILES.values():
        return _read_xyz("roache", stem)
    if name in _REGISTRY:
        return get(name).boundary()
    raise UnknownNameError(f"unknown contour {name!r}")


# ---------------------------------------------------------------------------
# domains from closed contours
# ---------------------------------------------------------------------------

def _clean_contour(points, rtol):
    """Validate a closed contour; returns (ring without the closing point, map
    from input index to ring index, size, signed area)."""
    pts = _as_xy(points, "contour")
    n_in = len(pts)
    if n_in < 4:
        raise BoundaryError(f"contour has {n_in} points; a closed contour with four "
                            "corners needs at least 4 distinct points (plus the closing one)")
    scale = float(np.ptp(pts, axis=0).max())
    if not scale > 0:
        raise BoundaryError("contour is degenerate: all points coincide")
    gap = float(np.hypot(*(pts[-1] - pts[0])))
    if gap > rtol * scale:
        raise BoundaryError(
            f"contour is not closed: first point {pts[0].tolist()} (index 0) and last "
            f"point {pts[-1].tolist()} (index {n_in - 1}) are {gap:.3g} apart "
            f"(tolerance {rtol * scale:.3g}); repeat the first point at the end")
    tol = 1e-12 * scale
    kept, ids = _drop_repeats(pts[:-1], tol)
    # map every input index to the ring index of the kept point it repeats
    imap = np.cumsum(np.isin(np.arange(n_in - 1), ids)) - 1
    if len(kept) > 1 and np.hypot(*(kept[-1] - kept[0])) <= tol:
        kept = kept[:-1]
        imap[imap == len(kept)] = 0
    imap = np.append(imap, 0)      # the closing point is the first
    if len(kept) < 4:
        raise BoundaryError(f"contour has only {len(kept)} distinct points; need at least 4")
    area = _signed_area(kept)
    if abs(area) <= 1e-12 * scale ** 2:
        raise BoundaryError("contour is degenerate: it encloses no area (collinear points?)")
    return kept, imap, scale, area


def _turning(ring, window):
    """Signed turning angle (radians, > 0 turning left) at each vertex of a closed
    ring, measured between the chords to the points at arc length -/+ window."""
    n = len(ring)
    closed = np.vstack([ring, ring[:1]])
    seg = np.hypot(*np.diff(closed, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    per = s[-1]

    def at(q):
        return np.stack([np.interp(q, s[:-1], ring[:, 0], period=per),
                         np.interp(q, s[:-1], ring[:, 1], period=per)], axis=-1)

    a, b = at(s[:-1] - window), at(s[:-1] + window)
    d1, d2 = ring - a, b - ring
    ang = np.arctan2(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0], (d1 * d2).sum(1))
    return ang, s[:n], per


def _auto_corners(ring, n_candidates=12, n_refine=60):
    """Four corner indices (increasing) of a closed counter-clockwise ring.

    Candidates: the vertices with the sharpest left turns (turning angle measured
    over a window of 1/60 of the perimeter, at least 1.5 mean segments; local
    maxima only), plus 16 vertices at equal arc-length steps (the fallback for
    smooth contours).  Each 4-subset is scored by

        sum_k min(theta_k, pi/2) / (pi/2)  +  1.5 * balance  +  0.25 * aspect,

    balance = (r_13 + r_24)/2 * min(1, min_k f_k / 0.05), where f_k are the arc-length
    fractions of the four sides and r_13, r_24 the short/long ratios of opposite
    sides, and aspect = the short/long ratio of f_1 + f_3 and f_2 + f_4.  Of the
    ``n_refine`` best subsets, the one whose 21x21 TFI grid has the fewest folded
    corner triangles wins (ties: the higher score).
    """
    n = len(ring)
    closed = np.vstack([ring, ring[:1]])
    seg = np.hypot(*np.diff(closed, axis=0).T)
    per = seg.sum()
    window = max(per / 60.0, 1.5 * per / n)
    theta, s, per = _turning(ring, window)
    # local maxima of theta within +-window (periodic arc distance)
    is_max = np.ones(n, bool)
    idx = np.arange(n)
    for d in range(1, n // 2 + 1):       # neighbours within the window, O(n) memory
        live = False
        for j in ((idx + d) % n, (idx - d) % n):
            gap = np.abs(s[j] - s)
            near = np.minimum(gap, per - gap) <= window
            is_max &= ~(near & (theta[j] > theta))
            live = live or near.any()
        if not live:
            break
    peaks = np.flatnonzero(is_max & (theta > 0))
    peaks = peaks[np.argsort(-theta[peaks])][:n_candidates]
    even = np.unique(np.searchsorted(s, np.linspace(0, per, 16, endpoint=False)) % n)
    cand = np.unique(np.concatenate([peaks, even]))
    if len(cand) < 4:
        cand = np.unique(np.linspace(0, n, 4, endpoint=False).astype(int))
    combos = np.array(list(itertools.combinations(cand, 4)))
    sc = s[combos]
    f = np.diff(np.concatenate([sc, sc[:, :1] + per], axis=1), axis=1) / per
    r13 = np.minimum(f[:, 0], f[:, 2]) / np.maximum(f[:, 0], f[:, 2])
    r24 = np.minimum(f[:, 1], f[:, 3]) / np.maximum(f[:, 1], f[:, 3])
    balance = 0.5 * (r13 + r24) * np.minimum(1.0, f.min(axis=1) / 0.05)
    sharp = (np.clip(theta[combos], 0.0, 0.5 * np.pi) / (0.5 * np.pi)).sum(axis=1)
    total13, total24 = f[:, 0] + f[:, 2], f[:, 1] + f[:, 3]
    aspect = np.minimum(total13, total24) / np.maximum(total13, total24)
    score = sharp + 1.5 * balance + 0.25 * aspect
    order = np.argsort(-score, kind="stable")[:max(1, n_refine)]
    best, best_key = None, None
    for k in order:
        ids = tuple(int(i) for i in combos[k])
        try:
            sd = _split_sides(closed, ids)
            grid = coons(*boundary_nodes(tuple(sd[k] for k in SIDES), (21, 21), "arc"))
        except Exception:  # noqa: BLE001 (a degenerate candidate side)
            continue
        folded = int((corner_jacobians_grid(grid) <= 0).sum())
        key = (folded, -score[k])
        if best_key is None or key < best_key:
            best, best_key = ids, key
    if best is None:
        raise BoundaryError("could not choose four corners on the contour")
    return best


def from_contour(points, corners=None, name: str = "contour", *, rtol: float = _CLOSE_RTOL,
                 spacing: str = "arc") -> Domain:
    """A four-sided :class:`Domain` from a closed contour.

    points:  (n, 2) closed contour, the first point repeated at the end (within
             ``rtol`` times the contour's size); consecutive repeated points are
             dropped; a clockwise contour is reversed (counter-clockwise sides).
    corners: None (chosen automatically, see :func:`_auto_corners`: sharp turns
             with balanced side lengths, quarter arc-length splits on smooth
             contours), four integer indices into ``points``, or a (4, 2) array of
             points each snapped to the nearest contour point.  The first corner
             becomes corner00; the others follow counter-clockwise along the
             contour (their order in the argument is otherwise ignored).
    Raises BoundaryError (not closed, fewer than 4 distinct points, no area,
    repeated corners), NonFiniteError (NaN/inf) or ShapeError (bad shapes).
    """
    ring, imap, scale, area = _clean_contour(points, rtol)
    n = len(ring)
    if area < 0:                          # clockwise: reverse, keep vertex 0 first
        order = (-np.arange(n)) % n       # new ring index -> old ring index
        ring = ring[order]
        imap = (-imap) % n                # old ring index -> new ring index
    if corners is None:
        ids = list(_auto_corners(ring))
        first = ids[int(np.argmin(ring[ids].sum(axis=1)))]   # lower-left corner first
    else:
        c = np.asarray(corners)
        if c.shape == (4,) and np.issubdtype(c.dtype, np.integer):
            n_in = len(imap)
            if ((c < -n_in) | (c >= n_in)).any():
                raise ShapeError(f"corner indices {c.tolist()} out of range for a "
                                 f"contour of {n_in} points")
            ids = [int(imap[int(i)]) for i in c]
        elif c.shape == (4, 2):
            c = _as_xy(c, "corners")
            d = np.hypot(ring[None, :, 0] - c[:, None, 0], ring[None, :, 1] - c[:, None, 1])
            ids = [int(i) for i in d.argmin(axis=1)]
        else:
            raise ShapeError(f"corners must be 4 indices or a (4, 2) array of points, "
                             f"got shape {c.shape}")
        if len(set(ids)) < 4:
            raise BoundaryError(f"corners {list(corners) if c.ndim == 1 else c.tolist()} "
                                f"are not 4 distinct contour points (ring indices {ids})")
        first = ids[0]
    # rotate so that corner00 is vertex 0, then order the corners along the ring
    ring = np.roll(ring, -first, axis=0)
    ids = sorted((i - first) % n for i in ids)
    closed = np.vstack([ring, ring[:1]])
    sides = _split_sides(closed, ids)
    return Domain(name, description=f"from a closed contour of {n} points, corners at "
                  f"{[tuple(np.round(ring[i], 6).tolist()) for i in ids]}",
                  spacing=spacing, **sides)
