#!/usr/bin/env python
"""Hexahedral grids: per-iteration cost, compile time, memory, and Gmsh (and
MFEM TMOP, if installed) as peers on the same grid (harmonic functional, fixed
boundary, the 24 tetrahedra of (7.5) per hexahedron).

1. ``iteration``: per size n^3 of ``gj.domains.structured(--domain, (n, n, n))``
   (default ``twisted_cube``, whose TFI start is unfolded but far from the
   optimum, so every iteration moves every node):

   * block-Jacobi: the library's jitted ``run_chunk`` (``common.make_chunk``,
     compiled once for the driver's chunk), per iteration = (T(C) - T(0)) / C,
     T(0) the per-chunk set-up (tau cap), best of interleaved calls;
   * Newton-Krylov: one iteration of ``_newton_chunk`` exactly as
     ``gj.optimize(solver="newton")`` calls it (chunk 10, n_iter 1, cg_rtol
     1e-2, <= 200 CG steps; its CG count shown), best of the calls;
   * compile = first call - best warm call, per shape and solver;
   * bytes per node, two ways: XLA's buffer assignment of the compiled
     program (``compiled.memory_analysis()``: arguments + outputs + temporaries)
     / N, and the peak RSS growth of this process (VmHWM reset through
     /proc/self/clear_refs, then the warm calls) / N.
2. ``exponent``: least-squares slope of log(time per iteration) against
   log(nodes) (target <= 1.1), for both solvers.
3. ``peer`` at ``--peer-size`` (full 17^3, quick 9^3): the same TFI grid
   through ``gj.optimize(solver="newton", tol=1e-8)`` (warm; its compile shown)
   and Gmsh's ``optimize("Relocate3D", niter)`` and ``"UntangleMeshGeometry"``
   on the 6-tetrahedra (Kuhn) split of the same hexahedra (a discrete volume
   whose boundary nodes are on a discrete surface, so they stay; node tag =
   gridjax id + 1, ``Mesh.Renumber`` off).  Relocate3D on the hexahedra
   themselves moves no node (measured again on every run: case
   ``gmsh_hex_model``).  Each result's nodes are put back on the hexahedral
   mesh and judged the same way: folded hexahedra by gridjax's 24-tetrahedra
   test, non-positive Kuhn tetrahedra, and the hexahedral mean ratio of 8.5
   (``gj.quality.measures(mesh)["mean_ratio"]``: min, mean).
   MFEM's TMOP (PyMFEM, ``pip install mfem``; shape metric mu_303, Newton) on
   the same hexahedra when it imports, else the script says so and goes on.

Usage::

    python benchmarks/bench_3d.py                       # 17^3, 33^3; peer at 17^3
    python benchmarks/bench_3d.py --sizes 17 33 65      # add 65^3 (129^3: ask for it)
    python benchmarks/bench_3d.py --quick               # 9^3, 13^3; peer at 9^3
    python benchmarks/bench_3d.py --quick --json now.json --compare base.json

Gated ratios: the exponents, bytes per node (lower is better), one Newton
iteration in block-Jacobi iterations, and time / quality Gmsh over gridjax.
"""
from __future__ import annotations

import argparse
import gc
import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from benchmarks.common import (Recorder, add_common_args, block, fit_exponent,  # noqa: E402
                               finish, interleaved, machine_info, make_chunk,
                               current_rss_bytes, mfem_tmop_run, peak_rss_bytes, print_machine,
                               say)

DEFAULT_JSON = ROOT / "benchmarks" / "results" / "bench_3d.json"
EXPONENT_GOAL = 1.1
#: the 6 tetrahedra around the main diagonal 0-6 of a VTK hexahedron (conforming
#: on a structured grid: every cell splits its faces along the same diagonals)
KUHN = np.array([[0, 1, 2, 6], [0, 2, 3, 6], [0, 3, 7, 6],
                 [0, 7, 4, 6], [0, 4, 5, 6], [0, 5, 1, 6]])

MODES = {
    "full": dict(sizes=(17, 33), peer=17, repeat=3, niter=(10, 100)),
    "quick": dict(sizes=(9, 13), peer=9, repeat=2, niter=(10,)),
}


def label(n) -> str:
    return f"{n}^3"


def bj_iters(n):
    return 8 if n <= 17 else 4 if n <= 33 else 2


