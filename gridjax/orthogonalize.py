"""Orthogonality near the boundary by repeated minimisation (book section 9.4).

The recipe on top of :mod:`gridjax.functionals.orthogonal` (the targets and the
functional) and :func:`gridjax.optimize`; it lives here, above the solvers,
because the functionals must not import the solvers (tests/test_layers.py).
``import gridjax`` also makes it available as ``gj.functionals.orthogonalize``
and ``gj.functionals.orthogonal.orthogonalize``.
"""
from __future__ import annotations

import dataclasses

from .errors import ShapeError, count_arg
from .functionals.orthogonal import SIDES, boundary_orthogonal
from .solvers import optimize
from .solvers.result import concat_history

__all__ = ["orthogonalize"]


def orthogonalize(mesh, d0, layers: int = 2, *, rounds: int = 3, control=None,
                  c_a: float = 0.3, scale: bool = True, sides=SIDES,
                  normal: str = "bisector", solver: str = "block_jacobi",
                  tol: float = 1e-8, max_iter: int = 50_000, **options):
    """Minimise the 9.4 functional ``rounds`` times, the interior targets taken
    from the grid of the previous round (the first from ``mesh``).

    With the interior targets fixed, the part of the layer targets that is
    incompatible with the rest of the grid is shared among all cells, the first
    layer included (the energy density is scale invariant per cell, so nothing
    pins its height); taking the interior targets from the last grid lets the
    interior give way a little more each round (a proximal-point iteration), and
    the first layer converges to its targets: height d0, orthogonal to the
    boundary.  With ``control`` a last round minimises the two-metric functional
    of 9.5 (G from the targets built on the orthogonal grid, gbar from the graph
    surface of c_a f).  Returns the last round's OptimizeResult, with
    ``iterations`` and ``history`` summed over the rounds and ``converged`` true
    iff every round converged.
    """
    count_arg("rounds", rounds, least=1, error=ShapeError, most=10 ** 6)
    results, cur = [], mesh
    plan = [None] * int(rounds) + ([control] if control is not None else [])
    for ctl in plan:
        f = boundary_orthogonal(cur, d0, layers, control=ctl, c_a=c_a, scale=scale,
                                sides=sides, interior="mesh", normal=normal)
        res = optimize(cur, f, solver=solver, tol=tol, max_iter=max_iter, **options)
        results.append(res)
        cur = res.mesh
    last = results[-1]
    return dataclasses.replace(
        last, iterations=sum(r.iterations for r in results),
        converged=all(r.converged for r in results),
        history=concat_history([r.history for r in results]),
        message=f"{len(results)} rounds; last: {last.message}")
