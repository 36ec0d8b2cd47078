"""Gradient-based shape optimisation through the optimised grid.

The domain is the unit square with its top side replaced by the curve

    y = 1 + s(x),   s(x) = sum_{k=1}^{4} theta_k B_k^5(x),   0 <= x <= 1,

a degree-5 Bernstein polynomial whose two end coefficients are pinned to zero
(so the top corners stay at (0, 1) and (1, 1)) and whose four interior
coefficients theta are the shape parameters.  The boundary nodes of the top
side keep their x positions and move vertically with theta; the other three
sides do not move.

For a shape theta the grid is the minimiser x*(theta) of the harmonic barrier
functional (4.12) over the interior nodes, computed by
:func:`gridjax.optimal_points`; its gradient with respect to theta comes from
the implicit function theorem (custom VJP), so the whole map

    theta -> boundary nodes -> x*(theta) -> grid quality

is differentiable and jitted once.

Quality.  For every corner triangle (k, k+1, k-1) of every cell,

    q = J_k / (|x_{k+1} - x_k| |x_{k-1} - x_k|) = sin(corner angle),

1 for a right angle, <= 0 for a folded corner.  The objective (minimised) is
the negative soft minimum of q with temperature T,

    f(theta) = T log sum_s exp(-q_s / T) = -softmin_T(q) >= -min_s q_s,

so decreasing f pushes up the worst corner angles of the grid.

Constraint.  Without one the optimum is trivial (the flat top, the uniform
grid, q = 1 everywhere).  The enclosed area 1 + int_0^1 s = 1 + sum(theta) / 6
is linear in theta, so it is kept *exactly* by projecting the gradient on the
plane sum(theta) = const (g -> g - mean(g)).  With the top corners pinned the
side must bulge, and the optimiser trades the angles at the top corners (where
the curve meets the vertical sides) against the shape of the interior cells.

Optimiser.  Projected gradient descent with an Armijo backtracking line search
and a cap on the largest change of a control point per step.  A trial shape is
rejected (and the step halved) when the solve gives non-finite points, a
folded grid (any J_k <= 0, :func:`gridjax.is_unfolded`), an unconverged
residual, or no sufficient decrease.  The starting grid of every solve is the
unit-square grid of the mesh (:func:`gridjax.optimal_points` starts from
``mesh.points``), so a shape whose top dips below the first interior row makes
that start folded; the barrier solve then cannot move and the check rejects it.

Run ``python examples/shape_optimisation.py --n 17 --steps 20 --out /tmp/shape``.
"""
from __future__ import annotations

import argparse
import time
from math import comb
from pathlib import Path
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np

import gridjax as gj

#: degree of the Bernstein polynomial s(x); theta holds its DEGREE - 1 interior coefficients
DEGREE = 5
#: starting shape: a bulge leaning to the left (steep at the top-left corner); area 1.15
THETA0 = (0.6, 0.2, 0.05, 0.05)


def bernstein(theta, x):
    """s(x) = sum_k c_k B_k^N(x) with c = (0, theta, 0), N = len(theta) + 1."""
    theta = jnp.asarray(theta)
    N = theta.shape[0] + 1
    c = jnp.concatenate([jnp.zeros(1, theta.dtype), theta, jnp.zeros(1, theta.dtype)])
    x = jnp.asarray(x)
    B = jnp.stack([comb(N, k) * x ** k * (1.0 - x) ** (N - k) for k in range(N + 1)], axis=-1)
    return B @ c


def area(theta) -> float:
    """Area enclosed by the domain: 1 + int_0^1 s = 1 + sum(theta) / (N + 1)."""
    theta = np.asarray(theta)
    return 1.0 + float(theta.sum()) / (theta.size + 2)


def corner_quality(x, simplex_nodes):
    """sin of every corner angle: J_k / (|e1| |e2|) of each corner triangle."""
    e1 = x[simplex_nodes[:, 1]] - x[simplex_nodes[:, 0]]
    e2 = x[simplex_nodes[:, 2]] - x[simplex_nodes[:, 0]]
    J = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    return J / (jnp.linalg.norm(e1, axis=1) * jnp.linalg.norm(e2, axis=1))


