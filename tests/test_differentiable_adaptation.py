"""Differentiable adaptation (examples/differentiable_adaptation.py) on a 9 x 9 grid.

theta = (c_a, eps, s): adaptation factor, eps of problem (12.1), top side
y = 1 + s sin(pi x).  J(theta) = int u_h, ||u - u_h||_L2 or E1 of the FEM
solution on x*(theta) = optimal_points(mesh, adaptive(u(.; eps), c_a)).
Implicit gradients vs central differences (h = 1e-5) of the same jitted map.

Measured (9 x 9, frozen metric, theta = (0.5, 0.1, 0.1)): int u_h = -0.594652,
d/d(c_a, eps, s) = (0.0487765, 2.96551, -0.288549), relative errors
9e-12, 5e-10, 2e-10; E1 = 0.2112, errors <= 3e-9; at s = 0 the L2 and E1
derivatives in (c_a, eps) to <= 8e-9.  The h = 1e-4 errors are 100x larger
(O(h^2) truncation), so h = 1e-5 is in the truncation regime, far above the
noise floor of the tol = 1e-12 solve.
"""
import importlib.util
import pathlib

import jax.numpy as jnp
import numpy as np
import pytest

import gridjax as gj

EXAMPLE = (pathlib.Path(__file__).resolve().parent.parent / "examples"
           / "differentiable_adaptation.py")
RTOL = 1e-5


def _load():
    spec = importlib.util.spec_from_file_location("differentiable_adaptation", EXAMPLE)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def da():
    return _load()


@pytest.fixture(scope="module")
def frozen(da):
    return da.make_problem(9, metric="frozen", control="analytic")


@pytest.fixture(scope="module")
def int_u(da, frozen):
    return da.fd_check(frozen, da.THETA, "int_u")


def test_int_u_gradient_in_c_a_eps_and_shape(int_u, frozen):
    assert int_u["params"] == ["c_a", "eps", "s"]
    assert np.isclose(int_u["value"], -0.594652, atol=1e-6)
    # all three derivatives are far from zero, so relative errors mean something
    assert np.all(np.abs(int_u["fd"]) > 0.04), int_u["fd"]
    assert np.all(int_u["rel_err"] < RTOL), int_u      # measured <= 5e-10
    # the FD values come from the same compiled map as the gradient
    assert frozen.value_and_grad._cache_size() == 1


def test_e1_gradient_where_the_maximum_is_unique(da, frozen):
    c = da.fd_check(frozen, da.THETA, "E1")
    assert np.isclose(c["value"], 0.211205, atol=1e-5)
    assert np.all(c["rel_err"] < RTOL), c               # measured <= 3e-9


def test_error_gradients_on_the_unit_square(da, frozen):
    """At s = 0 the analytic u solves (12.1): L2 and E1 are true errors; both
    are differentiable in c_a and eps (E1 ties between mirror points about
    y = 1/2, which c_a and eps keep symmetric; s does not)."""
    theta0 = da.THETA[:2] + (0.0,)
    for out, val in (("L2", 0.0569073), ("E1", 0.143257)):
        c = da.fd_check(frozen, theta0, out, params=(0, 1))
        assert np.isclose(c["value"], val, atol=1e-6), (out, c["value"])
        assert np.all(np.abs(c["fd"]) > 0.05)
        assert np.all(c["rel_err"] < RTOL), c           # measured <= 8e-9


