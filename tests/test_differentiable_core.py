"""The differentiable core: meshes and functionals as pytrees, jax.grad / jax.jit
through gj.optimize and gj.adapt (the implicit adjoint, against central finite
differences), parameters as data (no recompilation, counted), and the public
density protocol (gj.functionals.custom) through every entry point."""
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gridjax as gj
from gridjax.errors import NonFiniteError

N = 9            # one shape for the whole file: the compiled programs are shared
CENTRE = jnp.array([0.4, 0.45])
T = 1.0 / (N - 1) ** 2   # corner det J of the uniform grid (unit reference square)


def front(x, p=None):
    """The steep circular front of the issue, tanh((r - 0.3) / w); w = p['w']."""
    w = 0.05 if p is None else p["w"]
    return jnp.tanh((radius(x) - 0.3) / w)


def radius(x):
    """|x - centre|, with a finite gradient at the centre (a node of the 41^2 grid:
    the consistent metric differentiates f there)."""
    return jnp.sqrt(jnp.sum((x - CENTRE) ** 2, axis=1) + 1e-30)


def unit_square(n=N):
    g = np.stack(np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n), indexing="ij"), -1)
    return gj.QuadMesh.structured(g)


SQUARE = unit_square()
P0 = np.asarray(SQUARE.points)


def bumped(s):
    """Top side y = 1 + s sin(pi x); the interior start follows (y^3 weight)."""
    return jnp.asarray(P0).at[:, 1].add(s * jnp.sin(np.pi * P0[:, 0]) * P0[:, 1] ** 3)


def moment(points):
    """A smooth scalar of every node: sum x^3 + x y^2."""
    return jnp.sum(points[:, 0] ** 3 + points[:, 0] * points[:, 1] ** 2)


def central(fun, v, h=1e-5):
    return (fun(v + h) - fun(v - h)) / (2 * h)


def rel(a, b):
    return abs(float(a) - float(b)) / abs(float(b))


# -- pytrees --------------------------------------------------------------------
def test_mesh_is_a_pytree_with_static_topology():
    leaves, tree = jax.tree_util.tree_flatten(SQUARE)
    assert len(leaves) == 1 and leaves[0].shape == (N * N, 2)
    # a new mesh with the same cells and mask has the same treedef: same programs
    other = unit_square().with_points(P0 * 2.0)
    assert jax.tree_util.tree_structure(other) == tree
    out = jax.jit(lambda m: m.with_points(m.points + 1.0))(SQUARE)
    assert isinstance(out, gj.QuadMesh) and out.shape == (N, N)
    np.testing.assert_allclose(np.asarray(out.points), P0 + 1.0)
    assert (out.fixed == SQUARE.fixed).all()


def test_value_checks_run_on_concrete_points_only():
    bad = P0.copy()
    bad[5] = np.nan
    with pytest.raises(NonFiniteError, match="node 5"):
        SQUARE.with_points(bad)
    # under a trace the values are unknown: the mesh is built, the check is the caller's
    g = jax.grad(lambda s: jnp.sum(SQUARE.with_points(jnp.asarray(P0) * s).points))(1.0)
    assert float(g) == pytest.approx(P0.sum())


def test_functional_is_a_pytree_of_its_numbers():
    fn = gj.functionals.adaptive(front, c_a=0.3, control_params={"w": 0.05})
    leaves = jax.tree_util.tree_leaves(fn)
    assert sorted(map(float, leaves)) == [0.05, 0.3]
    fn2 = jax.tree_util.tree_map(lambda a: 2 * a, fn)
    assert fn2.c_a == 0.6 and fn2.control_params["w"] == 0.1 and fn2.control is front


# -- jax.grad through gj.optimize and gj.adapt against central differences -------------
ADAPTIVE = gj.functionals.adaptive(front, c_a=0.3)


# slow (21 s of a cold default run, mostly the adjoint's compile): in the default
# run jax.grad through the frozen-metric optimum is checked against central
# differences by the README's gradient block (d/dc_a through gj.adapt, 2D), w.r.t.
# node positions by test_hex (test_gradient_through_the_optimised_hex_grid,
# Newton) and w.r.t. a surface parameter by test_surfaces
# (test_grad_wrt_bump_height_matches_finite_differences)
@pytest.mark.slow
@pytest.mark.parametrize("solver", ["block_jacobi", "newton"])
def test_grad_optimize_wrt_boundary_matches_fd(solver):
    def loss(s):
        res = gj.optimize(SQUARE.with_points(bumped(s)), ADAPTIVE, solver=solver, tol=1e-12)
        return moment(res.mesh.points)

    g = jax.grad(loss)(0.1)
    fd = central(loss, 0.1)
    assert rel(g, fd) < 1e-6, (float(g), float(fd))


