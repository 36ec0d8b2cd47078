"""Newton with the exact sparse Hessian: AMG-preconditioned CG or sparse factorisations (CPU).

The Hessian of the discrete functional I^h = sum_s w_s F(J_s) is the sum of
the simplices' small Hessians with respect to their own vertex coordinates
((k d) x (k d), k = d + 1 vertices): :func:`gridjax.assemble.simplex_hessians`
gets them by autodiff (no hand derivation, no colouring), and one scatter
with a pattern computed once per mesh (:func:`hessian_pattern`) adds them into
the block-sparse (d x d blocks) matrix of the movable nodes.  Each Newton
iteration then

1. evaluates energy, residual, the nodal blocks (for the scale-free stopping
   rule shared by every solver) and the Hessian blocks in one jitted call;
2. solves H p = -R on the host (:class:`Linear`) by truncated CG on the exact
   sparse H (Steihaug: a descent direction also where H is indefinite), to the
   forcing tolerance min(1e-2, residual) (an inexact Newton step that becomes
   exact as the run converges), preconditioned by

   * ``"amg"``: one smoothed-aggregation V-cycle (pyamg), first of the scalar
     matrix S_pq = tr(H_pq) / d on each coordinate
     (:func:`component_laplacian`: near a mildly distorted optimum H is close
     to d copies of that Laplacian), and once that has failed CG of the
     coupled block matrix H with the translations as near-null space;
   * ``"cholmod"`` / ``"superlu"``: a sparse Cholesky factorisation
     (CHOLMOD through ``cholespy``; SciPy's SuperLU in symmetric mode with
     diagonal pivots, whose pivots give the inertia) of H + beta diag(H), beta
     = 0, 1e-3, 1e-2, ... the first that is positive definite (a modified
     Newton step, Nocedal & Wright 3.4) -- exact when fresh, superlinear in N.

   The preconditioner is kept across iterations (H changes little in Newton's
   region) and rebuilt when CG runs out of ``max_steps``; failing everything
   the direction is the book's block-Jacobi step.  Known limit: truncated CG
   takes no negative-curvature step, so on a non-convex functional the
   ``"amg"`` path (like the matrix-free Newton-Krylov) can stop at a saddle
   point where the modified factorisations find a minimum
   (tests/test_sparse_newton.py shows one);
3. takes the barrier step halving with Armijo's test
   (:func:`gridjax.solvers.line_search.barrier_armijo`): never a folded iterate.

The run loops over iterations in Python (one iteration per driver chunk:
progress, Ctrl-C, NaN handling and the history as for every solver,
:mod:`gridjax.solvers.driver`); the matrix-free Newton-Krylov of
:mod:`gridjax.solvers.gradient_based` stays the path for GPUs, ``devices=``
and ``jax.jit``.  Measured side by side with MFEM's TMOP in
``benchmarks/bench_newton.py``.
"""
from __future__ import annotations

import contextlib
import os
import time
from functools import partial
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .. import assemble as asm
from ..errors import GridError
from .block_jacobi import COLUMNS, residual_numbers, solve_blocks
from .drive import check_unfolded_start
from .driver import Chunk, run_chunks
from .line_search import barrier_armijo
from .result import from_outcome

#: movable nodes from which ``linear_solver="auto"`` takes this path on a CPU
#: (measured, 2 cores: at 129^2 = 16k movable nodes AMG-CG and the matrix-free
#: Newton-Krylov take the same time on the perturbed square and AMG-CG twice as
#: long on the horseshoe; at 257^2 AMG-CG is 3.5x / 1.3x faster)
MIN_NODES = 30_000

#: shifts beta of H + beta diag(H) tried when H is not positive definite
SHIFTS = (0.0, 1e-3, 1e-2, 1e-1, 1.0, 10.0, 100.0)


