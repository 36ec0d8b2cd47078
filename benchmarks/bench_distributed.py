#!/usr/bin/env python
"""Block-Jacobi and Newton(-Krylov) over 1, 2 and 4 local ``jax.distributed`` CPU
processes: the per-iteration cost and the halo each iteration exchanges (issue 12).

Each run starts N processes on this machine (gloo collectives, one CPU device
each) that call ``gj.optimize(mesh, devices=jax.devices())`` on the perturbed
unit square (``benchmarks.common.perturbed_square``): XLA's SPMD partitioner
splits nodes and simplices by rows (``gridjax.sharding``) and inserts the
collectives.  Timed: ``--iters`` block-Jacobi iterations (tol 0) and a Newton
solve to 1e-10, warm (a first call compiles), per iteration.

The halo is counted from the partition itself: for each shard, the nodes its
simplices use that another shard owns ("ghost" nodes).  One assembly pass
gathers their coordinates (d float64 each) and scatters back their residual
and d x d block contributions (d + d^2 float64); a block-Jacobi iteration does
one assembly pass and one energy pass per line-search trial.  With P processes
on one 2-core machine the timings measure the collectives' overhead, not a
speed-up; the bytes give the cost of a real multi-host run for a given network.

Usage::

    python benchmarks/bench_distributed.py            # 129^2, 1/2/4 processes
    python benchmarks/bench_distributed.py --quick    # 33^2, 1/2 processes
"""
from __future__ import annotations

import argparse
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks.common import (Recorder, add_common_args, finish, machine_info,  # noqa: E402
                               perturbed_square, print_machine, say, size_label)

DEFAULT_JSON = ROOT / "benchmarks" / "results" / "distributed.json"
MODES = {"full": dict(size=129, procs=(1, 2, 4), iters=200),
         "quick": dict(size=33, procs=(1, 2), iters=50)}


def worker(pid: int, n: int, port: str, size: int, iters: int, path: str):
    import jax
    jax.config.update("jax_enable_x64", True)
    if n > 1:
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
        jax.distributed.initialize(coordinator_address=f"127.0.0.1:{port}", num_processes=n,
                                   process_id=pid, local_device_ids=[0])
    import gridjax as gj
    mesh = perturbed_square(size)
    out = {"processes": jax.process_count(), "devices": len(jax.devices())}
    for name, kw in (("block_jacobi", dict(solver="block_jacobi", tol=0.0, max_iter=iters)),
                     ("newton", dict(solver="newton", tol=1e-10, max_iter=100))):
        gj.optimize(mesh, devices=jax.devices(), **kw)          # compile
        t0 = time.perf_counter()
        r = gj.optimize(mesh, devices=jax.devices(), **kw)
        dt = time.perf_counter() - t0
        out[name] = {"seconds": dt, "iterations": r.iterations,
                     "energy": float(r.energy), "converged": bool(r.converged)}
    if pid == 0:
        Path(path).write_text(json.dumps(out))
    if n > 1:
        jax.distributed.shutdown()


def _free_port() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return str(s.getsockname()[1])