# ---------------------------------------------------------------------------
# memory
# ---------------------------------------------------------------------------
def reset_peak_rss() -> bool:
    """Reset VmHWM to the current RSS (Linux >= 4.0); False where not possible."""
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
        return True
    except OSError:  # pragma: no cover
        return False


def xla_bytes(jitted, *args, **static) -> int | None:
    """Arguments + outputs + temporaries of the compiled program (from the jit cache)."""
    try:
        m = jitted.lower(*args, **static).compile().memory_analysis()
        return int(m.argument_size_in_bytes + m.output_size_in_bytes + m.temp_size_in_bytes
                   - m.alias_size_in_bytes)
    except Exception:  # pragma: no cover - backend without the analysis
        return None


# ---------------------------------------------------------------------------
# 1. per-iteration times
# ---------------------------------------------------------------------------
def time_size(n, domain, rec, repeat):
    import jax.numpy as jnp
    import gridjax as gj
    from gridjax import assemble as asm
    from gridjax.solvers.block_jacobi import COLUMNS, run_chunk
    from gridjax.solvers.drive import DEFAULT_CHUNK
    from gridjax.solvers.gradient_based import _newton_chunk

    lab = label(n)
    mesh = gj.domains.structured(domain, (n, n, n))
    if gj.count_folded(mesh):
        raise RuntimeError(f"{domain} {lab}: the TFI start folds; pick an unfolded block")
    prob, spec = asm.build(mesh, gj.functionals.harmonic())
    x0 = jnp.asarray(mesh.points)
    N, S = mesh.n_nodes, int(prob.nodes.shape[0])
    C = bj_iters(n)
    run = make_chunk(prob, spec)
    one, tol0 = jnp.asarray(1), jnp.asarray(0.0, x0.dtype)
    cg_col = COLUMNS.index("eps")

    def newton():     # the call of optimize_newton (chunk 10, cg_rtol default)
        return _newton_chunk(x0, prob, spec, one, tol0, chunk=10, cg_steps=200)

    t0 = time.perf_counter()
    o = block(run(x0, C))
    bj_first = time.perf_counter() - t0
    it = int(o[3])
    block(run(x0, 0))
    t0 = time.perf_counter()
    nt_out = block(newton())
    nt_first = time.perf_counter() - t0
    cg = int(float(nt_out[2][0, cg_col]))
    gc.collect()
    rss0 = current_rss_bytes()
    ok = reset_peak_rss()
    ts = interleaved({"C": lambda: block(run(x0, C)), "0": lambda: block(run(x0, 0)),
                      "nt": lambda: block(newton())}, repeat)
    hwm = peak_rss_bytes() if ok else None
    setup = min(ts["0"])
    bj = min((t - setup) / max(it, 1) for t in ts["C"])
    nt = min(ts["nt"])
    bj_compile = max(bj_first - min(ts["C"]), 0.0)
    nt_compile = max(nt_first - nt, 0.0)
    args = (x0, jnp.asarray(0.5), prob, spec, jnp.asarray(C), jnp.asarray(0.0),
            jnp.asarray(1.0), jnp.asarray(0.0), jnp.asarray(0.5), jnp.asarray(0.0))
    xb = xla_bytes(run_chunk, *args, chunk=DEFAULT_CHUNK)
    xn = xla_bytes(_newton_chunk, x0, prob, spec, one, tol0, chunk=10, cg_steps=200)
    rss_growth = None if hwm is None or rss0 is None else max(hwm - rss0, 0)
    row = dict(n=n, N=N, S=S, bj=bj, setup=setup, newton=nt, cg=cg, bj_compile=bj_compile,
               nt_compile=nt_compile, xla_bj=xb, xla_nt=xn, rss_growth=rss_growth, it=it)
    for m, v, u in (("nodes", N, ""), ("simplices", S, ""),
                    ("bj_ms_per_iteration", bj * 1e3, "ms"),
                    ("bj_chunk_setup_ms", setup * 1e3, "ms"),
                    ("bj_iterations_timed", it, ""),
                    ("newton_ms_per_iteration", nt * 1e3, "ms"),
                    ("newton_cg_steps", cg, ""),
                    ("bj_compile_s", bj_compile, "s"), ("newton_compile_s", nt_compile, "s"),
                    ("bj_xla_bytes_per_node", None if xb is None else xb / N, "B"),
                    ("newton_xla_bytes_per_node", None if xn is None else xn / N, "B"),
                    ("peak_rss_growth_bytes_per_node",
                     None if rss_growth is None else rss_growth / N, "B"),
                    ("bj_nodes_per_second", N / bj, "1/s")):
        rec.add("iteration", lab, m, v, u)
    rec.ratio(f"iteration/{lab}/newton_iteration_over_bj_iteration", nt / bj, better="lower")
    say(f"{lab:>7} {N:>8} {S:>9} {bj * 1e3:>9.2f} {setup * 1e3:>9.1f} {nt * 1e3:>10.1f} "
        f"{cg:>4} {bj_compile:>8.1f} {nt_compile:>8.1f} "
        f"{'-' if xb is None else f'{xb / N:.0f}':>8} {'-' if xn is None else f'{xn / N:.0f}':>8} "
        f"{'-' if rss_growth is None else f'{rss_growth / N:.0f}':>8}")
    return row


