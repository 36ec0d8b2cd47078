"""Gradients through the optimised grid: one implicit adjoint for every solver.

``gj.optimize`` (and so ``gj.adapt``) is differentiable in everything that
enters the mesh points (boundary, start) and the functional's numbers (the
leaves of the :class:`gridjax.functionals.Functional` pytree: ``c_a``,
``target``, nodal control values, ``control_params``, density ``params``).
At the optimum x* the residual vanishes on the movable nodes,

    G(x*, theta) = dI/dx (x*; gbar(x*), theta) = 0,

with the adaptive metric evaluated at x* (for the book's frozen metric this is
the fixed point of the loop of 5.3.3, not a minimiser; for the consistent one
the gradient of one fixed energy).  The implicit function theorem gives, for a
cotangent g of x*,

    (dG/dx)^T lambda = g,        theta_bar = -(dG/dtheta)^T lambda,

in the style of optimistix's ``ImplicitAdjoint``: the solver's own iterations
are never differentiated.  dG/dx is applied matrix-free by autodiff and
preconditioned by the nodal d x d blocks; it is symmetric (CG) unless a frozen
metric moves with x (GMRES).  The fixed nodes of x* are the fixed nodes of
the start, so their cotangent passes straight through, plus what G's
dependence on them adds.  The optimum does not depend on the interior start
points (their cotangent is zero) -- except, with the consistent metric, through
the 9.5 scaling that is evaluated once on the start grid, which is included.

With a sliding boundary (the Appendix's methods) the fixed point is the
method's own: G = R on the interior rows and the method's step on the sliding
rows (``gridjax.boundary.methods.fixed_point_step``), differentiated the same
way (:func:`_backward_sliding`); curves derived from the mesh are rebuilt as
the splines through the start's nodes, so they follow a boundary deformation.
In 3D (:class:`gridjax.boundary.Surfaces`, "project") the sliding rows are the
tangent step of :func:`gridjax.boundary.surfaces3d.plan3` -- zero exactly where
the residual is normal to the node's surface(s) and the node lies on them, the
constrained minimiser -- and planes derived from the mesh are the
least-squares planes through the start's face nodes
(:func:`gridjax.boundary.surfaces3d.surfaces_through3`): exact for a
deformation that keeps each face planar.
Under ``jax.grad`` only: the boundary set-up is NumPy, so ``jax.jit`` refuses.

If the forward solve did not converge, or the adjoint linear solve does not
reach its tolerance, the gradient is NaN (never a silently wrong number) and
``res.status`` / a warning says why.

Under ``jax.jit`` the forward solve is the solver's traceable loop (no
progress, checkpoints or Ctrl-C: those need Python between chunks); outside a
``jit`` it is the ordinary driver, so ``jax.grad`` of a function of
``gj.optimize(...)`` runs the very iterations a plain call would.
"""
from __future__ import annotations

import time
import warnings
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from .. import assemble as asm
from ..errors import GridError
from ..mesh import is_traced  # noqa: F401  (also gj.solvers.adjoint.is_traced)
from . import krylov
from .block_jacobi import _block_solve
from .result import OptimizeResult

#: relative residual the adjoint linear solve must reach, else the gradient is NaN
ADJOINT_RTOL = 1e-8


def fixed_point_residual(x, prob, spec):
    """G(x) = dI/dx at x with the metric evaluated at x (zero on fixed rows)."""
    metric = asm.nodal_metric(x, prob, spec)
    g = jax.grad(asm.energy)(x, prob, spec, metric)
    return jnp.where(prob.movable[:, None], g, 0.0)


