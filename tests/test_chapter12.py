"""Chapter 12's claims on problem (12.1), checked at 9^2 ... 33^2.

The full tables (to 65^2) come from ``python examples/chapter12.py``; these tests
run the same cases (examples/chapter12.run_case) at the small sizes and assert
what we measured.  Where our numbers differ from a claim of the book, the test
asserts our measurement and says so; the numbers quoted are from the script's
run (c_a = 0.5, tol 1e-6, the 9.5 scaling of f).
"""
import sys
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest

import gridjax as gj

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT / "examples") not in sys.path:
    sys.path.insert(0, str(ROOT / "examples"))

import chapter12 as c12  # noqa: E402


@lru_cache(maxsize=None)
def case(series, eps, n, grid, metric="frozen"):
    return c12.run_case(series, eps, n, grid, metric=metric)


def errors(series, eps, grid, measure, sizes=(9, 17, 33), metric="frozen"):
    return np.array([case(series, eps, n, grid, metric)[measure] for n in sizes])


def order(E):
    """Observed orders between successive sizes (h halves each time)."""
    return np.log2(E[:-1] / E[1:])


def test_problem_12_solution_satisfies_the_equation():
    import jax
    import jax.numpy as jnp
    P = gj.fem.problem_12(0.05)
    x, y = jnp.array([0.013, 0.3, 0.77]), jnp.array([0.2, 0.5, 0.9])
    uxx = jax.vmap(jax.grad(jax.grad(P.u, 0), 0))(x, y)
    uyy = jax.vmap(jax.grad(jax.grad(P.u, 1), 1))(x, y)
    ux = jax.vmap(jax.grad(P.u, 0))(x, y)
    res = 0.05 * (uxx + uyy) + ux - jnp.pi * jnp.sin(jnp.pi * y)
    assert np.abs(res).max() < 1e-9 * np.abs(ux).max()
    t = np.linspace(0, 1, 11)
    for a, b in ((t * 0, t), (t * 0 + 1, t), (t, t * 0), (t, t * 0 + 1)):
        assert np.abs(np.asarray(P.u(a, b))).max() < 1e-12


@pytest.mark.parametrize("sizes", [(9, 17), pytest.param((9, 17, 33), marks=pytest.mark.slow)])
def test_adaptive_E0_first_order_eps_02(sizes):
    """Fig. 12.2b, eps = 0.2: E0 = O(h) on adaptive grids.  Measured (frozen
    metric, analytic nodal values) 0.256, 0.137, 0.0705 (0.0351 at 65^2):
    orders 0.90, 0.96, 1.01 (the default run checks the first; 33^2 is slow)."""
    E = errors("analytic", 0.2, "adaptive", "E0", sizes=sizes)
    assert np.all(np.abs(order(E) - 1.0) < 0.15)
    for n in sizes:
        r = case("analytic", 0.2, n, "adaptive")
        assert r["converged"] and r["unfolded"]


@pytest.mark.parametrize("eps", [0.01, 0.001])
def test_adaptive_E0_thin_layers_coarse_grids(eps):
    """Fig. 12.2b for thin layers, 9^2 -> 17^2: E0 falls (orders 0.67 for eps =
    0.01, 1.31 for 0.001) and the adaptive grid beats the uniform one (0.22 /
    0.23 against 0.51 / 0.53 at 17^2).  Beyond 33^2 the book's frozen
    iteration stops following O(h) -- see test_frozen_metric_coarse_cell_pathology."""
    E = errors("analytic", eps, "adaptive", "E0", sizes=(9, 17))
    U = errors("analytic", eps, "uniform", "E0", sizes=(9, 17))
    assert order(E)[0] > 0.6
    assert E[-1] < 0.5 * U[-1]


