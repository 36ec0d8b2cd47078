"""Shared machinery of the gridjax benchmarks: machine info, a ``Recorder`` of
records / ratios / checks that prints tables and writes JSON, and ``compare``,
the regression gate on ratios.

Only *ratios* are gated -- quantities measured against each other in the same
run (solver A's time over solver B's, autodiff over closed form, a fitted
exponent, bytes per node) -- never absolute times, so that a CI job can gate on
a noisy or unknown machine::

    python benchmarks/bench_solvers.py --quick --json now.json --compare base.json
    python benchmarks/compare.py now.json base.json --threshold 0.2   # the same check

JSON layout (every script)::

    {"benchmark", "mode", "command", "seconds", "machine": {...},
     "records": [{case, size, metric, value, unit}],
     "ratios":  [{name, value, better: "higher"|"lower", target?, meets_target?, ...}],
     "checks":  [{check, size, value, tol, ok}]}

This module imports neither jax nor gridjax at top level, so ``compare`` runs
anywhere; the jax-based helpers import them when called.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
DEFAULT_THRESHOLD = 0.2
BETTER = ("higher", "lower")


def say(*a):
    print(*a, flush=True)


def size_label(n) -> str:
    return f"{n}x{n}"


# ---------------------------------------------------------------------------
# machine
# ---------------------------------------------------------------------------
def loadavg():
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:  # pragma: no cover - not available
        return None


def machine_info() -> dict:
    """jax/jaxlib/numpy versions, backend, devices, CPU count/affinity/model,
    load average (at the call) and XLA_FLAGS."""
    import jax
    import numpy as np
    try:
        import gridjax as gj
        gj_version = getattr(gj, "__version__", "?")
    except ImportError:  # pragma: no cover
        gj_version = None
    try:
        import jaxlib
        jaxlib_version = getattr(jaxlib, "__version__", "?")
    except ImportError:  # pragma: no cover
        jaxlib_version = "?"
    info = {
        "python": platform.python_version(),
        "platform": platform.platform(),
        "jax": jax.__version__,
        "jaxlib": jaxlib_version,
        "numpy": np.__version__,
        "gridjax": gj_version,
        "backend": jax.default_backend(),
        "devices": [str(d) for d in jax.devices()],
        "device_kind": jax.devices()[0].device_kind,
        "x64": bool(jax.config.jax_enable_x64),
        "cpu_count": os.cpu_count(),
        "XLA_FLAGS": os.environ.get("XLA_FLAGS", ""),
    }
    try:
        info["cpu_affinity"] = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        pass
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    info["cpu_model"] = line.split(":", 1)[1].strip()
                    break
    except OSError:  # pragma: no cover
        pass
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemTotal"):
                    info["mem_total_bytes"] = int(line.split()[1]) * 1024
                    break
    except OSError:  # pragma: no cover
        pass
    info["loadavg_start"] = loadavg()
    return info


def print_machine(info: dict, title: str = ""):
    if title:
        say(title)
    say(f"jax {info['jax']} (jaxlib {info['jaxlib']}), numpy {info['numpy']}, "
        f"python {info['python']}, backend {info['backend']}, devices {info['devices']}, "
        f"x64={info['x64']}")
    say(f"cpu: {info.get('cpu_model', '?')}, cpu_count={info['cpu_count']}, "
        f"affinity={info.get('cpu_affinity', '?')}, load average {info.get('loadavg_start')}")


def _status_bytes(field: str) -> int | None:
    """A size field of /proc/self/status (Linux; "VmHWM", "VmRSS") in bytes, else None."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith(field + ":"):
                    return int(line.split()[1]) * 1024
    except OSError:  # pragma: no cover
        pass
    return None


def current_rss_bytes() -> int | None:
    """Resident set size of this process now (VmRSS, Linux), else None."""
    return _status_bytes("VmRSS")


