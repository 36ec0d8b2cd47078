"""Chapter 8 / 9.7 quality measures of tetrahedra and hexahedra (gridjax.quality3d)."""
import itertools

import numpy as np
import pytest

import gridjax as gj
from gridjax import quality3d as q

REG = q.REGULAR[None]
SHAPE = ("radius_ratio", "mean_ratio", "mean_ratio_inverse", "solid_angle",
         "dihedral_angle", "aspect_ratio")      # [0, 1] measures, signed by V


def shape_fn(name):
    return getattr(q, name)


def positive(T):
    T = np.array(T, dtype=np.float64)
    neg = q.tet_volume(T) < 0
    T[neg] = T[neg][:, [0, 2, 1, 3]]
    return T


def random_tets(n, seed=0):
    return positive(np.random.default_rng(seed).normal(size=(n, 4, 3)))


def rotation(rng):
    Q, R = np.linalg.qr(rng.normal(size=(3, 3)))
    Q = Q * np.sign(np.diag(R))
    return Q if np.linalg.det(Q) > 0 else -Q


def random_hexes(n, amp=0.15, seed=0):
    rng = np.random.default_rng(seed)
    return q.CUBE[None] + amp * rng.normal(size=(n, 8, 3))


def flattened(eps):
    """The regular tetrahedron with its apex pushed down to height eps."""
    T = q.REGULAR.copy()
    T[3, 2] = eps
    return T[None]


# -- regular tetrahedron, degenerate limit, inversion --------------------------
def test_regular_tetrahedron_is_ideal():
    for n in SHAPE + ("edge_ratio", "energy_plus", "energy_minus"):
        assert shape_fn(n)(REG)[0] == pytest.approx(1.0, abs=1e-12), n
    assert q.condition_number(REG)[0] == pytest.approx(3.0, abs=1e-12)
    deg = np.degrees(np.arccos(1.0 / 3.0))
    assert deg == pytest.approx(70.528779365509308)
    assert q.dihedral_angle_min(REG)[0] == pytest.approx(deg)
    assert q.dihedral_angle_max(REG)[0] == pytest.approx(deg)
    # the book's constants: alpha^{-1} of 8.1.3 and 8.1.4
    assert np.sqrt(6.0) / 9.0 == pytest.approx(0.2721655, abs=1e-7)
    assert np.pi - np.arccos(-1.0 / 3.0) == pytest.approx(1.230959, abs=1e-6)


def test_degenerate_limit_goes_to_zero():
    for n in SHAPE:
        vals = [shape_fn(n)(flattened(e))[0] for e in (1e-1, 1e-3, 1e-6)]
        assert vals[0] > vals[1] > vals[2] > 0, n
        assert vals[2] < 1e-3, (n, vals)
        assert shape_fn(n)(flattened(0.0))[0] == pytest.approx(0.0, abs=1e-12), n
    assert q.dihedral_angle_min(flattened(1e-8))[0] < 1e-5
    assert q.dihedral_angle_max(flattened(1e-8))[0] == pytest.approx(180.0, abs=1e-5)
    # the edge ratio is not a shape measure (8.1.5): it stays away from 0
    assert q.edge_ratio(flattened(0.0))[0] > 0.5
    # two vertices on one point: flat, every shape measure 0 (not 0/0)
    T = q.REGULAR[None].copy()
    T[0, 1] = T[0, 0]
    for n in SHAPE:
        assert shape_fn(n)(T)[0] == pytest.approx(0.0, abs=1e-12), n
    # energies and condition number are barriers
    for f in (q.energy_plus, q.energy_minus, q.condition_number):
        assert f(flattened(1e-6))[0] > 1e3
        assert f(flattened(0.0))[0] == np.inf


