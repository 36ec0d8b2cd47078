"""The systematic bad-input sweep of issue 11 as a test: every public callable
of gridjax with a valid baseline call (tests/scripts/fuzz/baselines.py), each
parameter replaced, one at a time, by strings, numeric strings, 2.5 for counts,
NaN, inf, 2**70, bools, None, containers, objects, complex numbers and wrong
shapes -- nothing but a GridError may escape.  Two shards side by side, ~10
minutes on 2 cores (slow); ``tests/scripts/fuzz/analyze.py`` groups the
records of a manual run."""
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

SWEEP = Path(__file__).resolve().parent / "scripts" / "fuzz" / "sweep.py"


@pytest.mark.slow
def test_no_public_entry_point_lets_a_raw_exception_escape(tmp_path):
    env = {**os.environ, "GRIDJAX_FUZZ_DIR": str(tmp_path)}
    procs = [subprocess.Popen([sys.executable, str(SWEEP), "--shard", f"{k}/2"], cwd=tmp_path,
                              env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True) for k in range(2)]
    swept = 0
    for p in procs:
        out, err = p.communicate(timeout=3600)
        assert p.returncode == 0, err[-2000:]
        swept += len(re.findall(r"^\S+: [0-9.]+s$", out, re.M))   # one line per entry point
    records = [json.loads(line) for f in sorted(tmp_path.glob("results_*.jsonl"))
               for line in f.read_text().splitlines()]
    labels = subprocess.run([sys.executable, "-c", "import baselines; print(len(baselines.B))"],
                            cwd=SWEEP.parent, capture_output=True, text=True, check=True)
    assert swept == int(labels.stdout)          # every entry point swept
    raw = [f"{r['entry']}({r['param']}={r['bad']}): {r['exc']}: {r['msg'][:80]}"
           for r in records if r["kind"] == "raw-exception"]
    assert not raw, "\n".join(raw)
    broken = [f"{r['entry']}: {r['msg']}" for r in records if r["kind"] == "harness-error"]
    assert not broken, "\n".join(broken)        # a baseline that no longer runs
