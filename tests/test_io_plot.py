"""gridjax.io (meshio round trips) and gridjax.plot (headless PNGs)."""
import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
import pytest  # noqa: E402

import gridjax as gj  # noqa: E402
from gridjax import cells  # noqa: E402
from gridjax.errors import EmptyMeshError, GridError, ShapeError  # noqa: E402
from gridjax.mesh import QuadMesh, TetMesh, TriMesh  # noqa: E402

meshio = pytest.importorskip("meshio")
gio = pytest.importorskip("gridjax.io")
gplot = pytest.importorskip("gridjax.plot")

PNG = b"\x89PNG\r\n\x1a\n"


def wavy(n=6, m=5):
    xi, eta = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 2, m), indexing="ij")
    g = np.stack([xi + 0.1 * np.sin(3 * eta), eta + 0.05 * np.cos(2 * xi)], -1)
    return QuadMesh.structured(g)


def tets():
    pts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1.3]], float)
    return TetMesh(pts, np.array([[0, 1, 2, 3], [1, 2, 3, 4]]))


FORMATS = [("m.vtu", None), ("m.msh", None), ("m22.msh", "gmsh22"), ("m41.msh", "gmsh")]


# -- io -----------------------------------------------------------------------
@pytest.mark.parametrize("name,fmt", FORMATS)
def test_structured_quad_round_trip(tmp_path, name, fmt):
    mesh = wavy()
    fixed = mesh.fixed.copy()
    fixed[7] = True
    mesh = mesh.with_fixed(fixed)
    u = np.linspace(0, 1, mesh.n_nodes) / 3
    q = np.arange(mesh.n_cells) / 7
    p = tmp_path / name
    gio.write(p, mesh, point_data={"u": u}, cell_data={"q": q}, file_format=fmt)
    back, pd, cd = gio.read(p, file_format=fmt, return_data=True)
    assert isinstance(back, QuadMesh)
    assert back.points.shape == (mesh.n_nodes, 2)
    assert np.array_equal(back.points, mesh.points)           # bitwise
    assert np.array_equal(back.cells, mesh.cells)
    assert np.array_equal(back.fixed, fixed)
    assert back.shape == mesh.shape
    assert np.array_equal(back.grid(), mesh.grid())
    assert np.array_equal(pd["u"], u) and np.array_equal(cd["q"], q)
    assert not any(k.startswith("gmsh:") for k in list(pd) + list(cd))
    assert gio.read(p, file_format=fmt).shape == mesh.shape   # plain read too


@pytest.mark.parametrize("name,fmt", FORMATS)
def test_triangle_and_tetra_round_trip(tmp_path, name, fmt):
    tri = TriMesh.from_quads(wavy())
    p = tmp_path / ("t" + name)
    gio.write(p, tri, file_format=fmt)
    back = gio.read(p, file_format=fmt)
    assert isinstance(back, TriMesh) and back.shape is None
    assert np.array_equal(back.points, tri.points) and np.array_equal(back.cells, tri.cells)
    assert np.array_equal(back.fixed, tri.fixed)
    tet = tets()
    p = tmp_path / ("k" + name)
    gio.write(p, tet, file_format=fmt)
    back = gio.read(p, file_format=fmt)
    assert isinstance(back, TetMesh) and back.points.shape == (5, 3)
    assert np.array_equal(back.points, tet.points) and np.array_equal(back.cells, tet.cells)


def test_read_fixed_override_and_foreign_file(tmp_path):
    mesh = wavy()
    p = tmp_path / "a.vtu"
    gio.write(p, mesh)
    mask = np.zeros(mesh.n_nodes, bool)
    assert np.array_equal(gio.read(p, fixed=mask).fixed, mask)
    # a file without gridjax fields: boundary fixed by default, no shape
    q = tmp_path / "plain.vtu"
    pts3 = np.c_[mesh.points, np.zeros(mesh.n_nodes)]
    meshio.write(q, meshio.Mesh(pts3, [("quad", mesh.cells)]))
    back = gio.read(q)
    assert back.shape is None and np.array_equal(back.fixed, mesh.fixed)


