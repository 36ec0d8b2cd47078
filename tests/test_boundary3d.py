"""Sliding boundary nodes of hexahedral grids (gridjax.boundary.surfaces3d): on
planar faces (derived by boundary="project") and on an implicit surface G = 0.

Two solver programs in all, each compiled once: the fixed-boundary one and the
sliding one, shared by the cube and sphere_in_box (same group sizes; the
curved bottom of both is one callable G(x, params), a quadric, whose params
are data, and every plane shares one kernel).  Compiling a 3D block-Jacobi
program costs ~10-20 s; the gradient through the sliding cube (jax.grad, the
implicit adjoint of gridjax.solvers.adjoint) adds one more, ~25 s.
"""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gridjax as gj
from gridjax import assemble as asm
from gridjax.boundary import ImplicitSurface, Surfaces
from gridjax.errors import GridError, UnsupportedBoundaryError

N = 5
HOLE = 0.5          # gj.domains' sphere_in_box: the cap |x| = 1/2 is the bottom (k = 1)


def quadric(x, p):
    """x^T A x + b . x + c, params (A, b, c) per node."""
    A, b, c = p
    return jnp.einsum("ki,kij,kj->k", x, A, x) + jnp.sum(b * x, axis=1) + c


def sphere(x):
    return jnp.sum(x * x, axis=1) - HOLE ** 2


#: the cube's bottom z = 0 and the cap |x| = 1/2 of sphere_in_box as quadrics
BOTTOM_PLANE = ImplicitSurface(quadric, (np.zeros((3, 3)), np.array([0, 0, 1.0]), 0.0))
CAP = ImplicitSurface(quadric, (np.eye(3), np.zeros(3), -HOLE ** 2))


def full_energy(mesh, points=None):
    """Harmonic energy over every tetrahedron of (7.5) (no fixed node drops one)."""
    free = mesh.with_fixed(np.zeros(mesh.n_nodes, bool))
    prob, spec = asm.build(free, gj.functionals.harmonic())
    x = jnp.asarray(mesh.points if points is None else points)
    return asm.energy(x, prob, spec), jax.grad(asm.energy)(x, prob, spec)


def on_planes(p):
    """(n, 3) bool: coordinate a of node n lies on the plane x_a = 0 or 1."""
    return (np.abs(p) < 1e-12) | (np.abs(p - 1) < 1e-12)


@pytest.fixture(scope="module")
def cube_run():
    g = np.stack(np.meshgrid(*(np.linspace(0, 1, N),) * 3, indexing="ij"), -1)
    cube = gj.HexMesh.structured(g)
    rng = np.random.default_rng(3)
    d = rng.uniform(-0.2, 0.2, cube.points.shape) / (N - 1)
    d[on_planes(cube.points)] = 0.0          # faces within their plane, edges along
    start = cube.with_points(cube.points + d)
    before = start.points.copy(), start.fixed.copy()
    # the other five faces derived from the coplanarity of their nodes, as
    # boundary="project" derives all six (test_project_derives_the_planes)
    res = gj.optimize(start, boundary=Surfaces({"bottom": BOTTOM_PLANE}))
    return cube, start, before, res


@pytest.fixture(scope="module")
def sphere_runs():
    m = gj.domains.structured("sphere_in_box", shape=(N, N, N))
    before = m.points.copy(), m.fixed.copy()
    fixed = gj.optimize(m)
    slide = gj.optimize(m, boundary=Surfaces({"bottom": CAP}))
    return m, before, fixed, slide


def test_uniform_cube_is_the_sliding_minimum():
    g = np.stack(np.meshgrid(*(np.linspace(0, 1, N),) * 3, indexing="ij"), -1)
    cube = gj.HexMesh.structured(g)
    _, R = full_energy(cube)
    R = np.asarray(R)
    on = on_planes(cube.points)
    assert np.abs(np.where(on, 0.0, R)).max() < 1e-12      # tangential and interior
    assert np.abs(R[on]).max() > 0.5                      # the normal part is not


