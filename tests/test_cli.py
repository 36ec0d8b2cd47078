"""The command line: every subcommand run as ``python -m gridjax.cli`` on small meshes,
exit codes, and the one-line error messages (checked in-process where no solver runs)."""
import json
import os
import re
import subprocess
import sys
import time

import warnings

import numpy as np
import pytest

import gridjax as gj
from gridjax.cli import ExpressionError, main, parse_expression

pytest.importorskip("meshio")

PROGRESS = re.compile(r"it\s+\d+\s+energy\s+\S+\s+residual\s+\S+\s+min J\s+\S+\s+folded\s+\d+")


def cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "gridjax.cli", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd, timeout=600)


def error_lines(stderr):
    return [ln for ln in stderr.splitlines() if ln.strip()]


def square(n=9, noise=0.0, seed=0):
    g = np.stack(np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n), indexing="ij"), -1)
    m = gj.QuadMesh.structured(g)
    if noise:
        p = m.points.copy()
        rng = np.random.default_rng(seed)
        p[m.movable] += noise / (n - 1) * rng.uniform(-1, 1, (int(m.movable.sum()), 2))
        m = m.with_points(p)
    return m


@pytest.fixture
def noisy(tmp_path):
    m = square(9, noise=0.3)
    assert gj.is_unfolded(m)
    path = tmp_path / "noisy.vtu"
    gj.io.write(path, m)
    return m, path


@pytest.fixture
def swan3(tmp_path):
    m = gj.domains.structured("swan3", (15, 15))
    assert gj.count_folded(m) > 0
    path = tmp_path / "swan3.vtu"
    gj.io.write(path, m)
    return m, path


