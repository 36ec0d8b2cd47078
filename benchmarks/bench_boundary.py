#!/usr/bin/env python
"""Cost of boundary node redistribution (the Appendix) against fixed boundary
nodes, and iterations to converge on test A.1.

1. ms per block-Jacobi iteration of each method (fixed, project, oned,
   constrained, parametric) on the unit square with the A.1 control
   (f = 1 for y < 0.5, c_a = 0.1, tau_max = 0.15, accept="barrier"), measured
   side by side: the library's jitted chunk (``run_chunk`` with the prepared
   boundary), per it = (T(n) - T(0)) / n, best of interleaved calls (as in
   ``bench_scaling.py`` / ``bench_adapt.py``).  Ratios: each method over
   ``fixed`` (lower is better).  The sliding methods also move the boundary
   rows and make those nodes' blocks part of the interior solve.
2. Iterations to converge on test A.1 (c_a = 0.1, tau = 0.15, accept="barrier",
   the default Boundary (step halving on the boundary too; in A.1 it never
   halves, so it is the book's version), tol on the scale-free step
   max |B^-1 R| / h) with a ``max_iter`` cap; a run that hits the cap is
   reported as not converged, with its last residual.

    python benchmarks/bench_boundary.py            # 129^2; A.1 at 50^2, cap 20000
    python benchmarks/bench_boundary.py --quick    # 65^2;  A.1 at 17^2, cap 8000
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
                               interleaved, machine_info, print_machine, say, size_label)

DEFAULT_JSON = ROOT / "benchmarks" / "results" / "boundary.json"
MODES = {"full": dict(size=129, iters=32, repeat=3, a1=50, cap=20000, tol=1e-6),
         "quick": dict(size=65, iters=32, repeat=3, a1=17, cap=8000, tol=1e-6)}
C_A, TAU = 0.1, 0.15


def a1_problem(n):
    import numpy as np
    import gridjax as gj
    g = np.stack(np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n), indexing="ij"), -1)
    m = gj.QuadMesh.structured(g)
    F = gj.functionals.adaptive(np.where(m.points[:, 1] < 0.5, 1.0, 0.0), C_A, scale=False)
    return m, F


def chunk_runner(mesh, F, method):
    """run(x, n): exactly n iterations of the library's chunk with this method."""
    import jax.numpy as jnp
    from gridjax import boundary as bd
    from gridjax.solvers.block_jacobi import run_chunk
    from gridjax.solvers.drive import DEFAULT_CHUNK
    work, prob, spec, bargs = bd.prepare(bd.square(mesh).with_method(method), mesh, F)
    bspec, bdata = (None, None) if bargs is None else bargs

    def run(x, n):
        return run_chunk(x, jnp.asarray(TAU / 2), prob, spec, jnp.asarray(n),
                         jnp.asarray(0.0), jnp.asarray(TAU), jnp.asarray(0.0),
                         jnp.asarray(0.5), jnp.asarray(0.0), chunk=DEFAULT_CHUNK,
                         accept="barrier", bspec=bspec, bdata=bdata)
    return jnp.asarray(work.points), run


def per_iteration(rec, n, iters, repeat):
    from gridjax import boundary as bd
    mesh, F = a1_problem(n)
    runs, its, x0s = {}, {}, {}
    for meth in bd.METHODS:
        x0, run = chunk_runner(mesh, F, meth)
        its[meth] = int(block(run(x0, iters))[3])            # compile + check
        block(run(x0, 0))
        runs[meth], x0s[meth] = run, x0
    calls = {}
    for meth, run in runs.items():
        calls[meth + ":C"] = (lambda r, x: lambda: block(r(x, iters)))(run, x0s[meth])
        calls[meth + ":0"] = (lambda r, x: lambda: block(r(x, 0)))(run, x0s[meth])
    ts = interleaved(calls, repeat)
    ms = {}
    for meth in runs:
        setup = min(ts[meth + ":0"])
        ms[meth] = min((t - setup) / max(its[meth], 1) for t in ts[meth + ":C"]) * 1e3
        rec.add(meth, size_label(n), "ms_per_iteration", ms[meth], "ms")
        rec.check(f"iterations_done_{meth}", size_label(n), its[meth], iters,
                  its[meth] == iters)
    say(f"\n[1] ms per block-Jacobi iteration at {size_label(n)} ({mesh.n_nodes} nodes), "
        f"A.1 control, best of {repeat} interleaved runs of {iters} iterations")
    for meth in runs:
        r = ms[meth] / ms["fixed"]
        say(f"    {meth:12s} {ms[meth]:9.3f} ms   x{r:5.2f} of fixed")
        if meth != "fixed":
            rec.ratio(f"{meth}_over_fixed_{size_label(n)}", r, better="lower")
    return ms


