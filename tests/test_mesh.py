"""Meshes: the book's numbering (3.4), validation, orientation, immutability."""
import warnings

import numpy as np
import pytest

import gridjax as gj
from gridjax import errors


def unit_grid(istar, jstar):
    return np.stack(np.meshgrid(np.linspace(0, 1, istar), np.linspace(0, 1, jstar),
                                indexing="ij"), -1)


def test_book_numbering_and_cells():
    shape = (4, 3)
    m = gj.QuadMesh.structured(unit_grid(*shape))
    # n(i, j) = i + (j - 1) i*, N(i, j) = i + (j - 1)(i* - 1)   (3.4)
    assert gj.node_number(2, 3, shape) == 2 + 2 * 4
    assert gj.cell_number(3, 2, shape) == 3 + 1 * 3
    g = m.grid()
    for i in range(1, 5):
        for j in range(1, 4):
            np.testing.assert_array_equal(m.points[gj.node_number(i, j, shape) - 1],
                                          g[i - 1, j - 1])
    # cell N(i,j) holds n(i,j), n(i+1,j), n(i+1,j+1), n(i,j+1): the book's
    # n(N,1..4) = n(i,j), n(i,j+1), n(i+1,j+1), n(i+1,j) reversed
    i, j = 2, 2
    c = m.cells[gj.cell_number(i, j, shape) - 1] + 1
    book = [gj.node_number(i, j, shape), gj.node_number(i, j + 1, shape),
            gj.node_number(i + 1, j + 1, shape), gj.node_number(i + 1, j, shape)]
    assert list(c) == [book[0], book[3], book[2], book[1]]
    assert m.fixed.sum() == 2 * 4 + 2 * 3 - 4
    assert (gj.corner_jacobians(m) > 0).all()


def test_unstructured_conversion_and_triangles():
    m = gj.QuadMesh.structured(unit_grid(5, 5))
    u = gj.QuadMesh(m.points, m.cells)           # same mesh without the shape
    assert u.shape is None and (u.fixed == m.fixed).all()
    t = gj.TriMesh.from_quads(m)
    assert t.n_cells == 2 * m.n_cells and gj.is_unfolded(t)


def test_immutable_and_inputs_not_aliased():
    g = unit_grid(4, 4)
    pts = gj.mesh.grid_to_points(g)
    m = gj.QuadMesh(pts, gj.mesh.structured_cells((4, 4)))
    pts[5] = 99.0
    assert m.points[5, 0] != 99.0
    with pytest.raises(ValueError):
        m.points[0, 0] = 1.0


@pytest.mark.parametrize("bad, exc, words", [
    (dict(points=np.array([[0, 0], [1, 0], [1, 1], [np.nan, 1.0]])), errors.NonFiniteError, "node 3"),
    (dict(points=np.zeros((4, 3))), errors.ShapeError, "(n, 2)"),
    (dict(points=np.array([["a", "b"]] * 4)), errors.ShapeError, "dtype"),
    (dict(cells=np.array([[0, 1, 2, 7]])), errors.CellIndexError, "cell 0 references node 7"),
    (dict(cells=np.array([[0, 1, 2, 3], [0, 1, 1, 3]])), errors.CellIndexError, "cell 1 repeats"),
    (dict(cells=np.array([[0.0, 1, 2, 3]])), errors.ShapeError, "integer"),
    (dict(cells=np.zeros((0, 4), int)), errors.EmptyMeshError, "no cells"),
    (dict(points=np.zeros((0, 2))), errors.EmptyMeshError, "no nodes"),
    (dict(cells=np.array([[0, 1, 2]])), errors.ShapeError, "(m, 4)"),
    (dict(fixed=np.array([1, 0, 0, 1])), errors.ShapeError, "boolean"),
    (dict(fixed=np.zeros(3, bool)), errors.ShapeError, "shape (4,)"),
])
def test_bad_input_raises_grid_error(bad, exc, words):
    kw = dict(points=np.array([[0, 0], [1, 0], [1, 1], [0, 1.0]]),
              cells=np.array([[0, 1, 2, 3]]))
    kw.update(bad)
    with pytest.raises(exc) as info:
        gj.QuadMesh(**kw)
    assert isinstance(info.value, gj.GridError)
    assert words in str(info.value)


def test_clockwise_mesh_is_reoriented_with_warning():
    m = gj.QuadMesh.structured(unit_grid(4, 4))
    with pytest.warns(UserWarning, match="clockwise"):
        cw = gj.QuadMesh(m.points, m.cells[:, ::-1])
    assert gj.is_unfolded(cw)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gj.QuadMesh(m.points, m.cells)           # counter-clockwise: no warning


def test_folded_start_points_to_untangle():
    m = gj.domains.structured("swan3", (21, 21))
    assert not gj.is_unfolded(m)
    with pytest.raises(errors.FoldedMeshError, match="untangle") as info:
        gj.optimize(m, max_iter=5)
    assert "cell" in str(info.value)


@pytest.mark.parametrize("offset,scale", [(1e10, 1.0), (5e6, 1e-3), (1e12, 1.0),
                                          (-3e11, 1e2), (0.0, 1e-150), (0.0, 1e100)])
def test_orientation_is_translation_and_scale_free(offset, scale):
    """A valid counter-clockwise grid far from the origin or at an extreme scale is
    kept as it is (no 'clockwise' warning, unfolded); its mirror image is
    reoriented with the warning."""
    import warnings
    g = np.stack(np.meshgrid(np.linspace(0, 1, 5), np.linspace(0, 1, 5), indexing="ij"), -1)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        m = gj.QuadMesh.structured(g * scale + offset)
    assert np.array_equal(m.cells, gj.QuadMesh.structured(g).cells)
    assert gj.is_unfolded(m)
    mirrored = np.array(m.points)
    mirrored[:, 0] = 2 * offset - mirrored[:, 0]
    with pytest.warns(UserWarning, match="clockwise"):
        r = gj.QuadMesh(mirrored, m.cells)
    assert gj.is_unfolded(r)


@pytest.mark.parametrize("scale", [1e-50, 1e50])
def test_extreme_but_representable_scales_give_the_unit_grid(scale):
    """The built-in functionals are scale-free: the same iterations and grid."""
    m = gj.domains.structured("quarter_annulus", (7, 7))
    ref = gj.optimize(m, tol=1e-8)
    res = gj.optimize(m.with_points(m.points * scale), tol=1e-8)
    assert res.converged and res.iterations == ref.iterations
    assert np.abs(res.mesh.points / scale - ref.mesh.points).max() < 1e-9


@pytest.mark.parametrize("scale", [1e-100, 1e-150, 1e100])
def test_scales_float64_cannot_differentiate_are_refused_by_name(scale):
    # measured before this check: 1e-100 gave a NaN residual blamed on the control
    # function, 1e100 ran 50 000 iterations, 1e120 "converged" after one
    m = gj.domains.structured("quarter_annulus", (7, 7))
    m = m.with_points(m.points * scale)
    for run in (lambda: gj.optimize(m), lambda: gj.optimize(m, solver="newton"),
                lambda: gj.untangle(m)):
        with pytest.raises(gj.errors.ScaleError, match=r"typical \|det J\| is .*e[-+]\d+"):
            run()
