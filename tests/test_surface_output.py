"""Output of grids on surfaces (chapter 6) in 3D: quality measures taken on the
surface, files written in space with the parameters u, v, 3D pictures, and the
``gridjax surface`` command.

Exact references: a plane r = o + s (u e1 + v e2) with orthonormal e1, e2 is
the parameter plane turned and scaled (angles, 1/e, aspect ratio, skewness,
orthogonality, conformality unchanged; areas times s^2); a uniform (u, v) grid
on the cylinder r = (R cos u, R sin u, v) has plane rectangular cells of sides
a = 2 R sin(du/2) (the chord) and b = dv, so area a b, angles 90 and shape
1/e = 2 a b / (a^2 + b^2).
"""
import json

import numpy as np
import pytest

import gridjax as gj
from gridjax import quality as Q
from gridjax.cli import main

S = gj.surfaces
GEOMETRIC = ("min_angle", "max_angle", "shape", "aspect_ratio", "skewness", "orthogonality",
             "conformality", "warping", "size_ratio")


def wavy_params(n=7, amp=0.25, seed=3):
    """A unit-square parameter grid with its interior nodes moved (unfolded)."""
    g = np.stack(np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n), indexing="ij"), -1)
    m = gj.QuadMesh.structured(g)
    p = m.points.copy()
    rng = np.random.default_rng(seed)
    p[m.movable] += amp / (n - 1) * rng.uniform(-1, 1, (int(m.movable.sum()), 2))
    m = m.with_points(p)
    assert gj.is_unfolded(m)
    return m


def on(surface, planar):
    return S.on(surface, planar)


_SADDLE = {}


def saddle_grid():
    """The 7 x 7 start grid on the saddle (built once: the arc-length start costs
    seconds of JAX compilation)."""
    if not _SADDLE:
        _SADDLE["m"] = S.structured(S.saddle(), (7, 7))
    return _SADDLE["m"]


def folded_saddle():
    m = saddle_grid()
    g = m.points.reshape(7, 7, 2).copy()
    g[3, 3] = g[4, 4] + 0.05                              # drag a node over a neighbour
    return m.with_points(g.reshape(-1, 2))


def assert_same_measures(a, b, angle_atol=1e-10, rtol=1e-12):
    assert set(a) == set(b)
    for name in b:
        x, y = a[name], b[name]
        atol = angle_atol if name.endswith("angle") else rtol
        np.testing.assert_allclose(x, y, rtol=rtol, atol=atol, err_msg=name)


# -- quality on the surface ------------------------------------------------------
@pytest.mark.parametrize("cells", ["quad", "triangle"])
def test_plane_xy_equals_planar(cells):
    planar = wavy_params()
    if cells == "triangle":
        planar = gj.TriMesh.from_quads(planar)
    m = on(S.plane(), planar)
    assert isinstance(m, gj.SurfaceMesh)
    assert_same_measures(Q.measures(m), Q.measures(planar), angle_atol=1e-12)
    np.testing.assert_allclose(Q.cell_areas(m), Q.cell_areas(planar), rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(Q.angles(m), Q.angles(planar), atol=1e-12)


def rotation(seed=0):
    q, _ = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))
    return q


@pytest.mark.parametrize("s,mirror", [(2.5, False), (0.3, True)])
def test_turned_and_scaled_plane(s, mirror):
    """r = o + s (u e1 + v e2), e1, e2 orthonormal in a random direction (mirror:
    a left-handed pair, the normal flipped): every dimensionless measure is the
    planar one, the areas are s^2 times the planar ones."""
    R = rotation(1)
    e1, e2 = s * R[:, 0], s * R[:, 1] * (-1 if mirror else 1)
    surf = S.plane(origin=(1.0, -2.0, 0.5), e1=e1, e2=e2)
    for planar in (wavy_params(), gj.TriMesh.from_quads(wavy_params())):
        m = on(surf, planar)
        assert_same_measures(Q.measures(m), Q.measures(planar))
        np.testing.assert_allclose(Q.cell_areas(m), s ** 2 * Q.cell_areas(planar),
                                   rtol=1e-12)
        rep = Q.report(m)
        assert rep["surface"] == "plane"
        assert rep["area"] == pytest.approx(s ** 2, rel=1e-12)      # the unit square


