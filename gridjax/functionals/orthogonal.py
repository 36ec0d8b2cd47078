"""Target shapes for grid orthogonality near the boundary (book section 9.4).

The energy density functional (9.3), (9.5), (9.7) pulls every cell towards an
objective ("target") shape given per cell.  Section 9.4 builds targets that make
the grid orthogonal to the boundary with a first layer of height d_0:

1. every boundary node of a controlled side gets an "orthogonal" vector r: the
   normals r_1, r_2 (length d_0, pointing inside) of the two boundary segments
   meeting at the node are drawn and r is the intersection of the two lines
   parallel to those segments at distance d_0 (fig. 9.3a),
   r_1 (r - r_1) = 0, r_2 (r - r_2) = 0;
2. the cell on boundary segment (x_a, x_{a+1}) has the target vertices
   x_a, x_{a+1}, x_{a+1} + r_{a+1}, x_a + r_a;
3. every target is scaled and rotated so that its bottom side is (0,0)-(1,0);
   the top vertices are interpolated linearly along the grid line leaving the
   boundary (9.8), r~_k(j) = (1 - s) r_k + s r_k', s = (j - 1)/(N_j - 1), between
   the boundary cell (j = 1) and the cell at the end of the interpolation layer
   (j = N_j), whose shape is the interior target;
4. cells beyond N_j layers keep the interior target.  The book leaves it open
   ("shape of two cells at the ends of the layer ... are known"); the default
   here is the shape of the given grid's own cell (an "existing grid", 9.3).
   Unit squares (``interior="square"``, the harmonic functional, end of 9.3) are
   incompatible with the cells a domain actually has, and since the energy
   density is scale invariant per cell the first layer shares the mismatch:
   measured first-layer heights 0.47-0.69 d0.  Even the grid's own shapes
   leave a small mismatch (the layer displaces the interior), which
   :func:`gridjax.orthogonalize.orthogonalize` removes by re-taking the
   interior targets from the last grid for a few rounds.

The result is an (m, 4, 2) array of per-cell target vertices in the mesh's own
(counter-clockwise) vertex order, what :func:`gridjax.functionals.energy_density`
accepts as ``target``.  With a control function the functional is the two-metric
energy density of 9.5 (target metric G in the parameter plane, the graph-surface
metric gbar = I + c_a^2 grad f grad f^T in the physical plane):
:func:`boundary_orthogonal` builds either.

Only structured quad meshes (``mesh.shape`` set, cells numbered as (3.4)) are
supported: the construction needs the grid lines leaving the boundary and the
layer index j.  Anything else raises
:class:`~gridjax.errors.UnsupportedMeshError`.

Departures from the printed text:

* the closed form x = (y_2|r_1|^2 - y_1|r_2|^2)/(x_1 y_2 - x_2 y_1), ... is 0/0 on
  a straight boundary (r_1 parallel to r_2).  With |r_1| = |r_2| = d_0 and unit
  normals n_1, n_2 the same solution is r = d_0 (n_1 + n_2)/(1 + n_1 . n_2),
  which is what is computed (``normal="bisector"``);
* at the two end nodes of a side there is one segment only; there r points
  along the adjacent side (the fixed grid line leaving the corner), with normal
  component d_0, so the corner cell's target is compatible with the corner angle;
* cells inside the layers of two sides (near corners) take the target of the
  nearer side (smaller layer index); a tie averages the two shapes, each
  normalised so that its vertices 0, 1 are (0,0), (1,0).

The targets depend on the boundary nodes only; recompute them if the boundary
nodes move (e.g. after boundary redistribution).
"""
from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ..errors import (NonFiniteError, ShapeError, UnsupportedMeshError, choice_arg, real_arg,
                      real_array)

SIDES = ("bottom", "right", "top", "left")

#: the unit square in local (counter-clockwise) vertex order
_SQUARE = np.array([0.0, 1.0, 1.0 + 1.0j, 1.0j])


# ---------------------------------------------------------------------------
# structured views
# ---------------------------------------------------------------------------

