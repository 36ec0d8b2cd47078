"""Grids on surfaces (book chapter 6): before/after pictures and quality tables.

* the saddle z = u^2 - v^2: the start grid (boundary nodes equally spaced on the
  surface, Coons patch inside), the barrier grid harmonic on the surface (6.2,
  6.8), the one adapted to curvature (6.3: the unit normal appended to r, factor
  c) and the finite-difference generator (6.4) of 6.1 (``gj.surfaces.fd``), which
  nothing keeps from folding -- its row reports the folded cells;
* the sphere octant (``octant_grid``: three quad blocks on its parameter
  triangle), harmonic and curvature-adapted.  Every point of a sphere is
  umbilic: n = r / R, the curvature term is (c/R)^2 times the metric itself, a
  conformal factor the 2D harmonic functional does not see -- the two grids
  agree to the solver's tolerance (a check of the theory, not a failure);
* a terrain height field (``gj.surfaces.height_field``, a bicubic spline of a
  tabulated z): the start grid (boundary nodes equally spaced on the surface)
  and the grid adapted to the control f = tanh((z - z0) / delta) on the
  surface (6.3, k = 4, the consistent metric), which clusters the
  nodes at the shoreline z = z0 of a lake of level z0.

Quality is measured on the surface (``gj.quality.report`` of a SurfaceMesh:
angles and aspect ratio in the tangent plane, the shape measure 1/e of 9.2 with
the surface metric); "folded" counts the cells with a non-positive corner
triangle in the (u, v) plane.  The same recipes, step by step, are in
``notebooks/surfaces.ipynb``.

    python examples/surfaces.py --out surfaces          # 33^2 grids (~2 min on 2 cores)
    python examples/surfaces.py --quick --out /tmp/s    # 9^2 grids (compile-bound, < 1.5 min)

Writes ``<out>/saddle.png``, ``<out>/octant.png``, ``<out>/terrain.png`` and
``<out>/quality.json`` (the table's rows); prints the table.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax.numpy as jnp
import numpy as np

import gridjax as gj

S = gj.surfaces
HARMONIC = gj.functionals.harmonic()


def quality_row(surface, grid, mesh, **extra) -> dict:
    """One row of the table: quality of ``mesh`` measured on its surface."""
    rep = gj.quality.report(mesh)
    q = rep["measures"]
    return {"surface": surface, "grid": grid, "min_angle": q["min_angle"]["min"],
            "max_angle": q["max_angle"]["max"], "shape_min": q["shape"]["min"],
            "shape_mean": q["shape"]["mean"], "aspect_max": q["aspect_ratio"]["max"],
            "folded": int(rep["folded_cells"]), "unfolded": bool(gj.is_unfolded(mesh)),
            **extra}


def solved(res) -> dict:
    return {"status": res.status, "iterations": int(res.iterations)}


def saddle(n, c=0.5):
    """Start, harmonic, curvature-adapted and FD grids on the saddle (n x n)."""
    start = S.structured(S.saddle(), shape=(n, n))
    harm = gj.optimize(start, HARMONIC)
    curv = gj.optimize(start.with_surface(S.saddle().replace(curvature=c)), HARMONIC)
    fd = S.fd.winslow(S.saddle(), start.planar(), max_iter=20000)
    meshes = {"start (TFI)": start, "harmonic": harm.mesh,
              f"curvature c={c:g}": curv.mesh, "FD (6.4)": start.with_points(fd.mesh.points)}
    rows = [quality_row("saddle", "start (TFI)", start),
            quality_row("saddle", "harmonic", harm.mesh, **solved(harm)),
            quality_row("saddle", f"curvature c={c:g}", curv.mesh, **solved(curv),
                        moved=float(np.abs(curv.mesh.points - harm.mesh.points).max())),
            quality_row("saddle", "FD (6.4)", meshes["FD (6.4)"],
                        status="converged" if fd.converged else "max_iter",
                        iterations=int(fd.iterations),
                        folded_corners=int(fd.history["folded"][-1]),
                        moved=float(np.abs(fd.mesh.points - harm.mesh.points).max()))]
    return meshes, rows


def octant(n, c=1.0):
    """Harmonic and curvature-adapted grids on the sphere octant (three n x n blocks)."""
    start = S.octant_grid(n=n)
    harm = gj.optimize(start, HARMONIC)
    curv = gj.optimize(start.with_surface(S.sphere_octant().replace(curvature=c)), HARMONIC)
    meshes = {"start": start, "harmonic": harm.mesh, f"curvature c={c:g}": curv.mesh}
    rows = [quality_row("sphere octant", "start", start),
            quality_row("sphere octant", "harmonic", harm.mesh, **solved(harm)),
            quality_row("sphere octant", f"curvature c={c:g}", curv.mesh, **solved(curv),
                        moved=float(np.abs(curv.mesh.points - harm.mesh.points).max()))]
    return meshes, rows


def terrain_table(m=24):
    """A synthetic terrain tabulated on an m x m raster: two hills on a tilt."""
    x = np.linspace(0.0, 1.0, m)
    X, Y = np.meshgrid(x, x, indexing="ij")
    z = (0.25 * np.exp(-((X - 0.3) ** 2 + (Y - 0.6) ** 2) / 0.05)
         + 0.15 * np.exp(-((X - 0.75) ** 2 + (Y - 0.3) ** 2) / 0.03) + 0.05 * X * Y)
    return x, z


def terrain(n, level=0.12, delta=0.02, c_a=0.3):
    """The start grid on a terrain and the grid adapted to its shoreline z = level."""
    x, z = terrain_table()
    surf = S.height_field(x, x, z)

    def shore(uv):
        return jnp.tanh((surf(uv)[..., 2] - level) / delta)
    start = S.structured(surf, shape=(n, n))
    # the consistent metric (exact g at the moving node): one fixed energy, which
    # block-Jacobi descends (the frozen metric cycles at this steep shore front).
    # Newton from the same start stops at 33^2 on a grid of higher energy (2263
    # against 2235) that block-Jacobi then leaves; Newton from block-Jacobi's
    # grid stays there (3 steps)
    adapted = gj.optimize(start, gj.functionals.adaptive(shore, c_a=c_a, metric="consistent"))
    meshes = {"start (TFI)": start, "shoreline-adapted": adapted.mesh}
    rows = [quality_row("terrain", "start", start),
            quality_row("terrain", f"shoreline c_a={c_a:g}", adapted.mesh, **solved(adapted),
                        moved=float(np.abs(adapted.mesh.points - start.points).max()))]
    return meshes, rows, (x, z, level)


def picture_3d(path, meshes, view=None):
    import matplotlib.pyplot as plt
    fig = plt.figure(figsize=(4.2 * len(meshes), 4.4))
    for k, (title, m) in enumerate(meshes.items()):
        ax = fig.add_subplot(1, len(meshes), k + 1, projection="3d")
        gj.plot.plot_mesh(m, ax=ax, title=title, measure="shape", colorbar=False)
        if view is not None:
            ax.view_init(*view)
    fig.suptitle("colour: the shape measure 1/e (9.2) on the surface, each panel its own scale")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def picture_terrain(path, meshes, table):
    import matplotlib.pyplot as plt
    x, z, level = table
    X, Y = np.meshgrid(x, x, indexing="ij")
    fig, axes = plt.subplots(1, len(meshes), figsize=(5.5 * len(meshes), 5))
    for ax, (title, m) in zip(axes, meshes.items()):
        ax.contourf(X, Y, z, 20, cmap="terrain", alpha=0.6)
        gj.plot.plot_mesh(m.planar(), ax=ax, title=f"{title}, (u, v) plane", linewidth=0.5)
        ax.contour(X, Y, z, levels=[level], colors="tab:blue", linewidths=2)
        ax.set_aspect("equal")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def print_table(rows):
    head = (f"{'surface':<15}{'grid':<20}{'min angle':>10}{'max angle':>10}{'1/e min':>9}"
            f"{'1/e mean':>9}{'aspect':>8}{'folded':>7}  solver")
    print(head)
    print("-" * len(head))
    for r in rows:
        how = f"{r['status']}, {r['iterations']} it" if "status" in r else ""
        print(f"{r['surface']:<15}{r['grid']:<20}{r['min_angle']:>10.2f}{r['max_angle']:>10.2f}"
              f"{r['shape_min']:>9.3f}{r['shape_mean']:>9.3f}{r['aspect_max']:>8.2f}"
              f"{r['folded']:>7d}  {how}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="surfaces", help="output folder")
    ap.add_argument("--quick", action="store_true", help="9^2 grids (octant: 5^2 blocks)")
    ap.add_argument("--n", type=int, default=None, help="nodes per grid direction (33)")
    a = ap.parse_args(argv)
    import matplotlib
    matplotlib.use("Agg")
    n = a.n or (9 if a.quick else 33)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    rows = []
    meshes, r = saddle(n)
    rows += r
    picture_3d(out / "saddle.png", meshes)
    meshes, r = octant(max(3, (n + 1) // 2))
    rows += r
    picture_3d(out / "octant.png", meshes, view=(30, 45))
    meshes, r, table = terrain(n)
    rows += r
    picture_terrain(out / "terrain.png", meshes, table)
    print_table(rows)
    for r in rows:
        if "moved" in r:
            print(f"{r['surface']}, {r['grid']}: max |(u, v) - harmonic's| = {r['moved']:.2e}"
                  if r["surface"] != "terrain" else
                  f"{r['surface']}, {r['grid']}: max |(u, v) - start's| = {r['moved']:.2e}")
    (out / "quality.json").write_text(json.dumps(rows, indent=1))
    print(f"pictures and quality.json in {out} ({time.perf_counter() - t0:.0f} s)")
    return rows


if __name__ == "__main__":
    main()
