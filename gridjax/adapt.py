"""Adaptation to a control function or to a host solution (5.3.3, 9.5).

``gj.adapt(mesh, control=f, c_a=0.3)`` builds the adaptive-harmonic functional
(5.19) -- or the two-metric energy-density functional of 9.5 with
``functional="energy_density"`` and a ``target`` -- and minimises it with the
barrier solvers, so every iterate stays unfolded.

The control function comes in three forms:

* a JAX callable ``f(points) -> (n,)`` or ``(n, q)`` (analytic f).  With the
  book's ``metric="frozen"`` every block-Jacobi iteration is one pass of the
  loop of 5.3.3 -- recompute f at the nodes, its nodal derivatives (5.3.4),
  one quasi-Newton step with barrier step halving -- inside one jitted
  ``while_loop``; with ``metric="consistent"`` f moves with the nodes and
  autodiff differentiates through it (a true minimisation);
* nodal values ``(n,)`` / ``(n, q)`` attached to the nodes;
* ``host=`` a Python callable ``host(mesh) -> nodal values`` (e.g. a solver of
  the user's equation on the current grid, :mod:`gridjax.fem`), called again
  after every ``host_every`` solver iterations: the r-refinement loop of
  5.3.3 and chapter 12.  A host written in JAX and traceable in the points
  can instead be passed as ``control=lambda x: ...``, which runs the whole
  loop jitted.

A vector control (n, q) gives the graph surface of (f_1, ..., f_q) with one
factor c_i per component (9.5: gbar_11 = 1 + sum_i c_i^2 (f_i)_x^2, ...).
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import jax.numpy as jnp
import numpy as np

from . import functionals as F
from .errors import GridError, NonFiniteError, ShapeError
from .mesh import Mesh
from .solvers.api import run_optimize as optimize
from .solvers.result import warn_if_max_iter
from .solvers.result import OptimizeResult, concat_history

FUNCTIONALS = ("harmonic", "energy_density")


@dataclass(repr=False)
class AdaptResult(OptimizeResult):
    """An :class:`OptimizeResult` plus the control on the final grid.

    control_values: nodal control values on ``mesh`` ((n,) or (n, q)): f at
                    the final nodes, the last host solution, or the given values;
    host_evaluations: how many times ``host`` was called (0 without a host).
    """

    control_values: np.ndarray | None = None
    host_evaluations: int = 0


def adaptive_functional(control, c_a=0.3, *, functional="harmonic", target=None,
                        scale=True, metric="frozen", control_params=None) -> F.Functional:
    """The functional ``adapt`` minimises: (5.19), or (9.5) with targets, or a
    user's :class:`~gridjax.functionals.Functional` (e.g. from
    :func:`gridjax.functionals.custom`) given the control, c_a and metric."""
    if isinstance(functional, F.Functional):
        return functional.replace(control=control, c_a=c_a, scale=scale, metric=metric,
                                  control_params=control_params,
                                  target=functional.target if target is None else target)
    if not isinstance(functional, str):
        raise GridError(f"functional must be one of {FUNCTIONALS} or a Functional, got "
                        f"{type(functional).__name__}")
    if functional == "harmonic":
        if target is not None:
            raise GridError("target shapes need functional='energy_density' (9.5)")
        return F.adaptive(control, c_a, scale=scale, metric=metric,
                          control_params=control_params)
    if functional == "energy_density":
        return F.energy_density(target, control=control, c_a=c_a, scale=scale, metric=metric,
                                control_params=control_params)
    raise GridError(f"functional must be one of {FUNCTIONALS} or a Functional, got "
                    f"{functional!r}")


def _host_values(host, mesh, k):
    """Call the host solver on ``mesh`` and validate its nodal values."""
    try:
        out = host(mesh)
    except GridError:
        raise
    except Exception as e:  # noqa: BLE001 - a user's solver fails in many ways
        raise GridError(f"host evaluation {k} failed ({type(e).__name__}: {e})") from e
    try:
        f = np.asarray(out, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ShapeError(f"host evaluation {k} returned {type(out).__name__}, not nodal "
                         f"values convertible to real numbers ({e})") from None
    n = mesh.n_nodes
    if f.ndim not in (1, 2) or f.shape[0] != n:
        raise ShapeError(f"host evaluation {k} returned shape {f.shape}; expected "
                         f"({n},) or ({n}, q) nodal values")
    bad = ~np.isfinite(f.reshape(n, -1)).all(axis=1)
    if bad.any():
        raise NonFiniteError(f"host evaluation {k} returned a non-finite value at node "
                             f"{int(np.flatnonzero(bad)[0])}")
    return f


def adapt(mesh: Mesh, control=None, c_a=0.3, *, host=None, host_every: int = 1,
          functional="harmonic", target=None, metric: str = "frozen", control_params=None,
          scale: bool = True, boundary="fixed", solver: str = "block_jacobi",
          tol: float = 1e-8, max_iter: int = 50_000, progress=None,
          **options) -> AdaptResult:
    """Adapt ``mesh`` to a control function (5.3.3): minimise (5.19) or (9.5).

    ``control``: JAX callable of the points or nodal values (see the module
    docstring); ``host``: ``host(mesh) -> nodal values``, re-evaluated every
    ``host_every`` iterations until the grid is converged for the host
    solution on it (or ``max_iter`` solver iterations in all).  ``c_a``:
    scalar or one factor per component.  ``boundary``: "fixed" or a boundary
    redistribution method passed to the solver.  ``scale``: scale each f_i so
    that f_max - f_min equals the bounding-box diagonal before c_a (9.5).
    ``control_params=p``: the control is ``f(points, p)``, p data (no
    recompilation for new values, differentiable).  ``functional``: "harmonic",
    "energy_density" or a :class:`~gridjax.functionals.Functional` (a custom
    density).  The start must be unfolded (use :func:`gridjax.untangle`); the
    input mesh is not modified.

    Differentiable: ``jax.grad`` of a function of ``res.mesh.points`` with
    respect to ``c_a``, ``control_params``, the mesh points or nodal control
    values flows through the implicit function theorem at the adapted grid
    (the fixed point of the frozen metric, or the consistent minimiser); see
    :mod:`gridjax.solvers.adjoint`.
    """
    if not isinstance(mesh, Mesh):
        raise GridError(f"adapt needs a gridjax Mesh, got {type(mesh).__name__}")
    if (control is None) == (host is None):
        raise GridError("adapt needs exactly one of control= (callable or nodal "
                        "values) and host= (a callable of the mesh)")
    if host is not None and not callable(host):
        raise GridError("host must be a callable host(mesh) -> nodal values")
    from .assemble import check_c_a
    from .mesh import is_traced
    from .solvers.drive import check_count
    check_count("host_every", host_every)
    if not is_traced(c_a):       # a traced c_a (jax.grad/jit) is checked by its caller
        check_c_a(c_a)           # before the first host evaluation; its length in build
    from .boundary import Boundary, Surfaces
    if boundary is not None and not isinstance(boundary, (str, Boundary, Surfaces)):
        raise GridError(f"boundary must be None, a method name or a gridjax.boundary "
                        f"Boundary/Surfaces, got {type(boundary).__name__}")
    if boundary not in (None, "fixed"):
        options["boundary"] = boundary
    t0 = time.perf_counter()
    if host is None:
        fun = adaptive_functional(control, c_a, functional=functional, target=target,
                                  scale=scale, metric=metric, control_params=control_params)
        res = optimize(mesh, fun, solver, tol=tol, max_iter=max_iter,
                       progress=progress, **options)
        if callable(control):
            fv = fun.control_fn(jnp.asarray(res.mesh.points))
        else:
            fv = control
        if not is_traced(fv):
            fv = np.array(fv, dtype=np.float64)
        out = AdaptResult(mesh=res.mesh, converged=res.converged,
                          iterations=res.iterations, history=res.history,
                          message=res.message, solver=res.solver,
                          seconds=time.perf_counter() - t0, status=res.status,
                          energy=res.energy, control_values=fv)
        warn_if_max_iter(out, "gj.adapt", tol, max_iter)
        return out
    if metric != "frozen":
        raise GridError("a host solution gives nodal values: use metric='frozen'")
    out = _host_loop(mesh, host, c_a, int(host_every), functional, target, scale,
                     solver, tol, max_iter, progress, options, t0)
    warn_if_max_iter(out, "gj.adapt(host=...)", tol, max_iter)
    return out


def _history_rows(hist):
    """A solver's history dict as the driver's rows (its COLUMNS; NaN where absent)."""
    from .solvers.block_jacobi import COLUMNS
    n = len(hist.get("energy", ()))
    return np.stack([np.asarray(hist[c], np.float64) if c in hist else np.full(n, np.nan)
                     for c in COLUMNS], axis=1).reshape(n, len(COLUMNS))


def _host_loop(mesh, host, c_a, every, functional, target, scale, solver, tol,
               max_iter, progress, options, t0):
    """f <- host(grid); ``every`` solver iterations with f frozen at the nodes; repeat.

    One host evaluation and its solver run are one chunk of the common driver
    (:func:`gridjax.solvers.driver.run_chunks`): progress after each, Ctrl-C in
    the host or in the solver returns the last grid with ``status="interrupted"``,
    a NaN energy raises :class:`~gridjax.errors.NonFiniteEnergyError` whose
    ``.result`` holds the last finite grid and the whole history.
    """
    from .errors import NonFiniteEnergyError
    from .solvers.block_jacobi import COLUMNS
    from .solvers.driver import Chunk, run_chunks
    parts, state = [], {"k": 0, "f": None, "message": "", "error": None}

    def step(x, carry, left):
        m = mesh.with_points(x)
        f = _host_values(host, m, state["k"])
        state["k"] += 1
        fun = adaptive_functional(f, c_a, functional=functional, target=target,
                                  scale=scale)
        try:
            res = optimize(m, fun, solver, tol=tol, max_iter=min(every, left), **options)
        except NonFiniteEnergyError as exc:
            state["error"] = exc
            r = exc.result
            if r is None:
                raise
            parts.append(r.history)
            return Chunk(np.asarray(r.mesh.points), carry, max(r.iterations, 1), False,
                         False, _history_rows(r.history), nonfinite=True)
        state["f"], state["message"] = f, res.message
        parts.append(res.history)
        return Chunk(np.asarray(res.mesh.points), carry, res.iterations, res.converged,
                     res.status == "stalled", _history_rows(res.history),
                     {"host_evaluations": state["k"]},
                     interrupted=res.status == "interrupted")

    out = run_chunks(step, np.asarray(mesh.points), (), max_iter=max_iter,
                     n_columns=len(COLUMNS), progress=progress, t0=t0)
    k, hist = state["k"], concat_history(parts)
    m = mesh.with_points(out.x)
    msg = {"converged": "converged", "max_iter": "max_iter reached",
           "stalled": f"stalled after {k} host evaluations: {state['message']}",
           "interrupted": f"interrupted after {k} host evaluations at iteration {out.done}",
           "nonfinite": f"the energy became non-finite after {k} host evaluations"}[out.status]
    result = AdaptResult(mesh=m, converged=out.status == "converged", iterations=out.done,
                         history=hist, message=msg, solver=solver,
                         seconds=time.perf_counter() - t0, status=out.status,
                         control_values=state["f"], host_evaluations=k)
    if out.status == "nonfinite":
        exc = state["error"] or NonFiniteEnergyError(msg)
        exc.result, exc.iteration = result, out.bad_row
        raise exc
    return result


__all__ = ["adapt", "adaptive_functional", "AdaptResult", "FUNCTIONALS"]