class Runs:
    """The solver runs of this module, two at a time in the background (they take
    seconds each, mostly compilation, on one core each); ``result(name)`` waits
    for one.  They share a persistent JAX compilation cache in pytest's cache
    folder, so repeated kernels (and repeated test sessions) compile once."""

    def __init__(self, folder, cache, width=2):
        self.dir, self.width, self.pending, self.jobs = folder, width, [], {}
        self.env = dict(os.environ, JAX_COMPILATION_CACHE_DIR=str(cache),
                        JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0")

    def add(self, name, *args):
        self.pending.append((name, args))
        self._pump()

    def _pump(self):
        running = sum(p.poll() is None for p, _ in self.jobs.values())
        while self.pending and running < self.width:
            name, args = self.pending.pop(0)
            out = open(self.dir / f"{name}.out", "w+")
            err = open(self.dir / f"{name}.err", "w+")
            p = subprocess.Popen([sys.executable, "-m", "gridjax.cli", *map(str, args)],
                                 stdout=out, stderr=err, text=True, env=self.env)
            self.jobs[name] = (p, (out, err))
            running += 1

    def result(self, name):
        while name not in self.jobs:
            time.sleep(0.05)
            self._pump()
        p, files = self.jobs[name]
        p.wait(timeout=600)
        self._pump()
        out, err = ((f.seek(0), f.read())[1] for f in files)
        return subprocess.CompletedProcess(p.args, p.returncode, out, err)

    def close(self):
        self.pending.clear()
        for p, files in self.jobs.values():
            if p.poll() is None:
                p.kill()
                p.wait()
            for f in files:
                f.close()


@pytest.fixture(scope="module")
def runs(tmp_path_factory, request):
    d = tmp_path_factory.mktemp("cli")
    gj.io.write(d / "noisy.vtu", square(9, noise=0.3))
    gj.io.write(d / "square.vtu", square(9))
    gj.io.write(d / "swan3.vtu", gj.domains.structured("swan3", (15, 15)))
    cache = getattr(request.config, "cache", None)         # None with -p no:cacheprovider
    r = Runs(d, cache.mkdir("gridjax-jax-cache") if cache else d / "jax-cache")
    # in this order, so that later runs find the kernels of earlier ones compiled
    r.add("untangle", "untangle", d / "swan3.vtu", d / "untangled.vtu", "--tol", "1e-6")
    r.add("smooth", "smooth", d / "noisy.vtu", d / "smooth.msh", "--tol", "1e-7")
    r.add("adapt", "adapt", d / "square.vtu", d / "adapted.vtu", "--control",
          "tanh(20*(x-0.5))", "--c-a", "0.3", "--quiet", "--tol", "1e-6")
    r.add("no_optimize", "untangle", d / "swan3.vtu", d / "unfolded.vtu", "--no-optimize",
          "--quiet")
    r.add("not_converged", "smooth", d / "noisy.vtu", d / "partial.vtu", "--max-iter", "3",
          "--quiet")
    yield r
    r.close()


def same_topology(a, b):
    assert np.array_equal(a.cells, b.cells)
    assert np.array_equal(a.fixed, b.fixed)
    np.testing.assert_array_equal(a.points[a.fixed], b.points[b.fixed])


def test_smooth(runs):
    r = runs.result("smooth")
    assert r.returncode == 0, r.stderr
    assert PROGRESS.search(r.stderr), r.stderr              # the progress line
    out = runs.dir / "smooth.msh"
    assert "converged" in r.stdout and str(out) in r.stdout
    res = gj.io.read(out)
    m = square(9, noise=0.3)
    same_topology(m, res)
    assert gj.is_unfolded(res)
    # the harmonic optimum on the unit square is the uniform grid
    np.testing.assert_allclose(res.points, square(9).points, atol=1e-5)


def test_untangle_then_quality(runs):
    r = runs.result("untangle")
    assert r.returncode == 0, r.stderr
    assert "untangle (4.5)" in r.stderr and "barrier (4.14)" in r.stderr
    assert PROGRESS.search(r.stderr)
    out = runs.dir / "untangled.vtu"
    res = gj.io.read(out)
    same_topology(gj.domains.structured("swan3", (15, 15)), res)
    assert gj.is_unfolded(res) and res.shape == (15, 15)

    png, js = runs.dir / "hist.png", runs.dir / "q.json"
    r = cli("quality", out, "--png", png, "--json", js)
    assert r.returncode == 0, r.stderr
    assert png.stat().st_size > 0
    rep = json.loads(js.read_text())
    assert rep["cells"] == 196 and rep["folded_cells"] == 0
    assert rep["measures"]["shape"]["min"] > 0
    table = r.stdout
    for name in gj.quality.NAMES:
        assert name in table
    assert "folded cells 0" in table


def test_untangle_no_optimize(runs):
    r = runs.result("no_optimize")
    assert r.returncode == 0, r.stderr
    assert not PROGRESS.search(r.stderr) and "barrier" not in r.stderr
    res = gj.io.read(runs.dir / "unfolded.vtu")
    same_topology(gj.domains.structured("swan3", (15, 15)), res)
    assert gj.is_unfolded(res)


def test_adapt(runs):
    r = runs.result("adapt")
    assert r.returncode == 0, r.stderr
    assert not PROGRESS.search(r.stderr)
    res = gj.io.read(runs.dir / "adapted.vtu")
    same_topology(square(9), res)
    assert gj.is_unfolded(res)
    dx = np.diff(res.grid()[:, 4, 0])                      # along the middle row
    assert dx[3] < 0.8 * dx[0] and dx[4] < 0.8 * dx[-1]   # nodes gather at x = 0.5


def test_missing_file_is_one_line_exit_2(tmp_path):
    r = cli("smooth", tmp_path / "missing.vtu", tmp_path / "out.vtu")
    assert r.returncode == 2
    assert error_lines(r.stderr) == [f"gridjax: error: {tmp_path / 'missing.vtu'}: no such file"]


def test_debug_shows_traceback(noisy, tmp_path):
    _, src = noisy
    r = cli("--debug", "adapt", src, tmp_path / "o.vtu", "--control", "tanh(20*(x-0.5)")
    assert r.returncode == 2
    assert "Traceback (most recent call last)" in r.stderr
    assert "ExpressionError" in r.stderr
    assert error_lines(r.stderr)[-1].startswith("gridjax: error: invalid control expression")


# -- in-process: errors caught before any solver runs ------------------------
def run_main(capsys, *args):
    rc = main([str(a) for a in args])
    cap = capsys.readouterr()
    return rc, cap.out, error_lines(cap.err)


@pytest.mark.parametrize("args,expect", [
    (["adapt", "{src}", "{out}", "--control", "tanh(20*(x-0.5)"], "never closed"),
    (["adapt", "{src}", "{out}", "--control", "foo(x)"], "unknown function 'foo'"),
    (["adapt", "{src}", "{out}", "--control", "x + w"], "unknown name 'w'"),
    (["adapt", "{src}", "{out}", "--control", "x + z"], "uses z, but the mesh is 2D"),
    (["adapt", "{src}", "{out}", "--control", "x.__class__"], "Attribute is not allowed"),
    (["adapt", "{src}", "{out}", "--control", "__import__('os').system('true')"],
     "unknown function"),
    (["adapt", "{src}", "{out}", "--control", "log(x)"], "not finite at node 0"),
    (["adapt", "{src}", "{out}", "--control", "sin(x, y, y)"], "cannot be evaluated"),
    (["adapt", "{src}", "{out}"], "required: --control"),
    (["smooth", "{src}", "{out}", "--solver", "nosuch"], "unknown solver 'nosuch'"),
    (["smooth", "{src}", "{out}", "--boundary", "sliding"], "unknown --boundary 'sliding'"),
    (["smooth", "{src}", "{out}", "--boundary", "project", "--solver", "newton"],
     "needs --solver block_jacobi"),
    (["smooth", "{src}", "{out}", "--tol", "-1"], "--tol must be a positive"),
    (["smooth", "{src}", "{out}", "--functional", "winslow"],
     "expected harmonic, energy_density or module:function"),
    (["smooth", "{src}", "{out}", "--functional", "no_such_module_xyz:f"], "cannot import"),
    (["smooth", "{src}", "{dir}/out.unknownext"], "unknown mesh format"),
    (["smooth", "{src}", "{dir}/no/such/dir/out.vtu"], "does not exist"),
    (["smooth", "{src}"], "required: OUT"),
    (["smoth", "{src}", "{out}"], "invalid choice: 'smoth'"),
    (["smooth", "{corrupt}", "{out}"], "cannot read mesh"),
    (["smooth", "{folded}", "{out}"], "run 'gridjax untangle"),
    (["adapt", "{folded}", "{out}", "--control", "x"], "is folded"),
    (["quality", "{src}", "--measure", "beauty", "--map", "{dir}/m.png"], "--measure 'beauty'"),
    (["quality", "{src}", "--png", "{dir}/out.txt"], "out.txt: not a picture format (.txt)"),
    (["quality", "{src}", "--map", "{dir}/m.vtu"], "m.vtu: not a picture format (.vtu)"),
    # untangle keeps the boundary fixed: it took --boundary and ignored it
    (["untangle", "{src}", "{out}", "--boundary", "constrained"],
     "unrecognized arguments: --boundary constrained"),
])
def test_bad_input_exit_2_one_line(capsys, tmp_path, noisy, swan3, args, expect):
    (tmp_path / "corrupt.vtu").write_text("<VTKFile> not really")
    names = dict(src=noisy[1], out=tmp_path / "out.vtu", dir=tmp_path,
                 corrupt=tmp_path / "corrupt.vtu", folded=swan3[1])
    rc, _, err = run_main(capsys, *[a.format(**names) for a in args])
    assert rc == 2
    assert len(err) == 1 and err[0].startswith("gridjax: error: "), err
    assert expect in err[0]
    assert not (tmp_path / "out.vtu").exists()


def test_adapt_with_sliding_boundary(capsys, tmp_path):
    """--boundary constrained: boundary nodes slide along the square's sides (A.1)."""
    src, out = tmp_path / "sq.vtu", tmp_path / "out.vtu"
    m = gj.domains.structured("square", shape=(9, 9))
    gj.io.write(src, m)
    rc, _, err = run_main(capsys, "adapt", src, out, "--control", "tanh(10*(x-0.4))",
                          "--c-a", "0.5", "--boundary", "constrained", "--quiet",
                          "--max-iter", "3000", "--tol", "1e-6")
    assert rc == 0 and not err
    res = gj.io.read(out)
    assert gj.is_unfolded(res)
    b = m.boundary_nodes()
    p = res.points[b]
    on_side = np.min(np.abs(np.concatenate([p, 1 - p], axis=1)), axis=1)
    assert on_side.max() < 1e-12                       # still on the boundary
    assert np.abs(res.points[b] - m.points[b]).max() > 0.02   # and it moved along it


def test_quality_of_folded_mesh_exits_1(capsys, swan3, tmp_path):
    m, src = swan3
    rc, out, err = run_main(capsys, "quality", src, "--json", "-")
    assert rc == 1 and not err
    rep = json.loads(out)
    assert rep["folded_cells"] == gj.folded_cells(m).size > 0
    assert rep["folded_simplices"] == gj.count_folded(m)


def test_help_and_domains(capsys):
    assert main(["--help"]) == 0
    assert "smooth" in capsys.readouterr().out
    assert main(["domains", "--shape", "9", "9"]) == 0
    lines = {ln.split()[0]: ln for ln in capsys.readouterr().out.splitlines()}
    assert set(lines) == set(gj.domains.names())
    for name in ("square", "swan3"):
        folded = gj.count_folded(gj.domains.structured(name, (9, 9)))
        state = f"{folded} folded" if folded else "unfolded"
        assert f"TFI 9x9: {state}" in lines[name], lines[name]
        assert gj.domains.get(name).description in lines[name]
    assert "folded" in lines["swan3"] and "unfolded" in lines["square"]
    assert main(["domains", "--quiet", "--shape", "5", "5"]) == 0
    assert capsys.readouterr().out == ""
    assert main(["--quiet", "domains", "--shape", "5", "5"]) == 0     # before the command too
    assert capsys.readouterr().out == ""
    # the step's folded 41x41 TFI start puts two nodes on one point: said in its
    # line, not as a MeshWarning about the user's input
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert main(["domains"]) == 0
    step = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("step ")]
    assert "folded, nodes coincide" in step[0], step


