"""Orthogonality near the boundary (book 9.4) with the energy density (9.7), (9.5).

Angles and heights are measured by ``boundary_layer``: at boundary node a the
tangent is the central difference of its neighbours on the boundary, the grid
line leaving the boundary is x(a, 1) - x(a, 0), the height its normal component.
Only the two corner nodes of each side are excluded (there the grid line leaving
is the fixed adjacent side and the tangent is one-sided); the corner
neighbours are included.

d0 = 0.05 is the first node spacing of the adjacent (fixed) sides in both domains
(quarter annulus: the straight sides, 20 equal steps of 1/20; horseshoe: the
straight left/right sides), so the layer can have height d0 at the corners too:
a d0 that disagrees with the fixed nodes of the adjacent side cannot be met near
the corners (measured on the quarter annulus with d0 = 0.03 on all four sides,
one round from the harmonic grid: first-layer heights up to 2.3 d0 and angles
off by up to 21 degrees next to the corners).
"""
import jax.numpy as jnp
import numpy as np
import pytest

import gridjax as gj
from gridjax.errors import GridError, ShapeError, UnsupportedMeshError
from gridjax.functionals import orthogonal as O

from conftest import unit_grid

D0 = 0.05
N = 21


def _dev(mesh, sides, d0=D0):
    """max |angle - 90| (degrees) and min/max height/d0 over the non-corner nodes."""
    bl = O.boundary_layer(mesh, sides)
    ang = np.concatenate([v["angle"][1:-1] for v in bl.values()])
    h = np.concatenate([v["height"][1:-1] for v in bl.values()]) / d0
    return float(np.abs(ang - 90).max()), float(h.min()), float(h.max())


@pytest.fixture(scope="module")
def annulus():
    mesh = gj.domains.structured("quarter_annulus", shape=(N, N))
    harm = gj.optimize(mesh, gj.functionals.harmonic(), tol=1e-8)
    assert harm.converged
    return mesh, harm.mesh


@pytest.fixture(scope="module")
def horseshoe():
    mesh = gj.domains.structured("horseshoe", shape=(N, N))
    assert gj.is_unfolded(mesh)
    harm = gj.optimize(mesh, gj.functionals.harmonic(), tol=1e-8)
    assert harm.converged
    return mesh, harm.mesh


# -- the construction of 9.4 -------------------------------------------------------

def test_targets_on_a_straight_side_are_rectangles_and_follow_9_8():
    mesh = gj.QuadMesh.structured(unit_grid(11, 11))            # h = 0.1
    T = O.orthogonal_targets(mesh, 0.05, 3, sides="bottom", interior="square")
    I = 11
    for i in range(10):
        # j = 1: the cell of height d0 over the bottom side, bottom side (0,0)-(1,0)
        np.testing.assert_allclose(T[i], [[0, 0], [1, 0], [1, 0.5], [0, 0.5]], atol=1e-14)
        # j = 2: s = 1/2 between the first cell and the square (9.8)
        np.testing.assert_allclose(T[i + (I - 1)], [[0, 0], [1, 0], [1, 0.75], [0, 0.75]],
                                   atol=1e-14)
        # j = N_j = 3 and beyond: the interior target (square)
        np.testing.assert_allclose(T[i + 2 * (I - 1)], [[0, 0], [1, 0], [1, 1], [0, 1]],
                                   atol=1e-14)
    # the other sides in local vertex order: the left side's first column has its
    # boundary edge 3 -> 0, so in the local frame (edge 0 -> 1 transverse) the
    # target is 0.5 wide and 1 tall
    T = O.orthogonal_targets(mesh, 0.05, 1, sides="left", interior="square")
    np.testing.assert_allclose(T[5 * (I - 1)], [[0, 0], [1, 0], [1, 2], [0, 2]], atol=1e-13)


