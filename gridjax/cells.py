"""Simplex decompositions of cells and the discrete Jacobian positivity test.

Every element is split into simplices whose local Jacobians are what the
functionals see (DESIGN.md):

* quadrilateral: the four corner triangles (k, k+1, k-1), weight 1/4 each; the
  doubled area J_k of corner k is the discrete Jacobian of (3.9)/(3.10),
  J_k = (x_{k+1} - x_k) x (x_{k-1} - x_k) in our counter-clockwise order
  (the book's (x_{k-1}-x_k)(y_{k+1}-y_k) - ... in its clockwise order);
* triangle: itself, mapped from the equilateral reference (Introduction, 9.2);
* tetrahedron: itself, mapped from the regular tetrahedron;
* hexahedron: the 24 tetrahedra of (7.5), two per cube edge, weight 1/24 each
  (7.9), mapped from the unit cube (:mod:`gridjax.hexahedra`): J_k is six
  times a tetrahedron's volume with the book's sign for its right- or
  left-handed path, and the local Jacobian the gradient of the affine map
  from the cube, the identity on the unit cube;
* segment (d = 1): itself.

A simplex is stored as its vertex ids with the *corner* vertex first; the local
Jacobian is the matrix A whose columns are the edges from the corner,
A = [x_1 - x_0, ..., x_d - x_0], and det A > 0 is the positivity condition.
The bilinear map of a quad is one-to-one iff all four J_k > 0 (Theorem 3.8).
"""
from __future__ import annotations

from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np

from . import hexahedra, small
from .errors import ShapeError, flag_arg
from .mesh import Mesh

#: corner triangles of a quad in local numbering: (k, k+1, k-1)
QUAD_CORNERS = np.array([[0, 1, 3], [1, 2, 0], [2, 3, 1], [3, 0, 2]])

#: reference edge matrices (columns = edges from the corner vertex)
REFERENCE = {
    "quad": np.eye(2),
    "triangle": np.array([[1.0, 0.5], [0.0, np.sqrt(3.0) / 2.0]]),
    "tetra": np.array([[1.0, 0.5, 0.5],
                       [0.0, np.sqrt(3.0) / 2.0, np.sqrt(3.0) / 6.0],
                       [0.0, 0.0, np.sqrt(2.0 / 3.0)]]),
    "line": np.eye(1),
}


@dataclass(frozen=True)
class Simplices:
    """The simplex decomposition of a mesh, the only thing the assembly sees.

    nodes:     (S, d+1) node ids, corner vertex first
    cell:      (S,) id of the cell each simplex came from (for messages)
    weight:    (S,) quadrature weight (1/4 for quad corners, 1 otherwise)
    reference: (S, d, d) reference edge matrix C (target shape); the local
               Jacobian of the map reference -> physical is A C^{-1}
    """

    nodes: np.ndarray
    cell: np.ndarray
    weight: np.ndarray
    reference: np.ndarray

    @property
    def dim(self) -> int:
        return self.nodes.shape[1] - 1

    def __len__(self):
        return self.nodes.shape[0]

    def active(self, fixed: np.ndarray) -> np.ndarray:
        """Simplices with at least one movable vertex.

        Terms that depend on no movable node are dropped (end of 4.5): a cell
        whose boundary corner angle is >= pi cannot be repaired, and must not
        block the solver.
        """
        return (~np.asarray(fixed))[self.nodes].any(axis=1)

    def subset(self, keep: np.ndarray) -> "Simplices":
        keep = np.asarray(keep)
        return Simplices(self.nodes[keep], self.cell[keep], self.weight[keep],
                         self.reference[keep])


def corner_triangles(cells: np.ndarray) -> np.ndarray:
    """(m, 4, 3) node ids of the corner triangles (k, k+1, k-1) of each quad."""
    c = np.asarray(cells)
    if c.ndim != 2 or c.shape[1] != 4 or c.dtype.kind not in "iu":
        raise ShapeError(f"corner_triangles needs (m, 4) integer quad cells, got "
                         f"{c.dtype} of shape {c.shape}")
    return c[:, QUAD_CORNERS]


