import os

import jax
import numpy as np
import pytest

import gridjax as gj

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
    # every program, also the small eager ones: each CLI subprocess would compile
    # dozens of them again
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")
    jax.config.update("jax_compilation_cache_dir", os.environ["JAX_COMPILATION_CACHE_DIR"])
    jax.config.update("jax_persistent_cache_min_compile_time_secs",
                      float(os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"]))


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


# Files by their measured CPU time in the default run (seconds on 2 cores,
# mostly compilation; /tmp profiles of 2026-12-17), heaviest first.  xdist's
# --dist loadfile hands files to the workers in collection order, so starting
# with the heavy ones keeps one worker from finishing long after the other.
HEAVY_FIRST = ["test_adapt.py", "test_solvers.py", "test_boundary.py",
               "test_differentiable_core.py", "test_chapter12.py", "test_book_formulas.py",
               "test_implicit.py", "test_oned.py", "test_mixed.py", "test_faults.py",
               "test_cli.py", "test_notebooks.py", "test_fem.py", "test_solvers_gradient.py",
               "test_benchmarks.py", "test_differentiable_adaptation.py", "test_fd.py",
               "test_sharding.py", "test_bench_tools.py", "test_readme.py"]


def pytest_collection_modifyitems(session, config, items):
    rank = {name: i for i, name in enumerate(HEAVY_FIRST)}
    items.sort(key=lambda it: rank.get(it.path.name, len(rank)))   # stable: order kept inside a file