def test_orthogonal_vector_is_the_books_intersection_of_offset_lines():
    mesh = gj.domains.structured("horseshoe", shape=(N, N))
    d0 = 0.05
    r = O.boundary_vectors(mesh, "bottom", d0)
    P = mesh.grid()[:, 0]
    a = np.arange(1, N - 1)
    def normal(p, q):                                   # the book's r_1, length d0
        l = np.hypot(*(q - p).T)
        return np.stack([d0 * (-q[:, 1] + p[:, 1]), d0 * (q[:, 0] - p[:, 0])], 1) / l[:, None]
    r1, r2 = normal(P[a - 1], P[a]), normal(P[a], P[a + 1])
    x1, y1, x2, y2 = r1[:, 0], r1[:, 1], r2[:, 0], r2[:, 1]
    n1, n2 = (r1 ** 2).sum(1), (r2 ** 2).sum(1)
    D = x1 * y2 - x2 * y1                               # non-zero on the curved side
    assert np.abs(D).min() > 1e-5
    book = np.stack([(y2 * n1 - y1 * n2) / D, -(x2 * n1 - x1 * n2) / D], 1)
    np.testing.assert_allclose(r[1:-1], book, rtol=1e-9, atol=1e-12)
    # r_1 (r - r_1) = 0 and r_2 (r - r_2) = 0
    np.testing.assert_allclose(((r[1:-1] - r1) * r1).sum(1), 0, atol=1e-15)
    np.testing.assert_allclose(((r[1:-1] - r2) * r2).sum(1), 0, atol=1e-15)
    # end nodes: along the adjacent side, normal component d0
    cross = lambda u, v: u[0] * v[1] - u[1] * v[0]  # noqa: E731
    left = mesh.grid()[0, 1] - P[0]
    assert abs(cross(left, r[0])) < 1e-15
    t = (P[1] - P[0]) / np.hypot(*(P[1] - P[0]))
    assert abs(cross(t, r[0]) - d0) < 1e-14


def test_cells_outside_the_layers_keep_the_interior_shape(horseshoe):
    mesh, _ = horseshoe
    T = O.orthogonal_targets(mesh, D0, 2, sides=("bottom",))
    v = mesh.points[mesh.cells]
    z = v[..., 0] + 1j * v[..., 1]
    z = (z - z[:, :1]) / (z[:, 1:2] - z[:, :1])
    ref = np.stack([z.real, z.imag], -1)
    j = np.arange(mesh.n_cells) // (N - 1)
    np.testing.assert_allclose(T[j >= 1], ref[j >= 1], atol=1e-12)
    assert np.abs(T[j == 0] - ref[j == 0]).max() > 0.1


# -- optimised grids ---------------------------------------------------------------

def test_quarter_annulus_arcs_orthogonal_with_height_d0(annulus):
    """Start: the harmonic grid, orthogonal to the arcs already (0.34 deg) but with
    first-layer heights 0.72-1.34 d0.  One round of the 9.4 functional (interior
    targets: the harmonic grid's shapes) measured 1.99 deg, heights 0.97-1.01 d0;
    three rounds (interior targets re-taken from the last grid) 0.42 deg and
    0.997-1.002 d0; square interior targets 1.14 deg, 0.55-0.70 d0."""
    _, harm = annulus
    sides = ("left", "right")
    a_h, lo_h, hi_h = _dev(harm, sides)
    assert a_h < 0.5 and lo_h < 0.75 and hi_h > 1.3           # harmonic: height not d0
    one = gj.optimize(harm, O.boundary_orthogonal(harm, D0, 2, sides=sides), tol=1e-8)
    assert one.converged and gj.is_unfolded(one.mesh)
    a1, lo1, hi1 = _dev(one.mesh, sides)
    assert 1.5 < a1 < 2.5 and 0.95 < lo1 and hi1 < 1.05
    res = O.orthogonalize(one.mesh, D0, 2, rounds=2, sides=sides, tol=1e-8)
    assert res.converged and gj.is_unfolded(res.mesh)
    a, lo, hi = _dev(res.mesh, sides)
    assert a < 1.0 and 0.95 < lo and hi < 1.05
    assert a < 0.6 and 0.99 < lo and hi < 1.01                 # measured 0.42, 0.997-1.002
    np.testing.assert_array_equal(res.mesh.points[res.mesh.fixed], harm.points[harm.fixed])


def test_horseshoe_inner_arc_orthogonal_from_tfi(horseshoe):
    """Horseshoe, inner arc (the bottom side, turning 170 deg): the harmonic grid
    meets it at up to 17.2 deg off orthogonal.  From the TFI start, measured:
    1 round 3.7 deg, 1.05-1.14 d0; 2 rounds 0.73 deg, 1.001-1.038 d0; 3 rounds
    0.34 deg, 1.002-1.013 d0; 5 rounds 0.09 deg, 1.003-1.004 d0.  Square
    interior targets (the book's default reading): 5.7 deg, 0.46-0.58 d0."""
    mesh, harm = horseshoe
    a_h, _, _ = _dev(harm, ("bottom",))
    assert a_h > 15.0
    res = O.orthogonalize(mesh, D0, 2, rounds=3, sides=("bottom",), tol=1e-8)
    assert res.converged and gj.is_unfolded(res.mesh)
    a, lo, hi = _dev(res.mesh, ("bottom",))
    assert a < 1.0 and 0.95 < lo and hi < 1.05
    assert a < 0.5 and 0.995 < lo and hi < 1.015                # measured 0.34, 1.002-1.013