def test_uniform_E0_stays_order_one_while_h_exceeds_eps():
    """Fig. 12.2a, eps = 0.001: E0 stays O(1) on uniform grids until h < eps.
    Measured 0.571, 0.531, 0.512, 0.504 at h = 1/8 ... 1/64."""
    E = errors("analytic", 0.001, "uniform", "E0", sizes=(9, 17, 33, 65))
    assert np.all(E > 0.5)
    assert np.all(np.abs(order(E)) < 0.15)


def test_eps_02_E1_second_order_uniform_first_adaptive_and_uniform_smaller():
    """Fig. 12.2c,d: eps = 0.2, E1 = O(h^2) on uniform grids, only O(h) on
    adaptive ones, and E1(uniform) < E1(adaptive).

    Measured (frozen metric, analytic values): uniform 8.61e-2, 2.52e-2,
    6.80e-3 (orders 1.77, 1.89; 1.94 to 65^2); adaptive 1.14e-1, 5.89e-2,
    2.14e-2 (0.95, then 1.46 and 1.63 to 65^2: first order only while the
    grid is coarse -- at 65^2 the adaptive grid for eps = 0.2 relaxes towards
    a smooth one and E1 steepens).  E1(uniform) < E1(adaptive) at every size."""
    U = errors("analytic", 0.2, "uniform", "E1")
    A = errors("analytic", 0.2, "adaptive", "E1")
    assert np.all(order(U) > 1.7)
    assert abs(order(A)[0] - 1.0) < 0.15
    assert np.all(order(A) < order(U))
    assert np.all(U < A)


@pytest.mark.parametrize("eps", [0.2, 0.001])
def test_adaptive_loop_with_upstream_fem_converges(eps):
    """Fig. 12.4: with the upstream FEM solution recomputed on the grid at
    every iteration the loop converges (and stays unfolded) for every eps;
    E0 on the adaptive grid is below the uniform grid's.  (eps = 0.05, 0.01
    and 17^2 in the slow test.)"""
    r = case("upstream", eps, 9, "adaptive")
    assert r["converged"] and r["unfolded"]
    assert r["E0"] < case("upstream", eps, 9, "uniform")["E0"]


def test_adaptive_loop_with_standard_fem_eps_0001():
    """Fig. 12.3, eps = 0.001.  The book reports that the loop with the
    standard FEM does not converge; ours does at 9^2, 17^2, 33^2 and 65^2
    (106, 1235, 4160, 10691 iterations; the barrier
    step halving keeps every grid unfolded and a direct solve replaces the
    book's SOR, which is what diverges there).  The standard FEM's
    oscillations show in the errors instead: E2 = 7.3 on the uniform and 3.8
    on the adaptive 9^2 grid (the upstream FEM: 0.0086 uniform)."""
    r = case("standard", 0.001, 9, "adaptive")
    assert r["converged"] and r["unfolded"]
    assert r["E2"] > 3.0
    assert case("standard", 0.001, 9, "uniform")["E2"] > 5.0
    assert case("upstream", 0.001, 9, "uniform")["E2"] < 0.05


def test_gradient_graph_grids_first_order_E3_second_order_E1():
    """Fig. 12.5: grids on the graph of (u_x, u_y) (analytic derivatives) give
    first-order E3 and second-order E1.  Measured for eps = 0.2, 9 -> 17: E3
    0.2385 -> 0.1190 (order 1.00), E1 4.08e-2 -> 1.05e-2 (1.95); E1 is 2.8x /
    5.6x below E1 on the graph of u itself (Fig. 12.2d).  For eps = 0.05 and
    0.01 the orders at these sizes are 0.85 / 0.59 (E3) and 0.87 / 0.67 (E1):
    pre-asymptotic (slow test: 33^2, 65^2)."""
    E3 = errors("gradient", 0.2, "adaptive", "E3", sizes=(9, 17))
    E1 = errors("gradient", 0.2, "adaptive", "E1", sizes=(9, 17))
    assert abs(order(E3)[0] - 1.0) < 0.15
    assert order(E1)[0] > 1.8
    assert np.all(E1 < 0.5 * errors("analytic", 0.2, "adaptive", "E1", sizes=(9, 17)))