def test_inverted_tetrahedron():
    T = random_tets(50, seed=3)
    mirror = T * np.array([1.0, 1.0, -1.0])          # reflected: negative volume
    assert (q.tet_volume(mirror) < 0).all()
    for n in SHAPE:
        np.testing.assert_allclose(shape_fn(n)(mirror), -shape_fn(n)(T), rtol=1e-12,
                                   err_msg=n)
        assert (shape_fn(n)(mirror) < 0).all()
    for f in (q.dihedral_angle_min, q.dihedral_angle_max, q.edge_ratio):
        np.testing.assert_allclose(f(mirror), f(T), rtol=1e-12)
    for f in (q.energy_plus, q.energy_minus, q.condition_number):
        assert (f(mirror) == np.inf).all()
    # the signed measures are continuous through the flat state
    assert q.mean_ratio(flattened(-1e-6))[0] == pytest.approx(
        -q.mean_ratio(flattened(1e-6))[0])


def test_invariance_rotation_translation_scaling_reflection():
    rng = np.random.default_rng(1)
    T = random_tets(200, seed=1)
    names = SHAPE + ("edge_ratio", "dihedral_angle_min", "dihedral_angle_max",
                     "energy_plus", "energy_minus", "condition_number")
    Q = rotation(rng)
    moved = 3.7 * T @ Q.T + rng.normal(size=3)
    refl = positive(T * np.array([-1.0, 1.0, 1.0]))   # reflected, renumbered positive
    for n in names:
        ref = shape_fn(n)(T)
        np.testing.assert_allclose(shape_fn(n)(moved), ref, rtol=1e-9, err_msg=n)
        np.testing.assert_allclose(shape_fn(n)(refl), ref, rtol=1e-9, err_msg=n)
    # and a measure does change under a non-conformal map
    stretched = T * np.array([1.0, 1.0, 2.0])
    assert np.abs(q.mean_ratio(stretched) - q.mean_ratio(T)).max() > 0.05


# -- formulas against independent computations ---------------------------------
def test_formulas_against_definitions():
    T = random_tets(300, seed=5)
    # 8.1.2: MR and MR_- by the eigenvalues of M^T M, M from the regular tet
    A = np.swapaxes(T[:, 1:] - T[:, :1], 1, 2)
    C = np.swapaxes(REG[:, 1:] - REG[:, :1], 1, 2)[0]
    M = A @ np.linalg.inv(C)
    lam = np.linalg.eigvalsh(np.swapaxes(M, 1, 2) @ M)
    np.testing.assert_allclose(q.mean_ratio(T), 3 * np.cbrt(lam.prod(1)) / lam.sum(1),
                               rtol=1e-10)
    np.testing.assert_allclose(q.mean_ratio_inverse(T),
                               3 * np.cbrt(1 / lam.prod(1)) / (1 / lam).sum(1), rtol=1e-10)
    # 8.1.1: 3 rho_in / rho_out with the circumsphere from a linear solve
    cen = np.linalg.solve(2 * (T[:, 1:] - T[:, :1]),
                          ((T[:, 1:] ** 2).sum(2) - (T[:, :1] ** 2).sum(2))[..., None])[..., 0]
    r_out = np.linalg.norm(cen - T[:, 0], axis=1)
    r_in = 3 * q.tet_volume(T) / q._face_areas(T).sum(1)
    np.testing.assert_allclose(q.radius_ratio(T), 3 * r_in / r_out, rtol=1e-8)
    # 8.1.3: solid angles by Van Oosterom and Strackee
    th = []
    for i in range(4):
        a, b, c = (T[:, j] - T[:, i] for j in range(4) if j != i)
        la, lb, lc = (np.linalg.norm(x, axis=1) for x in (a, b, c))
        num = np.abs((a * np.cross(b, c)).sum(1))
        den = (la * lb * lc + (a * b).sum(1) * lc + (a * c).sum(1) * lb
               + (b * c).sum(1) * la)
        th.append(2 * np.arctan2(num, den))
    th = np.stack(th, 1)
    np.testing.assert_allclose(q.solid_angle(T), np.sin(th / 2).min(1) * 9 / np.sqrt(6),
                               rtol=1e-9)
    assert np.allclose(th.sum(1) < 2 * np.pi, True)
    # 8.1.4: dihedral angle at edge (0, 1) from the components orthogonal to it
    e = T[:, 1] - T[:, 0]
    e = e / np.linalg.norm(e, axis=1)[:, None]
    p2, p3 = (T[:, k] - T[:, 0] for k in (2, 3))
    p2 = p2 - (p2 * e).sum(1)[:, None] * e
    p3 = p3 - (p3 * e).sum(1)[:, None] * e
    cosd = (p2 * p3).sum(1) / np.linalg.norm(p2, axis=1) / np.linalg.norm(p3, axis=1)
    np.testing.assert_allclose(q.dihedral_angles(T)[:, 0], np.arccos(cosd), rtol=1e-9)
    # the solid angle of a trirectangular corner is pi/2 (8.1.3): sin(pi/4)
    Rt = q.RIGHT[None]
    l = np.ones(3), np.full(3, np.sqrt(2.0))
    sin_half = 12 * q.tet_volume(Rt)[0] / np.sqrt(np.prod((l[0] + l[0]) ** 2 - l[1] ** 2))
    assert sin_half == pytest.approx(np.sin(np.pi / 4))


