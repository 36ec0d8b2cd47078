"""Chapter 13: wind-induced circulation in a shallow lake (gridjax.apps.lake).

The model is checked against (a) the derivation of (13.9) from the momentum
equations of 13.3.1 by autodiff (this is where the printed r/h must read r/h^2),
(b) the exact steady flow in the middle of a long channel with depth h(y)
(downwind in the shallows, return flow in the deep: C_f |u| u = tau + C h(y), C
from zero net transport), (c) exact properties of the discretisation (zero wind
curl load for uniform tau/h, steady state independent of dt) and (d) point
location / bilinear evaluation, which the accuracy comparison relies on.
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import brentq

import gridjax as gj
from gridjax.apps import lake as L
from gridjax.apps.bathymetry import (Bathymetry, BathymetryError, Raster, inside_contour,
                                     resample, shore_distance, synthetic_bathymetry)
from gridjax.fem.pointwise import evaluate, gradient_at, locate

# -------------------------------------------------------------- (13.9) itself


def test_stream_function_equation_has_r_over_h_squared():
    """Curl of the friction and Coriolis terms of 13.3.1 with h u = Psi_y,
    h v = -Psi_x, by autodiff at a point, against the terms of (13.9): the
    Coriolis terms as printed, the friction with r/h^2 (the printed r/h is off
    by a factor h)."""
    h = lambda x, y: 2.0 + jnp.sin(x) * jnp.cos(0.7 * y) + 0.3 * x       # noqa: E731
    psi = lambda x, y: jnp.sin(1.3 * x + 0.2) * jnp.cosh(0.4 * y) + x * y ** 2  # noqa: E731
    r = lambda x, y: 0.5 + 0.1 * x * y                                    # noqa: E731
    lc = 0.8
    u = lambda x, y: jax.grad(psi, 1)(x, y) / h(x, y)                     # noqa: E731
    v = lambda x, y: -jax.grad(psi, 0)(x, y) / h(x, y)                    # noqa: E731
    # curl (d/dy of the x equation minus d/dx of the y equation) of the terms
    # l v - (r/h) u  and  -l u - (r/h) v  moved to the left: -(l v) + (r/h) u, ...
    fx = lambda x, y: -lc * v(x, y) + r(x, y) / h(x, y) * u(x, y)        # noqa: E731
    fy = lambda x, y: lc * u(x, y) + r(x, y) / h(x, y) * v(x, y)         # noqa: E731
    curl = lambda x, y: jax.grad(fx, 1)(x, y) - jax.grad(fy, 0)(x, y)    # noqa: E731
    px = lambda x, y: jax.grad(psi, 0)(x, y)                              # noqa: E731
    py = lambda x, y: jax.grad(psi, 1)(x, y)                              # noqa: E731

    def book(x, y, friction):
        cor = (jax.grad(lambda a, b: lc / h(a, b) * px(a, b), 1)(x, y)
               - jax.grad(lambda a, b: lc / h(a, b) * py(a, b), 0)(x, y))
        fr = (jax.grad(lambda a, b: friction(a, b) * px(a, b), 0)(x, y)
              + jax.grad(lambda a, b: friction(a, b) * py(a, b), 1)(x, y))
        return cor + fr

    for x, y in ((0.3, 0.4), (1.1, -0.6), (-0.7, 1.9)):
        lhs = float(curl(x, y))
        right = float(book(x, y, lambda a, b: r(a, b) / h(a, b) ** 2))
        printed = float(book(x, y, lambda a, b: r(a, b) / h(a, b)))
        assert lhs == pytest.approx(right, rel=1e-12, abs=1e-12)
        assert abs(lhs - printed) > 1e-2 * abs(lhs)


# ------------------------------------------------------------ bathymetry, location

def test_bathymetry_bilinear_and_checks():
    x, y = np.linspace(0, 4, 5), np.linspace(-1, 2, 4)
    X, Y = np.meshgrid(x, y)
    f = lambda a, b: 3 + 0.5 * a + 0.25 * b + 0.125 * a * b              # noqa: E731
    B = Bathymetry.from_grid(x, y, f(X, Y))
    p = np.array([[0.3, -0.2], [3.9, 1.7], [2.0, 0.5]])
    np.testing.assert_allclose(np.asarray(B(p)), f(p[:, 0], p[:, 1]), rtol=1e-14)
    # clamped outside the raster: the value on its edge
    assert float(B(jnp.array([[-5.0, 0.0]]))[0]) == pytest.approx(f(0.0, 0.0))
    bad = f(X, Y)
    bad[2, 3] = -1.0
    with pytest.raises(BathymetryError, match=r"\(i=3, j=2\)"):
        Bathymetry.from_grid(x, y, bad)
    Raster.from_grid(x, y, bad)                       # a plain raster may be negative
    with pytest.raises(BathymetryError, match="square"):
        Bathymetry.from_grid(x, np.array([0.0, 1.0, 3.0, 4.0]), f(X, Y))
    with pytest.raises(gj.GridError):
        Bathymetry.from_grid(x, y, f(X, Y)[:, :3])


def test_synthetic_bathymetry_of_a_square():
    sq = np.array([[0, 0], [10, 0], [10, 10], [0, 10], [0, 0]], float)
    pts = np.array([[5, 5], [1, 5], [11, 5], [5, -0.5]], float)
    np.testing.assert_array_equal(inside_contour(sq, pts), [True, True, False, False])
    np.testing.assert_allclose(shore_distance(sq, pts), [5, 1, 1, 0.5])
    B = synthetic_bathymetry(sq, n=65, h_shore=1.0, h_max=11.0, width=0.1, tilt=0.0)
    d = 0.1 * np.hypot(10, 10)
    assert float(B(jnp.array([[5.0, 5.0]]))[0]) == pytest.approx(1 + 10 * np.tanh(5 / d),
                                                                 rel=1e-6)
    assert float(B(jnp.array([[0.0, 3.0]]))[0]) == pytest.approx(1.0, abs=1e-12)
    tilted = synthetic_bathymetry(sq, n=65, tilt=0.5)
    assert float(tilted(jnp.array([[8.0, 5.0]]))[0]) > float(tilted(jnp.array([[2.0, 5.0]]))[0])
    with pytest.raises(BathymetryError, match="tilt"):
        synthetic_bathymetry(sq, tilt=1.0)


def test_locate_and_evaluate_reproduce_linear_fields():
    """Bilinear isoparametric cells represent linear fields exactly: evaluation and
    gradients at located points are exact on a distorted (convex) grid."""
    g = np.stack(np.meshgrid(np.linspace(0, 1, 9), np.linspace(0, 1, 7), indexing="ij"), -1)
    g[1:-1, 1:-1] += 0.03 * np.sin(7 * g[1:-1, 1:-1, ::-1])
    mesh = gj.QuadMesh.structured(g)
    f = 2.0 - 3.0 * mesh.points[:, 0] + 0.5 * mesh.points[:, 1]
    q = np.random.default_rng(0).uniform(0.01, 0.99, (200, 2))
    loc = locate(mesh, q)
    assert loc.outside.max() == 0
    np.testing.assert_allclose(evaluate(mesh, f, where=loc), 2 - 3 * q[:, 0] + 0.5 * q[:, 1],
                               rtol=1e-12)
    np.testing.assert_allclose(gradient_at(mesh, f, where=loc),
                               np.broadcast_to([-3.0, 0.5], (200, 2)), rtol=1e-10)
    # a point outside is clamped to the nearest cell and says so
    out = locate(mesh, np.array([[1.2, 0.5]]))
    assert out.outside[0] > 0.5
    with pytest.raises(gj.GridError, match="point 1"):
        locate(mesh, np.array([[0.5, 0.5], [np.nan, 0.0]]))
    R = resample(mesh, f, n=33)
    assert float(R(jnp.array([[0.3, 0.6]]))[0]) == pytest.approx(2 - 0.9 + 0.3, rel=1e-12)


# ------------------------------------------------------------------- the model

W_CH, L_CH = 2000.0, 20000.0


def _channel_depth(y):
    return 1.0 + 9.0 * np.sin(np.pi * np.clip(y, 0, W_CH) / W_CH)


@pytest.fixture(scope="module")
def channel_depth():
    xr = -100 + 20.0 * np.arange(int((L_CH + 200) / 20) + 1)
    yr = -100 + 20.0 * np.arange(int((W_CH + 200) / 20) + 1)
    return Bathymetry.from_grid(xr, yr, np.broadcast_to(_channel_depth(yr)[:, None],
                                                        (yr.size, xr.size)))


def _channel(ni, nj):
    g = np.stack(np.meshgrid(np.linspace(0, L_CH, ni), np.linspace(0, W_CH, nj),
                             indexing="ij"), -1)
    return gj.QuadMesh.structured(g)


def _channel_exact(y, wind=10.0):
    """Steady u(y) away from the ends: C_f |u| u = tau + C h, int h u dy = 0."""
    tau = L.C_W * wind * abs(wind)
    ys = np.linspace(0, W_CH, 4001)
    hs = _channel_depth(ys)

    def u_of(C, h):
        s = tau + C * h
        return np.sign(s) * np.sqrt(np.abs(s) / L.C_F)

    C = brentq(lambda C: np.trapezoid(hs * u_of(C, hs), ys), -tau, 0.0, xtol=1e-16)
    return u_of(C, _channel_depth(y))


def _mid_profile(res, ni):
    mid = np.abs(res.centres[:, 0] - L_CH / 2) < L_CH / (ni - 1)
    return res.centres[mid, 1], res.velocity[mid]


def test_channel_flow_matches_the_exact_profile(channel_depth):
    """Uniform west wind along a 10:1 channel, no Coriolis: in the middle section
    the upstream-FEM steady state converges to the exact 1D profile -- downwind
    in the shallows, upwind in the deep.  Measured (rms / max error of u over the
    section, relative): 17 nodes across 15.1 % / 26 %, 33: 6.1 % / 11.7 %,
    65: 1.6 % / 4.1 %; the largest errors sit in the shore cells, where the
    cell-mean coefficients of (11.7) see h = 1 and h = 3.4 at once, and at the
    flow reversal, where u ~ sqrt|tau + C h| has an infinite slope."""
    errs = {}
    for nj in (17, 33):
        res = L.circulation(_channel(41, nj), channel_depth, wind=(10.0, 0.0),
                            latitude=0.0, dt=6 * 3600.0)
        assert res.converged and res.steps < 150
        y, vel = _mid_profile(res, 41)
        ue = _channel_exact(y)
        assert np.abs(vel[:, 1]).max() < 1e-9 * np.abs(ue).max()       # 1D flow
        e = vel[:, 0] - ue
        errs[nj] = (np.sqrt(np.mean(e ** 2) / np.mean(ue ** 2)),
                    np.abs(e).max() / np.abs(ue).max())
        # downwind at the shallow shores, upwind in the deep middle
        assert vel[np.argmin(np.abs(y - W_CH / 2)), 0] < 0 < vel[np.argmin(y), 0]
        assert res.psi[res.mesh.fixed].tolist() == [0.0] * int(res.mesh.fixed.sum())
    assert errs[17][0] < 0.16 and errs[17][1] < 0.27
    assert errs[33][0] < 0.065 and errs[33][1] < 0.12
    assert errs[33][0] < 0.45 * errs[17][0]                          # converges


def test_uniform_depth_and_wind_is_at_rest(channel_depth):
    """curl(tau/h) = 0 and no depth gradient: the weak wind load vanishes at every
    interior node (Gauss quadrature is exact for it) and Psi stays 0."""
    mesh = _channel(21, 9)
    flat = Bathymetry(-100.0, -100.0, 50.0, np.full((60, 500), 7.0))
    b = L.wind_load(mesh, flat, (8.0, -3.0))
    scale = L.C_W * 73.0 / 7.0 * np.sqrt(np.ptp(mesh.points, 0).prod())
    assert np.abs(b[~mesh.fixed]).max() < 1e-13 * scale
    res = L.circulation(mesh, flat, wind=(8.0, -3.0), max_steps=3)
    assert np.abs(res.psi).max() < 1e-10


def test_steady_state_does_not_depend_on_dt(channel_depth):
    mesh = _channel(21, 9)
    a = L.circulation(mesh, channel_depth, wind=(6.0, 2.0), latitude=50.0, dt=3600.0,
                      tol=1e-10)
    b = L.circulation(mesh, channel_depth, wind=(6.0, 2.0), latitude=50.0, dt=4 * 3600.0,
                      tol=1e-10)
    assert a.converged and b.converged and b.steps < a.steps
    np.testing.assert_allclose(a.psi, b.psi, atol=1e-7 * np.abs(a.psi).max())
    # the energy history starts at rest and settles
    assert a.energy[0] == 0 and a.energy[-1] == pytest.approx(a.energy[-2], rel=1e-8)


SQUARE = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]


def test_bad_input_names_the_problem(channel_depth):
    mesh = _channel(11, 5)
    with pytest.raises(L.LakeError, match="dt"):
        L.circulation(mesh, channel_depth, dt=-1.0)
    with pytest.raises(L.LakeError, match="wind"):
        L.circulation(mesh, channel_depth, wind=(1.0, 2.0, 3.0))
    with pytest.raises(L.LakeError, match="latitude"):
        L.circulation(mesh, channel_depth, latitude=120.0)
    with pytest.raises(L.LakeError, match="node 0"):
        L.circulation(mesh, lambda x, y: x - 5.0)
    with pytest.raises(L.LakeError, match="max_steps"):
        L.circulation(mesh, channel_depth, max_steps=0)
    with pytest.raises(L.LakeError, match="wind must be"):      # was a raw ValueError
        L.circulation(mesh, channel_depth, wind="west")
    assert issubclass(L.LakeError, gj.GridError)
    for call, says in ((lambda: L.scaled_contour([[0.0, 1.0]]), "k >= 3 points"),
                       (lambda: L.scaled_contour([[0, 0], [1, 0], [0, 1]], size="1"),
                        "size .* must be a real number"),
                       (lambda: L.scaled_contour([[1, 1]] * 4), "no extent"),
                       (lambda: L.lake_grid(SQUARE, (9, 9), layers=-1), "layers must be >= 1"),
                       (lambda: L.lake_grid(SQUARE, (9, 9), adapt="yes"), "adapt must be True"),
                       (lambda: L.lake_grid(SQUARE, (9, 9), d0=0), "d0 must be > 0")):
        with pytest.raises(gj.GridError, match=says):
            call()
    from gridjax.apps.bathymetry import Bathymetry
    with pytest.raises(gj.GridError, match="real numbers"):
        Bathymetry(0.0, 0.0, 1.0, "deep")
    with pytest.raises(gj.GridError, match="step must be a real number"):
        Bathymetry(0.0, 0.0, "1 m", np.ones((3, 3)))


# ------------------------------------------------------------ a real lake

def test_real_lake_adapt_to_circulation_small():
    """The whole loop on a real outline at a small size (Jyvasjarvi, 13 x 13,
    10 m/s west wind at 62 deg N): unfolded grids, a steady circulation with
    Psi = 0 on the shore, mass conserved to discretisation error (measured net
    outflow 0.4 % of the transport scale), and the adapted grid orthogonal at
    the shore (median angle off orthogonal measured 30.0 -> 4.6 deg; 8.2 with
    the 3 rounds and no polishing of the recipe before).  The accuracy claim
    against a finer reference is the slow test below."""
    contour, depth = L.water_body("Jyvasjarvi", size=20e3)
    opts = dict(wind=(10.0, 0.0), latitude=62.0, dt=6 * 3600.0)
    uniform, first, adapted = L.adapt_to_circulation(contour, (13, 13), depth, **opts)
    assert gj.is_unfolded(uniform) and gj.is_unfolded(adapted) and first.converged
    assert np.all(first.psi[uniform.fixed] == 0.0)                        # (13.10)
    assert first.energy[-1] == pytest.approx(first.energy[-2], rel=1e-5)
    net, scale = L.boundary_flux(first)
    assert abs(net) / scale < 0.01
    assert np.median(L.shore_angles(adapted)) < 6.0 < 25.0 < np.median(L.shore_angles(uniform))


@pytest.mark.slow
def test_real_lake_adapted_grid_against_a_fine_reference():
    """Jyvasjarvi (a Finnish lake), 17 x 17 nodes, 10 m/s west wind at 62 deg N,
    against a 49 x 49 uniform-parameter reference.  Measured: relative L2 error of
    Psi 0.300 (uniform-parameter grid) -> 0.272 (adapted, orthogonalised), of the
    velocity 0.523 -> 0.519; max error of Psi 0.405 -> 0.402, but of the velocity
    0.879 -> 1.072 (worse); median angle off orthogonal at the shore 31.2 -> 1.4
    deg; net shore outflow of the recovered velocities 5.4 % of the transport
    scale at 17^2, 1.8 % at 49^2.  The recipe before (3 rounds of 9.4, no
    polishing after the 9.5 round) was more accurate at 6.5 deg off orthogonal:
    Psi 0.260, velocity 0.469 (L2) -- on this lake orthogonality costs accuracy
    rather than adding to it.  (On other lakes the adapted grid is not always
    the more accurate: see the README.)"""
    contour, depth = L.water_body("Jyvasjarvi", size=20e3)
    opts = dict(wind=(10.0, 0.0), latitude=62.0, dt=6 * 3600.0)
    uniform, first, adapted = L.adapt_to_circulation(contour, (17, 17), depth, **opts)
    final = L.circulation(adapted, depth, **opts)
    ref = L.circulation(L.lake_grid(contour, (49, 49)), depth, **opts)
    for mesh, res in ((uniform, first), (adapted, final), (ref.mesh, ref)):
        assert gj.is_unfolded(mesh) and res.converged
        assert np.all(res.psi[mesh.fixed] == 0.0)                     # (13.10)
        assert res.energy[-1] == pytest.approx(res.energy[-2], rel=1e-5)   # steady
    # mass conservation of the recovered velocities, to discretisation error
    flux = [abs(net) / scale for net, scale in map(L.boundary_flux, (first, ref))]
    assert flux[0] < 0.06 and flux[1] < 0.5 * flux[0]
    eu, ea = L.compare(first, ref, depth), L.compare(final, ref, depth)
    assert ea["psi_l2"] < 0.95 * eu["psi_l2"]
    assert ea["velocity_l2"] < eu["velocity_l2"]
    assert ea["psi_max"] < eu["psi_max"]
    au, aa = L.shore_angles(uniform), L.shore_angles(adapted)
    assert np.median(aa) < 2.0 < 25.0 < np.median(au)


@pytest.mark.slow
@pytest.mark.parametrize("name", gj.domains.water_bodies())
def test_every_water_body_reaches_a_steady_state(name):
    """Every shipped outline, 25 x 25: unfolded grids, a steady circulation on
    both, and the adapted grid orthogonal at the shore within 2 deg (median over
    the shore nodes but the block corners' neighbours).  Measured: 0.06 deg
    (BahiadeBanderas) to 1.86 deg (grijalva_channel), from 8-37 deg on the
    uniform-parameter grids; the 90th percentile is 4.5-31 deg: where the shore
    turns sharply at the grid's spacing the 9.4 targets cannot all be met.
    Before the 20 polishing rounds after the 9.5 round grijalva_channel ended at
    13.5 deg, and BahiadeBanderas failed (a self-crossing resampled boundary,
    before from_contour's corner choice); presa_valledebravo failed with a
    non-convex cell at a domain corner that turned right at the grid's scale."""
    contour, depth = L.water_body(name, size=20e3)
    opts = dict(wind=(10.0, 0.0), latitude=46.0, dt=6 * 3600.0)
    uniform, first, adapted = L.adapt_to_circulation(contour, (25, 25), depth, **opts)
    final = L.circulation(adapted, depth, **opts)
    assert gj.is_unfolded(uniform) and gj.is_unfolded(adapted)
    assert first.converged and final.converged
    au, aa = np.median(L.shore_angles(uniform)), np.median(L.shore_angles(adapted))
    assert aa < 2.0 and aa < au


@pytest.mark.slow
def test_lake_example_quick(tmp_path):
    """examples/lake_circulation.py --quick: the picture and the summary."""
    import json
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))
    try:
        import lake_circulation
    finally:
        sys.path.pop(0)
    rows = lake_circulation.main(["--quick", "--out", str(tmp_path)])
    assert (tmp_path / "genevelake.png").stat().st_size > 10_000
    saved = json.loads((tmp_path / "summary.json").read_text())
    assert saved == json.loads(json.dumps(rows))
    s = saved[0]
    assert s["unfolded"] and s["adapted"]["converged"] and s["uniform"]["converged"]
    assert s["adapted"]["shore_angle_deg"]["median"] < s["uniform"]["shore_angle_deg"]["median"]
