"""Finite-difference adaptive-harmonic surface grid generation (6.1, eqs. 6.2-6.4).

The baseline the variational barrier method for surfaces (section 6.2) is compared with,
as :func:`gridjax.fd.winslow` is for the plane.  A surface is given by its
parametrisation r(u, v) (a :class:`~gridjax.surfaces.surface.Surface`); the grid
is a new parametrisation u = u(xi, eta), v = v(xi, eta) of the parameter
rectangle, harmonic with respect to the metric of the surface: it minimises
(6.2)

    I = int [g11 (u_xi^2 + u_eta^2) + 2 g12 (u_xi v_xi + u_eta v_eta)
             + g22 (v_xi^2 + v_eta^2)] / (D J) dxi deta
      = int (alpha + gamma) / (D J) dxi deta,

g_ab = g^{ru}_ab = r_a . r_b (6.2), or with a control function f (6.3), the
surface lifted to R^{k+1} as (r, c_a f): g11 = |r_u|^2 + c_a^2 f_u^2,
g12 = r_u . r_v + c_a^2 f_u f_v, g22 = |r_v|^2 + c_a^2 f_v^2 (and with the
curvature term of 6.3 the lift (r, c n, c_a f), n the unit normal).  Its Euler
equations are (6.4),

    L(u) = alpha u_xixi - 2 beta u_xieta + gamma u_etaeta
           - J^2 D [ d/du (g22 / D) - d/dv (g12 / D) ] = 0,
    L(v) = alpha v_xixi - 2 beta v_xieta + gamma v_etaeta
           - J^2 D [ d/du (-g12 / D) + d/dv (g11 / D) ] = 0,
    D = sqrt(g11 g22 - g12^2),  J = u_xi v_eta - u_eta v_xi,
    alpha = |r_eta|^2,  beta = r_xi . r_eta,  gamma = |r_xi|^2   (r the lift).

Derivation (checked): with the harmonic coordinates Delta_S xi = Delta_S eta = 0
the chain rule for the Laplace-Beltrami operator gives, for u^k = u, v,
g_{xi r}^{ab} u^k_{xi^a xi^b} = Delta_S u^k = D^{-1} d/du^m (D g_{ur}^{mk}),
with the contravariant metrics g_{xi r} = [[alpha, -beta], [-beta, gamma]]
/ (D^2 J^2) and g_{ur} = [[g22, -g12], [-g12, g11]] / D^2 -- this is (5.11) for
n = 2 and, multiplied by D^2 J^2, exactly (6.4): the bracket signs and indices of
(6.4) are right.  Reductions: for the plane r = (u, v, 0), g = I, D = 1, the
brackets vanish and (6.4) is Winslow's (4.2); for the graph r = (u, v, f(u, v))
(or the plane with the control f), g = I + grad f grad f^T, D^2 = 1 + f_u^2 +
f_v^2, g22 = 1 + f_v^2, g12 = f_u f_v, g11 = 1 + f_u^2 and (6.4) is literally
the planar adaptive (5.15).  Both reductions hold for the discretisation below
too (they are tests: the plane, a rotated and scaled plane and the plane with a
control reproduce :func:`gridjax.fd.winslow` to rounding).

Misprints found in 6.1 of the book:

* 6.1.2, [f_v]_ij: the leading minus sign is missing.  The chain rule gives
  f_v = (f_eta u_xi - f_xi u_eta) / J, i.e. [f_v]_ij = -[(f_{i+1,j} - f_{i-1,j})
  (u_{i,j+1} - u_{i,j-1}) - (f_{i,j+1} - f_{i,j-1})(u_{i+1,j} - u_{i-1,j})] / den,
  as printed (with the minus) for [f_y] in 5.2.2.  The code uses the correct
  sign (:func:`gridjax.fd.nodal_derivatives`; exact for linear f).
* 6.1.1, "alpha = g^{r xi}_22 D^2 J^2" (and the same for beta, gamma): in the
  book's notation (5.13) g^{r xi}_22 = |r_eta|^2 is the covariant component and
  is alpha itself; the factor D^2 J^2 = det G^{r xi} belongs to the contravariant
  one: alpha = g_{xi r}^{11} D^2 J^2, beta = -g_{xi r}^{12} D^2 J^2,
  gamma = g_{xi r}^{22} D^2 J^2.  The right-hand sides (x_eta^2 + ... + f_eta^2
  etc.) are correct and are what is used.

Discretisation (6.1.2 = 5.2.2 with x, y replaced by u, v): alpha, beta, gamma
from the centred differences (5.16) of the nodal values r_ij = r(u_ij, v_ij)
(and c_a f_ij); u_xixi, u_xieta, u_etaeta from the (u, v) grid; J from the
centred differences of u, v; the (u, v)-derivatives of g22/D, g12/D, g11/D and
of f by the chain-rule centred differences of 6.1.2 from their nodal values,
indices leaving the grid replaced by the nearest boundary index.  The nodal
metric g^{ru}_ij is :meth:`Surface.metric_tensor` at the nodes (autodiff of r,
incl. the curvature term of 6.3) when ``surface.metric == "exact"`` (the
default), or -- ``surface.metric == "nodal"``, the book's letter, "all
derivatives with respect to u and v are computed via the formulas" -- r_u, r_v
(and the normal's n_u, n_v) from the same chain-rule differences of the nodal
r_ij.  ``derivatives="exact"`` replaces the chain-rule derivatives of g/D (and
of f in g) by autodiff (jax.jacfwd) of (u, v) -> g22/D, g12/D, g11/D built on
the autodiff metric, at the nodes.  The iteration is the explicit (Jacobi)
iteration (5.17)

    u^{l+1} = u^l + tau [L(u)] / (2 alpha + 2 gamma),   v likewise,

with the stopping rule of :func:`gridjax.fd.winslow`.  Step 1 of the algorithm
of 6.1.2 (the harmonic grid with f = 0) is a call without ``control``; steps
2-5 (re-evaluate f at the moving nodes every step) are a call with it.

Checks (``tests/test_surface_fd.py``): the plane, a rotated and scaled plane
and the plane with a control reproduce :func:`gridjax.fd.winslow` to 1e-10, and
so does the graph r = (u, v, c_a f) with ``metric="nodal"``; with the autodiff
metric the graph differs from gj.fd's (5.15) only through exact vs chain-rule
f_u, f_v (one-sided at the boundary): 5.2e-3 (9^2), 1.7e-3 (17^2), 5.0e-4 (33^2).
The plane in the curvilinear parameters x = u + 0.3 v^2, y = v + 0.4 x^2, where
the answer (the uniform (x, y) grid) is known and every bracket term is
nonzero, is reproduced to second order (5.5e-4 -> 1.4e-4, 9^2 -> 17^2; without
the brackets the error is 0.07).  A cylinder sector (developable, constant
metric, also with the curvature term) converges to the uniform (u, v) grid.

Nothing keeps the grid unfolded; see ``history["folded"]`` (corner triangles of
the (u, v) grid with J <= 0 after each step).  Measured on the bump
z = A exp(-(u^2 + v^2)/0.35^2) on [-1, 1]^2, 17 x 17, uniform start: A = 2
(tau = 0.5) folds in the first steps (up to 12 corner triangles), then untangles
and converges unfolded; A = 5 does not converge with tau = 0.5 or 0.2 (8000
steps); A = 10 with tau = 0.5 does not converge (49 folded corner triangles at
the end), with tau = 0.2 it converges (6382 steps) to a FOLDED grid: 12 corner
triangles (8 cells) with J <= 0 at the foot of the bump, |(u, v)| ~ 0.6-0.8,
the centre node pushed off the top to |(u, v)| = 0.6 (the symmetry of the
problem lost).  On 33 x 33 already A = 3 ends folded (tau = 0.5, 6000 steps).
"""
from __future__ import annotations

