"""Command line: ``gridjax demo`` and ``gridjax domains``."""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

STAGES = {0: "untangle (4.5)", 1: "untangle (chi)", 2: "barrier (4.14)"}


class Progress:
    """One self-overwriting status line on stderr (plain lines when not a tty)."""

    def __init__(self, stream=sys.stderr, every=0.2):
        self.stream, self.every, self.last = stream, every, 0.0
        self.tty = getattr(stream, "isatty", lambda: False)()

    def __call__(self, p):
        now = time.perf_counter()
        if now - self.last < self.every and not p.get("converged"):
            return
        self.last = now
        line = (f"{STAGES.get(p['stage'], p['stage']):>16}  it {p['iteration']:6d}  "
                f"folded {p['folded']:5d}  min J {p['min_jacobian']: .3e}  "
                f"residual {p['residual']:.2e}")
        if self.tty:
            self.stream.write("\r" + line)
        else:
            self.stream.write(line + "\n")
        self.stream.flush()

    def close(self):
        if self.tty:
            self.stream.write("\n")


def demo(args) -> int:
    import numpy as np

    import gridjax as gj

    os.makedirs(args.out, exist_ok=True)
    t0 = time.perf_counter()
    mesh = gj.domains.structured(args.domain, shape=(args.shape[0], args.shape[1]))
    folded0 = gj.count_folded(mesh)
    print(f"gridjax demo: domain {args.domain!r}, {args.shape[0]}x{args.shape[1]} nodes; "
          f"TFI start has {folded0} folded corner triangles "
          f"(min J {gj.min_jacobian(mesh):.3e})")
    prog = Progress()
    res = gj.untangle(mesh, tol=args.tol, barrier_iter=args.max_iter, progress=prog)
    prog.close()
    seconds = time.perf_counter() - t0
    out = res.mesh
    st = res.history["stage"]
    summary = {
        "domain": args.domain, "shape": list(args.shape),
        "folded_before": int(folded0), "folded_after": int(gj.count_folded(out)),
        "iterations_untangle": int((st < 2).sum()), "iterations_barrier": int((st == 2).sum()),
        "min_jacobian_before": gj.min_jacobian(mesh), "min_jacobian_after": gj.min_jacobian(out),
        "converged": bool(res.converged), "message": res.message, "seconds": round(seconds, 2),
    }
    files = []
    try:
        from . import plot
        png = os.path.join(args.out, f"{args.domain}.png")
        plot.compare(mesh, out, png, titles=(f"TFI start: {folded0} folded",
                                             f"after untangle + barrier: "
                                             f"{summary['folded_after']} folded"),
                     suptitle=f"gridjax demo: {args.domain} {args.shape[0]}x{args.shape[1]}")
        files.append(png)
        hist_png = os.path.join(args.out, f"{args.domain}_history.png")
        plot.plot_history(res.history, hist_png)
        files.append(hist_png)
    except ImportError as exc:
        print(f"(no picture: {exc}; pip install 'gridjax[plot]')")
    try:
        from . import io
        vtu = os.path.join(args.out, f"{args.domain}.vtu")
        io.write(vtu, out)
        files.append(vtu)
    except ImportError as exc:
        npz = os.path.join(args.out, f"{args.domain}.npz")
        np.savez(npz, points=out.points, cells=out.cells, fixed=out.fixed)
        files.append(npz)
        print(f"(meshio missing: {exc}; wrote {npz})")
    with open(os.path.join(args.out, "summary.json"), "w") as fh:
        json.dump(summary, fh, indent=2)
    files.append(os.path.join(args.out, "summary.json"))
    print(f"folded cells: {summary['folded_before']} -> {summary['folded_after']}; "
          f"iterations: {summary['iterations_untangle']} untangling + "
          f"{summary['iterations_barrier']} barrier; min J {summary['min_jacobian_after']:.3e}; "
          f"{res.message}; {seconds:.1f} s")
    print("wrote " + ", ".join(files))
    return 0 if summary["folded_after"] == 0 else 1


def domains_cmd(args) -> int:
    import gridjax as gj
    for name in gj.domains.names():
        print(name)
    return 0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="gridjax", description="Variational barrier grids with JAX.")
    sub = p.add_subparsers(dest="cmd", required=True)
    d = sub.add_parser("demo", help="untangle and optimise a TFI grid that folds",
                       description="Build the transfinite-interpolation grid of a built-in "
                       "domain (it folds on the default 'swan3'), untangle it (end of 4.5), "
                       "minimise the barrier harmonic functional (4.12) by the book's "
                       "block-Jacobi quasi-Newton (4.14), and write a before/after PNG "
                       "(folded cells in red), the energy history, a .vtu mesh and "
                       "summary.json.")
    d.add_argument("--domain", default="swan3",
                   help="built-in domain (see 'gridjax domains'); default swan3, the swan "
                   "with top y = 1 - 3x + 3x^2, whose TFI grid folds")
    d.add_argument("--shape", type=int, nargs=2, default=(41, 41), metavar=("I", "J"),
                   help="nodes along xi and eta (default 41 41)")
    d.add_argument("--out", default="gridjax-demo", help="output folder (default ./gridjax-demo)")
    d.add_argument("--max-iter", type=int, default=20_000, help="barrier iterations at most")
    d.add_argument("--tol", type=float, default=1e-8, help="scale-free residual tolerance")
    d.set_defaults(func=demo)
    s = sub.add_parser("domains", help="list the built-in domains")
    s.set_defaults(func=domains_cmd)
    args = p.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
