"""Mixed quad/triangle meshes (gj.MixedMesh): validation, the simplex split,
solvers, quality; the Fig. 4.2 barrier surface; the gallery script."""
import os
import subprocess
import sys

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import gridjax as gj  # noqa: E402
from gridjax import assemble as asm  # noqa: E402
from gridjax.errors import CellIndexError, EmptyMeshError, ShapeError  # noqa: E402
from gridjax.functionals.metric import control_metric  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SQ3 = np.sqrt(3.0)


def square_mixed(n=7, amp=0.0, seed=0):
    """Unit square, n x n nodes: the left half quads, the right half triangles
    (each square cut along its diagonal), interior nodes perturbed by amp*h."""
    s = np.linspace(0, 1, n)
    X, Y = np.meshgrid(s, s, indexing="ij")
    pts = np.stack([X.ravel(order="F"), Y.ravel(order="F")], 1)
    i, j = np.meshgrid(np.arange(n - 1), np.arange(n - 1), indexing="ij")
    i, j = i.ravel(), j.ravel()
    a, b, c, d = i + j * n, i + 1 + j * n, i + 1 + (j + 1) * n, i + (j + 1) * n
    left = i < (n - 1) // 2
    quads = np.stack([a, b, c, d], 1)[left]
    tris = np.concatenate([np.stack([a, b, c], 1)[~left], np.stack([a, c, d], 1)[~left]])
    mesh = gj.MixedMesh.from_blocks(pts, quads, tris)
    if amp:
        rng = np.random.default_rng(seed)
        x = mesh.points.copy()
        x[mesh.movable] += amp / (n - 1) * rng.uniform(-1, 1, (int(mesh.movable.sum()), 2))
        mesh = mesh.with_points(x)
    return mesh


# -- the mesh type ------------------------------------------------------------
def test_blocks_boundary_and_immutability():
    m = square_mixed(7)
    assert (m.n_nodes, m.n_cells, m.n_quads) == (49, 54, 18)
    assert m.quads.shape == (18, 4) and m.triangles.shape == (36, 3)
    assert (m.cells[18:, 3] == -1).all() and (m.cells[:18] >= 0).all()
    assert m.is_quad.sum() == 18
    # boundary = edges of one cell: the 24 nodes on the square's sides
    x = m.points
    on_side = (x[:, 0] == 0) | (x[:, 0] == 1) | (x[:, 1] == 0) | (x[:, 1] == 1)
    assert np.array_equal(m.fixed, on_side) and m.fixed.sum() == 24
    assert np.array_equal(m.boundary_nodes(), np.flatnonzero(on_side))
    assert not m.points.flags.writeable and not m.cells.flags.writeable
    # the constructor copies: changing the input does not change the mesh
    pts = np.array(m.points)
    cells = np.array(m.cells)
    m2 = gj.MixedMesh(pts, cells)
    pts[0] = 9.0
    cells[0, 0] = 3
    assert m2.points[0, 0] == 0.0 and m2.cells[0, 0] == 0
    assert "quads=18, triangles=36" in repr(m)
    # signed areas (shoelace): h^2 for quads, h^2/2 for triangles
    area = m._signed_measure(m.points, m.cells)
    assert np.allclose(area[:18], 1 / 36, rtol=0, atol=1e-15)
    assert np.allclose(area[18:], 1 / 72, rtol=0, atol=1e-15)


def test_clockwise_mesh_is_reversed_with_a_warning():
    m = square_mixed(5)
    cw = np.where(m.is_quad[:, None], m.cells[:, ::-1], m.cells[:, [0, 2, 1, 3]])
    with pytest.warns(UserWarning, match="MixedMesh: cells are ordered clockwise"):
        back = gj.MixedMesh(m.points, cw)
    assert (back._signed_measure(back.points, back.cells) > 0).all()
    assert (back.cells[m.n_quads:, 3] == -1).all()
    assert np.array_equal(back.fixed, m.fixed)


