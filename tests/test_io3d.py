"""Hexahedral meshes through gridjax.io, gridjax.plot and the command line.

One mesh size throughout (4 x 4 x 4 nodes, 27 cells, 8 movable nodes): the
CLI run compiles a 3D solver, the rest takes a second.
"""
import json
import warnings

import numpy as np
import pytest

import gridjax as gj
from gridjax.cli import main

meshio = pytest.importorskip("meshio")

SHAPE = (4, 4, 4)


def unit_grid():
    s = [np.linspace(0.0, 1.0, n) for n in SHAPE]
    return np.stack(np.meshgrid(*s, indexing="ij"), -1)


def perturbed(seed=0, amp=0.12):
    """The unit cube's 4^3 grid, interior nodes moved by up to ``amp`` (unfolded)."""
    g = unit_grid()
    rng = np.random.default_rng(seed)
    g[1:-1, 1:-1, 1:-1] += amp * rng.uniform(-1, 1, g[1:-1, 1:-1, 1:-1].shape)
    return gj.HexMesh.structured(g)


def folded():
    """Node (2, 2, 2) dragged past node (3, 3, 3): 7 cells fold."""
    g = unit_grid()
    g[1, 1, 1] = g[2, 2, 2] + 0.1
    return gj.HexMesh.structured(g)


def on_boundary(shape=SHAPE):
    """Nodes with some index 1 or i* (n(i, j, k) order), by the book's indices."""
    i, j, k = (a.ravel() for a in np.meshgrid(*(np.arange(1, s + 1) for s in shape[::-1]),
                                               indexing="ij")[::-1])
    return (i == 1) | (i == shape[0]) | (j == 1) | (j == shape[1]) | (k == 1) | (k == shape[2])


def test_mesh_of_the_module():
    m = perturbed()
    assert m.n_nodes == 64 and m.n_cells == 27 and m.shape == SHAPE
    assert gj.is_unfolded(m) and gj.folded_cells(folded()).size == 7
    np.testing.assert_array_equal(m.fixed, on_boundary())
    assert int(m.fixed.sum()) == 56


# -- io -----------------------------------------------------------------------
@pytest.mark.parametrize("name,kw", [("m.vtu", {}), ("m.vtu", {"binary": False}),
                                     ("m.msh", {}), ("m.msh", {"binary": True}),
                                     ("m.xdmf", {}), ("m.vtk", {})])
def test_round_trip(tmp_path, name, kw):
    m = perturbed()
    mask = m.fixed.copy()
    mask[0] = False                      # a corner node that may move: the mask is stored
    m = m.with_fixed(mask)
    rng = np.random.default_rng(1)
    pd = {"T": rng.normal(size=64), "u": rng.normal(size=(64, 3)), "flag": m.fixed,
          "id": np.arange(64, dtype=np.int32)}
    cd = {"q": rng.normal(size=27), "cell": np.arange(27, dtype=np.int64)}
    path = tmp_path / name
    gj.io.write(path, m, pd, cd, quality=True, **kw)
    back, bpd, bcd = gj.io.read(path, return_data=True)
    assert isinstance(back, gj.HexMesh) and back.shape == SHAPE
    np.testing.assert_array_equal(back.points, m.points)       # bit for bit
    np.testing.assert_array_equal(back.cells, m.cells)
    np.testing.assert_array_equal(back.fixed, mask)
    assert int(back.fixed.sum()) == 55
    assert sorted(bpd) == ["T", "flag", "id", "u"]             # no fixed / i / j / k
    assert sorted(bcd) == ["J_min", "cell", "folded", "q"]
    for d, ref in ((bpd, pd), (bcd, cd)):
        for k, v in ref.items():
            np.testing.assert_array_equal(np.asarray(d[k]).astype(np.float64),
                                          np.asarray(v, dtype=np.float64))
    np.testing.assert_array_equal(bcd["J_min"], gj.corner_jacobians(m).min(axis=1))
    assert not np.asarray(bcd["folded"]).any()