def test_renumbered_structured_file_is_reordered(tmp_path):
    mesh = wavy()
    perm = np.random.default_rng(0).permutation(mesh.n_nodes)   # file node k = old perm[k]
    inv = np.argsort(perm)
    n = mesh.n_nodes
    istar = mesh.shape[0]
    ids = np.arange(n)
    pd = {"i": (ids % istar + 1)[perm], "j": (ids // istar + 1)[perm],
          "fixed": mesh.fixed.astype(np.int8)[perm]}
    q = tmp_path / "perm.vtu"
    meshio.write(q, meshio.Mesh(np.c_[mesh.points, np.zeros(n)][perm],
                                [("quad", inv[mesh.cells])], point_data=pd))
    back = gio.read(q)
    assert back.shape == mesh.shape
    assert np.array_equal(back.points, mesh.points)
    assert np.array_equal(back.cells, mesh.cells)
    assert np.array_equal(back.fixed, mesh.fixed)


def test_gmsh_lower_dimensional_blocks_are_ignored(tmp_path):
    tri = TriMesh.from_quads(wavy())
    pts3 = np.c_[tri.points, np.zeros(tri.n_nodes)]
    lines = np.array([[0, 1], [1, 2]])
    q = tmp_path / "lines.msh"
    m = meshio.Mesh(pts3, [("line", lines), ("triangle", tri.cells)],
                    cell_data={"gmsh:physical": [np.ones(2, int), np.ones(tri.n_cells, int)],
                               "gmsh:geometrical": [np.ones(2, int),
                                                    np.ones(tri.n_cells, int)]})
    meshio.write(q, m, file_format="gmsh22", binary=False)
    back = gio.read(q)
    assert isinstance(back, TriMesh) and np.array_equal(back.cells, tri.cells)


def test_bad_files(tmp_path):
    tri = TriMesh.from_quads(wavy())
    quad = wavy()
    pts3 = np.c_[quad.points, np.zeros(quad.n_nodes)]
    mixed = tmp_path / "mixed.vtu"
    left = np.arange(quad.n_cells) % 5 < 2      # quads in columns 0-1, triangles right
    tris = np.r_[tri.cells[:20][~left], tri.cells[20:][~left]]
    meshio.write(mixed, meshio.Mesh(pts3, [("quad", quad.cells[left]), ("triangle", tris)]))
    back = gio.read(mixed)                     # quads and triangles: a MixedMesh
    assert back.cell_type == "mixed" and back.n_quads == left.sum()
    assert np.array_equal(back.triangles, tris)
    empty = tmp_path / "empty.msh"
    meshio.write(empty, meshio.Mesh(pts3, []), file_format="gmsh22", binary=False)
    with pytest.raises(EmptyMeshError, match="no cells"):
        gio.read(empty)
    verts = tmp_path / "verts.vtu"
    meshio.write(verts, meshio.Mesh(pts3, [("vertex", np.arange(quad.n_nodes)[:, None])]))
    with pytest.raises(EmptyMeshError, match="vertex"):
        gio.read(verts)
    with pytest.raises(GridError):   # meshio cannot read its own empty VTU
        empty_vtu = tmp_path / "empty.vtu"
        meshio.write(empty_vtu, meshio.Mesh(pts3, []))
        gio.read(empty_vtu)
    surf = tmp_path / "surf.vtu"
    pz = pts3.copy()
    pz[3, 2] = 0.5
    meshio.write(surf, meshio.Mesh(pz, [("quad", quad.cells)]))
    with pytest.raises(gio.UnsupportedMeshError, match="z"):
        gio.read(surf)
    wedge = tmp_path / "wedge.vtu"      # (hexahedra are read: tests/test_io3d.py)
    meshio.write(wedge, meshio.Mesh(np.random.default_rng(0).random((6, 3)),
                                    [("wedge", np.arange(6)[None])]))
    with pytest.raises(gio.UnsupportedMeshError, match="wedge"):
        gio.read(wedge)
    junk = tmp_path / "junk.vtu"
    junk.write_text("this is not a mesh")
    with pytest.raises(gio.MeshFileError):
        gio.read(junk)
    with pytest.raises(FileNotFoundError):
        gio.read(tmp_path / "nope.vtu")
    with pytest.raises(ShapeError, match="reserved"):
        gio.write(tmp_path / "r.vtu", quad, point_data={"fixed": np.zeros(quad.n_nodes)})
    with pytest.raises(ShapeError, match="rows"):
        gio.write(tmp_path / "r.vtu", quad, cell_data={"q": np.zeros(3)})
    with pytest.raises(GridError):
        gio.write(tmp_path / "r.unknownext", quad)
    for exc in (gio.MeshFileError, gio.UnsupportedMeshError):
        assert issubclass(exc, GridError)


# -- plot ---------------------------------------------------------------------
def _is_png(path):
    data = path.read_bytes()
    return len(data) > 100 and data[:8] == PNG


def _folded_collection(ax):
    found = [c for c in ax.collections if c.get_gid() == gplot.FOLDED_GID]
    assert len(found) == 1
    return found[0]


def folded_mesh():
    mesh = wavy(9, 9)
    g = mesh.grid().copy()
    g[4, 4] = g[6, 6] + (1e-3, 0.0)   # drags one node over its neighbours
    return QuadMesh.structured(g)


def test_plot_mesh_fills_folded_cells():
    mesh = folded_mesh()
    bad = cells.folded_cells(mesh)
    assert bad.size > 0
    ax = gplot.plot_mesh(mesh, title="t")
    assert len(_folded_collection(ax).get_paths()) == bad.size
    assert ax.get_title() == "t"
    ok = gplot.plot_mesh(wavy())
    assert len(_folded_collection(ok).get_paths()) == 0
    none = gplot.plot_mesh(mesh, folded=False)
    assert not [c for c in none.collections if c.get_gid() == gplot.FOLDED_GID]
    edges = [c for c in ax.collections if c.get_gid() == gplot.EDGES_GID][0]
    # each undirected edge once: 2 n_i n_j - n_i - n_j for a structured grid
    assert len(edges.get_segments()) == 2 * 81 - 18


def test_compare_and_tri_tet_pngs(tmp_path):
    before, after = folded_mesh(), wavy(9, 9)
    p = tmp_path / "cmp.png"
    assert gplot.compare(before, after, p, titles=("start", "end"), suptitle="s") == p
    assert _is_png(p)
    p2 = tmp_path / "tri.png"
    ax = gplot.plot_mesh(TriMesh.from_quads(before))
    assert len(_folded_collection(ax).get_paths()) == cells.folded_cells(
        TriMesh.from_quads(before)).size
    ax.figure.savefig(p2)
    assert _is_png(p2)
    p3 = tmp_path / "tet.png"
    ax = gplot.plot_mesh(tets())
    ax.figure.savefig(p3)
    assert _is_png(p3)


def test_plot_large_mesh_quickly(tmp_path):
    import time
    n = 320                                      # ~10^5 cells
    xi, eta = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n), indexing="ij")
    mesh = QuadMesh.structured(np.stack([xi, eta + 0.02 * np.sin(6 * xi)], -1))
    t = time.perf_counter()
    ax = gplot.plot_mesh(mesh)
    p = tmp_path / "big.png"
    ax.figure.savefig(p, dpi=80)
    assert time.perf_counter() - t < 30.0
    assert _is_png(p)


