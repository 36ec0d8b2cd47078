"""Python driver: loops over jitted chunks of block-Jacobi iterations."""
from __future__ import annotations

import time

import jax
import jax.numpy as jnp
import numpy as np

from .. import assemble as asm
from ..errors import (FoldedMeshError, GridError, NonFiniteEnergyError, ScaleError, choice_arg,
                      user_stacklevel)
from ..sharding import to_host
from .block_jacobi import COLUMNS, run_chunk
from .driver import Chunk, run_chunks
from .result import OptimizeResult

DEFAULT_CHUNK = 64
#: default checkpoint interval (iterations, rounded up to whole chunks)
DEFAULT_CHECKPOINT_EVERY = 1024


class Interrupted(KeyboardInterrupt):
    """Ctrl-C inside :func:`iterate`.  ``state`` = (x, tau, eps, iterations,
    history) after the last completed chunk (a chunk boundary, so a checkpoint
    of it resumes bit-identically); a caller that does not catch it sees a plain
    KeyboardInterrupt."""

    def __init__(self, state):
        super().__init__("interrupted")
        self.state = state


def _history(parts, stage):
    hist = np.concatenate(parts) if parts else np.zeros((0, len(COLUMNS)))
    history = {k: hist[:, i] for i, k in enumerate(COLUMNS)}
    history["stage"] = np.full(hist.shape[0], stage)
    return history


#: the typical |det J| of a cell must lie in [1/JACOBIAN_RANGE, JACOBIAN_RANGE]: the
#: barrier's second derivatives carry det J^3 (d^2/dx^2 of 1/D = 2 D'^2 / D^3),
#: which leaves float64's 1e+-308 beyond |D| ~ 1e+-102 (measured on the quarter
#: annulus 9x9: scales 1e-50 ... 1e50, |D| ~ 4e-102 ... 4e98, converge like the
#: unit grid, same iterations, 2e-10 apart; at 1e+-60 the solver stalls after one
#: iteration, at 1e+-80 the residual is NaN or it never converges)
JACOBIAN_RANGE = 1e102


def check_scale(J, d):
    """ScaleError naming the scale when the median |det J| of the active simplices
    is outside [1e-102, 1e102] (length scale ~1e+-51 in 2D, ~1e+-34 in 3D)."""
    if not J.size:
        return
    m = float(np.median(np.abs(J)))
    if m > 0 and 1.0 / JACOBIAN_RANGE <= m <= JACOBIAN_RANGE:
        return
    raise ScaleError(
        f"the cells' typical |det J| is {m:.1e} (a cell size ~{m ** (1.0 / d):.1e}), outside "
        f"{1 / JACOBIAN_RANGE:.0e} ... {JACOBIAN_RANGE:.0e}: the barrier's derivatives "
        "(1/det J^3) over- or underflow in float64 there.  Rescale the coordinates, e.g. "
        "x -> (x - x.mean(0)) / s with s the domain size, optimise, and map back "
        "(the built-in functionals are scale-free; scale targets and c_a without 9.5 "
        "scaling with them)")


def check_unfolded_start(mesh, prob):
    """Raise FoldedMeshError naming the first folded active simplex, ScaleError if
    the cells are too small or too large for float64 (:func:`check_scale`)."""
    from ..cells import host_jacobians, simplices
    J = host_jacobians(mesh.points, prob.nodes)
    bad = np.flatnonzero(J <= 0)
    if bad.size:
        simp = simplices(mesh)
        act = np.flatnonzero(simp.active(mesh.fixed))
        s = act[bad[0]]
        cell = int(simp.cell[s])
        raise FoldedMeshError(
            f"the start is folded: cell {cell} (corner node {int(simp.nodes[s, 0])}) has "
            f"J = {J[bad[0]]:.3g} <= 0, {bad.size} folded simplices in all; a barrier "
            f"solver needs an unfolded start -- run gridjax.untangle(mesh) first")
    check_scale(J, mesh.dim)
    warn_fixed_folds(mesh)


