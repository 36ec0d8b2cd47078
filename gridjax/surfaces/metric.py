"""The surface metric g^{ru} as a metric provider of the planar functionals (6.2, 6.3).

Chapter 6's functional (6.6)/(6.8) is the adaptive-harmonic density of the
plane with the control metric replaced by g^{ru} = r_u^T r_u of the map
r: (u, v) -> R^k (6.7), so a surface grid is a grid in the parameter plane
whose energy is evaluated with that metric, and every solver, the untangler,
the boundary methods and the adjoint work on it unchanged.  A control f on
the surface adds its graph part, g = g^{ru} + sum_i c_i^2 grad f_i grad f_i^T
(6.3, 6.7, with the c_i of 6.2.2); the curvature term of 6.3 is part of
g^{ru} (:class:`~gridjax.surfaces.surface.Surface`).

Two ways to evaluate g^{ru} (``Surface.metric``):

* ``"exact"``: autodiff of r at the corner node of each corner triangle (at
  the vertices of a triangle, averaged), at the positions the energy is given
  -- one fixed function of the grid, so Newton, the adjoint and ``jax.grad``
  see every derivative of the metric.  The solvers' steps, which differentiate
  the energy at the step's start only, take it as a per-step jet instead
  (``nodal_metric(..., jet=True)``: g, Dg, D^2 g once per node, :func:`jet`),
  with the same energy, residual, blocks and Hessian there;
* ``"nodal"``: the book's algorithm 6.2.3: r (and the unit normal) at the
  nodes, their (u, v)-derivatives by the corner-triangle formula of 6.2.4
  (:func:`gridjax.functionals.metric.nodal_gradient`, exact for linear r),
  frozen during a step.

The square root of det g is taken as sqrt(max(det g, det G + tr(adj(G) M)))
with G the surface part and M the control part: det(G + M) = det G + det M +
tr(adj(G) M) for 2 x 2 matrices and det M >= 0, so the bound is exact for one
control component and free of the cancellation of the entrywise determinant
near a steep front (the planar bound of :mod:`gridjax.functionals.densities`,
tr g - 1, is its case G = I).
"""
from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from .. import small
from ..functionals.metric import nodal_gradient


class MetricLists(list):
    """A metric as nested lists of entries carrying a lower bound of its
    determinant (``lower``), which the built-in densities use for sqrt(det g)."""

    __slots__ = ("lower",)

    def __init__(self, rows, lower):
        super().__init__([list(r) for r in rows])
        self.lower = lower


class SurfaceMetric(NamedTuple):
    """The frozen (per-step) part of a surface metric, per simplex, entry-major.

    G: (d, d, S) the nodal surface metric (``metric="nodal"``) or None (exact:
    evaluated inside the energy); M: (d, d, S) the frozen control part or None;
    jet: the exact metric's per-step :class:`MetricJet` (see :func:`jet`) or
    None (exact: autodiff of r inside the energy at every vertex).
    """

    G: object
    M: object
    jet: object = None


class MetricJet(NamedTuple):
    """The first and second derivatives of the exact metric g^{ru} at every node
    of the step's start grid x0 (:func:`jet`), entries a <= b of g (its value is
    evaluated at whatever grid the energy is given, :func:`vertex_models`).

    x0: (n, d); dg: (n, U, d) with U = d(d+1)/2; hg: (n, U, d, d).
    """

    x0: object
    dg: object
    hg: object


def _pairs(d):
    return [(a, b) for a in range(d) for b in range(a, d)]


def jet(surface, x):
    """The first and second derivatives of g at every node x (n, d): a
    :class:`MetricJet` -- n evaluations of the third derivatives of r (fourth
    with the curvature term) per step, instead of ~(d+1) per node in every
    derivative pass of the simplex loop (see :func:`vertex_models`)."""
    d1 = jax.jacfwd(surface._metric_point)
    d2 = jax.jacfwd(d1)
    dg, hg = jax.vmap(lambda p: (d1(p), d2(p)))(x)
    up = tuple(zip(*_pairs(x.shape[1])))
    return MetricJet(x, dg[:, up[0], up[1]], hg[:, up[0], up[1]])


def vertex_models(surface, jet_, x, nodes, verts):
    """Per simplex vertex v in ``verts``: (v, (value (S, U), first (S, U, d),
    second (S, U, d, d) derivatives)) of the metric at the node ``nodes[:, v]``
    of the evaluation grid x: the value exact (g^{ru} at x, one evaluation per
    node), the derivatives those of the second-order Taylor model about the
    step's start x0, g0 + Dg delta + 1/2 delta^T D^2g delta, delta = x - x0.
    At x0 all three are the exact metric's, so the energy, residual, nodal
    blocks and Hessian(-vector) products of a step are exact there, and energy
    values are exact at every grid (the trial energies of a line search).
    Constants for the derivatives in x (``stop_gradient``): only the vertex
    coordinates the energy is differentiated in carry them (:func:`modelled`)."""
    x = jax.lax.stop_gradient(x)
    gx = surface.metric_tensor(x)
    up = tuple(zip(*_pairs(x.shape[1])))
    value = gx[:, up[0], up[1]]
    first = jet_.dg + jnp.einsum("nuij,nj->nui", jet_.hg, x - jet_.x0)
    data = jax.lax.stop_gradient((value, first, jet_.hg))
    return [(v, tuple(a[nodes[:, v]] for a in data)) for v in verts]


