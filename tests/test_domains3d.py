"""Tests of the 3D blocks: trilinearly blended TFI (gridjax.domains.transfinite3d),
the named blocks (gridjax.domains.blocks), the structured HexMesh numbering and
the 3D finite-difference Winslow / adaptive-harmonic generator of 7.1 (gj.fd)."""
import numpy as np
import pytest

import gridjax as gj
from gridjax import domains as D
from gridjax import fd
from gridjax.errors import BoundaryError, GridError, ShapeError

BLOCKS = ["cube", "twisted_cube", "cylinder_sector", "sphere_in_box", "bumped_cube",
          "dented_cube"]
UNFOLDED = [n for n in BLOCKS if n != "dented_cube"]
SMALL = [(5, 5, 5), (6, 5, 4)]


def boundary_mask(shape):
    m = np.zeros(shape, bool)
    m[[0, -1]] = True
    m[:, [0, -1]] = True
    m[:, :, [0, -1]] = True
    return m


def face_slices():
    """face name -> index of its nodes in an (i*, j*, k*) array."""
    return {"left": np.s_[0], "right": np.s_[-1], "front": np.s_[:, 0], "back": np.s_[:, -1],
            "bottom": np.s_[:, :, 0], "top": np.s_[:, :, -1]}


def _twist_frame(p):
    a = -D.blocks.TWIST * p[..., 2]
    dx, dy = p[..., 0] - 0.5, p[..., 1] - 0.5
    return np.cos(a) * dx - np.sin(a) * dy, np.sin(a) * dx + np.cos(a) * dy


def _bump(p):
    a, s = D.blocks.BUMP
    return a * np.exp(-((p[..., 0] - 0.5) ** 2 + (p[..., 1] - 0.5) ** 2) / s ** 2)


_DD, _DE, _DP = D.blocks.DENT
#: the analytic boundary of each block, written independently of the code: per
#: face, a residual that vanishes on that face's surface
SURFACES = {
    "cube": {"left": lambda p: p[..., 0], "right": lambda p: p[..., 0] - 1,
             "front": lambda p: p[..., 1], "back": lambda p: p[..., 1] - 1,
             "bottom": lambda p: p[..., 2], "top": lambda p: p[..., 2] - 1},
    "twisted_cube": {"left": lambda p: _twist_frame(p)[0] + 0.5,
                     "right": lambda p: _twist_frame(p)[0] - 0.5,
                     "front": lambda p: _twist_frame(p)[1] + 0.5,
                     "back": lambda p: _twist_frame(p)[1] - 0.5,
                     "bottom": lambda p: p[..., 2], "top": lambda p: p[..., 2] - 1},
    "cylinder_sector": {"left": lambda p: np.hypot(p[..., 0], p[..., 1]) - 1,
                        "right": lambda p: np.hypot(p[..., 0], p[..., 1]) - 2,
                        "front": lambda p: p[..., 1], "back": lambda p: p[..., 0],
                        "bottom": lambda p: p[..., 2], "top": lambda p: p[..., 2] - 1},
    "sphere_in_box": {"left": lambda p: p[..., 0] + p[..., 2],
                      "right": lambda p: p[..., 0] - p[..., 2],
                      "front": lambda p: p[..., 1] + p[..., 2],
                      "back": lambda p: p[..., 1] - p[..., 2],
                      "bottom": lambda p: np.linalg.norm(p, axis=-1) - 0.5,
                      "top": lambda p: p[..., 2] - 1},
    "bumped_cube": {"left": lambda p: p[..., 0], "right": lambda p: p[..., 0] - 1,
                    "front": lambda p: p[..., 1], "back": lambda p: p[..., 1] - 1,
                    "bottom": lambda p: p[..., 2] - _bump(p), "top": lambda p: p[..., 2] - 1},
    "dented_cube": {
        "left": lambda p: p[..., 0], "right": lambda p: p[..., 0] - 1,
        "front": lambda p: p[..., 1] - _DE * (np.sin(np.pi * p[..., 0])
                                              * np.sin(np.pi * np.sqrt(p[..., 2]))) ** _DP,
        "back": lambda p: p[..., 1] - 1, "bottom": lambda p: p[..., 2],
        "top": lambda p: p[..., 2] - 1 + _DD * (np.sin(np.pi * p[..., 0])
                                                * np.sin(np.pi * p[..., 1])) ** _DP},
}


# -- transfinite interpolation ---------------------------------------------------