def warn_fixed_folds(mesh):
    """MeshWarning if a simplex with only fixed vertices is folded.

    The functional drops such simplices (no node of theirs can move, end of 4.5),
    so the solvers run and converge, but the grid keeps the fold and
    ``gj.is_unfolded`` (every simplex) says False: a corner triangle at a
    boundary node where the fixed boundary turns the wrong way for the grid
    (e.g. a domain corner chosen at a reflex vertex of a jagged contour)."""
    import warnings
    from ..cells import host_jacobians, simplices
    from ..errors import MeshWarning
    simp = simplices(mesh)
    idle = np.flatnonzero(~simp.active(mesh.fixed))
    if not idle.size:
        return
    J = host_jacobians(mesh.points, simp.nodes[idle])
    bad = idle[J <= 0]
    if bad.size:
        s = int(bad[0])
        warnings.warn(MeshWarning(
            f"cell {int(simp.cell[s])} has a folded corner simplex whose vertices are all "
            f"fixed (at node {int(simp.nodes[s, 0])}; {bad.size} such in all): no move of "
            f"the interior can unfold it, so the result keeps it (gj.is_unfolded is False, "
            f"is_unfolded(active_only=True) True). The fixed boundary turns the wrong way "
            f"there: pick other corners (from_contour(corners=...)), more boundary nodes, "
            f"or let the boundary slide (boundary=...)"), stacklevel=user_stacklevel())


def iterate(x, prob, spec, *, max_iter, tol, accept="energy", mode="barrier",
            eps_rule="fixed", eps=0.0, alpha=0.5, eps1=0.0, tau=0.5, tau_max=1.0,
            chunk=DEFAULT_CHUNK, progress=None, stage=2, stop=None, done=0,
            history=None, on_chunk=None, boundary=None):
    """Run block-Jacobi chunks until convergence, a stall or ``max_iter``.

    Returns (x, tau, eps, iterations, converged, stalled, history dict).
    ``stop(history_so_far)`` may end the loop early (used by untangling).
    ``done``/``history``: iterations and history rows (n, len(COLUMNS)) already
    done (resuming a checkpoint); ``on_chunk(x, tau, eps, done, history_rows)``
    runs after every chunk (checkpointing).

    Faults: Ctrl-C raises :class:`Interrupted` carrying the state after the last
    completed chunk; a NaN/inf energy or residual (the chunk stops at its first
    one without moving) raises :class:`NonFiniteEnergyError` naming the
    iteration, with ``.state`` holding the grid at which it was evaluated (finite,
    and unfolded if the start was).
    """
    x = asm.device_array(x)
    tau = jnp.asarray(tau, x.dtype)
    eps = jnp.asarray(eps, x.dtype)
    args = (jnp.asarray(tol, x.dtype), jnp.asarray(tau_max, x.dtype))
    bspec = None if boundary is None else boundary[0]
    bdata = None if boundary is None else boundary[1]

    def step(x, carry, left):
        tau, eps = carry
        x, tau, eps, it, c, s, h = run_chunk(
            x, tau, prob, spec, jnp.asarray(left), args[0], args[1], eps,
            jnp.asarray(alpha, x.dtype), jnp.asarray(eps1, x.dtype), chunk=chunk,
            accept=accept, mode=mode, eps_rule=eps_rule, bspec=bspec, bdata=bdata)
        it = int(it)
        return Chunk(x, (tau, eps), it, bool(c), bool(s), to_host(h)[:it])

    chunk_hook = None if on_chunk is None else (
        lambda x, carry, done, rows: on_chunk(x, carry[0], carry[1], done, rows))
    out = run_chunks(step, x, (tau, eps), max_iter=max_iter, n_columns=len(COLUMNS),
                     done=done, rows=history, progress=progress, stage=stage, stop=stop,
                     on_chunk=chunk_hook)
    x, (tau, eps), done = out.x, out.carry, out.done
    hist = _history([out.rows], stage)
    if out.status == "interrupted":
        raise Interrupted((x, tau, eps, done, hist))
    if out.status == "nonfinite":
        k = out.bad_row
        bad = "energy" if not np.isfinite(hist["energy"][k]) else "residual"
        raise NonFiniteEnergyError(
            f"the {bad} became non-finite ({hist[bad][k]}) at iteration {k} (stage "
            f"{stage}); the grid of iteration {out.x_row}, the last one with a finite "
            "state, is kept -- check the control function / functional for NaN there",
            iteration=k, state=(x, tau, eps, done, hist))
    return x, tau, eps, done, out.status == "converged", out.status == "stalled", hist


def check_progress(progress):
    """GridError unless ``progress`` is None or a callable."""
    if progress is not None and not callable(progress):
        raise GridError(f"progress must be a callable receiving a dict per chunk (or None), "
                        f"got {progress!r}")


def check_count(name, v, least=1):
    """GridError unless ``v`` is an integer (not a bool) in ``least`` ... 2**62
    (larger ones overflow the int64 of the compiled loops)."""
    import numbers
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Integral) \
            or not least <= v < 2 ** 62:
        raise GridError(f"{name} must be an integer in {least} ... 2**62, got {v!r}")


