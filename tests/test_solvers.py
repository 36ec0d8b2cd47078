"""The book's block-Jacobi barrier solver (4.14), untangling (4.5)."""
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import gridjax as gj
from gridjax.solvers.block_jacobi import run_chunk

from conftest import tangle, unit_grid


def test_uniform_square_is_a_fixed_point(square11):
    E, R, B = gj.assemble.assemble(square11, gj.functionals.harmonic())
    assert np.abs(R).max() < 1e-12
    res = gj.optimize(square11)
    assert res.converged and res.iterations == 1
    assert np.abs(res.mesh.points - square11.points).max() < 1e-14


def test_perturbed_square_returns_to_uniform(square11):
    rng = np.random.default_rng(3)
    p = square11.points.copy()
    p[square11.movable] += rng.uniform(-0.3, 0.3, (square11.movable.sum(), 2)) / 10
    start = square11.with_points(p)
    res = gj.optimize(start, tol=1e-10)
    assert res.converged
    assert np.abs(res.mesh.points - square11.points).max() < 1e-9
    np.testing.assert_array_equal(start.points, p)          # input never mutated
    h = res.history
    assert (h["min_jacobian"] > 0).all()
    assert (np.diff(h["energy"]) <= 1e-13 * np.abs(h["energy"][:-1])).all()
    assert h["residual"][-1] < 1e-10 <= h["residual"][-2]


def test_history_and_result_fields(square11):
    res = gj.optimize(square11.with_points(square11.points), max_iter=3)
    assert set(res.history) >= {"energy", "residual", "max_residual", "min_jacobian", "tau"}
    assert res.mesh is not square11 and isinstance(res.mesh, gj.QuadMesh)


def test_no_recompilation_for_new_mesh_of_same_shape():
    a = gj.domains.structured("quarter_annulus", (13, 13))
    gj.optimize(a, max_iter=40)
    size = run_chunk._cache_size()
    b = gj.QuadMesh.structured(1.5 * a.grid() + 0.1)     # same shape, new coordinates
    gj.optimize(b, max_iter=70)
    assert run_chunk._cache_size() == size


def test_a_new_mesh_size_compiles_only_the_solver_program():
    """A mesh of a new size compiles the solver's program and nothing else: the
    set-up and the checks (problem arrays, the unfolded-start test, the result's
    J_min and folded counts) run on the host.  Op by op in JAX each of them
    compiled a small program per new size: 37 per call, 0.3-0.7 s on 2 cores."""
    import jax.monitoring
    compiles = []

    def listen(event, duration, **kw):
        if event.endswith("backend_compile_duration"):
            compiles.append(event)
    gj.optimize(gj.domains.structured("quarter_annulus", (6, 7)), max_iter=5)  # warm-up
    jax.monitoring.register_event_duration_secs_listener(listen)
    try:
        mesh = gj.domains.structured("quarter_annulus", (7, 7))
        size = run_chunk._cache_size()
        res = gj.optimize(mesh, max_iter=5)
        assert run_chunk._cache_size() == size + 1      # the new shape's program
        assert gj.min_jacobian(res.mesh) > 0 and gj.count_folded(res.mesh) == 0
        assert gj.quality.report(res.mesh)["measures"]["min_angle"]["min"] > 0
        assert len(compiles) <= 1, compiles             # 0 when the disk cache has it
    finally:
        jax.monitoring.unregister_event_duration_listener(listen)


UNFOLDED_DOMAINS = ["square", "quarter_annulus", "swan", "horseshoe", "dome", "shell"]


def _barrier_property(name, n, seed, amp, accept):
    """Random unfolded starts never give a folded iterate; energy never rises."""
    base = gj.domains.structured(name, (n, n))
    rng = np.random.default_rng(seed)
    h = np.sqrt(np.abs(gj.corner_jacobians(base)).min())
    p = base.points.copy()
    p[base.movable] += amp * h * rng.uniform(-1, 1, (base.movable.sum(), 2))
    start = base.with_points(p)
    if not gj.is_unfolded(start, active_only=True):
        start = base
    res = gj.optimize(start, max_iter=60, accept=accept)
    hist = res.history
    assert (hist["min_jacobian"] > 0).all()
    assert gj.is_unfolded(res.mesh, active_only=True)
    if accept == "energy":
        assert (np.diff(hist["energy"]) <= 1e-13 * np.abs(hist["energy"][:-1])).all()


_PROPERTY = dict(name=st.sampled_from(UNFOLDED_DOMAINS), seed=st.integers(0, 2**31 - 1),
                 amp=st.floats(0.05, 0.45), accept=st.sampled_from(["energy", "barrier"]))


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(n=st.sampled_from([6, 9]), **_PROPERTY)
def test_barrier_property(name, n, seed, amp, accept):
    """Random unfolded starts on every domain never fold (two grid sizes: every
    new size compiles the solver anew; the slow variant draws any size)."""
    _barrier_property(name, n, seed, amp, accept)