def test_equivalence_inequalities_8_1_7():
    """Definition 2 with explicit constants on 10^4 seeded random tetrahedra.

    Proven here: MR^2 <= MR_- <= MR^{1/2} (Maclaurin: sigma_2^2 >= 3 sigma_1
    sigma_3 and sigma_1^2 >= 3 sigma_2 for the eigenvalues) and
    AR >= sqrt(2/3) RR (l_max <= 2 rho_out).  The others are the equivalences
    RR ~ MR ~ SA of Liu and Joe [95] with constants measured on 10^6 tets
    (tightest ratio 1.0000001 for MR^3 <= RR <= MR^{3/4}, 1.00005 for SA^{3/2}
    <= MR, 1.00006 for SA^2 <= RR, 0.571 for SA / MR^3)."""
    T = random_tets(10_000, seed=8)
    rr, mr, sa = q.radius_ratio(T), q.mean_ratio(T), q.solid_angle(T)
    mi, ar = q.mean_ratio_inverse(T), q.aspect_ratio(T)
    tol = 1e-12
    for v in (rr, mr, sa, mi, ar):
        assert (v > 0).all() and (v <= 1 + tol).all()
    assert (mr ** 2 <= mi + tol).all() and (mi <= np.sqrt(mr) + tol).all()
    assert (np.sqrt(2 / 3) * rr <= ar + tol).all() and (ar <= np.sqrt(rr) + tol).all()
    assert (mr ** 3 <= rr + tol).all() and (rr <= mr ** 0.75 + tol).all()
    assert (sa ** 2 <= rr + tol).all() and (sa ** 1.5 <= mr + tol).all()
    assert (sa <= mr ** 0.75 + tol).all() and (sa >= 0.5 * mr ** 3).all()
    # the bounds are not vacuous: some tets come close to them
    assert (rr / mr ** 3).min() < 1.05 and (mi / mr ** 2).min() < 1.2


def test_energies_condition_number_9_7():
    T = random_tets(10_000, seed=9)
    ep, em, k = q.energy_plus(T), q.energy_minus(T), q.condition_number(T)
    np.testing.assert_allclose(k ** 2, 9 * ep * em, rtol=1e-10)
    assert (9 * em ** 1.5 <= k ** 2 * (1 + 1e-12)).all()
    assert (k ** 2 <= 9 * ep ** 3 * (1 + 1e-12)).all()
    assert (ep >= 1 - 1e-12).all() and (em >= 1 - 1e-12).all() and (k >= 3 - 1e-12).all()
    np.testing.assert_allclose(ep, 1 / q.mean_ratio(T), rtol=1e-10)
    np.testing.assert_allclose(em, 1 / q.mean_ratio_inverse(T), rtol=1e-10)
    # 8.5: MR^3 <= 1/CN^2 = MR MR_- <= MR_-^{3/2}, CN = k / 3
    mr, mi = 1 / ep, 1 / em
    cn2 = (3 / k) ** 2
    np.testing.assert_allclose(cn2, mr * mi, rtol=1e-10)
    assert (mr ** 3 <= cn2 * (1 + 1e-12)).all() and (cn2 <= mi ** 1.5 * (1 + 1e-12)).all()
    # k against numpy's Frobenius condition number of M = A C^{-1}
    M = q._target_map(T[:50], None)
    np.testing.assert_allclose(k[:50], np.linalg.cond(M, "fro"), rtol=1e-9)