def peak_rss_bytes() -> int:
    """Peak resident set size of this process (VmHWM, else ru_maxrss)."""
    peak = _status_bytes("VmHWM")
    if peak is not None:
        return peak
    import resource
    r = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return int(r if sys.platform == "darwin" else r * 1024)


# ---------------------------------------------------------------------------
# JSON-safe values
# ---------------------------------------------------------------------------
def clean(v):
    """Plain Python values for JSON: numpy scalars/arrays converted, non-finite
    floats written as null (strict JSON)."""
    if isinstance(v, dict):
        return {str(k): clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [clean(x) for x in v]
    if hasattr(v, "tolist") and not isinstance(v, (str, bytes)):   # numpy scalar / array
        return clean(v.tolist())
    if isinstance(v, bool) or v is None or isinstance(v, (int, str)):
        return v
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    try:
        f = float(v)
    except (TypeError, ValueError):
        return str(v)
    return f if math.isfinite(f) else None


# ---------------------------------------------------------------------------
# recorder
# ---------------------------------------------------------------------------
class CheckFailed(AssertionError):
    pass


class Recorder:
    """Collects ``records`` (any measurement), ``ratios`` (the gated quantities,
    each with the direction that is better) and ``checks`` (correctness)."""

    def __init__(self, benchmark: str = "", mode: str = ""):
        self.benchmark, self.mode = benchmark, mode
        self.records, self.ratios, self.checks = [], [], []
        self.t0 = time.perf_counter()

    # --- collecting -------------------------------------------------------
    def add(self, case, size, metric, value, unit=""):
        self.records.append({"case": case, "size": size, "metric": metric,
                             "value": clean(value), "unit": unit})

    def ratio(self, name, value, *, better="higher", target=None, **extra):
        """A ratio of two quantities measured in this run.  ``better``: "higher"
        or "lower"; ``target`` (a number) gives ``meets_target``."""
        if better not in BETTER:
            raise ValueError(f"better must be one of {BETTER}, got {better!r}")
        if any(r["name"] == name for r in self.ratios):
            raise ValueError(f"duplicate ratio name {name!r}")
        r = {"name": name, "value": clean(value), "better": better}
        if target is not None:
            r["target"] = float(target)
            v = r["value"]
            r["meets_target"] = (v is not None and
                                 (v >= target if better == "higher" else v <= target))
        r.update({k: clean(x) for k, x in extra.items()})
        self.ratios.append(r)
        return r

    def check(self, name, size, value, tol, ok, *, fatal=True):
        """Record a correctness check; a failed fatal check raises CheckFailed."""
        self.checks.append({"check": name, "size": size, "value": clean(value),
                            "tol": clean(tol), "ok": bool(ok)})
        if not ok and fatal:
            raise CheckFailed(f"{name} at {size}: {value:.3g} > {tol:g}")
        return bool(ok)

    @property
    def failed_checks(self):
        return [c for c in self.checks if not c["ok"]]

    # --- output -------------------------------------------------------------
    def as_dict(self, machine=None, **meta) -> dict:
        out = {"benchmark": self.benchmark, "mode": self.mode}
        out.update(meta)
        out.setdefault("seconds", time.perf_counter() - self.t0)
        out.update({"machine": machine or {}, "records": self.records,
                    "ratios": self.ratios, "checks": self.checks})
        return clean(out)

    def write(self, path, machine=None, **meta) -> dict:
        out = self.as_dict(machine, **meta)
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(out, indent=1, allow_nan=False))
        return out

    def print_records(self, cases=None):
        rows = [r for r in self.records if cases is None or r["case"] in cases]
        if not rows:
            return
        w = [max(len(str(r[k])) for r in rows) for k in ("case", "size", "metric")]
        say(f"{'case':<{w[0]}}  {'size':<{w[1]}}  {'metric':<{w[2]}}  {'value':>12}  unit")
        for r in rows:
            say(f"{r['case']:<{w[0]}}  {r['size']:<{w[1]}}  {r['metric']:<{w[2]}}  "
                f"{fmt(r['value']):>12}  {r['unit']}")

    def print_ratios(self):
        if not self.ratios:
            return
        w = max(len(r["name"]) for r in self.ratios)
        say(f"\nratios: (gated by --compare)\n{'name':<{w}}  {'value':>10}  better  target")
        for r in self.ratios:
            tgt = ""
            if "target" in r:
                op = ">=" if r["better"] == "higher" else "<="
                tgt = f"{op} {r['target']:g}: {'met' if r['meets_target'] else 'NOT met'}"
            say(f"{r['name']:<{w}}  {fmt(r['value']):>10}  {r['better']:<6}  {tgt}")