def simplices(mesh: Mesh) -> Simplices:
    """Decompose ``mesh`` into weighted simplices with their reference shapes."""
    if not isinstance(mesh, Mesh):
        raise ShapeError(f"simplices needs a gridjax Mesh, got {type(mesh).__name__}")
    cells = mesh.cells
    m = cells.shape[0]
    if mesh.cell_type == "mixed":
        return _mixed_simplices(mesh)
    if mesh.cell_type == "quad":
        nodes = corner_triangles(cells).reshape(-1, 3)
        cell = np.repeat(np.arange(m), 4)
        weight = np.full(nodes.shape[0], 0.25)
    elif mesh.cell_type == "hexahedron":
        return hexahedron_tetrahedra(cells)
    else:
        nodes = cells.copy()
        cell = np.arange(m)
        weight = np.ones(m)
    ref = np.broadcast_to(REFERENCE[mesh.cell_type], (nodes.shape[0],) +
                          REFERENCE[mesh.cell_type].shape)
    return Simplices(nodes, cell, weight, ref)


def hexahedron_tetrahedra(cells, table="tets24") -> Simplices:
    """The tetrahedra of hexahedral ``cells`` (m, 8): ``"tets24"`` the 24 of
    (7.5), weight 1/24 (7.9); ``"corners"`` the 8 corner tetrahedra, weight 1/8
    (the hexahedron energy density of 9.7).  Cell-major: cell c owns rows
    c T ... (c + 1) T - 1."""
    verts, ref = {"tets24": (hexahedra.TETRAHEDRA, hexahedra.TETRAHEDRA_REFERENCE),
                  "corners": (hexahedra.CORNERS, hexahedra.CORNERS_REFERENCE)}[table]
    cells = np.asarray(cells)
    m, t = cells.shape[0], verts.shape[0]
    nodes = cells[:, verts].reshape(-1, 4)
    return Simplices(nodes, np.repeat(np.arange(m), t), np.full(m * t, 1.0 / t),
                     np.broadcast_to(ref[None], (m, t, 3, 3)).reshape(-1, 3, 3))


def _mixed_simplices(mesh) -> Simplices:
    """Quads' corner triangles (weight 1/4, square reference), then the triangles
    (weight 1, equilateral reference); ``cell`` holds the mixed cell ids."""
    nq = mesh.n_quads
    q = corner_triangles(mesh.quads).reshape(-1, 3)
    t = mesh.triangles
    nodes = np.concatenate([q, t])
    cell = np.concatenate([np.repeat(np.arange(nq), 4), np.arange(nq, mesh.n_cells)])
    weight = np.concatenate([np.full(len(q), 0.25), np.ones(len(t))])
    ref = np.concatenate([np.broadcast_to(REFERENCE["quad"], (len(q), 2, 2)),
                          np.broadcast_to(REFERENCE["triangle"], (len(t), 2, 2))])
    return Simplices(nodes, cell, weight, ref)


def metric_owners(mesh, simp: Simplices):
    """Nodes whose adaptive metric a simplex averages, and nodes it gives its
    nodal derivative to (5.19, 5.3.4): a quad's corner triangle uses its corner
    node only, a triangle or tetrahedron all its vertices.

    Returns ``(metric_nodes, deriv_owners)``, equal except in a
    :class:`~gridjax.mesh.MixedMesh`, where both are (S, 3): a corner triangle's
    metric row repeats its corner (the mean is the corner's metric) and its
    derivative row pads the corner with ``n_nodes`` (dropped by ``segment_sum``).
    """
    if mesh.cell_type == "quad":
        own = simp.nodes[:, :1]
        return own, own
    if mesh.cell_type != "mixed":
        return simp.nodes, simp.nodes
    corner = np.arange(len(simp)) < 4 * mesh.n_quads
    c0 = simp.nodes[:, :1]
    metric = np.where(corner[:, None], c0, simp.nodes)
    deriv = np.where(corner[:, None], np.c_[c0, np.full((len(simp), 2), mesh.n_nodes)],
                     simp.nodes)
    return metric, deriv


def edge_matrices(x, nodes):
    """A = [x_1 - x_0, ..., x_d - x_0] for every simplex: (S, d, d), edges as columns."""
    xs = x[nodes]                       # (S, d+1, d)
    return jnp.swapaxes(xs[:, 1:] - xs[:, :1], 1, 2)


def simplex_jacobians(x, nodes, xp=jnp):
    """det A of every simplex (doubled area J_k in 2D, 6x volume in 3D).

    Gathers one coordinate column at a time ((S,) arrays): on XLA CPU this is
    several times faster than gathering (S, d+1, d) blocks.  ``xp=np`` computes
    the same arithmetic in NumPy (:func:`host_jacobians`).
    """
    x = xp.asarray(x)
    nodes = xp.asarray(nodes)
    d = x.shape[1]
    cols = [x[:, i] for i in range(d)]
    e = [[cols[i][nodes[:, c + 1]] - cols[i][nodes[:, 0]] for c in range(d)]
         for i in range(d)]                       # e[i][c] = A[i, c]
    return small.det(e)