def test_two_metric_with_a_control(annulus):
    """Two-metric functional of 9.5 on the orthogonal grid, control
    f = tanh(10 (r - 1.5)) (a layer between the arcs, f flat at the arcs).
    c_a = 0.1: angles stay within 0.32 deg, but the first layer grows to
    1.04-1.16 d0 (adaptation pulls cells towards r = 1.5 and, the energy density
    being scale invariant per cell, the layer is stretched with its
    neighbours); c_a = 0.3: 5.8 deg and 1.2-3.7 d0.  (Adaptive-harmonic from the
    harmonic grid: 2.0 deg, 0.76-1.40 d0 at c_a = 0.1; 5.0 deg at 0.3.)  Measured."""
    _, harm = annulus
    sides = ("left", "right")
    orth = O.orthogonalize(harm, D0, 2, rounds=3, sides=sides, tol=1e-8).mesh
    f = lambda x: jnp.tanh(10 * (jnp.hypot(x[:, 0], x[:, 1]) - 1.5))  # noqa: E731
    out = {}
    for ca in (0.1, 0.3):
        fun = O.boundary_orthogonal(orth, D0, 2, sides=sides, control=f, c_a=ca)
        res = gj.optimize(orth, fun, solver="newton", tol=1e-8)
        assert res.converged and gj.is_unfolded(res.mesh)
        out[ca] = _dev(res.mesh, sides)
    a, lo, hi = out[0.1]
    assert a < 0.5 and 1.02 < lo and hi < 1.2
    a, lo, hi = out[0.3]
    assert 4.0 < a < 8.0 and lo > 1.2 and hi > 3.0
    # the layer really is adapted: the radial spacing at r = 1.5 shrinks
    g = res.mesh.grid()
    rad = np.hypot(g[..., 0], g[..., 1])[:, N // 2]
    dr = np.diff(rad)
    mid = np.argmin(np.abs(rad[:-1] + dr / 2 - 1.5))
    assert dr[mid] < 0.5 * D0


# -- bad input ---------------------------------------------------------------------

def test_bad_input_names_the_parameter(square11):
    tri = gj.TriMesh.from_quads(square11)
    with pytest.raises(UnsupportedMeshError, match="structured"):
        O.orthogonal_targets(tri, 0.05)
    unstructured = gj.QuadMesh(square11.points, square11.cells)
    with pytest.raises(UnsupportedMeshError, match="shape is None"):
        O.boundary_orthogonal(unstructured, 0.05)
    renumbered = gj.QuadMesh(square11.points, square11.cells[:, [1, 2, 3, 0]], shape=(11, 11))
    with pytest.raises(UnsupportedMeshError, match="cell 0 is not numbered"):
        O.orthogonal_targets(renumbered, 0.05)
    for d0 in (0.0, -1.0, np.nan, "x"):
        with pytest.raises(ShapeError, match="d0"):
            O.orthogonal_targets(square11, d0)
    with pytest.raises(ShapeError, match="d0: no value for side"):
        O.orthogonal_targets(square11, {"bottom": 0.05}, sides=("bottom", "top"))
    with pytest.raises(ShapeError, match="layers = 11 exceeds the 10 cell rows"):
        O.orthogonal_targets(square11, 0.05, 11)
    for layers in (0, 2.5, True):
        with pytest.raises(ShapeError, match="layers"):
            O.orthogonal_targets(square11, 0.05, layers)
    with pytest.raises(ShapeError, match="unknown side 'north'"):
        O.orthogonal_targets(square11, 0.05, sides=("north",))
    with pytest.raises(ShapeError, match="interior"):
        O.orthogonal_targets(square11, 0.05, interior=np.zeros((3, 4, 2)))
    with pytest.raises(ShapeError, match="rounds"):
        O.orthogonalize(square11, 0.05, rounds=0)
    # a d0 so large that the offset targets invert: named cell
    pts = unit_grid(11, 11).copy()
    pts[:, 0, 1] = 0.05 * np.sin(6 * np.pi * pts[:, 0, 0])          # wavy bottom
    wavy = gj.QuadMesh.structured(pts)
    with pytest.raises(ShapeError, match="target shape of cell"):
        O.orthogonal_targets(wavy, 5.0, sides="bottom")
    assert issubclass(ShapeError, GridError)
    # inputs are untouched
    before = square11.points.copy()
    O.orthogonal_targets(square11, 0.05, 2)
    np.testing.assert_array_equal(square11.points, before)
