#!/usr/bin/env python
"""Surface grids (chapter 6): cost per iteration against the same planar problem,
iterations to converge, and quality on the surface of the harmonic,
curvature-adapted and FD grids -- all measured side by side in one run.

Speed.  The same perturbed N x N grid of the unit square (interior nodes moved
by up to 0.2 h, seed 0) is optimised (a) as a planar QuadMesh with the harmonic
functional and (b) as a SurfaceMesh of the saddle r = (u, v, u^2 - v^2) over
the same (u, v) points, with the exact metric (autodiff of r at the moving
corner node) and with the book's nodal metric (6.2.3).  Timed warm (after one
compiling call), calls interleaved:

* block-Jacobi: the jitted chunk (``gridjax.solvers.block_jacobi.run_chunk``,
  tau = 0.5, never stops early): ms per iteration;
* Newton: ``gj.optimize(solver="newton", tol=1e-300, max_iter=k)`` (k Newton
  steps, each a Krylov solve): ms per iteration;
* iterations to reach tol = 1e-8 from the perturbed start (block-Jacobi up to
  N = 65, Newton at every size).

The gated ratios are surface / planar ms per iteration (target <= 1.5).

Quality (not timed): min angle and the shape measure 1/e (9.2) on the surface,
measured in space (``gj.quality``), of the harmonic, curvature-adapted (c = 0.5)
and FD (``gj.surfaces.fd.winslow``) grids of the saddle at 33^2, and of the
harmonic and curvature-adapted grids of the sphere octant (three 17 x 17
blocks; the FD generator needs a structured grid).

Usage::

    python benchmarks/bench_surfaces.py            # N = 129 (a few minutes on 2 cores)
    python benchmarks/bench_surfaces.py --quick    # N = 33 (CI)
"""
from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks.common import (Recorder, add_common_args, block, finish,  # noqa: E402
                               interleaved, machine_info, make_chunk, perturbed_square,
                               print_machine, say, size_label)

DEFAULT_JSON = ROOT / "benchmarks" / "results" / "surfaces.json"
TARGET = 1.5


def _unit_saddle(metric):
    import jax.numpy as jnp
    import gridjax as gj
    return gj.surfaces.Surface(
        lambda p: jnp.stack([p[..., 0], p[..., 1], p[..., 0] ** 2 - p[..., 1] ** 2], -1),
        metric=metric, name="saddle", uv=((0.0, 1.0), (0.0, 1.0)))


def speed(rec, n, iters, calls):
    import jax.numpy as jnp
    import gridjax as gj
    from gridjax import assemble as asm
    planar = perturbed_square(n)
    meshes = {"planar": planar}
    for metric in ("exact", "nodal"):
        meshes[f"saddle-{metric}"] = gj.SurfaceMesh(_unit_saddle(metric), planar.points,
                                                    planar.cells, shape=planar.shape)
    fn = gj.functionals.harmonic()
    bj, nt = {}, {}
    for name, m in meshes.items():
        prob, spec = asm.build(m, fn)
        run = make_chunk(prob, spec, chunk=iters)
        x0 = jnp.asarray(m.points)
        block(run(x0, iters))                                   # compile
        bj[name] = (lambda run=run, x0=x0: block(run(x0, iters)))
        gj.optimize(m, fn, solver="newton", tol=1e-300, max_iter=2)     # compile
        nt[name] = (lambda m=m: gj.optimize(m, fn, solver="newton", tol=1e-300, max_iter=3))
    tb = interleaved(bj, calls)
    tn = interleaved(nt, calls)
    size = size_label(n)
    for name in meshes:
        ms_b = 1e3 * statistics.median(tb[name]) / iters
        ms_n = 1e3 * statistics.median(tn[name]) / 3
        rec.add(name, size, "block-Jacobi", ms_b, "ms/iteration")
        rec.add(name, size, "Newton", ms_n, "ms/iteration")
        # block-Jacobi's iterations grow like N^2 (measured ~2000 at 33^2): counted up
        # to 65^2, Newton's at every size
        runs = (("block_jacobi", {"max_iter": 200000}),) if n <= 65 else ()
        for solver, kw in runs + (("newton", {}),):
            res = gj.optimize(meshes[name], fn, solver=solver, tol=1e-8, **kw)
            rec.add(name, size, f"{solver} iterations to 1e-8", res.iterations,
                    "converged" if res.converged else "NOT converged")
    rows = {r["case"] + r["metric"]: r["value"] for r in rec.records if r["size"] == size}
    for metric in ("exact", "nodal"):
        for solver in ("block-Jacobi", "Newton"):
            rec.ratio(f"{solver} surface ({metric}) / planar ms per iteration at {size}",
                      rows[f"saddle-{metric}{solver}"] / rows[f"planar{solver}"],
                      better="lower", target=TARGET)


def quality(rec, n):
    import gridjax as gj
    S = gj.surfaces
    fn = gj.functionals.harmonic()

    def measure(case, mesh):
        rep = gj.quality.report(mesh)["measures"]
        rec.add(case, size_label(n), "min angle", rep["min_angle"]["min"], "degrees")
        rec.add(case, size_label(n), "1/e min", rep["shape"]["min"], "")
        rec.add(case, size_label(n), "1/e mean", rep["shape"]["mean"], "")
        rec.add(case, size_label(n), "folded cells", gj.quality.report(mesh)["folded_cells"], "")

    start = S.structured(S.saddle(), (n, n))
    measure("saddle start (TFI)", start)
    measure("saddle harmonic", gj.optimize(start, fn, solver="newton").mesh)
    curved = start.with_surface(S.saddle().replace(curvature=0.5))
    measure("saddle curvature c=0.5", gj.optimize(curved, fn, solver="newton").mesh)
    fdres = S.fd.winslow(S.saddle(), start.planar(), max_iter=20000)
    measure("saddle FD (6.4)", start.with_points(fdres.mesh.points))
    octant = S.octant_grid(n=(n + 1) // 2)
    measure("octant harmonic", gj.optimize(octant, fn, solver="newton").mesh)
    oc = octant.with_surface(S.sphere_octant().replace(curvature=0.5))
    measure("octant curvature c=0.5", gj.optimize(oc, fn, solver="newton").mesh)


def main(argv=None):
    ap = add_common_args(argparse.ArgumentParser(description=__doc__.split("\n")[0]),
                         DEFAULT_JSON)
    ap.add_argument("--calls", type=int, default=None)
    args = ap.parse_args(argv)
    n, iters, calls = (33, 20, 3) if args.quick else (129, 20, 5)
    calls = args.calls or calls
    machine = machine_info()
    print_machine(machine, "surface grids vs planar")
    rec = Recorder("surfaces", "quick" if args.quick else "full")
    speed(rec, n, iters, calls)
    quality(rec, 17 if args.quick else 33)
    rec.print_records()
    _, code = finish(rec, args, machine, argv)
    return code


if __name__ == "__main__":
    sys.exit(main())