def host_jacobians(x, nodes) -> np.ndarray:
    """:func:`simplex_jacobians` in NumPy, for checks on concrete points: the
    same arithmetic without JAX's op-by-op dispatch, which compiles a small
    program for every operation and every new mesh size (~0.3-0.7 s per shape)."""
    return simplex_jacobians(np.asarray(x, dtype=np.float64), nodes, xp=np)


def _jacobians_np(mesh: Mesh):
    if not isinstance(mesh, Mesh):
        from .errors import GridError
        raise GridError(f"the discrete Jacobians (3.9) need a gridjax Mesh, "
                        f"got {type(mesh).__name__}")
    s = simplices(mesh)
    return s, host_jacobians(mesh.points, s.nodes)


def corner_jacobians(mesh: Mesh) -> np.ndarray:
    """Per cell, the discrete Jacobians of its simplices: (m, 4) J_k for quads
    (3.9)/(3.10), (m, 1) for triangles and tetrahedra, (m, 24) for hexahedra
    (7.5, in the order of :data:`gridjax.hexahedra.TETRAHEDRA`); (m, 4) for a
    :class:`~gridjax.mesh.MixedMesh`, a triangle's row [J, inf, inf, inf]."""
    s, j = _jacobians_np(mesh)
    if mesh.cell_type == "mixed":       # triangles' rows padded with +inf
        out = np.full((mesh.n_cells, 4), np.inf)
        nq = mesh.n_quads
        out[:nq] = j[:4 * nq].reshape(nq, 4)
        out[nq:, 0] = j[4 * nq:]
        return out
    return j.reshape(mesh.n_cells, -1)


def min_jacobian(mesh: Mesh, *, active_only: bool = False) -> float:
    """Smallest J_k over the simplex decomposition.

    ``active_only`` ignores simplices with no movable vertex (they cannot
    change, see :meth:`Simplices.active`).
    """
    s, j = _jacobians_np(mesh)
    if flag_arg("active_only", active_only):
        a = s.active(mesh.fixed)
        j = j[a] if a.any() else j
    return float(j.min())


def count_folded(mesh: Mesh, *, active_only: bool = False) -> int:
    """Number of simplices with J_k <= 0."""
    s, j = _jacobians_np(mesh)
    if flag_arg("active_only", active_only):
        j = j[s.active(mesh.fixed)]
    return int((j <= 0).sum())


def folded_cells(mesh: Mesh) -> np.ndarray:
    """Ids of cells having at least one simplex with J_k <= 0."""
    return np.flatnonzero((corner_jacobians(mesh) <= 0).any(axis=1))


def is_unfolded(mesh: Mesh, *, active_only: bool = False) -> bool:
    """True iff every simplex of the decomposition has J_k > 0 (3.10; for
    hexahedra the 24 tetrahedra of 7.5)."""
    return count_folded(mesh, active_only=active_only) == 0


def boundary_crossings(mesh: Mesh, block: int = 512) -> np.ndarray:
    """Pairs of boundary edges of a 2D mesh that cross each other (a proper
    intersection of two edges sharing no node), as rows (a0, a1, b0, b1) of node
    ids.  A mesh whose fixed boundary polygon crosses itself has no unfolded
    position of its interior nodes.  Vectorised over blocks of edges (O(m^2)
    orientation tests, m the number of boundary edges)."""
    if mesh.dim != 2:
        return np.zeros((0, 4), np.int64)
    e = mesh.boundary_facets()
    p = np.asarray(mesh.points)
    a, b = p[e[:, 0]], p[e[:, 1]]

    def orient(p0, p1, q):
        return np.sign((p1[..., 0] - p0[..., 0]) * (q[..., 1] - p0[..., 1])
                       - (p1[..., 1] - p0[..., 1]) * (q[..., 0] - p0[..., 0]))

    out = []
    for s in range(0, len(e), block):
        A, B = a[s:s + block, None], b[s:s + block, None]
        hit = (orient(A, B, a[None]) * orient(A, B, b[None]) < 0) & \
              (orient(a[None], b[None], A) * orient(a[None], b[None], B) < 0)
        i, j = np.nonzero(hit)
        i = i + s
        keep = i < j
        out.append(np.concatenate([e[i[keep]], e[j[keep]]], axis=1))
    return np.concatenate(out) if out else np.zeros((0, 4), np.int64)