def _transposed_solve(vjp_x, g, mov, M, symmetric):
    """lambda with (dG/dx)^T lambda = g on the rows ``mov`` (identity on the
    others, which keeps the operator non-singular), preconditioned by ``M``;
    (lambda, relative true residual).  ``vjp_x``: the transposed linear map of
    G at x (``jax.vjp``'s, returning a 1-tuple).

    CG when dG/dx is symmetric, else GMRES(200) (at 41^2 with a steep front
    GMRES(60) stalls near 1e-9, measured with the frozen metric, c_a = 0.3,
    width 0.02).  Both are :mod:`gridjax.solvers.krylov`'s: the operator -- a
    second-derivative program of the energy -- is compiled once, not at every
    call site of a textbook solver (measured in that module's docstring).
    """
    g = jnp.where(mov, g, 0.0)
    A = lambda v: jnp.where(mov, vjp_x(v)[0], v)  # noqa: E731
    n = g.size
    if symmetric:
        lam, rel = krylov.cg(A, g, M, tol=1e-13, maxiter=10 * n)
    else:
        lam, rel = krylov.gmres(A, g, M, tol=1e-13, maxiter=20 * n, restart=200)
    # the rows off ``mov`` solve lam = g = 0 exactly (G is zero there, so they
    # do not enter the other rows): masking them does not change the residual
    return jnp.where(mov, lam, 0.0), rel


def _adjoint_solve(x, prob, spec, g, symmetric):
    """lambda with (dG/dx)^T lambda = g on the movable rows; (lambda, relative residual)."""
    mov = prob.movable[:, None]
    metric = asm.nodal_metric(x, prob, spec)
    _, _, B = asm.energy_residual_blocks(x, prob, spec, metric)
    M = lambda v: jnp.where(mov, _block_solve(B, v), v)  # noqa: E731
    _, vjp_x = jax.vjp(lambda y: fixed_point_residual(y, prob, spec), x)
    return _transposed_solve(vjp_x, g, mov, M, symmetric)


@partial(jax.jit, static_argnames=("symmetric",))
def _backward(start, functional, x, conv, g, *, symmetric):
    """Cotangents of the start mesh's points and of the functional's leaves.

    Jitted once per topology and functional code (both pytrees with static
    structure), so repeated gradients reuse one program.
    """
    mov = start.movable[:, None]

    def G(pts, th):
        prob, spec = asm.build(_with(start, pts, th[1]), th[0])
        return fixed_point_residual(jnp.where(mov, x, pts), prob, spec)

    theta = (functional, getattr(start, "surface", None))
    prob, spec = asm.build(start, functional)
    lam, rel = _adjoint_solve(x, prob, spec, g, symmetric)
    _, vjp = jax.vjp(G, start.points, theta)
    pbar, thbar = vjp(-lam)
    ok = conv & (rel < ADJOINT_RTOL)
    nan = jnp.where(ok, 1.0, jnp.nan)
    pbar = (pbar + jnp.where(mov, 0.0, g)) * nan
    thbar = jax.tree_util.tree_map(lambda a: a * nan, thbar)
    return pbar, thbar, ok, rel


@jax.jit
def _energy_of(mesh, functional):
    """I^h of ``mesh``'s points, its metric evaluated there: one program, not op
    by op on the tracers of ``jax.grad`` (~50 small compiles per new shape)."""
    prob, spec = asm.build(mesh, functional)
    x = mesh.points
    return asm.energy(x, prob, spec, asm.nodal_metric(x, prob, spec))


def _with(mesh, points, surface):
    """``mesh`` with new points and (on a SurfaceMesh) a new surface: the
    surface's parameters are differentiated like the functional's numbers."""
    if surface is not None:
        mesh = mesh.with_surface(surface)
    return mesh.with_points(points)


def _snapped(bspec, bdata, points):
    """Every segment node moved onto its curve (traceable: ``boundary.snap``);
    in 3D every sliding node onto its surfaces."""
    from ..boundary.measures import _snap_points
    from ..boundary.surfaces3d import BSpec3, onto_surfaces
    if isinstance(bspec, BSpec3):
        return onto_surfaces(bspec, bdata, points)
    y = points
    for (K, _), d in zip(bspec.kernels, bdata["segs"]):
        y = y.at[d["all"]].set(_snap_points(K, d["curve"], y[d["all"]]))
    return y