def test_folded_cells_in_cell_data(tmp_path):
    f = folded()
    gj.io.write(tmp_path / "f.vtu", f, quality=True)
    back, _, cd = gj.io.read(tmp_path / "f.vtu", return_data=True)
    np.testing.assert_array_equal(np.flatnonzero(cd["folded"]), gj.folded_cells(f))
    assert gj.folded_cells(back).size == 7 and cd["J_min"].min() == gj.min_jacobian(f) < 0


def test_foreign_file_fixed_rule_and_order(tmp_path):
    """A Gmsh file from another tool: no fixed mask, boundary quads, nodes
    renumbered; fixed = the nodes of faces of one hexahedron only."""
    m = perturbed()
    faces = gj.mesh.boundary_edges(m.cells, m.facets)
    assert faces.shape == (54, 4)                             # 2 (9 + 9 + 9) quads
    top = np.isclose(m.points[faces][:, :, 2], 1.0).all(axis=1)
    perm = np.random.default_rng(2).permutation(64)           # file node -> mesh node
    new = np.argsort(perm)
    mm = meshio.Mesh(m.points[perm], [("quad", new[faces]), ("hexahedron", new[m.cells])],
                     cell_data={"gmsh:physical": [np.where(top, 7, 1), np.full(27, 3)],
                                "gmsh:geometrical": [np.ones(54, int), np.ones(27, int)]})
    meshio.write(tmp_path / "foreign.msh", mm, file_format="gmsh22", binary=False)
    back = gj.io.read(tmp_path / "foreign.msh")
    assert isinstance(back, gj.HexMesh) and back.n_cells == 27 and back.shape is None
    np.testing.assert_array_equal(back.fixed, on_boundary()[perm])
    np.testing.assert_array_equal(back.points, m.points[perm])
    # a physical group inside the rule: top quads (tag 7) add nothing to the boundary
    grouped = gj.io.read(tmp_path / "foreign.msh", fixed_groups=[7])
    np.testing.assert_array_equal(grouped.fixed, back.fixed)
    # a structured file another tool renumbered comes back in n(i, j, k) order
    gj.io.write(tmp_path / "s.vtu", m)
    raw = meshio.read(tmp_path / "s.vtu")
    meshio.write(tmp_path / "perm.vtu", meshio.Mesh(
        raw.points[perm], [("hexahedron", new[m.cells])],
        point_data={k: np.asarray(v)[perm] for k, v in raw.point_data.items()}))
    back = gj.io.read(tmp_path / "perm.vtu")
    assert back.shape == SHAPE
    np.testing.assert_array_equal(back.points, m.points)
    np.testing.assert_array_equal(back.cells, m.cells)


def test_inside_out_file_is_reoriented_with_a_warning(tmp_path):
    m = perturbed()
    inside_out = m.cells[:, [4, 5, 6, 7, 0, 1, 2, 3]]
    meshio.write(tmp_path / "inv.vtu", meshio.Mesh(m.points, [("hexahedron", inside_out)]))
    with pytest.warns(UserWarning, match="every hexahedron is numbered inside out"):
        back = gj.io.read(tmp_path / "inv.vtu")
    np.testing.assert_array_equal(back.cells, m.cells)
    np.testing.assert_array_equal(back.fixed, m.fixed)
    assert gj.is_unfolded(back)
    # one cell inside out among right ones is an error naming it, not a reordering
    one = m.cells.copy()
    one[13] = inside_out[13]
    meshio.write(tmp_path / "one.vtu", meshio.Mesh(m.points, [("hexahedron", one)]))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(gj.errors.OrientationError, match=r"one\.vtu: .*cell 13 "):
            gj.io.read(tmp_path / "one.vtu")


def test_what_cannot_be_written(tmp_path):
    m = perturbed()
    with pytest.raises(gj.io.UnsupportedMeshError, match="hexahedra"):
        gj.io.write(tmp_path / "m.obj", m)
    with pytest.raises(gj.errors.ShapeError, match="reserved"):
        gj.io.write(tmp_path / "m.vtu", m, point_data={"k": np.zeros(64)})
    # k is reserved for hexahedra only: a 2D mesh keeps its own "k" field
    q = gj.QuadMesh.structured(unit_grid()[:, :, 0, :2])
    gj.io.write(tmp_path / "q.vtu", q, point_data={"k": np.arange(16.0)})
    _, pd, _ = gj.io.read(tmp_path / "q.vtu", return_data=True)
    np.testing.assert_array_equal(pd["k"], np.arange(16.0))
    assert not (tmp_path / "m.obj").exists() and not (tmp_path / "m.vtu").exists()


