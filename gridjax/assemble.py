"""Autodiff assembly: total energy, residual and nodal d x d Hessian blocks.

The functional is a sum over simplices of w_s * density(J_s, gbar_s); ``jax.grad``
and ``jax.hessian`` of that per-simplex energy with respect to its d+1 vertex
positions, ``vmap``-ed over simplices and scatter-added to nodes
(``jax.ops.segment_sum``), give R = dI/dx and the nodal blocks dR_n/dx_n of the
quasi-Newton step (4.13), (7.10) -- in one pass.  The same code serves
d = 1, 2, 3.

A :class:`Problem` holds the arrays (a pytree, traced), a :class:`Spec` the
static choices (hashable), so the jitted kernels compile once per mesh shape.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import partial
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .cells import metric_owners as _metric_owners
from .mesh import is_traced
from .cells import simplices as _simplices
from .functionals import Functional
from .functionals.functional import check_c_a
from . import small
from .functionals.densities import barrier as _barrier, batched as _batched
from .functionals.metric import control_metric, graph_metric, scale_factors


class Problem(NamedTuple):
    """Arrays of a discrete minimisation problem (all jnp, traced)."""

    nodes: Any          # (S, d+1) int32, active simplices, corner first
    weight: Any         # (S,)
    cinv: Any           # (S, d, d) inverse reference edge matrices
    metric_nodes: Any   # (S, r) nodes whose metric is averaged for simplex s
    deriv_nodes: Any    # (S_all, d+1) all simplices, for nodal derivatives
    deriv_owners: Any   # (S_all, r') nodes each simplex gives its derivative to
    movable: Any        # (n,) bool
    fvals: Any          # (n, q) nodal control values (q = 0 without control)
    c: Any              # (q,) adaptation factors
    h: Any              # scalar: mean cell size, makes the residual scale-free
    mov_idx: Any = None  # (m,) int32 ids of the movable nodes
    active_idx: Any = None  # (S,) int32 ids of the active simplices in the full split
    cparams: Any = None  # parameters of a control f(x, p)
    fscale: Any = None   # (q,) 9.5 scaling of f fixed at the start (consistent metric)
    dparams: Any = None  # parameters of the density (its fourth argument)
    surface: Any = None  # the Surface of a SurfaceMesh (its parameters are leaves)


@dataclass(frozen=True)
class Spec:
    """Static (hashable) part: which density and how the control is given.

    Only code lives here (functions hashed by identity); every number of a
    functional is a :class:`Problem` array, so new values do not recompile.
    """

    density: Callable
    control_fn: Callable | None = None   # callable control of the points
    has_control: bool = False
    scale: bool = True
    consistent: bool = False   # metric moves with the nodes (autodiff through f)
    surface_nodal: bool = False  # a surface metric from nodal values (6.2.3), frozen


def build(mesh, functional: Functional) -> tuple[Problem, Spec]:
    """Problem arrays for minimising ``functional`` over the movable nodes of ``mesh``.

    The topology (simplices, owners, masks) is numpy; the numbers of the
    functional and the points may be JAX tracers (inside ``jit``/``grad``), so
    ``build`` itself is differentiable in them.
    """
    simp = _simplices(mesh)
    traced = is_traced(mesh.points, functional)
    C = functional.reference(mesh, simp)
    act = simp.active(mesh.fixed)
    # metric frozen at the corner node (quads, 5.19) or averaged over the
    # vertices of a triangle/tetrahedron; derivatives go to the same nodes
    # (per block in a MixedMesh: gridjax.cells.metric_owners)
    owners, downers = _metric_owners(mesh, simp)
    n = mesh.n_nodes
    fv = functional.control_values(n)
    has_control = functional.control is not None
    if has_control and fv is None:
        q = functional.n_components(n, mesh.points)
        fv = np.zeros((n, q))
    elif fv is None:
        fv = np.zeros((n, 0))
    q = fv.shape[1]
    if not is_traced(functional.c_a):
        check_c_a(functional.c_a, q)
    c = jnp.broadcast_to(jnp.asarray(functional.c_a, dtype=jnp.float64), (q,))
    if isinstance(C, np.ndarray):            # a concrete target (or none)
        # only the active simplices enter the functional (a concave boundary
        # corner of a target mesh may be degenerate: it is dropped, end of 4.5)
        _check_targets(C[act], simp, np.flatnonzero(act))
        cinv_act = np.linalg.inv(C[act])
        cinv = None if np.allclose(cinv_act, np.eye(C.shape[-1]), rtol=0, atol=0) \
            else device_array(cinv_act)
    else:
        cinv = jnp.linalg.inv(jnp.asarray(C)[act])
    h = mean_cell_size(mesh.points, simp, act)
    prob = Problem(
        nodes=_int32(simp.nodes[act]),
        weight=device_array(simp.weight[act]),
        cinv=cinv,
        metric_nodes=_int32(owners[act]),
        deriv_nodes=_int32(simp.nodes),
        deriv_owners=_int32(downers),
        movable=device_array(mesh.movable),
        fvals=device_array(fv),
        c=c,
        h=h,
        mov_idx=_int32(np.flatnonzero(mesh.movable)),
        active_idx=_int32(np.flatnonzero(act)),
        cparams=functional.control_params,
        dparams=functional.params,
    )
    surface = getattr(mesh, "surface", None)
    consistent = functional.metric == "consistent"
    if consistent:
        x = mesh.points
        if not traced:
            _check_pointwise(functional.control_fn, x)
        f0 = functional.control_fn(jnp.asarray(x))
        prob = prob._replace(fscale=control_scale(f0, _scale_points(x, surface),
                                                  functional.scale))
    spec = Spec(functional.density,
                control_fn=functional.control if callable(functional.control) else None,
                has_control=has_control, scale=functional.scale, consistent=consistent,
                surface_nodal=surface is not None and surface.metric == "nodal")
    if surface is not None:
        prob = prob._replace(surface=surface)
    if not traced:
        # a user's density of the wrong form fails here, named, not inside the solver
        from .functionals.densities import check_density
        check_density(spec.density, mesh.points.shape[1], has_control or surface is not None,
                      functional.params)
    return prob, spec


def device_array(a, dtype=None):
    """``jnp.asarray`` for host data without a compile: JAX lifts a NumPy array
    (``lax.stage``) or converts its dtype with a small program compiled for
    every new shape -- a few tenths of a second per new mesh size, op by op.
    ``jax.device_put`` copies it instead.  Tracers and JAX arrays pass through."""
    if isinstance(a, (np.ndarray, np.generic, bool, int, float)):
        return jax.device_put(np.asarray(a, dtype=dtype))
    return jnp.asarray(a, dtype=dtype)


def _int32(a):
    return device_array(a, np.int32)


def _check_targets(C, simp, ids):
    """Target edge matrices ``C`` of the simplices ``ids``: finite, non-degenerate,
    positively oriented (9.3)."""
    from .errors import ShapeError
    fin = np.isfinite(C.reshape(len(C), -1)).all(axis=1)
    det = np.where(fin, np.linalg.det(np.where(fin[:, None, None], C, 1.0)), np.nan) \
        if C.size else np.zeros(0)
    bad = ~fin | ~(det > 0)
    if bad.any():
        j = int(np.flatnonzero(bad)[0])
        k = int(ids[j])
        raise ShapeError(f"the target of simplex {k} (cell {int(simp.cell[k])}) has "
                         f"det C = {det[j]:.3g}: a target must be a finite, positively "
                         f"oriented, non-degenerate simplex ({int(bad.sum())} bad in all)")


def mean_cell_size(points, simp, act):
    """h = (mean active simplex measure)^(1/d): the residual's length scale.

    Not differentiated (a convergence scale only); numpy for concrete points.
    """
    d = simp.dim
    if not act.any():
        return jnp.asarray(1.0)
    xp = jnp if is_traced(points) else np
    x = jax.lax.stop_gradient(points) if xp is jnp else np.asarray(points)
    e = x[simp.nodes[:, 1:]] - x[simp.nodes[:, :1]]
    detA = xp.abs(xp.linalg.det(xp.swapaxes(e, 1, 2)))
    wsum = simp.weight[act].sum()
    h = xp.maximum((simp.weight * detA).sum() / max(wsum, 1e-300), 1e-300) ** (1.0 / d)
    return jnp.asarray(h, jnp.float64)


def _check_pointwise(control, x):
    """The consistent metric evaluates f at the simplices' corners, not at the
    nodes: f must accept any number of points, row by row."""
    from .errors import ShapeError
    from .functionals.functional import _control_shape
    try:
        _control_shape(control, (3, np.shape(x)[1]))
    except ShapeError as e:
        raise ShapeError("metric='consistent' needs a pointwise control: f(points) must "
                         "accept any number of points (row k of f(P) from row k of P), "
                         f"but for 3 points: {e}") from None


def _scale_points(x, surface):
    """The points whose bounding box scales a control (9.5): on a surface the
    nodes in space, where f is the extra coordinate of (x, y, z, f) (6.3)."""
    return x if surface is None else surface.xyz(jnp.asarray(x, jnp.float64))


def control_scale(f, x, scale=True):
    """The 9.5 scaling factors s_i of nodal control values f (n,) or (n, q).

    With the consistent metric the functional must be one fixed function of the
    node positions, so the scaling f_max - f_min = bbox diagonal is evaluated
    once on the starting grid instead of being recomputed every step
    (:func:`gridjax.functionals.metric.scale_factors`, the one place it is written).
    """
    return scale_factors(jnp.asarray(x, jnp.float64), jnp.asarray(f, jnp.float64), scale)


# -- denominators: barrier, or regularised while untangling (end of 4.5) -----
def make_denom(mode: str, eps):
    if mode == "barrier":
        return _barrier
    if mode == "book":
        # J~ = max(J, eps) in the values, dJ~/dx = dJ/dx in the derivatives:
        # the book replaces J_k by J~_k in R and its derivatives, keeping V_x.
        return lambda D: D + jax.lax.stop_gradient(jnp.maximum(D, eps) - D)
    if mode == "chi":
        # Garanzha-Kaporin chi(D, eps) = (D + sqrt(D^2 + eps^2)) / 2
        return lambda D: 0.5 * (D + jnp.sqrt(D * D + eps * eps))
    raise ValueError(f"unknown denominator mode {mode!r}")


def control_at_nodes(x, prob: Problem, spec: Spec):
    """Nodal control values f (n, q) on the grid x: the given values, or the
    callable evaluated at the nodes (with its parameters, if any)."""
    if spec.control_fn is None:
        f = prob.fvals
    elif prob.cparams is not None:
        f = spec.control_fn(x, prob.cparams)
    else:
        f = spec.control_fn(x)
    f = jnp.asarray(f, x.dtype)
    return f[:, None] if f.ndim == 1 else f


def has_frozen_metric(prob: Problem, spec: Spec) -> bool:
    """Whether the functional has a metric frozen at the nodes during a step
    (:func:`nodal_metric` is not None): a control with the book's frozen
    metric (5.19), or a surface (6.2)."""
    return prob.surface is not None or (spec.has_control and not spec.consistent)


def nodal_metric(x, prob: Problem, spec: Spec, jet=False):
    """Per-simplex frozen metric (d, d, S) (entry-major), or None without a control.

    None as well for the consistent metric: the energy then evaluates the
    metric from the vertex positions it is given (see :func:`_pointwise_metric`).
    On a surface: a :class:`~gridjax.surfaces.metric.SurfaceMetric` of the
    frozen parts (the nodal surface metric, the frozen control part).

    ``jet=True`` (a solver step that differentiates the energy at x only: the
    block-Jacobi and Newton steps): the exact surface metric is taken with its
    first and second derivatives once per node at x
    (:func:`gridjax.surfaces.metric.jet`); inside the energy each vertex's
    metric is its exact value at the grid evaluated (one evaluation per node)
    with the derivatives of the second-order Taylor model about x (custom JVP
    rules, :func:`gridjax.surfaces.metric.vertex_models`).  So the energy,
    residual, blocks and Hessian(-vector products) at x are those of the exact
    metric, energy values are exact at every grid (the line searches), and the
    simplex loop no longer differentiates r; first derivatives at another grid
    y are the model's (error O(|y - x|^2)).  ``jet=False`` keeps autodiff of r
    inside the energy (exact everywhere, every order: the adjoint, ``jax.grad``
    w.r.t. surface parameters).  No effect off surfaces.
    """
    if not has_frozen_metric(prob, spec):
        return None
    if prob.surface is not None:
        return _surface_nodal_metric(x, prob, spec, jet)
    f = control_at_nodes(x, prob, spec)
    g = control_metric(x, f, prob.c, prob.deriv_nodes, prob.deriv_owners,
                       x.shape[0], scale=spec.scale)                 # (n, d, d)
    gs = jnp.mean(g[prob.metric_nodes], axis=1)                      # (S, d, d)
    return jnp.moveaxis(gs, 0, -1)


def _surface_nodal_metric(x, prob: Problem, spec: Spec, jet=False):
    from .surfaces import metric as sm
    n = x.shape[0]
    G = M = J = None
    if jet and not spec.surface_nodal:
        J = sm.jet(prob.surface, x)
    if spec.surface_nodal:
        G = sm.per_simplex(sm.nodal(prob.surface, x, prob.deriv_nodes, prob.deriv_owners, n),
                           prob.metric_nodes)
    if spec.has_control and not spec.consistent:
        f = control_at_nodes(x, prob, spec)
        f = f * scale_factors(prob.surface.xyz(x), f, spec.scale)
        g = control_metric(x, f, prob.c, prob.deriv_nodes, prob.deriv_owners, n,
                           scale=False, identity=False)
        M = sm.per_simplex(g, prob.metric_nodes)
    return sm.SurfaceMetric(G, M, J)


def _vertices(x, prob):
    """Vertex coordinates as nested lists: X[v][i] = x[nodes[:, v], i], each (S,)."""
    d = x.shape[1]
    cols = [x[:, i] for i in range(d)]
    return [[cols[i][prob.nodes[:, v]] for i in range(d)] for v in range(d + 1)]


def _entry_major(a):
    """(S, d, d) per-simplex matrices -> (d, d, S)."""
    return jnp.moveaxis(a, 0, -1)


def _jacobian(X, cinv):
    """J = A C^{-1} as nested lists; A[i][c] = x_{c+1,i} - x_{0,i} (edges as columns)."""
    d = len(X[0])
    A = [[X[c + 1][i] - X[0][i] for c in range(d)] for i in range(d)]
    return A if cinv is None else small.mm(A, cinv)


def density_values(spec: Spec, prob: Problem, J, gbar, denom):
    """The per-simplex density of ``spec`` on every simplex, +inf where folded."""
    return _batched(spec.density, J, gbar, denom, prob.dparams)


def _context(x, prob, metric):
    cinv = None if prob.cinv is None else small.as_lists(_entry_major(prob.cinv))
    # the metric is an input, computed at the start of a step (frozen, 5.3.3):
    # derivatives with respect to x never see it
    if metric is None:
        return cinv, metric
    if hasattr(metric, "G"):    # a SurfaceMetric: see _surface_gbar
        if metric.jet is not None:
            # the metric's value at x and the model's derivatives per simplex
            # vertex, gathered once outside the per-simplex function
            from .surfaces import metric as sm
            metric = metric._replace(jet=sm.vertex_models(
                prob.surface, metric.jet, x, prob.nodes, _metric_verts(x.shape[1], prob)))
        return cinv, metric
    gbar = small.as_lists(metric)
    return cinv, gbar


def _pointwise_metric(X, prob: Problem, spec: Spec, identity=True):
    """Consistent metric gbar(x) = I + sum_i (c_i s_i)^2 grad f_i grad f_i^T.

    grad f_i is the exact gradient of the analytic control (autodiff) at the
    simplex's corner node (quads, as 5.19) or averaged over its vertices
    (triangles, tets), evaluated at the positions X the energy is given -- so
    the metric moves with the nodes and every derivative of the energy sees it.
    The control must act pointwise: row k of f(P) depends on row k of P only.
    """
    d = len(X[0])
    verts = range(1) if prob.metric_nodes.shape[1] == 1 else range(d + 1)
    c2 = (prob.c * prob.fscale) ** 2
    acc = None
    for v in verts:
        P = jnp.stack(X[v], axis=1)                                   # (S, d)

        def f(P):
            out = spec.control_fn(P) if prob.cparams is None else spec.control_fn(P, prob.cparams)
            out = jnp.asarray(out, P.dtype)
            return out[:, None] if out.ndim == 1 else out

        q = prob.c.shape[0]
        grads = [jax.grad(lambda P, i=i: jnp.sum(f(P)[:, i]))(P) for i in range(q)]
        g = graph_metric([[gr[:, a] for a in range(d)] for gr in grads], c2, identity)
        acc = g if acc is None else [[acc[a][b] + g[a][b] for b in range(d)] for a in range(d)]
    n_v = len(verts)
    return acc if n_v == 1 else [[acc[a][b] / n_v for b in range(d)] for a in range(d)]


def _gbar(X, prob, spec, gbar):
    if prob.surface is not None:
        return _surface_gbar(X, prob, spec, gbar)
    return _pointwise_metric(X, prob, spec) if spec.consistent else gbar


def _metric_verts(d, prob):
    """The simplex vertices whose metric a simplex averages: the corner (quads)
    or all d + 1."""
    return range(1) if prob.metric_nodes.shape[1] == 1 else range(d + 1)


def _surface_gbar(X, prob, spec, frozen):
    """g^{ru} (+ the control part) of a surface (6.3, 6.7), with its det bound."""
    from .surfaces import metric as sm
    if spec.surface_nodal:
        G = sm.lists(frozen.G)
    elif frozen is not None and frozen.jet is not None:   # the per-step jet
        G = sm.modelled(frozen.jet, X)
    else:      # exact: at the corner node (quads) or averaged over the vertices
        d = len(X[0])
        verts = _metric_verts(d, prob)
        acc = None
        for v in verts:
            g = sm.exact(prob.surface, jnp.stack(X[v], axis=1))
            acc = g if acc is None else [[acc[a][b] + g[a][b] for b in range(d)]
                                         for a in range(d)]
        G = [[e / len(verts) for e in row] for row in acc]
    M = None
    if spec.has_control:
        M = (_pointwise_metric(X, prob, spec, identity=False) if spec.consistent
             else sm.lists(frozen.M))
    return sm.compose(G, M)


def simplex_energies(x, prob: Problem, spec: Spec, metric=None, mode="barrier", eps=0.0):
    """w_s * density_s for every active simplex, (S,)."""
    cinv, gbar = _context(x, prob, metric)
    X = _vertices(x, prob)
    return prob.weight * density_values(spec, prob, _jacobian(X, cinv),
                                        _gbar(X, prob, spec, gbar), make_denom(mode, eps))


def energy(x, prob: Problem, spec: Spec, metric=None, mode="barrier", eps=0.0):
    """Total energy I^h; +inf when an active simplex is folded (barrier)."""
    return jnp.sum(simplex_energies(x, prob, spec, metric, mode, eps))


def _per_simplex(x, prob: Problem, spec: Spec, metric, mode, eps):
    """(X, flat, per_simplex, total): the vertex coordinates as nested lists, the
    same as one flat list of (k*d) arrays (vertex-major), w_s * density_s as a
    function of that flat list, and its sum."""
    d = x.shape[1]
    k = d + 1
    cinv, gbar = _context(x, prob, metric)
    denom = make_denom(mode, eps)
    w = prob.weight
    X = _vertices(x, prob)
    flat = [X[v][i] for v in range(k) for i in range(d)]

    def per_simplex(*f):
        Xf = [list(f[v * d:(v + 1) * d]) for v in range(k)]
        return w * density_values(spec, prob, _jacobian(Xf, cinv), _gbar(Xf, prob, spec, gbar),
                                  denom)

    def total(*f):
        return jnp.sum(per_simplex(*f))

    return X, flat, per_simplex, total


def simplex_hessians(x, prob: Problem, spec: Spec, metric=None, mode="barrier", eps=0.0):
    """(I^h, g (S, k*d), H (S, k*d, k*d)): every active simplex's gradient and exact
    Hessian of w_s * density_s with respect to its own vertex coordinates
    (vertex-major: entry a*d + i is coordinate i of vertex a).

    Autodiff, no hand derivation: one reverse pass gives g, and k*d
    forward-over-reverse passes with a tangent of ones along one coordinate
    give one column of every simplex's Hessian at once (the simplices are
    independent).  The metric is an input as in :func:`energy_residual_blocks`
    (frozen), unless the functional's metric is consistent, which every
    derivative then sees.  Scattered to the nodes these are the global residual
    and sparse Hessian of (4.12) / (5.19) -- see :mod:`gridjax.solvers.sparse_newton`.
    """
    X, flat, per_simplex, total = _per_simplex(x, prob, spec, metric, mode, eps)
    m = len(flat)
    grad = jax.grad(total, argnums=tuple(range(m)))
    v, g = jax.value_and_grad(total, argnums=tuple(range(m)))(*flat)
    ones = jnp.ones_like(flat[0])
    cols = []
    for j in range(m):
        def gj(aj, j=j):
            f = list(flat)
            f[j] = aj
            return grad(*f)
        cols.append(jnp.stack(jax.jvp(gj, (flat[j],), (ones,))[1], axis=1))   # (S, m)
    H = jnp.stack(cols, axis=2)
    return v, jnp.stack(g, axis=1), 0.5 * (H + jnp.swapaxes(H, 1, 2))


def energy_residual_blocks(x, prob: Problem, spec: Spec, metric=None,
                           mode="barrier", eps=0.0, with_jacobians=False):
    """(I^h, R (n, d), nodal blocks (n, d, d)); rows of fixed nodes are zero / I.

    ``with_jacobians=True`` also returns det A of every active simplex, computed
    from the same gathered vertices (cheaper than a separate pass).

    The residual comes from one reverse-mode pass (``jax.grad``) over all
    vertex coordinates of all simplices.  Each entry d^2 E / dx_{a,i} dx_{a,j}
    of a simplex's diagonal d x d block -- the terms dR_x/dx_n, dR_x/dy_n, ...
    of (4.13) -- comes from forward-over-forward ``jax.jvp`` along single
    coordinates (the others closed over, so their tangents are symbolic zeros;
    the simplices are independent, so a tangent of ones gives every simplex at
    once).  Then one ``segment_sum`` adds everything to the nodes.  This form
    moves less memory per simplex than forward-over-reverse (see
    benchmarks/README.md) and runs within ~1.1x of the book's closed form (5.22).
    """
    n, d = x.shape
    k = d + 1
    X, flat, per_simplex, total = _per_simplex(x, prob, spec, metric, mode, eps)
    ones = jnp.ones_like(flat[0])
    v, g = jax.value_and_grad(total, argnums=tuple(range(len(flat))))(*flat)

    def second(ki, kj):
        """d^2 (w density) / dx_ki dx_kj of every simplex, forward over forward."""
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

    # the blocks are symmetric: only their upper triangles are scattered, d + d(d+1)/2
    # columns instead of d + d^2 -- the (k S, .) array and its scatter are the
    # kernel's main memory traffic (benchmarks/README.md, "where the time goes")
    upper = [(i, j) for i in range(d) for j in range(i, d)]
    per_vertex = [jnp.stack([g[a * d + i] for i in range(d)]
                            + [second(a * d + i, a * d + j) for i, j in upper], axis=1)
                  for a in range(k)]
    vals = jnp.concatenate(per_vertex, axis=0)                    # (k*S, d + d(d+1)/2)
    acc = jax.ops.segment_sum(vals, prob.nodes.T.reshape(-1), n)  # vertex-major rows
    mov = prob.movable
    R = jnp.where(mov[:, None], acc[:, :d], 0.0)
    col = {ij: d + c for c, ij in enumerate(upper)}
    full = jnp.stack([jnp.stack([acc[:, col[min(i, j), max(i, j)]] for j in range(d)], axis=1)
                      for i in range(d)], axis=1)                 # (n, d, d)
    B = jnp.where(mov[:, None, None], full, jnp.eye(d))
    if with_jacobians:
        return v, R, B, small.det(_jacobian(X, None))
    return v, R, B


# -- public conveniences (numpy in, numpy out) ------------------------------
def assemble(mesh, functional: Functional, points=None):
    """Energy, residual (n, d) and nodal blocks (n, d, d) of ``functional`` on ``mesh``.

    The metric of an adaptive functional is evaluated at ``points`` and frozen,
    as in one step of the book's algorithm (5.3.3).
    """
    prob, spec = build(mesh, functional)
    x = jnp.asarray(mesh.points if points is None else points)
    E, R, B = _assemble_jit(x, prob, spec)
    return float(E), np.asarray(R), np.asarray(B)


@partial(jax.jit, static_argnames=("spec",))
def _assemble_jit(x, prob, spec):
    return energy_residual_blocks(x, prob, spec, nodal_metric(x, prob, spec))
