"""gridjax.fem: the FEM of chapter 11 and the error measures of chapter 12.

Book conventions: the book numbers a cell's vertices 1, 2, 3, 4 clockwise,
n(i,j), n(i,j+1), n(i+1,j+1), n(i+1,j); ours are counter-clockwise, so the
book's list of a cell c is c[[0, 3, 2, 1]] (book k <-> ours BOOK[k-1]).
"""
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from functools import partial

import gridjax as gj
from gridjax import fem
from gridjax.errors import GridError, NonFiniteError, ShapeError
from gridjax.mesh import grid_to_points, points_to_grid

BOOK = np.array([0, 3, 2, 1])        # book vertex k (1..4) is our local BOOK[k-1]


def square(n, a=1.0):
    t = np.linspace(0.0, a, n)
    return gj.QuadMesh.structured(np.stack(np.meshgrid(t, t, indexing="ij"), -1))


def wavy(n, amp=0.06):
    """Unit square, curvilinear interior lines, boundary unchanged, convex cells."""
    t = np.linspace(0.0, 1.0, n)
    X, Y = np.meshgrid(t, t, indexing="ij")
    g = np.stack([X + amp * np.sin(2 * np.pi * X) * np.sin(np.pi * Y),
                  Y + amp * np.sin(np.pi * X) * np.sin(2 * np.pi * Y)], -1)
    return gj.QuadMesh.structured(g)


def tri_to_quads(n):
    """Unstructured quads: every triangle of a split n x n square -> 3 quads
    (vertex, edge midpoint, centroid, edge midpoint); valences 3, 4 and 6."""
    base = square(n)
    tri = gj.TriMesh.from_quads(base)
    x, T = base.points, tri.cells
    e = np.concatenate([T[:, [0, 1]], T[:, [1, 2]], T[:, [2, 0]]])
    key = np.sort(e, 1)
    uniq, inv = np.unique(key, axis=0, return_inverse=True)
    inv = inv.ravel().reshape(3, -1).T                       # (t, 3): ab, bc, ca
    nm, nt = uniq.shape[0], T.shape[0]
    mid = x[uniq].mean(1)
    cen = x[T].mean(1)
    pts = np.concatenate([x, mid, cen])
    M = inv + x.shape[0]
    G = np.arange(nt) + x.shape[0] + nm
    q = np.concatenate([np.stack([T[:, 0], M[:, 0], G, M[:, 2]], 1),
                        np.stack([T[:, 1], M[:, 1], G, M[:, 0]], 1),
                        np.stack([T[:, 2], M[:, 2], G, M[:, 1]], 1)])
    return gj.QuadMesh(pts, q)


def order(errs):
    e = np.asarray(errs)
    return np.log2(e[:-1] / e[1:])


# ------------------------------------------------------------ local matrices
def test_b_local_is_the_exact_boundary_integral_and_the_book_table():
    rng = np.random.default_rng(1)
    xq = np.array([[0.0, 0.0], [1.3, 0.2], [1.1, 1.4], [-0.2, 0.9]])     # convex, ccw
    u, v = rng.normal(size=4), rng.normal(size=4)
    # int_Q (u_x v_y - u_y v_x) dx dy = int (u_xi v_eta - u_eta v_xi) dxi deta:
    # a bilinear integrand in (xi, eta), exact with 2x2 Gauss
    xi, eta, w = fem.QUADRATURES["gauss"]
    _, Nx, Ne = fem._shape(xi, eta)
    exact = np.sum(w * ((Nx @ u) * (Ne @ v) - (Ne @ u) * (Nx @ v)))
    assert v @ fem.B_LOCAL @ u == pytest.approx(exact, rel=1e-13)
    # the B block does not depend on the geometry: one cell mesh, p = 1
    sys1 = fem.assemble(gj.QuadMesh(xq, np.array([[0, 1, 2, 3]])), p=1.0)
    np.testing.assert_allclose(sys1.dense("B"), fem.B_LOCAL, atol=1e-15)
    # book numbering: u1..u4 = u[BOOK]
    U, V = u[BOOK], v[BOOK]
    corrected = ((U[0] + U[3]) / 2 * (V[3] - V[0]) + (U[3] + U[2]) / 2 * (V[2] - V[3])
                 + (U[2] + U[1]) / 2 * (V[1] - V[2]) + (U[0] + U[1]) / 2 * (V[0] - V[1]))
    printed = corrected - (U[0] + U[1]) / 2 * (V[0] - V[1]) \
        + (U[0] + U[1]) / 2 * (V[1] - V[0])               # last term as printed
    assert corrected == pytest.approx(exact, rel=1e-13)
    assert abs(printed - exact) > 1e-3                      # MISPRINT: (v2 - v1)
    # printed table b_12 = 1/2, b_14 = -1/2, b_23 = 1/2, b_34 = 1/2, b_kk = 0, b_13 =
    # b_24 = 0, b_ij = -b_ji, as a (test, trial) matrix in book numbering
    bt = np.zeros((4, 4))
    bt[0, 1], bt[0, 3], bt[1, 2], bt[2, 3] = 0.5, -0.5, 0.5, 0.5
    bt = bt - bt.T
    np.testing.assert_array_equal(fem.B_LOCAL[np.ix_(BOOK, BOOK)], bt)
    assert V @ bt @ U == pytest.approx(exact, rel=1e-13)