def test_targets():
    rng = np.random.default_rng(4)
    T = random_tets(100, seed=4)
    # a rotated, scaled, translated regular target is the default
    reg = 2.5 * q.REGULAR @ rotation(rng).T + 1.0
    np.testing.assert_allclose(q.energy_plus(T, reg), q.energy_plus(T), rtol=1e-10)
    # each cell as its own target: ideal
    np.testing.assert_allclose(q.energy_plus(T, T), 1.0, rtol=1e-10)
    np.testing.assert_allclose(q.energy_minus(T, T), 1.0, rtol=1e-10)
    np.testing.assert_allclose(q.condition_number(T, T), 3.0, rtol=1e-10)
    # right-angled target (9.7): (1/3) sum r_i^2 / V^{2/3}, (1/3) sum |r_i x r_j|^2 / V^{4/3}
    r = T[:, 1:] - T[:, :1]
    V = 6 * q.tet_volume(T)                              # the triple volume
    cr = sum((np.cross(r[:, i], r[:, j]) ** 2).sum(1) for i, j in ((0, 1), (1, 2), (2, 0)))
    np.testing.assert_allclose(q.energy_plus(T, q.RIGHT), (r ** 2).sum((1, 2)) / 3 / V ** (2 / 3),
                               rtol=1e-10)
    np.testing.assert_allclose(q.energy_minus(T, q.RIGHT), cr / 3 / V ** (4 / 3), rtol=1e-10)
    with pytest.raises(ValueError):
        q.energy_plus(T, np.zeros((3, 4, 3)))


# -- misprints ----------------------------------------------------------------
def test_misprinted_formulas():
    # 9.7: sum of squared edges / (12 V^{2/3}) with the triple volume: 0.630
    assert q.mean_ratio_misprinted_energy(REG)[0] == pytest.approx(2 ** (-2 / 3))
    assert q.mean_ratio_misprinted_energy(REG)[0] == pytest.approx(0.630, abs=5e-4)
    T = random_tets(100, seed=6)
    l2 = (q._lengths(T) ** 2).sum(1)
    V = 6 * q.tet_volume(T)
    corrected = l2 / (6 * 2 ** (1 / 3) * V ** (2 / 3))
    np.testing.assert_allclose(corrected, q.energy_plus(T), rtol=1e-10)
    l2r = (q._lengths(REG) ** 2).sum(1)
    assert (l2r / (6 * 2 ** (1 / 3) * (6 * q.tet_volume(REG)) ** (2 / 3)))[0] \
        == pytest.approx(1.0)
    # 8.1.2: the printed MR_- = 4 (3V)^{4/3} / sum s^2 is 4/3 on the regular tet
    s2 = (q._face_areas(REG) ** 2).sum(1)
    assert (4 * (3 * q.tet_volume(REG)) ** (4 / 3) / s2)[0] == pytest.approx(4 / 3)
    # 8.5 with (3V): 0.630, 0.397, 1/4 on the unit-cube corner; with (6V): 1
    R = q.RIGHT[None]
    v = q.tet_volume(R)[0]
    l2, s2 = 3.0, 3 * 0.5 ** 2
    assert 3 * (3 * v) ** (2 / 3) / l2 == pytest.approx(0.630, abs=5e-4)
    assert 3 * (3 * v) ** (4 / 3) / (4 * s2) == pytest.approx(0.397, abs=5e-4)
    assert 9 * (3 * v) ** 2 / (4 * l2 * s2) == pytest.approx(0.25)
    assert 3 * (6 * v) ** (2 / 3) / l2 == pytest.approx(1.0)
    assert 3 * (6 * v) ** (4 / 3) / (4 * s2) == pytest.approx(1.0)
    assert q.hex_mean_ratio(q.CUBE[None])[0] == pytest.approx(1.0)
    assert q.hex_mean_ratio_inverse(q.CUBE[None])[0] == pytest.approx(1.0)