def test_transfinite3_returns_the_boundary_nodes_exactly():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(6, 5, 4, 3))
    x[1:-1, 1:-1, 1:-1] = np.nan          # the interior is not data
    g = D.transfinite3(x)
    b = boundary_mask(x.shape[:3])
    np.testing.assert_allclose(g[b], x[b], rtol=0, atol=1e-14)
    assert np.isfinite(g).all()
    # the same from the six face arrays (left, right, front, back, bottom, top)
    faces = [x[s] for s in face_slices().values()]
    m = D.tfi3(faces)
    assert m.shape == (6, 5, 4)
    gm = m.grid()
    for name, s in face_slices().items():
        np.testing.assert_allclose(gm[s], x[s], rtol=0, atol=1e-14, err_msg=name)


def test_transfinite3_reproduces_affine_and_trilinear_maps():
    rng = np.random.default_rng(1)
    u = np.sort(np.r_[0.0, rng.uniform(size=5), 1.0])
    v = np.linspace(0, 1, 5) ** 2
    w = np.sin(np.linspace(0, np.pi / 2, 4))
    w[-1] = 1.0
    U, V, W = np.meshgrid(u, v, w, indexing="ij")
    P = np.stack([U, V, W], axis=-1)
    a = np.array([[2.0, 0.3, -0.1], [0.2, 1.5, 0.4], [-0.3, 0.1, 0.9]])
    affine = P @ a.T + np.array([1.0, -2.0, 0.5])
    np.testing.assert_allclose(D.transfinite3(affine, u, v, w), affine, rtol=0, atol=1e-14)
    tri = affine + np.array([0.7, -0.2, 0.4]) * (U * V * W)[..., None] \
        + np.array([0.1, 0.5, 0.0]) * (U * V)[..., None]
    np.testing.assert_allclose(D.transfinite3(tri, u, v, w), tri, rtol=0, atol=1e-14)
    # and through callables with that spacing (the faces of the affine map)
    def face(axis, value):
        def fn(s, t):
            c = [s, t]
            c.insert(axis, value + 0.0 * s)
            return np.stack(np.broadcast_arrays(*c), -1) @ a.T + np.array([1.0, -2.0, 0.5])
        return fn

    faces = [face(axis, value) for axis in range(3) for value in (0.0, 1.0)]
    m = D.tfi3(faces, (7, 5, 4), spacing=(u, v, w))
    np.testing.assert_allclose(m.grid(), affine, rtol=0, atol=1e-14)


def test_transfinite3_is_jax_traceable():
    import jax
    import jax.numpy as jnp
    x = D.mapped3("cylinder_sector", (4, 4, 4)).grid()
    g = jax.jit(D.transfinite3)(jnp.asarray(x))
    np.testing.assert_allclose(np.asarray(g), D.transfinite3(x), rtol=0, atol=1e-14)


def test_block_refuses_faces_that_do_not_meet_and_bad_input():
    f = D.blocks._faces_of_map(D.blocks.cube_map)
    f["top"] = lambda u, v: np.stack(np.broadcast_arrays(u, v, 1.01 + 0 * u), -1)
    with pytest.raises(BoundaryError, match="top"):
        D.Block("bad", **f)
    with pytest.raises(ShapeError):
        D.tfi3(np.zeros((3, 3, 3, 2)))
    with pytest.raises(ShapeError):
        D.tfi3([lambda a, b: a] * 5, (3, 3, 3))
    with pytest.raises(GridError):
        D.names(dim=4)
    with pytest.raises(GridError, match="3D block"):
        D.tfi("cube", (5, 5))
    with pytest.raises(KeyError):
        D.get("no_such_block")


# -- named blocks ----------------------------------------------------------------

def test_names_list_the_blocks_with_the_planar_domains():
    assert D.names(dim=3) == BLOCKS
    assert set(BLOCKS) <= set(D.names()) and "square" in D.names()
    assert not set(BLOCKS) & set(D.names(dim=2))
    assert D.names() == D.names(dim=2) + D.names(dim=3)
    for name in BLOCKS:
        b = D.get(name)
        assert isinstance(b, D.Block) and b.name == name and len(b.description) > 20
        assert D.blocks._BLOCKS[name][0].__doc__.startswith(f"``{name}``")


@pytest.mark.parametrize("shape", SMALL)
@pytest.mark.parametrize("name", BLOCKS)
def test_block_builds_with_fixed_boundary_on_the_analytic_faces(name, shape):
    m = D.structured(name, shape=shape)
    assert isinstance(m, gj.HexMesh) and m.shape == shape
    g = m.grid()
    fixed = m.fixed.reshape(shape[::-1]).transpose(2, 1, 0)
    assert np.array_equal(fixed, boundary_mask(shape))
    for face, s in face_slices().items():
        r = SURFACES[name][face](g[s])
        assert np.abs(r).max() < 1e-12, (face, np.abs(r).max())
        # the face nodes are the block's face at equal parameter steps
        nodes = D.face_nodes(D.get(name), shape)[face]
        np.testing.assert_array_equal(g[s], nodes)
    folded = gj.count_folded(m)
    if name in UNFOLDED:
        assert folded == 0 and gj.min_jacobian(m) > 0, folded
    else:
        assert folded > 0, "dented_cube's TFI must fold"


