"""The one barrier-preserving line search: step halving t0, t0/2, t0/4, ...

The barrier functionals are +inf on every folded grid (Theorem 4.1), so a trial
grid whose energy is finite is unfolded: halving the step until the trial is
accepted -- the book's tau = 0.5, 0.25, ... of 5.3.3 -- keeps every iterate of
an unfolded start unfolded.  What "accepted" means is the caller's: the barrier
alone, no energy rise (block-Jacobi), Armijo's sufficient decrease (Newton,
the 1D Newton); the boundary methods of the Appendix move with the same halved
factor inside block-Jacobi's trial.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

#: halvings before a step is given up (2^-52: below float64 resolution of tau = 1)
MAX_HALVINGS = 52


def halve_until(trial, t0, carry0, max_halvings: int = MAX_HALVINGS):
    """The first t of t0, t0/2, t0/4, ... with ``trial(t) -> (ok, carry)`` ok.

    Returns (t, ok, carry): the last t tried, whether it was accepted, and what
    ``trial`` built there (e.g. the trial grid, so it is traced once).  One
    ``lax.while_loop``; ``carry0`` gives the carry's structure.
    """
    def cond(c):
        t, k, ok, _ = c
        return ~ok & (k < max_halvings)

    def body(c):
        t, k, _, _ = c
        t = jnp.where(k > 0, 0.5 * t, t)
        ok, carry = trial(t)
        return t, k + 1, ok, carry

    t, _, ok, carry = jax.lax.while_loop(
        cond, body, (jnp.asarray(t0), jnp.array(0), jnp.array(False), carry0))
    return t, ok, carry


def barrier_armijo(energy_at, E, slope, max_halvings: int = 60):
    """Step t = 1, 1/2, 1/4, ... until energy_at(t) is finite (the barrier: +inf
    as soon as one cell folds) and passes Armijo's test against E and the
    directional derivative ``slope``.  Returns (t, accepted)."""
    def trial(t):
        Et = energy_at(t)
        return jnp.isfinite(Et) & (Et <= E + 1e-4 * t * slope + 1e-13 * jnp.abs(E)), ()

    t, ok, _ = halve_until(trial, jnp.ones((), jnp.result_type(E)), (), max_halvings)
    return t, ok