def uniform_cylinder(R=1.7, angle=1.2, height=0.9, n=(9, 5)):
    surf = S.cylinder(radius=R, angle=angle, height=height)
    g = np.stack(np.meshgrid(np.linspace(0, angle, n[0]), np.linspace(0, height, n[1]),
                             indexing="ij"), -1)
    m = gj.QuadMesh.structured(g)
    return S.SurfaceMesh(surf, m.points, m.cells, shape=m.shape), surf


def test_cylinder_cells_are_chord_rectangles():
    R, angle, height, n = 1.7, 1.2, 0.9, (9, 5)
    m, _ = uniform_cylinder(R, angle, height, n)
    du, dv = angle / (n[0] - 1), height / (n[1] - 1)
    a, b = 2 * R * np.sin(du / 2), dv                  # chord x height
    area = Q.cell_areas(m)
    np.testing.assert_allclose(area, a * b, rtol=1e-12)
    # R du dv times the chord correction sin(du/2)/(du/2)
    np.testing.assert_allclose(area, R * du * dv * np.sin(du / 2) / (du / 2), rtol=1e-12)
    ms = Q.measures(m)
    np.testing.assert_allclose(Q.angles(m), 90.0, atol=1e-12)
    np.testing.assert_allclose(ms["shape"], 2 * a * b / (a * a + b * b), rtol=1e-12)
    np.testing.assert_allclose(ms["conformality"], (a * a + b * b) / (2 * a * b), rtol=1e-12)
    np.testing.assert_allclose(ms["aspect_ratio"], max(a, b) / min(a, b), rtol=1e-12)
    np.testing.assert_allclose(ms["skewness"], 0.0, atol=1e-15)
    np.testing.assert_allclose(ms["orthogonality"], 0.0, atol=1e-12)
    np.testing.assert_allclose(ms["warping"], 0.0, atol=1e-7)     # plane cells
    np.testing.assert_allclose(ms["size_ratio"], 1.0, rtol=1e-12)
    # the planar measures of the same (u, v) grid are different: du != chord
    assert abs(Q.shape(m.planar())[0] - ms["shape"][0]) > 1e-3
    # triangles: half the rectangle each, the right angle and two others
    t = S.on(m.surface, gj.TriMesh.from_quads(m.planar()))
    np.testing.assert_allclose(Q.cell_areas(t), a * b / 2, rtol=1e-12)
    np.testing.assert_allclose(Q.max_angle(t), 90.0, atol=1e-10)
    lo = np.degrees(np.arctan(min(a, b) / max(a, b)))
    np.testing.assert_allclose(Q.min_angle(t), lo, atol=1e-10)


def test_sphere_octant_area_converges_to_second_order():
    err = [np.pi / 2 - Q.cell_areas(S.octant_grid(n=n)).sum() for n in (9, 17)]
    assert 0 < err[1] < err[0] < 0.004          # 0.2 % at n = 9
    assert 3.5 < err[0] / err[1] < 4.5


def test_folds_are_those_of_the_parameter_plane():
    f = folded_saddle()
    bad = gj.folded_cells(f)
    assert bad.size and np.array_equal(bad, gj.folded_cells(f.planar()))
    ms = Q.measures(f)
    assert (ms["shape"][bad] == 0).all() and np.isinf(ms["conformality"][bad]).all()
    ok = np.setdiff1d(np.arange(f.n_cells), bad)
    assert (ms["shape"][ok] > 0).all() and np.isfinite(ms["conformality"][ok]).all()
    # a folded corner (J_k < 0 in (u, v)) has an angle above 180 on the surface
    jk = gj.corner_jacobians(f)
    assert (Q.angles(f)[jk < 0] > 180).all() and (Q.angles(f)[jk > 0] < 180).all()
    assert (Q.cell_areas(f)[(jk < 0).all(axis=1)] < 0).all()
    rep = Q.report(f)
    assert rep["folded_cells"] == bad.size and rep["folded_simplices"] == gj.count_folded(f)
    json.dumps(rep)                                       # serialisable
    text = Q.format_report(rep)
    assert "on the surface 'saddle'" in text and "(" in text
    for name in GEOMETRIC:
        assert name in text