def _vertex_rule_by_hand(xq):
    """I_A^h = 1/4 sum_k grad u . grad v J |_k with the vertex gradients from the
    two edges at vertex k (x_xi, x_eta of the bilinear map there), numpy."""
    K = np.zeros((4, 4))
    xi = [0, 1, 1, 0]
    eta = [0, 0, 1, 1]
    for k in range(4):
        # x_xi along the xi-edge through vertex k, x_eta along the eta-edge
        a_xi = (0, 1) if eta[k] == 0 else (3, 2)
        a_eta = (0, 3) if xi[k] == 0 else (1, 2)
        M = np.stack([xq[a_xi[1]] - xq[a_xi[0]], xq[a_eta[1]] - xq[a_eta[0]]], 1)
        D = np.zeros((2, 4))
        D[0, a_xi[1]], D[0, a_xi[0]] = 1, -1
        D[1, a_eta[1]], D[1, a_eta[0]] = 1, -1
        Gr = np.linalg.solve(M.T, D)                         # physical gradients (2, 4)
        K += 0.25 * np.linalg.det(M) * Gr.T @ Gr
    return K


def test_a_local_vertex_rule_and_gauss_rule():
    xq = np.array([[0.0, 0.0], [1.3, 0.2], [1.1, 1.4], [-0.2, 0.9]])
    one = gj.QuadMesh(xq, np.array([[0, 1, 2, 3]]))
    r = np.array([1.0, 2.0, 3.0, 6.0])                       # r_cell = 3
    A = np.asarray(fem.assemble(one, r=r).dense("A"))
    np.testing.assert_allclose(A, 3.0 * _vertex_rule_by_hand(xq), rtol=1e-13, atol=1e-14)
    assert np.allclose(A, A.T) and abs(A.sum(1)).max() < 1e-13   # constants in kernel
    # 2x2 Gauss is exact on the unit square: the classical bilinear stiffness
    sq = gj.QuadMesh(np.array([[0.0, 0], [1, 0], [1, 1], [0, 1]]), np.array([[0, 1, 2, 3]]))
    ref = np.array([[4, -1, -2, -1], [-1, 4, -1, -2], [-2, -1, 4, -1], [-1, -2, -1, 4]]) / 6
    np.testing.assert_allclose(fem.assemble(sq, quadrature="gauss").dense("A"), ref,
                               atol=1e-15)
    # the vertex rule on the square: 1/2 x the graph Laplacian of the 4-cycle
    lap = np.array([[1, -.5, 0, -.5], [-.5, 1, -.5, 0], [0, -.5, 1, -.5], [-.5, 0, -.5, 1]])
    np.testing.assert_allclose(fem.assemble(sq).dense("A"), lap, atol=1e-15)


def test_load_vector_quadratures():
    m = wavy(9)
    for quad in ("vertex", "gauss"):
        F = np.asarray(fem.assemble(m, f=1.0, quadrature=quad).load)
        # sum_a f_a = int 1 dOmega = |Omega| = 1: both rules integrate the
        # bilinear J(xi, eta) exactly
        assert F.sum() == pytest.approx(1.0, rel=1e-13)
    # f = x: int x dOmega = 1/2, exact for the Gauss rule (integrand cubic in xi)
    F = fem.assemble(m, f=lambda x, y: x, quadrature="gauss").load
    assert float(F.sum()) == pytest.approx(0.5, rel=1e-13)
    Fn = fem.assemble(m, f=np.asarray(m.points[:, 0]), quadrature="gauss").load
    np.testing.assert_allclose(Fn, F, rtol=1e-12, atol=1e-15)   # x is bilinear


# ------------------------------------------------------------ matrix properties
def test_b_skew_c_symmetric_psd_and_constant_p():
    m = wavy(9)
    rng = np.random.default_rng(3)
    p = rng.normal(size=m.n_nodes)
    s = fem.assemble(m, r=1.0, p=p, scheme="upstream")
    B, C = np.asarray(s.dense("B")), np.asarray(s.dense("C"))
    assert abs(B + B.T).max() == 0.0
    assert abs(B).max() > 0.1
    assert abs(C - C.T).max() == 0.0
    lam = np.linalg.eigvalsh(C)
    assert lam.min() > -1e-13 * lam.max() and lam.max() > 0.1
    u = rng.normal(size=m.n_nodes)
    assert u @ B @ u == pytest.approx(0.0, abs=1e-13)
    # the book calls C positive definite; it is only semi-definite: constants are
    # in its kernel, and it vanishes for constant p (no flow)
    assert abs(C @ np.ones(m.n_nodes)).max() < 1e-13
    s0 = fem.assemble(m, p=2.5, scheme="upstream")
    assert abs(np.asarray(s0.C)).max() == 0.0
    # constant p: int p (u_x v_y - u_y v_x) = p oint u dv = 0 for v = 0 on Gamma,
    # so the interior rows of B vanish
    B0 = np.asarray(s0.dense("B"))
    assert abs(B0[~m.fixed]).max() < 1e-15 and abs(B0).max() > 0.1


