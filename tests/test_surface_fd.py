"""Finite-difference adaptive-harmonic surface grids (6.1, eqs. 6.2-6.4)."""
import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import gridjax as gj  # noqa: E402
from gridjax import fd  # noqa: E402
from gridjax.errors import GridError, NonFiniteError, ShapeError  # noqa: E402
from gridjax.surfaces import fd as sfd  # noqa: E402
from gridjax.surfaces.surface import Surface  # noqa: E402


def square(n, lo=0.0, hi=1.0):
    x = np.linspace(lo, hi, n)
    return np.stack(np.meshgrid(x, x, indexing="ij"), axis=-1)


def perturbed(g, amp, seed):
    """Interior nodes moved by up to ``amp`` cell sizes (boundary untouched)."""
    n = g.shape[0]
    h = (g[-1, 0, 0] - g[0, 0, 0]) / (n - 1)
    out = g.copy()
    rng = np.random.default_rng(seed)
    out[1:-1, 1:-1] += amp * h * rng.uniform(-1.0, 1.0, (n - 2, n - 2, 2))
    return out


def control(q):
    """A smooth layer across the unit square: (n, 2) -> (n,)."""
    return jnp.tanh(3.0 * (q[..., 0] + 0.5 * q[..., 1] - 0.7))


def family(uv, p):
    """One parametrised r for all the planar-like and graph surfaces below.

    (x, y) = (u + shear v^2, v + bend x^2) (a curvilinear parametrisation of
    the plane), z = graph f + saddle (u^2 - v^2) + bump exp(-(u^2+v^2)/width^2),
    then scaled and rotated.  All these surfaces share one compiled program per
    grid shape (r is static, its params are data).
    """
    u, v = uv[..., 0], uv[..., 1]
    x = u + p["shear"] * v * v
    y = v + p["bend"] * x * x
    z = (p["graph"] * control(uv) + p["saddle"] * (u * u - v * v)
         + p["bump"] * jnp.exp(-(u * u + v * v) / p["width"] ** 2))
    return p["scale"] * jnp.stack([x, y, z], axis=-1) @ p["Q"].T


def params(**kw):
    p = dict(shear=0.0, bend=0.0, graph=0.0, saddle=0.0, bump=0.0, width=1.0, scale=1.0,
             Q=np.eye(3))
    p.update(kw)
    return {k: jnp.asarray(v, jnp.float64) for k, v in p.items()}


def surface(**kw):
    return Surface(family, params=params(**kw))


def qm(g):
    return gj.QuadMesh.structured(g)


TIGHT = dict(tol=1e-12, max_iter=20000)
C_A = 0.5


@pytest.fixture(scope="module")
def planar_adaptive():
    """gj.fd.winslow(control=f, c_a=C_A) on the uniform unit square, by size."""
    out = {}
    for n in (9, 17):
        res = fd.winslow(qm(square(n)), control=control, c_a=C_A, **TIGHT)
        assert res.converged
        out[n] = res.mesh.grid()
    return out


# -- reductions to the planar generators ----------------------------------------
def test_plane_is_planar_winslow_and_invariant_under_similarity():
    g = perturbed(square(9), 0.3, 1)
    ref = fd.winslow(qm(g), **TIGHT)
    res = sfd.winslow(surface(), qm(g), **TIGHT)
    assert ref.converged and res.converged
    assert np.abs(res.mesh.grid() - ref.mesh.grid()).max() < 1e-10
    assert abs(res.iterations - ref.iterations) <= 1
    # r = s Q (u, v, 0): g^{ru} = s^2 I, the brackets vanish, alpha, beta, gamma
    # scale by s^2 and cancel in (5.17)
    q, _ = np.linalg.qr(np.random.default_rng(2).standard_normal((3, 3)))
    before = sfd._run._cache_size()
    rot = sfd.winslow(surface(scale=2.5, Q=q), qm(g), **TIGHT)
    assert sfd._run._cache_size() == before          # new params: no recompilation
    assert rot.converged
    assert np.abs(rot.mesh.grid() - ref.mesh.grid()).max() < 1e-10
    h = rot.history
    assert len(h["residual"]) == len(h["folded"]) == len(h["min_jacobian"]) == rot.iterations
    assert h["folded"][-1] == 0 and h["residual"][-1] < 1e-12


