"""Chapter 12 of the book reproduced: adaptive grids for problem (12.1).

    eps (u_xx + u_yy) + u_x = pi sin(pi y) on the unit square, u = 0 on the
    boundary, analytic solution (12.2) (a boundary layer at x = 0).

For eps in (0.2, 0.05, 0.01, 0.001) and grids 9^2, 17^2, 33^2, 65^2 (h = 1/8 ...
1/64), uniform and adaptive, with nodal values taken from

* ``analytic``  -- u_ij = u(x_ij) (Fig. 12.2); the adaptive grid is built on the
  graph of the analytic u;
* ``standard``  -- the standard isoparametric FEM (11.4) (Fig. 12.3); the adaptive
  grid is the book's loop of 5.3.3 / chapter 12 with the FEM solution
  recomputed on the current grid at every iteration;
* ``upstream``  -- the same with the upstream FEM (11.11) (Fig. 12.4);
* ``gradient``  -- adaptive grids on the graph of the vector function
  (u_x, u_y) with analytic derivatives, nodal values analytic (Fig. 12.5),

it computes E0, E1, E2, E3 exactly as chapter 12 defines them (sup norms over a
fine sampling of every cell, :func:`gridjax.fem.chapter12_errors`), writes the
tables as CSV and Markdown and the log-log plots of Figs. 12.2-12.5 as PNG.

    python examples/chapter12.py                 # the full study (tens of minutes)
    python examples/chapter12.py --quick         # 9^2 and 17^2 only
    python examples/chapter12.py --sizes 9 17 33 --eps 0.2 0.01 --out results/
    python examples/chapter12.py --merge a/ b/ --out docs/chapter12/   # tables of runs split by --series

Every adaptive run is the barrier block-Jacobi iteration of gridjax (each
iterate unfolded); "converged" means the scale-free residual fell below
``--tol`` within ``--max-iter`` iterations.  The same control function drives
the solver for every iteration, so the loop (recompute f -> nodal derivatives
-> one quasi-Newton step with step halving) runs jitted.
"""
from __future__ import annotations

import argparse
import csv
import time
from pathlib import Path

import jax.numpy as jnp
import numpy as np

import gridjax as gj
from gridjax import fem

SERIES = ("analytic", "standard", "upstream", "gradient")
EPS = (0.2, 0.05, 0.01, 0.001)
SIZES = (9, 17, 33, 65)
QUICK_SIZES = (9, 17)
MEASURES = ("E0", "E1", "E2", "E3")
FIGURES = {   # figure: (series, [(measure, grid)])
    "fig12_2": ("analytic", [("E0", "uniform"), ("E0", "adaptive"),
                             ("E1", "uniform"), ("E1", "adaptive")]),
    "fig12_3": ("standard", [("E0", "uniform"), ("E0", "adaptive"), ("E1", "uniform"),
                             ("E1", "adaptive"), ("E2", "uniform"), ("E2", "adaptive")]),
    "fig12_4": ("upstream", [("E0", "uniform"), ("E0", "adaptive"), ("E1", "uniform"),
                             ("E1", "adaptive"), ("E2", "uniform"), ("E2", "adaptive")]),
    "fig12_5": ("gradient", [("E3", "uniform"), ("E3", "adaptive"),
                             ("E0", "adaptive"), ("E1", "adaptive")]),
}


def _analytic_u(x, p):
    return fem.problem_12(p["eps"]).u(x[:, 0], x[:, 1])


def _analytic_grad(x, p):
    return jnp.stack(fem.problem_12(p["eps"]).grad(x[:, 0], x[:, 1]), axis=1)


def control_for(series, problem, mesh):
    """(control, control_params) of a series: f(points[, p]) -> (n,) or (n, 2).

    The analytic controls are one function f(x, p) with p = {"eps": eps}: eps is
    data, so every eps of a grid size runs the same compiled solver."""
    P = problem
    if series == "analytic":
        return _analytic_u, {"eps": P.eps}
    if series in ("standard", "upstream"):
        return (lambda x: fem.solve(mesh, P.r, P.p, P.f, series, points=x)), None
    if series == "gradient":
        return _analytic_grad, {"eps": P.eps}
    raise ValueError(f"unknown series {series!r}")


def nodal_values(series, problem, mesh):
    """u_ij on ``mesh``: analytic for analytic/gradient, else the FEM solution."""
    x = jnp.asarray(mesh.points)
    if series in ("analytic", "gradient"):
        return np.asarray(problem.u(x[:, 0], x[:, 1]))
    return np.asarray(fem.solve(mesh, problem.r, problem.p, problem.f, series))


