"""``devices=`` across processes: two and four local ``jax.distributed`` CPU
processes (gloo collectives) give the single-process grid (issue 12, item 5).

The sharded solvers never exchange messages of their own (XLA's SPMD
partitioner inserts the collectives), so the same call spans hosts; what needs
care is bringing a row-sharded result back to the host, which
``gridjax.sharding.to_host`` gathers from every process.
"""
import json
import os
import pathlib
import socket
import subprocess
import sys

import numpy as np
import pytest

import gridjax as gj

ROOT = pathlib.Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks.common import perturbed_square  # noqa: E402

SCRIPT = pathlib.Path(__file__).parent / "scripts" / "distributed_run.py"


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _run(n, tmp_path, solvers):
    path = tmp_path / f"out{n}.json"
    port = str(_free_port())
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    env["XLA_FLAGS"] = " ".join(f for f in env.get("XLA_FLAGS", "").split()
                                if "host_platform_device_count" not in f)
    procs = [subprocess.Popen([sys.executable, str(SCRIPT), str(i), str(n), port, str(path),
                               ",".join(solvers)],
                              env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True) for i in range(n)]
    errs = []
    for p in procs:
        try:
            _, err = p.communicate(timeout=600)
        except subprocess.TimeoutExpired:
            for q in procs:
                q.kill()
            raise
        errs.append((p.returncode, err[-2000:]))
    assert all(rc == 0 for rc, _ in errs), errs
    return json.loads(path.read_text())


RUNS = (("block_jacobi", 0.0, 40), ("newton", 1e-10, 100))


# four processes on a 2-core machine: 21 s (slow); two: 12 s.  The default run
# spans two processes with block-Jacobi (40 iterations, a collective each); the
# Newton-Krylov solve across processes is in the slow four-process case (the
# default run has it sharded over four devices of one process, test_sharding).
@pytest.mark.parametrize("n,solvers", [(2, ("block_jacobi",)),
                                       pytest.param(4, ("block_jacobi", "newton"),
                                                    marks=pytest.mark.slow)])
def test_distributed_processes_reproduce_the_single_process_grid(n, solvers, tmp_path):
    mesh = perturbed_square(17)
    out = _run(n, tmp_path, solvers)
    assert out["process_count"] == n and out["devices"] == n
    for solver, tol, its in (run for run in RUNS if run[0] in solvers):
        ref = gj.optimize(mesh, solver=solver, tol=tol, max_iter=its)
        got = out[solver]
        assert got["iterations"] == ref.iterations
        assert got["converged"] == ref.converged == (solver == "newton")
        np.testing.assert_allclose(np.asarray(got["points"]), ref.mesh.points, rtol=0,
                                   atol=1e-12)
        # and not trivially: the grid moved from its start
        assert np.abs(ref.mesh.points - mesh.points).max() > 1e-3


@pytest.mark.parametrize("n", [5, 9, 33])
def test_halo_of_two_shards_is_one_grid_line(n):
    """bench_distributed's halo count: split in two by rows, an n x n grid's
    cut runs along one grid line, so the shards use n nodes the other one owns
    (d + d + d^2 float64 each per assembly pass in 2D: 64 bytes)."""
    from benchmarks.bench_distributed import halo
    h = halo(n, 2)
    assert h["ghost_total"] == n and min(h["ghost_nodes"]) > 0
    assert h["bytes_per_assembly_pass"] == 64 * n
    four = halo(n, 4)
    assert n <= four["ghost_total"] <= 3 * 2 * n      # three cuts, two sides each


@pytest.mark.slow     # 25 s: four processes compile and run on two cores
def test_distributed_benchmark_quick_runs(tmp_path):
    from benchmarks import bench_distributed
    path = tmp_path / "d.json"
    out = bench_distributed.main(["--quick", "--json", str(path)])
    assert out["exit_code"] == 0
    data = json.loads(path.read_text())
    assert data["checks"] and all(c["ok"] for c in data["checks"])
