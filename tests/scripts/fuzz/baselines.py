"""Hand-written valid baseline calls for the gridjax public API.

Each entry: label -> factory returning (callable, args, kwargs).  Factories build
fresh inputs every call (a bad call cannot damage the next one)."""
import os
import numpy as np
import jax.numpy as jnp
import matplotlib
matplotlib.use("Agg")

import gridjax as gj
import gridjax.domains as D
import gridjax.boundary as BD
import gridjax.functionals as FN
import gridjax.io as IO
import gridjax.quality as Q
import gridjax.quality3d as Q3
import gridjax.surfaces as S
import gridjax.fem as FEM
import gridjax.moving as MV
import gridjax.oned as O1
import gridjax.fd as FD
import gridjax.plot as PL
import gridjax.apps.lake as LK
import gridjax.apps.free_surface as FS
import gridjax.apps.bathymetry as BA

OUT = os.path.join(os.environ.get("GRIDJAX_FUZZ_DIR", "/tmp/gridjax-fuzz"), "out")
os.makedirs(OUT, exist_ok=True)


def grid(n=4, m=None):
    m = n if m is None else m
    return np.stack(np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, m), indexing="ij"), -1)


def grid3(n=3):
    t = np.linspace(0, 1, n)
    return np.stack(np.meshgrid(t, t, t, indexing="ij"), -1)


def quad(n=4):
    return gj.QuadMesh.structured(grid(n))


def wavy(n=5):
    g = grid(n)
    g[1:-1, 1:-1] += 0.03 * np.sin(7 * g[1:-1, 1:-1, ::-1])
    return gj.QuadMesh.structured(g)


def tri(n=4):
    return gj.TriMesh.from_quads(quad(n))


def hexm(n=3):
    return D.structured("cube", (n, n, n))


def tet():
    pts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1.]])
    return gj.TetMesh(pts, np.array([[0, 1, 2, 3], [1, 2, 3, 4]]))


def line(n=5):
    return gj.LineMesh.uniform(0.0, 1.0, n)


def mixed():
    q = quad(4)
    cells = q.cells
    quads = cells[:7]
    t = np.concatenate([cells[7:, [0, 1, 2]], cells[7:, [0, 2, 3]]])
    return gj.MixedMesh.from_blocks(q.points, quads, t)


def folded():
    g = grid(5)
    g[2, 2] = [0.9, 0.9]
    return gj.QuadMesh.structured(g)


def ctrl(x):
    return jnp.sin(3 * x[..., 0]) * x[..., 1]


def tet_V():
    return np.array([[[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.]]] * 2)


def hex_V():
    h = hexm(2)
    return h.points[h.cells]


SQ = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]


def square_contour(n=8):
    t = np.linspace(0, 4, 4 * n, endpoint=False)
    pts = []
    for s in t:
        k, f = int(s), s - int(s)
        a, b = np.array(SQ[k]), np.array(SQ[(k + 1) % 4])
        pts.append(a + f * (b - a))
    return np.array(pts) * 1000.0


def flat_depth(x, y):
    return 10.0 + 0 * x


def channel(ni=9, nj=5):
    g = np.stack(np.meshgrid(np.linspace(0, 10e3, ni), np.linspace(0, 2e3, nj), indexing="ij"), -1)
    return gj.QuadMesh.structured(g)


def u_exact(x, y):
    return 1 + 2 * x + 3 * y


def g_exact(x, y):
    return (2 + 0 * x, 3 + 0 * y)


def tank():
    return FS.sloshing_tank(shape=(5, 5))


def weir():
    return FS.broad_crested_weir(shape=(9, 3))


B = {}


def E(label, factory):
    B[label] = factory


# ---------------------------------------------------------------- top level
E("QuadMesh", lambda: (gj.QuadMesh, [quad().points, quad().cells], dict(fixed=quad().fixed, shape=(4, 4), reorient=True)))
E("TriMesh", lambda: (gj.TriMesh, [tri().points, tri().cells], dict(fixed=tri().fixed)))
E("HexMesh", lambda: (gj.HexMesh, [hexm().points, hexm().cells], dict(fixed=hexm().fixed, shape=(3, 3, 3))))
E("TetMesh", lambda: (gj.TetMesh, [tet().points, tet().cells], dict(fixed=tet().fixed)))
E("LineMesh", lambda: (gj.LineMesh, [line().points, line().cells], dict(fixed=line().fixed)))
E("MixedMesh", lambda: (gj.MixedMesh, [mixed().points, mixed().cells], dict(fixed=mixed().fixed)))
E("LineMesh.uniform", lambda: (gj.LineMesh.uniform, [0.0, 1.0, 5], {}))
E("QuadMesh.structured", lambda: (gj.QuadMesh.structured, [grid()], dict(fixed=None)))
E("HexMesh.structured", lambda: (gj.HexMesh.structured, [grid3()], dict(fixed=None)))
E("TriMesh.from_quads", lambda: (gj.TriMesh.from_quads, [quad()], {}))
E("MixedMesh.from_blocks", lambda: (gj.MixedMesh.from_blocks, [quad().points, quad().cells[:7],
                                    np.concatenate([quad().cells[7:, [0, 1, 2]], quad().cells[7:, [0, 2, 3]]])], dict(reorient=True)))
