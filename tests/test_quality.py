"""gridjax.quality: exact values on cells whose measures are known in closed form.

Expected shape measures are computed from the book's (9.5) written out literally
(``e_t_book``), not from the library's closed form.
"""
import json

import numpy as np
import pytest

import gridjax as gj
from gridjax import quality as Q
from gridjax.errors import GridError, ShapeError, UnsupportedMeshError


def e_t_book(l1, l2, phi, L1, L2, Phi):
    """(9.5): energy density of the linear map of a triangle (L1, L2, Phi) onto (l1, l2, phi)."""
    num = l1**2 * L2**2 + l2**2 * L1**2 - 2 * l1 * l2 * L1 * L2 * np.cos(phi) * np.cos(Phi)
    return 0.5 * num / (l1 * l2 * np.sin(phi) * L1 * L2 * np.sin(Phi))


def corner(p, k):
    """l1, l2 and the angle at vertex k of the polygon p (counter-clockwise)."""
    n = len(p)
    a, b = p[(k + 1) % n] - p[k], p[(k - 1) % n] - p[k]
    l1, l2 = np.linalg.norm(a), np.linalg.norm(b)
    return l1, l2, np.arccos(np.clip(a @ b / (l1 * l2), -1, 1))


def quad(p):
    return gj.QuadMesh(np.asarray(p, float), np.array([[0, 1, 2, 3]]))


def tri(p):
    return gj.TriMesh(np.asarray(p, float), np.array([[0, 1, 2]]))


def unit_square(n=5):
    g = np.stack(np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n), indexing="ij"), -1)
    return gj.QuadMesh.structured(g)


def parallelogram(a, b, phi):
    """Sides a (along x) and b, corner angles 90 - phi and 90 + phi."""
    s, c = b * np.sin(phi), b * np.cos(phi)
    return quad([[0, 0], [a, 0], [a + s, c], [s, c]])


def test_unit_square_grid_is_ideal():
    m = unit_square()
    ms = Q.measures(m)
    assert set(ms) == set(Q.NAMES)
    for v in ms.values():
        assert v.shape == (m.n_cells,)
    np.testing.assert_allclose(ms["min_angle"], 90.0)
    np.testing.assert_allclose(ms["max_angle"], 90.0)
    np.testing.assert_allclose(ms["shape"], 1.0)
    np.testing.assert_allclose(ms["aspect_ratio"], 1.0)
    np.testing.assert_allclose(ms["skewness"], 0.0, atol=1e-15)
    np.testing.assert_allclose(ms["orthogonality"], 0.0, atol=1e-15)
    np.testing.assert_allclose(ms["conformality"], 1.0)
    np.testing.assert_allclose(ms["size_ratio"], 1.0)
    np.testing.assert_allclose(Q.angles(m), 90.0)


def test_equilateral_triangle():
    h = np.sqrt(3) / 2
    for p in ([[0, 0], [1, 0], [0.5, h]],
              # rotated by 40 degrees, scaled by 3, translated: still equilateral
              3 * np.array([[0, 0], [1, 0], [0.5, h]]) @ np.array(
                  [[np.cos(0.7), np.sin(0.7)], [-np.sin(0.7), np.cos(0.7)]]) + [5, -2]):
        m = tri(p)
        np.testing.assert_allclose(Q.angles(m), 60.0)
        np.testing.assert_allclose(Q.shape(m), 1.0, rtol=1e-14)
        np.testing.assert_allclose(Q.aspect_ratio(m), 1.0, rtol=1e-7)
        np.testing.assert_allclose(Q.skewness(m), 0.0, atol=1e-12)
        np.testing.assert_allclose(Q.conformality(m), 1.0, rtol=1e-14)
    assert "orthogonality" not in Q.measures(m)


def test_rectangle_2_by_1():
    m = quad([[0, 0], [2, 0], [2, 1], [0, 1]])
    e = e_t_book(2.0, 1.0, np.pi / 2, 1.0, 1.0, np.pi / 2)    # every corner: l1 = 2, l2 = 1
    assert np.isclose(e, 5 / 4)
    np.testing.assert_allclose(Q.shape(m), 1 / e)               # = 2*2/(1+4) = 0.8
    np.testing.assert_allclose(Q.shape(m), 0.8)
    np.testing.assert_allclose(Q.aspect_ratio(m), 2.0)
    np.testing.assert_allclose(Q.min_angle(m), 90.0)
    np.testing.assert_allclose(Q.max_angle(m), 90.0)
    np.testing.assert_allclose(Q.skewness(m), 0.0, atol=1e-15)
    np.testing.assert_allclose(Q.orthogonality(m), 0.0, atol=1e-15)
    np.testing.assert_allclose(Q.conformality(m), 1.25)
    # an a x b rectangle: aspect a/b, shape 2ab/(a^2+b^2)
    m = quad([[0, 0], [0.3, 0], [0.3, 1.2], [0, 1.2]])
    np.testing.assert_allclose(Q.aspect_ratio(m), 4.0)
    np.testing.assert_allclose(Q.shape(m), 2 * 4 / 17)