def _book_upwind(m, p, u):
    """(11.9)/(11.10) typed from the book on a structured grid, numpy: the box
    method flux through dE_ij with the cell values p_{i+-1/2, j+-1/2}."""
    istar, jstar = m.shape
    P = points_to_grid(np.asarray(p)[:, None], m.shape)[..., 0]
    U = points_to_grid(np.asarray(u)[:, None], m.shape)[..., 0]
    pc = 0.25 * (P[:-1, :-1] + P[1:, :-1] + P[1:, 1:] + P[:-1, 1:])   # p_{i+1/2,j+1/2}
    i = np.arange(1, istar - 1)[:, None]
    j = np.arange(1, jstar - 1)[None, :]
    ne, nw, sw, se = pc[i, j], pc[i - 1, j], pc[i - 1, j - 1], pc[i, j - 1]
    qN, qW, qS, qE = ne - nw, nw - sw, sw - se, se - ne   # [p1-p2], [p2-p3], ...
    uc = U[i, j]
    up = lambda q, unb: np.where(q >= 0, uc, unb)          # noqa: E731  (11.10)
    out = np.zeros_like(U)
    out[1:-1, 1:-1] = (qN * up(qN, U[i, j + 1]) + qE * up(qE, U[i + 1, j])
                       + qS * up(qS, U[i, j - 1]) + qW * up(qW, U[i - 1, j]))
    central = np.zeros_like(U)
    central[1:-1, 1:-1] = (qN * (uc + U[i, j + 1]) + qE * (uc + U[i + 1, j])
                           + qS * (uc + U[i, j - 1]) + qW * (uc + U[i - 1, j])) / 2
    return grid_to_points(out[..., None])[:, 0], grid_to_points(central[..., None])[:, 0]


def test_upstream_is_the_book_box_method():
    """B + C reproduces (11.9)-(11.10) and B alone its centred part (11.12), at
    every interior node of a curvilinear grid with a random nodal p."""
    m = wavy(9)
    rng = np.random.default_rng(5)
    p = rng.normal(size=m.n_nodes)
    u = rng.normal(size=m.n_nodes)
    s = fem.assemble(m, p=p, scheme="upstream")
    upw, cen = _book_upwind(m, p, u)
    inner = ~m.fixed
    np.testing.assert_allclose((s.dense("B") @ u)[inner], cen[inner], atol=1e-13)
    np.testing.assert_allclose(((s.dense("B") + s.dense("C")) @ u)[inner], upw[inner],
                               atol=1e-13)


def test_stencil_of_minus_laplace_plus_ux_on_a_square_grid():
    """End of 11.2: -Delta u + u_x = 0 (r = 1, q = (1, 0) = (-p_y, p_x): p = -y)."""
    n, a = 9, 2.0
    m = square(n, a)
    h = a / (n - 1)
    c = gj.node_number(5, 5, m.shape) - 1                     # an interior node
    nb = lambda di, dj: gj.node_number(5 + di, 5 + dj, m.shape) - 1   # noqa: E731
    ring = [(di, dj) for di in (-1, 0, 1) for dj in (-1, 0, 1) if (di, dj) != (0, 0)]

    def row(scheme, quadrature):
        K = np.asarray(fem.assemble(m, r=1.0, p=lambda x, y: -y, scheme=scheme,
                                    quadrature=quadrature).dense("K"))
        return K[c]

    # the printed stencil (8 u_ij - sum of 8 neighbours)/3 + h (u_ij - u_{i-1,j}) is
    # the upstream scheme with *exact* (2x2 Gauss) integration of A ...
    R = row("upstream", "gauss")
    assert R[c] == pytest.approx(8 / 3 + h, rel=1e-13)
    for di, dj in ring:
        assert R[nb(di, dj)] == pytest.approx(-1 / 3 - (h if (di, dj) == (-1, 0) else 0),
                                              rel=1e-13)
    assert np.count_nonzero(np.abs(R) > 1e-14) == 9
    # ... with the book's vertex quadrature I_A^h it is the 5-point Laplacian
    R = row("upstream", "vertex")
    assert R[c] == pytest.approx(4 + h, rel=1e-13)
    for di, dj in ring:
        want = (-1.0 if di * dj == 0 else 0.0) - (h if (di, dj) == (-1, 0) else 0)
        assert R[nb(di, dj)] == pytest.approx(want, abs=1e-13)
    # the standard scheme: centred convection h/2 (u_{i+1,j} - u_{i-1,j})
    R = row("standard", "vertex")
    assert R[c] == pytest.approx(4.0, rel=1e-13)
    assert R[nb(1, 0)] == pytest.approx(-1 + h / 2, rel=1e-13)
    assert R[nb(-1, 0)] == pytest.approx(-1 - h / 2, rel=1e-13)
    # consistency: applied to u = x^2 - y^2 + 3x the row is h^2 (-Delta u + u_x)
    x, y = m.points[:, 0], m.points[:, 1]
    uq = x ** 2 - y ** 2 + 3 * x
    R = row("standard", "gauss")
    assert R @ uq == pytest.approx(h ** 2 * (2 * x[c] + 3), rel=1e-12)


