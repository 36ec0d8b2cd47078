"""Untangling: from a folded grid to an unfolded one (end of 4.5), then the barrier.

Stage 0, the book's rule: in R and its derivatives J_k is replaced by
J~_k = max(J_k, eps) (the derivatives of J_k themselves are kept), with
eps = max(alpha S_neg / (N_neg + 0.01), eps_1) recomputed every iteration,
S_neg the doubled absolute area of the folded triangles and N_neg their number.

Stage 1, when stage 0 stalls (the number of folded simplices has not dropped
for ``patience`` iterations): Garanzha-Kaporin's smooth regularisation
chi(J, eps) = (J + sqrt(J^2 + eps^2)) / 2 in the denominator with an area term,
eps driven to 0 by their rule (Garanzha et al., "Foldover-free maps in 50 lines
of code", 2021), in coordinates scaled to unit mean simplex area.

Stage 2: the pure barrier minimisation of the requested functional.
"""
from __future__ import annotations

import dataclasses

import time
from functools import lru_cache

import jax.numpy as jnp
import numpy as np

from .. import assemble as asm
from ..cells import host_jacobians
from ..errors import GridError, OptionError
from ..mesh import Mesh
from ..errors import NonFiniteEnergyError
from .block_jacobi import COLUMNS, run_chunk
from .drive import DEFAULT_CHUNK, Interrupted, _history, iterate
from .driver import Chunk, run_chunks
from .result import OptimizeResult, concat_history, warn_if_max_iter


@lru_cache(maxsize=None)
def gk_density(base, theta):
    """(1 - theta) base(J) + theta (det J^2 + 1) / chi(det J): hashable per base."""
    from ..functionals.densities import det_small

    from ..functionals.densities import takes_params

    if takes_params(base):
        def density(J, gbar, detJ, params):
            dj = det_small(J)
            return (1.0 - theta) * base(J, gbar, detJ, params) + theta * (dj * dj + 1.0) / detJ
    else:
        def density(J, gbar, detJ):
            dj = det_small(J)
            return (1.0 - theta) * base(J, gbar, detJ) + theta * (dj * dj + 1.0) / detJ
    density.__name__ = f"gk_{getattr(base, '__name__', 'density')}"
    density.entrywise = getattr(base, "entrywise", False)   # det_small takes both forms
    return density


def _check_boundary_polygon(mesh):
    """BoundaryError, at once, when fixed boundary edges cross each other: no
    position of the interior nodes unfolds such a grid (a jagged contour sampled
    with too few nodes; measured: untangle spent 90 s before 'could not unfold')."""
    from ..cells import boundary_crossings
    from ..errors import BoundaryError
    c = boundary_crossings(mesh)
    c = c[mesh.fixed[c].all(axis=1)] if c.size else c
    if not c.size:
        return
    a0, a1, b0, b1 = (int(v) for v in c[0])
    p = mesh.points
    raise BoundaryError(
        f"the fixed boundary crosses itself: boundary edge {a0}-{a1} crosses edge "
        f"{b0}-{b1} near {np.round((p[a0] + p[a1]) / 2, 6).tolist()} ({len(c)} crossing "
        "pair(s) in all), so no unfolded grid exists with these boundary nodes. Sample "
        "the boundary with more nodes (a larger shape), simplify the contour first "
        "(e.g. shapely's simplify(tol, preserve_topology=True)), choose other corners, "
        "or let those boundary nodes slide")


def _chi(D, eps):
    return 0.5 * (D + np.sqrt(D * D + eps * eps))


def _warns_at_max_iter(fn):
    """Warn (ConvergenceWarning) when the barrier stage stopped at barrier_iter."""
    import functools
    import inspect
    sig = inspect.signature(fn)

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        try:
            b = sig.bind(*args, **kwargs)
        except TypeError as e:           # e.g. a misspelt option: name it
            raise OptionError(f"untangle: {e}; its options: "
                              + ", ".join(k for k in sig.parameters if k != "mesh")) from None
        res = fn(*args, **kwargs)
        b.apply_defaults()
        warn_if_max_iter(res, "gj.untangle", b.arguments["tol"],
                         b.arguments["barrier_iter"], limit="barrier_iter")
        return res
    return wrapper