from functools import partial
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from ..errors import GridError, NonFiniteError, ShapeError
from ..fd import (FDResult, _chain, _check_mesh, _control_values, _d_eta, _d_xi,
                  _mean_cell_size, _nodal_f, _pad, _safe_div, check_iteration, drive_chunks,
                  grid_layout, iterate_chunk)
from ..mesh import QuadMesh
from .surface import Surface, _curvature_on

__all__ = ["winslow", "surface_step"]

DERIVATIVES = ("nodal", "exact")


# -- the metric at the nodes ---------------------------------------------------
def _nodal_tangents(vals, dx):
    """(u, v)-derivatives of nodal vectors vals (i*, j*, m) by the 6.1.2 formulas."""
    xs, xe, ys, ye = (a[..., None] for a in dx)
    return _chain(vals, xs, xe, ys, ye)


def _curved(surface):
    return _curvature_on(surface.curvature)


def _lifted(surface, grid, f, dx):
    """Nodal values (i*, j*, k') of r lifted as in 6.3: (r, c n, c_a f).

    c n (the curvature term, with the unit normal n) only when the surface has
    one; c_a f only with a control.  n is autodiff's (``surface.metric ==
    "exact"``) or the normalised cross product of the 6.1.2 tangents ("nodal").
    """
    r = surface(grid)
    parts = [r]
    if _curved(surface):
        if surface.metric == "nodal":
            ru, rv = _nodal_tangents(r, dx)
            n = jnp.cross(ru[..., :3], rv[..., :3])
            n = n / jnp.sqrt(jnp.sum(n * n, axis=-1, keepdims=True))
        else:
            n = surface.normal(grid)
        parts.append(surface.curvature * n)
    if f is not None:
        parts.append(f[..., None])
    return jnp.concatenate(parts, axis=-1) if len(parts) > 1 else r


