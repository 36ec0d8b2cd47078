"""Compile time of a new shape, XLA's two CPU emitters side by side (issue 12, item 3).

For each setting of ``--xla_cpu_use_fusion_emitters`` (XLA's default, the newer
fusion emitters, and the classic emitters that the CLI and the tests choose,
:mod:`gridjax._xla`) one fresh subprocess, without the persistent compilation
cache, measures with ``jax.monitoring``:

* **2D**: ``gj.untangle`` + ``gj.optimize(solver="newton")`` on a new shape (the
  folding swan3 TFI grid, 21 x 21; ``--quick`` 13 x 13): seconds of tracing,
  lowering and XLA compilation, the first call's wall time, and a second call
  on the same shape (warm: the run time alone);
* **3D**: ``gj.optimize(solver="newton")`` on a perturbed 9^3 hexahedral cube
  (``--quick`` 5^3): the same numbers;
* **2D bj / 3D bj**: the default ``gj.optimize`` (block-Jacobi) on a perturbed
  21^2 quad square (``--quick`` 13^2) and on the same 9^3 cube.

``--baseline REV`` also measures the classic setting with the ``gridjax/`` of an
earlier revision (``git archive``, as bench_core.py) in a fresh subprocess:
ratios new / baseline of the compile seconds of every case (e.g. the
block-Jacobi program before and after its tau cap stopped compiling a second
autodiff program).

Ratios (measured in this run): compile seconds classic / fusion for 2D and 3D
(lower is better for the classic emitters), warm run time classic / fusion;
and the issue's targets on the classic setting: a new 2D shape compiles in
<= 3 s (untangle + optimize), a new 3D shape in <= 10 s.

Run: ``python benchmarks/bench_compile.py [--quick] [--baseline REV] [--json PATH]``.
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
# appended, not prepended: a baseline worker's PYTHONPATH must win (bench_core.py)
if str(ROOT) not in sys.path:
    sys.path.append(str(ROOT))

from benchmarks.common import (Recorder, add_common_args, finish, json_worker,  # noqa: E402
                               machine_info, perturbed_square, print_machine, say)

#: the classic emitters' flag, as gridjax._xla.FAST_COMPILE_FLAG (not imported
#: here: a baseline worker must import the baseline's gridjax first)
FAST_COMPILE_FLAG = "--xla_cpu_use_fusion_emitters=false"
SETTINGS = {"fusion": "--xla_cpu_use_fusion_emitters=true", "classic": FAST_COMPILE_FLAG}
CASES = ("2d", "3d", "2d bj", "3d bj")
EVENTS = {"/jax/core/compile/jaxpr_trace_duration": "trace",
          "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower",
          "/jax/core/compile/backend_compile_duration": "xla"}


def worker(quick: bool) -> dict:
    import jax
    import numpy as np

    import gridjax as gj
    acc = {k: 0.0 for k in EVENTS.values()}

    def on(event, duration, **kw):
        if event in EVENTS:
            acc[EVENTS[event]] += duration
    jax.monitoring.register_event_duration_secs_listener(on)

    def first_and_warm(size, fn):
        """fn() on a new shape (compile + run) and again (warm): (its result,
        the record: size, wall seconds of both calls, compile seconds by kind)."""
        before = dict(acc)
        t0 = time.perf_counter()
        res = fn()
        first = time.perf_counter() - t0
        c = {k: acc[k] - before[k] for k in acc}
        t0 = time.perf_counter()
        fn()
        warm = time.perf_counter() - t0
        return res, {"size": size, "first_s": first, "warm_s": warm, **c,
                     "compile_s": sum(c.values())}

    out = {}
    n2 = 13 if quick else 21
    swan = gj.domains.structured("swan3", shape=(n2, n2))

    def two_d():
        u = gj.untangle(swan)
        return gj.optimize(u.mesh, solver="newton", tol=1e-8)
    r, out["2d"] = first_and_warm(f"{n2}x{n2}", two_d)
    out["2d"].update(unfolded=bool(gj.is_unfolded(r.mesh)), converged=bool(r.converged),
                     energy=float(r.energy))

    n3 = 5 if quick else 9
    g = np.stack(np.meshgrid(*3 * [np.linspace(0, 1, n3)], indexing="ij"), -1)
    cube = gj.HexMesh.structured(g)
    p = np.array(cube.points)
    rng = np.random.default_rng(0)
    p[cube.movable] += 0.1 / (n3 - 1) * rng.uniform(-1, 1, (int(cube.movable.sum()), 3))
    start = cube.with_points(p)
    r3, out["3d"] = first_and_warm(f"{n3}^3",
                                   lambda: gj.optimize(start, solver="newton", tol=1e-10))
    out["3d"].update(converged=bool(r3.converged), uniform_error=float(
        np.abs(np.asarray(r3.mesh.points) - cube.points).max()))

    square = perturbed_square(n2, seed=0)
    for case, mesh, size in (("2d bj", square, f"{n2}x{n2}"), ("3d bj", start, f"{n3}^3")):
        r, out[case] = first_and_warm(
            size, lambda mesh=mesh: gj.optimize(mesh, solver="block_jacobi"))
        out[case].update(converged=bool(r.converged), iterations=int(r.iterations))
    out["gridjax_file"] = str(Path(gj.__file__).resolve())
    return out


def run_setting(flag: str, quick: bool, gridjax_root: Path = ROOT) -> dict:
    env = dict(os.environ)
    env.pop("JAX_COMPILATION_CACHE_DIR", None)        # compile, do not load
    others = [f for f in env.get("XLA_FLAGS", "").split()
              if "xla_cpu_use_fusion_emitters" not in f]
    env["XLA_FLAGS"] = " ".join(others + [flag])
    # no empty entry: "" on PYTHONPATH lets another gridjax shadow the one measured
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(gridjax_root), env.get("PYTHONPATH"))
                                        if p)
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker"] + (["--quick"] if quick else [])
    out = json_worker(cmd, env, 1800, f"worker ({flag}, gridjax from {gridjax_root})")
    got = Path(out["gridjax_file"]).parent
    if got != (Path(gridjax_root) / "gridjax").resolve():
        raise RuntimeError(f"the worker imported {got}, not {gridjax_root}/gridjax")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--baseline", metavar="REV", default=None,
                    help="also measure the classic setting with gridjax/ of this git revision")
    add_common_args(ap)
    a = ap.parse_args(argv)
    if a.worker:
        print(json.dumps(worker(a.quick)))
        return 0
    machine = machine_info()
    print_machine(machine, "bench_compile: compile time of a new shape, two XLA CPU emitters")
    rec = Recorder("bench_compile", "quick" if a.quick else "full")
    res = {name: run_setting(flag, a.quick) for name, flag in SETTINGS.items()}
    if a.baseline:
        from benchmarks.bench_core import extract
        with tempfile.TemporaryDirectory(prefix="gridjax-baseline-") as tmp:
            sha = extract(a.baseline, Path(tmp))
            say(f"baseline {a.baseline} = {sha[:7]} (classic emitters)")
            res["baseline"] = run_setting(FAST_COMPILE_FLAG, a.quick, Path(tmp))
    for name, r in res.items():
        for dim in CASES:
            m = r[dim]
            for k in ("trace", "lower", "xla", "compile_s", "first_s", "warm_s"):
                rec.add(f"{dim} {name}", m["size"], k if k.endswith("_s") else f"{k}_s",
                        m[k], "s")
    for dim in CASES:
        f, c = res["fusion"][dim], res["classic"][dim]
        # the same grid from both settings: the emitters change no result
        rec.check(f"{dim} both settings converged", f["size"], 0.0, 0.0,
                  f["converged"] and c["converged"])
    rec.check("2d unfolded", res["classic"]["2d"]["size"], 0.0, 0.0,
              res["classic"]["2d"]["unfolded"] and res["fusion"]["2d"]["unfolded"])
    e = abs(res["classic"]["2d"]["energy"] - res["fusion"]["2d"]["energy"])
    rec.check("2d same energy", res["classic"]["2d"]["size"], e,
              1e-9 * abs(res["fusion"]["2d"]["energy"]), e <= 1e-9 * abs(res["fusion"]["2d"]["energy"]))
    rec.check("3d back to uniform", res["classic"]["3d"]["size"],
              res["classic"]["3d"]["uniform_error"], 1e-8,
              res["classic"]["3d"]["uniform_error"] <= 1e-8)
    rec.print_records()
    for dim in CASES:
        f, c = res["fusion"][dim], res["classic"][dim]
        key = dim.replace(" ", "_")
        rec.ratio(f"{key}_compile_classic_over_fusion", c["compile_s"] / f["compile_s"],
                  better="lower")
        rec.ratio(f"{key}_warm_classic_over_fusion", c["warm_s"] / f["warm_s"], better="lower")
        if "baseline" in res:
            b = res["baseline"][dim]
            rec.ratio(f"{key}_compile_new_over_baseline", c["compile_s"] / b["compile_s"],
                      better="lower")
            rec.ratio(f"{key}_warm_new_over_baseline", c["warm_s"] / b["warm_s"],
                      better="lower")
    # the targets, on the setting the CLI uses (full sizes only)
    rec.ratio("2d_compile_s_classic", res["classic"]["2d"]["compile_s"], better="lower",
              target=None if a.quick else 3.0)
    rec.ratio("3d_compile_s_classic", res["classic"]["3d"]["compile_s"], better="lower",
              target=None if a.quick else 10.0)
    say("")
    _, code = finish(rec, a, machine, argv, baseline=a.baseline)
    return code


if __name__ == "__main__":
    sys.exit(main())