E("QuadMesh.with_points", lambda: (quad().with_points, [quad().points + 0.0], {}))
E("QuadMesh.with_fixed", lambda: (quad().with_fixed, [quad().fixed], {}))
E("QuadMesh.boundary_facets", lambda: (quad().boundary_facets, [], {}))
E("QuadMesh.grid", lambda: (quad().grid, [], {}))
E("MixedMesh.with_points", lambda: (mixed().with_points, [mixed().points + 0.0], {}))
E("MixedMesh.with_fixed", lambda: (mixed().with_fixed, [mixed().fixed], {}))
E("node_number", lambda: (gj.node_number, [1, 2, (4, 4)], {}))
E("cell_number", lambda: (gj.cell_number, [1, 2, (4, 4)], {}))
E("simplices", lambda: (gj.simplices, [quad()], {}))
E("corner_triangles", lambda: (gj.corner_triangles, [quad().cells], {}))
E("corner_jacobians", lambda: (gj.corner_jacobians, [quad()], {}))
E("min_jacobian", lambda: (gj.min_jacobian, [quad()], dict(active_only=False)))
E("is_unfolded", lambda: (gj.is_unfolded, [quad()], dict(active_only=False)))
E("count_folded", lambda: (gj.count_folded, [quad()], dict(active_only=False)))
E("folded_cells", lambda: (gj.folded_cells, [quad()], {}))
E("optimize", lambda: (gj.optimize, [wavy(), None, "block_jacobi"], dict(tol=1e-8, max_iter=2, chunk=1,
                                                                      accept="energy", tau_max=1.0, boundary="fixed", resume=False)))
E("optimize[newton]", lambda: (gj.optimize, [wavy(), "harmonic", "newton"], dict(tol=1e-8, max_iter=2)))
E("untangle", lambda: (gj.untangle, [folded()], dict(max_iter=2, patience=2, gk_outer=2, gk_inner=2, alpha=0.5,
                                                     theta=0.0078125, optimize=True, tol=1e-8, barrier_iter=2,
                                                     method="auto", solver="auto", eps1=None)))
E("optimal_points", lambda: (gj.optimal_points, [wavy(), FN.harmonic(), {}], dict(tol=1e-8, max_iter=2)))
E("adapt", lambda: (gj.adapt, [wavy(), ctrl, 0.3], dict(host_every=1, functional="harmonic", metric="frozen",
                                                       scale=True, boundary="fixed", solver="block_jacobi",
                                                       tol=1e-8, max_iter=2)))

# ---------------------------------------------------------------- domains
E("domains.Domain", lambda: (D.Domain, ["sq", D.get("square").bottom, D.get("square").right, D.get("square").top,
                                          D.get("square").left], dict(description="", spacing="arc")))
E("Domain.boundary", lambda: (D.get("square").boundary, [11], {}))
E("Domain.signed_area", lambda: (D.get("square").signed_area, [], {}))
E("Domain.tfi", lambda: (D.get("square").tfi, [(5, 5)], dict(spacing=None)))
E("Domain.fold_count", lambda: (D.get("swan").fold_count, [(5, 5)], dict(spacing=None)))
E("Domain.folds", lambda: (D.get("swan").folds, [(5, 5)], dict(spacing=None)))
E("domains.Polyline", lambda: (D.Polyline, [np.array([[0, 0], [1, 0], [1, 1.]])], {}))
E("Polyline.at_arclength", lambda: (D.Polyline(np.array([[0, 0], [1, 0], [1, 1.]])).at_arclength, [np.linspace(0, 1, 5)], {}))
E("Polyline.native", lambda: (D.Polyline(np.array([[0, 0], [1, 0], [1, 1.]])).native, [np.linspace(0, 1, 5)], {}))
E("domains.Curve", lambda: (D.Curve, [lambda t: jnp.stack([t, t ** 2], -1)], dict(samples=65)))
E("Curve.native", lambda: (D.Curve(lambda t: jnp.stack([t, t ** 2], -1), 65).native, [np.linspace(0, 1, 5)], {}))
E("Curve.at_arclength", lambda: (D.Curve(lambda t: jnp.stack([t, t ** 2], -1), 65).at_arclength, [np.linspace(0, 1, 5)], {}))
E("Curve.vertices", lambda: (D.Curve(lambda t: jnp.stack([t, t ** 2], -1), 65).vertices, [11], {}))
E("domains.tfi", lambda: (D.tfi, ["square", (5, 5)], dict(spacing=None)))
E("domains.coons", lambda: (D.coons, [grid(5)[:, 0], grid(5)[-1, :], grid(5)[:, -1], grid(5)[0, :]],
                            dict(u=np.linspace(0, 1, 5), v=np.linspace(0, 1, 5))))
