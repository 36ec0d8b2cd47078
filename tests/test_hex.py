"""Hexahedral meshes (chapter 7): the 24 tetrahedra of (7.5), validation, the
Fig. 7.3 cell, the 3D functionals against the book's 7.2.5 formulas and
finite differences, and the harmonic functional's fixed point on the cube.

Sizes are small and shared (one 4^3 and one 5^3 grid; one cell) so that each
compiled program serves several tests."""
import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gridjax as gj
from gridjax import assemble, hexahedra
from gridjax.errors import (CellIndexError, NonFiniteError, OrientationError, ShapeError,
                            TopologyError)

CUBE = hexahedra.CUBE.astype(float)


def cube_grid(n, lo=0.0, hi=1.0):
    t = np.linspace(lo, hi, n)
    return np.stack(np.meshgrid(t, t, t, indexing="ij"), -1)


def fig73_cell():
    """Fig. 7.3: the unit cube with its top face 4567 rotated by 180 degrees
    about the vertical axis through the face's centre."""
    v = CUBE.copy()
    v[4:, :2] = 1.0 - v[4:, :2]
    return v


# -- the decomposition of 7.2.1 ------------------------------------------------

def test_24_tetrahedra_two_per_edge_left_and_right():
    T = hexahedra.TETRAHEDRA
    assert T.shape == (24, 4) and len({frozenset(t) for t in T.tolist()}) == 24
    vol = hexahedra.signed_volumes(CUBE, [np.arange(8)])[0] / 6.0
    np.testing.assert_allclose(vol, 1.0 / 6.0, rtol=0, atol=1e-15)   # each 1/6, total 4
    assert vol.sum() == pytest.approx(4.0, abs=1e-14)
    # each is a path of three orthogonal cube edges; its middle edge is a cube
    # edge, and every cube edge is the middle edge of one right- and one
    # left-handed path (the book's J_right, J_left)
    path = hexahedra.PATHS
    steps = np.abs(np.diff(CUBE[path], axis=1)).sum(axis=2)
    assert (steps == 1).all()
    axes = np.abs(np.diff(CUBE[path], axis=1)).argmax(axis=2)
    assert all(sorted(a) == [0, 1, 2] for a in axes)
    hand = np.sign(np.linalg.det(np.diff(CUBE[path], axis=1)))
    np.testing.assert_array_equal(hand, hexahedra.TETRAHEDRA_HANDEDNESS)
    edges = {}
    for p, h in zip(path, hand):
        edges.setdefault(tuple(sorted(p[1:3])), []).append(h)
    assert sorted(edges) == sorted(map(tuple, hexahedra.EDGES.tolist()))
    assert all(sorted(h) == [-1, 1] for h in edges.values())
    # r_1 r_4 is a main diagonal; each of the 4 diagonals carries six (Kuhn)
    diag = [frozenset((p[0], p[3])) for p in path]
    assert sorted(diag.count(d) for d in set(diag)) == [6, 6, 6, 6]


def test_local_jacobians_are_identity_on_unit_cube_and_affine_map():
    simp = gj.simplices(gj.HexMesh(CUBE, np.arange(8)[None]))
    M = np.array([[2.0, 0.3, -0.1], [0.2, 1.5, 0.4], [-0.3, 0.1, 0.8]])
    for X, want in ((CUBE, np.eye(3)), (CUBE @ M.T + 5.0, M)):
        A = np.swapaxes(X[simp.nodes[:, 1:]] - X[simp.nodes[:, :1]], 1, 2)
        J = A @ np.linalg.inv(simp.reference)
        np.testing.assert_allclose(J, np.broadcast_to(want, J.shape), atol=1e-14)
    np.testing.assert_allclose(simp.weight, 1.0 / 24.0)


