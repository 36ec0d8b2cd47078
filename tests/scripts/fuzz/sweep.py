"""Systematic bad-input sweep of the gridjax public API (issue 11): every public
callable with a valid baseline call (baselines.py), each parameter replaced, one
at a time, by bad values (strings, numeric strings, 2.5 for counts, NaN, inf,
2**70, bools, None, containers, objects, complex numbers, wrong shapes); every
exception that is not a GridError, and suspicious silent acceptances, recorded.
A measurement tool, not a test (it takes ~10 minutes on 2 cores):

    python tests/scripts/fuzz/sweep.py --enumerate        public callables; NO = no baseline
    python tests/scripts/fuzz/sweep.py --baseline         every baseline once
    python tests/scripts/fuzz/sweep.py --shard 0/2 & python tests/scripts/fuzz/sweep.py --shard 1/2
    python tests/scripts/fuzz/analyze.py raw | silent     the records, grouped

Results go to $GRIDJAX_FUZZ_DIR (default /tmp/gridjax-fuzz)/results_<i>.jsonl.
"""
import argparse
import importlib
import inspect
import json
import math
import os
import signal
import sys
import time
import traceback
import warnings

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
OUT_DIR = os.environ.get("GRIDJAX_FUZZ_DIR", "/tmp/gridjax-fuzz")
os.makedirs(OUT_DIR, exist_ok=True)
import gridjax as gj  # noqa: E402
from gridjax.errors import GridError  # noqa: E402

MODULES = ["gridjax", "gridjax.domains", "gridjax.boundary", "gridjax.functionals", "gridjax.io",
           "gridjax.quality", "gridjax.quality3d", "gridjax.surfaces", "gridjax.fem", "gridjax.moving",
           "gridjax.oned", "gridjax.fd", "gridjax.plot", "gridjax.apps.lake",
           "gridjax.apps.free_surface", "gridjax.apps.bathymetry"]

TIMEOUT = 20


class Timeout(BaseException):
    pass


def _alarm(signum, frame):
    raise Timeout()


def public_callables():
    """[(qualified name, object)] of every public callable (deduplicated)."""
    out, seen = [], set()
    for mn in MODULES:
        m = importlib.import_module(mn)
        names = getattr(m, "__all__", None)
        if names is None:
            names = [n for n in dir(m) if not n.startswith("_")
                     and getattr(getattr(m, n), "__module__", "").startswith("gridjax")]
        for n in names:
            try:
                o = getattr(m, n)
            except Exception:
                continue
            if inspect.ismodule(o) or not callable(o) or id(o) in seen:
                continue
            seen.add(id(o))
            out.append((f"{mn}.{n}", o))
    return out


# ------------------------------------------------------------------ bad values
class Weird:
    def __repr__(self):
        return "object()"


def bad_values(base):
    """[(tag, value)]: generic bad values plus ones derived from the baseline."""
    vals = [("'x'", "x"), ("'0.3'", "0.3"), ("2.5", 2.5), ("-1", -1), ("0", 0),
            ("nan", float("nan")), ("inf", float("inf")), ("1e308", 1e308), ("2**70", 2 ** 70),
            ("True", True), ("'no'", "no"), ("1", 1), ("None", None), ("[]", []), ("{}", {}),
            ("object()", Weird()), ("ones(2,2)", np.ones((2, 2))), ("1+1j", 1 + 1j),
            ("str-array", np.array([["a", "b"], ["c", "d"]]))]
    arr = None
    if isinstance(base, np.ndarray) and base.dtype.kind in "biuf":
        arr = base
    elif isinstance(base, (list, tuple)) and base and all(isinstance(x, (int, float, list, tuple, np.ndarray)) and not isinstance(x, bool) for x in base):
        try:
            a = np.asarray(base)
            if a.dtype.kind in "iuf":
                arr = a
        except Exception:
            pass
    if arr is not None and arr.size:
        if arr.ndim >= 1 and arr.shape[-1] > 1:
            vals.append(("wrong-shape[...,:-1]", arr[..., :-1].copy()))
        if arr.ndim >= 1 and arr.shape[0] > 1:
            vals.append(("wrong-shape[:-1]", arr[:-1].copy()))
        vals.append(("wrong-shape[None]", arr[None].copy()))
        if arr.dtype.kind == "f":
            c = arr.astype(complex)
            c.flat[0] += 1e-3j
            vals.append(("complex-array", c))
            n = arr.copy()
            n.flat[min(1, n.size - 1)] = np.nan
            vals.append(("nan-array", n))
        if arr.dtype.kind in "iu":
            vals.append(("float-array(+0.5)", arr + 0.5))
            vals.append(("bool-array", arr.astype(bool)))
    if isinstance(base, dict):
        vals.append(("{bogus:1}", {**base, "bogus_key": 1}))
    if isinstance(base, gj.Mesh):
        import baselines as BL
        vals += [("TriMesh", BL.tri()), ("HexMesh", BL.hexm()), ("LineMesh", BL.line()),
                 ("folded QuadMesh", BL.folded())]
    if isinstance(base, str):
        vals.append(("'BOGUS'", "BOGUS"))
    return vals


