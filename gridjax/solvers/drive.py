"""Python driver: loops over jitted chunks of block-Jacobi iterations."""
from __future__ import annotations

import time

import jax.numpy as jnp
import numpy as np

from .. import assemble as asm
from ..errors import FoldedMeshError
from .block_jacobi import COLUMNS, run_chunk
from .result import OptimizeResult

DEFAULT_CHUNK = 64


def check_unfolded_start(mesh, prob):
    """Raise FoldedMeshError naming the first folded active simplex."""
    from ..cells import simplex_jacobians, simplices
    J = np.asarray(simplex_jacobians(jnp.asarray(mesh.points), prob.nodes))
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


def iterate(x, prob, spec, *, max_iter, tol, accept="energy", mode="barrier",
            eps_rule="fixed", eps=0.0, alpha=0.5, eps1=0.0, tau=0.5, tau_max=1.0,
            chunk=DEFAULT_CHUNK, progress=None, stage=2, stop=None):
    """Run block-Jacobi chunks until convergence, a stall or ``max_iter``.

    Returns (x, tau, eps, iterations, converged, stalled, history dict).
    ``stop(history_so_far)`` may end the loop early (used by untangling).
    """
    x = jnp.asarray(x)
    tau = jnp.asarray(tau, x.dtype)
    eps = jnp.asarray(eps, x.dtype)
    done, conv, stall, parts = 0, False, False, []
    t0 = time.perf_counter()
    while done < max_iter and not conv and not stall:
        x, tau, eps, it, c, s, h = run_chunk(
            x, tau, prob, spec, jnp.asarray(max_iter - done), jnp.asarray(tol, x.dtype),
            jnp.asarray(tau_max, x.dtype), eps, jnp.asarray(alpha, x.dtype),
            jnp.asarray(eps1, x.dtype), chunk=chunk, accept=accept, mode=mode,
            eps_rule=eps_rule)
        it = int(it)
        conv, stall = bool(c), bool(s)
        h = np.asarray(h)[:it]
        parts.append(h)
        done += it
        if progress is not None and it:
            progress({"iteration": done, "max_iter": max_iter, "stage": stage,
                      "energy": h[-1, 0], "residual": h[-1, 1], "min_jacobian": h[-1, 3],
                      "folded": int(h[-1, 5]), "seconds": time.perf_counter() - t0,
                      "converged": conv})
        if stop is not None and stop(np.concatenate(parts)):
            break
    hist = np.concatenate(parts) if parts else np.zeros((0, len(COLUMNS)))
    history = {k: hist[:, i] for i, k in enumerate(COLUMNS)}
    history["stage"] = np.full(hist.shape[0], stage)
    return x, tau, eps, done, conv, stall, history


def optimize_block_jacobi(mesh, functional, *, tol=1e-8, max_iter=50_000,
                          accept="energy", tau_max=1.0, chunk=DEFAULT_CHUNK,
                          progress=None, devices=None) -> OptimizeResult:
    """``devices``: shard nodes and simplices over these devices (gridjax.sharding)."""
    if accept not in ("energy", "barrier"):
        raise ValueError(f"accept must be 'energy' or 'barrier', got {accept!r}")
    prob, spec = asm.build(mesh, functional)
    check_unfolded_start(mesh, prob)
    t0 = time.perf_counter()
    x0, n_real = mesh.points, mesh.n_nodes
    if devices is not None and len(devices) > 1:
        from ..sharding import shard
        x0, prob, n_real = shard(x0, prob, devices)
    x, tau, eps, n, conv, stall, hist = iterate(
        x0, prob, spec, max_iter=max_iter, tol=tol, accept=accept,
        tau_max=tau_max, tau=tau_max / 2, chunk=chunk, progress=progress)
    x = np.asarray(x)[:n_real]
    msg = ("converged" if conv else
           "stalled: no step size decreases the energy" if stall else
           "max_iter reached")
    return OptimizeResult(mesh.with_points(x), conv, n, hist, msg, "block_jacobi",
                          time.perf_counter() - t0)
