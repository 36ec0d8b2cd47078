"""``optimize``: the solver registry and the one entry point of every solver
(with the implicit adjoint when its inputs are traced)."""
from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from ..mesh import Mesh
from ..errors import FoldedMeshError, GridError
from .result import OptimizeResult
from .block_jacobi import COLUMNS
from .drive import optimize_block_jacobi

from .gradient_based import (optimize_jaxopt_lbfgs, optimize_newton,  # noqa: E402
                             optimize_optimistix)
from . import adjoint  # noqa: E402
from .drive import solve_traced as _bj_traced  # noqa: E402
from .gradient_based import (_jaxopt_chunk, _optx_chunk, chunked_traced,  # noqa: E402
                             newton_traced)

_SOLVERS = {
    "block_jacobi": optimize_block_jacobi,
    "bfgs": optimize_optimistix("bfgs"),
    "lbfgs_optx": optimize_optimistix("lbfgs_optx"),
    "ncg": optimize_optimistix("ncg"),
    "newton": optimize_newton,
    # jaxopt (archived upstream) is imported only when "lbfgs" runs: no import
    # cost and no deprecation warning on ``import gridjax``
    "lbfgs": optimize_jaxopt_lbfgs,
}

#: the traceable loop of each solver (jax.jit around gj.optimize)
_TRACED = {
    "block_jacobi": _bj_traced,
    "newton": newton_traced,
    "bfgs": chunked_traced(_optx_chunk, solver_name="bfgs"),
    "lbfgs_optx": chunked_traced(_optx_chunk, solver_name="lbfgs_optx"),
    "ncg": chunked_traced(_optx_chunk, solver_name="ncg"),
    "lbfgs": chunked_traced(_jaxopt_chunk),
}


def names() -> list[str]:
    """Names of the installed solvers."""
    return sorted(_SOLVERS)


def resolve_solver(solver):
    """(label, driver, traceable loop) of a solver name or an optimistix minimiser;
    GridError for anything else."""
    if isinstance(solver, str) and solver in _SOLVERS:
        return solver, _SOLVERS[solver], _TRACED[solver]
    if not isinstance(solver, str):
        import optimistix as optx
        if isinstance(solver, optx.AbstractMinimiser):
            run = optimize_optimistix(solver)
            label = f"optimistix.{type(solver).__name__}"
            return label, run, chunked_traced(_optx_chunk, solver_name=solver)
    raise GridError(f"unknown solver {solver!r}; installed: {names()}, or an optimistix "
                    "minimiser instance (e.g. optimistix.BFGS(rtol=1e-8, atol=1e-8))")


def resolve_functional(functional):
    """``functional`` as a gridjax Functional: None is the harmonic one (4.12), a
    name of the CLI's ("harmonic", "energy_density") its default; GridError for
    anything else."""
    from .. import functionals as F
    functional = F.harmonic() if functional is None else functional
    if isinstance(functional, str):
        # the CLI's names, for a quick start: gj.optimize(mesh, "energy_density")
        named = {"harmonic": F.harmonic, "energy_density": F.energy_density}
        if functional not in named:
            raise GridError(f"unknown functional {functional!r}; by name: "
                            f"{', '.join(named)} (or a gridjax Functional)")
        functional = named[functional]()
    if not isinstance(functional, F.Functional):
        raise GridError(f"functional must be a gridjax Functional (gj.functionals.harmonic(), "
                        f"...), got {type(functional).__name__}")
    return functional


def optimize(mesh: Mesh, functional=None, solver: str = "block_jacobi", *,
             tol: float = 1e-8, max_iter: int = 50_000, **options) -> OptimizeResult:
    """Minimise ``functional`` (default: harmonic (4.12)) over the movable nodes;
    see :func:`run_optimize`.  A run that stops at ``max_iter`` warns
    (:class:`gridjax.errors.ConvergenceWarning`; ``res.status == "max_iter"``)."""
    res = run_optimize(mesh, functional, solver, tol=tol, max_iter=max_iter, **options)
    from .result import warn_if_max_iter
    warn_if_max_iter(res, f"gj.optimize(solver={solver!r})", tol, max_iter)
    return res


