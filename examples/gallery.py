"""Generate the README's gallery of gridjax pictures.

    python examples/gallery.py [OUT] [--quick]

OUT defaults to docs/gallery.  ``--quick`` uses small grids (what the test runs).
Pictures:

* ``swan3.png``, ``tie.png`` -- transfinite-interpolation starts on hard
  Roache-Steinberg regions with their folded cells in red, and the grids after
  ``gj.untangle`` (regularised stage, then the barrier harmonic functional);
* ``swan3_history.png`` -- the untangling/optimisation history of swan3;
* ``adapted.png`` -- the unit square adapted to a circular front
  (``gj.functionals.adaptive``, 5.18/5.19) coloured by cell shape quality;
* ``mixed.png`` -- a mixed quad/triangle mesh before and after ``gj.optimize``;
* ``barrier.png`` -- the barrier surface of Fig. 4.2 (``gj.plot.barrier_surface``);
* ``quality_hist.png`` -- quality histograms of the optimised swan3 grid.
"""
from __future__ import annotations

import argparse
import os
import sys
import time

import jax.numpy as jnp
import numpy as np

import gridjax as gj


def _log(msg):
    print(msg, flush=True)


def shrink(out):
    """Re-save every PNG in ``out`` with an adaptive 128-colour palette (line
    drawings: a third of the size, no visible change), when Pillow is there."""
    try:
        from PIL import Image
    except ImportError:  # pragma: no cover - Pillow comes with matplotlib
        return
    for f in sorted(os.listdir(out)):
        if f.endswith(".png"):
            p = os.path.join(out, f)
            with Image.open(p) as im:
                q = im.convert("RGB").quantize(colors=128)
            q.save(p, optimize=True)


def hard_domain(name, shape, out, history=False):
    start = gj.domains.structured(name, shape=shape)
    res = gj.untangle(start)
    folded = gj.count_folded(start)
    gj.plot.compare(start, res.mesh, os.path.join(out, f"{name}.png"),
                    titles=(f"{name}: TFI start", "untangled + optimised (harmonic, 4.12)"),
                    dpi=75)
    if history:
        gj.plot.plot_history(res.history, os.path.join(out, f"{name}_history.png"),
                             title=f"{name}: untangling, then the barrier stage", dpi=80)
    _log(f"{name} {shape}: {folded} folded simplices -> {gj.count_folded(res.mesh)}, "
         f"unfolded={gj.is_unfolded(res.mesh)}")
    return start, res


def adapted(n, out):
    g = np.stack(np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n), indexing="ij"), -1)
    mesh = gj.QuadMesh.structured(g)

    def front(x):                       # a circular front of radius 0.3 around (0.5, 0.5)
        r = jnp.sqrt((x[:, 0] - 0.5) ** 2 + (x[:, 1] - 0.5) ** 2)
        return jnp.tanh(25.0 * (r - 0.3))

    res = gj.optimize(mesh, gj.functionals.adaptive(front, c_a=0.5), tol=1e-6,
                      max_iter=20_000)
    fig = gj.plot._new_figure((6.5, 5.5))
    ax = fig.add_subplot()
    gj.plot.plot_quality(res.mesh, "shape", ax=ax,
                         title=f"adapted to a circular front (c_a = 0.5), "
                               f"{res.iterations} iterations")
    fig.savefig(os.path.join(out, "adapted.png"), dpi=90)
    _log(f"adapted {n}x{n}: converged={res.converged}, unfolded={gj.is_unfolded(res.mesh)}")
    return res


def mixed(n, out):
    s = np.linspace(0, 1, n)
    X, Y = np.meshgrid(s, s, indexing="ij")
    pts = np.stack([X.ravel(order="F"), Y.ravel(order="F")], 1)
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
    i, j = i.ravel(), j.ravel()
    a, b, c, d = i + j * n, i + 1 + j * n, i + 1 + (j + 1) * n, i + (j + 1) * n
    left = i < (n - 1) // 2
    quads = np.stack([a, b, c, d], 1)[left]
    tris = np.concatenate([np.stack([a, b, c], 1)[~left], np.stack([a, c, d], 1)[~left]])
    mesh = gj.MixedMesh.from_blocks(pts, quads, tris)
    rng = np.random.default_rng(3)
    x = mesh.points.copy()
    x[mesh.movable] += 0.35 / (n - 1) * rng.uniform(-1, 1, (int(mesh.movable.sum()), 2))
    start = mesh.with_points(x)
    res = gj.optimize(start, tol=1e-8)
    gj.plot.compare(start, res.mesh, os.path.join(out, "mixed.png"),
                    titles=("mixed quads/triangles, perturbed", "optimised (harmonic)"),
                    dpi=75)
    _log(f"mixed {n}x{n}: converged={res.converged}, unfolded={gj.is_unfolded(res.mesh)}")
    return res


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", nargs="?", default=os.path.join("docs", "gallery"))
    ap.add_argument("--quick", action="store_true", help="small grids (for tests)")
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    t0 = time.perf_counter()
    shape = (9, 9) if args.quick else (31, 31)
    _, swan = hard_domain("swan3", shape, args.out, history=True)
    hard_domain("tie", shape, args.out)
    adapted(11 if args.quick else 33, args.out)
    mixed(7 if args.quick else 17, args.out)
    gj.plot.barrier_surface(n=25 if args.quick else 51,
                            path=os.path.join(args.out, "barrier.png"), dpi=90)
    gj.plot.plot_quality_histogram(swan.mesh, ["min_angle", "shape", "aspect_ratio",
                                               "size_ratio"],
                                   path=os.path.join(args.out, "quality_hist.png"), dpi=80)
    shrink(args.out)
    _log(f"gallery written to {args.out} in {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