def run_case(series, eps, n, grid, *, c_a=0.5, tol=1e-6, max_iter=None, samples=8,
             metric="frozen"):
    """One entry of the tables: a dict with the errors and the solver outcome.

    ``metric``: "frozen" (the book's nodal derivatives, 5.3.4) or "consistent"
    (exact derivatives of the analytic control at the moving nodes; analytic
    and gradient series only -- a host solution gives nodal values).
    """
    if metric == "consistent" and series in ("standard", "upstream"):
        metric = "frozen"
    P = fem.problem_12(eps)
    mesh = gj.domains.structured("square", shape=(n, n))
    t0 = time.perf_counter()
    row = {"series": series, "eps": eps, "n": n, "h": 1.0 / (n - 1), "grid": grid,
           "c_a": c_a, "metric": metric if grid == "adaptive" else "",
           "converged": True, "iterations": 0}
    u = None
    if grid == "adaptive":
        max_iter = max_iter or 40 * n * n
        control, params = control_for(series, P, mesh)
        res = gj.adapt(mesh, control, c_a=c_a, tol=tol, max_iter=max_iter, metric=metric,
                       control_params=params)
        mesh = res.mesh
        row.update(converged=bool(res.converged), iterations=int(res.iterations),
                   min_jacobian=float(np.min(res.history["min_jacobian"]))
                   if res.iterations else float(gj.min_jacobian(mesh)),
                   unfolded=bool(gj.is_unfolded(mesh)))
        if series in ("standard", "upstream"):
            u = res.control_values      # the FEM solution on the final grid, already solved
    if u is None:
        u = nodal_values(series, P, mesh)
    E = fem.chapter12_errors(mesh, u, P.u, P.grad, samples=samples)
    row.update({k: float(E[k]) for k in MEASURES})
    row["seconds"] = time.perf_counter() - t0
    row["points"] = np.asarray(mesh.points)
    return row


def orders(rows, series, grid, measure, eps):
    """Observed orders log2(E(h) / E(h/2)) along the sizes of a series."""
    sel = sorted((r for r in rows if r["series"] == series and r["grid"] == grid
                  and r["eps"] == eps), key=lambda r: r["n"])
    E = np.array([r[measure] for r in sel])
    h = np.array([r["h"] for r in sel])
    return np.log(E[:-1] / E[1:]) / np.log(h[:-1] / h[1:])