# ------------------------------------------------------------ convergence
def _manufactured():
    u = lambda x, y: jnp.sin(jnp.pi * x) * jnp.sin(jnp.pi * y) * jnp.exp(x - 0.5 * y)  # noqa
    r = lambda x, y: 1.0 + 0.5 * x ** 2 + 0.25 * jnp.sin(jnp.pi * y)                   # noqa
    p = lambda x, y: x ** 2 * y - 0.5 * jnp.cos(2 * y)                                 # noqa
    ux, uy = jax.grad(u, 0), jax.grad(u, 1)

    def lhs(x, y):   # (11.1a) by autodiff
        return (-jax.grad(lambda a, b: p(a, b) * ux(a, b), 1)(x, y)
                + jax.grad(lambda a, b: p(a, b) * uy(a, b), 0)(x, y)
                - jax.grad(lambda a, b: r(a, b) * ux(a, b), 0)(x, y)
                - jax.grad(lambda a, b: r(a, b) * uy(a, b), 1)(x, y))

    f = jax.jit(lambda x, y: jax.vmap(lhs)(x.ravel(), y.ravel()).reshape(x.shape))
    grad = jax.jit(lambda x, y: (jax.vmap(ux)(x.ravel(), y.ravel()).reshape(x.shape),
                                 jax.vmap(uy)(x.ravel(), y.ravel()).reshape(x.shape)))
    return u, grad, r, p, f


_MANUFACTURED = _manufactured()


def _convergence(scheme, sizes, mesh=wavy, quadrature="vertex"):
    u, grad, r, p, f = _MANUFACTURED
    rows = []
    for n in sizes:
        m = mesh(n)
        uh = fem.solve(m, r=r, p=p, f=f, scheme=scheme, quadrature=quadrature)
        e = fem.integral_errors(m, uh, u, grad, order=4)
        nod = np.abs(np.asarray(uh) - np.asarray(u(m.points[:, 0], m.points[:, 1]))).max()
        rows.append((float(e["H1"]), float(e["norm1_book"]), float(e["L2"]), nod))
    return np.array(rows)


def test_standard_fem_converges_on_a_curvilinear_grid():
    """11.1: ||u - u^h||_1 <= c h.  Measured on 9^2, 17^2, 33^2 (wavy grid,
    variable r and p, vertex quadrature): H1 orders 1.02, 1.01 -- the H1 norm
    (with the square root) is O(h); the book's ||.||_1, printed without the
    square root, is its square and is O(h^2) (orders 2.03, 2.01).  L2 orders
    1.98, 1.99 and nodal max 2.00, 1.99."""
    e = _convergence("standard", (9, 17, 33))
    oh1, obook, ol2, onod = (order(e[:, k]) for k in range(4))
    assert np.all(np.abs(oh1 - 1.0) < 0.05), oh1
    assert np.all(np.abs(obook - 2.0) < 0.1), obook
    assert np.all(np.abs(ol2 - 2.0) < 0.05), ol2
    assert np.all(np.abs(onod - 2.0) < 0.05), onod


def test_upstream_fem_converges_first_order():
    """11.2: the upstream scheme is first order.  Same grids and data as above:
    H1 orders 1.00, 1.00 (the O(h) claim of 11.2), but, unlike the standard
    scheme, L2 orders 1.09, 1.03 and nodal 0.83, 0.91: first order."""
    e = _convergence("upstream", (9, 17, 33))
    oh1, ol2, onod = order(e[:, 0]), order(e[:, 2]), order(e[:, 3])
    assert np.all(np.abs(oh1 - 1.0) < 0.05), oh1
    assert np.all(np.abs(ol2 - 1.06) < 0.06), ol2
    assert np.all((onod > 0.75) & (onod < 1.0)), onod


def test_unstructured_quads_converge():
    """Any QuadMesh: quads from split triangles (valence 3, 4, 6 nodes), 3 x 2 x
    (n-1)^2 cells for n = 3, 5, 9: measured H1 orders 0.97, 1.00, L2 1.98, 2.00."""
    e = _convergence("standard", (3, 5, 9), mesh=tri_to_quads)
    assert np.all(np.abs(order(e[:, 0]) - 1.0) < 0.05), order(e[:, 0])
    assert np.all(np.abs(order(e[:, 2]) - 2.0) < 0.05), order(e[:, 2])


