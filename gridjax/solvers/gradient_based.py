"""optimistix / jaxopt minimisers and a Newton-Krylov method behind ``gj.optimize``.

All work in scaled coordinates of the movable nodes, z_n = L_n^T x_n with
B_n = L_n L_n^T the autodiff nodal Hessian block at the start of a chunk, so
that the Hessian in z has identity diagonal blocks: identity-initialised
quasi-Newton methods start from the book's block-Jacobi step, and plain CG in z
is CG preconditioned with the nodal blocks.

Barrier: the energy is +inf on any folded grid, so each backtracking line search
first halves the step until every active J_k > 0 (an infinite energy fails any
decrease test) and then applies its own sufficient-decrease condition; an
accepted iterate is never folded.  Every chunk ends with the same scale-free
residual as block-Jacobi (max_n |B_n^{-1} R_n| / h), so all solvers stop at the
same tolerance on the same minimiser.

* ``bfgs`` -- optimistix.BFGS (dense inverse Hessian: small meshes only);
* ``lbfgs_optx`` -- optimistix.LBFGS;
* ``ncg`` -- optimistix.NonlinearCG (Polak-Ribiere, Armijo backtracking);
* ``lbfgs`` -- jaxopt.LBFGS (optional, jaxopt is archived upstream);
* ``newton`` -- Newton-Krylov: lineax CG on the matrix-free autodiff Hessian,
  preconditioned by the nodal blocks (truncated at negative curvature), with the
  barrier step halving and an Armijo test.  Written here because optimistix
  (0.1) cannot express it: its NewtonDescent passes no preconditioner to the
  lineax solve, its minimisers obtain a Hessian only through quasi-Newton
  updates, and lineax's CG has no negative-curvature exit and an elementwise
  stopping test that divides by the zero residual rows of fixed nodes.
"""
from __future__ import annotations

import time
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from .. import assemble as asm
from ..cells import simplex_jacobians
from .block_jacobi import COLUMNS, _block_solve, residual_numbers, solve_blocks
from .drive import check_unfolded_start
from .driver import Chunk, run_chunks
from .line_search import barrier_armijo  # noqa: F401  (also used by gridjax.oned)
from .result import from_outcome as _result

CHUNK = 100


def _scaled_tree(x, prob, B):
    """(x0, movable ids, L, L^{-T}) with B_n = L_n L_n^T; z_n = L_n^T x_n."""
    mov = prob.mov_idx
    Bm = B[mov]
    Bm = 0.5 * (Bm + jnp.swapaxes(Bm, 1, 2))
    # make every block safely positive definite before factorising
    w, V = jnp.linalg.eigh(Bm)
    w = jnp.maximum(w, 1e-8 * jnp.max(w, axis=1, keepdims=True))
    L = V * jnp.sqrt(w)[:, None, :]            # B = L L^T with L = V sqrt(w)
    Linv_T = V / jnp.sqrt(w)[:, None, :]       # x = L^{-T} z = V w^{-1/2} z
    return x, mov, L, Linv_T


def _to_x(z, x0, mov, Linv_T):
    d = x0.shape[1]
    return x0.at[mov].set(jnp.einsum("nij,nj->ni", Linv_T, z.reshape(-1, d)))


def _to_z(x, mov, L):
    return jnp.einsum("nji,nj->ni", L, x[mov]).reshape(-1)


def _energy_z(z, args):
    x0, mov, Linv_T, prob, spec, metric = args
    return asm.energy(_to_x(z, x0, mov, Linv_T), prob, spec, metric)


def _residual_row(x, prob, spec, metric):
    """(energy, R, scale-free residual, max |R|, min J, folded, B) at x."""
    E, R, B = asm.energy_residual_blocks(x, prob, spec, metric)
    return (E, R, *residual_numbers(x, prob, R, B), B)


