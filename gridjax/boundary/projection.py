"""Per-node operations on a boundary curve (the book's Appendix, end of 4.5).

Vectorised over the nodes of a segment and run inside the jitted block-Jacobi
chunk, on a curve kernel and its arrays (:mod:`gridjax.boundary.curves`):
the nearest curve point of a node (the projection back onto the curve of the
``"project"`` method, end of 4.5; Newton along grad G for implicit curves, the
explicit forms y = g(x) / x = g~(y) switched by the local direction of the
boundary, as the Appendix prescribes), the curve parameter of a node (samples,
then Newton), local charts s -> point of the curve near a node, and the
gradient and Hessian of a constraint G.  Every derivative comes from autodiff
(forward-mode jvps).
"""
from __future__ import annotations

from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp

_NEWTON = 8          # Newton iterations of projections and of the parameter search
_SAMPLES = 1024      # samples of a parametric curve searched for a node's parameter


# ---------------------------------------------------------------------------
# derivatives along a curve
# ---------------------------------------------------------------------------

def _d1(fn, t):
    """(f(t), f'(t)) for a function vectorised over nodes (independent entries)."""
    return jax.jvp(fn, (t,), (jnp.ones_like(t),))


def _d2(fn, t):
    """(f, f', f'') elementwise by forward over forward."""
    def first(u):
        return jax.jvp(fn, (u,), (jnp.ones_like(u),))[1]
    f, fp = _d1(fn, t)
    fpp = jax.jvp(first, (t,), (jnp.ones_like(t),))[1]
    return f, fp, fpp


# ---------------------------------------------------------------------------
# per-node operations on a curve (vectorised over the nodes of a segment)
# ---------------------------------------------------------------------------

def _wrap(K, arr, t):
    lo, hi = arr["t_lo"], arr["t_hi"]
    if K.periodic:
        return lo + jnp.mod(t - lo, hi - lo)
    return jnp.clip(t, lo, hi)


def _locate(K, arr, p):
    """Curve parameter of the point nearest to each p (m, 2): samples, then Newton."""
    lo, hi = arr["t_lo"], arr["t_hi"]
    ts = lo + (hi - lo) * jnp.linspace(0.0, 1.0, _SAMPLES)
    cs = K.point(arr, ts)                                            # (S, 2)
    d2 = (p[:, None, 0] - cs[None, :, 0]) ** 2 + (p[:, None, 1] - cs[None, :, 1]) ** 2
    t = ts[jnp.argmin(d2, axis=1)]
    return _closest_t(K, arr, p, t)


def _closest_t(K, arr, p, t):
    """Newton on |x(t) - p|^2 from t (m,)."""
    def body(_, t):
        c, cp, cpp = _d2(lambda u: K.point(arr, u), t)
        r = c - p
        g = jnp.sum(cp * r, -1)
        hss = jnp.sum(cp * cp, -1) + jnp.sum(cpp * r, -1)
        hss = jnp.where(hss > 0, hss, jnp.sum(cp * cp, -1))
        return _wrap(K, arr, t - g / hss)
    return jax.lax.fori_loop(0, _NEWTON, body, t)


def _implicit_proj(K, arr, p):
    """Newton projection onto G = 0 along grad G: p <- p - G grad G / |grad G|^2."""
    def G(q):
        return K.g(arr, q[:, 0], q[:, 1])

    def body(_, q):
        gx = jax.jvp(G, (q,), (jnp.stack([jnp.ones(q.shape[0]), jnp.zeros(q.shape[0])], 1),))
        gy = jax.jvp(G, (q,), (jnp.stack([jnp.zeros(q.shape[0]), jnp.ones(q.shape[0])], 1),))
        g, a = gx[0], jnp.stack([gx[1], gy[1]], 1)
        n2 = jnp.sum(a * a, 1)
        return q - (g / jnp.where(n2 > 0, n2, 1.0))[:, None] * a
    return jax.lax.fori_loop(0, _NEWTON, body, p)


def _explicit_mode(K, p):
    """True where the node uses y = g(x), False where x = gt(y)."""
    if K.gt is None:
        return jnp.ones(p.shape[0], bool)
    if K.g is None:
        return jnp.zeros(p.shape[0], bool)
    _, gp = _d1(K.g, p[:, 0])
    return jnp.abs(gp) <= 1.0


def _explicit_put(K, p, mode):
    if K.g is None:
        return jnp.stack([K.gt(p[:, 1]), p[:, 1]], 1)
    if K.gt is None:
        return jnp.stack([p[:, 0], K.g(p[:, 0])], 1)
    return jnp.where(mode[:, None], jnp.stack([p[:, 0], K.g(p[:, 0])], 1),
                     jnp.stack([K.gt(p[:, 1]), p[:, 1]], 1))


class _Chart(NamedTuple):
    """A local parametrisation s -> point of the curve near each node (s = 0)."""
    fn: Callable


def _chart(K, arr, p, t):
    """Chart at the nodes p (m, 2): the curve's own parameter for parametric
    curves (x(t + s)); the graph of g or gt for explicit ones; for implicit ones
    the projection of the tangent line (p + s T, T = rot(grad G)/|grad G|)."""
    if K.kind == "param":
        return lambda s: K.point(arr, _wrap(K, arr, t + s))
    if K.kind == "explicit":
        mode = _explicit_mode(K, p)
        def fn(s):
            q = jnp.where(mode[:, None], p + jnp.stack([s, 0 * s], 1),
                          p + jnp.stack([0 * s, s], 1))
            return _explicit_put(K, q, mode)
        return fn
    a = _grad_G(K, arr, p)[1]
    T = jnp.stack([-a[:, 1], a[:, 0]], 1) / jnp.linalg.norm(a, axis=1)[:, None]
    return lambda s: _implicit_proj(K, arr, p + s[:, None] * T)


def _grad_G(K, arr, p, G=None):
    """(G, grad G (m, 2), Hessian (m, 2, 2)) of a per-node constraint G(q)."""
    if G is None:
        G = lambda q: K.g(arr, q[:, 0], q[:, 1])  # noqa: E731
    m = p.shape[0]
    ex = jnp.stack([jnp.ones(m), jnp.zeros(m)], 1)
    ey = jnp.stack([jnp.zeros(m), jnp.ones(m)], 1)

    def dG(v):
        return lambda q: jax.jvp(G, (q,), (v,))[1]
    g, gx = jax.jvp(G, (p,), (ex,))
    gy = jax.jvp(G, (p,), (ey,))[1]
    gxx = jax.jvp(dG(ex), (p,), (ex,))[1]
    gxy = jax.jvp(dG(ex), (p,), (ey,))[1]
    gyy = jax.jvp(dG(ey), (p,), (ey,))[1]
    H = jnp.stack([jnp.stack([gxx, gxy], -1), jnp.stack([gxy, gyy], -1)], -2)
    return g, jnp.stack([gx, gy], 1), H


def _project(K, arr, p, t):
    """Nearest curve point of p (and its parameter for parametric curves)."""
    if K.kind == "param":
        t = _closest_t(K, arr, p, t)
        return K.point(arr, t), t
    if K.kind == "explicit":
        return _explicit_put(K, p, _explicit_mode(K, p)), t
    return _implicit_proj(K, arr, p), t
