"""Finite-difference Winslow / adaptive-harmonic baseline (4.2, 5.15-5.17)."""
import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from gridjax import cells, fd  # noqa: E402
from gridjax.errors import GridError, NonFiniteError, ShapeError  # noqa: E402
from gridjax.mesh import QuadMesh, TriMesh, structured_cells  # noqa: E402


def unit_square(n, m=None):
    m = n if m is None else m
    xi, eta = np.meshgrid(np.linspace(0.0, 1.0, n), np.linspace(0.0, 1.0, m),
                          indexing="ij")
    return np.stack([xi, eta], axis=-1)


def prokopov(g):
    """Prokopov's harmonic map (4.1) of the unit square; folds near eta = 0."""
    xi, eta = g[..., 0], g[..., 1]
    return np.stack([(xi ** 2 - eta ** 2) / 2 - 2 * xi / 3,
                     xi * eta + xi / 2 - eta / 3], axis=-1)


def tfi(g):
    """Transfinite interpolation of the four sides of an (i*, j*, 2) array."""
    n, m = g.shape[:2]
    s = np.linspace(0.0, 1.0, n)[:, None, None]
    t = np.linspace(0.0, 1.0, m)[None, :, None]
    return ((1 - s) * g[:1] + s * g[-1:] + (1 - t) * g[:, :1] + t * g[:, -1:]
            - (1 - s) * (1 - t) * g[0, 0] - s * (1 - t) * g[-1, 0]
            - (1 - s) * t * g[0, -1] - s * t * g[-1, -1])


def interior(shape):
    mov = np.zeros(shape, bool)
    mov[1:-1, 1:-1] = True
    return mov


# -- fixed points -------------------------------------------------------------
def test_uniform_square_is_fixed_point():
    g = unit_square(11, 9)
    new = np.asarray(fd.winslow_step(g, interior(g.shape[:2])))
    assert np.abs(new - g).max() < 1e-14
    res = fd.winslow(QuadMesh.structured(g), max_iter=3)
    assert res.converged and res.iterations == 1
    assert res.history["residual"][0] < 1e-14
    assert np.abs(res.mesh.grid() - g).max() < 1e-14


def test_affine_image_is_fixed_point():
    g = unit_square(9, 13)
    a = np.array([[2.0, 0.7], [-0.3, 1.1]])
    ga = g @ a.T + np.array([3.0, -1.0])
    new = np.asarray(fd.winslow_step(ga, interior(ga.shape[:2])))
    assert np.abs(new - ga).max() < 1e-14
    res = fd.winslow(QuadMesh.structured(ga), max_iter=3)
    assert res.converged and res.history["folded"][0] == 0


def test_perturbed_square_converges_to_uniform():
    g = unit_square(11)
    rng = np.random.default_rng(1)
    gp = g.copy()
    gp[1:-1, 1:-1] += 0.02 * rng.standard_normal((9, 9, 2))
    mesh = QuadMesh.structured(gp)
    before = mesh.points.copy()
    res = fd.winslow(mesh, max_iter=20000, tol=1e-13)
    assert res.converged
    assert np.abs(res.mesh.grid() - g).max() < 1e-9
    assert np.array_equal(mesh.points, before)          # input untouched
    assert res.mesh is not mesh and res.mesh.shape == mesh.shape
    h = res.history
    assert len(h["residual"]) == len(h["folded"]) == len(h["min_jacobian"]) == res.iterations
    assert h["residual"][-1] < 1e-13 and h["folded"][-1] == 0


def test_linear_control_keeps_uniform_grid():
    """For linear f, f_x and f_y are constant, the source term of (5.15) is zero."""
    g = unit_square(9)
    res = fd.winslow(QuadMesh.structured(g), control=lambda p: 2 * p[:, 0] - 3 * p[:, 1],
                     c_a=0.7, max_iter=3)
    assert res.history["residual"][0] < 1e-14


