"""Boundary elements and Gmsh physical groups survive read -> optimise -> write
(gridjax.io_groups), and the scikit-fem converter (gridjax.interop) puts them
to work as named boundaries."""
from __future__ import annotations

import numpy as np
import pytest

import gridjax as gj

meshio = pytest.importorskip("meshio")

NAMES = {"domain": (5, 2), "walls": (1, 1), "lid": (2, 1), "corner": (7, 0)}


def _file_mesh(ni=7, nj=5):
    """A perturbed structured quad grid with its four sides as line elements:
    bottom, left, right = 'walls' (1), top = 'lid' (2), the top right corner a
    physical point 'corner' (7), the quads 'domain' (5)."""
    g = np.stack(np.meshgrid(np.linspace(0, 2, ni), np.linspace(0, 1, nj),
                             indexing="ij"), -1)
    g[1:-1, 1:-1] += 0.04 * np.sin(5 * g[1:-1, 1:-1, ::-1])
    mesh = gj.QuadMesh.structured(g)
    n = lambda i, j: i + j * ni                       # noqa: E731 (book's (3.4), 0-based)
    bottom = [[n(i, 0), n(i + 1, 0)] for i in range(ni - 1)]
    right = [[n(ni - 1, j), n(ni - 1, j + 1)] for j in range(nj - 1)]
    top = [[n(i + 1, nj - 1), n(i, nj - 1)] for i in range(ni - 1)]
    left = [[n(0, j + 1), n(0, j)] for j in range(nj - 1)]
    walls, lid = np.array(bottom + right + left), np.array(top)
    pts = np.c_[mesh.points, np.zeros(mesh.n_nodes)]
    # Gmsh 4.1 wants each node's entity: interior (2, 1), sides (1, tag), corner (0, 1)
    dim_tags = np.tile([2, 1], (mesh.n_nodes, 1))
    dim_tags[np.unique(walls)] = (1, 1)
    dim_tags[np.unique(lid)] = (1, 2)
    dim_tags[n(ni - 1, nj - 1)] = (0, 1)
    # one block per entity: meshio's Gmsh 4.1 writer tags entities block by block
    w, lt = np.ones(len(walls), int), np.full(len(lid), 2)
    m = meshio.Mesh(pts, [("quad", mesh.cells), ("line", walls), ("line", lid),
                          ("vertex", np.array([[n(ni - 1, nj - 1)]]))],
                    cell_data={"gmsh:physical": [np.full(mesh.n_cells, 5), w, lt, np.array([7])],
                               "gmsh:geometrical": [np.ones(mesh.n_cells, int), w, lt,
                                                    np.array([1])]},
                    field_data={k: np.array(v) for k, v in NAMES.items()},
                    point_data={"gmsh:dim_tags": dim_tags})
    return mesh, m, {"walls": np.unique(walls), "lid": np.unique(lid),
                     "corner": np.array([n(ni - 1, nj - 1)])}


def _by_coordinates(mesh, nodes):
    return {tuple(np.round(p, 12)) for p in np.asarray(mesh.points)[nodes]}


@pytest.mark.parametrize("fmt", ["gmsh22", "gmsh", "vtu"])
def test_groups_survive_read_optimise_write(tmp_path, fmt):
    mesh, m, expect = _file_mesh()
    src = tmp_path / ("in.vtu" if fmt == "vtu" else "in.msh")
    meshio.write(src, m, file_format=fmt, **({} if fmt == "vtu" else {"binary": False}))
    got, groups = gj.io.read(src, return_groups=True)
    # Gmsh 4.1 lists nodes entity by entity: that file's mesh comes back renumbered
    # (the same points and cells); Gmsh 2.2 and VTU keep the order
    renumbered = fmt == "gmsh"
    if renumbered:
        assert _by_coordinates(got, np.arange(got.n_nodes)) == \
            _by_coordinates(mesh, np.arange(mesh.n_nodes))
    else:
        np.testing.assert_array_equal(got.points, mesh.points)
    assert np.all(groups.cell_tags == 5)
    named = fmt != "vtu"                              # VTU has no field data
    if named:
        assert groups.names == NAMES
        for name, nodes in expect.items():
            assert _by_coordinates(got, groups.nodes(name)) == _by_coordinates(mesh, nodes)
    res = gj.optimize(got, solver="newton", tol=1e-10)
    assert res.converged
    out = tmp_path / ("out.vtu" if fmt == "vtu" else "out.msh")
    gj.io.write(out, res.mesh, groups=groups, file_format=fmt)
    back, g2 = gj.io.read(out, return_groups=True)
    # gridjax's own files keep the node order in every format (Gmsh 4.1: through
    # the gridjax:node point data), so the groups are the same node ids
    np.testing.assert_array_equal(back.points, res.mesh.points)
    np.testing.assert_array_equal(back.cells, res.mesh.cells)
    np.testing.assert_array_equal(back.fixed, res.mesh.fixed)
    assert np.all(g2.cell_tags == 5)
    if named:
        assert g2.names == NAMES
        for name in expect:
            np.testing.assert_array_equal(g2.nodes(name), groups.nodes(name))
    else:
        tags = {int(t) for _, _, tg in g2.blocks for t in np.unique(tg)}
        assert tags == {1, 2, 7}
    # and meshio, what solvers read Gmsh files with, sees every group and name
    raw = meshio.read(out)
    assert {int(t) for a in raw.cell_data["gmsh:physical"] for t in np.unique(a)} == \
        {1, 2, 5, 7}
    if named:
        assert {k: tuple(int(x) for x in v) for k, v in raw.field_data.items()} == NAMES


