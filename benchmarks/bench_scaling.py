#!/usr/bin/env python
"""Per-iteration cost and memory of block-Jacobi and Newton-Krylov against the
number of nodes N (harmonic functional, perturbed unit square).

1. ``bj``: ms per block-Jacobi iteration of the library's jitted ``run_chunk``,
   measured as in ``bench_block_jacobi.py``: per it = (T(n iterations) - T(0)) / n
   (T(0) = the per-chunk set-up, the tau cap), best of interleaved calls.
2. ``newton``: one Newton-Krylov iteration of the library's jitted chunk
   (``gridjax.solvers.gradient_based._newton_chunk`` with chunk = 1, n_iter = 1):
   the energy, residual and nodal blocks, the truncated PCG on autodiff
   Hessian-vector products, the barrier/Armijo line search.  Timed as the solver
   runs it (cg_rtol = 1e-2, <= 200 CG steps: ``natural``, its CG count shown),
   and with a fixed number of CG steps (cg_rtol = 0, 10 and 40 steps) to give
   the cost per CG step and the fixed part:  per step = (T(40) - T(10)) / 30.
3. exponents p of time ~ N^p: least squares over the sizes >= 129^2 and the
   two-point exponent between 129^2 and the largest size (goal <= 1.1);
4. memory: a subprocess per (size, solver) builds the grid and runs
   ``gj.optimize(..., max_iter=4)`` (block-Jacobi) or one Newton iteration and
   reports its peak RSS (VmHWM); bytes per node = peak / N, and the increment
   over a 9^2 run of the same (Python + jax + XLA) / N.  The largest run must
   fit in 24 GiB (and in this machine's memory).

Usage::

    python benchmarks/bench_scaling.py            # 129^2 .. 1025^2 (~6 min, 2 cores)
    python benchmarks/bench_scaling.py --quick    # 65^2, 129^2
    python benchmarks/bench_scaling.py --quick --json now.json --compare base.json

Gated ratios: the exponents and bytes/node (lower is better) and the cost of one
Newton iteration / CG step in block-Jacobi iterations.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks.common import (Recorder, add_common_args, fit_exponent,  # noqa: E402
                               finish, interleaved, machine_info, peak_rss_bytes,
                               print_machine, say, size_label)

DEFAULT_JSON = ROOT / "benchmarks" / "results" / "scaling.json"
EXPONENT_GOAL = 1.1
MEMORY_LIMIT = 24 * 2 ** 30
CG_FIXED = (10, 40)

MODES = {
    "full": dict(sizes=(129, 257, 513, 1025), fit_from=129, repeat=3, mem=True),
    "quick": dict(sizes=(65, 129), fit_from=65, repeat=3, mem=True),
    "tiny": dict(sizes=(17, 33), fit_from=17, repeat=1, mem=True),
}


def bj_iters(n):
    return 32 if n <= 257 else 16 if n <= 513 else 8


# ---------------------------------------------------------------------------
# memory child
# ---------------------------------------------------------------------------
def memory_child(n, solver):
    """Run in a subprocess: build, a few iterations, print peak RSS as JSON."""
    import gridjax as gj
    from benchmarks.common import perturbed_square
    t0 = time.perf_counter()
    mesh = perturbed_square(n)
    rss_mesh = peak_rss_bytes()
    kw = {"max_iter": 4} if solver == "block_jacobi" else {"max_iter": 1, "chunk": 1}
    res = gj.optimize(mesh, solver=solver, tol=0.0, **kw)
    print(json.dumps({"n": n, "solver": solver, "nodes": mesh.n_nodes,
                      "iterations": int(res.iterations), "peak_rss": peak_rss_bytes(),
                      "peak_rss_after_mesh": rss_mesh,
                      "seconds": time.perf_counter() - t0}))


def run_memory(n, solver, timeout=900):
    cmd = [sys.executable, str(Path(__file__).resolve()), "--memory-child", str(n), solver]
    env = dict(os.environ)
    env.setdefault("JAX_PLATFORMS", "cpu")
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env, cwd=ROOT)
    if p.returncode != 0:
        raise RuntimeError(f"memory child {n} {solver} failed ({p.returncode}):\n"
                           f"{p.stderr[-2000:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])


# ---------------------------------------------------------------------------
# timings
# ---------------------------------------------------------------------------
def time_sizes(cfg, rec, repeat):
    import gridjax as gj
    import jax.numpy as jnp
    from gridjax import assemble as asm
    from gridjax.solvers.block_jacobi import COLUMNS
    from gridjax.solvers.gradient_based import _newton_chunk
    from benchmarks.common import block, make_chunk, perturbed_square

    cg_col = COLUMNS.index("eps")          # the Newton history keeps its CG count there
    say(f"\n[1] per-iteration time (best of interleaved calls; repeat={repeat})")
    say("    bj = block-Jacobi (run_chunk, (T(n) - T(0)) / n); newton = one Newton-Krylov "
        "iteration as the solver runs it\n    (cg_rtol 1e-2, <= 200 CG steps; its CG count); "
        f"cg step = (T({CG_FIXED[1]} steps) - T({CG_FIXED[0]} steps)) / "
        f"{CG_FIXED[1] - CG_FIXED[0]}, fixed = T({CG_FIXED[0]}) - {CG_FIXED[0]} steps")
    say(f"{'size':>10} {'nodes':>9} {'bj ms':>8} {'bj setup':>8} {'newton ms':>10} {'CG':>4} "
        f"{'cg step':>8} {'fixed ms':>8} {'nt/bj':>6} {'compile s':>9} {'Mnode/s bj':>10}")
    spec_f = gj.functionals.harmonic()
    out = []
    for n in cfg["sizes"]:
        mesh = perturbed_square(n)
        prob, spec = asm.build(mesh, spec_f)
        x0 = jnp.asarray(mesh.points)
        C = bj_iters(n)
        run = make_chunk(prob, spec)
        t0 = time.perf_counter()
        o = block(run(x0, C))
        compile_s = time.perf_counter() - t0
        it = int(o[3])
        block(run(x0, 0))

        one, zero = jnp.asarray(1), jnp.asarray(0.0)
        rtol = {1e-2: jnp.asarray(1e-2), 0.0: jnp.asarray(0.0)}

        def newton(cg_steps, cg_rtol):
            return _newton_chunk(x0, prob, spec, one, zero, chunk=1, cg_steps=cg_steps,
                                 cg_rtol=rtol[cg_rtol])

        t0 = time.perf_counter()
        nat = block(newton(200, 1e-2))
        cg_fix = []
        for k in CG_FIXED:
            cg_fix.append(int(float(block(newton(k, 0.0))[2][0, cg_col])))
        compile_s += time.perf_counter() - t0
        cg_nat = int(float(nat[2][0, cg_col]))
        ts = interleaved({"C": lambda: block(run(x0, C)), "0": lambda: block(run(x0, 0)),
                          "nat": lambda: block(newton(200, 1e-2)),
                          "k0": lambda: block(newton(CG_FIXED[0], 0.0)),
                          "k1": lambda: block(newton(CG_FIXED[1], 0.0))}, repeat)
        setup = min(ts["0"])
        bj = min((t - setup) / max(it, 1) for t in ts["C"])
        nt = min(ts["nat"])
        dk = cg_fix[1] - cg_fix[0]
        step = (min(ts["k1"]) - min(ts["k0"])) / dk if dk > 0 else float("nan")
        fixed = min(ts["k0"]) - cg_fix[0] * step
        N = mesh.n_nodes
        lab = size_label(n)
        r = dict(n=n, N=N, bj=bj, setup=setup, newton=nt, cg=cg_nat, step=step, fixed=fixed,
                 compile=compile_s, cg_fixed=cg_fix)
        out.append(r)
        for m, v, u in (("nodes", N, ""), ("bj_ms_per_iteration", bj * 1e3, "ms"),
                        ("bj_chunk_setup_ms", setup * 1e3, "ms"),
                        ("bj_iterations_timed", it, ""),
                        ("newton_ms_per_iteration", nt * 1e3, "ms"),
                        ("newton_cg_steps", cg_nat, ""),
                        ("newton_ms_per_cg_step", step * 1e3, "ms"),
                        ("newton_fixed_ms", fixed * 1e3, "ms"),
                        ("newton_cg_steps_fixed_runs", cg_fix, ""),
                        ("compile_s", compile_s, "s"),
                        ("bj_nodes_per_second", N / bj, "1/s"),
                        ("newton_nodes_per_second", N / nt, "1/s")):
            rec.add("scaling", lab, m, v, u)
        rec.ratio(f"scaling/{lab}/newton_iteration_over_bj_iteration", nt / bj, better="lower")
        rec.ratio(f"scaling/{lab}/newton_cg_step_over_bj_iteration", step / bj, better="lower")
        say(f"{lab:>10} {N:>9} {bj * 1e3:>8.3f} {setup * 1e3:>8.2f} {nt * 1e3:>10.2f} "
            f"{cg_nat:>4} {step * 1e3:>8.3f} {fixed * 1e3:>8.2f} {nt / bj:>6.1f} "
            f"{compile_s:>9.1f} {N / bj / 1e6:>10.2f}")
    return out


def exponents(cfg, rec, rows):
    sel = [r for r in rows if r["n"] >= cfg["fit_from"]]
    if len(sel) < 2:
        return {}
    N = [r["N"] for r in sel]
    first, last = sel[0], sel[-1]
    span = f"{size_label(first['n'])}..{size_label(last['n'])}"
    res = {}
    say(f"\n[2] exponents p of time ~ N^p over {span} (goal <= {EXPONENT_GOAL})")
    say(f"{'quantity':>26} {'least sq.':>9} {'2-point':>8} {'consecutive':>24}")
    for key, name in (("bj", "bj_iteration"), ("step", "newton_cg_step"),
                      ("newton", "newton_iteration"), ("fixed", "newton_fixed_part")):
        t = [r[key] for r in sel]
        if not all(v > 0 and math.isfinite(v) for v in t):
            continue
        p = fit_exponent(N, t)
        p2 = math.log(t[-1] / t[0]) / math.log(N[-1] / N[0])
        loc = [math.log(t[i + 1] / t[i]) / math.log(N[i + 1] / N[i]) for i in range(len(t) - 1)]
        rec.add("exponent", span, f"{name}_least_squares", p, "")
        rec.add("exponent", span, f"{name}_two_point", p2, "")
        rec.add("exponent", span, f"{name}_consecutive", loc, "")
        if key in ("bj", "step", "newton"):
            rec.ratio(f"exponent/{span}/{name}", p, better="lower",
                      target=EXPONENT_GOAL if key != "newton" else None)
        res[name] = (p, p2)
        say(f"{name:>26} {p:>9.3f} {p2:>8.3f} {', '.join(f'{q:.2f}' for q in loc):>24}")
    return res


def memory(cfg, rec, sizes):
    say("\n[3] peak RSS (VmHWM) of a fresh subprocess: build + gj.optimize(max_iter=4) "
        "(block-Jacobi) or one Newton iteration")
    base = {s: run_memory(9, s) for s in ("block_jacobi", "newton")}
    mib = {s: base[s]["peak_rss"] / 2 ** 20 for s in base}
    say(f"    baseline (9x9: Python + jax + XLA): block_jacobi {mib['block_jacobi']:.0f} MiB, "
        f"newton {mib['newton']:.0f} MiB")
    say(f"{'size':>10} {'nodes':>9} {'solver':>13} {'peak MiB':>9} {'bytes/node':>10} "
        f"{'incr. B/node':>12} {'mesh MiB':>9} {'child s':>8}")
    try:
        total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError):  # pragma: no cover
        total = MEMORY_LIMIT
    out = {}
    for n in sizes:
        lab = size_label(n)
        for s in ("block_jacobi", "newton"):
            m = run_memory(n, s)
            N = m["nodes"]
            bpn = m["peak_rss"] / N
            inc = (m["peak_rss"] - base[s]["peak_rss"]) / N
            out[(n, s)] = m
            for k, v, u in (("peak_rss_bytes", m["peak_rss"], "B"), ("bytes_per_node", bpn, "B"),
                            ("incremental_bytes_per_node", inc, "B"),
                            ("baseline_peak_rss_bytes", base[s]["peak_rss"], "B"),
                            ("child_seconds", m["seconds"], "s")):
                rec.add(f"memory/{s}", lab, k, v, u)
            say(f"{lab:>10} {N:>9} {s:>13} {m['peak_rss'] / 2**20:>9.0f} {bpn:>10.0f} "
                f"{inc:>12.0f} {m['peak_rss_after_mesh'] / 2**20:>9.0f} {m['seconds']:>8.1f}")
        if n == sizes[-1]:
            for s in ("block_jacobi", "newton"):
                m = out[(n, s)]
                rec.ratio(f"memory/{lab}/{s}/bytes_per_node", m["peak_rss"] / m["nodes"],
                          better="lower", unit="B")
                if m["nodes"] >= 100_000:      # below, the increment is mostly noise
                    rec.ratio(f"memory/{lab}/{s}/incremental_bytes_per_node",
                              (m["peak_rss"] - base[s]["peak_rss"]) / m["nodes"],
                              better="lower", unit="B")
                lim = min(MEMORY_LIMIT, total)
                rec.check(f"peak_rss_fits_{lim / 2**30:.0f}GiB", f"{lab}/{s}", m["peak_rss"], lim,
                          m["peak_rss"] < lim, fatal=False)
    return out


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_common_args(ap, default_json=DEFAULT_JSON)
    ap.add_argument("--tiny", action="store_true", help=argparse.SUPPRESS)   # smoke test
    ap.add_argument("--sizes", nargs="+", type=int, default=None)
    ap.add_argument("--repeat", type=int, default=None)
    ap.add_argument("--no-memory", action="store_true", help="skip the memory subprocesses")
    ap.add_argument("--memory-child", nargs=2, metavar=("N", "SOLVER"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.memory_child:
        memory_child(int(args.memory_child[0]), args.memory_child[1])
        return {"exit_code": 0}
    mode = "tiny" if args.tiny else "quick" if args.quick else "full"
    cfg = dict(MODES[mode])
    if args.sizes:
        cfg["sizes"] = tuple(args.sizes)
        cfg["fit_from"] = min(max(129, min(args.sizes)), max(args.sizes))
        if len([s for s in args.sizes if s >= cfg["fit_from"]]) < 2:
            cfg["fit_from"] = min(args.sizes)
    repeat = args.repeat or cfg["repeat"]
    info = machine_info()
    print_machine(info, f"gridjax scaling benchmark, mode={mode}, sizes {cfg['sizes']}")
    rec = Recorder("scaling", mode)
    rows = time_sizes(cfg, rec, repeat)
    exponents(cfg, rec, rows)
    if cfg["mem"] and not args.no_memory:
        memory(cfg, rec, cfg["sizes"])
    out, code = finish(rec, args, info, argv, config=cfg, repeat=repeat)
    out["exit_code"] = code
    return out


if __name__ == "__main__":
    sys.exit(main()["exit_code"])