# -- nodal derivatives (5.2.2) ------------------------------------------------
@pytest.mark.parametrize("perturb", [0.0, 0.1])
def test_nodal_derivatives_exact_for_linear_f(perturb):
    g = unit_square(8, 6) @ np.array([[1.5, 0.4], [-0.2, 0.9]]).T
    g = g + perturb * np.random.default_rng(0).standard_normal(g.shape) * 0.1
    f = 0.3 + 1.7 * g[..., 0] - 2.5 * g[..., 1]
    fx, fy = fd.nodal_derivatives(g, f)
    # boundary nodes included: clamped indices keep the formula exact
    np.testing.assert_allclose(np.asarray(fx), 1.7, rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.asarray(fy), -2.5, rtol=0, atol=1e-12)


def test_nodal_derivatives_bad_shapes():
    with pytest.raises(ShapeError):
        fd.nodal_derivatives(np.zeros((4, 4)), np.zeros((4, 4)))
    with pytest.raises(ShapeError):
        fd.nodal_derivatives(unit_square(4), np.zeros((3, 4)))


# -- f = 0 is Winslow exactly --------------------------------------------------
def test_zero_control_is_exactly_winslow():
    g = unit_square(9)
    g[1:-1, 1:-1] += 0.01 * np.random.default_rng(2).standard_normal((7, 7, 2))
    mesh = QuadMesh.structured(g)
    a = fd.winslow(mesh, max_iter=200)
    b = fd.winslow(mesh, max_iter=200, control=np.zeros(mesh.n_nodes), c_a=3.0)
    c = fd.winslow(mesh, max_iter=200, control=lambda p: jnp.zeros(p.shape[0]))
    assert np.array_equal(a.mesh.points, b.mesh.points)
    assert np.array_equal(a.mesh.points, c.mesh.points)
    d = fd.winslow(mesh, max_iter=200, control=lambda p: p[:, 0] ** 2, c_a=0.0)
    assert np.array_equal(a.mesh.points, d.mesh.points)


# -- adaptive-harmonic (5.15) --------------------------------------------------
def _arclength_grid(n, c_a, k):
    """Exact adaptive-harmonic grid for f = tanh(k (x - 1/2)) on the unit square:
    x(xi) equidistributes the arc length of the curve (x, c_a f(x)), y = eta."""
    xs = np.linspace(0.0, 1.0, 100001)
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(xs),
                                                  c_a * np.diff(np.tanh(k * (xs - 0.5)))))])
    x = np.interp(np.linspace(0.0, 1.0, n), s / s[-1], xs)
    X, Y = np.meshgrid(x, np.linspace(0.0, 1.0, n), indexing="ij")
    return np.stack([X, Y], axis=-1)


def test_adaptive_converges_to_arclength_solution():
    c_a, k = 0.3, 5.0
    errs = []
    for n in (11, 21):
        exact = _arclength_grid(n, c_a, k)
        start = tfi(exact)         # exact boundary nodes, TFI interior
        res = fd.winslow(QuadMesh.structured(start), c_a=c_a, max_iter=50000, tol=1e-13,
                         control=lambda p: jnp.tanh(k * (p[:, 0] - 0.5)))
        assert res.converged and res.history["folded"][-1] == 0
        errs.append(np.abs(res.mesh.grid() - exact).max())
    assert errs[1] < 2e-3
    assert errs[0] / errs[1] > 3.0            # second order


def test_adaptive_clusters_nodes_and_nodal_values_work():
    g = unit_square(15)
    mesh = QuadMesh.structured(g)
    r = fd.winslow(mesh, control=lambda p: jnp.tanh(10 * (p[:, 0] - 0.5)), c_a=0.3,
                   max_iter=20000, tol=1e-11)
    dx = np.diff(r.mesh.grid()[:, 7, 0])
    assert r.converged and dx[6] < 0.7 * dx[0]
    # nodal values are attached to the nodes: a fixed f_ij still moves the grid
    v = np.tanh(10 * (mesh.points[:, 0] - 0.5))
    r2 = fd.winslow(mesh, control=v, c_a=0.3, max_iter=20000, tol=1e-11)
    assert r2.converged and cells.is_unfolded(r2.mesh)
    assert np.abs(r2.mesh.points - mesh.points).max() > 1e-3


