"""The differentiable sparse linear solve of the FEM systems of chapter 11.

:func:`sparse_solve` solves M u = rhs for a COO matrix by
:func:`jax.lax.custom_linear_solve` whose forward and transposed solves call
SciPy's sparse LU (``splu``) through :func:`jax.pure_callback` (CPU, host), so
it is differentiable in the matrix values and the right-hand side (the
implicit-function rule) and jittable; ``_sparse_solve_jit`` is its jitted form,
used (through ``solve_concrete``, which checks concrete values first) by
:func:`gridjax.fem.solve` and :meth:`gridjax.fem.FEMSystem.solve`.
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


def _check_coo(rows, cols, vals, rhs):
    """The COO arrays as JAX arrays, checked where concrete: integer indices in
    0 .. n-1 (an index out of range was a JAX runtime error from the host
    callback), one value per index pair, real values (complex ones were cut to
    their real part), a 1-D rhs."""
    from ..errors import ShapeError, real_array
    from ..mesh import is_traced
    if not is_traced(rhs):
        r = real_array("rhs", rhs, finite=True)
        if r.ndim != 1 or r.size == 0:
            raise ShapeError(f"rhs must be a non-empty 1-D array, got shape {r.shape}")
    if not is_traced(vals):
        real_array("vals", vals, finite=True)     # NaN: an error inside the host callback
    n = int(np.shape(rhs)[0]) if np.ndim(rhs) == 1 else 0
    if not is_traced(rows, cols):
        for name, a in (("rows", rows), ("cols", cols)):
            a = np.asarray(a)
            if a.ndim != 1 or a.dtype.kind not in "iu":
                raise ShapeError(f"{name} must be a 1-D integer array, got {a.dtype} "
                                 f"shape {a.shape}")
            if a.size and (a.min() < 0 or a.max() >= n):
                raise ShapeError(f"{name} has index {int(a.max() if a.max() >= n else a.min())}"
                                 f", outside 0 .. {n - 1} (n = len(rhs))")
        if np.shape(rows) != np.shape(cols) or np.shape(rows) != np.shape(vals):
            raise ShapeError(f"rows, cols and vals must have one entry each per nonzero, got "
                             f"shapes {np.shape(rows)}, {np.shape(cols)}, {np.shape(vals)}")
    return (jnp.asarray(rows), jnp.asarray(cols), jnp.asarray(vals, jnp.float64),
            jnp.asarray(rhs, jnp.float64))


def sparse_solve(rows, cols, vals, rhs):
    """Solve M u = rhs, M the COO matrix (``rows``, ``cols``, ``vals``), n = len(rhs).

    Differentiable in ``vals`` and ``rhs`` (forward and reverse mode, by
    :func:`jax.lax.custom_linear_solve`: du = M^{-1}(drhs - dM u), adjoints by
    M^T), jittable; the factorisations are SciPy ``splu`` on the host through
    :func:`jax.pure_callback` (one factorisation per solve and per transposed
    solve).  Duplicate (row, col) entries are summed.
    """
    rows, cols, vals, rhs = _check_coo(rows, cols, vals, rhs)
    n = int(rhs.shape[0])
    out = jax.ShapeDtypeStruct((n,), jnp.float64)

    def matvec(u):
        return jax.ops.segment_sum(vals * u[cols], rows, num_segments=n)

    def _solve(trans):
        def s(_matvec, b):
            return jax.pure_callback(partial(_host_lu_solve, n, trans), out, rows, cols,
                                     jax.lax.stop_gradient(vals), b,
                                     vmap_method="sequential")
        return s

    return refuse_singular(lambda: jax.lax.custom_linear_solve(matvec, rhs, _solve("N"),
                                                               _solve("T")), n, vals, rhs)


def refuse_singular(solve, n, vals, rhs):
    """``solve()``; on concrete values, SciPy's refusal of a singular matrix
    (raised inside the host callback: a JaxRuntimeError) is a GridError."""
    from ..errors import GridError
    from ..mesh import is_traced
    if is_traced(vals, rhs):
        return solve()
    try:
        return jax.block_until_ready(solve())
    except (jax.errors.JaxRuntimeError, ValueError) as e:   # JAX raises either, by path
        if "CpuCallback error" not in str(e) or "singular" not in str(e):
            raise
        raise GridError(f"the {n} x {n} sparse matrix is singular (SciPy's splu: factor is "
                        f"exactly singular)") from None


_sparse_solve_jit = jax.jit(sparse_solve)


def solve_concrete(rows, cols, vals, rhs, what):
    """``_sparse_solve_jit`` of an assembled system, its concrete values checked
    first (inside the jit they are tracers): ``what`` names the system."""
    from ..errors import real_array
    from ..mesh import is_traced
    for name, a in (("values", vals), ("right-hand side", rhs)):
        if not is_traced(a):
            real_array(f"{what} {name}", a, finite=True)
    return refuse_singular(lambda: _sparse_solve_jit(rows, cols, vals, rhs),
                           int(np.shape(rhs)[0]), vals, rhs)
