"""Extra cost per block-Jacobi iteration of each boundary method relative to
``fixed`` (A.1 control, unit square), and iterations to converge on test A.1.

    python benchmarks/bench_boundary.py [--quick] [--n 129]
"""
import argparse
import time

import numpy as np

import gridjax as gj
from gridjax import boundary as bd


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--n", type=int, default=129)
    a = ap.parse_args(argv)
    n = 33 if a.quick else a.n
    g = np.stack(np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n), indexing="ij"), -1)
    m = gj.QuadMesh.structured(g)
    F = gj.functionals.adaptive(np.where(m.points[:, 1] < 0.5, 1.0, 0.0), 0.1, scale=False)
    base = None
    for meth in bd.METHODS:
        b = bd.square(m).with_method(meth)
        kw = dict(boundary=b, tau_max=0.15, accept="barrier", tol=0.0, chunk=64)
        gj.optimize(m, F, max_iter=64, **kw)                 # compile
        t = time.perf_counter()
        gj.optimize(m, F, max_iter=256, **kw)
        ms = (time.perf_counter() - t) / 256 * 1e3
        base = ms if base is None else base
        nc = 17 if a.quick else 50                          # A.1 is 50x50
        gc = np.stack(np.meshgrid(*[np.linspace(0, 1, nc)] * 2, indexing="ij"), -1)
        mc = gj.QuadMesh.structured(gc)
        Fc = gj.functionals.adaptive(np.where(mc.points[:, 1] < 0.5, 1.0, 0.0), 0.1,
                                     scale=False)
        r = gj.optimize(mc, Fc, boundary=bd.square(mc).with_method(meth), tau_max=0.15,
                        tol=1e-6, max_iter=20000)
        print(f"{meth:12s} n={n} {ms:7.3f} ms/iter  ratio {ms / base:5.2f}  "
              f"A.1 {nc}x{nc} iterations to tol 1e-6: {r.iterations} ({r.message})", flush=True)


if __name__ == "__main__":
    main()