def _hist_row(E, rel, maxr, jmin, folded, tau, x):
    return jnp.stack([E, rel, maxr, jmin, tau, folded.astype(x.dtype),
                      jnp.zeros((), x.dtype), jnp.ones((), x.dtype)])


# ---------------------------------------------------------------------------
# optimistix minimisers
# ---------------------------------------------------------------------------
def _optx_solver(name, atol):
    """The optimistix minimiser of a gridjax solver name -- or the user's own
    minimiser instance (``gj.optimize(mesh, solver=optx.BFGS(rtol, atol))``),
    which keeps its tolerances."""
    import optimistix as optx
    if isinstance(name, optx.AbstractMinimiser):
        return name
    if name == "bfgs":
        return optx.BFGS(rtol=0.0, atol=atol)
    if name == "lbfgs_optx":
        return optx.LBFGS(rtol=0.0, atol=atol)
    if name == "ncg":
        return optx.NonlinearCG(rtol=0.0, atol=atol)
    raise ValueError(name)


@partial(jax.jit, static_argnames=("spec", "solver_name", "chunk"))
def _optx_chunk(x, prob, spec, n_iter, tol, *, solver_name, chunk):
    """Up to ``chunk`` steps of an optimistix minimiser from x (fresh scaling)."""
    metric = asm.nodal_metric(x, prob, spec)
    E0, _, rel0, maxr0, jmin0, f0, B = _residual_row(x, prob, spec, metric)
    x0, mov, L, Linv_T = _scaled_tree(x, prob, B)
    args = (x0, mov, Linv_T, prob, spec, metric)
    solver = _optx_solver(solver_name, atol=1e-14)
    z0 = _to_z(x, mov, L)
    f_struct = jax.ShapeDtypeStruct((), x.dtype)
    fn = lambda z, a: (_energy_z(z, a), None)  # noqa: E731
    import equinox as eqx
    state = solver.init(fn, z0, args, {}, f_struct, None, frozenset())
    # the solver state holds closures (linear operators): carry only its arrays
    dyn0, static = eqx.partition(state, eqx.is_array)
    hist0 = jnp.full((chunk, len(COLUMNS)), jnp.nan)
    hist0 = hist0.at[0].set(_hist_row(E0, rel0, maxr0, jmin0, f0, jnp.zeros(()), x))

    def cond(c):
        k, z, dyn, hist, done = c
        return (k < jnp.minimum(chunk, n_iter)) & ~done

    def body(c):
        k, z, dyn, hist, done = c
        state = eqx.combine(dyn, static)
        z_new, state, _ = solver.step(fn, z, args, {}, state, frozenset())
        xn = _to_x(z_new, x0, mov, Linv_T)
        En = asm.energy(xn, prob, spec, metric)
        J = simplex_jacobians(xn, prob.nodes)
        moved = jnp.max(jnp.abs(z_new - z))
        row = jnp.stack([En, jnp.nan, jnp.nan, jnp.min(J), moved,
                         jnp.sum(J <= 0).astype(x.dtype), 0.0, 1.0])
        hist = hist.at[k].set(jnp.where(k > 0, row, hist[0]))
        term, _ = solver.terminate(fn, z_new, args, {}, state, frozenset())
        return k + 1, z_new, eqx.partition(state, eqx.is_array)[0], hist, term

    k, z, _, hist, _ = jax.lax.while_loop(
        cond, body, (jnp.array(0), z0, dyn0, hist0, rel0 < tol))
    return _to_x(z, x0, mov, Linv_T), k, hist, rel0


