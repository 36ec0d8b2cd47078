"""Mesh types: points, cells, and which nodes may move.

A mesh is the data every later layer reads: ``points`` (n, d) float64,
``cells`` (m, k) int in the VTK/meshio order (counter-clockwise in 2D, so a valid
cell has positive Jacobian), and ``fixed`` (n,) bool.  Structured grids keep their
shape (i*, j*) and use the book's numbering (3.4):

    n(i, j) = i + (j - 1) i*,        N(i, j) = i + (j - 1)(i* - 1),

with 1-based i, j; in the arrays the index is ``n(i, j) - 1``.  The book numbers
the vertices of cell N(i, j) clockwise, n(i, j), n(i, j+1), n(i+1, j+1),
n(i+1, j); we store them counter-clockwise, n(i, j), n(i+1, j), n(i+1, j+1),
n(i, j+1), so that the book's J_k (3.9) is our positive corner area.

Meshes are immutable: constructors copy their inputs and the arrays are
read-only, so no solver can modify a user's data in place.

Meshes are JAX pytrees: ``points`` is the one leaf; the cells, the fixed mask
and the structured shape are static (compared by value).  So a mesh can be
passed into and out of ``jax.jit``, built from traced points inside
``jax.grad``/``jax.vmap`` (the value checks -- NaN, orientation, topology --
run only on concrete points), and a new mesh of the same topology reuses the
compiled programs.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import ClassVar

import jax
import numpy as np

from .hexahedra import FACES as _HEX_FACES
from .hexahedra import signed_volumes
from .errors import (CellIndexError, EmptyMeshError, MeshWarning, NonFiniteError,
                     OrientationError, ShapeError, TopologyError, count_arg, flag_arg,
                     real_arg)


def _grid_indices(what, shape, cells, *idx):
    """(shape, the 1-based indices ``idx`` as integer arrays), each index within
    1 ... the number of nodes (``cells``: of cells) along its direction; a
    ShapeError naming the first one outside (it was numbered as if inside)."""
    shape = _check_shape(shape, len(idx))
    ranges = [s - 1 for s in shape] if cells else shape
    out = [shape]
    for name, v, top in zip("ijk", idx, ranges):
        a = np.asarray(v)
        if a.dtype.kind not in "iu" and not (a.dtype.kind == "f" and np.all(a == np.round(a))
                                             and np.isfinite(a).all()):
            raise ShapeError(f"{what}: {name} must be integers, got {v!r:.60}")
        a = a.astype(np.int64)
        if ((a < 1) | (a > top)).any():
            raise ShapeError(f"{what}: {name} = {v!r:.60} is outside 1 ... {top} (1-based, "
                             f"shape {tuple(shape)})")
        out.append(a)
    return out


def node_number(i, j, shape):
    """The book's 1-based node number n(i, j) = i + (j - 1) i* (3.4)."""
    shape, i, j = _grid_indices("node_number", shape, False, i, j)
    return i + (j - 1) * shape[0]


def cell_number(i, j, shape):
    """The book's 1-based cell number N(i, j) = i + (j - 1)(i* - 1) (3.4)."""
    shape, i, j = _grid_indices("cell_number", shape, True, i, j)
    return i + (j - 1) * (shape[0] - 1)


def structured_cells(shape) -> np.ndarray:
    """Counter-clockwise quad cells of an (i*, j*) structured grid, 0-based.

    Row ``N(i, j) - 1`` holds the nodes n(i,j), n(i+1,j), n(i+1,j+1), n(i,j+1)
    (minus one): the book's cell N(i, j) with its vertex order reversed.
    """
    istar, jstar = _check_shape(shape)
    i, j = np.meshgrid(np.arange(1, istar), np.arange(1, jstar), indexing="ij")
    i, j = i.ravel(order="F"), j.ravel(order="F")  # cell N(i,j) at row N-1
    n = lambda a, b: node_number(a, b, shape) - 1  # noqa: E731
    return np.stack([n(i, j), n(i + 1, j), n(i + 1, j + 1), n(i, j + 1)],
                    axis=1).astype(np.int64)


def grid_to_points(grid) -> np.ndarray:
    """(i*, j*, d) array indexed [i-1, j-1] -> (i* j*, d) points in n(i, j) order."""
    grid = np.asarray(grid)
    return np.ascontiguousarray(grid.transpose(1, 0, 2).reshape(-1, grid.shape[-1]))


def points_to_grid(points, shape) -> np.ndarray:
    """Inverse of :func:`grid_to_points`."""
    istar, jstar = shape
    points = np.asarray(points)
    return points.reshape(jstar, istar, points.shape[-1]).transpose(1, 0, 2)


def node_number3(i, j, k, shape):
    """1-based node number of a structured 3D grid, the book's n(i, j) extended
    with i fastest: n(i, j, k) = i + (j - 1) i* + (k - 1) i* j* (7.1.2)."""
    shape, i, j, k = _grid_indices("node_number3", shape, False, i, j, k)
    istar, jstar, _ = shape
    return i + (j - 1) * istar + (k - 1) * istar * jstar


