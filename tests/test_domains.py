"""Tests of gridjax.domains: sides, transfinite interpolation, named regions,
contours (book 4.1 for Prokopov's map; TFI itself is not in the book)."""
import numpy as np
import pytest

import gridjax as gj
from gridjax import domains as D
from gridjax.errors import BoundaryError, GridError, NonFiniteError, ShapeError

REQUIRED = ["square", "prokopov", "step", "quarter_annulus", "swan", "swan3", "horseshoe",
            "tie", "horn", "chevron", "dome", "plow", "shell", "annulus", "airfoil"]
ROACHE = ["swan", "horseshoe", "tie", "horn", "chevron", "dome", "plow", "shell",
          "annulus", "airfoil"]


def unit_grid(si, sj):
    xi, eta = np.meshgrid(si, sj, indexing="ij")
    return np.stack([xi, eta], axis=-1)


def shoelace(p):
    x, y = p[:, 0], p[:, 1]
    return 0.5 * float((x * np.roll(y, -1) - np.roll(x, -1) * y).sum())


def arc_positions(nodes, verts):
    """Arc length of each node along the polyline ``verts``, found geometrically
    (a segment the node lies on, plus the distance from its first vertex; where
    the polyline passes a point twice, e.g. the airfoil's cut, the first position
    not behind the previous node's)."""
    a, b = verts[:-1], verts[1:]
    cum = np.concatenate([[0.0], np.cumsum(np.hypot(*(b - a).T))])
    d = b - a
    t = ((nodes[:, None] - a[None]) * d[None]).sum(-1) / (d * d).sum(-1)[None]
    t = np.clip(t, 0.0, 1.0)
    foot = a[None] + t[..., None] * d[None]
    dist = np.hypot(*(nodes[:, None] - foot).transpose(2, 0, 1))
    tol = 1e-12 * np.ptp(verts, axis=0).max()
    pos = cum[None, :-1] + t * (cum[1:] - cum[:-1])[None]
    out, prev = [], -np.inf
    for k in range(len(nodes)):
        ok = (dist[k] <= tol) & (pos[k] >= prev - tol)
        assert ok.any(), f"node {k} is not on the side"
        prev = pos[k][ok].min()
        out.append(prev)
    return np.array(out), cum[-1]


# -- TFI exactness -------------------------------------------------------------

def test_tfi_reproduces_unit_square_exactly():
    g = D.structured("square", (11, 7)).grid()
    np.testing.assert_allclose(g, unit_grid(np.linspace(0, 1, 11), np.linspace(0, 1, 7)),
                               rtol=0, atol=1e-15)
    si = np.linspace(0, 1, 9) ** 2
    sj = np.sin(np.linspace(0, np.pi / 2, 6))
    sj[-1] = 1.0
    g = D.tfi(D.get("square"), (9, 6), spacing=(si, sj)).grid()
    np.testing.assert_allclose(g, unit_grid(si, sj), rtol=0, atol=1e-15)


@pytest.mark.parametrize("analytic", [False, True])
def test_tfi_reproduces_affine_image_exactly(analytic):
    A = np.array([[2.0, 0.7], [-0.4, 1.5]])
    b = np.array([3.0, -1.0])
    f = lambda xi, eta: np.stack([xi, eta], -1) @ A.T + b  # noqa: E731
    if analytic:
        sides = [lambda t: f(t, 0 * t), lambda t: f(1 + 0 * t, t),
                 lambda t: f(t, 1 + 0 * t), lambda t: f(0 * t, t)]
    else:
        c00, c10, c11, c01 = f(0., 0.), f(1., 0.), f(1., 1.), f(0., 1.)
        sides = [np.array([c00, c10]), np.array([c10, c11]), np.array([c01, c11]),
                 np.array([c00, c01])]
    si, sj = np.linspace(0, 1, 13), np.linspace(0, 1, 8)
    g = D.tfi(sides, (13, 8)).grid()
    np.testing.assert_allclose(g, f(*np.meshgrid(si, sj, indexing="ij")), rtol=0, atol=1e-12)
    si2 = np.linspace(0, 1, 13) ** 1.5
    g = D.tfi(sides, (13, 8), spacing=(si2, None)).grid()
    np.testing.assert_allclose(g, f(*np.meshgrid(si2, sj, indexing="ij")), rtol=0, atol=1e-12)


