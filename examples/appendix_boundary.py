"""Figures A.1 and A.2 of the book's Appendix (boundary node redistribution).

    python examples/appendix_boundary.py [OUT] [--quick] [--n N]

OUT defaults to docs/boundary.  Every method (fixed, project = the book's
"unconstrained", oned = "1-D", constrained, parametric) runs in the book's
version: the boundary step is never halved (``Boundary(barrier=False)``) and
tau is fixed (``accept="barrier"``: halved only to keep the interior unfolded).

A.1: f = 1 for y < 0.5, c_a = 0.1 and 0.15, tau = 0.15 (fragment near the
     point where the discontinuity meets the left side) -> fig_a1.png;
A.2: f = 1 for y > 5x - 2, c_a = 0.3, tau = 0.1 (fragment near the top) ->
     fig_a2.png.
Folded cells are filled red.  50 x 50 grids (``--quick``: 25 x 25, fewer A.1
iterations; the same sizes as tests/test_boundary.py, so the test that runs
this script reuses the compiled kernels).  A run that folds stops there
(no step size unfolds the interior); its last grid is drawn.
"""
from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import gridjax as gj  # noqa: E402
from gridjax import boundary as bd  # noqa: E402

METHODS = bd.METHODS
LABEL = {"fixed": "fixed position", "project": "unconstrained", "oned": "1-D",
         "constrained": "constrained", "parametric": "parametric"}


#: the fragments drawn, as in the book's figures: ((x0, x1), (y0, y1))
A1_BOX = ((0.0, 0.3), (0.35, 0.65))    # where the discontinuity meets the left side
A2_BOX = ((0.4, 0.8), (0.8, 1.0))      # where the oblique front meets the top


def _box(b):
    return f"[{b[0][0]:g}, {b[0][1]:g}] x [{b[1][0]:g}, {b[1][1]:g}]"


def f_a1(x, y):
    return np.where(y < 0.5, 1.0, 0.0)


def f_a2(x, y):
    return np.where(y > 5 * x - 2, 1.0, 0.0)


def run(n, f_of, c_a, tau, method, iters):
    """(OptimizeResult, note) of one Appendix test with one method."""
    g = np.stack(np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n), indexing="ij"), -1)
    m = gj.QuadMesh.structured(g)
    F = gj.functionals.adaptive(f_of(*m.points.T), c_a, scale=False)
    b = bd.square(m).with_method(method, barrier=False)
    try:
        return gj.optimize(m, F, boundary=b, tau_max=tau, max_iter=iters, tol=1e-8,
                           accept="barrier")
    except gj.errors.NonFiniteEnergyError as exc:   # kept grid: finite, unfolded
        return exc.result


def draw(ax, mesh, box, title):
    G = mesh.grid()
    ax.plot(G[..., 0], G[..., 1], "k-", lw=0.4)
    ax.plot(G[..., 0].T, G[..., 1].T, "k-", lw=0.4)
    bad = gj.folded_cells(mesh)
    for c in bad:
        p = mesh.points[mesh.cells[c]]
        ax.fill(p[:, 0], p[:, 1], color="r", alpha=0.6)
    ax.set_xlim(box[0])
    ax.set_ylim(box[1])
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    ax.set_title(title, fontsize=7)
    return len(bad)


def spread(mesh, rows):
    """max over the grid lines j in rows of (max_i y_ij - min_i y_ij)."""
    G = mesh.grid()
    return float((G[:, rows, 1].max(0) - G[:, rows, 1].min(0)).max())


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out", nargs="?", default="docs/boundary", help="output folder")
    ap.add_argument("--quick", action="store_true", help="25 x 25 grids, 400 A.1 iterations")
    ap.add_argument("--n", type=int, default=None, help="grid size (default 50, quick 25)")
    a = ap.parse_args(argv)
    n = a.n or (25 if a.quick else 50)
    it_a1, it_a2 = (400 if a.quick else 1500), 500
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = list(range(n // 2 - 2, n // 2 + 3))
    summary = {}

    fig, axs = plt.subplots(2, len(METHODS), figsize=(2.2 * len(METHODS), 4.6))
    for r, c_a in enumerate((0.1, 0.15)):
        for k, meth in enumerate(METHODS):
            res = run(n, f_a1, c_a, 0.15, meth, it_a1)
            s = spread(res.mesh, rows)
            nf = draw(axs[r, k], res.mesh, A1_BOX,
                      f"A.1 {LABEL[meth]}, c_a = {c_a}\n{res.iterations} it., "
                      f"spread {s:.1e}, {nf_str(res)}")
            summary[("A.1", c_a, meth)] = dict(iterations=res.iterations, folded=nf,
                                               spread=s, status=res.status)
    fig.suptitle(f"Fig. A.1: {n} x {n} grid of the unit square, fragment "
                 f"{_box(A1_BOX)} shown; control f = 1 for y < 0.5, else 0 (unscaled), "
                 "tau = 0.15; spread: y range of the 5 lines nearest y = 0.5", fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "fig_a1.png", dpi=120)
    plt.close(fig)

    fig, axs = plt.subplots(1, len(METHODS), figsize=(2.2 * len(METHODS), 2.0))
    for k, meth in enumerate(METHODS):
        res = run(n, f_a2, 0.3, 0.1, meth, it_a2)
        nf = draw(axs[k], res.mesh, A2_BOX,
                  f"A.2 {LABEL[meth]}\n{res.iterations} it. ({res.status}), {nf_str(res)}")
        summary[("A.2", 0.3, meth)] = dict(iterations=res.iterations, folded=nf,
                                           spread=float("nan"), status=res.status)
    fig.suptitle(f"Fig. A.2: {n} x {n} grid of the unit square, fragment {_box(A2_BOX)} "
                 "shown; control f = 1 for y > 5x - 2, else 0 (unscaled), c_a = 0.3, "
                 "tau = 0.1", fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "fig_a2.png", dpi=120)
    plt.close(fig)

    print(f"{'test':5s} {'c_a':>5s} {'method':12s} {'iterations':>10s} {'status':10s} "
          f"{'folded':>6s} {'spread':>9s}")
    for (t, c_a, meth), v in summary.items():
        print(f"{t:5s} {c_a:5.2f} {meth:12s} {v['iterations']:10d} {v['status']:10s} "
              f"{v['folded']:6d} {v['spread']:9.2e}")
    print("wrote", out / "fig_a1.png", out / "fig_a2.png")
    return summary


def nf_str(res):
    """Folded cells, counted once (with their folded corner triangles)."""
    cells, tris = len(gj.folded_cells(res.mesh)), gj.count_folded(res.mesh)
    return f"{cells} folded cells ({tris} corner triangles)" if cells else "unfolded"


if __name__ == "__main__":
    main()
