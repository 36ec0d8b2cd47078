"""Per-simplex energies: pure JAX functions of a small Jacobian.

Every density here is ``density(J, gbar, denom)`` where

* ``J`` (d x d) is the Jacobian of the affine map from the reference (target)
  simplex to the physical one, J = A C^{-1} (A: physical edges from the corner,
  C: reference edges, both as columns; 9.1: G = C^T C, g = A^T A);
* ``gbar`` (d x d) is the metric of the control surface frozen at the
  simplex's corner node, gbar = I + sum_i c_i^2 grad f_i grad f_i^T (5.13, 9.5),
  or None without adaptation;
* ``denom(det J)`` returns the barrier denominator: det J itself for the
  barrier methods (the density is +inf when it is <= 0, Theorem 4.1) or a
  regularised positive value while untangling (end of 4.5).

Matrices are (d, d, ...) arrays or nested lists whose entries are arrays over
simplices (see :mod:`.small`); a single simplex is a plain (d, d) array.
Nothing here is differentiated by hand: the assembly applies ``jax.grad`` and
``jax.hessian``.
"""
from __future__ import annotations

import jax.numpy as jnp

from . import small


def metric_tensor(J, gbar):
    """g = J^T gbar J (gbar None: the identity)."""
    Jt = small.transpose(J)
    return small.mm(Jt, J) if gbar is None else small.mm(small.mm(Jt, gbar), J)


def _sqrt_det(gbar):
    """sqrt(det gbar) for gbar = I + M, M = sum c_i^2 grad f_i grad f_i^T >= 0.

    det(I + M) >= 1 + tr M = tr gbar - (d - 1), with equality for one control
    component (M of rank one).  Near a steep front M reaches 1e16 and the
    entrywise determinant g11 g22 - g12^2 loses everything to cancellation (it
    can even come out negative: NaN energies); the bound is exact there and
    free of cancellation, so take the larger of the two.
    """
    if gbar is None:
        return 1.0
    d = len(gbar)
    lower = small.trace(gbar) - (d - 1)
    return jnp.sqrt(jnp.maximum(small.det(gbar), lower))


def _barrier(value_of_denominator, denom, detj):
    """Evaluate ``value_of_denominator(D)`` with D = denom(det J) > 0, else +inf."""
    D = denom(detj)
    ok = D > 0
    val = value_of_denominator(jnp.where(ok, D, 1.0))
    return jnp.where(ok, val, jnp.inf)


def _prepare(J, gbar):
    J = small.as_lists(J)
    gbar = None if gbar is None else small.as_lists(gbar)
    return J, gbar


def harmonic(J, gbar, denom):
    """Harmonic (Winslow) barrier density, adaptive when gbar is given.

    2D: F = tr(J^T gbar J) / (det J sqrt(det gbar)), the integrand of (4.10) and
    (5.18); on a quad corner with C = I it is the book's F_k of (4.12)/(5.19).
    1D: 1 / (x_xi sqrt(gbar)), the functional (2.9).  3D: ||cof||^2 / det (7.8).
    In general: tr(adj g) / sqrt(det g), g = J^T gbar J.
    """
    J, gbar = _prepare(J, gbar)
    num = small.tr_adj(metric_tensor(J, gbar))
    sg = _sqrt_det(gbar)
    return _barrier(lambda D: num / (D * sg), denom, small.det(J))


def energy_density(J, gbar, denom):
    """Energy density of the linear map target -> physical surface cell.

    2D (9.3), (9.5): e = tr(G^{-1} g) / (2 sqrt(det G^{-1} g)), which with
    J = A C^{-1} and g = J^T gbar J is tr(g) / (2 det J sqrt(det gbar)); it is
    >= 1, equal to 1 iff the cell has the target shape (property 3 of 9.1).
    3D (9.7): tr(g) / (3 det(g)^{1/3}); in general tr(g) / (d det(g)^{1/d}).
    """
    J, gbar = _prepare(J, gbar)
    d = len(J)
    num = small.trace(metric_tensor(J, gbar))
    sg = _sqrt_det(gbar)
    if d == 2:
        return _barrier(lambda D: num / (2.0 * D * sg), denom, small.det(J))
    return _barrier(lambda D: num / (d * (D * sg) ** (2.0 / d)), denom, small.det(J))


def det_small(a):
    """det of a (d, d, ...) array or nested lists."""
    return small.det(small.as_lists(a))
