"""Figures A.1 and A.2 of the book's Appendix (boundary node redistribution).

    python examples/appendix_boundary.py [--n 50] [--out appendix-figures]

A.1: f = 1 for y < 0.5 (c_a = 0.1 and 0.15, tau = 0.15): fixed, oned, constrained.
A.2: f = 1 for y > 5x - 2 (c_a = 0.3, tau = 0.1): project, oned, constrained,
with the boundary steps not halved (the book's versions; Boundary(barrier=False)).
Writes fig_a1.png, fig_a2.png (fragments near the discontinuity / the top).
"""
import argparse
from pathlib import Path

import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

import gridjax as gj  # noqa: E402
from gridjax import boundary as bd  # noqa: E402


def run(n, f_of, c_a, tau, method, iters, barrier=True):
    g = np.stack(np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n), indexing="ij"), -1)
    m = gj.QuadMesh.structured(g)
    F = gj.functionals.adaptive(f_of(*m.points.T), c_a, scale=False)
    b = bd.square(m).with_method(method, barrier=barrier)
    try:
        return gj.optimize(m, F, boundary=b, tau_max=tau, max_iter=iters, tol=1e-8,
                           accept="barrier" if not barrier else "energy").mesh
    except gj.errors.NonFiniteEnergyError as exc:
        return exc.result.mesh


def draw(ax, mesh, box, title):
    G = mesh.grid()
    ax.plot(G[..., 0], G[..., 1], "k-", lw=0.4)
    ax.plot(G[..., 0].T, G[..., 1].T, "k-", lw=0.4)
    bad = gj.folded_cells(mesh)
    for c in bad:
        p = mesh.points[mesh.cells[c]]
        ax.fill(p[:, 0], p[:, 1], color="r", alpha=0.6)
    ax.set_xlim(box[0]), ax.set_ylim(box[1]), ax.set_aspect("equal")
    ax.set_title(title + (f" ({len(bad)} folded)" if len(bad) else ""), fontsize=8)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=50)
    ap.add_argument("--out", default="appendix-figures")
    a = ap.parse_args(argv)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    f1 = lambda x, y: np.where(y < 0.5, 1.0, 0.0)          # noqa: E731
    f2 = lambda x, y: np.where(y > 5 * x - 2, 1.0, 0.0)    # noqa: E731
    fig, axs = plt.subplots(2, 3, figsize=(10, 6))
    for r, c_a in enumerate((0.1, 0.15)):
        for k, meth in enumerate(("fixed", "oned", "constrained")):
            draw(axs[r, k], run(a.n, f1, c_a, 0.15, meth, 1500), ((0, 0.3), (0.35, 0.65)),
                 f"A.1 {meth}, c_a = {c_a}")
    fig.tight_layout()
    fig.savefig(out / "fig_a1.png", dpi=150)
    fig, axs = plt.subplots(1, 3, figsize=(10, 3.5))
    for k, meth in enumerate(("project", "oned", "constrained")):
        draw(axs[k], run(a.n, f2, 0.3, 0.1, meth, 500, barrier=False),
             ((0.4, 0.8), (0.8, 1.0)), f"A.2 {meth}, no boundary barrier")
    fig.tight_layout()
    fig.savefig(out / "fig_a2.png", dpi=150)
    print("wrote", out / "fig_a1.png", out / "fig_a2.png")


if __name__ == "__main__":
    main()
