"""XLA CPU compile options for short, compile-bound runs (the CLI, the tests).

A grid solve of a few seconds on CPU spends most of its time compiling the
solver's one big program (the density, its gradient, Hessian blocks and
Hessian-vector products, the line search).  XLA's newer CPU "fusion emitters"
take ~35-45% longer to compile these elementwise-heavy programs than the
classic emitters, for run times within ~±30% (measured on 2 cores, Newton on a
perturbed 65^2 quad grid / 9^3 hex grid: first call 6.1 s -> 3.8 s and
16.8 s -> 10.8 s; warm 0.48 -> 0.64 s and 0.40 -> 0.31 s).  Standard library
only: this must run before JAX creates its CPU backend.
"""
from __future__ import annotations

import os
import sys

FAST_COMPILE_FLAG = "--xla_cpu_use_fusion_emitters=false"


def prefer_fast_compile(environ=os.environ) -> bool:
    """Add :data:`FAST_COMPILE_FLAG` to ``XLA_FLAGS`` unless the user set that
    option; only effective before JAX's backend exists (a fresh process).
    Returns whether the flag is now in effect for backends created later."""
    flags = environ.get("XLA_FLAGS", "")
    if "xla_cpu_use_fusion_emitters" in flags:
        return FAST_COMPILE_FLAG in flags.split()
    if "jax" in sys.modules:
        try:
            from jax._src.xla_bridge import backends_are_initialized
        except ImportError:                  # another JAX: assume it is too late
            return False
        if backends_are_initialized():       # the backend read XLA_FLAGS already
            return False
    environ["XLA_FLAGS"] = (flags + " " + FAST_COMPILE_FLAG).strip()
    return True
