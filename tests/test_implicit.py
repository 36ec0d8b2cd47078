"""Gradients through the optimised grid vs central finite differences."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gridjax as gj
from gridjax.implicit import optimal_points


def _fd_check(mesh, functional, params, direction, boundary=None, eps=1e-5, rtol=1e-6):
    w = jnp.asarray(np.random.default_rng(0).standard_normal((mesh.n_nodes, 2)))

    @jax.jit
    def loss(p):
        x = optimal_points(mesh, functional, p, boundary=boundary)
        return jnp.sum(w * x) + jnp.sum(x ** 2)

    g = jax.jit(jax.grad(loss))(params)
    dot = lambda a, b: sum(jnp.sum(u * v) for u, v in  # noqa: E731
                           zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)))
    shift = lambda s: jax.tree_util.tree_map(lambda a, b: a + s * b, params, direction)  # noqa: E731
    fd = (loss(shift(eps)) - loss(shift(-eps))) / (2 * eps)
    an = dot(g, direction)
    assert abs(float(fd - an)) <= rtol * abs(float(fd)), (float(fd), float(an))


@pytest.fixture(scope="module")
def annulus():
    return gj.domains.structured("quarter_annulus", (21, 21))


def test_boundary_nodes(annulus):
    fx = np.flatnonzero(annulus.fixed)
    xb = jnp.asarray(annulus.points[fx])
    rng = np.random.default_rng(1)
    # tangential-ish smooth perturbation: scale the boundary about the origin
    _fd_check(annulus, gj.functionals.harmonic(), {"boundary": xb},
              {"boundary": xb * (0.01 + 0.001 * rng.standard_normal(xb.shape))})


@pytest.mark.slow   # the older side entrance; the boundary gradient through gj.optimize
def test_parametric_boundary(annulus):   # is test_differentiable_core's, by default
    """theta = (outer radius, inner radius) of the quarter annulus."""
    fx = np.flatnonzero(annulus.fixed)
    xb = annulus.points[fx]
    r = np.linalg.norm(xb, axis=1)
    ang = jnp.asarray(np.arctan2(xb[:, 1], xb[:, 0]))
    s = jnp.asarray((r - 1.0))          # 0 on the inner arc, 1 on the outer

    def boundary(p):
        rad = p["r_in"] + s * (p["r_out"] - p["r_in"])
        return jnp.stack([rad * jnp.cos(ang), rad * jnp.sin(ang)], 1)

    params = {"r_in": jnp.array(1.0), "r_out": jnp.array(2.0)}
    _fd_check(annulus, gj.functionals.harmonic(), params,
              {"r_in": jnp.array(0.3), "r_out": jnp.array(-1.0)}, boundary=boundary)


@pytest.mark.slow   # the older side entrance; d/d c_a and d/d control_params through
def test_c_a_and_control_parameters(annulus):  # gj.adapt: the README block, test_differentiable_core
    f = lambda x, p: jnp.tanh(p[0] * (jnp.linalg.norm(x, axis=1) - p[1]))  # noqa: E731
    fn = gj.functionals.adaptive(f, c_a=0.3)
    params = {"control": jnp.array([4.0, 1.5]), "c_a": jnp.array(0.3)}
    _fd_check(annulus, fn, params, {"control": jnp.array([1.0, 0.2]), "c_a": jnp.array(0.5)})


def test_target_shapes():
    m = gj.domains.structured("square", (21, 21))
    S = 4 * m.n_cells
    # target: rectangles of aspect ratio a (per corner, edges e1 = (a, 0), e2 = (0, 1))
    a = 1.3
    C = jnp.broadcast_to(jnp.array([[a, 0.0], [0.0, 1.0]]), (S, 2, 2))
    # corners alternate edge directions, so rotate the target with the corner index
    k = np.tile(np.arange(4), m.n_cells)
    C = jnp.where((k % 2 == 1)[:, None, None], jnp.array([[1.0, 0.0], [0.0, a]]), C)
    rng = np.random.default_rng(2)
    dC = jnp.asarray(rng.standard_normal((S, 2, 2))) * 0.05
    _fd_check(m, gj.functionals.energy_density(), {"target": C}, {"target": dC}, eps=1e-4)


def test_optimal_points_is_the_optimum(annulus):
    x = optimal_points(annulus, gj.functionals.harmonic(), {})
    ref = gj.optimize(annulus, tol=1e-10, solver="newton").mesh.points
    assert np.abs(np.asarray(x) - ref).max() < 1e-8
    assert gj.is_unfolded(annulus.with_points(np.asarray(x)))


def test_folded_start_gives_nan_and_start_is_used(annulus):
    fx = np.flatnonzero(annulus.fixed)
    xb = jnp.asarray(annulus.points[fx])
    # shrink the outer boundary onto the inner rows: the start folds
    r = jnp.linalg.norm(xb, axis=1, keepdims=True)
    bad = jnp.where(r > 1.5, xb * 0.55, xb)
    x = optimal_points(annulus, gj.functionals.harmonic(), {"boundary": bad})
    assert np.isnan(np.asarray(x)).all()
    good = optimal_points(annulus, gj.functionals.harmonic(), {})
    again = optimal_points(annulus, gj.functionals.harmonic(), {}, start=good)
    assert np.abs(np.asarray(again) - np.asarray(good)).max() < 1e-10


def test_unknown_keys_and_a_wrong_boundary_shape_are_named(annulus):
    fn = gj.functionals.harmonic()
    with pytest.raises(gj.GridError, match="unknown parameter 'c_aa'"):
        optimal_points(annulus, fn, {"c_aa": 0.3})
    with pytest.raises(gj.GridError, match=r"shape \(\d+, 2\)"):
        optimal_points(annulus, fn, {"boundary": np.zeros((3, 2))})