def finite_real(v) -> bool:
    """A real number (not a bool) that is finite as a float64 (2**70 is; a
    Fraction is; 10**400 is not)."""
    import math
    import numbers
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, numbers.Real):
        return False
    try:
        return math.isfinite(float(v))
    except OverflowError:
        return False


def check_checkpoint_path(path):
    """GridError unless ``path`` is a file path (str or os.PathLike), before any
    work is done (a folder or an unwritable place is a CheckpointError at the
    first save)."""
    import os
    if not isinstance(path, (str, os.PathLike)) or not os.fspath(path):
        raise GridError(f"checkpoint must be a file path (str or pathlib.Path), got "
                        f"{path!r}")


def check_movable(mesh):
    """GridError when no node may move (nothing to optimise)."""
    if not np.asarray(mesh.movable).any():
        raise GridError(f"every one of the {mesh.n_nodes} nodes is fixed: nothing to "
                        "optimise (pass fixed= with some nodes free, or a sliding boundary)")


def check_run_options(tol, max_iter, **named):
    """GridError naming a bad ``tol`` / ``max_iter`` (or other numeric option)."""
    import numbers
    if not finite_real(tol) or tol < 0:
        raise GridError(f"tol must be a finite number >= 0, got {tol!r}")
    if isinstance(max_iter, (bool, np.bool_)) or not isinstance(max_iter, numbers.Integral) \
            or not 0 <= max_iter < 2 ** 62:
        raise GridError(f"max_iter must be an integer in 0 ... 2**62, got {max_iter!r}")
    for k, v in named.items():
        if not finite_real(v) or v <= 0:
            raise GridError(f"{k} must be a finite number > 0, got {v!r}")


