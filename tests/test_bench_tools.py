"""The benchmark machinery: JSON writer, ``--compare`` regression gate, and the
device script's CPU smoke run (benchmarks/common.py, compare.py, gpu.py)."""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks import common  # noqa: E402
from benchmarks.common import Recorder, compare  # noqa: E402


def result(ratios, **meta):
    rec = Recorder("toy", "quick")
    for name, value, better in ratios:
        rec.ratio(name, value, better=better)
    return rec.as_dict({"jax": "x"}, **meta)


def write(tmp_path, name, ratios):
    p = tmp_path / name
    p.write_text(json.dumps(result(ratios)))
    return p


def test_json_writer_layout(tmp_path):
    import numpy as np
    rec = Recorder("toy", "quick")
    rec.add("iteration", "9x9", "ms_per_iteration", np.float64(1.5), "ms")
    rec.add("iteration", "9x9", "iterations", np.int64(7))
    rec.add("iteration", "9x9", "nan_value", float("nan"))
    rec.add("iteration", "9x9", "list", np.array([1.0, 2.0]))
    rec.ratio("a/b", 2.0, better="higher", target=1.5, case="a")
    rec.ratio("exp", 1.3, better="lower", target=1.1)
    rec.check("ok", "9x9", 1e-12, 1e-10, True)
    with pytest.raises(AssertionError):
        rec.check("bad", "9x9", 1.0, 1e-10, False)
    rec.check("soft", "9x9", 1.0, 1e-10, False, fatal=False)
    path = tmp_path / "sub" / "out.json"
    out = rec.write(path, {"jax": "0"}, command="x")
    data = json.loads(path.read_text())          # strict JSON: NaN written as null
    assert data == out
    assert data["benchmark"] == "toy" and data["mode"] == "quick" and data["command"] == "x"
    assert data["machine"] == {"jax": "0"} and data["seconds"] >= 0
    for r in data["records"]:
        assert set(r) == {"case", "size", "metric", "value", "unit"}
    vals = {r["metric"]: r["value"] for r in data["records"]}
    assert vals == {"ms_per_iteration": 1.5, "iterations": 7, "nan_value": None,
                    "list": [1.0, 2.0]}
    assert isinstance(vals["iterations"], int)
    r0, r1 = data["ratios"]
    assert r0 == {"name": "a/b", "value": 2.0, "better": "higher", "target": 1.5,
                  "meets_target": True, "case": "a"}
    assert r1["meets_target"] is False
    assert [c["ok"] for c in data["checks"]] == [True, False, False]
    assert [c["check"] for c in rec.failed_checks] == ["bad", "soft"]
    with pytest.raises(ValueError):
        rec.ratio("a/b", 1.0)                     # duplicate name
    with pytest.raises(ValueError):
        rec.ratio("c", 1.0, better="faster")


def test_machine_info_has_versions_and_load():
    import jax
    info = common.machine_info()
    assert info["jax"] == jax.__version__ and info["backend"] == jax.default_backend()
    assert info["devices"] and info["cpu_count"] >= 1
    assert "loadavg_start" in info
    assert common.peak_rss_bytes() > 10 * 2 ** 20


@pytest.mark.parametrize("better,base,cur,code", [
    ("higher", 10.0, 7.9, 1),     # 21 % lower: regressed
    ("higher", 10.0, 8.1, 0),     # 19 % lower: within threshold
    ("higher", 10.0, 30.0, 0),    # improved
    ("lower", 1.0, 1.21, 1),      # 21 % higher: regressed
    ("lower", 1.0, 1.19, 0),
    ("lower", 1.0, 0.5, 0),       # improved
    ("higher", 10.0, None, 1),    # value lost (null): regressed
])
def test_compare_direction_aware(tmp_path, better, base, cur, code, capsys):
    b = write(tmp_path, "base.json", [("r", base, better), ("other", 1.0, "higher")])
    c = write(tmp_path, "cur.json", [("r", cur, better), ("other", 1.0, "higher")])
    assert compare(c, b, 0.2) == code
    out = capsys.readouterr().out
    assert ("REGRESSION" in out) == bool(code)
    assert "r " in out and "baseline" in out