def time_sizes(sizes, domain, rec, repeat):
    say(f"\n[1] per iteration, harmonic functional, {domain}, fixed boundary "
        f"(best of {repeat} interleaved calls)")
    say("    bj = block-Jacobi run_chunk, (T(C) - T(0)) / C; newton = one Newton-Krylov "
        "iteration as gj.optimize runs it;\n    compile = first call - best warm call; "
        "B/node: XLA buffers (args + outputs + temps) of the compiled program / N, and "
        "peak RSS growth over the warm calls / N")
    say(f"{'size':>7} {'nodes':>8} {'simplices':>9} {'bj ms':>9} {'bj setup':>9} "
        f"{'newton ms':>10} {'CG':>4} {'bj comp':>8} {'nt comp':>8} {'bj B/n':>8} "
        f"{'nt B/n':>8} {'RSS B/n':>8}")
    rows = []
    for n in sizes:
        try:
            rows.append(time_size(n, domain, rec, repeat))
        except MemoryError as e:                    # pragma: no cover - large sizes
            say(f"{label(n):>7}: out of memory ({e}); larger sizes skipped")
            rec.add("iteration", label(n), "out_of_memory", True, "bool")
            break
        gc.collect()
    return rows


def exponents(rows, rec):
    if len(rows) < 2:
        return {}
    N = [r["N"] for r in rows]
    span = f"{label(rows[0]['n'])}..{label(rows[-1]['n'])}"
    say(f"\n[2] exponents p of time per iteration ~ N^p over {span} (target <= {EXPONENT_GOAL})")
    out = {}
    for key, name in (("bj", "bj_iteration"), ("newton", "newton_iteration")):
        p = fit_exponent(N, [r[key] for r in rows])
        rec.add("exponent", span, name, p, "")
        rec.ratio(f"exponent/{span}/{name}", p, better="lower", target=EXPONENT_GOAL)
        say(f"{name:>18} {p:.3f}")
        out[name] = p
    last = rows[-1]
    for key, name in (("xla_bj", "bj"), ("xla_nt", "newton")):
        if last[key] is not None:
            rec.ratio(f"memory/{label(last['n'])}/{name}_xla_bytes_per_node",
                      last[key] / last["N"], better="lower", unit="B")
    return out


# ---------------------------------------------------------------------------
# 3. peers
# ---------------------------------------------------------------------------
def kuhn_tets(mesh) -> np.ndarray:
    return mesh.cells[:, KUHN].reshape(-1, 4)


def judge(mesh, points) -> dict:
    """The same measures for every result, on the hexahedral mesh."""
    import gridjax as gj
    m = mesh.with_points(points)
    x = np.asarray(points)[kuhn_tets(mesh)]
    vol = np.linalg.det(np.stack([x[:, 1] - x[:, 0], x[:, 2] - x[:, 0], x[:, 3] - x[:, 0]], -1))
    mr = np.asarray(gj.quality.measures(m)["mean_ratio"])
    fixed = mesh.fixed
    return {"folded_hexes": int(gj.count_folded(m)), "nonpositive_kuhn_tets": int((vol <= 0).sum()),
            "min_mean_ratio": float(mr.min()), "mean_mean_ratio": float(mr.mean()),
            "boundary_moved": float(np.abs(np.asarray(points) - mesh.points)[fixed].max())}


