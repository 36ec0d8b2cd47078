"""benchmarks/bench_gmsh.py: gridjax against Gmsh's optimisers.

The quality measure is checked against gridjax's own energy density (no Gmsh
needed); the end-to-end run (quick mode, one repetition, in a subprocess)
needs the optional ``gmsh`` package and is skipped without it.
"""
import json
import math
import subprocess
import sys
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

import gridjax as gj
from gridjax import assemble as asm

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks import bench_gmsh as bench  # noqa: E402

INPUTS = ("tri", "quad", "tri_tangled", "quad_tangled")


def test_quality_reference_shapes():
    q, inv = bench.element_quality(np.array([[0, 0], [1, 0], [0.5, math.sqrt(3) / 2]]),
                                   np.array([[0, 1, 2]]))
    assert q[0] == pytest.approx(1.0) and not inv[0]
    q, inv = bench.element_quality(np.array([[0, 0], [2, 0], [2, 2], [0, 2.0]]),
                                   np.array([[0, 1, 2, 3]]))
    assert q[0] == pytest.approx(1.0) and not inv[0]
    # right isosceles triangle: 1/e = sqrt(3)/2
    q, _ = bench.element_quality(np.array([[0, 0], [1, 0], [0, 1.0]]), np.array([[0, 1, 2]]))
    assert q[0] == pytest.approx(math.sqrt(3) / 2)
    # clockwise triangle, non-convex quad: inverted, quality 0
    q, inv = bench.element_quality(np.array([[0, 0], [0, 1], [1, 0.0]]), np.array([[0, 1, 2]]))
    assert inv[0] and q[0] == 0.0
    q, inv = bench.element_quality(np.array([[0, 0], [2, 0], [0.5, 0.5], [0, 2.0]]),
                                   np.array([[0, 1, 2, 3]]))
    assert inv[0] and q[0] == 0.0


@pytest.mark.parametrize("kind", ["quad", "tri"])
def test_quality_is_inverse_of_gridjax_energy_density(kind):
    """Per simplex, 1/e equals 1 / (gridjax energy_density) on an unfolded mesh."""
    mesh = gj.domains.structured("swan", (9, 9))
    rng = np.random.default_rng(3)
    mesh, _ = bench.jitter(mesh, 0.3, rng)
    if kind == "tri":
        mesh = gj.TriMesh.from_quads(mesh)
    free = mesh.with_fixed(np.zeros(mesh.n_nodes, bool))        # every simplex active
    prob, spec = asm.build(free, gj.functionals.energy_density())
    e = np.asarray(asm.simplex_energies(jnp.asarray(free.points), prob, spec)) \
        / np.asarray(prob.weight)
    x = mesh.points[mesh.cells]
    if kind == "quad":
        A = np.stack([np.roll(x, -1, 1) - x, np.roll(x, 1, 1) - x], axis=-1)
    else:
        A = np.stack([x[:, 1] - x[:, 0], x[:, 2] - x[:, 0]], axis=-1) @ bench.C_INV_TRI
    _, per_simplex = bench._inv_energy(A)
    np.testing.assert_allclose(np.sort(per_simplex.ravel()), np.sort(1.0 / e), rtol=1e-12)
    q, inv = bench.element_quality(mesh.points, mesh.cells)
    assert not inv.any()
    np.testing.assert_allclose(q, per_simplex.reshape(mesh.n_cells, -1).mean(1), rtol=1e-14)


def test_inputs_are_as_described():
    rec = bench.Recorder()
    m = bench.build_inputs("swan", 11, 0.3, 0.05, 1.5, 0, rec)
    assert set(m) == set(INPUTS)
    for name in ("tri", "quad"):
        assert gj.count_folded(m[name]) == 0
    for name in ("tri_tangled", "quad_tangled"):
        assert gj.count_folded(m[name]) > 0
    for name in INPUTS:   # boundary nodes untouched
        np.testing.assert_array_equal(m[name].points[m[name].fixed],
                                      m["quad"].points[m["quad"].fixed])
    assert len(bench.boundary_loop(m["tri"])) == int(m["tri"].fixed.sum())


def test_without_gmsh_reports_and_exits_cleanly(monkeypatch, tmp_path, capsys):
    monkeypatch.setattr(bench, "import_gmsh", lambda: (None, "ImportError: no gmsh"))
    out = bench.main(["--quick", "--json", str(tmp_path / "g.json")])
    assert out["skipped"] == "ImportError: no gmsh"
    assert "not available" in capsys.readouterr().out
    assert json.loads((tmp_path / "g.json").read_text())["skipped"]