def _metric_nodes(surface, grid, lifted, f, dx):
    """g^{ru} (i*, j*, 2, 2) at the nodes, incl. the curvature and control terms.

    "nodal": from the 6.1.2 derivatives of all the lifted components; "exact":
    autodiff's metric of r (with its curvature term) plus the control part
    c_a^2 [f_a][f_b] from the 6.1.2 derivatives of the nodal f (step 3 of 6.1.2).
    """
    if surface.metric == "nodal":
        vals = lifted
    else:
        if f is None:
            return surface.metric_tensor(grid)
        vals = f[..., None]
    ru, rv = _nodal_tangents(vals, dx)
    t = jnp.stack([ru, rv], axis=-1)                              # (i*, j*, k', 2)
    g = jnp.einsum("...ma,...mb->...ab", t, t)
    return g if surface.metric == "nodal" else surface.metric_tensor(grid) + g


def _coefficients(g):
    """(D, g22/D, g12/D, g11/D) from metrics g (..., 2, 2)."""
    d = jnp.sqrt(g[..., 0, 0] * g[..., 1, 1] - g[..., 0, 1] * g[..., 1, 0])
    return d, g[..., 1, 1] / d, g[..., 0, 1] / d, g[..., 0, 0] / d


def _exact_terms(surface, control, c_a, grid):
    """D and the autodiff (u, v)-gradients of g22/D, g12/D, g11/D at the nodes."""
    def coef(p):
        g = surface._metric_point(p)
        if control is not None:
            df = jax.grad(lambda q: control(q[None])[0])(p)
            g = g + c_a ** 2 * jnp.outer(df, df)
        d, a, b, c = _coefficients(g)
        return jnp.stack([a, b, c]), d

    pts = grid.reshape(-1, 2)
    dcoef, d = jax.vmap(jax.jacfwd(coef, has_aux=True))(pts)   # (n, 3, 2), (n,)
    return d.reshape(grid.shape[:2]), dcoef.reshape(grid.shape[:2] + (3, 2))


