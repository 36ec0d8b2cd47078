"""Small d x d matrices as nested lists of arrays ("structure of arrays").

The densities are evaluated for all simplices at once; entry (i, j) of a
matrix is an array over simplices (or a scalar).  Writing products, traces and
determinants as unrolled elementwise expressions lets XLA fuse a whole density,
its gradient and its Hessian-vector products into a few vectorised loops; the
same code on (S, 2, 2) arrays with batched matmuls or reductions over tiny axes
ran 10-30x slower on CPU.  A single simplex is the case of scalar entries.
"""
from __future__ import annotations

import jax.numpy as jnp


def as_lists(a):
    """(d, d, ...) array (or nested lists) -> nested lists of entries."""
    if isinstance(a, (list, tuple)):
        return [list(r) for r in a]
    return [[a[i, j] for j in range(a.shape[1])] for i in range(a.shape[0])]


def to_array(a):
    """Nested lists -> (d, d, ...) array."""
    return jnp.stack([jnp.stack([jnp.asarray(e) for e in r]) for r in a])


def dim(a) -> int:
    return len(a)


def transpose(a):
    return [list(r) for r in zip(*a)]


def mm(a, b):
    q, r = len(b), len(b[0])
    return [[sum(ai[c] * b[c][j] for c in range(q)) for j in range(r)] for ai in a]


def trace(a):
    return sum(a[i][i] for i in range(len(a)))


def det(a):
    d = len(a)
    if d == 1:
        return a[0][0]
    if d == 2:
        return a[0][0] * a[1][1] - a[0][1] * a[1][0]
    return (a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1])
            - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
            + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0]))


def det_magnitude(a):
    """The sum of the absolute values of the terms of :func:`det` (|a00 a11| +
    |a01 a10| in 2D): the scale of det's rounding error, which is below
    ~3 eps64 times this however the products are ordered or fused."""
    d = len(a)
    if d == 1:
        return jnp.abs(a[0][0])
    if d == 2:
        return jnp.abs(a[0][0] * a[1][1]) + jnp.abs(a[0][1] * a[1][0])
    p = [[0, 1, 2], [0, 2, 1], [1, 0, 2], [1, 2, 0], [2, 0, 1], [2, 1, 0]]
    return sum(jnp.abs(a[0][i] * a[1][j] * a[2][k]) for i, j, k in p)


def adjugate(a):
    """adj(A) = det(A) A^{-1}, computed without division."""
    d = len(a)
    if d == 1:
        return [[1.0]]
    if d == 2:
        return [[a[1][1], -a[0][1]], [-a[1][0], a[0][0]]]
    m = lambda i, j: (a[(i + 1) % 3][(j + 1) % 3] * a[(i + 2) % 3][(j + 2) % 3]  # noqa: E731
                      - a[(i + 1) % 3][(j + 2) % 3] * a[(i + 2) % 3][(j + 1) % 3])
    return [[m(j, i) for j in range(3)] for i in range(3)]


def solve(B, r):
    """B^{-1} r for a batch of d x d matrices B (..., d, d), d <= 3, r (..., d), by
    the adjugate: adj(B) r / det(B) (inf/NaN where det B = 0, as from LU).

    Not ``jnp.linalg.solve``: on CPU that is a LAPACK getrf call which splits a
    large batch over XLA's intra-op thread pool and waits for the parts; two
    such calls run side by side by XLA take every thread of a 2-core machine
    and wait for each other for ever (seen: the 3D block-Jacobi program at 25^3
    hung in ``jax::ParallelBatchMap``).  The closed form is also a few fused
    multiply-adds per node instead of a library call."""
    d = B.shape[-1]
    a = [[B[..., i, j] for j in range(d)] for i in range(d)]
    adj = adjugate(a) if d > 1 else [[jnp.ones_like(a[0][0])]]
    x = [sum(adj[i][j] * r[..., j] for j in range(d)) for i in range(d)]
    return jnp.stack(x, axis=-1) / det(a)[..., None]


def tr_adj(g):
    """tr(adj g) = det(g) tr(g^{-1}): 1 in 1D, tr g in 2D, principal minors in 3D."""
    d = len(g)
    if d == 1:
        return 1.0
    if d == 2:
        return g[0][0] + g[1][1]
    return (g[0][0] * g[1][1] - g[0][1] * g[1][0]
            + g[0][0] * g[2][2] - g[0][2] * g[2][0]
            + g[1][1] * g[2][2] - g[1][2] * g[2][1])
