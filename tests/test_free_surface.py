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


def _slosh(shape, periods, per_period=100, kinematics="book"):
    tank, state = F.sloshing_tank(1.0, 0.5, 0.005, shape, kinematics=kinematics)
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


@pytest.mark.parametrize("kinematics", ["book", "weak"])
def test_sloshing_period_small_grid(kinematics):
    """21 x 11 nodes, tau = T/100, two periods: every grid unfolded, 2-3 Newton
    iterations a step, the amplitude kept within 2 %.  With the book's surface
    nodes (14.5) the period is 4.1 % long (measured; first order in h: 1.9 % at
    41 x 21) and the fluid area drifts by 3.6e-6; with the surface nodes that
    absorb the weak divergence (``kinematics="weak"``) it is 0.13 % short
    (-0.24 % at 41 x 21) and the area drifts by 3e-7."""
    state, err, eta, vol, folded = _slosh((21, 11), 2, kinematics=kinematics)
    assert folded == 0
    assert max(state.iterations) <= 3
    assert abs(np.abs(eta).max() / 0.005 - 1) < 0.02
    if kinematics == "book":
        assert 0.03 < err < 0.05
        assert 1e-6 < np.abs(vol / vol[0] - 1).max() < 1e-5
    else:
        assert abs(err) < 0.003
        assert np.abs(vol / vol[0] - 1).max() < 1e-6


@pytest.mark.slow
def test_sloshing_period_within_two_percent():
    """41 x 21 nodes, tau = T/100, two periods: within 2 % of linear theory
    (measured 1.88 %), and the error halves from 21 x 11 (4.1 %)."""
    _, fine, _, _, folded = _slosh((41, 21), 2)
    _, coarse, _, _, _ = _slosh((21, 11), 2)
    assert folded == 0
    assert abs(fine) < 0.02
    assert abs(fine) < 0.55 * abs(coarse)
    _, weak, _, _, folded = _slosh((41, 21), 2, kinematics="weak")   # measured -0.24 %
    assert folded == 0 and abs(weak) < 0.004


def test_critical_depth_theory():
    """q = sqrt(g) (2 H / 3)^{3/2}; the hydraulic depths solve the specific
    energy equation y + q^2 / (2 g y^2) = E on their branches, which meet at the
    critical depth y_c = (q^2 / g)^{1/3} = 2 E / 3 for the critical q."""
    assert F.critical_depth_discharge(0.1) == pytest.approx(
        np.sqrt(9.81) * (0.2 / 3) ** 1.5, rel=1e-15)
    q = F.critical_depth_discharge(0.3)
    yc = (q * q / 9.81) ** (1 / 3)
    assert yc == pytest.approx(0.2, rel=1e-12)
    E = np.array([0.31, 0.5, 2.0])
    sub, sup = (F._hydraulic_depth(q, E, b, 9.81) for b in (True, False))
    for y in (sub, sup):
        np.testing.assert_allclose(y + q * q / (2 * 9.81 * y * y), E, rtol=1e-12)
    assert (sub > yc).all() and (sup < yc).all()


def _weir_run(shape, tau, steps, **kw):
    """(tank, state, per-step inflow, outflow, fluid area, folded count)."""
    tank, state = F.broad_crested_weir(shape=shape, tau=tau, **kw)
    ni = shape[0]
    qin, qout = [F.discharge(tank, state, 0)], [F.discharge(tank, state, ni - 1)]
    area, folded = [F.cell_areas(state.mesh).sum()], 0
    for _ in range(steps):
        state = F.step(tank, state, tau)
        folded += gj.count_folded(state.mesh)
        qin.append(F.discharge(tank, state, 0))
        qout.append(F.discharge(tank, state, ni - 1))
        area.append(F.cell_areas(state.mesh).sum())
    return tank, state, np.array(qin), np.array(qout), np.array(area), folded


