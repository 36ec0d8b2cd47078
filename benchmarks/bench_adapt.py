#!/usr/bin/env python
"""Cost of adaptation (5.3.3) against plain smoothing, and time to converge.

1. ms per block-Jacobi iteration on the same perturbed square, measured side by
   side (best of interleaved calls, per it = (T(n) - T(0)) / n as in
   ``bench_scaling.py``) for
   * ``plain``: the harmonic functional (4.12);
   * ``adaptive``: (5.19) with an analytic control: every iteration evaluates f
     at the nodes, its nodal derivatives (5.3.4), the frozen metric, one step;
   * ``consistent``: the same with the consistent metric (autodiff through f);
   * ``fem_host``: the control is the upstream-FEM solution of (12.1),
     eps = 0.01, recomputed on the grid at every iteration (assembly + sparse
     LU through ``pure_callback``) -- the chapter 12 loop.
   Ratios: each over ``plain`` (lower is better).
2. Time to converge the chapter 12 loop (upstream FEM, eps = 0.01, c_a = 0.5,
   tol 1e-6) with ``gj.adapt``: iterations and seconds at 33^2 and 65^2.

    python benchmarks/bench_adapt.py            # 129^2; loop at 33^2, 65^2
    python benchmarks/bench_adapt.py --quick    # 65^2; loop at 17^2, 33^2
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks.common import (Recorder, add_common_args, block, finish,  # noqa: E402
                               interleaved, machine_info, make_chunk, perturbed_square,
                               print_machine, say, size_label)

DEFAULT_JSON = ROOT / "benchmarks" / "results" / "adapt.json"
MODES = {"full": dict(size=129, loop=(33, 65), iters=32, repeat=3),
         "quick": dict(size=65, loop=(17, 33), iters=32, repeat=3)}


def functionals(mesh):
    import jax.numpy as jnp
    import gridjax as gj
    from gridjax import fem
    P = fem.problem_12(0.01)

    def front(x):
        return jnp.tanh((jnp.sqrt((x[:, 0] - 0.3) ** 2 + (x[:, 1] - 0.4) ** 2) - 0.25) / 0.05)

    F = gj.functionals
    return {
        "plain": F.harmonic(),
        "adaptive": F.adaptive(front, 0.5),
        "consistent": F.adaptive(front, 0.5, metric="consistent"),
        "fem_host": F.adaptive(lambda x: fem.solve(mesh, P.r, P.p, P.f, "upstream",
                                                   points=x), 0.5),
    }


def per_iteration(rec, n, iters, repeat):
    import jax.numpy as jnp
    from gridjax import assemble as asm
    mesh = perturbed_square(n)
    x0 = jnp.asarray(mesh.points)
    runs, its = {}, {}
    for name, fun in functionals(mesh).items():
        prob, spec = asm.build(mesh, fun)
        run = make_chunk(prob, spec)
        its[name] = int(block(run(x0, iters))[3])
        block(run(x0, 0))
        runs[name] = run
    calls = {}
    for name, run in runs.items():
        calls[name + ":C"] = (lambda r: lambda: block(r(x0, iters)))(run)
        calls[name + ":0"] = (lambda r: lambda: block(r(x0, 0)))(run)
    ts = interleaved(calls, repeat)
    ms = {}
    for name in runs:
        setup = min(ts[name + ":0"])
        ms[name] = min((t - setup) / max(its[name], 1) for t in ts[name + ":C"]) * 1e3
        rec.add(name, size_label(n), "ms_per_iteration", ms[name], "ms")
    say(f"\n[1] ms per block-Jacobi iteration at {size_label(n)} ({mesh.n_nodes} nodes)")
    for name in runs:
        r = ms[name] / ms["plain"]
        say(f"    {name:12s} {ms[name]:9.2f} ms   x{r:5.2f} of plain")
        if name != "plain":
            rec.ratio(f"{name}_over_plain_{size_label(n)}", r, better="lower")
    return ms


def loop_to_convergence(rec, sizes):
    import gridjax as gj
    from gridjax import fem
    P = fem.problem_12(0.01)
    say("\n[2] chapter 12 loop (upstream FEM, eps = 0.01, c_a = 0.5, tol 1e-6)")
    out = {}
    for n in sizes:
        mesh = gj.domains.structured("square", shape=(n, n))
        ctrl = lambda x, m=mesh: fem.solve(m, P.r, P.p, P.f, "upstream", points=x)  # noqa: E731
        t0 = time.perf_counter()
        res = gj.adapt(mesh, ctrl, c_a=0.5, tol=1e-6, max_iter=40 * n * n)
        s = time.perf_counter() - t0
        out[n] = (res.iterations, s)
        say(f"    {size_label(n):>7}: converged={res.converged} iterations={res.iterations} "
            f"{s:.1f} s (incl. compile) {1e3 * s / max(res.iterations, 1):.2f} ms/it")
        rec.add("fem_loop", size_label(n), "seconds_to_converge", s, "s")
        rec.add("fem_loop", size_label(n), "iterations", res.iterations, "")
        rec.check(f"fem_loop_converged_{size_label(n)}", size_label(n), res.iterations, 0,
                  bool(res.converged and gj.is_unfolded(res.mesh)))
    a, b = sizes
    rec.ratio(f"fem_loop_iterations_{size_label(b)}_over_{size_label(a)}",
              out[b][0] / max(out[a][0], 1), better="lower")
    return out


def main(argv=None):
    ap = add_common_args(argparse.ArgumentParser(description=__doc__.split("\n\n")[0]),
                         DEFAULT_JSON)
    args = ap.parse_args(argv)
    mode = "quick" if args.quick else "full"
    cfg = MODES[mode]
    info = machine_info()
    print_machine(info, f"bench_adapt ({mode})")
    rec = Recorder("adapt", mode)
    per_iteration(rec, cfg["size"], cfg["iters"], cfg["repeat"])
    loop_to_convergence(rec, cfg["loop"])
    _, code = finish(rec, args, info, argv)
    return code


if __name__ == "__main__":
    sys.exit(main())