@partial(jax.jit, static_argnames=("keep", "bspec", "derived"))
def _backward_sliding(work, functional, keep, bspec, bdata, derived, slide, x, conv, g,
                      points):
    """:func:`_backward` for a sliding boundary (the Appendix's methods).

    The fixed point is G(x) = 0 with G = R on the interior movable rows and, on
    the sliding rows, the method's step at factor 1 from the state of x
    (``boundary.fixed_point_step``: zero exactly at the method's fixed point).
    The start enters through the curves (rebuilt as splines through the start's
    nodes when they were derived from the mesh), the snapped fixed nodes and
    the functional; the sliding nodes' start positions do not matter.
    """
    from ..boundary.methods import curves_through, fixed_point_step, keep_simplices
    from ..boundary.surfaces3d import BSpec3, surfaces_through3
    from .block_jacobi import solve_blocks
    mov_n = np.asarray(work.movable)
    mov, sl, inner = mov_n[:, None], slide[:, None], (mov_n & ~slide)[:, None]
    three_d = isinstance(bspec, BSpec3)

    def boundary_of(pts):
        """(bspec, bdata, start snapped onto them) as functions of the start."""
        if three_d:
            bs, bd = bspec, surfaces_through3(bspec, bdata, derived, pts)
        else:
            bs, bd = curves_through(bspec, bdata, derived, pts)
        return bs, bd, _snapped(bs, bd, pts)

    def parts(pts, th):
        bs, bd, y = boundary_of(pts)
        prob, spec = asm.build(work.with_points(y), th)
        if keep is not None:
            prob = keep_simplices(prob, np.asarray(keep))
        return bs, bd, y, prob, spec

    def G(z, pts, th):
        bs, bd, y, prob, spec = parts(pts, th)
        z = jnp.where(mov, z, y)
        R = fixed_point_residual(z, prob, spec)
        if bspec.method == "project" and not three_d:
            # 2D "project" steps by -B^-1 R with R's normal part non-zero: B matters
            _, _, B = asm.energy_residual_blocks(z, prob, spec, asm.nodal_metric(z, prob, spec))
        else:
            # the steps of "parametric", "constrained", "oned" and 3D "project"
            # (the tangent step P (P B P + N)^-1 P R) are B-scaled versions of
            # residuals that vanish at the fixed point, so the derivative of B
            # drops out there: the blocks at x* are a constant (exact; one block
            # assembly less in the program, ~1/4 of a 3D adjoint's compile time)
            B = B0
        U = fixed_point_step(bs, bd, z, R, B, solve_blocks(B, R), prob, spec)
        return jnp.where(sl, U, jnp.where(mov, R, 0.0))

    _, _, _, prob, spec = parts(points, functional)
    _, _, B0 = asm.energy_residual_blocks(x, prob, spec, asm.nodal_metric(x, prob, spec))
    M = lambda v: jnp.where(inner, _block_solve(B0, v), jnp.where(sl, -v, v))  # noqa: E731
    # one linearisation of G in (x, start, functional): the Krylov loop applies
    # its x part (the others are dead code there), the cotangents of the start
    # and the functional come from the same program -- two separate vjps would
    # trace and compile the second-derivative program twice
    _, vjp_all = jax.vjp(G, x, points, functional)
    lam, rel = _transposed_solve(lambda v: vjp_all(v)[:1], g, mov, M, False)
    _, pbar, thbar = vjp_all(-lam)
    # the output's fixed rows are the snapped start nodes
    _, vjp_fixed = jax.vjp(lambda pts: jnp.where(mov, 0.0, boundary_of(pts)[2]), points)
    pbar = pbar + vjp_fixed(g)[0]
    ok = conv & (rel < ADJOINT_RTOL)
    nan = jnp.where(ok, 1.0, jnp.nan)
    return pbar * nan, jax.tree_util.tree_map(lambda a: a * nan, thbar), ok, rel