def test_weir_start_and_mass_balance():
    """A broad-crested weir, 41 x 7 nodes, H = 0.1 m over a 0.3 m crest.  The
    start carries the critical discharge of its energy head through every
    column (the projection with the open ends (14.2b, c)); over 2 s (400 steps)
    of the transient every grid is unfolded and the fluid's area changes by the
    inflow minus the outflow (trapezoidal in time) to 1.5 % of the throughput
    (measured 1.3 % from the 20 %-slow start)."""
    tank, state = F.broad_crested_weir(shape=(41, 7), tau=0.005)
    E = tank.inlet_level + (F.discharge(tank, state, 0) / tank.inlet_level) ** 2 / 19.62
    q = F.critical_depth_discharge(E - 0.3)
    for column in (0, 25, 40):                   # inlet, the crest, outlet
        assert F.discharge(tank, state, column) == pytest.approx(q, rel=2e-3)
    tank, state, qin, qout, area, folded = _weir_run((41, 7), 0.005, 400, start=0.8)
    assert folded == 0 and max(state.iterations) <= 7
    net = 0.005 * np.sum(0.5 * ((qin - qout)[1:] + (qin - qout)[:-1]))
    through = 0.005 * qin[1:].sum()
    assert abs(area[-1] - area[0] - net) < 0.015 * through


@pytest.mark.slow
def test_weir_discharge_within_five_percent_of_critical_depth_theory():
    """15 s to a steady state at 61 x 9 nodes (tau = 4 ms): the discharge is the
    same through the inlet and the outlet (1 %; through the columns over the
    ramps 3.4 %, the two-cell sum's own error) and within 5 % of
    q = sqrt(g) (2H/3)^{3/2}
    (measured 0.982 of it, 0.969 with the approach velocity's head in H); a
    start 20 % slow (41 x 7, 15 s) reaches the same discharge (0.1 %) as the
    critical start; the book's surface nodes lose mass at the steady surface
    (inflow 14 % below the outflow at 41 x 7, measured)."""
    qc = F.critical_depth_discharge(0.1)
    tank, state, qin, qout, _, folded = _weir_run((61, 9), 0.004, 3750)
    assert folded == 0
    cols = [F.discharge(tank, state, i) for i in range(0, 61, 5)]
    print("q / qc through every 5th column:", np.round(np.array(cols) / qc, 4))
    assert abs(qin[-1] - qout[-1]) < 0.01 * qc
    assert np.ptp(cols) < 0.04 * qc             # over the ramps the column sum is ~3 % off
    assert abs(qin[-1] / qc - 1) < 0.05
    E = tank.inlet_level + (qin[-1] / tank.inlet_level) ** 2 / 19.62
    assert abs(qin[-1] / F.critical_depth_discharge(E - 0.3) - 1) < 0.05
    slow = _weir_run((41, 7), 0.005, 3000, start=0.8)[2][-1]
    fast = _weir_run((41, 7), 0.005, 3000)[2][-1]
    assert slow == pytest.approx(fast, rel=1e-3)
    _, _, qin_b, qout_b, _, _ = _weir_run((41, 7), 0.005, 3000, kinematics="book")
    assert qout_b[-1] - qin_b[-1] > 0.1 * qc