E("domains.boundary_nodes", lambda: (D.boundary_nodes, ["square", (5, 5)], dict(spacing=None)))
E("domains.names", lambda: (D.names, [2], {}))
E("domains.get", lambda: (D.get, ["swan"], {}))
E("domains.structured", lambda: (D.structured, ["square", (5, 5)], dict(spacing=None)))
E("domains.structured[3d]", lambda: (D.structured, ["cube", (3, 3, 3)], dict(spacing=None)))
E("domains.mapped", lambda: (D.mapped, ["prokopov", (5, 5)], {}))
E("domains.from_contour", lambda: (D.from_contour, [square_contour()], dict(corners=None, name="c", rtol=1e-9, spacing="arc")))
E("domains.contour", lambda: (D.contour, ["swan"], {}))
E("domains.water_body", lambda: (D.water_body, ["toba"], {}))
E("domains.prokopov_map", lambda: (D.prokopov_map, [np.linspace(0, 1, 5), np.linspace(0, 1, 5)], {}))
E("domains.prokopov_jacobian", lambda: (D.prokopov_jacobian, [np.linspace(0, 1, 5), np.linspace(0, 1, 5)], {}))
E("domains.corner_jacobians_grid", lambda: (D.corner_jacobians_grid, [grid()], {}))
E("domains.Block", lambda: (D.Block, ["b", D.get("cube").left, D.get("cube").right, D.get("cube").front,
                                       D.get("cube").back, D.get("cube").bottom, D.get("cube").top], {}))
E("Block.tfi", lambda: (D.get("cube").tfi, [(3, 3, 3)], dict(spacing=None)))
E("Block.fold_count", lambda: (D.get("twisted_cube").fold_count, [(3, 3, 3)], dict(spacing=None)))
E("domains.transfinite3", lambda: (D.transfinite3, [grid3()], dict(u=np.linspace(0, 1, 3), v=np.linspace(0, 1, 3), w=np.linspace(0, 1, 3))))
E("domains.tfi3", lambda: (D.tfi3, ["cube", (3, 3, 3)], dict(spacing=None)))
E("domains.face_nodes", lambda: (D.face_nodes, [D.get("cube"), (3, 3, 3)], dict(spacing=None, check=True)))
E("domains.mapped3", lambda: (D.mapped3, [D.get("cube"), (3, 3, 3)], {}))

# ---------------------------------------------------------------- boundary
E("boundary.Line", lambda: (BD.Line, [(0.0, 0.0), (1.0, 0.0)], {}))
E("boundary.Circle", lambda: (BD.Circle, [(0.0, 0.0), 1.0], {}))
E("boundary.Implicit", lambda: (BD.Implicit, [lambda x: x[0] ** 2 + x[1] ** 2 - 1], {}))
E("boundary.Explicit", lambda: (BD.Explicit, [lambda x: 0 * x], {}))
E("boundary.Parametric", lambda: (BD.Parametric, [lambda t: jnp.stack([t, 0 * t])], dict(t0=0.0, t1=1.0, periodic=False)))
E("boundary.Spline", lambda: (BD.Spline, [np.array([[0, 0], [0.5, 0.1], [1, 0.]])], dict(bc="clamped")))
E("boundary.Segment", lambda: (BD.Segment, [np.array([0, 1, 2, 3]), BD.Line((0.0, 0.0), (1.0, 0.0))], dict(closed=False)))
E("boundary.Boundary", lambda: (BD.Boundary, [None], dict(method="constrained", c_a=None, tau=None, barrier=True, parabola="osculating")))
E("Boundary.with_method", lambda: (BD.square(quad()).with_method, ["oned"], {}))
E("boundary.from_domain", lambda: (BD.from_domain, [D.structured("square", (4, 4)), D.get("square")], {}))
E("boundary.from_mesh", lambda: (BD.from_mesh, [quad()], dict(sliding=None)))
E("boundary.square", lambda: (BD.square, [quad()], dict(a=(0.0, 0.0), b=(1.0, 1.0))))
E("boundary.quarter_annulus", lambda: (BD.quarter_annulus, [D.structured("quarter_annulus", (4, 4))], dict(r0=1.0, r1=2.0, implicit=False)))
E("boundary.nearly_conformal", lambda: (BD.nearly_conformal, [wavy()], dict(tol=1e-8, max_iter=2)))
E("boundary.resolve", lambda: (BD.resolve, ["oned", quad()], {}))
E("boundary.distance", lambda: (BD.distance, [BD.square(quad()), quad().points], {}))
E("boundary.Plane", lambda: (BD.Plane, [(0.0, 0.0, 0.0), (0.0, 0.0, 1.0)], {}))
E("boundary.ImplicitSurface", lambda: (BD.ImplicitSurface, [lambda x: x[2]], dict(params=None)))
E("boundary.Face", lambda: (BD.Face, [np.array([0, 1, 2])], dict(surface=None)))
E("boundary.Surfaces", lambda: (BD.Surfaces, [None], dict(method="project", barrier=True)))
E("boundary.from_mesh3", lambda: (BD.from_mesh3, [hexm()], dict(given=None)))