def test_bad_mixed_cells_name_the_cell():
    m = square_mixed(5)
    pts = m.points
    c = np.array(m.cells)
    c[3, 1] = 99
    with pytest.raises(CellIndexError, match="cell 3 references node 99"):
        gj.MixedMesh(pts, c)
    c = np.array(m.cells)
    c[2, 1] = -1                       # -1 only in a triangle's last column
    with pytest.raises(CellIndexError, match="cell 2 references node -1"):
        gj.MixedMesh(pts, c)
    c = np.array(m.cells)
    c[10, 2] = c[10, 0]
    with pytest.raises(CellIndexError, match="cell 10 repeats a node"):
        gj.MixedMesh(pts, c)
    c = np.concatenate([m.cells[-1:], m.cells[:-1]])   # a triangle before the quads
    with pytest.raises(ShapeError, match="cell 1 is a quad after triangle cell 0"):
        gj.MixedMesh(pts, c)
    with pytest.raises(ShapeError, match=r"shape \(m, 4\)"):
        gj.MixedMesh(pts, m.triangles)
    with pytest.raises(ShapeError, match="triangles must have shape"):
        gj.MixedMesh.from_blocks(pts, m.quads, m.quads)
    with pytest.raises(EmptyMeshError):
        gj.MixedMesh(pts, np.zeros((0, 4), int))
    with pytest.raises(ShapeError, match="fixed must have shape"):
        m.with_fixed(np.ones(3, bool))
    bad = np.array(pts)
    bad[7] = np.nan
    with pytest.raises(gj.errors.NonFiniteError, match="node 7"):
        m.with_points(bad)


def test_topology_and_orientation_checks_of_the_other_meshes():
    """As for QuadMesh/TriMesh: an edge of three cells (a duplicated quad, a
    triangle laid over a quad) is a TopologyError naming the edge and the cells;
    one cell numbered against its neighbour (a quad or a triangle) is an
    OrientationError naming it; the same when the mesh comes from a file."""
    from gridjax.errors import OrientationError, TopologyError
    m = square_mixed(5)
    P, Q, T = m.points, m.quads, m.triangles
    with pytest.raises(TopologyError, match=r"edge .* is used by 3 cells \(.*\b8\b"):
        gj.MixedMesh.from_blocks(P, np.r_[Q, Q[1:2]], T)    # quad 1 again, as cell 8
    with pytest.raises(TopologyError, match="is used by 3 cells"):
        gj.MixedMesh.from_blocks(P, Q, np.r_[T, Q[1:2, :3]])
    Qr = Q.copy()
    Qr[3] = Qr[3][::-1]
    with pytest.raises(OrientationError, match="cell 3 is numbered against"):
        gj.MixedMesh.from_blocks(P, Qr, T)
    Tr = T.copy()
    Tr[2] = Tr[2][::-1]
    with pytest.raises(OrientationError, match=f"cell {len(Q) + 2} is numbered against"):
        gj.MixedMesh.from_blocks(P, Q, Tr)
    meshio = pytest.importorskip("meshio")
    import tempfile
    with tempfile.TemporaryDirectory() as d:
        path = os.path.join(d, "bad.vtu")
        meshio.write(path, meshio.Mesh(np.c_[P, np.zeros(len(P))],
                                       [("quad", Qr), ("triangle", T)]))
        with pytest.raises(OrientationError):
            gj.io.read(path)


def test_simplices_and_corner_jacobians():
    m = square_mixed(5)                               # 8 quads, 16 triangles, h = 1/4
    s = gj.simplices(m)
    assert len(s) == 4 * 8 + 16
    assert np.array_equal(s.cell, np.r_[np.repeat(np.arange(8), 4), np.arange(8, 24)])
    assert (s.weight[:32] == 0.25).all() and (s.weight[32:] == 1.0).all()
    assert np.array_equal(s.reference[0], np.eye(2))
    assert np.allclose(s.reference[-1], [[1, 0.5], [0, SQ3 / 2]])
    J = gj.corner_jacobians(m)
    assert J.shape == (24, 4)
    assert np.allclose(J[:8], 1 / 16) and np.allclose(J[8:, 0], 1 / 16)
    assert np.isinf(J[8:, 1:]).all()
    assert gj.min_jacobian(m) == pytest.approx(1 / 16, rel=1e-14)
    # fold one triangle: move interior node 13 (the right half) across an edge
    x = np.array(m.points)
    x[13] = (0.95, 0.3)
    f = m.with_points(x)
    assert not gj.is_unfolded(f)
    bad = gj.folded_cells(f)
    assert bad.size and (bad >= 8).all()              # triangles only
    assert gj.count_folded(f) >= 1
    sd = gj.io.standard_cell_data(f)
    assert np.array_equal(np.flatnonzero(sd["folded"]), bad)


