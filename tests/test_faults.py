"""Long runs survive faults: Ctrl-C, a NaN energy, checkpoints and bit-identical resume."""
import os
import subprocess
import sys

import jax.numpy as jnp
import numpy as np
import pytest

import gridjax as gj
from gridjax import errors
from gridjax.solvers import checkpoint as ck
from conftest import exited_pid

KW = dict(tol=1e-12, chunk=16)


def square(n=9, noise=0.3, seed=0):
    g = np.stack(np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n), indexing="ij"), -1)
    m = gj.QuadMesh.structured(g)
    if noise:
        p = m.points.copy()
        rng = np.random.default_rng(seed)
        p[m.movable] += noise / (n - 1) * rng.uniform(-1, 1, (int(m.movable.sum()), 2))
        m = m.with_points(p)
    return m


def tanh_control(x):
    return jnp.tanh(10 * (x[:, 0] - 0.5))


F = gj.functionals.adaptive(tanh_control, c_a=0.3)


@pytest.fixture(scope="module")
def mesh():
    return square()


@pytest.fixture(scope="module")
def reference(mesh):
    """An uninterrupted run of 160 iterations (10 chunks of 16)."""
    return gj.optimize(mesh, F, max_iter=160, **KW)


def interrupt_after(n_calls):
    calls = []

    def progress(p):
        calls.append(p["iteration"])
        if len(calls) == n_calls:
            raise KeyboardInterrupt
    return progress, calls


def same_history(a, b):
    assert a.keys() == b.keys()
    for k in a:
        assert np.array_equal(a[k], b[k], equal_nan=True), k


def test_same_input_same_bits_run_to_run(mesh, reference):
    again = gj.optimize(mesh, F, max_iter=160, **KW)
    assert np.array_equal(again.mesh.points, reference.mesh.points)
    same_history(again.history, reference.history)
    assert reference.iterations == 160 and reference.status == "max_iter"


def test_ctrl_c_returns_last_completed_iterate(mesh, reference):
    pts = mesh.points.copy()
    progress, calls = interrupt_after(3)
    res = gj.optimize(mesh, F, max_iter=160, progress=progress, **KW)
    assert calls == [16, 32, 48]
    assert res.status == "interrupted" and not res.converged
    assert res.message == "interrupted at iteration 48" and res.iterations == 48
    assert gj.is_unfolded(res.mesh)
    # the iterate of an uninterrupted 48-iteration run, and its history prefix
    short = gj.optimize(mesh, F, max_iter=48, **KW)
    assert np.array_equal(res.mesh.points, short.mesh.points)
    assert np.array_equal(res.history["energy"], reference.history["energy"][:48])
    assert np.array_equal(mesh.points, pts)                 # input untouched


def test_nan_in_control_mid_run_names_iteration(mesh, reference):
    # NaN as soon as node 40 has moved 90% of the way to where it ends up
    x0, x1 = mesh.points[40, 0], reference.mesh.points[40, 0]
    thr = x0 + 0.9 * (x1 - x0)
    sgn = np.sign(x1 - x0)

    def nan_control(x):
        return jnp.where((x[40, 0] - thr) * sgn > 0, jnp.nan, tanh_control(x))

    with pytest.raises(errors.NonFiniteEnergyError) as info:
        gj.optimize(mesh, gj.functionals.adaptive(nan_control, c_a=0.3), max_iter=160,
                    **KW)
    e = info.value
    k = e.iteration
    assert isinstance(e, gj.GridError) and 1 < k < 160
    assert f"at iteration {k}" in str(e)
    res = e.result
    assert res.status == "nonfinite" and not res.converged
    assert np.isnan(res.history["energy"][k]) and np.isfinite(res.history["energy"][:k]).all()
    assert np.isfinite(res.mesh.points).all() and gj.is_unfolded(res.mesh)
    # the grid kept is the k-th iterate of the run without NaN: nothing moved after it
    assert np.array_equal(res.mesh.points, gj.optimize(mesh, F, max_iter=k, **KW).mesh.points)