def _run(mesh, functional, chunk_fn, name, *, tol, max_iter, progress, chunk=CHUNK,
         **kw):
    prob, spec = asm.build(mesh, functional)
    check_unfolded_start(mesh, prob)
    t0 = time.perf_counter()
    x = jnp.asarray(mesh.points)

    def step(x, carry, left):
        x_new, k, hist, rel0 = chunk_fn(x, prob, spec, jnp.asarray(left),
                                        jnp.asarray(tol, x.dtype), chunk=chunk, **kw)
        k, rel0 = int(k), float(rel0)
        h = np.asarray(hist)[:max(k, 1)]
        if not np.isfinite(h[0, 0]) or not np.isfinite(rel0):
            # NaN/inf energy or residual at the chunk start (e.g. the control)
            return Chunk(x, carry, 0, False, False, h[:1], nonfinite=True)
        if rel0 < tol:                 # x already converged: record it and stop
            return Chunk(x, carry, 0, True, False, h[:1], {"residual": rel0})
        return Chunk(x_new, carry, k, False, k == 0, h, {"residual": rel0})

    # the residual column is filled only at each chunk's start (rel0): NaN elsewhere
    out = run_chunks(step, x, (), max_iter=max_iter, n_columns=len(COLUMNS),
                     progress=progress, finite_columns=(0,), t0=t0)
    return _result(mesh, out, name, t0, n_real=mesh.n_nodes)


def optimize_optimistix(name):
    """The driver of an optimistix minimiser: a gridjax name ("bfgs", "lbfgs_optx",
    "ncg") or an ``optimistix.AbstractMinimiser`` instance.

    Each chunk of ``chunk`` steps runs the minimiser on the energy in the
    coordinates z_n = L_n^T x_n scaled by the nodal blocks B_n = L_n L_n^T (so one
    unit of z is about one step of the book's quasi-Newton method); the
    minimiser's own termination (an instance's ``rtol``/``atol``: Cauchy tests
    on z and on the energy) only ends a chunk early.  The run ends -- converged
    -- when gridjax's scale-free residual max_n |B_n^-1 R_n| / h at a chunk's
    start is below ``tol``, the same test as every other solver.
    """
    label = name if isinstance(name, str) else f"optimistix.{type(name).__name__}"

    def run(mesh, functional, *, tol=1e-8, max_iter=10_000, progress=None, chunk=CHUNK):
        if isinstance(name, str) and name == "bfgs" and 2 * int(mesh.movable.sum()) > 20_000:
            from ..errors import GridError
            raise GridError("solver 'bfgs' keeps a dense inverse Hessian; use 'lbfgs_optx', "
                            "'lbfgs' or 'newton' for meshes with more than 10,000 movable nodes")
        return _run(mesh, functional, _optx_chunk, label, tol=tol, max_iter=max_iter,
                    progress=progress, chunk=chunk, solver_name=name)
    return run


# ---------------------------------------------------------------------------
# jaxopt LBFGS (optional backend)
# ---------------------------------------------------------------------------
def _import_jaxopt():
    """jaxopt, imported on first use (an optional backend, archived upstream)."""
    import warnings
    try:
        with warnings.catch_warnings():
            # "JAXopt is no longer maintained": known, and said in the docs
            warnings.simplefilter("ignore", DeprecationWarning)
            import jaxopt
    except ImportError as e:
        from ..errors import GridError
        raise GridError("solver 'lbfgs' needs jaxopt (pip install jaxopt); optimistix's "
                        "'lbfgs_optx' needs nothing extra") from e
    return jaxopt