def to_convergence(rec, n, cap, tol):
    import numpy as np
    import gridjax as gj
    from gridjax import boundary as bd
    mesh, F = a1_problem(n)
    say(f"\n[2] A.1 at {size_label(n)} (c_a = {C_A}, tau = {TAU}, accept='barrier'): "
        f"iterations to tol {tol:g}, cap {cap}")
    out = {}
    for meth in bd.METHODS:
        t0 = time.perf_counter()
        try:
            res = gj.optimize(mesh, F, boundary=bd.square(mesh).with_method(meth),
                              tau_max=TAU, accept="barrier", tol=tol, max_iter=cap)
            note = res.message
        except gj.errors.NonFiniteEnergyError as exc:
            res, note = exc.result, f"non-finite energy at iteration {exc.iteration}"
        s = time.perf_counter() - t0
        last = float(res.history["residual"][-1]) if res.iterations else float("nan")
        out[meth] = res.iterations if res.converged else None
        say(f"    {meth:12s} converged={str(res.converged):5s} iterations={res.iterations:6d} "
            f"last residual {last:.2e}  unfolded={gj.is_unfolded(res.mesh)}  {s:6.1f} s  "
            f"({note})")
        rec.add(meth, size_label(n), "iterations", res.iterations, "")
        rec.add(meth, size_label(n), "converged", bool(res.converged), "")
        rec.add(meth, size_label(n), "last_residual", last, "")
        rec.check(f"a1_unfolded_{meth}", size_label(n), gj.count_folded(res.mesh), 0,
                  gj.is_unfolded(res.mesh))
    if out["fixed"] is None:
        say(f"    fixed did not converge within {cap}: no iteration ratios")
    for meth in bd.METHODS[1:]:
        if out[meth] is None:
            say(f"    {meth}: did not converge within {cap}: no iteration ratio")
        elif out["fixed"] is not None:
            rec.ratio(f"a1_iterations_{meth}_over_fixed_{size_label(n)}",
                      out[meth] / max(out["fixed"], 1), better="lower")
    return out


def main(argv=None):
    ap = add_common_args(argparse.ArgumentParser(description=__doc__.split("\n\n")[0]),
                         DEFAULT_JSON)
    ap.add_argument("--n", type=int, default=None, help="grid of part 1 (default 129, quick 65)")
    ap.add_argument("--max-iter", type=int, default=None,
                    help="cap of part 2 (default 20000, quick 8000)")
    args = ap.parse_args(argv)
    mode = "quick" if args.quick else "full"
    cfg = dict(MODES[mode])
    cfg["size"] = args.n or cfg["size"]
    cfg["cap"] = args.max_iter or cfg["cap"]
    info = machine_info()
    print_machine(info, f"bench_boundary ({mode})")
    rec = Recorder("boundary", mode)
    per_iteration(rec, cfg["size"], cfg["iters"], cfg["repeat"])
    to_convergence(rec, cfg["a1"], cfg["cap"], cfg["tol"])
    rec.print_records()
    _, code = finish(rec, args, info, argv)
    return code


if __name__ == "__main__":
    sys.exit(main())