def test_compare_threshold_and_unmatched(tmp_path, capsys):
    b = write(tmp_path, "b.json", [("x", 10.0, "higher"), ("gone", 1.0, "higher")])
    c = write(tmp_path, "c.json", [("x", 7.0, "higher"), ("new", 1.0, "lower")])
    assert compare(c, b, threshold=0.2) == 1
    assert compare(c, b, threshold=0.35) == 0            # 30 % drop allowed
    out = capsys.readouterr().out
    assert "gone" in out and "new" in out and "not gated" in out


def test_compare_cli_exit_codes(tmp_path):
    b = write(tmp_path, "b.json", [("speedup", 10.0, "higher"), ("exponent", 1.0, "lower")])
    worse = write(tmp_path, "w.json", [("speedup", 5.0, "higher"), ("exponent", 1.0, "lower")])
    better = write(tmp_path, "g.json", [("speedup", 20.0, "higher"), ("exponent", 0.9, "lower")])
    exp_up = write(tmp_path, "e.json", [("speedup", 20.0, "higher"), ("exponent", 1.5, "lower")])
    cli = [sys.executable, str(ROOT / "benchmarks" / "compare.py")]
    run = lambda *a: subprocess.run(cli + [str(x) for x in a], capture_output=True,  # noqa: E731
                                    text=True, cwd=ROOT)
    p = run(worse, b)
    assert p.returncode == 1 and "REGRESSED" in p.stdout
    assert run(better, b).returncode == 0
    assert run(exp_up, b).returncode == 1                 # direction-aware: lower is better
    assert run(exp_up, b, "--threshold", "0.6").returncode == 0


def test_finish_writes_json_and_gates(tmp_path, monkeypatch):
    import argparse
    base = write(tmp_path, "base.json", [("r", 10.0, "higher")])
    for value, code in ((5.0, 1), (12.0, 0)):
        rec = Recorder("toy", "quick")
        rec.ratio("r", value, better="higher")
        path = tmp_path / f"out{value}.json"
        args = argparse.Namespace(json=str(path), compare=str(base), threshold=0.2)
        out, rc = common.finish(rec, args, {"jax": "x"}, argv=[])
        assert rc == code
        assert json.loads(path.read_text())["ratios"][0]["value"] == value
    rec = Recorder("toy", "quick")
    rec.check("soft", "1", 1.0, 0.0, False, fatal=False)
    _, rc = common.finish(rec, argparse.Namespace(json=None, compare=None, threshold=0.2),
                          {}, argv=[])
    assert rc == 2


def test_tail_extrapolation_linear_rate():
    import numpy as np
    from benchmarks.bench_solvers import tail_extrapolation
    it = np.arange(1000)
    res = 1e-2 * 0.99 ** it        # row i: residual before step i+1 (the drivers count rows)
    est = tail_extrapolation({"residual": res}, 1000, 1e-8)
    assert est == pytest.approx(np.log(1e-6) / np.log(0.99) + 1, rel=1e-9)
    assert tail_extrapolation({"residual": np.ones(50)}, 50, 1e-8) is None


@pytest.mark.slow   # 22 s of compiles on CPU; the GPU script is for a GPU machine
def test_gpu_script_quick_on_cpu(tmp_path):
    path = tmp_path / "gpu.json"
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    p = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "gpu.py"), "--quick",
                        "--sizes", "33", "--repeat", "1", "--json", str(path)],
                       capture_output=True, text=True, timeout=60, cwd=ROOT, env=env)
    assert p.returncode == 0, p.stdout[-2000:] + p.stderr[-2000:]
    assert "device 0" in p.stdout and "33x33" in p.stdout
    data = json.loads(path.read_text())
    metrics = {r["metric"]: r["value"] for r in data["records"]}
    assert metrics["bj_ms_per_iteration"] > 0 and metrics["newton_ms_per_iteration"] > 0
    assert metrics["bj_nodes_per_second"] > 0 and metrics["nodes"] == 33 * 33
    assert data["machine"]["backend"] == "cpu"