def test_info_summarises_a_file(tmp_path, capsys):
    m = gj.domains.structured("swan3", (9, 9))
    gj.io.write(tmp_path / "s.vtu", m)
    assert main(["info", str(tmp_path / "s.vtu")]) == 1          # folded: exit 1
    out = capsys.readouterr().out
    rep = gj.quality.report(m)
    assert f"64 quad cells, 81 nodes ({int(m.fixed.sum())} fixed, 49 movable)" in out
    assert f"folded cells: {rep['folded_cells']} ({rep['folded_simplices']} simplices" in out
    assert f"min J {rep['min_jacobian']:.4g}" in out
    sq = square(5)
    gj.io.write(tmp_path / "q.vtu", sq)
    assert main(["info", "--quiet", str(tmp_path / "q.vtu")]) == 0
    assert capsys.readouterr().out == ""
    assert main(["info", str(tmp_path / "missing.vtu")]) == 2


def test_every_command_takes_quiet_and_help_does_not_import_jax():
    """--quiet is accepted everywhere; --help answers without importing JAX
    (the speed is measured by benchmarks/bench_cli.py, not timed here)."""
    from gridjax.cli import build_parser
    p = build_parser()
    sub = next(a for a in p._actions if a.dest == "cmd")
    for name, sp in sub.choices.items():
        assert any("--quiet" in a.option_strings for a in sp._actions), name
    code = ("import sys, gridjax.cli\n"
            "rc = gridjax.cli.main(['smooth', '--help'])\n"
            "assert rc == 0\n"
            "assert 'jax' not in sys.modules, sorted(m for m in sys.modules if 'jax' in m)\n")
    p = subprocess.run([sys.executable, "-W", "error", "-c", code], capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert "--control" not in p.stdout        # smooth takes no control


def test_parse_expression():
    x = np.array([[0.0, 0.0], [0.25, 1.0], [1.0, 0.5]])
    f = parse_expression("tanh(20*(x-0.5)) + where((y > 0.4) & (y < 0.6), 1, 0) + pi*0")
    np.testing.assert_allclose(f(x), np.tanh(20 * (x[:, 0] - 0.5)) + [0, 0, 1])
    np.testing.assert_allclose(parse_expression("2")(x), 2.0)      # constants broadcast
    np.testing.assert_allclose(parse_expression("atan2(y, x + 1)")(x),
                               np.arctan2(x[:, 1], x[:, 0] + 1))
    import jax
    g = jax.grad(lambda p: parse_expression("sin(x)*y")(p).sum())(jax.numpy.asarray(x))
    np.testing.assert_allclose(g[:, 0], np.cos(x[:, 0]) * x[:, 1])
    for bad in ("", "x[0]", "lambda: 1", "'a'", "(0 < x < 1)", "sin", "sin(x=1)",
                "[x for x in y]", "x if y else 1"):
        with pytest.raises(ExpressionError):
            parse_expression(bad)
    assert issubclass(ExpressionError, gj.GridError)


def test_not_converged_exits_1_and_still_writes(runs):
    r = runs.result("not_converged")
    assert r.returncode == 1 and not error_lines(r.stderr), r.stderr
    assert "max_iter reached" in r.stdout
    res = gj.io.read(runs.dir / "partial.vtu")
    same_topology(square(9, noise=0.3), res)
    assert gj.is_unfolded(res)
