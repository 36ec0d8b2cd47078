"""The error measures of chapter 12 of Ivanenko's lectures and its test problem.

:func:`chapter12_errors` computes E0, E1, E2, E3 as defined there, the sup
norms sampled on an s x s tensor grid of (xi, eta) in every cell (edges and
vertices included); :func:`problem_12` gives the test problem (12.1) and its
solution (12.2) in the form (11.1) of :mod:`gridjax.fem.assembly`;
:func:`integral_errors` gives the L2 and H1 errors (and the book's ||.||_1 of
11.1, which has no square root).  The discrete solution is the bilinear
isoparametric interpolant of its nodal values (:mod:`gridjax.fem.reference`).
"""
from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..errors import FEMParameterError, ShapeError, count_arg, real_arg
from ..mesh import is_traced
from .assembly import (_check_convex, _check_finite, _check_mesh, _is_concrete, _points,
                       _real)
from .reference import _cell_geometry, _shape_j


class Problem12(NamedTuple):
    """Test problem (12.1) in the form (11.1), with its exact solution (12.2)."""
    eps: float
    r: object
    p: Callable
    f: Callable
    u: Callable
    grad: Callable


def problem_12(eps) -> Problem12:
    """eps (u_xx + u_yy) + u_x = pi sin(pi y) on the unit square, u = 0 on the
    boundary (12.1), written as (11.1): multiply by -1, then
    -div(eps grad u) + q . grad u = -pi sin(pi y) with q = (-1, 0) = (-p_y, p_x),
    so r = eps, p = y, f = -pi sin(pi y) (q points to -x: the boundary layer
    is at x = 0).

    u = sin(pi y) [(1-c) e^{ax} + c e^{bx} - 1] / (pi eps) (12.2), with
    a, b = (-1 +- sqrt(1 + 4 pi^2 eps^2)) / (2 eps), c = (e^a - 1)/(e^a - e^b),
    evaluated as [(1-c) expm1(ax) + c expm1(bx)] to avoid cancellation.
    ``eps`` may be a JAX tracer.
    """
    if not is_traced(eps):
        real_arg("eps", eps, positive=True, error=FEMParameterError)
        if eps > 1e150:                                  # eps^2 overflows float64
            raise FEMParameterError(f"eps must be <= 1e150, got {eps!r}")
    s = jnp.sqrt(1.0 + 4.0 * jnp.pi ** 2 * eps ** 2)
    a = (-1.0 + s) / (2.0 * eps)
    b = (-1.0 - s) / (2.0 * eps)
    c = jnp.expm1(a) / (jnp.exp(a) - jnp.exp(b))

    def g(x):
        return (1.0 - c) * jnp.expm1(a * x) + c * jnp.expm1(b * x)

    def u(x, y):
        return jnp.sin(jnp.pi * y) * g(x) / (jnp.pi * eps)

    def grad(x, y):
        gx = (1.0 - c) * a * jnp.exp(a * x) + c * b * jnp.exp(b * x)
        return (jnp.sin(jnp.pi * y) * gx / (jnp.pi * eps),
                jnp.cos(jnp.pi * y) * g(x) / eps)

    if _is_concrete(eps):
        u, grad = jax.jit(u), jax.jit(grad)
    return Problem12(eps=eps, r=eps, p=lambda x, y: y,
                     f=lambda x, y: -jnp.pi * jnp.sin(jnp.pi * y), u=u, grad=grad)


def _check_exact(u_exact, grad_exact, optional=False):
    if not callable(u_exact):
        raise FEMParameterError(f"u_exact must be a callable u(x, y), got "
                                f"{type(u_exact).__name__}")
    if not (callable(grad_exact) or (optional and grad_exact is None)):
        raise FEMParameterError(f"grad_exact must be a callable (x, y) -> (u_x, u_y), got "
                                f"{type(grad_exact).__name__}")


def _nodal_u(mesh, u_nodal):
    u = _real("u_nodal", u_nodal)
    if u.shape != (mesh.n_nodes,):
        raise ShapeError(f"u_nodal must have shape ({mesh.n_nodes},), got {u.shape}")
    _check_finite("u_nodal", u, lambda i: f"at node {int(i[0])}")
    return u


def _grad_pair(grad_exact, xs, ys):
    g = grad_exact(xs, ys)
    b = lambda v: jnp.broadcast_to(jnp.asarray(v, jnp.float64), xs.shape)  # noqa: E731
    if isinstance(g, (tuple, list)) and len(g) == 2:
        return b(g[0]), b(g[1])
    g = jnp.asarray(g)
    if g.ndim >= 1 and g.shape[-1] == 2 and g.shape[:-1] == xs.shape:
        return b(g[..., 0]), b(g[..., 1])
    raise ShapeError("grad_exact(x, y) must return (u_x, u_y) or an array (..., 2)")