def test_plane_with_control_is_planar_adaptive(planar_adaptive):
    # (6.3) with r = (u, v, 0): g = I + c_a^2 grad f grad f^T with the 6.1.2
    # derivatives of the nodal c_a f -- literally (5.15) as gj.fd discretises it
    # (gj.fd applies no scaling to f beyond c_a)
    res = sfd.winslow(surface(), qm(square(9)), control=control, c_a=C_A, **TIGHT)
    assert res.converged
    assert np.abs(res.mesh.grid() - planar_adaptive[9]).max() < 1e-10
    assert np.abs(res.mesh.grid() - square(9)).max() > 0.03          # it did adapt
    # with autodiff derivatives the control enters as g + c_a^2 grad f grad f^T:
    # the same metric and the same nodal (u, v, [0,] c_a f) as the graph surface
    ex = sfd.winslow(surface(), qm(square(9)), control=control, c_a=C_A,
                     derivatives="exact", **TIGHT)
    graph = sfd.winslow(surface(graph=C_A), qm(square(9)), derivatives="exact", **TIGHT)
    assert ex.converged and graph.converged
    assert np.abs(ex.mesh.grid() - graph.mesh.grid()).max() < 1e-10
    assert 1e-4 < np.abs(ex.mesh.grid() - res.mesh.grid()).max() < 1e-2


def test_graph_with_nodal_metric_is_planar_adaptive(planar_adaptive):
    # the book's letter (all (u, v)-derivatives by the 6.1.2 formulas, also r_u,
    # r_v): r = (u, v, c_a f) gives exactly gj.fd's (5.15)
    s = surface(graph=C_A).replace(metric="nodal")
    res = sfd.winslow(s, qm(square(9)), **TIGHT)
    assert res.converged
    assert np.abs(res.mesh.grid() - planar_adaptive[9]).max() < 1e-10


def test_graph_with_exact_metric_approaches_planar_adaptive(planar_adaptive):
    # r = (u, v, c f): the same equation (5.15); the only difference to gj.fd is
    # g^{ru} from the exact f_u, f_v instead of the chain-rule [f_u], [f_v],
    # which at the boundary nodes are one-sided (first order).  So the grids
    # differ most next to the boundary and the difference tends to 0 with h:
    # measured 5.2e-3 (9^2), 1.7e-3 (17^2), 5.0e-4 (33^2), rate ~ h^1.6-1.8,
    # against an adaptation (distance from the uniform grid) of 0.035-0.040.
    diff, where = {}, {}
    for n, der in ((9, "nodal"), (17, "nodal"), (9, "exact")):
        res = sfd.winslow(surface(graph=C_A), qm(square(n)), derivatives=der, **TIGHT)
        assert res.converged and res.history["folded"].max() == 0
        d = np.abs(res.mesh.grid() - planar_adaptive[n]).max(-1)
        diff[n, der] = d.max()
        where[n, der] = np.unravel_index(np.argmax(d), d.shape)
    adapt = np.abs(planar_adaptive[17] - square(17)).max()
    assert diff[9, "nodal"] < 8e-3 and diff[17, "nodal"] < 2.5e-3
    assert diff[17, "nodal"] < diff[9, "nodal"] / 2.5         # converges at least ~h^1.3
    assert diff[17, "nodal"] < 0.06 * adapt
    assert 1 in where[17, "nodal"] or 15 in where[17, "nodal"]  # next to the boundary
    # exact derivatives of g/D (and exact f_u in g): the same picture (6.1e-3 at 9^2)
    assert diff[9, "exact"] < 8e-3 and (1 in where[9, "exact"] or 7 in where[9, "exact"])


