"""Boundary nodes placed by curvature: ``spacing=("curvature", c)`` of
:func:`gridjax.domains.boundary_nodes` (book 6.3: the Euler equation
s_xi sqrt(1 + c^2 K^2) = const of the curvature-adapted curve functional).

The test side is the graph y = A tanh(k x), -1 <= x <= 1 (A = 0.3, k = 10:
|K| from 0 at the inflection and the flat ends to 6.8 at x = +-0.14), as an
analytic :class:`~gridjax.domains.Curve` and as a tabulated
:class:`~gridjax.domains.Polyline`.  Measured (81 nodes, c = 1): the lifted arc
length per cell (8-point Gauss with the exact K) equal to 8.6e-5 relative (the
O(h^2) error of the side's 4097-sample table); the nodes within 1.7e-6 of
:func:`gridjax.surfaces.curvature_nodes` on the same curve (side length ~2.3);
a 2001-point polyline of the curve within 1.2e-5 of the analytic side.
"""
import jax.numpy as jnp
import numpy as np
import pytest

import gridjax as gj
from gridjax import domains as D
from gridjax.errors import GridError, NonFiniteError, ParameterError

A, k = 0.3, 10.0


def bottom(t):
    x = -1.0 + 2.0 * np.asarray(t)
    return np.stack([x, A * np.tanh(k * x)], axis=-1)


def slope(x):
    return A * k / np.cosh(k * x) ** 2


def curvature(x):
    y2 = -2.0 * A * k * k * np.tanh(k * x) / np.cosh(k * x) ** 2
    return np.abs(y2) / (1.0 + slope(x) ** 2) ** 1.5


def sides(first=None):
    """The tanh graph under the straight top y = 1.5 (a four-sided domain)."""
    yr = A * np.tanh(k)
    return (D.Curve(bottom) if first is None else first, [[1.0, yr], [1.0, 1.5]],
            [[-1.0, 1.5], [1.0, 1.5]], [[-1.0, -yr], [-1.0, 1.5]])


def lifted_per_cell(x, c):
    """int sqrt(1 + y'^2) sqrt(1 + c^2 K^2) dx over each cell [x_k, x_k+1]
    (8-point Gauss-Legendre with the exact K)."""
    g, w = np.polynomial.legendre.leggauss(8)
    a, b = x[:-1], x[1:]
    q = 0.5 * (a + b)[:, None] + 0.5 * (b - a)[:, None] * g
    lifted_speed = np.sqrt(1 + slope(q) ** 2) * np.sqrt(1 + (c * curvature(q)) ** 2)
    return 0.5 * (b - a) * (lifted_speed @ w)


@pytest.mark.parametrize("c", [0.1, 1.0, 3.0])
def test_lifted_arc_length_is_equidistributed(c):
    nodes = D.boundary_nodes(sides(), (81, 5), ("curvature", c))[0]
    L = lifted_per_cell(nodes[:, 0], c)
    assert L.max() / L.min() - 1 < 2e-3          # measured 8.6e-5 at c = 1
    np.testing.assert_allclose(nodes[:, 1], A * np.tanh(k * nodes[:, 0]), atol=1e-14)


def test_c_zero_is_arc_length():
    for dom in (sides(), "horseshoe", "quarter_annulus", "prokopov", "airfoil"):
        arc = D.boundary_nodes(dom, (23, 17), "arc")
        flat = D.boundary_nodes(dom, (23, 17), ("curvature", 0.0))
        for a, b in zip(arc, flat):
            np.testing.assert_allclose(b, a, rtol=0, atol=1e-12)


def test_agrees_with_surfaces_curvature_nodes():
    curve = gj.surfaces.graph_curve(lambda x: A * jnp.tanh(k * x), t=(-1.0, 1.0))
    for n, c in ((21, 0.3), (81, 1.0)):
        x = gj.surfaces.curvature_nodes(curve, n, c)
        nodes = D.boundary_nodes(sides(), (n, 5), ("curvature", c))[0]
        assert np.abs(nodes[:, 0] - x).max() < 1e-5          # measured 1.7e-6


def test_tabulated_side_agrees_with_analytic_side():
    xs = np.linspace(-1.0, 1.0, 2001)
    poly = D.Polyline(np.stack([xs, A * np.tanh(k * xs)], axis=-1))
    a = D.boundary_nodes(sides(), (81, 5), ("curvature", 1.0))[0]
    b = D.boundary_nodes(sides(poly), (81, 5), ("curvature", 1.0))[0]
    assert np.abs(a - b).max() < 5e-5                        # measured 1.2e-5
    np.testing.assert_allclose(poly.curvature()[1:-1], curvature(xs[1:-1]), rtol=2e-3,
                               atol=2e-3 * curvature(xs).max())


def test_nodes_cluster_where_the_curvature_is_large():
    arc = D.boundary_nodes(sides(), (41, 5), "arc")[0]
    nodes = D.boundary_nodes(sides(), (41, 5), ("curvature", 1.0))[0]
    ds = np.hypot(*np.diff(nodes, axis=0).T)
    K = curvature(0.5 * (nodes[1:, 0] + nodes[:-1, 0]))
    assert ds[np.argmax(K)] < 0.2 * ds[np.argmin(K)]
    assert ds.min() < 0.3 * np.hypot(*np.diff(arc, axis=0).T).min()
    assert np.corrcoef(np.log(ds), np.log(np.sqrt(1 + K ** 2)))[0, 1] < -0.95


def test_opposite_sides_keep_their_own_nodes_and_u_is_their_mean():
    b, r, t, l, u, v = D.boundary_nodes(sides(), (31, 9), ("curvature", 1.0))
    fb = D.transfinite._by_curvature(D.Curve(bottom), 31, 1.0)
    np.testing.assert_allclose(u, 0.5 * (fb + np.linspace(0, 1, 31)), atol=1e-15)
    np.testing.assert_allclose(v, np.linspace(0, 1, 9), atol=1e-15)    # straight sides
    np.testing.assert_allclose(np.diff(t[:, 0]), 2.0 / 30, atol=1e-14)  # straight top: arc
    g = D.tfi(sides(), (31, 9), ("curvature", 1.0)).grid()
    for row, side in ((g[:, 0], b), (g[-1], r), (g[:, -1], t), (g[0], l)):
        np.testing.assert_array_equal(row, side)


def test_built_in_domain_unfolded():
    m = D.structured("horseshoe", shape=(41, 21), spacing=("curvature", 1.0))
    assert gj.is_unfolded(m)
    arc = D.structured("horseshoe", shape=(41, 21), spacing="arc")
    assert np.abs(m.points - arc.points).max() > 1e-2
    alias = D.get("horseshoe").tfi((41, 21), "curvature")      # "curvature": c = 1
    np.testing.assert_array_equal(alias.points, m.points)


def test_bad_values():
    with pytest.raises(ParameterError, match="-1"):
        D.structured("square", (5, 5), spacing=("curvature", -1))
    with pytest.raises(NonFiniteError, match="nan"):
        D.structured("square", (5, 5), spacing=("curvature", float("nan")))
    with pytest.raises(ParameterError, match="'big'"):
        D.structured("square", (5, 5), spacing=("curvature", "big"))
    for bad in (("curvatur", 1.0), ("curvature",), ("curvature", 1.0, 2.0), "curvatures"):
        with pytest.raises(GridError, match="curvature"):
            D.boundary_nodes("square", (5, 5), bad)
