"""The progress line of the iterative commands of :mod:`gridjax.cli`.

:class:`Progress` is one self-overwriting status line on stderr (stage,
iteration, energy, residual, min J, folded simplices) fed by the solvers'
``progress`` dicts; the stages are untangling (the regularisation of 4.5, then
Garanzha-Kaporin's chi) and the barrier iteration (4.14).  ``_progress(args)`` is the
context manager of a command (``None`` with ``--quiet``, closed after the run).
"""
from __future__ import annotations

import contextlib
import sys
import time

STAGES = {0: "untangle (4.5)", 1: "untangle (chi)", 2: "barrier (4.14)"}


class Progress:
    """One self-overwriting status line on stderr (plain lines when not a tty).

    Shows the stage, iteration, energy, residual, min J and the number of folded
    simplices (J <= 0) from the ``progress`` dicts the solvers pass.  ``stages``
    overrides the stage labels (e.g. the solver's name for the barrier stage).
    """

    def __init__(self, stream=None, every=0.2, stages=None):
        # sys.stderr at call time, not import time (it may have been replaced since)
        stream = sys.stderr if stream is None else stream
        self.stream, self.every, self.last = stream, every, 0.0
        self.tty = getattr(stream, "isatty", lambda: False)()
        self.stages = {**STAGES, **(stages or {})}
        self.pending = None     # the last dict not written because of the throttle

    def __call__(self, p):
        now = time.perf_counter()
        if now - self.last < self.every and not p.get("converged"):
            self.pending = p
            return
        self.last, self.pending = now, None
        self._write(p)

    def _write(self, p):
        energy = p.get("energy")
        e = f"energy {float(energy): .6e}  " if energy is not None else ""
        line = (f"{self.stages.get(p['stage'], p['stage']):>16}  it {p['iteration']:6d}  "
                f"{e}residual {p['residual']:.2e}  min J {p['min_jacobian']: .3e}  "
                f"folded {p['folded']:5d}")
        if self.tty:
            self.stream.write("\r" + line)
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def close(self):
        if self.pending is not None:      # always show where the run ended
            self._write(self.pending)
            self.pending = None
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()


@contextlib.contextmanager
def _progress(args):
    """The progress line of an iterative command (None with --quiet), closed after."""
    if args.quiet:
        yield None
        return
    label = "barrier (4.14)" if args.solver == "block_jacobi" else f"barrier ({args.solver})"
    prog = Progress(stages={2: label})
    try:
        yield prog
    finally:
        prog.close()