def cell_number3(i, j, k, shape):
    """1-based cell number N(i, j, k) = i + (j - 1)(i* - 1) + (k - 1)(i* - 1)(j* - 1)."""
    shape, i, j, k = _grid_indices("cell_number3", shape, True, i, j, k)
    istar, jstar, _ = shape
    return i + (j - 1) * (istar - 1) + (k - 1) * (istar - 1) * (jstar - 1)


def structured_hexahedra(shape) -> np.ndarray:
    """Hexahedral cells of an (i*, j*, k*) structured grid, 0-based, in VTK order.

    Row ``N(i, j, k) - 1`` holds n(i,j,k), n(i+1,j,k), n(i+1,j+1,k), n(i,j+1,k)
    and the same four at k + 1 (minus one): positive when (i, j, k) increase
    along a right-handed (x, y, z).
    """
    shape = _check_shape(shape, 3)
    i, j, k = np.meshgrid(*(np.arange(1, s) for s in shape), indexing="ij")
    i, j, k = (a.ravel(order="F") for a in (i, j, k))
    n = lambda a, b, c: node_number3(a, b, c, shape) - 1  # noqa: E731
    return np.stack([n(i, j, k), n(i + 1, j, k), n(i + 1, j + 1, k), n(i, j + 1, k),
                     n(i, j, k + 1), n(i + 1, j, k + 1), n(i + 1, j + 1, k + 1),
                     n(i, j + 1, k + 1)], axis=1).astype(np.int64)


def grid3_to_points(grid) -> np.ndarray:
    """(i*, j*, k*, 3) array indexed [i-1, j-1, k-1] -> points in n(i, j, k) order."""
    grid = np.asarray(grid)
    return np.ascontiguousarray(grid.transpose(2, 1, 0, 3).reshape(-1, grid.shape[-1]))


def points_to_grid3(points, shape) -> np.ndarray:
    """Inverse of :func:`grid3_to_points`."""
    istar, jstar, kstar = shape
    points = np.asarray(points)
    return points.reshape(kstar, jstar, istar, points.shape[-1]).transpose(2, 1, 0, 3)


#: node (and simplex) ids are int32 in the solvers (gridjax.assemble)
MAX_NODES = 2 ** 31


def _check_shape(shape, dim: int = 2):
    """(i*, j*) -- or (i*, j*, k*) for ``dim=3`` -- as a tuple of ints >= 2."""
    import numbers
    names = ("i*", "j*", "k*")[:dim]
    form = "(" + ", ".join(names) + ")"
    try:
        sizes = tuple(shape)
    except Exception as exc:  # noqa: BLE001
        raise ShapeError(f"structured shape must be {form}, got {shape!r}") from exc
    if len(sizes) != dim:
        raise ShapeError(f"structured shape must be {form}, got {shape!r}")
    for s in sizes:
        # no silent coercion: (2.5, 5) is an error, not (2, 5)
        if isinstance(s, bool) or not isinstance(s, numbers.Integral):
            raise ShapeError(f"structured shape must be {dim} integers {form}, got {shape!r}")
    sizes = tuple(int(s) for s in sizes)
    if min(sizes) < 2:
        raise ShapeError(f"structured shape needs {', '.join(names)} >= 2, got {sizes}")
    n_nodes = int(np.prod(sizes, dtype=object))       # exact: no int64 overflow
    if n_nodes >= MAX_NODES:
        raise ShapeError(f"structured shape {sizes} has {n_nodes:.3g} nodes; node ids "
                         f"are int32, so a mesh holds fewer than 2**31")
    return sizes


def _cell_array(cells):
    """np.asarray of the cells, a ShapeError naming the first ragged row."""
    try:
        return np.asarray(cells)
    except ValueError:
        try:
            lens = [len(c) for c in cells]
        except TypeError:
            lens = []
        k = next((i for i, n in enumerate(lens) if n != lens[0]), None)
        if k is not None:
            raise ShapeError(f"cells must be a rectangular (m, k) array: cell 0 has "
                             f"{lens[0]} vertices, cell {k} has {lens[k]}") from None
        # equal lengths, yet no array: an entry is itself a sequence
        bad = next((i for i, c in enumerate(cells) if any(np.ndim(v) for v in c)), 0)
        raise ShapeError(f"cells must be a rectangular (m, k) array of node ids: cell {bad} "
                         f"is {list(cells[bad])!r:.80}") from None


def is_traced(*trees) -> bool:
    """True when any leaf of the arrays/pytrees is a JAX tracer (inside
    ``jit``/``grad``/``vmap``): its values are unknown."""
    return any(isinstance(a, jax.core.Tracer) for t in trees
               for a in jax.tree_util.tree_leaves(t))