# ---------------------------------------------------------------- functionals
E("functionals.Functional", lambda: (FN.Functional, ["h", FN.harmonic().density], dict(c_a=1.0, scale=True, metric="frozen")))
E("Functional.replace", lambda: (FN.harmonic().replace, [], dict(c_a=0.5)))
E("Functional.control_values", lambda: (FN.adaptive(np.ones(16)).control_values, [16], {}))
E("Functional.n_components", lambda: (FN.adaptive(ctrl).n_components, [16], dict(x=quad().points)))
E("functionals.harmonic", lambda: (FN.harmonic, [], {}))
E("functionals.adaptive", lambda: (FN.adaptive, [ctrl, 0.3], dict(scale=True, metric="frozen", control_params=None)))
E("functionals.energy_density", lambda: (FN.energy_density, [None], dict(c_a=0.3, scale=True, metric="frozen", kind="plus")))
E("functionals.shape_size", lambda: (FN.shape_size, [ctrl, 1.0], dict(w=10.0, c_a=1.0, scale=False, metric="frozen")))
E("functionals.custom", lambda: (FN.custom, [FN.harmonic().density], dict(name="c", c_a=0.3, scale=True, metric="frozen")))
E("functionals.target_references", lambda: (FN.target_references, [quad(), gj.simplices(quad()), np.eye(2)], {}))
E("functionals.boundary_orthogonal", lambda: (FN.boundary_orthogonal, [quad(), 0.05, 2], dict(c_a=0.3, scale=True, interior="mesh", normal="bisector")))
E("functionals.orthogonal_targets", lambda: (FN.orthogonal_targets, [quad(), 0.05, 2], dict(interior="mesh", normal="bisector")))
E("functionals.orthogonalize", lambda: (FN.orthogonalize, [quad(), 0.05, 1], dict(rounds=1, c_a=0.3, scale=True, normal="bisector", solver="block_jacobi", tol=1e-8, max_iter=2)))

# ---------------------------------------------------------------- io
E("io.write", lambda: (IO.write, [OUT + "/m.vtu", quad()], dict(point_data=None, cell_data=None, file_format=None, binary=None, quality=False, groups=None)))
E("io.write[data]", lambda: (IO.write, [OUT + "/m2.vtu", quad()], dict(point_data={"f": np.ones(16)}, cell_data={"c": np.ones(9)})))
E("io.read", lambda: (IO.read, [OUT + "/base.vtu"], dict(fixed=None, file_format=None, return_data=False, return_groups=False)))
E("io.to_meshio", lambda: (IO.to_meshio, [quad()], dict(point_data={"f": np.ones(16)}, quality=False)))
E("io.from_meshio", lambda: (IO.from_meshio, [IO.to_meshio(quad())], dict(fixed=None, return_data=False, return_groups=False)))
E("io.standard_cell_data", lambda: (IO.standard_cell_data, [quad()], {}))
E("io.PhysicalGroups", lambda: (IO.PhysicalGroups, [np.zeros(9, np.int64)], dict(blocks=(), names={})))

# ---------------------------------------------------------------- quality
for _n in Q.__all__:
    _f = getattr(Q, _n)
    if not callable(_f):
        continue
    if _n == "format_report":
        E("quality.format_report", lambda: (Q.format_report, [Q.report(quad())], {}))
    elif _n == "measures":
        E("quality.measures", lambda: (Q.measures, [quad()], dict(which=None)))
    else:
        E("quality." + _n, (lambda f: lambda: (f, [wavy()], {}))(_f))