@pytest.mark.slow
@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(n=st.integers(5, 14), **_PROPERTY)
def test_barrier_property_any_size(name, n, seed, amp, accept):
    _barrier_property(name, n, seed, amp, accept)


def test_a_density_unbounded_below_never_leaves_a_sliver_the_check_calls_folded():
    """-|J|^2 / det J decreases without bound as a cell flattens, so every step
    drives cells towards det J = 0.  The barrier counts a simplex as unfolded
    only when det J exceeds its rounding error (densities.ROUNDING_MARGIN), so
    no accepted step leaves a sliver whose sign XLA's and NumPy's arithmetic
    disagree on (before: an accepted det J = 4.5e-19 that gj.is_unfolded, in
    NumPy, computed as 0)."""
    rng = np.random.default_rng(0)
    g = unit_grid(5, 5)
    g[1:-1, 1:-1] += 0.05 * rng.uniform(-1, 1, g[1:-1, 1:-1].shape)
    m = gj.QuadMesh.structured(g)
    res = gj.optimize(m, gj.functionals.custom(lambda J, g, d: -jnp.sum(J * J) / d),
                      max_iter=60)
    assert gj.min_jacobian(res.mesh) < 1e-12          # it did flatten cells
    assert gj.is_unfolded(res.mesh), gj.min_jacobian(res.mesh)


def test_barrier_margin_is_relative_to_the_rounding_of_det():
    """A sliver whose det is below 16 eps of its terms has infinite energy; the
    same sliver scaled by 1e-100 or 1e100 (det scales, so does the margin) as
    well; a thin but honest triangle (det 1e-10 of its terms) is finite."""
    from gridjax import assemble as asm
    from gridjax.functionals.densities import barrier, batched, harmonic
    for s in (1.0, 1e-50, 1e50):
        for t, finite in ((1e-17, False), (1e-10, True)):
            J = [[jnp.asarray(s), jnp.asarray(s)], [jnp.asarray(s * (1 - t)), jnp.asarray(s)]]
            E = batched(harmonic, J, None, barrier)
            assert bool(jnp.isfinite(E)) == finite, (s, t, E)
    assert asm.make_denom("barrier", 0.0) is barrier


@pytest.mark.parametrize("shape", [(21, 21), (41, 41)])
def test_untangle_every_folding_domain(shape):
    folding = []
    for name in gj.domains.names(dim=2):
        m = gj.domains.structured(name, shape)
        if gj.is_unfolded(m, active_only=True):
            continue
        folding.append(name)
        res = gj.untangle(m, barrier_iter=100)
        assert gj.is_unfolded(res.mesh, active_only=True), name
        f = res.history["folded"]
        assert f[0] > 0 and f[-1] == 0
    assert {"swan3", "tie", "prokopov"} <= set(folding)


@pytest.mark.parametrize("name", ["square", "horseshoe", "swan"])
@pytest.mark.parametrize("kind", ["quad", "tri"])
@pytest.mark.parametrize("seed", [0, 1])
def test_untangle_random_tangles(name, kind, seed):
    base = gj.domains.structured(name, (21, 21))
    base = base if kind == "quad" else gj.TriMesh.from_quads(base)
    m = tangle(base, seed, frac=0.05, amp=1.5)
    assert gj.count_folded(m, active_only=True) > 0
    res = gj.untangle(m, barrier_iter=50)
    assert gj.is_unfolded(res.mesh, active_only=True)
    assert (res.history["min_jacobian"][res.history["stage"] == 2] > 0).all()


@pytest.mark.parametrize("method", ["book", "gk"])
def test_each_untangling_stage_alone(method):
    base = gj.TriMesh.from_quads(gj.domains.structured("square", (15, 15)))
    m = tangle(base, 7, frac=0.2, amp=3.0)
    res = gj.untangle(m, method=method, optimize=False)
    assert res.converged and gj.is_unfolded(res.mesh, active_only=True)
    assert set(np.unique(res.history["stage"])) == {0 if method == "book" else 1}


def test_book_rule_stalls_and_smooth_regularisation_finishes():
    """A tangle the book's eps rule leaves with folded triangles (seen: 7 left
    after hundreds of iterations); Garanzha-Kaporin's chi unfolds it."""
    base = gj.TriMesh.from_quads(gj.domains.structured("horseshoe", (21, 21)))
    m = tangle(base, 1, frac=0.05, amp=8.0)
    book = gj.untangle(m, method="book", optimize=False, max_iter=1500)
    assert gj.count_folded(book.mesh, active_only=True) > 0
    res = gj.untangle(m, optimize=False)
    st = res.history["stage"]
    assert (st == 0).any() and (st == 1).any()
    assert gj.is_unfolded(res.mesh, active_only=True)


