"""Differentiable adaptation: gradients of a host-solution functional through the
adapted grid, by implicit differentiation (:func:`gridjax.optimal_points`).

Parameters theta = (c_a, eps, s):

* ``c_a`` -- the adaptation factor of the adaptive-harmonic functional (5.19);
* ``eps`` -- the diffusion coefficient of test problem (12.1),
  eps (u_xx + u_yy) + u_x = pi sin(pi y), u = 0 on the boundary;
* ``s``   -- a boundary shape: the domain is the unit square with its top side
  replaced by y = 1 + s sin(pi x).  The mesh is the square grid mapped by
  (x, y) -> (x, y (1 + s sin(pi x))); its fixed nodes are
  ``boundary(params)`` (only the top row moves with s), and the mapped grid
  is the (traced, non-differentiated) start of the solve.

The map is

    theta -> x*(theta) = optimal_points(mesh, adaptive(f, c_a), params)
          -> u_h = fem.solve(mesh, r=eps, p=y, f=-pi sin(pi y), points=x*)
          -> J = (int u_h dOmega, ||u - u_h||_L2, E1)

with the control f(x; eps) = u(x; eps), the analytic solution (12.2) of (12.1)
(``control="analytic"``), or the FEM solution u_h(x; eps) on the grid itself
(``control="fem"``: f(x, p) = fem.solve(mesh, r=p, ..., points=x), the fully
coupled r-refinement fixed point of 5.3.3, differentiated through the sparse
solve too).  ``metric="frozen"`` is the book's fixed point (the metric frozen
at the nodes during a step, 5.3.3; non-symmetric dG/dx, GMRES adjoint);
``metric="consistent"`` is the true minimiser of one fixed function of the
grid (symmetric Hessian, CG adjoint).

Which outputs are differentiable where:

* int u_h (vertex rule: sum_cells sum_k J_k u_k / 4, the quadrature of the
  FEM's load) and the L2 error (3x3 Gauss, :func:`fem.integral_errors`)
  are smooth;
* E1 (chapter 12) is a maximum over sample points: differentiable only where
  the maximiser is unique.  At s = 0 the grid is symmetric about y = 1/2 and
  the maximum is attained twice, so E1 is differentiable in the
  symmetry-preserving directions (c_a, eps) but not in s.  The analytic u
  solves (12.1) on the unit square only, so L2 and E1 are errors at s = 0 only;
* with the frozen metric the 9.5 scaling (f_max - f_min over the current
  nodes) is recomputed every step.  u = 0 on the whole boundary of the unit
  square, and for s > 0 the top nodes rise above that maximum (0), for s < 0
  they do not (with the FEM control: for s > 0 the domain reaches y > 1, where
  the source changes sign and u_h > 0 near the top): x*(s) has a kink at
  s = 0 (one-sided derivatives differ, ``--kink`` prints them; with
  ``scale=False`` they agree).  The consistent metric evaluates the scaling once on
  the reference square, so it is smooth there.  The default point s = 0.1 is
  away from both.

Finite differences are central differences of the *same* jitted map (the value
output of the jitted value-and-gradient), step h = 1e-5 for every parameter
(theta ~ 0.1-0.5): measured, the FD-vs-gradient difference falls 100x from
h = 1e-4 to 1e-5 (truncation error O(h^2) dominates, ~1e-7 relative at 1e-4),
while the round-off of a solve converged to tol = 1e-12 (Newton: the error is
far below tol) over 2h stays ~1e-10.

Run ``python examples/differentiable_adaptation.py`` (17 x 17: analytic control
with both metrics, FEM control with the frozen one; the consistent metric needs
a pointwise analytic control) or ``--quick`` (9 x 9, frozen, analytic control).
"""
from __future__ import annotations

import argparse
import time
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np

import gridjax as gj
from gridjax import fem

#: default point (c_a, eps, s)
THETA = (0.5, 0.1, 0.1)
NAMES = ("c_a", "eps", "s")
OUTPUTS = ("int_u", "L2", "E1")
FD_STEP = 1e-5