# -- files ------------------------------------------------------------------------
@pytest.mark.parametrize("ext,binary", [("vtu", None), ("vtu", False), ("msh", None),
                                        ("msh", True), ("obj", None)])
def test_file_round_trip(tmp_path, ext, binary):
    pytest.importorskip("meshio")
    m = saddle_grid()
    path = tmp_path / f"s.{ext}"
    data = ext != "obj"
    gj.io.write(path, m, point_data={"h": np.arange(m.n_nodes) * 0.5} if data else None,
                binary=binary, quality=data)
    import meshio
    raw = meshio.read(path)
    np.testing.assert_allclose(raw.points, m.xyz, rtol=0, atol=1e-12)   # written in space
    back, pd, cd = gj.io.read(path, return_data=True)
    assert type(back) is gj.QuadMesh                    # the parameter plane
    np.testing.assert_allclose(back.points, m.points, rtol=0, atol=1e-12)   # u, v
    np.testing.assert_allclose(pd["xyz"], m.xyz, rtol=0, atol=1e-12)
    assert np.array_equal(back.cells, m.cells)
    assert "u" not in pd and "v" not in pd
    if data:
        assert back.shape == m.shape and np.array_equal(back.fixed, m.fixed)
        np.testing.assert_array_equal(pd["h"], np.arange(m.n_nodes) * 0.5)
        q = Q.measures(m)
        assert set(cd) == set(q) | {"J_min", "folded", "area"}
        for name, v in q.items():
            np.testing.assert_allclose(cd[name], v, rtol=1e-12, err_msg=name)
        np.testing.assert_allclose(cd["area"], Q.cell_areas(m), rtol=1e-12)
    # with the surface: a SurfaceMesh again
    s = gj.io.read(path, surface=m.surface)
    assert isinstance(s, gj.SurfaceMesh) and s.surface is m.surface
    np.testing.assert_allclose(s.xyz, m.xyz, rtol=0, atol=1e-12)


def test_file_details(tmp_path):
    pytest.importorskip("meshio")
    m = saddle_grid()
    p = tmp_path / "b.vtu"
    with pytest.raises(gj.GridError, match="reserved"):
        gj.io.write(p, m, point_data={"u": np.zeros(m.n_nodes)})
    gj.io.write(p, m)
    with pytest.warns(gj.errors.MeshWarning, match="differ from r"):
        gj.io.read(p, surface=S.bump())
    # in memory
    mm = gj.io.to_meshio(m, quality=True)
    np.testing.assert_array_equal(mm.points, m.xyz)
    np.testing.assert_array_equal(mm.point_data["u"], m.points[:, 0])
    back = gj.io.from_meshio(mm, surface=m.surface)
    np.testing.assert_array_equal(back.points, m.points)
    # a planar mesh may still carry data named u, v (e.g. a velocity)
    flat = m.planar()
    gj.io.write(p, flat, point_data={"u": np.ones(m.n_nodes), "v": np.zeros(m.n_nodes)})
    back, pd, _ = gj.io.read(p, return_data=True)
    np.testing.assert_array_equal(back.points, flat.points)
    np.testing.assert_array_equal(pd["u"], 1.0)
    # a grid on a plane in z = 0 reads as the planar mesh of x, y (u, v as data) ...
    pl = S.on(S.plane(e1=(2.0, 0.0, 0.0)), flat)
    gj.io.write(p, pl)
    back, pd, _ = gj.io.read(p, return_data=True)
    np.testing.assert_allclose(back.points, pl.xyz[:, :2])
    np.testing.assert_array_equal(pd["u"], flat.points[:, 0])
    # ... and as the parameter mesh with surface=
    np.testing.assert_array_equal(gj.io.read(p, surface=pl.surface).points, flat.points)