# -- one step (5.17) for (6.4) ---------------------------------------------------
def _update(surface, grid, f, movable, tau, *, exact, control, c_a):
    """The increment tau [L]/(2 alpha + 2 gamma) of (5.17) for (6.4), (i*, j*, 2).

    ``f`` is None or the (i*, j*) array of c_a f_ij.
    """
    p = _pad(grid)
    uss = p[2:, 1:-1] - 2.0 * grid + p[:-2, 1:-1]
    uee = p[1:-1, 2:] - 2.0 * grid + p[1:-1, :-2]
    use = 0.25 * (p[2:, 2:] - p[2:, :-2] - p[:-2, 2:] + p[:-2, :-2])
    us, ue = _d_xi(p), _d_eta(p)
    dx = (us[..., 0], ue[..., 0], us[..., 1], ue[..., 1])
    jac = dx[0] * dx[3] - dx[1] * dx[2]

    lifted = _lifted(surface, grid, f, dx)                       # (i*, j*, k')
    pr = _pad(lifted)
    rs, re = _d_xi(pr), _d_eta(pr)
    alpha = (re * re).sum(-1)
    beta = (rs * re).sum(-1)
    gamma = (rs * rs).sum(-1)
    lap = alpha[..., None] * uss - 2.0 * beta[..., None] * use + gamma[..., None] * uee

    if exact:
        d, dc = _exact_terms(surface, control, c_a, grid)
        a_u, b_u, b_v, c_v = dc[..., 0, 0], dc[..., 1, 0], dc[..., 1, 1], dc[..., 2, 1]
    else:
        d, a, b, c = _coefficients(_metric_nodes(surface, grid, lifted, f, dx))
        a_u, _ = _chain(a, *dx)
        b_u, b_v = _chain(b, *dx)
        _, c_v = _chain(c, *dx)
    w = jac * jac * d
    src = jnp.stack([w * (a_u - b_v), w * (-b_u + c_v)], axis=-1)
    den = 2.0 * alpha + 2.0 * gamma
    step = tau * _safe_div(lap - src, den[..., None])
    return jnp.where(movable[..., None], step, 0.0)


def surface_step(surface, grid, movable, *, tau=0.5, control=None, c_a=1.0,
                 derivatives="nodal"):
    """One Jacobi step (5.17) of (6.4) on an (i*, j*, 2) array of (u, v); the new array.

    ``movable`` is an (i*, j*) boolean array, ``control`` None or a JAX callable of
    (n, 2) parameter points in n(i, j) order.  Jitted (once per shape, surface
    function and control).
    """
    exact = _check_derivatives(derivatives, None)
    if control is not None and not callable(control):
        raise ShapeError("surface_step needs a callable control (or None)")
    fn = _control_values(None, control)[0]
    return _step(surface, jnp.asarray(grid, dtype=jnp.float64), jnp.asarray(movable, bool),
                 jnp.float64(tau), jnp.float64(c_a), control=fn, exact=exact)


@partial(jax.jit, static_argnames=("control", "exact"))
def _step(surface, grid, movable, tau, c_a, *, control, exact):
    f = _nodal_f(grid, control, None, c_a)
    return grid + _update(surface, grid, f, movable, tau, exact=exact, control=control,
                          c_a=c_a)


@partial(jax.jit, static_argnames=("control", "use_values", "sign", "exact"))
def _run(surface, grid, movable, corners, values, tau, c_a, tol, scale, n_steps, *,
         control, use_values, sign, exact):
    """Up to ``n_steps`` (<= _CHUNK) steps of (5.17) for (6.4) in a ``lax.while_loop``.

    ``surface`` is a pytree argument: new params or curvature factor (or new
    coordinates) do not recompile.
    """
    def step(g):
        f = _nodal_f(g, control, values if use_values else None, c_a)
        return _update(surface, g, f, movable, tau, exact=exact, control=control, c_a=c_a)
    return iterate_chunk(step, grid, corners, tol, scale, n_steps, sign)


def _check_derivatives(derivatives, values):
    if derivatives not in DERIVATIVES:
        raise GridError(f"derivatives must be one of {DERIVATIVES}, got {derivatives!r}")
    if derivatives == "exact" and values is not None:
        raise GridError('derivatives="exact" needs a callable control (nodal control '
                        'values cannot be differentiated)')
    return derivatives == "exact"


