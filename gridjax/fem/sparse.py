"""The differentiable sparse linear solve of the FEM systems of chapter 11.

:func:`sparse_solve` solves M u = rhs for a COO matrix by
:func:`jax.lax.custom_linear_solve` whose forward and transposed solves call
SciPy's sparse LU (``splu``) through :func:`jax.pure_callback` (CPU, host), so
it is differentiable in the matrix values and the right-hand side (the
implicit-function rule) and jittable; ``_sparse_solve_jit`` is its jitted form,
used by :func:`gridjax.fem.solve` and :meth:`gridjax.fem.FEMSystem.solve`.
"""
from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla


def _host_lu_solve(n, trans, rows, cols, vals, rhs):
    M = sp.csc_matrix((np.asarray(vals), (np.asarray(rows), np.asarray(cols))),
                      shape=(n, n))
    lu = spla.splu(M)
    return np.asarray(lu.solve(np.asarray(rhs, np.float64), trans=trans), np.float64)


def sparse_solve(rows, cols, vals, rhs):
    """Solve M u = rhs, M the COO matrix (``rows``, ``cols``, ``vals``), n = len(rhs).

    Differentiable in ``vals`` and ``rhs`` (forward and reverse mode, by
    :func:`jax.lax.custom_linear_solve`: du = M^{-1}(drhs - dM u), adjoints by
    M^T), jittable; the factorisations are SciPy ``splu`` on the host through
    :func:`jax.pure_callback` (one factorisation per solve and per transposed
    solve).  Duplicate (row, col) entries are summed.
    """
    n = int(rhs.shape[0])
    rows = jnp.asarray(rows)
    cols = jnp.asarray(cols)
    vals = jnp.asarray(vals, jnp.float64)
    rhs = jnp.asarray(rhs, jnp.float64)
    out = jax.ShapeDtypeStruct((n,), jnp.float64)

    def matvec(u):
        return jax.ops.segment_sum(vals * u[cols], rows, num_segments=n)

    def _solve(trans):
        def s(_matvec, b):
            return jax.pure_callback(partial(_host_lu_solve, n, trans), out, rows, cols,
                                     jax.lax.stop_gradient(vals), b,
                                     vmap_method="sequential")
        return s

    return jax.lax.custom_linear_solve(matvec, rhs, _solve("N"), _solve("T"))


_sparse_solve_jit = jax.jit(sparse_solve)