E("quality.measures[tri]", lambda: (Q.measures, [tri()], dict(which=["shape"])))

_Q3_TET = ["tet_volume", "radius_ratio", "mean_ratio", "mean_ratio_inverse", "solid_angle", "dihedral_angles",
           "dihedral_angle", "dihedral_angle_min", "dihedral_angle_max", "edge_ratio", "aspect_ratio",
           "energy_plus", "energy_minus", "condition_number", "tet_measures", "mean_ratio_misprinted_energy"]
for _n in _Q3_TET:
    E("quality3d." + _n, (lambda f: lambda: (f, [tet_V()], {}))(getattr(Q3, _n)))
_UVW = lambda: np.array([[0.5, 0.5, 0.5]])
for _n in ["trilinear_map", "trilinear_jacobian", "hex_jacobian", "hex_metric", "hex_second_derivatives"]:
    E("quality3d." + _n, (lambda f: lambda: (f, [hex_V()[0], _UVW()], {}))(getattr(Q3, _n)))
E("quality3d.hex_curvature_warping", lambda: (Q3.hex_curvature_warping, [hex_V()[0], _UVW()], dict(kind=1)))
for _n in ["hex_corner_jacobians", "hex_corner_matrices", "hex_face_warping", "hex_mean_ratio",
           "hex_mean_ratio_inverse", "hex_condition_number", "hex_energy", "hex_measures"]:
    E("quality3d." + _n, (lambda f: lambda: (f, [hex_V()], {}))(getattr(Q3, _n)))
E("quality3d.hex_sufficient_condition", lambda: (Q3.hex_sufficient_condition, [hex_V()], dict(return_products=False)))
for _n in ["hex_aspect_ratio", "hex_skewness", "hex_orthogonality", "hex_conformality"]:
    E("quality3d." + _n, (lambda f: lambda: (f, [hex_V()], dict(at=None)))(getattr(Q3, _n)))
_G = lambda: np.eye(3)[None] * np.array([1.0, 2.0, 3.0])[None, :, None]
E("quality3d.contravariant_metric", lambda: (Q3.contravariant_metric, [_G()], {}))
E("quality3d.metric_aspect_ratio", lambda: (Q3.metric_aspect_ratio, [_G()], dict(normalized=True)))
E("quality3d.metric_skewness", lambda: (Q3.metric_skewness, [_G()], dict(kind=1)))
E("quality3d.metric_orthogonality", lambda: (Q3.metric_orthogonality, [_G()], dict(kind=1)))
E("quality3d.metric_conformality", lambda: (Q3.metric_conformality, [_G()], dict(kind=2)))
E("quality3d.quad_warping", lambda: (Q3.quad_warping, [np.array([[[0, 0, 0], [1, 0, 0], [1, 1, 0.1], [0, 1, 0.]]])], {}))

# ---------------------------------------------------------------- surfaces
E("surfaces.Curve", lambda: (S.Curve, [lambda t: jnp.stack([t, t ** 2, 0 * t], -1)], dict(params=None, metric="exact", name="c")))
E("surfaces.Surface", lambda: (S.Surface, [lambda uv: jnp.stack([uv[..., 0], uv[..., 1], 0 * uv[..., 0]], -1)],
                              dict(params=None, metric="exact", name="s", uv=((0.0, 1.0), (0.0, 1.0)))))
