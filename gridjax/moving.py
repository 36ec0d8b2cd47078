"""Moving grids (chapter 14 of Ivanenko's lectures): follow a moving boundary by
re-optimising the interior with the barrier method at every time step.

"At each time step the boundary nodes are given new positions; the interior
grid is recomputed by the variational barrier method starting from the grid of
the previous step" (14.3).  The barrier needs an unfolded start, and the old
interior with the new boundary may fold (a boundary node moving past its
neighbours' cells).  So each step

1. extends the boundary displacement into the interior harmonically (the graph
   Laplacian of the mesh edges, a sparse solve): on a smooth motion this is
   nearly the new grid already;
2. if that start folds, moves the boundary part of the way (half, a quarter, ...)
   -- the barrier's step halving applied to the boundary motion -- optimises,
   and goes on from there until the boundary is where it must be;
3. minimises the functional (default: harmonic (4.12)) from that start.

The grid never folds: every optimisation starts unfolded and the solvers keep it
so.  Iterations and sub-steps per time step are reported.
"""
from __future__ import annotations

import dataclasses
import time

import numpy as np

from .cells import is_unfolded
from .errors import FoldedMeshError, GridError, NonFiniteError, ShapeError, count_arg, real_array
from .mesh import Mesh
from .solvers import optimize

__all__ = ["MoveResult", "move_boundary", "track_boundary", "harmonic_extension"]


@dataclasses.dataclass(frozen=True)
class MoveResult:
    """One time step: ``mesh`` (the new grid), ``iterations`` (solver iterations,
    all sub-steps), ``substeps`` (1 when the extended start did not fold),
    ``converged`` (every sub-step's solve), ``seconds``."""
    mesh: Mesh
    iterations: int
    substeps: int
    converged: bool
    seconds: float


def _edges(mesh):
    cells = np.asarray(mesh.cells)
    k = cells.shape[1]
    if mesh.dim == 2 or k in (3, 4):
        e = np.stack([cells, np.roll(cells, -1, axis=1)], -1).reshape(-1, 2)
    else:                                        # tets and hexes: every vertex pair
        i, j = np.triu_indices(k, 1)
        e = np.stack([cells[:, i], cells[:, j]], -1).reshape(-1, 2)
    return np.unique(np.sort(e, 1), axis=0)


