"""Malformed input to the public entry points: only GridError, no hang, inputs untouched."""
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import gridjax as gj
from gridjax import errors

SETTINGS = settings(max_examples=40, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow,
                                           HealthCheck.function_scoped_fixture])


def base(n=4):
    g = np.stack(np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n), indexing="ij"), -1)
    return gj.QuadMesh.structured(g)


BASE = base()
TRI = gj.TriMesh.from_quads(BASE)


@st.composite
def malformed(draw):
    """(mesh class, points, cells, fixed) damaged in one or more ways."""
    cls, m = draw(st.sampled_from([(gj.QuadMesh, BASE), (gj.TriMesh, TRI)]))
    pts = m.points.copy()
    cells = m.cells.copy()
    fixed = None
    for kind in draw(st.lists(st.sampled_from(
            ["nan", "inf", "shape", "dtype", "index", "negative", "repeat", "flip",
             "duplicate", "permute", "cell_shape", "fixed", "empty", "object",
             "nonmanifold"]), min_size=1, max_size=3)):
        i = draw(st.integers(0, len(pts) - 1))
        c = draw(st.integers(0, max(len(cells), 1) - 1))
        if len(cells) == 0 and kind not in ("nan", "inf", "shape", "object", "fixed"):
            continue
        if kind == "nan" and pts.ndim == 2 and pts.dtype != object:
            pts[i, draw(st.integers(0, pts.shape[1] - 1))] = np.nan
        elif kind == "inf" and pts.ndim == 2 and pts.dtype != object:
            pts[i, 0] = np.inf
        elif kind == "shape":
            pts = np.zeros((len(pts), draw(st.sampled_from([1, 3]))))
        elif kind == "dtype":
            cells = cells.astype(draw(st.sampled_from([np.float64, np.complex128, bool])))
        elif kind == "index" and cells.dtype.kind == "i":
            cells[c, 0] = len(pts) + draw(st.integers(0, 5))
        elif kind == "negative" and cells.dtype.kind == "i":
            cells[c, 1] = -draw(st.integers(1, 5))
        elif kind == "repeat" and cells.ndim == 2:
            cells[c, 1] = cells[c, 0]
        elif kind == "flip" and cells.ndim == 2:
            cells[c] = cells[c, ::-1]
        elif kind == "duplicate" and pts.ndim == 2 and pts.shape[1] == 2:
            pts[5] = pts[draw(st.integers(0, len(pts) - 1))]
        elif kind == "permute":
            perm = np.random.default_rng(draw(st.integers(0, 99))).permutation(len(pts))
            pts = pts[perm]
        elif kind == "cell_shape":
            cells = cells[:, :2]
        elif kind == "fixed":
            fixed = draw(st.sampled_from([np.ones(3, bool), np.zeros(len(pts)),
                                          np.zeros((len(pts), 2), bool)]))
        elif kind == "empty":
            cells = cells[:0]
        elif kind == "object":
            pts = pts.astype(object)
        elif kind == "nonmanifold" and cells.ndim == 2 and cells.dtype.kind == "i":
            cells = np.concatenate([cells, cells[c:c + 1]])
    return cls, pts, cells, fixed


