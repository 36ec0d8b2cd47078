"""Boundary node redistribution (the book's Appendix): fixed, project, oned,
constrained, parametric.  Numbers asserted here were measured with our
discretisation (see the comments where they differ from the book's claims)."""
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
    # interpolates the table at its chord-length knots, wraps periodically
    np.testing.assert_allclose(np.asarray(K.point(arr, arr["knots"][:-1])), pts, atol=1e-14)
    L = float(arr["t_hi"])
    np.testing.assert_allclose(np.asarray(K.point(arr, jnp.asarray([0.3 + L]))),
                               np.asarray(K.point(arr, jnp.asarray([0.3]))), atol=1e-14)
    # accuracy between knots: measured 2.4e-7 off the unit circle with 64 points
    # (chord-length cubic spline, O(h^4))
    tm = 0.5 * (arr["knots"][1:] + arr["knots"][:-1])
    r = np.hypot(*np.asarray(K.point(arr, tm)).T)
    assert np.abs(r - 1).max() < 3e-7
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


# -- Appendix test A.1: f = 1 for y < 0.5 ------------------------------------

def _a1(n, c_a, method, max_iter, barrier=True):
    m = square_mesh(n)
    f = np.where(m.points[:, 1] < 0.5, 1.0, 0.0)
    # the Appendix uses c_a f with f in {0, 1}; the 9.5 scaling would multiply the
    # jump by the diagonal sqrt(2), so scale=False is the book's test
    F = gj.functionals.adaptive(f, c_a, scale=False)
    b = bd.square(m).with_method(method, barrier=barrier)
    return gj.optimize(m, F, boundary=b, tau_max=0.15, max_iter=max_iter, tol=1e-8)