# -- Prokopov's example (4.1) -------------------------------------------------
@pytest.mark.parametrize("n", [21, 41])
def test_prokopov_direct_laplace_folds_winslow_does_not(n):
    sq = unit_square(n)
    g = prokopov(sq)
    np.testing.assert_allclose(tfi(g), g, atol=1e-14)   # the map is its own TFI
    mesh = QuadMesh.structured(g)
    # the map-image grid is folded next to the bottom boundary, 1/3 < xi < 2/3
    n_fold0 = cells.count_folded(mesh)
    fc = cells.folded_cells(mesh)
    i, j = fc % (n - 1) + 1, fc // (n - 1) + 1
    assert n_fold0 > 0 and (j == 1).any()
    xi_lo, xi_hi = (i - 1) / (n - 1), i / (n - 1)     # xi range of each cell
    assert (xi_hi > 1 / 3).all() and (xi_lo < 2 / 3).all()
    bottom = fc[j == 1]
    xc = ((bottom % (n - 1)) + 0.5) / (n - 1)
    assert ((xc > 1 / 3) & (xc < 2 / 3)).all()
    # the direct Laplace equations of 4.1 are solved exactly by the map: folded
    lap = fd.laplace(QuadMesh.structured(tfi(g)), max_iter=10)
    assert lap.converged
    assert np.abs(lap.mesh.grid() - g).max() < 1e-13
    assert lap.history["folded"][-1] == n_fold0
    # Winslow (4.2)-(5.17) untangles it and converges to an unfolded grid
    res = fd.winslow(mesh, max_iter=40000, tol=1e-12)
    assert res.converged
    assert res.history["folded"][0] > 0
    assert res.history["folded"][-1] == cells.count_folded(res.mesh) == 0
    assert res.history["min_jacobian"][-1] == pytest.approx(
        cells.min_jacobian(res.mesh), rel=1e-12)


def test_quarter_annulus_converges_to_log_polar_grid():
    """Winslow's exact solution on an annulus sector: xi ~ angle, eta ~ log r.
    With those boundary nodes the FD grid converges to it at second order."""
    errs = []
    for n in (11, 21):
        th = np.linspace(np.pi / 2, 0.0, n)[:, None]      # counter-clockwise (i, j)
        r = 4.0 ** np.linspace(0.0, 1.0, n)[None, :]
        exact = np.stack([r * np.cos(th), r * np.sin(th)], -1)
        rl = 1.0 + 3.0 * np.linspace(0.0, 1.0, n)[None, :]   # interior linear in r
        start = exact.copy()
        start[1:-1, 1:-1] = np.stack([rl * np.cos(th), rl * np.sin(th)], -1)[1:-1, 1:-1]
        res = fd.winslow(QuadMesh.structured(start), max_iter=20000, tol=1e-13)
        assert res.converged
        errs.append(np.abs(res.mesh.grid() - exact).max())
    assert errs[1] < 1e-3 and errs[0] / errs[1] > 3.5


def horseshoe(n, m):
    """Roache-Steinberg horseshoe: half circle r = 1 (j = 1) inside the half
    ellipse x = 2 cos a, y = 8 sin a (j = j*), nodes at equal angles a from pi to
    0 along i; the start grid (the TFI of these sides) is unfolded."""
    a = np.linspace(np.pi, 0.0, n)[:, None, None]
    t = np.linspace(0.0, 1.0, m)[None, :, None]
    inner = np.concatenate([np.cos(a), np.sin(a)], -1)
    outer = np.concatenate([2 * np.cos(a), 8 * np.sin(a)], -1)
    return (1 - t) * inner + t * outer


def test_horseshoe_fd_winslow_folds_and_overspills():
    """The discrete Winslow grid folds where the continuous map cannot: nodes are
    pushed across the inner half circle (introduction; Ivanenko-Charakhch'yan)."""
    n = 21
    g = horseshoe(n, n)
    np.testing.assert_allclose(tfi(g), g, atol=1e-13)
    mesh = QuadMesh.structured(g)
    assert cells.count_folded(mesh) == 0
    res = fd.winslow(mesh, max_iter=20000, tol=1e-11)
    assert res.converged
    h = res.history
    assert h["folded"][0] == 0 and h["folded"][-1] == cells.count_folded(res.mesh) > 100
    fc = cells.folded_cells(res.mesh)
    i, j = fc % (n - 1) + 1, fc // (n - 1) + 1
    assert (j == 1).any()                                # against the inner arc
    assert (i > 3).all() and (i < n - 3).all()           # around its top, not the sides
    inner = res.mesh.grid()[1:-1, 1:-1]
    assert (np.hypot(inner[..., 0], inner[..., 1]) < 1.0).sum() > 50   # left the domain