# -- pictures ---------------------------------------------------------------------
PNG = b"\x89PNG\r\n\x1a\n"


def _gid(ax, gid):
    found = [c for c in ax.collections if c.get_gid() == gid]
    assert len(found) == 1
    return found[0]


def test_plot_surface_in_3d(tmp_path):
    pytest.importorskip("matplotlib")
    m, f = saddle_grid(), folded_saddle()
    ax = gj.plot.plot_mesh(f, title="saddle")
    assert ax.name == "3d"
    path = tmp_path / "s.png"
    ax.figure.savefig(path, dpi=60)
    assert path.read_bytes()[:8] == PNG
    cells = _gid(ax, gj.plot.CELLS_GID)
    assert len(cells.get_paths()) == f.n_cells
    assert len(_gid(ax, gj.plot.FOLDED_GID).get_paths()) == gj.folded_cells(f).size > 0
    # coloured by a measure on the surface
    ax = gj.plot.plot_mesh(m, measure="shape")
    ax.figure.savefig(tmp_path / "q.png", dpi=60)
    cells = _gid(ax, gj.plot.CELLS_GID)
    assert len(cells.get_paths()) == m.n_cells
    np.testing.assert_allclose(cells.get_array(), Q.shape(m))
    ax = gj.plot.plot_quality(m, "conformality")
    ax.figure.savefig(tmp_path / "c.png", dpi=40)          # 3D polygons exist once drawn
    assert ax.name == "3d" and len(_gid(ax, gj.plot.QUALITY_GID).get_paths()) == m.n_cells
    out = gj.plot.compare(m, f, tmp_path / "c.png")
    assert (tmp_path / "c.png").read_bytes()[:8] == PNG and out == tmp_path / "c.png"
    # a planar mesh coloured by a measure, folded cells on top
    ax = gj.plot.plot_mesh(f.planar(), measure="shape")
    assert ax.name != "3d"
    _gid(ax, gj.plot.QUALITY_GID)
    assert len(_gid(ax, gj.plot.FOLDED_GID).get_paths()) == gj.folded_cells(f).size


# -- the command line ---------------------------------------------------------------
def run_main(capsys, *args):
    rc = main([str(a) for a in args])
    cap = capsys.readouterr()
    return rc, cap.out, [ln for ln in cap.err.splitlines() if ln.strip()]


def test_cli_surface(tmp_path, capsys):
    """The cylinder is developable with a constant metric, so the harmonic grid
    is uniform in (u, v) (with the curvature term too: |n_u| = 1; the solver
    run with it is left to the next test, it compiles for seconds more)."""
    pytest.importorskip("meshio")
    out, png = tmp_path / "cyl.vtu", tmp_path / "cyl.png"
    rc, text, err = run_main(capsys, "surface", "cylinder", "--shape", "7", "5",
                             "--out", out, "--png", png, "--quiet", "--tol", "1e-10")
    assert rc == 0 and not err, err
    assert "gridjax surface cylinder: 24 cells, harmonic (6.2)" in text
    assert "on the surface 'cylinder'" in text and f"wrote {out}, {png}" in text
    for name in GEOMETRIC:
        assert name in text
    assert png.read_bytes()[:8] == PNG
    back, pd, cd = gj.io.read(out, return_data=True)
    g = back.grid()
    u, v = np.linspace(0, np.pi / 2, 7), np.linspace(0, 1, 5)
    np.testing.assert_allclose(g[..., 0], u[:, None] + 0 * v, atol=1e-7)
    np.testing.assert_allclose(g[..., 1], 0 * u[:, None] + v, atol=1e-7)
    p = back.points
    np.testing.assert_allclose(pd["xyz"], np.c_[np.cos(p[:, 0]), np.sin(p[:, 0]), p[:, 1]],
                               atol=1e-12)
    np.testing.assert_allclose(cd["min_angle"], 90.0, atol=1e-5)