def chapter12_errors(mesh, u_nodal, u_exact, grad_exact=None, samples=8, points=None):
    """The error measures E0, E1, E2, E3 of chapter 12 (dict of 0-d arrays).

    E0 = max |u - u_0^h| / (u_max - u_min), u_0^h the cell mean of the four
    vertex values; E1 = max |u - u^h| / (u_max - u_min), u^h the bilinear
    isoparametric interpolant of the nodal values; E2 = max over nodes of
    |u(x_ij) - u_ij| / (u_max - u_min); E3 = max(|u_x - u^h_x|, |u_y - u^h_y|) /
    max |grad u| (only when ``grad_exact(x, y) -> (u_x, u_y)`` is given).
    The maxima over (x, y), and u_max, u_min, max |grad u|, are taken over an
    ``samples`` x ``samples`` tensor grid of (xi, eta) in [0, 1]^2 (edges and
    vertices included) mapped into every cell; on cell edges the cell's own
    u_0^h and grad u^h are used (both are discontinuous there).
    """
    _check_mesh(mesh)
    count_arg("samples", samples, least=2, error=FEMParameterError, most=4096)
    _check_exact(u_exact, grad_exact, optional=True)
    x = _points(mesh, points)
    _check_convex(x, mesh.cells)
    u = _nodal_u(mesh, u_nodal)
    t = np.linspace(0.0, 1.0, int(samples))
    xi, eta = (jnp.asarray(a.ravel()) for a in np.meshgrid(t, t, indexing="ij"))
    cells = jnp.asarray(mesh.cells)
    xs, ys = _sample_points(x, cells, xi, eta)                 # (m, S)
    ue = jnp.broadcast_to(jnp.asarray(u_exact(xs, ys), jnp.float64), xs.shape)
    un = jnp.broadcast_to(jnp.asarray(u_exact(x[:, 0], x[:, 1]), jnp.float64), u.shape)
    if grad_exact is None:
        return _c12_kernel(x, u, cells, xi, eta, ue, un)
    ux, uy = _grad_pair(grad_exact, xs, ys)
    return _c12_kernel(x, u, cells, xi, eta, ue, un, ux, uy)


@jax.jit
def _sample_points(x, cells, xi, eta):
    N, _, _ = _shape_j(xi, eta)
    return x[cells, 0] @ N.T, x[cells, 1] @ N.T


@jax.jit
def _c12_kernel(x, u, cells, xi, eta, ue, un, ux=None, uy=None):
    N, _, _ = _shape_j(xi, eta)
    X, Y, U = x[cells, 0], x[cells, 1], u[cells]               # (m, 4)
    rng = ue.max() - ue.min()
    out = {"E0": jnp.abs(ue - U.mean(1, keepdims=True)).max() / rng,
           "E1": jnp.abs(ue - U @ N.T).max() / rng,
           "E2": jnp.abs(un - u).max() / rng}
    if ux is not None:
        _, gx, gy = _cell_geometry(X, Y, xi, eta)              # (m, S, 4)
        uxh = (gx * U[:, None, :]).sum(-1)
        uyh = (gy * U[:, None, :]).sum(-1)
        gmax = jnp.sqrt(ux ** 2 + uy ** 2).max()
        out["E3"] = jnp.maximum(jnp.abs(ux - uxh).max(), jnp.abs(uy - uyh).max()) / gmax
    return out


def integral_errors(mesh, u_nodal, u_exact, grad_exact, order=4, points=None):
    """Integral norms of e = u - u^h (u^h bilinear isoparametric), by an
    ``order`` x ``order`` Gauss-Legendre rule in every cell.

    Returns L2 = sqrt(int e^2), H1_semi = sqrt(int |grad e|^2),
    H1 = sqrt(int e^2 + |grad e|^2), and ``norm1_book`` = int (e^2 + e_x^2 + e_y^2),
    the book's ||.||_1 of 11.1 exactly as printed (no square root, so it
    behaves as the square of the H1 norm).
    """
    _check_mesh(mesh)
    count_arg("order", order, least=1, error=FEMParameterError, most=64)
    _check_exact(u_exact, grad_exact)
    x = _points(mesh, points)
    _check_convex(x, mesh.cells)
    u = _nodal_u(mesh, u_nodal)
    gp, gw = np.polynomial.legendre.leggauss(int(order))
    gp, gw = 0.5 * (gp + 1.0), 0.5 * gw
    xi, eta = (jnp.asarray(a.ravel()) for a in np.meshgrid(gp, gp, indexing="ij"))
    w = jnp.asarray(np.outer(gw, gw).ravel())
    cells = jnp.asarray(mesh.cells)
    xs, ys = _sample_points(x, cells, xi, eta)
    ue = jnp.broadcast_to(jnp.asarray(u_exact(xs, ys), jnp.float64), xs.shape)
    ux, uy = _grad_pair(grad_exact, xs, ys)
    return _integral_kernel(x, u, cells, xi, eta, w, ue, ux, uy)


@jax.jit
def _integral_kernel(x, u, cells, xi, eta, w, ue, ux, uy):
    N, _, _ = _shape_j(xi, eta)
    X, Y, U = x[cells, 0], x[cells, 1], u[cells]
    J, gx, gy = _cell_geometry(X, Y, xi, eta)
    e = ue - U @ N.T
    ex = ux - (gx * U[:, None, :]).sum(-1)
    ey = uy - (gy * U[:, None, :]).sum(-1)
    wJ = w[None] * J
    l2 = (wJ * e ** 2).sum()
    h1 = (wJ * (ex ** 2 + ey ** 2)).sum()
    return {"L2": jnp.sqrt(l2), "H1_semi": jnp.sqrt(h1), "H1": jnp.sqrt(l2 + h1),
            "norm1_book": l2 + h1}