def _check_structured(mesh, what):
    from ..mesh import Mesh, structured_cells
    if not isinstance(mesh, Mesh):
        raise ShapeError(f"{what} needs a gridjax QuadMesh, got {type(mesh).__name__}")
    if mesh.cell_type != "quad" or mesh.dim != 2:
        raise UnsupportedMeshError(
            f"{what} needs a structured 2D QuadMesh; got a {type(mesh).__name__} "
            f"({mesh.cell_type} cells): the construction of 9.4 follows the grid lines "
            "leaving the boundary, which an unstructured mesh does not have")
    if mesh.shape is None:
        raise UnsupportedMeshError(
            f"{what} needs a structured QuadMesh (mesh.shape is None); build it with "
            "QuadMesh.structured(grid) or gridjax.domains.structured(...)")
    ref = structured_cells(mesh.shape)
    if mesh.cells.shape != ref.shape or (mesh.cells != ref).any():
        bad = int(np.flatnonzero((mesh.cells != ref).any(axis=1))[0]) \
            if mesh.cells.shape == ref.shape else 0
        raise UnsupportedMeshError(
            f"{what}: cell {bad} is not numbered as the structured grid (3.4) of shape "
            f"{mesh.shape} (reoriented or renumbered mesh); build the mesh with "
            "QuadMesh.structured(grid)")
    return mesh.shape


def _check_sides(sides):
    if isinstance(sides, str):
        sides = (sides,)
    if not isinstance(sides, (tuple, list)):
        raise ShapeError(f"sides must be a side name or a list of them out of {SIDES}, got "
                         f"{sides!r:.60}")
    sides = tuple(sides)
    for s in sides:
        if not isinstance(s, str) or s not in SIDES:
            raise ShapeError(f"sides: unknown side {s!r}; sides are {', '.join(SIDES)}")
    if len(set(sides)) != len(sides) or not sides:
        raise ShapeError(f"sides must name distinct sides out of {SIDES}, got {sides!r}")
    return sides


def _view(shape, side):
    """Index arrays (ia, ja), each (La, Lb): view node (a, b) is grid node
    (ia[a, b], ja[a, b]); a runs along ``side`` counter-clockwise, b = 0 on the
    side and increases inwards.  Every view is a rotation of the index plane,
    so view cells (a, b), (a+1, b), (a+1, b+1), (a, b+1) are counter-clockwise."""
    I, J = shape
    if side in ("bottom", "top"):
        a, b = np.meshgrid(np.arange(I), np.arange(J), indexing="ij")
    else:
        a, b = np.meshgrid(np.arange(J), np.arange(I), indexing="ij")
    if side == "bottom":
        return a, b
    if side == "right":
        return I - 1 - b, a
    if side == "top":
        return I - 1 - a, J - 1 - b
    return b, J - 1 - a                                   # left


def _view_cells(shape, side):
    """For every view cell (a, b): (La-1, Lb-1) cell ids and the local index k of
    its book vertex 0, so that book vertex t is local vertex (k + t) % 4."""
    I, _ = shape
    ia, ja = _view(shape, side)
    ci = np.minimum(ia[:-1, :-1], ia[1:, 1:])
    cj = np.minimum(ja[:-1, :-1], ja[1:, 1:])
    cell = ci + cj * (I - 1)
    di, dj = ia[:-1, :-1] - ci, ja[:-1, :-1] - cj
    k = np.select([(di == 0) & (dj == 0), (di == 1) & (dj == 0), (di == 1) & (dj == 1)],
                  [0, 1, 2], 3)
    return cell, k


def _as_complex(p):
    p = np.asarray(p)
    return p[..., 0] + 1j * p[..., 1]


def _normalise(z):
    """Similarity taking vertex 0 to 0 and vertex 1 to 1 (z: (..., 4) complex)."""
    e = z[..., 1] - z[..., 0]
    if (np.abs(e) == 0).any():
        raise ShapeError("a target cell has coincident vertices 0 and 1")
    return (z - z[..., :1]) / e[..., None]


# ---------------------------------------------------------------------------
# the orthogonal vector of 9.4
# ---------------------------------------------------------------------------

def _unit(v):
    n = np.abs(v)
    if (n == 0).any():
        raise ShapeError("boundary has two coincident consecutive nodes "
                         f"(segment {int(np.flatnonzero(n == 0)[0])} of a side)")
    return v / n


