"""gridjax.io: every format's round trip, atomic writes, Gmsh physical groups,
mixed meshes and bad files (see the table in the gridjax.io docstring)."""
import errno
import os
import stat
import sys
import warnings

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from gridjax import cells  # noqa: E402
from gridjax.errors import (CellIndexError, EmptyMeshError, GridError,  # noqa: E402
                            MeshFileError, NonFiniteError, ShapeError,
                            UnsupportedMeshError)
from gridjax.mesh import MixedMesh, QuadMesh, TetMesh, TriMesh  # noqa: E402
from conftest import exited_pid  # noqa: E402

meshio = pytest.importorskip("meshio")
gio = pytest.importorskip("gridjax.io")

try:
    import h5py  # noqa: F401
    HAVE_H5PY = True
except ImportError:  # pragma: no cover - depends on the environment
    HAVE_H5PY = False
needs_h5py = pytest.mark.skipif(not HAVE_H5PY, reason="XDMF needs h5py")


def wavy(n=6, m=5):
    xi, eta = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 2, m), indexing="ij")
    g = np.stack([xi + 0.1 * np.sin(3 * eta), eta + 0.05 * np.cos(2 * xi)], -1)
    return QuadMesh.structured(g)


def tets():
    pts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1.3]], float)
    return TetMesh(pts, np.array([[0, 1, 2, 3], [1, 2, 3, 4]]))


def hard_floats(n, rng):
    """Values whose decimal form needs all 17 digits, and awkward extremes."""
    v = rng.random(n) / 3 - 0.1
    v[:5] = [5e-324, -1e300, 1 / 3, -0.0, 2.0 ** -60][: min(5, n)]
    return v


def cube_tets():
    """The unit cube cut into 12 tetrahedra around an interior node (8)."""
    c = np.array([[i, j, k] for k in (0, 1) for j in (0, 1) for i in (0, 1)], float)
    pts = np.r_[c, [[0.5, 0.5, 0.5]]]
    quads = [[0, 1, 3, 2], [4, 5, 7, 6], [0, 1, 5, 4], [2, 3, 7, 6], [0, 2, 6, 4],
             [1, 3, 7, 5]]
    tt = []
    for a, b, cc, d in quads:
        for tri in ([a, b, cc], [a, cc, d]):
            t = tri + [8]
            x = pts[t]
            if np.linalg.det(x[1:] - x[0]) < 0:
                t = [t[0], t[2], t[1], t[3]]
            tt.append(t)
    return TetMesh(pts, np.array(tt))


def mixed():
    """wavy(): its first 8 quads kept, the other 12 split into 24 triangles."""
    q = wavy()
    t = TriMesh.from_quads(QuadMesh(q.points, q.cells[8:], reorient=False)).cells
    return MixedMesh.from_blocks(q.points, q.cells[:8], t)


MESHES = {"quad": wavy, "tri": lambda: TriMesh.from_quads(wavy()), "tet": tets,
          "mixed": mixed}

# (suffix, file_format, binary, data keep their dtype)
FORMATS = [
    ("vtu", None, None, True), ("vtu", None, False, True),
    ("vtk", None, None, True), ("vtk", None, False, True),
    ("vtk", "vtk42", None, True), ("vtk", "vtk42", False, True),
    ("msh", None, None, False), ("msh", "gmsh41", True, False),
    ("msh", "gmsh22", False, False), ("msh", "gmsh22", True, False),
    pytest.param("xdmf", None, None, True, marks=needs_h5py),
]


def same_bits(got, want, keep_dtype):
    got, want = np.asarray(got), np.asarray(want)
    assert got.shape == want.shape
    if keep_dtype:
        assert got.dtype == want.dtype
        assert got.dtype.byteorder in ("=", "|")
    else:                                     # Gmsh: every field is float64
        assert got.dtype == np.float64
        got = got.astype(want.dtype)
    assert got.tobytes() == want.tobytes()


