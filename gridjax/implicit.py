"""Gradients through the optimised grid (implicit differentiation).

For x*(theta) with G(x*, theta) = 0, G the residual of the discrete functional
(dI/dx over the movable nodes, with the adaptive metric evaluated at x as in the
book's fixed point, 5.3.3), the implicit function theorem gives

    d x*/d theta = -(dG/dx)^{-1} dG/dtheta,

so for a cotangent g of x* the vector-Jacobian product is
theta_bar = -(dG/dtheta)^T lambda with (dG/dx)^T lambda = g.  dG/dx is the
Hessian H of the energy (symmetric: solved by CG) unless the metric moves with
x (adaptive functionals: GMRES); either way it is applied matrix-free by
autodiff and preconditioned with the nodal blocks.  The forward solve is the
Newton-Krylov method with barrier step halving, written as one
``lax.while_loop`` so the whole map theta -> x* can be traced and jitted.

What can be differentiated (the ``params`` pytree of :func:`optimal_points`):

* ``"boundary"``: (n_fixed, d) coordinates of the fixed nodes, in the order of
  ``np.flatnonzero(mesh.fixed)``; pass ``boundary=callable(params)`` to derive
  them from parameters of a parametric boundary (spline control points, radii);
* ``"c_a"``: the adaptation factor(s) c_i (5.19, 9.5);
* ``"control"``: parameters p of a control function written ``f(x, p)``;
* ``"target"``: (S, d, d) target edge matrices of every simplex (9.3, 9.5).

Any other user parameter becomes part of theta by entering through one of these
(e.g. a PDE coefficient inside ``f(x, p)``, a shape parameter inside
``boundary``).  Everything else is held fixed.
"""
from __future__ import annotations

import dataclasses
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from . import assemble as asm
from .functionals import Functional
from .mesh import Mesh
from .solvers.block_jacobi import _block_solve
from .solvers.gradient_based import newton_iteration


def _control_scale(f, xref, scale):
    """The 9.5 scaling on the reference grid (traceable in f)."""
    from .functionals.metric import scale_factors
    return scale_factors(jnp.asarray(xref), f, scale)


def _problem_for(prob: asm.Problem, params: dict, spec=None, xref=None) -> asm.Problem:
    """Problem arrays with the differentiable parameters substituted.

    With the consistent metric and a control ``f(x, p)``, the 9.5 scaling of f
    is recomputed from ``p`` on the fixed reference grid ``xref`` (the mesh's
    points), so it is part of the differentiated map theta -> x*.
    """
    if spec is not None and spec.consistent and "control" in params:
        f0 = spec.control_fn(jnp.asarray(xref), params["control"])
        prob = prob._replace(fscale=_control_scale(f0, xref, spec.scale))
    if "c_a" in params:
        q = prob.c.shape[0]
        prob = prob._replace(c=jnp.broadcast_to(jnp.asarray(params["c_a"]), (q,)))
    if "control" in params:
        prob = prob._replace(cparams=params["control"])
    if "target" in params:
        C = jnp.asarray(params["target"])[prob.active_idx]
        prob = prob._replace(cinv=jnp.linalg.inv(C))
    return prob


def _points_for(x0, fixed_idx, params, boundary):
    if boundary is not None:
        xb = boundary(params)
    elif "boundary" in params:
        xb = params["boundary"]
    else:
        return x0
    return x0.at[fixed_idx].set(jnp.asarray(xb, x0.dtype))


def residual(x, prob, spec):
    """G(x) = dI/dx at x with the metric evaluated at x (zero on fixed rows)."""
    metric = asm.nodal_metric(x, prob, spec)
    g = jax.grad(asm.energy)(x, prob, spec, metric)
    return jnp.where(prob.movable[:, None], g, 0.0)


def newton_solve(x, prob, spec, tol, max_iter, cg_steps=400):
    """Traceable Newton-Krylov minimisation with barrier step halving."""
    def step(c):
        k, x, _ = c
        x, _, conv, stall = newton_iteration(x, prob, spec, tol, cg_steps, 1e-3)
        return k + 1, x, conv | stall

    def cond(c):
        k, x, done = c
        return (k < max_iter) & ~done

    _, x, _ = jax.lax.while_loop(cond, step, (jnp.array(0), x, jnp.array(False)))
    return x