def optimize_block_jacobi(mesh, functional, *, tol=1e-8, max_iter=50_000,
                          accept="energy", tau_max=1.0, chunk=DEFAULT_CHUNK,
                          progress=None, devices=None, checkpoint=None,
                          checkpoint_every=DEFAULT_CHECKPOINT_EVERY,
                          resume=False, boundary=None) -> OptimizeResult:
    """``devices``: shard nodes and simplices over these devices (gridjax.sharding).

    ``checkpoint``: a ``.npz`` path; the state is saved there atomically every
    ``checkpoint_every`` iterations (rounded up to whole chunks), on Ctrl-C and at
    the end.  ``resume=True`` continues from it (CheckpointError if it is missing
    or belongs to another mesh/functional/options); the resumed run is bit-identical
    to an uninterrupted one (same chunk alignment; ``max_iter`` may differ).

    Faults: Ctrl-C returns the last completed iterate with ``status="interrupted"``;
    a NaN/inf energy raises :class:`NonFiniteEnergyError` whose ``.result`` holds
    the last finite, unfolded iterate (``status="nonfinite"``).

    ``boundary``: None / "fixed" (boundary nodes fixed), a method name of
    ``gridjax.boundary.METHODS`` (curves derived from the mesh) or a
    ``gridjax.boundary.Boundary`` (the Appendix; see gridjax.boundary); on a 3D
    mesh "project" (planar faces derived) or a ``gridjax.boundary.Surfaces``.
    """
    choice_arg("accept", accept, ("energy", "barrier"))
    # chunk, checkpoint, checkpoint_every and resume were checked by run_optimize
    # (every solver's entry), tol and max_iter too; tau_max is this solver's
    check_run_options(tol, max_iter, tau_max=tau_max)
    if checkpoint is None and resume:
        raise GridError("resume=True needs checkpoint=PATH")
    if devices is not None:
        from ..sharding import check_devices
        devices = check_devices(devices)
    from ..boundary import prepare_boundary as _prepare_boundary
    work, prob, spec, bargs = _prepare_boundary(boundary, mesh, functional)
    check_unfolded_start(work, prob)
    t0 = time.perf_counter()
    x0, n_real = work.points, mesh.n_nodes
    if devices is not None and len(devices) > 1 and bargs is not None:
        raise GridError("boundary redistribution does not run sharded (devices=) yet")
    if devices is not None and len(devices) > 1:
        from ..sharding import shard
        x0, prob, n_real = shard(x0, prob, devices)
    tau0, eps0, done0, rows0, saver, finished = tau_max / 2, 0.0, 0, None, None, False
    if checkpoint is not None:
        from . import checkpoint as ck
        fp, desc = ck.fingerprint(mesh, functional, dict(
            solver="block_jacobi", tol=float(tol), accept=accept, tau_max=float(tau_max),
            chunk=int(chunk), n_devices=1 if devices is None else len(devices)))
        if resume:
            st = ck.load(checkpoint, fp, desc)
            xr = np.asarray(st["points"], dtype=np.float64)
            if xr.shape != mesh.points.shape:
                raise GridError(f"checkpoint {checkpoint}: points of shape {xr.shape}, the "
                                f"mesh has {mesh.points.shape}")
            x0 = x0.at[:n_real].set(xr) if n_real != np.shape(x0)[0] else xr
            tau0, eps0, done0 = st["tau"], st["eps"], st["iteration"]
            rows0 = np.stack([st["history"][c] for c in COLUMNS], axis=1) \
                if st["history"] else None
            finished = st["done"]
        every = -(-int(checkpoint_every) // int(chunk)) * int(chunk)
        last = [done0]

        def saver(x, tau, eps, done, rows, final=False, force=False):
            if final or force or done - last[0] >= every:
                ck.save(checkpoint, points=to_host(x)[:n_real], tau=tau, eps=eps,
                        iteration=done, history={c: rows[:, i] for i, c in
                                                 enumerate(COLUMNS)},
                        stage=2, fingerprint_hex=fp, description=desc, done=final)
                last[0] = done

    def result(x, n, hist, msg, status, conv=False):
        return OptimizeResult(mesh.with_points(to_host(x)[:n_real]), conv, n, hist, msg,
                              "block_jacobi", time.perf_counter() - t0, status)

    def rows(hist):
        return np.stack([hist[c] for c in COLUMNS], axis=1)

    if finished:                   # the checkpointed run had already ended
        hist = {c: rows0[:, i] for i, c in enumerate(COLUMNS)} if rows0 is not None else \
            {c: np.zeros(0) for c in COLUMNS}
        hist["stage"] = np.full(len(hist["energy"]), 2)
        conv = bool(len(hist["residual"]) and hist["residual"][-1] < tol
                    and hist["tau"][-1] == 0)
        return result(x0, done0, hist, "converged (from the checkpoint)" if conv else
                      "finished (from the checkpoint)", "converged" if conv else "max_iter",
                      conv)
    try:
        x, tau, eps, n, conv, stall, hist = iterate(
            x0, prob, spec, max_iter=max_iter, tol=tol, accept=accept,
            tau_max=tau_max, tau=tau0, eps=eps0, chunk=chunk, progress=progress,
            done=done0, history=rows0, on_chunk=saver, boundary=bargs)
    except Interrupted as exc:
        x, tau, eps, n, hist = exc.state
        if saver is not None:
            saver(x, tau, eps, n, rows(hist), force=True)
        where = f"; state saved to {checkpoint}" if saver is not None else ""
        return result(x, n, hist, f"interrupted at iteration {n}{where}", "interrupted")
    except NonFiniteEnergyError as exc:
        x, tau, eps, n, hist = exc.state
        exc.result = result(x, n, hist, str(exc), "nonfinite")
        raise
    if saver is not None:
        saver(x, tau, eps, n, rows(hist), final=conv or stall, force=True)   # "and at the end"
    msg, status = (("converged", "converged") if conv else
                   ("stalled: no step size decreases the energy", "stalled") if stall else
                   ("max_iter reached", "max_iter"))
    return result(x, n, hist, msg, status, conv)


def solve_traced(x0, prob, spec, *, tol, max_iter, accept="energy", tau_max=1.0,
                 chunk=DEFAULT_CHUNK, **_):
    """Block-Jacobi to convergence as one traceable loop over the chunks of
    :func:`run_chunk` (for ``jax.jit`` around ``gj.optimize``; no progress,
    checkpoints or Ctrl-C).  Returns (x, converged, iterations)."""
    x0 = jnp.asarray(x0)
    dt = x0.dtype

    def cond(c):
        x, tau, done, conv, stall = c
        return (done < max_iter) & ~conv & ~stall

    def body(c):
        x, tau, done, _, _ = c
        x, tau, _, it, conv, stall, _ = run_chunk(
            x, tau, prob, spec, max_iter - done, jnp.asarray(tol, dt), jnp.asarray(tau_max, dt),
            jnp.zeros((), dt), jnp.asarray(0.5, dt), jnp.zeros((), dt), chunk=chunk,
            accept=accept)
        return x, tau, done + it, conv, stall

    x, _, done, conv, _ = jax.lax.while_loop(
        cond, body, (x0, jnp.asarray(tau_max / 2, dt), jnp.asarray(0), jnp.asarray(False),
                     jnp.asarray(False)))
    return x, conv, done
