"""Point location and bilinear evaluation on a quadrilateral grid (chapter 11's
isoparametric elements, read backwards).

:func:`locate` finds, for every query point, a cell of the mesh that holds it and
its parametric coordinates (xi, eta) in the unit square of 11.1, by inverting
the bilinear map x(xi, eta) = sum_a N_a(xi, eta) x_a with Newton's method; the
candidate cells of a point are those around its nearest nodes (a k-d tree).
:func:`evaluate` interpolates nodal values there, :func:`gradient_at` gives the
physical gradient of the bilinear interpolant (11.1).  Comparing a solution
with a reference computed on another, finer grid of the same domain needs
exactly this (chapter 13's accuracy claim; any grid-convergence study).

Vectorised NumPy/SciPy on the host: this is post-processing, not a hot path of
the grid solvers, and nothing here is differentiated.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..errors import NonFiniteError, ShapeError, count_arg, real_array
from ..mesh import QuadMesh
from .assembly import _check_mesh
from .reference import _shape

__all__ = ["Location", "locate", "evaluate", "gradient_at"]


class Location(NamedTuple):
    """``cell`` (p,) int, ``xi``, ``eta`` (p,) in [0, 1], and ``outside`` (p,):
    how far (in parameter units) the point lay outside its cell before (xi, eta)
    were clamped to the unit square; 0 for a point inside the mesh."""
    cell: np.ndarray
    xi: np.ndarray
    eta: np.ndarray
    outside: np.ndarray


def _node_cells(cells, n):
    """(n, k) cells around each node, padded with -1."""
    m = cells.shape[0]
    node = cells.reshape(-1)
    owner = np.repeat(np.arange(m), cells.shape[1])
    order = np.argsort(node, kind="stable")
    node, owner = node[order], owner[order]
    count = np.bincount(node, minlength=n)
    start = np.concatenate([[0], np.cumsum(count)[:-1]])
    out = np.full((n, max(int(count.max()), 1)), -1, dtype=np.int64)
    out[node, np.arange(node.size) - start[node]] = owner
    return out


def _invert(X, Y, px, py, iters=30):
    """(xi, eta) with x(xi, eta) = p in cells (X, Y) (..., 4), by Newton from the
    centre; the iteration converges quadratically on convex cells."""
    xi = np.full(px.shape, 0.5)
    eta = np.full(px.shape, 0.5)
    for _ in range(iters):
        N, Nx, Ne = _shape(xi, eta)
        rx = (N * X).sum(-1) - px
        ry = (N * Y).sum(-1) - py
        a, b = (Nx * X).sum(-1), (Ne * X).sum(-1)
        c, d = (Nx * Y).sum(-1), (Ne * Y).sum(-1)
        det = a * d - b * c
        det = np.where(det == 0, 1.0, det)
        dxi = (d * rx - b * ry) / det
        deta = (-c * rx + a * ry) / det
        # a step may leave the cell on the way; keep it bounded so that Newton on a
        # far candidate cannot overflow (that candidate is rejected anyway)
        xi = np.clip(xi - dxi, -4.0, 5.0)
        eta = np.clip(eta - deta, -4.0, 5.0)
    return xi, eta


def locate(mesh: QuadMesh, points, *, neighbours: int = 8) -> Location:
    """Cell and parametric coordinates of each of ``points`` (p, 2) in ``mesh``.

    A point outside the mesh (e.g. a node of another grid of the same contour,
    a rounding error outside a boundary chord) gets the nearest candidate cell
    and (xi, eta) clamped to the unit square; ``Location.outside`` says by how
    much.  ``neighbours``: how many nearest nodes supply candidate cells.
    """
    from scipy.spatial import cKDTree

    _check_mesh(mesh)
    k = count_arg("neighbours", neighbours, least=1, error=ShapeError)
    p = real_array("points", points)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ShapeError(f"points must be (p, 2), got shape {p.shape}")
    bad = np.flatnonzero(~np.isfinite(p).all(axis=1))
    if bad.size:
        raise NonFiniteError(f"point {int(bad[0])} is not finite: {p[bad[0]]}")
    x, cells = np.asarray(mesh.points), np.asarray(mesh.cells)
    k = min(k, x.shape[0])
    _, near = cKDTree(x).query(p, k=k)
    near = near.reshape(len(p), k)
    cand = _node_cells(cells, x.shape[0])[near].reshape(len(p), -1)     # (p, C)
    valid = cand >= 0
    cc = np.where(valid, cand, 0)
    X, Y = x[cells[cc], 0], x[cells[cc], 1]                             # (p, C, 4)
    xi, eta = _invert(X, Y, p[:, 0:1], p[:, 1:2])
    out = np.maximum.reduce([-xi, xi - 1, -eta, eta - 1, np.zeros_like(xi)])
    out = np.where(valid, out, np.inf)
    best = np.argmin(out, axis=1)
    r = np.arange(len(p))
    return Location(cc[r, best], np.clip(xi[r, best], 0, 1), np.clip(eta[r, best], 0, 1),
                    out[r, best])


def _where(mesh, points, where):
    """A :class:`Location`: ``where`` if given (checked), else ``locate(points)``."""
    if where is None:
        return locate(mesh, points)
    if not isinstance(where, Location):
        raise ShapeError(f"where must be a Location from gridjax.fem.locate, got "
                         f"{type(where).__name__}")
    return where


def _nodal(mesh, values):
    v = real_array("values", values)
    if v.shape[:1] != (mesh.n_nodes,):
        raise ShapeError(f"values must have one row per node ({mesh.n_nodes}), "
                         f"got shape {v.shape}")
    return v


def evaluate(mesh: QuadMesh, values, points=None, *, where: Location | None = None):
    """The bilinear interpolant of nodal ``values`` (n, ...) at ``points`` (or at a
    :class:`Location` from :func:`locate`)."""
    _check_mesh(mesh)
    v = _nodal(mesh, values)
    loc = _where(mesh, points, where)
    N, _, _ = _shape(loc.xi, loc.eta)                                  # (p, 4)
    V = v[np.asarray(mesh.cells)[loc.cell]]                            # (p, 4, ...)
    return np.einsum("pa,pa...->p...", N, V)


def gradient_at(mesh: QuadMesh, values, points=None, *, where: Location | None = None):
    """(p, 2) physical gradient (u_x, u_y) of the bilinear interpolant of nodal
    ``values`` (n,) at ``points`` (or a :class:`Location`), by the formulas of 11.1:
    u_x = (u_xi y_eta - u_eta y_xi) / J, u_y = (-u_xi x_eta + u_eta x_xi) / J."""
    _check_mesh(mesh)
    v = _nodal(mesh, values)
    if v.ndim != 1:
        raise ShapeError(f"gradient_at takes one value per node, got shape {v.shape}")
    loc = _where(mesh, points, where)
    _, Nx, Ne = _shape(loc.xi, loc.eta)
    c = np.asarray(mesh.cells)[loc.cell]
    X, Y, U = mesh.points[c, 0], mesh.points[c, 1], v[c]
    xx, xe = (Nx * X).sum(-1), (Ne * X).sum(-1)
    yx, ye = (Nx * Y).sum(-1), (Ne * Y).sum(-1)
    ux, ue = (Nx * U).sum(-1), (Ne * U).sum(-1)
    J = xx * ye - xe * yx
    return np.stack([(ux * ye - ue * yx) / J, (-ux * xe + ue * xx) / J], -1)


def centres(mesh: QuadMesh) -> Location:
    """The :class:`Location` of every cell's centre, x(1/2, 1/2) (14.8)."""
    m = len(mesh.cells)
    return Location(np.arange(m), np.full(m, 0.5), np.full(m, 0.5), np.zeros(m))