@pytest.mark.parametrize("kind", list(MESHES))
@pytest.mark.parametrize("suffix,fmt,binary,keep", FORMATS)
def test_round_trip_is_exact(tmp_path, kind, suffix, fmt, binary, keep):
    rng = np.random.default_rng(1)
    mesh = MESHES[kind]()
    jitter = mesh.points + 1e-3 * rng.standard_normal(mesh.points.shape) / 7
    fixed = mesh.fixed.copy()
    fixed[mesh.n_nodes // 2] = True                 # an interior node fixed by hand
    mesh = type(mesh)(jitter, mesh.cells, fixed=fixed, shape=mesh.shape)
    n, m, d = mesh.n_nodes, mesh.n_cells, mesh.dim
    pd = {"quality": hard_floats(n, rng), "control": rng.random((n, d)) * np.pi,
          "label": rng.integers(-9, 9, n).astype(np.int8),
          "count": rng.integers(0, 10**6, n).astype(np.int32),
          "single": (rng.random(n) / 3).astype(np.float32)}
    cd = {"area": hard_floats(m, rng), "region": rng.integers(0, 4, m).astype(np.int64)}
    p = tmp_path / f"m.{suffix}"
    gio.write(p, mesh, pd, cd, file_format=fmt, binary=binary, quality=True)
    back, pd2, cd2 = gio.read(p, file_format=fmt, return_data=True)
    assert type(back) is type(mesh)
    assert back.points.tobytes() == mesh.points.tobytes()       # bitwise
    assert np.array_equal(back.cells, mesh.cells)
    assert np.array_equal(back.fixed, fixed)
    assert back.shape == mesh.shape
    assert set(pd2) == set(pd) and set(cd2) == set(cd) | {"J_min", "folded"}
    for k in pd:
        same_bits(pd2[k], pd[k], keep)
    want = dict(cd, **gio.standard_cell_data(mesh))
    for k in want:
        same_bits(cd2[k], want[k], keep)
    if fmt in ("gmsh22", None) and suffix == "msh" and not binary:
        assert p.read_bytes().isascii()
    leftovers = sorted(os.listdir(tmp_path))
    assert leftovers == (["m.h5", "m.xdmf"] if suffix == "xdmf" else [p.name])


def test_ascii_vtu_is_text_with_full_precision(tmp_path):
    mesh = TriMesh.from_quads(wavy())
    u = np.full(mesh.n_nodes, 0.1) + np.arange(mesh.n_nodes) * 2.0 ** -50
    p = tmp_path / "a.vtu"
    gio.write(p, mesh, {"u": u}, binary=False)
    text = p.read_text()
    assert 'format="ascii"' in text and 'format="binary"' not in text
    assert repr(float(u[1])) in text                   # 17 digits, not meshio's 12
    back, pd, _ = gio.read(p, return_data=True)
    assert back.points.tobytes() == mesh.points.tobytes() and pd["u"].tobytes() == u.tobytes()
    # a third-party reader (meshio itself) sees the same numbers
    assert np.asarray(meshio.read(p).point_data["u"]).tobytes() == u.tobytes()


def test_two_component_fields_in_padded_formats(tmp_path):
    mesh = TriMesh.from_quads(wavy())
    n = mesh.n_nodes
    v3 = np.c_[np.ones((n, 2)), np.zeros(n)]
    for name, fmt in (("a.vtk", None), ("a.msh", "gmsh22")):
        with pytest.warns(UserWarning, match="2 components"):
            gio.write(tmp_path / name, mesh, {"v3": v3}, file_format=fmt)
        assert gio.read(tmp_path / name, return_data=True)[1]["v3"].shape == (n, 2)
    # 3D meshes: legacy VTK would pad silently, Gmsh refuses 2 components
    tet = tets()
    for name in ("t.vtk", "t.msh"):
        with pytest.raises(MeshFileError, match="component"):
            gio.write(tmp_path / name, tet, {"v": np.ones((5, 2))})
        assert not (tmp_path / name).exists()


def test_obj_triangles_and_quads(tmp_path):
    for mesh in (TriMesh.from_quads(wavy()), wavy(), mixed()):
        p = tmp_path / f"{mesh.cell_type}.obj"
        gio.write(p, mesh)
        back = gio.read(p)
        assert type(back) is type(mesh)
        assert back.points.tobytes() == mesh.points.tobytes()
        assert np.array_equal(back.cells, mesh.cells)
        assert np.array_equal(back.fixed, mesh.fixed)      # the boundary, recomputed
        assert back.shape is None                          # OBJ keeps no (i*, j*)
    tri = TriMesh.from_quads(wavy())
    with pytest.raises(UnsupportedMeshError, match="point or cell data"):
        gio.write(tmp_path / "d.obj", tri, {"u": np.zeros(tri.n_nodes)})
    with pytest.raises(UnsupportedMeshError, match="point or cell data"):
        gio.write(tmp_path / "d.obj", tri, quality=True)
    with pytest.raises(UnsupportedMeshError, match="tetrahedra"):
        gio.write(tmp_path / "t.obj", tets())
    with pytest.raises(UnsupportedMeshError, match="ASCII"):
        gio.write(tmp_path / "b.obj", tri, binary=True)
    with pytest.warns(UserWarning, match="fixed mask"):
        gio.write(tmp_path / "f.obj", tri.with_fixed(np.ones(tri.n_nodes, bool)))
    assert sorted(os.listdir(tmp_path)) == ["f.obj", "mixed.obj", "quad.obj", "triangle.obj"]


def test_standard_cell_data_and_quality_flag(tmp_path):
    g = wavy(7, 7).grid().copy()
    g[3, 3] = g[5, 5] + (1e-3, 0.0)                     # fold a few cells
    mesh = QuadMesh.structured(g)
    sd = gio.standard_cell_data(mesh)
    assert set(sd) == {"J_min", "folded"}
    assert sd["J_min"].dtype == np.float64 and sd["folded"].dtype == np.int8
    assert np.array_equal(sd["J_min"], cells.corner_jacobians(mesh).min(axis=1))
    assert np.array_equal(np.flatnonzero(sd["folded"]), cells.folded_cells(mesh))
    assert sd["folded"].sum() > 0
    tet = gio.standard_cell_data(tets())
    assert tet["J_min"].shape == (2,) and (tet["J_min"] > 0).all()
    p = tmp_path / "q.vtu"
    gio.write(p, mesh, quality=True)
    _, _, cd = gio.read(p, return_data=True)
    assert np.array_equal(cd["folded"], sd["folded"]) and np.array_equal(cd["J_min"], sd["J_min"])
    with pytest.raises(ShapeError, match="quality=True"):
        gio.write(p, mesh, cell_data={"J_min": np.zeros(mesh.n_cells)}, quality=True)


def test_bool_fields_are_int8_and_bad_fields_are_refused(tmp_path):
    mesh = wavy()
    flag = np.arange(mesh.n_nodes) % 3 == 0
    p = tmp_path / "b.vtu"
    gio.write(p, mesh, {"flag": flag})
    got = gio.read(p, return_data=True)[1]["flag"]
    assert got.dtype == np.int8 and np.array_equal(got, flag)
    with pytest.raises(ShapeError, match="reshape"):
        gio.write(p, mesh, {"t": np.zeros((mesh.n_nodes, 2, 2))})
    with pytest.raises(ShapeError, match="real numbers"):
        gio.write(p, mesh, {"s": np.array(["a"] * mesh.n_nodes)})
    # float16 (meshio had no mapping: a raw KeyError) goes out as float32, exactly
    half = (np.arange(mesh.n_nodes) / 7).astype(np.float16)
    for q in (p, tmp_path / "h.vtk", tmp_path / "h.msh"):
        gio.write(q, mesh, {"half": half})
        got = gio.read(q, return_data=True)[1]["half"]
        assert np.array_equal(got, half.astype(np.float64))
    if np.dtype(np.longdouble).itemsize > 8:
        with pytest.raises(ShapeError, match="convert it to float64"):
            gio.write(p, mesh, {"x": half.astype(np.longdouble)})


# -- atomic writes ----------------------------------------------------------------
def _broken(real, exc):
    def writer(filename, mesh, **kw):
        real(filename, mesh, **kw)
        with open(filename, "r+b") as f:          # leave a half-written file behind
            f.truncate(os.path.getsize(filename) // 2)
        raise exc
    return writer


@pytest.mark.parametrize("exc,caught", [(RuntimeError("disk on fire"), MeshFileError),
                                        (OSError(errno.ENOSPC, "No space left"), OSError),
                                        (KeyboardInterrupt(), KeyboardInterrupt)])
def test_failed_write_leaves_the_old_file(tmp_path, monkeypatch, exc, caught):
    old, new = wavy(), TriMesh.from_quads(wavy(7, 7))
    p = tmp_path / "keep.vtu"
    gio.write(p, old)
    os.chmod(p, 0o640)
    before = p.read_bytes()
    wmap = meshio._helpers._writer_map
    monkeypatch.setitem(wmap, "vtu", _broken(wmap["vtu"], exc))
    with pytest.raises(caught):
        gio.write(p, new)
    assert p.read_bytes() == before
    assert os.listdir(tmp_path) == ["keep.vtu"]            # no temporary files
    # a new file that fails is not created at all
    with pytest.raises(caught):
        gio.write(tmp_path / "fresh.vtu", new)
    assert os.listdir(tmp_path) == ["keep.vtu"]
    monkeypatch.undo()
    gio.write(p, new)                                      # and a good write replaces it
    assert isinstance(gio.read(p), TriMesh)
    assert stat.S_IMODE(os.stat(p).st_mode) == 0o640       # mode kept
    assert os.listdir(tmp_path) == ["keep.vtu"]


def test_long_names_os_errors_and_leftovers_of_killed_writers(tmp_path, monkeypatch):
    """Issue 11 item 7: a legal 250-byte file name is written (the temporary
    folder's name does not grow with it); an OS error names the user's path,
    not the temporary one, as a MeshWriteError (a GridError and an OSError with
    its errno); the folder a writer killed by SIGKILL left behind (its pid no
    longer runs) is removed by the next write into that directory, one of a
    running writer is not."""
    mesh = wavy()
    long = tmp_path / ("m" * 246 + ".vtu")                 # 250 bytes: legal
    gio.write(long, mesh)
    assert np.array_equal(gio.read(long).points, mesh.points)
    assert sorted(os.listdir(tmp_path)) == [long.name]
    too_long = tmp_path / ("m" * 256 + ".vtu")
    with pytest.raises(gio.MeshWriteError) as info:
        gio.write(too_long, mesh)
    err = info.value
    assert isinstance(err, GridError) and isinstance(err, OSError)
    assert err.errno == errno.ENAMETOOLONG and str(too_long) in str(err)
    assert ".gridjax-" not in str(err) and sorted(os.listdir(tmp_path)) == [long.name]
    wmap = meshio._helpers._writer_map
    monkeypatch.setitem(wmap, "vtu", _broken(wmap["vtu"], OSError(errno.EIO, "I/O error")))
    with pytest.raises(gio.MeshWriteError, match="keep.vtu: cannot write the mesh .I/O error") \
            as info:
        gio.write(tmp_path / "keep.vtu", mesh)
    assert info.value.errno == errno.EIO
    monkeypatch.undo()
    # a writer killed mid-write: a child process that exited leaves its folder
    dead = tmp_path / f".gridjax-{exited_pid()}-abc.tmp"
    alive = tmp_path / f".gridjax-{os.getppid()}-def.tmp"   # a running process
    for folder in (dead, alive):
        folder.mkdir()
        (folder / "half.vtu").write_text("<VTKFile")
    gio.write(tmp_path / "next.vtu", mesh)
    assert not dead.exists() and alive.exists()
    os.utime(alive, (0, 0))                  # ... unless it is older than a day
    gio.write(tmp_path / "next.vtu", mesh)
    assert sorted(os.listdir(tmp_path)) == sorted([long.name, "next.vtu"])


def test_failed_gmsh_write_and_symlink(tmp_path, monkeypatch):
    old = wavy()
    target = tmp_path / "real.msh"
    gio.write(target, old)
    link = tmp_path / "link.msh"
    link.symlink_to(target)
    before = target.read_bytes()
    wmap = meshio._helpers._writer_map
    monkeypatch.setitem(wmap, "gmsh", _broken(wmap["gmsh"], RuntimeError("boom")))
    with pytest.raises(MeshFileError, match="boom"):
        gio.write(link, TriMesh.from_quads(old))
    assert target.read_bytes() == before and link.is_symlink()
    assert sorted(os.listdir(tmp_path)) == ["link.msh", "real.msh"]
    monkeypatch.undo()
    gio.write(link, TriMesh.from_quads(old))               # through the link
    assert link.is_symlink() and isinstance(gio.read(target), TriMesh)


@needs_h5py
def test_failed_xdmf_write_leaves_both_files(tmp_path, monkeypatch):
    old, new = wavy(), TriMesh.from_quads(wavy(7, 7))
    p, h5 = tmp_path / "k.xdmf", tmp_path / "k.h5"
    gio.write(p, old, {"u": np.arange(old.n_nodes) / 3})
    before = p.read_bytes(), h5.read_bytes()
    wmap = meshio._helpers._writer_map
    real = wmap["xdmf"]

    # the writer completes both temporary files, then fails

    def late(filename, mesh, **kw):
        real(filename, mesh, **kw)
        assert os.path.dirname(filename) != str(tmp_path)   # in the temporary directory
        raise RuntimeError("late")
    monkeypatch.setitem(wmap, "xdmf", late)
    with pytest.raises(MeshFileError, match="late"):
        gio.write(p, new)
    assert (p.read_bytes(), h5.read_bytes()) == before
    assert sorted(os.listdir(tmp_path)) == ["k.h5", "k.xdmf"]
    back, pd, _ = gio.read(p, return_data=True)
    assert np.array_equal(back.points, old.points) and "u" in pd
    monkeypatch.undo()
    gio.write(p, new)
    back = gio.read(p)
    assert isinstance(back, TriMesh) and np.array_equal(back.points, new.points)
    assert sorted(os.listdir(tmp_path)) == ["k.h5", "k.xdmf"]


def test_xdmf_without_h5py_says_what_to_install(tmp_path, monkeypatch):
    mesh = wavy()
    if HAVE_H5PY:
        gio.write(tmp_path / "x.xdmf", mesh)
    else:  # pragma: no cover
        (tmp_path / "x.xdmf").write_text("<Xdmf/>")
    monkeypatch.setitem(sys.modules, "h5py", None)         # import h5py -> ImportError
    with pytest.raises(ImportError, match=r"pip install gridjax\[io\]"):
        gio.write(tmp_path / "y.xdmf", mesh)
    with pytest.raises(ImportError, match="h5py"):
        gio.read(tmp_path / "x.xdmf")
    assert not (tmp_path / "y.xdmf").exists()


# -- boundary nodes and Gmsh physical groups ----------------------------------------
def test_default_fixed_is_the_boundary_of_a_foreign_file(tmp_path):
    tri = TriMesh.from_quads(wavy())
    tet = cube_tets()
    for mesh, name, fmt in ((tri, "t.msh", "gmsh22"), (tri, "t.vtk", None),
                            (tri, "t.vtu", None), (tet, "k.msh", "gmsh22"),
                            (tet, "k.vtu", None)):
        pts = mesh.points if mesh.dim == 3 else np.c_[mesh.points, np.zeros(mesh.n_nodes)]
        cd = ({"gmsh:physical": [np.ones(mesh.n_cells, int)],
               "gmsh:geometrical": [np.ones(mesh.n_cells, int)]} if fmt else {})
        kw = {"file_format": fmt, "binary": False} if fmt else {}
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            meshio.write(tmp_path / name, meshio.Mesh(pts, [(mesh.cell_type, mesh.cells)],
                                                      cell_data=cd), **kw)
        back = gio.read(tmp_path / name)
        want = np.zeros(mesh.n_nodes, bool)
        want[mesh.boundary_nodes()] = True
        assert np.array_equal(back.fixed, want), name
        assert not want.all()


# 4 x 3 nodes, 12 triangles; lines: "wall" (bottom), "inlet" (left), and "baffle",
# a segment from the left boundary (node 5) to an interior node (node 6).
MSH22 = """$MeshFormat
2.2 0 8
$EndMeshFormat
$PhysicalNames
4
1 1 "wall"
1 2 "inlet"
1 3 "baffle"
2 10 "fluid"
$EndPhysicalNames
$Nodes
12
1 0 0 0
2 1 0 0
3 2 0 0
4 3 0 0
5 0 1 0
6 1 1 0
7 2 1 0
8 3 1 0
9 0 2 0
10 1 2 0
11 2 2 0
12 3 2 0
$EndNodes
$Elements
18
1 1 2 1 1 1 2
2 1 2 1 1 2 3
3 1 2 1 1 3 4
4 1 2 2 2 1 5
5 1 2 2 2 5 9
6 1 2 3 3 5 6
7 2 2 10 1 1 2 6
8 2 2 10 1 1 6 5
9 2 2 10 1 2 3 7
10 2 2 10 1 2 7 6
11 2 2 10 1 3 4 8
12 2 2 10 1 3 8 7
13 2 2 10 1 5 6 10
14 2 2 10 1 5 10 9
15 2 2 10 1 6 7 11
16 2 2 10 1 6 11 10
17 2 2 10 1 7 8 12
18 2 2 10 1 7 12 11
$EndElements
"""

# the unit square split at its centre (node 5), which is a physical point "anchor"
MSH41 = """$MeshFormat
4.1 0 8
$EndMeshFormat
$PhysicalNames
4
0 5 "anchor"
1 1 "wall"
1 2 "inlet"
2 10 "fluid"
$EndPhysicalNames
$Entities
5 4 1 0
1 0 0 0 0
2 1 0 0 0
3 1 1 0 0
4 0 1 0 0
5 0.5 0.5 0 1 5
1 0 0 0 1 0 0 1 1 2 1 -2
2 1 0 0 1 1 0 0 2 2 -3
3 0 1 0 1 1 0 0 2 3 -4
4 0 0 0 0 1 0 1 2 2 4 -1
1 0 0 0 1 1 0 1 10 4 1 2 3 4
$EndEntities
$Nodes
5 5 1 5
0 1 0 1
1
0 0 0
0 2 0 1
2
1 0 0
0 3 0 1
3
1 1 0
0 4 0 1
4
0 1 0
0 5 0 1
5
0.5 0.5 0
$EndNodes
$Elements
4 7 1 7
1 1 1 1
1 1 2
1 4 1 1
2 4 1
0 5 15 1
3 5
2 1 2 4
4 1 2 5
5 2 3 5
6 3 4 5
7 4 1 5
$EndElements
"""


def test_gmsh22_physical_groups(tmp_path):
    p = tmp_path / "groups.msh"
    p.write_text(MSH22)
    plain = gio.read(p)
    assert isinstance(plain, TriMesh) and plain.n_cells == 12 and plain.n_nodes == 12
    assert list(np.flatnonzero(plain.movable)) == [5, 6]       # the interior nodes
    for groups in (("baffle",), (3,), ("wall", "baffle"), ["inlet", 3]):
        got = gio.read(p, fixed_groups=groups)
        assert list(np.flatnonzero(got.movable)) == [6], groups   # node 6 (1-based) fixed
    # a boundary group changes nothing: the edge boundary is always fixed
    assert np.array_equal(gio.read(p, fixed_groups="wall").fixed, plain.fixed)
    assert gio.read(p, fixed_groups=("fluid",)).fixed.all()     # a named surface group
    with pytest.raises(GridError, match="no physical group named 'outlet'.*'baffle'"):
        gio.read(p, fixed_groups=("outlet",))
    with pytest.raises(GridError, match="dimension below 2 have physical tag 10"):
        gio.read(p, fixed_groups=(10,))                         # ints: lower dims only
    with pytest.raises(GridError, match="names or integer"):
        gio.read(p, fixed_groups=(1.5,))
    with pytest.raises(GridError, match="not both"):
        gio.read(p, fixed=np.ones(12, bool), fixed_groups=("wall",))
    # data and groups together; a file without physical tags
    gio.write(tmp_path / "plain.vtu", plain)
    with pytest.raises(GridError, match="physical tags"):
        gio.read(tmp_path / "plain.vtu", fixed_groups=("wall",))


def test_gmsh41_physical_groups(tmp_path):
    p = tmp_path / "g41.msh"
    p.write_text(MSH41)
    plain = gio.read(p)
    assert plain.n_cells == 4 and list(np.flatnonzero(plain.movable)) == [4]
    assert gio.read(p, fixed_groups=("anchor",)).fixed.all()
    assert gio.read(p, fixed_groups=(5,)).fixed.all()
    assert np.array_equal(gio.read(p, fixed_groups=("wall", "inlet")).fixed, plain.fixed)


def test_groups_on_top_of_a_stored_mask(tmp_path):
    p = tmp_path / "groups.msh"
    p.write_text(MSH22)
    mesh = gio.read(p)
    fixed = mesh.fixed.copy()
    fixed[6] = True
    q = tmp_path / "masked.msh"
    # gridjax's own file with the mask, plus the physical lines of the original
    m = meshio.read(p)
    # (Python floats: meshio's ASCII Gmsh writer reprs NumPy 2 scalars as 'np.float64(1.0)')
    m.point_data["fixed"] = np.array(fixed.astype(float).tolist(), dtype=object)
    meshio.write(q, m, file_format="gmsh22", binary=False)
    assert np.array_equal(gio.read(q).fixed, fixed)
    assert gio.read(q, fixed_groups=("baffle",)).fixed.all()


# -- mixed meshes, bad files ----------------------------------------------------------
def test_foreign_mixed_file_reads_as_mixed_mesh_quads_first(tmp_path):
    quad = wavy()
    tri = TriMesh.from_quads(wavy())
    pts3 = np.c_[quad.points, np.zeros(quad.n_nodes)]
    # blocks triangle, quad, triangle (as another tool may write them), with data; the
    # triangles are halves of quads 16-19 and 3-4, next to the three quads 0-2
    blocks = [("triangle", tri.cells[-4:]), ("quad", quad.cells[:3]),
              ("triangle", tri.cells[3:5])]
    lab = [np.array([10., 11, 12, 13]), np.array([0., 1, 2]), np.array([20., 21])]
    for name, kw in (("mixed.vtu", {}), ("mixed.msh", {"file_format": "gmsh22",
                                                        "binary": True})):
        cd = {"lab": lab}
        if kw:
            cd.update({"gmsh:physical": [np.ones(len(c), int) for _, c in blocks],
                       "gmsh:geometrical": [np.ones(len(c), int) for _, c in blocks]})
        meshio.write(tmp_path / name, meshio.Mesh(pts3, blocks, cell_data=cd), **kw)
        back, _, cd2 = gio.read(tmp_path / name, return_data=True)
        assert isinstance(back, MixedMesh) and (back.n_cells, back.n_quads) == (9, 3)
        assert np.array_equal(back.quads, quad.cells[:3])
        if name.endswith("vtu"):            # block order kept, quads moved first
            assert np.array_equal(back.triangles, np.r_[tri.cells[-4:], tri.cells[3:5]])
            assert np.array_equal(cd2["lab"], [0, 1, 2, 10, 11, 12, 13, 20, 21])
        else:                               # Gmsh 2.2: meshio groups by type
            assert np.array_equal(np.sort(cd2["lab"][3:]), [10, 11, 12, 13, 20, 21])
    # other mixes of area cells are still refused
    meshio.write(tmp_path / "poly.vtu", meshio.Mesh(
        pts3, [("quad", quad.cells[:3]), ("polygon", np.array([[0, 1, 2, 8, 7]]))]))
    with pytest.raises(UnsupportedMeshError,
                       match=r"mix of cell types is not supported.*1 polygon and 3 quad"):
        gio.read(tmp_path / "poly.vtu")


def _reads_as_bad(path, fmt=None):
    with pytest.raises(GridError) as info:
        gio.read(path, file_format=fmt)
    return info.value


def _section_boundary(data: bytes, k: int) -> bool:
    """A cut gridjax.io cannot detect (module docstring): right after a Gmsh
    ``$End...`` line or right before a legacy VTK ``POINT_DATA``/``CELL_DATA``."""
    cut, rest = data[:k], data[k:]
    last = cut.rstrip(b"\n").rsplit(b"\n", 1)[-1]
    return cut.endswith(b"\n") and (last.startswith(b"$End")
                                    or rest.startswith((b"POINT_DATA", b"CELL_DATA")))


@pytest.mark.parametrize("suffix,fmt,binary", [
    ("vtu", None, None), ("vtu", None, False), ("vtk", None, None), ("vtk", None, False),
    ("vtk", "vtk42", None), ("msh", "gmsh22", False), ("msh", "gmsh22", True),
    ("msh", None, False), ("msh", None, True),
    pytest.param("xdmf", None, None, marks=needs_h5py)])
def test_truncated_files_raise_mesh_file_error(tmp_path, suffix, fmt, binary):
    mesh = TriMesh.from_quads(wavy())
    good = tmp_path / f"good.{suffix}"
    gio.write(good, mesh, {"u": np.arange(mesh.n_nodes) / 3},
              {"q": np.arange(mesh.n_cells) / 7}, file_format=fmt, binary=binary)
    data = good.read_bytes()
    bad = tmp_path / f"cut.{suffix}"
    undetected = 0
    for frac in np.linspace(0, 0.97, 25):
        k = int(len(data) * frac)
        bad.write_bytes(data[:k])
        try:
            gio.read(bad, file_format=fmt)
        except MeshFileError as err:
            assert str(bad) in str(err)
        else:
            assert suffix in ("msh", "vtk") and _section_boundary(data, k), frac
            undetected += 1
    assert undetected <= 1
    if suffix == "xdmf":
        h5 = tmp_path / "good.h5"
        h5_data = h5.read_bytes()
        h5.write_bytes(h5_data[: len(h5_data) // 2])
        assert isinstance(_reads_as_bad(good), MeshFileError)
        h5.unlink()
        assert isinstance(_reads_as_bad(good), MeshFileError)   # missing side file


@pytest.mark.parametrize("suffix", ["vtu", "vtk", "msh", "obj",
                                    pytest.param("xdmf", marks=needs_h5py)])
def test_garbage_and_empty_files(tmp_path, suffix):
    p = tmp_path / f"junk.{suffix}"
    for content in (b"", b"this is not a mesh\n", bytes(range(256)) * 8,
                    b"<?xml version='1.0'?><VTKFile></VTKFile>"):
        p.write_bytes(content)
        err = _reads_as_bad(p)
        assert isinstance(err, (MeshFileError, EmptyMeshError)), (content[:20], err)


def test_paths_and_extensions(tmp_path):
    with pytest.raises(gio.MeshFileNotFoundError) as info:
        gio.read(tmp_path / "nope.vtu")
    assert isinstance(info.value, FileNotFoundError) and isinstance(info.value, GridError)
    assert info.value.filename == str(tmp_path / "nope.vtu")
    (tmp_path / "dir.vtu").mkdir()
    with pytest.raises(MeshFileError, match="directory"):
        gio.read(tmp_path / "dir.vtu")
    for name in ("mesh.foo", "noext"):
        (tmp_path / name).write_text("x")
        with pytest.raises(MeshFileError, match="unknown mesh file format"):
            gio.read(tmp_path / name)
    with pytest.raises(MeshFileError, match="unknown mesh file format.*file_format="):
        gio.write(tmp_path / "w.foo", wavy())
    assert not (tmp_path / "w.foo").exists()
    with pytest.raises(gio.MeshFileNotFoundError, match="no such directory"):
        gio.write(tmp_path / "missing" / "m.vtu", wavy())
    # the format can be named when the extension does not tell
    gio.write(tmp_path / "mesh.dat", wavy(), file_format="vtu")
    assert gio.read(tmp_path / "mesh.dat", file_format="vtu").shape == wavy().shape
    with pytest.raises(MeshFileError):
        gio.read(tmp_path / "mesh.dat", file_format="no-such-format")


def test_nan_coordinates_and_bad_cells_in_files(tmp_path):
    quad = wavy()
    pts3 = np.c_[quad.points, np.zeros(quad.n_nodes)]
    pts3[3, 0] = np.nan
    p = tmp_path / "nan.vtu"
    meshio.write(p, meshio.Mesh(pts3, [("quad", quad.cells)]))
    with pytest.raises(NonFiniteError, match=r"nan\.vtu: node 3 has non-finite"):
        gio.read(p)
    q = tmp_path / "nan.msh"
    q.write_text(MSH22.replace("\n7 2 1 0\n", "\n7 nan 1 0\n"))
    with pytest.raises(NonFiniteError, match="node 6"):
        gio.read(q)
    r = tmp_path / "z.msh"                     # NaN in z is reported as such too
    r.write_text(MSH22.replace("\n7 2 1 0\n", "\n7 2 1 nan\n"))
    with pytest.raises(NonFiniteError, match="node 6"):
        gio.read(r)
    cellsbad = quad.cells.copy()
    cellsbad[2, 1] = cellsbad[2, 0]
    s = tmp_path / "rep.vtu"
    meshio.write(s, meshio.Mesh(np.c_[quad.points, np.zeros(quad.n_nodes)],
                                [("quad", cellsbad)]))
    with pytest.raises(CellIndexError, match=r"rep\.vtu: cell 2 repeats"):
        gio.read(s)
    e = tmp_path / "nocells.vtk"
    meshio.write(e, meshio.Mesh(np.c_[quad.points, np.zeros(quad.n_nodes)], []))
    with pytest.raises(GridError):
        gio.read(e)


def test_gmsh_sliding_groups_feed_the_boundary_methods(tmp_path):
    """A Gmsh physical group marks boundary nodes that slide (issue: fixed or
    sliding boundaries from physical groups): only the bottom side moves, along
    y = 0, when the grid adapts to a front across it."""
    import jax.numpy as jnp
    import meshio
    import gridjax as gj
    n = 9
    m = gj.domains.structured("square", shape=(n, n))
    bottom = np.arange(n)                               # n(i, 1): the side y = 0
    lines = np.stack([bottom[:-1], bottom[1:]], 1)
    p = tmp_path / "slide.msh"
    meshio.write(p, meshio.Mesh(
        np.c_[m.points, np.zeros(m.n_nodes)], [("quad", m.cells), ("line", lines)],
        cell_data={"gmsh:physical": [np.full(m.n_cells, 2), np.full(len(lines), 1)],
                   "gmsh:geometrical": [np.full(m.n_cells, 1), np.full(len(lines), 1)]},
        field_data={"bottom": np.array([1, 1]), "fluid": np.array([2, 2])}),
        file_format="gmsh22", binary=False)
    mesh, pd, _ = gio.read(p, sliding_groups=["bottom"], return_data=True)
    assert list(np.flatnonzero(pd["sliding"])) == list(bottom)
    assert mesh.fixed[bottom].all()                     # boundary nodes stay "fixed"
    b = gj.boundary.from_mesh(mesh, sliding=pd["sliding"]).with_method("constrained")
    assert [list(s.sliding) for s in b.segments] == [list(bottom[1:-1])]
    f = lambda x: jnp.tanh(8 * (x[:, 0] - 0.4))        # noqa: E731
    res = gj.optimize(mesh, gj.functionals.adaptive(f, 0.5), boundary=b, tol=1e-7,
                      max_iter=3000)
    assert gj.is_unfolded(res.mesh)
    moved = np.abs(res.mesh.points - mesh.points).max(axis=1)
    others = np.setdiff1d(mesh.boundary_nodes(), bottom)
    assert moved[others].max() == 0.0                   # the rest of the boundary is fixed
    assert moved[bottom[1:-1]].max() > 0.02             # the bottom nodes slid ...
    assert np.abs(res.mesh.points[bottom, 1]).max() < 1e-12   # ... along y = 0
    with pytest.raises(GridError, match="not on the boundary"):
        inner = np.array([[n + 1, n + 2]])              # an interior edge as a group
        q = tmp_path / "bad.msh"
        meshio.write(q, meshio.Mesh(
            np.c_[m.points, np.zeros(m.n_nodes)], [("quad", m.cells), ("line", inner)],
            cell_data={"gmsh:physical": [np.full(m.n_cells, 2), np.full(1, 1)],
                       "gmsh:geometrical": [np.full(m.n_cells, 1), np.full(1, 1)]},
            field_data={"inner": np.array([1, 1]), "fluid": np.array([2, 2])}),
            file_format="gmsh22", binary=False)
        gio.read(q, sliding_groups=["inner"])


@pytest.mark.parametrize("kind", list(MESHES))
def test_meshio_in_memory_round_trip_is_exact(kind):
    """to_meshio / from_meshio: the same mesh, mask, shape and data, bit for bit,
    without a file (points stay (n, d); the reserved fields are bookkeeping)."""
    rng = np.random.default_rng(2)
    mesh = MESHES[kind]()
    fixed = mesh.fixed.copy()
    fixed[mesh.n_nodes // 2] = True
    mesh = type(mesh)(mesh.points + 1e-3 * rng.standard_normal(mesh.points.shape),
                      mesh.cells, fixed=fixed, shape=mesh.shape)
    pd = {"control": rng.random((mesh.n_nodes, mesh.dim)),
          "label": rng.integers(-9, 9, mesh.n_nodes).astype(np.int8)}
    cd = {"region": rng.integers(0, 4, mesh.n_cells)}
    m = gio.to_meshio(mesh, pd, cd, quality=True)
    assert m.points.shape == mesh.points.shape and "fixed" in m.point_data
    back, pd2, cd2 = gio.from_meshio(m, return_data=True)
    assert type(back) is type(mesh) and back.shape == mesh.shape
    assert back.points.tobytes() == mesh.points.tobytes()
    assert np.array_equal(back.cells, mesh.cells) and np.array_equal(back.fixed, fixed)
    for k in pd:
        same_bits(pd2[k], pd[k], True)
    for k, v in dict(cd, **gio.standard_cell_data(mesh)).items():
        same_bits(cd2[k], v, True)
    with pytest.raises(GridError, match="meshio.Mesh"):
        gio.from_meshio(mesh)


def test_gmsh22_cell_data_fix_is_contained():
    """gridjax.io's fix for meshio's Gmsh 2.2 element-data split (io.py,
    ``_gmsh22_cell_data_fix``): the split it installs cuts at the block lengths,
    the bug check tells the two splitters apart, the fix is active only inside
    the context and only for Gmsh, and meshio's function is back afterwards."""
    from meshio.gmsh import _gmsh22 as mod

    from gridjax.io import _gmsh22_cell_data_fix, _gmsh22_splits_wrongly, _split_by_blocks
    blocks = [("triangle", np.zeros((4, 3), int)), ("quad", np.zeros((2, 4), int)),
              ("triangle", np.zeros((1, 3), int))]
    parts = _split_by_blocks(blocks, {"x": np.arange(7.0)})["x"]
    assert [p.tolist() for p in parts] == [[0, 1, 2, 3], [4, 5], [6]]
    assert not _gmsh22_splits_wrongly(_split_by_blocks)
    # a splitter that counts the tuples' entries (2 each) -- meshio 5.3's bug
    wrong = lambda cells, raw: {k: np.split(v, np.cumsum([len(c) for c in cells])[:-1])  # noqa: E731
                                for k, v in raw.items()}
    assert _gmsh22_splits_wrongly(wrong)
    orig = mod.cell_data_from_raw
    with _gmsh22_cell_data_fix("vtu"):
        assert mod.cell_data_from_raw is orig
    with _gmsh22_cell_data_fix("gmsh"):
        assert not _gmsh22_splits_wrongly(mod.cell_data_from_raw)
        assert mod.cell_data_from_raw is (orig if not _gmsh22_splits_wrongly(orig)
                                          else _split_by_blocks)
    assert mod.cell_data_from_raw is orig


@pytest.mark.parametrize("value", [0.5, np.nan, 7.0, -3.2])
def test_fixed_point_data_must_be_a_mask(tmp_path, value):
    """A file's 'fixed' point data is a 0/1 mask; another value (it became True)
    is a MeshFileError naming the node."""
    m = wavy()
    f = m.fixed.astype(np.float64)
    f[3] = value
    meshio.write(tmp_path / "m.vtu", meshio.Mesh(np.c_[m.points, np.zeros(m.n_nodes)],
                                                [("quad", m.cells)], point_data={"fixed": f}))
    with pytest.raises(MeshFileError, match="'fixed' must be 0 or 1, node 3"):
        gio.read(tmp_path / "m.vtu")



def test_group_options_and_malformed_meshio_meshes_are_named(tmp_path):
    """An empty fixed_groups and a sliding_groups on a file without physical tags
    name the option given (the second named fixed_groups); a meshio.Mesh of string
    points or without cells is a MeshFileError (was a raw TypeError)."""
    m = wavy()
    path = tmp_path / "m.msh"
    meshio.write(path, meshio.Mesh(np.c_[m.points, np.zeros(m.n_nodes)], [("quad", m.cells)]),
                 file_format="gmsh22", binary=False)
    with pytest.raises(GridError, match="fixed_groups is empty"):
        gio.read(path, fixed_groups=[])
    pts = np.c_[m.points, np.zeros(m.n_nodes)]
    meshio.write(tmp_path / "m.vtu", meshio.Mesh(pts, [("quad", m.cells)]))
    with pytest.raises(GridError, match="sliding_groups needs a Gmsh file"):
        gio.read(tmp_path / "m.vtu", sliding_groups=["walls"])
    with pytest.raises(MeshFileError, match="real numbers"):
        gio.from_meshio(meshio.Mesh(pts.astype(str), [("quad", m.cells)]))
    bare = meshio.Mesh(pts, [("quad", m.cells)])
    bare.cells = None
    with pytest.raises(MeshFileError, match="needs points and cells"):
        gio.from_meshio(bare)
