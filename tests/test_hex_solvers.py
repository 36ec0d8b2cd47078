"""Solvers on hexahedral grids (7.2, 9.7, 10.9): untangling every 3D block and
random tangles, the two-metric functional of 10.9 against its continuous
value, adaptation to a planar layer and to a spherical front (where (7.2)
alone stretches the cells along the front and a size term on the control
surface doubles the density, slow).  One small shape (6^3) is shared by
the untangling tests; 17^3 runs are marked slow."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gridjax as gj
from gridjax import assemble
from gridjax.functionals import densities

SMALL = (6, 6, 6)


def tangle(mesh, frac=0.05, cells=1.5, seed=0):
    """Displace ``frac`` of the interior nodes by about ``cells`` cell sizes."""
    rng = np.random.default_rng(seed)
    p = np.array(mesh.points)
    mov = np.flatnonzero(mesh.movable)
    pick = rng.choice(mov, max(1, int(round(frac * mov.size))), replace=False)
    h = 1.0 / (np.asarray(mesh.shape) - 1)
    p[pick] += cells * h * rng.uniform(-1, 1, (pick.size, 3))
    return mesh.with_points(p)


def _untangled(mesh):
    res = gj.untangle(mesh)
    assert gj.is_unfolded(res.mesh), gj.count_folded(res.mesh)
    np.testing.assert_array_equal(res.mesh.points[mesh.fixed], mesh.points[mesh.fixed])
    return res


@pytest.mark.parametrize("name", gj.domains.names(dim=3))
def test_every_block_ends_unfolded(name):
    mesh = gj.domains.structured(name, shape=SMALL)
    if name == "dented_cube":
        assert gj.count_folded(mesh) > 0          # the TFI start folds
    _untangled(mesh)


def test_random_tangles_of_the_cube_end_unfolded():
    mesh = tangle(gj.domains.structured("cube", shape=SMALL), frac=0.2)
    assert gj.count_folded(mesh) > 0
    _untangled(mesh)


@pytest.mark.slow
@pytest.mark.parametrize("name", gj.domains.names(dim=3))
def test_every_block_and_its_tangle_ends_unfolded_at_17(name):
    mesh = gj.domains.structured(name, shape=(17, 17, 17))
    _untangled(mesh)
    if name != "dented_cube":
        t = tangle(mesh)
        assert gj.count_folded(t) > 0
        _untangled(t)


# -- 10.9: the two-metric energy density on the 24 tetrahedra --------------------

def _map(xi):
    x, y, z = xi[..., 0], xi[..., 1], xi[..., 2]
    return jnp.stack([x + 0.1 * jnp.sin(jnp.pi * x) * jnp.sin(jnp.pi * y),
                      y + 0.1 * x * z * (1 - z),
                      z + 0.05 * jnp.sin(2 * jnp.pi * x) * y], -1)


def _control(p):
    return jnp.sin(2 * p[:, 0]) + p[:, 1] * p[:, 2]


C_A = 0.7
RHO = gj.functionals.energy_density(kind="rho", control=_control, c_a=C_A, scale=False,
                                    metric="consistent")


def _continuous(*nq):
    """F_rho of 10.9 for the map x(xi) of the unit cube (G = I, M = d xi) by
    Gauss-Legendre quadrature: the integrand by jacfwd of the map and of f.
    One value per rule of ``nq`` points a direction (default 16); the rules'
    points go through one evaluation (one set of eager compiles)."""
    nq = nq or (16,)
    X, W, part = [], [], []
    for k, n in enumerate(nq):
        t, w = np.polynomial.legendre.leggauss(n)
        t, w = (t + 1) / 2, w / 2
        X.append(np.stack(np.meshgrid(t, t, t, indexing="ij"), -1).reshape(-1, 3))
        W.append((w[:, None, None] * w[None, :, None] * w[None, None, :]).ravel())
        part += [k] * n ** 3
    X = jnp.asarray(np.concatenate(X))
    J = jax.vmap(jax.jacfwd(_map))(X)
    grad = jax.vmap(jax.grad(lambda q: _control(q[None])[0]))(_map(X))
    gbar = jnp.eye(3) + C_A ** 2 * grad[:, :, None] * grad[:, None, :]
    val = jax.vmap(lambda J, g: densities.energy_rho(J, g, jnp.linalg.det(J)))(J, gbar)
    wv = np.concatenate(W) * np.asarray(val)
    out = [float(np.sum(wv[np.asarray(part) == k])) for k in range(len(nq))]
    return out[0] if len(nq) == 1 else out


def _discrete(n):
    t = np.linspace(0, 1, n)
    grid = np.asarray(_map(jnp.asarray(np.stack(np.meshgrid(t, t, t, indexing="ij"), -1))))
    mesh = gj.HexMesh.structured(grid, fixed=np.zeros(n ** 3, bool))   # every tet active
    prob, spec = assemble.build(mesh, RHO)
    # I^h = sum_cells h^3 sum_24 rho / 24: the weight 1/24 times the cell's volume in xi
    energy = jax.jit(lambda x: assemble.energy(x, prob, spec))
    return float(energy(jnp.asarray(mesh.points))) / (n - 1) ** 3


def test_rho_is_power_of_e_plus_and_one_on_target():
    rng = np.random.default_rng(1)
    J = jnp.asarray(rng.standard_normal((3, 3)) + 3 * np.eye(3))
    g = jnp.eye(3) + 0.3 * jnp.outer(jnp.arange(3.0), jnp.arange(3.0))
    e = densities.energy_density(J, g, jnp.linalg.det(J))
    assert float(densities.energy_rho(J, g, jnp.linalg.det(J))) == pytest.approx(
        float(e) ** 1.5, rel=1e-13)
    Q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    Q = jnp.asarray(Q * np.sign(np.linalg.det(Q)) * 2.5)           # a scaled rotation
    for f in (densities.energy_rho, densities.energy_density, densities.energy_minus):
        assert float(f(Q, None, jnp.linalg.det(Q))) == pytest.approx(1.0, rel=1e-13)
    # 9.7: k^2 = 9 e+ e- for the condition number k of J
    k2 = float(jnp.sum(J * J) * jnp.sum(jnp.linalg.inv(J) ** 2))
    ep = float(densities.energy_density(J, None, jnp.linalg.det(J)))
    em = float(densities.energy_minus(J, None, jnp.linalg.det(J)))
    assert k2 == pytest.approx(9 * ep * em, rel=1e-13)


def test_rho_discrete_converges_to_continuous_at_second_order():
    exact, finer = _continuous(16, 24)
    assert exact == pytest.approx(finer, rel=1e-11)
    err = [abs(_discrete(n) - exact) for n in (5, 9)]
    order = np.log2(err[0] / err[1])
    assert 1.8 < order < 2.2, (err, order)      # measured 1.91 (5 -> 9), 1.98, 1.99


@pytest.mark.slow
def test_rho_converges_at_second_order_to_33():
    exact = _continuous()
    err = [abs(_discrete(n) - exact) for n in (9, 17, 33)]
    orders = np.log2(np.array(err[:-1]) / np.array(err[1:]))
    assert (orders > 1.95).all(), orders


# -- adaptation (7.2) ------------------------------------------------------------

def _layer(x):
    """A steep planar layer across x = 1/2 (jump 1, width 0.05)."""
    return 0.5 * jnp.tanh((x[:, 0] - 0.5) / 0.05)


@pytest.mark.parametrize("n,ratio", [(7, 0.85), pytest.param(9, 0.6, marks=pytest.mark.slow)])
def test_planar_layer_clusters_nodes_like_the_2d_grid(n, ratio):
    """The 3D adaptive functional (7.2) on a layer that depends on x only: the
    nodes cluster at the layer (spacing there 0.80 of the uniform one at 7^3,
    0.57 at 9^3, measured) as on the 2D grid of the same layer (within 0.03),
    unfolded."""
    r3 = gj.adapt(gj.domains.structured("cube", shape=(n, n, n)), _layer, c_a=0.3,
                  scale=False)
    r2 = gj.adapt(gj.domains.structured("square", shape=(n, n)), _layer, c_a=0.3,
                  scale=False)
    assert r3.converged and gj.is_unfolded(r3.mesh)
    x3 = r3.mesh.grid()[:, n // 2, n // 2, 0]
    x2 = r2.mesh.grid()[:, n // 2, 0]
    gap = x3[n // 2 + 1] - x3[n // 2 - 1]
    assert gap / 2 < ratio / (n - 1)
    np.testing.assert_allclose(x3, x2, atol=0.03)


# -- a spherical front -----------------------------------------------------------

SPHERE_C, SPHERE_R, SPHERE_D = np.array([0.5, 0.5, 0.5]), 0.3, 0.1


def _sphere_front(x):
    """tanh((|x - c| - R) / delta); the 1e-12 keeps its derivative finite at c."""
    r = jnp.sqrt(jnp.sum((x - SPHERE_C) ** 2, axis=-1) + 1e-12)
    return jnp.tanh((r - SPHERE_R) / SPHERE_D)


def _shape_size_on_surface(J, gbar, detJ, p):
    """e^+ (9.7) of the cell on the control surface plus w times a size term
    that wants its surface volume v = det J sqrt(det gbar) equal to T: the
    surface volume equidistributed, so the physical volume is T / sqrt(det
    gbar) -- small where |grad f| is large, in every direction."""
    v = detJ * jnp.sqrt(jnp.linalg.det(gbar))
    shape = jnp.trace(J.T @ gbar @ J) / (3.0 * v ** (2.0 / 3.0))
    return shape + p["w"] * 0.5 * (v / p["T"] + p["T"] / v)


def _front_volumes(mesh):
    """(cell volumes, distance of the cell centres from the front): the volume
    as the mean of the 24 tetrahedra's (7.5) six-fold volumes."""
    from gridjax.hexahedra import signed_volumes
    cen = np.asarray(mesh.points)[np.asarray(mesh.cells)].mean(1)
    vol = signed_volumes(mesh.points, mesh.cells).mean(1)
    return vol, np.abs(np.linalg.norm(cen - SPHERE_C, axis=-1) - SPHERE_R)