def _as_points(points, dim: int) -> np.ndarray:
    if is_traced(points):
        # values unknown under a trace: check what is static (shape, dtype); the
        # value checks (NaN, orientation, topology) ran on the concrete mesh
        if not jax.numpy.issubdtype(points.dtype, jax.numpy.floating):
            raise ShapeError(f"points must be real numbers (float64), got dtype {points.dtype}")
        if points.ndim != 2 or points.shape[1] != dim:
            raise ShapeError(f"points must have shape (n, {dim}), got {points.shape}")
        if points.shape[0] == 0:
            raise EmptyMeshError("mesh has no nodes")
        return points
    arr = np.asarray(points)
    if arr.dtype == object or not (np.issubdtype(arr.dtype, np.floating)
                                   or np.issubdtype(arr.dtype, np.integer)):
        raise ShapeError(f"points must be real numbers (float64), got dtype {arr.dtype}")
    if arr.ndim != 2 or arr.shape[1] != dim:
        raise ShapeError(f"points must have shape (n, {dim}), got {arr.shape}")
    if arr.shape[0] == 0:
        raise EmptyMeshError("mesh has no nodes")
    arr = np.array(arr, dtype=np.float64)  # copy: never alias user data
    bad = ~np.isfinite(arr).all(axis=1)
    if bad.any():
        idx = np.flatnonzero(bad)
        raise NonFiniteError(
            f"node {idx[0]} has non-finite coordinates {arr[idx[0]].tolist()}"
            + (f" ({idx.size} such nodes)" if idx.size > 1 else ""))
    return arr


def _fixed_mask(fixed, boundary, used) -> np.ndarray:
    """A validated copy of the user's ``fixed`` mask, or the default: the nodes
    of the boundary facets ``boundary()`` and the nodes no cell uses."""
    n = used.shape[0]
    if fixed is None:
        mask = np.zeros(n, bool)
        mask[boundary().ravel()] = True
        return mask | ~used         # isolated nodes never move
    mask = np.asarray(fixed)
    if mask.dtype != np.bool_:
        raise ShapeError(f"fixed must be a boolean mask, got dtype {mask.dtype}")
    if mask.shape != (n,):
        raise ShapeError(f"fixed must have shape ({n},), got {mask.shape}")
    return mask.copy()


def _as_cells(cells, k: int, n_nodes: int) -> np.ndarray:
    arr = _cell_array(cells)
    if arr.size == 0:
        raise EmptyMeshError("mesh has no cells")
    if not np.issubdtype(arr.dtype, np.integer):
        raise ShapeError(f"cells must be an integer array, got dtype {arr.dtype}")
    if arr.ndim != 2 or arr.shape[1] != k:
        raise ShapeError(f"cells must have shape (m, {k}), got {arr.shape}")
    arr = np.array(arr, dtype=np.int64)
    bad = (arr < 0) | (arr >= n_nodes)
    if bad.any():
        c, v = np.argwhere(bad)[0]
        raise CellIndexError(
            f"cell {c} references node {arr[c, v]}, but the mesh has nodes "
            f"0..{n_nodes - 1}")
    srt = np.sort(arr, axis=1)
    dup = (srt[:, 1:] == srt[:, :-1]).any(axis=1)
    if dup.any():
        c = np.flatnonzero(dup)[0]
        raise CellIndexError(f"cell {c} repeats a node: {arr[c].tolist()}")
    return arr


