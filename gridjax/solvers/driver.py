"""The one iteration driver: a Python loop over the jitted chunks of any solver.

Every solver (block-Jacobi, Newton-Krylov, the optimistix and jaxopt
minimisers, the untangling stages) runs ``chunk`` iterations per jitted call
and returns them with their history rows (columns
:data:`gridjax.solvers.block_jacobi.COLUMNS`); :func:`run_chunks` loops over
the chunks and does, once for all of them, what a long run needs:

* the history (rows concatenated, resumed rows first);
* progress (a dict per chunk to ``progress``) and checkpoints (``on_chunk``);
* Ctrl-C: the state after the last *completed* chunk, ``status="interrupted"``
  (or a chunk's own last iterate, when the chunk caught it: ``Chunk.interrupted``);
* NaN/inf: the first non-finite energy (or residual) row stops the run; the
  iterate kept is the chunk's (the chunks stop before moving into a NaN) or,
  should it not be finite, the chunk's start -- ``status="nonfinite"``;
* ``status`` always one of converged / stalled / max_iter / interrupted /
  nonfinite / stopped (``stop`` ended it).
"""
from __future__ import annotations

import time
from typing import Any, Callable, NamedTuple

import numpy as np

from ..sharding import to_host


class Chunk(NamedTuple):
    """What one jitted chunk returns (numpy / Python values)."""

    x: Any               # the iterate after the chunk
    carry: Any           # solver state carried to the next chunk (tau, eps, ...)
    iterations: int      # iterations done in the chunk
    converged: bool
    stalled: bool
    rows: np.ndarray     # (r, len(COLUMNS)) history rows of the chunk
    report: dict | None = None   # overrides of the progress dict (e.g. the residual)
    nonfinite: bool = False      # the solver saw a NaN/inf not in the rows' columns
    interrupted: bool = False    # a Ctrl-C inside the chunk ended it early (x is its
    #                              last completed iterate): the run ends "interrupted"


class Outcome(NamedTuple):
    x: Any
    carry: Any
    done: int
    rows: np.ndarray     # every row so far (resumed ones first)
    status: str
    bad_row: int | None  # row of the first non-finite value (status "nonfinite")
    x_row: int | None    # the iteration whose iterate is kept after a NaN


def run_chunks(step: Callable[[Any, Any, int], Chunk], x, carry, *, max_iter: int,
               n_columns: int, done: int = 0, rows=None, progress=None, stage: int = 2,
               stop=None, on_chunk=None, finite_columns=(0, 1), t0=None) -> Outcome:
    """Loop ``step(x, carry, iterations_left) -> Chunk`` to the end of the run.

    ``stop(rows_so_far) -> bool`` may end the run after a chunk (untangling);
    ``on_chunk(x, carry, done, rows_so_far)`` runs after every completed chunk
    (checkpoints).  ``finite_columns``: the history columns whose first
    non-finite entry stops the run.
    """
    t0 = time.perf_counter() if t0 is None else t0
    parts = [] if rows is None or len(rows) == 0 else [np.asarray(rows)]
    conv = stall = False
    status, bad_row, x_row = None, None, None
    cols = list(finite_columns)
    try:
        while done < max_iter and not conv and not stall:
            x0, c0 = x, carry
            ch = step(x, carry, max_iter - done)
            h = np.asarray(ch.rows).reshape(-1, n_columns)
            bad = np.flatnonzero(~np.isfinite(h[:, cols]).all(axis=1))
            if ch.nonfinite and not bad.size:
                bad = np.array([max(len(h) - 1, 0)])
            x_finite = bool(np.isfinite(to_host(ch.x)).all())
            if bad.size or not x_finite:
                b = int(bad[0]) if bad.size else max(len(h) - 1, 0)
                h = h[:b + 1]
                n_rows = sum(len(p) for p in parts)
                bad_row = n_rows + b
                if x_finite:        # the chunk stopped at the bad row without moving
                    x, carry, x_row = ch.x, ch.carry, done + max(ch.iterations, 1) - 1
                else:               # safety net: the chunk start
                    x, carry, x_row = x0, c0, done
                parts.append(h)
                done += min(max(ch.iterations, 1), b + 1) if bad.size else max(ch.iterations, 1)
                status = "nonfinite"
                break
            x, carry = ch.x, ch.carry
            conv, stall = bool(ch.converged), bool(ch.stalled)
            parts.append(h)
            done += int(ch.iterations)
            if on_chunk is not None:
                on_chunk(x, carry, done, np.concatenate(parts))
            if progress is not None and ch.iterations and len(h):
                info = {"iteration": done, "max_iter": max_iter, "stage": stage,
                        "energy": h[-1, 0], "residual": h[-1, 1],
                        "min_jacobian": h[-1, 3], "folded": int(h[-1, 5]),
                        "seconds": time.perf_counter() - t0, "converged": conv}
                info.update(ch.report or {})
                progress(info)
            if ch.interrupted:
                status = "interrupted"
                break
            if stop is not None and stop(np.concatenate(parts)):
                status = "stopped"
                break
            if ch.iterations == 0 and not conv:
                stall = True
    except KeyboardInterrupt:
        status = "interrupted"      # x, carry, done: the last completed chunk
    all_rows = np.concatenate(parts) if parts else np.zeros((0, n_columns))
    if status is None:
        status = "converged" if conv else "stalled" if stall else "max_iter"
    return Outcome(x, carry, done, all_rows, status, bad_row, x_row)