def test_tfi_native_reproduces_prokopov_map():
    # the Coons patch reproduces a(xi) + b(eta) + c xi eta, hence Prokopov's map
    m = D.structured("prokopov", (21, 17), spacing="native")
    np.testing.assert_allclose(m.grid(), D.mapped("prokopov", (21, 17)).grid(),
                               rtol=0, atol=1e-14)


@pytest.mark.parametrize("name", REQUIRED)
def test_corners_exact_and_boundary_fixed(name):
    dom = D.get(name)
    for spacing in ("arc", "native"):
        m = D.structured(name, (17, 13), spacing=spacing)
        g = m.grid()
        got = np.stack([g[0, 0], g[-1, 0], g[-1, -1], g[0, -1]])
        assert np.array_equal(got, dom.corners)
        edge = np.zeros((17, 13), bool)
        edge[[0, -1], :] = edge[:, [0, -1]] = True
        assert np.array_equal(m.fixed, edge.T.ravel())


def _on_polyline(nodes, verts):
    arc_positions(nodes, verts)   # asserts the distance


@pytest.mark.parametrize("name", ROACHE + ["step", "square"])
def test_boundary_nodes_on_polyline_sides(name):
    dom = D.get(name)
    for spacing in ("arc", "native"):
        g = D.structured(name, (23, 19), spacing=spacing).grid()
        for nodes, side in [(g[:, 0], dom.bottom), (g[-1, :], dom.right),
                            (g[:, -1], dom.top), (g[0, :], dom.left)]:
            _on_polyline(nodes, side.points)


def test_boundary_nodes_on_analytic_sides():
    g = D.structured("quarter_annulus", (15, 21)).grid()
    np.testing.assert_allclose(np.hypot(*g[:, :, :].T).T[:, [0]].ravel(), 1 + np.linspace(0, 1, 15),
                               atol=1e-14)
    np.testing.assert_allclose(np.hypot(*g[0].T), 1.0, atol=1e-14)
    np.testing.assert_allclose(np.hypot(*g[-1].T), 2.0, atol=1e-14)
    np.testing.assert_allclose(g[:, -1, 0], 0.0, atol=1e-14)
    # equal arc length on the arcs: equal angles (to the table's accuracy)
    ang = np.arctan2(g[-1, :, 1], g[-1, :, 0])
    np.testing.assert_allclose(np.diff(ang), np.pi / 40, rtol=1e-6)
    # swan3: top is y = 1 - 3x + 3x^2 exactly
    for spacing in ("arc", "native"):
        top = D.structured("swan3", (41, 41), spacing=spacing).grid()[:, -1]
        np.testing.assert_allclose(top[:, 1], 1 - 3 * top[:, 0] + 3 * top[:, 0] ** 2,
                                   atol=1e-14)
    # prokopov: bottom is the image of eta = 0: y = xi/2, x = xi^2/2 - 2 xi/3
    g = D.structured("prokopov", (41, 41)).grid()
    xi = 2 * g[:, 0, 1]
    np.testing.assert_allclose(g[:, 0, 0], xi ** 2 / 2 - 2 * xi / 3, atol=1e-14)
    eta = 1.5 * (g[-1, :, 1] - 0.5)          # right: xi = 1, y = 1/2 + 2 eta/3
    np.testing.assert_allclose(g[-1, :, 0], (1 - eta ** 2) / 2 - 2 / 3, atol=1e-14)


@pytest.mark.parametrize("name", ROACHE + ["step"])
def test_arc_length_spacing_equal(name):
    dom = D.get(name)
    g = D.structured(name, (41, 33), spacing="arc").grid()
    for nodes, side in [(g[:, 0], dom.bottom), (g[-1, :], dom.right),
                        (g[:, -1], dom.top), (g[0, :], dom.left)]:
        s, total = arc_positions(nodes, side.points)
        h = np.diff(s)
        np.testing.assert_allclose(h, total / (len(nodes) - 1), rtol=1e-12)


def test_user_spacing_puts_nodes_at_arc_fractions():
    dom = D.get("tie")
    si = np.linspace(0, 1, 21) ** 2
    sj = np.linspace(0, 1, 11) ** 0.5
    g = D.tfi(dom, (21, 11), spacing=(si, sj)).grid()
    s, total = arc_positions(g[:, 0], dom.bottom.points)
    np.testing.assert_allclose(s / total, si, rtol=0, atol=1e-12)
    s, total = arc_positions(g[-1, :], dom.right.points)
    np.testing.assert_allclose(s / total, sj, rtol=0, atol=1e-12)


