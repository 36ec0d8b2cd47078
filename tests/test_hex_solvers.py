"""Solvers on hexahedral grids (7.2, 9.7, 10.9): untangling every 3D block and
random tangles, the two-metric functional of 10.9 against its continuous
value, adaptation to a planar layer and to a spherical front (where (7.2)
alone stretches the cells along the front and a size term on the control
surface doubles the density, slow).  One small shape (6^3) is shared by
the untangling tests; 17^3 runs are marked slow."""
import json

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
def test_every_block_and_its_tangle_ends_unfolded(name):
    """The TFI start and its random tangle (5 % of the interior nodes displaced by
    about 1.5 cells), at 6^3; 17^3 below (slow)."""
    mesh = gj.domains.structured(name, shape=SMALL)
    if name == "dented_cube":
        assert gj.count_folded(mesh) > 0          # the TFI start folds
    _untangled(mesh)
    t = tangle(mesh)
    assert gj.count_folded(t) > gj.count_folded(mesh)
    _untangled(t)


def test_random_tangles_of_the_cube_end_unfolded():
    mesh = tangle(gj.domains.structured("cube", shape=SMALL), frac=0.2)
    assert gj.count_folded(mesh) > 0
    _untangled(mesh)


def test_garanzha_kaporin_stage_alone_untangles_in_3d():
    """The chi fallback of untangling (Garanzha-Kaporin, after the book's rule
    of 4.5 stalls) on hexahedra: alone, on a random tangle of the twisted cube."""
    mesh = tangle(gj.domains.structured("twisted_cube", shape=SMALL), frac=0.2)
    assert gj.count_folded(mesh) > 0
    res = gj.untangle(mesh, method="gk", optimize=False)
    assert res.converged and gj.is_unfolded(res.mesh)
    assert set(np.unique(res.history["stage"])) == {1}
    np.testing.assert_array_equal(res.mesh.points[mesh.fixed], mesh.points[mesh.fixed])


def _run_main(capsys, *args):
    from gridjax.cli import main
    rc = main([str(a) for a in args])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


# the CLI on 3D blocks, at the shape above: the same untangle programs
def test_cli_demo_on_the_block_whose_tfi_folds(tmp_path, capsys):
    rc, out, err = _run_main(capsys, "demo", "--domain", "dented_cube", "--shape",
                             *SMALL, "--out", tmp_path, "--quiet")
    assert rc == 0, err
    summary = json.loads((tmp_path / "summary.json").read_text())
    start = gj.domains.structured("dented_cube", shape=SMALL)
    assert summary["folded_before"] == gj.count_folded(start) > 0
    assert summary["folded_after"] == 0 and summary["converged"]
    assert "tetrahedra (7.5)" in out and "folded cells: " in out
    res = gj.io.read(tmp_path / "dented_cube.vtu")
    assert isinstance(res, gj.HexMesh) and res.shape == SMALL and gj.is_unfolded(res)
    assert summary["min_jacobian_after"] == pytest.approx(gj.min_jacobian(res), rel=1e-12)
    np.testing.assert_array_equal(res.points[start.fixed], start.points[start.fixed])
    for png in ("dented_cube.png", "dented_cube_history.png"):
        assert (tmp_path / png).stat().st_size > 0


def test_cli_untangles_a_tangled_hex_file(tmp_path, capsys):
    mesh = tangle(gj.domains.structured("cube", shape=SMALL))
    src, out = tmp_path / "tangled.vtu", tmp_path / "untangled.msh"
    gj.io.write(src, mesh)
    rc, _, err = _run_main(capsys, "smooth", src, tmp_path / "o.vtu")
    assert rc == 2 and "gridjax untangle" in err          # the barrier solver refuses it
    rc, stdout, err = _run_main(capsys, "untangle", src, out, "--quiet")
    assert rc == 0, err
    assert f"folded cells {gj.folded_cells(mesh).size} -> 0" in stdout
    res = gj.io.read(out)
    assert isinstance(res, gj.HexMesh) and res.shape == SMALL and gj.is_unfolded(res)
    np.testing.assert_array_equal(res.points[mesh.fixed], mesh.points[mesh.fixed])


@pytest.mark.slow
@pytest.mark.parametrize("name", gj.domains.names(dim=3))
def test_every_block_and_its_tangle_ends_unfolded_at_17(name):
    mesh = gj.domains.structured(name, shape=(17, 17, 17))
    _untangled(mesh)
    t = tangle(mesh)
    assert gj.count_folded(t) > gj.count_folded(mesh)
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