def boundary_edges(cells: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Facets (rows of node ids) that belong to exactly one cell.

    ``faces`` lists, per facet of the reference cell, its local vertex ids.
    """
    f = cells[:, faces].reshape(-1, faces.shape[1])
    key = np.sort(f, axis=1)
    _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    return f[cnt[inv.ravel()] == 1]


def check_topology(mesh_name, pts, cells, facets, fixed, signed_measure, f=None, owner=None):
    """Vectorised checks of a mesh's cells (numpy, no loop over cells).

    ``facets`` (nf, kf): the local facets of every cell; or, for cells of
    several kinds (a MixedMesh), ``f`` (F, kf) the facets of all cells and
    ``owner`` (F,) the cell of each (then ``facets`` is not used).

    Errors: a facet (edge in 2D, face in 3D, node in 1D) shared by more than two
    cells (:class:`TopologyError`, naming it); two cells listing a shared facet in
    the same direction -- one numbered clockwise among counter-clockwise ones
    (:class:`OrientationError`, naming the cell).  Warnings (:class:`MeshWarning`):
    two nodes with identical coordinates of which one may move (naming both;
    coincident *fixed* nodes, e.g. a degenerate corner, pass silently); cells
    forming several disconnected pieces (valid -- each piece is optimised on its
    own -- but often a numbering slip), naming a node of the second piece.
    """
    m = cells.shape[0]
    if f is None:
        nf, kf = facets.shape
        f = cells[:, facets].reshape(-1, kf)
        owner = np.repeat(np.arange(m), nf)
    kf = f.shape[1]
    key = np.sort(f, axis=1)
    _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    inv = inv.ravel()
    what = {1: "node", 2: "edge", 3: "face", 4: "face"}.get(kf, "facet")
    over = np.flatnonzero(cnt[inv] > 2)
    if over.size:
        r = over[0]
        users = owner[inv == inv[r]]
        raise TopologyError(f"{mesh_name}: {what} {tuple(int(v) for v in key[r])} is used by "
                            f"{users.size} cells ({', '.join(map(str, users[:6].tolist()))}"
                            f"{', ...' if users.size > 6 else ''}); a mesh needs at most "
                            "two cells per " + what)
    # orientation: the two cells of an interior facet must list it in opposite senses
    if kf == 1:
        parity = np.tile(np.arange(facets.shape[0]) % 2, m)
    elif kf == 4:
        # a quadrilateral face (hexahedra): rotations of a 4-cycle are odd
        # permutations, so compare the sense of the cycle instead -- after the
        # smallest vertex, the next or the previous one is the larger
        r = np.argmin(f, axis=1)
        nxt = f[np.arange(len(f)), (r + 1) % 4]
        prv = f[np.arange(len(f)), (r + 3) % 4]
        parity = (nxt > prv).astype(np.int64)
    else:
        inversions = sum((f[:, i] > f[:, j]).astype(np.int64)
                         for i in range(kf) for j in range(i + 1, kf))
        parity = inversions % 2
    order = np.argsort(inv, kind="stable")
    starts = np.cumsum(cnt) - cnt
    two = starts[cnt == 2]
    r1, r2 = order[two], order[two + 1]
    same = np.flatnonzero(parity[r1] == parity[r2])
    if same.size:
        a, b = int(owner[r1[same[0]]]), int(owner[r2[same[0]]])
        sm = signed_measure(pts, cells[[a, b]])
        bad = b if sm[1] < 0 <= sm[0] else a if sm[0] < 0 <= sm[1] else b
        good = a if bad == b else b
        raise OrientationError(
            f"{mesh_name}: cell {bad} is numbered against its neighbour cell {good}: both "
            f"list {what} {tuple(int(v) for v in key[r1[same[0]]])} in the same direction "
            f"(cell {bad}: {cells[bad].tolist()}); reverse the node order of cell {bad}")
    # duplicate coordinates with a movable node
    _, pinv, pcnt = np.unique(pts, axis=0, return_inverse=True, return_counts=True)
    pinv = pinv.ravel()
    dup = pcnt[pinv] > 1
    if dup.any():
        movable_group = np.zeros(pcnt.size, bool)
        np.logical_or.at(movable_group, pinv[dup], ~fixed[dup])
        hit = np.flatnonzero(dup & movable_group[pinv])
        if hit.size:
            i = int(hit[0])
            j = int(np.flatnonzero(pinv == pinv[i])[1 if np.flatnonzero(
                pinv == pinv[i])[0] == i else 0])
            i, j = min(i, j), max(i, j)
            # a warning: a folded TFI start may put two interior nodes on one point
            # (the step at 41x41) and untangling repairs it; a barrier solver
            # refuses it anyway (J = 0: FoldedMeshError)
            warnings.warn(f"{mesh_name}: nodes {i} and {j} have the same coordinates "
                          f"{pts[i].tolist()} (at least one of them is movable)",
                          MeshWarning, stacklevel=5)
    # connected pieces (a warning)
    if m > 1 and cells.shape[1] > 1:
        from scipy.sparse import coo_matrix
        from scipy.sparse.csgraph import connected_components
        n = pts.shape[0]
        if (cells < 0).any():                  # a MixedMesh's triangles: -1 -> a node
            cells = np.where(cells < 0, cells[:, 2:3], cells)
        a = cells[:, :-1].ravel()
        b = cells[:, 1:].ravel()
        g = coo_matrix((np.ones(a.size), (a, b)), shape=(n, n))
        ncomp, label = connected_components(g, directed=False)
        used = np.zeros(n, bool)
        used[cells.ravel()] = True
        pieces = np.unique(label[used])
        if pieces.size > 1:
            first = label[cells[0, 0]]
            other = int(np.flatnonzero(used & (label != first))[0])
            warnings.warn(f"{mesh_name}: the cells form {pieces.size} disconnected pieces; "
                          f"node {other} is in another piece than node {int(cells[0, 0])}",
                          MeshWarning, stacklevel=5)


def _freeze(mesh, pts, cells, fixed, shape):
    for a in (pts, cells, fixed):
        if isinstance(a, np.ndarray):
            a.setflags(write=False)
    object.__setattr__(mesh, "points", pts)
    object.__setattr__(mesh, "cells", cells)
    object.__setattr__(mesh, "fixed", fixed)
    object.__setattr__(mesh, "shape", shape)


class _Static:
    """A numpy array as static pytree data: hashed and compared by value, so a new
    mesh with the same cells and mask hits the same compiled program."""

    __slots__ = ("array", "_hash")

    def __init__(self, array):
        self.array = array
        self._hash = hash((array.shape, array.dtype.str, array.tobytes()))

    def __hash__(self):
        return self._hash

    def __eq__(self, other):
        return (isinstance(other, _Static) and self._hash == other._hash
                and self.array.shape == other.array.shape
                and np.array_equal(self.array, other.array))


def _flatten_mesh(mesh):
    aux = mesh.__dict__.get("_aux")
    if aux is None:         # hash the topology once per mesh object
        aux = (_Static(mesh.cells), _Static(mesh.fixed), mesh.shape)
        object.__setattr__(mesh, "_aux", aux)
    return (mesh.points,), aux


def _unflatten_mesh(cls, aux, children):
    # no validation: pytree transformations pass tracers, cotangents or sentinels
    mesh = object.__new__(cls)
    cells, fixed, shape = aux
    object.__setattr__(mesh, "points", children[0])
    object.__setattr__(mesh, "cells", cells.array)
    object.__setattr__(mesh, "fixed", fixed.array)
    object.__setattr__(mesh, "shape", shape)
    object.__setattr__(mesh, "reorient", False)
    object.__setattr__(mesh, "_aux", aux)
    return mesh


@dataclass(frozen=True, eq=False)
class Mesh:
    """Base class; use :class:`QuadMesh`, :class:`TriMesh` or :class:`TetMesh`."""

    points: np.ndarray
    cells: np.ndarray
    fixed: np.ndarray = None
    shape: tuple | None = None  # (i*, j*) when the mesh came from a structured grid
    reorient: bool = field(default=True, repr=False)

    dim: ClassVar[int] = 2
    nodes_per_cell: ClassVar[int] = 4
    facets: ClassVar[np.ndarray] = np.array([[0, 1], [1, 2], [2, 3], [3, 0]])
    cell_type: ClassVar[str] = "quad"

    def __init_subclass__(cls, **kw):
        super().__init_subclass__(**kw)
        if getattr(cls, "_pytree", False):    # the class registers itself (SurfaceMesh)
            return
        jax.tree_util.register_pytree_node(cls, _flatten_mesh,
                                           lambda aux, ch: _unflatten_mesh(cls, aux, ch))

    def __post_init__(self):
        flag_arg("reorient", self.reorient)
        pts = _as_points(self.points, self.dim)
        cells = _as_cells(self.cells, self.nodes_per_cell, pts.shape[0])
        used = np.zeros(pts.shape[0], bool)
        used[cells.ravel()] = True
        traced = is_traced(pts)
        if self.reorient and not traced:
            cells = self._orient(pts, cells)
        fixed = _fixed_mask(self.fixed, lambda: boundary_edges(cells, self.facets), used)
        if self.reorient and not traced:   # reorient=False: trusted cells (with_points, ...)
            check_topology(type(self).__name__, pts, cells, self.facets, fixed,
                           self._signed_measure)
        shape = self.shape
        if shape is not None:
            shape = _check_shape(shape, max(self.dim, 2))
            if int(np.prod(shape)) != pts.shape[0]:
                raise ShapeError(f"structured shape {shape} does not match "
                                 f"{pts.shape[0]} nodes")
            n_cells = int(np.prod([s - 1 for s in shape]))
            if self.cell_type in ("quad", "hexahedron") and cells.shape[0] != n_cells:
                raise ShapeError(f"structured shape {shape} has {n_cells} cells, but "
                                 f"{cells.shape[0]} are given")
        _freeze(self, pts, cells, fixed, shape)

    # -- orientation -------------------------------------------------------
    @classmethod
    def _signed_measure(cls, pts, cells):
        """Signed area (2D) of each cell by the shoelace formula, in coordinates
        relative to the cell's first vertex: in absolute ones the products
        cancel catastrophically far from the origin (a unit grid at offset 1e10
        came out clockwise)."""
        v = pts[cells]
        v = v - v[:, :1]
        x, y = v[..., 0], v[..., 1]
        return 0.5 * (x * np.roll(y, -1, axis=1) - np.roll(x, -1, axis=1) * y).sum(1)

    @classmethod
    def _reverse(cls, cells):
        return cells[:, ::-1].copy()

    def _orient(self, pts, cells):
        # The signed areas of the cells sum to the signed area the boundary
        # encloses even when some cells are folded, so a negative total means
        # the whole mesh is numbered clockwise (e.g. the book's convention).
        if self._signed_measure(pts, cells).sum() < 0:
            warnings.warn(f"{type(self).__name__}: cells are ordered clockwise "
                          "throughout; reversed to counter-clockwise", stacklevel=4)
            return self._reverse(cells)
        return cells

    # -- conveniences ------------------------------------------------------
    @property
    def n_nodes(self) -> int:
        return self.points.shape[0]

    @property
    def n_cells(self) -> int:
        return self.cells.shape[0]

    @property
    def movable(self) -> np.ndarray:
        return ~self.fixed

    def with_points(self, points) -> "Mesh":
        """Same topology and mask, new coordinates (validated, copied; a JAX tracer
        is kept as it is, so this works inside ``jit``/``grad``)."""
        return type(self)(points, self.cells, fixed=self.fixed,
                          shape=self.shape, reorient=False)

    def with_fixed(self, fixed) -> "Mesh":
        return type(self)(self.points, self.cells, fixed=np.asarray(fixed),
                          shape=self.shape, reorient=False)

    def boundary_facets(self) -> np.ndarray:
        """Facets (edges in 2D, faces in 3D) that belong to one cell only, as rows
        of node ids in their cell's order."""
        return boundary_edges(self.cells, self.facets)

    def boundary_nodes(self) -> np.ndarray:
        """Sorted ids of nodes on facets that belong to one cell only."""
        return np.unique(self.boundary_facets())

    def grid(self) -> np.ndarray:
        """Points as an (i*, j*, d) array indexed [i-1, j-1] (structured only)."""
        if self.shape is None:
            raise ShapeError("mesh is not structured (no shape)")
        if len(self.shape) == 3:
            return points_to_grid3(self.points, self.shape)
        return points_to_grid(self.points, self.shape)

    def __repr__(self):
        s = f", shape={self.shape}" if self.shape else ""
        return (f"{type(self).__name__}(n_nodes={self.n_nodes}, n_cells={self.n_cells}, "
                f"movable={int(self.movable.sum())}{s})")


jax.tree_util.register_pytree_node(Mesh, _flatten_mesh,
                                   lambda aux, ch: _unflatten_mesh(Mesh, aux, ch))


class QuadMesh(Mesh):
    """Quadrilateral mesh in 2D; cells (m, 4) counter-clockwise."""

    @classmethod
    def structured(cls, grid, fixed=None) -> "QuadMesh":
        """From an (i*, j*, 2) array of node coordinates indexed [i-1, j-1].

        By default the boundary nodes (i = 1, i*, j = 1, j*) are fixed.
        """
        grid = np.asarray(grid)
        if grid.ndim != 3 or grid.shape[2] != 2:
            raise ShapeError(f"structured grid must have shape (i*, j*, 2), got {grid.shape}")
        shape = _check_shape(grid.shape[:2])
        return cls(grid_to_points(grid), structured_cells(shape), fixed=fixed, shape=shape)


class TriMesh(Mesh):
    """Triangle mesh in 2D; cells (m, 3) counter-clockwise."""

    nodes_per_cell = 3
    facets = np.array([[0, 1], [1, 2], [2, 0]])
    cell_type = "triangle"

    @classmethod
    def from_quads(cls, mesh: QuadMesh) -> "TriMesh":
        """Split each quad along its diagonal 0-2 (keeps the fixed mask)."""
        if not isinstance(mesh, QuadMesh):
            raise ShapeError(f"TriMesh.from_quads needs a QuadMesh, got {type(mesh).__name__}")
        c = mesh.cells
        tris = np.concatenate([c[:, [0, 1, 2]], c[:, [0, 2, 3]]])
        return cls(mesh.points, tris, fixed=mesh.fixed, reorient=False)


class TetMesh(Mesh):
    """Tetrahedral mesh in 3D; cells (m, 4) in VTK order (positive volume)."""

    dim = 3
    nodes_per_cell = 4
    facets = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]])
    cell_type = "tetra"

    @classmethod
    def _signed_measure(cls, pts, cells):
        x = pts[cells]
        return np.linalg.det(np.stack([x[:, 1] - x[:, 0], x[:, 2] - x[:, 0],
                                       x[:, 3] - x[:, 0]], axis=-1)) / 6.0

    @classmethod
    def _reverse(cls, cells):
        return cells[:, [0, 2, 1, 3]].copy()

    def _orient(self, pts, cells):
        # volumes of a tangled tet mesh need not sum to anything: only flip
        # when every tetrahedron is negative
        vol = self._signed_measure(pts, cells)
        if (vol < 0).all():
            warnings.warn("TetMesh: every tetrahedron has negative volume; "
                          "reordered to VTK orientation", stacklevel=4)
            return self._reverse(cells)
        return cells