def test_folded_count_matches_cells_module():
    g = unit_square(9)
    g[4, 4] = [0.9, 0.9]          # badly folded start
    mesh = QuadMesh.structured(g)
    r = fd.winslow(mesh, max_iter=1)
    assert r.history["folded"][0] == cells.count_folded(r.mesh) > 0
    assert r.history["min_jacobian"][0] == pytest.approx(cells.min_jacobian(r.mesh), rel=1e-12)


def test_clockwise_and_general_cell_orders():
    g = unit_square(7)
    g[2, 3] += [0.3, 0.2]
    mirrored = g * np.array([-1.0, 1.0])
    with pytest.warns(UserWarning):
        m_cw = QuadMesh.structured(mirrored)        # cells reversed by QuadMesh
    r_cw = fd.winslow(m_cw, max_iter=1)
    assert r_cw.history["folded"][0] == cells.count_folded(r_cw.mesh)
    assert r_cw.history["min_jacobian"][0] == pytest.approx(cells.min_jacobian(r_cw.mesh))
    # an arbitrary cell permutation with a shape: gather path
    mesh = QuadMesh.structured(g)
    perm = np.random.default_rng(0).permutation(mesh.n_cells)
    m_perm = QuadMesh(mesh.points, structured_cells(mesh.shape)[perm], shape=mesh.shape)
    a, b = fd.winslow(mesh, max_iter=50), fd.winslow(m_perm, max_iter=50)
    assert np.array_equal(a.mesh.points, b.mesh.points)
    assert np.array_equal(a.history["folded"], b.history["folded"])
    np.testing.assert_allclose(a.history["min_jacobian"], b.history["min_jacobian"], rtol=1e-14)


# -- masks and input checks -------------------------------------------------
def test_respects_fixed_mask():
    g = unit_square(9)
    g[1:-1, 1:-1] += 0.02 * np.random.default_rng(3).standard_normal((7, 7, 2))
    mesh = QuadMesh.structured(g)
    fixed = mesh.fixed.copy()
    fixed[40] = True                     # an interior node, n(5, 5)
    m2 = mesh.with_fixed(fixed)
    r = fd.winslow(m2, max_iter=500)
    assert np.array_equal(r.mesh.points[fixed], m2.points[fixed])
    assert np.array_equal(r.mesh.fixed, fixed)
    assert np.abs(r.mesh.points[~fixed] - m2.points[~fixed]).max() > 1e-4


def test_movable_boundary_node_warns():
    mesh = QuadMesh.structured(unit_square(5))
    fixed = mesh.fixed.copy()
    fixed[2] = False
    with pytest.warns(UserWarning, match="boundary"):
        fd.winslow(mesh.with_fixed(fixed), max_iter=2)


def test_bad_input():
    mesh = QuadMesh.structured(unit_square(5))
    unstructured = QuadMesh(mesh.points, mesh.cells)
    with pytest.raises(ShapeError, match="structured"):
        fd.winslow(unstructured)
    with pytest.raises(ShapeError):
        fd.winslow(TriMesh.from_quads(mesh))
    with pytest.raises(ShapeError):
        fd.winslow(mesh, control=np.zeros(3))
    with pytest.raises(NonFiniteError):
        fd.winslow(mesh, control=np.full(mesh.n_nodes, np.nan))
    with pytest.raises(ShapeError):
        fd.winslow(mesh, control=lambda p: p)          # (n, 2) output
    with pytest.raises(GridError):
        fd.winslow(mesh, tau=0.0)
    with pytest.raises(GridError):
        fd.winslow(mesh, tau=1.5)
    r = fd.winslow(mesh, max_iter=0)
    assert r.iterations == 0 and not r.converged and r.history["residual"].size == 0