def test_adapted_grid_is_unfolded_and_converged(da, frozen, int_u):
    mesh = frozen.mesh
    x = int_u["points"]
    assert np.isfinite(x).all()
    m = mesh.with_points(x)
    assert gj.is_unfolded(m)
    assert gj.min_jacobian(m) > 1e-3                    # measured 3.8e-3 (corner J)
    # the fixed nodes are the mapped boundary, the top row follows s
    fixed = np.flatnonzero(mesh.fixed)
    assert np.allclose(x[fixed], np.asarray(frozen.boundary({"s": da.THETA[2]})), atol=0)
    top = mesh.with_points(x).grid()[:, -1]
    assert np.allclose(top[:, 1], 1 + da.THETA[2] * np.sin(np.pi * top[:, 0]), atol=1e-15)
    # adapted: interior nodes moved towards the layer at x = 0
    start = np.asarray(frozen.start(da.THETA[2]))
    mov = mesh.movable
    assert np.abs(x[mov] - start[mov]).max() > 0.05
    # the first interior column (x = 0.125 at the start) moves into the layer
    col = m.grid()[1, 1:-1, 0]
    assert col.mean() < 0.08, col                       # measured 0.058
    # x* is a stationary point of the frozen-metric functional (G(x*) = 0)
    from gridjax import assemble as asm
    from gridjax.implicit import residual
    f = frozen.functional
    fun = gj.functionals.adaptive(lambda y: f.control(y, da.THETA[1]), c_a=da.THETA[0])
    prob, spec = asm.build(m, fun)
    assert float(jnp.abs(residual(jnp.asarray(x), prob, spec)).max()) * float(prob.h) < 1e-10


def test_inputs_not_mutated(da, frozen):
    mesh = frozen.mesh
    pts, fx, cells = mesh.points.copy(), mesh.fixed.copy(), mesh.cells.copy()
    theta = np.array(da.THETA)
    theta_copy = theta.copy()
    w = jnp.array([1.0, 0.0, 0.0])
    (v, x), g = frozen.value_and_grad(jnp.asarray(theta), w)
    (v2, _), g2 = frozen.value_and_grad(jnp.asarray(theta), w)
    assert np.array_equal(mesh.points, pts) and np.array_equal(mesh.fixed, fx)
    assert np.array_equal(mesh.cells, cells) and np.array_equal(theta, theta_copy)
    assert float(v) == float(v2) and np.array_equal(np.asarray(g), np.asarray(g2))


def test_frozen_scaling_makes_a_kink_at_s0(da, frozen):
    """u = 0 on the whole unit-square boundary; the frozen metric rescales f by
    f_max - f_min over the current nodes (9.5), and the top nodes exceed the
    max (0) only for s > 0: one-sided s-derivatives differ (measured
    -0.4203 / -0.4695).  Without scaling (checked in the example) they agree."""
    left, right = da.one_sided(frozen, da.THETA[:2] + (0.0,), "int_u", 2)
    assert abs(right - left) > 0.05 * abs(left), (left, right)


# -- slower variants --------------------------------------------------------------
@pytest.mark.slow
def test_consistent_metric(da):
    """The true minimiser (CG adjoint): gradients to FD.  Its 9.5 scaling is
    evaluated once on the start grid, whose top nodes -- the deformed boundary
    -- leave u's range [.., 0] only for s > 0: the same kink at s = 0 as the
    frozen metric's (measured -0.4438 / -0.4953).  Without the scaling the
    optimum is smooth there."""
    p = da.make_problem(9, metric="consistent", control="analytic")
    c = da.fd_check(p, da.THETA, "int_u")
    assert np.all(c["rel_err"] < RTOL), c               # measured <= 4e-10
    assert gj.is_unfolded(p.mesh.with_points(c["points"]))
    left, right = da.one_sided(p, da.THETA[:2] + (0.0,), "int_u", 2)
    assert abs(right - left) > 0.05 * abs(left), (left, right)
    q = da.make_problem(9, metric="consistent", control="analytic", scale=False)
    left, right = da.one_sided(q, da.THETA[:2] + (0.0,), "int_u", 2)
    assert abs(right - left) < 1e-3 * abs(left), (left, right)


@pytest.mark.slow
def test_fem_solution_as_control(da):
    """The grid adapts to the FEM solution on itself (f(x, p) = fem.solve(...,
    points=x)): the coupled fixed point, differentiated through both solves."""
    p = da.make_problem(9, metric="frozen", control="fem")
    c = da.fd_check(p, da.THETA, "int_u")
    assert np.all(c["rel_err"] < RTOL), c               # measured <= 5e-10
    assert gj.is_unfolded(p.mesh.with_points(c["points"]))