def test_fig73_cell_degenerate_by_75_positive_by_corner_tetrahedra():
    v = fig73_cell()
    corners = hexahedra.signed_volumes(v, [np.arange(8)], hexahedra.CORNERS)[0]
    assert (corners > 0).all()                      # all 8 corner tetrahedra positive
    J = hexahedra.signed_volumes(v, [np.arange(8)])[0]
    assert (J <= 0).any()                           # (7.5) fails
    mesh = gj.HexMesh(v, np.arange(8)[None], fixed=np.ones(8, bool))
    assert not gj.is_unfolded(mesh) and gj.count_folded(mesh) == int((J <= 0).sum())
    np.testing.assert_allclose(gj.corner_jacobians(mesh)[0], J)
    # the trilinear map's Jacobian vanishes at the centre (the caption of Fig. 7.3)
    from gridjax.quality3d import trilinear_jacobian
    assert abs(np.linalg.det(trilinear_jacobian(v, np.array([0.5, 0.5, 0.5]))[0])) < 1e-12


def test_unit_cube_cell_and_a_sheared_one_are_unfolded():
    assert gj.is_unfolded(gj.HexMesh(CUBE, np.arange(8)[None]))
    sheared = CUBE + 0.4 * CUBE[:, 2:3] * np.array([1.0, 0.0, 0.0])
    m = gj.HexMesh(sheared, np.arange(8)[None])
    assert gj.is_unfolded(m) and gj.min_jacobian(m) == pytest.approx(1.0)


# -- mesh validation ------------------------------------------------------------

def test_structured_numbering_and_grid_round_trip():
    g = cube_grid(4) * np.array([1.0, 2.0, 3.0])
    g = g[:, :3, :2]                                     # (4, 3, 2, 3)
    m = gj.HexMesh.structured(g)
    assert m.shape == (4, 3, 2) and m.n_cells == 3 * 2 * 1
    np.testing.assert_array_equal(m.grid(), g)
    n = lambda i, j, k: gj.mesh.node_number3(i, j, k, m.shape) - 1   # noqa: E731
    np.testing.assert_array_equal(m.points[n(2, 3, 1)], g[1, 2, 0])
    N = gj.mesh.cell_number3(3, 2, 1, m.shape) - 1
    np.testing.assert_array_equal(m.cells[N], [n(3, 2, 1), n(4, 2, 1), n(4, 3, 1), n(3, 3, 1),
                                              n(3, 2, 2), n(4, 2, 2), n(4, 3, 2), n(3, 3, 2)])
    # default: the six faces fixed, nothing else (there is no interior here)
    assert m.fixed.all()
    m5 = gj.HexMesh.structured(cube_grid(5))
    interior = np.all((m5.points > 0) & (m5.points < 1), axis=1)
    np.testing.assert_array_equal(m5.movable, interior)
    assert gj.is_unfolded(m5) and gj.min_jacobian(m5) == pytest.approx(0.25 ** 3)


def test_validation_names_the_cell_or_node():
    m = gj.HexMesh.structured(cube_grid(3))
    cells = m.cells.copy()
    cells[5] = cells[5][[4, 5, 6, 7, 0, 1, 2, 3]]       # one cell inside out
    with pytest.raises(OrientationError, match="cell 5"):
        gj.HexMesh(m.points, cells)
    pts = m.points.copy()
    pts[7] = np.nan
    with pytest.raises(NonFiniteError, match="node 7"):
        gj.HexMesh(pts, m.cells)
    with pytest.raises(CellIndexError, match="cell 0"):
        gj.HexMesh(m.points, np.r_[[[0, 1, 2, 3, 4, 5, 6, 99]], m.cells[1:]])
    with pytest.raises(ShapeError, match="8"):
        gj.HexMesh(m.points, m.cells[:, :4])
    with pytest.raises(ShapeError, match=r"\(i\*, j\*, k\*, 3\)"):
        gj.HexMesh.structured(cube_grid(3)[..., :2])
    # a face shared by three cells: two cubes glued onto the face x = 1 of cell 0
    far = lambda x: np.array([[x, 0, 0], [x, 1, 0], [x, 0, 1], [x, 1, 1.0]])  # noqa: E731
    pts3 = np.r_[CUBE, far(2.0), far(3.0)]
    c0, c1, c2 = np.arange(8), [1, 8, 9, 2, 5, 10, 11, 6], [1, 12, 13, 2, 5, 14, 15, 6]
    with pytest.raises(TopologyError, match=r"face \(1, 2, 5, 6\) is used by 3 cells"):
        gj.HexMesh(pts3, np.array([c0, c1, c2]))