@_warns_at_max_iter
def untangle(mesh: Mesh, functional=None, *, alpha: float = 0.5, eps1: float | None = None,
             max_iter: int = 5000, patience: int = 300, gk_outer: int = 200,
             gk_inner: int = 40, theta: float = 1.0 / 128, optimize: bool = True,
             tol: float = 1e-8, barrier_iter: int = 10_000, method: str = "auto",
             solver: str = "auto", progress=None) -> OptimizeResult:
    """Unfold ``mesh`` and (``optimize=True``) finish with the barrier solver.

    The history holds every iteration of every stage, with ``folded`` (active
    simplices with J <= 0) and ``stage`` (0 book, 1 Garanzha-Kaporin, 2 barrier).
    ``converged`` is True when the final grid is unfolded and (if optimised) the
    barrier stage converged.  ``method``: "auto" (book, then Garanzha-Kaporin if
    the book's rule stalls), "book" or "gk" (one stage only).  ``solver`` runs
    the barrier stage (any name of ``gridjax.solvers.names()``); "auto":
    "newton", but "block_jacobi" where the functional has a frozen metric (a
    control function with the book's frozen metric, a surface).  Measured:
    untangling the 65^2 swan3 TFI grid, the barrier stage to tol 1e-8 takes
    26 Newton iterations, 1.3 s for the whole call, where
    block-Jacobi stops at 10 000 iterations unconverged, 9.3 s; with a frozen
    control metric Newton's model misses the metric's change and can stall
    where block-Jacobi converges.
    """
    from .api import run_optimize as _optimize
    from .api import resolve_functional, resolve_solver
    from ..errors import choice_arg, flag_arg
    from .drive import (finite_real, check_count, check_movable, check_progress,
                        check_run_options, check_scale)
    if not isinstance(mesh, Mesh):
        raise GridError(f"untangle needs a gridjax Mesh, got {type(mesh).__name__}")
    if not finite_real(alpha) or not 0.3 <= alpha <= 0.7:
        raise GridError(f"alpha must be a number in [0.3, 0.7] (4.5), got {alpha!r}")
    if eps1 is not None and (not finite_real(eps1) or eps1 <= 0):
        raise GridError(f"eps1 must be a finite number > 0 (or None: 1e-3 of the mean "
                        f"cell measure), got {eps1!r}")
    if not finite_real(theta) or not 0 < theta < 1:
        raise GridError(f"theta must be a number in (0, 1) (the weight of the "
                        f"Garanzha-Kaporin term), got {theta!r}")
    choice_arg("method", method, ("auto", "book", "gk"))
    flag_arg("optimize", optimize)
    check_run_options(tol, max_iter)
    check_run_options(tol, barrier_iter)
    for name, v in (("patience", patience), ("gk_outer", gk_outer), ("gk_inner", gk_inner)):
        check_count(name, v)
    check_progress(progress)
    if not (isinstance(solver, str) and solver == "auto"):
        resolve_solver(solver)          # a bad name fails now, not after untangling
    check_movable(mesh)
    _check_boundary_polygon(mesh)
    functional = resolve_functional(functional)
    t0 = time.perf_counter()
    prob, spec = asm.build(mesh, functional)
    x = asm.device_array(mesh.points)
    J0 = host_jacobians(x, prob.nodes)
    check_scale(J0, mesh.dim)
    scale = float(np.mean(np.abs(J0))) if J0.size else 1.0
    eps1 = 1e-3 * scale if eps1 is None else eps1
    parts = []

    # -- stage 0: the book's regularisation ---------------------------------
    def stalled(h):
        f = h[:, 5]
        if f.size <= patience:
            return False
        return f[-patience:].min() >= f[:-patience].min()

    if method != "gk":
        try:
            x, _, _, n0, unfolded, _, h0 = iterate(
                x, prob, spec, max_iter=max_iter, tol=0.0, accept="book", mode="book",
                eps_rule="book", alpha=alpha, eps1=eps1, tau=0.5, tau_max=1.0,
                progress=progress, stage=0, stop=stalled)
        except (Interrupted, NonFiniteEnergyError) as exc:
            return _fault(mesh, exc, parts, 1.0, 0, t0)
        parts.append(h0)
    unfolded = float(np.min(host_jacobians(x, prob.nodes))) > 0 if prob.nodes.shape[0] else True

    # -- stage 1: Garanzha-Kaporin, if the book's rule stalled ----------------
    if not unfolded and method != "book":
        s = np.sqrt(scale)                   # unit mean |J| in scaled coordinates
        xs = x / s
        gk_spec = dataclasses.replace(spec, density=gk_density(spec.density, theta))
        gk_prob = prob._replace(h=prob.h / s)
        J = host_jacobians(xs, prob.nodes)
        eps = float(np.sqrt(1e-12 + 0.04 * min(J.min(), 0.0) ** 2))
        E_prev = float(asm.energy(xs, gk_prob, gk_spec, None, "chi", eps)) \
            if not spec.has_control else None
        out = _gk_stage(xs, gk_prob, gk_spec, prob.nodes, eps, E_prev, gk_outer, gk_inner,
                        progress)
        xs = out.x
        parts.append(_history([out.rows], 1))
        if out.status in ("interrupted", "nonfinite"):
            return _stage_fault(mesh, out, parts, s, 1, t0)
        # unscaling moves every coordinate by up to an ulp: the fixed nodes come
        # back bit-identical, so meshes joined along a boundary still match
        x = jnp.where(jnp.asarray(mesh.fixed)[:, None], jnp.asarray(mesh.points), xs * s)
        unfolded = float(np.min(host_jacobians(x, prob.nodes))) > 0

    hist = concat_history(parts)
    out = mesh.with_points(np.asarray(x))
    n = len(hist["energy"])
    if not unfolded:
        return OptimizeResult(out, False, n, hist, "could not unfold the grid",
                              "untangle", time.perf_counter() - t0, "folded")
    if not optimize:
        return OptimizeResult(out, True, n, hist, "unfolded", "untangle",
                              time.perf_counter() - t0, "unfolded")
    if solver == "auto":      # a frozen metric (see the docstring): block-Jacobi
        solver = "block_jacobi" if asm.has_frozen_metric(prob, spec) else "newton"
    try:
        res = _optimize(out, functional, solver=solver, tol=tol, max_iter=barrier_iter,
                        progress=progress)
    except NonFiniteEnergyError as exc:
        if exc.result is not None:
            r = exc.result
            exc.result = OptimizeResult(r.mesh, False, n + r.iterations,
                                        concat_history(parts + [r.history]),
                                        "unfolded, then " + r.message, "untangle",
                                        time.perf_counter() - t0, "nonfinite")
            exc.iteration = None if exc.iteration is None else n + exc.iteration
        raise
    hist = concat_history(parts + [res.history])
    msg = "unfolded, then " + (f"interrupted at iteration {n + res.iterations}"
                               if res.status == "interrupted" else res.message)
    return OptimizeResult(res.mesh, res.converged, n + res.iterations, hist,
                          msg, "untangle", time.perf_counter() - t0, res.status)