def test_project_derives_the_planes():
    g = np.stack(np.meshgrid(*(np.linspace(0, 1, 4),) * 3, indexing="ij"), -1)
    faces = gj.boundary.resolve3("project", gj.HexMesh.structured(g)).faces
    assert len(faces) == 6 and all(isinstance(f.surface, gj.boundary.Plane) for f in faces)
    normals = np.abs([f.surface.normal for f in faces])
    np.testing.assert_allclose(normals, np.repeat(np.eye(3), 2, axis=0), atol=1e-12)
    # a curved side is not planar: kept fixed unless its surface is given
    m = gj.domains.structured("sphere_in_box", shape=(4, 4, 4))
    faces = gj.boundary.resolve3("project", m).faces
    assert [f.surface is None for f in faces] == [False] * 4 + [True, False]
    mask = gj.boundary.surfaces3d.sliding_mask3(gj.boundary.resolve3("project", m), m.n_nodes)
    assert mask.sum() == 4 * 4 + 4 + 4 * 2 + 4 * 2    # 4 sides, top, 4 vertical + 4 top edges


def test_cube_faces_slide_back_to_uniform(cube_run):
    cube, start, _, res = cube_run
    assert res.converged and res.iterations < 300
    p, p0 = res.mesh.points, cube.points
    assert np.abs(start.points - p0).max() > 0.04         # the start was perturbed
    assert np.abs(p - p0).max() < 1e-6
    on = on_planes(p0)
    assert np.abs(p[on] - p0[on]).max() <= 1e-12          # every node on its planes
    corners = on.all(axis=1)
    assert corners.sum() == 8 and np.array_equal(p[corners], p0[corners])
    assert gj.is_unfolded(res.mesh) and (res.history["min_jacobian"] > 0).all()


def test_curved_face_slides_on_G(sphere_runs):
    m, _, fixed, slide = sphere_runs
    assert fixed.converged and slide.converged
    cap = np.flatnonzero(np.abs(np.linalg.norm(m.points, axis=1) - HOLE) < 1e-9)
    assert cap.size == N * N
    x = slide.mesh.points
    assert np.abs(np.asarray(sphere(jnp.asarray(x[cap])))).max() < 1e-10
    assert np.abs(x[cap] - m.points[cap]).max() > 1e-3     # they did slide
    assert np.abs(x[:, 2] - 1)[np.abs(m.points[:, 2] - 1) < 1e-12].max() < 1e-12   # top z = 1
    side = np.abs(np.abs(m.points[:, 0]) - m.points[:, 2]) < 1e-12                  # x = +-z
    assert np.abs(np.abs(x[side, 0]) - x[side, 2]).max() < 1e-12
    e_fixed, _ = full_energy(m, fixed.mesh.points)
    e_slide, R = full_energy(m, x)
    assert float(e_slide) < float(e_fixed) - 0.1
    assert gj.is_unfolded(slide.mesh) and (slide.history["min_jacobian"] > 0).all()
    # stationary on the sphere: the residual is normal there
    R = np.asarray(R)[cap]
    n = x[cap] / np.linalg.norm(x[cap], axis=1)[:, None]
    inner = np.linalg.norm(np.cross(m.points[cap], [0, 0, 1.0]), axis=1) < 1e-9
    free = ~inner & ~(np.abs(np.abs(m.points[cap, :2]) - np.abs(m.points[cap, 2:3])) < 1e-9).any(1)
    Rt = R - (R * n).sum(1)[:, None] * n
    assert np.abs(Rt[free]).max() < 1e-5 < np.abs(R[free]).max()


def test_history_monotone_and_input_kept(cube_run, sphere_runs):
    _, start, (p0, f0), res = cube_run
    m, (q0, g0), _, slide = sphere_runs
    for r in (res, slide):
        e = r.history["energy"]
        assert len(e) > 5 and (np.diff(e) <= 1e-13 * abs(e[0])).all()
    assert np.array_equal(start.points, p0) and np.array_equal(start.fixed, f0)
    assert np.array_equal(m.points, q0) and np.array_equal(m.fixed, g0)


@pytest.mark.parametrize("method", ["oned", "constrained", "parametric"])
def test_2d_only_methods_refused(method):
    g = np.stack(np.meshgrid(*(np.linspace(0, 1, 3),) * 3, indexing="ij"), -1)
    cube = gj.HexMesh.structured(g)
    with pytest.raises(UnsupportedBoundaryError, match=method) as info:
        gj.optimize(cube, boundary=method)
    assert isinstance(info.value, GridError)
    with pytest.raises(UnsupportedBoundaryError, match=method):
        Surfaces(method=method)
    with pytest.raises(UnsupportedBoundaryError, match=method):
        gj.optimize(cube, boundary=gj.boundary.Boundary(None, method))