def fmt(v) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return str(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        a = abs(v)
        if a == 0 or 1e-3 <= a < 1e6:
            return f"{v:.4g}"
        return f"{v:.3e}"
    return str(v)


# ---------------------------------------------------------------------------
# compare
# ---------------------------------------------------------------------------
def _load(obj):
    if isinstance(obj, dict):
        return obj
    return json.loads(Path(obj).read_text())


def compare(current, baseline, threshold: float = DEFAULT_THRESHOLD, *, out=say) -> int:
    """Compare the ratios of ``current`` against ``baseline`` (JSON paths or
    dicts).  A ratio regressed when it moved in its worse direction by more
    than ``threshold`` relative to the baseline value:

        better == "higher":  current < baseline * (1 - threshold)
        better == "lower":   current > baseline * (1 + threshold)

    (relative to |baseline|; with baseline 0, by more than ``threshold`` in
    absolute terms).  A ratio that is null/non-finite now but finite in the
    baseline also counts as a regression.  Ratios present in only one file are
    listed but not gated.  Prints a table; returns 1 on any regression, else 0.
    """
    cur, base = _load(current), _load(baseline)
    cmap = {_ratio_name(r): r for r in cur.get("ratios", [])}
    bmap = {_ratio_name(r): r for r in base.get("ratios", [])}
    names = [n for n in bmap if n in cmap]
    rows, regressed = [], []
    for n in names:
        b, c = bmap[n], cmap[n]
        better = c.get("better", b.get("better"))
        bv, cv = b.get("value"), c.get("value")
        if better not in BETTER:
            rows.append((n, bv, cv, None, str(better), "no direction (not gated)"))
            continue
        if bv is None or not _finite(bv):
            rows.append((n, bv, cv, None, better, "no baseline"))
            continue
        if cv is None or not _finite(cv):
            rows.append((n, bv, cv, None, better, "REGRESSED (no value)"))
            regressed.append(n)
            continue
        bv, cv = float(bv), float(cv)
        change = (cv - bv) / abs(bv) if bv != 0 else cv - bv
        worse = -change if better == "higher" else change
        if worse > threshold:
            status = "REGRESSED"
            regressed.append(n)
        elif worse < -threshold:
            status = "improved"
        else:
            status = "ok"
        rows.append((n, bv, cv, change, better, status))
    only_base = [n for n in bmap if n not in cmap]
    only_cur = [n for n in cmap if n not in bmap]
    w = max([len(r[0]) for r in rows] + [4])
    out(f"\ncompare: {len(names)} ratios against baseline "
        f"({base.get('benchmark', '?')}, mode {base.get('mode', '?')}); "
        f"threshold {threshold:.0%} in the worse direction")
    if rows:
        out(f"{'ratio':<{w}}  {'baseline':>10}  {'current':>10}  {'change':>8}  "
            f"{'better':<6}  status")
        for n, bv, cv, ch, better, status in rows:
            chs = "-" if ch is None else f"{ch:+.1%}"
            out(f"{n:<{w}}  {fmt(bv):>10}  {fmt(cv):>10}  {chs:>8}  {better:<6}  {status}")
    if only_base:
        out(f"not in the current run (not gated): {', '.join(only_base)}")
    if only_cur:
        out(f"new, no baseline (not gated): {', '.join(only_cur)}")
    if not names:
        out("warning: no ratio in common with the baseline (different mode?)")
    if regressed:
        out(f"REGRESSION: {len(regressed)} ratio(s) worse than the baseline by more than "
            f"{threshold:.0%}: {', '.join(regressed)}")
        return 1
    out(f"no regression beyond {threshold:.0%} ({len(names)} ratios compared)")
    return 0


def _ratio_name(r) -> str:
    """A ratio's name (older files: case/size/metric)."""
    if "name" in r:
        return r["name"]
    return "/".join(str(r.get(k, "?")) for k in ("case", "size", "metric"))


def _finite(v) -> bool:
    try:
        return math.isfinite(float(v))
    except (TypeError, ValueError):
        return False


# ---------------------------------------------------------------------------
# command line shared by all scripts
# ---------------------------------------------------------------------------
def add_common_args(ap: argparse.ArgumentParser, default_json=None):
    ap.add_argument("--quick", action="store_true", help="small sizes only")
    ap.add_argument("--json", default=None if default_json is None else str(default_json),
                    help="write the results as JSON to this path"
                    + ("" if default_json is None else " (default: %(default)s)"))
    ap.add_argument("--compare", metavar="BASELINE.json", default=None,
                    help="compare the ratios with a baseline JSON; exit 1 on a regression")
    ap.add_argument("--threshold", type=float, default=DEFAULT_THRESHOLD,
                    help="relative regression threshold for --compare "
                    "(default %(default)s = 20%%)")
    return ap


def finish(rec: Recorder, args, machine: dict, argv=None, **meta) -> tuple[dict, int]:
    """Print the ratios, write JSON (``args.json``), run ``--compare``.
    Returns (the JSON dict, exit code: 0 ok, 1 regression, 2 failed checks)."""
    machine = dict(machine)
    machine["loadavg_end"] = loadavg()
    rec.print_ratios()
    cmd = " ".join([Path(sys.argv[0]).name] + list(sys.argv[1:] if argv is None else argv))
    out = rec.as_dict(machine, command=cmd, **meta)
    code = 0
    failed = rec.failed_checks
    n = len(rec.checks)
    say(f"\nchecks: {n - len(failed)}/{n} passed; total {out['seconds']:.1f} s; "
        f"load average at end {machine['loadavg_end']}")
    for c in failed:
        say(f"  FAILED {c['check']} at {c['size']}: value {fmt(c['value'])}, tol {fmt(c['tol'])}")
    if failed:
        code = 2
    if getattr(args, "json", None):
        rec.write(args.json, machine, command=cmd, seconds=out["seconds"], **meta)
        say(f"wrote {args.json}")
    if getattr(args, "compare", None):
        if compare(out, args.compare, args.threshold):
            code = code or 1
    return out, code


def fit_exponent(N, t) -> float:
    """Least-squares slope of log t against log N."""
    import numpy as np
    p, _ = np.polyfit(np.log(np.asarray(N, float)), np.log(np.asarray(t, float)), 1)
    return float(p)


# ---------------------------------------------------------------------------
# jax helpers shared by the scripts
# ---------------------------------------------------------------------------
PERTURBATION = 0.2       # interior nodes moved uniformly by up to 0.2 h per coordinate


def perturbed_square(n: int, seed: int = 0, amp: float = PERTURBATION):
    """Uniform n x n unit-square grid, interior nodes moved by up to ``amp`` h.

    With amp < 0.25 no corner triangle can fold (its doubled area stays
    >= (1 - 2 amp)^2 h^2 - (2 amp)^2 h^2 > 0), so the barrier iteration starts
    from an unfolded grid and takes non-trivial steps back towards uniform.
    """
    import numpy as np
    import gridjax as gj
    g = np.stack(np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n), indexing="ij"), -1)
    mesh = gj.QuadMesh.structured(g)
    rng = np.random.default_rng(seed)
    p = mesh.points.copy()
    mov = mesh.movable
    p[mov] += rng.uniform(-amp, amp, (int(mov.sum()), 2)) / (n - 1)
    return mesh.with_points(p)


