#!/usr/bin/env python
"""Untangling a swirled disc with a hole: gridjax against Gmsh's optimisers (issue 12).

The input (``benchmarks.common.disc_with_hole`` and ``vortex``): a Delaunay
mesh of near-equilateral triangles of the annulus 0.3 <= r <= 1, both circles
fixed, every movable node rotated about (0.65, 0) by ``--angle`` x
exp(-d^2 / 0.12^2) radians.  The swirl folds the triangles where the rotation
changes faster than they are wide (853 of 99 519 at 100k, angle 9); the
continuous map is one-to-one, so an unfolded grid with these boundary nodes
exists.

Measured, each on the same mesh:

* gridjax ``gj.untangle(mesh, optimize=False)`` (unfolded only) and
  ``gj.untangle(mesh, solver="newton", tol=1e-8)`` (unfolded, then the
  harmonic functional minimised): a first call (compilation included) and the
  best of ``--repeat`` warm calls;
* Gmsh (``pip install gmsh``; skipped without it) through the model of
  ``bench_gmsh.GmshModel`` (a plane surface whose boundary is the polygon of
  the boundary nodes, holes included): ``Laplace2D`` x10,
  ``UntangleMeshGeometry``, and ``UntangleMeshGeometry`` then ``Laplace2D``
  x10; the ``optimize`` calls alone.

Every result is checked with our own signed-area test (inverted elements) and
the quality 1/e of (9.5) with the equilateral reference
(``bench_gmsh.element_quality``).  Ratios: Laplace2D x10 seconds over
gridjax's warm untangling (target 3) and over untangle + optimise (target 1).

Usage::

    python benchmarks/bench_untangle.py            # 10k and 100k triangles
    python benchmarks/bench_untangle.py --quick    # 10k
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks.common import (Recorder, add_common_args, disc_with_hole, finish,  # noqa: E402
                               machine_info, print_machine, say, vortex)

DEFAULT_JSON = ROOT / "benchmarks" / "results" / "untangle.json"
MODES = {"full": dict(sizes=(10_000, 100_000), repeat=2),
         "quick": dict(sizes=(10_000,), repeat=1)}
GMSH_STEPS = {"Laplace2D x10": [("Laplace2D", 10)],
              "UntangleMeshGeometry": [("UntangleMeshGeometry", 1)],
              "UntangleMeshGeometry + Laplace2D x10": [("UntangleMeshGeometry", 1),
                                                       ("Laplace2D", 10)]}


def quality(mesh, points):
    from benchmarks.bench_gmsh import element_quality
    q, inv = element_quality(points, mesh.cells)
    return {"inverted": int(inv.sum()), "min_quality": float(q.min()),
            "mean_quality": float(q.mean())}


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_common_args(ap, default_json=DEFAULT_JSON)
    ap.add_argument("--sizes", nargs="+", type=int, default=None,
                    help="approximate triangle counts")
    ap.add_argument("--angle", type=float, default=9.0, help="swirl angle at the centre")
    ap.add_argument("--repeat", type=int, default=None)
    args = ap.parse_args(argv)
    mode = "quick" if args.quick else "full"
    cfg = dict(MODES[mode])
    if args.sizes:
        cfg["sizes"] = tuple(args.sizes)
    repeat = args.repeat or cfg["repeat"]
    import gridjax as gj
    from benchmarks import bench_gmsh
    gmsh, why = bench_gmsh.import_gmsh()
    info = machine_info()
    print_machine(info, f"untangling a swirled disc with a hole, mode={mode}, angle "
                  f"{args.angle}, sizes {list(cfg['sizes'])}")
    rec = Recorder("untangle", mode)
    if gmsh is not None:
        if not gmsh.isInitialized():
            gmsh.initialize(readConfigFiles=False)
        gmsh.option.setNumber("General.Terminal", 0)
        gmsh.option.setNumber("Mesh.Renumber", 0)    # node tags = gridjax ids + 1
        info["gmsh"] = getattr(gmsh, "__version__", "?")
    else:
        say(f"Gmsh skipped: {why} (pip install gmsh)")
    for n in cfg["sizes"]:
        mesh = vortex(disc_with_hole(n), args.angle)
        lab = f"{round(mesh.n_cells / 1000)}k"
        x0 = mesh.points
        before = quality(mesh, x0)
        say(f"\n{lab}: {mesh.n_cells} triangles, {mesh.n_nodes} nodes, "
            f"{before['inverted']} inverted")
        rec.add("input", lab, "inverted", before["inverted"], "count")
        secs = {}
        runs = {"gridjax untangle": lambda: gj.untangle(mesh, optimize=False),
                "gridjax untangle + optimize": lambda: gj.untangle(mesh, solver="newton",
                                                                   tol=1e-8)}
        for name, fn in runs.items():
            first, warm, res = bench_gmsh.run_gridjax(fn, repeat)
            st = quality(mesh, res.mesh.points)
            stages = res.history["stage"]
            its = {f"stage{k}": int((stages == k).sum()) for k in (0, 1, 2)}
            say(f"  {name}: {warm:.2f} s warm ({first:.2f} s first), {res.iterations} its "
                f"{its}, {st['inverted']} inverted, quality min {st['min_quality']:.3f} mean "
                f"{st['mean_quality']:.3f}, {res.status}")
            for k, v, u in (("seconds", warm, "s"), ("first_call_seconds", first, "s"),
                            ("iterations", res.iterations, ""), *[(k, v, "count") for k, v in
                                                                   its.items()],
                            *[(k, v, "") for k, v in st.items()]):
                rec.add(name, lab, k, v, u)
            rec.check(f"{name}: no inverted triangle", lab, st["inverted"], 0,
                      st["inverted"] == 0)
            rec.check(f"{name}: boundary fixed", lab,
                      float((abs(res.mesh.points - x0))[mesh.fixed].max()), 0.0,
                      bool((res.mesh.points == x0)[mesh.fixed].all()))
            secs[name] = warm
        if gmsh is None:
            continue
        for name, steps in GMSH_STEPS.items():
            t, pts, log, _ = bench_gmsh.run_gmsh(gmsh, mesh, steps, repeat)
            st = quality(mesh, pts)
            say(f"  Gmsh {name}: {t:.2f} s, {st['inverted']} inverted, quality min "
                f"{st['min_quality']:.3f} mean {st['mean_quality']:.3f}"
                + (f" ({len(log)} Gmsh warnings)" if log else ""))
            for k, v, u in (("seconds", t, "s"), *[(k, v, "") for k, v in st.items()]):
                rec.add(f"gmsh {name}", lab, k, v, u)
            secs[name] = t
        lap = secs["Laplace2D x10"]
        rec.ratio(f"laplace2d_x10_over_untangle/{lab}", lap / secs["gridjax untangle"],
                  better="higher", target=3.0 if n >= 100_000 else None)
        rec.ratio(f"laplace2d_x10_over_untangle_optimize/{lab}",
                  lap / secs["gridjax untangle + optimize"], better="higher",
                  target=1.0 if n >= 100_000 else None)
        rec.ratio(f"untanglemeshgeometry_over_untangle/{lab}",
                  secs["UntangleMeshGeometry"] / secs["gridjax untangle"], better="higher")
    rec.print_records()
    out, code = finish(rec, args, info, argv, config=cfg, repeat=repeat, angle=args.angle)
    out["exit_code"] = code
    return out


if __name__ == "__main__":
    sys.exit(main()["exit_code"])