def _stretched_loss(start, boundary):
    """The moment of the optimised grid as a function of a stretch s of the
    start in z, (x, y, z) -> (x, y, (1 + s) z): the top face's derived plane
    moves with s, the bottom z = 0 and the side planes do not."""
    def loss(s):
        p = start.points + s * start.points[:, 2:] * jnp.array([0.0, 0.0, 1.0])
        r = gj.optimize(start.with_points(p), boundary=boundary, tol=1e-12)
        x = r.mesh.points
        return jnp.sum(x[:, 0] ** 2 * (1 + x[:, 2]) + x[:, 1] ** 3)
    return loss


def test_grad_through_sliding_faces_matches_fd(cube_run):
    """jax.grad through gj.optimize with sliding faces (3D "project", the forward
    program of cube_run): the implicit adjoint of the tangent step, with the
    derived planes as the planes through the start's face nodes, equals central
    finite differences of the re-derived, re-optimised grid (measured 4e-11)
    and the exact value: the optimum is the uniform grid stretched, so d/ds is
    the sum of x^2 z over the uniform grid."""
    cube, start, _, _ = cube_run
    loss = _stretched_loss(start, Surfaces({"bottom": BOTTOM_PLANE}))
    g = float(jax.grad(loss)(0.0))
    h = 1e-5
    fd = (float(loss(h)) - float(loss(-h))) / (2 * h)
    assert abs(g - fd) <= 1e-7 * abs(fd), (g, fd)
    exact = float(np.sum(cube.points[:, 0] ** 2 * cube.points[:, 2]))   # 23.4375 at 5^3
    assert abs(g - exact) <= 1e-9 * exact, (g, exact)


@pytest.mark.slow    # a second 3D sliding adjoint program (~25 s to compile)
def test_grad_through_a_curved_sliding_face_matches_fd(sphere_runs):
    """The same on sphere_in_box with its cap sliding on the given sphere
    |x| = 1/2 (an ImplicitSurface, a constant): the stretched start's cap
    nodes are put back onto the sphere, the derived outer planes follow the
    stretch; jax.grad equals central finite differences."""
    m = sphere_runs[0]
    loss = _stretched_loss(m, Surfaces({"bottom": CAP}))
    g = float(jax.grad(loss)(0.0))
    h = 1e-5
    fd = (float(loss(h)) - float(loss(-h))) / (2 * h)
    assert abs(g - fd) <= 1e-7 * abs(fd), (g, fd)
    assert abs(fd) > 1e-2


def test_plane_through_face_nodes_is_exact_and_differentiable():
    """surfaces3d._plane_through, the derived plane under jax.grad: the plane of
    coplanar points whatever the reference normal n0 (not perpendicular to
    it), oriented along n0; on a square face (two equal in-plane singular
    values, where an SVD's derivative is singular) its derivative is finite
    and equals central finite differences."""
    from gridjax.boundary.surfaces3d import _plane_through
    rng = np.random.default_rng(0)
    n = np.array([0.3, -0.4, 0.87])
    n /= np.linalg.norm(n)
    t1 = np.cross(n, [1.0, 0, 0])
    t1 /= np.linalg.norm(t1)
    t2 = np.cross(n, t1)
    p = 0.7 * n + rng.uniform(-1, 1, (12, 1)) * t1 + rng.uniform(-1, 1, (12, 1)) * t2
    got, c = _plane_through(jnp.asarray(p), -n + np.array([0.1, 0.05, 0.0]))
    np.testing.assert_allclose(np.asarray(got), -n, atol=1e-14)
    assert abs(float(c) + 0.7) < 1e-14
    sq = np.stack(np.meshgrid(np.linspace(0, 1, 3), np.linspace(0, 1, 3), [1.0],
                              indexing="ij"), -1).reshape(-1, 3)
    f = lambda q: jnp.concatenate([_plane_through(q, (0.0, 0.0, 1.0))[0],  # noqa: E731
                                   _plane_through(q, (0.0, 0.0, 1.0))[1][None]])
    Jac = np.asarray(jax.jacobian(f)(jnp.asarray(sq)))
    assert np.isfinite(Jac).all() and np.abs(Jac).max() > 0.1
    h = 1e-6
    for k, i in ((0, 2), (4, 2), (8, 2), (3, 0)):
        e = np.zeros_like(sq)
        e[k, i] = h
        fd = (np.asarray(f(jnp.asarray(sq + e))) - np.asarray(f(jnp.asarray(sq - e)))) / (2 * h)
        np.testing.assert_allclose(Jac[:, k, i], fd, atol=1e-8)