def make_chunk(prob, spec, chunk=None):
    """``run(x, n)``: the library's jitted block-Jacobi chunk (compiled once for
    ``chunk``, default the driver's, as in its driver) doing exactly n <= chunk
    iterations from x with tau = 0.5 (tol = 0: never 'converged').  n = 0 runs
    only the per-chunk set-up (the tau cap)."""
    import jax.numpy as jnp
    from gridjax.solvers.block_jacobi import run_chunk
    from gridjax.solvers.drive import DEFAULT_CHUNK
    chunk = DEFAULT_CHUNK if chunk is None else chunk

    def run(x, n):
        return run_chunk(x, jnp.asarray(0.5), prob, spec, jnp.asarray(n), jnp.asarray(0.0),
                         jnp.asarray(1.0), jnp.asarray(0.0), jnp.asarray(0.5),
                         jnp.asarray(0.0), chunk=chunk)
    return run


def json_worker(cmd, env, timeout, what="worker") -> dict:
    """Run a benchmark's ``--worker`` subprocess (``cmd``, ``env``) in the temp
    folder and return the JSON object of its last stdout line starting with
    "{"; RuntimeError with the tail of its output if it fails."""
    import subprocess
    import tempfile
    p = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout,
                       cwd=tempfile.gettempdir())
    lines = [ln for ln in p.stdout.splitlines() if ln.startswith("{")]
    if p.returncode or not lines:
        raise RuntimeError(f"{what} failed (exit {p.returncode}):\n"
                           + p.stdout[-2000:] + p.stderr[-3000:])
    return json.loads(lines[-1])