# -- plot ---------------------------------------------------------------------
def _drawn(ax, gid):
    """The polygons of the collection ``gid`` (3D polygons exist once drawn)."""
    ax.figure.canvas.draw()
    found = [c for c in ax.collections if c.get_gid() == gid]
    assert len(found) == 1
    return found[0]


def test_plot_boundary_faces_cuts_and_folds():
    pytest.importorskip("matplotlib")
    plot = gj.plot
    m = perturbed()
    ax = plot.plot_mesh(m)
    assert ax.name == "3d"
    assert len(_drawn(ax, plot.FACES_GID).get_paths()) == 54          # 6 sides x 9
    assert len(_drawn(ax, plot.FOLDED_GID).get_paths()) == 0
    # the grid surface k = 3 exposed: the 3 x 3 x 2 cells below it, 2 (9 + 6 + 6) faces
    faces, owner = plot.volume_faces(m, cut=("k", 3))
    assert faces.shape == (42, 4) and np.unique(owner).size == 18
    values = np.arange(27.0)
    ax = plot.plot_mesh(m, cut=("k", 3), measure=values)
    pc = _drawn(ax, plot.FACES_GID)
    assert len(pc.get_paths()) == 42
    np.testing.assert_array_equal(pc.get_array(), values[owner])
    # a plane x = 0.5: the cells of centre x <= 0.5, two layers of nine
    assert plot.volume_faces(m, cut=([0.5, 0.5, 0.5], [1, 0, 0]))[0].shape == (42, 4)
    with pytest.raises(gj.errors.ShapeError, match="2..4"):
        plot.volume_faces(m, cut=("i", 5))
    # folded cells: six faces each, and their boundary faces in red
    f = folded()
    ax = plot.plot_mesh(f, title="folded")
    assert len(_drawn(ax, plot.FOLDED_GID).get_paths()) == 6 * 7
    faces, owner = plot.volume_faces(f)
    red = np.isin(owner, gj.folded_cells(f))
    colours = _drawn(ax, plot.FACES_GID).get_facecolor()    # shaded, in depth order
    assert red.sum() == 9 and colours.shape == (54, 4)
    assert ((colours[:, 0] > 0.2) & (colours[:, 1] < 0.05)).sum() == red.sum()
    assert (colours[:, 3] < 0.5).all()             # translucent: the folds inside show
    assert ax.get_title() == "folded"
    # a quality measure by name, through gridjax.quality's 3D measures
    ax = plot.plot_quality(m, "mean_ratio")
    pc = _drawn(ax, plot.QUALITY_GID)
    np.testing.assert_allclose(pc.get_array(),
                               gj.quality.measures(m, ["mean_ratio"])["mean_ratio"][
                                   plot.volume_faces(m)[1]])


# -- command line --------------------------------------------------------------
def run_main(capsys, *args):
    rc = main([str(a) for a in args])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def test_cli_smooth_and_quality_of_a_hex_file(tmp_path, capsys):
    m = perturbed()
    src, out = tmp_path / "cube.vtu", tmp_path / "smooth.msh"
    gj.io.write(src, m)
    rc, stdout, err = run_main(capsys, "smooth", src, out, "--tol", "1e-6")
    assert rc == 0, err
    assert "barrier (4.14)" in err and "folded" in err               # the progress line
    assert "converged" in stdout and "folded cells 0 -> 0" in stdout and str(out) in stdout
    res = gj.io.read(out)
    assert isinstance(res, gj.HexMesh) and res.shape == SHAPE and gj.is_unfolded(res)
    np.testing.assert_array_equal(res.cells, m.cells)
    np.testing.assert_array_equal(res.fixed, m.fixed)
    np.testing.assert_array_equal(res.points[res.fixed], m.points[m.fixed])
    # the harmonic optimum on the cube is the uniform grid
    np.testing.assert_allclose(res.points, gj.HexMesh.structured(unit_grid()).points,
                               atol=1e-5)
    # the quality report of the result, and a folded file refused by smooth
    rc, stdout, err = run_main(capsys, "quality", out, "--json", "-", "--png",
                               tmp_path / "hist.png", "--map", tmp_path / "mr.png")
    rep = json.loads(stdout)
    assert rc == 0 and rep["cells"] == 27 and rep["folded_cells"] == 0
    assert rep["cell_type"] == "hexahedron" and rep["min_jacobian"] > 0
    assert abs(rep["measures"]["mean_ratio"]["min"] - 1) < 1e-6      # unit cubes
    assert (tmp_path / "hist.png").stat().st_size > 0 and (tmp_path / "mr.png").exists()
    gj.io.write(tmp_path / "folded.vtu", folded())
    rc, stdout, err = run_main(capsys, "quality", tmp_path / "folded.vtu", "--quiet",
                               "--map", tmp_path / "map.png", "--measure", "J_min")
    assert rc == 1 and (tmp_path / "map.png").stat().st_size > 0
    rc, _, err = run_main(capsys, "smooth", tmp_path / "folded.vtu", tmp_path / "o.vtu")
    assert rc == 2 and "gridjax untangle" in err and not (tmp_path / "o.vtu").exists()