def test_spacing_validation():
    with pytest.raises(ShapeError, match="increase"):
        D.tfi("square", (5, 5), spacing=([0, .5, .4, .8, 1], None))
    with pytest.raises(ShapeError, match="shape"):
        D.tfi("square", (5, 5), spacing=(np.linspace(0, 1, 4), None))
    with pytest.raises(ShapeError, match="from 0 to 1"):
        D.tfi("square", (5, 5), spacing=(np.linspace(0, .9, 5), None))
    with pytest.raises(ValueError):
        D.tfi("square", (5, 5), spacing="bogus")
    with pytest.raises(ShapeError):
        D.tfi("square", (1, 5))


def test_native_spacing_follows_file_points():
    # at i* = 20 points per side the native nodes are the file's points
    dom = D.get("horseshoe")
    g = D.structured("horseshoe", (20, 20), spacing="native").grid()
    np.testing.assert_array_equal(g[:, -1], dom.top.points)
    np.testing.assert_array_equal(g[:, 0], dom.bottom.points)


# -- Prokopov (book 4.1) ---------------------------------------------------------

def test_prokopov_jacobian_formula_and_sign():
    rng = np.random.default_rng(0)
    xi, eta = rng.uniform(0, 1, 200), rng.uniform(0, 1, 200)
    h = 1e-6
    f = D.prokopov_map
    dxi = (f(xi + h, eta) - f(xi - h, eta)) / (2 * h)
    deta = (f(xi, eta + h) - f(xi, eta - h)) / (2 * h)
    jfd = dxi[:, 0] * deta[:, 1] - deta[:, 0] * dxi[:, 1]
    np.testing.assert_allclose(D.prokopov_jacobian(xi, eta), jfd, rtol=0, atol=1e-8)
    # J < 0 on eta = 0, 1/3 < xi < 2/3; > 0 elsewhere on samples
    s = np.linspace(1 / 3, 2 / 3, 52)[1:-1]
    assert (D.prokopov_jacobian(s, 0 * s) < 0).all()
    assert abs(D.prokopov_jacobian(0.5, 0.0) + 1 / 36) < 1e-15
    assert (D.prokopov_jacobian(xi, 0.06 + 0.94 * eta) > 0).all()
    xo = np.concatenate([rng.uniform(0, 0.33, 100), rng.uniform(0.67, 1, 100)])
    assert (D.prokopov_jacobian(xo, eta) > 0).all()
    dom = D.get("prokopov")
    assert dom.mapping is D.prokopov_map
    # the map itself folds (Fig. 4.1), next to the bottom side
    m = D.mapped("prokopov", (41, 41))
    assert gj.count_folded(m) > 0
    bad = gj.folded_cells(m)
    assert (m.points[m.cells[bad]][..., 1].max() < 0.5)   # near the image of eta = 0


# -- folding of the TFI grids at 41 x 41 -------------------------------------------

@pytest.mark.parametrize("name", ["swan3", "tie"])
def test_tfi_folds(name):
    for spacing in (None, "arc", "native"):
        m = D.structured(name, (41, 41), spacing=spacing)
        assert gj.count_folded(m) > 0
        assert not gj.is_unfolded(m)
    assert D.get(name).folds()


@pytest.mark.parametrize("name", ["square", "quarter_annulus", "swan", "annulus"])
def test_tfi_does_not_fold(name):
    for spacing in ("arc", "native"):
        m = D.structured(name, (41, 41), spacing=spacing)
        assert gj.count_folded(m) == 0
        assert gj.min_jacobian(m) > 0
    assert not D.get(name).folds()


def test_numpy_corner_jacobians_match_cells():
    for name in ("tie", "swan3", "prokopov"):
        m = D.structured(name, (41, 41))
        j = D.corner_jacobians_grid(m.grid())
        assert int((j <= 0).sum()) == gj.count_folded(m)
        np.testing.assert_allclose(np.sort(j.ravel()), np.sort(gj.corner_jacobians(m).ravel()),
                                   rtol=1e-12, atol=1e-15)


# -- registry --------------------------------------------------------------------

