"""The result object shared by all solvers."""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..mesh import Mesh
from ..sharding import to_host


@dataclass
class OptimizeResult:
    """mesh: the optimised mesh (a new object); converged; iterations;
    history: dict of per-iteration arrays -- ``energy``, ``residual``
    (scale-free), ``max_residual`` (max |R_n|), ``min_jacobian``, ``tau``,
    ``folded`` (simplices with J <= 0), ``eps`` (regularisation, untangling),
    ``stage`` (0 book untangling, 1 Garanzha-Kaporin, 2 barrier).
    status: "converged", "max_iter", "stalled", "interrupted" (Ctrl-C: the last
    completed iterate), "nonfinite" (NaN/inf energy: the last finite iterate, set
    on the ``.result`` of the :class:`gridjax.errors.NonFiniteEnergyError`
    raised), "unfolded" / "folded" (``untangle(optimize=False)``), "traced"
    (under ``jax.jit``: ``converged`` is then a traced bool).
    energy: I^h at the result; a JAX scalar, differentiable, under ``jax.grad``."""

    mesh: Mesh
    converged: bool
    iterations: int
    history: dict = field(default_factory=dict)
    message: str = ""
    solver: str = ""
    seconds: float = 0.0
    status: str = ""
    energy: object = None   # I^h at the result (differentiable under jax.grad)

    def __post_init__(self):
        if self.energy is None and len(self.history.get("energy", ())):
            self.energy = float(self.history["energy"][-1])

    def __repr__(self):
        return (f"OptimizeResult(solver={self.solver!r}, converged={self.converged}, "
                f"iterations={self.iterations}, message={self.message!r}, mesh={self.mesh!r})")


def warn_if_max_iter(res, entry: str, tol, max_iter, stacklevel: int = 3,
                     limit: str = "max_iter"):
    """:class:`~gridjax.errors.ConvergenceWarning` when ``res`` stopped at
    ``max_iter`` (status "max_iter"); other statuses say why themselves."""
    if res.status != "max_iter":
        return
    import warnings

    from ..errors import ConvergenceWarning
    r = np.asarray(res.history.get("residual", ()))
    r = r[np.isfinite(r)]
    last = f"residual {r[-1]:.2g} > tol {tol:g}" if r.size else f"tol {tol:g} not reached"
    warnings.warn(f"{entry} stopped at {limit}={max_iter} without converging ({last}, "
                  f"{res.iterations} iterations in all); raise {limit} or tol, or look at "
                  "res.history", ConvergenceWarning, stacklevel=stacklevel)


def concat_history(parts: list[dict]) -> dict:
    keys = []
    for p in parts:
        keys += [k for k in p if k not in keys]
    out = {}
    for k in keys:
        arrs = [np.asarray(p[k]) if k in p else np.full(len(next(iter(p.values()))), np.nan)
                for p in parts if p]
        out[k] = np.concatenate(arrs) if arrs else np.zeros(0)
    return out


def from_outcome(mesh, out, name, t0, n_real, rename=None):
    """OptimizeResult from a driver Outcome; NonFiniteEnergyError for status nonfinite."""
    from .block_jacobi import COLUMNS
    history = {c: out.rows[:, i] for i, c in enumerate(COLUMNS)}
    for old, new in (rename or {}).items():
        history[new] = history.pop(old)
    history["stage"] = np.full(out.rows.shape[0], 2)
    msg = {"converged": "converged", "max_iter": "max_iter reached",
           "stalled": "stalled: no step decreases the energy",
           "interrupted": f"interrupted at iteration {out.done}",
           "nonfinite": f"the energy became non-finite at iteration {out.bad_row}; the last "
                        "finite iterate is kept -- check the control function / functional "
                        "for NaN there"}[out.status]
    res = OptimizeResult(mesh.with_points(to_host(out.x)[:n_real]),
                         out.status == "converged", out.done, history, msg, name,
                         time.perf_counter() - t0, out.status)
    if out.status == "nonfinite":
        from ..errors import NonFiniteEnergyError
        raise NonFiniteEnergyError(msg, iteration=out.bad_row, result=res)
    return res