def test_inside_out_throughout_is_reversed_with_a_warning():
    m = gj.HexMesh.structured(cube_grid(3))
    rev = m.cells[:, [4, 5, 6, 7, 0, 1, 2, 3]]
    with pytest.warns(UserWarning, match="inside out"):
        m2 = gj.HexMesh(m.points, rev)
    assert gj.is_unfolded(m2)
    np.testing.assert_array_equal(np.sort(m2.cells, 1), np.sort(m.cells, 1))


# -- functionals against the book (7.2.5) and finite differences ----------------

RNG = np.random.default_rng(7)
CELL = CUBE + 0.08 * RNG.standard_normal((8, 3))
A_LIN = np.array([0.7, -0.4, 1.1])          # linear control f = a . x
C_LIN = 0.9


def _linear(x):
    return x @ jnp.asarray(A_LIN)


# one functional object per kind: the tests share their compiled programs
FUNCTIONALS = {0.0: gj.functionals.harmonic(),
               C_LIN: gj.functionals.adaptive(_linear, c_a=C_LIN, scale=False,
                                              metric="consistent")}


def _book_tet(r, t):
    """F = U/V and its derivatives (7.14) for vertex p of one path tetrahedron.

    r (4, k): r_1..r_4 in R^k (k = 4: x, y, z, c f); t (3, k): the change of r_p
    when x_p, y_p, z_p move (f moves with its node: df_p/dx_p = f_x, 7.2.5).
    Returns F and, per vertex p, (F_x, F_y, F_z) and the 3 x 3 block F_{..}.
    The derivatives of U (7.12) and V (7.13) are written out with the product
    rule from g_ij = (r_{i+1} - r_i) . (r_{j+1} - r_j) (7.11)."""
    e = np.diff(r, axis=0)                                  # e_1, e_2, e_3
    g = e @ e.T
    U = sum(g[i, i] * g[j, j] - g[i, j] ** 2 for i, j in ((0, 1), (0, 2), (1, 2)))
    W = g[0, 0] * (g[1, 1] * g[2, 2] - g[1, 2] ** 2) - g[0, 1] * (g[0, 1] * g[2, 2] - g[0, 2] * g[1, 2]) \
        + g[0, 2] * (g[0, 1] * g[1, 2] - g[1, 1] * g[0, 2])
    V = np.sqrt(W)
    F = U / V
    gi = np.linalg.inv(g)
    out = []
    for p in range(4):
        s = np.array([(p == i + 1) - (p == i) for i in range(3)], float)   # de_i/dr_p
        dg = [np.outer(s, e @ t[m]) + np.outer(e @ t[m], s) for m in range(3)]
        d2g = [[2.0 * np.outer(s, s) * (t[m] @ t[n]) for n in range(3)] for m in range(3)]
        pairs = ((0, 1), (0, 2), (1, 2))
        dU = [sum(a[i, i] * g[j, j] + g[i, i] * a[j, j] - 2 * g[i, j] * a[i, j]
                  for i, j in pairs) for a in dg]
        d2U = [[sum(d2g[m][n][i, i] * g[j, j] + dg[m][i, i] * dg[n][j, j]
                    + dg[n][i, i] * dg[m][j, j] + g[i, i] * d2g[m][n][j, j]
                    - 2 * dg[m][i, j] * dg[n][i, j] - 2 * g[i, j] * d2g[m][n][i, j]
                    for i, j in pairs) for n in range(3)] for m in range(3)]
        dW = [W * np.trace(gi @ a) for a in dg]
        d2W = [[W * (np.trace(gi @ d2g[m][n]) + np.trace(gi @ dg[m]) * np.trace(gi @ dg[n])
                     - np.trace(gi @ dg[m] @ gi @ dg[n])) for n in range(3)] for m in range(3)]
        dV = [a / (2 * V) for a in dW]
        d2V = [[d2W[m][n] / (2 * V) - dW[m] * dW[n] / (4 * V ** 3) for n in range(3)]
               for m in range(3)]
        Fm = [(dU[m] - F * dV[m]) / V for m in range(3)]                      # (7.14)
        Fmn = [[(d2U[m][n] - Fm[m] * dV[n] - Fm[n] * dV[m] - F * d2V[m][n]) / V
                for n in range(3)] for m in range(3)]
        out.append((np.array(Fm), np.array(Fmn)))
    return F, out