def expected_kind(param, base):
    if isinstance(base, (bool, np.bool_)):
        return "bool"
    if isinstance(base, (int, np.integer)):
        return "int"
    if isinstance(base, (float, np.floating)):
        return "float"
    if isinstance(base, str):
        return "str"
    if isinstance(base, gj.Mesh):
        return "mesh"
    if isinstance(base, dict):
        return "dict"
    if isinstance(base, np.ndarray) or (isinstance(base, (list, tuple)) and base):
        return "array"
    if callable(base):
        return "callable"
    ann = str(param.annotation)
    for k in ("bool", "int", "float"):
        if ann.startswith(k) or ann.startswith(f"'{k}"):
            return k
    return "unknown"


# which silently-accepted bad values are suspicious for each expected kind
SUSPECT = {
    "bool": {"'x'", "'0.3'", "'no'", "1", "2.5", "0", "-1", "nan", "inf", "1e308", "2**70", "[]", "{}",
             "object()", "ones(2,2)", "1+1j", "str-array"},
    "int": {"'x'", "'0.3'", "2.5", "True", "nan", "inf", "1e308", "1+1j", "object()", "[]", "{}",
            "ones(2,2)", "str-array", "'no'"},
    "float": {"'x'", "'0.3'", "True", "nan", "inf", "1+1j", "object()", "[]", "{}", "ones(2,2)",
              "str-array", "'no'", "1e308", "2**70"},
    "str": {"1", "2.5", "True", "object()", "[]", "{}", "ones(2,2)", "1+1j", "nan", "'BOGUS'", "-1", "0"},
    "mesh": {"'x'", "'0.3'", "2.5", "True", "1", "object()", "[]", "{}", "ones(2,2)", "1+1j",
             "str-array", "folded QuadMesh"},
    "dict": {"'x'", "'0.3'", "1", "2.5", "True", "object()", "ones(2,2)", "1+1j", "str-array", "{bogus:1}"},
    "array": {"'x'", "'0.3'", "True", "object()", "{}", "1+1j", "str-array", "complex-array",
              "nan-array", "wrong-shape[...,:-1]", "wrong-shape[:-1]", "wrong-shape[None]",
              "float-array(+0.5)", "bool-array"},
    "callable": {"'x'", "'0.3'", "2.5", "True", "1", "object()", "[]", "{}", "1+1j", "str-array"},
    "unknown": {"object()", "'x'"},
}


def first_line(e):
    s = str(e).strip().splitlines()
    return (s[0] if s else "")[:240]


def call_with_timeout(f, args, kwargs):
    signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(TIMEOUT)
    t0 = time.time()
    try:
        with warnings.catch_warnings(record=True) as w:
            warnings.simplefilter("always")
            r = f(*args, **kwargs)
            try:                       # force lazy JAX results
                import jax
                jax.block_until_ready(r)
            except Exception:
                pass
        return ("ok", r, [f"{x.category.__name__}: {str(x.message)[:120]}" for x in w], time.time() - t0)
    except Timeout:
        return ("timeout", None, [], time.time() - t0)
    except BaseException as e:  # noqa: BLE001
        if isinstance(e, KeyboardInterrupt):
            raise
        return ("exc", e, [], time.time() - t0)
    finally:
        signal.alarm(0)