def make_problem(n: int = 17, temperature: float = 0.05, tol: float = 1e-12):
    """The mesh, the parametric boundary and the jitted objective for an n x n grid.

    Returns a namespace with

    * ``mesh``: the n x n unit-square QuadMesh (its points start every solve);
    * ``boundary(params)``: the fixed node coordinates (order of
      ``np.flatnonzero(mesh.fixed)``) for ``params = {"theta": theta}``;
    * ``value_and_grad(theta)``: jitted, returns ``((f, (x, min_q)), df/dtheta)``;
    * ``value(theta)``: the objective alone (same compiled function);
    * ``check(x)``: ``None`` if the grid x is acceptable, else the reason.
    """
    mesh = gj.domains.structured("square", (n, n))
    functional = gj.functionals.harmonic()
    fixed = np.flatnonzero(mesh.fixed)
    xb0 = mesh.points[fixed]
    on_top = np.isclose(xb0[:, 1], 1.0)          # the top side, corners included (s = 0 there)
    xb_x = jnp.asarray(xb0[:, 0])
    xb_y = jnp.asarray(xb0[:, 1])
    on_top_j = jnp.asarray(on_top)
    simplex_nodes = jnp.asarray(gj.cells.simplices(mesh).nodes)

    def boundary(params):
        y = xb_y + jnp.where(on_top_j, bernstein(params["theta"], xb_x), 0.0)
        return jnp.stack([xb_x, y], axis=1)

    def objective(theta):
        x = gj.optimal_points(mesh, functional, {"theta": theta}, boundary=boundary, tol=tol)
        q = corner_quality(x, simplex_nodes)
        f = temperature * jax.nn.logsumexp(-q / temperature)
        return f, (x, jnp.min(q))

    value_and_grad = jax.jit(jax.value_and_grad(objective, has_aux=True))
    prob, spec = gj.assemble.build(mesh, functional)
    h = float(prob.h)

    def residual(x):
        """Scale-free residual max |dI/dx| h of the harmonic functional at x (movable rows)."""
        return float(jnp.abs(gj.implicit.residual(jnp.asarray(x), prob, spec)).max()) * h

    def check(x, rtol=1e-8):
        x = np.asarray(x)
        if not np.isfinite(x).all():
            return "non-finite points"
        if not gj.is_unfolded(mesh.with_points(x)):
            return "folded grid"
        r = residual(x)
        if not np.isfinite(r) or r > rtol:
            return f"solve not converged (residual {r:.1e})"
        return None

    def value(theta):
        return float(value_and_grad(jnp.asarray(theta))[0][0])

    return SimpleNamespace(mesh=mesh, boundary=boundary, value_and_grad=value_and_grad,
                           value=value, check=check, residual=residual, on_top=on_top,
                           temperature=temperature, n=n)


def fd_check(problem, theta, eps: float = 1e-5) -> dict:
    """Compare df/dtheta (implicit VJP) with central differences, per component
    and along a random direction.  Returns the gradients and relative errors."""
    theta = jnp.asarray(theta, dtype=jnp.float64)
    _, g = problem.value_and_grad(theta)
    g = np.asarray(g)
    fd = np.empty_like(g)
    for k in range(g.size):
        e = np.zeros_like(g)
        e[k] = eps
        fd[k] = (problem.value(theta + e) - problem.value(theta - e)) / (2 * eps)
    d = np.random.default_rng(0).standard_normal(g.size)
    fd_dir = (problem.value(theta + eps * d) - problem.value(theta - eps * d)) / (2 * eps)
    return {
        "grad": g, "fd": fd,
        "rel_err": float(np.abs(g - fd).max() / np.abs(fd).max()),
        "dir_grad": float(g @ d), "dir_fd": float(fd_dir),
        "dir_rel_err": float(abs(g @ d - fd_dir) / abs(fd_dir)),
    }


def optimise(problem, theta0, steps: int = 20, *, alpha0: float = 1.0, max_step: float = 0.1,
             c1: float = 1e-4, max_halvings: int = 30, verbose: bool = True) -> dict:
    """Projected gradient descent on theta keeping sum(theta) (the area) fixed.

    Each step tries theta - alpha P g with P g = g - mean(g), alpha capped so no
    control point moves by more than ``max_step``, and halves alpha until the
    trial grid is acceptable (``problem.check``) and the Armijo condition
    f_new <= f - c1 alpha |P g|^2 holds.  alpha doubles after an accepted step.
    """
    theta = jnp.asarray(theta0, dtype=jnp.float64)
    (f, (x, qmin)), g = problem.value_and_grad(theta)
    reason = problem.check(x)
    if reason is not None:
        raise RuntimeError(f"the starting shape is not acceptable: {reason}")
    hist = {"f": [float(f)], "min_q": [float(qmin)], "theta": [np.asarray(theta)],
            "points": [np.asarray(x)], "area": [area(theta)], "alpha": [], "halvings": [],
            "rejected": [], "unfolded": [gj.is_unfolded(problem.mesh.with_points(np.asarray(x)))]}
    alpha = alpha0
    for step in range(steps):
        pg = g - jnp.mean(g)
        slope = float(pg @ pg)
        big = float(jnp.abs(pg).max())
        if big == 0.0:
            break
        alpha = min(alpha, max_step / big)
        rejected = []
        for halving in range(max_halvings + 1):
            trial = theta - alpha * pg
            (ft, (xt, qt)), gt = problem.value_and_grad(trial)
            why = problem.check(xt)
            if why is None and not (float(ft) <= float(f) - c1 * alpha * slope):
                why = "no sufficient decrease"
            if why is None:
                break
            rejected.append(why)
            alpha *= 0.5
        else:
            if verbose:
                print(f"step {step + 1}: line search failed ({rejected[-1]}); stopping")
            break
        theta, f, g, x, qmin = trial, ft, gt, xt, qt
        xn = np.asarray(x)
        hist["f"].append(float(f))
        hist["min_q"].append(float(qmin))
        hist["theta"].append(np.asarray(theta))
        hist["points"].append(xn)
        hist["area"].append(area(theta))
        hist["alpha"].append(alpha)
        hist["halvings"].append(len(rejected))
        hist["rejected"].append(rejected)
        hist["unfolded"].append(gj.is_unfolded(problem.mesh.with_points(xn)))
        if verbose:
            print(f"step {step + 1:2d}: f = {float(f):.6f}  min sin(angle) = {float(qmin):.4f}  "
                  f"alpha = {alpha:.3g}  halvings = {len(rejected)}  "
                  f"theta = {np.round(np.asarray(theta), 4).tolist()}")
        alpha *= 2.0
    for k in ("f", "min_q", "area", "alpha", "halvings", "unfolded", "theta"):
        hist[k] = np.asarray(hist[k])
    return hist