@partial(jax.jit, static_argnames=("spec", "chunk"))
def _jaxopt_chunk(x, prob, spec, n_iter, tol, *, chunk):
    jaxopt = _import_jaxopt()
    metric = asm.nodal_metric(x, prob, spec)
    E0, _, rel0, maxr0, jmin0, f0, B = _residual_row(x, prob, spec, metric)
    x0, mov, L, Linv_T = _scaled_tree(x, prob, B)
    args = (x0, mov, Linv_T, prob, spec, metric)
    fun = lambda z: _energy_z(z, args)  # noqa: E731
    # backtracking: an infinite (folded) trial energy fails the Armijo test, so
    # the step is halved until the grid is unfolded, then Armijo applies
    solver = jaxopt.LBFGS(fun=fun, maxiter=chunk, tol=0.0, linesearch="backtracking",
                          linesearch_init="max",
                          max_stepsize=1.0, maxls=60, jit=True)
    z0 = _to_z(x, mov, L)
    state = solver.init_state(z0)
    hist0 = jnp.full((chunk, len(COLUMNS)), jnp.nan)
    hist0 = hist0.at[0].set(_hist_row(E0, rel0, maxr0, jmin0, f0, jnp.zeros(()), x))

    def cond(c):
        k, z, state, hist = c
        return (k < jnp.minimum(chunk, n_iter)) & (rel0 >= tol)

    def body(c):
        k, z, state, hist = c
        z_new, state = solver.update(z, state)
        ok = jnp.isfinite(state.value)
        z_new = jnp.where(ok, z_new, z)
        xn = _to_x(z_new, x0, mov, Linv_T)
        J = simplex_jacobians(xn, prob.nodes)
        row = jnp.stack([asm.energy(xn, prob, spec, metric), jnp.nan, jnp.nan, jnp.min(J),
                         state.stepsize, jnp.sum(J <= 0).astype(x.dtype), 0.0, 1.0])
        hist = hist.at[k].set(jnp.where(k > 0, row, hist[0]))
        return k + 1, z_new, state, hist

    k, z, state, hist = jax.lax.while_loop(cond, body, (jnp.array(0), z0, state, hist0))
    return _to_x(z, x0, mov, Linv_T), k, hist, rel0


def optimize_jaxopt_lbfgs(mesh, functional, *, tol=1e-8, max_iter=10_000, progress=None,
                          chunk=CHUNK):
    _import_jaxopt()
    return _run(mesh, functional, _jaxopt_chunk, "lbfgs", tol=tol, max_iter=max_iter,
                progress=progress, chunk=chunk)


# ---------------------------------------------------------------------------
# Newton-Krylov
# ---------------------------------------------------------------------------
def truncated_pcg(A, Minv, b, *, rtol, max_steps):
    """Preconditioned CG for A p = b, truncated at negative curvature (Steihaug).

    Stops when |r|_{M^-1} <= rtol |b|_{M^-1}, after ``max_steps``, or when a search
    direction has d^T A d <= 0 (then the iterate so far -- or, on the first
    step, the preconditioned steepest-descent direction -- is returned, which
    is still a descent direction for the energy).
    """
    z = Minv(b)
    rz0 = jnp.sum(b * z)

    def cond(c):
        y, r, z, d, rz, k, stop = c
        return ~stop & (k < max_steps) & (rz > rtol ** 2 * rz0)

    def body(c):
        y, r, z, d, rz, k, stop = c
        Ad = A(d)
        dAd = jnp.sum(d * Ad)
        neg = dAd <= 0
        alpha = rz / jnp.where(neg, 1.0, dAd)
        y_new = jnp.where(neg, jnp.where(k == 0, d, y), y + alpha * d)
        r_new = r - alpha * Ad
        z_new = Minv(r_new)
        rz_new = jnp.sum(r_new * z_new)
        d_new = z_new + (rz_new / jnp.where(rz == 0, 1.0, rz)) * d
        return (y_new, jnp.where(neg, r, r_new), z_new, d_new,
                jnp.where(neg, rz, rz_new), k + 1, neg)

    y0 = jnp.zeros_like(b)
    y, r, z, d, rz, k, _ = jax.lax.while_loop(
        cond, body, (y0, b, z, z, rz0, jnp.array(0), jnp.array(False)))
    return y, k


