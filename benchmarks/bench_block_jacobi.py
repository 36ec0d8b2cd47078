#!/usr/bin/env python
"""Benchmark of gridjax's block-Jacobi barrier solver (harmonic functional, CPU).

Measured side by side in one run:

1. ``iteration``: ms per block-Jacobi iteration of the library's jitted kernel
   ``gridjax.solvers.block_jacobi.run_chunk`` (energy + residual + nodal blocks,
   the (4.14) step, step halving until all J > 0 and the energy has not risen)
   on a unit-square grid with a random interior perturbation, at 65^2 ... 513^2
   nodes, and the exponent p of time ~ N^p (least squares in log-log);
2. ``kernel``: the autodiff kernel ``gridjax.assemble.energy_residual_blocks``
   (jitted) against the hand-written closed-form JAX kernel of the book's
   (5.21)-(5.22) in ``benchmarks/closed_form.py`` (same mesh, same inputs, both
   jitted and warm, calls interleaved, best and median of many); both must give
   the same E, R, B to 1e-10 relative.  A breakdown times the part both share
   (gathers + concatenation + ``segment_sum`` scatter, no arithmetic) and the
   energies alone;
3. ``numpy``: the same iteration in vectorised NumPy
   (``benchmarks/numpy_block_jacobi.py``) against ``run_chunk`` on the same mesh
   and start, after checking that both produce the same iterates (1e-9);
4. ``converge``: iterations and time of ``gj.optimize(mesh, tol=1e-8)`` (or
   ``gj.untangle`` when the TFI start folds) on built-in domains.

Usage::

    python benchmarks/bench_block_jacobi.py            # full run (~5-10 min, 2 cores)
    python benchmarks/bench_block_jacobi.py --quick    # < 1 min
    python benchmarks/bench_block_jacobi.py --json out.json --repeat 7
    python benchmarks/bench_block_jacobi.py --quick --compare base.json --threshold 0.2

Writes JSON {machine, records: [{case, size, metric, value, unit}], ratios, checks}
(benchmarks/common.py); ``--compare`` exits 1 when a ratio regressed.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

import gridjax as gj  # noqa: E402  (enables float64)
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
from gridjax import assemble as asm  # noqa: E402
from gridjax.solvers.block_jacobi import COLUMNS  # noqa: E402
from gridjax.solvers.drive import DEFAULT_CHUNK  # noqa: E402

from benchmarks.common import (PERTURBATION, Recorder, add_common_args, block,  # noqa: E402,F401
                               finish, fit_exponent, interleaved, machine_info,
                               make_chunk, perturbed_square, print_machine, say, size_label)
from benchmarks import closed_form as cf  # noqa: E402
from benchmarks import numpy_block_jacobi as nbj  # noqa: E402

DEFAULT_JSON = ROOT / "benchmarks" / "results" / "block_jacobi.json"
RTOL_KERNEL = 1e-10      # autodiff vs closed form, relative
ATOL_ITERATE = 1e-9      # NumPy vs library iterates (unit square coordinates)
#: the step cap is a difference quotient of residuals over 1e-7 of a cell, so
#: the two implementations' rounding of R (~1e-16) shows in tau at ~1e-9
ATOL_TAU = 1e-8

#: sizes (nodes per side) and iterations per timed chunk for each mode
MODES = {
    "full": dict(iter_sizes=(65, 129, 257, 513), iters={65: 32, 129: 32, 257: 32, 513: 16},
                 kernel_sizes=(65, 129, 257), kernel_calls=40, numpy_size=257, numpy_iters=32,
                 conv_domains=("horseshoe", "swan"), conv_sizes=(41, 81),
                 conv_max_iter=30_000, repeat=5),
    "quick": dict(iter_sizes=(65, 129), iters={65: 32, 129: 32},
                  kernel_sizes=(65, 129), kernel_calls=20, numpy_size=129, numpy_iters=32,
                  conv_domains=("horseshoe", "swan"), conv_sizes=(41,),
                  conv_max_iter=8000, repeat=3),
    # for the smoke test only: everything at toy size
    "tiny": dict(iter_sizes=(9, 17), iters={9: 8, 17: 8},
                 kernel_sizes=(9, 17), kernel_calls=2, numpy_size=17, numpy_iters=6,
                 conv_domains=("horseshoe",), conv_sizes=(9,),
                 conv_max_iter=40, repeat=1),
}


# ---------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------
def history_column(hist, name, it):
    h = np.asarray(hist)[:it]
    return h[:, COLUMNS.index(name)] if name in COLUMNS else None


def trials_per_iteration(taus, caps=None, tau0=0.5, tau_max=1.0) -> float:
    """Mean number of trial steps (1 + halvings) from the accepted step sizes."""
    n, prev = [], tau0
    for i, t in enumerate(taus):
        if not t > 0:
            break
        cap = tau_max if caps is None else caps[i]
        t0 = min(cap, 2.0 * prev)
        n.append(1 + round(math.log2(t0 / t)))
        prev = t
    return float(np.mean(n)) if n else float("nan")


def add_ratio(rec, case, size, metric, value, *, better, target=None, unit="x"):
    """A gated ratio named case/size/metric (the fields kept for readers)."""
    return rec.ratio(f"{case}/{size}/{metric}", value, better=better, target=target,
                     case=case, size=size, metric=metric, unit=unit)


def rel_err(a, b) -> float:
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    scale = max(float(np.max(np.abs(a))), 1e-300)
    return float(np.max(np.abs(a - b))) / scale


# ---------------------------------------------------------------------------
# kernels
# ---------------------------------------------------------------------------
def kernels(prob, spec):
    """The two jitted kernels under comparison, taking (x, prob) as arguments
    (as inside run_chunk: the problem arrays are traced, not baked in)."""
    ad = jax.jit(lambda x, p: asm.energy_residual_blocks(x, p, spec))
    closed = jax.jit(lambda x, p: cf.energy_residual_blocks(x, p))
    return ad, closed


def compare_kernels(x, prob, spec, metric=None):
    """Max relative differences (E, R, B) between the library and closed form."""
    a = asm.energy_residual_blocks(x, prob, spec, metric)
    b = cf.energy_residual_blocks(x, prob, metric)
    return tuple(rel_err(u, v) for u, v in zip(a, b))


def skeleton(x, p):
    """What both kernels share, without the arithmetic: the six coordinate
    gathers, the (3S, 6) concatenation and the segment_sum scatter."""
    n = x.shape[0]
    xs, ys = x[:, 0], x[:, 1]
    nd = p.nodes
    c = [xs[nd[:, v]] for v in range(3)] + [ys[nd[:, v]] for v in range(3)]
    vals = jnp.concatenate([jnp.stack([c[(v + k) % 6] for k in range(6)], 1) for v in range(3)])
    acc = jax.ops.segment_sum(vals, nd.T.reshape(-1), n)
    R = jnp.where(p.movable[:, None], acc[:, :2], 0.0)
    B = jnp.where(p.movable[:, None, None], acc[:, 2:].reshape(n, 2, 2), jnp.eye(2))
    return jnp.sum(c[0]), R, B


# ---------------------------------------------------------------------------
# the four cases
# ---------------------------------------------------------------------------
def bench_iteration(cfg, rec, repeat):
    say(f"\n[1] ms per block-Jacobi iteration (run_chunk, chunk={DEFAULT_CHUNK}), "
        "perturbed unit square")
    say("    per it = (T(n iterations) - T(0)) / n: energy + residual + blocks + step + "
        "halvings;\n    setup = T(0): the per-chunk tau cap (1 assembly + 8 power steps); "
        f"in drive = per it + setup / {DEFAULT_CHUNK}")
    say(f"{'size':>9} {'nodes':>8} {'n':>4} {'trials/it':>9} {'per it ms':>10} "
        f"{'median':>8} {'setup ms':>9} {'in drive':>9} {'compile s':>9}")
    spec_f = gj.functionals.harmonic()
    Ns, best = [], []
    for n in cfg["iter_sizes"]:
        mesh = perturbed_square(n)
        prob, spec = asm.build(mesh, spec_f)
        C = min(cfg["iters"][n], DEFAULT_CHUNK)
        run = make_chunk(prob, spec)
        x0 = jnp.asarray(mesh.points)
        t0 = time.perf_counter()
        out = block(run(x0, C))
        t_compile = time.perf_counter() - t0
        it = int(out[3])
        caps = history_column(out[6], "tau_cap", it)
        trials = trials_per_iteration(history_column(out[6], "tau", it), caps)
        t0 = time.perf_counter()
        block(run(x0, C))
        reps = int(min(10 * repeat, max(repeat, 3.0 / (time.perf_counter() - t0))))
        block(run(x0, 0))
        ts = interleaved({"C": lambda: block(run(x0, C)),
                          "0": lambda: block(run(x0, 0))}, reps)
        setup = min(ts["0"])
        per = [(t - setup) / max(it, 1) for t in ts["C"]]
        b, med = min(per), float(np.median(per))
        drive = b + setup / DEFAULT_CHUNK
        Ns.append(mesh.n_nodes)
        best.append(b)
        lab = size_label(n)
        rec.add("iteration", lab, "ms_per_iteration", b * 1e3, "ms")
        rec.add("iteration", lab, "ms_per_iteration_median", med * 1e3, "ms")
        rec.add("iteration", lab, "chunk_setup_ms", setup * 1e3, "ms")
        rec.add("iteration", lab, "ms_per_iteration_in_drive", drive * 1e3, "ms")
        rec.add("iteration", lab, "iterations_timed", it, "")
        rec.add("iteration", lab, "trials_per_iteration", trials, "")
        if caps is not None:
            rec.add("iteration", lab, "tau_cap", float(caps[0]), "")
        rec.add("iteration", lab, "first_call_s", t_compile, "s")
        rec.add("iteration", lab, "nodes", mesh.n_nodes, "")
        say(f"{lab:>9} {mesh.n_nodes:>8} {it:>4} {trials:>9.2f} {b * 1e3:>10.3f} "
            f"{med * 1e3:>8.3f} {setup * 1e3:>9.2f} {drive * 1e3:>9.3f} {t_compile:>9.2f}")
    if len(Ns) >= 2:
        p = fit_exponent(Ns, best)
        lab = f"{size_label(cfg['iter_sizes'][0])}..{size_label(cfg['iter_sizes'][-1])}"
        rec.add("iteration", lab, "exponent_p", p, "")
        add_ratio(rec, "iteration", lab, "exponent_p", p, better="lower", unit="")
        local = [math.log(best[i + 1] / best[i]) / math.log(Ns[i + 1] / Ns[i])
                 for i in range(len(Ns) - 1)]
        for i, q in enumerate(local):
            rec.add("iteration", f"{size_label(cfg['iter_sizes'][i])}->"
                    f"{size_label(cfg['iter_sizes'][i + 1])}", "local_exponent", q, "")
        say(f"fitted exponent p (per-iteration time ~ N^p, N = nodes): {p:.3f}; "
            f"between consecutive sizes: {', '.join(f'{q:.2f}' for q in local)}")
    return dict(zip(cfg["iter_sizes"], best))


def looped(kernel, K):
    """jit of K kernel calls in a fori_loop, each on the previous x + 1e-30 R (so
    nothing is hoisted; x does not change in float64): the kernel as it runs
    inside run_chunk, with its buffers allocated once for the loop."""
    def f(x, p):
        def body(i, c):
            xc, acc = c
            E, R, B = kernel(xc, p)
            return xc + 1e-30 * R, acc + E + B[0, 0, 0]
        return jax.lax.fori_loop(0, K, body, (x, jnp.zeros((), x.dtype)))
    return jax.jit(f)


def bench_kernels(cfg, rec, calls):
    say("\n[2] energy+residual+blocks kernel: autodiff (library) vs closed form (5.22)")
    say("    standalone: one jitted call, best of the interleaved calls; in loop: per call of "
        "10 in a fori_loop\n    (as inside run_chunk); shared: gathers + "
        "(3S,6) concatenation + segment_sum without arithmetic (in loop)")
    say(f"{'size':>9} {'err E':>7} {'R':>7} {'B':>7} | {'standalone ad':>13} {'cf':>7} "
        f"{'ratio':>5} {'(med)':>5} | {'in loop ad':>10} {'cf':>7} {'ratio':>5} | "
        f"{'shared':>7} | {'E ad':>6} {'E cf':>6}")
    spec_f = gj.functionals.harmonic()
    K = 10
    for n in cfg["kernel_sizes"]:
        mesh = perturbed_square(n)
        prob, spec = asm.build(mesh, spec_f)
        x = jnp.asarray(mesh.points)
        k_ad = lambda x, p: asm.energy_residual_blocks(x, p, spec)  # noqa: E731
        ad, closed = jax.jit(k_ad), jax.jit(cf.energy_residual_blocks)
        e_ad = jax.jit(lambda x, p: asm.energy(x, p, spec))
        e_cf = jax.jit(cf.energy)
        a, b = block(ad(x, prob)), block(closed(x, prob))
        errs = [rel_err(u, v) for u, v in zip(a, b)]
        lab = size_label(n)
        for name, e in zip("ERB", errs):
            rec.check(f"kernel_{name}_relerr", lab, e, RTOL_KERNEL, e <= RTOL_KERNEL)
        loops = {"autodiff": looped(k_ad, K), "closed_form": looped(cf.energy_residual_blocks, K),
                 "shared": looped(skeleton, K)}
        for f in list(loops.values()) + [e_ad, e_cf]:
            block(f(x, prob))
        ts = interleaved({"autodiff": lambda: block(ad(x, prob)),
                          "closed_form": lambda: block(closed(x, prob)),
                          "energy_autodiff": lambda: block(e_ad(x, prob)),
                          "energy_closed_form": lambda: block(e_cf(x, prob))}, calls)
        tl = interleaved({k: (lambda f=f: block(f(x, prob))) for k, f in loops.items()},
                         max(5, calls // 2))
        best = {k: min(v) for k, v in ts.items()}
        med = {k: float(np.median(v)) for k, v in ts.items()}
        loop = {k: min(v) / K for k, v in tl.items()}
        ratio = best["autodiff"] / best["closed_form"]
        ratio_med = med["autodiff"] / med["closed_form"]
        ratio_loop = loop["autodiff"] / loop["closed_form"]
        for k in ts:
            rec.add(f"kernel/{k}", lab, "ms", best[k] * 1e3, "ms")
            rec.add(f"kernel/{k}", lab, "ms_median", med[k] * 1e3, "ms")
        for k in loop:
            rec.add(f"kernel/{k}", lab, "ms_in_loop", loop[k] * 1e3, "ms")
        add_ratio(rec, "autodiff_over_closed_form", lab, "standalone_best", ratio,
                  better="lower", target=1.3)
        add_ratio(rec, "autodiff_over_closed_form", lab, "standalone_median", ratio_med,
                  better="lower")
        add_ratio(rec, "autodiff_over_closed_form", lab, "in_loop_best", ratio_loop,
                  better="lower", target=1.3)
        say(f"{lab:>9} {errs[0]:>7.0e} {errs[1]:>7.0e} {errs[2]:>7.0e} | "
            f"{best['autodiff'] * 1e3:>13.3f} {best['closed_form'] * 1e3:>7.3f} "
            f"{ratio:>5.2f} {ratio_med:>5.2f} | {loop['autodiff'] * 1e3:>10.3f} "
            f"{loop['closed_form'] * 1e3:>7.3f} {ratio_loop:>5.2f} | "
            f"{loop['shared'] * 1e3:>7.3f} | "
            f"{best['energy_autodiff'] * 1e3:>6.3f} {best['energy_closed_form'] * 1e3:>6.3f}")


def bench_numpy(cfg, rec, repeat):
    n, C = cfg["numpy_size"], min(cfg["numpy_iters"], DEFAULT_CHUNK)
    say(f"\n[3] NumPy vs gridjax: the same iteration from the same start, {size_label(n)}, "
        f"{C} iterations (one chunk: 1 tau-cap setup + {C} iterations)")
    mesh = perturbed_square(n, seed=1)
    prob, spec = asm.build(mesh, gj.functionals.harmonic())
    p = nbj.NumpyProblem(prob)
    run = make_chunk(prob, spec)
    x0 = jnp.asarray(mesh.points)
    lab = size_label(n)
    cap = "tau_cap" in COLUMNS
    # the same kernel values ...
    Eg, Rg, Bg = asm.assemble(mesh, gj.functionals.harmonic())
    En, Rn, Bn = nbj.energy_residual_blocks(mesh.points, p)
    for name, u, v in (("E", Eg, En), ("R", Rg, Rn), ("B", Bg, Bn)):
        e = rel_err(u, v)
        rec.check(f"numpy_kernel_{name}_relerr", lab, e, RTOL_KERNEL, e <= RTOL_KERNEL)
    # ... and the same iterates
    out = block(run(x0, C))
    it = int(out[3])
    xn, _, hist = nbj.iterate(mesh.points, p, C, cap=cap)
    dx = float(np.max(np.abs(np.asarray(out[0]) - xn)))
    rec.check("numpy_iterate_maxabs", f"{lab}/{it}it", dx, ATOL_ITERATE,
              dx <= ATOL_ITERATE and len(hist) == it)
    taus_g = history_column(out[6], "tau", it)
    taus_n = np.array([h["tau"] for h in hist])
    dtau = float(np.max(np.abs(taus_g - taus_n)))
    rec.check("numpy_tau_sequence_maxabs", lab, dtau, ATOL_TAU, dtau <= ATOL_TAU)
    ts = interleaved({"gridjax": lambda: block(run(x0, C)),
                      "numpy": lambda: nbj.iterate(mesh.points, p, C, cap=cap),
                      "gridjax_setup": lambda: block(run(x0, 0)),
                      "numpy_setup": (lambda: nbj.tau_cap(mesh.points, p)) if cap
                      else (lambda: None)}, repeat)
    best = {k: min(v) for k, v in ts.items()}
    med = {k: float(np.median(v)) for k, v in ts.items()}
    per = {k: best[k] / it for k in ("gridjax", "numpy")}
    per_med = {k: med[k] / it for k in ("gridjax", "numpy")}
    marg = {k: (best[k] - best[k + "_setup"]) / it for k in ("gridjax", "numpy")}
    ratio = per["numpy"] / per["gridjax"]
    for k in ("gridjax", "numpy"):
        rec.add(f"numpy_vs_gridjax/{k}", lab, "ms_per_iteration", per[k] * 1e3, "ms")
        rec.add(f"numpy_vs_gridjax/{k}", lab, "ms_per_iteration_median", per_med[k] * 1e3, "ms")
        rec.add(f"numpy_vs_gridjax/{k}", lab, "ms_per_iteration_without_setup",
                marg[k] * 1e3, "ms")
        rec.add(f"numpy_vs_gridjax/{k}", lab, "chunk_setup_ms", best[k + "_setup"] * 1e3, "ms")
    add_ratio(rec, "numpy_over_gridjax", lab, "best", ratio, better="higher", target=3)
    add_ratio(rec, "numpy_over_gridjax", lab, "median", per_med["numpy"] / per_med["gridjax"],
              better="higher")
    add_ratio(rec, "numpy_over_gridjax", lab, "no_setup", marg["numpy"] / marg["gridjax"],
              better="higher")
    trials = np.mean([h["trials"] for h in hist])
    say(f"iterates agree: max |x_numpy - x_gridjax| = {dx:.1e} after {it} iterations "
        f"(tau sequences differ by {dtau:.1e}; {trials:.2f} trials/iteration"
        + (f", tau_cap {hist[0]['tau_cap']:.3f})" if cap else ")"))
    say(f"{'':>10} {'ms/it':>8} {'median':>8} {'w/o setup':>9} {'setup ms':>9}")
    for k in ("gridjax", "numpy"):
        say(f"{k:>10} {per[k] * 1e3:>8.2f} {per_med[k] * 1e3:>8.2f} {marg[k] * 1e3:>9.2f} "
            f"{best[k + '_setup'] * 1e3:>9.2f}")
    say(f"gridjax is {ratio:.2f}x faster than NumPy (median {per_med['numpy'] / per_med['gridjax']:.2f}x, "
        f"without the setup {marg['numpy'] / marg['gridjax']:.2f}x)")


def bench_converge(cfg, rec, tol=1e-8):
    say(f"\n[4] iterations and time to converge (tol={tol:g}, max_iter={cfg['conv_max_iter']})")
    say(f"{'domain':>12} {'size':>8} {'solver':>9} {'conv':>5} {'iters':>6} {'seconds':>8} "
        f"{'ms/it':>7} {'compile s':>9}  message")
    for name in cfg["conv_domains"]:
        for n in cfg["conv_sizes"]:
            mesh = gj.domains.structured(name, (n, n))
            folded = gj.count_folded(mesh, active_only=True)
            if folded == 0:
                solve = lambda m, k: gj.optimize(m, tol=tol, max_iter=k)  # noqa: E731
                solver = "optimize"
            else:
                solve = lambda m, k: gj.untangle(  # noqa: E731
                    m, tol=tol, barrier_iter=k, **({"max_iter": 1} if k == 1 else {}))
                solver = "untangle"
            t0 = time.perf_counter()
            solve(mesh, 1)                     # compiles run_chunk for this shape
            t_compile = time.perf_counter() - t0
            t0 = time.perf_counter()
            res = solve(mesh, cfg["conv_max_iter"])
            sec = time.perf_counter() - t0
            lab = size_label(n)
            case = f"converge/{name}"
            rec.add(case, lab, "iterations", int(res.iterations), "")
            rec.add(case, lab, "converged", bool(res.converged), "")
            rec.add(case, lab, "seconds", sec, "s")
            rec.add(case, lab, "ms_per_iteration", sec / max(res.iterations, 1) * 1e3, "ms")
            rec.add(case, lab, "first_call_s", t_compile, "s")
            rec.add(case, lab, "start_folded", int(folded), "")
            rec.add(case, lab, "final_residual", float(res.history["residual"][-1]), "")
            say(f"{name:>12} {lab:>8} {solver:>9} {str(res.converged):>5} {res.iterations:>6} "
                f"{sec:>8.2f} {sec / max(res.iterations, 1) * 1e3:>7.3f} {t_compile:>9.2f}"
                f"  {res.message}")


# ---------------------------------------------------------------------------
def main(argv=None) -> dict:
    """Runs the benchmark; returns the JSON dict (with ``exit_code``: 0, or 1 when
    ``--compare`` found a regression)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_common_args(ap, default_json=DEFAULT_JSON)
    ap.add_argument("--tiny", action="store_true", help=argparse.SUPPRESS)  # smoke test
    ap.add_argument("--repeat", type=int, default=None,
                    help="timed repetitions per measurement (default 5, quick 3); "
                    "kernel calls are 6x this")
    ap.add_argument("--only", default="1234", help="which cases to run, e.g. 12 (default all)")
    args = ap.parse_args(argv)
    mode = "tiny" if args.tiny else "quick" if args.quick else "full"
    cfg = MODES[mode]
    repeat = args.repeat or cfg["repeat"]
    calls = cfg["kernel_calls"] if args.repeat is None else max(2, 6 * args.repeat)

    info = machine_info()
    print_machine(info, f"gridjax block-Jacobi benchmark, mode={mode}, repeat={repeat}")

    rec = Recorder("block_jacobi", mode)
    if "1" in args.only:
        bench_iteration(cfg, rec, repeat)
    if "2" in args.only:
        bench_kernels(cfg, rec, calls)
    if "3" in args.only:
        bench_numpy(cfg, rec, repeat)
    if "4" in args.only:
        bench_converge(cfg, rec)

    out, code = finish(rec, args, info, argv, repeat=repeat)
    out["exit_code"] = code
    return out


if __name__ == "__main__":
    sys.exit(main()["exit_code"])
