"""Chapter 14 of the book: free-surface flow on moving barrier grids, from the
validation cases to the roller gate of the Rublevskii Dam (Table 14.1).

* ``weir``   -- steady flow over a broad-crested weir (the level 0.1 m above a
  0.3 m crest held at the inlet): the discharge against critical-depth theory
  q = sqrt(g) (2H/3)^{3/2};
* ``roller`` -- the runoff over the crest of the 3.1 m roller gate (14.1,
  Fig. 14.4) for the headwater heights of Table 14.1 (15 ... 50 cm above the
  crest): the discharge of the dam's two 30 m spans against the table, and
  the grid and the velocities near the crest as in Figs. 14.3-14.4.

Every run starts from the one-dimensional hydraulics of the critical discharge
(:func:`gridjax.apps.free_surface.overflow_channel`), steps the Euler solver of
14.2-14.8 on the barrier grid (re-optimised every step, never folded) to
``--seconds`` and reports the discharge averaged over the last quarter of the
run, with the spread of the discharge along the channel (steady flow: the same
through every column).

    python examples/free_surface.py                    # weir + the 8 heads (~1 h)
    python examples/free_surface.py --quick            # weir 41 x 7 + h = 0.5 m, short
    python examples/free_surface.py --cases roller --heads 0.3 0.5 --out results/
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

import gridjax as gj
from gridjax.apps import free_surface as F


GRID = {}     # options of every step's grid solve (--grid-tol)


def steady(tank, state, tau, seconds):
    """Step to ``seconds``; returns (state, mean discharge of the last quarter
    through the inlet, the same through every column (array), the iterations
    per step, grids that folded)."""
    ni = tank.shape[0]
    steps = int(round(seconds / tau))
    tail = max(1, steps // 4)
    cols = np.zeros(ni)
    folded = 0
    for k in range(steps):
        state = F.step(tank, state, tau, **GRID)
        folded += gj.count_folded(state.mesh)
        if k >= steps - tail:
            cols += [F.discharge(tank, state, i) for i in range(ni)]
    cols /= tail
    return state, cols[0], cols, np.asarray(state.iterations), folded


def weir(shape, tau, seconds):
    tank, state = F.broad_crested_weir(shape=shape, tau=tau)
    t0 = time.perf_counter()
    state, q, cols, its, folded = steady(tank, state, tau, seconds)
    qc = F.critical_depth_discharge(0.1)
    E = tank.inlet_level + (q / tank.inlet_level) ** 2 / (2 * F.G)
    return dict(case="weir", shape=f"{shape[0]}x{shape[1]}", q=q, theory=qc,
                ratio=q / qc, ratio_energy=q / F.critical_depth_discharge(E - 0.3),
                spread=np.ptp(cols) / q, iters=its.mean(), max_iters=int(its.max()),
                folded=folded, seconds=time.perf_counter() - t0), (tank, state)


def roller(head, shape, tau, seconds):
    tank, state = F.roller_gate(head, shape=shape, tau=tau)
    t0 = time.perf_counter()
    state, q, cols, its, folded = steady(tank, state, tau, seconds)
    table = dict(F.TABLE_14_1).get(round(head, 2), np.nan)
    Q = F.DAM_WIDTH * q
    return dict(case="roller", head=head, shape=f"{shape[0]}x{shape[1]}", q=q, Q=Q,
                table=table, ratio=Q / table,
                critical=F.DAM_WIDTH * F.critical_depth_discharge(head),
                spread=np.ptp(cols[: 2 * len(cols) // 3]) / q, iters=its.mean(),
                max_iters=int(its.max()), folded=folded,
                seconds=time.perf_counter() - t0), (tank, state)


def picture(tank, state, path, xlim):
    """The grid and the cell velocities near the crest (Figs. 14.3-14.4)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    mesh = state.mesh
    g = mesh.grid()
    fig, (a, b) = plt.subplots(2, 1, figsize=(11, 8))
    near = (g[..., 0] >= xlim[0]) & (g[..., 0] <= xlim[1])
    ylim = g[..., 1][near].min() - 0.05, g[..., 1][near].max() + 0.05
    for ax in (a, b):
        ax.plot(g[..., 0], g[..., 1], "k-", lw=0.4)
        ax.plot(g[..., 0].T, g[..., 1].T, "k-", lw=0.4)
        ax.set_xlim(*xlim)
        ax.set_ylim(*ylim)
        ax.set_aspect("equal")
    P = mesh.points[np.asarray(mesh.cells)].mean(1)   # x(1/2, 1/2) of a bilinear cell
    u = state.velocity
    sel = (P[:, 0] > xlim[0]) & (P[:, 0] < xlim[1])
    q = b.quiver(P[sel, 0], P[sel, 1], u[sel, 0], u[sel, 1], np.hypot(*u[sel].T),
                 cmap="viridis", scale_units="xy", angles="xy", scale=20.0, width=0.0015)
    fig.colorbar(q, ax=b, label="|u| (m/s)")
    a.set_title("grid")
    b.set_title("cell velocities")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cases", nargs="+", default=["weir", "roller"], choices=["weir", "roller"])
    ap.add_argument("--heads", nargs="+", type=float, default=[h for h, _ in F.TABLE_14_1])
    ap.add_argument("--weir-shape", nargs=2, type=int, default=[61, 9])
    ap.add_argument("--roller-shape", nargs=2, type=int, default=[101, 9])
    ap.add_argument("--seconds", type=float, default=12.0, help="simulated time per run")
    ap.add_argument("--tau", type=float, default=0.004, help="the weir's time step")
    ap.add_argument("--roller-tau", type=float, default=0.0025,
                    help="the roller's time step (the thin jet below the crest folds the "
                         "grid at 0.005 s for h = 0.15 m)")
    ap.add_argument("--grid-tol", type=float, default=1e-9,
                    help="tolerance of every step's barrier Newton solve")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", type=Path, default=None, help="folder for the pictures")
    a = ap.parse_args(argv)
    GRID["tol"] = a.grid_tol
    if a.quick:
        a.heads, a.weir_shape, a.roller_shape, a.seconds = [0.5], [41, 7], [61, 7], 2.0
    rows = []
    if "weir" in a.cases:
        r, _ = weir(tuple(a.weir_shape), a.tau, a.seconds)
        rows.append(r)
        print(f"weir {r['shape']}: q = {r['q']:.5f} m^2/s, critical-depth theory "
              f"{r['theory']:.5f} (ratio {r['ratio']:.3f}; {r['ratio_energy']:.3f} with the "
              f"approach velocity's head), spread along the channel {100 * r['spread']:.2f} %, "
              f"{r['iters']:.1f} iterations/step (max {r['max_iters']}), folded {r['folded']}, "
              f"{r['seconds']:.0f} s", flush=True)
    if "roller" in a.cases:
        print("h (m)  Q (m^3/s)  Table 14.1  ratio  critical-depth  spread  it/step  folded  s")
        for h in a.heads:
            r, (tank, state) = roller(h, tuple(a.roller_shape), a.roller_tau, a.seconds)
            rows.append(r)
            print(f"{h:5.2f}  {r['Q']:9.2f}  {r['table']:10.1f}  {r['ratio']:5.3f}  "
                  f"{r['critical']:14.2f}  {100 * r['spread']:5.1f}%  {r['iters']:7.1f}  "
                  f"{r['folded']:6d}  {r['seconds']:.0f}", flush=True)
            if a.out is not None:
                a.out.mkdir(parents=True, exist_ok=True)
                picture(tank, state, a.out / f"roller_{int(round(100 * h))}cm.png", (-2.0, tank.x1))
    return rows


if __name__ == "__main__":
    main()