def block(out):
    import jax
    return jax.block_until_ready(out)


def interleaved(fns: dict, calls: int) -> dict:
    """Call each zero-argument (blocking) function ``calls`` times, round robin;
    returns name -> list of seconds.  Interleaving makes the comparison fair
    when the machine's load changes during the run."""
    ts = {k: [] for k in fns}
    for _ in range(calls):
        for k, f in fns.items():
            t0 = time.perf_counter()
            f()
            ts[k].append(time.perf_counter() - t0)
    return ts


def ensure_root_on_path():
    if str(ROOT) not in sys.path:
        sys.path.insert(0, str(ROOT))


def mfem_tmop_run(m, dim, metric, ir, lin, newton_iters, rtol, n_nodes):
    """Run MFEM's TMOPNewtonSolver on the PyMFEM mesh ``m`` (linear elements,
    all boundary attributes fixed, ideal shape/unit size target) with the TMOP
    ``metric``, integration rule ``ir`` and linear solver ``lin``:
    (seconds of Mult, points (n_nodes, dim), Newton iterations, converged)."""
    import numpy as np
    import mfem.ser as mfem
    from mfem._ser import tmop, tmop_tools
    fec = mfem.H1_FECollection(1, dim)     # kept referenced: fes points to it
    fes = mfem.FiniteElementSpace(m, fec, dim)
    m.SetNodalFESpace(fes)
    x = mfem.GridFunction(fes)
    m.GetNodes(x)
    target = tmop.TargetConstructor(tmop.TargetConstructor.IDEAL_SHAPE_UNIT_SIZE)
    integ = tmop.TMOP_Integrator(metric, target)
    integ.SetIntegrationRule(ir)
    a = mfem.NonlinearForm(fes)
    a.AddDomainIntegrator(integ)
    ess = mfem.intArray(m.bdr_attributes.Max())
    ess.Assign(1)
    a.SetEssentialBC(ess)
    solver = tmop_tools.TMOPNewtonSolver(ir)
    solver.SetPreconditioner(lin)
    solver.SetMaxIter(newton_iters)
    solver.SetRelTol(rtol)
    solver.SetAbsTol(0.0)
    solver.SetOperator(a)
    solver.SetPrintLevel(-1)
    b = mfem.Vector()
    t0 = time.perf_counter()
    solver.Mult(b, x.GetTrueVector())
    x.SetFromTrueVector()
    t = time.perf_counter() - t0
    arr = np.array(x.GetDataArray(), copy=True)
    if fes.GetOrdering() == mfem.Ordering.byNODES:   # vertex v's dofs: v + k * ndofs
        pts = np.stack([arr[np.arange(n_nodes) + k * fes.GetNDofs()] for k in range(dim)], 1)
    else:
        pts = arr.reshape(-1, dim)
    return t, pts, int(solver.GetNumIterations()), bool(solver.GetConverged())


