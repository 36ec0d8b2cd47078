"""The book's quasi-Newton nodal iteration with barrier step halving.

Every movable node n solves its own d x d system (4.13)
    tau R_n + (dR/dx_n) (x_n^{l+1} - x_n^l) = 0,
i.e. (4.14)/(5.20) in 2D and (7.10) in 3D, all nodes at once with a global
tau.  After a trial step tau is halved (0.5, 0.25, ... as in 5.3.3) until every
active simplex has J > 0, so an unfolded start never gives a folded iterate;
with ``accept="energy"`` the step must also not raise the energy.

tau policy (our choice, not the book's): each iteration starts from
min(tau_cap, 2 tau_prev) and ``accept="energy"`` (the default) also requires the
energy not to rise.  With every node moving at once, tau = 1 can lock into a
period-2 oscillation on bent domains: the Jacobi sweep x <- x - tau B^{-1} R
amplifies the mode of B^{-1} H with eigenvalue lambda_max when tau lambda_max > 2
(seen on swan3 at 41x41: lambda_max ~ 2.1).  Energy acceptance alone does not
see it while smooth modes still decrease the energy, nor once the energy change
is below rounding, so the residual creeps up for thousands of iterations until a
halving kills it.  Each chunk therefore estimates lambda_max by a few power
iterations (Hessian-vector products as differences of the autodiff
residual, see :func:`power_update`) and caps
tau_cap = min(tau_max, 1.8 / lambda_max).

One jitted kernel runs ``chunk`` iterations in a ``lax.while_loop`` and returns
their history; the Python driver only loops over chunks (for progress output),
so nothing recompiles across iterations or for a new mesh of the same shape.
"""
from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp

from .. import assemble as asm
from .. import small
from ..cells import simplex_jacobians
from .line_search import MAX_HALVINGS, halve_until  # noqa: F401

#: history columns
COLUMNS = ("energy", "residual", "max_residual", "min_jacobian", "tau", "folded", "eps",
           "tau_cap")
POWER_STEPS = 8


def power_offset(v, prob):
    """The difference step h of :func:`power_update`: the node that moves most
    moves 1e-7 of the mean cell size (rounding error ~1e-9, truncation ~1e-7
    of H v: far below what a step cap needs; barrier-safe unless a cell is
    1e-7 of the mean size)."""
    vmax = jnp.max(jnp.abs(v))
    return 1e-7 * prob.h / jnp.where(vmax > 0, vmax, 1.0)


def power_update(v, R, R0, B0, h):
    """One power-iteration step for lambda_max(B^{-1} H) at a grid x with blocks
    B0 and residual R0: w = B0^{-1} H v with H v = (R(x + h v) - R0) / h the
    difference of the autodiff residual evaluated at x + h v (``R``).

    Returns (w / |w|, the Rayleigh quotient v.w / v.v).  Starting from the step
    delta, the iteration locks onto the mode that makes a fixed-tau Jacobi sweep
    grow when tau lambda_max > 2 -- the slow period-2 oscillation seen on bent
    domains.  The product is a difference of residuals rather than an autodiff
    Hessian-vector product so that :func:`run_chunk` evaluates the energy, R and
    B at one place in its program: a separate gradient or forward-over-reverse
    program for the estimate was ~45% of the block-Jacobi compile time
    (measured on a 21^2 quad grid).
    """
    w = _block_solve(B0, (R - R0) / h)
    nv = jnp.sum(v * v)
    lam = jnp.sum(v * w) / jnp.where(nv > 0, nv, 1.0)
    nw = jnp.sqrt(jnp.sum(w * w))
    return w / jnp.where(nw > 0, nw, 1.0), lam


def _block_solve(B, r):
    """B_n^{-1} r_n for all nodes (no definiteness safeguard; see solve_blocks)."""
    d = r.shape[1]
    if d == 2:
        det = B[:, 0, 0] * B[:, 1, 1] - B[:, 0, 1] * B[:, 1, 0]
        det = jnp.where(det == 0, 1.0, det)
        return jnp.stack([(r[:, 0] * B[:, 1, 1] - r[:, 1] * B[:, 0, 1]) / det,
                          (r[:, 1] * B[:, 0, 0] - r[:, 0] * B[:, 1, 0]) / det], axis=1)
    return small.solve(B, r)          # not LAPACK: see small.solve


def residual_numbers(x, prob, R, B):
    """(scale-free residual max_n |B_n^{-1} R_n| / h, max |R_n|, min J, folded
    simplices): the stopping rule and history numbers every solver reports."""
    J = simplex_jacobians(x, prob.nodes)
    rel = jnp.max(jnp.linalg.norm(solve_blocks(B, R), axis=1)) / prob.h
    return rel, jnp.max(jnp.linalg.norm(R, axis=1)), jnp.min(J), jnp.sum(J <= 0)


