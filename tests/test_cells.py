"""Discrete Jacobian positivity (3.9), (3.10) and the corner-triangle split."""
import numpy as np

import gridjax as gj


def test_corner_jacobians_match_book_formula():
    rng = np.random.default_rng(0)
    pts = np.array([[0, 0], [2, 0.3], [2.2, 1.8], [-0.1, 1.1]]) + 0.05 * rng.standard_normal((4, 2))
    m = gj.QuadMesh(pts, np.array([[0, 1, 2, 3]]), fixed=np.zeros(4, bool))
    J = gj.corner_jacobians(m)[0]
    # book's clockwise vertices 1..4 are our 0, 3, 2, 1; its J_k (3.9):
    # J_k = (x_{k-1}-x_k)(y_{k+1}-y_k) - (y_{k-1}-y_k)(x_{k+1}-x_k)
    book = pts[[0, 3, 2, 1]]
    for k, ours in zip(range(4), [0, 3, 2, 1]):
        a, b, c = book[(k - 1) % 4], book[k], book[(k + 1) % 4]
        Jk = (a[0] - b[0]) * (c[1] - b[1]) - (a[1] - b[1]) * (c[0] - b[0])
        assert np.isclose(J[ours], Jk, rtol=1e-14)


def test_nonconvex_quad_detected():
    pts = np.array([[0, 0], [1, 0], [0.2, 0.2], [0, 1.0]])   # reflex at node 2
    m = gj.QuadMesh(pts, np.array([[0, 1, 2, 3]]), fixed=np.zeros(4, bool))
    J = gj.corner_jacobians(m)[0]
    assert (J <= 0).sum() == 1 and J[2] < 0
    assert not gj.is_unfolded(m) and gj.count_folded(m) == 1
    assert list(gj.folded_cells(m)) == [0]
    assert gj.min_jacobian(m) == J.min()


def test_active_only_ignores_terms_without_movable_nodes():
    # a cell with its reflex corner on fixed nodes only (corner angle >= pi, end of 4.5)
    pts = np.array([[0, 0], [1, 0], [0.2, 0.2], [0, 1.0]])
    m = gj.QuadMesh(pts, np.array([[0, 1, 2, 3]]), fixed=np.ones(4, bool))
    assert gj.count_folded(m) == 1 and gj.count_folded(m, active_only=True) == 0
