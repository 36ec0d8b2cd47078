#!/usr/bin/env python
"""Core-kernel speed of the working tree against a previous revision, side by side.

Commit 80a2536 rewrote the per-simplex density as ``density(J, gbar, detJ)`` for
ONE simplex ((d, d) ``J``), vmapped over the simplices
(``gridjax.functionals.densities.batched``); before (be978f5) the densities got
nested lists of (S,) arrays.  The requirement: the block-Jacobi iteration at
257^2 must be no slower per iteration than before.  Absolute times on a shared
machine mean little, so both revisions are measured in ONE run and only the
ratio new/old is gated:

* the old revision's ``gridjax/`` is extracted with
  ``git archive REV gridjax | tar -x -C TMP`` and measured in a subprocess with
  ``PYTHONPATH=TMP``; the working tree in a subprocess with
  ``PYTHONPATH=<repo root>`` (each worker checks which ``gridjax`` it imported);
* the workers alternate (old, new, new, old, old, new, ...: ``--rounds`` each),
  and the median over the rounds of each worker's median is reported.

Each worker (``--worker``) builds the perturbed unit square N x N (interior
nodes moved by up to 0.2 h, seed 0, cannot fold; default N = 257, quick 65),
``(prob, spec) = gridjax.assemble.build(mesh, functional)`` and times, warm
(after one compiling call), calls interleaved, ``block_until_ready``:

1. ``harmonic``: the jitted ``gridjax.solvers.block_jacobi.run_chunk`` with
   ``functionals.harmonic()``, tol = 0 (never stops early), tau = 0.5,
   tau_max = 1, eps = 0, alpha = 0.5, eps1 = 0, ``chunk = n_iter``: seconds per
   iteration = T(chunk) / iterations done (the per-chunk tau cap included, as
   in the driver);
2. ``adaptive``: the same with
   ``functionals.adaptive(lambda p: tanh((p[:, 0] - 0.5) / 0.05), c_a=0.3)``;
3. ``assembly``: ``gridjax.assemble.energy_residual_blocks(x, prob, spec, None)``
   (harmonic) alone, jitted with ``spec`` static: seconds per call.

Usage::

    python benchmarks/bench_core.py                  # 257^2, 3 rounds (~12 min on 2 busy cores)
    python benchmarks/bench_core.py --quick          # 65^2, 1 round (~50 s)
    python benchmarks/bench_core.py --baseline be978f5 --rounds 5 --max-ratio 1.1
    python benchmarks/bench_core.py --only harmonic --iters 32 --repeat 3   # shorter
    python benchmarks/bench_core.py --quick --json now.json --compare base.json

Most of a quick run is compilation (two workers, three kernels each).

Exit status: 0; 1 when the harmonic per-iteration ratio new/old exceeds
``--max-ratio`` (default 1.3) or ``--compare`` found a regression; 2 when a
check failed (a worker imported the wrong ``gridjax``).
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# appended, not prepended: in a worker, ``import gridjax`` must find the
# revision on PYTHONPATH (which comes first), not the working tree
if str(ROOT) not in sys.path:
    sys.path.append(str(ROOT))

from benchmarks.common import (Recorder, add_common_args, block, finish,  # noqa: E402
                               interleaved, json_worker, machine_info, make_chunk,
                               perturbed_square, print_machine, say, size_label)

DEFAULT_JSON = ROOT / "benchmarks" / "results" / "core.json"
DEFAULT_BASELINE = "be978f5"
DEFAULT_MAX_RATIO = 1.3
METRICS = (  # key, label, unit
    ("harmonic", "run_chunk harmonic", "ms/iteration"),
    ("adaptive", "run_chunk adaptive", "ms/iteration"),
    ("assembly", "energy_residual_blocks", "ms/call"),
)
#: nodes per side, iterations per timed chunk, repetitions in a worker,
#: assembly calls per repetition, rounds (workers per revision)
MODES = {
    "full": dict(n=257, iters=64, repeat=5, calls=10, rounds=3),
    "quick": dict(n=65, iters=16, repeat=3, calls=5, rounds=1),
}
GATED = "harmonic"


# ---------------------------------------------------------------------------
# worker: one revision, one process
# ---------------------------------------------------------------------------
def control(p):
    import jax.numpy as jnp
    return jnp.tanh((p[:, 0] - 0.5) / 0.05)


def worker(n, iters, repeat, calls, only=tuple(k for k, _, _ in METRICS)) -> dict:
    import jax
    import gridjax as gj
    from gridjax import assemble as asm

    mesh = perturbed_square(n, seed=0)
    x0 = jax.numpy.asarray(mesh.points)
    runs, first = {}, {}
    for name, functional in (("harmonic", gj.functionals.harmonic()),
                             ("adaptive", gj.functionals.adaptive(control, c_a=0.3))):
        if name not in only:
            continue
        prob, spec = asm.build(mesh, functional)
        run = make_chunk(prob, spec, chunk=iters)
        t0 = time.perf_counter()
        out = block(run(x0, iters))                      # compiles
        first[name] = time.perf_counter() - t0
        runs[name] = (run, int(out[3]))
        if runs[name][1] <= 0:
            raise RuntimeError(f"{name}: run_chunk did no iteration")
    prob, spec = asm.build(mesh, gj.functionals.harmonic())
    erb = jax.jit(asm.energy_residual_blocks, static_argnums=(2,))
    if "assembly" in only:
        t0 = time.perf_counter()
        block(erb(x0, prob, spec, None))
        first["assembly"] = time.perf_counter() - t0

    def assemble_calls():
        for _ in range(calls):
            block(erb(x0, prob, spec, None))

    fns = {name: (lambda r=r: block(r(x0, iters))) for name, (r, _) in runs.items()}
    if "assembly" in only:
        fns["assembly"] = assemble_calls
    ts = interleaved(fns, repeat)
    per = {name: [t / runs[name][1] for t in ts[name]] for name in runs}
    if "assembly" in only:
        per["assembly"] = [t / calls for t in ts["assembly"]]
    return {"gridjax_file": str(Path(gj.__file__).resolve()), "n": n,
            "nodes": int(mesh.n_nodes), "chunk": iters,
            "iterations": {k: it for k, (_, it) in runs.items()},
            "median_s": {k: statistics.median(v) for k, v in per.items()},
            "samples_s": per, "first_call_s": first}


# ---------------------------------------------------------------------------
# driver
# ---------------------------------------------------------------------------
def git(*a) -> str:
    return subprocess.run(["git", "-C", str(ROOT), *a], check=True, capture_output=True,
                          text=True).stdout.strip()


def extract(rev: str, dest: Path) -> str:
    """``git archive REV gridjax | tar -x -C dest``; returns the full commit id."""
    sha = git("rev-parse", "--verify", f"{rev}^{{commit}}")
    arch = subprocess.Popen(["git", "-C", str(ROOT), "archive", sha, "gridjax"],
                            stdout=subprocess.PIPE)
    tar = subprocess.run(["tar", "-x", "-C", str(dest)], stdin=arch.stdout)
    arch.stdout.close()
    if arch.wait() or tar.returncode:
        raise RuntimeError(f"could not extract gridjax/ of {rev} into {dest}")
    return sha


def run_worker(path: Path, cfg: dict, timeout: float) -> dict:
    env = dict(os.environ, PYTHONPATH=str(path))
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker",
           "--size", str(cfg["n"]), "--iters", str(cfg["iters"]),
           "--repeat", str(cfg["repeat"]), "--calls", str(cfg["calls"]),
           "--only", ",".join(cfg["only"])]
    return json_worker(cmd, env, timeout, f"worker with PYTHONPATH={path}")


def order(rounds: int):
    """old, new, new, old, old, new, ...: each revision first equally often."""
    seq = []
    for r in range(rounds):
        seq += [("old", r), ("new", r)] if r % 2 == 0 else [("new", r), ("old", r)]
    return seq


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_common_args(ap, default_json=DEFAULT_JSON)
    ap.add_argument("--baseline", metavar="REV", default=DEFAULT_BASELINE,
                    help="the revision to compare with (default %(default)s)")
    ap.add_argument("--max-ratio", type=float, default=DEFAULT_MAX_RATIO,
                    help="exit 1 when harmonic ms/iteration new/old exceeds this "
                    "(default %(default)s)")
    ap.add_argument("--rounds", type=int, default=None,
                    help="workers per revision, alternating (default 3, quick 1)")
    ap.add_argument("--repeat", type=int, default=None,
                    help="timed repetitions inside a worker (default 5, quick 3)")
    ap.add_argument("--size", type=int, default=None, help="nodes per side (default 257, quick 65)")
    ap.add_argument("--iters", type=int, default=None,
                    help="iterations per timed run_chunk (= chunk; default 64, quick 16)")
    ap.add_argument("--calls", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--only", default=",".join(k for k, _, _ in METRICS),
                    help="comma-separated subset of %(default)s (harmonic is always run: "
                    "it is the gated ratio)")
    ap.add_argument("--worker", action="store_true",
                    help="measure the gridjax on sys.path, print one JSON line (internal)")
    ap.add_argument("--timeout", type=float, default=600, help="seconds per worker")
    args = ap.parse_args(argv)
    mode = "quick" if args.quick else "full"
    cfg = dict(MODES[mode])
    for k in ("repeat", "calls", "rounds"):
        if getattr(args, k) is not None:
            cfg[k] = getattr(args, k)
    if args.size is not None:
        cfg["n"] = args.size
    if args.iters is not None:
        cfg["iters"] = args.iters
    wanted = set(args.only.split(",")) | {GATED}
    unknown = wanted - {k for k, _, _ in METRICS}
    if unknown:
        ap.error(f"--only: unknown {sorted(unknown)}")
    cfg["only"] = [k for k, _, _ in METRICS if k in wanted]
    metrics = [m for m in METRICS if m[0] in wanted]

    if args.worker:
        print(json.dumps(worker(cfg["n"], cfg["iters"], cfg["repeat"], cfg["calls"],
                                cfg["only"])),
              flush=True)
        return {"exit_code": 0}

    info = machine_info()
    head = git("rev-parse", "HEAD")
    dirty = bool(git("status", "--porcelain", "--", "gridjax"))
    lab = size_label(cfg["n"])
    rec = Recorder("core", mode)
    with tempfile.TemporaryDirectory(prefix="gridjax-baseline-") as tmp:
        tmp = Path(tmp)
        sha = extract(args.baseline, tmp)
        print_machine(info, f"gridjax core kernels, new (working tree at {head[:7]}"
                      f"{', gridjax/ modified' if dirty else ''}) against old "
                      f"({args.baseline} = {sha[:7]}), {lab}, mode={mode}, "
                      f"{cfg['rounds']} round(s) alternating, {cfg['repeat']} repetitions "
                      f"per worker, chunk={cfg['iters']}")
        paths = {"old": tmp, "new": ROOT}
        res = {"old": [], "new": []}
        for who, r in order(cfg["rounds"]):
            t0 = time.perf_counter()
            out = run_worker(paths[who], cfg, args.timeout)
            res[who].append(out)
            pkg = paths[who].resolve() / "gridjax"
            got = Path(out["gridjax_file"]).parent
            rec.check(f"{who}_imports_its_gridjax", lab, 0.0 if got == pkg else 1.0, 0,
                      got == pkg, fatal=False)
            say(f"  round {r + 1} {who}: "
                + ", ".join(f"{k} {out['median_s'][k] * 1e3:.3f}" for k, _, _ in metrics)
                + f" ms  ({time.perf_counter() - t0:.0f} s, gridjax from {got})")

    med = {w: {k: statistics.median(o["median_s"][k] for o in res[w]) for k, _, _ in metrics}
           for w in res}
    ratios = {k: med["new"][k] / med["old"][k] for k, _, _ in metrics}
    for w in res:
        for k, _, unit in metrics:
            rec.add(f"{w}/{k}", lab, unit.replace("/", "_per_"), med[w][k] * 1e3, "ms")
            rec.add(f"{w}/{k}", lab, "first_call_s",
                    statistics.median(o["first_call_s"][k] for o in res[w]), "s")
        rec.add(f"{w}/harmonic", lab, "iterations_timed", res[w][0]["iterations"]["harmonic"], "")
        if "adaptive" in wanted:
            rec.add(f"{w}/adaptive", lab, "iterations_timed",
                    res[w][0]["iterations"]["adaptive"], "")
    for k, _, _ in metrics:
        rec.ratio(f"new_over_old/{lab}/{k}", ratios[k], better="lower",
                  target=args.max_ratio if k == GATED else None,
                  gated_by_max_ratio=k == GATED)

    say(f"\n{lab} ({res['new'][0]['nodes']} nodes), median of {cfg['rounds']} round(s), "
        f"each the median of {cfg['repeat']}:")
    say(f"{'':<24} {'unit':<13} {'old ' + args.baseline:>14} {'new':>12} {'new/old':>8}")
    for k, label, unit in metrics:
        say(f"{label:<24} {unit:<13} {med['old'][k] * 1e3:>14.3f} {med['new'][k] * 1e3:>12.3f} "
            f"{ratios[k]:>8.3f}")
    fc = {w: statistics.median(o["first_call_s"]["harmonic"] for o in res[w]) for w in res}
    say(f"{'first call (compile)':<24} {'s, harmonic':<13} {fc['old']:>14.2f} {fc['new']:>12.2f} "
        f"{fc['new'] / fc['old']:>8.3f}")

    out, code = finish(rec, args, info, argv, baseline=args.baseline, baseline_commit=sha,
                       head=head, gridjax_modified=dirty, config=cfg,
                       workers={w: [{k: o[k] for k in ("gridjax_file", "median_s",
                                                       "samples_s", "first_call_s",
                                                       "iterations")} for o in res[w]]
                                for w in res})
    r = ratios[GATED]
    ok = r <= args.max_ratio
    say(f"ratio new/old per iteration: {r:.2f} "
        + (f"(<= {args.max_ratio:g} required)" if ok
           else f"(EXCEEDS the {args.max_ratio:g} required: FAILED)"))
    if not ok:
        code = code or 1
    out["exit_code"] = code
    return out


if __name__ == "__main__":
    sys.exit(main()["exit_code"])