def test_checkpoint_resume_is_bit_identical(mesh, reference, tmp_path):
    path = tmp_path / "run.npz"
    progress, _ = interrupt_after(5)
    part = gj.optimize(mesh, F, max_iter=160, progress=progress, checkpoint=path,
                       checkpoint_every=32, **KW)
    assert part.status == "interrupted" and "saved to" in part.message
    st = ck.load(path)
    assert st["iteration"] == 80 and st["stage"] == 2 and not st["done"]
    assert np.array_equal(st["points"], part.mesh.points)
    assert not [f for f in os.listdir(tmp_path) if f != "run.npz"]   # no temp files left
    res = gj.optimize(mesh, F, max_iter=160, checkpoint=path, resume=True, **KW)
    assert res.iterations == 160
    assert np.array_equal(res.mesh.points, reference.mesh.points)
    same_history(res.history, reference.history)


def test_a_run_stopped_by_max_iter_checkpoints_its_end(mesh, reference, tmp_path):
    """"Saved ... at the end" holds for max_iter too (it was saved only every
    checkpoint_every iterations, so a short run left nothing to resume): 48
    iterations with checkpoint_every=1000, then resumed to 160, give the
    uninterrupted run's grid bit for bit (48 is three whole 16-iteration chunks)."""
    path = tmp_path / "short.npz"
    part = gj.optimize(mesh, F, max_iter=48, checkpoint=path, checkpoint_every=1000, **KW)
    assert part.status == "max_iter"
    st = ck.load(path)
    assert st["iteration"] == 48 and not st["done"]
    assert np.array_equal(st["points"], part.mesh.points)
    res = gj.optimize(mesh, F, max_iter=160, checkpoint=path, resume=True, **KW)
    assert res.iterations == 160
    assert np.array_equal(res.mesh.points, reference.mesh.points)


def test_checkpoint_guards(mesh, tmp_path):
    path = tmp_path / "run.npz"
    gj.optimize(mesh, F, max_iter=32, checkpoint=path, checkpoint_every=16, **KW)
    with pytest.raises(errors.CheckpointError, match="option 'tol'"):
        gj.optimize(mesh, F, max_iter=32, checkpoint=path, resume=True, tol=1e-6, chunk=16)
    other = square(seed=1)
    with pytest.raises(errors.CheckpointError, match="another run"):
        gj.optimize(other, F, max_iter=32, checkpoint=path, resume=True, **KW)
    with pytest.raises(errors.CheckpointError, match="no such file"):
        gj.optimize(mesh, F, checkpoint=tmp_path / "none.npz", resume=True, **KW)
    (tmp_path / "bad.npz").write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(errors.CheckpointError, match="cannot read"):
        gj.optimize(mesh, F, checkpoint=tmp_path / "bad.npz", resume=True, **KW)
    with pytest.raises(gj.GridError, match="checkpoint_every"):
        gj.optimize(mesh, F, checkpoint=path, checkpoint_every=0, **KW)
    # the file system's refusals name the checkpoint, not the temporary file
    with pytest.raises(errors.CheckpointError, match="is a folder"):
        gj.optimize(mesh, F, max_iter=32, checkpoint=tmp_path, checkpoint_every=16, **KW)
    long = tmp_path / ("c" * 256 + ".npz")
    with pytest.raises(errors.CheckpointError, match="cannot write it") as info:
        gj.optimize(mesh, F, max_iter=32, checkpoint=long, checkpoint_every=16, **KW)
    assert str(long) in str(info.value) and ".gridjax-" not in str(info.value)
    assert not any(p.name.startswith(".gridjax-") for p in tmp_path.iterdir())
    # the folder a killed writer (a pid that no longer runs) left behind goes
    # with the next checkpoint written there, as for mesh files (gridjax.atomic)
    stale = tmp_path / f".gridjax-{exited_pid()}-x1y2.tmp"
    stale.mkdir()
    (stale / "run.npz").write_bytes(b"half a checkpoint")
    gj.optimize(mesh, F, max_iter=32, checkpoint=path, checkpoint_every=16, **KW)
    assert not stale.exists() and sorted(p.name for p in tmp_path.iterdir()) == [
        "bad.npz", "run.npz"]