def test_renumbering_invariance():
    m = wavy(9)
    u, grad, r, p, f = _MANUFACTURED
    rng = np.random.default_rng(0)
    perm = rng.permutation(m.n_nodes)              # new id of old node k is inv[k]
    inv = np.argsort(perm)
    cells = inv[m.cells][rng.permutation(m.n_cells)]
    cells = np.stack([np.roll(c, k) for c, k in zip(cells, rng.integers(0, 4, len(cells)))])
    m2 = gj.QuadMesh(m.points[perm], cells)
    for scheme in fem.SCHEMES:
        u1 = np.asarray(fem.solve(m, r=r, p=p, f=f, scheme=scheme))
        u2 = np.asarray(fem.solve(m2, r=r, p=p, f=f, scheme=scheme))
        np.testing.assert_allclose(u2, u1[perm], rtol=1e-11, atol=1e-13)


def test_boundary_values():
    """Non-zero Dirichlet data: the FEM reproduces a discrete solution of the
    element space.  u = 1 + 2x - y + 3xy (-Delta u = 0) on a non-uniform
    rectangular grid with 2x2 Gauss (exact integration) and the vertex rule;
    u = 1 + 2x - y on a
    parallelogram grid with the vertex rule (exact for constant grad u)."""
    t = np.array([0.0, 0.1, 0.25, 0.4, 0.5, 0.6, 0.8, 0.9, 1.0])
    m = gj.QuadMesh.structured(np.stack(np.meshgrid(t, t ** 1.3, indexing="ij"), -1))
    g = lambda x, y: 1 + 2 * x - y + 3 * x * y                      # noqa: E731
    uh = fem.solve(m, boundary=g, quadrature="gauss")
    np.testing.assert_allclose(uh, g(m.points[:, 0], m.points[:, 1]), atol=1e-13)
    # the vertex rule on a tensor grid is a 5-point scheme, exact for xy as well
    uv = fem.solve(m, boundary=g)
    np.testing.assert_allclose(uv, g(m.points[:, 0], m.points[:, 1]), atol=1e-13)
    t = np.linspace(0, 1, 9)
    X, Y = np.meshgrid(t, t, indexing="ij")
    m = gj.QuadMesh.structured(np.stack([X + 0.3 * Y, Y], -1))   # parallelograms
    g1 = lambda x, y: 1 + 2 * x - y                                 # noqa: E731
    for quad in ("vertex", "gauss"):
        uh = fem.solve(m, boundary=g1, quadrature=quad)
        np.testing.assert_allclose(uh, g1(m.points[:, 0], m.points[:, 1]), atol=1e-13)


# ------------------------------------------------------------ chapter 12
def test_problem_12_solution_satisfies_12_1():
    """(12.2) solves (12.1), and (r, p, f) of problem_12 put it in the form (11.1)."""
    def derivs(x, y, eps):
        u = fem.problem_12(eps).u
        ux, uy = jax.grad(u, 0), jax.grad(u, 1)
        return ux, uy

    @jax.jit
    @partial(jax.vmap, in_axes=(0, 0, None))
    def residuals(x, y, eps):
        P = fem.problem_12(eps)
        ux, uy = derivs(x, y, eps)
        lap = jax.grad(ux, 0)(x, y) + jax.grad(uy, 1)(x, y)
        r12 = eps * lap + ux(x, y) - jnp.pi * jnp.sin(jnp.pi * y)       # (12.1a)
        r11 = (-jax.grad(lambda a, b: P.p(a, b) * ux(a, b), 1)(x, y)    # (11.1a)
               + jax.grad(lambda a, b: P.p(a, b) * uy(a, b), 0)(x, y)
               - P.r * lap - P.f(x, y))
        gx, gy = P.grad(x, y)
        return r12, r11, gx - ux(x, y), gy - uy(x, y), eps * jnp.abs(lap)

    pts = np.random.default_rng(0).uniform(0.0, 1.0, (50, 2))
    for eps in (0.2, 0.05, 0.001):
        r12, r11, dgx, dgy, scale = (np.asarray(v) for v in residuals(*pts.T, eps))
        scale = np.pi + scale.max()
        assert abs(r12).max() < 1e-10 * scale and abs(r11).max() < 1e-10 * scale
        assert abs(dgx).max() < 1e-10 * scale and abs(dgy).max() < 1e-10 * scale
        P = fem.problem_12(eps)
        s = np.linspace(0, 1, 11)
        z = np.zeros_like(s)
        for bx, by in ((z, s), (z + 1, s), (s, z), (s, z + 1)):
            assert float(jnp.abs(P.u(bx, by)).max()) < 1e-12