@pytest.mark.slow
def test_frozen_metric_coarse_cell_pathology():
    """Measured: for eps = 0.01 the book's frozen iteration (nodal derivatives
    of 5.3.4 from nodal values) does not converge at 33^2 within 40 n^2
    iterations and leaves one coarse cell next to the layer (x from 0.015 to
    0.23 on the middle row: the secant slope over that cell is small, so its
    metric keeps it coarse); E0 = 0.183, then 0.278 at 65^2.  The consistent
    metric (exact grad f at the moving node) converges and keeps O(h):
    E0 = 0.277, 0.241, 0.131 at 9^2, 17^2, 33^2."""
    fr = case("analytic", 0.01, 33, "adaptive")
    co = case("analytic", 0.01, 33, "adaptive", "consistent")
    assert not fr["converged"] and fr["unfolded"]
    assert co["converged"] and co["unfolded"]
    assert co["E0"] < 0.8 * fr["E0"]
    from gridjax.mesh import points_to_grid
    x = points_to_grid(co["points"], (33, 33))[:, 16, 0]
    xf = points_to_grid(fr["points"], (33, 33))[:, 16, 0]
    assert np.diff(xf).max() > 0.15 > np.diff(x).max()


@pytest.mark.slow
def test_consistent_metric_E0_first_order_all_eps():
    """With the consistent metric E0 = O(h) (Fig. 12.2b) to 33^2 for every eps:
    measured orders 0.92/0.89 (eps 0.2), 0.89/0.77 (0.05), 0.20/0.88 (0.01)."""
    for eps in (0.2, 0.05):
        E = errors("analytic", eps, "adaptive", "E0", metric="consistent")
        assert np.all(order(E) > 0.7)
    E = errors("analytic", 0.01, "adaptive", "E0", metric="consistent")
    assert order(E)[-1] > 0.7


@pytest.mark.slow
def test_fem_loops_all_eps_17():
    for eps in (0.2, 0.05, 0.01, 0.001):
        for scheme in ("upstream", "standard"):
            r = case(scheme, eps, 17, "adaptive")
            assert r["unfolded"]
            if scheme == "upstream":
                assert r["converged"], eps


def test_script_writes_tables_and_figures(tmp_path):
    """examples/chapter12.py main() at one size: the CSV and Markdown tables
    (rewritten after every run, so a study stopped part-way keeps its rows)
    and the figure of its series."""
    import csv
    rows = c12.main(["--sizes", "9", "--eps", "0.2", "--series", "analytic",
                      "--out", str(tmp_path)])
    with open(tmp_path / "chapter12.csv") as fh:
        table = list(csv.DictReader(fh))
    assert [(r["grid"], r["n"]) for r in table] == [("uniform", "9"), ("adaptive", "9")]
    assert float(table[1]["E0"]) == pytest.approx(rows[1]["E0"], rel=1e-12)
    assert float(table[1]["E0"]) < float(table[0]["E0"])       # adaptation helps (Fig. 12.2)
    assert "| adaptive | 0.2 | 9 |" in (tmp_path / "chapter12.md").read_text()
    assert (tmp_path / "fig12_2.png").stat().st_size > 0
    # a study split over processes is put back together: --merge reads the
    # CSV back and writes the same table and the figures (a case found twice,
    # as in a resumed study, is kept once)
    merged = c12.main(["--merge", str(tmp_path), str(tmp_path), "--out", str(tmp_path / "m")])
    assert len(merged) == 2
    assert merged[1]["E0"] == rows[1]["E0"] and merged[1]["converged"] is rows[1]["converged"]
    assert (tmp_path / "m" / "chapter12.csv").read_text() == \
        (tmp_path / "chapter12.csv").read_text()
    assert (tmp_path / "m" / "fig12_2.png").stat().st_size > 0