def plot(problem, hist, out) -> list:
    """Before/after grids (``gj.plot.compare``) and the objective history, as PNGs in ``out``."""
    import matplotlib
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    mesh = problem.mesh
    before = mesh.with_points(hist["points"][0])
    after = mesh.with_points(hist["points"][-1])
    paths = [gj.plot.compare(before, after, out / "shape_grids.png",
                             titles=(f"start, min sin = {hist['min_q'][0]:.3f}",
                                     f"optimised, min sin = {hist['min_q'][-1]:.3f}"))]
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    ax[0].plot(-hist["f"], "o-", label="soft-min of sin(angle)")
    ax[0].plot(hist["min_q"], "s--", label="min of sin(angle)")
    ax[0].set_xlabel("step")
    ax[0].legend()
    xs = np.linspace(0, 1, 201)
    for k in (0, len(hist["theta"]) - 1):
        ax[1].plot(xs, 1 + np.asarray(bernstein(hist["theta"][k], xs)),
                   label="start" if k == 0 else "optimised")
    ax[1].set_xlabel("x")
    ax[1].set_ylabel("top side y = 1 + s(x)")
    ax[1].legend()
    fig.tight_layout()
    fig.savefig(out / "shape_history.png", dpi=120)
    plt.close(fig)
    paths.append(out / "shape_history.png")
    return paths


def main(n: int = 17, steps: int = 20, out=None, *, theta0=THETA0, temperature: float = 0.05,
         verbose: bool = True) -> dict:
    """Optimise the top side of an n x n grid for ``steps`` steps.

    Returns a dict with the problem, the history (see :func:`optimise`), the
    finite-difference check at the starting shape, the objective before and
    after, and the times (compile, optimisation).  ``out``: a folder for the
    PNGs (none written when None).
    """
    t0 = time.perf_counter()
    problem = make_problem(n, temperature=temperature)
    theta0 = jnp.asarray(theta0, dtype=jnp.float64)
    jax.block_until_ready(problem.value_and_grad(theta0))
    t_compile = time.perf_counter() - t0
    fd = fd_check(problem, theta0)
    if verbose:
        print(f"{n}x{n} grid, compiled in {t_compile:.1f} s")
        print(f"gradient vs central differences: max relative error {fd['rel_err']:.2e} "
              f"(per component), {fd['dir_rel_err']:.2e} (random direction)")
    t1 = time.perf_counter()
    hist = optimise(problem, theta0, steps, verbose=verbose)
    t_opt = time.perf_counter() - t1
    res = {
        "problem": problem, "history": hist, "fd": fd,
        "f_before": float(hist["f"][0]), "f_after": float(hist["f"][-1]),
        "min_q_before": float(hist["min_q"][0]), "min_q_after": float(hist["min_q"][-1]),
        "steps": len(hist["f"]) - 1, "time_compile": t_compile, "time_optimise": t_opt,
    }
    if verbose:
        print(f"objective f = -softmin(sin angle): {res['f_before']:.5f} -> {res['f_after']:.5f} "
              f"in {res['steps']} steps ({t_opt:.1f} s); min sin(angle) "
              f"{res['min_q_before']:.4f} -> {res['min_q_after']:.4f}; area "
              f"{hist['area'][0]:.6f} -> {hist['area'][-1]:.6f}; unfolded at every step: "
              f"{bool(np.all(hist['unfolded']))}")
    if out is not None:
        res["figures"] = plot(problem, hist, out)
        if verbose:
            print("wrote", ", ".join(str(p) for p in res["figures"]))
    return res


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=17, help="nodes per side (default 17)")
    ap.add_argument("--steps", type=int, default=20, help="optimisation steps (default 20)")
    ap.add_argument("--out", default=None, help="folder for the PNGs")
    a = ap.parse_args()
    main(n=a.n, steps=a.steps, out=a.out)