def test_chapter12_errors_exact_cases():
    n = 9
    h = 1.0 / (n - 1)
    m = square(n)
    x, y = m.points[:, 0], m.points[:, 1]
    lin = lambda a, b: a + 0.0 * b                              # noqa: E731
    e = fem.chapter12_errors(m, x, lin, lambda a, b: (1.0 + 0 * a, 0.0 * b))
    # u = x: u^h exact, the cell mean misses by h/2 at the cell edges
    assert float(e["E0"]) == pytest.approx(h / 2, rel=1e-12)
    assert float(e["E1"]) < 1e-14 and float(e["E2"]) < 1e-14 and float(e["E3"]) < 1e-13
    # bilinear u on a parallelogram grid: E1 = E3 = 0; E2 picks a nodal perturbation
    bil = lambda a, b: 1 + a - 2 * b + 3 * a * b                 # noqa: E731
    un = np.asarray(bil(x, y)).copy()
    un[40] += 0.01                           # the centre node (5, 5)
    e = fem.chapter12_errors(m, un, bil, lambda a, b: (1 + 3 * b, -2 + 3 * a), samples=5)
    rng = 3.0 - (-1.0)                       # u(1, 1) - u(0, 1): u_max - u_min
    assert float(e["E2"]) == pytest.approx(0.01 / rng, rel=1e-10)
    assert float(e["E1"]) == pytest.approx(0.01 / rng, rel=1e-10)   # at the node
    # E3: the bump changes u^h_x by 0.01/h on the adjacent cells
    # (|grad u| is largest at (0, 1): |(4, -2)| = sqrt(20))
    assert float(e["E3"]) == pytest.approx((0.01 / h) / np.sqrt(20.0), rel=1e-10)


def _c12_orders(mesh, u, grad, sizes):
    es = []
    for n in sizes:
        m = mesh(n)
        un = u(m.points[:, 0], m.points[:, 1])
        es.append({k: float(v) for k, v in fem.chapter12_errors(m, un, u, grad).items()})
    return {k: order([e[k] for e in es]) for k in ("E0", "E1", "E3")}, es


def test_chapter12_error_orders_with_exact_nodal_values():
    """First series of chapter 12 (u_ij = u(x_ij), so E2 = 0).

    Smooth u (the manufactured one) on the wavy grids 9, 17, 33: measured orders
    E0 0.86, 0.93 (-> 1), E1 1.89, 1.99 (-> 2), E3 0.94, 1.00 (-> 1).
    Problem 12 with eps = 0.2 on uniform grids: pre-asymptotic (layer width
    ~0.15), E0 0.74, 0.86, E1 1.77, 1.89, E3 0.84, 0.92, rising towards 1, 2, 1
    (0.92, 1.94, 0.96 from 33 to 65, ``-m slow``): the book's "E1 = O(h^2) on
    the uniform grid with eps = 0.2" (Fig. 12.2c)."""
    u, grad = _MANUFACTURED[:2]
    o, es = _c12_orders(wavy, u, grad, (9, 17, 33))
    assert np.all(np.abs(o["E0"] - 0.9) < 0.1), o
    assert np.all(np.abs(o["E1"] - 1.95) < 0.1), o
    assert np.all(np.abs(o["E3"] - 0.97) < 0.07), o
    assert max(e["E2"] for e in es) < 1e-15
    P = fem.problem_12(0.2)
    o, es = _c12_orders(square, P.u, P.grad, (9, 17, 33))
    for k, lo, hi in (("E0", 0.7, 1.0), ("E1", 1.7, 2.0), ("E3", 0.8, 1.0)):
        assert np.all((o[k] > lo) & (o[k] < hi)) and o[k][1] > o[k][0], (k, o[k])


@pytest.mark.slow
def test_chapter12_error_orders_eps02_fine():
    P = fem.problem_12(0.2)
    o, _ = _c12_orders(square, P.u, P.grad, (33, 65))
    assert abs(o["E0"][0] - 0.92) < 0.02 and abs(o["E1"][0] - 1.94) < 0.02
    assert abs(o["E3"][0] - 0.96) < 0.02


def _p12(n=17, eps=1e-3):
    P = fem.problem_12(eps)
    m = square(n)
    ex = np.asarray(P.u(m.points[:, 0], m.points[:, 1]))
    out = {}
    for scheme in fem.SCHEMES:
        s = fem.assemble(m, r=P.r, p=P.p, f=P.f, scheme=scheme)
        out[scheme] = (s, np.asarray(s.solve()))
    return P, m, ex, out


def _sign_changes(m, u):
    """Sign changes of u_{i+1,j} - u_{i,j} along every interior grid line j."""
    G = points_to_grid(u[:, None], m.shape)[..., 0][:, 1:-1]
    d = np.sign(np.diff(G, axis=0))
    return int((d[1:] * d[:-1] < 0).sum())