@pytest.mark.parametrize("name", ["cube", "twisted_cube", "cylinder_sector", "sphere_in_box"])
def test_tfi_reproduces_maps_linear_in_one_parameter(name):
    """These maps are linear in u (cube, twist, sector: r = 1 + u) or in w
    (sphere_in_box: radial segments), where one projector of the Boolean sum is
    already exact, so TFI gives the analytic grid."""
    t, a = D.structured(name, (5, 4, 6)).grid(), D.mapped3(name, (5, 4, 6)).grid()
    np.testing.assert_allclose(t, a, rtol=0, atol=1e-14)


@pytest.mark.slow
@pytest.mark.parametrize("name", BLOCKS)
def test_block_tfi_fold_state_at_17(name):
    m = D.structured(name)
    assert m.shape == (17, 17, 17)
    n = gj.count_folded(m)
    assert (n == 0) if name in UNFOLDED else (n > 0), n


# -- structured numbering --------------------------------------------------------

def test_structured_hexmesh_numbering():
    shape = (4, 3, 5)
    g = D.structured("twisted_cube", shape).grid()
    m = gj.HexMesh.structured(g)
    i, j, k = np.meshgrid(*(np.arange(1, s + 1) for s in shape), indexing="ij")
    n = i + (j - 1) * shape[0] + (k - 1) * shape[0] * shape[1]
    np.testing.assert_array_equal(m.points[n - 1], g[i - 1, j - 1, k - 1])
    np.testing.assert_array_equal(m.grid(), g)
    # cell N(i, j, k) holds n(i,j,k), n(i+1,j,k), n(i+1,j+1,k), n(i,j+1,k), then at k+1
    ci, cj, ck = 2, 1, 3
    N = ci + (cj - 1) * (shape[0] - 1) + (ck - 1) * (shape[0] - 1) * (shape[1] - 1)
    nn = lambda a, b, c: a + (b - 1) * shape[0] + (c - 1) * shape[0] * shape[1] - 1  # noqa
    want = [nn(ci, cj, ck), nn(ci + 1, cj, ck), nn(ci + 1, cj + 1, ck), nn(ci, cj + 1, ck),
            nn(ci, cj, ck + 1), nn(ci + 1, cj, ck + 1), nn(ci + 1, cj + 1, ck + 1),
            nn(ci, cj + 1, ck + 1)]
    assert m.cells[N - 1].tolist() == want


# -- finite differences of 7.1.2 -------------------------------------------------

def _wavy_grid(shape, amp=0.04):
    U, V, W = np.meshgrid(*(np.linspace(0, 1, s) for s in shape), indexing="ij")
    p = np.stack([U, V, W], -1)
    return p + amp * np.stack([np.sin(3 * V + W), np.sin(2 * W + U), np.sin(U * V * 4)], -1)


def test_second_differences_exact_on_quadratics_and_the_printed_misprint():
    shape = (5, 6, 7)
    i, j, k = np.meshgrid(*(np.arange(s, dtype=float) for s in shape), indexing="ij")
    f = 0.5 * i * i + 2 * j * k - 3 * i * j + i * k + 0.25 * k * k
    dss, dee, dmm, dse, dsm, dem = (np.asarray(a)[1:-1, 1:-1, 1:-1]
                                    for a in fd._second3(fd._pad3(f)))
    for got, want in ((dss, 1.0), (dee, 0.0), (dmm, 0.5), (dse, -3.0), (dsm, 1.0),
                      (dem, 2.0)):
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    # the book's printed [f_xi eta] = (f_{i+1,j+1} - 2 f_{i+1,j-1} + f_{i-1,j-1}) / 4
    # is not the mixed derivative: it gives (2 i - 2 j + 4)/4 for f = xi eta
    g = i * j
    printed = 0.25 * (g[2:, 2:] - 2 * g[2:, :-2] + g[:-2, :-2])
    assert np.abs(printed - 1.0).max() > 0.5
    corrected = 0.25 * (g[2:, 2:] - g[2:, :-2] - g[:-2, 2:] + g[:-2, :-2])
    np.testing.assert_allclose(corrected, 1.0, rtol=0, atol=1e-12)


