#!/usr/bin/env python
"""Time to converge of every gridjax solver against block-Jacobi (harmonic functional).

For each domain and size, every solver in ``gj.solvers.names()`` starts from the
same grid (the TFI grid of ``gj.domains.structured``, or its unfolded
``gj.untangle(mesh, optimize=False).mesh`` if that folds) and runs
``gj.optimize(mesh, solver=..., tol=1e-8)`` until the scale-free residual
max_n |B_n^-1 R_n| / h is below 1e-8.  Reported: iterations, seconds (wall
time of the ``gj.optimize`` call after a first call that compiles: the compile
is reported separately), ms per iteration, and the ratio
block_jacobi_seconds / solver_seconds (> 1: faster than block-Jacobi).
Newton-Krylov and block-Jacobi are also taken to 1e-10 (time to 1e-8 plus a
continuation run from the 1e-8 grid with tol = 1e-10; Newton carries no state
between iterations, block-Jacobi only its step size, so this equals one run to
within an iteration).

Checks (recorded; the script exits 2 if one fails, after writing its JSON):
every history has min_jacobian > 0 (the barrier holds), and every converged
solver reaches the same grid: max node distance to the 1e-10 Newton grid
< 1e-7 x the domain's bounding-box diagonal.

Budgets.  After the compile call, one timed chunk estimates a solver's time
per iteration and sets ``max_iter`` = budget / (time per iteration).
Newton-Krylov is never capped.  Block-Jacobi gets ``--bj-budget`` seconds at
the smallest size (enough to converge at 129^2) and ``--bj-budget-large`` above
(257^2 needs ~10^5 iterations, about an hour here): a capped block-Jacobi run is
*extrapolated*, clearly labelled ('~'): (a) the log residual is fitted linearly
against the iteration over the last half of the run and continued to the
tolerance; (b) the iteration counts converged at two smaller sizes on the same
domain (``bj_extra_sizes``, run first) give it(n) ~ n^e.  The smaller estimate
is used (favouring block-Jacobi: the Newton speed-up is then a lower bound);
time = estimated iterations x the measured time per iteration at that size.
Both methods are checked on every measured block-Jacobi run (what they would
have predicted, over the actual count).  Every other solver gets ``--budget``
seconds; if it does not converge in it, it is reported as such with an upper
bound on block-Jacobi / solver (its residual, computed once per chunk of 100,
is too erratic to extrapolate), and skipped at larger sizes of that domain.
``bfgs`` refuses > 10,000 movable nodes and is reported as skipped.

Exit status: 0; 1 when ``--compare`` finds a regressed ratio; 2 when a check
failed.

Usage::

    python benchmarks/bench_solvers.py                 # 129^2, 257^2 (~15 min, 2 cores)
    python benchmarks/bench_solvers.py --quick         # 33^2, 65^2 (a few minutes)
    python benchmarks/bench_solvers.py --quick --json now.json --compare base.json

Gated ratios (``--compare``): ``bj_over/<domain>/<size>/<solver>/tol1e-8``
(and ``newton/tol1e-10``), better = higher.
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
from gridjax.errors import GridError  # noqa: E402

from benchmarks.common import (Recorder, add_common_args, finish, machine_info,  # noqa: E402
                               print_machine, say, size_label)

DEFAULT_JSON = ROOT / "benchmarks" / "results" / "solvers.json"
TOL, TOL_TIGHT = 1e-8, 1e-10
SAME_GRID = 1e-7              # max node distance / bounding-box diagonal
NEWTON_TARGET = 10.0          # issue goal: Newton-Krylov >= 10x faster than block-Jacobi
BFGS_MAX_MOVABLE = 10_000
#: iterations per jitted chunk of each driver (the probe runs one chunk)
PROBE = {"block_jacobi": 64, "newton": 10}
PROBE_DEFAULT = 100

MODES = {
    "full": dict(domains=("horseshoe", "quarter_annulus"), sizes=(129, 257),
                 bj_extra_sizes=(33, 65), budget=15.0, bj_budget=300.0, bj_budget_large=45.0,
                 bj_tight_budget=30.0, newton_max_iter=300),
    "quick": dict(domains=("horseshoe", "quarter_annulus"), sizes=(33, 65),
                  bj_extra_sizes=(), budget=8.0, bj_budget=60.0, bj_budget_large=60.0,
                  bj_tight_budget=30.0, newton_max_iter=300),
    # smoke test only
    "tiny": dict(domains=("horseshoe",), sizes=(9, 13), bj_extra_sizes=(), budget=3.0,
                 bj_budget=10.0, bj_budget_large=10.0, bj_tight_budget=5.0,
                 newton_max_iter=100),
}


def start_mesh(name, n):
    mesh = gj.domains.structured(name, (n, n))
    if gj.is_unfolded(mesh, active_only=True):
        return mesh, False
    return gj.untangle(mesh, optimize=False).mesh, True


def bbox_diagonal(mesh) -> float:
    p = np.asarray(mesh.points)
    return float(np.linalg.norm(p.max(0) - p.min(0)))


def residuals(hist):
    """(iteration index, residual) of the rows that have one (the optimistix and
    jaxopt drivers compute it only at the start of each chunk)."""
    r = np.asarray(hist.get("residual", []), float)
    i = np.flatnonzero(np.isfinite(r) & (r > 0))
    return i, r[i]


def tail_extrapolation(hist, iterations, tol):
    """Iterations to reach ``tol`` continuing the linear-convergence fit of
    log(residual) against the iteration over the last half of the run; None
    when the residual does not decrease there."""
    i, r = residuals(hist)
    if len(i) < 2:
        return None
    keep = i >= i[-1] / 2
    if keep.sum() < 2:
        keep = slice(None)
    slope, icpt = np.polyfit(i[keep], np.log(r[keep]), 1)
    if not slope < 0:
        return None
    now = slope * i[-1] + icpt          # fitted log residual at the last row
    if now <= math.log(tol):
        return float(iterations)
    return float(iterations + (math.log(tol) - now) / slope)


def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


class Case:
    """All runs on one (domain, size)."""

    def __init__(self, domain, n, cfg, rec, state):
        self.domain, self.n, self.cfg, self.rec, self.state = domain, n, cfg, rec, state
        self.mesh, self.untangled = start_mesh(domain, n)
        self.lab = size_label(n)
        self.case = f"solvers/{domain}"
        self.size = bbox_diagonal(self.mesh)
        self.movable = int(self.mesh.movable.sum())
        self.rows = {}

    def run(self, solver, tol, budget=None, max_iter=None, mesh=None, warm=False):
        """Compile call (unless ``warm``), probe chunk (with a budget), then the
        timed run (capped by the budget).  Returns a dict describing the run."""
        mesh = self.mesh if mesh is None else mesh
        row = {"solver": solver, "tol": tol}
        if not warm:
            _, t_first = timed(lambda: gj.optimize(mesh, solver=solver, tol=tol, max_iter=1))
            row["first_call_s"] = t_first
        if max_iter is None:
            k = PROBE.get(solver, PROBE_DEFAULT)
            probe, t_probe = timed(lambda: gj.optimize(mesh, solver=solver, tol=tol,
                                                       max_iter=k))
            per_it = t_probe / max(probe.iterations, 1)
            row["probe_ms_per_iteration"] = per_it * 1e3
            max_iter = max(k, int(budget / per_it) // k * k)
        row["max_iter"] = max_iter
        res, sec = timed(lambda: gj.optimize(mesh, solver=solver, tol=tol, max_iter=max_iter))
        row.update(result=res, converged=bool(res.converged), iterations=int(res.iterations),
                   seconds=sec, solver_seconds=float(res.seconds), message=res.message,
                   ms_per_iteration=sec / max(res.iterations, 1) * 1e3)
        minJ = np.asarray(res.history.get("min_jacobian", []), float)
        row["min_jacobian_history"] = float(np.nanmin(minJ)) if minJ.size else float("nan")
        row["status"] = "measured" if res.converged else "capped"
        return row

    def extrapolate(self, row, tol, before=None):
        """Estimated total iterations and seconds to ``tol`` of a capped block-Jacobi
        run (its residual decreases steadily; the other solvers' residuals,
        recorded once per chunk, are too erratic to extrapolate and are not).
        ``before``: the converged 1e-8 run that ``row`` continues (its iterations
        and seconds are added)."""
        res = row["result"]
        it0 = before["iterations"] if before else 0
        s0 = before["seconds"] if before else 0.0
        per_it = row["seconds"] / max(res.iterations, 1)
        it_tail = tail_extrapolation(res.history, res.iterations, tol)
        it_tail = None if it_tail is None else it0 + it_tail
        est = {"extrap_tail_iterations": it_tail}
        cands = [it_tail] if it_tail is not None else []
        sc = scaling_estimate(self.state, self.domain, tol, self.n)
        if sc is not None:
            est["extrap_scaling_iterations"], est["extrap_scaling_exponent"] = sc
            cands.append(sc[0])
        if not cands:
            est.update(iterations=None, seconds=None)
            return est
        it = max(min(cands), it0 + res.iterations)
        est.update(iterations=it, seconds=s0 + per_it * (it - it0))
        return est


def scaling_estimate(state, domain, tol, n):
    """Block-Jacobi iterations at n^2 from the two largest smaller sizes measured
    on the same domain: it(n) = it(b) ((n-1)/(b-1))^e with e from it(b)/it(a).
    Returns (iterations, e) or None."""
    hist = state["bj_iterations"].get((domain, tol), {})
    smaller = sorted(m for m in hist if m < n)
    if len(smaller) < 2:
        return None
    a, b = smaller[-2], smaller[-1]
    expo = math.log(hist[b] / hist[a]) / math.log((b - 1) / (a - 1))
    return hist[b] * ((n - 1) / (b - 1)) ** expo, expo


def validate_extrapolation(rec, c, state, row, tol, key):
    """On a measured block-Jacobi run: what the two extrapolations would have
    predicted (from its first quarter; from the smaller sizes), over the truth."""
    it = row["iterations"]
    k = it // 4
    if k < 8:
        return
    h = {"residual": np.asarray(row["result"].history["residual"])[:k]}
    tail = tail_extrapolation(h, k, tol)
    msg = []
    if tail is not None:
        rec.add(f"{c.case}/{key}", c.lab, "extrap_check_tail_first_quarter_over_actual",
                tail / it, "")
        msg.append(f"residual tail of the first quarter predicts {tail / it:.2f}x")
    sc = scaling_estimate(state, c.domain, tol, c.n)
    if sc is not None:
        rec.add(f"{c.case}/{key}", c.lab, "extrap_check_scaling_over_actual", sc[0] / it, "")
        msg.append(f"iteration growth of the smaller sizes predicts {sc[0] / it:.2f}x")
    if msg:
        say(f"    extrapolation check on the measured {key} ({it} iterations): "
            + "; ".join(msg) + " the actual count")


def record_row(rec, c, key, row):
    case, lab = f"{c.case}/{key}", c.lab
    for m, u in (("iterations", ""), ("seconds", "s"), ("ms_per_iteration", "ms"),
                 ("first_call_s", "s"), ("converged", ""), ("min_jacobian_history", ""),
                 ("max_iter", ""), ("dist_over_size", "")):
        if m in row:
            rec.add(case, lab, m, row[m], u)
    rec.add(case, lab, "status", row["status"], "")
    if row.get("estimate"):
        for m, v in row["estimate"].items():
            rec.add(case, lab, f"estimated_{m}", v, "s" if m == "seconds" else "")


def effective(row):
    """(iterations, seconds, label) to use for the ratio."""
    if row["status"] == "measured":
        return row["iterations"], row["seconds"], "measured"
    est = row.get("estimate") or {}
    if est.get("seconds") is None:
        return None, None, row["status"]
    return est["iterations"], est["seconds"], "extrapolated"


def bench_case(c: Case, cfg, rec, state, full_sizes):
    large = c.n > min(full_sizes)
    bj_budget = cfg["bj_budget_large"] if large else cfg["bj_budget"]
    say(f"\n{c.domain} {c.lab}: {c.mesh.n_nodes} nodes, {c.movable} movable, "
        f"bounding-box diagonal {c.size:.3g}"
        + (" (TFI start folds: unfolded by gj.untangle(optimize=False))" if c.untangled else ""))
    rows = {}

    # block-Jacobi: the baseline, to 1e-8 and (continuation) 1e-10
    bj = c.run("block_jacobi", TOL, budget=bj_budget)
    rows["block_jacobi"] = bj
    if bj["status"] == "measured":
        validate_extrapolation(rec, c, state, bj, TOL, "block_jacobi")
        state["bj_iterations"].setdefault((c.domain, TOL), {})[c.n] = bj["iterations"]
        cont = c.run("block_jacobi", TOL_TIGHT, budget=cfg["bj_tight_budget"],
                     mesh=bj["result"].mesh, warm=True)
        tight = dict(cont, seconds=bj["seconds"] + cont["seconds"],
                     first_call_s=bj["first_call_s"],
                     iterations=bj["iterations"] + cont["iterations"])
        tight["ms_per_iteration"] = tight["seconds"] / max(tight["iterations"], 1) * 1e3
        if cont["status"] == "measured":
            state["bj_iterations"].setdefault((c.domain, TOL_TIGHT), {})[c.n] = tight["iterations"]
        else:
            tight["estimate"] = c.extrapolate(cont, TOL_TIGHT, before=bj)
        tight["min_jacobian_history"] = min(bj["min_jacobian_history"],
                                            cont["min_jacobian_history"])
    else:
        bj["estimate"] = c.extrapolate(bj, TOL)
        tight = dict(bj, tol=TOL_TIGHT)
        tight["estimate"] = c.extrapolate(bj, TOL_TIGHT)
        tight["status"] = "capped"
    rows["block_jacobi@1e-10"] = tight

    # Newton-Krylov: to 1e-8, then continued to 1e-10 (the reference grid)
    nt = c.run("newton", TOL, max_iter=cfg["newton_max_iter"])
    rows["newton"] = nt
    cont = c.run("newton", TOL_TIGHT, max_iter=cfg["newton_max_iter"], mesh=nt["result"].mesh,
                 warm=True)
    nt2 = dict(cont, seconds=nt["seconds"] + cont["seconds"], first_call_s=nt["first_call_s"],
               iterations=nt["iterations"] + cont["iterations"],
               converged=nt["converged"] and cont["converged"],
               min_jacobian_history=min(nt["min_jacobian_history"],
                                        cont["min_jacobian_history"]))
    nt2["ms_per_iteration"] = nt2["seconds"] / max(nt2["iterations"], 1) * 1e3
    nt2["status"] = "measured" if nt2["converged"] else "capped"
    rows["newton@1e-10"] = nt2
    ref = cont["result"].mesh if cont["converged"] else None

    # every other solver
    for s in gj.solvers.names():
        if s in ("block_jacobi", "newton"):
            continue
        if s == "bfgs" and c.movable > BFGS_MAX_MOVABLE:
            rows[s] = {"solver": s, "status": "skipped",
                       "message": f"dense BFGS refuses > {BFGS_MAX_MOVABLE} movable nodes"}
            continue
        if (c.domain, s) in state["missed"]:
            rows[s] = {"solver": s, "status": "skipped",
                       "message": f"missed its budget at {state['missed'][(c.domain, s)]}"}
            continue
        try:
            r = c.run(s, TOL, budget=cfg["budget"])
        except GridError as e:   # pragma: no cover - a size limit we did not know about
            rows[s] = {"solver": s, "status": "skipped", "message": str(e)}
            continue
        if r["status"] != "measured":
            state["missed"][(c.domain, s)] = c.lab
        rows[s] = r

    # checks: barrier along every history, same grid as the tightest Newton solution
    for key, r in rows.items():
        if r["status"] == "skipped":
            continue
        mj = r["min_jacobian_history"]
        rec.check("min_jacobian_history_positive", f"{c.domain}/{c.lab}/{key}", mj, 0.0,
                  bool(mj > 0), fatal=False)
        if ref is not None and r.get("converged") and "result" in r and "@" not in key:
            d = float(np.max(np.linalg.norm(np.asarray(r["result"].mesh.points)
                                            - np.asarray(ref.points), axis=1)))
            r["dist_over_size"] = d / c.size
            rec.check("same_grid_dist_over_size", f"{c.domain}/{c.lab}/{key}", d / c.size,
                      SAME_GRID, d / c.size < SAME_GRID, fatal=False)
    if ref is not None:
        # the tight block-Jacobi grid too (measured runs only)
        bt = rows["block_jacobi@1e-10"]
        if bt["status"] == "measured":
            d = float(np.max(np.linalg.norm(np.asarray(bt["result"].mesh.points)
                                            - np.asarray(ref.points), axis=1)))
            bt["dist_over_size"] = d / c.size
            rec.check("same_grid_dist_over_size", f"{c.domain}/{c.lab}/block_jacobi@1e-10",
                      d / c.size, SAME_GRID, d / c.size < SAME_GRID, fatal=False)
    rec.check("newton_reference_converged", f"{c.domain}/{c.lab}", float(ref is not None),
              1.0, ref is not None, fatal=False)

    # table and ratios
    it_bj, t_bj, lab_bj = effective(rows["block_jacobi"])
    it_bj2, t_bj2, lab_bj2 = effective(rows["block_jacobi@1e-10"])
    say(f"{'solver':>19} {'status':>12} {'iters':>8} {'seconds':>9} {'ms/it':>8} "
        f"{'compile s':>9} {'min J hist':>10} {'dist/size':>9} {'bj/solver':>9}")
    for key, r in rows.items():
        record_row(rec, c, key, r)
        if r["status"] == "skipped":
            say(f"{key:>19} {'skipped':>12}  {r['message']}")
            continue
        it, sec, how = effective(r)
        base = t_bj2 if key.endswith("@1e-10") else t_bj
        ratio = base / sec if (base is not None and sec) else None
        tol_lab = "tol1e-10" if key.endswith("@1e-10") else "tol1e-8"
        solver = key.split("@")[0]
        if solver != "block_jacobi" and ratio is not None:
            how_bj = lab_bj2 if key.endswith("@1e-10") else lab_bj
            extrap = how != "measured" or how_bj != "measured"
            rec.ratio(f"bj_over/{c.domain}/{c.lab}/{solver}/{tol_lab}", ratio, better="higher",
                      target=NEWTON_TARGET if solver == "newton" else None,
                      extrapolated=extrap, solver_status=how, block_jacobi_status=how_bj)
        shown_it = f"{it:.0f}" if it is not None else f">{r['iterations']}"
        shown_s = f"{sec:.2f}" if sec is not None else f">{r['seconds']:.1f}"
        if how == "extrapolated":
            shown_it, shown_s = "~" + shown_it, "~" + shown_s
        say(f"{key:>19} {how:>12} {shown_it:>8} {shown_s:>9} "
            f"{r['ms_per_iteration']:>8.3f} {r['first_call_s']:>9.2f} "
            f"{r['min_jacobian_history']:>10.3g} "
            f"{r.get('dist_over_size', float('nan')):>9.1e} "
            f"{(f'{ratio:.2f}x' if ratio is not None and solver != 'block_jacobi' else ''):>9}")
        if how == "capped":
            last = residuals(r["result"].history)[1]
            say(f"{'':>19} not converged within its budget: {r['iterations']} iterations in "
                f"{r['seconds']:.1f} s, residual {last[-1] if len(last) else float('nan'):.2e}"
                + (f"; so block-Jacobi / {solver} < {base / r['seconds']:.2f}x"
                   if base is not None and solver != "block_jacobi" else ""))
            if base is not None and solver != "block_jacobi":
                rec.add(f"{c.case}/{key}", c.lab, "bj_over_solver_upper_bound",
                        base / r["seconds"], "x")
        elif how != "measured":
            e = r.get("estimate") or {}
            say(f"{'':>19} ran {r['iterations']} iterations in {r['seconds']:.1f} s "
                f"(capped: max_iter={r['max_iter']} in its last run), last residual "
                f"{residuals(r['result'].history)[1][-1]:.2e}; estimate from the residual tail: "
                f"{_fmt_it(e.get('extrap_tail_iterations'))} iterations"
                + (f", from the iteration growth of smaller sizes (~N^"
                   f"{e['extrap_scaling_exponent'] / 2:.2f}): "
                   f"{_fmt_it(e['extrap_scaling_iterations'])}"
                   if "extrap_scaling_iterations" in e else ""))
    if it_bj and rows["newton"]["status"] == "measured":
        rec.add(f"{c.case}/newton", c.lab, "bj_iterations_over_newton_iterations",
                it_bj / rows["newton"]["iterations"], "")
    return rows


def _fmt_it(v):
    return "-" if v is None else f"{v:,.0f}"


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    add_common_args(ap, default_json=DEFAULT_JSON)
    ap.add_argument("--tiny", action="store_true", help=argparse.SUPPRESS)  # smoke test
    ap.add_argument("--domains", nargs="+", default=None)
    ap.add_argument("--sizes", nargs="+", type=int, default=None)
    ap.add_argument("--budget", type=float, default=None,
                    help="seconds per run of a solver other than block-Jacobi and Newton; "
                    "a run that does not converge in it is reported as such (default 15, "
                    "quick 8; Newton is never capped)")
    ap.add_argument("--bj-budget", type=float, default=None,
                    help="seconds for block-Jacobi at the smallest size (default 300, quick 60); "
                    "larger sizes get --bj-budget-large (default 45); a capped run is "
                    "extrapolated")
    ap.add_argument("--bj-budget-large", type=float, default=None)
    ap.add_argument("--bj-tight-budget", type=float, default=None,
                    help="seconds for the block-Jacobi continuation from 1e-8 to 1e-10 "
                    "(default 30, quick 30)")
    args = ap.parse_args(argv)
    mode = "tiny" if args.tiny else "quick" if args.quick else "full"
    cfg = dict(MODES[mode])
    for k in ("domains", "sizes", "budget", "bj_budget", "bj_budget_large", "bj_tight_budget"):
        if getattr(args, k) is not None:
            cfg[k] = tuple(getattr(args, k)) if k in ("domains", "sizes") else getattr(args, k)

    info = machine_info()
    print_machine(info, f"gridjax solver benchmark, mode={mode}: time to a scale-free residual "
                  f"< {TOL:g} (and {TOL_TIGHT:g}), solvers {gj.solvers.names()}")
    say(f"budgets: block-Jacobi {cfg['bj_budget']:g} s at {size_label(min(cfg['sizes']))}, "
        f"{cfg['bj_budget_large']:g} s above; other solvers {cfg['budget']:g} s; Newton uncapped "
        f"(max_iter {cfg['newton_max_iter']}); seconds = wall time of gj.optimize after a "
        "compiling call; '~' = extrapolated")
    rec = Recorder("solvers", mode)
    state = {"bj_iterations": {}, "missed": {}}
    for domain in cfg["domains"]:
        # block-Jacobi alone at smaller sizes: iteration growth for extrapolation
        for n in cfg["bj_extra_sizes"]:
            c = Case(domain, n, cfg, rec, state)
            r = c.run("block_jacobi", TOL, budget=cfg["bj_budget"])
            if r["status"] == "measured":
                state["bj_iterations"].setdefault((domain, TOL), {})[n] = r["iterations"]
                cont = c.run("block_jacobi", TOL_TIGHT, budget=cfg["bj_tight_budget"],
                             mesh=r["result"].mesh, warm=True)
                if cont["status"] == "measured":
                    state["bj_iterations"].setdefault((domain, TOL_TIGHT), {})[n] = (
                        r["iterations"] + cont["iterations"])
            record_row(rec, c, "block_jacobi", r)
            say(f"\n{domain} {c.lab}: block-Jacobi alone (for the iteration growth): "
                f"{r['status']}, {r['iterations']} iterations, {r['seconds']:.1f} s")
        for n in cfg["sizes"]:
            bench_case(Case(domain, n, cfg, rec, state), cfg, rec, state, cfg["sizes"])

    out, code = finish(rec, args, info, argv, config={k: v for k, v in cfg.items()})
    out["exit_code"] = code
    return out


if __name__ == "__main__":
    sys.exit(main()["exit_code"])