def test_roller_gate_bed_and_start():
    """The roller-gate channel of 14.1: the crest one radius (1.55 m) above the
    axis and one diameter above the sill, the bed continuous with a continuous
    slope where the leaf meets the roller (tangent) and where the tangent leaves
    it, the inlet 10 m upstream of the axis at the headwater level; the start
    carries the critical discharge of the head (the approach velocity's head
    is 0.1 % of h here) through the inlet and the crest."""
    tank, state = F.roller_gate(0.3, shape=(41, 5))
    g = state.mesh.grid()
    x, z = g[:, 0, 0], g[:, 0, 1]
    assert x[0] == -10.0 and z.max() == pytest.approx(1.55, abs=2e-3)
    assert z.min() == pytest.approx(-1.55, rel=1e-12)
    assert g[0, -1, 1] == tank.inlet_level == pytest.approx(1.85, rel=1e-12)
    R, phi, rel = 1.55, np.radians(45.0), np.radians(40.0)
    np.testing.assert_array_equal(z, F._roller_bed(x, R, phi, rel))
    q = F.critical_depth_discharge(0.3)
    for column in (0, int(np.argmax(z))):
        assert F.discharge(tank, state, column) == pytest.approx(q, rel=5e-3)
    # the bed itself, sampled finely: continuous slope at both joints
    xf = np.array([-R * np.sin(phi), R * np.sin(rel)])
    zf = [F._roller_bed(xf + d, R, phi, rel) for d in (-1e-6, 1e-6)]
    np.testing.assert_allclose(zf[0], zf[1], atol=1e-5)
    slope = [(F._roller_bed(xf + d + 1e-7, R, phi, rel)
              - F._roller_bed(xf + d, R, phi, rel)) / 1e-7 for d in (-1e-5, 1e-5)]
    np.testing.assert_allclose(slope[0], slope[1], atol=1e-3)
    np.testing.assert_allclose(slope[0], [np.tan(phi), -np.tan(rel)], rtol=1e-3)


@pytest.mark.parametrize("call,says", [
    (lambda: F.overflow_channel([0, 1], [0, 0], 1.0), "length >= 3"),
    (lambda: F.overflow_channel([0, 2, 1], [0, 0, 0], 1.0), r"x must increase: x\[2\]"),
    (lambda: F.overflow_channel([0, 1, 2], [0, np.nan, 0], 1.0), r"bed\[1\] is nan \(not finite\)"),
    (lambda: F.overflow_channel([0, 1, 2], [0, 1, 0], 0.5), "level 0.5 must be above"),
    (lambda: F.overflow_channel([0, 1, 2], [0, 0.5, 0], 1.0, rows=2), "rows must be >= 3"),
    (lambda: F.overflow_channel([0, 1, 2], [0, 0.5, 0], 1.0, kinematics="exact"),
     "kinematics must be one of"),
    (lambda: F.broad_crested_weir(drop=0.5), "drop < crest_height"),
    (lambda: F.roller_gate(-0.1), "head must be > 0"),
    (lambda: F.roller_gate(0.3, leaf_angle=90), "leaf_angle must be 5 ... 85"),
    (lambda: F.critical_depth_discharge(float("nan")), "head must be finite"),
    (lambda: F.linear_sloshing_period([], 0.5), "length must be > 0"),      # was a TypeError
    (lambda: F.linear_sloshing_period(1.0, 0.5, mode=[]), "mode must be > 0"),
])
def test_bad_channels_are_named(call, says):
    with pytest.raises(gj.GridError, match=says):
        call()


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


@pytest.mark.slow
def test_free_surface_example_quick(tmp_path):
    """examples/free_surface.py --quick (weir 41 x 7 and the roller at h = 0.5 m on
    61 x 7, 2 s each): no grid folds, the pictures are written, and the short
    run's discharges are within 15 % and 20 % of the steady ones (weir 0.98 of
    critical-depth theory, roller 0.89 of Table 14.1 at 101 x 9, 12 s)."""
    import importlib.util
    from pathlib import Path
    path = Path(__file__).resolve().parents[1] / "examples" / "free_surface.py"
    spec = importlib.util.spec_from_file_location("free_surface_example", path)
    ex = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ex)
    weir, roller = ex.main(["--quick", "--out", str(tmp_path)])
    assert weir["folded"] == roller["folded"] == 0
    assert 0.85 < weir["ratio"] < 1.15          # 2 s: still the transient (1.11)
    assert 0.8 < roller["ratio"] < 1.0
    assert (tmp_path / "roller_50cm.png").stat().st_size > 10_000