def _vertex_metric(value, first, second):
    """The metric entries at one simplex vertex as a function of its d
    coordinates, evaluated at the grid the data were taken at: value ``value``,
    derivative ``first``, second derivative ``second`` (custom JVP rules: no
    derivative of r is taken inside the simplex loop; a pass that does not move
    this vertex still multiplies its data by zero tangents: custom_jvp without
    symbolic zeros)."""
    U, d = first.shape[1], first.shape[2]

    @jax.custom_jvp
    def g(*X):
        return tuple(value[:, u] for u in range(U))

    @jax.custom_jvp
    def dg(*X):
        return tuple(tuple(first[:, u, i] for i in range(d)) for u in range(U))

    @g.defjvp
    def _g_jvp(X, T):
        D = dg(*X)
        return g(*X), tuple(sum(D[u][i] * T[i] for i in range(d)) for u in range(U))

    @dg.defjvp
    def _dg_jvp(X, T):
        return dg(*X), tuple(tuple(sum(second[:, u, i, j] * T[j] for j in range(d))
                                   for i in range(d)) for u in range(U))

    return g


def modelled(vertex_data, X):
    """The vertex-averaged metric (nested lists of (S,)) from :func:`vertex_models`
    at the vertex coordinates X[v][i] (the arguments the energy is differentiated in)."""
    d = len(X[0])
    acc = None
    for v, data in vertex_data:
        g = list(_vertex_metric(*data)(*X[v]))
        acc = g if acc is None else [a + b for a, b in zip(acc, g)]
    k = len(vertex_data)
    acc = acc if k == 1 else [e / k for e in acc]
    idx = {ab: u for u, ab in enumerate(_pairs(d))}
    return [[acc[idx[min(a, b), max(a, b)]] for b in range(d)] for a in range(d)]


def exact(surface, P):
    """g^{ru} at parameter points P (S, d) by autodiff: nested lists of (S,)."""
    g = surface.metric_tensor(P)
    d = P.shape[1]
    return [[g[:, a, b] for b in range(d)] for a in range(d)]


def _gram(T):
    """T (n, k, d) -> sum over components of T_a T_b: (n, d, d)."""
    return jnp.einsum("nka,nkb->nab", T, T)


def nodal(surface, x, nodes, owners, n_nodes):
    """g^{ru} at the nodes (n, d, d) from nodal values of r and the 6.2.4
    corner-triangle derivatives [x_u]_n, [x_v]_n, ... (the book's 6.2.3)."""
    T = nodal_gradient(x, surface(x), nodes, owners, n_nodes)       # (n, k, d)
    g = _gram(T)
    if surface.curvature is not None:
        # the unit normal from the nodal tangents (6.3), then its nodal derivatives
        if x.shape[1] == 1:
            t = T[:, :, 0]
        else:
            t = jnp.cross(T[:, :3, 0], T[:, :3, 1])
        nrm = t / jnp.sqrt(jnp.sum(t * t, axis=1, keepdims=True))
        Tn = nodal_gradient(x, nrm, nodes, owners, n_nodes)
        g = g + surface.curvature ** 2 * _gram(Tn)
    return g


def compose(G, M):
    """g = G + M (nested lists) with the lower bound of det g (module docstring)."""
    d = len(G)
    detG = small.det(G)
    if M is None:
        return MetricLists(G, detG)
    g = [[G[a][b] + M[a][b] for b in range(d)] for a in range(d)]
    if d == 1:
        return MetricLists(g, g[0][0])
    adj = small.adjugate(G)
    cross = sum(adj[a][b] * M[b][a] for a in range(d) for b in range(d))
    return MetricLists(g, detG + cross)


def lists(a):
    """(d, d, S) entry-major array -> nested lists of (S,)."""
    return [[a[i, j] for j in range(a.shape[1])] for i in range(a.shape[0])]


def per_simplex(g_nodes, metric_nodes):
    """Nodal (n, d, d) -> per-simplex (d, d, S) (averaged over ``metric_nodes``)."""
    return jnp.moveaxis(jnp.mean(g_nodes[metric_nodes], axis=1), 0, -1)


jax.tree_util.register_pytree_node(
    MetricLists, lambda m: ((list(map(list, m)), m.lower), None),
    lambda _, ch: MetricLists(ch[0], ch[1]))
