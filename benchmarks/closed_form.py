"""Hand-written closed-form kernel of the (adaptive-)harmonic functional, in JAX.

This is the book's per-corner-triangle formulas (5.21)-(5.22) of section 5.3.4
(with f = 0 they are the harmonic functional (4.12)), written out in ``jnp`` on
arrays of all corner triangles at once ("structure of arrays": each coordinate
of each vertex is an (S,) array), and scatter-added to the nodes with
``jax.ops.segment_sum`` exactly as ``gridjax.assemble.energy_residual_blocks``
does.  It returns the same (E, R (n, 2), B (n, 2, 2)) -- rows of fixed nodes
zero / identity -- and is used only as a reference/speed baseline for the
autodiff kernel.  It is not part of the library.

Vertex numbering.  gridjax stores a corner triangle as (k, k+1, k-1) in
counter-clockwise cell order, corner first; the book numbers its triangle
1 = k-1, 2 = k, 3 = k+1 in its *clockwise* order, which is our k+1, k, k-1.
So the book's vertices are ours as

    book 1 = simplex vertex 1,   book 2 = simplex vertex 0 (corner),
    book 3 = simplex vertex 2,

and the book's V = (x1-x2)(y3-y2) - (x3-x2)(y1-y2) is our positive doubled
area det A.  Each term carries the library's quadrature weight w_s (1/4).

The metric of the adaptive functional (5.21) is written for a general frozen
symmetric gbar = [[a, b], [b, c]] per simplex (a = 1 + f_x^2, b = f_x f_y,
c = 1 + f_y^2, sqrt(det gbar) = sqrt(1 + f_x^2 + f_y^2) for one control):

    U = (a D1 + c D2 + 2 b D3) / sqrt(ac - b^2),   F = U / V.

Vertex 3's U_xy is 2 b / sqrt(det gbar), like vertices 1 (and 4 b for vertex 2):
the book's "2 (f_y)_k / sqrt(...)" for vertex 3 is a misprint.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp


def _metric_entries(metric):
    """(a, b, c, 1/sqrt(det gbar)) per simplex, or Python scalars for gbar = I."""
    if metric is None:
        return 1.0, 0.0, 1.0, 1.0
    a, b, c = metric[0, 0], 0.5 * (metric[0, 1] + metric[1, 0]), metric[1, 1]
    return a, b, c, jax.lax.rsqrt(a * c - b * b)


def corner_terms(x1, y1, x2, y2, x3, y3, metric=None):
    """F and its first and (diagonal-block) second derivatives, (5.21)-(5.22).

    Arguments are the book's triangle vertices 1, 2 (the corner), 3, each an
    (S,) array.  Returns (F, [(F_x, F_y, F_xx, F_xy, F_yy) for vertex 1, 2, 3]).
    """
    a, b, c, rs = _metric_entries(metric)
    u1, v1 = x1 - x2, y1 - y2           # book 1 - book 2
    u3, v3 = x3 - x2, y3 - y2           # book 3 - book 2
    D1 = u1 * u1 + u3 * u3
    D2 = v1 * v1 + v3 * v3
    D3 = u1 * v1 + u3 * v3
    V = u1 * v3 - u3 * v1               # J_2
    ok = V > 0
    iV = 1.0 / jnp.where(ok, V, 1.0)
    U = (a * D1 + c * D2 + 2.0 * b * D3) * rs
    F = U * iV
    # second derivatives of U (constant): 2 g / sqrt(det g) at vertices 1, 3, 4 g / ... at 2
    Uxx, Uxy, Uyy = 2.0 * a * rs, 2.0 * b * rs, 2.0 * c * rs

    def vertex(px, py, Vx, Vy, m):
        # U_x = 2 (a px + b py) / s, U_y = 2 (c py + b px) / s with (px, py) the
        # derivative of the edge vectors; (5.22) with V_xx = V_xy = V_yy = 0
        Ux = 2.0 * (a * px + b * py) * rs
        Uy = 2.0 * (c * py + b * px) * rs
        Fx = (Ux - F * Vx) * iV
        Fy = (Uy - F * Vy) * iV
        Fxx = (m * Uxx - 2.0 * Fx * Vx) * iV
        Fyy = (m * Uyy - 2.0 * Fy * Vy) * iV
        Fxy = (m * Uxy - Fx * Vy - Fy * Vx) * iV
        return Fx, Fy, Fxx, Fxy, Fyy

    t1 = vertex(u1, v1, v3, -u3, 1.0)                       # V_x = y3 - y2, V_y = x2 - x3
    t2 = vertex(-(u1 + u3), -(v1 + v3), v1 - v3, u3 - u1, 2.0)  # y1 - y3, x3 - x1
    t3 = vertex(u3, v3, -v1, u1, 1.0)                       # y2 - y1, x1 - x2
    return F, ok, (t1, t2, t3)


def energy_residual_blocks(x, prob, metric=None):
    """Closed-form (E, R (n, 2), B (n, 2, 2)) of the (adaptive-)harmonic functional.

    Same contract as ``gridjax.assemble.energy_residual_blocks(x, prob, spec,
    metric)`` for the harmonic density on a quad mesh (C = I): E is +inf on a
    folded active simplex, whose derivative terms are zero (as the library's
    ``jnp.where`` barrier gives).
    """
    if prob.cinv is not None:
        raise ValueError("the closed form is for quad corner triangles (C = I) only")
    n = x.shape[0]
    xs, ys = x[:, 0], x[:, 1]
    nd = prob.nodes
    # book vertices 1, 2, 3 = simplex vertices 1, 0, 2
    i1, i2, i3 = nd[:, 1], nd[:, 0], nd[:, 2]
    F, ok, terms = corner_terms(xs[i1], ys[i1], xs[i2], ys[i2], xs[i3], ys[i3], metric)
    w = prob.weight
    E = jnp.sum(jnp.where(ok, w * F, jnp.inf))
    wz = jnp.where(ok, w, 0.0)
    vals = []
    for t in (terms[1], terms[0], terms[2]):     # simplex vertex order 0, 1, 2
        Fx, Fy, Fxx, Fxy, Fyy = (wz * q for q in t)
        vals.append(jnp.stack([Fx, Fy, Fxx, Fxy, Fxy, Fyy], axis=1))
    vals = jnp.concatenate(vals, axis=0)                    # (3 S, 6)
    idx = nd.T.reshape(-1)
    acc = jax.ops.segment_sum(vals, idx, n)
    mov = prob.movable
    R = jnp.where(mov[:, None], acc[:, :2], 0.0)
    B = jnp.where(mov[:, None, None], acc[:, 2:].reshape(n, 2, 2), jnp.eye(2))
    return E, R, B


def energy(x, prob, metric=None):
    """Closed-form total energy (+inf when an active simplex is folded)."""
    xs, ys = x[:, 0], x[:, 1]
    nd = prob.nodes
    a, b, c, rs = _metric_entries(metric)
    u1 = xs[nd[:, 1]] - xs[nd[:, 0]]
    v1 = ys[nd[:, 1]] - ys[nd[:, 0]]
    u3 = xs[nd[:, 2]] - xs[nd[:, 0]]
    v3 = ys[nd[:, 2]] - ys[nd[:, 0]]
    V = u1 * v3 - u3 * v1
    U = (a * (u1 * u1 + u3 * u3) + c * (v1 * v1 + v3 * v3) + 2.0 * b * (u1 * v1 + u3 * v3)) * rs
    ok = V > 0
    return jnp.sum(jnp.where(ok, prob.weight * U / jnp.where(ok, V, 1.0), jnp.inf))