def test_curvilinear_plane_checks_the_brackets():
    # the plane in curvilinear parameters x = u + a v^2, y = v + b x^2: the
    # harmonic grid is the uniform (x, y) grid; (6.4) in (u, v) reproduces it
    # only through the bracket terms (all of g11, g12, g22 vary).  Error O(h^2):
    # measured 5.5e-4 -> 1.4e-4 (nodal; exact: 3.2e-4 -> 8.2e-5), 9^2 -> 17^2;
    # planar Winslow in (u, v) (no brackets) misses it by 0.07.
    a, b = 0.3, 0.4
    s = surface(shear=a, bend=b)
    err = {}
    for n in (9, 17):
        xy = square(n)
        v = xy[..., 1] - b * xy[..., 0] ** 2
        uv = np.stack([xy[..., 0] - a * v * v, v], axis=-1)          # exact preimage
        start = perturbed(uv, 0.3, n)
        for der in ("nodal", "exact") if n == 9 else ("nodal",):
            res = sfd.winslow(s, qm(start), derivatives=der, **TIGHT)
            assert res.converged
            got = np.asarray(s(res.mesh.grid()))[..., :2]
            err[n, der] = np.abs(got - xy).max()
        if n == 9:
            plain = fd.winslow(qm(start), **TIGHT).mesh.grid()
            assert np.abs(np.asarray(s(plain))[..., :2] - xy).max() > 0.05
    assert err[9, "nodal"] < 1e-3 and err[17, "nodal"] < 2.5e-4
    assert 3.3 < err[9, "nodal"] / err[17, "nodal"] < 4.8         # second order
    assert err[9, "exact"] < 6e-4


# -- curved surfaces -------------------------------------------------------------
def cylinder(uv, p):
    u, v = uv[..., 0], uv[..., 1]
    return jnp.stack([p * jnp.cos(u / p), p * jnp.sin(u / p), v], axis=-1)


@pytest.mark.parametrize("radius, curvature", [(1.0, 0.0), (0.2, 0.0), (1.0, 1.0)])
def test_cylinder_sector_converges_to_uniform(radius, curvature):
    # r = (R cos(u/R), R sin(u/R), v), R = 1 the sector (cos u, sin u, v) on
    # [0, 1]^2: developable, g^{ru} = I (+ c^2/R^2 du^2 with the curvature term,
    # still constant), so the harmonic grid is the uniform (u, v) grid
    s = Surface(cylinder, params=jnp.float64(radius), curvature=curvature)
    g = square(9)
    res = sfd.winslow(s, qm(perturbed(g, 0.35, 3)), tol=1e-11, max_iter=5000)
    assert res.converged
    assert res.history["folded"][0] == 0
    assert np.abs(res.mesh.grid() - g).max() < 1e-6


def test_saddle_converges_symmetric():
    # z = u^2 - v^2 on [-1, 1]^2 from the uniform start: converges unfolded,
    # keeps the point symmetry (u, v) -> (-u, -v), moves the nodes by ~0.06;
    # nodal and exact derivatives agree to O(h^2)
    grids = {}
    for n, der in ((17, "nodal"), (9, "nodal"), (9, "exact")):
        g = square(n, -1.0, 1.0)
        res = sfd.winslow(surface(saddle=1.0), qm(g), derivatives=der, tol=1e-10)
        assert res.converged and res.history["folded"].max() == 0
        out = res.mesh.grid()
        assert np.abs(out + out[::-1, ::-1]).max() < 1e-9
        assert 0.05 < np.abs(out - g).max() < 0.08
        grids[n, der] = out
    # measured 3.7e-3 (9^2; 1.0e-3 on 17^2)
    assert np.abs(grids[9, "nodal"] - grids[9, "exact"]).max() < 6e-3