def test_prokopov_barrier_gives_unfolded_grid():
    """(4.1): the square's image folds under the Laplace map; the barrier method
    from the same boundary gives an unfolded grid."""
    m = gj.domains.structured("prokopov", (21, 21))
    assert gj.count_folded(m) > 0
    res = gj.untangle(m, barrier_iter=20_000)
    assert res.converged and gj.is_unfolded(res.mesh)
    np.testing.assert_array_equal(res.mesh.points[m.fixed], m.points[m.fixed])


@pytest.mark.parametrize("name", ["harmonic", pytest.param("energy_density",
                                                           marks=pytest.mark.slow)])
def test_tetra_mesh_d3_path(name):
    """d = 3 through the same assembly and solver: centre of an octahedron.
    (Each 3D functional compiles its own solver, ~15 s: energy_density is slow;
    tests/test_book_formulas.py checks its 3D residual and blocks by default.)"""
    pts = np.array([[0, 0, 0], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0],
                    [0, 0, 1], [0, 0, -1.0]])
    tets = []
    for a, b in [(1, 3), (3, 2), (2, 4), (4, 1)]:
        for c in (5, 6):
            t = [0, a, b, c]
            v = np.linalg.det(np.stack([pts[t[1]] - pts[t[0]], pts[t[2]] - pts[t[0]],
                                        pts[t[3]] - pts[t[0]]], 1))
            tets.append(t if v > 0 else [0, b, a, c])
    fixed = np.ones(7, bool)
    fixed[0] = False
    p = pts.copy()
    p[0] = [0.2, -0.15, 0.1]
    m = gj.TetMesh(p, np.array(tets), fixed=fixed)
    res = gj.optimize(m, getattr(gj.functionals, name)(), tol=1e-10)
    assert res.converged
    assert np.abs(res.mesh.points[0]).max() < 1e-8


def test_line_mesh_d1_path():
    """d = 1 through the same assembly and solver: the barrier form of (2.9)."""
    import jax.numpy as jnp
    m = gj.LineMesh.uniform(0.0, 1.0, 11)
    p = m.points.copy()
    p[1:-1, 0] += np.random.default_rng(0).uniform(-0.03, 0.03, 9)
    res = gj.optimize(m.with_points(p), tol=1e-12)
    assert res.converged and np.abs(res.mesh.points - m.points).max() < 1e-11
    # frozen metric w = sqrt(1 + f_x^2): sum 1/(dx w) with fixed total length is
    # minimal for dx ~ w^(-1/2); f_x = 4 on the right half gives a ratio 17^(1/4)
    f = lambda x: jnp.where(x[:, 0] < 0.5, 0.0, 4 * (x[:, 0] - 0.5))  # noqa: E731
    res = gj.optimize(m, gj.functionals.adaptive(f, c_a=1.0, scale=False), tol=1e-12)
    dx = np.diff(res.mesh.points[:, 0])
    assert res.converged
    assert np.isclose(dx[0] / dx[-1], 17 ** 0.25, rtol=1e-8)


def test_demo_cli_writes_files(tmp_path):
    from gridjax.cli import main
    rc = main(["demo", "--domain", "tie", "--shape", "15", "15", "--out", str(tmp_path),
               "--max-iter", "300"])
    assert rc == 0
    names = {p.name for p in tmp_path.iterdir()}
    assert {"tie.png", "tie.vtu", "summary.json", "tie_history.png"} <= names
    import json
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["folded_before"] > 0 and s["folded_after"] == 0


def test_stopping_at_max_iter_warns_and_says_so():
    """A run cut off by max_iter warns (gj.ConvergenceWarning) and its status says
    max_iter; a converged run warns nothing; adapt and untangle warn the same."""
    import warnings
    base = gj.domains.structured("square", (9, 9))
    p = base.points.copy()
    p[base.movable] += 0.02 * np.sin(np.arange(2 * base.movable.sum())).reshape(-1, 2)
    start = base.with_points(p)
    with pytest.warns(gj.ConvergenceWarning, match=r"max_iter=2 .*residual"):
        res = gj.optimize(start, max_iter=2)
    assert res.status == "max_iter" and not res.converged and res.iterations == 2
    with warnings.catch_warnings():
        warnings.simplefilter("error", gj.ConvergenceWarning)
        assert gj.optimize(start).status == "converged"
    with pytest.warns(gj.ConvergenceWarning, match="gj.adapt"):
        assert gj.adapt(start, control=lambda x: x[:, 0], max_iter=2).status == "max_iter"
    with pytest.warns(gj.ConvergenceWarning, match="barrier_iter=3"):
        r = gj.untangle(gj.domains.structured("swan3", (9, 9)), barrier_iter=3)
    assert r.status == "max_iter" and gj.is_unfolded(r.mesh)