def test_problem_12_upstream_is_monotone_standard_oscillates():
    """eps = 0.001, uniform 17^2 (cell Peclet h/(2 eps) = 31).  The exact solution
    lies in [u_min, 0] with u_min = -2.932 at the nodes, and along each line
    y = const it falls once (the layer at x = 0) then rises: 1 sign change of
    the x-increments per line, 15 in all.

    Measured: upstream  min u_h = -2.882, max u_h = 0 (within 1e-14), 15 sign
    changes, the system matrix is an M-matrix (off-diagonals <= 0, weakly
    diagonally dominant rows, inverse >= 0); standard  min u_h = -9.154 (an
    undershoot of 2.12 ranges below u_min), odd-even oscillation: 225 sign
    changes, positive off-diagonals up to h/2 - eps = 0.0302.  Neither goes
    above 0 (f <= 0 and the oscillation is between 0 and u_min's side)."""
    P, m, ex, out = _p12()
    rng = ex.max() - ex.min()
    assert abs(ex.max()) < 1e-15 and ex.min() == pytest.approx(-2.932, abs=1e-3)
    assert _sign_changes(m, ex) == 15
    s, uu = out["upstream"]
    assert uu.max() <= 1e-14 and uu.min() >= ex.min()
    assert uu.min() == pytest.approx(-2.882, abs=1e-3)
    assert _sign_changes(m, uu) == 15
    K = np.asarray(s.dense("system"))
    off = K - np.diag(np.diag(K))
    assert off.max() <= 0.0 and np.diag(K).min() > 0
    assert (K.sum(1) >= -1e-15).all()
    assert np.linalg.inv(K).min() >= -1e-15                 # discrete maximum principle
    s, us = out["standard"]
    under = (ex.min() - us.min()) / rng
    assert under == pytest.approx(2.122, abs=2e-3)
    assert _sign_changes(m, us) == 225
    K = np.asarray(s.dense("system"))
    off = K - np.diag(np.diag(K))
    h = 1 / 16
    assert off.max() == pytest.approx(h / 2 - 1e-3, rel=1e-12)
    assert us.max() <= 1e-14
    # chapter-12 measures tell the same: E2 (nodes) 0.016 upstream vs 2.0 standard
    e_up = fem.chapter12_errors(m, uu, P.u, P.grad)
    e_st = fem.chapter12_errors(m, us, P.u, P.grad)
    assert float(e_up["E2"]) < 0.02 and float(e_st["E2"]) > 1.9
    assert float(e_st["E0"]) > 1.0 > float(e_up["E0"])


# ------------------------------------------------------------ gradients, jit
def _loss_factory(m, scheme, w):
    def loss(x, eps):
        uh = fem.solve(m, r=lambda a, b: eps * (1 + a * a), p=lambda a, b: a * b + b * b,
                       f=lambda a, b: jnp.cos(a + 2 * b), scheme=scheme, points=x)
        return jnp.dot(w, uh)
    return loss


@pytest.mark.parametrize("scheme", fem.SCHEMES)
def test_gradients_match_finite_differences(scheme):
    m = wavy(9)
    rng = np.random.default_rng(0)
    w = jnp.asarray(rng.normal(size=m.n_nodes))
    loss = _loss_factory(m, scheme, w)
    x0 = jnp.asarray(m.points)
    d = jnp.asarray(rng.normal(size=x0.shape)) * (~m.fixed)[:, None]
    gx, ge = jax.jit(jax.grad(loss, argnums=(0, 1)))(x0, 0.3)
    h = 1e-5
    fd_x = (loss(x0 + h * d, 0.3) - loss(x0 - h * d, 0.3)) / (2 * h)
    fd_e = (loss(x0, 0.3 + h) - loss(x0, 0.3 - h)) / (2 * h)
    assert float(jnp.sum(gx * d)) == pytest.approx(float(fd_x), rel=1e-6)
    assert float(ge) == pytest.approx(float(fd_e), rel=1e-6)
    # forward mode agrees with reverse mode
    _, t = jax.jvp(lambda x: loss(x, 0.3), (x0,), (d,))
    assert float(t) == pytest.approx(float(jnp.sum(gx * d)), rel=1e-12)
    # one coordinate of one interior node
    k = gj.node_number(4, 5, m.shape) - 1
    e = jnp.zeros_like(x0).at[k, 1].set(1.0)
    fd = (loss(x0 + h * e, 0.3) - loss(x0 - h * e, 0.3)) / (2 * h)
    assert float(gx[k, 1]) == pytest.approx(float(fd), rel=1e-6)


def test_gradient_in_nodal_coefficients_and_rhs():
    m = wavy(9)
    rng = np.random.default_rng(2)
    p0 = jnp.asarray(rng.normal(size=m.n_nodes))
    f0 = jnp.asarray(rng.normal(size=m.n_nodes))
    dp = jnp.asarray(rng.normal(size=m.n_nodes))
    L = lambda p, f: jnp.sum(fem.solve(m, r=0.5, p=p, f=f, scheme="upstream") ** 2)  # noqa
    gp, gf = jax.grad(L, argnums=(0, 1))(p0, f0)
    h = 1e-6
    fd = (L(p0 + h * dp, f0) - L(p0 - h * dp, f0)) / (2 * h)
    assert float(gp @ dp) == pytest.approx(float(fd), rel=1e-6)
    fd = (L(p0, f0 + h * dp) - L(p0, f0 - h * dp)) / (2 * h)
    assert float(gf @ dp) == pytest.approx(float(fd), rel=1e-6)