@pytest.mark.parametrize("d", [2, 3])
def test_shape_size_density_is_e_plus_and_a_size_term_of_the_surface_volume(d):
    """densities.shape_size = e^+ (9.7; 9.3 in 2D) + w (v/T + T/v)/2 with
    v = det J sqrt(det gbar), computed here independently with numpy; its
    minimum 1 + w is a scaled rotation whose surface volume is T, and the
    size term alone (w large) is minimal at v = T whatever the shape."""
    rng = np.random.default_rng(d)
    J = rng.standard_normal((d, d)) + 3 * np.eye(d)
    grad = rng.standard_normal(d)
    gbar = np.eye(d) + 0.7 ** 2 * np.outer(grad, grad)            # 5.13 with c = 0.7
    v = np.linalg.det(J) * np.sqrt(np.linalg.det(gbar))
    e_plus = np.trace(J.T @ gbar @ J) / (d * v ** (2 / d))
    p = {"w": 3.0, "T": 0.8}
    got = float(densities.shape_size(jnp.asarray(J), jnp.asarray(gbar), np.linalg.det(J), p))
    assert got == pytest.approx(e_plus + 3.0 * 0.5 * (v / 0.8 + 0.8 / v), rel=1e-13)
    assert float(densities.energy_density(jnp.asarray(J), jnp.asarray(gbar),
                                          np.linalg.det(J))) == pytest.approx(e_plus, rel=1e-13)
    Q, _ = np.linalg.qr(rng.standard_normal((d, d)))
    Q[:, 0] *= np.sign(np.linalg.det(Q))                           # a rotation
    Q = Q * 0.8 ** (1 / d)                                         # det Q = T
    assert float(densities.shape_size(jnp.asarray(Q), None, np.linalg.det(Q), p)) == \
        pytest.approx(4.0, rel=1e-13)
    size = lambda s: float(densities.shape_size(jnp.asarray(s * J), None,  # noqa: E731
                                                s ** d * np.linalg.det(J), {"w": 1e6, "T": 0.8}))
    s_best = (0.8 / np.linalg.det(J)) ** (1 / d)
    assert size(s_best) < min(size(0.99 * s_best), size(1.01 * s_best))
    with pytest.raises(gj.GridError, match="volume"):
        gj.functionals.shape_size(_sphere_front, volume=0.0)
    with pytest.raises(gj.GridError, match="w must"):
        gj.functionals.shape_size(_sphere_front, volume=1.0, w=-1.0)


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


def _front_volumes(mesh):
    """(cell volumes, distance of the cell centres from the front): the volume
    as the mean of the 24 tetrahedra's (7.5) six-fold volumes."""
    from gridjax.hexahedra import signed_volumes
    cen = np.asarray(mesh.points)[np.asarray(mesh.cells)].mean(1)
    vol = signed_volumes(mesh.points, mesh.cells).mean(1)
    return vol, np.abs(np.linalg.norm(cen - SPHERE_C, axis=-1) - SPHERE_R)


def _circle_front(x):
    r = jnp.sqrt(jnp.sum((x - SPHERE_C[:2]) ** 2, axis=-1) + 1e-12)
    return jnp.tanh((r - SPHERE_R) / SPHERE_D)


def test_circular_front_doubles_the_cell_density_with_shape_size():
    """The 2D case of the spherical front below, at 17^2:
    gj.functionals.shape_size (e^+ plus a size term on the graph of f, volume
    1.5 h^2, w = 10) makes the quads within delta of the circle
    tanh((|x - c| - R)/delta) on average 1/2 the uniform area or less
    (measured 1/2.05), unfolded and converged, where the book's adaptive
    harmonic functional (5.18) at the same c_a = 1 leaves them at the uniform
    size (measured 1/1.03): it moves nodes along the normal only."""
    m = gj.domains.structured("square", shape=(17, 17))

    def mean_area_near_front(mesh):
        area = gj.quality.cell_areas(mesh)
        centre = np.asarray(mesh.points)[np.asarray(mesh.cells)].mean(1)
        dist = np.abs(np.linalg.norm(centre - SPHERE_C[:2], axis=1) - SPHERE_R)
        return area[dist < SPHERE_D].mean(), area.mean()

    fn = gj.functionals.shape_size(_circle_front, volume=1.5 / 16 ** 2, w=10.0)
    res = gj.adapt(m, _circle_front, c_a=1.0, functional=fn, scale=False, max_iter=20000)
    assert res.converged and gj.is_unfolded(res.mesh)
    near, _ = mean_area_near_front(res.mesh)
    uniform = mean_area_near_front(m)[1]
    assert uniform / near >= 2.0, uniform / near
    book = gj.adapt(m, _circle_front, c_a=1.0, scale=False)
    assert book.converged and uniform / mean_area_near_front(book.mesh)[0] < 1.2


# 9^3, the smallest size at which the front is resolved (7^3 does not converge):
# ~1800 block-Jacobi iterations, 26 s on 2 cores since the nodal solves are
# closed-form (48 s before), so it is in the default run
def test_spherical_front_doubles_the_node_density_with_a_size_term():
    """Adaptation to the spherical front tanh((|x - c| - R)/delta), R = 0.3,
    delta = 0.1, at 9^3.  The book's adaptive harmonic functional (7.2)
    clusters the nodes along the normal of a front but stretches the cells
    along it (in the surface metric the tangential weight is sqrt(1 + |grad
    f|^2)): at a sphere the cells within delta of the front come out larger
    than the uniform ones (measured 0.4-0.6 of the uniform density, frozen or
    consistent metric) -- asserted.  Equidistributing the cells' volume on the
    control surface (gj.functionals.shape_size: e^+ plus a size term) gives
    the density there x2 or more (measured 2.2 within delta, 2.4 within
    delta/2, with the same density written through gj.functionals.custom),
    unfolded, converged.  The 2D case (17^2) is below."""
    m = gj.domains.structured("cube", shape=(9, 9, 9))
    v0, _ = _front_volumes(m)
    book = gj.adapt(m, _sphere_front, c_a=0.5, scale=False)
    v, dist = _front_volumes(book.mesh)
    assert book.converged and v0.mean() / v[dist < SPHERE_D].mean() < 1.0
    # T: 1.5 h^3, the uniform corner tetrahedra's det J times 1.5 -- about the
    # mean surface volume (the graph of f is larger than the cube)
    fn = gj.functionals.shape_size(_sphere_front, volume=1.5 / (9 - 1) ** 3, w=10.0)
    res = gj.adapt(m, _sphere_front, c_a=1.0, functional=fn, scale=False, max_iter=20000)
    assert res.converged and gj.is_unfolded(res.mesh)
    v, dist = _front_volumes(res.mesh)
    assert v0.mean() / v[dist < SPHERE_D].mean() >= 2.0
    assert v0.mean() / v[dist < SPHERE_D / 2].mean() >= 2.0
