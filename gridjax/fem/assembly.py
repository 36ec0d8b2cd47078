"""The finite element methods of chapter 11 of Ivanenko's lectures: assembly of the
standard (11.4) and upstream (11.11) systems of the host equation on a
curvilinear quadrilateral grid, and their solution.

Problem (11.1)::

    -d/dy(p du/dx) + d/dx(p du/dy) - div(r grad u) = f   in Omega,   u = g on Gamma

(the book has g = 0; boundary values are optional here).  Expanding the first two
terms gives the convection q . grad u with q = (q_x, q_y) = (-dp/dy, dp/dx),
div q = 0 (11.2): p is a stream function.  The weak form (11.2) is
a(u, v) = (f, v) with

    a(u, v) = int r grad u . grad v + p (u_x v_y - u_y v_x).

Discretisation (every cell a bilinear isoparametric element on the unit square,
local vertices counter-clockwise 0:(0,0), 1:(1,0), 2:(1,1), 3:(0,1) in (xi, eta);
the book's clockwise 1, 2, 3, 4 are our 0, 3, 2, 1):

* ``A`` (11.5): r^h is piecewise constant, the mean of the four vertex values
  (after (11.7)); the cell integral I_A uses the book's quadrature at the four
  vertices of the parametric square, I_A^h = 1/4 sum_k grad u . grad v J |_k
  (``quadrature="vertex"``, the default), or 2x2 Gauss points
  (``quadrature="gauss"``, exact for parallelograms).  The vertex rule needs
  J_k > 0 at every corner, i.e. strictly convex cells (Theorem 3.8); non-convex
  or folded cells raise :class:`NonConvexCellError`.
* ``B`` (11.6): p^h piecewise constant as r^h, so the cell block is p_cell times
  the exact boundary integral I_B = int_Q (u_x v_y - u_y v_x) = oint_dQ u dv
  (anticlockwise), independent of the cell's geometry.  With rows = test
  function, columns = trial function, the block is
  ``B0[b, a] = +1/2, B0[a, b] = -1/2`` for each anticlockwise edge a -> b, which in
  the book's numbering is its b_12 = 1/2, b_14 = -1/2, b_23 = 1/2, b_34 = 1/2
  (b_ij = d^2 I_B / (dv_i du_j)).  B is skew-symmetric.
* load (11.7): f_a = int f psi_a by the same quadrature as ``A`` (vertex rule:
  f_a J_a / 4 per cell, i.e. lumped; Gauss: f at the mapped Gauss points, a
  nodal f interpolated bilinearly).
* ``C`` (upstream scheme, 11.8)-(11.12): the box method on the dual polygon E_ij
  (cell centres and edge midpoints around the node) gives the outflow
  q_{a->b} = p_right - p_left through the part of dE_a crossing the edge a-b
  (the two cells sharing that edge, seen from a; (11.9)), and (11.12) splits the
  upwind value into the centred part, which is exactly ``B`` (B[a, b] =
  q_{a->b} / 2), and C u = sum_b |q_ab| / 2 (u_a - u_b): a weighted graph
  Laplacian, symmetric positive *semi*-definite (C = 0 where p is constant).
  On an unstructured mesh E_ij has 2 x valence vertices; the formulas are the
  same.

The scheme ``"standard"`` solves (A + B) u = f (11.4), ``"upstream"`` solves
(A + B + C) u = f (11.11).  Every node on the mesh boundary (and any node no
cell uses) is a Dirichlet node.

Everything is JAX: per-cell 4x4 blocks vectorised over cells, summed into a
fixed sparsity pattern (the union of the cell blocks) with ``segment_sum``; the
topology is static (numpy, cached per connectivity) and the values are
traceable in the points and the coefficients, so ``solve(mesh, ..., points=x)``
can be differentiated in ``x`` and run under ``jax.jit``.  The linear solve is
:func:`gridjax.fem.sparse.sparse_solve` (:func:`jax.lax.custom_linear_solve`
over SciPy's sparse LU on the host).  Input checks (convexity, finiteness; also
used by :mod:`gridjax.fem.measures`) run only on concrete values; traced values
are not inspected.  The reference cell (shape functions, quadratures,
``B_LOCAL``) is :mod:`gridjax.fem.reference`.
"""
from __future__ import annotations

import hashlib
from collections import OrderedDict
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import scipy.sparse as sp
from jax.experimental import sparse as jsparse