class HexMesh(Mesh):
    """Hexahedral mesh in 3D; cells (m, 8) in VTK hexahedron order.

    Vertices 0-3 are one face, counter-clockwise seen from the opposite face
    4-7, vertex 4 joined to 0, 5 to 1, ... (:data:`gridjax.hexahedra.CUBE`).
    A cell is valid when the 24 tetrahedra of (7.5) all have positive volume
    (:func:`gridjax.is_unfolded`; :mod:`gridjax.hexahedra`).  Validation is
    that of the 2D meshes: a face shared by three cells is a
    :class:`~gridjax.errors.TopologyError`, a cell numbered inside out among
    right ones an :class:`~gridjax.errors.OrientationError` naming it, a mesh
    inside out throughout is reversed (its two 4-vertex faces swapped) with a
    warning.  Structured meshes keep their shape (i*, j*, k*) with the numbering
    of :func:`node_number3` / :func:`cell_number3`.
    """

    dim = 3
    nodes_per_cell = 8
    facets = _HEX_FACES
    cell_type = "hexahedron"

    @classmethod
    def _signed_measure(cls, pts, cells):
        """Volume: a quarter of the 24 tetrahedra's (four Kuhn decompositions)."""
        return signed_volumes(pts, cells).sum(axis=1) / 24.0

    @classmethod
    def _reverse(cls, cells):
        return cells[:, [4, 5, 6, 7, 0, 1, 2, 3]].copy()

    def _orient(self, pts, cells):
        # as for tetrahedra: a tangled mesh's volumes need not add up, so only
        # a mesh inside out in every cell is reversed
        if (self._signed_measure(pts, cells) < 0).all():
            warnings.warn("HexMesh: every hexahedron is numbered inside out; "
                          "reordered to VTK orientation", stacklevel=4)
            return self._reverse(cells)
        return cells

    @classmethod
    def structured(cls, grid, fixed=None) -> "HexMesh":
        """From an (i*, j*, k*, 3) array of node coordinates indexed [i-1, j-1, k-1].

        By default the boundary nodes (the six faces i = 1, i*, j = 1, j*,
        k = 1, k*) are fixed.
        """
        grid = np.asarray(grid)
        if grid.ndim != 4 or grid.shape[3] != 3:
            raise ShapeError("structured grid must have shape (i*, j*, k*, 3), got "
                             f"{grid.shape}")
        shape = _check_shape(grid.shape[:3], 3)
        return cls(grid3_to_points(grid), structured_hexahedra(shape), fixed=fixed,
                   shape=shape)