E("Surface.xyz", lambda: (S.bump().xyz, [np.zeros((3, 2))], {}))
E("Surface.normal", lambda: (S.bump().normal, [np.zeros((3, 2))], {}))
E("Surface.metric_tensor", lambda: (S.bump().metric_tensor, [np.zeros((3, 2))], {}))
E("Surface.replace", lambda: (S.bump().replace, [], dict(name="b2")))
E("surfaces.SurfaceMesh", lambda: (S.SurfaceMesh, [S.bump(), S.structured(S.bump(), (4, 4)).points, S.structured(S.bump(), (4, 4)).cells], {}))
E("surfaces.SurfaceQuadMesh.structured", lambda: (S.SurfaceQuadMesh.structured, [S.bump(), grid(4) * 2 - 1], dict(fixed=None)))
E("SurfaceMesh.with_surface", lambda: (S.structured(S.bump(), (4, 4)).with_surface, [S.bump(0.3)], {}))
E("surfaces.arc_length_nodes", lambda: (S.arc_length_nodes, [lambda t: 1.0 + 0 * t, 0.0, 1.0, 5], dict(samples=64)))
E("surfaces.bicubic_spline", lambda: (S.bicubic_spline, [np.linspace(0, 1, 5), np.linspace(0, 1, 5), np.ones((5, 5))], dict(end="not-a-knot")))
E("surfaces.bump", lambda: (S.bump, [], dict(height=0.5, width=0.3, uv=((-1.0, 1.0), (-1.0, 1.0)))))
E("surfaces.curvature_nodes", lambda: (S.curvature_nodes, [S.ellipse(), 5], dict(curvature=1.0, t=None)))
E("surfaces.cylinder", lambda: (S.cylinder, [], dict(radius=1.0, angle=1.5, height=1.0)))
E("surfaces.ellipse", lambda: (S.ellipse, [], dict(a=1.0, b=0.1, t=(0.0, 3.14))))
E("surfaces.graph_curve", lambda: (S.graph_curve, [lambda t: t ** 2], dict(t=(-1.0, 1.0), name="g")))
E("surfaces.height_field", lambda: (S.height_field, [np.linspace(0, 1, 5), np.linspace(0, 1, 5), np.ones((5, 5))], dict(end="not-a-knot", name="h")))
E("surfaces.octant_grid", lambda: (S.octant_grid, [None], dict(n=3)))
E("surfaces.on", lambda: (S.on, [S.bump(), gj.QuadMesh.structured(grid(4) * 2 - 1)], dict(fixed=None)))
E("surfaces.plane", lambda: (S.plane, [], dict(origin=(0.0, 0.0, 0.0), e1=(1.0, 0.0, 0.0), e2=(0.0, 1.0, 0.0), uv=((0.0, 1.0), (0.0, 1.0)))))
E("surfaces.saddle", lambda: (S.saddle, [], dict(uv=((-1.0, 1.0), (-1.0, 1.0)))))
E("surfaces.sphere_octant", lambda: (S.sphere_octant, [], dict(radius=1.0)))
E("surfaces.structured", lambda: (S.structured, [S.bump(), (4, 4)], dict(uv=None, fixed=None)))
E("surfaces.structured[curve]", lambda: (S.structured, [S.ellipse(), 5], {}))
E("surfaces.tabulated", lambda: (S.tabulated, [np.stack(np.meshgrid(np.linspace(0, 1, 4), np.linspace(0, 1, 4), indexing="ij") + (np.zeros((4, 4)),), -1)],
                                 dict(u=None, v=None, end="not-a-knot", name="t")))
E("surfaces.torus", lambda: (S.torus, [], dict(major=2.0, minor=1.0)))
E("optimize[surface]", lambda: (gj.optimize, [S.structured(S.bump(), (4, 4))], dict(max_iter=2)))

# ---------------------------------------------------------------- fem
E("fem.assemble_system", lambda: (FEM.assemble_system, [wavy(), 1.0, 0.0, 0.0, "standard"], dict(boundary=0.0, quadrature="vertex", points=None)))
E("fem.solve", lambda: (FEM.solve, [wavy(), 1.0, 0.0, 1.0, "standard"], dict(boundary=0.0, quadrature="vertex", points=None)))
E("fem.sparse_solve", lambda: (FEM.sparse_solve, [np.array([0, 1]), np.array([0, 1]), np.array([2.0, 3.0]), np.array([1.0, 1.0])], {}))
E("FEMSystem.dense", lambda: (FEM.assemble_system(wavy()).dense, ["system"], {}))
E("FEMSystem.scipy", lambda: (FEM.assemble_system(wavy()).scipy, ["system"], {}))
E("FEMSystem.bcoo", lambda: (FEM.assemble_system(wavy()).bcoo, ["system"], {}))
E("fem.chapter12_errors", lambda: (FEM.chapter12_errors, [wavy(), u_exact(*wavy().points.T), u_exact, g_exact], dict(samples=3, points=None)))
E("fem.integral_errors", lambda: (FEM.integral_errors, [wavy(), u_exact(*wavy().points.T), u_exact, g_exact], dict(order=4, points=None)))
E("fem.problem_12", lambda: (FEM.problem_12, [0.1], {}))
E("fem.locate", lambda: (FEM.locate, [wavy(), np.array([[0.3, 0.4], [0.5, 0.5]])], dict(neighbours=8)))
E("fem.evaluate", lambda: (FEM.evaluate, [wavy(), np.ones(25), np.array([[0.3, 0.4]])], dict(where=None)))
E("fem.gradient_at", lambda: (FEM.gradient_at, [wavy(), wavy().points[:, 0].copy(), np.array([[0.3, 0.4]])], dict(where=None)))