def top_side(method):
    """The top side slides on the curve through its nodes (derived from the mesh)."""
    from gridjax.boundary.segments import Boundary, from_mesh
    return Boundary([s for s in from_mesh(SQUARE).segments if s.nodes[0] == N * (N - 1)],
                    method)


def sliding_loss(s, ca, boundary):
    # front width 0.1: at 0.05 the sliding methods' forward solve does not reach
    # 1e-12 (it cycles near 1e-4 with tau = 1, measured), so its gradient is NaN
    res = gj.adapt(SQUARE.with_points(bumped(s)), control=front, c_a=ca, tol=1e-12,
                   control_params={"w": 0.1}, boundary=boundary, max_iter=100_000)
    return moment(res.mesh.points)


@pytest.mark.parametrize("method", [
    "parametric",
    pytest.param("project", marks=pytest.mark.slow),
    pytest.param("constrained", marks=pytest.mark.slow),
    pytest.param("oned", marks=pytest.mark.slow)])
def test_grad_with_a_sliding_side_on_a_given_curve(method):
    """The Appendix's methods with the top side sliding on a given curve (the
    line y = 1, a constant): the gradient w.r.t. c_a matches FD, and the bump of
    the start's top nodes has no effect (they are snapped back onto the curve)."""
    b = top_side(method)
    gs, gc = jax.grad(sliding_loss, argnums=(0, 1))(0.1, 0.3, b)
    assert rel(gc, central(lambda c: sliding_loss(0.1, c, b), 0.3)) < 1e-6
    assert abs(float(gs)) < 1e-12
    assert abs(float(central(lambda s: sliding_loss(s, 0.3, b), 0.1))) < 1e-8
    # the sliding nodes do move along their line (a vacuous fixed boundary would not)
    res = gj.adapt(SQUARE.with_points(bumped(0.1)), control=front, c_a=0.3, tol=1e-12,
                   control_params={"w": 0.1}, boundary=b, max_iter=100_000)
    top = b.segments[0].sliding
    shift = np.abs(res.mesh.points[top, 0] - P0[top, 0]).max()
    if method == "oned":
        # "oned" places them by the 1D functional (2.9) along y = 1 alone, where
        # the front is nearly flat (sqrt(1 + c^2 f_s^2) varies by ~3e-5): they
        # move, but stay uniform to ~1e-6 (measured 1.7e-6); the 2D methods are
        # pulled by the interior (> 1e-3)
        assert 1e-8 < shift < 1e-5, shift
    else:
        assert shift > 1e-3, shift
    assert np.abs(res.mesh.points[top, 1] - 1.0).max() < 1e-12


@pytest.mark.slow
@pytest.mark.parametrize("method", ["parametric", "project", "constrained", "oned"])
def test_grad_with_every_side_sliding_on_the_curves_through_the_start(method):
    """boundary=METHOD: every side slides on the curve through the start's nodes
    (a spline through the bumped top), so the gradient w.r.t. the bump follows
    the curve.  Measured at 9^2: FD agreement ~1e-10 for every method."""
    gs, gc = jax.grad(sliding_loss, argnums=(0, 1))(0.1, 0.3, method)
    assert rel(gs, central(lambda s: sliding_loss(s, 0.3, method), 0.1)) < 1e-6
    assert rel(gc, central(lambda c: sliding_loss(0.1, c, method), 0.3)) < 1e-6


def test_sliding_boundary_under_jit_is_refused():
    with pytest.raises(gj.GridError, match="jax.grad without jit works"):
        jax.jit(lambda c: sliding_loss(0.1, c, "parametric"))(0.3)


def adapt_loss(ca, p=None, metric="frozen"):
    res = gj.adapt(SQUARE, control=front, c_a=ca, metric=metric, tol=1e-12,
                   control_params=p)
    return moment(res.mesh.points)


@pytest.mark.slow   # the README's gradient block runs the same check by default
def test_grad_adapt_wrt_c_a_matches_fd_also_under_jit():
    # the same functional code as ADAPTIVE: shares the compiled adjoint above
    g = jax.grad(adapt_loss)(0.3)
    assert rel(g, central(adapt_loss, 0.3)) < 1e-6
    assert abs(float(g)) > 1e-3        # c_a moves the grid: not a vacuous zero
    # under jax.jit: one traced program (forward loop + adjoint), the same gradient
    assert rel(jax.jit(jax.grad(adapt_loss))(0.3), g) < 1e-8


@pytest.mark.slow
def test_grad_adapt_wrt_control_params_matches_fd():
    g_ca, g_p = jax.grad(adapt_loss, argnums=(0, 1))(0.3, {"w": 0.05})
    assert rel(g_ca, central(lambda c: adapt_loss(c, {"w": 0.05}), 0.3)) < 1e-6
    assert rel(g_p["w"], central(lambda w: adapt_loss(0.3, {"w": w}), 0.05)) < 1e-6