@pytest.mark.slow
def test_bump_folds_on_the_way_when_moderately_curved():
    # A = 2: the first steps fold the grid (12 corner triangles), the iteration
    # untangles it and converges to an unfolded grid
    g = square(17, -1.0, 1.0)
    res = sfd.winslow(surface(bump=2.0, width=0.35), qm(g), tol=1e-10, max_iter=4000)
    f = res.history["folded"]
    assert res.converged and f[0] == 0 and f.max() == 12 and f[-1] == 0
    assert gj.count_folded(res.mesh) == 0


def test_bump_folds_when_strongly_curved():
    # bump z = A exp(-(u^2+v^2)/0.35^2) on [-1, 1]^2, 17^2, uniform start.
    g = square(17, -1.0, 1.0)
    # A = 10 (tau = 0.2; with tau = 0.5 it does not converge): FD converges to
    # a FOLDED grid -- 12 corner triangles (8 cells) with J <= 0 at the foot of
    # the bump, r ~ 0.6-0.8, and the centre node pushed off the top (the
    # point symmetry lost)
    res = sfd.winslow(surface(bump=10.0, width=0.35), qm(g), tau=0.2, tol=1e-10,
                      max_iter=8000)
    h = res.history
    assert res.converged
    assert h["folded"][-1] == gj.count_folded(res.mesh) == 12
    assert h["min_jacobian"][-1] < 0 and not gj.is_unfolded(res.mesh)
    assert np.linalg.norm(res.mesh.grid()[8, 8]) > 0.3
    # the barrier method (6.8) on the same surface from the same start: converged,
    # unfolded, the centre node kept on the top (measured: 554 iterations,
    # min J 4.5e-3)
    b = gj.SurfaceMesh(surface(bump=10.0, width=0.35), g.transpose(1, 0, 2).reshape(-1, 2),
                       res.mesh.cells, shape=(17, 17))
    bar = gj.optimize(b, gj.functionals.harmonic(), tol=1e-10, max_iter=40000)
    assert bar.converged and gj.is_unfolded(bar.mesh)
    assert np.linalg.norm(bar.mesh.grid()[8, 8]) < 1e-3       # FD: > 0.3


# -- the loop ---------------------------------------------------------------------
def test_no_recompilation_and_step_matches_loop():
    g = perturbed(square(9), 0.3, 4)
    s1, s2 = surface(graph=0.3), surface(graph=0.7, saddle=0.2)
    sfd.winslow(s1, qm(g), max_iter=5)
    n = sfd._run._cache_size()
    r2 = sfd.winslow(s2, qm(perturbed(square(9), 0.2, 5)), max_iter=3)
    assert sfd._run._cache_size() == n
    # three explicit steps by hand reproduce the loop
    mov = np.zeros((9, 9), bool)
    mov[1:-1, 1:-1] = True
    x = perturbed(square(9), 0.2, 5)
    for _ in range(3):
        x = np.asarray(sfd.surface_step(s2, x, mov))
    assert np.abs(x - r2.mesh.grid()).max() < 1e-13
    assert r2.iterations == 3 and not r2.converged


# -- bad input --------------------------------------------------------------------
def test_bad_input():
    m = qm(square(9))
    s = surface()
    with pytest.raises(ShapeError):
        sfd.winslow(s, gj.TriMesh.from_quads(m))
    with pytest.raises(ShapeError):
        sfd.winslow(family, m)
    with pytest.raises(GridError):
        sfd.winslow(s, m, derivatives="spectral")
    with pytest.raises(GridError):
        sfd.winslow(s, m, tau=0.0)
    with pytest.raises(GridError):
        sfd.winslow(s, m, derivatives="exact", control=np.zeros(m.n_nodes))
    with pytest.raises(ShapeError):
        sfd.winslow(Surface(lambda uv: uv[..., 0]), m)
    with pytest.raises(NonFiniteError):
        sfd.winslow(Surface(lambda uv: jnp.stack([uv[..., 0], uv[..., 1],
                                                  jnp.log(uv[..., 0])], -1)), m)
    res = sfd.winslow(s, m, max_iter=0)
    assert res.iterations == 0 and not res.converged
    assert np.array_equal(res.mesh.points, m.points)