class LineMesh(Mesh):
    """1D grid: points (n, 1), cells (m, 2) segments oriented left to right."""

    dim = 1
    nodes_per_cell = 2
    facets = np.array([[0], [1]])
    cell_type = "line"

    @classmethod
    def _signed_measure(cls, pts, cells):
        return pts[cells[:, 1], 0] - pts[cells[:, 0], 0]

    @classmethod
    def _reverse(cls, cells):
        return cells[:, ::-1].copy()

    @classmethod
    def uniform(cls, a: float, b: float, n: int) -> "LineMesh":
        """n nodes on [a, b], ends fixed."""
        a, b = (float(real_arg(k, v, error=ShapeError)) for k, v in (("a", a), ("b", b)))
        if not a < b:
            raise ShapeError(f"LineMesh.uniform needs a < b, got a = {a}, b = {b}")
        n = count_arg("n", n, least=2, error=ShapeError, most=2 ** 31 - 1)   # int32 ids
        x = np.linspace(a, b, n)[:, None]
        return cls(x, np.stack([np.arange(n - 1), np.arange(1, n)], 1))


#: edges of a quad and of a triangle in local numbering
_QUAD_EDGES = np.array([[0, 1], [1, 2], [2, 3], [3, 0]])
_TRI_EDGES = np.array([[0, 1], [1, 2], [2, 0]])