def run_optimize(mesh: Mesh, functional=None, solver: str = "block_jacobi", *,
                 tol: float = 1e-8, max_iter: int = 50_000, **options) -> OptimizeResult:
    """:func:`optimize` without the max_iter warning (for drivers that stop it on
    purpose: the host loop of ``adapt``, ``untangle``'s barrier stage).

    Minimise ``functional`` (default: harmonic (4.12)) over the movable nodes.

    The start must be unfolded (every active J_k > 0); a folded start raises
    :class:`gridjax.errors.FoldedMeshError` -- use :func:`untangle`.
    Differentiable: ``jax.grad`` of any function of ``res.mesh.points`` or
    ``res.energy`` reaches the mesh points (boundary, start) and the numbers of
    the functional (``c_a``, ``target``, control values and parameters,
    density parameters) by the implicit function theorem at the optimum
    (:mod:`gridjax.solvers.adjoint`); under ``jax.jit`` the solver runs as one
    traced loop.
    Convergence: the scale-free residual max_n |B_n^{-1} R_n| / h (the nodal
    quasi-Newton step measured in mean cell sizes h) falls below ``tol``.
    ``solver``: a name of :func:`names`, or an optimistix minimiser instance
    (``optimistix.BFGS(rtol=..., atol=...)``, ``LBFGS``, ``NonlinearCG``, ...): it
    runs on the block-scaled coordinates in chunks; its own tolerances end a
    chunk, ``tol`` on the scale-free residual ends the run
    (:func:`gridjax.solvers.gradient_based.optimize_optimistix`).
    Options of ``block_jacobi``: ``accept`` ("energy" | "barrier"),
    ``tau_max`` (1.0), ``chunk`` (iterations per jitted call), ``progress``
    (callable receiving a dict after each chunk), ``boundary`` (None/"fixed",
    "project", "oned", "constrained", "parametric" with curves derived from the
    mesh, or a ``gridjax.boundary.Boundary``: boundary nodes slide on their
    curves, the book's Appendix, (A.1)-(A.5); on a 3D mesh "project" or a
    ``gridjax.boundary.Surfaces``: nodes slide on planes / G(x) = 0).
    """
    if not isinstance(mesh, Mesh):
        raise GridError(f"optimize needs a gridjax Mesh, got {type(mesh).__name__}")
    solver, run, run_traced = resolve_solver(solver)
    functional = resolve_functional(functional)
    from ..errors import flag_arg
    from .drive import (check_checkpoint_path, check_count, check_movable, check_progress,
                        check_run_options)
    check_run_options(tol, max_iter)
    check_progress(options.get("progress"))
    # the options several solvers share, checked before any work (a bad
    # checkpoint path would otherwise fail only at the end of the run)
    for k in ("chunk", "cg_steps", "max_steps", "checkpoint_every"):
        if k in options:
            check_count(k, options[k])
    if options.get("checkpoint") is not None:
        check_checkpoint_path(options["checkpoint"])
    if "resume" in options:
        flag_arg("resume", options["resume"])
    b = options.get("boundary")
    if b is None or (isinstance(b, str) and b == "fixed"):   # b may be an object or array
        check_movable(mesh)
    import inspect
    params = inspect.signature(run).parameters
    unknown = sorted(set(options) - set(params))
    if unknown and not any(p.kind is p.VAR_KEYWORD for p in params.values()):
        raise GridError(f"solver {solver!r} has no option {unknown[0]!r}; its options: "
                        + ", ".join(k for k in params if k not in ("mesh", "functional")))
    if adjoint.is_traced(mesh.points, functional, getattr(mesh, "surface", None)):
        # jax.grad / jax.jit / jax.vmap: the implicit adjoint (gridjax.solvers.adjoint)
        def concrete(m, fn):
            return run(m, fn, tol=tol, max_iter=max_iter, **options)

        def traced(x0, prob, spec):
            return run_traced(x0, prob, spec, tol=tol, max_iter=max_iter, **options)

        return adjoint.optimize_differentiable(mesh, functional, solver, run=concrete,
                                               run_traced=traced, tol=tol,
                                               max_iter=max_iter, options=options)
    return run(mesh, functional, tol=tol, max_iter=max_iter, **options)