def boundary_vectors(mesh, side: str, d0: float, *, normal: str = "bisector") -> np.ndarray:
    """Orthogonal vectors r (La, 2) at the nodes of one side (9.4, fig. 9.3a).

    ``normal="bisector"`` (the book): r is the intersection of the lines parallel
    to the two boundary segments at the node at distance d_0, r = d_0 (n_1 + n_2)
    / (1 + n_1 . n_2) (n_1, n_2 unit inward normals of the segments); its normal
    component to either segment is d_0.  ``normal="central"``: r = d_0 n with n
    the normal of the central difference x_{a+1} - x_{a-1}.  At the end nodes of
    the side r follows the adjacent side, with normal component d_0.
    """
    shape = _check_structured(mesh, "boundary_vectors")
    (side,) = _check_sides(side)
    choice_arg("normal", normal, ("bisector", "central"), error=ShapeError)
    z = _as_complex(mesh.grid())                             # (I, J)
    ia, ja = _view(shape, side)
    P = z[ia[:, 0], ja[:, 0]]                                # boundary polyline
    Q = z[ia[:, 1], ja[:, 1]]                                # next grid line (ends)
    t = _unit(np.diff(P))                                    # segment tangents
    n = 1j * t                                               # inward (ccw boundary)
    r = np.empty(P.shape, complex)
    if normal == "bisector":
        n1, n2 = n[:-1], n[1:]
        den = 1.0 + (n1.conjugate() * n2).real
        if (den <= 1e-12).any():
            a = int(np.flatnonzero(den <= 1e-12)[0]) + 1
            raise ShapeError(f"side {side}: the boundary turns back on itself at its "
                             f"node {a}; no orthogonal direction (9.4)")
        r[1:-1] = d0 * (n1 + n2) / den
    else:
        r[1:-1] = d0 * 1j * _unit(P[2:] - P[:-2])
    # end nodes: along the adjacent side (the fixed grid line leaving the corner)
    for end, seg in ((0, 0), (-1, -1)):
        u = _unit(np.array([Q[end] - P[end]]))[0]
        un = (u.conjugate() * n[seg]).real
        r[end] = d0 * u / un if un > 1e-3 else d0 * n[seg]
    return np.stack([r.real, r.imag], axis=-1)


# ---------------------------------------------------------------------------
# targets
# ---------------------------------------------------------------------------

def _interior(mesh, interior):
    """Interior target shapes, (m, 4) complex in local vertex order."""
    from ..mesh import Mesh
    m = mesh.n_cells
    if isinstance(interior, str):
        if interior == "square":
            return np.broadcast_to(_SQUARE, (m, 4)).copy()
        if interior == "mesh":
            return _as_complex(np.asarray(mesh.points)[mesh.cells])
        raise ShapeError(f"interior must be 'mesh', 'square', a Mesh or (m, 4, 2) "
                         f"vertices, got {interior!r}")
    if isinstance(interior, Mesh):
        if interior.cells.shape != mesh.cells.shape or (interior.cells != mesh.cells).any():
            raise ShapeError("interior: target mesh must have the same cells as the mesh")
        v = np.asarray(interior.points)[interior.cells]
    else:
        v = real_array("interior (target cell vertices)", interior)
        if v.shape != (m, 4, 2):
            raise ShapeError(f"interior must be a Mesh or ({m}, 4, 2) cell vertices, "
                             f"got shape {v.shape}")
    bad = ~np.isfinite(v).all(axis=(1, 2))
    if bad.any():
        raise ShapeError(f"interior target of cell {int(np.flatnonzero(bad)[0])} is not finite")
    return _as_complex(v)


def _per_side(value, sides, name):
    if isinstance(value, Mapping):
        unknown = set(value) - set(SIDES)
        if unknown:
            raise ShapeError(f"{name}: unknown side(s) {sorted(unknown)}")
        missing = [s for s in sides if s not in value]
        if missing:
            raise ShapeError(f"{name}: no value for side(s) {missing}")
        out = {s: value[s] for s in sides}
    else:
        out = {s: value for s in sides}
    for s, v in out.items():
        try:
            out[s] = float(real_arg(f"{name} for side {s}", v, positive=True,
                                    error=ShapeError))
        except NonFiniteError:
            raise ShapeError(f"{name} for side {s} must be finite and > 0, got {v}") from None
    return out