def test_groups_from_meshio_in_memory_and_bad_groups():
    mesh, m, expect = _file_mesh()
    got, groups = gj.io.from_meshio(m, return_groups=True)
    np.testing.assert_array_equal(groups.nodes("lid"), expect["lid"])
    mm = gj.io.to_meshio(got, groups=groups)
    assert {c.type for c in mm.cells} == {"quad", "line", "vertex"}
    assert set(mm.cell_sets) >= set(NAMES)
    small = gj.QuadMesh.structured(np.stack(np.meshgrid(np.linspace(0, 1, 3),
                                                        np.linspace(0, 1, 3),
                                                        indexing="ij"), -1))
    with pytest.raises(gj.errors.ShapeError, match="cell tags"):
        gj.io.to_meshio(small, groups=groups)
    with pytest.raises(KeyError, match="named"):
        groups.nodes("inlet")


def test_cli_smooth_keeps_every_physical_group(tmp_path):
    """gridjax smooth IN.msh OUT.msh on a Gmsh file with boundary lines and named
    groups: OUT has every group, name and boundary element of IN."""
    from gridjax.cli import main

    mesh, m, expect = _file_mesh()
    src, out = tmp_path / "in.msh", tmp_path / "out.msh"
    meshio.write(src, m, file_format="gmsh22", binary=False)
    assert main(["smooth", str(src), str(out), "--quiet", "--solver", "newton"]) == 0
    back, groups = gj.io.read(out, return_groups=True)
    assert groups.names == NAMES and np.all(groups.cell_tags == 5)
    for name, nodes in expect.items():
        np.testing.assert_array_equal(groups.nodes(name), nodes)
    raw_in, raw_out = meshio.read(src), meshio.read(out)
    def count(r):                                  # elements per type
        out = {}
        for c in r.cells:
            out[c.type] = out.get(c.type, 0) + len(c.data)
        return out

    assert count(raw_in) == count(raw_out) == {"quad": 24, "line": 20, "vertex": 1}
    assert not np.array_equal(back.points, mesh.points)                    # it did smooth


def test_scikit_fem_solves_poisson_on_the_optimised_grid_with_its_groups():
    """The optimised grid and its groups in scikit-fem: -div grad u = 1 with u = 0
    on 'walls' and u = 1 on 'lid', Q1 elements.  scikit-fem's solution equals
    gj.fem's standard FEM (11.4) with 2x2 Gauss quadrature on the same grid (the
    same discrete problem), and 'walls' / 'lid' arrive as named boundaries."""
    skfem = pytest.importorskip("skfem")
    from skfem.helpers import dot, grad

    from gridjax.interop import to_skfem

    mesh, m, expect = _file_mesh(9, 6)
    got, groups = gj.io.from_meshio(m, return_groups=True)
    smooth = gj.optimize(got, solver="newton", tol=1e-10).mesh
    sk = to_skfem(smooth, groups)
    assert set(sk.boundaries) >= {"walls", "lid"}
    basis = skfem.Basis(sk, skfem.ElementQuad1())

    @skfem.BilinearForm
    def laplace(u, v, _):
        return dot(grad(u), grad(v))

    @skfem.LinearForm
    def one(v, _):
        return 1.0 * v

    A, b = laplace.assemble(basis), one.assemble(basis)
    x = np.zeros(basis.N)
    lid = basis.get_dofs("lid").all()
    x[lid] = 1.0
    walls = basis.get_dofs("walls").all()
    D = np.union1d(lid, walls)
    u_sk = skfem.solve(*skfem.condense(A, b, x=x, D=D))
    # scikit-fem's dofs of Q1 are the mesh nodes, in gridjax's order
    np.testing.assert_array_equal(sk.p.T, smooth.points)
    # gj.fem: every boundary node is Dirichlet; the same values (corner nodes of the
    # lid belong to 'walls' too: u = 1 wins there as in skfem's x)
    g = np.zeros(smooth.n_nodes)
    g[expect["lid"]] = 1.0
    u_gj = np.asarray(gj.fem.solve(smooth, r=1.0, f=1.0, boundary=g, quadrature="gauss"))
    np.testing.assert_allclose(u_sk, u_gj, rtol=0, atol=1e-12)
    assert 0.0 < u_sk[~smooth.fixed].min() and u_sk.max() <= 1.0 + 1e-12
