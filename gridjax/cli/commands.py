"""The commands of :mod:`gridjax.cli` (usage and exit codes: see there).

The argparse parser (:func:`build_parser`), one function per command (``demo``,
``domains``, ``smooth``, ``untangle``, ``adapt``, ``quality``, ``surface``), reading and
writing mesh files, the ``--functional module:function`` loader
:func:`load_density`, the summary and exit code of a run, and :func:`main`.
Only the standard library is imported at module level; jax and the rest of
gridjax are imported inside the commands, so ``gridjax --help`` stays quick.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import time
import traceback

from ..errors import CommandLineError, GridError
from .expressions import _allowed_names, check_control, parse_expression
from .progress import Progress, _progress

EXIT_OK, EXIT_NOT_CONVERGED, EXIT_BAD_INPUT, EXIT_UNEXPECTED = 0, 1, 2, 3
EXIT_NONFINITE, EXIT_INTERRUPTED = 4, 130


class _UsageError(Exception):
    """argparse rejected the command line (raised instead of printing usage)."""


def demo(args) -> int:
    import numpy as np

    import gridjax as gj

    block = _is_block(args.domain)
    shape = _domain_shape(args.domain, args.shape, block)
    size = "x".join(map(str, shape))
    os.makedirs(args.out, exist_ok=True)
    t0 = time.perf_counter()
    mesh = gj.domains.structured(args.domain, shape=shape)
    folded0 = gj.count_folded(mesh)
    print(f"gridjax demo: domain {args.domain!r}, {size} nodes; "
          f"TFI start has {folded0} folded corner "
          f"{'tetrahedra (7.5)' if block else 'triangles'} "
          f"(min J {gj.min_jacobian(mesh):.3e})")
    prog = None if args.quiet else Progress()
    res = gj.untangle(mesh, tol=args.tol, barrier_iter=args.max_iter, progress=prog)
    if prog is not None:
        prog.close()
    seconds = time.perf_counter() - t0
    out = res.mesh
    st = res.history["stage"]
    summary = {
        "domain": args.domain, "shape": list(shape),
        "folded_before": int(folded0), "folded_after": int(gj.count_folded(out)),
        "iterations_untangle": int((st < 2).sum()), "iterations_barrier": int((st == 2).sum()),
        "min_jacobian_before": gj.min_jacobian(mesh), "min_jacobian_after": gj.min_jacobian(out),
        "converged": bool(res.converged), "message": res.message, "seconds": round(seconds, 2),
    }
    files = []
    try:
        from .. import plot
        png = os.path.join(args.out, f"{args.domain}.png")
        plot.compare(mesh, out, png, titles=(f"TFI start: {folded0} folded",
                                             f"after untangle + barrier: "
                                             f"{summary['folded_after']} folded"),
                     suptitle=f"gridjax demo: {args.domain} {size}")
        files.append(png)
        hist_png = os.path.join(args.out, f"{args.domain}_history.png")
        plot.plot_history(res.history, hist_png)
        files.append(hist_png)
    except ImportError as exc:
        print(f"(no picture: {exc}; pip install 'gridjax[plot]')")
    try:
        from .. import io
        vtu = os.path.join(args.out, f"{args.domain}.vtu")
        io.write(vtu, out)
        files.append(vtu)
    except ImportError as exc:
        npz = os.path.join(args.out, f"{args.domain}.npz")
        np.savez(npz, points=out.points, cells=out.cells, fixed=out.fixed)
        files.append(npz)
        print(f"(meshio missing: {exc}; wrote {npz})")
    with open(os.path.join(args.out, "summary.json"), "w") as fh:
        json.dump(summary, fh, indent=2)
    files.append(os.path.join(args.out, "summary.json"))
    print(f"folded cells: {summary['folded_before']} -> {summary['folded_after']}; "
          f"iterations: {summary['iterations_untangle']} untangling + "
          f"{summary['iterations_barrier']} barrier; min J {summary['min_jacobian_after']:.3e}; "
          f"{res.message}; {seconds:.1f} s")
    print("wrote " + ", ".join(files))
    return 0 if summary["folded_after"] == 0 else 1


#: the TFI start of ``gridjax demo`` on a 3D block without --shape (nodes per side)
DEMO_SHAPE_3D = (9, 9, 9)


def _is_block(name) -> bool:
    """Whether the named domain is a 3D block (gridjax.domains.Block, a HexMesh)."""
    import gridjax as gj
    block = getattr(gj.domains, "Block", None)     # the 3D domains, where they exist
    return block is not None and isinstance(gj.domains.get(name), block)


def _domain_shape(name, shape, block):
    """--shape for a planar domain (2 numbers, default 41 41) or a 3D block (3
    numbers, default :data:`DEMO_SHAPE_3D`)."""
    if shape is None:
        return DEMO_SHAPE_3D if block else (41, 41)
    want = 3 if block else 2
    if len(shape) != want:
        kind = "a 3D block: --shape I J K" if block else "a planar domain: --shape I J"
        raise CommandLineError(f"--shape {' '.join(map(str, shape))}: {name!r} is {kind}")
    return tuple(shape)


def domains_cmd(args) -> int:
    """One line per built-in domain: name, whether its TFI start at --shape folds,
    and the domain's description (3D blocks: checked at --shape I J K, or at
    17 17 17 when --shape gives two numbers)."""
    import warnings

    import gridjax as gj
    from ..errors import MeshWarning
    names = gj.domains.names()
    width = max(map(len, names))
    given = None if args.shape is None else tuple(args.shape)
    if given is not None and len(given) not in (2, 3):
        raise CommandLineError(f"--shape takes 2 or 3 numbers, got {len(given)}")
    for name in names:
        block = _is_block(name)
        shape = (given or (41, 41))[:2]
        if block:
            shape = given if given is not None and len(given) == 3 else (17, 17, 17)
        with warnings.catch_warnings(record=True) as seen:
            # a folded TFI start may put two nodes on one point: a fact of the
            # listing, said in its line, not a warning about the user's input
            warnings.simplefilter("always", MeshWarning)
            mesh = gj.domains.structured(name, shape=shape)
        for w in seen:
            if not issubclass(w.category, MeshWarning):      # anything else: as it came
                warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
        folded = gj.count_folded(mesh)
        state = f"TFI {'x'.join(map(str, shape))}: " + (
            f"{folded} folded" if folded else "unfolded") + (
            ", nodes coincide" if any(issubclass(w.category, MeshWarning) for w in seen)
            else "")
        print(f"{name:<{width}}  {state:<37}  {gj.domains.get(name).description}")
    return 0


def info_cmd(args) -> int:
    """What is in a mesh file: cells, nodes, fixed nodes, extent, data, folds, quality."""
    import numpy as np

    from .. import quality
    mesh = _read(args.input)
    rep = quality.report(mesh)
    p = np.asarray(mesh.points)
    lo, hi = p.min(axis=0), p.max(axis=0)
    print(f"{args.input}: {rep['cells']} {rep['cell_type']} cells, {rep['nodes']} nodes "
          f"({int(mesh.fixed.sum())} fixed, {int(mesh.movable.sum())} movable), "
          f"{p.shape[1]}D")
    print("extent: " + " x ".join(f"[{a:.6g}, {b:.6g}]" for a, b in zip(lo, hi)))
    print(f"folded cells: {rep['folded_cells']} ({rep['folded_simplices']} simplices with "
          f"J <= 0); min J {rep['min_jacobian']:.4g}")
    shape = rep["measures"].get("shape")
    if shape is not None:
        print(f"shape quality (9.2), 1 ideal: min {shape['min']:.3g}, median {shape['q50']:.3g}, "
              f"mean {shape['mean']:.3g}")
    return EXIT_OK if rep["folded_cells"] == 0 else EXIT_NOT_CONVERGED


# -- mesh files --------------------------------------------------------------
def _check_input(path):
    if not os.path.exists(path):
        raise CommandLineError(f"{path}: no such file")
    if os.path.isdir(path):
        raise CommandLineError(f"{path}: is a directory, not a mesh file")


def _read(path, return_data=False):
    from .. import io
    _check_input(path)
    if return_data:
        mesh, point_data, _ = io.read(path, return_data=True)
        return mesh, point_data
    return io.read(path)


def _read_input(args):
    """The input mesh of an iterative command; its boundary elements and physical
    groups are kept on ``args`` for :func:`_finish` to write with OUT (the solvers
    move nodes but never renumber them)."""
    from .. import io
    _check_input(args.input)
    mesh, args.groups = io.read(args.input, return_groups=True)
    return mesh


def _check_out(path):
    """Fail before a long run when OUT cannot be written."""
    import meshio
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise CommandLineError(f"{path}: the folder {folder} does not exist")
    ext = os.path.splitext(path)[1].lower()
    known = getattr(meshio, "extension_to_filetypes", None)
    if known is not None and ext not in known:
        raise CommandLineError(
            f"{path}: unknown mesh format {ext or '(no extension)'!r}; use one of "
            + ", ".join(e for e in (".vtu", ".msh", ".vtk", ".xdmf") if e in known)
            + ", ... (meshio's formats)")


def _write(path, mesh, groups=None):
    from .. import io
    if groups is not None and groups.empty:
        groups = None                       # nothing to keep: the plain file
    io.write(path, mesh, groups=groups)


#: matplotlib's savefig formats (checked before the work, without importing it)
PICTURE_FORMATS = ("png", "pdf", "svg", "svgz", "jpg", "jpeg", "eps", "ps", "tif", "tiff",
                   "webp", "pgf", "raw", "rgba")


def _check_out_file(path, what):
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder):
        raise CommandLineError(f"{what} {path}: the folder {folder} does not exist")
    if what in ("--png", "--map"):
        ext = os.path.splitext(path)[1].lower().lstrip(".")
        if ext not in PICTURE_FORMATS:
            raise CommandLineError(f"{what} {path}: not a picture format (.{ext}); use one "
                                   f"of {', '.join('.' + e for e in PICTURE_FORMATS[:6])}, ...")


# -- the iterative commands --------------------------------------------------------
def load_density(spec: str):
    """``module:function`` or ``path/to/file.py:function`` -> the object named.

    The object is a density for one simplex, ``density(J, gbar, detJ)`` (the
    protocol of :mod:`gridjax.functionals.densities`), or a ready
    :class:`gridjax.functionals.Functional`.
    """
    import importlib
    import importlib.util
    mod_name, sep, attr = spec.rpartition(":")
    if not sep or not mod_name or not attr:
        raise CommandLineError(f"--functional {spec!r}: expected harmonic, energy_density "
                               "or module:function")
    try:
        if mod_name.endswith(".py") or os.sep in mod_name:
            if not os.path.isfile(mod_name):
                raise CommandLineError(f"--functional {spec!r}: no file {mod_name}")
            u = importlib.util.spec_from_file_location(
                "_gridjax_user_" + os.path.splitext(os.path.basename(mod_name))[0], mod_name)
            module = importlib.util.module_from_spec(u)
            u.loader.exec_module(module)
        else:
            if os.getcwd() not in sys.path and "" not in sys.path:
                sys.path.insert(0, os.getcwd())      # like `python -m`: the folder you are in
            module = importlib.import_module(mod_name)
    except CommandLineError:
        raise
    except Exception as exc:  # noqa: BLE001 - any import failure is the user's module
        raise CommandLineError(f"--functional {spec!r}: cannot import {mod_name}: "
                               f"{type(exc).__name__}: {exc}") from None
    if not hasattr(module, attr):
        raise CommandLineError(f"--functional {spec!r}: {mod_name} has no {attr!r}")
    return getattr(module, attr)


def _functional(name, control=None, c_a=0.3, scale=True):
    from .. import functionals as F
    if name == "harmonic":
        return F.harmonic() if control is None else F.adaptive(control, c_a=c_a, scale=scale)
    if name == "energy_density":
        return F.energy_density(control=control, c_a=c_a, scale=scale)
    obj = load_density(name)
    if isinstance(obj, F.Functional):
        return obj if control is None else obj.replace(control=control, c_a=c_a, scale=scale)
    if not callable(obj):
        raise CommandLineError(f"--functional {name!r} is a {type(obj).__name__}, not a "
                               "density(J, gbar, detJ) or a gridjax Functional")
    if F.densities.takes_params(obj):
        raise CommandLineError(f"--functional {name!r} takes params: from the command line "
                               "give a density(J, gbar, detJ), or a Functional with its params")
    return F.custom(obj, control=control, c_a=c_a, scale=scale)


def _check_options(args):
    import math

    import gridjax as gj
    from ..boundary import METHODS
    if args.boundary not in METHODS:
        raise CommandLineError(f"unknown --boundary {args.boundary!r}; choose from "
                               + ", ".join(METHODS))
    if args.boundary != "fixed" and args.solver != "block_jacobi":
        raise CommandLineError(f"--boundary {args.boundary} needs --solver block_jacobi "
                               "(boundary redistribution runs inside its iteration)")
    if args.solver not in gj.solvers.names():
        raise CommandLineError(f"unknown solver {args.solver!r}; installed: "
                               + ", ".join(gj.solvers.names()))
    if not (math.isfinite(args.tol) and args.tol > 0):
        raise CommandLineError(f"--tol must be a positive number, got {args.tol}")
    if args.max_iter < 1:
        raise CommandLineError(f"--max-iter must be at least 1, got {args.max_iter}")
    c_a = getattr(args, "c_a", None)
    if c_a is not None and not (math.isfinite(c_a) and c_a >= 0):
        raise CommandLineError(f"--c-a must be a non-negative number, got {c_a}")


def _boundary_kw(args):
    return {} if args.boundary == "fixed" else {"boundary": args.boundary}


#: the measure of a run's one-line summary: the first of these the cells have
_SUMMARY_MEASURES = (("shape", "shape 1/e"), ("mean_ratio", "mean ratio"))


def _shape_summary(mesh):
    """'shape 1/e min .. mean ..' (3D: the mean ratio of gridjax.quality3d), or
    None for cells with neither."""
    from .. import quality
    names = quality.names(mesh)
    for name, label in _SUMMARY_MEASURES:
        if name in names:
            q = quality.measures(mesh, [name])[name]
            return f"{label} min {q.min():.3f} mean {q.mean():.3f}"
    return None


def _shape_change(before, after) -> str:
    """'; <before> -> <after>' of :func:`_shape_summary`, or '' without measures."""
    q0 = _shape_summary(before)
    return "" if q0 is None else f"; {q0} -> {_shape_summary(after)}"


def _require_unfolded(mesh, path):
    import gridjax as gj
    from ..errors import FoldedMeshError
    n = gj.count_folded(mesh, active_only=True)
    if n:
        raise FoldedMeshError(
            f"{path}: the mesh is folded ({gj.folded_cells(mesh).size} cells, {n} simplices "
            f"with J <= 0; min J {gj.min_jacobian(mesh):.3g}); a barrier solver needs an "
            f"unfolded start -- run 'gridjax untangle {path} OUT' first")


def _finish(args, name, before, res, extra=""):
    """Write OUT, print the summary, return the exit code."""
    import gridjax as gj
    out = res.mesh
    _write(args.output, out, getattr(args, "groups", None))
    folded = gj.folded_cells(out).size
    h = res.history
    e = h.get("energy")
    energy = ""
    if e is not None and len(e):
        energy = f"; energy {float(e[-1]):.6g}"
    r = h.get("residual")
    resid = f" (residual {float(r[-1]):.2e}, tol {args.tol:g})" if r is not None and len(r) \
        else ""
    print(f"gridjax {name}: {res.message} after {res.iterations} iterations{resid}{energy}; "
          f"folded cells {gj.folded_cells(before).size} -> {folded}; min J "
          f"{gj.min_jacobian(before):.3e} -> {gj.min_jacobian(out):.3e}"
          f"{_shape_change(before, out)}{extra}; "
          f"{res.seconds:.1f} s; wrote {args.output}")
    # folded simplices with no movable vertex (a boundary corner >= pi) cannot be repaired
    ok = res.converged and gj.count_folded(out, active_only=True) == 0
    if getattr(res, "status", "") == "interrupted":
        print("gridjax: interrupted; wrote the last completed iterate"
              + (f"; resume with --resume --checkpoint {args.checkpoint}"
                 if getattr(args, "checkpoint", None) else ""), file=sys.stderr)
        return EXIT_INTERRUPTED
    return EXIT_OK if ok else EXIT_NOT_CONVERGED


def _checkpoint_kw(args):
    """solver options for --checkpoint / --resume (block_jacobi only)."""
    ck = getattr(args, "checkpoint", None)
    if ck is None:
        if getattr(args, "resume", False):
            raise CommandLineError("--resume needs --checkpoint FILE")
        return {}
    if args.solver != "block_jacobi":
        raise CommandLineError(f"--checkpoint works with --solver block_jacobi, not "
                               f"{args.solver!r}")
    if args.checkpoint_every < 1:
        raise CommandLineError(f"--checkpoint-every must be at least 1, got "
                               f"{args.checkpoint_every}")
    _check_out_file(ck, "--checkpoint")
    if args.resume and not os.path.isfile(ck):
        raise CommandLineError(f"--resume: the checkpoint {ck} does not exist")
    return dict(checkpoint=ck, checkpoint_every=args.checkpoint_every, resume=args.resume)


def _run_solver(args, name, before, call, extra=""):
    """Run ``call()``; a NaN/inf energy writes the last finite iterate and exits 4."""
    from ..errors import NonFiniteEnergyError
    try:
        res = call()
    except NonFiniteEnergyError as exc:
        if exc.result is None:
            raise
        _finish(args, name, before, exc.result, extra)
        print(f"gridjax: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_NONFINITE
    return _finish(args, name, before, res, extra)


def smooth_cmd(args) -> int:
    import gridjax as gj
    _check_options(args)
    _check_out(args.output)
    mesh = _read_input(args)
    _require_unfolded(mesh, args.input)
    ckw = _checkpoint_kw(args)
    with _progress(args) as prog:
        return _run_solver(args, "smooth", mesh, lambda: gj.optimize(
            mesh, _functional(args.functional), solver=args.solver, tol=args.tol,
            max_iter=args.max_iter, progress=prog, **_boundary_kw(args), **ckw))


def untangle_cmd(args) -> int:
    import gridjax as gj
    _check_options(args)
    _check_out(args.output)
    mesh = _read_input(args)
    fn = _functional(args.functional)
    with _progress(args) as prog:
        return _run_solver(args, "untangle", mesh, lambda: gj.untangle(
            mesh, fn, optimize=not args.no_optimize, solver=args.solver, tol=args.tol,
            barrier_iter=args.max_iter, progress=prog))


def adapt_cmd(args) -> int:
    import gridjax as gj
    _check_options(args)
    _check_out(args.output)
    control = parse_expression(args.control)
    mesh = _read_input(args)
    check_control(control, mesh.points)
    _require_unfolded(mesh, args.input)
    ckw = _checkpoint_kw(args)
    with _progress(args) as prog:
        return _run_solver(args, "adapt", mesh, lambda: gj.optimize(
            mesh, _functional(args.functional, control, args.c_a, args.scale),
            solver=args.solver, tol=args.tol, max_iter=args.max_iter, progress=prog,
            **_boundary_kw(args), **ckw), extra=f"; control {args.control!r}, c_a {args.c_a:g}")


def quality_cmd(args) -> int:
    from .. import quality
    for path, what in ((args.png, "--png"), (args.map, "--map")):
        if path is not None:
            _check_out_file(path, what)
    if args.json not in (None, "-"):
        _check_out_file(args.json, "--json")
    mesh, point_data = _read(args.input, return_data=True)
    if "xyz" in point_data:
        print(f"{args.input}: a grid on a surface (points in space with parameters u, v): "
              "measured here in the (u, v) plane; the measures on the surface are in the "
              "file's cell data when written with quality=True (gridjax surface does)",
              file=sys.stderr)
    names = quality.names(mesh) + ["J_min"]
    measure = args.measure
    if measure is None:      # shape; tetrahedra and hexahedra: the mean ratio
        measure = next(n for n, _ in _SUMMARY_MEASURES + (("J_min", ""),) if n in names)
    if measure not in names:
        raise CommandLineError(f"--measure {measure!r} is not defined for "
                               f"{mesh.cell_type} cells; choose from " + ", ".join(names))
    rep = {"file": args.input, **quality.report(mesh)}
    if args.json == "-":
        print(json.dumps(rep, indent=2))
    else:
        print(f"{args.input}: " + quality.format_report(rep))
    wrote = []
    if args.json not in (None, "-"):
        with open(args.json, "w") as fh:
            json.dump(rep, fh, indent=2)
        wrote.append(args.json)
    if args.png is not None or args.map is not None:
        from .. import plot
        if args.png is not None:
            plot.plot_quality_histogram(mesh, path=args.png)
            wrote.append(args.png)
        if args.map is not None:
            fig = plot._new_figure((7, 6))
            ax = fig.add_subplot(projection="3d" if mesh.dim == 3 else None)
            if measure == "J_min":
                from ..io import standard_cell_data
                plot.plot_quality(mesh, standard_cell_data(mesh)["J_min"], ax=ax,
                                  title=f"J_min (smallest corner Jacobian): "
                                  f"{mesh.n_cells} cells")
            else:
                plot.plot_quality(mesh, measure, ax=ax)
            fig.savefig(args.map, dpi=150)
            wrote.append(args.map)
    if wrote:
        print("wrote " + ", ".join(wrote), file=sys.stderr if args.json == "-" else sys.stdout)
    return EXIT_OK if rep["folded_cells"] == 0 else EXIT_NOT_CONVERGED


# -- grids on the ready-made surfaces (chapter 6) -------------------------------
#: ``gridjax surface NAME``: the surfaces of :mod:`gridjax.surfaces.catalogue`
SURFACES = ("plane", "cylinder", "sphere_octant", "torus", "saddle", "bump")


def _surface_start(name, shape, curvature):
    """The start grid on a ready-made surface (curvature-lifted metric of 6.3
    when ``curvature`` is given): a structured grid of the parameter rectangle,
    or, on the sphere octant, the three blocks of ``octant_grid``."""
    from .. import surfaces
    surface = getattr(surfaces, name)()
    if curvature is not None:
        surface = surface.replace(curvature=curvature)
    if name == "sphere_octant":
        if shape[0] != shape[1]:
            raise CommandLineError(f"--shape {shape[0]} {shape[1]}: the sphere octant is "
                                   "gridded by three n x n blocks; give --shape N N")
        return surfaces.octant_grid(surface, n=shape[0])
    return surfaces.structured(surface, tuple(shape))


def surface_cmd(args) -> int:
    """Grid a ready-made surface, optimise it with the harmonic functional of 6.2
    (6.3 with --curvature), print the quality on the surface, write OUT / PNG."""
    import math

    import gridjax as gj
    from .. import quality
    if min(args.shape) < 2:
        raise CommandLineError(f"--shape needs at least 2 nodes per side, got "
                               f"{args.shape[0]} {args.shape[1]}")
    c = args.curvature
    if c is not None and not (math.isfinite(c) and c >= 0):
        raise CommandLineError(f"--curvature must be a non-negative number, got {c}")
    if not (math.isfinite(args.tol) and args.tol > 0):
        raise CommandLineError(f"--tol must be a positive number, got {args.tol}")
    if args.max_iter < 1:
        raise CommandLineError(f"--max-iter must be at least 1, got {args.max_iter}")
    if args.solver not in gj.solvers.names():
        raise CommandLineError(f"unknown solver {args.solver!r}; installed: "
                               + ", ".join(gj.solvers.names()))
    if args.out is not None:
        _check_out(args.out)
    if args.png is not None:
        _check_out_file(args.png, "--png")
    start = _surface_start(args.name, args.shape, c)
    t0 = time.perf_counter()
    with _progress(args) as prog:
        res = gj.optimize(start, gj.functionals.harmonic(), solver=args.solver, tol=args.tol,
                          max_iter=args.max_iter, progress=prog)
    seconds = time.perf_counter() - t0
    out = res.mesh
    metric = "harmonic (6.2)" if c is None else f"harmonic with curvature c = {c:g} (6.3)"
    rep = quality.report(out)
    print(f"gridjax surface {args.name}: {out.n_cells} cells, {metric}; {res.message} after "
          f"{res.iterations} iterations{_shape_change(start, out)} "
          f"(on the surface); {seconds:.1f} s")
    print(quality.format_report(rep))
    wrote = []
    if args.out is not None:
        ext = os.path.splitext(args.out)[1].lower()
        gj.io.write(args.out, out, quality=ext != ".obj")     # OBJ holds no data
        wrote.append(args.out)
    if args.png is not None:
        from .. import plot
        plot.compare(start, out, args.png, titles=("start", "harmonic"),
                     suptitle=f"gridjax surface {args.name}: {metric}")
        wrote.append(args.png)
    if wrote:
        print("wrote " + ", ".join(wrote))
    ok = res.converged and rep["folded_cells"] == 0
    return EXIT_OK if ok else EXIT_NOT_CONVERGED


# -- the parser --------------------------------------------------------------
class _Parser(argparse.ArgumentParser):
    """Raises instead of printing the usage, so every error is one line."""

    def error(self, message):
        where = self.prog.partition(" ")[2]          # the command, after "gridjax "
        raise _UsageError(f"{where + ': ' if where else ''}{message} "
                          f"(see '{self.prog} --help')")


def _iterative_options(sp, what, adaptive=False, boundary=True):
    sp.add_argument("input", metavar="IN", help="input mesh file (.vtu, .msh, .vtk, ...)")
    sp.add_argument("output", metavar="OUT", help="output mesh file (format from the "
                    "extension)")
    sp.add_argument("--functional", default="harmonic", metavar="NAME",
                    help=("harmonic: adaptive harmonic (5.19)" if adaptive else
                          "harmonic: barrier harmonic (4.12)")
                    + "; energy_density: energy density from square/equilateral "
                    "targets (9.3)-(9.5)" + (" with the control metric of 9.5" if adaptive
                                             else "") + "; module:function or file.py:function: your own "
                    "density(J, gbar, detJ) for one simplex (or a gridjax Functional) "
                    "(default harmonic)")
    sp.add_argument("--solver", default="block_jacobi", metavar="NAME",
                    help="block_jacobi (default, the book's (4.14)), newton, bfgs, "
                    "lbfgs_optx, ncg, lbfgs (see gridjax.solvers.names())")
    sp.add_argument("--tol", type=float, default=1e-8,
                    help="scale-free residual tolerance (default 1e-8)")
    sp.add_argument("--max-iter", type=int, default=20_000,
                    help=f"{what} iterations at most (default 20000)")
    if boundary:      # untangle keeps the boundary where it is (it took and ignored this)
        sp.add_argument("--boundary", default="fixed", metavar="METHOD",
                        help="boundary nodes: fixed (default; also nodes the file marks "
                        "'fixed'), or slide along the boundary by project, oned, "
                        "constrained (A.1)-(A.4) or parametric (A.5) (Appendix; "
                        "block_jacobi only; the curves are the sides between corners, "
                        "straight or splines)")
    else:
        sp.set_defaults(boundary="fixed")
    sp.add_argument("--quiet", action="store_true", default=argparse.SUPPRESS, help="no progress line on stderr")


def _checkpoint_options(sp):
    sp.add_argument("--checkpoint", metavar="FILE", help="save the solver state to FILE "
                    "(.npz, atomically) every --checkpoint-every iterations and on Ctrl-C "
                    "(block_jacobi)")
    sp.add_argument("--checkpoint-every", type=int, default=1024, metavar="N",
                    dest="checkpoint_every", help="iterations between checkpoints (rounded "
                    "up to whole chunks of 64; default 1024)")
    sp.add_argument("--resume", action="store_true", help="continue from --checkpoint FILE "
                    "(same input and options; the result is bit-identical to an "
                    "uninterrupted run)")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="gridjax", description="Variational barrier grids with JAX.",
                epilog="exit codes: 0 success, 1 not converged or still folded, 2 bad "
                "input, 3 unexpected error, 4 the energy became NaN/inf (OUT holds the last "
                "finite iterate), 130 interrupted (OUT holds the last iterate)")
    p.add_argument("--debug", action="store_true",
                   help="show the traceback of an error")
    # also after the command (there it is the default=SUPPRESS options below, so
    # that a --quiet given before the command is not reset)
    p.add_argument("--quiet", action="store_true",
                   help="no progress line; commands that only print: nothing on stdout")
    # accepted after the command too, without overriding a --debug given before it
    dbg = _Parser(add_help=False)
    dbg.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                     help=argparse.SUPPRESS)
    # commands that only print take --quiet too: exit code only, nothing on stdout
    quiet = _Parser(add_help=False)
    quiet.add_argument("--quiet", action="store_true", default=argparse.SUPPRESS,
                       help="print nothing on stdout (the exit code tells)")
    sub = p.add_subparsers(dest="cmd", required=True, metavar="COMMAND")
    d = sub.add_parser("demo", parents=[dbg], help="untangle and optimise a TFI grid that folds",
                       description="Build the transfinite-interpolation grid of a built-in "
                       "domain (it folds on the default 'swan3'), untangle it (end of 4.5), "
                       "minimise the barrier harmonic functional (4.12) by the book's "
                       "block-Jacobi quasi-Newton (4.14), and write a before/after PNG "
                       "(folded cells in red), the energy history, a .vtu mesh and "
                       "summary.json.")
    d.add_argument("--domain", default="swan3",
                   help="built-in domain (see 'gridjax domains'); default swan3, the swan "
                   "with top y = 1 - 3x + 3x^2, whose TFI grid folds; a 3D block (e.g. "
                   "dented_cube, whose TFI grid folds) gives a hexahedral grid")
    d.add_argument("--shape", type=int, nargs="+", default=None, metavar="N",
                   help="nodes along xi and eta, I J (default 41 41); a 3D block: I J K "
                   f"(default {' '.join(map(str, DEMO_SHAPE_3D))})")
    d.add_argument("--out", default="gridjax-demo", help="output folder (default ./gridjax-demo)")
    d.add_argument("--max-iter", type=int, default=20_000, help="barrier iterations at most")
    d.add_argument("--tol", type=float, default=1e-8, help="scale-free residual tolerance")
    d.add_argument("--quiet", action="store_true", default=argparse.SUPPRESS, help="no progress line on stderr")
    d.set_defaults(func=demo)
    s = sub.add_parser("domains", parents=[dbg, quiet], help="list the built-in domains",
                       description="One line per built-in domain: its name, whether its "
                       "transfinite-interpolation start at --shape folds, and where it "
                       "comes from.")
    s.add_argument("--shape", type=int, nargs="+", default=None, metavar="N",
                   help="nodes of the TFI start checked for folds, I J (default 41 41) "
                   "or I J K (3D blocks too; they are checked at 17 17 17 otherwise)")
    s.set_defaults(func=domains_cmd)
    inf = sub.add_parser("info", parents=[dbg, quiet], help="summarise a mesh file",
                         description="Cells, nodes (fixed / movable), extent, folded cells "
                         "and min J, shape quality of IN. Exit 1 when it has folded cells.")
    inf.add_argument("input", metavar="IN", help="mesh file")
    inf.set_defaults(func=info_cmd)

    sm = sub.add_parser("smooth", parents=[dbg], help="optimise an unfolded mesh file",
                        description="Minimise a barrier functional over the movable nodes of "
                        "the unfolded mesh IN (boundary fixed) and write the result to OUT. "
                        "Exit 1 when the solver did not converge (OUT is still written).")
    _iterative_options(sm, "solver")
    _checkpoint_options(sm)
    sm.set_defaults(func=smooth_cmd)

    un = sub.add_parser("untangle", parents=[dbg], help="unfold a folded mesh file, then "
                        "optimise it",
                        description="Unfold IN by the regularisation of 4.5 (then, if it "
                        "stalls, Garanzha-Kaporin's), then minimise the barrier functional "
                        "unless --no-optimize, and write OUT. Exit 1 when the mesh is still "
                        "folded or the optimisation did not converge.")
    _iterative_options(un, "barrier", boundary=False)
    un.add_argument("--no-optimize", action="store_true",
                    help="stop as soon as the mesh is unfolded")
    un.set_defaults(func=untangle_cmd)

    ad = sub.add_parser("adapt", parents=[dbg], help="adapt an unfolded mesh file to a "
                        "control function",
                        description="Minimise the adaptive-harmonic functional (5.19) (or, "
                        "with --functional energy_density, the two-metric functional of 9.5) "
                        "for the control function f(x, y) -- f(x, y, z) on a hexahedral or "
                        "tetrahedral mesh -- given by --control, and write OUT.")
    _iterative_options(ad, "solver", adaptive=True)
    _checkpoint_options(ad)
    ad.add_argument("--control", required=True, metavar="EXPR",
                    help="f as an expression in x and y (and z in 3D) with jax.numpy "
                    "functions, e.g. "
                    "'tanh(20*(x-0.5))' or 'where(x < 0.5, 0, 1)'; allowed: "
                    + _allowed_names())
    ad.add_argument("--c-a", type=float, default=0.3, dest="c_a", metavar="C",
                    help="adaptation factor c_a of (5.18) (default 0.3)")
    ad.add_argument("--no-scale", dest="scale", action="store_false",
                    help="use f as given (by default f is scaled so that f_max - f_min is "
                    "the diagonal of the bounding box, 9.5)")
    ad.set_defaults(func=adapt_cmd)

    qu = sub.add_parser("quality", parents=[dbg, quiet], help="print the quality report of a mesh "
                        "file",
                        description="Print the per-cell quality measures of IN (angles, "
                        "shape 1/e (9.2), aspect ratio, skewness, orthogonality, conformality, "
                        "warping "
                        "(8.4), neighbour size ratio (1.1)) as min/q05/median/mean/q95/max; "
                        "for tetrahedra and hexahedra the measures of gridjax.quality3d "
                        "(mean ratio, condition number, ... (8.1, 8.4, 9.7)). "
                        "Exit 1 when the mesh has folded cells.")
    qu.add_argument("input", metavar="IN", help="mesh file")
    qu.add_argument("--png", metavar="PATH", help="write histograms of the measures")
    qu.add_argument("--json", metavar="PATH", help="write the report as JSON ('-': print it "
                    "instead of the table)")
    qu.add_argument("--map", metavar="PATH", help="write a picture of the mesh coloured by "
                    "--measure")
    qu.add_argument("--measure", default=None, metavar="NAME",
                    help="measure for --map (default shape; tetrahedra and hexahedra: "
                    "mean_ratio); J_min, the smallest corner Jacobian of each cell, works "
                    "for every mesh")
    qu.set_defaults(func=quality_cmd)

    su = sub.add_parser("surface", parents=[dbg], help="grid a ready-made surface (chapter 6)",
                        description="Build the start grid on a ready-made surface (boundary "
                        "nodes equally spaced in arc length; the sphere octant: three "
                        "quad blocks), minimise the harmonic functional of 6.2 in the "
                        "parameter plane with the surface metric (with --curvature C the "
                        "curvature-adapted metric of 6.3), print the quality measures "
                        "taken on the surface, and write the grid in space (--out: .vtu, "
                        ".msh, .obj, ...; with point data u, v and the quality measures) "
                        "and a before/after picture (--png). Exit 1 when the solver did "
                        "not converge.")
    su.add_argument("name", metavar="NAME", choices=SURFACES,
                    help="surface: " + ", ".join(SURFACES))
    su.add_argument("--shape", type=int, nargs=2, default=(17, 17), metavar=("I", "J"),
                    help="nodes along u and v (default 17 17; sphere_octant: N N, the "
                    "nodes per side of each of its three blocks)")
    su.add_argument("--curvature", type=float, default=None, metavar="C",
                    help="factor c of the curvature term c^2 n_a . n_b of 6.3 (nodes "
                    "gather where the surface bends; default: off)")
    su.add_argument("--out", metavar="FILE", help="write the grid (format from the "
                    "extension)")
    su.add_argument("--png", metavar="FILE", help="write a before/after picture in 3D")
    su.add_argument("--solver", default="block_jacobi", metavar="NAME",
                    help="block_jacobi (default), newton, ... (see gridjax.solvers.names())")
    su.add_argument("--tol", type=float, default=1e-8,
                    help="scale-free residual tolerance (default 1e-8)")
    su.add_argument("--max-iter", type=int, default=20_000,
                    help="solver iterations at most (default 20000)")
    su.add_argument("--quiet", action="store_true", default=argparse.SUPPRESS, help="no progress line on stderr")
    su.set_defaults(func=surface_cmd)
    return p


def _one_line(msg) -> str:
    return " ".join(str(msg).split())


def main(argv=None) -> int:
    """Run the command line ``argv`` (default ``sys.argv[1:]``); returns the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        args = build_parser().parse_args(argv)
    except _UsageError as exc:
        print(f"gridjax: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except SystemExit as exc:       # --help
        return exc.code if isinstance(exc.code, int) else EXIT_OK
    debug = bool(getattr(args, "debug", False))
    # a CLI run is short and compile-bound: the faster-compiling XLA CPU
    # emitters (gridjax._xla), unless the user chose, or JAX already started
    from .._xla import prefer_fast_compile
    prefer_fast_compile()
    import warnings

    from ..errors import ConvergenceWarning
    try:
        with warnings.catch_warnings():
            # the summary line and exit code 1 say "not converged": no Python
            # warning too (scoped: main() may run inside a caller's process)
            warnings.simplefilter("ignore", ConvergenceWarning)
            if getattr(args, "quiet", False) and args.cmd in ("domains", "info", "quality"):
                with open(os.devnull, "w") as null, contextlib.redirect_stdout(null):
                    return int(args.func(args))
            return int(args.func(args))
    except KeyboardInterrupt:
        print("gridjax: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:
        # stdout closed early (`gridjax domains | head`): not an error; keep the
        # interpreter's final flush from failing again
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OK
    except (GridError, OSError) as exc:
        error, code, msg = exc, EXIT_BAD_INPUT, _one_line(exc)
        if isinstance(exc, OSError):
            msg = _one_line(f"{exc.strerror or exc}"
                            + (f": {exc.filename}" if exc.filename else ""))
    except ImportError as exc:
        error, code = exc, EXIT_UNEXPECTED
        msg = _one_line(f"{exc} (pip install 'gridjax[all]')")
    except Exception as exc:  # noqa: BLE001 - the last resort: one line, exit 3
        error, code = exc, EXIT_UNEXPECTED
        msg = _one_line(f"unexpected {type(exc).__name__}: {exc}") + \
            ("" if debug else " (run with --debug for the traceback)")
    if debug:
        traceback.print_exception(error, file=sys.stderr)
    print(f"gridjax: error: {msg}", file=sys.stderr)
    return code