def _book_cell(X, a, c):
    """The book's I^h of one hexahedron (7.9 with the integrand of 7.2), its
    residual and nodal blocks, summed over the 24 path tetrahedra (weight 1/24)."""
    path = hexahedra.PATHS
    t = np.c_[np.eye(3), c * a]
    E, R, B = 0.0, np.zeros((8, 3)), np.zeros((8, 3, 3))
    for p in path:
        r = np.c_[X[p], c * (X[p] @ a)]
        F, der = _book_tet(r, t)
        E += F / 24
        for v, (Fm, Fmn) in zip(p, der):
            R[v] += Fm / 24
            B[v] += Fmn / 24
    return E, R, B


@pytest.fixture(scope="module")
def one_cell():
    return gj.HexMesh(CELL, np.arange(8)[None], fixed=np.zeros(8, bool))


@pytest.mark.parametrize("c,metric", [pytest.param(0.0, "consistent", marks=pytest.mark.slow),
                                      (C_LIN, "consistent"), (C_LIN, "frozen")])  # 0.9: the full case
def test_residual_and_blocks_equal_book_725(one_cell, c, metric):
    """7.2.5 for a linear f (grad f constant): the metric frozen at the corner
    node (as the book's algorithm) and the consistent one give the same
    numbers, those of the book's formulas."""
    F = FUNCTIONALS[c] if metric == "consistent" or c == 0.0 else \
        gj.functionals.adaptive(_linear, c_a=C_LIN, scale=False, metric="frozen")
    E, R, B = assemble.assemble(one_cell, F)
    Eb, Rb, Bb = _book_cell(CELL, A_LIN, c)
    assert E == pytest.approx(Eb, rel=1e-13)
    np.testing.assert_allclose(R, Rb, rtol=0, atol=1e-10 * np.abs(Rb).max())
    np.testing.assert_allclose(B, Bb, rtol=0, atol=1e-10 * np.abs(Bb).max())
    if c == 0.0:      # (7.8): with f = 0 the integrand is sum |cross|^2 / J
        simp = gj.simplices(one_cell)
        A = np.swapaxes(CELL[simp.nodes[:, 1:]] - CELL[simp.nodes[:, :1]], 1, 2)
        J = A @ np.linalg.inv(simp.reference)
        cof = np.linalg.det(J)[:, None, None] * np.linalg.inv(J).transpose(0, 2, 1)
        assert E == pytest.approx(np.sum((cof ** 2).sum((1, 2)) / np.linalg.det(J)) / 24,
                                  rel=1e-13)