def test_grad_adapt_consistent_metric_matches_fd():
    def loss(ca):
        return adapt_loss(ca, metric="consistent")

    g = jax.grad(loss)(0.3)
    assert rel(g, central(loss, 0.3)) < 1e-6


@pytest.mark.slow
def test_grad_of_energy_wrt_density_params():
    # I(x*(w), w): by the envelope theorem dI/dw = dI/dw at fixed x* -- the
    # adjoint must reproduce it (and the FD of the full map)
    fn = gj.functionals.custom(shape_size, params={"w": jnp.asarray(0.5)})
    start = SQUARE.with_points(perturbed(P0))

    def energy(w):
        return gj.optimize(start, fn.replace(params={"w": w}), tol=1e-12).energy

    g = jax.grad(energy)(0.5)
    assert rel(g, central(energy, 0.5)) < 1e-6


def test_unconverged_forward_gives_nan_gradient_and_warns():
    def loss(s):
        res = gj.optimize(SQUARE.with_points(bumped(s)), ADAPTIVE, max_iter=3, tol=1e-12)
        return moment(res.mesh.points)

    with pytest.warns(RuntimeWarning, match="NaN"):
        g = jax.grad(loss)(0.1)
    assert np.isnan(float(g))


# -- parameters are data: no recompilation -----------------------------------------
class CompileCounter:
    def __init__(self):
        self.n = 0
        jax.monitoring.register_event_duration_secs_listener(self._on)

    def _on(self, event, duration, **kw):
        if event == "/jax/core/compile/backend_compile_duration":
            self.n += 1

    def count(self, fn):
        n0 = self.n
        fn()
        return self.n - n0


COUNTER = CompileCounter()


def test_new_parameter_values_do_not_recompile():
    start = SQUARE.with_points(perturbed(P0))
    target = np.broadcast_to(np.eye(2) * 0.125, (4 * (N - 1) ** 2, 2, 2)).copy()
    cases = {
        "c_a": lambda v: gj.adapt(start, control=front, c_a=v, tol=1e-6, max_iter=200),
        "control param": lambda v: gj.adapt(start, control=front, control_params={"w": v / 4},
                                            tol=1e-6, max_iter=200),
        "target": lambda v: gj.optimize(start, gj.functionals.energy_density(
            target=target * (1 + v)), tol=1e-6, max_iter=200),
        "density param": lambda v: gj.optimize(start, gj.functionals.custom(
            shape_size, params={"w": jnp.asarray(v)}), tol=1e-6, max_iter=200),
        "new mesh": lambda v: gj.optimize(unit_square().with_points(perturbed(P0, v)),
                                          tol=1e-6, max_iter=200),
    }
    for name, run in cases.items():
        run(0.3)                                   # compiles
        assert COUNTER.count(lambda: run(0.2)) == 0, name
        assert COUNTER.count(lambda: run(0.1)) == 0, name


# -- the public density protocol ---------------------------------------------------
def shape_size(J, gbar, detJ, p):
    """TMOP-style shape + size: |J|^2 / (2 det J) >= 1 and (det J + 1/det J) / 2 >= 1."""
    shape = jnp.sum(J * J) / (2.0 * detJ)
    size = 0.5 * (detJ / T + T / detJ)   # T: the corner det of the uniform 9x9 grid
    return shape + p["w"] * size


def winslow_by_hand(J, gbar, detJ):
    """The adaptive harmonic density (5.18), written by a user."""
    g = J.T @ (jnp.eye(2) if gbar is None else gbar) @ J
    sq = 1.0 if gbar is None else jnp.sqrt(jnp.linalg.det(gbar))
    return jnp.trace(g) / (detJ * sq)


def perturbed(p, amp=0.3, seed=0):
    rng = np.random.default_rng(seed)
    q = np.array(p)
    mov = SQUARE.movable
    q[mov] += amp / (N - 1) * rng.uniform(-1, 1, (int(mov.sum()), 2))
    return q


def test_custom_density_equals_builtin_harmonic():
    start = SQUARE.with_points(perturbed(P0))
    mine = gj.optimize(start, gj.functionals.custom(winslow_by_hand), tol=1e-10)
    ref = gj.optimize(start, gj.functionals.harmonic(), tol=1e-10)
    assert mine.converged
    np.testing.assert_allclose(mine.mesh.points, ref.mesh.points, atol=1e-9)
    # adaptive: the user's density sees the control metric gbar
    a = gj.adapt(start, control=front, c_a=0.3, functional=gj.functionals.custom(
        winslow_by_hand), tol=1e-10)
    b = gj.adapt(start, control=front, c_a=0.3, tol=1e-10)
    assert a.converged and a.status == "converged"
    np.testing.assert_allclose(a.mesh.points, b.mesh.points, atol=1e-8)