@pytest.mark.slow   # the whole --quick benchmark (a minute); test_inputs_are_as_described checks its inputs by default
def test_quick_run_end_to_end(tmp_path):
    pytest.importorskip("gmsh")
    path = tmp_path / "gmsh.json"
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_gmsh.py"),
                           "--quick", "--repeat", "1", "--json", str(path)],
                          capture_output=True, text=True, timeout=240, cwd=ROOT)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "input" in proc.stdout and "gj.untangle" in proc.stdout
    out = json.loads(path.read_text())
    assert out["size"] == "21x21"
    cases = {r["case"] for r in out["records"]}
    expected = set()
    for inp in ("tri", "quad"):
        expected |= {f"{inp}/gj.optimize(newton)", f"{inp}/gj.optimize(block_jacobi)"}
    for inp in ("tri_tangled", "quad_tangled"):
        expected |= {f"{inp}/gj.untangle", f"{inp}/gj.untangle(optimize=False)",
                     f"{inp}/gmsh UntangleMeshGeometry"}
    for inp in INPUTS:
        expected |= {f"{inp}/input (before)", f"{inp}/gmsh Laplace2D(niter=10)",
                     f"{inp}/gmsh Relocate2D(niter=10)", f"{inp}/gmsh UntangleMeshGeometry"}
    assert expected <= cases, expected - cases
    val = {(r["case"], r["metric"]): r["value"] for r in out["records"]}
    for case in expected:
        for metric in ("inverted", "min_quality", "mean_quality", "boundary_moved"):
            assert (case, metric) in val, (case, metric)
        if "/gj." in case:
            assert val[(case, "inverted")] == 0, case
            assert val[(case, "boundary_moved")] == 0.0, case
            assert val[(case, "converged")] is True, case
            assert val[(case, "min_quality")] > 0, case
        if "/gmsh" in case or "/gj." in case:
            assert val[(case, "seconds")] > 0, case
    for inp in ("tri_tangled", "quad_tangled"):
        assert val[(f"{inp}/input (before)", "inverted")] > 0
    assert all(c["ok"] for c in out["checks"]), [c for c in out["checks"] if not c["ok"]]
    metrics = {r["metric"] for r in out["ratios"]}
    assert {"time gmsh/gridjax", "min_quality gmsh/gridjax",
            "mean_quality gmsh/gridjax"} <= metrics
    assert all(np.isfinite(r["value"]) and r["value"] >= 0 for r in out["ratios"])


def test_disc_with_hole_and_its_swirl():
    """The untangling benchmark's input (benchmarks/bench_untangle.py): a
    counter-clockwise annulus mesh, two boundary loops (the hole's clockwise),
    both circles fixed; the swirl folds triangles, keeps the fixed nodes, and is
    undone exactly by the opposite swirl."""
    from benchmarks.common import disc_with_hole, vortex
    m = disc_with_hole(2000)
    assert abs(m.n_cells - 2000) < 100 and gj.count_folded(m) == 0
    r = np.hypot(*m.points[m.fixed].T)
    assert np.all(np.isclose(r, 0.3) | np.isclose(r, 1.0))
    area = m.points[m.cells]
    area = ((area[:, 1, 0] - area[:, 0, 0]) * (area[:, 2, 1] - area[:, 0, 1])
            - (area[:, 1, 1] - area[:, 0, 1]) * (area[:, 2, 0] - area[:, 0, 0])).sum() / 2
    assert area == pytest.approx(np.pi * (1 - 0.3 ** 2), rel=2e-3)    # polygon vs circles
    loops = bench.boundary_loops(m)
    assert [len(lp) for lp in loops] == [int(np.isclose(r, 1.0).sum()),
                                         int(np.isclose(r, 0.3).sum())]
    with pytest.raises(ValueError, match="more than one loop"):
        bench.boundary_loop(m)
    s = vortex(m, 9.0)
    assert gj.count_folded(s) > 0
    np.testing.assert_array_equal(s.points[m.fixed], m.points[m.fixed])
    c = np.array([0.65, 0.0])
    d0, d1 = m.points - c, s.points - c
    np.testing.assert_allclose(np.hypot(*d1.T), np.hypot(*d0.T), rtol=1e-13)   # a rotation
    # the opposite swirl about the same centre gives the mesh back
    back = vortex(s, -9.0)
    np.testing.assert_allclose(back.points, m.points, atol=1e-13)


def test_untangle_benchmark_quick_runs(tmp_path):
    """bench_untangle.py on a 3k-triangle swirled disc: gridjax unfolds it (its
    own checks: no inverted triangle, boundary fixed); with Gmsh installed its
    three methods run and the ratios are printed."""
    from benchmarks import bench_untangle
    path = tmp_path / "u.json"
    out = bench_untangle.main(["--quick", "--sizes", "3000", "--json", str(path)])
    assert out["exit_code"] == 0
    data = json.loads(path.read_text())
    assert data["checks"] and all(c["ok"] for c in data["checks"])
    rec = {(r["case"], r["metric"]): r["value"] for r in data["records"]}
    assert rec[("input", "inverted")] > 0
    assert rec[("gridjax untangle", "inverted")] == 0
    if bench.import_gmsh()[0] is not None:
        assert {r["name"].split("/")[0] for r in data["ratios"]} >= {
            "laplace2d_x10_over_untangle", "untanglemeshgeometry_over_untangle"}