def test_solve_inside_jit_matches_and_system_is_a_pytree():
    m = wavy(9)
    P = fem.problem_12(0.05)
    u1 = fem.solve(m, r=P.r, p=P.p, f=P.f, scheme="upstream")
    u2 = jax.jit(lambda x: fem.solve(m, r=P.r, p=P.p, f=P.f, scheme="upstream",
                                     points=x))(jnp.asarray(m.points))
    np.testing.assert_allclose(u1, u2, rtol=1e-13, atol=1e-15)
    s = jax.jit(lambda x: fem.assemble(m, r=P.r, p=P.p, f=P.f, points=x))(
        jnp.asarray(m.points))
    np.testing.assert_allclose(s.solve(), fem.solve(m, r=P.r, p=P.p, f=P.f),
                               rtol=1e-13, atol=1e-15)
    # sparse solve agrees with a dense one, and its residual is tiny
    K = np.asarray(s.dense())
    np.testing.assert_allclose(np.linalg.solve(K, np.asarray(s.rhs)), s.solve(),
                               rtol=1e-10, atol=1e-12)


# ------------------------------------------------------------ bad input
def test_bad_input_raises_named_errors():
    m = wavy(5)
    n = m.n_nodes
    r = np.ones(n)
    r[3] = np.nan
    with pytest.raises(NonFiniteError, match="r is not finite at node 3"):
        fem.solve(m, r=r)
    with pytest.raises(NonFiniteError, match="p is not finite at node"):
        fem.solve(m, p=lambda x, y: 1.0 / (x - x[7]))
    with pytest.raises(NonFiniteError, match="cell"):
        fem.assemble(m, f=lambda x, y: jnp.where(x > 0.5, jnp.inf, 0.0), quadrature="gauss")
    with pytest.raises(ShapeError, match=r"p must be .* shape \(25,\)"):
        fem.solve(m, p=np.ones(n + 1))
    with pytest.raises(ShapeError, match="f\\(x, y\\) must return"):
        fem.solve(m, f=lambda x, y: jnp.ones(3))
    with pytest.raises(ShapeError, match="real"):
        fem.solve(m, r=np.array(["a"] * n))
    with pytest.raises(ShapeError, match="points must have shape"):
        fem.solve(m, points=np.zeros((n, 3)))
    x = m.points.copy()
    x[2, 0] = np.inf
    with pytest.raises(NonFiniteError, match="node 2"):
        fem.solve(m, points=x)
    with pytest.raises(fem.FEMParameterError, match="scheme"):
        fem.solve(m, scheme="upwind")
    with pytest.raises(fem.FEMParameterError, match="quadrature"):
        fem.solve(m, quadrature="simpson")
    with pytest.raises(ShapeError, match="QuadMesh"):
        fem.solve(gj.TriMesh.from_quads(m))
    with pytest.raises(fem.FEMParameterError, match="samples"):
        fem.chapter12_errors(m, np.zeros(n), lambda a, b: a, samples=1)
    with pytest.raises(ShapeError, match="u_nodal"):
        fem.chapter12_errors(m, np.zeros(n - 1), lambda a, b: a)
    for e in (NonFiniteError, ShapeError, fem.FEMParameterError, fem.NonConvexCellError):
        assert issubclass(e, GridError)


def test_non_convex_and_folded_cells_are_named():
    m = square(5)
    k = gj.node_number(3, 3, m.shape) - 1
    x = m.points.copy()
    # node (3, 3) past the diagonal of its north-east cell N(3, 3) (0-based 10):
    # a reflex corner there, the other cells stay convex
    x[k] = [0.64, 0.64]
    with pytest.raises(fem.NonConvexCellError,
                       match=r"cell 10 is not strictly convex: corner Jacobian J_0 "
                             r"= -0.\d+ <= 0 at node 12;"):
        fem.solve(m, points=x)
    x[k] = [0.9, 0.9]                      # folds several cells
    with pytest.raises(fem.NonConvexCellError, match=r"cell \d+ .*such cells"):
        fem.assemble(m, points=x)
    with pytest.raises(gj.errors.FoldedMeshError):
        fem.chapter12_errors(m.with_points(x), np.zeros(m.n_nodes), lambda a, b: a)


def test_inputs_are_not_mutated():
    m = wavy(9)
    pts0 = m.points.copy()
    r = np.linspace(1, 2, m.n_nodes)
    r0 = r.copy()
    x = np.array(m.points)
    fem.solve(m, r=r, p=r, f=r, scheme="upstream", points=x, boundary=r)
    assert np.array_equal(m.points, pts0) and np.array_equal(r, r0)
    assert np.array_equal(x, pts0)
