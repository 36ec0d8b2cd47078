"""Newton with the exact sparse Hessian (gridjax.solvers.sparse_newton)."""
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.sparse as sp

import gridjax as gj
from gridjax import assemble as asm
from gridjax.solvers import sparse_newton as sn

from conftest import unit_grid


def perturbed(n, amp=0.2, seed=0):
    m = gj.QuadMesh.structured(unit_grid(n, n))
    rng = np.random.default_rng(seed)
    p = m.points.copy()
    p[m.movable] += rng.uniform(-amp, amp, (int(m.movable.sum()), 2)) / (n - 1)
    return m.with_points(p)


@partial(jax.jit, static_argnames=("spec",))
def _dense_reference(x, prob, spec):
    """jax.hessian and jax.grad of the whole energy (metric frozen at x), as one
    compiled program per case: op by op they would compile a few hundred small
    programs (the cold cost of this file)."""
    metric = asm.nodal_metric(x, prob, spec)
    energy = lambda y: asm.energy(y, prob, spec, metric)  # noqa: E731
    return jax.hessian(energy)(x), jax.grad(energy)(x)


def sparse_and_dense(mesh, functional):
    """(CSR Hessian of the movable coordinates, the same block of jax.hessian)."""
    prob, spec = asm.build(mesh, functional)
    x = jnp.asarray(mesh.points)
    N = x.size
    dense, R = _dense_reference(x, prob, spec)
    dense = np.asarray(dense).reshape(N, N)
    pat = sn.hessian_pattern(np.asarray(prob.nodes), np.asarray(prob.movable), mesh.dim)
    out = sn.newton_system(x, prob, spec, jnp.asarray(pat.blocks), n_blocks=pat.n_blocks)
    A = sp.bsr_matrix((np.asarray(out[6]), pat.indices, pat.indptr), shape=(pat.n_dof,) * 2)
    mov = np.asarray(prob.mov_idx)
    dofs = (mov[:, None] * mesh.dim + np.arange(mesh.dim)).reshape(-1)
    R = np.asarray(R)
    return A.toarray(), dense[np.ix_(dofs, dofs)], np.asarray(out[1])[mov], R[mov]


@pytest.mark.parametrize("case", ["quad_harmonic", "tri_energy_density", "consistent_adaptive",
                                  "hex_harmonic"])
def test_sparse_hessian_is_the_exact_hessian(case):
    """The scattered per-simplex autodiff Hessians equal jax.hessian of the whole
    energy (frozen metric; with the consistent metric its derivatives too)."""
    if case == "quad_harmonic":
        mesh, fn = perturbed(6), gj.functionals.harmonic()
    elif case == "tri_energy_density":
        mesh = gj.TriMesh.from_quads(perturbed(6, seed=1))
        fn = gj.functionals.energy_density()
    elif case == "consistent_adaptive":
        mesh = perturbed(6, seed=2)
        fn = gj.functionals.adaptive(lambda x: jnp.tanh(8 * (x[:, 0] - 0.5)), c_a=0.5,
                                     metric="consistent")
    else:
        g = np.stack(np.meshgrid(*[np.linspace(0, 1, 4)] * 3, indexing="ij"), -1)
        hexes = gj.HexMesh.structured(g)
        rng = np.random.default_rng(3)
        p = hexes.points.copy()
        p[hexes.movable] += rng.uniform(-0.05, 0.05, (int(hexes.movable.sum()), 3))
        mesh, fn = hexes.with_points(p), gj.functionals.harmonic()
    A, D, R, Rd = sparse_and_dense(mesh, fn)
    scale = np.abs(D).max()
    assert np.abs(A - D).max() < 1e-12 * scale
    assert np.abs(A - A.T).max() < 1e-12 * scale
    assert np.abs(R - Rd).max() < 1e-12 * np.abs(Rd).max()


def test_pattern_counts_each_coupling_once():
    """On a structured quad grid every interior node couples with its 3x3
    neighbourhood (the corner triangles join diagonal neighbours): 9 blocks of
    2x2 per row of nodes away from the boundary."""
    mesh = perturbed(7)
    prob, _ = asm.build(mesh, gj.functionals.harmonic())
    pat = sn.hessian_pattern(np.asarray(prob.nodes), np.asarray(prob.movable), 2)
    row_len = np.diff(pat.indptr)
    assert pat.n_dof == 2 * 25 and pat.n_mov == 25
    # node (3, 3) of the 7x7 grid is movable index 2*5 + 2 = 12: it sees 9 nodes
    assert row_len[12] == 9
    # a movable corner node next to two fixed sides keeps 4 movable neighbours
    assert row_len[0] == 4
    assert (np.diff(pat.indices[pat.indptr[12]:pat.indptr[13]]) > 0).all()


@pytest.mark.parametrize("backend", sn.backends())
def test_sparse_newton_reaches_the_newton_krylov_grid(backend):
    """Same minimiser as matrix-free Newton-Krylov and block-Jacobi (the
    perturbed square's optimum is the uniform grid), quadratic convergence,
    at most a few factorisations."""
    mesh = perturbed(9)
    before = mesh.points.copy()
    res = gj.optimize(mesh, solver="newton", linear_solver=backend, tol=1e-10)
    assert res.converged and res.status == "converged"
    assert np.array_equal(mesh.points, before)            # input not mutated
    uniform = gj.QuadMesh.structured(unit_grid(9, 9)).points
    assert np.abs(res.mesh.points - uniform).max() < 1e-9
    cg = gj.optimize(mesh, solver="newton", linear_solver="cg", tol=1e-10)
    assert np.abs(res.mesh.points - cg.mesh.points).max() < 1e-9
    assert res.iterations <= cg.iterations + 1
    assert (res.history["min_jacobian"] > 0).all()
    assert 1 <= res.history["rebuilt"].sum() <= 4
    r = res.history["residual"]
    assert r[-1] < 1e-10 and r[-2] < 1e-4            # the last steps are Newton's


