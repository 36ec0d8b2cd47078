"""A prototype alternative to the library's autodiff assembly (profiling only).

``gridjax.assemble.energy_residual_blocks`` gets, for each vertex a and
coordinate j, the column d(grad_a E)/dx_{a,j} by a ``jax.jvp`` of a reverse-mode
gradient (forward-over-reverse): (d+1) d Hessian-vector passes, each with its
own transpose (reverse) pass.  On XLA CPU these compile to more materialised
per-simplex temporaries than the closed form (XLA's cost analysis: ~1000 vs
~670 bytes accessed per simplex in 2D).

:func:`energy_residual_blocks_fwd` computes the same (E, R, B) with

* the residual from ONE reverse pass over all vertex coordinates, and
* each diagonal-block entry d^2 E / dx_{a,i} dx_{a,j} (i <= j, the block is
  symmetric) by forward-over-forward ``jax.jvp`` along single coordinates,
  the other coordinates closed over (so their tangents are symbolic zeros):
  (d+1) d (d+1) / 2 second-order forward passes and no transposes.

Same functional, same gathers and the same ``segment_sum`` scatter as the
library; it agrees with it to rounding.  It uses the library's private helpers
(``_context``, ``_vertices``, ``_jacobian``), so it may need updating when
those change.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from gridjax import assemble as asm


def energy_residual_blocks_fwd(x, prob, spec, metric=None, mode="barrier", eps=0.0):
    n, d = x.shape
    k = d + 1
    cinv, gbar = asm._context(x, prob, metric)
    denom = asm.make_denom(mode, eps)
    w = prob.weight
    X = asm._vertices(x, prob)
    flat = [X[v][i] for v in range(k) for i in range(d)]

    def per_simplex(*f):
        Xf = [list(f[v * d:(v + 1) * d]) for v in range(k)]
        return w * spec.density(asm._jacobian(Xf, cinv), gbar, denom)

    def total(*f):
        return jnp.sum(per_simplex(*f))

    ones = jnp.ones_like(flat[0])
    g = jax.grad(total, argnums=tuple(range(len(flat))))(*flat)

    def second(ki, kj):
        """d^2 (w density) / dx_ki dx_kj for every simplex, forward over forward."""
        def at(ai, aj):
            f = list(flat)
            f[ki] = ai
            if kj != ki:
                f[kj] = aj
            return per_simplex(*f)
        if ki == kj:
            inner = lambda a: jax.jvp(lambda b: at(b, None), (a,), (ones,))[1]  # noqa: E731
            return jax.jvp(inner, (flat[ki],), (ones,))[1]
        inner = lambda aj: jax.jvp(lambda ai: at(ai, aj), (flat[ki],), (ones,))[1]  # noqa: E731
        return jax.jvp(inner, (flat[kj],), (ones,))[1]

    per_vertex = []
    for v in range(k):
        blk = [[None] * d for _ in range(d)]
        for i in range(d):
            for j in range(i, d):
                blk[i][j] = blk[j][i] = second(v * d + i, v * d + j)
        per_vertex.append(jnp.stack([g[v * d + i] for i in range(d)]
                                    + [blk[i][j] for i in range(d) for j in range(d)], axis=1))
    E = total(*flat)
    vals = jnp.concatenate(per_vertex, axis=0)
    acc = jax.ops.segment_sum(vals, prob.nodes.T.reshape(-1), n)
    mov = prob.movable
    R = jnp.where(mov[:, None], acc[:, :d], 0.0)
    B = jnp.where(mov[:, None, None], acc[:, d:].reshape(n, d, d), jnp.eye(d))
    return E, R, B