def test_names_and_structured():
    assert set(REQUIRED) <= set(D.names())
    for name in D.names(dim=2):
        dom = D.get(name)
        assert isinstance(dom, D.Domain) and dom.name == name
        assert dom.signed_area() > 0
        for shape in ((11, 11), (41, 41)):
            m = D.structured(name, shape)
            assert isinstance(m, gj.QuadMesh) and m.shape == shape
            assert np.isfinite(m.points).all()
    with pytest.raises(KeyError):
        D.get("no_such_domain")


@pytest.mark.parametrize("name", ROACHE)
def test_roache_files_corner_convention(name):
    p = D.contour(name)
    assert np.array_equal(p[0], p[-1]) and shoelace(p[:-1]) > 0
    dom = D.get(name)
    # corners are vertices of the file where the contour turns sharply
    ring = p[:-1]
    d = np.diff(np.vstack([ring[-1:], ring, ring[:1]]), axis=0)
    turn = np.degrees(np.arctan2(d[:-1, 0] * d[1:, 1] - d[:-1, 1] * d[1:, 0],
                                 (d[:-1] * d[1:]).sum(1)))
    for c in dom.corners:
        k = np.flatnonzero((ring == c).all(axis=1))
        assert len(k) >= 1 and np.abs(turn[k]).max() > 20
    # opposite sides have the same number of file points
    nb, nr, nt, nl = (len(s.points) for s in dom.sides)
    assert nb == nt and nr == nl
    assert nb + nr + nt + nl - 4 == len(ring)
    if name != "airfoil":
        assert nb == nr == (len(p) - 1) // 4 + 1


def test_swan_files_top_and_swan3():
    swan, swan3 = D.get("swan"), D.get("swan3")
    top = swan.top.points
    np.testing.assert_allclose(top[:, 1], 1 - 2 * top[:, 0] + 2 * top[:, 0] ** 2, atol=1e-4)
    np.testing.assert_allclose(np.diff(top[:, 0]), 1 / 19, atol=1e-4)   # equal x steps
    for s in ("bottom", "right", "left"):
        assert getattr(swan3, s) is getattr(swan, s)
    t = np.linspace(0, 1, 7)
    np.testing.assert_allclose(swan3.top(t), np.stack([t, 1 - 3 * t + 3 * t ** 2], -1),
                               atol=1e-15)
    assert np.array_equal(swan3.corners, swan.corners)


def test_domain_corner_mismatch_raises():
    with pytest.raises(BoundaryError, match="corner11"):
        D.Domain("bad", [[0, 0], [1, 0]], [[1, 0], [1, 1]], [[0, 1], [1.1, 1]],
                 [[0, 0], [0, 1]])


# -- contours ---------------------------------------------------------------------

def test_water_body_loader():
    wb = D.water_bodies()
    assert len(wb) == 15 and "genevelake" in wb
    p = D.water_body("genevelake")
    assert p.shape == (211, 2) and np.array_equal(p[0], p[-1])
    assert np.array_equal(D.contour("genevelake"), p)
    assert np.array_equal(D.contour("horseshoe"), D.contour("nhorseshoe"))
    with pytest.raises(KeyError):
        D.water_body("atlantis")


@pytest.mark.parametrize("name", ["genevelake", "grijalva_channel", "toba"])
def test_from_contour_water_bodies(name):
    p = D.water_body(name)
    dom = D.from_contour(p, name=name)
    ring = p[:-1]
    assert len(dom.sides) == 4
    for c in dom.corners:   # corners are contour points
        assert (ring == c).all(axis=1).any()
    assert len({tuple(c) for c in dom.corners}) == 4
    b = dom.boundary()
    assert np.array_equal(b[0], b[-1])
    assert dom.signed_area() == pytest.approx(shoelace(ring), rel=1e-12)   # ccw, all of it
    assert len(b) - 1 == len(ring)
    m = dom.tfi((21, 21))
    assert m.shape == (21, 21)
    # clockwise input is reversed: same region, counter-clockwise sides
    rdom = D.from_contour(p[::-1], name=name)
    assert rdom.signed_area() == pytest.approx(shoelace(ring), rel=1e-12)
    assert {tuple(c) for c in rdom.corners} == {tuple(c) for c in dom.corners}