# -- hexahedra: the trilinear map (8.2) ------------------------------------------
def test_trilinear_map_and_jacobian():
    H = random_hexes(20, amp=0.25, seed=1)
    np.testing.assert_allclose(q.trilinear_map(H, q.CUBE), H, atol=1e-14)
    rng = np.random.default_rng(2)
    p = rng.random((7, 3))
    J = q.trilinear_jacobian(H, p)                      # (20, 7, 3, 3)
    h = 1e-6
    for i in range(3):
        d = np.zeros(3)
        d[i] = h
        fd = (q.trilinear_map(H, p + d) - q.trilinear_map(H, p - d)) / (2 * h)
        np.testing.assert_allclose(J[..., i], fd, atol=1e-8)
    np.testing.assert_allclose(q.hex_jacobian(H, p), np.linalg.det(J), rtol=1e-10)
    # 8.3: det g = J^2, g^{ij} the inverse
    g = q.hex_metric(H, p)
    np.testing.assert_allclose(np.linalg.det(g), q.hex_jacobian(H, p) ** 2, rtol=1e-9)
    np.testing.assert_allclose(q.contravariant_metric(g) @ g, np.broadcast_to(np.eye(3), g.shape),
                               atol=1e-9)
    # corner tetrahedra: det = J at the corner; the unit cube gives 1 everywhere
    np.testing.assert_allclose(q.hex_corner_jacobians(H), q.hex_jacobian(H, q.CUBE),
                               rtol=1e-10)
    np.testing.assert_allclose(q.hex_corner_jacobians(q.CUBE[None]), 1.0)
    np.testing.assert_allclose(q.hex_jacobian(q.CUBE[None], p), 1.0)


def test_jacobian_is_the_alpha_combination_of_the_64_products():
    """8.2 with the weight corrected to (1-xi_2)^{1-n} xi_2^n."""
    H = random_hexes(10, amp=0.3, seed=3)
    _, P = q.hex_sufficient_condition(H, return_products=True)
    rng = np.random.default_rng(3)
    pts = rng.random((5, 3))

    def a(x, i):
        return (1 - x) ** (1 - i) * x ** i
    for x1, x2, x3 in pts:
        J = 0.0
        Jbook = 0.0
        for i, j, k, l, m, n in itertools.product((0, 1), repeat=6):
            w = a(x2, i) * a(x3, j) * a(x1, k) * a(x3, l) * a(x1, m)
            J = J + w * a(x2, n) * P[:, i, j, k, l, m, n]
            Jbook = Jbook + w * (1 - x2) ** (1 - n) * x3 ** n * P[:, i, j, k, l, m, n]
        np.testing.assert_allclose(J, q.hex_jacobian(H, [x1, x2, x3]), rtol=1e-10)
        assert np.abs(Jbook - J).max() > 1e-3             # the printed weight is wrong


def test_sufficient_condition():
    assert q.hex_sufficient_condition(q.CUBE[None])[0]
    assert q.hex_sufficient_condition(random_hexes(50, amp=0.05, seed=4)).all()
    # the corner Jacobians are among the 64 products
    H = random_hexes(30, amp=0.3, seed=5)
    ok, P = q.hex_sufficient_condition(H, return_products=True)
    np.testing.assert_allclose(P[:, 0, 0, 0, 0, 0, 0], q.hex_corner_jacobians(H)[:, 0])
    # a hex with a folded corner fails; where it holds J > 0 at random points
    bad = q.CUBE.copy()
    bad[6] = [0.2, 0.2, 0.2]
    assert not q.hex_sufficient_condition(bad[None])[0]
    pts = np.random.default_rng(6).random((200, 3))
    assert (q.hex_jacobian(H[ok], pts) > 0).all()
    # sufficient, not necessary: some hexes with all corner J > 0 fail it
    H = random_hexes(400, amp=0.35, seed=7)
    pos = (q.hex_corner_jacobians(H) > 0).all(1)
    assert (pos & ~q.hex_sufficient_condition(H)).any()


