#!/usr/bin/env python
"""Newton's method against MFEM's TMOP on the perturbed unit square, side by side.

The case (issue 12): a uniform n x n unit-square grid with the interior nodes
moved by up to 0.2 h per coordinate (``benchmarks.common.perturbed_square``),
boundary fixed; its optimum is the uniform grid.

* gridjax: ``gj.optimize(mesh, solver="newton", tol=1e-8)`` with each linear
  solver of ``solver="newton"``: ``auto`` (what a user gets: the exact sparse
  Hessian with AMG-preconditioned CG where pyamg is installed), ``cholmod`` /
  ``superlu`` (CG preconditioned by a sparse factorisation), and ``cg`` (the
  matrix-free Newton-Krylov, the GPU path).  Wall time of a warm call (the
  first call compiles: reported as ``compile``).
* MFEM TMOP through the PyMFEM wheel: shape metric mu_2 = |T|^2 / (2 det T) - 1
  with the ideal target (IDEAL_SHAPE_UNIT_SIZE), order-1 Gauss-Lobatto
  quadrature (the 4 corners: the same functional as the book's harmonic
  functional on the corner triangles up to a constant factor), boundary fixed,
  TMOPNewtonSolver with MINRES + Jacobi (the mesh-optimizer miniapp's
  defaults), relative tolerance 1e-10 on the residual norm.  Time of
  ``solver.Mult`` only (mesh set-up excluded).

Both grids are compared with the uniform grid (max node distance / h); a check
fails if gridjax's is > 1e-6 (TMOP's distance is reported).  Ratios (gated by
``--compare``): ``tmop_over_gridjax/<size>`` (higher is better; target 5 at
257^2 and 513^2) and the exponent of gridjax's time ~ N^p over the sizes
(lower is better; target 1.15).

Usage::

    python benchmarks/bench_newton.py             # 129^2, 257^2, 513^2 (+ 1025^2 with --large)
    python benchmarks/bench_newton.py --quick     # 33^2, 65^2
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from benchmarks.common import (Recorder, add_common_args, finish, fit_exponent,  # noqa: E402
                               machine_info, mfem_tmop_run, perturbed_square,
                               print_machine, say, size_label)

DEFAULT_JSON = ROOT / "benchmarks" / "results" / "newton.json"
TARGET = 5.0
EXPONENT_TARGET = 1.15
SAME_GRID = 1e-6            # max node distance to the uniform grid, in h
MODES = {
    "full": dict(sizes=(129, 257, 513), repeat=2, solvers=("auto", "cholmod", "cg")),
    "quick": dict(sizes=(33, 65), repeat=2, solvers=("auto", "superlu", "cg")),
}


def mfem_tmop_2d(mesh, newton_iters=200, rtol=1e-10):
    """MFEM TMOP on a quad mesh: mu_2, ideal target, Gauss-Lobatto corners,
    boundary fixed; (seconds of Mult, points, Newton iterations, converged).
    Raises ImportError when PyMFEM is not installed."""
    import mfem.ser as mfem
    from mfem._ser import tmop
    cells = np.asarray(mesh.cells)
    e = np.concatenate([cells[:, [k, (k + 1) % 4]] for k in range(4)])
    key, cnt = np.unique(np.sort(e, 1), axis=0, return_counts=True)
    single = {tuple(r) for r in key[cnt == 1]}
    bdr = [r for r in e if tuple(sorted(r)) in single]
    m = mfem.Mesh(2, mesh.n_nodes, mesh.n_cells, len(bdr), 2)
    for p in mesh.points:
        m.AddVertex(float(p[0]), float(p[1]))
    for c in cells:
        m.AddQuad(*[int(v) for v in c], 1)
    for r in bdr:
        m.AddBdrSegment(int(r[0]), int(r[1]), 1)
    m.FinalizeQuadMesh(1, 1, True)
    lin = mfem.MINRESSolver()
    lin.SetMaxIter(100)
    lin.SetRelTol(1e-12)
    lin.SetAbsTol(0.0)
    prec = mfem.DSmoother(1, 1.0, 1)
    lin.SetPreconditioner(prec)
    # the rule set owns its rules: keep it referenced while ``ir`` is used
    irules = mfem.IntegrationRules(0, mfem.Quadrature1D.GaussLobatto)
    ir = irules.Get(mfem.Geometry.SQUARE, 1)
    return mfem_tmop_run(m, 2, tmop.TMOP_Metric_002(), ir, lin, newton_iters, rtol,
                         mesh.n_nodes)


def run_gridjax(mesh, linear_solver, repeat):
    import gridjax as gj
    t0 = time.perf_counter()
    res = gj.optimize(mesh, solver="newton", linear_solver=linear_solver, tol=1e-8)
    first = time.perf_counter() - t0
    warm = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        res = gj.optimize(mesh, solver="newton", linear_solver=linear_solver, tol=1e-8)
        warm = min(warm, time.perf_counter() - t0)
    return res, first, warm


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_common_args(ap, default_json=DEFAULT_JSON)
    ap.add_argument("--sizes", nargs="+", type=int, default=None)
    ap.add_argument("--large", action="store_true", help="add 1025^2 (needs ~10 GB)")
    ap.add_argument("--repeat", type=int, default=None)
    ap.add_argument("--tmop-max", type=int, default=513,
                    help="largest size TMOP runs at (default %(default)s: 1025^2 takes ~15 min)")
    ap.add_argument("--solvers", nargs="+", default=None,
                    help="linear solvers of solver='newton' (auto amg cholmod superlu cg)")
    args = ap.parse_args(argv)
    mode = "quick" if args.quick else "full"
    cfg = dict(MODES[mode])
    if args.sizes:
        cfg["sizes"] = tuple(args.sizes)
    if args.large:
        cfg["sizes"] = tuple(cfg["sizes"]) + (1025,)
    if args.solvers:
        cfg["solvers"] = tuple(args.solvers)
    repeat = args.repeat or cfg["repeat"]
    from gridjax.solvers import sparse_newton
    installed = sparse_newton.backends()
    solvers = [s for s in cfg["solvers"] if s in ("auto", "cg") or s in installed]
    info = machine_info()
    print_machine(info, f"Newton vs MFEM TMOP, perturbed unit square, mode={mode}, sizes "
                  f"{[size_label(n) for n in cfg['sizes']]}; linear solvers {solvers} "
                  f"(installed sparse: {installed}; auto = {installed[0]})")
    rec = Recorder("newton", mode)
    times = {}
    for n in cfg["sizes"]:
        lab = size_label(n)
        mesh = perturbed_square(n)
        uniform = perturbed_square(n, amp=0.0).points
        h = 1.0 / (n - 1)
        say(f"\n{lab}: {mesh.n_nodes} nodes")
        for ls in solvers:
            if ls == "cg" and n > 257:
                say("  cg skipped above 257^2 (minutes: measured in bench_scaling.py)")
                continue
            res, first, warm = run_gridjax(mesh, ls, repeat)
            dist = float(np.abs(res.mesh.points - uniform).max() / h)
            cg = int(np.nansum(res.history["cg_steps"]))
            rebuilt = int(np.sum(res.history.get("rebuilt", [0])))
            say(f"  gridjax newton[{ls}]: {warm:.2f} s warm (compile {max(first - warm, 0):.1f} s), "
                f"{res.iterations} its, {cg} CG steps, {rebuilt} preconditioners, "
                f"|x - uniform| = {dist:.1e} h, {res.status}")
            for k, v, u in (("seconds", warm, "s"), ("compile", max(first - warm, 0.0), "s"),
                            ("iterations", res.iterations, ""), ("cg_steps", cg, ""),
                            ("distance_to_uniform", dist, "h")):
                rec.add(f"gridjax/{ls}", lab, k, v, u)
            rec.check(f"gridjax/{ls}: uniform grid", lab, dist, SAME_GRID,
                      res.converged and dist < SAME_GRID)
            rec.check(f"gridjax/{ls}: never folded", lab, float(res.history["min_jacobian"].min()),
                      0.0, bool((res.history["min_jacobian"] > 0).all()))
            times.setdefault(ls, {})[n] = warm
        if n > args.tmop_max:
            say(f"  MFEM TMOP skipped above --tmop-max {args.tmop_max}")
            continue
        try:
            t, pts, its, conv = mfem_tmop_2d(mesh)
        except ImportError as e:
            say(f"  MFEM TMOP skipped: PyMFEM not installed ({e}); pip install mfem")
            rec.add("tmop", lab, "skipped", str(e), "")
            continue
        dist = float(np.abs(pts - uniform).max() / h)
        say(f"  MFEM TMOP (mu_2, Newton + MINRES): {t:.2f} s, {its} its, converged {conv}, "
            f"|x - uniform| = {dist:.1e} h")
        for k, v, u in (("seconds", t, "s"), ("iterations", its, ""),
                        ("distance_to_uniform", dist, "h")):
            rec.add("tmop", lab, k, v, u)
        best = times.get("auto", {}).get(n)
        if best is not None:
            rec.ratio(f"tmop_over_gridjax/{lab}", t / best, better="higher",
                      target=TARGET if n >= 257 else None)
    auto = times.get("auto", {})
    big = sorted(n for n in auto if n >= min(cfg["sizes"]))
    if len(big) >= 2:
        p = fit_exponent([n * n for n in big], [auto[n] for n in big])
        say(f"\ngridjax newton[auto]: time ~ N^{p:.2f} over {[size_label(n) for n in big]}")
        rec.ratio("exponent/newton_auto", p, better="lower",
                  target=EXPONENT_TARGET if not args.quick else None)
    rec.print_records()
    out, code = finish(rec, args, info, argv, config=cfg, repeat=repeat)
    out["exit_code"] = code
    return out


if __name__ == "__main__":
    sys.exit(main()["exit_code"])