def _gk_stage(xs, prob, spec, nodes, eps, E_prev, outer, inner, progress):
    """Garanzha-Kaporin's outer loop on the common driver: one chunk = ``inner``
    block-Jacobi iterations on chi(J, eps), then their eps update (mu, sigma);
    the run ends when every simplex is unfolded (``converged``) or after
    ``outer`` chunks."""
    dt = xs.dtype
    args = dict(chunk=DEFAULT_CHUNK, accept="energy", mode="chi", eps_rule="fixed",
                bspec=None, bdata=None)
    consts = (jnp.asarray(0.0, dt), jnp.asarray(1.0, dt))        # tol, tau_max
    eps_col = COLUMNS.index("eps")

    def step(xs, carry, left):
        eps, E_prev = carry
        x1, _, _, it, _, _, h = run_chunk(
            xs, jnp.asarray(0.5, dt), prob, spec, jnp.asarray(min(inner, left)), *consts,
            jnp.asarray(eps, dt), jnp.asarray(0.5, dt), jnp.asarray(0.0, dt), **args)
        it = int(it)
        rows = np.array(h)[:it]
        rows[:, eps_col] = eps
        J = host_jacobians(x1, nodes)
        if J.min() > 0:
            return Chunk(x1, carry, it, True, False, rows)
        metric = asm.nodal_metric(x1, prob, spec)
        E = float(asm.energy(x1, prob, spec, metric, "chi", eps))
        E_prev = E if E_prev is None else E_prev
        sigma = max(1.0 - E / E_prev, 0.1)
        mu = (1.0 - sigma) * _chi(J.min(), eps)
        eps = 2.0 * np.sqrt(mu * (mu - J.min())) if J.min() < mu else 1e-10
        return Chunk(x1, (eps, E), it, False, False, rows)

    return run_chunks(step, xs, (eps, E_prev), max_iter=outer * inner,
                      n_columns=len(COLUMNS), progress=progress, stage=1)


def _stage_fault(mesh, out, parts, scale, stage, t0):
    """:func:`_fault` for a stage run on the driver (its Outcome, not an exception);
    ``parts[-1]`` is the stage's history."""
    state = (out.x, None, None, out.done, parts[-1])
    if out.status == "interrupted":
        return _fault(mesh, Interrupted(state), parts[:-1], scale, stage, t0)
    k = out.bad_row
    exc = NonFiniteEnergyError(
        f"the energy became non-finite ({parts[-1]['energy'][k]}) at iteration {k} (stage "
        f"{stage}); the grid of the last finite state is kept -- check the control "
        "function / functional for NaN there", iteration=k, state=state)
    return _fault(mesh, exc, parts[:-1], scale, stage, t0)


def _fault(mesh, exc, parts, scale, stage, t0):
    """The result of an untangling stage stopped by Ctrl-C (returned) or by a
    non-finite energy (raised, with ``.result``): the last iterate, still folded."""
    x, _, _, _, h = exc.state
    hist = concat_history(parts + [h])
    n = len(hist["energy"])
    out = mesh.with_points(np.where(mesh.fixed[:, None], mesh.points,
                                    np.asarray(x) * scale))   # fixed nodes exact
    from ..cells import count_folded
    folded = count_folded(out, active_only=True)
    if isinstance(exc, Interrupted):
        return OptimizeResult(out, False, n, hist, f"interrupted at iteration {n} (stage "
                              f"{stage}, {folded} simplices still folded)", "untangle",
                              time.perf_counter() - t0, "interrupted")
    k = len(concat_history(parts)["energy"]) if parts else 0
    exc.iteration = None if exc.iteration is None else k + exc.iteration
    exc.result = OptimizeResult(out, False, n, hist, str(exc), "untangle",
                                time.perf_counter() - t0, "nonfinite")
    raise exc