@SETTINGS
@given(malformed())
def test_constructors_raise_only_grid_errors(case):
    cls, pts, cells, fixed = case
    copies = [np.array(a, copy=True) for a in (pts, cells)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            m = cls(pts, cells, fixed=fixed)
        except gj.GridError as exc:
            assert str(exc)
        else:
            # accepted: then it is a valid mesh (finite, in-range ids, right shapes)
            assert np.isfinite(m.points).all() and m.cells.max() < m.n_nodes
            assert m.fixed.shape == (m.n_nodes,)
    for a, b in zip((pts, cells), copies):
        assert np.array_equal(a, b, equal_nan=True) if a.dtype != object else True


BAD_OPTIONS = [
    dict(tol=-1.0), dict(tol=float("nan")), dict(tol="1e-8"), dict(max_iter=-3),
    dict(max_iter=2.5), dict(max_iter=True), dict(solver="nosuch"), dict(solver=3),
    dict(tau_max=0.0), dict(tau_max=float("inf")), dict(accept="maybe"), dict(chunk=0),
    dict(nonsense_option=1), dict(functional="winslow"), dict(functional=3),
    dict(checkpoint_every=0, checkpoint="x.npz"), dict(resume=True),
]


@pytest.mark.parametrize("opts", BAD_OPTIONS, ids=lambda o: ",".join(map(str, o)))
def test_optimize_bad_options_raise_grid_error(opts):
    m = BASE
    pts = m.points.copy()
    kw = dict(opts)
    functional = kw.pop("functional", None)
    with pytest.raises(gj.GridError) as info:
        gj.optimize(m, functional, max_iter=kw.pop("max_iter", 2), **kw)
    assert str(info.value)
    assert np.array_equal(m.points, pts)


@SETTINGS
@given(obj=st.sampled_from([None, 3, "mesh", np.zeros((4, 2)), BASE.points]),
       entry=st.sampled_from(["optimize", "untangle", "report", "write"]))
def test_entry_points_reject_non_meshes(obj, entry, tmp_path_factory):
    fn = {"optimize": lambda o: gj.optimize(o, max_iter=1),
          "untangle": lambda o: gj.untangle(o, max_iter=1),
          "report": gj.quality.report,
          "write": lambda o: gj.io.write(tmp_path_factory.mktemp("w") / "m.vtu", o)}[entry]
    with pytest.raises(gj.GridError):
        fn(obj)


@pytest.mark.parametrize("call", [
    lambda: gj.untangle(BASE, max_iter=-1),
    lambda: gj.untangle(BASE, alpha=2.0),
    lambda: gj.untangle(BASE, method="magic"),
    lambda: gj.domains.structured("nosuch", (5, 5)),
    lambda: gj.domains.structured("square", (1, 5)),
    lambda: gj.domains.structured("square", "big"),
    lambda: gj.domains.from_contour(np.array([[0, 0], [1, 0.0]])),
    lambda: gj.domains.from_contour(np.array([[0, 0], [np.nan, 0], [1, 1], [0, 1.0]])),
    lambda: gj.functionals.adaptive(None),
    lambda: gj.io.read("/nonexistent/mesh.vtu"),
])
def test_other_entry_points_raise_grid_error(call):
    with pytest.raises(gj.GridError):
        call()


def test_mixed_orientation_duplicates_nonmanifold_are_named():
    c = BASE.cells.copy()
    c[4] = c[4, ::-1]
    with pytest.raises(errors.OrientationError, match="cell 4"):
        gj.QuadMesh(BASE.points, c)
    p = BASE.points.copy()
    p[5] = p[6]
    with pytest.warns(errors.MeshWarning, match="nodes 5 and 6"):
        gj.QuadMesh(p, BASE.cells)
    with pytest.raises(errors.TopologyError, match=r"edge \(1, 5\) is used by 3 cells"):
        gj.QuadMesh(BASE.points, np.concatenate([BASE.cells, BASE.cells[:1, [1, 0, 3, 2]]]))
    two = np.concatenate([BASE.points, BASE.points + 5])
    with pytest.warns(errors.MeshWarning, match="node 16 is in another piece"):
        gj.QuadMesh(two, np.concatenate([BASE.cells, BASE.cells + 16]))
    # coincident fixed nodes (a degenerate corner) stay allowed
    assert gj.domains.structured("airfoil", (7, 7)).n_nodes == 49


# -- the inputs of classes 4 and 8 of the reliability issue: each was a raw
# exception (or a silent coercion) before; each now names what is wrong
def _adapt(**kw):
    return lambda: gj.adapt(BASE, max_iter=2, **kw)


def _apps(name):
    import importlib
    return importlib.import_module(f"gridjax.apps.{name}")


def _slide(chains):
    """optimize with the bottom-side Line for every node chain given."""
    line = gj.boundary.Line((0, 0), (1, 0))
    return lambda: gj.optimize(BASE, boundary=gj.boundary.Boundary(
        [gj.boundary.Segment(c, line) for c in chains], "project"), max_iter=2)


CLASS_4_AND_8 = {
    "no movable node": (lambda: gj.optimize(BASE.with_fixed(np.ones(16, bool))), "fixed"),
    "max_iter 2**70": (lambda: gj.optimize(BASE, max_iter=2 ** 70), "max_iter"),
    "progress=5": (lambda: gj.optimize(BASE, progress=5), "progress"),
    "c_a a string": (_adapt(control=lambda x: x[:, 0], c_a="big"), "c_a"),
    "c_a wrong length": (_adapt(control=lambda x: x[:, 0], c_a=[0.1, 0.2, 0.3]), "c_a"),
    "control a scalar": (_adapt(control=lambda x: x.sum()), r"shape \(\)"),
    "control (n,1,1)": (_adapt(control=lambda x: x[:, :1, None]), r"\(16, 1, 1\)"),
    "control in NumPy": (_adapt(control=lambda x: np.sin(np.asarray(x)[:, 0])), "jax.numpy"),
    "control too short": (_adapt(control=lambda x: x[:-3, 0]), r"\(13,\)"),
    "control complex": (_adapt(control=lambda x: x[:, 0] + 1j * x[:, 1]), "complex"),
    "singular target": (lambda: gj.optimize(BASE, gj.functionals.energy_density(
        target=np.zeros((36, 2, 2))), max_iter=2), "target of simplex"),
    "mirrored target": (lambda: gj.optimize(BASE, gj.functionals.energy_density(
        target=np.broadcast_to(np.diag([1.0, -1.0]), (36, 2, 2))), max_iter=2), "det C = -1"),
    "host_every nan": (lambda: gj.adapt(BASE, host=lambda m: m.points[:, 0],
                                        host_every=float("nan")), "host_every"),
    "patience 0": (lambda: gj.untangle(BASE, patience=0), "patience"),
    "shape (2.5, 5)": (lambda: gj.domains.structured("square", (2.5, 5)), "integers"),
    "ragged cells": (lambda: gj.QuadMesh(BASE.points, [[0, 1, 5, 4], [1, 2, 6]]), "cell 1"),
    # devices= must be jax devices (a string was an AttributeError deep in sharding)
    "devices 'cpu'": (lambda: gj.optimize(BASE, devices="cpu"), "sequence of jax devices"),
    "devices [0, 1]": (lambda: gj.optimize(BASE, devices=[0, 1], solver="newton"),
                       r"devices\[0\] is int"),
    "devices empty": (lambda: gj.optimize(BASE, devices=[]), "empty"),
    "devices twice": (lambda: gj.optimize(BASE, devices=jax.devices()[:1] * 2), "twice"),
    "cg_steps -1": (lambda: gj.optimize(BASE, solver="newton", cg_steps=-1), "cg_steps"),
    "cg_steps 1.5": (lambda: gj.optimize(BASE, solver="newton", cg_steps=1.5), "cg_steps"),
    "host returns a string": (lambda: gj.adapt(BASE, host=lambda m: "x", max_iter=2),
                              "host evaluation 0 returned str"),
    "host raises": (lambda: gj.adapt(BASE, host=lambda m: 1 / 0, max_iter=2),
                    "host evaluation 0 failed .ZeroDivisionError"),
    "density returns a vector": (lambda: gj.optimize(BASE, gj.functionals.custom(
        lambda J, g, D: J[0]), max_iter=2), r"one real number per simplex.*\(2,\)"),
    "density fails": (lambda: gj.optimize(BASE, gj.functionals.custom(
        lambda J, g, D: J @ np.ones(3)), max_iter=2), "failed on one 2x2 Jacobian"),
    "density param a string": (lambda: gj.optimize(BASE, gj.functionals.custom(
        lambda J, g, D, p: p["w"] * jnp.sum(J * J) / D, params={"w": "x"}), max_iter=2),
        r"parameter \['w'\]"),
    "is_unfolded of an int": (lambda: gj.is_unfolded(3), "need a gridjax Mesh"),
    "from_quads of a TriMesh": (lambda: gj.TriMesh.from_quads(3), "needs a QuadMesh"),
    "shape of 1e12 nodes": (lambda: gj.domains.structured("square", (10 ** 6, 10 ** 6)),
                            "int32"),
    "write to None": (lambda: gj.io.write(None, BASE), "needs a file path"),
    "read an int": (lambda: gj.io.read(3), "needs a file path"),
    "track_boundary of an int": (lambda: gj.moving.track_boundary(BASE, 5), "iterable"),
    # boundary curves are checked when made (they were accepted, then failed --
    # or raised a raw ValueError -- when a solver first used them)
    "Line of strings": (lambda: gj.boundary.Line("a", "b"), "Line point a must be a point"),
    "Line in 3D": (lambda: gj.boundary.Line((0, 0, 0), (1, 0, 0)), "finite point"),
    "Line of one point": (lambda: gj.boundary.Line((1, 2), (1, 2)), "two distinct points"),
    "Circle radius nan": (lambda: gj.boundary.Circle((0, 0), float("nan")), "finite"),
    "Circle radius -1": (lambda: gj.boundary.Circle((0, 0), -1), "positive"),
    "Implicit of an int": (lambda: gj.boundary.Implicit(3), "JAX function"),
    "Parametric t0 = t1": (lambda: gj.boundary.Parametric(lambda t: t, 1.0, 1.0), "t0 < t1"),
    "Boundary tau a string": (lambda: gj.boundary.Boundary(tau="x"), "tau must be a real number"),
    # numbers given as strings were converted by float(); flags taken by truthiness
    "Boundary c_a '0.3'": (lambda: gj.boundary.Boundary(None, "oned", c_a="0.3"),
                           "c_a must be a real number"),
    "Boundary c_a of 'project'": (lambda: gj.boundary.Boundary(None, "project", c_a=0.3),
                                  "c_a is the 1D functional's own parameter"),
    "Boundary tau of 'constrained'": (lambda: gj.boundary.Boundary(tau=0.5),
                                      "tau is the 1D functional's own"),
    "Circle radius '1'": (lambda: gj.boundary.Circle((0, 0), "1"), "radius must be a real"),
    "Circle center strings": (lambda: gj.boundary.Circle(("0", "0"), 1), "of real numbers"),
    "Boundary barrier 'no'": (lambda: gj.boundary.Boundary(barrier="no"),
                              "barrier must be True or False"),
    "Surfaces barrier 0": (lambda: gj.boundary.Surfaces(barrier=0), "barrier must be True"),
    "reorient 1": (lambda: gj.QuadMesh(BASE.points, BASE.cells, reorient=1),
                   "reorient must be True or False"),
    "write binary 'yes'": (lambda: gj.io.write("/tmp/never-written.vtu", BASE, binary="yes"),
                           "binary must be True or False"),
    "write quality 1": (lambda: gj.io.write("/tmp/never-written.vtu", BASE, quality=1),
                        "quality must be True or False"),
    "read return_data 'x'": (lambda: gj.io.read("/tmp/never-read.vtu", return_data="x"),
                             "return_data must be True or False"),
    # a segment is a chain of boundary nodes in order (the methods take a node's
    # curve neighbours from it); these were accepted and gave wrong steps
    "torus major < minor": (lambda: gj.surfaces.torus(0.5, 1.0),
                            r"reaches v = 2\.0944, where a \+ b cos v = 0"),
    # -- found by a systematic sweep (every public callable, every parameter,
    # one bad value at a time): each was converted silently or a raw error
    "adapt c_a '0.3'": (_adapt(control=lambda x: x[:, 0], c_a="0.3"), "c_a must be a number"),
    "adaptive c_a True": (lambda: gj.functionals.adaptive(lambda x: x[:, 0], c_a=True),
                          "c_a must be a number"),
    "energy_density metric unknown": (lambda: gj.functionals.energy_density(metric="BOGUS"),
                                      "metric must be one of"),
    "orthogonalize d0 '0.3'": (lambda: gj.functionals.orthogonalize(BASE, "0.3", 1),
                               "d0 for side bottom must be a real number"),
    "orthogonal_targets sides 2.5": (lambda: gj.functionals.orthogonal_targets(
        BASE, 0.05, 1, sides=2.5), "sides must be a side name"),
    "MixedMesh reorient 'no'": (lambda: gj.MixedMesh(BASE.points, BASE.cells, reorient="no"),
                                "reorient must be True or False"),
    "min_jacobian active_only 'no'": (lambda: gj.min_jacobian(BASE, active_only="no"),
                                      "active_only must be True or False"),
    "accept an array": (lambda: gj.optimize(BASE, accept=np.ones((2, 2))),
                        "accept must be one of 'energy', 'barrier'"),
    "boundary an array (optimize)": (lambda: gj.optimize(BASE, boundary=np.ones(2)),
                                     "boundary must be a method name"),
    "untangle method an array": (lambda: gj.untangle(BASE, method=np.ones(2)),
                                 "method must be one of"),
    "Boundary parabola an array": (lambda: gj.boundary.Boundary(parabola=np.ones(2)),
                                   "parabola must be one of"),
    "fem scheme an array": (lambda: gj.fem.assemble_system(BASE, scheme=np.ones(2)),
                            "scheme must be one of"),
    "winslow tau '0.3'": (lambda: gj.fd.winslow(BASE, tau="0.3", max_iter=2),
                          "tau must be a real number"),
    "winslow max_iter 2.5": (lambda: gj.fd.winslow(BASE, max_iter=2.5), "max_iter must be an "
                             "integer"),
    "laplace tol '0.3'": (lambda: gj.fd.laplace(BASE, tol="0.3"), "tol must be a real number"),
    "oned a '0.3'": (lambda: gj.oned.harmonic_grid(lambda x: x ** 2, 5, "0.3", 1.0),
                     "interval end a must be a real number"),
    "oned solver unknown": (lambda: gj.oned.harmonic_grid(lambda x: x ** 2, 5, solver="BOGUS"),
                            "unknown solver 'BOGUS'"),
    "de_boor tol nan": (lambda: gj.oned.de_boor(lambda x: x ** 2, 5, tol=float("nan")),
                        "tol = nan is not finite"),
    "de_boor max_iter 2**70": (lambda: gj.oned.de_boor(lambda x: x ** 2, 5, max_iter=2 ** 70),
                               "max_iter must be <="),
    "oned functional n 'x'": (lambda: gj.oned.functional(lambda x: x, "x"), "must be an integer"),
    "optimal_points of a string": (lambda: gj.optimal_points("x", gj.functionals.harmonic()),
                                   "needs a gridjax Mesh"),
    "optimal_points boundary 'x'": (lambda: gj.optimal_points(
        BASE, gj.functionals.harmonic(), {}, boundary="x"), "boundary must be None or a"),
    "optimal_points params 2.5": (lambda: gj.optimal_points(
        BASE, gj.functionals.harmonic(), 2.5), "params must be a dict"),
    "LineMesh.uniform a '0.3'": (lambda: gj.LineMesh.uniform("0.3", 1, 5), "a must be a real"),
    "LineMesh.uniform n 2**70": (lambda: gj.LineMesh.uniform(0, 1, 2 ** 70), "n must be <="),
    "structured shape, cells missing": (lambda: gj.QuadMesh(BASE.points, BASE.cells[:-1],
                                                         shape=(4, 4)), "has 9 cells, but 8"),
    "domain name a list": (lambda: gj.domains.get(["swan"]), "must be a string"),
    "Domain.boundary(2.5)": (lambda: gj.domains.get("square").boundary(2.5),
                             "must be an integer"),
    "Curve side of a string": (lambda: gj.domains.Curve("x"), "needs a callable"),
    "boundary.square of a float": (lambda: gj.boundary.square(2.5), "needs a structured"),
    "quarter_annulus implicit 'no'": (lambda: gj.boundary.quarter_annulus(BASE, implicit="no"),
                                      "implicit must be True or False"),
    "Parametric periodic 'no'": (lambda: gj.boundary.Parametric(
        lambda t: t, 0.0, 1.0, periodic="no"), "periodic must be True or False"),
    "fem.gradient_at of a string": (lambda: gj.fem.gradient_at("x", np.ones(16), [[.5, .5]]),
                                    "must be a gridjax.QuadMesh"),
    "fem.evaluate complex values": (lambda: gj.fem.evaluate(BASE, np.ones(16) + 1e-3j,
                                                            [[.5, .5]]), "complex"),
    "fem.locate neighbours 2.5": (lambda: gj.fem.locate(BASE, [[.5, .5]], neighbours=2.5),
                                  "neighbours must be an integer"),
    "fem.problem_12 True": (lambda: gj.fem.problem_12(True), "eps must be a real number"),
    "fem.sparse_solve index out of range": (lambda: gj.fem.sparse_solve(
        np.array([0, 5]), np.array([0, 1]), np.array([2.0, 3.0]), np.ones(2)),
        r"rows has index 5, outside 0 \.\. 1"),
    "PhysicalGroups of a string": (lambda: gj.io.PhysicalGroups("x"), "cell_tags must be"),
    "Polyline at_arclength complex": (lambda: gj.domains.Polyline(
        [[0, 0], [1, 0.0]]).at_arclength(np.array([0.5 + 1j])), "complex"),
    "height_field complex heights": (lambda: gj.surfaces.height_field(
        np.linspace(0, 1, 5), np.linspace(0, 1, 5), np.ones((5, 5)) + 1e-3j), "complex"),
    "bathymetry resample n True": (lambda: _apps("bathymetry").resample(BASE, np.ones(16),
                                                                       n=True), "integer"),
    "free_surface step of a string": (lambda: _apps("free_surface").step("x", None, 0.01),
                                      "need the .Tank, TankState."),
    "lake kinetic_energy of a string": (lambda: _apps("lake").kinetic_energy(
        "x", np.ones(16), lambda x, y: 1 + 0 * x), "QuadMesh"),
    "lake boundary_flux of a string": (lambda: _apps("lake").boundary_flux("x"),
                                       "must be a Circulation"),
    "coons of strings": (lambda: gj.domains.coons(*[np.array([["a", "b"]] * 3)] * 4),
                         "coons bottom must be real numbers"),
    "coons u of the wrong length": (lambda: gj.domains.coons(
        *[np.zeros((3, 2)) + np.arange(3)[:, None]] * 4, u=[0.0, 1.0]), "one value per node"),
    "Spline points a string": (lambda: gj.boundary.Spline("x"), "Spline points must be real"),
    "Spline bc an array": (lambda: gj.boundary.Spline([[0, 0], [1, 0], [1, 1.0]],
                                                      bc=np.ones(2)), "bc must be one of"),
    "Plane normal a string": (lambda: gj.boundary.Plane((0, 0, 0), "x"), "normal must be real"),
    "Segment closed an array": (lambda: gj.boundary.Segment([0, 1, 2], gj.boundary.Line(
        (0, 0), (1, 0)), closed=np.ones(2)), "closed must be True or False"),
    "SurfaceMesh cells 2.5": (lambda: gj.SurfaceMesh(gj.surfaces.bump(), np.zeros((4, 2)), 2.5),
                              r"\(m, k\) integer array"),
    "plot path 2.5": (lambda: gj.plot.plot_history({"energy": [1.0, 0.5]}, 2.5),
                      "path must be a file path"),
    "plot path .xyz": (lambda: gj.plot.plot_history({"energy": [1.0, 0.5]}, "/tmp/h.xyz"),
                       "cannot write a picture as .xyz"),
    "plot dpi 0": (lambda: gj.plot.plot_history({"energy": [1.0, 0.5]}, "/tmp/h.png", dpi=0),
                   "dpi must be > 0"),
    "plot_mesh ax a string": (lambda: gj.plot.plot_mesh(BASE, "x"), "ax must be matplotlib"),
    "plot_mesh of a LineMesh": (lambda: gj.plot.plot_mesh(gj.LineMesh.uniform(0, 1, 3)),
                                "draws 2D and 3D meshes"),
    "de_boor eps an array": (lambda: gj.oned.de_boor(lambda x: x ** 2, 5, eps=[]),
                             "must be one number"),
    "segment out of order": (_slide([[0, 2, 1, 3]]), "nodes 0 and 2 follow each other"),
    "segment skips a node": (_slide([[0, 2, 3]]), "nodes 0 and 2 follow each other"),
    "segments overlap": (_slide([[0, 1, 2], [1, 2, 3]]), "both contain the boundary edge 1-2"),
    "Boundary segments of curves": (lambda: gj.optimize(BASE, boundary=gj.boundary.Boundary(
        [gj.boundary.Line((0, 0), (1, 0))])), "segment 0 must be a Segment"),
    # -- found by a sweep of every option (each was a raw TypeError, ValueError,
    # IndexError, OverflowError, or silently accepted)
    "newton chunk 2.5": (lambda: gj.optimize(BASE, solver="newton", chunk=2.5), "chunk"),
    "bfgs chunk 0": (lambda: gj.optimize(BASE, solver="bfgs", chunk=0), "chunk"),
    "ncg chunk -1": (lambda: gj.optimize(BASE, solver="ncg", chunk=-1), "chunk"),
    "lbfgs_optx chunk array": (lambda: gj.optimize(BASE, solver="lbfgs_optx",
                                                   chunk=np.array(5)), "chunk"),
    "newton chunk True": (lambda: gj.optimize(BASE, solver="newton", chunk=True), "chunk"),
    "chunk 2**70": (lambda: gj.optimize(BASE, chunk=2 ** 70), "chunk"),
    "cg_steps 2**70": (lambda: gj.optimize(BASE, solver="newton", cg_steps=2 ** 70),
                       "cg_steps"),
    "tol 10**400": (lambda: gj.optimize(BASE, tol=10 ** 400), "tol"),
    "checkpoint an int": (lambda: gj.optimize(BASE, checkpoint=3), "checkpoint must be a"),
    "checkpoint bytes": (lambda: gj.optimize(BASE, checkpoint=b"x.npz"), "checkpoint must"),
    "resume 'no'": (lambda: gj.optimize(BASE, checkpoint="x.npz", resume="no"), "resume"),
    "untangle alpha 'x'": (lambda: gj.untangle(BASE, alpha="x"), "alpha"),
    "untangle eps1 'x'": (lambda: gj.untangle(BASE, eps1="x"), "eps1"),
    "untangle eps1 -1": (lambda: gj.untangle(BASE, eps1=-1.0), "eps1"),
    "untangle eps1 True": (lambda: gj.untangle(BASE, eps1=True), "eps1"),
    "untangle theta nan": (lambda: gj.untangle(BASE, theta=float("nan")), "theta"),
    "untangle optimize 'x'": (lambda: gj.untangle(BASE, optimize="x"), "optimize"),
    "untangle functional 'nope'": (lambda: gj.untangle(BASE, functional="nope"),
                                   "unknown functional"),
    "untangle functional 3": (lambda: gj.untangle(BASE, functional=3), "Functional"),
    "untangle solver nan": (lambda: gj.untangle(BASE, optimize=False, solver=float("nan")),
                            "solver"),
    "untangle misspelt option": (lambda: gj.untangle(BASE, patiense=3),
                                 "unexpected keyword argument 'patiense'"),
    "complex control values": (_adapt(control=np.ones(16) + 1j), "complex"),
    "complex target": (lambda: gj.functionals.energy_density(
        target=np.tile(np.eye(2) + 0j, (36, 1, 1))), "target must be real"),
    "control a string": (_adapt(control="x"), "control values must be real numbers"),
    "adaptive of a string": (lambda: gj.functionals.adaptive("tanh(x)"), "control values"),
    "target a string": (lambda: gj.functionals.energy_density(target="x"), "target"),
    "metric an array": (_adapt(control=lambda x: x[:, 0], metric=np.ones((2, 2))), "metric"),
    "functional an array": (_adapt(control=lambda x: x[:, 0], functional=np.ones(2)),
                            "functional"),
    "boundary an array": (_adapt(control=lambda x: x[:, 0], boundary=np.ones(2)), "boundary"),
    "scale an array": (_adapt(control=lambda x: x[:, 0], scale=np.array(1.0)), "scale"),
    "scale None": (lambda: gj.functionals.adaptive(lambda x: x[:, 0], scale=None), "scale"),
    "cells nested deeper": (lambda: gj.QuadMesh(BASE.points, [[0, 1, 5, 4], [1, 2, [6], 5]]),
                            "cell 1 is"),
    "node_number outside": (lambda: gj.node_number(5, 1, (4, 4)), r"i = 5 is outside 1 \.\.\. 4"),
    "cell_number outside": (lambda: gj.cell_number(1, 4, (4, 4)), "j = 4 is outside"),
    "node_number of 1.5": (lambda: gj.node_number(1.5, 1, (4, 4)), "integers"),
    "contour 1e200 wide": (lambda: gj.domains.from_contour(
        1e200 * np.array([[0, 0], [1, 0], [1, 1], [0, 1.0]])), "1e\\+200 wide"),
    "contour rtol 'x'": (lambda: gj.domains.from_contour(
        np.array([[0, 0], [1, 0], [1, 1], [0, 1.0]]), rtol="x"), "rtol"),
    "point data a list": (lambda: gj.io.write("/tmp/never-written.vtu", BASE,
                                              point_data=[1, 2]), "point data must be a dict"),
    "format_report of {}": (lambda: gj.quality.format_report({}), "missing cell_type"),
    "measures which=3": (lambda: gj.quality.measures(BASE, which=3), "which must be"),
    "summarize a string": (lambda: gj.quality.summarize("x"), "must be real numbers"),
    "summarize complex": (lambda: gj.quality.summarize(np.ones(3) + 1j), "complex"),
    "simplices of None": (lambda: gj.simplices(None), "needs a gridjax Mesh"),
    "corner_triangles of triangles": (lambda: gj.corner_triangles(np.zeros((2, 3), int)),
                                      r"\(m, 4\) integer"),
    "coons of NaN sides": (lambda: gj.domains.coons(*[np.full((5, 2), np.nan)] * 4),
                           "bottom node 0 is not finite"),
    "from_mesh of None": (lambda: gj.boundary.from_mesh(None), "2D gridjax Mesh"),
    "from_mesh sliding ids": (lambda: gj.boundary.from_mesh(BASE, sliding=np.array([5, 6])),
                              "node ids"),
    "Segment node -1": (lambda: gj.boundary.Segment([-1, 1, 2], gj.boundary.Line((0, 0), (1, 0))),
                        "node ids must be >= 0, got -1"),
    "Segment node twice": (lambda: gj.boundary.Segment([0, 1, 1, 2],
                                                       gj.boundary.Line((0, 0), (1, 0))),
                           "lists node 1 twice"),
    "Segment closed 'no'": (lambda: gj.boundary.Segment([0, 1, 2], gj.boundary.Line(
        (0, 0), (1, 0)), closed="no"), "closed must be True or False"),
    "Face node -1": (lambda: gj.boundary.Face([-1, 0], None), "Face node ids must be >= 0"),
    "tet vertices strings": (lambda: gj.quality3d.tet_volume(np.zeros((1, 4, 3)).astype(str)),
                             "vertices must be real numbers"),
    "tet measure unknown": (lambda: gj.quality3d.tet_measures(np.eye(4, 3)[None], which=["x"]),
                            "unknown measure 'x'"),
    "metric tensors 2x2": (lambda: gj.quality3d.metric_aspect_ratio(np.eye(2)[None]),
                           r"\(\.\.\., 3, 3\)"),
    # the sweep's long tail (tests/scripts/fuzz)
    "second_differences of a string": (lambda: gj.oned.second_differences(
        "abc", np.linspace(0, 1, 3)), "x must be real numbers"),
    "second_differences lengths": (lambda: gj.oned.second_differences(
        np.linspace(0, 1, 5), np.zeros(4)), r"same length >= 3, got shapes \(5,\) and \(4,\)"),
    "second_differences NaN u": (lambda: gj.oned.second_differences(
        np.linspace(0, 1, 3), np.array([0, np.nan, 1.0])), "u is not finite"),
    "de_boor_weight folded x": (lambda: gj.oned.de_boor_weight(
        np.array([0, 0.6, 0.5, 1.0]), np.zeros(4), 0.1), "x is folded: cell 1"),
    "equidistribution_error 2D x": (lambda: gj.oned.equidistribution_error(
        np.zeros((3, 3)), lambda x: 1 + 0 * x), "1-D array of at least 2 nodes"),
    "equidistribution_error order 0": (lambda: gj.oned.equidistribution_error(
        np.linspace(0, 1, 3), lambda x: 1 + 0 * x, order=0), "order must be >= 1"),
    "mapped3 of an object": (lambda: gj.domains.mapped3(object()), "needs a 3D block"),
    "mapped3 of a planar domain": (lambda: gj.domains.mapped3(gj.domains.get("square")),
                                   "needs a 3D block.*got Domain"),
    "from_mesh3 of a QuadMesh": (lambda: gj.boundary.surfaces3d.from_mesh3(BASE),
                                 "TetMesh or HexMesh, got QuadMesh in 2D"),
    "orthogonal_targets interior object": (lambda: gj.functionals.orthogonal_targets(
        BASE, 0.1, interior=object()), "interior .* must be real numbers"),
    "Surface metric an array": (lambda: gj.surfaces.Surface(lambda p: p, metric=np.ones((2, 2))),
                                "metric must be one of 'exact', 'nodal'"),
    "energy_density kind a list": (lambda: gj.functionals.energy_density(kind=[]),
                                   "kind must be one of"),
    "custom name an array": (lambda: gj.functionals.custom(lambda J, g, d: d, name=np.ones(2)),
                             "name=...\\) must be a string"),
    "orthogonalize normal an array": (lambda: gj.functionals.orthogonalize(
        BASE, 0.1, normal=np.ones((2, 2))), "normal must be one of 'bisector', 'central'"),
    "arc_length_nodes n 2**70": (lambda: gj.surfaces.arc_length_nodes(
        lambda t: 1 + 0 * t, 0.0, 1.0, 2 ** 70), "must be <= 2147483647"),
    "octant_grid n 2**70": (lambda: gj.surfaces.octant_grid(n=2 ** 70), "must be <= 32768"),
    "curve grid shape []": (lambda: gj.surfaces.structured(gj.surfaces.ellipse(1, 0.5), []),
                            "number of nodes .* must be an integer"),
    "move_boundary max_halvings 'x'": (lambda: gj.moving.move_boundary(
        BASE, BASE.points, max_halvings="x"), "max_halvings must be an integer"),
    "lake wind_load C_w string": (lambda: _apps("lake").wind_load(
        BASE, lambda x, y: 1 + 0 * x, (1.0, 0.0), C_w="x"), "C_w .* must be a real number"),
    # array arguments of the small helpers (were converted unchecked: raw
    # ValueError/TypeError/IndexError from NumPy)
    "prokopov_map xi a string": (lambda: gj.domains.prokopov_map("x", 0.5),
                                 "xi must be real numbers"),
    "prokopov_jacobian shapes": (lambda: gj.domains.prokopov_jacobian(np.ones(3), np.ones(2)),
                                 r"xi and eta must broadcast.*\(3,\) and \(2,\)"),
    "names dim an array": (lambda: gj.domains.names(dim=np.ones((2, 2))),
                           "dim must be an integer"),
    "corner_jacobians_grid of 2.5": (lambda: gj.domains.corner_jacobians_grid(2.5),
                                     r"grid must have shape \(i\*, j\*, 2\)"),
    "transfinite3 of None": (lambda: gj.domains.transfinite3(None),
                             "transfinite3 grid must be real numbers"),
    "face_nodes of a string": (lambda: gj.domains.face_nodes("x", (3, 3, 3)),
                               "face_nodes needs a Block or six face callables"),
    "face_nodes check an array": (lambda: gj.domains.face_nodes(
        gj.domains.get("cube"), (3, 3, 3), check=np.ones((2, 2))), "check must be True or False"),
    "tfi3 faces of strings": (lambda: gj.domains.tfi3([np.array([["a", "b"]] * 3)] * 6),
                              "tfi3 face 'left' must be real numbers"),
    "Polyline.native nan": (lambda: gj.domains.Polyline([[0, 0], [1, 0.0]]).native(
        np.array([0.5, np.nan])), r"u\[1\] is nan"),
    "Curve.vertices n 'x'": (lambda: gj.domains.Curve(
        lambda t: np.stack([t, 0 * t], -1)).vertices("x"), "n must be an integer"),
    "Curve.vertices n 2**70": (lambda: gj.domains.Curve(
        lambda t: np.stack([t, 0 * t], -1)).vertices(2 ** 70), "n must be <="),
    "ImplicitSurface params 'x'": (lambda: gj.boundary.ImplicitSurface(
        lambda p, q: p[:, 0], params="x"), "ImplicitSurface params must be real numbers"),
    "Surfaces faces 2.5": (lambda: gj.boundary.Surfaces(faces=2.5),
                           "Surfaces faces must be None, a dict"),
    "Surfaces faces [3]": (lambda: gj.boundary.Surfaces(faces=[3]),
                           "Surfaces face 0 must be a Face"),
    "Surfaces method an array": (lambda: gj.boundary.Surfaces(method=np.ones((2, 2))),
                                 "unknown boundary method array"),
    "with_method an array": (lambda: gj.boundary.Boundary(None, "project").with_method(
        np.ones((2, 2))), "unknown boundary method array"),
    "from_mesh3 given 2.5": (lambda: gj.boundary.surfaces3d.from_mesh3(
        gj.domains.structured("cube", (3, 3, 3)), 2.5), "given must be None or a dict"),
    "control_values n_nodes an array": (lambda: gj.functionals.adaptive(
        np.ones(16)).control_values(np.ones((2, 2))), "n_nodes must be an integer"),
    "target_references simp 'x'": (lambda: gj.functionals.target_references(BASE, "x", None),
                                   "needs the mesh's Simplices"),
    "target_references mesh 'x'": (lambda: gj.functionals.target_references(
        "x", gj.simplices(BASE), None), "target_references needs a gridjax Mesh, got str"),
    "quad_warping of '0.3'": (lambda: gj.quality3d.quad_warping("0.3"), "Q must be real"),
    "quad_warping of []": (lambda: gj.quality3d.quad_warping([]), r"Q must be quadrilaterals"),
    "metric_conformality of 2.5": (lambda: gj.quality3d.metric_conformality(2.5),
                                   r"metric tensors must have shape \(\.\.\., 3, 3\)"),
    "Surface.normal uv 'x'": (lambda: gj.surfaces.bump().normal("x"), "uv must be real"),
    "Surface.metric_tensor uv complex": (lambda: gj.surfaces.bump().metric_tensor(
        np.array([0.5, 0.5 + 1j])), "uv must be real"),
    "bicubic_spline x 'x'": (lambda: gj.surfaces.bicubic_spline(
        "x", np.linspace(0, 1, 5), np.ones((5, 5))), "axis x must be real numbers"),
    "height_field y {}": (lambda: gj.surfaces.height_field(
        np.linspace(0, 1, 5), {}, np.ones((5, 5))), "axis y must be real numbers"),
    "tabulated u of strings": (lambda: gj.surfaces.tabulated(
        np.ones((5, 5, 3)), u=np.array(list("abcde"))), "axis u must be real numbers"),
    # FEM: points converted unchecked; NaN or singular matrices were a runtime
    # error from inside the host callback
    "fem points a string": (lambda: gj.fem.assemble_system(BASE, points="x"),
                            "points must be real numbers"),
    "chapter12_errors points 2**70": (lambda: gj.fem.chapter12_errors(
        BASE, np.zeros(16), lambda x, y: 0 * x, points=2 ** 70), "points must be real numbers"),
    "sparse_solve NaN value": (lambda: gj.fem.sparse_solve(
        np.array([0, 1]), np.array([0, 1]), np.array([1.0, np.nan]), np.ones(2)),
        r"vals\[1\] is nan"),
    "sparse_solve singular": (lambda: gj.fem.sparse_solve(
        np.array([0, 1]), np.array([0, 1]), np.array([1.0, 0.0]), np.ones(2)),
        "2 x 2 sparse matrix is singular"),
    "fem.solve r 1e308": (lambda: gj.fem.solve(BASE, r=1e308),
                          r"assembled FEM system's values\[\d+\] is inf"),
    "fem.solve r 0": (lambda: gj.fem.solve(BASE, r=0.0), "16 x 16 sparse matrix is singular"),
    "problem_12 eps 1e308": (lambda: gj.fem.problem_12(1e308), "eps must be <= 1e150"),
    # oned: functions given as values, params, counts and the weight's numbers
    "equidistribute weight a string": (lambda: gj.oned.equidistribute("x", 5),
                                       "weight .a callable, nodal values or samples. must"),
    "harmonic_grid f a dict": (lambda: gj.oned.harmonic_grid({}, 5), "f .a callable, nodal"),
    "params for f(x)": (lambda: gj.oned.equidistribution_error(
        np.linspace(0, 1, 5), lambda x: 1 + 0 * x, params=2.5),
        "params= needs weight to be a callable f.x, params.; <lambda> does not take two"),
    "params a string": (lambda: gj.oned.equidistribute(lambda x, p: 1 + p * x, 5, params="x"),
                        "params must be real numbers"),
    "params 2**70": (lambda: gj.oned.de_boor(lambda x, p: p * x ** 2, 5, params=[2 ** 70]),
                     r"params\[0\] must be real numbers"),
    "equidistribution_error order 2**70": (lambda: gj.oned.equidistribution_error(
        np.linspace(0, 1, 5), lambda x: 1 + 0 * x, order=2 ** 70), "order must be <= 1000"),
    "equidistribution_error subdivide 2**70": (lambda: gj.oned.equidistribution_error(
        np.linspace(0, 1, 5), lambda x: 1 + 0 * x, subdivide=2 ** 70), "subdivide must be <="),
    "de_boor_weight eps 'x'": (lambda: gj.oned.de_boor_weight(
        np.linspace(0, 1, 5), np.linspace(0, 1, 5) ** 2, "x"), "parameter eps must be a number"),
    "de_boor_weight exponent an array": (lambda: gj.oned.de_boor_weight(
        np.linspace(0, 1, 5), np.linspace(0, 1, 5) ** 2, 0.1, np.ones((2, 2))),
        "exponent must be one number"),
    "line_mesh of a string": (lambda: gj.oned.line_mesh("x"), "x must be real numbers"),
    "oned.points of a string": (lambda: gj.oned.points("x"), "needs a 1D result or a LineMesh"),
    # fd: the arrays of the step functions
    "nodal_derivatives grid 'x'": (lambda: gj.fd.nodal_derivatives("x", np.ones((4, 4))),
                                   "grid must be real numbers"),
    "nodal_derivatives grid []": (lambda: gj.fd.nodal_derivatives([], np.ones((4, 4))),
                                  r"grid must have shape \(i\*, j\*, 2\)"),
    "winslow_step control a string": (lambda: gj.fd.winslow_step(
        BASE.points.reshape(4, 4, 2), np.ones((4, 4), bool), control="x"),
        "control must be None or a JAX callable"),
    "winslow_step values 2.5": (lambda: gj.fd.winslow_step(
        BASE.points.reshape(4, 4, 2), np.ones((4, 4), bool), values=2.5),
        r"values must have shape \(4, 4\), got \(\)"),
    # apps: the lake's mesh and depth, a contour's NaN, points of the wrong shape
    "lake wind_load of a string": (lambda: _apps("lake").wind_load(
        "x", lambda x, y: 1 + 0 * x, (1.0, 0.0)), "needs the lake's gridjax QuadMesh, got str"),
    "lake wind_load of a TriMesh": (lambda: _apps("lake").wind_load(
        TRI, lambda x, y: 1 + 0 * x, (1.0, 0.0)), "QuadMesh, got TriMesh"),
    "lake wind_load depth a string": (lambda: _apps("lake").wind_load(
        BASE, "x", (1.0, 0.0)), "depth must be a callable"),
    "lake compare depth a string": (lambda: _apps("lake").compare(
        _LAKE_RUN(), _LAKE_RUN(), "x"), "depth must be a callable"),
    "synthetic_bathymetry NaN contour": (lambda: _apps("bathymetry").synthetic_bathymetry(
        np.array([[0, 0], [np.nan, 0], [1, 1], [0, 1.0]])), r"contour\[1, 0\] is nan"),
    "inside_contour points 2.5": (lambda: _apps("bathymetry").inside_contour(
        np.array([[0, 0], [1, 0], [1, 1], [0, 1.0]]), 2.5), r"points must have shape \(p, 2\)"),
    "shore_distance points (1, 4, 2)": (lambda: _apps("bathymetry").shore_distance(
        np.array([[0, 0], [1, 0], [1, 1], [0, 1.0]]), np.ones((1, 4, 2))), r"\(1, 4, 2\)"),
    # plot options (were matplotlib's own errors: FreeType, colour parsing, ...)
    "plot dpi 2.5": (lambda: gj.plot.plot_history({"energy": [1.0, 0.5]}, "/tmp/h.png",
                                                  dpi=2.5), "dpi must be >= 10"),
    "plot dpi 2**70": (lambda: gj.plot.plot_history({"energy": [1.0, 0.5]}, "/tmp/h.png",
                                                    dpi=2 ** 70), "65536 pixels a side"),
    "compare figsize 'x'": (lambda: gj.plot.compare(BASE, BASE, "/tmp/c.png", figsize="x"),
                            "figsize must be real numbers"),
    "compare titles 2.5": (lambda: gj.plot.compare(BASE, BASE, "/tmp/c.png", titles=2.5),
                           "titles must be two titles"),
    "compare of a LineMesh": (lambda: gj.plot.compare(gj.LineMesh.uniform(0, 1, 3), BASE,
                                                      "/tmp/c.png"), "compare draws 2D and 3D"),
    "compare HexMesh with QuadMesh": (lambda: gj.plot.compare(
        gj.domains.structured("cube", (3, 3, 3)), BASE, "/tmp/c.png"),
        "two planar meshes or two in space, got a HexMesh and a QuadMesh"),
    "volume_faces of a string": (lambda: gj.plot.volume_faces("x"), "needs a TetMesh or HexMesh"),
    "histogram measures []": (lambda: gj.plot.plot_quality_histogram(BASE, []),
                              "at least one measure"),
    "histogram bins 'x'": (lambda: gj.plot.plot_quality_histogram(BASE, bins="x"),
                           "bins must be an integer"),
    "histogram ncols an array": (lambda: gj.plot.plot_quality_histogram(
        BASE, ncols=np.ones((2, 2))), "ncols must be an integer"),
    "barrier_values node 'x'": (lambda: gj.plot.barrier_values(BASE, "x", [0.5], [0.5]),
                                "node must be an integer"),
    "barrier_values xs 'x'": (lambda: gj.plot.barrier_values(BASE, 5, "x", [0.5]),
                              "xs must be real numbers"),
    "barrier_values functional 'x'": (lambda: gj.plot.barrier_values(
        BASE, 5, [0.5], [0.5], functional="x"), "unknown functional 'x'"),
    "barrier_surface of a LineMesh": (lambda: gj.plot.barrier_surface(
        gj.LineMesh.uniform(0, 1, 3)), "needs a 2D gridjax Mesh, got LineMesh"),
    "barrier_surface node 'x'": (lambda: gj.plot.barrier_surface(node="x"),
                                 "node must be an integer"),
    "barrier_surface extent 'x'": (lambda: gj.plot.barrier_surface(n=5, extent="x"),
                                   "extent must be real numbers"),
    "barrier_surface levels None": (lambda: gj.plot.barrier_surface(n=5, levels=None),
                                    "levels must be an integer"),
    "barrier_surface zmax -1": (lambda: gj.plot.barrier_surface(n=5, zmax=-1),
                                "zmax = -1.0 must be above the minimum"),
    "plot_mesh color 'x'": (lambda: gj.plot.plot_mesh(BASE, color="x"),
                            "color must be a matplotlib colour"),
    "plot_mesh linewidth 'x'": (lambda: gj.plot.plot_mesh(BASE, linewidth="x"),
                                "linewidth must be a real number"),
    "plot_quality ax 'x'": (lambda: gj.plot.plot_quality(BASE, ax="x"),
                            "ax must be matplotlib axes"),
    "plot_quality cmap 'x'": (lambda: gj.plot.plot_quality(BASE, cmap="x"),
                              "cmap must be a matplotlib colour map"),
    "plot_quality vmin 'x'": (lambda: gj.plot.plot_quality(BASE, vmin="x"),
                              "vmin must be a real number"),
    "plot_quality log an array": (lambda: gj.plot.plot_quality(BASE, log=np.ones((2, 2))),
                                  "log must be True or False"),
    "plot_quality bad_color 'x'": (lambda: gj.plot.plot_quality(BASE, bad_color="x"),
                                   "bad_color must be a matplotlib colour"),
    # accepted silently before: ignored (c_a without a control, a lake_grid
    # control without adapt), flattened (line_mesh of (n, 2)), cut to its real
    # part (a complex wind), or kept for a later failure (a mapping that is not
    # callable, a NaN grid)
    "winslow_step c_a 'x'": (lambda: gj.fd.winslow_step(
        BASE.points.reshape(4, 4, 2), np.ones((4, 4), bool), c_a="x"), "c_a must be a real"),
    "winslow_step NaN grid": (lambda: gj.fd.winslow_step(
        np.where(np.arange(32).reshape(4, 4, 2) == 5, np.nan, BASE.points.reshape(4, 4, 2)),
        np.ones((4, 4), bool)), r"grid\[0, 2, 1\] is nan"),
    "line_mesh of (n, 2)": (lambda: gj.oned.line_mesh(np.ones((5, 2))),
                            r"x must be nodes \(n,\) or \(n, 1\)"),
    "with_derivative of a string": (lambda: gj.oned.with_derivative("x"), "needs a callable"),
    "lake wind complex": (lambda: _apps("lake").wind_load(
        BASE, lambda x, y: 1 + 0 * x, np.array([1.0 + 1j, 0.0])), "wind must be"),
    "lake_grid control a string": (lambda: _apps("lake").lake_grid(
        np.array([[0, 0], [1, 0], [1, 1], [0, 1.0]]), control="x"), "control must be None or"),
    "Domain mapping a string": (lambda: gj.domains.Domain(
        "d", *(getattr(gj.domains.get("square"), k) for k in ("bottom", "right", "top", "left")),
        mapping="x"), "mapping must be None or a callable"),
    "lake wind_load of None": (lambda: _apps("lake").wind_load(
        None, lambda x, y: 1 + 0 * x, (1.0, 0.0)), "QuadMesh, got NoneType"),
    "lake cell_velocities of None": (lambda: _apps("lake").cell_velocities(
        None, np.zeros(16), lambda x, y: 1 + 0 * x), "QuadMesh, got NoneType"),
    "fem.solve r the int 0": (lambda: gj.fem.solve(BASE, r=0), "sparse matrix is singular"),
    "barrier_surface zmax 1e308": (lambda: gj.plot.barrier_surface(n=5, zmax=1e308),
                                   "at most 1e12 times it"),
    "PhysicalGroups blocks 'x'": (lambda: gj.io.PhysicalGroups(np.zeros(9, int), "x"),
                                  "blocks must be a tuple of .cell type, cells, tags."),
}


def _LAKE_RUN():
    lake = _apps("lake")
    return lake.circulation(BASE, lambda x, y: 1 + 0 * x, wind=(1.0, 0.0))


def test_histogram_of_equal_values():
    """A measure whose values are equal up to rounding (the triangles of a
    uniform grid) is one bin around them (NumPy could not make the bins)."""
    fig = gj.plot.plot_quality_histogram(TRI, bins=5)
    assert len(fig.axes) >= 1


def test_huge_integers_are_numbers():
    """A Python int beyond int64 (2**70) given for a real parameter is the number
    it is (it was a raw TypeError/OverflowError of NumPy or of a jitted kernel)."""
    c = np.array([[0, 0], [1, 0], [1, 1], [0, 1.0]])
    bathy = _apps("bathymetry").synthetic_bathymetry(c, n=9, h_max=2 ** 70,
                                                     tilt_direction=2 ** 70)
    assert np.isfinite(bathy.depth).all()
    load = _apps("lake").wind_load(BASE, lambda x, y: 1 + 0 * x, (1.0, 0.0), C_w=2 ** 70)
    assert np.isfinite(load).all()


@pytest.mark.parametrize("name", list(CLASS_4_AND_8))
def test_bad_numbers_and_shapes_are_named(name):
    call, says = CLASS_4_AND_8[name]
    pts = BASE.points.copy()
    with pytest.raises(gj.GridError, match=says):
        call()
    assert np.array_equal(BASE.points, pts)


def test_nodes_off_their_curve_are_named_when_snapped():
    """Nodes of a segment that do not lie on its curve are moved onto it (the
    book's boundary methods need them there); when the curve is plainly not the
    one they lie on -- here the bottom side given as y = 0.1 -- a MeshWarning
    names the node and how far off it was.  The right curve, or nodes off it
    by rounding only, stay silent."""
    chain = [[0, 1, 2, 3]]
    off = gj.boundary.Boundary([gj.boundary.Segment(chain[0], gj.boundary.Line(
        (0, 0.1), (1, 0.1)))], "project")
    with pytest.warns(errors.MeshWarning, match=r"node \d lies 0\.3 edge lengths off the curve "
                                            "of segment 0"):
        r = gj.optimize(BASE, boundary=off, max_iter=3)
    assert np.allclose(np.asarray(r.mesh.points)[[0, 1, 2, 3], 1], 0.1)
    pts = BASE.points.copy()
    pts[1, 1] += 1e-9                                  # rounding: below 1e-3 of an edge
    with warnings.catch_warnings():
        warnings.simplefilter("error", errors.MeshWarning)
        gj.optimize(BASE.with_points(pts), boundary=gj.boundary.Boundary(
            [gj.boundary.Segment(chain[0], gj.boundary.Line((0, 0), (1, 0)))], "project"),
            max_iter=3)