def test_energy_of_the_uniform_mixed_grid():
    # every simplex active: I^h = 2 per quad (4 corners x 1/4 x 2) and
    # 4/sqrt(3) per right isosceles triangle (sum l^2 / (2 sqrt(3) area))
    m = square_mixed(7)
    free = m.with_fixed(np.zeros(m.n_nodes, bool))
    E, R, B = asm.assemble(free, gj.functionals.harmonic())
    assert E == pytest.approx(2 * 18 + 4 / SQ3 * 36, rel=1e-13)
    assert R.shape == (49, 2) and B.shape == (49, 2, 2)


def test_nodal_gradients_are_exact_for_linear_f():
    m = square_mixed(7, amp=0.3)
    prob, spec = asm.build(m, gj.functionals.adaptive(lambda x: x[:, 0], c_a=1.0))
    assert prob.deriv_owners.shape == (4 * 18 + 36, 3) and prob.metric_nodes.shape[1] == 3
    # a quad corner's metric row repeats its corner; its derivative row is padded
    assert (np.asarray(prob.deriv_owners)[:72, 1:] == m.n_nodes).all()
    x = jnp.asarray(m.points)
    f = (2.0 * x[:, 0] - 3.0 * x[:, 1])[:, None]
    g = np.asarray(control_metric(x, f, jnp.array([0.5]), prob.deriv_nodes,
                                  prob.deriv_owners, m.n_nodes, scale=False))
    want = np.eye(2) + 0.25 * np.outer([2.0, -3.0], [2.0, -3.0])
    assert np.abs(g - want).max() < 1e-12


# -- solvers and quality ------------------------------------------------------
def test_optimize_mixed_square():
    start = square_mixed(7, amp=0.35, seed=1)
    assert gj.is_unfolded(start)
    res = gj.optimize(start, tol=1e-9)
    assert res.converged and gj.is_unfolded(res.mesh)
    e = np.asarray(res.history["energy"])
    assert e[-1] < e[0] - 1.0
    assert (np.diff(e) <= 1e-12 * e[0]).all()               # never rises
    assert np.array_equal(res.mesh.points[start.fixed], start.points[start.fixed])
    assert isinstance(res.mesh, gj.MixedMesh) and np.array_equal(res.mesh.cells, start.cells)
    # Newton-Krylov reaches the same grid
    nk = gj.optimize(start, solver="newton", tol=1e-10)
    assert nk.converged and np.abs(nk.mesh.points - res.mesh.points).max() < 1e-7
    _, R, _ = asm.assemble(nk.mesh, gj.functionals.harmonic())
    assert np.abs(R).max() < 1e-8
    # the input was not touched
    assert np.array_equal(start.points, square_mixed(7, amp=0.35, seed=1).points)


def test_untangle_and_adapt_mixed():
    m = square_mixed(7, amp=0.2, seed=2)
    x = np.array(m.points)
    x[10] = x[12] + (0.02, 0.01)                       # node 10 thrown past node 11
    folded = m.with_points(x)
    assert gj.count_folded(folded) > 0
    res = gj.untangle(folded)
    assert gj.is_unfolded(res.mesh)
    ad = gj.optimize(res.mesh, gj.functionals.adaptive(
        lambda p: jnp.tanh(10 * (p[:, 0] - 0.5)), c_a=0.5), tol=1e-7)
    assert ad.converged and gj.is_unfolded(ad.mesh)


def test_quality_report_of_a_mixed_mesh():
    m = square_mixed(5)
    rep = gj.quality.report(m)
    assert rep["cell_type"] == "mixed" and rep["cells"] == 24 and rep["folded_cells"] == 0
    ms = rep["measures"]
    assert "orthogonality" not in ms
    assert ms["min_angle"]["min"] == pytest.approx(45.0) and ms["min_angle"]["max"] == pytest.approx(90.0)
    assert ms["shape"]["min"] == pytest.approx(SQ3 / 2, rel=1e-14)   # 1/e^t, e^t = 2/sqrt 3
    assert ms["shape"]["max"] == pytest.approx(1.0, rel=1e-14)
    # a quad (area h^2) next to a triangle (h^2/2): size ratio 2
    assert ms["size_ratio"]["max"] == pytest.approx(2.0, rel=1e-14)
    a = gj.quality.angles(m)
    assert a.shape == (24, 4) and np.isnan(a[8:, 3]).all()
    assert np.allclose(a[:8], 90.0)
    assert "24 mixed cells" in gj.quality.format_report(rep)