class Pattern(NamedTuple):
    """Where the simplices' Hessian blocks go in the block-sparse (BSR) matrix of
    the movable nodes (host arrays; d x d blocks, node-major unknowns)."""

    blocks: np.ndarray    # (S*k*k,) block id of vertex pair (a, b) of simplex s; n_blocks
    #                       where a node is fixed (dropped by the scatter)
    indptr: np.ndarray    # block-row pointers, (n_mov + 1,)
    indices: np.ndarray   # block-column (movable node) ids, (n_blocks,)
    n_mov: int            # movable nodes
    d: int

    @property
    def n_blocks(self) -> int:
        return len(self.indices)

    @property
    def n_dof(self) -> int:
        return self.n_mov * self.d


def hessian_pattern(nodes, movable, d) -> Pattern:
    """The BSR pattern of the Hessian over the movable nodes.

    Coordinate i of the q-th movable node is unknown q*d + i; the d x d block
    (a, b) of simplex s goes to block row q(nodes[s, a]), block column
    q(nodes[s, b]), and is dropped where either node is fixed.  Sorting works
    on node pairs (k^2 per simplex), not on the (k d)^2 scalar entries.
    """
    nodes = np.asarray(nodes)
    S, k = nodes.shape
    mov = np.flatnonzero(np.asarray(movable))
    q = np.full(len(movable), -1, np.int64)
    q[mov] = np.arange(mov.size)
    qn = q[nodes]                                                 # (S, k)
    rows = np.broadcast_to(qn[:, :, None], (S, k, k)).reshape(-1)
    cols = np.broadcast_to(qn[:, None, :], (S, k, k)).reshape(-1)
    keep = (rows >= 0) & (cols >= 0)
    key = rows * mov.size + cols
    uniq, inv = np.unique(key[keep], return_inverse=True)
    blocks = np.full(S * k * k, uniq.size, np.int64)
    blocks[keep] = inv
    indptr = np.searchsorted(uniq // max(mov.size, 1), np.arange(mov.size + 1))
    return Pattern(blocks.astype(np.int32), indptr.astype(np.int32),
                   (uniq % max(mov.size, 1)).astype(np.int32), int(mov.size), int(d))


@partial(jax.jit, static_argnames=("spec", "n_blocks"))
def newton_system(x, prob, spec, blocks, *, n_blocks):
    """Energy, residual, history numbers and the BSR blocks of H at x.

    Returns (E, R (n, d), rel, max |R|, min J, folded, H blocks (n_blocks, d, d),
    nodal blocks B (n, d, d), the frozen metric at x for the line search); rel
    is the scale-free residual
    max_n |B_n^{-1} R_n| / h of every gridjax solver, B_n the nodal blocks (the
    diagonal blocks of H).
    """
    n, d = x.shape
    k = d + 1
    metric = asm.nodal_metric(x, prob, spec, jet=True)     # H at x; line-search energies exact
    E, g, H = asm.simplex_hessians(x, prob, spec, metric)
    S = H.shape[0]
    ids = prob.nodes.reshape(-1)                                  # simplex-major
    mov = prob.movable
    R = jax.ops.segment_sum(g.reshape(S * k, d), ids, n)
    R = jnp.where(mov[:, None], R, 0.0)
    Hb = jnp.transpose(H.reshape(S, k, d, k, d), (0, 1, 3, 2, 4))   # (S, a, b, i, j)
    diag = jnp.stack([Hb[:, a, a] for a in range(k)], axis=1)       # (S, k, d, d)
    B = jax.ops.segment_sum(diag.reshape(S * k, d, d), ids, n)
    B = jnp.where(mov[:, None, None], B, jnp.eye(d))
    data = jax.ops.segment_sum(Hb.reshape(S * k * k, d, d), blocks, n_blocks)
    return (E, R, *residual_numbers(x, prob, R, B), data, B, metric)


@partial(jax.jit, static_argnames=("spec",))
def newton_line_search(x, p, E, R, prob, spec, metric):
    """Barrier step halving with Armijo's test along p (``metric``: the frozen
    metric at x, from :func:`newton_system`)."""
    slope = jnp.sum(R * p)
    t, ok = barrier_armijo(lambda t: asm.energy(x + t * p, prob, spec, metric), E, slope)
    t = jnp.where(ok, t, 0.0)
    return x + t * p, t, ok


# ---------------------------------------------------------------------------
# linear solvers: AMG-preconditioned CG, sparse factorisations
# ---------------------------------------------------------------------------
def _cholespy():
    try:
        import cholespy
    except ImportError:
        return None
    return cholespy


def _pyamg():
    try:
        import pyamg
    except ImportError:
        return None
    return pyamg


def backends() -> list[str]:
    """The linear solvers installed, preferred first: "amg" (pyamg), "cholmod"
    (cholespy), "superlu" (SciPy, always)."""
    return ((["amg"] if _pyamg() is not None else [])
            + (["cholmod"] if _cholespy() is not None else []) + ["superlu"])


@contextlib.contextmanager
def _quiet_stderr():
    """Silence C-level writes to stdout and stderr (CHOLMOD prints a warning
    for every matrix that is not positive definite; the modified factorisation
    expects those)."""
    import sys
    for s in (sys.stdout, sys.stderr):
        try:
            s.flush()
        except (AttributeError, ValueError):
            pass
    try:
        saved = [os.dup(1), os.dup(2)]
    except OSError:              # nothing to silence
        yield
        return
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            os.dup2(null.fileno(), 2)
            yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in saved:
            os.close(fd)


def factorise(A: sp.csr_matrix, backend: str):
    """A solve function x = A^{-1} b of the symmetric A; None where A is not
    positive definite (or singular)."""
    A = sp.csr_matrix(A)
    if backend == "cholmod":
        cholespy = _cholespy()
        n = A.shape[0]
        try:
            with _quiet_stderr():
                f = cholespy.CholeskySolverD(n, A.indptr.astype(np.int32),
                                             A.indices.astype(np.int32),
                                             np.array(A.data, np.float64),
                                             cholespy.MatrixType.CSR)
        except ValueError:               # "Matrix is not positive definite!"
            return None

        def solve(b):
            out = np.zeros_like(b)
            f.solve(np.array(b, np.float64), out)
            return out
        return solve
    if backend == "superlu":
        # symmetric mode, diagonal pivots: LU = P A P^T with U's diagonal the
        # LDL^T pivots, whose signs are A's inertia (Sylvester)
        try:
            lu = spla.splu(A.tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                           options=dict(SymmetricMode=True))
        except RuntimeError:             # exactly singular
            return None
        if not np.array_equal(lu.perm_r, lu.perm_c) or not np.all(lu.U.diagonal() > 0):
            return None                  # a non-positive pivot
        return lu.solve
    raise GridError(f"unknown sparse backend {backend!r}; installed: {backends()}")


def modified_factor(A, backend):
    """(solve, beta): the factor of A + beta diag(A) with the first beta of SHIFTS
    that makes it positive definite (None, inf if none does)."""
    A = sp.csr_matrix(A)
    dg = np.abs(A.diagonal())
    dg = np.where(dg > 0, dg, dg.max(initial=1.0))
    for beta in SHIFTS:
        M = A if beta == 0 else (A + sp.diags(beta * dg, format="csr")).tocsr()
        solve = factorise(M, backend)
        if solve is not None:
            return solve, beta
    return None, np.inf


def pcg(A, solve, b, *, rtol, max_steps):
    """CG on A p = b preconditioned by ``solve``, truncated as in Steihaug's
    method: (p, steps, status).  status "converged" (to rtol, preconditioned
    norm), "max_steps" (p is the last iterate), "negative" (a direction of
    non-positive curvature: p is the iterate before it or, on the first step,
    the preconditioned steepest-descent direction -- a descent direction
    either way) or "indefinite_preconditioner" (p is None)."""
    p = np.zeros_like(b)
    r = b.copy()
    z = solve(r)
    rz = rz0 = float(r @ z)
    if not rz0 > 0 or not np.all(np.isfinite(z)):
        return None, 0, "indefinite_preconditioner"
    d = z.copy()
    for k in range(max_steps):
        if rz <= rtol ** 2 * rz0:
            return p, k, "converged"
        Ad = A @ d
        dAd = float(d @ Ad)
        if not dAd > 0:
            return (p if k else d), k, "negative"
        alpha = rz / dAd
        p += alpha * d
        r -= alpha * Ad
        z = solve(r)
        rz_new = float(r @ z)
        d = z + (rz_new / rz) * d
        rz = rz_new
    return p, max_steps, "converged" if rz <= rtol ** 2 * rz0 else "max_steps"


def component_laplacian(A, d):
    """The scalar node matrix S_pq = tr(H_pq) / d of the block-sparse H (CSR).

    Near the optimum of the harmonic functionals on a mildly distorted grid H
    is close to d copies of that Laplacian-like operator, one per coordinate,
    so S^{-1} on each coordinate preconditions H at a d-th of the unknowns.
    """
    A = sp.bsr_matrix(A, blocksize=(d, d))
    tr = np.trace(A.data, axis1=1, axis2=2) / d
    return sp.csr_matrix((tr, A.indices, A.indptr), shape=(A.shape[0] // d,) * 2)


def amg_preconditioner(A, d, coupled):
    """One smoothed-aggregation V-cycle (pyamg): of the :func:`component_laplacian`
    on each coordinate (``coupled=False``: cheap, enough near a mildly distorted
    optimum) or of the block-sparse H itself with the d translations as near-null
    space (``coupled=True``: sees the coupling of the coordinates, which strongly
    curved grids need)."""
    pyamg = _pyamg()
    if not coupled:
        # one forward sweep before, one backward after: a symmetric V-cycle at
        # half the smoothing of pyamg's default symmetric sweeps (fewer CG-step
        # seconds, measured at 257^2)
        M = pyamg.smoothed_aggregation_solver(
            component_laplacian(A, d), symmetry="hermitian",
            presmoother=("gauss_seidel", {"sweep": "forward"}),
            postsmoother=("gauss_seidel", {"sweep": "backward"})).aspreconditioner()

        def solve(r):
            rr = r.reshape(-1, d)
            return np.stack([M @ rr[:, i] for i in range(d)], axis=1).reshape(-1)
        return solve
    n = A.shape[0] // d
    B = np.kron(np.ones((n, 1)), np.eye(d))
    M = pyamg.smoothed_aggregation_solver(sp.bsr_matrix(A, blocksize=(d, d)), B=B,
                                          symmetry="hermitian").aspreconditioner()
    return lambda r: M @ r


class Linear:
    """The host side of Newton's direction: the sparse H of each iteration, the
    kept preconditioner, and which iterations rebuilt it.

    The direction is truncated CG on H p = rhs (:func:`pcg`, to the forcing
    tolerance the caller gives, at most ``max_steps`` steps), preconditioned by
    the kept preconditioner; one that did not take CG to the tolerance (too
    many steps, or negative curvature) is rebuilt at the next iterate.
    ``method``: "amg" (an AMG V-cycle, :func:`amg_preconditioner`: of the
    coordinate Laplacian first, of the coupled H once that has failed CG),
    "cholmod" or "superlu" (the modified factorisation of H + beta diag(H),
    :func:`modified_factor`: exact where H is positive definite and fresh).
    """

    def __init__(self, pattern: Pattern, method: str, max_steps: int):
        self.pattern, self.method, self.max_steps = pattern, method, max_steps
        self.prec, self.stale = None, True
        self.coupled = False      # "amg": the cheap scalar V-cycle until it fails once

    def _build(self, A):
        if self.method == "amg":
            if self.prec is not None:
                self.coupled = True
            try:
                return amg_preconditioner(A, self.pattern.d, self.coupled)
            except (ValueError, FloatingPointError, np.linalg.LinAlgError):
                return None
        return modified_factor(A, self.method)[0]

    def direction(self, data, rhs, rtol):
        """(p or None, CG steps, rebuilt) for H p = rhs, H from the BSR blocks."""
        pat = self.pattern
        A = sp.bsr_matrix((np.asarray(data), pat.indices, pat.indptr),
                          shape=(pat.n_dof, pat.n_dof))
        rebuilt = self.stale          # True at the start and after a failed build
        if rebuilt:
            self.prec = self._build(A)
        if self.prec is None:
            self.stale = True
            return None, 0, rebuilt
        p, steps, status = pcg(A, self.prec, rhs, rtol=rtol, max_steps=self.max_steps)
        # rebuild when CG ran out of steps (negative curvature is H's, not the
        # preconditioner's: a new V-cycle of an indefinite H would not help)
        self.stale = status in ("max_steps", "indefinite_preconditioner")
        return p, steps, rebuilt


def optimize_sparse_newton(mesh, functional, *, tol=1e-8, max_iter=1000, progress=None,
                           backend=None, max_steps=40, cg_rtol=1e-2):
    """Newton with the exact sparse Hessian (see the module docstring).

    ``backend``: "amg", "cholmod" or "superlu" (:class:`Linear`); default the
    first installed of :func:`backends`.  ``max_steps``: CG steps per Newton
    step; the forcing tolerance of CG (relative, preconditioned norm: an
    inexact Newton step) is min(``cg_rtol``, the scale-free residual), so the
    steps become exact as the run converges.  History: ``cg_steps`` (CG
    steps per iteration) and ``rebuilt`` (1 where the preconditioner or the
    factorisation was built anew).
    """
    prob, spec = asm.build(mesh, functional)
    check_unfolded_start(mesh, prob)
    backend = backends()[0] if backend is None else backend
    if backend not in backends():
        raise GridError(f"linear solver {backend!r} is not installed; installed: {backends()}"
                        " (pip install pyamg for 'amg', cholespy for 'cholmod')")
    t0 = time.perf_counter()
    d = mesh.dim
    pat = hessian_pattern(np.asarray(prob.nodes), np.asarray(prob.movable), d)
    blocks = jnp.asarray(pat.blocks)
    mov = np.asarray(prob.mov_idx)
    lin = Linear(pat, backend, max_steps)
    rebuilt = []          # per iteration: 1 where the preconditioner was built anew

    def step(x, carry, left):
        E, R, rel, maxr, jmin, folded, data, B, metric = newton_system(
            x, prob, spec, blocks, n_blocks=pat.n_blocks)
        row = [float(E), float(rel), float(maxr), float(jmin), 0.0, float(folded), 0.0, 1.0]
        if not np.isfinite(row[0]) or not np.isfinite(row[1]):
            rebuilt.append(0.0)
            return Chunk(x, carry, 1, False, False, np.array([row]), nonfinite=True)
        if row[1] < tol:
            rebuilt.append(0.0)
            return Chunk(x, carry, 1, True, False, np.array([row]))
        Rn = np.asarray(R)
        p, steps, new = lin.direction(data, -Rn[mov].reshape(-1), min(cg_rtol, row[1]))
        rebuilt.append(float(new))
        pf = np.zeros_like(Rn)
        if p is not None and np.all(np.isfinite(p)):
            pf[mov] = p.reshape(-1, d)
        if p is None or not float(np.sum(Rn * pf)) < 0:
            pf = np.asarray(solve_blocks(B, R))     # the book's block-Jacobi step
        xn, t, ok = newton_line_search(x, jnp.asarray(pf), E, R, prob, spec, metric)
        row[4], row[6] = float(t), float(steps)
        return Chunk(xn, carry, 1, False, not bool(ok), np.array([row]))

    out = run_chunks(step, jnp.asarray(mesh.points), (), max_iter=max_iter,
                     n_columns=len(COLUMNS), progress=progress, t0=t0)
    res = from_outcome(mesh, out, "newton", t0, mesh.n_nodes, rename={"eps": "cg_steps"})
    res.history["rebuilt"] = np.asarray(rebuilt[:out.rows.shape[0]])
    return res