def test_newton_and_untangle_ctrl_c(mesh):
    progress, _ = interrupt_after(1)
    res = gj.optimize(mesh, solver="newton", max_iter=50, progress=progress, tol=1e-12,
                      linear_solver="cg",
                      chunk=2)
    assert res.status == "interrupted" and res.message == "interrupted at iteration 2"
    assert res.iterations == 2 and gj.is_unfolded(res.mesh)
    swan = gj.domains.structured("swan3", (11, 11))
    progress, _ = interrupt_after(1)
    res = gj.untangle(swan, progress=progress)
    n = res.iterations
    assert res.status == "interrupted" and f"interrupted at iteration {n} (stage 0" in res.message
    assert (res.history["stage"] == 0).all() and len(res.history["energy"]) == n > 0


# -- the command line ----------------------------------------------------------
def cli(*args, env=None):
    return subprocess.run([sys.executable, "-m", "gridjax.cli", *map(str, args)],
                          capture_output=True, text=True, timeout=600, env=env)


def test_cli_ctrl_c_checkpoint_and_resume(tmp_path, monkeypatch, capsys, request):
    from gridjax import cli as cli_mod
    cache = request.config.cache.mkdir("gridjax-jax-cache") if getattr(request.config, "cache", None) \
        else tmp_path / "cache"
    env = dict(os.environ, JAX_COMPILATION_CACHE_DIR=str(cache),
               JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0")
    src, ckp = tmp_path / "in.vtu", tmp_path / "ck.npz"
    gj.io.write(src, square())
    args = ["smooth", src, None, "--max-iter", "640", "--tol", "1e-14",
            "--checkpoint", ckp, "--checkpoint-every", "64"]
    # Ctrl-C in-process at the 3rd progress report (iteration 192)
    n = []

    def fake_call(self, p):
        n.append(p["iteration"])
        if len(n) == 3:
            raise KeyboardInterrupt
    monkeypatch.setattr(cli_mod.Progress, "__call__", fake_call)
    rc = cli_mod.main([str(a) for a in args[:2] + [tmp_path / "part.vtu"] + args[3:]])
    err = capsys.readouterr().err
    assert rc == cli_mod.EXIT_INTERRUPTED == 130, err
    assert "interrupted" in err and "--resume" in err
    part = gj.io.read(tmp_path / "part.vtu")
    assert gj.is_unfolded(part) and ck.load(ckp)["iteration"] == 192
    r = cli(*args[:2], tmp_path / "resumed.vtu", *args[3:], "--resume", "--quiet", env=env)
    assert r.returncode in (0, 1), r.stderr
    # the same run uninterrupted, in this process: the same bits
    full = gj.optimize(gj.io.read(src), max_iter=640, tol=1e-14)
    assert r.returncode == (0 if full.converged else 1)
    b = gj.io.read(tmp_path / "resumed.vtu")
    assert np.array_equal(full.mesh.points, b.points)
    assert not np.array_equal(full.mesh.points, part.points)
    # --resume without a checkpoint, or with another solver: one-line exit 2
    assert cli_mod.main(["smooth", str(src), str(tmp_path / "x.vtu"), "--resume"]) == 2
    assert cli_mod.main(["smooth", str(src), str(tmp_path / "x.vtu"), "--solver", "newton",
                         "--checkpoint", str(ckp)]) == 2
    assert "--checkpoint works with --solver block_jacobi" in capsys.readouterr().err


def test_cli_nan_mid_run_writes_last_finite_grid_exit_4(tmp_path, capsys):
    from gridjax.cli import EXIT_NONFINITE, main
    src, out = tmp_path / "sq.vtu", tmp_path / "out.vtu"
    gj.io.write(src, square(noise=0))
    # finite on every start node; NaN once a node enters 0.55 < x < 0.6
    rc = main(["adapt", str(src), str(out), "--control",
               "tanh(20*(x-0.5)) + 0*log((x-0.55)*(x-0.6))", "--quiet"])
    err = capsys.readouterr().err
    assert rc == EXIT_NONFINITE == 4
    assert "non-finite" in err and "at iteration" in err
    m = gj.io.read(out)
    assert np.isfinite(m.points).all() and gj.is_unfolded(m)


# the jaxopt backend (optional, archived upstream) is slow: the same chunked
# driver and NaN check serve both; optimistix, the main backend, runs by default
@pytest.mark.parametrize("solver", ["lbfgs_optx", pytest.param("lbfgs", marks=pytest.mark.slow)])
def test_nan_under_optimistix_and_jaxopt_raises_with_last_finite_iterate(solver):
    if solver not in gj.solvers.names():
        pytest.skip(f"{solver} not installed")
    g = np.stack(np.meshgrid(np.linspace(0, 1, 9), np.linspace(0, 1, 9), indexing="ij"), -1)
    m = gj.QuadMesh.structured(g)
    bad = gj.functionals.adaptive(lambda x: jnp.where(x[:, 0] > 0.6, jnp.nan, x[:, 0]))
    with pytest.raises(gj.errors.NonFiniteEnergyError) as info:
        gj.optimize(m, bad, solver=solver)
    res = info.value.result
    assert res.status == "nonfinite" and np.isfinite(res.mesh.points).all()
    np.testing.assert_array_equal(res.mesh.points, m.points)   # never moved into NaN
    ok = gj.optimize(m, solver=solver, max_iter=5)
    assert ok.status in ("converged", "max_iter")


def test_ctrl_c_under_optimistix_returns_the_last_chunk(monkeypatch):
    from gridjax.solvers import gradient_based as gb
    g = np.stack(np.meshgrid(np.linspace(0, 1, 9), np.linspace(0, 1, 9), indexing="ij"), -1)
    m = gj.QuadMesh.structured(g)
    p = m.points.copy()
    p[m.movable] += 0.03 * np.random.default_rng(0).uniform(-1, 1, (int(m.movable.sum()), 2))
    m = m.with_points(p)
    real, calls = gb._optx_chunk, []

    def chunk(*a, **kw):
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return real(*a, **kw)

    monkeypatch.setattr(gb, "_optx_chunk", chunk)
    res = gj.optimize(m, solver="lbfgs_optx", chunk=4, max_iter=100)
    assert res.status == "interrupted" and res.iterations == 8
    assert res.message == "interrupted at iteration 8"
    assert gj.is_unfolded(res.mesh) and len(res.history["energy"]) == 8


def test_adapt_host_loop_ctrl_c_in_the_host_keeps_the_last_grid(mesh):
    """Ctrl-C inside the third host evaluation: the grid of the two finished ones."""
    def host(m, calls=[]):                      # noqa: B006  (counts its calls)
        calls.append(1)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return np.asarray(tanh_control(jnp.asarray(m.points)))

    res = gj.adapt(mesh, host=host, c_a=0.3, host_every=8, tol=1e-12, max_iter=100)
    two = gj.adapt(mesh, host=lambda m: np.asarray(tanh_control(jnp.asarray(m.points))),
                   c_a=0.3, host_every=8, tol=1e-12, max_iter=16)
    assert res.status == "interrupted" and not res.converged
    assert res.host_evaluations == 2 and res.iterations == 16
    assert "interrupted after 2 host evaluations at iteration 16" == res.message
    assert np.array_equal(res.mesh.points, two.mesh.points)
    same_history(res.history, two.history)
    assert np.array_equal(res.control_values, two.control_values)


def test_untangle_ctrl_c_in_the_garanzha_kaporin_stage():
    """The chi stage runs on the common driver: Ctrl-C after its first chunk
    returns that chunk's grid (still folded), fixed nodes exact."""
    swan = gj.domains.structured("swan3", (11, 11))
    progress, calls = interrupt_after(1)
    res = gj.untangle(swan, method="gk", progress=progress, gk_inner=3)
    assert res.status == "interrupted" and "(stage 1" in res.message
    assert res.iterations == 3 and (res.history["stage"] == 1).all()
    assert np.array_equal(res.mesh.points[swan.fixed], swan.points[swan.fixed])
    full = gj.untangle(swan, method="gk", optimize=False, gk_inner=3)
    assert full.converged and full.iterations > 3
