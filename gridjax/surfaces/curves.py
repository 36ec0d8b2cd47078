"""Chord functionals on curves and the non-uniqueness example of 6.4.

On a curve r(t) with nodes r_i = r(t_i) and unit steps of xi, the two 1D
functionals of 6.4 are discretised by the chords |r_{i+1} - r_i| ~ s_xi:

* the harmonic form int s_xi^2 d xi  ->  sum |r_{i+1} - r_i|^2   (power 2),
* the form of the inverse map int s_xi^{-1} d xi  ->  sum |r_{i+1} - r_i|^{-1}
  (power -1).

Both have the Euler equation s_xi = const, but on the semicircle
y = sqrt(x (1 - x)) with the end nodes (0, 0), (1, 0) and one free node (the
book's one-point problem) the harmonic sum equals x^2 + (1 - x)^2 + 2 x (1 - x)
= 1 for every x -- infinitely many discrete minimisers -- while the inverse
form x^{-1/2} + (1 - x)^{-1/2} has the unique minimiser x = 1/2.  (The book
prints s_xi = x_xi^2 + y_xi^2 for s_xi^2, and the substitution
y = sqrt(x (x - 1)) for sqrt(x (1 - x)).)  The barrier functionals of
:mod:`gridjax` are of the second kind (the inverse map, 2.9 and 6.2), which is
why they are used for curves and surfaces (:func:`gridjax.optimize` on a
:class:`~gridjax.surfaces.CurveMesh`).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..errors import GridError, ShapeError
from .catalogue import semicircle


def chord_energy(points, power):
    """sum_i |r_{i+1} - r_i|^power over a polyline ``points`` (n, k)."""
    p = jnp.asarray(points, jnp.float64)
    if p.ndim != 2 or p.shape[0] < 2:
        raise ShapeError(f"points must be (n, k) with n >= 2, got {p.shape}")
    ch = jnp.sqrt(jnp.sum(jnp.diff(p, axis=0) ** 2, axis=1))
    return jnp.sum(ch ** power)


def semicircle_nodes(x):
    """The nodes (0, 0), (x, sqrt(x (1 - x))), (1, 0) of the one-point problem of 6.4."""
    r = semicircle()
    return jnp.concatenate([jnp.zeros((1, 2)), r(jnp.reshape(jnp.asarray(x, jnp.float64), (1, 1))),
                            jnp.array([[1.0, 0.0]])])


def chord_grid(curve, t, power, *, tol=1e-13, max_iter=100):
    """Minimise the chord functional over the interior parameters of a curve grid.

    ``t`` (n,): start parameters (the ends stay fixed); ``power``: 2 (harmonic)
    or -1 (inverse map), see the module docstring.  Newton's method on the
    n - 2 interior parameters with step halving (dense: meant for the small
    problems of 6.4).  Returns the parameters; raises GridError when the
    Hessian is singular -- the harmonic form on a circle has no unique minimiser.
    """
    t = np.array(t, dtype=np.float64)
    if t.ndim != 1 or t.size < 3:
        raise ShapeError(f"t must be (n,) with n >= 3, got {t.shape}")

    # the end nodes are constants (differentiating r there can be singular:
    # the semicircle's slope is infinite at its ends)
    ends = np.asarray(curve(jnp.asarray(t[[0, -1]])[:, None]))

    def E(ti):
        return chord_energy(jnp.concatenate([ends[:1], curve(ti[:, None]), ends[1:]]), power)
    grad, hess = jax.jit(jax.grad(E)), jax.jit(jax.hessian(E))
    ti = jnp.asarray(t[1:-1])
    for _ in range(max_iter):
        g, H = grad(ti), hess(ti)
        if abs(float(jnp.linalg.det(H))) < 1e-14 * max(1.0, float(jnp.max(jnp.abs(H)))):
            raise GridError("the chord functional's Hessian is singular here: the discrete "
                            "minimiser is not unique (6.4)")
        if float(jnp.max(jnp.abs(g))) < tol:
            return np.concatenate([t[:1], np.asarray(ti), t[-1:]])
        step = jnp.linalg.solve(H, g)
        e0, lam = E(ti), 1.0
        while lam > 1e-12 and not float(E(ti - lam * step)) <= float(e0):
            lam *= 0.5
        ti = ti - lam * step
    raise GridError(f"chord_grid did not converge in {max_iter} Newton steps")


def one_point_minimiser(power, x0=0.3):
    """The free node x of the one-point problem of 6.4 for the chord functional
    of ``power`` (-1: x = 1/2; 2: GridError, every x is a minimiser)."""
    return float(chord_grid(semicircle(), np.array([0.0, x0, 1.0]), power)[1])
