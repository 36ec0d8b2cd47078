"""Chapter 13 end to end: wind-induced circulation in a shipped lake.

real contour -> uniform-parameter barrier grid -> steady circulation (13.9) by
the upstream FEM -> boundary-orthogonal grid (9.4) condensed where that
circulation varies (9.5) -> circulation again, compared with a run on a much
finer grid.  Writes, per lake, ``<out>/<lake>.png`` (the adapted grid over the
depth, the stream function, the velocity field, the kinetic energy to the steady
state on both grids) and ``<out>/summary.json`` (steps, errors against the fine
reference, angles at the shore, boundary flux).

    python examples/lake_circulation.py                      # Lake Geneva, 33^2
    python examples/lake_circulation.py --all --quick        # every water body
    python examples/lake_circulation.py --lake toba --shape 41 --reference 129

The outlines carry no units or soundings: each is scaled to ``--size`` metres
across and given the synthetic depth of
:func:`gridjax.apps.bathymetry.synthetic_bathymetry` (1 m at the shore, 30 m
basin, tilted); pass your own raster through :class:`~gridjax.apps.bathymetry.Bathymetry`.
"""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

import gridjax as gj
from gridjax.apps import lake as L


def run_lake(name, shape=33, reference=97, *, size=20e3, wind=(10.0, 0.0), latitude=46.0,
             dt=6 * 3600.0, c_a=0.1, out=None):
    """One lake; returns its summary dict (and writes the picture if ``out``)."""
    t0 = time.perf_counter()
    contour, depth = L.water_body(name, size=size)
    opts = dict(wind=wind, latitude=latitude, dt=dt)
    uniform, first, adapted = L.adapt_to_circulation(contour, (shape, shape), depth,
                                                     c_a=c_a, **opts)
    final = L.circulation(adapted, depth, **opts)
    summary = {"lake": name, "shape": shape, "size_m": size, "wind": list(wind),
               "latitude": latitude, "dt_s": dt, "c_a": c_a,
               "unfolded": bool(gj.is_unfolded(uniform) and gj.is_unfolded(adapted))}
    for key, res, mesh in (("uniform", first, uniform), ("adapted", final, adapted)):
        ang = L.shore_angles(mesh)
        net, scale = L.boundary_flux(res)
        summary[key] = {"steps": res.steps, "converged": res.converged,
                        "energy": float(res.energy[-1]),
                        "psi_range": [float(res.psi.min()), float(res.psi.max())],
                        "shore_angle_deg": {"median": float(np.median(ang)),
                                            "p90": float(np.percentile(ang, 90)),
                                            "max": float(ang.max())},
                        "boundary_flux_relative": abs(net) / scale}
    if reference:
        ref = L.circulation(L.lake_grid(contour, (reference, reference)), depth, **opts)
        summary["reference"] = {"shape": reference, "steps": ref.steps,
                                "converged": ref.converged}
        for key, res in (("uniform", first), ("adapted", final)):
            summary[key]["errors"] = L.compare(res, ref, depth)
    summary["seconds"] = time.perf_counter() - t0
    if out is not None:
        picture(Path(out) / f"{name}.png", name, adapted, final, first, depth)
    return summary


def picture(path, name, mesh, res, first, depth):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path.parent.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(2, 2, figsize=(12, 9))
    X, Y = mesh.grid()[..., 0], mesh.grid()[..., 1]
    H = np.asarray(depth(X, Y))
    a = ax[0, 0]
    pc = a.pcolormesh(X, Y, H, shading="gouraud", cmap="Blues")
    gj.plot.plot_mesh(mesh, ax=a, linewidth=0.3)
    fig.colorbar(pc, ax=a, label="depth h (m)")
    a.set_title(f"{name}: adapted, boundary-orthogonal grid {mesh.shape[0]}x{mesh.shape[1]}")
    a = ax[0, 1]
    P = res.psi.reshape(mesh.shape, order="F")
    cs = a.contourf(X, Y, P, 21, cmap="RdBu_r")
    a.contour(X, Y, P, 21, colors="k", linewidths=0.3)
    fig.colorbar(cs, ax=a, label="integral stream function (m$^3$/s)")
    a.set_title("stream function (13.9)")
    a = ax[1, 0]
    c, v = res.centres, res.velocity
    sp = np.hypot(v[:, 0], v[:, 1])
    q = a.quiver(c[:, 0], c[:, 1], v[:, 0], v[:, 1], sp, cmap="viridis")
    fig.colorbar(q, ax=a, label="|u| (m/s)")
    a.set_title("depth-averaged velocity at the cell centres")
    for a in (ax[0, 0], ax[0, 1], ax[1, 0]):
        a.set_aspect("equal")
    a = ax[1, 1]
    for r, lab in ((first, "uniform-parameter grid"), (res, "adapted grid")):
        a.plot(np.arange(len(r.energy)) * r.dt / 3600.0, r.energy, label=lab)
    a.set_xlabel("time (h)")
    a.set_ylabel("kinetic energy (m$^5$/s$^2$)")
    a.set_title("to the steady state")
    a.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--lake", default="genevelake", help="a name of gj.domains.water_bodies()")
    ap.add_argument("--all", action="store_true", help="every shipped water body")
    ap.add_argument("--shape", type=int, default=33, help="nodes per grid direction")
    ap.add_argument("--reference", type=int, default=97,
                    help="nodes per direction of the fine reference grid (0: none)")
    ap.add_argument("--quick", action="store_true", help="17^2 grids, 49^2 reference")
    ap.add_argument("--size", type=float, default=20e3, help="lake diameter in metres")
    ap.add_argument("--out", default="lake-circulation", help="output folder")
    a = ap.parse_args(argv)
    shape, reference = (17, 49) if a.quick else (a.shape, a.reference)
    names = gj.domains.water_bodies() if a.all else [a.lake]
    out = Path(a.out)
    rows = []
    for name in names:
        try:
            s = run_lake(name, shape, reference, size=a.size, out=out)
        except gj.GridError as err:        # one outline the recipe cannot grid: say so, go on
            rows.append({"lake": name, "error": f"{type(err).__name__}: {err}"})
            print(f"{name}: {type(err).__name__}: {err}", flush=True)
            continue
        rows.append(s)
        err = ""
        if "errors" in s["uniform"]:
            eu, ea = s["uniform"]["errors"], s["adapted"]["errors"]
            err = "  ".join(f"{k} {eu[k]:.3f}->{ea[k]:.3f}" for k in eu)
        print(f"{name}: {s['adapted']['steps']} steps, steady {s['adapted']['converged']}, "
              f"shore angle median {s['adapted']['shore_angle_deg']['median']:.2f} deg, "
              f"{err}  ({s['seconds']:.0f} s)", flush=True)
    out.mkdir(parents=True, exist_ok=True)
    (out / "summary.json").write_text(json.dumps(rows, indent=1))
    return rows


if __name__ == "__main__":
    main()