def _sliding_backward(start, functional, boundary, x, conv, g):
    """Set up the boundary on the (concrete) start as the forward solve did, then
    :func:`_backward_sliding`."""
    from ..boundary.methods import boundary_problem, sliding_mask, through_nodes
    from ..boundary.surfaces3d import derived_planes3
    work, _, _, (bspec, bdata), bnd, keep = boundary_problem(boundary, start, functional)
    keep = None if keep is None else tuple(int(k) for k in keep)
    slide = jnp.asarray(sliding_mask(bnd, start.n_nodes))
    # curves (3D: planes) derived from this start follow its nodes; the curves
    # and surfaces a user gave are constants, as in the forward solve
    if start.dim == 3:
        derived = derived_planes3(boundary, bnd, start.n_nodes)
    elif isinstance(boundary, str) or boundary.segments is None:
        derived = through_nodes(bnd)
    else:
        derived = (None,) * len(bnd.segments)
    return _backward_sliding(work, functional, keep, bspec, bdata, derived, slide,
                             x, conv, g, jnp.asarray(start.points))


def optimize_differentiable(mesh, functional, solver, *, run, run_traced, tol, max_iter,
                            options):
    """``gj.optimize`` when the mesh points or the functional's numbers are traced.

    ``run(mesh, functional)`` is the solver's ordinary driver (concrete values);
    ``run_traced(x0, prob, spec)`` its traceable loop -> (x, converged, iterations).
    """
    boundary = options.get("boundary")
    sliding = not (boundary is None or (isinstance(boundary, str) and boundary == "fixed"))
    t0 = time.perf_counter()
    info = {}
    surface = getattr(mesh, "surface", None)
    # one fixed energy (Hessian symmetric) unless a frozen metric moves with x
    symmetric = ((functional.control is None or functional.metric == "consistent")
                 and not (surface is not None and surface.metric == "nodal"))
    if sliding and is_traced(surface):
        raise GridError("gradients with respect to a surface's parameters with a sliding "
                        "boundary are not supported: use boundary='fixed'")

    def forward(points, theta):
        theta, surf = theta
        m = _with(mesh, points, surf)
        if not is_traced(points, theta, surf):
            res = run(m, theta)
            info["result"] = res
            return (jnp.asarray(res.mesh.points), jnp.asarray(res.converged),
                    jnp.asarray(res.iterations))
        if sliding:
            raise GridError(f"jax.jit around gj.optimize with a sliding boundary (boundary="
                            f"{boundary!r}) is not supported: the boundary set-up runs in "
                            "NumPy on the start grid; jax.grad without jit works")
        prob, spec = asm.build(m, theta)
        return run_traced(jnp.asarray(points), prob, spec)

    # converged and iterations are outputs of the custom_vjp too (with no
    # cotangent): under jit they are traced values of this trace, which must not
    # leak out through a closure
    @jax.custom_vjp
    def solve(points, theta):
        return forward(points, theta)

    def fwd(points, theta):
        x, conv, it = forward(points, theta)
        return (x, conv, it), (x, points, theta, conv)

    def bwd(res, cts):
        g = cts[0]
        x, points, (theta, surf), conv = res
        if sliding:
            pbar, thbar, ok, rel = _sliding_backward(mesh.with_points(points), theta,
                                                     boundary, x, conv, g)
            thbar = (thbar, jax.tree_util.tree_map(jnp.zeros_like, surf))
        else:
            pbar, thbar, ok, rel = _backward(_with(mesh, points, surf), theta, x, conv, g,
                                             symmetric=symmetric)
        if not is_traced(ok) and not bool(ok):
            warnings.warn("gradient through gj.optimize is NaN: " + (
                "the forward solve did not converge" if not bool(conv) else
                f"the adjoint linear solve reached only {float(rel):.1e} relative residual"),
                RuntimeWarning, stacklevel=2)
        return pbar, thbar

    solve.defvjp(fwd, bwd)
    x, conv, it = solve(mesh.points, (functional, surface))
    out = mesh.with_points(x)
    energy = _energy_of(out, functional)
    if "result" in info:
        r = info["result"]
        if not r.converged:
            warnings.warn(f"gj.optimize under jax.grad: {r.message}; its gradient is NaN",
                          RuntimeWarning, stacklevel=3)
        return OptimizeResult(out, r.converged, r.iterations, r.history, r.message, r.solver,
                              r.seconds, r.status, energy=energy)
    return OptimizeResult(out, conv, it, {}, "ran under a JAX trace (jit): converged is a "
                          "traced bool; the gradient is NaN if it is False", solver,
                          time.perf_counter() - t0, "traced", energy=energy)