def make_problem(n: int = 9, metric: str = "frozen", control: str = "analytic",
                 scheme: str = "standard", scale: bool = True, tol: float = 1e-12,
                 samples: int = 4):
    """The mesh, the parametric boundary and the jitted maps for an n x n grid.

    Returns a namespace with ``mesh``, ``boundary(params)``, ``start(s)``,
    ``outputs(theta) -> (J (3,), x*)`` (not jitted), ``forward`` (jitted
    outputs), ``value_and_grad(theta, w) -> ((w . J, x*), d(w . J)/dtheta)``
    (jitted once: w selects or weights the outputs).
    """
    mesh = gj.domains.structured("square", (n, n))
    fixed = np.flatnonzero(mesh.fixed)
    P0 = jnp.asarray(mesh.points)
    cells = jnp.asarray(mesh.cells)

    def start(s):
        x, y = P0[:, 0], P0[:, 1]
        return jnp.stack([x, y * (1.0 + s * jnp.sin(jnp.pi * x))], axis=1)

    def boundary(params):
        return start(params["s"])[fixed]

    def host(x, eps):
        pr = fem.problem_12(eps)
        return fem.solve(mesh, r=eps, p=pr.p, f=pr.f, scheme=scheme, points=x)

    if control == "analytic":
        def f(x, eps):
            return fem.problem_12(eps).u(x[:, 0], x[:, 1])
    elif control == "fem":
        f = host
    else:
        raise ValueError(f"control must be 'analytic' or 'fem', got {control!r}")
    functional = gj.functionals.adaptive(f, c_a=THETA[0], scale=scale, metric=metric)

    def grid(theta):
        c_a, eps, s = theta[0], theta[1], theta[2]
        return gj.optimal_points(mesh, functional, {"c_a": c_a, "control": eps, "s": s},
                                 boundary=boundary, start=start(s), tol=tol)

    def outputs(theta):
        x = grid(theta)
        eps = theta[1]
        pr = fem.problem_12(eps)
        u = host(x, eps)
        X = x[cells]
        e1 = jnp.roll(X, -1, axis=1) - X
        e2 = jnp.roll(X, 1, axis=1) - X
        Jk = e1[..., 0] * e2[..., 1] - e1[..., 1] * e2[..., 0]     # corner Jacobians (3.9)
        int_u = jnp.sum(Jk * u[cells]) / 4.0
        l2 = fem.integral_errors(mesh, u, pr.u, pr.grad, order=3, points=x)["L2"]
        e1_ = fem.chapter12_errors(mesh, u, pr.u, samples=samples, points=x)["E1"]
        return jnp.stack([int_u, l2, e1_]), x

    def scalar(theta, w):
        J, x = outputs(theta)
        return J @ w, x

    value_and_grad = jax.jit(jax.value_and_grad(scalar, has_aux=True))
    return SimpleNamespace(mesh=mesh, boundary=boundary, start=start, outputs=outputs,
                           forward=jax.jit(outputs), value_and_grad=value_and_grad,
                           functional=functional, n=n, metric=metric, control=control,
                           scheme=scheme)


def unit(k, size=3):
    return jnp.zeros(size).at[k].set(1.0)


def fd_check(problem, theta, output: str, h: float = FD_STEP, params=(0, 1, 2)) -> dict:
    """d output / d theta_k by the implicit gradient and by central differences
    of the same jitted map, for the parameter indices ``params``."""
    theta = jnp.asarray(theta, dtype=jnp.float64)
    w = unit(OUTPUTS.index(output))
    (val, x), g = problem.value_and_grad(theta, w)
    value = lambda t: float(problem.value_and_grad(t, w)[0][0])  # noqa: E731
    g = np.asarray(g)[list(params)]
    fd = np.array([(value(theta + h * unit(k)) - value(theta - h * unit(k))) / (2 * h)
                   for k in params])
    return {"output": output, "value": float(val), "params": [NAMES[k] for k in params],
            "grad": g, "fd": fd, "rel_err": np.abs(g - fd) / np.abs(fd), "h": h,
            "points": np.asarray(x)}


def one_sided(problem, theta, output: str, k: int, h: float = 1e-5) -> tuple:
    """(left, right) one-sided differences of ``output`` in theta_k."""
    theta = jnp.asarray(theta, dtype=jnp.float64)
    w = unit(OUTPUTS.index(output))
    value = lambda t: float(problem.value_and_grad(t, w)[0][0])  # noqa: E731
    v0 = value(theta)
    return ((v0 - value(theta - h * unit(k))) / h, (value(theta + h * unit(k)) - v0) / h)


