"""Four-sided domains and transfinite interpolation.

A :class:`Domain` is a region of the plane bounded by four sides, the images of
the four sides of the parametric square 0 <= xi, eta <= 1:

    bottom(t) = x(t, 0),   right(t) = x(1, t),   top(t) = x(t, 1),   left(t) = x(0, t),

so bottom runs corner00 -> corner10, right corner10 -> corner11, top
corner01 -> corner11 and left corner00 -> corner01, and the boundary traversed
bottom, right, reversed top, reversed left is counter-clockwise.  This is the
orientation of :meth:`gridjax.QuadMesh.structured` (i along the bottom, j along
the left side), so a grid that does not fold has positive corner Jacobians.
The sides are :mod:`gridjax.domains.sides`.

:func:`tfi` builds the algebraic starting grid by transfinite interpolation (the
bilinearly blended Coons patch), with the boundary nodes at equal arc-length
steps on every side, at given arc-length fractions, at equal steps of each
side's own parameter (``spacing="native"``; the default of the Roache regions,
whose files tabulate every side at equal steps of its published parameter), or
by curvature (``spacing=("curvature", c)``: equal steps of each side's lifted
arc length int sqrt(1 + c^2 K^2) ds, the Euler equation of the
curvature-adapted curve functional of the book's 6.3).  TFI is *not* in the
book; it is the standard algebraic method (Gordon and Hall 1973; Knupp and
Steinberg, *Fundamentals of Grid Generation*, 1993), used here only to make
the initial grid, which may fold
on the harder regions (swan3, tie, ...) -- which is what the book's barrier
methods are for.  :func:`mapped` is the grid of a domain's analytic mapping
instead (e.g. Prokopov's map, book 4.1).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..errors import (BoundaryError, GridError, NonFiniteError, ShapeError, choice_arg, count_arg,
                      real_arg, real_array)
from ..mesh import QuadMesh, _check_shape
from .sides import SIDES, Polyline, _as_side

__all__ = ["Domain", "coons", "boundary_nodes", "tfi", "mapped", "corner_jacobians_grid"]

_CORNER_TOL = 1e-9        # relative (to the domain's size) corner mismatch allowed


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
        choice_arg("Domain.spacing", self.spacing, ("arc", "native"), error=GridError)
        if self.mapping is not None and not callable(self.mapping):
            raise GridError(f"domain {self.name!r}: mapping must be None or a callable "
                            f"(xi, eta) -> points, got {type(self.mapping).__name__}")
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
        n = count_arg("n (samples per analytic side)", n, least=2, error=ShapeError,
                      most=10 ** 8)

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
        from ..cells import count_folded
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
    B, T = real_array("coons bottom", bottom), real_array("coons top", top)
    L, R = real_array("coons left", left), real_array("coons right", right)
    for name, a in (("bottom", B), ("right", R), ("top", T), ("left", L)):
        bad = np.flatnonzero(~np.isfinite(a).all(axis=-1)) if a.ndim == 2 else []
        if len(bad):
            raise NonFiniteError(f"coons: {name} node {int(bad[0])} is not finite "
                                 f"({a[bad[0]].tolist()})")
    if B.ndim != 2 or L.ndim != 2:
        raise ShapeError(f"coons sides must be (k, 2) node arrays, got bottom {B.shape}, "
                         f"left {L.shape}")
    istar, jstar = B.shape[0], L.shape[0]
    if T.shape != B.shape or R.shape != L.shape or B.shape[1:] != (2,) or L.shape[1:] != (2,):
        raise ShapeError(f"opposite sides need the same number of nodes: bottom {B.shape}, "
                         f"top {T.shape}, left {L.shape}, right {R.shape}")
    u = np.linspace(0.0, 1.0, istar) if u is None else real_array("coons u", u)
    v = np.linspace(0.0, 1.0, jstar) if v is None else real_array("coons v", v)
    if u.shape != (istar,) or v.shape != (jstar,):
        raise ShapeError(f"coons u, v must have one value per node of the sides: ({istar},) "
                         f"and ({jstar},), got {u.shape} and {v.shape}")
    U, V = u[:, None, None], v[None, :, None]
    x00, x10, x01, x11 = B[0], B[-1], T[0], T[-1]
    grid = ((1 - V) * B[:, None] + V * T[:, None] + (1 - U) * L[None] + U * R[None]
            - ((1 - U) * (1 - V) * x00 + U * (1 - V) * x10
               + (1 - U) * V * x01 + U * V * x11))
    grid[0, :], grid[-1, :] = L, R
    grid[:, 0], grid[:, -1] = B, T
    return grid


def _check_spacing_array(s, n, which):
    s = real_array("s", s)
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


#: name -> Domain lookup; set by catalogue.py, which is built on Domain (a
#: downward registration instead of an import of the catalogue from here)
_named_domain = None


def _as_domain(domain_or_sides) -> Domain:
    if isinstance(domain_or_sides, Domain):
        return domain_or_sides
    if isinstance(domain_or_sides, str):
        return _named_domain(domain_or_sides)
    try:
        b, r, t, l = domain_or_sides  # noqa: E741
    except (TypeError, ValueError) as exc:
        raise ShapeError("tfi needs a Domain, a domain name or four sides "
                         "(bottom, right, top, left)") from exc
    return Domain("sides", b, r, t, l)


_SPACINGS = "None, 'arc', 'native', 'curvature', ('curvature', c) or (s_i, s_j)"


def _curvature_factor(spacing):
    """c of ``spacing = ("curvature", c)``, or None when ``spacing`` is not of that
    form (a pair of fraction arrays); GridError subclasses name bad values."""
    try:
        head, size = spacing[0], len(spacing)
    except (TypeError, IndexError, KeyError):
        return None                      # not a sequence: refused as a pair below
    if not isinstance(head, str):
        return None
    if size != 2 or head != "curvature":
        raise GridError(f"spacing must be {_SPACINGS}, got {spacing!r:.80}")
    return float(real_arg("the curvature factor c of spacing=('curvature', c)", spacing[1],
                          nonneg=True))


def _by_curvature(side, n, c):
    """Arc-length fractions (n,) of n nodes at equal steps of the side's lifted arc
    length int sqrt(1 + c^2 K^2) ds (:meth:`Polyline.lifted_fractions`)."""
    s, L = side.lifted_fractions(c)
    f = np.interp(np.linspace(0.0, 1.0, n), L, s)
    f[0], f[-1] = 0.0, 1.0
    return f


def boundary_nodes(domain_or_sides, shape=(41, 41), spacing=None):
    """Boundary nodes of the (i*, j*) grid and the blending coordinates.

    Returns ``(bottom, right, top, left, u, v)``: (i*, 2), (j*, 2), (i*, 2),
    (j*, 2) nodes and (i*,), (j*,) blending coordinates.  ``spacing``:

    * ``None``: the domain's default (``Domain.spacing``: "arc", except "native"
      for the Roache regions read from files);
    * ``"arc"``: equal arc-length steps on every side (u, v equally spaced);
    * ``"native"``: equal steps of each side's own parameter (vertex index of a
      tabulated side: the published construction of the Roache regions);
    * ``("curvature", c)``, or ``"curvature"`` for c = 1: the nodes of every side
      at equal steps of its lifted arc length int sqrt(1 + c^2 K^2) ds, so that
      s_xi sqrt(1 + c^2 K^2) = const along the side: the Euler equation of the
      curvature-adapted curve functional int d xi / (s_xi |r_s|),
      r = (x, y, c n_x, c n_y), of the book's section 6.3 (nodes cluster where
      |K| is large; c K >> 1 gives s_xi K ~ const).  c >= 0 is a length in the
      domain's units (c K is dimensionless); c = 0 is ``"arc"``.  K is the
      side's own: from the derivatives of an analytic side's parametrisation
      (:meth:`Curve.curvature`), from the circle through neighbouring vertices
      on a tabulated one (:meth:`Polyline.curvature`).  Opposite sides keep
      their own distributions (one shared distribution would break the
      equidistribution on the side of the other curvature); the blending
      coordinates are the mean of the two opposite sides' arc-length fractions,
      u = (s_bottom + s_top) / 2, v = (s_left + s_right) / 2 -- the rule of the
      cases below, where both sides share their fractions.  The Coons patch
      interpolates any boundary nodes exactly, so u and v only shape the
      interior;
    * ``(s_i, s_j)``: arc-length fractions of the nodes along the xi sides
      (bottom, top; length i*) and the eta sides (left, right; length j*),
      strictly increasing from 0 to 1; then u = s_i, v = s_j (the Coons patch of
      the arc-length parametrised sides evaluated at (s_i, s_j)).  Either entry
      may be None for equal arc length.

    A spacing of none of these forms is a GridError naming it (ShapeError for
    bad fraction arrays, ParameterError or NonFiniteError for a c that is not a
    finite number >= 0).
    """
    dom = _as_domain(domain_or_sides)
    istar, jstar = _check_shape(shape)
    if spacing is None:
        spacing = dom.spacing
    if isinstance(spacing, str) and spacing == "curvature":
        spacing = ("curvature", 1.0)
    ui, vj = np.linspace(0.0, 1.0, istar), np.linspace(0.0, 1.0, jstar)
    c = None if isinstance(spacing, str) else _curvature_factor(spacing)
    if c is not None:
        fb, fr, ft, fl = (_by_curvature(side, n, c) for side, n in
                          zip(dom.sides, (istar, jstar, istar, jstar)))
        return (dom.bottom.at_arclength(fb), dom.right.at_arclength(fr),
                dom.top.at_arclength(ft), dom.left.at_arclength(fl),
                0.5 * (fb + ft), 0.5 * (fl + fr))
    if isinstance(spacing, str):
        if spacing == "arc":
            ev = lambda side, t: side.at_arclength(t)  # noqa: E731
        elif spacing == "native":
            ev = lambda side, t: side.native(t)  # noqa: E731
        else:
            raise GridError(f"spacing must be {_SPACINGS}, got {spacing!r}")
        u, v = ui, vj
    else:
        try:
            si, sj = spacing
        except (TypeError, ValueError) as exc:
            raise ShapeError(f"spacing must be {_SPACINGS}, got {spacing!r}") from exc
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
    unless the domain says otherwise; ``("curvature", c)`` places each side's
    nodes by its curvature, book 6.3).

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
    g = real_array("grid", grid)
    if g.ndim != 3 or g.shape[2] != 2 or min(g.shape[:2]) < 2:
        raise ShapeError(f"grid must have shape (i*, j*, 2) with i*, j* >= 2, got {g.shape}")
    p = np.stack([g[:-1, :-1], g[1:, :-1], g[1:, 1:], g[:-1, 1:]], axis=2)  # ccw
    e_next = np.roll(p, -1, axis=2) - p
    e_prev = np.roll(p, 1, axis=2) - p
    return e_next[..., 0] * e_prev[..., 1] - e_next[..., 1] * e_prev[..., 0]
