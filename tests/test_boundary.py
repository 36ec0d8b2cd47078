"""Boundary node redistribution (the book's Appendix): fixed, project, oned,
constrained, parametric.  Numbers asserted here were measured with our
discretisation (see the comments where they differ from the book's claims)."""
import jax.numpy as jnp
import numpy as np
import pytest

import gridjax as gj
from gridjax import boundary as bd
from gridjax.errors import GridError

from conftest import unit_grid

SLIDING = ["project", "oned", "constrained", "parametric"]


def square_mesh(n):
    return gj.QuadMesh.structured(unit_grid(n, n))


def spread(mesh, rows):
    """max over grid lines j in rows of (max_i y_ij - min_i y_ij)."""
    G = mesh.grid()
    return float((G[:, rows, 1].max(0) - G[:, rows, 1].min(0)).max())


# -- API and curves -----------------------------------------------------------

def test_unknown_method_raises():
    m = square_mesh(5)
    with pytest.raises(GridError, match="unknown boundary method 'slide'"):
        gj.optimize(m, boundary="slide")
    with pytest.raises(GridError, match="unknown boundary method"):
        bd.Boundary(None, method="nope")
    with pytest.raises(GridError, match="parabola"):
        bd.Boundary(None, parabola="cubic")


def test_spline_periodic_and_clamped():
    th = np.linspace(0, 2 * np.pi, 65)[:-1]
    pts = np.stack([np.cos(th), np.sin(th)], 1)
    s = bd.Spline(pts, "periodic")
    K, arr = s.kernel(), s.arrays()
    import jax.numpy as jnp
    # every parameter below in one evaluation (one set of eager compiles): the
    # knots, 0.3 + L and 0.3, the midpoints between knots
    L = float(arr["t_hi"])
    knots = np.asarray(arr["knots"])
    tm = 0.5 * (knots[1:] + knots[:-1])
    P = np.asarray(K.point(arr, jnp.asarray(np.r_[knots[:-1], 0.3 + L, 0.3, tm])))
    # interpolates the table at its chord-length knots, wraps periodically
    np.testing.assert_allclose(P[:64], pts, atol=1e-14)
    np.testing.assert_allclose(P[64], P[65], atol=1e-14)
    # accuracy between knots: measured 2.4e-7 off the unit circle with 64 points
    # (chord-length cubic spline, O(h^4))
    r = np.hypot(*P[66:].T)
    assert r.size == 64 and np.abs(r - 1).max() < 3e-7
    c = bd.Spline(pts[:9], "clamped", d0=(0.0, 1.0), d1=(-np.sin(th[8]), np.cos(th[8])))
    Kc, ac = c.kernel(), c.arrays()
    import jax
    d0 = jax.jvp(lambda t: Kc.point(ac, t), (jnp.zeros(1),), (jnp.ones(1),))[1]
    np.testing.assert_allclose(np.asarray(d0)[0], [0.0, 1.0], atol=1e-12)
    with pytest.raises(GridError):
        bd.Spline(pts[:2])


def test_explicit_switches_form_by_direction():
    import jax.numpy as jnp
    K = bd.Explicit(g=lambda x: jnp.sqrt(4 - x * x), gt=lambda y: jnp.sqrt(4 - y * y)).kernel()
    p = jnp.asarray([[0.3, 1.9], [1.9, 0.3]])
    mode = np.asarray(bd._explicit_mode(K, p))
    assert mode.tolist() == [True, False]          # y = g(x) near the top, x = g~(y) at the side
    q = np.asarray(bd._explicit_put(K, p, jnp.asarray(mode)))
    np.testing.assert_allclose(np.hypot(*q.T), 2.0, atol=1e-15)


# -- Appendix tests A.1 and A.2 ------------------------------------------------
# Both run the book's versions of the methods (Boundary(barrier=False): the
# boundary step is never halved) with the book's fixed-tau iteration
# (accept="barrier": tau is halved only to keep the interior unfolded).  The
# default run uses one grid size for both tests so that every method compiles
# once (same shapes, same Boundary spec: the jit cache is shared, also with
# examples/appendix_boundary.py --quick); the book's 50 x 50 is marked slow.

N_A = 25