def test_second_derivatives():
    H = random_hexes(10, amp=0.3, seed=8)
    p = np.random.default_rng(8).random((4, 3))
    d2 = q.hex_second_derivatives(H, p)
    h = 1e-6
    for n, (i, j) in enumerate(((0, 1), (0, 2), (1, 2))):
        d = np.zeros(3)
        d[j] = h
        fd = (q.trilinear_jacobian(H, p + d)[..., i]
              - q.trilinear_jacobian(H, p - d)[..., i]) / (2 * h)
        np.testing.assert_allclose(d2[..., n], fd, atol=1e-8)
    # the printed r_uv (with the spurious factors v) differs
    r = H[:, q.HEX_IJK]
    u, v, w = p[0]
    book = (-v * (1 - w) * (r[:, 1, 0, 0] - r[:, 0, 0, 0])
            + (1 - w) * (r[:, 1, 1, 0] - r[:, 0, 1, 0])
            + w * (r[:, 1, 1, 1] - r[:, 0, 1, 1]) - v * w * (r[:, 1, 0, 1] - r[:, 0, 0, 1]))
    assert np.abs(book - d2[:, 0, :, 0]).max() > 1e-3


# -- hexahedra: measures (8.4, 8.5) -------------------------------------------------
def test_cube_is_ideal_and_measures_invariant():
    ideal = q.hex_measures(q.CUBE[None])
    for n, v in ideal.items():
        assert v[0] == pytest.approx(q.IDEAL[n][0], abs=1e-12), n
    rng = np.random.default_rng(9)
    H = random_hexes(40, amp=0.12, seed=9)
    moved = 0.3 * H @ rotation(rng).T + rng.normal(size=3)
    a, b = q.hex_measures(H), q.hex_measures(moved)
    for n in a:
        np.testing.assert_allclose(b[n], a[n], rtol=1e-8, atol=1e-12, err_msg=n)
    for n in ("radius_ratio", "mean_ratio", "solid_angle", "aspect_ratio", "edge_ratio"):
        assert (a[n] < 1).all() and (a[n] > 0).all(), n
    assert (a["condition_number"] > 3).all() and (a["warping"] > 0).all()


def test_hex_measures_degenerate_limit():
    """The cube flattened to height eps: the shape measures of the hexahedron go to
    0 with eps (and are 0 at eps = 0), its energies and condition number blow up
    (+inf when flat), its dihedral angles stay right angles (the faces stay
    orthogonal); a cube with one vertex pushed onto the opposite face's plane
    degenerates its corner tetrahedron there."""
    def flat(e):
        return q.CUBE[None] * np.array([1.0, 1.0, e])
    for n in ("radius_ratio", "mean_ratio", "solid_angle", "aspect_ratio"):
        vals = [q.hex_measures(flat(e), [n])[n][0] for e in (1e-1, 1e-3, 1e-6)]
        assert vals[0] > vals[1] > vals[2] > 0, (n, vals)
        assert vals[2] < 1e-3, (n, vals)
        assert q.hex_measures(flat(0.0), [n])[n][0] == pytest.approx(0.0, abs=1e-12), n
    for n in ("energy_plus", "condition_number", "conformality"):
        assert q.hex_measures(flat(1e-6), [n])[n][0] > 1e3, n
        assert q.hex_measures(flat(0.0), [n])[n][0] == np.inf, n
    pushed = q.CUBE[None].copy()
    pushed[0, 0] = [0.5, 0.5, 1.0]          # vertex 0 onto the plane of the top face
    m = q.hex_measures(pushed, ["mean_ratio", "energy_plus"])
    assert m["mean_ratio"][0] < 1e-12 and m["energy_plus"][0] == np.inf