def write_tables(rows, out: Path):
    cols = ["series", "grid", "metric", "eps", "n", "h", "c_a", "converged", "iterations",
            *MEASURES, "seconds"]
    with open(out / "chapter12.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    lines = ["# Chapter 12: errors of problem (12.1)", ""]
    for series in SERIES:
        sel = [r for r in rows if r["series"] == series]
        if not sel:
            continue
        lines += [f"## {series}", "",
                  "| grid | eps | n | converged | iterations | E0 | E1 | E2 | E3 |",
                  "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
        for r in sorted(sel, key=lambda r: (r["grid"], -r["eps"], r["n"])):
            lines.append(f"| {r['grid']} | {r['eps']:g} | {r['n']} | {r['converged']} | "
                         f"{r['iterations']} | " + " | ".join(f"{r[k]:.3e}" for k in MEASURES)
                         + " |")
        lines.append("")
        lines += _order_table(rows, series)
    (out / "chapter12.md").write_text("\n".join(lines))


def _order_table(rows, series):
    """Markdown lines: the observed orders of the measures its figure plots."""
    fig = next((f for f, (s, _) in FIGURES.items() if s == series), None)
    if fig is None:
        return []
    out = [f"Observed orders log2(E(h) / E(h/2)) of {fig.replace('fig', 'Fig. ').replace('_', '.')}:",
           "", "| measure | grid | eps | orders (coarse to fine) |", "| --- | --- | --- | --- |"]
    n_rows = 0
    for measure, grid in FIGURES[fig][1]:
        for eps in EPS:
            p = orders(rows, series, grid, measure, eps)
            if p.size:
                n_rows += 1
                out.append(f"| {measure} | {grid} | {eps:g} | "
                           + ", ".join(f"{v:.2f}" for v in p) + " |")
    return out + [""] if n_rows else []


_CSV_TYPES = {"eps": float, "n": int, "h": float, "c_a": float, "iterations": int,
              "seconds": float, **{k: float for k in MEASURES},
              "converged": lambda v: v == "True"}


def read_tables(dirs):
    """The rows of the ``chapter12.csv`` of each directory, typed as run_case
    returns them (without the points): the study split over processes, e.g. one
    ``--series`` each, is put back together by ``--merge``.  A case that is in
    several directories (a study resumed) is taken from the last one."""
    rows = {}
    for d in dirs:
        with open(Path(d) / "chapter12.csv", newline="") as fh:
            for r in csv.DictReader(fh):
                r = {k: _CSV_TYPES.get(k, str)(v) for k, v in r.items()}
                rows[(r["series"], r["grid"], r["metric"], r["eps"], r["n"])] = r
    return list(rows.values())


def plot_figures(rows, out: Path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker  # noqa: F401  (NullFormatter)
    written = []
    for name, (series, panels) in FIGURES.items():
        sel = [r for r in rows if r["series"] == series]
        if not sel:
            continue
        ncol = 2
        nrow = (len(panels) + 1) // 2
        fig, axes = plt.subplots(nrow, ncol, figsize=(8, 3.2 * nrow), squeeze=False)
        for ax, (measure, grid) in zip(axes.ravel(), panels):
            for k, eps in enumerate(EPS):
                pts = sorted((r["h"], r[measure]) for r in sel
                             if r["grid"] == grid and r["eps"] == eps)
                if pts:
                    h, e = zip(*pts)
                    ax.loglog(h, e, "o-", label=f"{k + 1}: eps={eps:g}")
            ax.set_title(f"{measure}, {grid} grid ({series})")
            ax.set_xlabel("h")
            hs = sorted({r["h"] for r in sel})
            ax.set_xticks(hs, [f"1/{round(1 / h)}" for h in hs])
            ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(fontsize=7)
        for ax in axes.ravel()[len(panels):]:
            ax.axis("off")
        fig.tight_layout()
        path = out / f"{name}.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        written.append(path)
    return written


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("chapter12_results"))
    ap.add_argument("--quick", action="store_true", help="sizes 9 and 17 only")
    ap.add_argument("--sizes", type=int, nargs="+")
    ap.add_argument("--eps", type=float, nargs="+", default=list(EPS))
    ap.add_argument("--series", nargs="+", default=list(SERIES), choices=SERIES)
    ap.add_argument("--c-a", type=float, default=0.5)
    ap.add_argument("--tol", type=float, default=1e-6)
    ap.add_argument("--metric", choices=("frozen", "consistent"), default="frozen",
                    help="adaptive metric of the analytic and gradient series")
    ap.add_argument("--max-iter", type=int, default=None,
                    help="block-Jacobi iterations per adaptive run (default 40 n^2)")
    ap.add_argument("--merge", type=Path, nargs="+", metavar="DIR",
                    help="run nothing: write the tables and figures of the "
                         "chapter12.csv files in these directories to --out")
    args = ap.parse_args(argv)
    if args.merge:
        args.out.mkdir(parents=True, exist_ok=True)
        rows = read_tables(args.merge)
        write_tables(rows, args.out)
        figs = plot_figures(rows, args.out)
        print(f"merged {len(rows)} rows into {args.out}: "
              + ", ".join(str(p) for p in figs))
        return rows
    sizes = args.sizes or (QUICK_SIZES if args.quick else SIZES)
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    for series in args.series:
        for eps in args.eps:
            for n in sizes:
                for grid in ("uniform", "adaptive"):
                    r = run_case(series, eps, n, grid, c_a=args.c_a, tol=args.tol,
                                 max_iter=args.max_iter, metric=args.metric)
                    rows.append(r)
                    print(f"{series:9s} {grid:8s} eps={eps:<6g} n={n:<3d} "
                          f"conv={r['converged']!s:5s} it={r['iterations']:<6d} "
                          + " ".join(f"{k}={r[k]:.3e}" for k in MEASURES)
                          + f"  {r['seconds']:.1f}s", flush=True)
                    # the tables so far after every run: the full study takes
                    # over an hour, and a run stopped part-way keeps its rows
                    write_tables(rows, args.out)
    figs = plot_figures(rows, args.out)
    print(f"wrote {args.out / 'chapter12.csv'}, {args.out / 'chapter12.md'}, "
          + ", ".join(str(p) for p in figs))
    return rows


if __name__ == "__main__":
    main()