def test_cli_domains_and_demo_shape_in_3d(capsys, tmp_path):
    rc, out, _ = run_main(capsys, "domains", "--shape", "5", "5", "5")
    lines = {ln.split()[0]: ln for ln in out.splitlines()}
    assert rc == 0 and set(lines) == set(gj.domains.names())
    for name in gj.domains.names(dim=3):
        folded = gj.count_folded(gj.domains.structured(name, (5, 5, 5)))
        assert f"TFI 5x5x5: {f'{folded} folded' if folded else 'unfolded'}" in lines[name]
    assert "TFI 5x5: unfolded" in lines["square"]
    # a 3D block needs three numbers, a planar domain two: refused before any work
    rc, _, err = run_main(capsys, "demo", "--domain", "cube", "--shape", "5", "5",
                          "--out", tmp_path / "d")
    assert rc == 2 and "'cube' is a 3D block: --shape I J K" in err
    rc, _, err = run_main(capsys, "demo", "--domain", "square", "--shape", "5", "5", "5",
                          "--out", tmp_path / "d")
    assert rc == 2 and "a planar domain: --shape I J" in err


def test_control_expressions_take_z_on_3d_meshes():
    from gridjax.cli import ExpressionError, check_control, parse_expression
    m = perturbed()
    f = parse_expression("tanh(10*(z - 0.5)) + x*y")
    p = np.asarray(m.points)
    np.testing.assert_allclose(check_control(f, p),
                               np.tanh(10 * (p[:, 2] - 0.5)) + p[:, 0] * p[:, 1], rtol=1e-14)
    with pytest.raises(ExpressionError, match="uses z, but the mesh is 2D"):
        check_control(f, p[:, :2])
    with pytest.raises(ExpressionError, match="unknown name 'w'"):
        parse_expression("w + x")


@pytest.mark.slow   # compiles the 3D adaptive block-Jacobi program (tens of seconds)
def test_cli_adapt_a_hex_file_to_a_layer_in_z(tmp_path, capsys):
    src, out = tmp_path / "cube.vtu", tmp_path / "adapted.vtu"
    gj.io.write(src, gj.HexMesh.structured(unit_grid()))
    rc, stdout, err = run_main(capsys, "adapt", src, out, "--control",
                               "tanh((z - 0.5)/0.1)", "--c-a", "0.5", "--quiet")
    assert rc == 0, err
    res = gj.io.read(out)
    assert isinstance(res, gj.HexMesh) and gj.is_unfolded(res)
    z = res.grid()[1, 1, :, 2]                  # an interior column
    gaps = np.diff(z)
    # the nodes move towards the layer at z = 1/2: the middle gap shrinks
    assert gaps[1] < 1 / 3 - 0.01 and gaps[0] > gaps[1]
    # a layer in z moves the nodes in z; in x and y by 3e-4 at most (measured: the
    # 24 tetrahedra see the frozen metric at different vertices, not exactly
    # symmetric), two orders below the move in z
    move = np.abs(res.grid() - unit_grid())
    assert move[..., :2].max() < 0.02 * move[..., 2].max()
