#!/usr/bin/env python
"""Per-iteration time of block-Jacobi and Newton-Krylov on an accelerator (or CPU).

Runs as is on a GPU machine from the repository root::

    python benchmarks/gpu.py                          # 1025^2, 2049^2, 4097^2 nodes
    python benchmarks/gpu.py --sizes 1025 2049 4097
    python benchmarks/gpu.py --quick                  # 33^2, 65^2 (CPU smoke run)
    python benchmarks/gpu.py --shard                  # nodes/simplices over all devices
    python benchmarks/gpu.py --json gpu.json --compare base.json

Prints the jax devices, then for each size (perturbed unit square, harmonic
functional, float64): ms per block-Jacobi iteration of the library's jitted
``run_chunk`` ((T(n) - T(0)) / n, T(0) the per-chunk tau cap), ms per
Newton-Krylov iteration (``_newton_chunk``, chunk 1, as the solver runs it:
cg_rtol 1e-2, <= 200 CG steps) and per CG step ((T(40 steps) - T(10 steps)) / 30),
nodes per second, and the device memory in use / peak where the backend reports
it.  Every argument is placed on the device before timing, and the timed loop
is only ``jax.block_until_ready(kernel(*device_args))``: no host transfer.
The grid is built on the host with NumPy (about a minute and ~30 GB of host
memory at 4097^2).  A size that fails (e.g. out of memory) is reported and the
larger sizes are skipped.
"""
from __future__ import annotations

import argparse
import gc
import math
import sys
import time
import traceback
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import gridjax as gj  # noqa: E402,F401  (enables float64)
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

from benchmarks.common import (Recorder, add_common_args, finish, fit_exponent,  # noqa: E402
                               machine_info, perturbed_square, print_machine, say,
                               size_label)

DEFAULT_SIZES = (1025, 2049, 4097)
QUICK_SIZES = (33, 65)
CG_FIXED = (10, 40)


def bj_iters(n):
    return 32 if n <= 1025 else 16


def device_memory():
    """(bytes in use, peak bytes) summed over the devices, or (None, None)."""
    use = peak = 0
    try:
        for d in jax.local_devices():
            s = d.memory_stats() or {}
            if "bytes_in_use" not in s:
                return None, None
            use += s["bytes_in_use"]
            peak += s.get("peak_bytes_in_use", 0)
    except Exception:  # noqa: BLE001 - not supported on this backend
        return None, None
    return use, peak


def best_of(f, repeat):
    ts = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        f()
        ts.append(time.perf_counter() - t0)
    return min(ts)


