"""Smoke test of benchmarks/: the hand-written kernels agree with the library.

Correctness only (no timing assertions): the closed-form JAX kernel of the
book's (5.21)-(5.22) and the NumPy iteration must reproduce the library's
autodiff E, R, B (1e-10 relative) and its block-Jacobi iterates (1e-9); the
benchmark script runs end to end at toy size and writes its JSON.
"""
import json
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gridjax as gj
from gridjax import assemble as asm

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks import bench_block_jacobi as bench  # noqa: E402
from benchmarks import closed_form as cf  # noqa: E402
from benchmarks import numpy_block_jacobi as nbj  # noqa: E402

RTOL = 1e-10


def rel(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return np.max(np.abs(a - b)) / max(np.max(np.abs(a)), 1e-300)


def meshes():
    yield "square", bench.perturbed_square(13, seed=2)
    yield "quarter_annulus", gj.domains.structured("quarter_annulus", (11, 9))
    yield "horseshoe", gj.domains.structured("horseshoe", (12, 12))


@pytest.mark.parametrize("name,mesh", list(meshes()), ids=lambda v: v if isinstance(v, str) else "")
def test_closed_form_kernel_matches_autodiff(name, mesh):
    prob, spec = asm.build(mesh, gj.functionals.harmonic())
    x = jnp.asarray(mesh.points)
    ad, closed, e = jax.jit(lambda x: (asm.energy_residual_blocks(x, prob, spec),
                                       cf.energy_residual_blocks(x, prob),
                                       cf.energy(x, prob)))(x)
    for u, v in zip(ad, closed):
        assert rel(u, v) <= RTOL
    assert float(e) == pytest.approx(float(ad[0]), rel=RTOL)
    # fixed rows: zero residual, identity block
    fixed = mesh.fixed
    assert np.all(np.asarray(closed[1])[fixed] == 0)
    assert np.all(np.asarray(closed[2])[fixed] == np.eye(2))


def test_closed_form_adaptive_metric_matches_autodiff():
    """The general (5.21)-(5.22) with f != 0: frozen metric at the corner node."""
    mesh = bench.perturbed_square(11, seed=4)
    f = lambda p: jnp.tanh(8 * (p[:, 0] - 0.4)) + 0.3 * p[:, 1] ** 2  # noqa: E731
    prob, spec = asm.build(mesh, gj.functionals.adaptive(f, c_a=0.5))
    x = jnp.asarray(mesh.points)
    ad, closed = jax.jit(lambda x: (
        asm.energy_residual_blocks(x, prob, spec, asm.nodal_metric(x, prob, spec)),
        cf.energy_residual_blocks(x, prob, asm.nodal_metric(x, prob, spec))))(x)
    for u, v in zip(ad, closed):
        assert rel(u, v) <= RTOL


def test_folded_simplex_gives_inf_energy_and_zero_terms():
    mesh = bench.perturbed_square(7, seed=0)
    p = mesh.points.copy()
    k = np.flatnonzero(mesh.movable)[0]
    p[k] += 0.9 / 6 * np.array([1.5, 1.5])             # folds some corner triangles
    bad = mesh.with_points(p)
    prob, spec = asm.build(bad, gj.functionals.harmonic())
    x = jnp.asarray(bad.points)
    ad, closed = jax.jit(lambda x: (asm.energy_residual_blocks(x, prob, spec),
                                    cf.energy_residual_blocks(x, prob)))(x)
    assert not np.isfinite(float(ad[0])) and not np.isfinite(float(closed[0]))
    for u, v in zip(ad[1:], closed[1:]):
        assert rel(u, v) <= RTOL


def test_numpy_kernel_and_iterates_match_library():
    mesh = bench.perturbed_square(17, seed=1)
    prob, spec = asm.build(mesh, gj.functionals.harmonic())
    p = nbj.NumpyProblem(prob)
    E, R, B = asm.assemble(mesh, gj.functionals.harmonic())
    En, Rn, Bn = nbj.energy_residual_blocks(mesh.points, p)
    assert En == pytest.approx(E, rel=RTOL)
    assert rel(R, Rn) <= RTOL and rel(B, Bn) <= RTOL
    x = jnp.asarray(mesh.points)
    # the same iterates after a few iterations of one chunk
    C = 5
    out = bench.make_chunk(prob, spec)(x, C)
    it = int(out[3])
    xn, _, hist = nbj.iterate(mesh.points, p, C, cap="tau_cap" in bench.COLUMNS)
    assert it == len(hist) == C
    assert np.max(np.abs(np.asarray(out[0]) - xn)) <= 1e-9
    np.testing.assert_allclose(bench.history_column(out[6], "tau", it),
                               [h["tau"] for h in hist], rtol=0, atol=bench.ATOL_TAU)


def test_benchmark_script_runs_tiny(tmp_path, capsys):
    path = tmp_path / "bench.json"
    out = bench.main(["--tiny", "--json", str(path)])
    data = json.loads(path.read_text())
    assert data["mode"] == "tiny" and data["machine"]["jax"] == jax.__version__
    assert all(c["ok"] for c in data["checks"]) and len(data["checks"]) >= 11
    metrics = {(r["case"], r["metric"]) for r in data["records"]}
    assert ("iteration", "ms_per_iteration") in metrics
    assert ("iteration", "exponent_p") in metrics
    assert {r["case"] for r in data["ratios"]} >= {"autodiff_over_closed_form",
                                                   "numpy_over_gridjax"}
    for r in data["records"]:
        assert set(r) == {"case", "size", "metric", "value", "unit"}
    assert out["records"] == data["records"]
    assert "ratios:" in capsys.readouterr().out


@pytest.mark.slow   # two revisions in subprocesses; test_benchmark_script_runs_tiny runs the core benchmark by default
def test_core_benchmark_quick_runs_both_revisions(tmp_path, capsys):
    """bench_core.py --quick measures the previous revision (git archive) and the
    working tree in subprocesses and prints the ratio line.  Machinery only: the
    gate is opened wide (--max-ratio), timing is not asserted here; toy size, and
    the adaptive run_chunk left out (its compilation would double the time)."""
    import subprocess
    from benchmarks import bench_core
    rev = subprocess.run(["git", "-C", str(ROOT), "cat-file", "-e",
                          f"{bench_core.DEFAULT_BASELINE}^{{commit}}"], capture_output=True)
    if rev.returncode:
        pytest.skip(f"baseline {bench_core.DEFAULT_BASELINE} not in this clone")
    path = tmp_path / "core.json"
    out = bench_core.main(["--quick", "--size", "17", "--iters", "4", "--repeat", "1",
                           "--only", "harmonic,assembly",
                           "--max-ratio", "1e6", "--json", str(path)])
    assert out["exit_code"] == 0
    text = capsys.readouterr().out
    assert "ratio new/old per iteration:" in text.splitlines()[-1]
    data = json.loads(path.read_text())
    assert all(c["ok"] for c in data["checks"]) and len(data["checks"]) == 2
    names = {r["name"] for r in data["ratios"]}
    assert names == {f"new_over_old/17x17/{k}" for k in ("harmonic", "assembly")}
    assert all(r["value"] > 0 for r in data["ratios"])
    assert data["workers"]["old"][0]["gridjax_file"] != data["workers"]["new"][0]["gridjax_file"]


def test_kuhn_split_and_judge_of_the_3d_benchmark():
    """The 6 tetrahedra per hexahedron tile the cell positively; the judge
    sees the TFI block unfolded and a pushed-through node folded."""
    from benchmarks import bench_3d
    mesh = gj.domains.structured("twisted_cube", (4, 4, 4))
    x = mesh.points[bench_3d.kuhn_tets(mesh)]
    vol = np.linalg.det(np.stack([x[:, 1] - x[:, 0], x[:, 2] - x[:, 0], x[:, 3] - x[:, 0]], -1))
    assert vol.min() > 0
    assert vol.sum() / 6 == pytest.approx(gj.HexMesh._signed_measure(mesh.points, mesh.cells).sum())
    j = bench_3d.judge(mesh, mesh.points)
    assert j["folded_hexes"] == 0 and j["nonpositive_kuhn_tets"] == 0 and j["boundary_moved"] == 0
    p = mesh.points.copy()
    k = np.flatnonzero(mesh.movable)[0]
    p[k] += 2.0 * (p[mesh.cells[0, 6]] - p[mesh.cells[0, 0]])
    assert bench_3d.judge(mesh, p)["folded_hexes"] > 0


@pytest.mark.slow
def test_3d_benchmark_quick_runs(tmp_path, capsys):
    """bench_3d.py --quick end to end (9^3, 13^3; peers at 9^3).  Slow: compiling
    the 3D block-Jacobi and Newton programs takes tens of seconds per shape."""
    from benchmarks import bench_3d
    path = tmp_path / "3d.json"
    out = bench_3d.main(["--quick", "--repeat", "1", "--json", str(path)])
    assert out["exit_code"] == 0
    data = json.loads(path.read_text())
    assert data["mode"] == "quick" and all(c["ok"] for c in data["checks"])
    val = {(r["case"], r["size"], r["metric"]): r["value"] for r in data["records"]}
    for n in ("9^3", "13^3"):
        assert val[("iteration", n, "bj_ms_per_iteration")] > 0
        assert val[("iteration", n, "newton_ms_per_iteration")] > 0
    names = {r["name"] for r in data["ratios"]}
    assert {"exponent/9^3..13^3/bj_iteration", "exponent/9^3..13^3/newton_iteration"} <= names
    assert val[("peer/gj.optimize(newton)", "9^3", "folded_hexes")] == 0
    assert "ratios:" in capsys.readouterr().out


@pytest.mark.slow
def test_newton_benchmark_quick_runs(tmp_path):
    """bench_newton.py --quick (33^2, 65^2): every linear solver of Newton
    reaches the uniform grid, the TMOP ratios are written when PyMFEM is there."""
    from benchmarks import bench_newton
    path = tmp_path / "newton.json"
    out = bench_newton.main(["--quick", "--repeat", "1", "--json", str(path)])
    assert out["exit_code"] == 0
    data = json.loads(path.read_text())
    assert data["mode"] == "quick" and data["checks"] and all(c["ok"] for c in data["checks"])
    names = {r["name"] for r in data["ratios"]}
    assert "exponent/newton_auto" in names
    try:
        import mfem  # noqa: F401
        assert {"tmop_over_gridjax/33x33", "tmop_over_gridjax/65x65"} <= names
    except ImportError:
        pass


@pytest.mark.slow
def test_compile_benchmark_quick_runs(tmp_path):
    """bench_compile.py --quick: both XLA CPU emitter settings in fresh
    subprocesses give the same converged grids, and the ratios are written."""
    from benchmarks import bench_compile
    path = tmp_path / "compile.json"
    assert bench_compile.main(["--quick", "--json", str(path)]) == 0
    data = json.loads(path.read_text())
    assert all(c["ok"] for c in data["checks"]) and len(data["checks"]) == 7
    ratios = {r["name"]: r["value"] for r in data["ratios"]}
    for dim in ("2d", "3d"):
        assert ratios[f"{dim}_compile_classic_over_fusion"] > 0
        assert ratios[f"{dim}_warm_classic_over_fusion"] > 0
    val = {(r["case"], r["metric"]): r["value"] for r in data["records"]}
    assert val[("3d classic", "xla_s")] > 0 and val[("2d fusion", "compile_s")] > 0