def _check_surface(surface, grid):
    if not isinstance(surface, Surface) or surface.param_dim != 2:
        raise ShapeError(f"winslow needs a Surface (r of two parameters), "
                         f"got {type(surface).__name__}")
    try:
        out = jax.eval_shape(surface, jax.ShapeDtypeStruct(grid.shape, np.float64))
    except ShapeError:
        raise
    except Exception as exc:  # noqa: BLE001
        raise ShapeError(f"surface r failed on an (i*, j*, 2) array of parameters: "
                         f"{exc}") from exc
    if out.shape[:-1] != grid.shape[:2] or len(out.shape) != 3 or out.shape[-1] < 2:
        raise ShapeError(f"surface r must map (..., 2) to (..., k), k >= 2; "
                         f"got {out.shape} for parameters {grid.shape}")
    if _curved(surface) and out.shape[-1] < 3:
        raise ShapeError("the curvature term needs a surface in space (k >= 3)")
    r0 = np.asarray(surface(grid))
    bad = ~np.isfinite(r0).all(axis=-1)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise NonFiniteError(f"surface r is not finite at node (i, j) = ({i + 1}, {j + 1}) "
                             f"(u, v) = {tuple(grid[i, j])} ({int(bad.sum())} such nodes)")


def winslow(surface: Surface, mesh: QuadMesh, *, tau: float = 0.5, max_iter: int = 2000,
            tol: float = 1e-8, control: Callable | np.ndarray | None = None,
            c_a: float = 1.0, derivatives: str = "nodal") -> FDResult:
    """Adaptive-harmonic surface grid (6.4) by the explicit iteration (5.17), 6.1.

    Parameters
    ----------
    surface:
        a :class:`~gridjax.surfaces.surface.Surface` r(u, v).  ``surface.metric``
        picks the nodal metric g^{ru}: "exact" (autodiff of r at the nodes) or
        "nodal" (chain-rule differences of the nodal r, 6.1.2); its ``params`` and
        ``curvature`` factor may change between calls without recompiling.
    mesh:
        a structured :class:`~gridjax.QuadMesh` (``mesh.shape`` set) whose points
        are the (u, v) parameters of the initial grid; only the movable nodes are
        updated (by default the boundary is fixed).
    tau, max_iter, tol:
        as for :func:`gridjax.fd.winslow`: 0 < tau <= 1; stop after ``max_iter``
        steps or when the largest (u, v) update divided by the mean (u, v) cell
        size drops below ``tol``.
    control:
        None (the harmonic grid, f = 0; step 1 of 6.1.2), a JAX-traceable callable
        mapping (n, 2) parameter points to (n,) values of f, re-evaluated at the
        moving nodes each step (metric (6.3)), or (n,) nodal values f_ij held
        fixed (``derivatives="nodal"`` only).
    c_a:
        the control enters as c_a f (r lifted to (r, c_a f)); no other scaling
        (the same as :func:`gridjax.fd.winslow`).
    derivatives:
        "nodal" (default, the book): (u, v)-derivatives of g22/D, g12/D, g11/D and
        of f by the chain-rule centred differences of 6.1.2; "exact": autodiff
        of those functions (and of f) at the nodes, with the autodiff metric.

    Returns
    -------
    :class:`gridjax.fd.FDResult` with the (u, v) grid; ``history`` (residual,
    folded corner triangles, min corner Jacobian) is measured in the (u, v)
    plane.  If a step produces non-finite values the iteration stops at the
    last finite grid with ``converged = False``.  Nothing prevents folding.
    """
    _check_mesh(mesh, "surfaces.winslow")
    tau, max_iter = check_iteration(tau, max_iter)
    shape = mesh.shape
    grid = mesh.grid()
    _check_surface(surface, grid)
    fn, values = _control_values(mesh, control)
    exact = _check_derivatives(derivatives, values)
    movable, sign, corners = grid_layout(
        mesh, "surfaces.winslow: ", "6.1.2",
        "will leave the boundary of the parameter domain", stacklevel=3)
    args = (jnp.asarray(movable), jnp.asarray(corners),
            jnp.asarray(values if values is not None else np.zeros(shape)),
            jnp.float64(tau), jnp.float64(c_a), jnp.float64(tol),
            jnp.float64(_mean_cell_size(mesh)))
    static = dict(control=fn, use_values=values is not None, sign=sign, exact=exact)
    return drive_chunks(mesh, grid, lambda g, n: _run(surface, g, *args, n, **static),
                        max_iter, tol)
