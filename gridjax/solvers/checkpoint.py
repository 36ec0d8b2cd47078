"""Checkpoints of long block-Jacobi runs: save every k iterations, resume bit-identically.

A checkpoint is one ``.npz`` file written atomically (:mod:`gridjax.atomic`, as
the mesh files: a temporary folder next to it, fsync-ed, then ``os.replace``),
so an interrupted write leaves the previous checkpoint intact.  It holds the state at a *chunk
boundary* -- points, tau, eps, the iteration count, the history so far, the
stage -- and a hash of the input mesh, the functional and the options that
change the arithmetic.  Resuming restarts the chunk loop at that boundary with
the same chunk alignment; tau_cap (the power-iteration estimate of 1.8 /
lambda_max(B^-1 H)) is recomputed at every chunk start in both runs from the
same points, so the resumed run repeats the uninterrupted one bit for bit.
"""
from __future__ import annotations

import hashlib
import json
import os
import zipfile

import numpy as np

from ..atomic import atomic_write
from ..errors import CheckpointError

FORMAT = 1


def _digest(h, a):
    a = np.ascontiguousarray(a)
    h.update(str(a.dtype).encode() + str(a.shape).encode())
    h.update(a.tobytes())


def fingerprint(mesh, functional, options: dict) -> tuple[str, dict]:
    """(sha256 hex, the JSON-able description it hashes) of a run's input.

    ``options`` are the solver options that change the iterates (tol, accept,
    tau_max, chunk, ...); ``max_iter`` is left out so that a run can be resumed
    with a larger budget.  A callable control enters by its ``expression``
    attribute (CLI) or its qualified name -- two different lambdas with one name
    cannot be told apart.
    """
    h = hashlib.sha256()
    for a in (mesh.points, mesh.cells, mesh.fixed):
        _digest(h, a)
    desc = {"mesh": type(mesh).__name__, "n_nodes": int(mesh.n_nodes),
            "n_cells": int(mesh.n_cells), "functional": getattr(functional, "name", "?")}
    ctrl = getattr(functional, "control", None)
    if ctrl is None:
        desc["control"] = None
    elif callable(ctrl):
        desc["control"] = getattr(ctrl, "expression", None) or getattr(
            ctrl, "__qualname__", type(ctrl).__name__)
    else:
        _digest(h, np.asarray(ctrl, dtype=np.float64))
        desc["control"] = "values"
    for k in ("c_a", "scale"):
        v = getattr(functional, k, None)
        desc[k] = np.asarray(v, dtype=np.float64).tolist() if k == "c_a" else bool(v)
    tgt = getattr(functional, "target", None)
    if tgt is not None:
        _digest(h, np.asarray(getattr(tgt, "points", tgt), dtype=np.float64))
        desc["target"] = True
    desc["options"] = {k: (v if isinstance(v, (bool, int, float, str, type(None)))
                           else repr(v)) for k, v in sorted(options.items())}
    h.update(json.dumps(desc, sort_keys=True).encode())
    return h.hexdigest(), desc


def save(path, *, points, tau, eps, iteration, history: dict, stage, fingerprint_hex,
         description, done=False):
    """Write the checkpoint atomically (:func:`gridjax.atomic.atomic_write`: a
    reader, or a run resumed after a crash, sees the previous checkpoint or
    this one)."""
    path = os.fspath(path)
    if os.path.isdir(path):
        raise CheckpointError(f"checkpoint {path} is a folder; give a file name, "
                              "e.g. run.npz")
    arrays = {"points": np.asarray(points, dtype=np.float64),
              "tau": np.asarray(tau, dtype=np.float64),
              "eps": np.asarray(eps, dtype=np.float64),
              "iteration": np.asarray(int(iteration)),
              "stage": np.asarray(int(stage)),
              "done": np.asarray(bool(done)),
              "format": np.asarray(FORMAT),
              "fingerprint": np.asarray(fingerprint_hex),
              "description": np.asarray(json.dumps(description, sort_keys=True))}
    for k, v in history.items():
        arrays["history__" + k] = np.asarray(v)

    def write(tmp):
        with open(tmp, "wb") as fh:
            np.savez(fh, **arrays)

    atomic_write(
        path, write, follow_links=False,
        missing_folder=lambda f: CheckpointError(f"checkpoint {path}: the folder {f} "
                                                 "does not exist"),
        cannot_create=lambda e, f: CheckpointError(f"checkpoint {path}: cannot write into "
                                                   f"{f} ({e.strerror or e})"),
        cannot_write=lambda e: CheckpointError(f"checkpoint {path}: cannot write it "
                                               f"({e.strerror or e})"))


def load(path, fingerprint_hex=None, description=None) -> dict:
    """Read a checkpoint; with ``fingerprint_hex``, check it belongs to this run.

    Raises :class:`CheckpointError` when the file is missing, unreadable, of
    another format, or was written for another mesh, functional or options (the
    message names the first differing entry).
    """
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise CheckpointError(f"checkpoint {path}: no such file (nothing to resume)")
    try:
        with np.load(path, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise CheckpointError(f"checkpoint {path}: cannot read it ({exc})") from None
    need = ("points", "tau", "eps", "iteration", "stage", "format", "fingerprint",
            "description")
    missing = [k for k in need if k not in data]
    if missing:
        raise CheckpointError(f"checkpoint {path}: not a gridjax checkpoint (missing "
                              f"{', '.join(missing)})")
    if int(data["format"]) != FORMAT:
        raise CheckpointError(f"checkpoint {path}: format {int(data['format'])}, this "
                              f"gridjax reads format {FORMAT}")
    saved_desc = json.loads(str(data["description"]))
    if fingerprint_hex is not None and str(data["fingerprint"]) != fingerprint_hex:
        what = "the mesh coordinates, cells, fixed mask or control values"
        if description is not None:
            for k in sorted(set(saved_desc) | set(description)):
                a, b = saved_desc.get(k), description.get(k)
                if a != b:
                    if isinstance(a, dict) and isinstance(b, dict):
                        for kk in sorted(set(a) | set(b)):
                            if a.get(kk) != b.get(kk):
                                what = f"option {kk!r} ({a.get(kk)!r} there, {b.get(kk)!r} now)"
                                break
                    else:
                        what = f"{k} ({a!r} there, {b!r} now)"
                    break
        raise CheckpointError(f"checkpoint {path} belongs to another run: {what} differs; "
                              "resume with the same input and options, or delete it")
    hist = {k[len("history__"):]: v for k, v in data.items() if k.startswith("history__")}
    return {"points": data["points"], "tau": data["tau"][()], "eps": data["eps"][()],
            "iteration": int(data["iteration"]), "stage": int(data["stage"]),
            "done": bool(data.get("done", False)), "history": hist,
            "description": saved_desc}