@pytest.mark.parametrize("method", ["gk", "book"])
def test_untangle_keeps_fixed_nodes_bit_identical(method):
    """The Garanzha-Kaporin stage works in coordinates scaled to unit mean |J|;
    the fixed (boundary) nodes must come back bit for bit, so that meshes joined
    along a boundary still match."""
    m = gj.domains.structured("swan3", (9, 9))
    m = m.with_points(m.points * 3.7 + 0.1)          # a scale that does not round-trip
    res = gj.untangle(m, method=method, optimize=False)
    assert gj.is_unfolded(res.mesh)
    assert np.array_equal(res.mesh.points[m.fixed], m.points[m.fixed])


def test_functional_by_name():
    m = gj.domains.structured("square", (9, 9))
    p = m.points.copy()
    p[m.movable] += 0.02 * np.cos(np.arange(2 * m.movable.sum())).reshape(-1, 2)
    m = m.with_points(p)
    a = gj.optimize(m, "harmonic")
    b = gj.optimize(m, gj.functionals.harmonic())
    assert a.converged and np.array_equal(a.mesh.points, b.mesh.points)
    with pytest.raises(gj.GridError, match="unknown functional 'winslow'.*harmonic"):
        gj.optimize(m, "winslow")


def test_untangle_refuses_a_self_crossing_fixed_boundary_at_once():
    """A boundary polygon that crosses itself (a jagged contour sampled with too
    few nodes) has no unfolded grid: untangle names the crossing edges at once
    instead of iterating to 'could not unfold'."""
    m = gj.domains.structured("square", (7, 7))
    p = m.points.copy()
    top = 7 * 6 + 3                               # the middle node of the top side
    p[top] = [0.5, -0.2]                          # pulled below the bottom side
    bad = m.with_points(p)
    assert len(gj.cells.boundary_crossings(bad)) > 0
    assert len(gj.cells.boundary_crossings(m)) == 0
    with pytest.raises(gj.errors.BoundaryError, match=r"boundary edge \d+-\d+ crosses edge"):
        gj.untangle(bad, progress=lambda info: pytest.fail("it iterated"))


def test_untangle_barrier_stage_solver_auto():
    """untangle(solver="auto"): Newton for the barrier stage of a functional
    without a frozen metric (the same optimum as block-Jacobi's, in far fewer
    iterations), block-Jacobi for the frozen control metric."""
    import jax.numpy as jnp
    m = gj.domains.structured("swan3", shape=(13, 13))
    auto = gj.untangle(m)
    bj = gj.untangle(m, solver="block_jacobi")
    assert auto.converged and bj.converged and gj.is_unfolded(auto.mesh)
    n_auto = int((auto.history["stage"] == 2).sum())
    n_bj = int((bj.history["stage"] == 2).sum())
    assert "cg_steps" in auto.history and "cg_steps" not in bj.history
    assert n_auto < n_bj / 5
    assert auto.energy == pytest.approx(bj.energy, rel=1e-9)
    np.testing.assert_allclose(auto.mesh.points, bj.mesh.points, atol=1e-6)
    fn = gj.functionals.adaptive(control=lambda p: jnp.sin(3 * p[:, :1]), c_a=0.5)
    ad = gj.untangle(m, fn)
    assert "cg_steps" not in ad.history and gj.is_unfolded(ad.mesh)


def test_a_fold_among_fixed_nodes_only_is_reported():
    """A corner triangle whose three vertices are all fixed cannot be unfolded by
    moving the interior; the functional drops it (end of 4.5) and the solver
    converges, but the grid keeps the fold: a MeshWarning names the cell and node
    (seen on presa_valledebravo at 81^2: a domain corner at a reflex vertex)."""
    m = gj.domains.structured("square", (5, 5))
    p = m.points.copy()
    p[0] = [0.15, 0.15]                # the corner node pulled inside: reflex there
    m = m.with_points(p)
    assert gj.count_folded(m) == 1 and gj.is_unfolded(m, active_only=True)
    with pytest.warns(gj.errors.MeshWarning, match=r"cell 0 .*at node 0; 1 such"):
        res = gj.optimize(m)
    assert res.converged and gj.is_unfolded(res.mesh, active_only=True)
    assert gj.count_folded(res.mesh) == 1
    import warnings
    with warnings.catch_warnings():
        warnings.simplefilter("error", gj.errors.MeshWarning)   # none on a good grid
        gj.optimize(gj.domains.structured("square", (5, 5)))
