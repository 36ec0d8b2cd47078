"""gridjax.solvers.krylov: the adjoint's CG and GMRES, one operator site each."""
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gridjax.solvers import krylov

N = 60


def systems():
    rng = np.random.default_rng(0)
    Q = rng.standard_normal((N, N))
    spd = Q @ Q.T + N * np.eye(N)
    nonsym = spd + 5 * rng.standard_normal((N, N))
    b = rng.standard_normal((N // 2, 2))          # shaped like a grid's (n, d)
    return spd, nonsym, b


def op(mat, calls):
    def A(v):
        calls.append(1)                       # counts the call sites traced
        return (jnp.asarray(mat) @ v.reshape(-1)).reshape(v.shape)
    return A


def jacobi(mat):
    dinv = jnp.asarray(1.0 / np.diag(mat))
    return lambda v: (dinv * v.reshape(-1)).reshape(v.shape)


@pytest.mark.parametrize("which", ["cg", "gmres", "gmres_restarted"])
def test_solution_and_true_residual(which):
    spd, nonsym, b = systems()
    mat = spd if which == "cg" else nonsym
    calls = []
    if which == "cg":
        run = lambda b: krylov.cg(op(mat, calls), b, jacobi(mat), tol=1e-13, maxiter=10 * N)  # noqa: E731
    else:
        restart = 200 if which == "gmres" else 7     # 7 < the steps it needs: restarts
        run = lambda b: krylov.gmres(op(mat, calls), b, jacobi(mat), tol=1e-13,  # noqa: E731
                                     maxiter=20 * N, restart=restart)
    x, rel = jax.jit(run)(jnp.asarray(b))
    exact = np.linalg.solve(mat, b.reshape(-1)).reshape(b.shape)
    true_rel = np.linalg.norm(b.reshape(-1) - mat @ np.asarray(x).reshape(-1)) / np.linalg.norm(b)
    assert x.shape == b.shape
    assert float(rel) < 1e-13
    assert float(rel) == pytest.approx(true_rel, rel=1e-3, abs=1e-15)   # the true residual
    np.testing.assert_allclose(np.asarray(x), exact, atol=1e-12)
    # the operator (an autodiff second-derivative program in the adjoint) is
    # traced at one call site only, so it is compiled once
    assert len(calls) == 1


def test_budget_reached_reports_the_true_residual():
    _, nonsym, b = systems()
    x, rel = krylov.gmres(op(nonsym, []), jnp.asarray(b), tol=1e-13, maxiter=5, restart=3)
    true_rel = np.linalg.norm(b.reshape(-1) - nonsym @ np.asarray(x).reshape(-1)) / np.linalg.norm(b)
    assert 1e-6 < float(rel) < 1.0
    assert float(rel) == pytest.approx(true_rel, rel=1e-10)


@pytest.mark.parametrize("solver", [krylov.cg, krylov.gmres])
def test_zero_right_hand_side(solver):
    kw = {"restart": 4} if solver is krylov.gmres else {}
    x, rel = solver(lambda v: 2 * v, jnp.zeros((3, 2)), tol=1e-13, maxiter=10, **kw)
    assert float(jnp.abs(x).max()) == 0.0 and float(rel) == 0.0