def test_residual_and_blocks_equal_finite_differences(one_cell):
    """Five-point central differences (error O(h^4)) of the energy and of its
    gradient, for the adaptive functional whose metric moves with the nodes.
    At h = 5e-4 the stencil's error is ~2e-12 of the largest entry (1e-3: 2e-11,
    2e-3: 4e-10), so 1e-10 relative has a margin of ~50."""
    F = FUNCTIONALS[C_LIN]
    prob, spec = assemble.build(one_cell, F)
    energy = jax.jit(jax.vmap(lambda x: assemble.energy(x, prob, spec)))
    residual = jax.jit(jax.vmap(jax.grad(lambda x: assemble.energy(x, prob, spec))))
    E, R, B = assemble.assemble(one_cell, F)
    h = 5e-4
    steps = np.array([2.0, 1.0, -1.0, -2.0])
    shift = np.zeros((8, 3, 4, 8, 3))            # (vertex, coordinate, step) -> points
    for v, i in itertools.product(range(8), range(3)):
        shift[v, i, :, v, i] = steps * h
    X = jnp.asarray((CELL + shift).reshape(-1, 8, 3))
    e = np.asarray(energy(X)).reshape(8, 3, 4)
    r = np.asarray(residual(X)).reshape(8, 3, 4, 8, 3)
    stencil = lambda a: (-a[:, :, 0] + 8 * a[:, :, 1] - 8 * a[:, :, 2] + a[:, :, 3]) / (12 * h)  # noqa: E731
    Rfd = stencil(e)
    Bfd = np.stack([stencil(r)[v, :, v] for v in range(8)])      # d R_v / d x_v
    np.testing.assert_allclose(R, Rfd, rtol=0, atol=1e-10 * np.abs(R).max())
    np.testing.assert_allclose(B, Bfd, rtol=0, atol=1e-10 * np.abs(B).max())


# -- the nodal 3 x 3 solves: closed form, no LAPACK call ---------------------------

def test_small_solve_equals_lapack_and_flags_singular_blocks():
    from gridjax import small
    rng = np.random.default_rng(3)
    for d in (1, 2, 3):
        A = rng.standard_normal((50, d, d))
        B = A @ np.swapaxes(A, 1, 2) + 0.5 * np.eye(d)          # SPD, like the blocks
        r = rng.standard_normal((50, d))
        want = np.linalg.solve(B, r[..., None])[..., 0]
        np.testing.assert_allclose(np.asarray(small.solve(jnp.asarray(B), jnp.asarray(r))),
                                   want, rtol=1e-11, atol=1e-12)
    sing = jnp.asarray(np.ones((1, 3, 3)))
    assert not np.isfinite(np.asarray(small.solve(sing, jnp.ones((1, 3))))).all()


def test_3d_solver_programs_call_no_lapack(cube5):
    """jaxlib's batched LU (getrf) splits a large batch over XLA's intra-op
    threads and waits for the parts: two at once deadlocked the 3D block-Jacobi
    program on 2 cores from 25^3 on (both threads in ParallelBatchMap).  The
    nodal 3 x 3 solves are closed-form (gridjax.small.solve): no LAPACK custom
    call in the block-Jacobi chunk or in a Newton-Krylov chunk."""
    from gridjax.solvers.block_jacobi import run_chunk
    from gridjax.solvers.gradient_based import _newton_chunk
    prob, spec = assemble.build(cube5, FUNCTIONALS[0.0])
    x = jnp.asarray(cube5.points)
    a = jnp.asarray
    texts = [run_chunk.lower(x, a(0.5), prob, spec, a(4), a(0.0), a(1.0), a(0.0), a(0.5),
                             a(0.0), chunk=8).as_text(),
             _newton_chunk.lower(x, prob, spec, a(1), a(0.0), chunk=2).as_text()]
    for t in texts:
        assert "lapack" not in t.lower() and "getrf" not in t.lower()


# -- the 3D harmonic functional on the unit cube --------------------------------

@pytest.fixture(scope="module")
def cube5():
    return gj.HexMesh.structured(cube_grid(5))


def test_uniform_cube_is_a_fixed_point(cube5):
    E, R, B = assemble.assemble(cube5, FUNCTIONALS[0.0])
    assert np.abs(R).max() < 1e-12
    # ||cof(h I)||^2 / det(h I) = 3 h on every active tetrahedron (those with a
    # movable vertex; the rest are constant and dropped, end of 4.5), weight 1/24
    active = gj.simplices(cube5).active(cube5.fixed).sum()
    assert E == pytest.approx(active / 24 * 3.0 * 0.25, rel=1e-12)
    # the blocks are symmetric positive definite
    assert (np.linalg.eigvalsh(B[cube5.movable]) > 0).all()