def test_plot_history(tmp_path):
    k = np.arange(1, 51)
    full = {"energy": 10 + 1 / k, "residual": 10.0 ** -(k / 5), "min_J": -0.1 + k / 100,
            "tau": 0.5 ** (k % 4), "folded": np.maximum(20 - k, 0)}
    p = tmp_path / "h.png"
    assert gplot.plot_history(full, p) == p and _is_png(p)
    p2 = tmp_path / "h2.png"
    gplot.plot_history({"residual": full["residual"], "other": [1, 2]}, p2)
    assert _is_png(p2)
    with pytest.raises(ShapeError, match="none of the keys"):
        gplot.plot_history({"nothing": [1.0]}, tmp_path / "h3.png")
    with pytest.raises(ShapeError, match=r"history\['energy'\] must be numbers"):
        gplot.plot_history({"energy": "x"}, tmp_path / "h4.png")


def test_plot_history_of_a_result(tmp_path):
    res = gj.optimize(wavy(), max_iter=3)
    p = tmp_path / "r.png"
    assert gplot.plot_history(res, p) == p and _is_png(p)


def test_plot_history_of_fd_result(tmp_path):
    fd = pytest.importorskip("gridjax.fd")
    res = fd.winslow(folded_mesh(), max_iter=300)
    p = tmp_path / "fd.png"
    gplot.plot_history(res.history, p)
    assert _is_png(p)


def test_plot_does_not_touch_pyplot_backend():
    import matplotlib
    before = matplotlib.get_backend()
    gplot.plot_mesh(wavy())
    assert matplotlib.get_backend() == before