# -- pictures -----------------------------------------------------------------
def test_plot_mixed_mesh_marks_folded_cells(tmp_path):
    m = square_mixed(5)
    x = np.array(m.points)
    x[13] = (0.95, 0.3)
    f = m.with_points(x)
    ax = gj.plot.plot_mesh(f)
    folded = [c for c in ax.collections if c.get_gid() == gj.plot.FOLDED_GID][0]
    assert len(folded.get_paths()) == gj.folded_cells(f).size > 0
    edges = [c for c in ax.collections if c.get_gid() == gj.plot.EDGES_GID][0]
    # 40 grid edges + 8 diagonals of the triangle half
    assert len(edges.get_segments()) == 48
    ax = gj.plot.plot_quality(m, "shape")
    pc = [c for c in ax.collections if c.get_gid() == gj.plot.QUALITY_GID][0]
    assert np.allclose(pc.get_array(), gj.quality.shape(m))
    fig = gj.plot.plot_quality_histogram(m, path=tmp_path / "h.png")
    assert (tmp_path / "h.png").stat().st_size > 5000 and len(fig.axes) >= 7


def test_barrier_surface_is_the_library_energy(tmp_path):
    fig, (ax, ax3) = gj.plot.barrier_surface(n=21, path=tmp_path / "b.png")
    assert (tmp_path / "b.png").read_bytes()[:4] == b"\x89PNG"
    qm = [c for c in ax.collections if c.get_gid() == gj.plot.BARRIER_GID][0]
    Z = qm.get_array().reshape(21, 21)
    xs = ys = np.linspace(-0.06, 1.06, 21)
    mesh = gj.plot.fig42_mesh()
    prob, spec = asm.build(mesh, gj.functionals.harmonic())
    n_in = 0
    for jy in range(0, 21, 2):
        for ix in range(0, 21, 2):
            x = np.array(mesh.points)
            x[4] = (xs[ix], ys[jy])
            e = float(asm.energy(jnp.asarray(x), prob, spec))
            inside = 0 < xs[ix] < 1 and 0 < ys[jy] < 1        # D: the unit square
            assert gj.is_unfolded(mesh.with_points(x), active_only=True) == inside
            if inside:
                n_in += 1
                assert not Z.mask[jy, ix] and Z[jy, ix] == pytest.approx(e, rel=1e-14)
            else:
                assert e == np.inf and Z.mask[jy, ix]
    assert n_in == 81
    assert Z.min() == pytest.approx(float(asm.energy(jnp.asarray(mesh.points), prob, spec)))
    v = gj.plot.barrier_values(mesh, 4, [0.5, 1e-9, 1.2], [0.5])
    assert v[0, 0] == Z.min() and 1e6 < v[0, 1] < np.inf and v[0, 2] == np.inf
    with pytest.raises(ShapeError, match="node 99"):
        gj.plot.barrier_values(mesh, 99, [0.5], [0.5])
    with pytest.raises(ShapeError, match="pass node="):
        gj.plot.barrier_surface(square_mixed(5))


def _png_ok(path):
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    w, h = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    return len(data), w, h


@pytest.mark.slow   # the example script end to end; its pieces (optimize/untangle/adapt of mixed meshes, plots) are tested by default
def test_gallery_script_quick(tmp_path):
    out = tmp_path / "gallery"
    env = dict(os.environ, MPLBACKEND="Agg")
    r = subprocess.run([sys.executable, os.path.join(ROOT, "examples", "gallery.py"),
                        str(out), "--quick"], capture_output=True, text=True, env=env,
                       timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    for name in ("swan3", "tie", "swan3_history", "adapted", "mixed", "barrier",
                 "quality_hist"):
        size, w, h = _png_ok(out / f"{name}.png")
        assert size > 4_000 and w >= 300 and h >= 200, (name, size, w, h)
    # the hard domains really were folded and came out unfolded
    assert "swan3 (9, 9): 7 folded simplices -> 0, unfolded=True" in r.stdout
    assert "unfolded=False" not in r.stdout and "converged=False" not in r.stdout