def cell_areas(mesh: QuadMesh) -> np.ndarray:
    """(m,) area of every (bilinear) cell: half the cross product of its diagonals."""
    c = np.asarray(mesh.cells)
    X, Y = mesh.points[c, 0], mesh.points[c, 1]
    return 0.5 * ((X[:, 2] - X[:, 0]) * (Y[:, 3] - Y[:, 1])
                  - (X[:, 3] - X[:, 1]) * (Y[:, 2] - Y[:, 0]))


__all__ += ["centres", "cell_areas"]


def edge_cells(mesh: QuadMesh):
    """Every edge once: (edges (E, 2) node ids, counter-clockwise as seen from
    ``left``; ``left`` (E,) the cell that lists it first; ``right`` (E,) the cell
    on the other side, -1 on the boundary).  The outward normal of ``left``
    times the length is (dy, -dx) of the edge."""
    c = np.asarray(mesh.cells)
    e = np.stack([c, np.roll(c, -1, axis=1)], -1).reshape(-1, 2)
    owner = np.repeat(np.arange(len(c)), c.shape[1])
    _, inv = np.unique(np.sort(e, 1), axis=0, return_inverse=True)
    inv = inv.ravel()
    order = np.argsort(inv, kind="stable")
    srt = inv[order]
    starts = np.r_[0, np.flatnonzero(np.diff(srt)) + 1]
    ends = np.r_[starts[1:], len(srt)]
    first = order[starts]
    right = np.where(ends - starts == 2, owner[order[np.minimum(starts + 1, len(srt) - 1)]], -1)
    return e[first], owner[first], right


__all__ += ["edge_cells"]