class MixedMesh(Mesh):
    """Quadrilaterals and triangles in one 2D mesh.

    ``cells`` is (m, 4) int: the quads first (four counter-clockwise nodes), then
    the triangles (three counter-clockwise nodes and -1 in the last column).
    Keeping the two blocks in that order is what every mesh file can store
    (meshio cell blocks; Gmsh 2.2 groups elements by type), so cell data keep
    their rows through :func:`gridjax.io.write` / :func:`gridjax.io.read`.
    Build one with :meth:`from_blocks`; ``mesh.quads`` (mq, 4) and
    ``mesh.triangles`` (mt, 3) are the blocks, ``mesh.is_quad`` (m,) the mask.

    Validation is that of the other meshes (node ids, repeated nodes, a mesh
    numbered clockwise throughout is reversed with a warning), and the default
    ``fixed`` mask is the nodes of the edges used by one cell.  The simplex
    decomposition (:func:`gridjax.cells.simplices`) is the four corner triangles
    of each quad (weight 1/4, square reference) followed by the triangles
    (weight 1, equilateral reference).
    """

    nodes_per_cell = 4
    cell_type = "mixed"

    def __post_init__(self):
        flag_arg("reorient", self.reorient)
        pts = _as_points(self.points, self.dim)
        cells = self._as_mixed_cells(self.cells, pts.shape[0])
        if self.shape is not None:
            raise ShapeError("a MixedMesh is unstructured: shape must be None")
        trusted = not self.reorient or is_traced(pts)  # with_points, ...: checked cells
        if not trusted:
            cells = self._orient(pts, cells)
        used = np.zeros(pts.shape[0], bool)
        c = cells.ravel()
        used[c[c >= 0]] = True
        fixed = _fixed_mask(self.fixed, lambda: self._boundary_edges(cells), used)
        if not trusted:
            # the checks of the other meshes, on the edges of both blocks
            f, owner = self._edges_of(cells)
            check_topology("MixedMesh", pts, cells, None, fixed, self._signed_measure,
                           f=f, owner=owner)
        _freeze(self, pts, cells, fixed, None)

    # -- construction ------------------------------------------------------
    @classmethod
    def from_blocks(cls, points, quads=None, triangles=None, fixed=None,
                    reorient=True) -> "MixedMesh":
        """From a (mq, 4) quad block and a (mt, 3) triangle block (either may be
        empty); cell ids are the quads' 0..mq-1, then the triangles'."""
        q = np.zeros((0, 4), np.int64) if quads is None else np.asarray(quads)
        t = np.zeros((0, 3), np.int64) if triangles is None else np.asarray(triangles)
        for name, a, k in (("quads", q, 4), ("triangles", t, 3)):
            if a.size and not np.issubdtype(a.dtype, np.integer):
                raise ShapeError(f"{name} must be an integer array, got dtype {a.dtype}")
            if a.ndim != 2 or (a.size and a.shape[1] != k):
                raise ShapeError(f"{name} must have shape (m, {k}), got {a.shape}")
        q = q.reshape(-1, 4).astype(np.int64)
        t = t.reshape(-1, 3).astype(np.int64)
        cells = np.concatenate([q, np.c_[t, np.full(len(t), -1, np.int64)]])
        return cls(points, cells, fixed=fixed, reorient=reorient)

    @staticmethod
    def _as_mixed_cells(cells, n_nodes):
        arr = _cell_array(cells)
        if arr.size == 0:
            raise EmptyMeshError("mesh has no cells")
        if not np.issubdtype(arr.dtype, np.integer):
            raise ShapeError(f"cells must be an integer array, got dtype {arr.dtype}")
        if arr.ndim != 2 or arr.shape[1] != 4:
            raise ShapeError("MixedMesh cells must have shape (m, 4) (triangles padded "
                             f"with -1 in the last column), got {arr.shape}")
        arr = np.array(arr, dtype=np.int64)
        tri = arr[:, 3] == -1
        bad = (arr >= n_nodes) | ((arr < 0) & ~(tri[:, None] & (np.arange(4) == 3)))
        if bad.any():
            c, v = np.argwhere(bad)[0]
            raise CellIndexError(
                f"cell {c} references node {arr[c, v]}, but the mesh has nodes "
                f"0..{n_nodes - 1} (only a triangle's last column may be -1)")
        late = np.flatnonzero(~tri[1:] & tri[:-1])
        if late.size:
            raise ShapeError(
                f"cell {late[0] + 1} is a quad after triangle cell {late[0]}: a "
                "MixedMesh stores its quads first, then its triangles (use "
                "MixedMesh.from_blocks)")
        srt = np.sort(np.where(arr < 0, -1 - np.arange(4), arr), axis=1)
        dup = (srt[:, 1:] == srt[:, :-1]).any(axis=1)
        if dup.any():
            c = np.flatnonzero(dup)[0]
            raise CellIndexError(f"cell {c} repeats a node: {arr[c][arr[c] >= 0].tolist()}")
        return arr

    # -- blocks ------------------------------------------------------------
    @property
    def is_quad(self) -> np.ndarray:
        return self.cells[:, 3] >= 0

    @property
    def n_quads(self) -> int:
        return int(self.is_quad.sum())

    @property
    def quads(self) -> np.ndarray:
        return self.cells[: self.n_quads]

    @property
    def triangles(self) -> np.ndarray:
        return self.cells[self.n_quads:, :3]

    def blocks(self):
        """[("quad", (mq, 4)), ("triangle", (mt, 3))], empty blocks left out."""
        return [(t, c) for t, c in (("quad", self.quads), ("triangle", self.triangles))
                if len(c)]

    def polygons(self) -> np.ndarray:
        """(m, 4) node ids with a triangle's -1 replaced by its third node: the
        cells as (possibly degenerate) quadrilateral polygons, for drawing."""
        c = self.cells
        return np.where(c < 0, c[:, 2:3], c)

    def edges(self):
        """(E, 2) directed edges of every cell and the cell (E,) each belongs to."""
        return self._edges_of(self.cells)

    @staticmethod
    def _edges_of(cells):
        nq = int((cells[:, 3] >= 0).sum())
        e = np.concatenate([cells[:nq][:, _QUAD_EDGES].reshape(-1, 2),
                            cells[nq:, :3][:, _TRI_EDGES].reshape(-1, 2)])
        owner = np.concatenate([np.repeat(np.arange(nq), 4),
                                np.repeat(np.arange(nq, len(cells)), 3)])
        return e, owner

    @staticmethod
    def _boundary_edges(cells):
        quad = cells[:, 3] >= 0
        e = np.concatenate([cells[quad][:, _QUAD_EDGES].reshape(-1, 2),
                            cells[~quad][:, _TRI_EDGES].reshape(-1, 2)])
        key = np.sort(e, axis=1)
        _, inv, cnt = np.unique(key, axis=0, return_inverse=True, return_counts=True)
        return e[cnt[inv.ravel()] == 1]

    def boundary_facets(self) -> np.ndarray:
        return self._boundary_edges(self.cells)

    # -- orientation -------------------------------------------------------
    @classmethod
    def _signed_measure(cls, pts, cells):
        """Shoelace areas; a triangle's -1 is its first node again (zero edge)."""
        c = np.where(cells < 0, cells[:, :1], cells)
        return Mesh._signed_measure(pts, c)

    @classmethod
    def _reverse(cls, cells):
        return np.where((cells[:, 3] >= 0)[:, None], cells[:, ::-1],
                        cells[:, [2, 1, 0, 3]]).copy()

    def with_points(self, points) -> "MixedMesh":
        return MixedMesh(points, self.cells, fixed=self.fixed, reorient=False)

    def with_fixed(self, fixed) -> "MixedMesh":
        return MixedMesh(self.points, self.cells, fixed=np.asarray(fixed), reorient=False)

    def __repr__(self):
        return (f"MixedMesh(n_nodes={self.n_nodes}, quads={self.n_quads}, "
                f"triangles={self.n_cells - self.n_quads}, movable={int(self.movable.sum())})")
