"""Chapter 14: free-surface Euler flow on a moving barrier grid
(gridjax.apps.free_surface), validated on small-amplitude sloshing in a
rectangular tank against linear theory, omega^2 = g k tanh(k H)."""
from __future__ import annotations

import numpy as np
import pytest

import gridjax as gj
from gridjax.apps import free_surface as F


def test_linear_sloshing_period_limits():
    T = F.linear_sloshing_period(1.0, 0.5)
    k = np.pi
    assert T == pytest.approx(2 * np.pi / np.sqrt(9.81 * k * np.tanh(k * 0.5)), rel=1e-15)
    # deep water: omega^2 = g k; shallow water: omega = k sqrt(g H)
    assert F.linear_sloshing_period(1.0, 50.0) == pytest.approx(
        2 * np.pi / np.sqrt(9.81 * k), rel=1e-12)
    assert F.linear_sloshing_period(1.0, 1e-4) == pytest.approx(
        2 * np.pi / (k * np.sqrt(9.81e-4)), rel=1e-6)


def test_surface_redistribution_and_the_breakdown_limit():
    poly = np.array([[0.0, 0.0], [0.3, 0.1], [0.4, 0.1], [1.0, 0.0]])
    rel = np.array([0.0, 0.25, 0.5, 0.75, 1.0])
    q = F._resample(poly, rel)
    np.testing.assert_allclose(F._arc(q), rel, atol=0.03)          # the chords are shorter
    np.testing.assert_array_equal(q[[0, -1]], poly[[0, -1]])
    steep = np.array([[0.0, 0.0], [0.0, 1.0], [1.0, 1.0]])        # a vertical edge
    out = F._limit_angles(steep)
    d = out[1] - out[0]
    assert d[0] / np.hypot(*d) == pytest.approx(F.COS_LIMIT, rel=1e-12)
    assert np.hypot(*d) == pytest.approx(1.0, rel=1e-12)


def _slosh(shape, periods, per_period=100):
    tank, state = F.sloshing_tank(1.0, 0.5, 0.005, shape)
    T = F.linear_sloshing_period(1.0, 0.5)
    tau = T / per_period
    top, _ = F._top_edges(state.mesh)
    t, eta, vol = [0.0], [state.mesh.points[top[0], 1]], [F.cell_areas(state.mesh).sum()]
    folded = 0
    for _ in range(int(periods * per_period)):
        state = F.step(tank, state, tau)
        folded += gj.count_folded(state.mesh)
        t.append(state.time)
        eta.append(state.mesh.points[top[0], 1])
        vol.append(F.cell_areas(state.mesh).sum())
    return state, F.measured_period(np.array(t), np.array(eta)) / T - 1, \
        np.array(eta), np.array(vol), folded


def test_sloshing_period_small_grid():
    """21 x 11 nodes, tau = T/100, two periods: every grid unfolded, 2-3 Newton
    iterations a step, the period 4.1 % long (measured; first order in h: 1.9 %
    at 41 x 21), the amplitude kept within 2 %, the fluid area within 1e-3."""
    state, err, eta, vol, folded = _slosh((21, 11), 2)
    assert folded == 0
    assert max(state.iterations) <= 3
    assert 0.0 < err < 0.05
    assert abs(np.abs(eta).max() / 0.005 - 1) < 0.02
    assert np.abs(vol / vol[0] - 1).max() < 1e-3


@pytest.mark.slow
def test_sloshing_period_within_two_percent():
    """41 x 21 nodes, tau = T/100, two periods: within 2 % of linear theory
    (measured 1.88 %), and the error halves from 21 x 11 (4.1 %)."""
    _, fine, _, _, folded = _slosh((41, 21), 2)
    _, coarse, _, _, _ = _slosh((21, 11), 2)
    assert folded == 0
    assert abs(fine) < 0.02
    assert abs(fine) < 0.55 * abs(coarse)


@pytest.mark.parametrize("kw,says", [(dict(length=-1.0), "length must be > 0"),
                                     (dict(depth=float("nan")), "depth must be finite"),
                                     (dict(mode=1.5), "mode must be an integer"),
                                     (dict(amplitude=0.6), "amplitude"),
                                     (dict(amplitude="0.1"), "amplitude must be a real"),
                                     (dict(shape=(5.0, 5)), r"shape\[0\] must be an integer"),
                                     (dict(shape=(2, 5)), r"shape\[0\] must be >= 3"),
                                     (dict(shape=5), r"shape must be \(i\*, j\*\)")])
def test_bad_tank_parameters_are_named(kw, says):
    with pytest.raises(gj.GridError, match=says):
        F.sloshing_tank(**{**dict(shape=(5, 5)), **kw})


def test_bad_time_steps_are_named():
    tank, state = F.sloshing_tank(shape=(5, 5))
    for kw, says in ((dict(tau=0.0, steps=1), "tau must be > 0"),
                     (dict(tau=float("nan"), steps=1), "tau must be finite"),
                     (dict(tau=0.01, steps=1.5), "steps must be an integer"),
                     (dict(tau=0.01, steps=1, probe=999), "probe must be a surface node 0 .. 4"),
                     (dict(tau=0.01, steps=1, probe=-1), "probe must be >= 0")):
        with pytest.raises(gj.GridError, match=says):
            F.run(tank, state, **kw)
    with pytest.raises(gj.GridError, match="tau must be > 0"):
        F.step(tank, state, -0.01)
    for args, says in (((-1.0, 0.5), "length must be > 0"), ((1.0, 0.5, 0), "mode must be > 0"),
                       ((1.0, 0.5, 1.5), "mode must be an integer"),
                       ((1.0, "0.5"), "depth must be real numbers")):
        with pytest.raises(gj.GridError, match=says):
            F.linear_sloshing_period(*args)
    np.testing.assert_allclose(F.linear_sloshing_period(np.array([1.0, 2.0]), 0.5),
                               [F.linear_sloshing_period(1.0, 0.5),
                                F.linear_sloshing_period(2.0, 0.5)])    # element-wise
