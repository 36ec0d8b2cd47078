"""Krylov solvers whose operator appears once in the compiled program.

The adjoint systems of :mod:`gridjax.solvers.adjoint` apply dG/dx (or its
transpose) by autodiff: every textual call of the operator inlines a full
second-derivative program of the grid energy.  ``jax.scipy.sparse.linalg``'s
solvers call the operator at several sites (the initial residual, twice per
BiCGStab step, in GMRES's restarts), and a final true-residual check adds more:
measured on a 9 x 9 adaptive grid with a sliding side, the adjoint program took
13.4 s to compile for ~0.1 s of work.  Here each solver is one
``lax.while_loop`` whose body applies the operator exactly once, to a vector
chosen by the state (a Krylov direction, or the iterate when the true residual
is due), so the operator's program is compiled once.

Both return ``(x, relative true residual ||b - A x|| / ||b||)``; the residual
is the one of the returned ``x``, computed with the operator itself, not a
recurrence.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp


def _flat(A, shape):
    return lambda v: A(v.reshape(shape)).reshape(-1)


def _safe(a):
    return jnp.where(a > 0, a, 1.0)


def cg(A, b, M=None, *, tol, maxiter):
    """Preconditioned conjugate gradients for symmetric positive definite A
    (``M`` approximates A^{-1}, also SPD), from x0 = 0.

    Runs until the recursive residual is below ``tol * ||b||`` or ``maxiter``
    steps, then spends one step on the true residual; if that is not below the
    tolerance either (rounding), CG restarts from x with the true residual.
    """
    shape = b.shape
    A = _flat(A, shape)
    M = (lambda v: v) if M is None else _flat(M, shape)
    b = b.reshape(-1)
    bn = jnp.sqrt(b @ b)
    target = tol * bn

    def cond(s):
        return ~s["done"]

    def body(s):
        check = s["check"]
        w = A(jnp.where(check, s["x"], s["p"]))          # the single operator site
        # a CG step, or a true-residual step that restarts the recursion from
        # r = b - A x (one preconditioner application either way)
        pw = s["p"] @ w
        alpha = s["rz"] / jnp.where(pw != 0, pw, 1.0)
        r = jnp.where(check, b - w, s["r"] - alpha * w)
        z = M(r)
        rz = r @ z
        rn = jnp.sqrt(r @ r)
        p = jnp.where(check, z, z + (rz / jnp.where(s["rz"] != 0, s["rz"], 1.0)) * s["p"])
        k = s["k"] + jnp.where(check, 0, 1)
        out = k >= maxiter
        return dict(
            x=jnp.where(check, s["x"], s["x"] + alpha * s["p"]),
            r=r, p=p, rz=rz, k=k,
            check=~check & ((rn <= target) | (pw <= 0) | out),
            res=jnp.where(check, rn, s["res"]),
            done=check & ((rn <= target) | out | (rz <= 0)),
        )

    z0 = M(b)
    s0 = dict(x=jnp.zeros_like(b), r=b, p=z0, rz=b @ z0, k=jnp.array(0),
              check=jnp.array(False), res=bn, done=bn == 0)
    s = jax.lax.while_loop(cond, body, s0)
    return s["x"].reshape(shape), s["res"] / _safe(bn)


def gmres(A, b, M=None, *, tol, maxiter, restart):
    """Right-preconditioned restarted GMRES(``restart``), from x0 = 0, for any
    non-singular A: minimises ||b - A M y|| over the Krylov space of A M, with
    Givens rotations (the residual estimate is known at every step), classical
    Gram-Schmidt with one re-orthogonalisation, x = M V y at the end of a
    cycle.  Each cycle starts with the true residual, which decides convergence;
    ``maxiter`` bounds the operator applications.
    """
    shape = b.shape
    A = _flat(A, shape)
    M = (lambda v: v) if M is None else _flat(M, shape)
    b = b.reshape(-1)
    n = b.size
    m = int(max(1, min(restart, n)))
    bn = jnp.sqrt(b @ b)
    target = tol * bn
    rows = jnp.arange(m + 1)

    def rotate(i, h, cs, sn):
        a, c = h[i], h[i + 1]
        return h.at[i].set(cs[i] * a + sn[i] * c).at[i + 1].set(-sn[i] * a + cs[i] * c)

    def restart_step(s, w):
        r = b - w
        beta = jnp.sqrt(r @ r)
        V = jnp.zeros((m + 1, n), b.dtype).at[0].set(r / _safe(beta))
        done = (beta <= target) | (s["k"] >= maxiter)
        return dict(s, V=V, H=jnp.zeros((m + 1, m), b.dtype), g=jnp.zeros(m + 1, b.dtype).at[0].set(beta),
                    j=jnp.where(done, 0, 1), res=beta, done=done)

    def arnoldi_step(s, w):
        j, V = s["j"], s["V"]
        col = j - 1
        mask = (rows < j).astype(b.dtype)
        h = (V @ w) * mask
        w = w - V.T @ h
        h2 = (V @ w) * mask
        w = w - V.T @ h2
        h = h + h2
        hn = jnp.sqrt(w @ w)
        V = V.at[j].set(w / _safe(hn))
        h = h.at[j].set(hn)
        h = jax.lax.fori_loop(0, col, lambda i, hh: rotate(i, hh, s["cs"], s["sn"]), h)
        a, c = h[col], h[col + 1]
        rr = jnp.hypot(a, c)
        cs_j, sn_j = jnp.where(rr > 0, a / _safe(rr), 1.0), jnp.where(rr > 0, c / _safe(rr), 0.0)
        h = h.at[col].set(rr).at[col + 1].set(0.0)
        g = s["g"]
        g = g.at[col + 1].set(-sn_j * g[col]).at[col].set(cs_j * g[col])
        k = s["k"] + 1
        est = jnp.abs(g[col + 1])
        finish = (j == m) | (est <= target) | (k >= maxiter) | (hn == 0)
        s = dict(s, V=V, H=s["H"].at[:, col].set(h), g=g, cs=s["cs"].at[col].set(cs_j),
                 sn=s["sn"].at[col].set(sn_j), j=j + 1, k=k)
        return jax.lax.cond(finish, finish_cycle, lambda t: t, s)

    def finish_cycle(s):
        used = s["j"] - 1                                  # columns of this cycle
        R = s["H"][:m, :m]
        keep = jnp.arange(m) < used
        R = jnp.where(keep[:, None] & keep[None, :], R, jnp.eye(m, dtype=b.dtype))
        y = jax.scipy.linalg.solve_triangular(R, jnp.where(keep, s["g"][:m], 0.0), lower=False)
        return dict(s, x=s["x"] + M(s["V"][:m].T @ y), j=jnp.array(0))

    def body(s):
        fresh = s["j"] == 0
        u = jnp.where(fresh, s["x"], M(s["V"][jnp.maximum(s["j"] - 1, 0)]))
        w = A(u)                                            # the single operator site
        return jax.lax.cond(fresh, restart_step, arnoldi_step, s, w)

    s0 = dict(x=jnp.zeros_like(b), V=jnp.zeros((m + 1, n), b.dtype), H=jnp.zeros((m + 1, m), b.dtype),
              g=jnp.zeros(m + 1, b.dtype), cs=jnp.ones(m, b.dtype), sn=jnp.zeros(m, b.dtype),
              j=jnp.array(0), k=jnp.array(0), res=bn, done=bn == 0)
    s = jax.lax.while_loop(lambda s: ~s["done"], body, s0)
    return s["x"].reshape(shape), s["res"] / _safe(bn)
