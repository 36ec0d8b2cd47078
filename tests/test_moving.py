"""Moving grids (chapter 14): the interior follows a moving boundary by the
barrier method, warm-started from the previous step (gridjax.moving)."""
from __future__ import annotations

import numpy as np
import pytest

import gridjax as gj
from gridjax.moving import harmonic_extension, move_boundary, track_boundary


def _tank(ni=21, nj=9, depth=0.4):
    g = np.stack(np.meshgrid(np.linspace(0, 1, ni), np.linspace(0, depth, nj),
                             indexing="ij"), -1)
    return gj.QuadMesh.structured(g)


def _surface(mesh, t, depth=0.4, a_max=0.3, k=2):
    """Fixed nodes at time t in [0, 1]: the top is y = depth + a(t) sin(k pi x)
    cos(6 pi t), amplitude a(t) = a_max t growing to 3/4 of the depth; the other
    sides stay."""
    p = mesh.points.copy()
    top = np.isclose(p[:, 1], depth) & mesh.fixed
    x = p[top, 0]
    p[top, 1] = depth + a_max * t * np.sin(k * np.pi * x) * np.cos(6 * np.pi * t)
    return p[mesh.fixed]


def test_harmonic_extension_is_exact_for_a_translation_and_linear_maps():
    mesh = _tank()
    d = np.tile([0.3, -0.1], (mesh.n_nodes, 1))
    np.testing.assert_allclose(harmonic_extension(mesh, d), d, atol=1e-14)
    # a linear field is graph-harmonic on a uniform structured grid
    lin = mesh.points @ np.array([[0.2, 0.1], [-0.3, 0.05]])
    np.testing.assert_allclose(harmonic_extension(mesh, lin), lin, atol=1e-13)
    bad = d.copy()
    bad[0, 1] = np.nan
    for disp, says in ((d[:5], r"must be \(\d+, 2\)"), (d.astype(str), "real numbers"),
                       (d + 1j, "complex"), (bad, "fixed node 0 is not finite")):
        with pytest.raises(gj.GridError, match=says):
            harmonic_extension(mesh, disp)
    with pytest.raises(gj.GridError, match="needs a gridjax Mesh"):
        harmonic_extension(mesh.points, d)


def test_hundred_steps_of_a_growing_free_surface_never_fold():
    """100 steps of a sloshing-like surface growing to 3/4 of the depth: every grid
    is unfolded, the boundary sits exactly where it was put, and the work per
    step stays small (the warm start is nearly the answer).  Measured: 3-7 Newton
    iterations a step (mostly 4-5), never a sub-step."""
    mesh = _tank()
    ts = np.linspace(0.01, 1.0, 100)
    before = mesh.points.copy()
    steps = track_boundary(mesh, (_surface(mesh, t) for t in ts), tol=1e-8)
    assert len(steps) == 100
    for t, s in zip(ts, steps):
        assert gj.is_unfolded(s.mesh) and s.converged
        np.testing.assert_array_equal(s.mesh.points[mesh.fixed], _surface(mesh, t))
    it = np.array([s.iterations for s in steps])
    sub = np.array([s.substeps for s in steps])
    assert it.max() <= 10 and sub.max() <= 2
    np.testing.assert_array_equal(mesh.points, before)            # input untouched
    # the last grid is the harmonic grid of the last boundary (not just any grid)
    ref = gj.optimize(steps[-1].mesh, solver="newton", tol=1e-10)
    np.testing.assert_allclose(steps[-1].mesh.points, ref.mesh.points, atol=1e-6)


def test_a_jump_the_extension_cannot_take_is_split_into_substeps():
    """A boundary jump so large that the extended start folds: the motion is
    halved until it does not, and the grid still ends unfolded on target
    (measured: 9 sub-steps, 81 Newton iterations on the 21 x 9 tank; 7 and 57 on
    11 x 6).  The tank of the hundred-step test: the same compiled programs."""
    mesh = _tank()
    p = mesh.points.copy()
    top = np.isclose(p[:, 1], 0.4) & mesh.fixed
    # the middle of the surface dives to 0.05 above the bottom in one step
    p[top, 1] = 0.4 - 0.35 * np.exp(-((p[top, 0] - 0.5) / 0.12) ** 2)
    r = move_boundary(mesh, p)
    assert gj.is_unfolded(r.mesh) and r.substeps >= 2
    np.testing.assert_array_equal(r.mesh.points[mesh.fixed], p[mesh.fixed])


def test_move_boundary_bad_input():
    mesh = _tank(5, 4)
    with pytest.raises(gj.errors.ShapeError, match="fixed nodes"):
        move_boundary(mesh, np.zeros((3, 2)))
    b = mesh.points[mesh.fixed].copy()
    b[2, 0] = np.nan
    node = int(np.flatnonzero(mesh.fixed)[2])
    with pytest.raises(gj.GridError, match=f"boundary node {node}"):
        move_boundary(mesh, b)
    p = mesh.points.copy()
    p[[6, 7]] = p[[7, 6]]
    with pytest.raises(gj.errors.FoldedMeshError, match="untangle"):
        move_boundary(gj.QuadMesh(p, mesh.cells), mesh.points[mesh.fixed])