def fuzz_entry(label, factory, out):
    f, args, kwargs = factory()
    try:
        sig = inspect.signature(f)
    except (TypeError, ValueError):
        out.write(json.dumps(dict(entry=label, kind="nosig")) + "\n")
        return
    status, r, w, dt = call_with_timeout(f, args, kwargs)
    if status != "ok":
        out.write(json.dumps(dict(entry=label, kind="baseline-fails", status=status,
                                  exc=type(r).__name__ if r is not None else None,
                                  msg=first_line(r) if r is not None else "")) + "\n")
        out.flush()
        return
    params = [p for p in sig.parameters.values()
              if p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)]
    # also fuzz the **options given in the baseline
    ba0 = sig.bind_partial(*args, **kwargs)
    extra = [k for k in kwargs if k not in sig.parameters]
    varkw = next((p.name for p in sig.parameters.values() if p.kind is p.VAR_KEYWORD), None)
    names = [p.name for p in params] + extra
    for pname in names:
        if pname in sig.parameters:
            p = sig.parameters[pname]
            base = ba0.arguments.get(pname, p.default)
            if base is inspect.Parameter.empty:
                base = None
        else:
            p = inspect.Parameter(pname, inspect.Parameter.KEYWORD_ONLY)
            base = kwargs[pname]
        ek = expected_kind(p, base)
        for tag, bad in bad_values(base):
            f, args, kwargs = factory()          # fresh inputs
            ba = sig.bind_partial(*args, **kwargs)
            if pname in sig.parameters:
                ba.arguments[pname] = bad
            else:
                ba.arguments[varkw][pname] = bad
            status, r, w, dt = call_with_timeout(f, ba.args, ba.kwargs)
            rec = dict(entry=label, param=pname, expected=ek, bad=tag, seconds=round(dt, 2))
            if status == "timeout":
                rec.update(kind="timeout")
            elif status == "exc":
                if isinstance(r, GridError):
                    continue
                tb = traceback.extract_tb(r.__traceback__)
                where = next((f"{fr.filename.split('gridjax/')[-1]}:{fr.lineno}" for fr in reversed(tb)
                              if "/gridjax/" in fr.filename), "")
                rec.update(kind="raw-exception", exc=f"{type(r).__module__}.{type(r).__name__}",
                           msg=first_line(r), where=where)
            else:
                if tag not in SUSPECT.get(ek, ()):
                    continue
                rec.update(kind="silent-accept", warnings=w[:2], result=repr(r)[:120])
            out.write(json.dumps(rec, default=str) + "\n")
            out.flush()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--enumerate", action="store_true")
    ap.add_argument("--baseline", action="store_true")
    ap.add_argument("--shard", default="0/1")
    ap.add_argument("--only", default=None)
    a = ap.parse_args()
    import baselines as BL
    if a.enumerate:
        covered = {id(BL.B[k]()[0]) for k in BL.B}
        for name, o in public_callables():
            print(("  " if id(o) in covered else "NO"), name)
        return
    labels = [k for k in BL.B if a.only is None or a.only in k]
    if a.baseline:
        for k in labels:
            try:
                f, args, kw = BL.B[k]()
                status, r, w, dt = call_with_timeout(f, args, kw)
            except Exception as e:  # noqa: BLE001
                status, r, dt = "factory", e, 0
            if status != "ok":
                print("FAIL", k, status, type(r).__name__, first_line(r))
            else:
                print("ok  ", k, f"{dt:.2f}s", w[:1])
        return
    i, n = map(int, a.shard.split("/"))
    labels = labels[i::n]
    with open(os.path.join(OUT_DIR, f"results_{i}.jsonl"), "w") as out:
        for k in labels:
            t0 = time.time()
            try:
                fuzz_entry(k, BL.B[k], out)
            except Exception as e:  # noqa: BLE001
                out.write(json.dumps(dict(entry=k, kind="harness-error", msg=repr(e)[:200])) + "\n")
            print(f"{k}: {time.time() - t0:.1f}s", flush=True)


if __name__ == "__main__":
    main()