# ---------------------------------------------------------------- moving
E("moving.move_boundary", lambda: (MV.move_boundary, [wavy(), wavy().points * 1.01], dict(solver="newton", tol=1e-8, max_iter=2, max_halvings=2)))
E("moving.track_boundary", lambda: (MV.track_boundary, [wavy(), [wavy().points * 1.01]], dict(max_iter=2)))
E("moving.harmonic_extension", lambda: (MV.harmonic_extension, [wavy(), np.zeros((25, 2))], {}))

# ---------------------------------------------------------------- oned
E("oned.equidistribute", lambda: (O1.equidistribute, [lambda x: 1 + x, 5, 0.0, 1.0], dict(panels=16, order=4, params=None, return_integral=False)))
E("oned.equidistribution_error", lambda: (O1.equidistribution_error, [np.linspace(0, 1, 5), lambda x: 1 + x], dict(order=4, subdivide=4)))
E("oned.de_boor", lambda: (O1.de_boor, [lambda x: jnp.exp(x), 5, 0.0, 1.0], dict(eps=1e-3, exponent=0.5, relax=1.0, tol=1e-13, max_iter=2)))
E("oned.de_boor_weight", lambda: (O1.de_boor_weight, [np.linspace(0, 1, 5), np.linspace(0, 1, 5) ** 2, 1e-3], dict(exponent=0.5)))
E("oned.second_differences", lambda: (O1.second_differences, [np.linspace(0, 1, 5), np.linspace(0, 1, 5) ** 2], {}))
E("oned.harmonic_grid", lambda: (O1.harmonic_grid, [lambda x: x ** 2, 5, 0.0, 1.0], dict(c_a=1.0, scale=False, method="consistent", solver="newton", tol=1e-10, max_iter=2)))
E("oned.functional", lambda: (O1.functional, [lambda x: x ** 2, 5, 0.0, 1.0], dict(c_a=1.0, scale=False)))
E("oned.line_mesh", lambda: (O1.line_mesh, [np.linspace(0, 1, 5)], {}))
E("oned.points", lambda: (O1.points, [O1.harmonic_grid(None, 5, max_iter=2)], {}))

# ---------------------------------------------------------------- fd
E("fd.winslow", lambda: (FD.winslow, [wavy()], dict(tau=0.5, max_iter=2, tol=1e-10, control=None, c_a=1.0)))
E("fd.winslow[control]", lambda: (FD.winslow, [wavy()], dict(max_iter=2, control=np.ones(25), c_a=1.0)))
E("fd.laplace", lambda: (FD.laplace, [wavy()], dict(tau=0.5, max_iter=2, tol=1e-10)))
E("fd.nodal_derivatives", lambda: (FD.nodal_derivatives, [grid(5), np.ones((5, 5))], {}))
E("fd.winslow_step", lambda: (FD.winslow_step, [grid(5), np.pad(np.ones((3, 3), bool), 1)], dict(tau=0.5, control=None, values=None, c_a=1.0)))

# ---------------------------------------------------------------- plot
E("plot.plot_mesh", lambda: (PL.plot_mesh, [quad()], dict(folded=True, color="k", title=None, measure=None, colorbar=True)))
E("plot.compare", lambda: (PL.compare, [quad(), wavy() if False else quad(), OUT + "/c.png"], dict(titles=("a", "b"), dpi=20)))
E("plot.plot_history", lambda: (PL.plot_history, [{"residual": [1.0, 0.5, 0.1]}, OUT + "/h.png"], dict(dpi=20)))
E("plot.volume_faces", lambda: (PL.volume_faces, [hexm()], dict(cut=None)))
E("plot.plot_quality", lambda: (PL.plot_quality, [wavy(), "shape"], dict(vmin=None, vmax=None, log=None, edges=True, colorbar=True)))
E("plot.plot_quality_histogram", lambda: (PL.plot_quality_histogram, [wavy()], dict(measures=None, path=OUT + "/q.png", bins=5, dpi=20)))
E("plot.barrier_surface", lambda: (PL.barrier_surface, [wavy(), 12], dict(n=5, path=OUT + "/b.png", levels=5, dpi=20)))
E("plot.barrier_values", lambda: (PL.barrier_values, [wavy(), 12, np.linspace(0.3, 0.7, 3), np.linspace(0.3, 0.7, 3)], {}))