def _a1(n, c_a, method, max_iter, barrier=False, accept="barrier"):
    m = square_mesh(n)
    f = np.where(m.points[:, 1] < 0.5, 1.0, 0.0)
    # the Appendix uses c_a f with f in {0, 1}; the 9.5 scaling would multiply the
    # jump by the diagonal sqrt(2), so scale=False is the book's test
    F = gj.functionals.adaptive(f, c_a, scale=False)
    b = bd.square(m).with_method(method, barrier=barrier)
    return gj.optimize(m, F, boundary=b, tau_max=0.15, max_iter=max_iter, tol=1e-8,
                       accept=accept)


def _check_sides(res, n):
    """Corners never move, boundary nodes stay on the sides of the square."""
    p = res.mesh.points
    c = [0, n - 1, n * n - n, n * n - 1]
    assert np.abs(p[c] - square_mesh(n).points[c]).max() == 0
    G = res.mesh.grid()
    assert max(np.abs(G[0, :, 0]).max(), np.abs(G[-1, :, 0] - 1).max(),
               np.abs(G[:, 0, 1]).max(), np.abs(G[:, -1, 1] - 1).max()) < 1e-14


@pytest.mark.parametrize("method", ["fixed"] + SLIDING)
def test_a1_horizontal_lines_parallel(method):
    n = N_A
    rows = list(range(n // 2 - 2, n // 2 + 3))           # lines near y = 0.5
    # measured at 25x25 after 400 iterations (tau = 0.15, no boundary barrier):
    # spread c_a = 0.1 / 0.15: fixed 2.4e-2 / 4.2e-2, oned 1.3e-2 / 2.3e-2;
    # project/constrained/parametric <= 5e-16 (f depends on y only, so the sliding
    # methods keep a tensor-product grid: every iteration is x-invariant).
    # Nothing folds, also not oned at c_a = 0.15 (the book's Fig. A.1(e) folds)
    s = {}
    for c_a in (0.1, 0.15):
        res = _a1(n, c_a, method, 400)
        assert res.iterations == 400 and gj.is_unfolded(res.mesh)
        _check_sides(res, n)
        s[c_a] = spread(res.mesh, rows)
    if method in ("fixed", "oned"):
        assert 5e-3 < s[0.1] < s[0.15] < 0.1             # more bent for the larger c_a
    else:
        assert max(s.values()) < 1e-12


@pytest.mark.slow
@pytest.mark.parametrize("method", ["fixed"] + SLIDING)
def test_a1_book_size(method):
    res = _a1(50, 0.1, method, 1500, barrier=True, accept="energy")
    s = spread(res.mesh, list(range(20, 30)))
    assert gj.is_unfolded(res.mesh)
    # measured (50x50, 1500 iterations, boundary barrier, accept="energy"):
    # fixed 2.9e-2, oned 9.9e-3, project 3.6e-6, constrained/parametric 1.3e-14
    if method in ("fixed", "oned"):
        assert s > 3e-3
    elif method == "project":
        assert s < 1e-5
    else:
        assert s < 1e-12


def _a2(n, method, max_iter, barrier):
    m = square_mesh(n)
    x, y = m.points.T
    F = gj.functionals.adaptive(np.where(y > 5 * x - 2, 1.0, 0.0), 0.3, scale=False)
    b = bd.square(m).with_method(method, barrier=barrier)
    return gj.optimize(m, F, boundary=b, tau_max=0.1, max_iter=max_iter, tol=1e-8,
                       accept="barrier")


@pytest.mark.parametrize("method", SLIDING)
def test_a2_without_boundary_barrier(method):
    """The book's versions (boundary steps not halved): project folds the
    boundary cells, constrained and parametric stay unfolded over 500 iterations."""
    res = _a2(N_A, method, 500, barrier=False)
    folded = gj.count_folded(res.mesh)
    if method == "project":
        # measured: folds at iteration 162 (25x25), 35 (50x50); no step size then
        # unfolds the interior and the run stops (stalled) with the folded grid
        assert folded > 0 and res.iterations < 300 and res.status == "stalled"
        assert (res.history["folded"][:-1] == 0).all()
    else:
        # oned did NOT fold here (25x25 and 50x50, 500 iterations, c_a = 0.3,
        # tau = 0.1); the book reports it folds (Fig. A.2(b))
        assert folded == 0 and res.iterations == 500
        # no trial step ever folded a cell (tau never halved below 0.1), so the
        # run with the boundary barrier is the same run (test_a2_with_barrier);
        # measured min J 3.8e-5 (oned), 3.6e-5 (constrained, parametric)
        assert res.history["tau"].min() == pytest.approx(0.1)
        assert gj.min_jacobian(res.mesh) > 1e-5


@pytest.mark.parametrize("method", ["project",
                                    pytest.param("constrained", marks=pytest.mark.slow)])
def test_a2_with_barrier(method):
    """With step halving on the boundary too nothing folds; project then survives
    only while its boundary cells degenerate."""
    if method == "project":
        res = _a2(N_A, method, 500, barrier=True)
        # measured at 25x25: tau halved down to 2e-4, the boundary cells thin to
        # J = 1e-16, every energy finite, the grid unfolded after 500 iterations.
        # (Before sqrt(det gbar) was taken as max(det, tr gbar - 1), the metric
        # re-frozen on such a grid (4e16: nodal gradients over corner triangles
        # with J ~ 1e-13) lost its determinant to cancellation and the energy
        # became NaN at iteration 313.)
        h = res.history
        assert res.iterations == 500 and res.status == "max_iter"
        assert np.isfinite(h["energy"]).all() and (h["folded"] == 0).all()
        assert h["tau"].min() < 1e-3
        assert gj.is_unfolded(res.mesh) and 0 < gj.min_jacobian(res.mesh) < 1e-8
    else:
        res = _a2(N_A, method, 500, barrier=True)
        h = res.history
        assert res.iterations == 500 and (h["folded"] == 0).all()
        assert h["tau"].min() == pytest.approx(0.1) and gj.min_jacobian(res.mesh) > 1e-5


# -- nodes stay on curved boundaries ---------------------------------------------

def _zero(x):
    return 0.0 * x


def _unit_circle(x, y):
    return x * x + y * y - 1.0


def _mixed_annulus(mesh):
    """Quarter annulus with one side of each kind: explicit, line, circle, implicit.
    (Module-level curve functions: the same Boundary spec, one compile per method,
    shared with test_nearly_conformal_quarter_annulus_is_log_polar.)"""
    s = bd.quarter_annulus(mesh).segments
    return bd.Boundary([bd.Segment(s[0].nodes, bd.Explicit(g=_zero)),
                        bd.Segment(s[1].nodes, bd.Circle((0.0, 0.0), 2.0)),
                        bd.Segment(s[2].nodes, bd.Line((0.0, 1.0), (0.0, 2.0))),
                        bd.Segment(s[3].nodes, bd.Implicit(_unit_circle))])


def _skewed_annulus(n):
    """Polar n x n grid of 1 < r < 2, 0 < theta < pi/2 with the angles
    theta_j = pi/2 (t + 0.05 sin 2 pi t): the harmonic functional slides the
    arc nodes back towards equal angles and the straight-side nodes to 2^xi."""
    r = np.linspace(1, 2, n)
    t = np.linspace(0, 1, n)
    th = 0.5 * np.pi * (t + 0.05 * np.sin(2 * np.pi * t))
    return gj.QuadMesh.structured(np.stack([r[:, None] * np.cos(th), r[:, None] * np.sin(th)],
                                           -1))


@pytest.mark.parametrize("method", [pytest.param("project", marks=pytest.mark.slow),
                                    pytest.param("oned", marks=pytest.mark.slow),
                                    "constrained", "parametric"])
def test_nodes_stay_on_analytic_curves(method):
    m = _skewed_annulus(9)
    b = _mixed_annulus(m).with_method(method)
    res = gj.optimize(m, gj.functionals.harmonic(), boundary=b, max_iter=150)
    assert gj.is_unfolded(res.mesh)
    G = res.mesh.grid()
    dev = max(np.abs(np.hypot(*G[-1].T) - 2).max(), np.abs(np.hypot(*G[0].T) - 1).max(),
              np.abs(G[:, 0, 1]).max(), np.abs(G[:, -1, 0]).max())
    assert dev < 1e-12
    G0 = m.grid()
    # the arcs' nodes really moved (angles); so did the straight sides' (radii
    # towards 2^xi), except with oned: with f = const the 1D functional (2.9) is
    # minimal at equal spacing, which the straight sides already have (measured:
    # they do not move at all -- the 1D/2D inconsistency of the Appendix)
    for side in (np.s_[0], np.s_[-1]):
        assert np.abs(G[side] - G0[side]).max() > 1e-2
    for side in (np.s_[:, 0], np.s_[:, -1]):
        d = np.abs(G[side] - G0[side]).max()
        assert (d < 1e-12) if method == "oned" else (d > 1e-2)
    # the corners did not (beyond their snap onto the curves: cos(pi/2) = 6e-17 -> 0)
    np.testing.assert_allclose(G[[0, 0, -1, -1], [0, -1, 0, -1]],
                               G0[[0, 0, -1, -1], [0, -1, 0, -1]], rtol=0, atol=2e-16)
    np.testing.assert_array_equal(res.mesh.fixed, m.fixed)


AIRFOIL = (39, 10)


@pytest.mark.parametrize("method", [pytest.param("project", marks=pytest.mark.slow),
                                    pytest.param("oned", marks=pytest.mark.slow),
                                    "constrained",
                                    pytest.param("parametric", marks=pytest.mark.slow)])
def test_nodes_stay_on_tabulated_airfoil(method):
    m = gj.domains.structured("airfoil", AIRFOIL)   # nodes at the table's vertices
    # the default curves (from_mesh): clamped splines through the contour nodes,
    # lines on the straight sides -- the same compiled kernel as
    # test_default_curves_from_mesh
    b = bd.from_mesh(m).with_method(method)
    res = gj.optimize(m, gj.functionals.harmonic(), boundary=b, max_iter=30)
    assert gj.is_unfolded(res.mesh)
    assert np.abs(res.mesh.points - m.points)[m.fixed].max() > 1e-3
    # on the spline to rounding; the spline itself deviates from the table's
    # polyline by the interpolant's error
    assert bd.distance(b, res.mesh.points).max() < 1e-12


# -- f = const: the conformal map with free modulus (end of the Appendix) -------

def test_nearly_conformal_rectangle():
    I, J = 11, 6
    s = np.linspace(0, 1, I) ** 1.5
    v = np.linspace(0, 1, J)
    v = v + 0.3 * v * (1 - v)
    m = gj.QuadMesh.structured(np.stack(np.meshgrid(2 * s, v, indexing="ij"), -1))
    res = bd.nearly_conformal(m, tol=1e-12)
    assert res.converged
    G = res.mesh.grid()
    ex, ey = np.diff(G, axis=0), np.diff(G, axis=1)
    cross = ex[:, :-1, 0] * ey[:-1, :, 1] - ex[:, :-1, 1] * ey[:-1, :, 0]
    ang = np.abs(np.arctan2(cross, (ex[:, :-1] * ey[:-1, :]).sum(-1)) - np.pi / 2)
    assert ang.max() < 1e-6                          # measured 4e-16
    ar = np.hypot(*ex[:, :-1].T) / np.hypot(*ey[:-1, :].T)
    np.testing.assert_allclose(ar, 2.0 * (J - 1) / (I - 1), rtol=1e-9)
    assert bd.modulus(res.mesh) == pytest.approx(2.0, rel=1e-9)


def _outer_arc(t):
    """The arc r = 2, 0 <= theta <= pi/2 as x(t), t in [0, 1] (theta = pi t / 2)."""
    th = 0.5 * jnp.pi * t
    return 2.0 * jnp.stack([jnp.cos(th), jnp.sin(th)], axis=-1)


def test_parametric_curve_gives_the_grid_of_the_same_circle():
    """A Parametric curve x(t) is a boundary like the analytic ones: the outer
    arc given as x(t) = 2 (cos pi t/2, sin pi t/2) -- another parameter than
    the Circle's angle -- gives the Circle's optimum (the minimiser does not
    depend on how the curve is parametrised), every node on r = 2."""
    m = _skewed_annulus(9)
    circ = _mixed_annulus(m).with_method("parametric")
    segs = list(circ.segments)
    segs[1] = bd.Segment(segs[1].nodes, bd.Parametric(_outer_arc, 0.0, 1.0))
    par = bd.Boundary(segs, "parametric")
    a = gj.optimize(m, gj.functionals.harmonic(), boundary=circ, tol=1e-10, max_iter=4000)
    b = gj.optimize(m, gj.functionals.harmonic(), boundary=par, tol=1e-10, max_iter=4000)
    assert a.converged and b.converged and gj.is_unfolded(b.mesh)
    assert np.abs(a.mesh.points - b.mesh.points).max() < 1e-8
    outer = segs[1].nodes
    assert np.abs(np.hypot(*b.mesh.points[outer].T) - 2.0).max() < 1e-12
    assert np.abs(b.mesh.points[outer] - m.points[outer]).max() > 1e-3   # they slid


def test_nearly_conformal_quarter_annulus_is_log_polar():
    """The conformal map of a rectangle onto 1 < r < 2 is exp: with sliding
    straight sides the radii become 2^xi (measured: to 6e-10 at 17x17)."""
    n = 9
    m = gj.domains.structured("quarter_annulus", (n, n))
    res = bd.nearly_conformal(m, boundary=_mixed_annulus(m), tol=1e-10)
    assert res.converged
    r = np.hypot(*res.mesh.grid()[:, 0].T)
    assert np.abs(r - 2 ** np.linspace(0, 1, n)).max() < 1e-8


# -- defaults derived from the mesh ---------------------------------------------------

def test_default_curves_from_mesh():
    import warnings
    m = gj.domains.structured("quarter_annulus", (9, 9))
    kinds = [type(s.curve).__name__ for s in bd.resolve("constrained", m).segments]
    assert kinds == ["Line", "Spline", "Line", "Spline"]
    a = gj.domains.structured("airfoil", AIRFOIL)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)    # closed contour side: no 0/0
        b = bd.resolve("constrained", a)
    assert [type(s.curve).__name__ for s in b.segments] == ["Spline", "Line", "Spline", "Line"]
    # from_domain splines the same table (its vertices are the contour nodes)
    dom = bd.from_domain(a, "airfoil").segments
    np.testing.assert_allclose(np.asarray(dom[0].curve.arrays()["y"]),
                               np.asarray(b.segments[0].curve.arrays()["y"]), atol=1e-14)
    start = a.points.copy()
    res = gj.optimize(a, gj.functionals.harmonic(), boundary="constrained", max_iter=10)
    np.testing.assert_array_equal(a.points, start)   # input not mutated
    assert gj.is_unfolded(res.mesh) and res.iterations == 10
    assert np.abs(res.mesh.points - start)[a.fixed].max() > 1e-4
    assert bd.distance(b, res.mesh.points).max() < 1e-12
    tri = gj.TriMesh.from_quads(gj.domains.structured("square", (5, 5)))
    segs = bd.from_mesh(tri).segments
    assert len(segs) == 4 and all(isinstance(s.curve, bd.Line) for s in segs)


# -- the Appendix figures (examples/appendix_boundary.py --quick) ------------------

def test_appendix_example_writes_figures(tmp_path):
    """Runs the example in-process at the tests' size (25 x 25: the kernels
    compiled by the A.1/A.2 tests are reused) and checks its PNGs and numbers."""
    import importlib.util
    from pathlib import Path
    path = Path(__file__).resolve().parents[1] / "examples" / "appendix_boundary.py"
    spec = importlib.util.spec_from_file_location("appendix_boundary", path)
    ex = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ex)
    summary = ex.main([str(tmp_path / "fig"), "--quick"])
    for name in ("fig_a1.png", "fig_a2.png"):
        data = (tmp_path / "fig" / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000
    import matplotlib.image as mpimg
    img = mpimg.imread(tmp_path / "fig" / "fig_a1.png")
    assert img.shape[1] > 1000 and img[..., :3].std() > 0.05   # 5 panels, not blank
    assert len(summary) == 15
    # the same numbers as test_a1_horizontal_lines_parallel / test_a2_* (25 x 25)
    for c_a in (0.1, 0.15):
        for meth in bd.METHODS:
            v = summary[("A.1", c_a, meth)]
            assert v["folded"] == 0 and v["iterations"] == 400
            assert (v["spread"] > 5e-3) if meth in ("fixed", "oned") else (v["spread"] < 1e-12)
    a2 = {m: summary[("A.2", 0.3, m)] for m in bd.METHODS}
    assert a2["project"]["folded"] > 0 and a2["project"]["status"] == "stalled"
    assert all(a2[m]["folded"] == 0 and a2[m]["iterations"] == 500
               for m in ("fixed", "oned", "constrained", "parametric"))
