"""The shape-optimisation example (examples/shape_optimisation.py) at a small size.

Measured (13 x 13 grid, 10 steps, theta0 = (0.6, 0.2, 0.05, 0.05)):
f = -softmin(sin corner angle) goes -0.3737 -> -0.6497, the smallest sin of a
corner angle 0.406 -> 0.820, the area stays 1.15, and the implicit gradient
agrees with central differences to ~1e-10 relative.
"""
import importlib.util
import pathlib

import jax.numpy as jnp
import numpy as np
import pytest

import gridjax as gj

EXAMPLE = pathlib.Path(__file__).resolve().parent.parent / "examples" / "shape_optimisation.py"


def _load():
    spec = importlib.util.spec_from_file_location("shape_optimisation", EXAMPLE)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def so():
    return _load()


@pytest.fixture(scope="module")
def run(so):
    return so.main(n=13, steps=10, verbose=False)


def test_objective_improves(run):
    h = run["history"]
    assert run["steps"] == 10
    # measured -0.3737 -> -0.6497: ask for most of that
    assert run["f_before"] > -0.38
    assert run["f_after"] < run["f_before"] - 0.25, (run["f_before"], run["f_after"])
    assert np.all(np.diff(h["f"]) < 0)                  # Armijo: every accepted step descends
    assert run["min_q_after"] > 0.8 > 0.45 > run["min_q_before"]


def test_area_is_kept(run, so):
    h = run["history"]
    assert np.allclose(h["area"], so.area(so.THETA0), rtol=0, atol=1e-12)
    assert np.isclose(so.area(so.THETA0), 1.15)


def test_every_step_unfolded(run):
    mesh = run["problem"].mesh
    pts = run["history"]["points"]
    assert len(pts) == run["steps"] + 1
    for x in pts:
        assert gj.is_unfolded(mesh.with_points(x))
        assert run["problem"].residual(x) < 1e-8    # each grid is the converged optimum


def test_top_side_follows_theta(run, so):
    mesh = run["problem"].mesh
    x = run["history"]["points"][-1]
    theta = run["history"]["theta"][-1]
    top = mesh.with_points(x).grid()[:, -1]          # j = j*: the top row
    top0 = mesh.grid()[:, -1]
    assert np.allclose(top[:, 0], top0[:, 0])
    assert np.allclose(top[:, 1], 1 + np.asarray(so.bernstein(theta, top0[:, 0])), atol=1e-14)
    others = np.flatnonzero(mesh.fixed & ~np.isclose(mesh.points[:, 1], 1.0))
    assert np.allclose(x[others], mesh.points[others])


def test_gradient_matches_finite_differences(run):
    fd = run["fd"]
    assert fd["rel_err"] < 1e-5, fd                   # measured ~1e-10
    assert fd["dir_rel_err"] < 1e-5, fd


def test_fold_guard_rejects_a_dipped_shape(run):
    """The top dips below the first interior row of the start grid: the barrier
    solve cannot start, returns a folded grid, and the check rejects it."""
    p = run["problem"]
    (_, (x, _)), _ = p.value_and_grad(jnp.array([-0.3, 0.0, 0.0, 0.0]))
    assert p.check(x) is not None
    assert p.check(run["history"]["points"][-1]) is None