def newton_iteration(x, prob, spec, tol, cg_steps=200, cg_rtol=1e-2):
    """One Newton-Krylov iteration with barrier step halving and an Armijo test.

    Returns (x_new, history row, converged, stalled).  The direction solves
    H p = -R by truncated PCG (Hessian-vector products by forward-over-reverse
    autodiff, nodal blocks as preconditioner); if it is not a descent direction
    the book's block-Jacobi step is used instead.
    """
    mov = prob.movable[:, None]
    metric = asm.nodal_metric(x, prob, spec, jet=True)   # HVPs at x only
    # R from the block assembly (a separate jax.grad here would be one more copy
    # of the reverse pass for XLA to compile; the HVPs below need their own)
    E, R, rel, maxr, jmin, folded, B = _residual_row(x, prob, spec, metric)

    def grad(y):
        return jnp.where(mov, jax.grad(asm.energy)(y, prob, spec, metric), 0.0)

    conv = rel < tol
    hvp = lambda v: jnp.where(mov, jax.jvp(grad, (x,), (v,))[1], 0.0)  # noqa: E731
    Pinv = lambda v: jnp.where(mov, _block_solve(B, v), 0.0)  # noqa: E731
    # the iteration that detects convergence takes no step: skip its CG solve
    p, cg_it = jax.lax.cond(
        conv, lambda: (jnp.zeros_like(R), jnp.array(0)),
        lambda: truncated_pcg(hvp, Pinv, -R, rtol=cg_rtol, max_steps=cg_steps))
    p = jnp.where(mov, p, 0.0)
    bad = ~(jnp.sum(R * p) < 0) | ~jnp.all(jnp.isfinite(p))
    p = jnp.where(bad, solve_blocks(B, R), p)
    t, ok = barrier_armijo(lambda t: asm.energy(x + t * p, prob, spec, metric),
                           E, jnp.sum(R * p))
    t = jnp.where(ok & ~conv, t, 0.0)
    row = jnp.stack([E, rel, maxr, jmin, t, folded.astype(x.dtype),
                     cg_it.astype(x.dtype), jnp.ones((), x.dtype)])
    return x + t * p, row, conv, ~ok & ~conv


@partial(jax.jit, static_argnames=("spec", "chunk", "cg_steps"))
def _newton_chunk(x, prob, spec, n_iter, tol, *, chunk, cg_steps=200, cg_rtol=1e-2):
    hist0 = jnp.full((chunk, len(COLUMNS)), jnp.nan)

    def body(c):
        k, x, hist, _, _ = c
        x, row, conv, stall = newton_iteration(x, prob, spec, tol, cg_steps, cg_rtol)
        return k + 1, x, hist.at[k].set(row), conv, stall

    def cond(c):
        k, x, hist, conv, stall = c
        return (k < jnp.minimum(chunk, n_iter)) & ~conv & ~stall

    k, x, hist, conv, stall = jax.lax.while_loop(
        cond, body, (jnp.array(0), x, hist0, jnp.array(False), jnp.array(False)))
    return x, k, hist, conv, stall


