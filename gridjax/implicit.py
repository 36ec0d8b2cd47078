"""``optimal_points``: x*(theta) as a plain array, a thin wrapper of ``gj.optimize``.

The gradient comes from the one implicit adjoint of :mod:`gridjax.solvers.adjoint`
(the implicit function theorem at the optimum, G(x*, theta) = dI/dx = 0 with the
adaptive metric evaluated at x*, the book's fixed point of 5.3.3); this module
only maps the ``params`` dict onto the mesh points and the functional's leaves
and runs Newton through :func:`gridjax.optimize`.

What can be differentiated (the ``params`` pytree of :func:`optimal_points`):

* ``"boundary"``: (n_fixed, d) coordinates of the fixed nodes, in the order of
  ``np.flatnonzero(mesh.fixed)``; pass ``boundary=callable(params)`` to derive
  them from parameters of a parametric boundary (spline control points, radii);
* ``"c_a"``: the adaptation factor(s) c_i (5.19, 9.5) -> ``Functional.c_a``;
* ``"control"``: parameters p of a control function written ``f(x, p)``
  -> ``Functional.control_params``;
* ``"target"``: (S, d, d) target edge matrices of every simplex (9.3, 9.5)
  -> ``Functional.target``.

Any other key is passed to ``boundary(params)`` only (e.g. a shape parameter).
``jax.grad`` through ``gj.optimize`` itself does all of this and more (any
solver, ``res.energy``, ``res.converged``); this entry point stays for code
that wants the array and NaN on failure.
"""
from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from .errors import FoldedMeshError
from .functionals import Functional
from .mesh import Mesh
from .solvers.adjoint import fixed_point_residual as residual  # noqa: F401  (the old name)

#: params keys that are fields of the Functional
_FIELDS = {"c_a": "c_a", "control": "control_params", "target": "target"}


def optimal_points(mesh: Mesh, functional: Functional, params: dict | None = None, *,
                   boundary=None, start=None, tol: float = 1e-12, max_iter: int = 200):
    """The optimised node positions x*(params), differentiable in ``params``.

    ``mesh`` gives the topology, the fixed mask and the starting grid (it must be
    unfolded); ``functional`` the energy; ``params`` the pytree theta (see the
    module docstring).  Runs ``gj.optimize(..., solver="newton", tol, max_iter)``
    on the mesh with the fixed nodes from ``params`` and returns its points, a
    JAX array (n, d); ``jax.grad`` of any function of it flows back to
    ``params`` through the implicit adjoint.  Use ``jax.jit`` around the whole
    map to compile it once.  ``start`` (n, d) replaces ``mesh.points`` as the
    starting grid (e.g. the previous optimum in a shape-optimisation loop; it
    may be traced; with the consistent metric the 9.5 scaling is evaluated on
    it, as ``gj.optimize`` does).  If the start is folded or the solve does
    not converge, every entry is NaN.
    """
    from .errors import GridError, ShapeError, real_array
    from .mesh import is_traced
    from .solvers.api import resolve_functional, run_optimize
    if not isinstance(mesh, Mesh):
        raise GridError(f"optimal_points needs a gridjax Mesh, got {type(mesh).__name__}")
    functional = resolve_functional(functional)       # a name ("harmonic") as in optimize
    if params is not None and not hasattr(params, "keys"):
        raise ShapeError(f"optimal_points: params must be a dict (a pytree of named "
                         f"parameters), got {type(params).__name__}")
    if boundary is not None and not callable(boundary):
        raise GridError(f"optimal_points: boundary must be None or a callable "
                        f"boundary(params) -> fixed-node positions, got {boundary!r:.60}")
    if start is not None and not is_traced(start):
        s = real_array("start", start)
        if s.shape != mesh.points.shape:
            raise ShapeError(f"optimal_points: start must have the mesh's shape "
                             f"{mesh.points.shape}, got {s.shape}")
    params = {} if params is None else dict(params)
    if boundary is None:
        unknown = sorted(set(params) - set(_FIELDS) - {"boundary"}, key=str)
        if unknown:
            # a misspelt key would silently change nothing
            raise ShapeError(f"optimal_points: unknown parameter {unknown[0]!r}; known: "
                             "'boundary', 'c_a', 'control', 'target' (other keys need "
                             "boundary=callable(params))")
    x0 = jnp.asarray(mesh.points if start is None else start)
    xb = boundary(params) if boundary is not None else params.get("boundary")
    if xb is not None:
        fixed = np.flatnonzero(mesh.fixed)
        if np.shape(xb) != (fixed.size, mesh.dim):
            raise ShapeError(f"optimal_points: the boundary parameter must have shape "
                             f"({fixed.size}, {mesh.dim}) (the fixed nodes, in the order of "
                             f"np.flatnonzero(mesh.fixed)), got {np.shape(xb)}")
        x0 = x0.at[fixed].set(jnp.asarray(xb, x0.dtype))
    fn = functional.replace(**{f: params[k] for k, f in _FIELDS.items() if k in params})
    try:
        res = run_optimize(mesh.with_points(x0), fn, solver="newton", tol=tol,
                           max_iter=max_iter)
    except FoldedMeshError:
        # the boundary moved past the first interior row: NaN, never a folded grid
        return jnp.full(x0.shape, jnp.nan, x0.dtype)
    return jnp.where(res.converged, res.mesh.points, jnp.nan)