def bench_size(n, args, rec):
    from gridjax import assemble as asm
    from gridjax.solvers.block_jacobi import COLUMNS, run_chunk
    from gridjax.solvers.drive import DEFAULT_CHUNK
    from gridjax.solvers.gradient_based import _newton_chunk

    t0 = time.perf_counter()
    mesh = perturbed_square(n)
    prob, spec = asm.build(mesh, gj.functionals.harmonic())
    N = mesh.n_nodes
    x0 = mesh.points
    if args.shard and len(jax.devices()) > 1:
        from gridjax.sharding import shard
        x0, prob, _ = shard(x0, prob, jax.devices())     # sharded device arrays
    else:
        prob = jax.device_put(prob)
        x0 = jax.device_put(jnp.asarray(x0))
    # scalars: uncommitted device arrays (usable with sharded operands too)
    f64 = lambda v: jnp.asarray(v, x0.dtype)  # noqa: E731
    C = min(bj_iters(n), DEFAULT_CHUNK)
    bj_args = {k: (x0, f64(0.5), prob, spec, jnp.asarray(k), f64(0.0),
                   f64(1.0), f64(0.0), f64(0.5), f64(0.0)) for k in (0, C)}
    nt_common = (x0, prob, spec, jnp.asarray(1), f64(0.0))
    rtol_nat, rtol_fix = f64(1e-2), f64(0.0)
    jax.block_until_ready((x0, prob, bj_args, nt_common))
    t_build = time.perf_counter() - t0

    def bj(k):
        return run_chunk(*bj_args[k], chunk=DEFAULT_CHUNK)

    def newton(steps, rtol):
        return _newton_chunk(*nt_common, chunk=1, cg_steps=steps, cg_rtol=rtol)

    # compile and warm up (results read back here, outside the timed loops)
    t0 = time.perf_counter()
    out = jax.block_until_ready(bj(C))
    jax.block_until_ready(bj(0))
    it = int(out[3])
    nat = jax.block_until_ready(newton(200, rtol_nat))
    fixed = [jax.block_until_ready(newton(k, rtol_fix)) for k in CG_FIXED]
    t_compile = time.perf_counter() - t0
    cg_col = COLUMNS.index("eps")           # the Newton history keeps its CG count there
    cg_nat = int(float(nat[2][0, cg_col]))
    cg_fix = [int(float(f[2][0, cg_col])) for f in fixed]
    del out, nat, fixed

    # timed: device arguments only, block_until_ready only
    r = args.repeat
    t_C = best_of(lambda: jax.block_until_ready(bj(C)), r)
    t_0 = best_of(lambda: jax.block_until_ready(bj(0)), r)
    t_nat = best_of(lambda: jax.block_until_ready(newton(200, rtol_nat)), r)
    t_k = [best_of(lambda k=k: jax.block_until_ready(newton(k, rtol_fix)), r) for k in CG_FIXED]
    per_bj = (t_C - t_0) / max(it, 1)
    dk = cg_fix[1] - cg_fix[0]
    per_cg = (t_k[1] - t_k[0]) / dk if dk > 0 else float("nan")
    mem_use, mem_peak = device_memory()
    lab = size_label(n)
    row = dict(n=n, N=N, bj=per_bj, setup=t_0, newton=t_nat, cg=cg_nat, cg_step=per_cg,
               build=t_build, compile=t_compile)
    for m, v, u in (("nodes", N, ""), ("bj_ms_per_iteration", per_bj * 1e3, "ms"),
                    ("bj_chunk_setup_ms", t_0 * 1e3, "ms"), ("bj_iterations_timed", it, ""),
                    ("bj_nodes_per_second", N / per_bj, "1/s"),
                    ("newton_ms_per_iteration", t_nat * 1e3, "ms"),
                    ("newton_cg_steps", cg_nat, ""),
                    ("newton_ms_per_cg_step", per_cg * 1e3, "ms"),
                    ("newton_nodes_per_second", N / t_nat, "1/s"),
                    ("build_s", t_build, "s"), ("compile_s", t_compile, "s"),
                    ("device_bytes_in_use", mem_use, "B"), ("device_peak_bytes", mem_peak, "B")):
        rec.add("gpu", lab, m, v, u)
    rec.ratio(f"gpu/{lab}/newton_iteration_over_bj_iteration", t_nat / per_bj, better="lower")
    mem = "-" if mem_peak is None else f"{mem_peak / N:.0f}"
    say(f"{lab:>10} {N:>10} {per_bj * 1e3:>9.3f} {N / per_bj / 1e6:>9.1f} {t_0 * 1e3:>9.2f} "
        f"{t_nat * 1e3:>10.2f} {cg_nat:>4} {per_cg * 1e3:>8.3f} {N / t_nat / 1e6:>9.2f} "
        f"{mem:>10} {t_build:>7.1f} {t_compile:>9.1f}")
    del bj_args, nt_common, prob, x0, mesh
    gc.collect()
    return row


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_common_args(ap)
    ap.add_argument("--sizes", nargs="+", type=int, default=None,
                    help=f"nodes per side (default {' '.join(map(str, DEFAULT_SIZES))}; "
                    f"--quick: {' '.join(map(str, QUICK_SIZES))})")
    ap.add_argument("--repeat", type=int, default=None, help="timed calls, best kept "
                    "(default 5, quick 2)")
    ap.add_argument("--shard", action="store_true",
                    help="shard nodes and simplices over all jax devices (gridjax.sharding)")
    args = ap.parse_args(argv)
    sizes = tuple(args.sizes or (QUICK_SIZES if args.quick else DEFAULT_SIZES))
    args.repeat = args.repeat or (2 if args.quick else 5)
    mode = "quick" if args.quick else "full"
    info = machine_info()
    print_machine(info, f"gridjax device benchmark, mode={mode}, sizes {sizes}")
    for d in jax.devices():
        say(f"  device {d.id}: {d.device_kind} ({d.platform})")
    rec = Recorder("gpu", mode)
    say("\nper iteration, best of {r} (device arguments, block_until_ready only)".format(
        r=args.repeat))
    say(f"{'size':>10} {'nodes':>10} {'bj ms/it':>9} {'bj Mn/s':>9} {'setup ms':>9} "
        f"{'newton ms':>10} {'CG':>4} {'ms/CG':>8} {'nt Mn/s':>9} {'peak B/n':>10} "
        f"{'build s':>7} {'compile s':>9}")
    rows = []
    for n in sizes:
        try:
            rows.append(bench_size(n, args, rec))
        except Exception as e:  # noqa: BLE001 - report (e.g. out of memory), skip larger sizes
            say(f"{size_label(n):>10} FAILED: {type(e).__name__}: {str(e)[:300]}")
            traceback.print_exc(limit=2)
            rec.check("size_ran", size_label(n), 0.0, 1.0, False, fatal=False)
            break
    if len(rows) >= 2:
        N = [r["N"] for r in rows]
        span = f"{size_label(rows[0]['n'])}..{size_label(rows[-1]['n'])}"
        for key, name in (("bj", "bj_iteration"), ("cg_step", "newton_cg_step"),
                          ("newton", "newton_iteration")):
            t = [r[key] for r in rows]
            if all(v > 0 and math.isfinite(v) for v in t):
                p = fit_exponent(N, t)
                rec.add("exponent", span, name, p, "")
                rec.ratio(f"exponent/{span}/{name}", p, better="lower")
                say(f"exponent of {name} time ~ N^p over {span}: {p:.3f}")
    out, code = finish(rec, args, info, argv, sizes=list(sizes), repeat=args.repeat)
    out["exit_code"] = code
    return out


if __name__ == "__main__":
    sys.exit(main()["exit_code"])