def timings(problem, theta, repeat: int = 5) -> dict:
    """Wall times: first call (compile + run) and best of ``repeat`` steady calls,
    of the jitted forward map and of the jitted value-and-gradient."""
    theta = jnp.asarray(theta, dtype=jnp.float64)
    w = jnp.ones(3)
    out = {}
    for name, fn in (("forward", lambda: problem.forward(theta)[0]),
                     ("gradient", lambda: problem.value_and_grad(theta, w)[1])):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        first = time.perf_counter() - t0
        best = np.inf
        for _ in range(repeat):
            t0 = time.perf_counter()
            jax.block_until_ready(fn())
            best = min(best, time.perf_counter() - t0)
        out[name] = (first, best)
    return out


def report(problem, theta=THETA, verbose=True, kink=False) -> dict:
    theta = tuple(float(t) for t in theta)
    t = timings(problem, theta)
    checks = [fd_check(problem, theta, "int_u")]
    checks.append(fd_check(problem, theta, "E1"))
    theta0 = theta[:2] + (0.0,)
    checks.append(fd_check(problem, theta0, "L2", params=(0, 1)))
    checks.append(fd_check(problem, theta0, "E1", params=(0, 1)))
    x = checks[0]["points"]
    m = problem.mesh.with_points(x)
    res = {"timings": t, "checks": checks, "unfolded": gj.is_unfolded(m),
           "min_jacobian": float(gj.min_jacobian(m))}
    if kink:
        res["kink"] = one_sided(problem, theta0, "int_u", 2)
    if verbose:
        print(f"\n== {problem.n}x{problem.n}, metric={problem.metric}, "
              f"control={problem.control}, scheme={problem.scheme}")
        print(f"   adapted grid at theta={theta}: unfolded={res['unfolded']}, "
              f"min corner J={res['min_jacobian']:.3g}")
        for name, (first, best) in t.items():
            print(f"   {name:9s} first call {first:7.2f} s (compile), then {1e3 * best:8.1f} ms")
        for c in checks:
            th = theta if len(c["params"]) == 3 else theta0
            print(f"   d {c['output']} / d theta at theta={th}  ({c['output']} = "
                  f"{c['value']:.6g}; FD step {c['h']:g})")
            for p, g, fd, e in zip(c["params"], c["grad"], c["fd"], c["rel_err"]):
                print(f"     {p:4s} implicit {g: .10e}   FD {fd: .10e}   rel err {e:.1e}")
        if kink:
            lft, rgt = res["kink"]
            print(f"   d int_u / ds at s=0, one-sided: left {lft:.6g}, right {rgt:.6g}")
    return res


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true",
                    help="9x9, frozen metric, analytic control only")
    ap.add_argument("--n", type=int, default=None, help="grid size n x n (default 17)")
    ap.add_argument("--metric", choices=("frozen", "consistent", "both"), default=None)
    ap.add_argument("--control", choices=("analytic", "fem", "both"), default=None)
    ap.add_argument("--scheme", choices=fem.SCHEMES, default="standard")
    ap.add_argument("--kink", action="store_true",
                    help="print the one-sided s-derivatives at s = 0")
    a = ap.parse_args(argv)
    n = a.n or (9 if a.quick else 17)
    metrics = [a.metric or ("frozen" if a.quick else "both")]
    metrics = ["frozen", "consistent"] if metrics == ["both"] else metrics
    controls = [a.control or ("analytic" if a.quick else "both")]
    controls = ["analytic", "fem"] if controls == ["both"] else controls
    print(f"jax {jax.__version__} on {jax.devices()[0].platform}; theta = (c_a, eps, s) "
          f"= {THETA}")
    out = []
    for control in controls:
        for metric in metrics:
            if control == "fem" and metric == "consistent":
                print("\n== control=fem, metric=consistent: skipped (the consistent metric "
                      "differentiates an analytic, pointwise control at the moving node)")
                continue
            p = make_problem(n, metric=metric, control=control, scheme=a.scheme)
            out.append(report(p, kink=a.kink))
    if out:
        worst = max(float(np.max(c["rel_err"])) for r in out for c in r["checks"])
        print(f"\nlargest relative error, implicit vs central FD: {worst:.1e}")
    return out


if __name__ == "__main__":
    main()