from ..errors import (FEMParameterError, NonConvexCellError, NonFiniteError, ShapeError,
                      choice_arg, real_array)
from ..mesh import QuadMesh, is_traced
from .reference import B_LOCAL, QUADRATURES, _cell_geometry, _interp, _shape, _shape_j
from .sparse import solve_concrete

SCHEMES = ("standard", "upstream")


# ---------------------------------------------------------------- topology
class _Topology:
    """Static index data of a quad mesh: sparsity pattern and edge slots.

    Hashable by content so that jitted kernels compile once per connectivity.
    """

    def __init__(self, cells: np.ndarray, n: int, boundary: np.ndarray):
        cells = np.asarray(cells, np.int64)
        m = cells.shape[0]
        self.n, self.m = int(n), int(m)
        self.cells = cells
        rl = np.broadcast_to(cells[:, :, None], (m, 4, 4)).ravel()
        cl = np.broadcast_to(cells[:, None, :], (m, 4, 4)).ravel()
        diag = np.arange(n, dtype=np.int64)
        keys = np.concatenate([rl * n + cl, diag * n + diag])
        uniq = np.unique(keys)
        self.rows = (uniq // n).astype(np.int64)
        self.cols = (uniq % n).astype(np.int64)
        self.nnz = int(uniq.size)
        slot = lambda r, c: np.searchsorted(uniq, r * n + c)  # noqa: E731
        self.cell_slots = slot(rl, cl).reshape(m, 16)
        # undirected edges (local k -> k+1 of every cell), with their cell count
        e = np.stack([cells, np.roll(cells, -1, axis=1)], -1).reshape(-1, 2)
        lo, hi = e.min(1), e.max(1)
        ek, cnt = np.unique(lo * n + hi, return_counts=True)
        lo, hi = ek // n, ek % n
        self.edge_slots = np.stack([slot(lo, hi), slot(hi, lo), slot(lo, lo),
                                    slot(hi, hi)], 1)
        self.edge_interior = cnt == 2
        used = np.zeros(n, bool)
        used[cells.ravel()] = True
        dirichlet = np.zeros(n, bool)
        dirichlet[boundary] = True
        dirichlet |= ~used
        self.dirichlet = dirichlet
        self.is_diag = self.rows == self.cols
        for a in (self.rows, self.cols, self.cell_slots, self.edge_slots,
                  self.edge_interior, self.dirichlet, self.is_diag):
            a.setflags(write=False)
        h = hashlib.sha1()
        h.update(np.int64([n, m]).tobytes())
        h.update(cells.tobytes())
        h.update(np.packbits(dirichlet).tobytes())
        self.key = h.hexdigest()

    def __hash__(self):
        return hash(self.key)

    def __eq__(self, other):
        return isinstance(other, _Topology) and other.key == self.key


_TOPO_CACHE: "OrderedDict[str, _Topology]" = OrderedDict()


def _topology(mesh: QuadMesh) -> _Topology:
    h = hashlib.sha1(np.int64([mesh.n_nodes]).tobytes() + mesh.cells.tobytes()).hexdigest()
    t = _TOPO_CACHE.get(h)
    if t is None:
        t = _Topology(mesh.cells, mesh.n_nodes, mesh.boundary_nodes())
        _TOPO_CACHE[h] = t
        while len(_TOPO_CACHE) > 32:
            _TOPO_CACHE.popitem(last=False)
    else:
        _TOPO_CACHE.move_to_end(h)
    return t


# ---------------------------------------------------------------- input handling
def _is_concrete(*xs) -> bool:
    return not any(isinstance(x, jax.core.Tracer) for x in xs)


def _check_mesh(mesh):
    if not isinstance(mesh, QuadMesh):
        raise ShapeError(f"mesh must be a gridjax.QuadMesh, got {type(mesh).__name__}")


def _check_option(name, value, allowed):
    choice_arg(name, value, allowed, error=FEMParameterError)


def _points(mesh, points):
    if points is None:
        return jnp.asarray(mesh.points)
    x = jnp.asarray(points if is_traced(points) else real_array("points", points))
    if x.shape != (mesh.n_nodes, 2):
        raise ShapeError(f"points must have shape ({mesh.n_nodes}, 2), got {x.shape}")
    if not jnp.issubdtype(x.dtype, jnp.floating):
        x = x.astype(jnp.float64)
    if _is_concrete(x):
        xv = np.asarray(x)
        bad = ~np.isfinite(xv).all(1)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise NonFiniteError(f"points: node {i} has non-finite coordinates "
                                 f"{xv[i].tolist()}")
    return x


def _check_convex(x, cells):
    """Raise NonConvexCellError naming the first cell with a corner J_k <= 0."""
    if not _is_concrete(x):
        return
    xv = np.asarray(x)[np.asarray(cells)]                   # (m, 4, 2)
    e1 = np.roll(xv, -1, axis=1) - xv                       # x_{k+1} - x_k
    e2 = np.roll(xv, 1, axis=1) - xv                        # x_{k-1} - x_k
    J = e1[..., 0] * e2[..., 1] - e1[..., 1] * e2[..., 0]   # (3.9) corner Jacobians
    bad = J <= 0
    if bad.any():
        c, k = (int(v) for v in np.argwhere(bad)[0])
        nbad = int(bad.any(1).sum())
        raise NonConvexCellError(
            f"cell {c} is not strictly convex: corner Jacobian J_{k} = {J[c, k]:.3g} <= 0 "
            f"at node {int(cells[c, k])}" + (f" ({nbad} such cells)" if nbad > 1 else "")
            + "; the isoparametric formulas of 11.1 need convex cells (see gridjax.untangle)")


def _real(name, v):
    dt = getattr(v, "dtype", None)
    if dt is None:
        dt = np.asarray(v).dtype
    if dt == np.bool_ or not (np.issubdtype(dt, np.floating) or np.issubdtype(dt, np.integer)):
        raise ShapeError(f"{name} must be real numbers, got dtype {dt}")
    return jnp.asarray(v, jnp.float64)


def _check_finite(name, v, where):
    if not _is_concrete(v):
        return
    a = np.asarray(v)
    bad = ~np.isfinite(a)
    if bad.any():
        idx = np.argwhere(bad)[0]
        raise NonFiniteError(f"{name} is not finite {where(idx)} (value {a[tuple(idx)]})"
                             + (f" ({int(bad.sum())} such values)" if bad.sum() > 1 else ""))


def _nodal(name, c, x):
    """A coefficient (scalar, (n,) nodal values, or callable of (x, y)) -> (n,)."""
    n = x.shape[0]
    if callable(c):
        v = _real(name, c(x[:, 0], x[:, 1]))
        if v.ndim == 0 or v.shape == (n,):
            v = jnp.broadcast_to(v, (n,))
        else:
            raise ShapeError(f"{name}(x, y) must return a scalar or shape ({n},), "
                             f"got shape {v.shape}")
    else:
        v = _real(name, c)
        if v.ndim == 0:
            v = jnp.broadcast_to(v, (n,))
        elif v.shape != (n,):
            raise ShapeError(f"{name} must be a scalar, a callable of (x, y) or nodal "
                             f"values of shape ({n},), got shape {v.shape}")
    _check_finite(name, v, lambda i: f"at node {int(i[0])}")
    return v


def _at_quadrature(name, f, x, cells, quadrature):
    """f at the quadrature points of every cell: (m, 4)."""
    xi, eta, _ = QUADRATURES[quadrature]
    N, _, _ = _shape(xi, eta)                                # (G, 4)
    cells = jnp.asarray(cells)
    Nt = jnp.asarray(N.T)
    if callable(f) and quadrature == "gauss":
        xq = _interp(x[:, 0], cells, Nt), _interp(x[:, 1], cells, Nt)    # (m, G)
        v = _real(name, f(*xq))
        m = cells.shape[0]
        if v.ndim == 0 or v.shape == xq[0].shape:
            v = jnp.broadcast_to(v, xq[0].shape)
        else:
            raise ShapeError(f"{name}(x, y) must return a scalar or the shape of its "
                             f"arguments ({m}, 4), got shape {v.shape}")
        _check_finite(name, v, lambda i: f"at Gauss point {int(i[1])} of cell {int(i[0])}")
        return v
    return _interp(_nodal(name, f, x), cells, Nt)


# ---------------------------------------------------------------- kernels
def _topo_args(topo: _Topology):
    return (topo.cells, topo.cell_slots, topo.edge_slots, topo.edge_interior.astype(float),
            topo.rows, topo.cols, topo.dirichlet, topo.is_diag)


def _quad_args(quadrature):
    return QUADRATURES[quadrature]


def _values(T, Q, upstream, x, rv, pv, fq, n, nnz):
    """(A, B, C) values on the pattern and the load vector (11.5)-(11.7), (11.12).

    ``T``: topology arrays (:func:`_topo_args`), ``Q``: quadrature (xi, eta, w),
    ``upstream``: 1.0 adds C, 0.0 leaves it zero (one compiled kernel for both).
    """
    cells, cell_slots, edge_slots, edge_interior = T[:4]
    xi, eta, w = Q
    N, _, _ = _shape_j(xi, eta)
    X, Y = x[cells, 0], x[cells, 1]
    J, gx, gy = _cell_geometry(X, Y, xi, eta)
    rc = rv[cells].mean(1)                                    # r_{i+1/2,j+1/2}
    pc = pv[cells].mean(1)                                    # p_{i+1/2,j+1/2}
    wJ = (w[None] * J)[:, :, None, None]                      # (m, G, 1, 1)
    Aloc = (wJ * (gx[..., :, None] * gx[..., None, :]
                  + gy[..., :, None] * gy[..., None, :])).sum(1)
    Aloc = rc[:, None, None] * Aloc
    Bloc = pc[:, None, None] * jnp.asarray(B_LOCAL)[None]
    slots = cell_slots.reshape(-1)
    A = jax.ops.segment_sum(Aloc.reshape(-1), slots, num_segments=nnz)
    B = jax.ops.segment_sum(Bloc.reshape(-1), slots, num_segments=nnz)
    Floc = ((w[None] * J * fq)[:, :, None] * N[None]).sum(1)
    load = jax.ops.segment_sum(Floc.reshape(-1), cells.reshape(-1), num_segments=n)
    half_q = upstream * jnp.abs(B[edge_slots[:, 0]]) * edge_interior     # |q_ab| / 2
    C = jax.ops.segment_sum(jnp.concatenate([-half_q, -half_q, half_q, half_q]),
                            edge_slots.T.reshape(-1), num_segments=nnz)
    return A, B, C, load


def _dirichlet(T, K, load, g, n):
    """Dirichlet rows -> identity, Dirichlet columns moved to the right-hand side."""
    rows, cols, D, is_diag = T[4:]
    Dr, Dc = D[rows], D[cols]
    vals = jnp.where(~Dr & ~Dc, K, 0.0) + jnp.where(is_diag & Dr, 1.0, 0.0)
    lift = jax.ops.segment_sum(jnp.where(~Dr & Dc, K * g[cols], 0.0), rows,
                               num_segments=n)
    rhs = jnp.where(D, g, load - lift)
    return vals, rhs


@partial(jax.jit, static_argnums=(7, 8))
def _system_kernel(T, Q, upstream, x, rv, pv, fq, n, nnz):
    A, B, C, load = _values(T, Q, upstream, x, rv, pv, fq, n, nnz)
    return A, B, C, load


@partial(jax.jit, static_argnums=(5,))
def _reduce_kernel(T, A, B, C, load, n, g):
    return _dirichlet(T, A + B + C, load, g, n)


# ---------------------------------------------------------------- public API
class FEMSystem:
    """The assembled system of (11.4) / (11.11) on a fixed sparsity pattern.

    ``rows``, ``cols`` (nnz,) static indices; ``A``, ``B``, ``C`` (nnz,) values of
    the full (all-node) matrices (11.5), (11.6), (11.12) (``C`` is zero for the
    standard scheme); ``load`` (n,) the vector (11.7); ``values``, ``rhs`` the
    system with Dirichlet rows replaced by the identity and Dirichlet columns
    moved to the right-hand side; ``dirichlet`` (n,) bool.  A pytree (the
    arrays are its leaves).
    """

    def __init__(self, topo, scheme, quadrature, A, B, C, load, values, rhs):
        self._topo, self.scheme, self.quadrature = topo, scheme, quadrature
        self.A, self.B, self.C, self.load, self.values, self.rhs = A, B, C, load, values, rhs

    rows = property(lambda self: self._topo.rows)
    cols = property(lambda self: self._topo.cols)
    dirichlet = property(lambda self: self._topo.dirichlet)
    n = property(lambda self: self._topo.n)

    def _vals(self, which):
        d = {"system": self.values, "A": self.A, "B": self.B, "C": self.C,
             "K": self.A + self.B + self.C}
        choice_arg("which", which, tuple(d), error=FEMParameterError)
        return d[which]

    def bcoo(self, which="system"):
        """``which`` ("system", "K" = A+B+C, "A", "B", "C") as a BCOO matrix."""
        idx = jnp.asarray(np.stack([self.rows, self.cols], 1))
        return jsparse.BCOO((self._vals(which), idx), shape=(self.n, self.n))

    def dense(self, which="system"):
        return self.bcoo(which).todense()

    def scipy(self, which="system"):
        return sp.csr_matrix((np.asarray(self._vals(which)), (self.rows, self.cols)),
                             shape=(self.n, self.n))

    def solve(self):
        """Nodal u (n,) of the Dirichlet system (differentiable, jittable)."""
        return solve_concrete(self.rows, self.cols, self.values, self.rhs,
                              "the FEM system's")


jax.tree_util.register_pytree_node(
    FEMSystem,
    lambda s: ((s.A, s.B, s.C, s.load, s.values, s.rhs), (s._topo, s.scheme, s.quadrature)),
    lambda aux, ch: FEMSystem(*aux, *ch))


def _assembly_inputs(mesh, r, p, f, boundary, scheme, quadrature, points):
    """Check the arguments of :func:`assemble_system` and turn them into arrays:
    (topology, points, nodal r, nodal p, f at the quadrature points, Dirichlet g)."""
    _check_mesh(mesh)
    _check_option("scheme", scheme, SCHEMES)
    _check_option("quadrature", quadrature, tuple(QUADRATURES))
    topo = _topology(mesh)
    x = _points(mesh, points)
    _check_convex(x, topo.cells)
    rv = _nodal("r", r, x)
    pv = _nodal("p", p, x)
    fq = _at_quadrature("f", f, x, topo.cells, quadrature)
    g = jnp.where(topo.dirichlet, _nodal("boundary", boundary, x), 0.0)
    return topo, x, rv, pv, fq, g


def assemble_system(mesh, r=1.0, p=0.0, f=0.0, scheme="standard", *, boundary=0.0,
                    quadrature="vertex", points=None) -> FEMSystem:
    """Assemble (11.4) (``scheme="standard"``) or (11.11) (``"upstream"``).

    ``r``, ``p``, ``f``, ``boundary``: scalars, nodal values (n,), or callables
    ``c(x, y)`` of coordinate arrays (JAX-traceable if gradients are wanted);
    r^h, p^h are cell means of the vertex values (11.7).  ``quadrature`` is the
    rule of ``A`` and the load: ``"vertex"`` (the book's I_A^h) or ``"gauss"``
    (2x2).  ``points`` (n, 2) overrides ``mesh.points`` (traceable).
    """
    topo, vals, rhs, A, B, C, load = _run(mesh, r, p, f, boundary, scheme, quadrature,
                                          points)
    return FEMSystem(topo, scheme, quadrature, A, B, C, load, vals, rhs)


def solve(mesh, r=1.0, p=0.0, f=0.0, scheme="standard", *, boundary=0.0,
          quadrature="vertex", points=None):
    """Nodal solution u (n,) of (11.1) by the standard (11.4) or upstream (11.11)
    FEM; arguments as :func:`assemble_system`.  The kernels compile once per array
    shapes (nodes, cells, pattern size), not per scheme or quadrature;
    differentiable in ``points`` and in the coefficient values (through the
    implicit-function rule of :func:`sparse_solve`)."""
    topo, vals, rhs = _run(mesh, r, p, f, boundary, scheme, quadrature, points)[:3]
    return solve_concrete(topo.rows, topo.cols, vals, rhs, "the assembled FEM system's")


def _run(mesh, r, p, f, boundary, scheme, quadrature, points):
    topo, x, rv, pv, fq, g = _assembly_inputs(mesh, r, p, f, boundary, scheme, quadrature,
                                              points)
    T = _topo_args(topo)
    A, B, C, load = _system_kernel(T, _quad_args(quadrature),
                                   1.0 if scheme == "upstream" else 0.0,
                                   x, rv, pv, fq, topo.n, topo.nnz)
    vals, rhs = _reduce_kernel(T, A, B, C, load, topo.n, g)
    return topo, vals, rhs, A, B, C, load


#: the old names: ``gridjax.fem.assemble`` (not to be confused with the module
#: :mod:`gridjax.assemble`) and ``_prepare``
assemble = assemble_system
_prepare = _assembly_inputs