@pytest.mark.parametrize("a,b,deg", [(1.0, 1.0, 30.0), (1.5, 1.0, 25.0), (1.0, 2.0, 60.0)])
def test_sheared_parallelogram(a, b, deg):
    phi = np.radians(deg)
    m = parallelogram(a, b, phi)
    np.testing.assert_allclose(Q.min_angle(m), 90.0 - deg)
    np.testing.assert_allclose(Q.max_angle(m), 90.0 + deg)
    np.testing.assert_allclose(np.sort(Q.angles(m)[0]),
                               [90 - deg, 90 - deg, 90 + deg, 90 + deg])
    # grid lines at the centre meet at 90 - phi: g12^2/(g11 g22) = sin^2(phi)
    np.testing.assert_allclose(Q.skewness(m), np.sin(phi) ** 2)
    np.testing.assert_allclose(Q.orthogonality(m), np.sin(phi))
    np.testing.assert_allclose(Q.aspect_ratio(m), max(a, b) / min(a, b))
    p = m.points
    ek = [e_t_book(*corner(p, k), 1.0, 1.0, np.pi / 2) for k in range(4)]
    np.testing.assert_allclose(Q.shape(m), 1 / np.mean(ek))
    np.testing.assert_allclose(Q.shape(m), 2 * a * b * np.cos(phi) / (a * a + b * b))
    np.testing.assert_allclose(Q.conformality(m), max(ek))


def test_general_cells_match_book_formula():
    rng = np.random.default_rng(3)
    for _ in range(20):
        # a random counter-clockwise triangle: (9.5) from every corner gives the same e^t
        p = rng.uniform(-1, 1, (3, 2))
        (ax_, ay_), (bx_, by_) = p[1] - p[0], p[2] - p[0]
        if ax_ * by_ - ay_ * bx_ < 0:
            p = p[::-1]
        e = [e_t_book(*corner(p, k), 1.0, 1.0, np.pi / 3) for k in range(3)]
        np.testing.assert_allclose(e, e[0], rtol=1e-9)
        m = tri(p)
        np.testing.assert_allclose(Q.shape(m), 1 / e[0], rtol=1e-10)
        np.testing.assert_allclose(Q.conformality(m), e[0], rtol=1e-10)
        # aspect: ratio of the singular values of the map from the equilateral triangle
        A = np.stack([p[1] - p[0], p[2] - p[0]], 1)
        s = np.linalg.svd(A @ np.linalg.inv(gj.cells.REFERENCE["triangle"]), compute_uv=False)
        np.testing.assert_allclose(Q.aspect_ratio(m), s[0] / s[1], rtol=1e-6)
        ang = np.degrees([corner(p, k)[2] for k in range(3)])
        np.testing.assert_allclose(np.sort(Q.angles(m)[0]), np.sort(ang), atol=1e-10)
        assert np.isclose(Q.angles(m).sum(), 180.0)
    # a random convex quad: 1/e^q = 1 / mean of (9.5) over the 4 corners, square reference
    t = np.sort(rng.uniform(0, 2 * np.pi, 4))
    p = np.stack([np.cos(t), 0.6 * np.sin(t)], 1)
    m = quad(p)
    ek = [e_t_book(*corner(p, k), 1.0, 1.0, np.pi / 2) for k in range(4)]
    np.testing.assert_allclose(Q.shape(m), 1 / np.mean(ek), rtol=1e-12)
    np.testing.assert_allclose(Q.conformality(m), max(ek), rtol=1e-12)
    assert np.isclose(Q.angles(m).sum(), 360.0)


def test_invariant_under_similarity():
    m = gj.domains.structured("horseshoe", (9, 9))
    R = np.array([[np.cos(1.1), -np.sin(1.1)], [np.sin(1.1), np.cos(1.1)]])
    m2 = m.with_points(7.0 * m.points @ R.T + [3.0, -4.0])
    a, b = Q.measures(m), Q.measures(m2)
    for k in a:
        np.testing.assert_allclose(a[k], b[k], rtol=1e-9, atol=1e-9, err_msg=k)


def test_size_ratio_of_neighbours():
    # three cells of widths 1, 2, 6 in a row: ratios 2 | max(2, 3) | 3
    x, y = np.array([0.0, 1.0, 3.0, 9.0]), np.array([0.0, 1.0])
    g = np.stack(np.meshgrid(x, y, indexing="ij"), -1)
    np.testing.assert_allclose(Q.size_ratio(gj.QuadMesh.structured(g)), [2.0, 3.0, 3.0])
    # a single cell has no neighbour
    np.testing.assert_allclose(Q.size_ratio(quad([[0, 0], [1, 0], [1, 1], [0, 1]])), 1.0)
    # x = xi^2 (example 3 of 1.1): the first two cells have ratio 3 whatever N
    xi = np.linspace(0, 1, 21)
    g = np.stack(np.meshgrid(xi**2, [0.0, 0.1], indexing="ij"), -1)
    assert np.isclose(Q.size_ratio(gj.QuadMesh.structured(g))[0], 3.0)