def gmsh_run(gmsh, mesh, method, niter, elements="tet"):
    """(seconds of optimize, points) for one Gmsh method on a discrete model."""
    g = gmsh
    g.model.add(f"bench3d_{method}")
    try:
        g.model.addDiscreteEntity(2, 1)
        g.model.addDiscreteEntity(3, 1, [1])
        fixed, inner = np.flatnonzero(mesh.fixed), np.flatnonzero(mesh.movable)
        g.model.mesh.addNodes(2, 1, (fixed + 1).tolist(), mesh.points[fixed].ravel().tolist())
        g.model.mesh.addNodes(3, 1, (inner + 1).tolist(), mesh.points[inner].ravel().tolist())
        if elements == "tet":
            g.model.mesh.addElementsByType(1, 4, [], (kuhn_tets(mesh) + 1).ravel().tolist())
        else:
            g.model.mesh.addElementsByType(1, 5, [], (mesh.cells + 1).ravel().tolist())
        t0 = time.perf_counter()
        g.model.mesh.optimize(method, force=True, niter=niter)
        t = time.perf_counter() - t0
        tags, coord, _ = g.model.mesh.getNodes()
        tags = np.asarray(tags, np.int64) - 1
        if tags.size != mesh.n_nodes:
            raise RuntimeError("Gmsh changed the nodes")
        p = np.empty_like(mesh.points)
        p[tags] = np.asarray(coord).reshape(-1, 3)
        return t, p
    finally:
        g.model.remove()


def mfem_tmop(mesh, newton_iters=200):
    """MFEM TMOP, shape metric mu_303, Newton, boundary fixed: (seconds, points,
    iterations).  Raises ImportError when PyMFEM is not installed."""
    import mfem.ser as mfem
    from mfem._ser import tmop
    m = mfem.Mesh(3, mesh.n_nodes, mesh.n_cells, 0, 3)
    for p in mesh.points:
        m.AddVertex(*[float(v) for v in p])
    for c in mesh.cells:
        m.AddHex(*[int(v) for v in c], 1)
    m.FinalizeHexMesh(1, 1, True)
    lin = mfem.GMRESSolver()
    lin.SetMaxIter(100)
    lin.SetRelTol(1e-12)
    lin.SetAbsTol(0.0)
    t, pts, its, _ = mfem_tmop_run(m, 3, tmop.TMOP_Metric_303(),
                                   mfem.IntRules.Get(mfem.Geometry.CUBE, 8), lin,
                                   newton_iters, 1e-10, mesh.n_nodes)
    return t, pts, its