# block_jacobi is slow here: its 3D program (~10 s to compile cold) is covered in
# the default run by test_boundary3d (the fixed and sliding 5^3 runs); newton
# stays, it is the program test_gradient_through_the_optimised_hex_grid reuses
@pytest.mark.parametrize("solver", [pytest.param("block_jacobi", marks=pytest.mark.slow),
                                    "newton"])
def test_perturbed_cube_returns_to_uniform(cube5, solver):
    rng = np.random.default_rng(0)
    p = np.array(cube5.points)
    p[cube5.movable] += 0.02 * rng.standard_normal((int(cube5.movable.sum()), 3))
    start = cube5.with_points(p)
    assert gj.is_unfolded(start)
    res = gj.optimize(start, FUNCTIONALS[0.0], solver=solver, tol=1e-10,
                      max_iter=500)
    assert res.converged
    np.testing.assert_allclose(res.mesh.points, cube5.points, atol=1e-9)
    np.testing.assert_array_equal(start.points, p)                  # input untouched
    assert np.all(np.diff(res.history["energy"]) <= 1e-12)


# each kind compiles its own 3D Newton program (~14 s CPU): e^+ is slow here (the
# default run has it through the size-adaptive and rho tests)
@pytest.mark.parametrize("kind", [pytest.param("plus", marks=pytest.mark.slow), "minus"])
def test_energy_densities_with_hexahedral_targets_return_to_their_target(cube5, kind):
    """e^+ and e^- of 9.7 through a 3D solver, each tetrahedron of (7.5) measured
    against the matching tetrahedron of its target hexahedron: with the uniform
    grid as target every density is >= 1 with equality on the target shape, so
    from a perturbed start the optimum is the uniform grid, every density 1."""
    rng = np.random.default_rng(1)
    p = np.array(cube5.points)
    p[cube5.movable] += 0.03 * rng.standard_normal((int(cube5.movable.sum()), 3))
    start = cube5.with_points(p)
    fn = gj.functionals.energy_density(target=cube5, kind=kind)
    res = gj.optimize(start, fn, solver="newton", tol=1e-10, max_iter=100)
    assert res.converged and gj.is_unfolded(res.mesh)
    np.testing.assert_allclose(res.mesh.points, cube5.points, atol=1e-9)
    V = res.mesh.points[res.mesh.cells]
    T = cube5.points[cube5.cells]
    from gridjax import quality3d
    e = {"plus": quality3d.energy_plus, "minus": quality3d.energy_minus}[kind]
    tets = V[:, hexahedra.TETRAHEDRA].reshape(-1, 4, 3)
    targets = T[:, hexahedra.TETRAHEDRA].reshape(-1, 4, 3)
    np.testing.assert_allclose(e(tets, targets), 1.0, atol=1e-12)
    assert e(start.points[start.cells][:, hexahedra.TETRAHEDRA].reshape(-1, 4, 3),
             targets).max() > 1.01


def test_gradient_through_the_optimised_hex_grid(cube5):
    """jax.grad through gj.optimize (implicit function theorem at the optimum)
    equals central differences of the optimised grid's loss."""
    top = np.isclose(cube5.points[:, 2], 1.0)
    bump = np.zeros_like(cube5.points)
    xy = cube5.points[:, :2]
    bump[top, 2] = (np.sin(np.pi * xy[:, 0]) * np.sin(np.pi * xy[:, 1]))[top]
    weight = jnp.asarray(cube5.movable * (1.0 + cube5.points[:, 0]))

    def loss(theta):
        mesh = cube5.with_points(jnp.asarray(cube5.points) + theta * bump)
        res = gj.optimize(mesh, FUNCTIONALS[0.0], solver="newton", tol=1e-12)
        return jnp.sum(weight * res.mesh.points[:, 2] ** 2)

    g = float(jax.grad(loss)(0.1))
    h = 1e-4
    fd = (float(loss(0.1 + h)) - float(loss(0.1 - h))) / (2 * h)
    assert g > 0.1 and g == pytest.approx(fd, rel=1e-6)
