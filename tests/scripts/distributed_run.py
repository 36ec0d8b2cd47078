"""One process of a ``jax.distributed`` CPU run (tests/test_distributed.py).

argv: process id, number of processes, coordinator port, output JSON path
(written by process 0), and the solvers to run (comma-separated names of RUNS).  Every process sees one CPU device; the run's
``jax.devices()`` lists all processes' devices, cross-process collectives go
through gloo.  The block-Jacobi and Newton(-Krylov) solves with
``devices=jax.devices()`` then span the processes.
"""
import json
import sys

import jax

pid, n, port, path = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3], sys.argv[4]
solvers = sys.argv[5].split(",")
jax.config.update("jax_enable_x64", True)
jax.config.update("jax_cpu_collectives_implementation", "gloo")
jax.distributed.initialize(coordinator_address=f"127.0.0.1:{port}", num_processes=n,
                           process_id=pid, local_device_ids=[0])

import numpy as np  # noqa: E402

import gridjax as gj  # noqa: E402

sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[2]))
from benchmarks.common import perturbed_square  # noqa: E402

#: block-Jacobi's 40th iterate (every iteration's collectives cost a round trip
#: between the processes), Newton(-Krylov) to convergence
RUNS = (("block_jacobi", 0.0, 40), ("newton", 1e-10, 100))
mesh = perturbed_square(17)
out = {"process_count": jax.process_count(), "devices": len(jax.devices())}
for solver, tol, its in (run for run in RUNS if run[0] in solvers):
    r = gj.optimize(mesh, solver=solver, tol=tol, max_iter=its, devices=jax.devices())
    out[solver] = {"points": np.asarray(r.mesh.points).tolist(), "iterations": r.iterations,
                   "converged": bool(r.converged)}
if pid == 0:
    with open(path, "w") as f:
        json.dump(out, f)
jax.distributed.shutdown()