def run_processes(n: int, size: int, iters: int) -> dict:
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    env["XLA_FLAGS"] = " ".join(f for f in env.get("XLA_FLAGS", "").split()
                                if "host_platform_device_count" not in f)
    with tempfile.TemporaryDirectory() as tmp:
        path, port = str(Path(tmp) / "out.json"), _free_port()
        procs = [subprocess.Popen([sys.executable, __file__, "--worker", str(i), str(n), port,
                                   str(size), str(iters), path], env=env,
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
                 for i in range(n)]
        errs = [p.communicate(timeout=1800) for p in procs]
        if any(p.returncode for p in procs):
            raise RuntimeError("\n".join(e[1][-2000:] for e in errs))
        return json.loads(Path(path).read_text())


def halo(size: int, n: int) -> dict:
    """Ghost nodes per shard of the row partition of gridjax.sharding, and the
    bytes of one assembly pass (gather coordinates, scatter residual + blocks)."""
    import numpy as np
    import gridjax as gj
    from gridjax import assemble as asm
    from gridjax.sharding import pad_problem
    mesh = perturbed_square(size)
    prob, _ = asm.build(mesh, gj.functionals.harmonic())
    xp, pp, _ = pad_problem(mesh.points, prob, n)
    nodes = np.asarray(pp.nodes)
    node_shard = np.arange(xp.shape[0]) // (xp.shape[0] // n)
    simp_shard = np.arange(nodes.shape[0]) // (nodes.shape[0] // n)
    ghosts = []
    for s in range(n):
        used = np.unique(nodes[simp_shard == s])
        ghosts.append(int((node_shard[used] != s).sum()))
    d = mesh.dim
    total = sum(ghosts)
    return {"ghost_nodes": ghosts, "ghost_total": total,
            "bytes_per_assembly_pass": total * 8 * (d + d + d * d)}


def main(argv=None) -> dict:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "--worker":
        a = argv[1:]
        worker(int(a[0]), int(a[1]), a[2], int(a[3]), int(a[4]), a[5])
        return {"exit_code": 0}
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_common_args(ap, default_json=DEFAULT_JSON)
    ap.add_argument("--size", type=int, default=None)
    ap.add_argument("--procs", nargs="+", type=int, default=None)
    ap.add_argument("--iters", type=int, default=None)
    args = ap.parse_args(argv)
    mode = "quick" if args.quick else "full"
    cfg = dict(MODES[mode])
    for k in ("size", "procs", "iters"):
        if getattr(args, k):
            cfg[k] = getattr(args, k)
    info = machine_info()
    lab = size_label(cfg["size"])
    print_machine(info, f"jax.distributed on one machine, mode={mode}, {lab}, processes "
                  f"{list(cfg['procs'])}")
    rec = Recorder("distributed", mode)
    base = {}
    for n in cfg["procs"]:
        out = run_processes(n, cfg["size"], cfg["iters"])
        h = halo(cfg["size"], n) if n > 1 else {"ghost_total": 0, "bytes_per_assembly_pass": 0}
        for solver in ("block_jacobi", "newton"):
            r = out[solver]
            per = r["seconds"] / max(r["iterations"], 1)
            say(f"  {n} process(es), {solver}: {1e3 * per:.2f} ms per iteration "
                f"({r['iterations']} its, {r['seconds']:.2f} s), energy {r['energy']:.12g}")
            rec.add(f"{solver}/{n}p", lab, "ms_per_iteration", 1e3 * per, "ms")
            rec.add(f"{solver}/{n}p", lab, "iterations", r["iterations"], "")
            if n == 1:
                base[solver] = (per, r)
            else:
                rec.ratio(f"{solver}/{n}p_over_1p/{lab}", per / base[solver][0], better="lower")
                rel = abs(r["energy"] - base[solver][1]["energy"]) / abs(base[solver][1]["energy"])
                # Newton ends converged: the same optimum to rounding.  Block-Jacobi
                # stops after --iters unconverged iterations, and sums in another
                # order decide a few step halvings otherwise (measured at 129^2,
                # 200 its, 2 processes: 7e-11); tests/test_distributed.py checks
                # the grids to 1e-12 at 40 iterations
                tol = 1e-12 if solver == "newton" else 1e-9
                rec.check(f"{solver}/{n}p: the single-process energy", lab, rel, tol,
                          rel < tol and r["iterations"] == base[solver][1]["iterations"])
        if n > 1:
            say(f"  halo: {h['ghost_nodes']} ghost nodes per shard, "
                f"{h['bytes_per_assembly_pass'] / 1e3:.1f} kB per assembly pass")
            rec.add(f"halo/{n}p", lab, "ghost_nodes", h["ghost_total"], "count")
            rec.add(f"halo/{n}p", lab, "bytes_per_assembly_pass", h["bytes_per_assembly_pass"],
                    "B")
    rec.print_records()
    out, code = finish(rec, args, info, argv, config=cfg)
    out["exit_code"] = code
    return out


if __name__ == "__main__":
    sys.exit(main()["exit_code"])