def peers(n, domain, rec, repeat, niters):
    import gridjax as gj
    from benchmarks.bench_gmsh import import_gmsh
    lab = label(n)
    mesh = gj.domains.structured(domain, (n, n, n))
    say(f"\n[3] peers on {domain} {lab} (TFI start; boundary fixed), best of {repeat}; "
        "measures on the hexahedra: folded by the 24 tetrahedra of (7.5), non-positive "
        "Kuhn tetrahedra, hexahedral mean ratio (8.5)")
    rows = {"input (TFI)": dict(judge(mesh, mesh.points), seconds=None)}
    t0 = time.perf_counter()
    res = gj.optimize(mesh, solver="newton", tol=1e-8)
    first = time.perf_counter() - t0
    warm = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        res = gj.optimize(mesh, solver="newton", tol=1e-8)
        warm = min(warm, time.perf_counter() - t0)
    rows["gj.optimize(newton)"] = dict(judge(mesh, res.mesh.points), seconds=warm,
                                       compile=max(first - warm, 0.0),
                                       iterations=int(res.iterations),
                                       converged=bool(res.converged))
    rec.check(f"peer/{lab}/gridjax: no folded hexahedron", lab,
              rows["gj.optimize(newton)"]["folded_hexes"], 0,
              rows["gj.optimize(newton)"]["folded_hexes"] == 0)
    gmsh, why = import_gmsh()
    if gmsh is None:
        say(f"Gmsh's Python API is not available ({why}); `pip install gmsh`. Gmsh skipped.")
        rec.add("peer", lab, "gmsh_skipped", why, "")
    else:
        initialized_here = not gmsh.isInitialized()
        if initialized_here:
            gmsh.initialize(readConfigFiles=False)
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.option.setNumber("Mesh.Renumber", 0)
        rec.add("peer", lab, "gmsh_version", getattr(gmsh, "__version__", "?"), "")
        try:
            steps = [(f"gmsh Relocate3D(niter={k}) on 6 tets/hex", "Relocate3D", k)
                     for k in niters]
            steps.append(("gmsh UntangleMeshGeometry on 6 tets/hex", "UntangleMeshGeometry", 1))
            for name, method, k in steps:
                best, pts = math.inf, None
                for _ in range(repeat):
                    t, p = gmsh_run(gmsh, mesh, method, k)
                    if t < best:
                        best, pts = t, p
                rows[name] = dict(judge(mesh, pts), seconds=best)
            _, p = gmsh_run(gmsh, mesh, "Relocate3D", niters[0], elements="hex")
            moved = int((np.abs(p - mesh.points).max(axis=1) > 0).sum())
            rec.add("gmsh_hex_model/Relocate3D", lab, "nodes_moved", moved, "count")
            say(f"Gmsh Relocate3D on the hexahedra themselves: {moved} nodes moved")
        finally:
            if initialized_here:
                gmsh.finalize()
    try:
        t, p, its = mfem_tmop(mesh)
        rows["mfem TMOP mu_303 Newton"] = dict(judge(mesh, p), seconds=t, iterations=its)
    except ImportError as e:
        say(f"PyMFEM is not available ({e}); `pip install mfem`. MFEM TMOP skipped.")
        rec.add("peer", lab, "mfem_skipped", str(e), "")
    except Exception as e:   # an API difference in this PyMFEM: say it, go on
        say(f"MFEM TMOP failed ({type(e).__name__}: {e}); skipped.")
        rec.add("peer", lab, "mfem_failed", f"{type(e).__name__}: {e}", "")

    say(f"{'method':<42} {'seconds':>8} {'compile':>7} {'its':>4} {'folded hex':>10} "
        f"{'tets<=0':>7} {'min MR':>7} {'mean MR':>7} {'bnd moved':>9}")
    for name, r in rows.items():
        s = "-" if r.get("seconds") is None else f"{r['seconds']:.3f}"
        c = "-" if r.get("compile") is None else f"{r['compile']:.1f}"
        i = "-" if r.get("iterations") is None else str(r["iterations"])
        say(f"{name:<42} {s:>8} {c:>7} {i:>4} {r['folded_hexes']:>10} "
            f"{r['nonpositive_kuhn_tets']:>7} {r['min_mean_ratio']:>7.4f} "
            f"{r['mean_mean_ratio']:>7.4f} {r['boundary_moved']:>9.1e}")
        for k, v in r.items():
            unit = "s" if k in ("seconds", "compile") else "1" if "ratio" in k else ""
            rec.add(f"peer/{name}", lab, k, v, unit)
    ref = rows["gj.optimize(newton)"]
    for name, r in rows.items():
        if name.startswith(("gmsh", "mfem")):
            rec.ratio(f"peer/{lab}/{name}/time_over_gridjax", r["seconds"] / ref["seconds"],
                      better="higher")
            for k in ("min_mean_ratio", "mean_mean_ratio"):
                if ref[k] > 0:
                    rec.ratio(f"peer/{lab}/{name}/{k}_over_gridjax", r[k] / ref[k],
                              better="lower")
    return rows


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_common_args(ap, default_json=DEFAULT_JSON)
    ap.add_argument("--sizes", nargs="+", type=int, default=None,
                    help="nodes per side (default 17 33; quick 9 13); 65, 129 on request")
    ap.add_argument("--peer-size", type=int, default=None,
                    help="nodes per side of the peer comparison (0: none)")
    ap.add_argument("--domain", default="twisted_cube")
    ap.add_argument("--repeat", type=int, default=None)
    ap.add_argument("--niter", type=int, nargs="+", default=None,
                    help="Gmsh Relocate3D iterations (default 10 100; quick 10)")
    args = ap.parse_args(argv)
    mode = "quick" if args.quick else "full"
    cfg = dict(MODES[mode])
    if args.sizes:
        cfg["sizes"] = tuple(args.sizes)
    if args.peer_size is not None:
        cfg["peer"] = args.peer_size
    if args.niter:
        cfg["niter"] = tuple(args.niter)
    repeat = args.repeat or cfg["repeat"]
    info = machine_info()
    print_machine(info, f"gridjax 3D (hexahedra) benchmark, mode={mode}, sizes "
                  f"{[label(n) for n in cfg['sizes']]}, peer {label(cfg['peer'])}")
    rec = Recorder("3d", mode)
    rows = time_sizes(cfg["sizes"], args.domain, rec, repeat)
    exponents(rows, rec)
    if cfg["peer"]:
        peers(cfg["peer"], args.domain, rec, repeat, cfg["niter"])
    out, code = finish(rec, args, info, argv, config=cfg, repeat=repeat)
    out["exit_code"] = code
    return out


if __name__ == "__main__":
    sys.exit(main()["exit_code"])
