"""optimistix / jaxopt / Newton-Krylov solvers: same minimiser, barrier kept."""
import numpy as np
import pytest

import gridjax as gj

SOLVERS = ["newton", "bfgs", "lbfgs_optx", "ncg", "lbfgs"]


@pytest.fixture(scope="module")
def references():
    out = {}
    for name in ["horseshoe", "swan", "quarter_annulus"]:
        m = gj.domains.structured(name, (13, 13))
        ref = gj.optimize(m, solver="block_jacobi", tol=1e-11, max_iter=50_000)
        assert ref.converged
        out[name] = (m, ref.mesh)
    return out


@pytest.mark.parametrize("solver", SOLVERS)
@pytest.mark.parametrize("name", ["horseshoe", "swan", "quarter_annulus"])
def test_same_minimiser_and_barrier(references, solver, name):
    if solver == "lbfgs":
        pytest.importorskip("jaxopt")
    m, ref = references[name]
    res = gj.optimize(m, solver=solver, tol=1e-9, max_iter=20_000)
    assert res.converged, res.message
    size = np.ptp(m.points, axis=0).max()
    assert np.abs(res.mesh.points - ref.points).max() < 1e-7 * size
    assert (res.history["min_jacobian"] > 0).all()          # every accepted iterate
    assert gj.is_unfolded(res.mesh)
    np.testing.assert_array_equal(res.mesh.points[m.fixed], m.points[m.fixed])


def test_newton_needs_far_fewer_iterations():
    m = gj.domains.structured("horseshoe", (21, 21))
    bj = gj.optimize(m, tol=1e-8)
    nk = gj.optimize(m, solver="newton", tol=1e-10)
    assert nk.converged and bj.converged
    assert nk.iterations * 20 < bj.iterations


def test_solver_names_and_unknown():
    assert {"block_jacobi", "newton", "bfgs", "ncg", "lbfgs_optx"} <= set(gj.solvers.names())
    with pytest.raises(gj.GridError, match="unknown solver"):
        gj.optimize(gj.domains.structured("square", (5, 5)), solver="nope")


def test_adaptive_functional_with_newton():
    import jax.numpy as jnp
    m = gj.domains.structured("square", (13, 13))
    f = lambda x: jnp.tanh(8 * (x[:, 0] - 0.5))  # noqa: E731
    fn = gj.functionals.adaptive(f, c_a=0.3)
    a = gj.optimize(m, fn, solver="block_jacobi", tol=1e-10, max_iter=20_000)
    b = gj.optimize(m, fn, solver="newton", tol=1e-10, max_iter=2000)
    assert a.converged and b.converged
    assert np.abs(a.mesh.points - b.mesh.points).max() < 1e-7


def test_an_optimistix_minimiser_instance_is_a_solver(references):
    """solver=optx.LBFGS(...) runs in the block-scaled coordinates; its own
    tolerances end a chunk, gridjax's scale-free tol ends the run."""
    import optimistix as optx
    m, ref = references["horseshoe"]
    res = gj.optimize(m, solver=optx.LBFGS(rtol=1e-10, atol=1e-10), tol=1e-9,
                      max_iter=20_000)
    assert res.converged and res.solver == "optimistix.LBFGS"
    assert np.abs(res.mesh.points - ref.points).max() < 1e-7 * np.ptp(m.points, axis=0).max()
    assert (res.history["min_jacobian"] > 0).all() and gj.is_unfolded(res.mesh)
    # the same instance again: the same compiled chunk (equal by value)
    again = gj.optimize(m, solver=optx.LBFGS(rtol=1e-10, atol=1e-10), tol=1e-9,
                        max_iter=20_000)
    assert np.array_equal(again.mesh.points, res.mesh.points)
    with pytest.raises(gj.GridError, match="optimistix minimiser instance"):
        gj.optimize(m, solver=object())
