import os
import sys

from gridjax._xla import prefer_fast_compile

# before JAX creates its backend: the tests are short, compile-bound runs
# (the workers and the CLI subprocesses inherit XLA_FLAGS)
prefer_fast_compile()

import jax  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import gridjax as gj  # noqa: E402

try:
    from hypothesis import settings as _hsettings
    # The property tests are the same examples on every run (a CI run must not
    # turn red on a new random draw); GRIDJAX_HYPOTHESIS_RANDOM=1 explores anew.
    _hsettings.register_profile("gridjax", derandomize=True, print_blob=True)
    _hsettings.register_profile("explore", derandomize=False, print_blob=True)
    _hsettings.load_profile("explore" if os.environ.get("GRIDJAX_HYPOTHESIS_RANDOM")
                            else "gridjax")
except ImportError:   # hypothesis is in the [test] extra; the property tests skip
    pass


def pytest_configure(config):
    """One persistent JAX compilation cache for the whole run: the xdist workers,
    and the CLI / example subprocesses (they inherit the environment), load a
    program another process compiled instead of compiling it again.  It lives in
    pytest's cache folder, so a second run on the same machine compiles less."""
    cache = getattr(config, "cache", None)
    folder = (cache.mkdir("jax-compilation-cache") if cache is not None
              else config.rootpath / ".pytest_cache" / "jax-compilation-cache")
    os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", str(folder))
    # programs under 0.2 s are not worth a file (measured: caching every small
    # eager program made the run ~1 min slower)
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.2")
    jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])
    jax.config.update("jax_persistent_cache_min_compile_time_secs",
                      float(os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"]))


@pytest.fixture(autouse=True)
def _close_pyplot_figures():
    """gridjax.plot draws through pyplot (so figures show in notebooks); a
    test's figures are closed after it, not kept for the worker's lifetime
    (matplotlib warns past 20 open figures)."""
    yield
    plt = sys.modules.get("matplotlib.pyplot")
    if plt is not None:
        plt.close("all")


def exited_pid() -> int:
    """The pid of a child process that has exited: the pid in the temporary
    folder a killed writer leaves behind (gridjax.atomic)."""
    import subprocess
    child = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                           capture_output=True, text=True, check=True)
    return int(child.stdout)


def unit_grid(istar, jstar):
    return np.stack(np.meshgrid(np.linspace(0, 1, istar), np.linspace(0, 1, jstar),
                                indexing="ij"), -1)


def tangle(mesh, seed, frac=0.05, amp=1.5):
    """Displace ``frac`` of the movable nodes by ``amp`` mean cell sizes."""
    rng = np.random.default_rng(seed)
    mov = np.flatnonzero(mesh.movable)
    pick = rng.choice(mov, max(1, int(frac * mov.size)), replace=False)
    p = mesh.points.copy()
    h = np.sqrt(np.abs(gj.corner_jacobians(mesh)).mean())
    ang = rng.uniform(0, 2 * np.pi, pick.size)
    p[pick] += amp * h * np.stack([np.cos(ang), np.sin(ang)], 1)
    return mesh.with_points(p)


@pytest.fixture
def square11():
    return gj.QuadMesh.structured(unit_grid(11, 11))



#: test files by their share of the default run, longest first (seconds on 2
#: cores, measured with --durations; the rest follow in their usual order).
#: With ``--dist loadfile`` every file goes to one worker in collection order,
#: so handing out the longest files first (LPT) keeps the last minute from
#: running on one worker while the other idles.
HEAVY_FIRST = ("test_surfaces.py", "test_differentiable_core.py", "test_boundary.py",
               "test_adapt.py", "test_solvers.py", "test_notebooks.py", "test_lake.py",
               "test_hex.py", "test_sparse_newton.py", "test_free_surface.py",
               "test_moving.py",
               "test_book_formulas.py", "test_chapter12.py", "test_faults.py",
               "test_hex_solvers.py", "test_oned.py", "test_fem.py", "test_surface_fd.py",
               "test_readme.py", "test_distributed.py", "test_solvers_gradient.py",
               "test_cli.py", "test_mixed.py",
               "test_fd.py", "test_boundary3d.py", "test_benchmarks.py", "test_sharding.py",
               "test_differentiable_adaptation.py", "test_implicit.py", "test_io3d.py")


def pytest_collection_modifyitems(session, config, items):
    rank = {name: k for k, name in enumerate(HEAVY_FIRST)}
    items.sort(key=lambda it: rank.get(it.path.name, len(rank)))


if os.environ.get("GRIDJAX_COMPILE_REPORT"):
    # GRIDJAX_COMPILE_REPORT=FILE: one line per test, (node id, wall seconds,
    # {jax.monitoring event: seconds}) -- tracing, lowering, XLA compile, and the
    # compile time the persistent cache saved -- appended to FILE.<pid>, so that
    # the tests that cost a cold CI run the most can be found (most of the
    # default run is compilation).
    import collections
    import time

    import jax.monitoring

    _EVENT_SECONDS = collections.Counter()
    jax.monitoring.register_event_duration_secs_listener(
        lambda event, duration, **kw: _EVENT_SECONDS.update({event: duration}))

    @pytest.hookimpl(hookwrapper=True)
    def pytest_runtest_protocol(item, nextitem):
        before, t0 = dict(_EVENT_SECONDS), time.perf_counter()
        yield
        spent = {k: v - before.get(k, 0.0) for k, v in _EVENT_SECONDS.items()
                 if v - before.get(k, 0.0) > 1e-3}
        with open(f"{os.environ['GRIDJAX_COMPILE_REPORT']}.{os.getpid()}", "a") as fh:
            fh.write(repr((item.nodeid, time.perf_counter() - t0, spent)) + "\n")