def test_nodal_derivatives_3d_exact_for_linear_f():
    g = _wavy_grid((5, 6, 4), amp=0.06)
    f = 1.5 * g[..., 0] - 0.7 * g[..., 1] + 2.5 * g[..., 2] + 3.0
    fx, fy, fz = (np.asarray(a) for a in fd.nodal_derivatives(g, f))
    np.testing.assert_allclose(fx, 1.5, rtol=0, atol=1e-12)
    np.testing.assert_allclose(fy, -0.7, rtol=0, atol=1e-12)
    np.testing.assert_allclose(fz, 2.5, rtol=0, atol=1e-12)
    with pytest.raises(ShapeError):
        fd.nodal_derivatives(g, f[:-1])


def test_fd_winslow_returns_a_perturbed_cube_to_the_uniform_grid():
    shape = (6, 5, 4)                       # unequal sizes: the axes are not mixed up
    uniform = D.structured("cube", shape)
    g = uniform.grid().copy()
    rng = np.random.default_rng(3)
    g[1:-1, 1:-1, 1:-1] += rng.uniform(-0.04, 0.04, g[1:-1, 1:-1, 1:-1].shape)
    start = gj.HexMesh.structured(g)
    assert np.abs(start.grid() - uniform.grid()).max() > 0.02
    res = gj.fd.winslow(start, max_iter=5000, tol=1e-13)
    assert res.converged and res.history["residual"][-1] < 1e-13
    np.testing.assert_allclose(res.mesh.grid(), uniform.grid(), rtol=0, atol=1e-11)
    assert isinstance(res.mesh, gj.HexMesh) and res.history["folded"][-1] == 0
    # the boundary never moved
    b = boundary_mask(shape)
    np.testing.assert_array_equal(res.mesh.grid()[b], g[b])
    # the direct Laplace iteration has the same fixed point here
    lap = gj.fd.laplace(start, max_iter=5000, tol=1e-13)
    np.testing.assert_allclose(lap.mesh.grid(), uniform.grid(), rtol=0, atol=1e-11)


def test_fd_folds_the_dented_cube():
    m = D.structured("dented_cube", (5, 5, 5))
    res = gj.fd.winslow(m, max_iter=4000, tol=1e-10)
    assert res.converged
    n = gj.count_folded(res.mesh)
    assert n > 0 and res.history["folded"][-1] == n
    assert gj.min_jacobian(res.mesh) < 0
    # it untangles most of the TFI's folds, not all of them
    assert n < gj.count_folded(m)


def test_fd_adaptive_3d_is_the_extruded_2d_grid():
    """f = f(x, y) on a prism whose end faces are the converged 2D adaptive grid:
    the 3D adaptive-harmonic grid (7.3) is that grid in every layer (the cofactors
    of G^{r xi} reduce to h^2 times the 2D alpha, beta, gamma, the source term to
    h^2 times the 2D one of 5.15)."""
    import jax.numpy as jnp

    def control(p):
        return jnp.tanh(6.0 * (p[:, 0] + 0.5 * p[:, 1] - 0.7))

    q = D.structured("square", (7, 6))
    r2 = gj.fd.winslow(q, control=control, c_a=1.5, max_iter=20000, tol=1e-13)
    assert r2.converged
    g2, t2 = r2.mesh.grid(), q.grid()
    assert np.abs(g2 - t2).max() > 0.02     # the control moved the nodes
    kstar, h = 4, 0.6
    z = h * np.linspace(0, 1, kstar)
    g3 = np.concatenate([np.repeat(t2[:, :, None], kstar, 2),
                         np.broadcast_to(z, t2.shape[:2] + (kstar,))[..., None]], -1)
    g3[:, :, 0, :2] = g2
    g3[:, :, -1, :2] = g2
    r3 = gj.fd.winslow(gj.HexMesh.structured(g3), control=control, c_a=1.5,
                       max_iter=20000, tol=1e-13)
    assert r3.converged
    out = r3.mesh.grid()
    for k in range(kstar):
        np.testing.assert_allclose(out[:, :, k, :2], g2, rtol=0, atol=1e-10)
        np.testing.assert_allclose(out[:, :, k, 2], z[k], rtol=0, atol=1e-12)
    # nodal control values (n,) are accepted too (held fixed while nodes move)
    vals = np.asarray(control(jnp.asarray(r3.mesh.points)))
    r4 = gj.fd.winslow(r3.mesh, control=vals, c_a=1.5, max_iter=50, tol=1e-13)
    assert r4.history["residual"][0] < 1e-9
    with pytest.raises(ShapeError):
        gj.fd.winslow(r3.mesh, control=vals[:-1])


@pytest.mark.slow
def test_fd_at_17_folds_only_the_dented_cube():
    for name in BLOCKS:
        m = D.structured(name)
        res = gj.fd.winslow(m, max_iter=6000, tol=1e-10)
        assert res.converged, name
        n = gj.count_folded(res.mesh)
        assert (n == 0) if name in UNFOLDED else (n > 0), (name, n)