def optimize_newton(mesh, functional, *, tol=1e-8, max_iter=1000, progress=None, chunk=10,
                    cg_steps=200, devices=None, linear_solver="auto"):
    """Newton's method with the barrier line search; ``linear_solver`` picks how
    H p = -R is solved:

    * ``"amg"``, ``"cholmod"``, ``"superlu"``: the exact sparse Hessian
      (:mod:`gridjax.solvers.sparse_newton`), CG preconditioned by an AMG
      V-cycle (pyamg) of its coordinate Laplacian, or by its own sparse
      factorisation (CHOLMOD through ``cholespy``, SciPy's SuperLU), with a
      modified factorisation where H is indefinite;
    * ``"cg"``: matrix-free Newton-Krylov (Hessian-vector products by autodiff,
      nodal-block preconditioned CG, at most ``cg_steps`` steps), ``chunk``
      iterations per jitted call -- for GPUs and ``devices``;
    * ``"auto"`` (default): on a CPU backend without ``devices`` and with at
      least ``sparse_newton.MIN_NODES`` movable nodes the first installed of
      ``sparse_newton.backends()`` (amg, cholmod, superlu), else ``"cg"`` (on
      smaller meshes the jitted matrix-free iteration is as fast or faster: no
      host round trips; measured in benchmarks/bench_newton.py).

    ``devices``: shard nodes and simplices over these devices (gridjax.sharding).
    """
    from . import sparse_newton       # cg_steps was checked by run_optimize
    if devices is not None:
        from ..sharding import check_devices
        devices = check_devices(devices)
    if linear_solver == "auto":
        on_cpu = jax.default_backend() == "cpu" and (devices is None or len(devices) <= 1)
        large = int(np.sum(mesh.movable)) >= sparse_newton.MIN_NODES
        linear_solver = sparse_newton.backends()[0] if on_cpu and large else "cg"
    if linear_solver != "cg":
        if linear_solver not in ("amg", "cholmod", "superlu"):
            from ..errors import GridError
            raise GridError(f"unknown linear_solver {linear_solver!r}: 'auto', 'cg', "
                            "'amg', 'cholmod' or 'superlu'")
        return sparse_newton.optimize_sparse_newton(
            mesh, functional, tol=tol, max_iter=max_iter, progress=progress,
            backend=linear_solver)
    prob, spec = asm.build(mesh, functional)
    check_unfolded_start(mesh, prob)
    t0 = time.perf_counter()
    x, n_real = asm.device_array(mesh.points), mesh.n_nodes
    if devices is not None and len(devices) > 1:
        from ..sharding import shard
        x, prob, n_real = shard(x, prob, devices)

    def step(x, carry, left):
        xn, k, hist, c, st = _newton_chunk(x, prob, spec, jnp.asarray(left),
                                           jnp.asarray(tol, x.dtype), chunk=chunk,
                                           cg_steps=cg_steps)
        k = int(k)
        return Chunk(xn, carry, k, bool(c), bool(st), np.asarray(hist)[:k])

    out = run_chunks(step, x, (), max_iter=max_iter, n_columns=len(COLUMNS),
                     progress=progress, t0=t0)
    return _result(mesh, out, "newton", t0, n_real, rename={"eps": "cg_steps"})


def newton_traced(x0, prob, spec, *, tol, max_iter, chunk=10, cg_steps=200, **_):
    """Newton-Krylov to convergence as one traceable loop (for ``jax.jit``)."""
    x0 = jnp.asarray(x0)

    def cond(c):
        x, done, conv, stall = c
        return (done < max_iter) & ~conv & ~stall

    def body(c):
        x, done, _, _ = c
        x, k, _, conv, stall = _newton_chunk(x, prob, spec, max_iter - done,
                                             jnp.asarray(tol, x.dtype), chunk=chunk,
                                             cg_steps=cg_steps)
        return x, done + k, conv, stall

    x, done, conv, _ = jax.lax.while_loop(
        cond, body, (x0, jnp.asarray(0), jnp.asarray(False), jnp.asarray(False)))
    return x, conv, done


def chunked_traced(chunk_fn, **kw0):
    """The optimistix/jaxopt chunk loop of :func:`_run` as one traceable loop."""
    def run(x0, prob, spec, *, tol, max_iter, chunk=CHUNK, **_):
        x0 = jnp.asarray(x0)

        def cond(c):
            x, done, conv, moved = c
            return (done < max_iter) & ~conv & moved

        def body(c):
            x, done, _, _ = c
            xn, k, _, rel0 = chunk_fn(x, prob, spec, max_iter - done,
                                      jnp.asarray(tol, x.dtype), chunk=chunk, **kw0)
            conv = rel0 < tol
            ok = jnp.all(jnp.isfinite(xn)) & ~conv
            return jnp.where(ok, xn, x), done + jnp.where(conv, 0, k), conv, ok & (k > 0)

        x, done, conv, _ = jax.lax.while_loop(
            cond, body, (x0, jnp.asarray(0), jnp.asarray(False), jnp.asarray(True)))
        return x, conv, done
    return run
