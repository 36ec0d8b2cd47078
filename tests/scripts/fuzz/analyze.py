"""Group the records of sweep.py: ``analyze.py raw`` (non-GridError exceptions per
(entry point, parameter)), ``analyze.py silent`` (bad values accepted silently)."""
import collections
import glob
import json
import os
import sys

DIR = os.environ.get("GRIDJAX_FUZZ_DIR", "/tmp/gridjax-fuzz")
rs = [json.loads(l) for f in sorted(glob.glob(os.path.join(DIR, "results_*.jsonl"))) for l in open(f)]
kinds = collections.Counter(r["kind"] for r in rs); print(kinds)
mode = sys.argv[1] if len(sys.argv) > 1 else "raw"
if mode == "raw":
    g = collections.defaultdict(list)
    for r in rs:
        if r["kind"] == "raw-exception":
            g[(r["entry"], r["param"])].append(r)
    for (e, p), L in g.items():
        ex = collections.Counter(x["exc"].split(".")[-1] for x in L)
        print(f"{e} :: {p} [{L[0]['expected']}] -> {dict(ex)} bad={[x['bad'] for x in L]}")
        seen = set()
        for x in L:
            k = (x["exc"], x["where"])
            if k in seen: continue
            seen.add(k); print(f"     {x['bad']}: {x['exc']}: {x['msg'][:110]} @{x['where']}")
elif mode == "silent":
    g = collections.defaultdict(list)
    for r in rs:
        if r["kind"] == "silent-accept":
            g[(r["entry"], r["param"])].append(r)
    for (e, p), L in g.items():
        print(f"{e} :: {p} [{L[0]['expected']}] accepted {[x['bad'] for x in L]}")
else:
    for r in rs:
        if r["kind"] not in ("raw-exception", "silent-accept"): print(r)