def solve_blocks(B, R):
    """delta_n = -B_n^{-1} R_n for all nodes; falls back to a scaled gradient
    step where a block is not positive definite (the step must descend)."""
    d = R.shape[1]
    delta = -_block_solve(B, R)                   # (4.14) in 2D
    if d == 2:
        pd = (B[:, 0, 0] * B[:, 1, 1] - B[:, 0, 1] * B[:, 1, 0] > 0) & (B[:, 0, 0] > 0)
    else:
        pd = jnp.all(jnp.isfinite(delta), axis=1)
    pd = pd & (jnp.sum(R * delta, axis=1) <= 0)
    scale = jnp.trace(jnp.abs(B), axis1=1, axis2=2) / d
    grad_step = -R / jnp.where(scale > 0, scale, 1.0)[:, None]
    return jnp.where(pd[:, None], delta, grad_step)


def _book_eps(J, alpha, eps1):
    """eps = max(alpha S_neg / (N_neg + 0.01), eps1) (end of 4.5)."""
    neg = J <= 0
    s_neg = jnp.sum(jnp.where(neg, -J, 0.0))
    n_neg = jnp.sum(neg)
    return jnp.maximum(alpha * s_neg / (n_neg + 0.01), eps1)


@partial(jax.jit, static_argnames=("spec", "chunk", "accept", "mode", "eps_rule", "bspec"))
def run_chunk(x, tau, prob, spec, n_iter, tol, tau_max, eps, alpha, eps1,
              *, chunk, accept="energy", mode="barrier", eps_rule="fixed",
              bspec=None, bdata=None):
    """Up to ``min(chunk, n_iter)`` block-Jacobi iterations.

    Returns (x, tau, eps, iterations done, converged, stalled, history (chunk, 7)).
    ``mode`` picks the denominator (barrier / book / chi, see assemble.make_denom);
    ``accept``: "energy" (barrier + no energy rise), "barrier" (J > 0 only) or
    "book" (energy if possible, else the smallest step: untangling).
    ``bspec``/``bdata`` (from :func:`gridjax.boundary.prepare`): the boundary
    nodes of the segments slide on their curves by the chosen method of the
    Appendix; they take the same halved step factor, so no cell folds.
    """
    barrier = mode == "barrier"
    if bspec is not None:
        from .. import boundary as _bnd
        bstate0 = _bnd.init_state(bspec, bdata, x)
    else:
        bstate0 = ()
    hist0 = jnp.full((chunk, len(COLUMNS)), jnp.nan)

    def cond(s):
        it, stall, conv = s[0], s[6], s[5]
        return (it < jnp.minimum(n_iter, chunk)) & ~conv & ~stall

    def body(s):
        it, x, tau, eps, hist, conv, stall, bst, tau_cap, pw, v, R0, B0 = s
        if eps_rule == "book":
            eps = _book_eps(simplex_jacobians(x, prob.nodes), alpha, eps1)
        # jet: an exact surface metric as its Taylor model about x (the blocks at
        # x, the power steps at x + 1e-7 h v; trial energies exact)
        metric = asm.nodal_metric(x, prob, spec, jet=True)
        # Each chunk first caps tau so that tau lambda_max(B^-1 H) <= 1.8 (a
        # fixed-tau Jacobi sweep is stable for tau lambda_max < 2, see the
        # module docstring) by POWER_STEPS power steps at the chunk's start grid
        # x: pw = 0 evaluates there (R0, B0, the start vector delta), pw = 1..
        # POWER_STEPS at x + h v.  They go through the same, single evaluation
        # of the energy, R and B below: a second copy of the block assembly or
        # of its derivatives in the program would add ~45-100% compile time.
        # The book's untangling takes no cap (mode "book"): every pass is a step.
        power = (pw <= POWER_STEPS) & (mode != "book")
        h = power_offset(v, prob)
        y = jnp.where(power & (pw > 0), x + h * v, x)
        E, R, B, J = asm.energy_residual_blocks(y, prob, spec, metric, mode, eps,
                                                with_jacobians=True)
        if mode == "book":
            return step(s, eps, metric, E, R, B, J)

        def power_step(_):
            d0 = solve_blocks(B, R)
            v0 = d0 / jnp.maximum(jnp.sqrt(jnp.sum(d0 * d0)), 1e-300)
            w, lam = power_update(v, R, R0, B0, h)
            start = pw == 0
            v_new = jnp.where(start, v0, w)
            R0_new, B0_new = jnp.where(start, R, R0), jnp.where(start, B, B0)
            lam = jnp.where(jnp.isfinite(lam), lam, jnp.inf)   # NaN: the smallest cap
            cap = jnp.clip(1.8 / jnp.where(lam > 0, lam, 1.0), 1e-3, tau_max)
            cap = jnp.where(pw == POWER_STEPS, cap, tau_cap)   # the last step's estimate
            return (it, x, tau, eps, hist, conv, stall, bst, cap, pw + 1, v_new,
                    R0_new, B0_new)

        return jax.lax.cond(power, power_step,
                            lambda _: step(s, eps, metric, E, R, B, J), None)

    def step(s, eps, metric, E, R, B, J):
        """One block-Jacobi iteration at x with its energy, residual and blocks."""
        it, x, tau, _, hist, conv, stall, bst, tau_cap, pw, v, R0, B0 = s
        delta = solve_blocks(B, R)
        t0 = jnp.minimum(tau_cap, 2.0 * tau)
        if bspec is not None:
            bplan = _bnd.plan(bspec, bdata, bst, x, R, B, delta, prob, spec, t0)
            ids = jnp.concatenate([d["ids"] for d in bdata["segs"]])
            conv_step = delta.at[ids].set(bplan.unit[ids])

            def move(t):
                return bplan.move(x + t * delta, t)
        else:
            conv_step = delta

            def move(t):
                return x + t * delta, bst
        rel = jnp.max(jnp.linalg.norm(conv_step, axis=1)) / prob.h
        folded = jnp.sum(J <= 0)
        conv = (rel < tol) & (folded == 0) if barrier else folded == 0
        noise = 1e-13 * jnp.abs(E)

        def trial(xt):
            # barrier: the energy is +inf as soon as one active J <= 0, so a
            # finite trial energy *is* the positivity test (3.10)
            Et = asm.energy(xt, prob, spec, metric, mode, eps)
            ok = jnp.isfinite(Et)
            if accept in ("energy", "book") and bspec is not None and bspec.method == "oned":
                # 1D boundary + 2D interior minimise no common functional: the
                # interior step must not raise the 2D energy with the boundary kept
                Ei = asm.energy(xt.at[ids].set(x[ids]), prob, spec, metric, mode, eps)
                ok = ok & (Ei <= E + noise)
            elif accept in ("energy", "book"):
                ok = ok & (Et <= E + noise)
            return ok

        def ls_trial(t):
            xt, bt = move(t)          # the trial grid is carried: traced once
            return trial(xt), (xt, bt)

        t, ok, (xt, bt) = halve_until(ls_trial, t0, (x, bst))
        if accept == "book":
            # the book's untangling step takes the step whatever the energy does
            t = jnp.where(ok, t, t0 * 0.5 ** 12)
            ok = jnp.array(True)
        # a NaN/inf energy or residual (e.g. a control returning NaN) stops the chunk
        # here without moving; the driver names the iteration (drive.iterate)
        bad = ~(jnp.isfinite(E) & jnp.isfinite(rel))
        acc = ok & ~conv & ~bad
        t = jnp.where(acc, t, 0.0)
        if accept == "book":
            x_move, bst_new = move(t)
        else:
            keep = x
            if bspec is not None and not bspec.barrier:
                # Boundary(barrier=False): the boundary nodes take their step even
                # when it folds a cell (the book's methods, for measurements)
                keep = x.at[ids].set(xt[ids])
                bst = bt
            x_move = jnp.where(acc, xt, keep)
            bst_new = jax.tree_util.tree_map(lambda a, b: jnp.where(acc, a, b), bt, bst)
        x_new = jnp.where(bad, x, x_move)
        maxr = jnp.max(jnp.linalg.norm(R, axis=1))
        row = jnp.stack([E, rel, maxr, jnp.min(J), t, folded.astype(x.dtype), eps,
                         jnp.asarray(tau_cap, x.dtype)])
        hist = hist.at[it].set(row)
        stall = (~ok & ~conv) | bad
        tau_next = jnp.where(t > 0, t, tau)
        return (it + 1, x_new, tau_next, eps, hist, conv, stall, bst_new, tau_cap, pw, v,
                R0, B0)

    n, d = x.shape
    it, x, tau, eps, hist, conv, stall = jax.lax.while_loop(
        cond, body, (jnp.array(0), x, tau, eps, hist0, jnp.array(False), jnp.array(False),
                     bstate0, jnp.asarray(tau_max, x.dtype), jnp.array(0), jnp.zeros_like(x),
                     jnp.zeros_like(x), jnp.zeros((n, d, d), x.dtype)))[:7]
    return x, tau, eps, it, conv, stall, hist
