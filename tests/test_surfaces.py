"""Grids on surfaces and curves (chapter 6): the surface metric as a metric
provider of the planar functionals, checked against the planar solver, a
developable surface, refinement, the book's 6.2.4 formulas, 6.3 and 6.4."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gridjax as gj
from gridjax import assemble as asm
from gridjax import surfaces as S
from test_book_formulas import (H_FD, _ratio_derivatives, book_cells, fd_blocks,
                                perturbed_grid, rel_err)


def _flat(p):
    return jnp.concatenate([p, 0.0 * p[..., :1]], -1)


# -- the plane: exactly the planar functional ---------------------------------------
@pytest.fixture(scope="module")
def chevron():
    m = gj.domains.structured("chevron", (17, 17))
    return m, gj.optimize(m, gj.functionals.harmonic(), tol=1e-11)


Q = np.linalg.qr(np.random.default_rng(0).normal(size=(3, 3)))[0] * 2.5


@pytest.mark.parametrize("r, metric", [
    (_flat, "exact"),
    (lambda p: _flat(p) @ Q.T + 1.0, "exact"),      # rotated, scaled, shifted plane
    (lambda p: _flat(p) @ Q.T + 1.0, "nodal"),
])
def test_plane_patch_is_the_planar_grid(chevron, r, metric):
    m, planar = chevron
    assert planar.converged
    sm = gj.SurfaceMesh(S.Surface(r, metric=metric), m.points, m.cells, fixed=m.fixed,
                        shape=m.shape)
    res = gj.optimize(sm, gj.functionals.harmonic(), tol=1e-11)
    assert res.converged and isinstance(res.mesh, gj.SurfaceMesh)
    assert np.abs(res.mesh.points - planar.mesh.points).max() < 1e-10
    np.testing.assert_allclose(res.mesh.xyz, np.asarray(r(jnp.asarray(planar.mesh.points))),
                               atol=1e-9)


def test_cylinder_sector_gives_its_development():
    """Developable: the harmonic grid of the cylinder is the uniform grid of the
    developed rectangle.  The parametrisation is warped (phi = u + 0.6 u^2) so
    that uniform arc length is a non-uniform u: the solver has to find it."""
    def r(p):
        phi = p[..., 0] + 0.6 * p[..., 0] ** 2
        return jnp.stack([jnp.cos(phi), jnp.sin(phi), p[..., 1]], -1)
    m = S.structured(S.Surface(r, uv=((0, 1), (0, 1))), (33, 33))
    res = gj.optimize(m, gj.functionals.harmonic(), solver="newton", tol=1e-12)
    assert res.converged
    g = res.mesh.grid()
    arc = np.diff(g[..., 0] + 0.6 * g[..., 0] ** 2, axis=0)     # R = 1: arc = d phi
    assert (arc.max() - arc.min()) / arc.mean() < 1e-6
    assert np.abs(np.diff(g[..., 1], axis=1) - 1 / 32).max() < 1e-9


# -- curved surfaces ------------------------------------------------------------------
CURVED = {
    "saddle": (S.saddle, lambda s, n: S.structured(s, (n, n))),
    "bump": (lambda: S.bump(0.5, 0.6), lambda s, n: S.structured(s, (n, n))),
    "torus": (S.torus, lambda s, n: S.structured(s, (n, n))),
    "octant": (S.sphere_octant, lambda s, n: S.octant_grid(s, (n + 1) // 2)),
}


def _harmonic_grid(name, n, **kw):
    make, grid = CURVED[name]
    kw = {"solver": "newton", "tol": 1e-11, **kw}
    return gj.optimize(grid(make(), n), gj.functionals.harmonic(), **kw)


@pytest.mark.parametrize("name", sorted(CURVED))
def test_curved_surfaces_unfolded_and_converged(name):
    # block-Jacobi: a third of Newton's compile time at this size
    res = _harmonic_grid(name, 9, solver="block_jacobi", tol=1e-10, max_iter=20000)
    assert res.converged
    assert gj.is_unfolded(res.mesh)
    assert gj.min_jacobian(res.mesh) > 0


def _refinement_order(name, sizes):
    """Max differences of the minimisers at n and 2n - 1 (then 2n - 1 and 4n - 3)
    at their common nodes in the inner part of the parameter domain, and the
    observed order.  (Next to the fixed boundary the differences fall more
    slowly at these sizes -- saddle, 9 -> 17 -> 33 -> 65 nodes: orders 1.0, 1.6 --
    so the inner part is where O(h^2) is visible; measured in the issue's note.)"""
    # block-Jacobi below 33 nodes a side (cheaper to compile there), Newton above
    grids = [_harmonic_grid(name, n, **({} if n >= 33 else
                                        {"solver": "block_jacobi", "max_iter": 20000,
                                         "tol": 1e-10})).mesh for n in sizes]
    diffs = []
    for a, b, na, nb in zip(grids[:-1], grids[1:], sizes[:-1], sizes[1:]):
        if name == "octant":       # match the coarse nodes among the fine ones
            pa = S.octant_grid(None, (na + 1) // 2).points
            pb = S.octant_grid(None, (nb + 1) // 2).points
            idx = np.argmin(np.abs(pb[None] - pa[:, None]).sum(-1), axis=1)
            inner = np.minimum(np.minimum(pa[:, 0], pa[:, 1]), 1 - pa.sum(1)) > 0.15
            # the valence-3 node at the centroid converges more slowly (9 -> 17
            # -> 33: order 1.4 next to it, 2.1 elsewhere; measured)
            inner &= np.linalg.norm(pa - 1 / 3, axis=1) > 0.15
            diffs.append(np.abs(b.points[idx] - a.points)[inner].max())
        else:
            k = (na - 1) // 4
            d = np.abs(b.grid()[::2, ::2] - a.grid())[k:na - k, k:na - k]
            diffs.append(d.max())
    return diffs, np.log2(diffs[0] / diffs[1])


def test_saddle_grids_converge_at_second_order():
    diffs, order = _refinement_order("saddle", (9, 17, 33))
    assert 1.8 < order < 2.6, (diffs, order)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["bump", "octant", "torus"])
def test_surface_grids_converge_at_second_order_slow(name):
    diffs, order = _refinement_order(name, (9, 17, 33))
    assert 1.8 < order < 2.6, (diffs, order)


# -- the book's formulas of 6.2.4 -----------------------------------------------------
def _bumpy(p):
    return jnp.stack([p[..., 0] + 0.2 * p[..., 1] ** 2, p[..., 1],
                      0.6 * jnp.sin(2 * p[..., 0]) * jnp.cos(1.5 * p[..., 1])], -1)


def book_nodal_derivatives_624(u, cells_cw, f):
    """[f_u]_n, [f_v]_n by the algorithm at the end of 6.2.4, for f (n, q).
    MISPRINT: its J_2 is printed in x, y: (x1 - x2)(y3 - y2) - ...; in the (u, v)
    plane it is (u1 - u2)(v3 - v2) - (u3 - u2)(v1 - v2) (f = u must give f_u = 1)."""
    n = u.shape[0]
    FU, FV, JJ = np.zeros(f.shape), np.zeros(f.shape), np.zeros(n)
    for cell in cells_cw:
        for k in range(4):
            n1, n2, n3 = cell[k - 1], cell[k], cell[(k + 1) % 4]
            (u1, v1), (u2, v2), (u3, v3) = u[n1], u[n2], u[n3]
            f1, f2, f3 = f[n1], f[n2], f[n3]
            FU[n2] += (f1 - f2) * (v3 - v2) - (f3 - f2) * (v1 - v2)
            FV[n2] += (u1 - u2) * (f3 - f2) - (u3 - u2) * (f1 - f2)
            JJ[n2] += (u1 - u2) * (v3 - v2) - (u3 - u2) * (v1 - v2)
    return FU / JJ[:, None], FV / JJ[:, None]


def book_surface_624(mesh, r, printed=(), x=None):
    """I^h, R, B of (6.8) by the formulas of 6.2.4, g^{ru} at the corner node from
    the book's nodal derivatives of (x, y, z) at the mesh's points (frozen, 6.2.3).

    Misprints of the 6.2.4 restatement of F corrected here (each settled by finite
    differences in test_misprints_624): the numerator's "2 D_3 g_11" is 2 D_3 g_12
    (as printed in (6.8)); "D_2 = (v_1 - v_2)^2 + (v_3 - v_3)^2" is (v_3 - v_2)^2;
    vertex 1's "U_v = 2 (g_11 (v_1 - v_2) + g_12 (u_1 - u_2)) / D" has g_22.
    """
    u0 = np.asarray(mesh.points)
    x = u0 if x is None else np.asarray(x)
    cells = book_cells(mesh)
    ru, rv = book_nodal_derivatives_624(u0, cells, np.asarray(r(jnp.asarray(u0))))
    G11, G12, G22 = (ru * ru).sum(1), (ru * rv).sum(1), (rv * rv).sum(1)
    n = x.shape[0]
    mov = mesh.movable
    I, R, B = 0.0, np.zeros((n, 2)), np.zeros((n, 2, 2))
    for cell in cells:
        for k in range(4):
            n1, n2, n3 = cell[k - 1], cell[k], cell[(k + 1) % 4]
            (u1, v1), (u2, v2), (u3, v3) = x[n1], x[n2], x[n3]
            g11, g12, g22 = G11[n2], G12[n2], G22[n2]
            D = np.sqrt(g11 * g22 - g12 ** 2)
            D1 = (u1 - u2) ** 2 + (u3 - u2) ** 2
            D2 = (v1 - v2) ** 2 + ((v3 - v3) ** 2 if "D2" in printed else (v3 - v2) ** 2)
            D3 = (u1 - u2) * (v1 - v2) + (u3 - u2) * (v3 - v2)
            U = (D1 * g11 + D2 * g22 + 2 * D3 * (g11 if "D3" in printed else g12)) / D
            V = (u1 - u2) * (v3 - v2) - (u3 - u2) * (v1 - v2)
            if mov[[n1, n2, n3]].any():
                I += 0.25 * U / V
            g_v1 = g11 if "v1_Uv" in printed else g22
            v1_ = _ratio_derivatives(U, V, Ux=2 * (g11 * (u1 - u2) + g12 * (v1 - v2)) / D,
                                     Uy=2 * (g_v1 * (v1 - v2) + g12 * (u1 - u2)) / D,
                                     Uxx=2 * g11 / D, Uxy=2 * g12 / D, Uyy=2 * g22 / D,
                                     Vx=v3 - v2, Vy=u2 - u3)
            v2_ = _ratio_derivatives(U, V, Ux=2 * (g11 * (2 * u2 - u1 - u3)
                                                   + g12 * (2 * v2 - v1 - v3)) / D,
                                     Uy=2 * (g22 * (2 * v2 - v1 - v3)
                                             + g12 * (2 * u2 - u1 - u3)) / D,
                                     Uxx=4 * g11 / D, Uxy=4 * g12 / D, Uyy=4 * g22 / D,
                                     Vx=v1 - v3, Vy=u3 - u1)
            v3_ = _ratio_derivatives(U, V, Ux=2 * (g11 * (u3 - u2) + g12 * (v3 - v2)) / D,
                                     Uy=2 * (g22 * (v3 - v2) + g12 * (u3 - u2)) / D,
                                     Uxx=2 * g11 / D, Uxy=2 * g12 / D, Uyy=2 * g22 / D,
                                     Vx=v2 - v1, Vy=u1 - u2)
            for node, (F, Fu, Fv, Fuu, Fuv, Fvv) in ((n1, v1_), (n2, v2_), (n3, v3_)):
                R[node] += 0.25 * np.array([Fu, Fv])
                B[node] += 0.25 * np.array([[Fuu, Fuv], [Fuv, Fvv]])
    R[~mov], B[~mov] = 0.0, np.eye(2)
    return I, R, B


@pytest.fixture(scope="module")
def bumpy_cells():
    mesh = perturbed_grid(3, n=5)
    sm = gj.SurfaceMesh(S.Surface(_bumpy, metric="nodal"), mesh.points, mesh.cells,
                        shape=mesh.shape)
    return mesh, sm


def test_autodiff_equals_book_624_formulas(bumpy_cells):
    mesh, sm = bumpy_cells
    I, R, B = gj.assemble.assemble(sm, gj.functionals.harmonic())
    Ib, Rb, Bb = book_surface_624(mesh, _bumpy)
    assert abs(I - Ib) < 1e-10 * abs(Ib)
    assert rel_err(R, Rb) < 1e-10
    assert rel_err(B, Bb) < 1e-10


def test_book_624_formulas_equal_finite_differences(bumpy_cells):
    mesh, _ = bumpy_cells
    x0 = np.asarray(mesh.points, float)
    mov = mesh.movable
    Rfd = np.zeros_like(x0)
    for n in np.flatnonzero(mov):
        for i in range(2):
            xp, xm = x0.copy(), x0.copy()
            xp[n, i] += H_FD
            xm[n, i] -= H_FD
            Rfd[n, i] = (book_surface_624(mesh, _bumpy, x=xp)[0]
                         - book_surface_624(mesh, _bumpy, x=xm)[0]) / (2 * H_FD)
    Bfd = fd_blocks(x0, mov, lambda x: book_surface_624(mesh, _bumpy, x=x)[1])
    _, R, B = book_surface_624(mesh, _bumpy)
    assert rel_err(R, Rfd) < 1e-6
    assert rel_err(B, Bfd) < 1e-6


@pytest.mark.parametrize("misprint", ["D2", "D3", "v1_Uv"])
def test_misprints_624(bumpy_cells, misprint):
    """Each printed form of 6.2.4 disagrees with the corrected one (and so with
    autodiff and finite differences) by far more than rounding."""
    mesh, _ = bumpy_cells
    _, R, B = book_surface_624(mesh, _bumpy)
    _, Rp, Bp = book_surface_624(mesh, _bumpy, printed=(misprint,))
    assert max(rel_err(Rp, R), rel_err(Bp, B)) > 1e-3


def test_exact_metric_blocks_equal_finite_differences(bumpy_cells):
    """With the exact metric the energy is one function of the grid: the residual
    and the nodal blocks include the metric's derivatives (central differences)."""
    mesh, _ = bumpy_cells
    sm = gj.SurfaceMesh(S.Surface(_bumpy), mesh.points, mesh.cells, shape=mesh.shape)
    prob, spec = asm.build(sm, gj.functionals.harmonic())
    E = jax.jit(lambda x: asm.energy(x, prob, spec))
    _, R, B = gj.assemble.assemble(sm, gj.functionals.harmonic())
    x0 = np.asarray(mesh.points, float)
    Rfd = np.zeros_like(x0)
    for n in np.flatnonzero(mesh.movable):
        for i in range(2):
            xp, xm = x0.copy(), x0.copy()
            xp[n, i] += H_FD
            xm[n, i] -= H_FD
            Rfd[n, i] = (float(E(xp)) - float(E(xm))) / (2 * H_FD)
    RJ = jax.jit(lambda x: jax.grad(lambda y: asm.energy(y, prob, spec))(x))
    Bfd = fd_blocks(x0, mesh.movable, lambda x: np.asarray(RJ(jnp.asarray(x))))
    assert rel_err(R, Rfd) < 1e-6
    assert rel_err(B, Bfd) < 1e-6


def _jet_case(kind):
    mesh = perturbed_grid(3, n=7)
    bumpy = S.Surface(_bumpy, curvature=0.7)
    if kind == "quads, frozen control":
        return (gj.SurfaceMesh(bumpy, mesh.points, mesh.cells, shape=mesh.shape),
                gj.functionals.adaptive(_FRONT, 0.3))
    if kind == "triangles, consistent control":
        tri = np.concatenate([mesh.cells[:, [0, 1, 2]], mesh.cells[:, [0, 2, 3]]])
        return (gj.SurfaceMesh(bumpy, mesh.points, tri),
                gj.functionals.adaptive(_FRONT, 0.3, metric="consistent"))
    cm = S.structured(S.ellipse(1.0, 0.1).replace(curvature=1.0), 41)      # a curve
    t = np.asarray(cm.points) + 0.003 * np.sin(np.arange(cm.n_nodes))[:, None] * cm.movable[:, None]
    return cm.with_points(t), gj.functionals.harmonic()


# triangles with a consistent control compile ~40 s (the metric and the control
# averaged over three vertices, both paths in one program): slow
@pytest.mark.parametrize("kind", ["quads, frozen control",
                                  pytest.param("triangles, consistent control",
                                               marks=pytest.mark.slow), "curve"])
def test_per_step_metric_jet_is_exact_at_the_step_start(kind):
    """The solvers' per-step Taylor model of the exact metric (nodal_metric(jet=True))
    gives the energy, residual, nodal blocks and Hessian-vector products of the
    exact metric (autodiff of r inside the energy) at the step's
    grid, and the exact energy at a trial grid -- curvature term and control included."""
    sm, fn = _jet_case(kind)
    prob, spec = asm.build(sm, fn)
    x = jnp.asarray(sm.points)
    v = jax.random.normal(jax.random.PRNGKey(0), x.shape)
    xt = x + 0.1 * prob.h * v * prob.movable[:, None]

    @jax.jit
    def outputs(x, v, xt):
        out = []
        for m in (asm.nodal_metric(x, prob, spec, jet=True), asm.nodal_metric(x, prob, spec)):
            hvp = jax.jvp(lambda y: jax.grad(asm.energy)(y, prob, spec, m), (x,), (v,))[1]
            out.append((m.jet is not None, *asm.energy_residual_blocks(x, prob, spec, m),
                        hvp, asm.energy(xt, prob, spec, m),
                        *asm.simplex_hessians(x, prob, spec, m)))   # sparse Newton's
        return out
    jet, old = outputs(x, v, xt)
    assert jet[0] and not old[0]
    for a, b in zip(jet[1:], old[1:]):  # E, R, B, H v, E(trial); per-simplex E, g, H
        assert rel_err(a, b) < 1e-12


# -- gradients through the surface grid ---------------------------------------------
def test_grad_wrt_bump_height_matches_finite_differences():
    b = S.bump(0.5, 0.4)
    m0 = S.structured(b, (9, 9))

    def q(A):
        m = m0.with_surface(b.replace(params={"A": A, "sigma": jnp.float64(0.4)}))
        r = gj.optimize(m, gj.functionals.harmonic(), solver="newton", tol=1e-11)
        return jnp.sum(r.mesh.points[40] ** 2) + jnp.sum(r.mesh.points[30])
    g = jax.grad(q)(0.5)
    e = 1e-5
    fd = (q(0.5 + e) - q(0.5 - e)) / (2 * e)
    assert abs(g) > 1e-3 and abs(g - fd) < 1e-6 * abs(fd)


# -- curvature adaptation (6.3) ---------------------------------------------------------
def _cell_arc(curve, t, weight=None):
    """int over each cell of |r_t| (times ``weight(t)``), 8-point Gauss."""
    speed = S.catalogue._curve_speed(curve)
    x, w = np.polynomial.legendre.leggauss(8)
    a, b = t[:-1, None], t[1:, None]
    q = 0.5 * (a + b) + 0.5 * (b - a) * x
    f = np.asarray(speed(q.ravel()))
    if weight is not None:
        f = f * np.asarray(weight(q.ravel()))
    return 0.5 * (t[1:] - t[:-1]) * (f.reshape(q.shape) @ w)


@pytest.mark.parametrize("curve", [
    S.ellipse(1.0, 0.1),
    pytest.param(S.graph_curve(lambda t: jnp.tanh(8 * t), name="tanh"), marks=pytest.mark.slow)])
def test_curvature_adapted_curve_equidistributes(curve):
    """6.3: the Euler equation of int d xi / (s_xi |r_s|), r = (x, y, n_x, n_y), is
    s_xi sqrt(1 + K^2) = const; at 81 nodes it holds within 2 %."""
    c = curve.replace(curvature=1.0)
    res = gj.optimize(S.structured(c, 81), gj.functionals.harmonic(), tol=1e-10,
                      max_iter=50000)
    assert res.converged and gj.is_unfolded(res.mesh)
    t = np.asarray(res.mesh.points[:, 0])
    K = np.asarray(c.curvature_of(0.5 * (t[1:] + t[:-1])))
    w = _cell_arc(c, t) * np.sqrt(1 + K ** 2)
    assert (w.max() - w.min()) / w.mean() < 0.02
    assert K.max() / K.min() > 10                      # a real curvature peak
    # the Euler equation solved directly (equal steps of the lifted arc length):
    # the discrete minimiser agrees with it (ellipse: 2.4e-5 of the interval, measured)
    direct = S.curvature_nodes(curve, 81, 1.0)
    assert np.abs(direct - t).max() < 1e-3 * (t[-1] - t[0])
    # its cells carry equal lifted arc length int |r_t| sqrt(1 + K^2) dt (8-point
    # Gauss per cell; measured 9e-14 / 7e-14) -- the midpoint K of the check above
    # is 1.6 % off on the tanh curve's peak
    wd = _cell_arc(c, direct, lambda q: np.sqrt(1 + np.asarray(c.curvature_of(q)) ** 2))
    assert (wd.max() - wd.min()) / wd.mean() < 1e-9


def _ridge(p):
    return jnp.stack([p[..., 0], p[..., 1], 0.6 * jnp.exp(-p[..., 0] ** 2 / 0.35 ** 2)], -1)


def test_curvature_factor_clusters_nodes_on_a_ridge():
    """6.3 on a surface: z = 0.6 exp(-u^2 / 0.35^2), a ridge along v.  The
    curvature term c^2 n_u . n_u stretches the metric across the crest, and the
    spacing there falls as c grows (c = 0, 0.2, 0.4: one compiled program, the
    factor is data).  The book's algorithm (nodal metric, 6.2.3): 0.066, 0.050,
    0.033; the exact metric gives 0.072, 0.045, 0.035 (measured) and saturates
    where the grid no longer resolves the metric's peak (33 columns: 0.036 at
    c = 0.6, 0.047 at c = 1 -- its minimiser then moves nodes off the peak; see
    the issue's note)."""
    ridge = S.Surface(_ridge, uv=((-1.0, 1.0), (0.0, 1.0)), metric="nodal")
    crest = []
    for c in (0.0, 0.2, 0.4):
        m = S.structured(ridge.replace(curvature=c), (33, 9))
        res = gj.optimize(m, gj.functionals.harmonic(), tol=1e-10, max_iter=40000)
        assert res.converged and gj.is_unfolded(res.mesh)
        u = res.mesh.grid()[:, 4, 0]                                # the middle row
        np.testing.assert_allclose(u, -u[::-1], atol=1e-8)          # symmetric
        crest.append(u[17] - u[16])
    assert crest[0] > 1.2 * crest[1] > 1.2 ** 2 * crest[2], crest


# -- 6.4: non-uniqueness ------------------------------------------------------------
def test_one_point_problem_of_64():
    xs = np.linspace(0.02, 0.98, 20)
    harmonic = [float(S.curves.chord_energy(S.curves.semicircle_nodes(x), 2)) for x in xs]
    assert np.abs(np.array(harmonic) - 1.0).max() < 1e-12
    x = S.curves.one_point_minimiser(-1)
    assert abs(x - 0.5) < 1e-10
    with pytest.raises(gj.GridError, match="not unique"):
        S.curves.one_point_minimiser(2)


# -- untangling, adaptation and a host solution on a surface --------------------------
def test_untangle_on_a_surface():
    from conftest import tangle
    start = S.structured(S.saddle(), (13, 13))
    bad = tangle(start, seed=4, frac=0.1, amp=1.5)
    assert isinstance(bad, gj.SurfaceMesh) and not gj.is_unfolded(bad)
    with pytest.raises(gj.errors.FoldedMeshError, match="untangle"):
        gj.optimize(bad, gj.functionals.harmonic())
    res = gj.untangle(bad)
    assert isinstance(res.mesh, gj.SurfaceMesh) and gj.is_unfolded(res.mesh)
    b = ~bad.movable
    assert np.array_equal(res.mesh.points[b], bad.points[b])


_FRONT = lambda p: jnp.tanh((p[:, 0] + 0.3 * p[:, 1]) / 0.1)          # noqa: E731


def _near_front(m):
    return int((np.abs(m.points[:, 0] + 0.3 * m.points[:, 1]) < 0.1).sum())


def test_adapt_to_a_front_on_the_surface():
    """6.3 with k = 4: a control f(u, v) on the saddle clusters nodes at its front
    (against the start, whose boundary nodes are equally spaced on the surface)."""
    start = S.structured(S.saddle(), (13, 13))
    a = gj.adapt(start, control=_FRONT, c_a=0.3)
    assert a.converged and gj.is_unfolded(a.mesh) and isinstance(a.mesh, gj.SurfaceMesh)
    assert _near_front(a.mesh) > 1.5 * _near_front(start)


@pytest.mark.slow
def test_adapt_to_a_host_solution_on_the_surface():
    """The same front as nodal values from a 'host solver' evaluated on the nodes
    in space (gj.adapt's host loop on a SurfaceMesh)."""
    start = S.structured(S.saddle(), (13, 13))
    host = gj.adapt(start, host=lambda m: np.tanh((m.xyz[:, 0] + 0.3 * m.xyz[:, 1]) / 0.1),
                    c_a=0.3, max_iter=20000)
    assert gj.is_unfolded(host.mesh) and _near_front(host.mesh) > 1.5 * _near_front(start)


def _pole(p):
    u, v = p[..., 0], p[..., 1]
    return jnp.stack([jnp.sin(v) * jnp.cos(u), jnp.sin(v) * jnp.sin(u), jnp.cos(v)], -1)


@pytest.mark.slow
def test_barrier_surface_grid_near_a_pole_is_unique():
    """6.4 on a strongly curved patch: longitude-latitude on the sphere down to
    colatitude 0.01, where g_11 = sin^2 v -> 1e-4.  Unlike the harmonic chord form
    of 6.4, the barrier functional (6.8) has one minimiser here: three starts
    (the arc-length TFI grid and two random perturbations of it) give the same
    grid to 4e-12 and the same energy (measured at 17^2)."""
    m = S.structured(S.Surface(_pole, uv=((0.0, np.pi / 2), (0.01, 0.8))), (17, 17))
    rng = np.random.default_rng(0)
    h = np.array([np.pi / 32, 0.79 / 16])
    out = []
    for k in range(3):
        g = m.grid().copy()
        if k:
            g[1:-1, 1:-1] += 0.3 * h * rng.uniform(-1, 1, g[1:-1, 1:-1].shape)
        res = gj.optimize(m.with_points(gj.QuadMesh.structured(g).points),
                          gj.functionals.harmonic(), solver="newton", tol=1e-11)
        assert res.converged and gj.is_unfolded(res.mesh)
        out.append((res.mesh.points, float(res.energy)))
    for p, e in out[1:]:
        assert np.abs(p - out[0][0]).max() < 1e-9 and abs(e - out[0][1]) < 1e-9 * e