def harmonic_extension(mesh: Mesh, displacement) -> np.ndarray:
    """(n, d) displacement equal to ``displacement`` at the fixed nodes and
    discrete-harmonic (graph Laplacian of the mesh edges) at the movable ones."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    if not isinstance(mesh, Mesh):
        raise GridError(f"harmonic_extension needs a gridjax Mesh, got {type(mesh).__name__}")
    d = real_array("displacement", displacement)
    if d.shape != mesh.points.shape:
        raise ShapeError(f"displacement must be {mesh.points.shape} (one vector per node), "
                         f"got {d.shape}")
    fixed_d = d[~np.asarray(mesh.movable)]
    if not np.isfinite(fixed_d).all():
        node = int(np.flatnonzero(~np.asarray(mesh.movable))[
            np.flatnonzero(~np.isfinite(fixed_d).all(1))[0]])
        raise NonFiniteError(f"displacement of fixed node {node} is not finite")
    n = mesh.n_nodes
    e = _edges(mesh)
    A = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    A = (A + A.T).tocsr()
    L = sp.diags(np.asarray(A.sum(1)).ravel()) - A
    mov = np.asarray(mesh.movable)
    fix = ~mov
    out = np.where(fix[:, None], d, 0.0)
    if mov.any():
        Lmm = L[mov][:, mov].tocsc()
        out[mov] = spla.splu(Lmm).solve(-(L[mov][:, fix] @ d[fix]))
    return out


def _check_boundary(mesh, boundary):
    b = real_array("boundary", boundary)
    fixed = ~np.asarray(mesh.movable)
    nf = int(fixed.sum())
    if b.shape == mesh.points.shape:
        b = b[fixed]
    if b.shape != (nf, mesh.points.shape[1]):
        raise ShapeError(f"boundary must give the {nf} fixed nodes' positions "
                         f"({nf}, {mesh.points.shape[1]}) or all points "
                         f"{mesh.points.shape}, got {b.shape}")
    bad = np.flatnonzero(~np.isfinite(b).all(axis=1))
    if bad.size:
        node = int(np.flatnonzero(fixed)[bad[0]])
        raise NonFiniteError(f"new position of boundary node {node} is not finite")
    return b


def move_boundary(mesh: Mesh, boundary, functional=None, *, solver: str = "newton",
                  tol: float = 1e-8, max_iter: int = 500, max_halvings: int = 12,
                  **options) -> MoveResult:
    """One time step of a moving grid: the fixed nodes of ``mesh`` go to
    ``boundary`` (their new positions, (n_fixed, d) in node order, or (n, d) of
    which the fixed rows are used), the interior follows by minimising
    ``functional`` warm-started from ``mesh``.  See the module docstring."""
    if not isinstance(mesh, Mesh):
        raise GridError(f"move_boundary needs a gridjax Mesh, got {type(mesh).__name__}")
    if not is_unfolded(mesh):
        raise FoldedMeshError("move_boundary needs an unfolded grid to start from: "
                              "use gj.untangle first")
    max_halvings = count_arg("max_halvings", max_halvings, least=0, most=60)   # 2^-60: nothing left
    t0 = time.perf_counter()
    fixed = ~np.asarray(mesh.movable)
    target = _check_boundary(mesh, boundary)
    full = np.zeros_like(mesh.points)
    full[fixed] = target - mesh.points[fixed]
    delta = harmonic_extension(mesh, full)        # the whole step, extended
    cur, done, frac = mesh, 0.0, 1.0
    iters, sub, converged = 0, 0, True
    while done < 1.0:
        frac = min(frac, 1.0 - done)
        for _ in range(max_halvings + 1):
            # from the current grid: the rest of the step's boundary motion
            # (exact target at the end), the interior by the extension
            p = cur.points + (frac / (1.0 - done)) * _remaining(cur, mesh, target, delta,
                                                                 done)
            if done + frac >= 1.0 - 1e-12:
                p[fixed] = target                # bit-exact boundary at the end
            start = cur.with_points(p)
            if is_unfolded(start):
                break
            frac *= 0.5
        else:
            raise FoldedMeshError(
                f"move_boundary: the boundary motion folds the grid even in steps of "
                f"{frac:.3g} of the time step (node motion too large for the cells "
                "around it); refine the time step")
        res = optimize(start, functional, solver=solver, tol=tol, max_iter=max_iter,
                       **options)
        cur = res.mesh
        iters += int(res.iterations)
        converged &= bool(res.converged)
        sub += 1
        done = done + frac if done + frac < 1.0 - 1e-12 else 1.0
        frac = min(2.0 * frac, 1.0)              # grow again after a halving
    return MoveResult(cur, iters, sub, converged, time.perf_counter() - t0)


def _remaining(cur, mesh, target, delta, done):
    """The displacement from ``cur`` that ends the step: exact at the fixed nodes,
    the harmonic extension's remainder inside."""
    fixed = ~np.asarray(mesh.movable)
    rest = (1.0 - done) * delta
    rest[fixed] = target - cur.points[fixed]
    return rest


def track_boundary(mesh: Mesh, boundaries, functional=None, **options):
    """Follow a sequence of boundary positions (an iterable of what
    :func:`move_boundary` takes); returns the list of :class:`MoveResult`, one per
    time step, each grid warm-started from the previous one."""
    if isinstance(boundaries, (str, bytes)) or not hasattr(boundaries, "__iter__"):
        raise ShapeError(f"track_boundary needs an iterable of boundary positions (one "
                         f"per time step), got {type(boundaries).__name__}")
    out, cur = [], mesh
    for b in boundaries:
        r = move_boundary(cur, b, functional, **options)
        out.append(r)
        cur = r.mesh
    return out