def test_hex_curvilinear_measures():
    # a box a x b x c: orthogonal, flat, aspect ratio 6 / Q
    box = q.CUBE[None] * np.array([1.0, 2.0, 4.0])
    m = q.hex_measures(box)
    Q = 1 / 4 + 4 + 1 / 16 + 16 + 1 / 4 + 4
    assert m["aspect_ratio"][0] == pytest.approx(6 / Q)
    assert m["skewness"][0] == pytest.approx(0.0, abs=1e-15)
    assert m["orthogonality"][0] == pytest.approx(0.0, abs=1e-7)
    assert m["warping"][0] == pytest.approx(0.0, abs=1e-15)
    assert m["dihedral_angle_min"][0] == pytest.approx(90.0)
    # a prism over a parallelogram sheared by phi: orthogonality sin(phi) as in 2D
    phi = np.radians(20.0)
    S = np.array([[1.0, np.sin(phi), 0.0], [0.0, np.cos(phi), 0.0], [0.0, 0.0, 1.0]])
    prism = q.CUBE[None] @ S.T
    m = q.hex_measures(prism)
    assert m["orthogonality"][0] == pytest.approx(np.sin(phi))
    assert m["skewness"][0] == pytest.approx(np.sin(phi) ** 2 / 3)
    assert m["dihedral_angle_min"][0] == pytest.approx(70.0)
    assert m["dihedral_angle_max"][0] == pytest.approx(110.0)
    quad = gj.QuadMesh(np.array([[0, 0], [1, 0], [1 + np.sin(phi), np.cos(phi)],
                                 [np.sin(phi), np.cos(phi)]]), np.array([[0, 1, 2, 3]]))
    assert gj.quality.orthogonality(quad)[0] == pytest.approx(m["orthogonality"][0])
    # conformality (8.4.4, corrected) is e^+ with the cube as target at the corners
    H = random_hexes(20, amp=0.15, seed=10)
    corner_e = np.stack([q.energy_plus(np.concatenate([H[:, [k]], H[:, list(q.HEX_CORNERS[k, 1:])]],
                                                      axis=1), q.RIGHT) for k in range(8)], 1)
    gk = q.hex_metric(H, q.CUBE)
    np.testing.assert_allclose(q.metric_conformality(gk, 2), corner_e, rtol=1e-10)
    # e^- for kind 1; the corrected Q_cf,2 is scale invariant, the printed one is not
    g = q.hex_metric(H, [0.3, 0.6, 0.2])
    np.testing.assert_allclose(q.metric_conformality(4 * g), q.metric_conformality(g), rtol=1e-12)
    np.testing.assert_allclose(q.metric_conformality(4 * g, 1), q.metric_conformality(g, 1),
                               rtol=1e-12)
    printed = lambda g: np.linalg.det(g) ** (-2 / 3) * np.trace(g, axis1=-2, axis2=-1)  # noqa
    assert not np.allclose(printed(4 * g), printed(g))
    # Hadamard: Q_o,1, Q_o,2 >= 1; skewness kinds are 0 on orthogonal metrics
    for k in (1, 2):
        assert (q.metric_orthogonality(g, k) >= 1 - 1e-12).all()
    for k in (1, 2, 3, 4):
        assert q.metric_skewness(np.diag([1.0, 2.0, 3.0]), k) == 0
        assert (q.metric_skewness(g, k) > 0).all()
    # folded corner: conformality inf, condition number inf, mean ratio negative
    bad = q.CUBE.copy()
    bad[6] = [0.2, 0.2, 0.2]
    m = q.hex_measures(bad[None])
    assert m["conformality"][0] == np.inf and m["condition_number"][0] == np.inf
    assert m["mean_ratio"][0] < 0


def test_warping():
    # planar faces: the cube and any affine image of it; 2D quads
    A = np.random.default_rng(11).normal(size=(3, 3)) + 3 * np.eye(3)
    assert np.abs(q.hex_face_warping((q.CUBE @ A.T)[None])).max() < 1e-12
    assert (q.quad_warping(np.random.default_rng(1).random((5, 4, 2))) == 0).all()
    flat3d = np.array([[0, 0, 0], [2, 0, 0], [2.5, 1, 0], [0.2, 1.3, 0]]) @ A.T
    assert q.quad_warping(flat3d)[0] == pytest.approx(0.0, abs=1e-12)
    # a twisted face: h / (1 + h^2/2)^{3/4}, only on the faces through the vertex
    for h in (0.01, 0.3):
        sq = np.array([[0, 0, 0], [1, 0, 0], [1, 1, h], [0, 1, 0]])
        assert q.quad_warping(sq)[0] == pytest.approx(h / (1 + h * h / 2) ** 0.75)
    H = q.CUBE.copy()
    H[6, 0] += 0.2          # vertex 6 leaves the plane x = 1, stays in z = 1 and y = 1
    w = q.hex_face_warping(H[None])[0]
    assert w[1] == pytest.approx(0.0, abs=1e-14) and w[4] == pytest.approx(0.0, abs=1e-14)
    assert w[3] > 0.05 and (w[[0, 2, 5]] == 0).all()
    # the book's curvature measures (8.4.5) vanish for an affine hex, not a twisted one
    p = [0.5, 0.5, 1.0]
    assert q.hex_curvature_warping((q.CUBE @ A.T)[None], p, 1)[0] == pytest.approx(0, abs=1e-20)
    T = q.CUBE.copy()
    T[6, 2] += 0.3
    assert q.hex_curvature_warping(T[None], p, 2)[0] > 1e-3
    assert q.hex_curvature_warping(T[None], [0.3, 0.5, 1.0], 1)[0] > 1e-6


