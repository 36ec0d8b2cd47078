"""The control-surface metric frozen at corner nodes (5.3.4, 9.5, 9.6).

Nodal derivatives [f_x]_n, [f_y]_n are the book's area-weighted corner-triangle
formula (end of 5.3.4 and 9.6): every corner triangle k of every cell adds
J_k * grad f (the gradient of the linear interpolant on that triangle, times its
doubled area) to its corner node n(N, k), and the sum is divided by the sum of
the J_k.  A triangle of a triangle mesh adds to each of its three vertices.  The
formula is exact for linear f on any unfolded grid.

The metric of the graph surface (x, y, c_1 f_1, c_2 f_2, ...) is
gbar = I + sum_i c_i^2 grad f_i grad f_i^T (9.5); each component f_i is first
scaled so that f_max - f_min equals the diagonal of the bounding box (9.5).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from .. import small


def nodal_gradient(x, f, nodes, owners, n_nodes):
    """Area-weighted nodal gradients of nodal values ``f`` (n, q) -> (n, q, d).

    ``nodes`` (S, d+1) are the simplices, corner first; ``owners`` (S, r) the
    nodes each simplex contributes to (its corner for quad corner triangles).
    """
    X = x.T[:, nodes.T]                             # (d, d+1, S)
    A = X[:, 1:] - X[:, :1]                         # (d, d, S): A[i, c] = x_{c+1,i} - x_{0,i}
    F = f.T[:, nodes.T]                             # (q, d+1, S)
    df = F[:, 1:] - F[:, :1]                        # (q, d, S)
    Al = small.as_lists(A)
    adj = small.adjugate(Al)
    d = len(Al)
    # det(A) A^{-T} df = adj(A)^T df: J-weighted gradient of the linear interpolant
    jg = jnp.stack([sum(adj[c][i] * df[:, c] for c in range(d)) for i in range(d)],
                   axis=-1)                         # (q, S, d)
    jg = jnp.swapaxes(jg, 0, 1)                     # (S, q, d)
    detA = small.det(Al)                            # (S,)
    r = owners.shape[1]
    idx = owners.reshape(-1)
    num = jax.ops.segment_sum(jnp.repeat(jg, r, axis=0), idx, n_nodes)
    den = jax.ops.segment_sum(jnp.repeat(detA, r), idx, n_nodes)
    den = jnp.where(den == 0, 1.0, den)
    return num / den[:, None, None]


def scale_factors(x, f, scale=True):
    """The 9.5 scaling s_i of each column of f (n, q): f_max - f_min = bbox diagonal.

    The one place the scaling is written (jnp: traceable in x and f); the frozen
    metric applies it on the current grid every step, the consistent metric
    once on the starting grid (``Problem.fscale``).
    """
    f = jnp.asarray(f)
    f = f[:, None] if f.ndim == 1 else f
    if not scale:
        return jnp.ones(f.shape[1], f.dtype)
    span = jnp.max(x, axis=0) - jnp.min(x, axis=0)
    diag = jnp.sqrt(jnp.sum(span ** 2))
    rng = jnp.max(f, axis=0) - jnp.min(f, axis=0)
    return jnp.where(rng > 0, diag / jnp.where(rng > 0, rng, 1.0), 1.0)


def scale_control(x, f):
    """Scale each column of f (n, q) so that f_max - f_min = bbox diagonal (9.5)."""
    return f * scale_factors(x, f)


def graph_metric(grads, c2, identity=True):
    """gbar = I + sum_i c2_i grad f_i grad f_i^T, the metric of the graph surface
    (x, c_1 f_1, c_2 f_2, ...) (5.19, 9.5) -- the one place it is written.

    Entrywise: ``grads[i][a]`` is the a-th derivative of component i (an array
    of any shape: per node, per simplex); ``c2`` (q,) the squared factors
    (times the 9.5 scale).  Returns nested lists ``g[a][b]`` of that shape.
    Used by the frozen metric (nodal derivatives of 5.3.4, :func:`control_metric`)
    and by the consistent one (exact gradients, ``assemble``).  ``identity=False``
    leaves out I: the control's part of a surface metric (6.3, 6.7).
    """
    d = len(grads[0])
    return [[sum(c2[i] * grads[i][a] * grads[i][b] for i in range(len(grads)))
             + (identity and a == b) for b in range(d)] for a in range(d)]


def control_metric(x, f, c, nodes, owners, n_nodes, scale=True, identity=True):
    """Nodal frozen metric (:func:`graph_metric` of the 5.3.4 nodal gradients): (n, d, d)."""
    if scale:
        f = scale_control(x, f)
    grad = nodal_gradient(x, f, nodes, owners, n_nodes)        # (n, q, d)
    q, d = grad.shape[1], grad.shape[2]
    c2 = jnp.broadcast_to(jnp.asarray(c, x.dtype) ** 2, (q,))
    g = graph_metric([[grad[:, i, a] for a in range(d)] for i in range(q)], c2, identity)
    return jnp.stack([jnp.stack(row, axis=-1) for row in g], axis=-2)