def orthogonal_targets(mesh, d0, layers: int = 2, *, sides=SIDES, interior="mesh",
                       normal: str = "bisector") -> np.ndarray:
    """Per-cell target vertices (m, 4, 2) for orthogonality near the boundary (9.4).

    mesh:     structured QuadMesh (``mesh.shape`` set); its boundary nodes define
              the targets
    d0:       width of the first layer of cells (a number, or {side: number})
    layers:   N_j, the number of cells of the interpolation layer (9.8): layer
              j = 1 is the orthogonal cell of height d0, j = N_j the interior
              shape, s = (j-1)/(N_j-1) in between; N_j = 1 sets the first layer
              only.  At most the number of cell rows across each side.
    sides:    which of "bottom" (j = 1), "right" (i = i*), "top" (j = j*),
              "left" (i = 1) are controlled
    interior: target of all other cells and end shape of the interpolation:
              "mesh" (default: the shapes of ``mesh`` itself, as in the
              "existing grid" of 9.3), "square" (unit squares: the harmonic
              functional, end of 9.3), a Mesh of the same cells, or (m, 4, 2)
              vertices.  Squares are incompatible with most domains (the cells
              of a harmonic grid are far from square) and, the energy density
              being scale invariant per cell, the first layer then takes its
              share of the mismatch: its height comes out well below d0
    normal:   "bisector" (the book's intersection of offset lines) or "central"
              (normal of the central difference of the neighbouring nodes)

    Returns vertices in the mesh's cell vertex order, each cell normalised so that
    vertices 0, 1 are (0, 0), (1, 0) (the energy density is invariant under
    similarities of the target, property 1 of 9.1).
    """
    shape = _check_structured(mesh, "orthogonal_targets")
    sides = _check_sides(sides)
    d0s = _per_side(d0, sides, "d0")
    if isinstance(layers, bool) or not isinstance(layers, (int, np.integer)) or layers < 1:
        raise ShapeError(f"layers must be an integer >= 1, got {layers!r}")
    layers = int(layers)
    rows = {"bottom": shape[1] - 1, "top": shape[1] - 1,
            "left": shape[0] - 1, "right": shape[0] - 1}
    for s in sides:
        if layers > rows[s]:
            raise ShapeError(f"layers = {layers} exceeds the {rows[s]} cell rows across "
                             f"side {s} of the {shape} grid")
    m = mesh.n_cells
    inner = _normalise(_interior(mesh, interior))                # (m, 4)
    z = _as_complex(mesh.grid())
    best = np.full(m, np.iinfo(np.int64).max)
    acc = np.zeros((m, 4), complex)
    cnt = np.zeros(m)
    for side in sides:
        ia, ja = _view(shape, side)
        cell, k = _view_cells(shape, side)                       # (La-1, Lb-1)
        cell, k = cell[:, :layers], k[:, :layers]
        loc = (k[..., None] + np.arange(4)) % 4                  # book t -> local
        P = z[ia[:, 0], ja[:, 0]]
        r = _as_complex(boundary_vectors(mesh, side, d0s[side], normal=normal))
        # boundary cell (j = 1), bottom side (0,0)-(1,0): top vertices r2, r3
        e = P[1:] - P[:-1]
        r2 = 1.0 + r[1:] / e
        r3 = r[:-1] / e
        # end cell of the layer (j = N_j) in the same book frame
        end_cell, end_loc = cell[:, -1], loc[:, -1]
        end = _normalise(np.take_along_axis(inner[end_cell], end_loc, axis=1))
        s = (np.arange(layers) / (layers - 1) if layers > 1 else np.zeros(1))[None, :]
        t2 = (1 - s) * r2[:, None] + s * end[:, None, 2]         # (9.8)
        t3 = (1 - s) * r3[:, None] + s * end[:, None, 3]
        book = np.stack([np.zeros_like(t2), np.ones_like(t2), t2, t3], axis=-1)
        tgt = np.empty_like(book)
        np.put_along_axis(tgt, loc, book, axis=-1)               # local order
        tgt = _normalise(tgt).reshape(-1, 4)
        dist = np.broadcast_to(np.arange(layers), cell.shape).ravel()
        c = cell.ravel()
        nearer = dist < best[c]
        tie = dist == best[c]
        best[c[nearer]] = dist[nearer]
        acc[c[nearer]] = tgt[nearer]
        cnt[c[nearer]] = 1
        np.add.at(acc, c[tie], tgt[tie])
        np.add.at(cnt, c[tie], 1)
    out = inner.copy()
    hit = cnt > 0
    out[hit] = acc[hit] / cnt[hit, None]
    X = np.stack([out.real, out.imag], axis=-1)
    # every corner of a target must be positive (the targets are C of J = A C^-1)
    fwd = np.roll(out, -1, axis=1) - out
    bwd = np.roll(out, 1, axis=1) - out
    jk = (fwd.conjugate() * bwd).imag
    if (jk <= 0).any():
        c = int(np.flatnonzero((jk <= 0).any(axis=1))[0])
        raise ShapeError(f"target shape of cell {c} is degenerate or inverted: d0 too "
                         "large for the boundary curvature or the cell size there")
    return X