@pytest.mark.slow   # 9^3: ~1800 block-Jacobi iterations, ~150 s on 2 cores
def test_spherical_front_doubles_the_node_density_with_a_size_term():
    """Adaptation to the spherical front tanh((|x - c| - R)/delta), R = 0.3,
    delta = 0.1, at 9^3.  The book's adaptive harmonic functional (7.2)
    clusters the nodes along the normal of a front but stretches the cells
    along it (in the surface metric the tangential weight is sqrt(1 + |grad
    f|^2)): at a sphere the cells within delta of the front come out larger
    than the uniform ones (measured 0.4-0.6 of the uniform density, frozen or
    consistent metric) -- asserted.  Equidistributing the cells' volume on the
    control surface (a size term, through the public density protocol) gives
    the density there x2 or more (measured 2.2 within delta, 2.4 within
    delta/2), unfolded, converged."""
    m = gj.domains.structured("cube", shape=(9, 9, 9))
    v0, _ = _front_volumes(m)
    book = gj.adapt(m, _sphere_front, c_a=0.5, scale=False)
    v, dist = _front_volumes(book.mesh)
    assert book.converged and v0.mean() / v[dist < SPHERE_D].mean() < 1.0
    # T: 1.5 h^3, the uniform corner tetrahedra's det J times 1.5 -- about the
    # mean surface volume (the graph of f is larger than the cube)
    T = 1.5 / (9 - 1) ** 3
    fn = gj.functionals.custom(_shape_size_on_surface, params={"w": 10.0, "T": T})
    res = gj.adapt(m, _sphere_front, c_a=1.0, functional=fn, scale=False, max_iter=20000)
    assert res.converged and gj.is_unfolded(res.mesh)
    v, dist = _front_volumes(res.mesh)
    assert v0.mean() / v[dist < SPHERE_D].mean() >= 2.0
    assert v0.mean() / v[dist < SPHERE_D / 2].mean() >= 2.0