def test_sparse_newton_indefinite_hessian_takes_shifted_steps():
    """Far from the optimum (a grid close to folding, adapted to a steep
    control, consistent metric) H is indefinite: every linear solver takes
    descent steps, the barrier holds, and the modified factorisations end at a
    minimiser (positive definite Hessian; the functional is not convex, so
    not necessarily block-Jacobi's).  Truncated CG (AMG-preconditioned here,
    and the matrix-free Newton-Krylov alike) stops at a stationary point that
    is a saddle on this case (measured: energy 159 against the minimum's 136,
    min eigenvalue -1.7e4): they have no negative-curvature step yet."""
    mesh = perturbed(9, amp=0.245, seed=5)
    fn = gj.functionals.adaptive(lambda x: jnp.tanh(20 * (x[:, 0] + x[:, 1] - 1)), c_a=1.0,
                                 metric="consistent")
    A, _, _, _ = sparse_and_dense(mesh, fn)
    assert np.linalg.eigvalsh(A).min() < 0       # the start's Hessian is indefinite
    # cholmod and superlu take the same modified steps: one of them suffices
    for backend in [b for b in sn.backends() if b != "cholmod"]:
        res = gj.optimize(mesh, fn, solver="newton", linear_solver=backend, tol=1e-10,
                          max_iter=100)
        assert res.converged, backend
        assert (res.history["min_jacobian"] > 0).all()
        assert res.history["energy"][-1] < res.history["energy"][0]
        if backend != "amg":
            H, _, R, _ = sparse_and_dense(res.mesh, fn)
            assert np.linalg.eigvalsh(H).min() > 0


def test_factorise_reports_indefinite_matrices():
    A = sp.csr_matrix(np.array([[2.0, 1.0], [1.0, -1.0]]))
    for backend in [b for b in sn.backends() if b != "amg"]:
        assert sn.factorise(A, backend) is None
        assert np.allclose(sn.factorise(A + 2 * sp.eye(2), backend)(np.array([5.0, 2.0])),
                           [1.0, 1.0])
        solve, beta = sn.modified_factor(A, backend)
        assert beta > 0 and np.isfinite(solve(np.ones(2))).all()


def test_sparse_newton_errors():
    mesh = perturbed(5)
    with pytest.raises(gj.GridError, match="linear_solver"):
        gj.optimize(mesh, solver="newton", linear_solver="umfpack")
    folded = mesh.points.copy()
    folded[6], folded[12] = folded[12].copy(), folded[6].copy()
    with pytest.raises(gj.errors.FoldedMeshError, match="untangle"):
        gj.optimize(mesh.with_points(folded), solver="newton", linear_solver="superlu")


def test_sparse_newton_nan_control_raises_with_last_grid():
    mesh = perturbed(5)
    fn = gj.functionals.adaptive(lambda x: jnp.where(x[:, 0] > 0.6, jnp.nan, x[:, 0]))
    with pytest.raises(gj.errors.NonFiniteEnergyError) as e:
        gj.optimize(mesh, fn, solver="newton", linear_solver="superlu")
    assert e.value.result.status == "nonfinite"
    np.testing.assert_array_equal(e.value.result.mesh.points, mesh.points)


def test_sparse_newton_interrupt_keeps_the_last_iterate():
    """Ctrl-C (here raised by the progress callback after two iterations) ends
    the run 'interrupted' with the last completed, unfolded iterate."""
    mesh = perturbed(9)
    seen = []

    def progress(info):
        seen.append(info["iteration"])
        if len(seen) == 2:
            raise KeyboardInterrupt

    res = gj.optimize(mesh, solver="newton", linear_solver="superlu", progress=progress)
    assert res.status == "interrupted" and res.iterations == 2
    assert gj.is_unfolded(res.mesh)
    assert not np.array_equal(res.mesh.points, mesh.points)


@pytest.mark.parametrize("domain", ["horseshoe", "swan3"])
def test_newton_reaches_mfem_tmops_grid(domain):
    """A peer on the same input: MFEM's TMOP with mu_2 = |T|^2 / (2 det T) - 1,
    the ideal target and the 4 Gauss-Lobatto corner points minimises the same
    functional as the book's harmonic one on the corner triangles (up to a
    factor and a constant), so both must end at the same grid (measured: 1e-13 h
    on the horseshoe, 2e-9 h on swan3 at 13^2)."""
    pytest.importorskip("mfem")
    import sys
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from benchmarks.bench_newton import mfem_tmop_2d
    mesh = gj.domains.structured(domain, (13, 13))
    if not gj.is_unfolded(mesh):
        mesh = gj.untangle(mesh, optimize=False).mesh
    res = gj.optimize(mesh, solver="newton", tol=1e-11)
    _, tmop, _, converged = mfem_tmop_2d(mesh, rtol=1e-12)
    h = np.sqrt(np.abs(gj.corner_jacobians(mesh)).mean())
    assert res.converged and converged
    assert np.abs(res.mesh.points - mesh.points).max() > 0.3 * h      # it moved
    assert np.abs(res.mesh.points - tmop).max() < 1e-7 * h