def disc_with_hole(n_triangles: int, r0: float = 0.3, seed: int = 0):
    """A Delaunay triangle mesh of the annulus r0 <= r <= 1 with about
    ``n_triangles`` near-equilateral triangles: rings of nodes a triangle height
    apart, each with about 2 pi r / h nodes, alternate rings shifted by half a
    spacing; both circles fixed.  Returns a ``gj.TriMesh`` (counter-clockwise)."""
    import numpy as np
    import scipy.spatial as ss
    import gridjax as gj
    h = np.sqrt(4 * np.pi * (1 - r0 ** 2) / (np.sqrt(3) * n_triangles))
    n_rings = max(int(round((1 - r0) / (h * np.sqrt(3) / 2))), 2)
    rng = np.random.default_rng(seed)
    pts, fixed = [], []
    for i, r in enumerate(np.linspace(r0, 1, n_rings + 1)):
        m = max(int(round(2 * np.pi * r / h)), 6)
        th = 2 * np.pi * (np.arange(m) + 0.5 * i + 0.1 * rng.uniform()) / m
        pts.append(np.c_[r * np.cos(th), r * np.sin(th)])
        fixed += [i in (0, n_rings)] * m
    p, fixed = np.concatenate(pts), np.array(fixed)
    tri = ss.Delaunay(p).simplices
    c = p[tri].mean(axis=1)
    tri = tri[np.hypot(c[:, 0], c[:, 1]) > r0]          # drop the hole's triangles
    a = p[tri]
    area = ((a[:, 1, 0] - a[:, 0, 0]) * (a[:, 2, 1] - a[:, 0, 1])
            - (a[:, 1, 1] - a[:, 0, 1]) * (a[:, 2, 0] - a[:, 0, 0]))
    tri[area < 0] = tri[area < 0][:, [0, 2, 1]]
    return gj.TriMesh(p, tri, fixed=fixed, reorient=False)


def vortex(mesh, angle: float, centre=(0.65, 0.0), sigma: float = 0.12):
    """``mesh`` with every movable node rotated about ``centre`` by
    ``angle`` exp(-d^2 / sigma^2) (d its distance to the centre): a smooth
    swirl that folds the triangles where the rotation changes faster than they
    are wide.  The fixed nodes stay (on the default annulus the rotation there
    would be below 2e-3 rad); the continuous map is one-to-one, so an unfolded
    grid with these boundary nodes exists."""
    import numpy as np
    c = np.asarray(centre, float)
    d = mesh.points - c
    a = np.where(mesh.fixed, 0.0, angle * np.exp(-np.sum(d * d, axis=1) / sigma ** 2))
    co, si = np.cos(a), np.sin(a)
    moved = c + np.c_[co * d[:, 0] - si * d[:, 1], si * d[:, 0] + co * d[:, 1]]
    return mesh.with_points(np.where(mesh.fixed[:, None], mesh.points, moved))