# -- gridjax.quality on 3D meshes ------------------------------------------------------
def cube_tets():
    """The unit cube split into the 6 Kuhn tetrahedra along its diagonal 0-6."""
    idx = {tuple(c.astype(int)): i for i, c in enumerate(q.CUBE)}
    cells = []
    for perm in itertools.permutations(range(3)):
        p = np.zeros(3, int)
        c = [idx[tuple(p)]]
        for a in perm:
            p = p.copy()
            p[a] = 1
            c.append(idx[tuple(p)])
        cells.append(c)
    cells = np.array(cells)
    neg = q.tet_volume(q.CUBE[cells]) < 0
    cells[neg] = cells[neg][:, [0, 2, 1, 3]]
    return gj.TetMesh(q.CUBE.copy(), cells)


def test_tetmesh_report():
    mesh = cube_tets()
    names = gj.quality.names(mesh)
    for n in ("radius_ratio", "mean_ratio", "solid_angle", "dihedral_angle_min",
              "dihedral_angle_max", "edge_ratio", "aspect_ratio", "condition_number"):
        assert n in names
    ms = gj.quality.measures(mesh)
    assert set(ms) == set(names) and all(v.shape == (6,) and v.dtype == np.float64
                                         for v in ms.values())
    np.testing.assert_allclose(ms["dihedral_angle_min"], 45.0)
    np.testing.assert_allclose(ms["dihedral_angle_max"], 90.0)
    np.testing.assert_allclose(ms["edge_ratio"], 1 / np.sqrt(3))
    np.testing.assert_allclose(ms["mean_ratio"], 12 * (9 / 36) ** (1 / 3) / 10)
    rep = gj.quality.report(mesh)
    assert rep["cell_type"] == "tetra" and rep["cells"] == 6 and rep["folded_cells"] == 0
    assert rep["min_jacobian"] == pytest.approx(1.0)
    assert set(rep["measures"]) == set(names)
    text = gj.quality.format_report(rep)
    assert "radius_ratio" in text and "70.5288" in text
    assert list(gj.quality.measures(mesh, "mean_ratio")) == ["mean_ratio"]
    with pytest.raises(gj.errors.ShapeError):
        gj.quality.measures(mesh, "orthogonality")
    # 2D names unchanged
    assert gj.quality.names() == list(gj.quality.NAMES)


def test_hexmesh_report():
    HexMesh = getattr(gj, "HexMesh", None)
    if HexMesh is None:
        pytest.skip("gj.HexMesh not available yet")
    g = np.stack(np.meshgrid(np.linspace(0, 2, 3), np.linspace(0, 1, 2), np.linspace(0, 1, 2),
                             indexing="ij"), axis=-1)
    mesh = HexMesh.structured(g)
    assert mesh.cell_type == "hexahedron"
    ms = gj.quality.measures(mesh)
    assert set(ms) == set(q.HEX_NAMES)
    for n, v in ms.items():
        np.testing.assert_allclose(v, q.IDEAL[n][0], atol=1e-12, err_msg=n)
    rep = gj.quality.report(mesh)
    assert rep["folded_cells"] == 0 and "condition_number" in rep["measures"]
    assert "warping" in gj.quality.format_report(rep)