@pytest.mark.parametrize("method", ["fixed"] + SLIDING)
def test_a1_horizontal_lines_parallel(method):
    n = 13
    res = _a1(n, 0.1, method, 400)
    assert gj.is_unfolded(res.mesh)
    rows = list(range(n // 2 - 2, n // 2 + 3))           # lines near y = 0.5
    s = spread(res.mesh, rows)
    # measured at 13x13 after 400 iterations (tau = 0.15): fixed 1.3e-2,
    # oned 6.8e-3; project/constrained/parametric 1e-16 (f depends on y only, so
    # the sliding methods keep a tensor-product grid: every iteration is x-invariant)
    if method in ("fixed", "oned"):
        assert s > 3e-3
    else:
        assert s < 1e-12
    # corners never move, boundary nodes stay on the sides
    p = res.mesh.points
    assert np.abs(p[[0, n - 1, n * n - n, n * n - 1]] - square_mesh(n).points[
        [0, n - 1, n * n - n, n * n - 1]]).max() == 0
    G = res.mesh.grid()
    assert max(np.abs(G[0, :, 0]).max(), np.abs(G[-1, :, 0] - 1).max(),
               np.abs(G[:, 0, 1]).max(), np.abs(G[:, -1, 1] - 1).max()) < 1e-14


@pytest.mark.slow
@pytest.mark.parametrize("method", ["fixed"] + SLIDING)
def test_a1_book_size(method):
    res = _a1(50, 0.1, method, 1500)
    s = spread(res.mesh, list(range(20, 30)))
    assert gj.is_unfolded(res.mesh)
    # measured (50x50, 1500 iterations): fixed 2.9e-2, oned 9.9e-3, project
    # 3.6e-6, constrained/parametric 1.3e-14
    if method in ("fixed", "oned"):
        assert s > 3e-3
    elif method == "project":
        assert s < 1e-5
    else:
        assert s < 1e-12


# -- Appendix test A.2: f = 1 for y > 5x - 2 (oblique to the boundary) ----------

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
    boundary cells within tens of iterations, constrained and parametric stay
    unfolded over 500 iterations."""
    res = _a2(25, method, 500, barrier=False)
    folded = gj.count_folded(res.mesh)
    if method == "project":
        # measured: folds at iteration 162 (25x25), 35 (50x50); the run then stops
        assert folded > 0 and res.iterations < 300
    else:
        # oned did NOT fold here (25x25 and 50x50, 500 iterations, c_a = 0.3,
        # tau = 0.1); the book reports it folds (Fig. A.2(b)) -- see the report
        assert folded == 0 and res.iterations == 500


@pytest.mark.parametrize("method", ["project", "constrained"])
def test_a2_with_barrier(method):
    """With step halving on the boundary too nothing folds; project then only
    survives by halving tau to ~1e-4 while its boundary cells degenerate."""
    from gridjax.errors import NonFiniteEnergyError
    try:
        res = _a2(25, method, 500, barrier=True)
    except NonFiniteEnergyError as exc:
        # measured for project: at iteration 313 the boundary cells are so thin
        # (J ~ 1e-300) that the energy is no longer a finite number; the kept
        # iterate is unfolded
        assert method == "project"
        res = exc.result
    assert gj.is_unfolded(res.mesh)
    h = res.history
    assert (h["folded"] == 0).all()
    if method == "project":
        assert h["tau"][-100:].min() < 1e-3 and gj.min_jacobian(res.mesh) < 1e-8
        assert h["folded"][-1] == 0
    else:
        assert h["tau"].min() == pytest.approx(0.1) and gj.min_jacobian(res.mesh) > 1e-5


# -- nodes stay on curved boundaries ---------------------------------------------

def _mixed_annulus(mesh):
    """Quarter annulus with one side of each kind: explicit, line, circle, implicit."""
    import jax.numpy as jnp
    s = bd.quarter_annulus(mesh).segments
    return bd.Boundary([bd.Segment(s[0].nodes, bd.Explicit(g=lambda x: 0.0 * x)),
                        bd.Segment(s[1].nodes, bd.Circle((0.0, 0.0), 2.0)),
                        bd.Segment(s[2].nodes, bd.Line((0.0, 1.0), (0.0, 2.0))),
                        bd.Segment(s[3].nodes, bd.Implicit(lambda x, y: x * x + y * y - 1.0))])


@pytest.mark.parametrize("method", SLIDING)
def test_nodes_stay_on_analytic_curves(method):
    m = gj.domains.structured("quarter_annulus", (11, 11))
    x, y = m.points.T
    F = gj.functionals.adaptive(np.tanh(4 * (np.hypot(x, y) - 1.4) + 3 * (x - y)), 0.2)
    b = _mixed_annulus(m).with_method(method)
    res = gj.optimize(m, F, boundary=b, max_iter=150)
    assert gj.is_unfolded(res.mesh)
    G = res.mesh.grid()
    dev = max(np.abs(np.hypot(*G[-1].T) - 2).max(), np.abs(np.hypot(*G[0].T) - 1).max(),
              np.abs(G[:, 0, 1]).max(), np.abs(G[:, -1, 0]).max())
    assert dev < 1e-12
    moved = np.abs(res.mesh.points - m.points)[m.fixed].max()
    assert moved > 1e-2                              # the boundary really moved
    np.testing.assert_array_equal(res.mesh.fixed, m.fixed)


@pytest.mark.parametrize("method", [pytest.param("project", marks=pytest.mark.slow),
                                    pytest.param("oned", marks=pytest.mark.slow),
                                    "constrained", "parametric"])
def test_nodes_stay_on_tabulated_airfoil(method):
    m = gj.domains.structured("airfoil", (39, 10))   # nodes at the table's vertices
    b = bd.from_domain(m, "airfoil").with_method(method)
    res = gj.optimize(m, gj.functionals.harmonic(), boundary=b, max_iter=30)
    assert gj.is_unfolded(res.mesh)
    assert np.abs(res.mesh.points - m.points)[m.fixed].max() > 1e-3
    # on the spline to rounding; the spline itself deviates from the table's
    # polyline by the interpolant's error (measured below)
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


def test_nearly_conformal_quarter_annulus_is_log_polar():
    """The conformal map of a rectangle onto 1 < r < 2 is exp: with sliding
    straight sides the radii become 2^xi (measured: to 6e-10 at 17x17)."""
    n = 9
    m = gj.domains.structured("quarter_annulus", (n, n))
    res = bd.nearly_conformal(m, boundary=bd.quarter_annulus(m), tol=1e-10)
    assert res.converged
    r = np.hypot(*res.mesh.grid()[:, 0].T)
    assert np.abs(r - 2 ** np.linspace(0, 1, n)).max() < 1e-8


# -- defaults derived from the mesh ---------------------------------------------------

def test_default_curves_from_mesh():
    m = gj.domains.structured("quarter_annulus", (9, 9))
    b = bd.resolve("constrained", m)
    kinds = [type(s.curve).__name__ for s in b.segments]
    assert kinds == ["Line", "Spline", "Line", "Spline"]
    start = m.points.copy()
    res = gj.optimize(m, gj.functionals.harmonic(), boundary="constrained", max_iter=10)
    np.testing.assert_array_equal(m.points, start)   # input not mutated
    assert gj.is_unfolded(res.mesh)
    assert bd.distance(b, res.mesh.points).max() < 1e-12
    tri = gj.TriMesh.from_quads(gj.domains.structured("square", (5, 5)))
    segs = bd.from_mesh(tri).segments
    assert len(segs) == 4 and all(isinstance(s.curve, bd.Line) for s in segs)