def test_folded_cells_counted_and_reported():
    m = unit_square(6)
    p = m.points.copy()
    k = gj.node_number(3, 3, (6, 6)) - 1          # an interior node
    p[k] += [0.5, 0.45]                           # pushed over its neighbours
    m = m.with_points(p)
    bad = gj.folded_cells(m)
    assert bad.size > 0
    s = Q.shape(m)
    assert (s[bad] == 0).all() and (s[np.setdiff1d(np.arange(m.n_cells), bad)] > 0).all()
    c = Q.conformality(m)
    assert np.isinf(c[bad]).all()
    assert (Q.max_angle(m)[bad] > 180).any()      # a reflex or turned-over corner
    rep = Q.report(m)
    assert rep["cells"] == m.n_cells and rep["nodes"] == m.n_nodes
    assert rep["folded_cells"] == bad.size
    assert rep["folded_simplices"] == gj.count_folded(m) > 0
    assert rep["measures"]["conformality"]["n_nonfinite"] == bad.size
    assert rep["measures"]["shape"]["min"] == 0.0
    text = json.dumps(rep, allow_nan=False)       # strict JSON: no inf or NaN
    assert json.loads(text) == rep
    for s_ in rep["measures"].values():
        assert set(s_) >= {"min", "mean", "max", "q05", "q50", "q95"}
        assert all(isinstance(s_[k], float) for k in ("min", "mean", "max", "q05", "q50", "q95"))
    table = Q.format_report(rep)
    assert "folded cells" in table and "shape" in table


def test_report_of_triangles_and_summary_values():
    m = gj.TriMesh.from_quads(unit_square(5))       # right isosceles triangles
    rep = Q.report(m)
    assert "orthogonality" not in rep["measures"]
    sh = rep["measures"]["shape"]
    # right isosceles: 1/e^t = 4 sqrt(3) area / sum l^2 = 4 sqrt(3) (1/2) / 4 = sqrt(3)/2
    for k in ("min", "mean", "max", "q05", "q50", "q95"):
        assert np.isclose(sh[k], np.sqrt(3) / 2)
    assert np.isclose(rep["measures"]["min_angle"]["min"], 45.0)
    assert np.isclose(rep["measures"]["max_angle"]["max"], 90.0)
    # equiangle skewness of the right isosceles triangle: max(30/120, 15/60) = 1/4
    assert np.isclose(rep["measures"]["skewness"]["max"], 0.25)


def test_bad_input_raises_grid_errors():
    with pytest.raises(ShapeError):
        Q.report(np.zeros((3, 2)))
    tet = gj.TetMesh(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]]),
                     np.array([[0, 1, 2, 3]]))
    for f in (Q.shape, Q.min_angle):            # 2D measures; report/measures take 3D
        with pytest.raises(UnsupportedMeshError, match="2D"):
            f(tet)
    line = gj.LineMesh.uniform(0.0, 1.0, 5)
    for f in (Q.report, Q.measures):
        with pytest.raises(UnsupportedMeshError, match="2D"):
            f(line)
    with pytest.raises(GridError):
        Q.orthogonality(gj.TriMesh.from_quads(unit_square(3)))
    with pytest.raises(ShapeError, match="unknown quality measure"):
        Q.measures(unit_square(3), ["beauty"])


def test_plots_return_restylable_objects(tmp_path):
    pytest.importorskip("matplotlib")
    from gridjax import plot
    m = gj.domains.structured("swan3", (11, 11))            # folds: inf conformality
    ax = plot.plot_quality(m, "conformality")
    coll = [c for c in ax.collections if c.get_gid() == plot.QUALITY_GID]
    assert len(coll) == 1 and coll[0].get_array().shape == (m.n_cells,)
    assert len(ax.figure.axes) == 2                           # with its colour bar
    ax.figure.savefig(tmp_path / "q.png")
    ax2 = plot.plot_quality(gj.TriMesh.from_quads(m), np.arange(2 * m.n_cells), colorbar=False)
    assert len(ax2.figure.axes) == 1
    fig = plot.plot_quality_histogram(m, path=tmp_path / "h.png")
    assert (tmp_path / "h.png").stat().st_size > 0
    assert len([a for a in fig.axes if a.get_visible()]) == len(Q.NAMES)
    fig = plot.plot_quality_histogram(m, measures=["shape", "skewness"])
    assert [a.get_visible() for a in fig.axes] == [True, True]
    import matplotlib.pyplot as plt
    plt.close("all")
