"""Finite-difference Winslow and adaptive-harmonic grid generation (4.2, 5.15-5.17).

This is the classical baseline the variational barrier method is compared with.
The inverse-harmonic (Winslow) equations (4.2),

    alpha x_xixi - 2 beta x_xieta + gamma x_etaeta = 0     (and the same for y),
    alpha = x_eta^2 + y_eta^2,  beta = x_xi x_eta + y_xi y_eta,  gamma = x_xi^2 + y_xi^2  (4.3),

and their adaptive-harmonic extension (5.15) for the graph surface z = c_a f(x, y),

    L(x) = alpha x_xixi - 2 beta x_xieta + gamma x_etaeta
           - J^2 D [ d/dx((1 + f_y^2)/D) - d/dy(f_x f_y / D) ] = 0,
    L(y) = alpha y_xixi - 2 beta y_xieta + gamma y_etaeta
           - J^2 D [ d/dx(-f_x f_y / D) + d/dy((1 + f_x^2)/D) ] = 0,
    D = sqrt(1 + f_x^2 + f_y^2),  J = x_xi y_eta - x_eta y_xi,
    alpha = x_eta^2 + y_eta^2 + f_eta^2, beta = ..., gamma = ...,

are discretised on the unit-spaced computational grid by the centred
differences (5.16) and solved by the explicit (Jacobi) iteration (5.17)

    x_ij^{l+1} = x_ij^l + tau [L(x)]_ij / (2[alpha]_ij + 2[gamma]_ij),   0 < tau < 1.

Derivatives of a function g of (x, y) at a node (needed for f_x, f_y and for
d/dx, d/dy of the coefficients in (5.15)) are the book's chain-rule centred
differences of 5.2.2,

    [g_x]_ij = (g_xi y_eta - g_eta y_xi) / (x_xi y_eta - x_eta y_xi),
    [g_y]_ij = -(g_xi x_eta - g_eta x_xi) / (x_xi y_eta - x_eta y_xi),

with every index that leaves the grid replaced by the nearest boundary index
(at j = 1, (i, j-1) -> (i, j)); see :func:`nodal_derivatives`.  When f = 0 all
the f terms vanish exactly and the iteration is Winslow's.

Unlike the barrier method, nothing here keeps the grid unfolded.  On Prokopov's
example (4.1) it is the *direct* Laplace generator (:func:`laplace`) that folds
next to eta = 0, 1/3 < xi < 2/3 (the map is harmonic, and the five-point
Laplacian reproduces it exactly); FD Winslow untangles that grid and converges
to an unfolded one (checked at 11^2 to 81^2 nodes).  FD Winslow itself folds on
strongly non-convex domains: on the horseshoe (half circle r = 1 inside the half
ellipse with semi-axes 2 and 8, equal-angle boundary nodes) the converged 21 x 21
grid has 612 corner triangles with J <= 0 and 151 interior nodes pushed across
the inner arc, out of the domain.
The arrays are (i*, j*) grids indexed [i-1, j-1] (i along xi, j along eta), as
returned by :meth:`gridjax.mesh.Mesh.grid`.

Three dimensions (7.1).  :func:`winslow` and :func:`laplace` given a structured
:class:`~gridjax.HexMesh` iterate (7.4) on the (i*, j*, k*, 3) array of
:meth:`~gridjax.HexMesh.grid` (i, j, m of the book along xi, eta, mu): the
equations (7.3) for the graph r = (x, y, z, c_a f) of a control f(x, y, z),

    L(x) = sum_kl g^{kl}_{xi r} x_{xi^k xi^l}
           - (1/D) [d/dx((1 + f_y^2 + f_z^2)/D) + d/dy(-f_x f_y/D) + d/dz(-f_x f_z/D)],

and likewise for y, z, with D = sqrt(1 + f_x^2 + f_y^2 + f_z^2), multiplied by
det G^{r xi} = J^2 D^2 (the g^{kl}_{xi r} are the cofactors C^{kl} of
G^{r xi} over that determinant, so the step tau [L] / (2 sum_k g^{kk}_{xi r})
of (7.4) is unchanged and nothing is divided by J), discretised by the central
differences of 7.1.2 and the chain rule for [f_x], [f_y], [f_z]; with f = 0 it
is 3D Winslow, sum_kl C^{kl} r_kl = 0.  The printed formulas of 7.1.1-7.1.2
have these misprints, corrected here (and checked in tests/test_domains3d.py):

* [f_xi eta] = (f_{i+1,j+1,m} - f_{i+1,j-1,m} - f_{i+1,j-1,m} + f_{i-1,j-1,m}) / 4:
  the third term is f_{i-1,j+1,m} (the printed one is not a mixed derivative:
  it gives (2 i - 2 j + 4)/4 for f = xi eta instead of 1);
* in [f_x], [f_y], [f_z] and in J the last cofactor has z_mu, y_mu, x_mu where
  z_xi, y_xi, x_xi belong: J = ... + x_mu (y_xi z_eta - y_eta z_xi), the third
  term of f_x is f_mu (y_xi z_eta - y_eta z_xi) / J, of f_y
  -f_mu (x_xi z_eta - x_eta z_xi) / J, of f_z f_mu (x_xi y_eta - x_eta y_xi) / J;
* det G^{r xi} = det G^{ru} J^2 (printed without the square, and with
  z_xi (x_xi y_eta - x_eta y_xi) for z_xi (x_eta y_mu - x_mu y_eta) in J).

The book's 3D algorithm "can be used ... until the increased complexity of
domain ... produce[s] the appearance of self-intersecting cells"; measured on
the named blocks of :mod:`gridjax.domains.blocks` from their TFI grids (tau =
0.5, tol 1e-10): cube, twisted_cube, cylinder_sector, sphere_in_box and
bumped_cube converge unfolded at 5^3, 9^3 and 17^3; dented_cube converges
folded (4 of its 1536 tetrahedra at 5^3, 14 at 9^3, 42 of 98304 at 17^3; its
TFI start has 20, 100 and 950).  "folded" in the 3D history counts the 24
tetrahedra of (7.5) per cell with J <= 0.
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from functools import partial
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from .cells import corner_triangles, hexahedron_tetrahedra, simplex_jacobians
from .errors import GridError, NonFiniteError, ShapeError, count_arg, real_arg, real_array
from .mesh import HexMesh, Mesh, QuadMesh, is_traced, structured_cells

__all__ = ["FDResult", "winslow", "laplace", "nodal_derivatives", "winslow_step"]


def _to_points(grid):
    """(i*, j*, d) or (i*, j*, k*, d) grid -> (n, d) points in n(i, j[, k]) order
    (NumPy or JAX)."""
    axes = tuple(range(grid.ndim - 2, -1, -1)) + (grid.ndim - 1,)
    return grid.transpose(axes).reshape(-1, grid.shape[-1])


def _to_grid(points, shape):
    """Inverse of :func:`_to_points` (NumPy or JAX) for an (i*, j*[, k*]) shape."""
    g = points.reshape(tuple(shape[::-1]) + (points.shape[-1],))
    return g.transpose(tuple(range(len(shape) - 1, -1, -1)) + (len(shape),))


@dataclass(frozen=True)
class FDResult:
    """Outcome of :func:`winslow` and :func:`laplace`.

    mesh:       the new QuadMesh or HexMesh (same cells, shape and fixed mask as
                the input)
    iterations: number of iterations (5.17) performed
    converged:  True when the scaled update fell below ``tol``
    history:    dict of numpy arrays, one entry per iteration:
                ``residual`` max |x^{l+1} - x^l| over the nodes divided by the
                mean cell size, ``folded`` number of corner triangles with
                J_k <= 0 (3.9) after the step, ``min_jacobian`` the smallest J_k
                (doubled corner-triangle area) after the step; for a HexMesh the
                24 tetrahedra of (7.5) per cell and their 6x volumes.
    """

    mesh: QuadMesh
    iterations: int
    converged: bool
    history: dict = field(default_factory=dict)


# -- centred differences (5.16) with the boundary rule of 5.2.2 --------------
def _pad(a):
    """Repeat the edge values: an index leaving the grid becomes the nearest one."""
    width = ((1, 1), (1, 1)) + ((0, 0),) * (a.ndim - 2)
    return jnp.pad(a, width, mode="edge")


def _d_xi(p):
    """[a_xi]_ij = 0.5 (a_{i+1,j} - a_{i-1,j}) on an edge-padded array."""
    return 0.5 * (p[2:, 1:-1] - p[:-2, 1:-1])


def _d_eta(p):
    """[a_eta]_ij = 0.5 (a_{i,j+1} - a_{i,j-1}) on an edge-padded array."""
    return 0.5 * (p[1:-1, 2:] - p[1:-1, :-2])


def _safe_div(num, den):
    ok = den != 0
    return jnp.where(ok, num / jnp.where(ok, den, 1.0), 0.0)


def _chain(g, xs, xe, ys, ye):
    """[g_x], [g_y] of 5.2.2 from the grid derivatives xs = [x_xi], xe = [x_eta]...

    Where the denominator (4 J) vanishes the derivative is set to 0.
    """
    p = _pad(g)
    gs, ge = _d_xi(p), _d_eta(p)
    den = xs * ye - xe * ys
    return _safe_div(gs * ye - ge * ys, den), _safe_div(-(gs * xe - ge * xs), den)


def nodal_derivatives(grid, values):
    """Centred chain-rule derivatives [f_x]_ij, [f_y]_ij of nodal values (5.2.2),
    or [f_x], [f_y], [f_z] on a 3D grid (7.1.2).

    ``grid`` is an (i*, j*, 2) array of node coordinates indexed [i-1, j-1]
    (or (i*, j*, k*, 3) indexed [i-1, j-1, k-1]), ``values`` an (i*, j*)
    (or (i*, j*, k*)) array of f_ij.  Indices leaving the grid are replaced
    by the nearest boundary index, as the book prescribes.  The formulas are
    exact for a linear f on any grid where the denominator does not vanish.
    Returns the pair (f_x, f_y) of (i*, j*) arrays (3D: the triple).
    """
    grid = jnp.asarray(grid if is_traced(grid) else real_array("grid", grid), jnp.float64)
    values = jnp.asarray(values if is_traced(values) else real_array("values", values),
                         jnp.float64)
    d = grid.shape[-1] if grid.ndim in (3, 4) else 0
    if grid.ndim != d + 1 or d == 0 or min(grid.shape[:-1]) < 2:
        raise ShapeError(f"grid must have shape (i*, j*, 2) or (i*, j*, k*, 3), "
                         f"got {grid.shape}")
    if values.shape != grid.shape[:-1]:
        raise ShapeError(f"values must have shape {grid.shape[:-1]}, got {values.shape}")
    if d == 3:
        return _chain3(values, *_first3(_pad3(grid)))
    p = _pad(grid)
    xs, xe = _d_xi(p), _d_eta(p)
    return _chain(values, xs[..., 0], xe[..., 0], xs[..., 1], xe[..., 1])


# -- the 3D stencils of 7.1.2 (same boundary rule) ------------------------------
def _pad3(a):
    """Edge padding of the three grid axes of an (i*, j*, k*[, ...]) array."""
    return jnp.pad(a, ((1, 1),) * 3 + ((0, 0),) * (a.ndim - 3), mode="edge")


def _at(p, di, dj, dk):
    """a_{i+di, j+dj, k+dk} at every node, from the edge-padded array ``p``."""
    return p[1 + di:p.shape[0] - 1 + di, 1 + dj:p.shape[1] - 1 + dj,
             1 + dk:p.shape[2] - 1 + dk]


#: unit offsets along xi, eta, mu
_E3 = ((1, 0, 0), (0, 1, 0), (0, 0, 1))


def _first3(p):
    """[a_xi], [a_eta], [a_mu] = (a_{+} - a_{-}) / 2 along each axis (7.1.2)."""
    return tuple(0.5 * (_at(p, *e) - _at(p, *(-c for c in e))) for e in _E3)


def _second3(p):
    """The six second differences of 7.1.2: [a_xixi], [a_etaeta], [a_mumu] and
    the mixed [a_xieta], [a_ximu], [a_etamu], e.g.

        [a_xieta] = (a_{i+1,j+1} - a_{i+1,j-1} - a_{i-1,j+1} + a_{i-1,j-1}) / 4

    (the book prints a_{i+1,j-1} twice and drops a_{i-1,j+1}; corrected)."""
    c = _at(p, 0, 0, 0)
    pure = tuple(_at(p, *e) - 2.0 * c + _at(p, *(-t for t in e)) for e in _E3)

    def mixed(a, b):
        s = lambda sa, sb: _at(p, *(sa * x + sb * y for x, y in zip(a, b)))  # noqa: E731
        return 0.25 * (s(1, 1) - s(1, -1) - s(-1, 1) + s(-1, -1))

    return pure + (mixed(*_E3[:2]), mixed(_E3[0], _E3[2]), mixed(*_E3[1:]))


def _chain3(g, xs, xe, xm):
    """[g_x], [g_y], [g_z] of 7.1.2 from the grid derivatives xs = [r_xi] (i*, j*,
    k*, 3), xe = [r_eta], xm = [r_mu]: the solution of r_xi . grad g = g_xi,
    r_eta . grad g = g_eta, r_mu . grad g = g_mu,

        grad g = (g_xi r_eta x r_mu + g_eta r_mu x r_xi + g_mu r_xi x r_eta) / J,
        J = r_xi . (r_eta x r_mu).

    (The book's printed components have r_xi's z_xi / y_xi / x_xi replaced by
    z_mu / y_mu ... in their third terms, and the same slip in its J; corrected.)
    Where J vanishes the derivative is set to 0.  Returns three (i*, j*, k*) arrays.
    """
    gs, ge, gm = _first3(_pad3(g))
    n1, n2, n3 = jnp.cross(xe, xm), jnp.cross(xm, xs), jnp.cross(xs, xe)
    jac = (xs * n1).sum(-1)
    grad = gs[..., None] * n1 + ge[..., None] * n2 + gm[..., None] * n3
    return tuple(_safe_div(grad[..., a], jac) for a in range(3))


def _update3(grid, f, movable, tau, direct=False):
    """The increment tau [L] / (2 C^11 + 2 C^22 + 2 C^33) of (7.4) at every movable
    node of an (i*, j*, k*, 3) grid.

    (7.3) is used multiplied by det G^{r xi} = J^2 D^2 (the book's g^{kl}_{xi r}
    are the cofactors C^{kl} of G^{r xi} over its determinant), so that nothing is
    divided by J:

        L(r)_a = sum_kl C^{kl} r_a,kl - J^2 D sum_b d/du^b (G_ur^{ab} D),
        G_ur^{ab} D = (delta_ab D^2 - f_a f_b) / D,

    which with f = 0 is the 3D Winslow operator C^{kl} r_kl.  ``direct``: the
    direct Laplace operator r_xixi + r_etaeta + r_mumu (C = I).
    """
    p = _pad3(grid)
    xss, xee, xmm, xse, xsm, xem = _second3(p)
    if direct:
        return jnp.where(movable[..., None], tau * (xss + xee + xmm) / 6.0, 0.0)
    xs, xe, xm = _first3(p)
    g = {(0, 0): (xs * xs).sum(-1), (1, 1): (xe * xe).sum(-1), (2, 2): (xm * xm).sum(-1),
         (0, 1): (xs * xe).sum(-1), (0, 2): (xs * xm).sum(-1), (1, 2): (xe * xm).sum(-1)}
    if f is not None:
        fd = _first3(_pad3(f))
        g = {(a, b): v + fd[a] * fd[b] for (a, b), v in g.items()}
    g11, g22, g33, g12, g13, g23 = (g[k] for k in ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2),
                                                   (1, 2)))
    c11, c22, c33 = g22 * g33 - g23 * g23, g11 * g33 - g13 * g13, g11 * g22 - g12 * g12
    c12, c13, c23 = g13 * g23 - g12 * g33, g12 * g23 - g13 * g22, g12 * g13 - g11 * g23
    lap = sum(c[..., None] * d for c, d in zip((c11, c22, c33, 2.0 * c12, 2.0 * c13, 2.0 * c23),
                                               (xss, xee, xmm, xse, xsm, xem)))
    if f is not None:
        grad = _chain3(f, xs, xe, xm)
        d = jnp.sqrt(1.0 + sum(t * t for t in grad))
        div = []
        for a in range(3):
            terms = []
            for b in range(3):
                h = ((d * d if a == b else 0.0) - grad[a] * grad[b]) / d
                terms.append(_chain3(h, xs, xe, xm)[b])
            div.append(sum(terms))
        jac = (xs * jnp.cross(xe, xm)).sum(-1)
        lap = lap - (jac * jac * d)[..., None] * jnp.stack(div, axis=-1)
    den = 2.0 * (c11 + c22 + c33)
    step = tau * _safe_div(lap, den[..., None])
    return jnp.where(movable[..., None], step, 0.0)


def _update(grid, f, movable, tau, direct=False):
    """The increment tau [L]/(2 alpha + 2 gamma) of (5.17) at every movable node
    (on an (i*, j*, k*, 3) grid: :func:`_update3`, (7.4)).

    ``f`` is None (Winslow, 4.2) or the (i*, j*) array of c_a f_ij (5.15).
    ``direct`` replaces L by the direct Laplace operator x_xixi + x_etaeta of 4.1
    (alpha = gamma = 1, beta = 0).
    """
    if grid.ndim == 4:
        return _update3(grid, f, movable, tau, direct)
    p = _pad(grid)
    xss = p[2:, 1:-1] - 2.0 * grid + p[:-2, 1:-1]
    xee = p[1:-1, 2:] - 2.0 * grid + p[1:-1, :-2]
    if direct:
        return jnp.where(movable[..., None], 0.25 * tau * (xss + xee), 0.0)
    xs, xe = _d_xi(p), _d_eta(p)                              # (i*, j*, 2)
    xse = 0.25 * (p[2:, 2:] - p[2:, :-2] - p[:-2, 2:] + p[:-2, :-2])
    alpha = (xe * xe).sum(-1)
    beta = (xs * xe).sum(-1)
    gamma = (xs * xs).sum(-1)
    lap = alpha[..., None] * xss - 2.0 * beta[..., None] * xse + gamma[..., None] * xee
    if f is not None:
        pf = _pad(f)
        fs, fe = _d_xi(pf), _d_eta(pf)
        alpha = alpha + fe * fe
        beta = beta + fs * fe
        gamma = gamma + fs * fs
        lap = alpha[..., None] * xss - 2.0 * beta[..., None] * xse + gamma[..., None] * xee
        dx = (xs[..., 0], xe[..., 0], xs[..., 1], xe[..., 1])
        fx, fy = _chain(f, *dx)
        d = jnp.sqrt(1.0 + fx * fx + fy * fy)
        g11 = (1.0 + fy * fy) / d
        g12 = fx * fy / d
        g22 = (1.0 + fx * fx) / d
        g11x, _ = _chain(g11, *dx)
        g12x, g12y = _chain(g12, *dx)
        _, g22y = _chain(g22, *dx)
        jac = dx[0] * dx[3] - dx[1] * dx[2]
        w = jac * jac * d
        src = jnp.stack([w * (g11x - g12y), w * (-g12x + g22y)], axis=-1)
        lap = lap - src
    den = 2.0 * alpha + 2.0 * gamma
    step = tau * _safe_div(lap, den[..., None])
    return jnp.where(movable[..., None], step, 0.0)


def _nodal_f(grid, control, values, c_a):
    """c_a f_ij on the current grid: a callable of (n, d) points or fixed values."""
    if control is None:
        if values is None:
            return None
        return c_a * values
    shape, d = grid.shape[:-1], grid.shape[-1]
    n = int(np.prod(shape))
    fv = jnp.asarray(control(_to_points(grid)), dtype=jnp.float64)   # n(i, j[, k]) order
    if fv.shape != (n,):
        raise ShapeError(f"control function must map (n, {d}) points to (n,) values, "
                         f"got output shape {fv.shape} for n = {n}")
    return c_a * _to_grid(fv[:, None], shape)[..., 0]


def winslow_step(grid, movable, *, tau=0.5, control=None, values=None, c_a=1.0):
    """One Jacobi step (5.17) on an (i*, j*, 2) array -- or (7.4) on an
    (i*, j*, k*, 3) array; returns the new array.

    ``movable`` is an (i*, j*[, k*]) boolean array; ``control`` a JAX callable
    of (n, d) points in n(i, j[, k]) order or None; ``values`` fixed nodal f as
    an (i*, j*[, k*]) array (used when ``control`` is None).
    """
    if not is_traced(grid):
        g = real_array("grid", grid, finite=True)
        if g.ndim not in (3, 4) or g.shape[-1] != g.ndim - 1 or min(g.shape[:-1]) < 3:
            raise ShapeError(f"grid must be (i*, j*, 2) or (i*, j*, k*, 3) with every size "
                             f">= 3, got {g.shape}")
    if not is_traced(movable):
        m = np.asarray(movable)
        if m.dtype != np.bool_ or m.shape != np.shape(grid)[:-1]:
            raise ShapeError(f"movable must be a bool mask of shape {np.shape(grid)[:-1]}, "
                             f"got {m.dtype} {m.shape}")
    if not is_traced(tau):
        tau, _ = check_iteration(tau, 0)
    if not is_traced(c_a):
        real_arg("c_a", c_a, error=ShapeError)
    if control is not None and not callable(control):
        raise ShapeError(f"control must be None or a JAX callable of (n, d) points, got "
                         f"{type(control).__name__}")
    if control is None and values is not None and not is_traced(values):
        v = real_array("values", values, finite=True)
        if v.shape != np.shape(grid)[:-1]:
            raise ShapeError(f"values must have shape {np.shape(grid)[:-1]}, got {v.shape}")
    grid = jnp.asarray(grid, dtype=jnp.float64)
    f = _nodal_f(grid, control, values, c_a)
    return grid + _update(grid, f, jnp.asarray(movable, bool), tau)


def _grid_corner_jacobians(g, sign):
    """The four doubled corner-triangle areas J_k (3.9) of every cell, by slicing.

    Cell N(i, j) has the counter-clockwise corners n(i,j), n(i+1,j), n(i+1,j+1),
    n(i,j+1); J_k = (x_{k+1} - x_k) x (x_{k-1} - x_k).  ``sign`` = -1 when the
    mesh stores the cells in the reversed (clockwise-in-(i, j)) order.
    """
    c = [g[:-1, :-1], g[1:, :-1], g[1:, 1:], g[:-1, 1:]]

    def cross(a, b):
        return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]

    return sign * jnp.stack([cross(c[(k + 1) % 4] - c[k], c[k - 1] - c[k])
                             for k in range(4)])


#: iterations per compiled chunk; the Python loop over chunks keeps max_iter
#: out of the compiled code (one compilation per grid shape and control)
_CHUNK = 512


@partial(jax.jit, static_argnames=("control", "use_values", "direct", "sign"))
def _run(grid, movable, corners, values, tau, c_a, tol, scale, n_steps, *, control,
         use_values, direct, sign):
    """Up to ``n_steps`` (<= _CHUNK) steps of (5.17) in a ``lax.while_loop``."""
    def step(g):
        f = None if direct else _nodal_f(g, control, values if use_values else None, c_a)
        return _update(g, f, movable, tau, direct)
    return iterate_chunk(step, grid, corners, tol, scale, n_steps, sign)


def iterate_chunk(step, grid, corners, tol, scale, n_steps, sign):
    """The explicit iteration x <- x + step(x) (5.17), up to ``n_steps`` (<= _CHUNK)
    times in a ``lax.while_loop`` (traced inside the caller's jit): stops when the
    update divided by ``scale`` falls below ``tol`` or is not finite (the last
    finite grid is kept).  Returns (steps, grid, stopped, residual, folded,
    min J) with the per-step history; shared by :func:`winslow`, :func:`laplace`
    (2D and 3D) and the surface generator (:mod:`gridjax.surfaces.fd`).
    ``corners`` are the simplices counted (corner triangles; the 24 tetrahedra
    of (7.5) per hexahedron), gathered unless ``sign`` says the structured
    quads' corner triangles can be sliced."""
    def jk(g):
        if sign:
            return _grid_corner_jacobians(g, sign).ravel()
        return simplex_jacobians(_to_points(g), corners)

    def body(carry):
        k, g, _, res, fold, minj = carry
        dg = step(g)
        r = jnp.max(jnp.abs(dg)) / scale
        g_new = g + dg
        ok = jnp.isfinite(r) & jnp.all(jnp.isfinite(g_new))
        g = jnp.where(ok, g_new, g)
        j = jk(g)
        res = res.at[k].set(r)
        fold = fold.at[k].set(jnp.sum(j <= 0))
        minj = minj.at[k].set(jnp.min(j))
        stop = (r < tol) | ~ok
        return k + 1, g, stop, res, fold, minj

    def cond(carry):
        k, _, stop, *_ = carry
        return (k < n_steps) & ~stop

    init = (jnp.asarray(0), grid, jnp.asarray(False),
            jnp.full(_CHUNK, jnp.nan), jnp.zeros(_CHUNK, jnp.int64),
            jnp.full(_CHUNK, jnp.nan))
    return jax.lax.while_loop(cond, body, init)


def _mean_cell_size(mesh: Mesh) -> float:
    """(area or volume / cells)^(1/dim); the mean edge length if that is 0."""
    area = abs(float(mesh._signed_measure(mesh.points, mesh.cells).sum()))
    if area > 0:
        return float((area / mesh.n_cells) ** (1.0 / mesh.dim))
    e = mesh.points[mesh.cells[:, [1, 2, 3, 0]]] - mesh.points[mesh.cells[:, :4]]
    h = float(np.linalg.norm(e, axis=-1).mean())
    return h if h > 0 else 1.0


def _check_mesh(mesh, name, classes=(QuadMesh,)):
    kinds = " or ".join(c.__name__ for c in classes)
    if not isinstance(mesh, classes):
        raise ShapeError(f"{name} needs a structured {kinds}, got {type(mesh).__name__}")
    if mesh.shape is None:
        raise ShapeError(f"{name} needs a structured {type(mesh).__name__} (mesh.shape is "
                         f"None); build it with {type(mesh).__name__}.structured(grid)")


def _control_values(mesh, control):
    """(callable or None, (i*, j*) nodal values or None) from ``control``."""
    if control is None:
        return None, None
    if callable(control):
        try:
            hash(control)
        except TypeError:   # jit needs a hashable static argument
            fn = control
            return (lambda p: fn(p)), None
        return control, None
    v = np.asarray(control)
    if v.dtype == object or not (np.issubdtype(v.dtype, np.floating)
                                 or np.issubdtype(v.dtype, np.integer)):
        raise ShapeError(f"control values must be real numbers, got dtype {v.dtype}")
    if v.shape != (mesh.n_nodes,):
        raise ShapeError(f"control values must have shape ({mesh.n_nodes},), got {v.shape}")
    v = v.astype(np.float64)
    bad = ~np.isfinite(v)
    if bad.any():
        raise NonFiniteError(f"control value at node {int(np.flatnonzero(bad)[0])} "
                             f"is not finite ({int(bad.sum())} such nodes)")
    return None, _to_grid(v[:, None], mesh.shape)[..., 0]


def _iterate(mesh, *, tau, max_iter, tol, control, c_a, direct, name):
    _check_mesh(mesh, name, (QuadMesh, HexMesh))
    tau, max_iter = check_iteration(tau, max_iter)
    real_arg("c_a", c_a, nonneg=True, error=GridError)
    real_arg("tol", tol, nonneg=True, error=GridError)      # 0: run to max_iter
    shape = mesh.shape
    grid = mesh.grid()
    section, leaves = (("7.1.2", "will leave the boundary surface") if mesh.dim == 3 else
                       ("5.2.2", "will leave the boundary curve"))
    movable, sign, corners = grid_layout(mesh, f"{name}: ", section, leaves, stacklevel=4)
    fn, values = _control_values(mesh, control)
    args = (jnp.asarray(movable), jnp.asarray(corners),
            jnp.asarray(values if values is not None else np.zeros(shape)),
            jnp.float64(tau), jnp.float64(c_a), jnp.float64(tol),
            jnp.float64(_mean_cell_size(mesh)))
    static = dict(control=fn, use_values=values is not None, direct=direct, sign=sign)
    return drive_chunks(mesh, grid, lambda g, n: _run(g, *args, n, **static), max_iter, tol)


def check_iteration(tau, max_iter):
    """tau in (0, 1] (5.17) and max_iter >= 0, as numbers (GridError otherwise:
    "0.3" is not a number, 2.5 iterations are not a count)."""
    tau = float(real_arg("tau", tau, error=GridError))
    if not 0.0 < tau <= 1.0:
        raise GridError(f"tau must lie in (0, 1] (5.17), got {tau}")
    return tau, count_arg("max_iter", max_iter, least=0, error=GridError, most=2 ** 62)


def grid_layout(mesh, who, section, leaves, stacklevel):
    """The (i*, j*[, k*]) movable mask of a structured mesh (a warning when boundary
    nodes may move: the clamped stencil of ``section`` moves them off the
    boundary), the cell orientation (1: the structured cells, -1: reversed, 0: a
    general cell list, whose corner triangles are gathered; 0 for hexahedra) and
    the corner triangles (hexahedra: the 24 tetrahedra of 7.5)."""
    shape = mesh.shape
    movable = _to_grid(mesh.movable[:, None], shape)[..., 0]
    edge = np.zeros(shape, bool)
    for axis in range(len(shape)):
        idx = [slice(None)] * len(shape)
        idx[axis] = [0, -1]
        edge[tuple(idx)] = True
    if (movable & edge).any():
        warnings.warn(f"{who}some nodes on the boundary of the structured grid are "
                      f"movable; they are updated with the clamped stencil of {section} "
                      f"and {leaves}", stacklevel=stacklevel)
    if len(shape) == 3:       # gathered: on XLA CPU faster than 24 sliced volumes
        return movable, 0, hexahedron_tetrahedra(mesh.cells).nodes
    cells = structured_cells(shape)
    if np.array_equal(mesh.cells, cells):
        sign = 1
    elif np.array_equal(mesh.cells, cells[:, ::-1]):
        sign = -1
    else:
        sign = 0
    return movable, sign, corner_triangles(mesh.cells).reshape(-1, 3)


def drive_chunks(mesh, grid, run, max_iter, tol) -> FDResult:
    """Call ``run(g, n)`` (a jitted chunk of :func:`iterate_chunk`) until it stops
    or ``max_iter`` steps are done; the FDResult with the joined history."""
    if max_iter == 0:
        empty = {"residual": np.zeros(0), "folded": np.zeros(0, np.int64),
                 "min_jacobian": np.zeros(0)}
        return FDResult(mesh.with_points(mesh.points), 0, False, empty)
    g = jnp.asarray(grid)
    done, parts = 0, []
    while done < max_iter:
        k, g, stop, res, fold, minj = run(g, jnp.asarray(min(_CHUNK, max_iter - done)))
        k = int(k)
        parts.append((np.asarray(res)[:k], np.asarray(fold)[:k], np.asarray(minj)[:k]))
        done += k
        if bool(stop):
            break
    res, fold, minj = (np.concatenate(a) for a in zip(*parts))
    converged = bool(done > 0 and np.isfinite(res[-1]) and res[-1] < tol)
    history = {"residual": res, "folded": fold, "min_jacobian": minj}
    return FDResult(mesh.with_points(_to_points(np.asarray(g))), done, converged, history)


def winslow(mesh: QuadMesh, *, tau: float = 0.5, max_iter: int = 2000,
            tol: float = 1e-10, control: Callable | np.ndarray | None = None,
            c_a: float = 1.0) -> FDResult:
    """Winslow's (4.2) / adaptive-harmonic (5.15) grid by the iteration (5.17);
    on a structured :class:`~gridjax.HexMesh` the 3D equations (7.3) by the
    iteration (7.4) (see the module docstring).

    Parameters
    ----------
    mesh:
        a structured :class:`~gridjax.QuadMesh` or :class:`~gridjax.HexMesh`
        (``mesh.shape`` set); its current nodes are the initial guess.  Only the movable nodes (``~mesh.fixed``)
        are updated; nodes on the grid boundary that are movable are updated
        with the book's clamped-index stencil, which does not keep them on the
        boundary curve (a warning is issued).
    tau:
        iteration parameter of (5.17), 0 < tau <= 1 (the book: 0 < tau < 1,
        usually 0.5).
    max_iter, tol:
        stop after ``max_iter`` Jacobi steps, or as soon as the largest nodal
        update divided by the mean cell size drops below ``tol``.  This measures
        the update, not the error: with tau = 0.5 the Jacobi iteration contracts
        slowly (about 1 - tau pi^2 / (2 (i*-1)^2) per step on a square), so a
        41 x 41 grid needs of order 10^4 steps for tol = 1e-12.
    control:
        None (Winslow, f = 0); a JAX-traceable callable mapping (n, 2) points
        ((n, 3) for a HexMesh), in the mesh's node order, to (n,) values of f, re-evaluated at the moving
        nodes every step (step 1 of the algorithm of 5.2.2); or (n,) nodal values
        f_ij, attached to the nodes and held fixed while they move.
    c_a:
        the surface is z = c_a f (end of 5.2.2); a larger c_a puts more nodes
        into layers of high gradient of f.

    Returns
    -------
    :class:`FDResult`; the input mesh is not modified.  If a step produces
    non-finite coordinates the iteration stops at the last finite grid with
    ``converged = False``.  Nothing prevents folding: check
    ``history['folded']`` or :func:`gridjax.is_unfolded`.
    """
    return _iterate(mesh, tau=tau, max_iter=max_iter, tol=tol, control=control,
                    c_a=c_a, direct=False, name="winslow")


def laplace(mesh: QuadMesh, *, tau: float = 0.5, max_iter: int = 2000,
            tol: float = 1e-10) -> FDResult:
    """The direct Laplace generator x_xixi + x_etaeta = 0, y_xixi + y_etaeta = 0 (4.1)
    (on a HexMesh: r_xixi + r_etaeta + r_mumu = 0, the seven-point stencil, step
    tau [L] / 6).

    The same Jacobi iteration (5.17) with alpha = gamma = 1, beta = 0.  This is the
    generator of section 4.1 that folds on Prokopov's example: the map
    x = (xi^2 - eta^2)/2 - 2 xi/3, y = xi eta + xi/2 - eta/3 is harmonic (and the
    five-point Laplacian is exact for it), and its Jacobian is negative near
    eta = 0, 1/3 < xi < 2/3.  Arguments and result as for :func:`winslow`.
    """
    return _iterate(mesh, tau=tau, max_iter=max_iter, tol=tol, control=None,
                    c_a=1.0, direct=True, name="laplace")