# ---------------------------------------------------------------- apps.lake
E("lake.circulation", lambda: (LK.circulation, [channel(), flat_depth], dict(wind=(10.0, 0.0), latitude=46.0, dt=3600.0, max_steps=2, tol=1e-7, scheme="upstream")))
E("lake.lake_grid", lambda: (LK.lake_grid, [SQ, (5, 5)], dict(adapt=False, c_a=0.1, d0=0.05, layers=1, rounds=1, name="lake")))
E("lake.scaled_contour", lambda: (LK.scaled_contour, [SQ], dict(size=20000.0)))
E("lake.cell_velocities", lambda: (LK.cell_velocities, [channel(), np.zeros(45), flat_depth], {}))
E("lake.kinetic_energy", lambda: (LK.kinetic_energy, [channel(), np.zeros(45), flat_depth], {}))
E("lake.wind_load", lambda: (LK.wind_load, [channel(), flat_depth, (8.0, -3.0)], dict(C_w=3.1e-6)))
E("lake.water_body", lambda: (LK.water_body, ["toba"], dict(size=20000.0)))
E("lake.shore_angles", lambda: (LK.shore_angles, [wavy()], {}))
E("lake.Bathymetry", lambda: (LK.Bathymetry, [0.0, 0.0, 0.1, np.ones((5, 5))], {}))
E("lake.boundary_flux", lambda: (LK.boundary_flux, [LK.circulation(channel(), flat_depth, max_steps=2)], {}))
E("lake.compare", lambda: (LK.compare, [LK.circulation(channel(), flat_depth, max_steps=2), LK.circulation(channel(), flat_depth, max_steps=2), flat_depth], {}))

# ---------------------------------------------------------------- apps.free_surface
E("free_surface.sloshing_tank", lambda: (FS.sloshing_tank, [1.0, 0.5, 0.005, (5, 5)], dict(mode=1)))
E("free_surface.step", lambda: (FS.step, [tank()[0], tank()[1], 0.01], {}))
E("free_surface.run", lambda: (FS.run, [tank()[0], tank()[1], 0.01, 1], dict(probe=0)))
E("free_surface.linear_sloshing_period", lambda: (FS.linear_sloshing_period, [1.0, 0.5], dict(mode=1, g=9.81)))
E("free_surface.critical_depth_discharge", lambda: (FS.critical_depth_discharge, [0.1], dict(g=9.81)))
E("free_surface.overflow_channel", lambda: (FS.overflow_channel, [np.linspace(0, 2, 9), 0.3 * np.exp(-(np.linspace(0, 2, 9) - 1) ** 2), 0.5], dict(rows=3, start=1.0, tau=0.01, kinematics="weak")))
E("free_surface.broad_crested_weir", lambda: (FS.broad_crested_weir, [0.1, 0.3, 0.8], dict(drop=0.1, shape=(9, 3))))
E("free_surface.roller_gate", lambda: (FS.roller_gate, [0.3], dict(diameter=3.1, upstream=10.0, leaf_angle=45.0, release_angle=40.0, drop=1.0, shape=(11, 3), crest_columns=0.6)))
E("free_surface.discharge", lambda: (FS.discharge, [*weir(), 0], {}))
E("free_surface.measured_period", lambda: (FS.measured_period, [np.linspace(0, 10, 201), np.sin(np.linspace(0, 10, 201) * 2 * np.pi / 2.0)], {}))

# ---------------------------------------------------------------- apps.bathymetry
E("bathymetry.Raster", lambda: (BA.Raster, [0.0, 0.0, 0.1, np.ones((5, 5))], {}))
E("Raster.from_grid", lambda: (BA.Raster.from_grid, [np.linspace(0, 1, 5), np.linspace(0, 1, 5), np.ones((5, 5))], {}))
E("bathymetry.resample", lambda: (BA.resample, [wavy(), np.ones(25)], dict(n=9)))
E("bathymetry.synthetic_bathymetry", lambda: (BA.synthetic_bathymetry, [square_contour()], dict(n=9, h_shore=1.0, h_max=30.0, width=0.12, tilt=0.4, tilt_direction=0.0)))
E("bathymetry.shore_distance", lambda: (BA.shore_distance, [SQ, np.array([[0.5, 0.5]])], {}))
E("bathymetry.inside_contour", lambda: (BA.inside_contour, [SQ, np.array([[0.5, 0.5]])], {}))

IO.write(OUT + "/base.vtu", quad())

E("oned.with_derivative", lambda: (O1.with_derivative, [lambda x: x ** 2], {}))
E("lake.adapt_to_circulation", lambda: (LK.adapt_to_circulation, [LK.scaled_contour(SQ, 2000.0), (5, 5), flat_depth],
                                        dict(c_a=0.1, d0=0.05, layers=1, rounds=1, raster=9, max_steps=2)))
