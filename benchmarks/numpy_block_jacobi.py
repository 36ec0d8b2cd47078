"""Vectorised NumPy reference of the library's block-Jacobi iteration (harmonic).

One iteration is exactly what ``gridjax.solvers.block_jacobi.run_chunk`` does
(barrier mode, ``accept="energy"``):

1. energy, residual R and nodal 2 x 2 blocks B by the book's closed-form
   corner-triangle formulas (5.21)-(5.22), scattered to nodes with
   ``np.bincount``;
2. the nodal quasi-Newton step (4.14), delta_n = -B_n^{-1} R_n, with the
   library's scaled-gradient fallback where a block is not positive definite;
3. tau starts at min(tau_cap, 2 tau_prev) and is halved until every active
   corner triangle has J > 0 and the energy has not increased (up to a
   relative 1e-13 noise allowance); x <- x + tau delta.

tau_cap = clip(1.8 / lambda_max, 1e-3, tau_max) is the library's cap (when its
history has a ``tau_cap`` column): lambda_max(B^{-1} H) estimated at the start
of every chunk of iterations by 8 power steps from the current step delta,
with the Hessian-vector products H v here in closed form (the directional
derivative of the closed-form gradient of F = U / V).

Everything is whole-array NumPy (no Python loop over nodes or simplices); it
is the speed baseline of the benchmark, not part of the library.
"""
from __future__ import annotations

import numpy as np

MAX_HALVINGS = 52
POWER_STEPS = 8
CHUNK = 32          # gridjax.solvers.drive.DEFAULT_CHUNK: the cap is renewed per chunk


class NumpyProblem:
    """The arrays of a ``gridjax.assemble.Problem`` as NumPy (harmonic, C = I)."""

    def __init__(self, prob):
        if prob.cinv is not None:
            raise ValueError("the closed form is for quad corner triangles (C = I) only")
        nd = np.asarray(prob.nodes).astype(np.intp)
        self.n = int(np.asarray(prob.movable).shape[0])
        # book vertices 1, 2 (corner), 3 = simplex vertices 1, 0, 2
        self.i0 = np.ascontiguousarray(nd[:, 0])
        self.i1 = np.ascontiguousarray(nd[:, 1])
        self.i2 = np.ascontiguousarray(nd[:, 2])
        self.w = np.asarray(prob.weight, dtype=np.float64)
        self.movable = np.asarray(prob.movable)
        self.fixed = ~self.movable
        self.h = float(prob.h)


def _edges(x, p):
    xs, ys = x[:, 0], x[:, 1]
    x2, y2 = xs[p.i0], ys[p.i0]
    u1 = xs[p.i1] - x2
    v1 = ys[p.i1] - y2
    u3 = xs[p.i2] - x2
    v3 = ys[p.i2] - y2
    return u1, v1, u3, v3


def jacobians(x, p):
    """Doubled areas J of the active corner triangles."""
    u1, v1, u3, v3 = _edges(x, p)
    return u1 * v3 - u3 * v1


def energy(x, p, J=None):
    """Total energy; +inf when an active corner triangle is folded."""
    u1, v1, u3, v3 = _edges(x, p)
    V = u1 * v3 - u3 * v1 if J is None else J
    if not (V > 0).all():
        return np.inf
    return float(np.dot(p.w, (u1 * u1 + u3 * u3 + v1 * v1 + v3 * v3) / V))


def energy_residual_blocks(x, p):
    """(E, R (n, 2), B (n, 2, 2)) by (5.21)-(5.22) with f = 0, like the library."""
    n = p.n
    u1, v1, u3, v3 = _edges(x, p)
    V = u1 * v3 - u3 * v1
    ok = V > 0
    iV = 1.0 / np.where(ok, V, 1.0)
    F = (u1 * u1 + u3 * u3 + v1 * v1 + v3 * v3) * iV
    E = float(np.dot(p.w, F)) if ok.all() else np.inf
    wz = np.where(ok, p.w, 0.0)
    wF = wz * F
    wiV = wz * iV

    R = np.zeros((n, 2))
    Bxx = np.zeros(n)
    Bxy = np.zeros(n)
    Byy = np.zeros(n)
    # (vertex index array, edge derivative (px, py), V_x, V_y, U'' multiplier)
    verts = ((p.i0, -(u1 + u3), -(v1 + v3), v1 - v3, u3 - u1, 2.0),   # book vertex 2
             (p.i1, u1, v1, v3, -u3, 1.0),                           # book vertex 1
             (p.i2, u3, v3, -v1, u1, 1.0))                           # book vertex 3
    for idx, px, py, Vx, Vy, m in verts:
        # w F_x = (w U_x - w F V_x) / V, U_x = 2 px, U_y = 2 py (gbar = I)
        Fx = (2.0 * px * wz - wF * Vx) * iV
        Fy = (2.0 * py * wz - wF * Vy) * iV
        Fxx = 2.0 * m * wiV - 2.0 * Fx * Vx * iV
        Fyy = 2.0 * m * wiV - 2.0 * Fy * Vy * iV
        Fxy = -(Fx * Vy + Fy * Vx) * iV
        R[:, 0] += np.bincount(idx, Fx, n)
        R[:, 1] += np.bincount(idx, Fy, n)
        Bxx += np.bincount(idx, Fxx, n)
        Bxy += np.bincount(idx, Fxy, n)
        Byy += np.bincount(idx, Fyy, n)
    B = np.empty((n, 2, 2))
    B[:, 0, 0], B[:, 0, 1], B[:, 1, 0], B[:, 1, 1] = Bxx, Bxy, Bxy, Byy
    R[p.fixed] = 0.0
    B[p.fixed] = np.eye(2)
    return E, R, B


