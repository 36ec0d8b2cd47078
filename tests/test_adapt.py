"""gj.adapt: the adaptation loop of 5.3.3, the consistent metric, host solutions, 9.5."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gridjax as gj
from gridjax import assemble as asm
from gridjax.errors import GridError, NonFiniteError, ShapeError

DELTA = 0.01

#: dI/dx as one compiled program per (spec, shape); op by op, jax.grad of the
#: energy would compile a few hundred small programs
energy_grad = jax.jit(jax.grad(asm.energy), static_argnums=2)


def front(x):
    """A steep layer across x = 0.5 (jump 1)."""
    return 0.5 * jnp.tanh((x[:, 0] - 0.5) / DELTA)


def circle(x):
    return jnp.tanh((jnp.sqrt((x[:, 0] - 0.3) ** 2 + (x[:, 1] - 0.4) ** 2) - 0.25) / 0.05)


@pytest.fixture(scope="module")
def square13():
    """A small square grid (9 x 9: cheap to compile, enough nodes to adapt)."""
    return gj.domains.structured("square", shape=(9, 9))


def perturbed(mesh, amp=0.25, seed=0):
    rng = np.random.default_rng(seed)
    h = 1.0 / (int(np.sqrt(mesh.n_nodes)) - 1)
    x = np.array(mesh.points)
    x[mesh.movable] += amp * h * rng.uniform(-1, 1, (mesh.movable.sum(), 2))
    return mesh.with_points(x)


# -- the consistent metric: one fixed function of the grid -------------------
def test_consistent_residual_and_blocks_are_autodiff_of_full_energy(square13):
    mesh = perturbed(gj.domains.structured("square", shape=(5, 5)))
    fun = gj.functionals.adaptive(circle, c_a=0.4, metric="consistent")
    prob, spec = asm.build(mesh, fun)
    x = jnp.asarray(mesh.points)
    # jitted: op-by-op autodiff would compile some 300 small programs
    E, R, B = jax.jit(lambda y: asm.energy_residual_blocks(
        y, prob, spec, asm.nodal_metric(y, prob, spec)))(x)
    mov = mesh.movable
    energy = jax.jit(lambda y: asm.energy(y, prob, spec, None))
    g = np.asarray(jax.jit(jax.grad(energy))(x))
    H = np.asarray(jax.jit(jax.hessian(energy))(x))
    idx = np.flatnonzero(mov)
    Hd = H[idx, :, idx, :]
    assert np.allclose(np.asarray(R)[mov], g[mov], rtol=0, atol=1e-12 * np.abs(g).max())
    assert np.allclose(np.asarray(B)[mov], Hd, rtol=0, atol=1e-11 * np.abs(Hd).max())
    # and the energy really moves with f: central differences of E in one coordinate
    n = idx[len(idx) // 2]
    h = 1e-6
    e = np.zeros_like(mesh.points)
    e[n, 0] = h
    fd = (float(energy(x + e)) - float(energy(x - e))) / (2 * h)
    assert fd == pytest.approx(g[n, 0], rel=1e-6)
    # the frozen metric's gradient ignores d gbar / dx: a different vector
    gf = np.asarray(energy_grad(x, *asm.build(mesh, gj.functionals.adaptive(
        circle, c_a=0.4)), None))
    assert np.abs(gf[mov] - g[mov]).max() > 1e-3 * np.abs(g[mov]).max()


def test_consistent_adapt_is_a_stationary_point_and_descends(square13):
    res = gj.adapt(square13, circle, c_a=0.3, metric="consistent", tol=1e-9)
    assert res.converged and gj.is_unfolded(res.mesh)
    prob, spec = asm.build(square13, gj.functionals.adaptive(circle, 0.3, metric="consistent"))
    g = np.asarray(energy_grad(jnp.asarray(res.mesh.points), prob, spec, None))
    g0 = np.asarray(energy_grad(jnp.asarray(square13.points), prob, spec, None))
    mov = square13.movable
    assert np.abs(g[mov]).max() < 1e-6 * np.abs(g0[mov]).max()
    assert np.all(np.diff(res.history["energy"]) <= 1e-12 * np.abs(res.history["energy"][0]))


# -- the book's loop with a host solution ------------------------------------
def test_host_loop_reaches_the_fixed_point_of_the_callable_control(square13):
    """host(mesh) re-evaluated every iteration is the book's 5.3.3 loop: the same
    fixed point as the jitted loop with the callable control."""
    calls = []

    def host(mesh):
        calls.append(mesh.n_nodes)
        return np.asarray(circle(jnp.asarray(mesh.points)))

    a = gj.adapt(square13, circle, c_a=0.3, tol=1e-10)
    b = gj.adapt(square13, host=host, c_a=0.3, tol=1e-10, max_iter=5000)
    assert a.converged and b.converged
    assert b.host_evaluations == len(calls) and b.host_evaluations >= b.iterations
    assert np.abs(a.mesh.points - b.mesh.points).max() < 1e-7
    assert np.allclose(b.control_values, np.asarray(circle(jnp.asarray(b.mesh.points))),
                       atol=1e-6)
    # every host_every=5 iterations: the same fixed point, fewer host solves
    c = gj.adapt(square13, host=host, c_a=0.3, tol=1e-10, host_every=5, max_iter=5000)
    assert c.converged and c.host_evaluations < b.host_evaluations / 3
    assert np.abs(a.mesh.points - c.mesh.points).max() < 1e-7


def test_layer_fraction_grows_like_ca_over_ca_plus_one():
    """9.5: the relative number of nodes in a steep layer is about c_a / (c_a + 1).

    Measured at 33x33 for a tanh front of width 0.01 and jump 1 (f unscaled):
    fractions 0.087, 0.140, 0.240, 0.399 for c_a = 0.1, 0.2, 0.3, 0.5 against
    0.091, 0.167, 0.231, 0.333 (nodes are counted by columns, steps of 1/33).
    With the 9.5 scaling of f (jump = bbox diagonal sqrt 2) the fraction follows
    c_a sqrt2 / (1 + c_a sqrt2) instead: the book's formula is for a unit jump.
    """
    mesh = gj.domains.structured("square", shape=(33, 33))
    cas = (0.1, 0.2, 0.3, 0.5)
    frac = []
    for ca in cas:
        r = gj.adapt(mesh, front, c_a=ca, scale=False, tol=1e-6, max_iter=20_000)
        assert r.converged and gj.is_unfolded(r.mesh)
        frac.append(np.mean(np.abs(r.mesh.points[:, 0] - 0.5) < 3 * DELTA))
    frac = np.array(frac)
    book = np.array(cas) / (np.array(cas) + 1)
    assert np.all(np.diff(frac) > 0)
    assert np.abs(frac - book).max() < 0.07
    r = gj.adapt(mesh, front, c_a=0.2, scale=True, tol=1e-6, max_iter=20_000)
    f_scaled = np.mean(np.abs(r.mesh.points[:, 0] - 0.5) < 3 * DELTA)
    s = 0.2 * np.sqrt(2)
    assert abs(f_scaled - s / (1 + s)) < 0.03


def test_vector_control_has_one_factor_per_component(square13):
    """9.5: gbar = I + sum_i c_i^2 grad f_i grad f_i^T."""
    both = lambda x: jnp.stack([circle(x), front(x)], axis=1)  # noqa: E731
    a = gj.adapt(square13, both, c_a=[0.3, 0.0], scale=False, tol=1e-10)
    b = gj.adapt(square13, circle, c_a=0.3, scale=False, tol=1e-10)
    assert np.abs(a.mesh.points - b.mesh.points).max() < 1e-8
    twice = lambda x: jnp.stack([circle(x), circle(x)], axis=1)  # noqa: E731
    c = gj.adapt(square13, twice, c_a=[0.2, 0.2], scale=False, tol=1e-10)
    d = gj.adapt(square13, circle, c_a=0.2 * np.sqrt(2), scale=False, tol=1e-10)
    assert np.abs(c.mesh.points - d.mesh.points).max() < 1e-8
    assert a.control_values.shape == (square13.n_nodes, 2)


def test_two_metric_functional_with_square_targets_is_half_the_harmonic(square13):
    """9.3/9.5: square targets make the energy density half of (5.19): same grid."""
    a = gj.adapt(square13, circle, c_a=0.3, tol=1e-10)
    b = gj.adapt(square13, circle, c_a=0.3, functional="energy_density", tol=1e-10)
    assert a.converged and b.converged
    assert np.abs(a.mesh.points - b.mesh.points).max() < 1e-8
    assert b.history["energy"][-1] == pytest.approx(0.5 * a.history["energy"][-1], rel=1e-10)


@pytest.mark.parametrize("kind", ["quad", "tri"])
def test_adapt_never_folds_and_never_mutates(kind):
    mesh = gj.domains.structured("horseshoe", shape=(17, 17), spacing="arc")
    if kind == "tri":
        mesh = gj.TriMesh.from_quads(mesh)
    pts = np.array(mesh.points)
    f = lambda x: jnp.tanh(8 * (x[:, 0] + 0.2 * x[:, 1]))  # noqa: E731
    res = gj.adapt(mesh, f, c_a=0.8, tol=1e-7, max_iter=3000)
    assert gj.is_unfolded(res.mesh)
    assert np.all(res.history["min_jacobian"] > 0)
    assert np.array_equal(mesh.points, pts)
    host = lambda m: np.asarray(f(jnp.asarray(m.points)))  # noqa: E731
    res = gj.adapt(mesh, host=host, c_a=0.8, max_iter=40)
    assert gj.is_unfolded(res.mesh) and np.array_equal(mesh.points, pts)


def test_adapt_bad_input(square13):
    with pytest.raises(GridError, match="exactly one"):
        gj.adapt(square13)
    with pytest.raises(GridError, match="exactly one"):
        gj.adapt(square13, circle, host=lambda m: np.zeros(m.n_nodes))
    with pytest.raises(ShapeError, match="host evaluation 0 returned shape"):
        gj.adapt(square13, host=lambda m: np.zeros(3))
    bad = np.zeros(square13.n_nodes)
    bad[17] = np.nan
    with pytest.raises(NonFiniteError, match="host evaluation 0 .* node 17"):
        gj.adapt(square13, host=lambda m: bad)
    with pytest.raises(GridError, match="c_a"):
        gj.adapt(square13, circle, c_a=-1.0)
    with pytest.raises(GridError, match="functional"):
        gj.adapt(square13, circle, functional="laplace")
    with pytest.raises(ShapeError, match="consistent"):
        gj.adapt(square13, np.zeros(square13.n_nodes), metric="consistent")
    with pytest.raises(ShapeError, match="metric"):
        gj.functionals.adaptive(circle, metric="lagged")
    # a control that is not pointwise (e.g. a host solve on the whole grid)
    with pytest.raises(ShapeError, match="pointwise"):
        gj.adapt(square13, lambda x: jnp.zeros(81) + x[:, 0].sum(), metric="consistent")
    with pytest.raises(GridError, match="host_every"):
        gj.adapt(square13, host=lambda m: np.zeros(m.n_nodes), host_every=0)
    with pytest.raises(GridError, match="Mesh"):
        gj.adapt(np.zeros((4, 2)), circle)