def test_cli_surface_curvature_and_octant(tmp_path, capsys, monkeypatch):
    """--curvature C reaches the solver as surface.replace(curvature=C); the sphere
    octant is gridded by octant_grid (the solver replaced by a stub here)."""
    seen = {}

    class Result:
        converged, iterations, message = True, 0, "converged"

    def fake(mesh, functional, **kw):
        seen.update(mesh=mesh, functional=functional, **kw)
        r = Result()
        r.mesh = mesh
        return r

    monkeypatch.setattr(gj, "optimize", fake)
    out = tmp_path / "o.obj"
    rc, text, err = run_main(capsys, "surface", "sphere_octant", "--shape", "5", "5",
                             "--curvature", "0.5", "--out", out, "--quiet")
    assert rc == 0 and not err, err
    m = seen["mesh"]
    assert m.surface.name == "sphere octant" and float(m.surface.curvature) == 0.5
    assert m.n_cells == 3 * 16 and np.array_equal(m.points, S.octant_grid(n=5).points)
    assert "curvature c = 0.5 (6.3)" in text and "on the surface 'sphere octant'" in text
    back, pd, _ = gj.io.read(out, return_data=True)        # OBJ: u, v as texture coords
    np.testing.assert_allclose(back.points, m.points, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(pd["xyz"], axis=1), 1.0, atol=1e-12)


@pytest.mark.parametrize("args,expect", [
    (["surface", "sphere"], "invalid choice: 'sphere'"),
    (["surface", "sphere_octant", "--shape", "5", "7"], "three n x n blocks"),
    (["surface", "saddle", "--curvature", "-1"], "--curvature must be a non-negative"),
    (["surface", "saddle", "--shape", "1", "5"], "at least 2 nodes"),
    (["surface", "saddle", "--out", "{dir}/x.unknownext"], "unknown mesh format"),
    (["surface", "saddle", "--png", "{dir}/no/such/x.png"], "does not exist"),
])
def test_cli_surface_bad_input(capsys, tmp_path, args, expect):
    rc, _, err = run_main(capsys, *[a.format(dir=tmp_path) for a in args])
    assert rc == 2
    assert len(err) == 1 and err[0].startswith("gridjax: error: ") and expect in err[0], err


def test_warping_of_cells_on_a_hyperbolic_paraboloid():
    """z = k u v is bilinear: the bilinear surface through a cell's four nodes is
    the surface itself, so a rectangle [u0, u0 + a] x [v0, v0 + b] has the
    warping (8.4.5) k sqrt(a b) / (1 + k^2 (u_c^2 + v_c^2))^{3/4} exactly; a
    planar mesh has 0, a triangle mesh none."""
    import jax.numpy as jnp
    k = 1.3
    surf = S.Surface(lambda p: jnp.stack([p[..., 0], p[..., 1], k * p[..., 0] * p[..., 1]], -1))
    u, v = np.array([-0.4, -0.1, 0.3, 0.35, 0.9]), np.array([-0.7, 0.0, 0.2, 0.8])
    planar = gj.QuadMesh.structured(np.stack(np.meshgrid(u, v, indexing="ij"), -1))
    m = S.on(surf, planar)
    c = planar.points[planar.cells].mean(1)
    side = planar.points[planar.cells].max(1) - planar.points[planar.cells].min(1)
    want = k * np.sqrt(side.prod(1)) / (1 + k * k * (c ** 2).sum(1)) ** 0.75
    np.testing.assert_allclose(Q.warping(m), want, rtol=1e-12)
    assert Q.report(m)["measures"]["warping"]["max"] == pytest.approx(want.max(), rel=1e-12)
    np.testing.assert_array_equal(Q.warping(planar), 0.0)
    assert "warping" not in Q.measures(gj.TriMesh.from_quads(planar))
    with pytest.raises(gj.errors.UnsupportedMeshError, match="warping"):
        Q.warping(gj.TriMesh.from_quads(planar))