def boundary_orthogonal(mesh, d0, layers: int = 2, *, control=None, c_a: float = 0.3,
                        scale: bool = True, sides=SIDES, interior="mesh",
                        normal: str = "bisector"):
    """Energy density functional (9.7) with the targets of 9.4 (:func:`orthogonal_targets`).

    With ``control`` (a JAX callable of the points or nodal values) it is the
    two-metric functional of 9.5: the targets define G in the parameter plane and
    the graph surface z = c_a f the metric gbar in the physical plane.
    """
    from .functional import energy_density
    tgt = orthogonal_targets(mesh, d0, layers, sides=sides, interior=interior, normal=normal)
    return energy_density(target=tgt, control=control, c_a=c_a, scale=scale)


# ---------------------------------------------------------------------------
# measuring the result
# ---------------------------------------------------------------------------

def boundary_layer(mesh, sides=SIDES) -> dict:
    """Angle and height of the first layer at the nodes of each side.

    For node a of a side (polyline P) the boundary tangent is the central
    difference P_{a+1} - P_{a-1} (one-sided at the ends) and the grid line
    leaving the boundary is e = x(a, 1) - x(a, 0).  Returns
    {side: {"angle": degrees between e and the tangent (90 = orthogonal),
    "height": e . n (n the unit inward normal), "length": |e|}}, arrays (La,)
    running along the side counter-clockwise (index 0 and La-1 are corners).
    """
    shape = _check_structured(mesh, "boundary_layer")
    sides = _check_sides(sides)
    z = _as_complex(mesh.grid())
    out = {}
    for side in sides:
        ia, ja = _view(shape, side)
        P, Q = z[ia[:, 0], ja[:, 0]], z[ia[:, 1], ja[:, 1]]
        t = np.empty_like(P)
        t[1:-1] = P[2:] - P[:-2]
        t[0], t[-1] = P[1] - P[0], P[-1] - P[-2]
        t = _unit(t)
        e = Q - P
        ang = np.degrees(np.angle(e / t))
        out[side] = {"angle": ang, "height": (e * (1j * t).conjugate()).real,
                     "length": np.abs(e)}
    return out


# ``orthogonalize`` (the recipe that minimises these functionals) lives in
# gridjax/orthogonalize.py, above the solvers; ``__getattr__`` at the end resolves
# ``orthogonal.orthogonalize`` (and ``functionals.orthogonalize``) on first use.
__all__ = ["orthogonal_targets", "boundary_orthogonal", "orthogonalize", "boundary_vectors",
           "boundary_layer", "SIDES"]


def __getattr__(name):
    # ``orthogonalize`` is a recipe above this layer (it runs the solvers): resolved on
    # first use by name, so this package imports nothing above it
    if name == "orthogonalize":
        import importlib
        return getattr(importlib.import_module("gridjax.orthogonalize"), "orthogonalize")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