def _block_solve(B, r):
    det = B[:, 0, 0] * B[:, 1, 1] - B[:, 0, 1] * B[:, 1, 0]
    det = np.where(det == 0, 1.0, det)
    return np.stack([(r[:, 0] * B[:, 1, 1] - r[:, 1] * B[:, 0, 1]) / det,
                     (r[:, 1] * B[:, 0, 0] - r[:, 0] * B[:, 1, 0]) / det], axis=1)


def spectral_radius(x, delta, B, R, p, steps=POWER_STEPS):
    """lambda_max(B^{-1} H) by power iteration from delta, H v the difference of
    residuals at x + h v and x with h moving the fastest node 1e-7 of the mean
    cell size (as the library's ``power_update``)."""
    v = delta / max(np.sqrt((delta * delta).sum()), 1e-300)
    lam = 0.0
    for _ in range(steps):
        vmax = np.abs(v).max()
        h = 1e-7 * p.h / (vmax if vmax > 0 else 1.0)
        w = _block_solve(B, (energy_residual_blocks(x + h * v, p)[1] - R) / h)
        nv = (v * v).sum()
        lam = (v * w).sum() / (nv if nv > 0 else 1.0)
        nw = np.sqrt((w * w).sum())
        v = w / (nw if nw > 0 else 1.0)
    return float(lam)


def tau_cap(x, p, tau_max=1.0):
    """clip(1.8 / lambda_max(B^{-1} H), 1e-3, tau_max) at x."""
    _, R, B = energy_residual_blocks(x, p)
    lam = spectral_radius(x, solve_blocks(B, R), B, R, p)
    return float(np.clip(1.8 / (lam if lam > 0 else 1.0), 1e-3, tau_max))


def solve_blocks(B, R):
    """delta = -B^{-1} R per node (4.14), scaled-gradient fallback (as the library)."""
    det = B[:, 0, 0] * B[:, 1, 1] - B[:, 0, 1] * B[:, 1, 0]
    sdet = np.where(det == 0, 1.0, det)
    dx = -(R[:, 0] * B[:, 1, 1] - R[:, 1] * B[:, 0, 1]) / sdet
    dy = -(R[:, 1] * B[:, 0, 0] - R[:, 0] * B[:, 1, 0]) / sdet
    delta = np.stack([dx, dy], axis=1)
    pd = (det > 0) & (B[:, 0, 0] > 0) & ((R * delta).sum(axis=1) <= 0)
    if not pd.all():
        scale = (np.abs(B[:, 0, 0]) + np.abs(B[:, 1, 1])) / 2
        grad = -R / np.where(scale > 0, scale, 1.0)[:, None]
        delta = np.where(pd[:, None], delta, grad)
    return delta


def step(x, tau, p, *, tol=0.0, tau_max=1.0):
    """One iteration with step cap ``tau_max``; returns (x_new, tau_new, info)."""
    J = jacobians(x, p)
    E, R, B = energy_residual_blocks(x, p)
    delta = solve_blocks(B, R)
    rel = np.sqrt((delta * delta).sum(axis=1)).max() / p.h
    folded = int((J <= 0).sum())
    conv = rel < tol and folded == 0
    noise = 1e-13 * abs(E)
    t = min(tau_max, 2.0 * tau)
    ok = False
    trials = 0
    if not conv:
        for k in range(MAX_HALVINGS):
            if k > 0:
                t *= 0.5
            trials += 1
            xt = x + t * delta
            Jt = jacobians(xt, p)
            if Jt.min() > 0 and energy(xt, p, Jt) <= E + noise:
                ok = True
                break
    t = t if (ok and not conv) else 0.0
    x_new = x + t * delta if t > 0 else x
    info = {"energy": E, "residual": rel, "tau": t, "trials": trials,
            "converged": conv, "stalled": (not ok) and not conv}
    return x_new, (t if t > 0 else tau), info


def iterate(x, p, n_iter, *, tau=0.5, tol=0.0, tau_max=1.0, chunk=CHUNK, cap=True):
    """``n_iter`` iterations (fewer on convergence or a stall): (x, tau, history).

    With ``cap`` the step cap is renewed every ``chunk`` iterations, as the
    library's driver does with its jitted chunks.
    """
    x = np.array(x, dtype=np.float64)
    hist = []
    t_cap = tau_max
    for k in range(n_iter):
        if cap and k % chunk == 0:
            t_cap = tau_cap(x, p, tau_max)
        x, tau, info = step(x, tau, p, tol=tol, tau_max=t_cap)
        info["tau_cap"] = t_cap
        hist.append(info)
        if info["converged"] or info["stalled"]:
            break
    return x, tau, hist