def test_custom_shape_size_gives_the_uniform_grid_and_untangles():
    # on the square both terms are minimal on the uniform grid (squares; equal
    # corner dets, whose sum is fixed: Jensen), so it is the global minimiser
    fn = gj.functionals.custom(shape_size, params={"w": 0.5})
    res = gj.optimize(SQUARE.with_points(perturbed(P0)), fn, tol=1e-10)
    assert res.converged
    np.testing.assert_allclose(res.mesh.points, P0, atol=1e-8)
    folded = P0.copy()
    centre = (N // 2) * N + N // 2
    folded[centre] = folded[centre + N + 1] + 0.3 / (N - 1)   # across its neighbour
    tangled = SQUARE.with_points(folded)
    assert not gj.is_unfolded(tangled)
    out = gj.untangle(tangled, fn, tol=1e-10)
    assert gj.is_unfolded(out.mesh) and out.converged
    np.testing.assert_allclose(out.mesh.points, P0, atol=1e-7)


def test_custom_density_from_the_command_line(tmp_path, capsys):
    pytest.importorskip("meshio")
    from gridjax.cli import main
    (tmp_path / "mydensity.py").write_text(
        "import jax.numpy as jnp\n\n"
        "def shape_size(J, gbar, detJ):\n"
        "    T = 1 / 64\n"
        "    return jnp.sum(J * J) / (2 * detJ) + 0.25 * (detJ / T + T / detJ)\n")
    src, out = tmp_path / "in.vtu", tmp_path / "out.vtu"
    gj.io.write(src, SQUARE.with_points(perturbed(P0)))
    rc = main(["smooth", str(src), str(out), "--functional",
               f"{tmp_path / 'mydensity.py'}:shape_size", "--tol", "1e-10", "--quiet"])
    capsys.readouterr()
    assert rc == 0
    np.testing.assert_allclose(gj.io.read(out).points, P0, atol=1e-8)


def test_custom_rejects_a_density_missing_its_params():
    with pytest.raises(gj.GridError, match="takes params"):
        gj.functionals.custom(shape_size)


# -- the case of the issue at full size ----------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("metric", ["frozen", "consistent"])
def test_grad_adapt_41_steep_front(metric):
    mesh = unit_square(41)
    f = lambda x: jnp.tanh((radius(x) - 0.3) / 0.02)  # noqa: E731

    def loss(ca):
        res = gj.adapt(mesh, control=f, c_a=ca, metric=metric, tol=1e-12, max_iter=200_000)
        return moment(res.mesh.points)

    g = jax.grad(loss)(0.3)
    assert rel(g, central(loss, 0.3)) < 1e-6
    assert rel(jax.jit(jax.grad(loss))(0.3), g) < 1e-9


@pytest.mark.slow
@pytest.mark.parametrize("solver,metric", [("block_jacobi", "frozen"), ("newton", "consistent")])
def test_grad_optimize_41_boundary(solver, metric):
    # Newton with the frozen metric does not converge here (each step minimises the
    # frozen energy, then the metric jumps: residual ~2 after 300 iterations,
    # measured); with the consistent metric it is a true minimisation, but the
    # energy has many minimisers and Newton from the uniform start lands in
    # different ones for bumps 1e-5 apart (I = 3498.2, 3486.6, 3487.5; a trust
    # radius of 0.5 h or 0.1 h per step does not change that, measured), so no
    # finite difference exists.  Newton is a local method: it starts from a
    # block-Jacobi grid (tol 1e-3), which follows one branch (I = 3485.61 +- 0.004);
    # the gradient flows through both gj.optimize calls
    mesh = unit_square(41)
    p0 = np.asarray(mesh.points)
    f = lambda x: jnp.tanh((radius(x) - 0.3) / 0.02)  # noqa: E731
    fn = gj.functionals.adaptive(f, c_a=0.3, metric=metric)

    def loss(s):
        pts = jnp.asarray(p0).at[:, 1].add(s * jnp.sin(np.pi * p0[:, 0]) * p0[:, 1] ** 3)
        start = mesh.with_points(pts)
        if solver == "newton":
            start = gj.optimize(start, fn, tol=1e-3).mesh
        res = gj.optimize(start, fn, solver=solver, tol=1e-12,
                          max_iter=200_000 if solver == "block_jacobi" else 500)
        return moment(res.mesh.points)

    g = jax.grad(loss)(0.1)
    assert rel(g, central(loss, 0.1)) < 1e-6
    assert rel(jax.jit(jax.grad(loss))(0.1), g) < 1e-8