def test_open_contour_is_closed_implicitly():
    """An open contour (last point != first, as GIS exports are) is closed by the
    edge back to the first point, as shapely does: the same domain."""
    p = D.water_body("thompson")
    closed, open_ = D.from_contour(p), D.from_contour(p[:-1])
    assert open_.signed_area() == pytest.approx(closed.signed_area(), rel=1e-14)
    assert np.array_equal(np.asarray(open_.corners), np.asarray(closed.corners))


def test_from_contour_errors():
    p = D.water_body("thompson")
    q = p.copy()
    q[5, 1] = np.nan
    with pytest.raises(NonFiniteError, match="point 5"):
        D.from_contour(q)
    with pytest.raises(GridError):
        D.from_contour(q)
    with pytest.raises(BoundaryError):
        D.from_contour([[0, 0], [1, 0], [0, 1], [0, 0]])          # 3 distinct points
    with pytest.raises(BoundaryError, match="area"):
        D.from_contour([[0, 0], [1, 0], [2, 0], [3, 0], [0, 0]])  # collinear
    with pytest.raises(ShapeError):
        D.from_contour(np.zeros((5, 3)))
    with pytest.raises(BoundaryError, match="distinct"):
        D.from_contour(p, corners=[0, 3, 3, 9])


def test_from_contour_square_explicit_corners():
    # clockwise square with a repeated point and extra points along the sides
    sq = np.array([[0, 0], [0, .5], [0, 1], [0, 1], [.5, 1], [1, 1], [1, .5], [1, 0],
                   [.5, 0], [0, 0]], float)
    for corners in ([0, 7, 5, 2], np.array([[0, 0], [1, 0], [1, 1], [0, 1]]) + 0.01):
        dom = D.from_contour(sq, corners=corners)
        np.testing.assert_array_equal(dom.corners, [[0, 0], [1, 0], [1, 1], [0, 1]])
        g = dom.tfi((6, 5)).grid()
        np.testing.assert_allclose(g, unit_grid(np.linspace(0, 1, 6), np.linspace(0, 1, 5)),
                                   atol=1e-15)
    auto = D.from_contour(sq)      # the four right angles
    assert {tuple(c) for c in auto.corners} == {(0., 0.), (1., 0.), (1., 1.), (0., 1.)}
    np.testing.assert_array_equal(auto.corners[0], [0, 0])   # lower-left first


def test_from_contour_finds_roache_corners():
    for name in ("horn", "chevron", "shell"):
        dom = D.from_contour(D.contour(name))
        assert {tuple(c) for c in dom.corners} == {tuple(c) for c in D.get(name).corners}


def test_from_contour_smooth_contour_quarters():
    a = np.linspace(0, 2 * np.pi, 201)
    circ = np.stack([np.cos(a), np.sin(a)], -1)
    circ[-1] = circ[0]
    dom = D.from_contour(circ)
    lengths = np.array([s.length for s in dom.sides])
    np.testing.assert_allclose(lengths / lengths.sum(), 0.25, atol=0.02)
    assert gj.is_unfolded(dom.tfi((21, 21)))


def _fixed_only_folds(mesh):
    """Folded simplices whose vertices are all fixed (no interior move unfolds them)."""
    return gj.count_folded(mesh) - gj.count_folded(mesh, active_only=True)


@pytest.mark.parametrize("shape", [(41, 41), (81, 81)])
def test_auto_corners_leave_no_fold_among_fixed_nodes(shape):
    """from_contour's corners turn left at the scale of the boundary spacing, so
    no corner triangle of three fixed boundary nodes starts folded: before,
    presa_valledebravo's and gulf_mexico's corners turned right at 81^2 spacing,
    and untangle 'converged' with a fold that gj.is_unfolded reported."""
    for name in D.water_bodies():
        m = D.from_contour(D.water_body(name), name=name).tfi(shape)
        assert _fixed_only_folds(m) == 0, name


@pytest.mark.slow   # ~4 min: 15 outlines, two sizes
@pytest.mark.parametrize("shape", [(41, 41), (81, 81)])
def test_every_water_body_grids_unfolded(shape):
    """Issue 11: every shipped water body, from_contour -> TFI -> untangle (which
    optimises after unfolding), ends unfolded by every simplex (measured: all 15
    at 41^2 and 81^2, converged)."""
    for name in D.water_bodies():
        m = D.from_contour(D.water_body(name), name=name).tfi(shape)
        res = gj.untangle(m)
        assert res.converged and gj.is_unfolded(res.mesh), name
