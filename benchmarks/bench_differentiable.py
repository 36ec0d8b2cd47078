"""The differentiable core, measured before and after (issue "One differentiable core").

For each size N (41 and 129; ``--quick``: 17) and each revision (``--baseline``,
default be978f5, extracted with ``git archive`` as in ``bench_core.py``, and the
working tree), one fresh subprocess measures:

* ``gj.optimize`` (harmonic, block_jacobi, perturbed unit square, tol 1e-8): the
  first call (tracing + compiling + solving) and a second call on a new mesh of
  the same topology, and the XLA compilations each triggered;
* a sweep of 10 c_a values through ``gj.adapt`` (tanh front, 300 iterations
  each): compilations after the first value (0 = parameters are data);
* (working tree only) ``jax.grad`` of a function of ``gj.adapt(...).mesh.points``
  with respect to c_a (Newton-Krylov forward solve, tol 1e-10), warm, relative
  to the warm forward ``gj.adapt`` call.

Run: ``python benchmarks/bench_differentiable.py [--quick] [--json PATH]``.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


def worker(n: int) -> dict:
    import jax
    import jax.numpy as jnp
    import numpy as np

    import gridjax as gj
    compiles = [0]

    def on(event, duration, **kw):
        if event == "/jax/core/compile/backend_compile_duration":
            compiles[0] += 1
    jax.monitoring.register_event_duration_secs_listener(on)

    g = np.stack(np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n), indexing="ij"), -1)
    base = gj.QuadMesh.structured(g)

    def perturbed(seed):
        rng = np.random.default_rng(seed)
        p = np.array(base.points)
        p[base.movable] += 0.25 / (n - 1) * rng.uniform(-1, 1, (int(base.movable.sum()), 2))
        return gj.QuadMesh.structured(g).with_points(p)

    def timed(fn):
        c0, t0 = compiles[0], time.perf_counter()
        out = fn()
        return out, time.perf_counter() - t0, compiles[0] - c0

    out = {"n": n}
    r, out["optimize_first_s"], out["optimize_first_compiles"] = timed(
        lambda: gj.optimize(perturbed(0), tol=1e-8))
    r, out["optimize_warm_s"], out["optimize_warm_compiles"] = timed(
        lambda: gj.optimize(perturbed(1), tol=1e-8))
    out["optimize_iterations"] = int(r.iterations)

    f = lambda x: jnp.tanh((jnp.sqrt(jnp.sum((x - 0.45) ** 2, axis=1)) - 0.3) / 0.05)  # noqa
    sweep = []
    for ca in np.linspace(0.1, 1.0, 10):
        _, _, c = timed(lambda: gj.adapt(base, control=f, c_a=float(ca), max_iter=300))
        sweep.append(c)
    out["sweep_compiles_first"] = sweep[0]
    out["sweep_compiles_after_first"] = int(sum(sweep[1:]))

    if hasattr(gj.solvers, "adjoint"):
        # Newton-Krylov forward solve (block-Jacobi needs ~N^2 iterations at 129^2)
        def loss(ca):
            return jnp.sum(gj.adapt(base, control=f, c_a=ca, tol=1e-10, solver="newton",
                                    max_iter=1000).mesh.points ** 3)
        _, out["grad_first_s"], _ = timed(lambda: jax.block_until_ready(jax.grad(loss)(0.3)))
        _, out["grad_warm_s"], _ = timed(lambda: jax.block_until_ready(jax.grad(loss)(0.31)))
        res, out["forward_warm_s"], _ = timed(
            lambda: gj.adapt(base, control=f, c_a=0.32, tol=1e-10, solver="newton",
                             max_iter=1000))
        out["forward_iterations"] = int(res.iterations)
        out["grad_over_forward"] = out["grad_warm_s"] / out["forward_warm_s"]
    return out


def run(path: Path, n: int) -> dict:
    env = dict(os.environ, PYTHONPATH=str(path))
    from benchmarks.common import json_worker
    return json_worker([sys.executable, str(Path(__file__).resolve()), "--worker", str(n)],
                       env, 3600, f"worker ({path})")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--worker", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--quick", action="store_true", help="one small size (17x17)")
    ap.add_argument("--baseline", default="be978f5", help="revision measured as 'before'")
    ap.add_argument("--sizes", type=int, nargs="*", default=None)
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    if a.worker is not None:
        print(json.dumps(worker(a.worker)))
        return 0
    sys.path.insert(0, str(ROOT))
    from benchmarks.bench_core import extract
    sizes = a.sizes or ([17] if a.quick else [41, 129])
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        sha = extract(a.baseline, Path(tmp))
        for n in sizes:
            for label, path in (("before", Path(tmp)), ("after", ROOT)):
                r = run(path, n)
                r["revision"] = label
                rows.append(r)
    print(f"baseline {a.baseline} ({sha[:10]}) vs working tree; {os.cpu_count()} cores")
    hdr = ("n", "rev", "optimize 1st s", "compiles", "2nd (new mesh) s", "compiles",
           "sweep compiles 1st/rest", "grad/forward (warm)")
    print(" | ".join(hdr))
    for r in rows:
        gf = (f"{r['grad_over_forward']:.2f} ({r['grad_warm_s']:.2f} s / "
              f"{r['forward_warm_s']:.2f} s, {r['forward_iterations']} its)"
              if "grad_over_forward" in r else "n/a (not differentiable)")
        print(f"{r['n']} | {r['revision']} | {r['optimize_first_s']:.2f} | "
              f"{r['optimize_first_compiles']} | {r['optimize_warm_s']:.2f} | "
              f"{r['optimize_warm_compiles']} | {r['sweep_compiles_first']}/"
              f"{r['sweep_compiles_after_first']} | {gf}")
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