def _make_solver(prob0, spec, fixed_idx, boundary, tol, max_iter, symmetric, xref):
    mov = prob0.movable[:, None]   # numpy-backed constant

    def G(x, params, prob0):
        # the fixed nodes come from the parameters, the movable ones from x
        return residual(_points_for(x, fixed_idx, params, boundary),
                        _problem_for(prob0, params, spec, xref), spec)

    # prob0 is an argument, not a closure: under an outer jit its arrays are
    # tracers, which a custom_vjp may not close over
    @jax.custom_vjp
    def solve(x_start, params, prob0):
        return newton_solve(x_start, _problem_for(prob0, params, spec, xref), spec, tol, max_iter)

    def fwd(x_start, params, prob0):
        x = solve(x_start, params, prob0)
        return x, (x, params, prob0)

    def bwd(res, g):
        x, params, prob0 = res
        prob = _problem_for(prob0, params, spec, xref)
        mov = prob0.movable[:, None]
        g = jnp.where(mov, g, 0.0)
        _, vjp_x = jax.vjp(lambda y: G(y, params, prob0), x)
        # (dG/dx)^T lambda = g on the movable rows; identity on the fixed ones
        A = lambda v: jnp.where(mov, vjp_x(v)[0], 0.0) + jnp.where(mov, 0.0, v)  # noqa: E731
        metric = asm.nodal_metric(x, prob, spec)
        _, _, B = asm.energy_residual_blocks(x, prob, spec, metric)
        M = lambda v: jnp.where(mov, _block_solve(B, v), v)  # noqa: E731
        if symmetric:
            lam, _ = jax.scipy.sparse.linalg.cg(A, g, tol=1e-13, maxiter=20 * x.shape[0], M=M)
        else:
            lam, _ = jax.scipy.sparse.linalg.gmres(A, g, tol=1e-13, restart=60,
                                                   maxiter=40, M=M, solve_method="batched")
        lam = jnp.where(mov, lam, 0.0)
        _, vjp_p = jax.vjp(lambda p: G(x, p, prob0), params)
        (pbar,) = vjp_p(-lam)
        # x* does not depend on the starting point; the mesh data are constants
        return jnp.zeros_like(x), pbar, None

    solve.defvjp(fwd, bwd)

    def optimal(params, x0):
        x_start = _points_for(x0, fixed_idx, params, boundary)
        x_mov = solve(jax.lax.stop_gradient(x_start), params, prob0)
        # fixed nodes follow the boundary parameters directly
        x = jnp.where(mov, x_mov, x_start)
        # a folded start (the boundary moved past the first interior row) or a
        # solve that did not converge gives NaN, never a silently wrong grid
        xs = jax.lax.stop_gradient(x)
        prob = _problem_for(prob0, jax.lax.stop_gradient(params), spec, xref)
        metric = asm.nodal_metric(xs, prob, spec)
        _, R, B = asm.energy_residual_blocks(xs, prob, spec, metric)
        rel = jnp.max(jnp.linalg.norm(_block_solve(B, R), axis=1)) / prob.h
        ok = jnp.isfinite(asm.energy(xs, prob, spec, metric)) & (rel < 1e3 * tol + 1e-9)
        return jnp.where(ok, x, jnp.nan)

    return optimal


def optimal_points(mesh: Mesh, functional: Functional, params: dict | None = None, *,
                   boundary=None, start=None, tol: float = 1e-12, max_iter: int = 200):
    """The optimised node positions x*(params), differentiable in ``params``.

    ``mesh`` gives the topology, the fixed mask and the starting grid (it must be
    unfolded); ``functional`` the energy; ``params`` the pytree theta (see the
    module docstring).  A control written ``f(x, p)`` receives
    ``params["control"]``.  Returns a JAX array (n, d); ``jax.grad`` of any
    function of it flows back to ``params`` through the implicit function
    theorem.  Use ``jax.jit`` around the whole map to compile it once.
    ``start`` (n, d) replaces ``mesh.points`` as the starting grid (e.g. the
    previous optimum in a shape-optimisation loop; it may be traced).  If the
    start is folded or the solve does not converge, every entry is NaN.
    """
    params = {} if params is None else params
    ctrl = functional.control
    takes_params = callable(ctrl) and "control" in params
    if takes_params:
        p0 = jax.tree_util.tree_map(lambda a: jnp.asarray(a), params["control"])
        shape = jax.eval_shape(lambda x: ctrl(x, p0), jnp.asarray(mesh.points)).shape
        q = 1 if len(shape) == 1 else shape[1]
        # built as frozen: asm.build would evaluate the scaling in numpy, which
        # fails on traced values (under jit or grad); _problem_for sets it
        probe = dataclasses.replace(functional, control=lambda x: jnp.zeros((x.shape[0], q)),
                                    metric="frozen")
        prob0, spec = asm.build(mesh, probe)
        spec = dataclasses.replace(spec, control_fn=ctrl,
                                   consistent=functional.metric == "consistent")
        prob0 = prob0._replace(cparams=p0)
    elif functional.metric == "consistent":
        prob0, spec = asm.build(mesh, dataclasses.replace(functional, metric="frozen"))
        spec = dataclasses.replace(spec, consistent=True)
        prob0 = prob0._replace(fscale=_control_scale(
            ctrl(jnp.asarray(mesh.points)), mesh.points, functional.scale))
    else:
        prob0, spec = asm.build(mesh, functional)
    fixed_idx = np.flatnonzero(mesh.fixed)   # numpy: never a tracer (custom_vjp closure)
    # the frozen metric makes dG/dx non-symmetric; the consistent one is a true Hessian
    symmetric = not spec.has_control or spec.consistent
    xref = np.array(mesh.points)   # numpy constant: the consistent metric's 9.5 scaling
    fn = _make_solver(prob0, spec, fixed_idx, boundary, tol, max_iter, symmetric, xref)
    x0 = jnp.asarray(mesh.points) if start is None else jnp.asarray(start)
    return fn(params, x0)
