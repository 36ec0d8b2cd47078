"""Boundary segments and the :class:`Boundary` spec (the book's Appendix).

A :class:`Boundary` is a list of :class:`Segment`\\ s -- ordered node ids along
one boundary curve, the end nodes (corners where segments meet) fixed -- and a
method, one of :data:`METHODS` (see :mod:`gridjax.boundary.methods`).  The
segments come from the user, or from the mesh (:func:`from_mesh`: the four
sides of a structured grid, else the boundary loops split at corners), or from
analytic descriptions (:func:`square`, :func:`quarter_annulus`,
:func:`from_domain` for the ``gj.domains`` regions); :func:`resolve` turns a
method name into a Boundary on the mesh's own segments.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import BoundaryError, GridError, ShapeError, OptionError, UnknownMethodError, \
    choice_arg, flag_arg, real_arg
from .curves import Circle, Curve, Implicit, Line, Spline, _number, _point

__all__ = ["METHODS", "Segment", "Boundary", "resolve", "from_mesh", "square",
           "quarter_annulus", "from_domain"]

METHODS = ("fixed", "project", "oned", "constrained", "parametric")


# ---------------------------------------------------------------------------
# segments and the Boundary
# ---------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class Segment:
    """Node ids (ordered along ``curve``) of one boundary piece.

    Open segments keep their first and last node fixed (the corners where
    segments meet); ``closed=True`` (a whole closed curve, e.g. a circle or a
    periodic spline) moves every node.  ``curve_nodes``: set when the curve is
    the one through those nodes of the start grid (segments derived from the
    mesh), so that ``jax.grad`` follows the curve when the start moves; None
    for a given curve (a constant).
    """
    nodes: Any
    curve: Curve
    closed: bool = False
    curve_nodes: Any = None

    def __post_init__(self):
        flag_arg("Segment closed", self.closed)
        n = np.asarray(self.nodes)
        if n.ndim != 1 or not np.issubdtype(n.dtype, np.integer):
            raise ShapeError(f"Segment nodes must be a 1-D integer array, got {n.shape} "
                             f"{n.dtype}")
        if n.size < (3 if self.closed else 2):
            raise BoundaryError(f"a segment needs at least {3 if self.closed else 2} nodes")
        if (n < 0).any():            # would count back from the end of the node list
            raise ShapeError(f"Segment node ids must be >= 0, got {int(n[n < 0][0])}")
        u, cnt = np.unique(n[:-1] if self.closed and n[0] == n[-1] else n, return_counts=True)
        if (cnt > 1).any():
            raise BoundaryError(f"Segment lists node {int(u[cnt > 1][0])} twice: a segment "
                                "is a chain of distinct boundary nodes in order")
        if not isinstance(self.curve, Curve):
            raise GridError(f"Segment curve must be a gridjax.boundary curve, got "
                            f"{type(self.curve).__name__}")
        object.__setattr__(self, "nodes", n.astype(np.int64).copy())
        if self.curve_nodes is not None:
            c = np.asarray(self.curve_nodes)
            if c.ndim != 1 or c.dtype.kind not in "iu" or (c < 0).any():
                raise ShapeError(f"Segment curve_nodes must be 1-D node ids >= 0, got "
                                 f"{self.curve_nodes!r:.60}")
            object.__setattr__(self, "curve_nodes", c.astype(np.int64).copy())

    @property
    def sliding(self) -> np.ndarray:
        return self.nodes if self.closed else self.nodes[1:-1]


def _real(v, name):
    return float(real_arg(f"Boundary {name}", v, error=GridError))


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
        if not isinstance(self.method, str) or self.method not in METHODS:
            raise UnknownMethodError(f"unknown boundary method {self.method!r:.80}; "
                                     f"known: {', '.join(METHODS)}")
        if self.segments is not None:
            if isinstance(self.segments, (str, bytes, Segment)) or \
                    not hasattr(self.segments, "__iter__"):
                raise GridError("Boundary segments must be a list of Segment (or (nodes, "
                                f"curve) pairs), got {type(self.segments).__name__}")
            segs = []
            for k, sg in enumerate(self.segments):
                if not isinstance(sg, Segment):
                    if not isinstance(sg, (tuple, list)) or not 2 <= len(sg) <= 4:
                        raise GridError(f"Boundary segment {k} must be a Segment or a "
                                        f"(nodes, curve) pair, got {type(sg).__name__}")
                    sg = Segment(*sg)
                segs.append(sg)
            object.__setattr__(self, "segments", tuple(segs))
        flag_arg("Boundary barrier", self.barrier)
        if self.tau is not None and not 0 < _real(self.tau, "tau") <= 1:
            raise GridError(f"Boundary tau must be in (0, 1], got {self.tau}")
        if self.c_a is not None and not _real(self.c_a, "c_a") >= 0:
            raise GridError(f"Boundary c_a must be >= 0, got {self.c_a}")
        given = [k for k in ("c_a", "tau") if getattr(self, k) is not None]
        if given and self.method != "oned":       # they would be ignored
            raise OptionError(f"Boundary {given[0]} is the 1D functional's own parameter of "
                              f"method 'oned'; method {self.method!r} has none (it uses the "
                              "2D functional's)")
        choice_arg("Boundary parabola", self.parabola, ("nodes", "osculating"))

    def with_method(self, method, **kw) -> "Boundary":
        """The same segments with another method (``kw``: c_a, tau, barrier,
        parabola; c_a and tau are kept only for ``"oned"``, the method they are of)."""
        oned = isinstance(method, str) and method == "oned"
        return Boundary(self.segments, method, kw.get("c_a", self.c_a if oned else None),
                        kw.get("tau", self.tau if oned else None),
                        kw.get("barrier", self.barrier), kw.get("parabola", self.parabola))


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
    from ..mesh import Mesh
    if not isinstance(mesh, Mesh):
        raise GridError(f"needs a structured gridjax QuadMesh, got {type(mesh).__name__}")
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
    from ..mesh import Mesh
    if not isinstance(mesh, Mesh) or mesh.dim != 2:
        raise GridError(f"from_mesh needs a 2D gridjax Mesh, got {type(mesh).__name__}")
    if sliding is not None:
        a = np.asarray(sliding)
        # a mask, or the 0/1 point data of a file; node ids would be taken as one
        if a.dtype != np.bool_ and not (a.dtype.kind in "iuf" and np.isin(a, (0, 1)).all()):
            raise ShapeError(f"sliding must be a mask of shape ({mesh.n_nodes},) (bool or "
                             f"0/1), got {a.dtype} values {a.reshape(-1)[:6].tolist()} (node "
                             "ids? make a mask: m = np.zeros(n, bool); m[ids] = True)")
    sides = _structured_sides(mesh)
    if sides is not None:
        segs = [Segment(n, _curve_through(mesh.points[n]), curve_nodes=n)
                for n in sides.values()]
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
                out.append(Segment(ids[a:b + 1], s.curve, curve_nodes=s.curve_nodes))
    return out


def _loop_segments(mesh, corner_deg=30.0):
    if mesh.dim != 2:
        raise GridError("boundary redistribution is implemented for 2D meshes")
    e = mesh.boundary_facets()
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
            segs.append(Segment(loop, Spline(p, "periodic"), closed=True, curve_nodes=loop))
            continue
        loop = np.roll(loop, -corners[0])
        corners = corners - corners[0]
        bounds = list(corners) + [len(loop)]
        for a, b in zip(bounds[:-1], bounds[1:]):
            ids = np.concatenate([loop[a:b], loop[b % len(loop):b % len(loop) + 1]]) \
                if b < len(loop) else np.concatenate([loop[a:], loop[:1]])
            segs.append(Segment(ids, _curve_through(mesh.points[ids]), curve_nodes=ids))
    return segs


def square(mesh, a=(0.0, 0.0), b=(1.0, 1.0)) -> Boundary:
    """Analytic sides of the rectangle [a, b] for a structured quad mesh on it."""
    s = _structured_sides(mesh)
    (x0, y0), (x1, y1) = (_point(p, f"square corner {k}") for k, p in (("a", a), ("b", b)))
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
    flag_arg("implicit", implicit)
    r0, r1 = (_number(r, f"quarter_annulus {k}") for k, r in (("r0", r0), ("r1", r1)))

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
    from .. import domains as D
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
