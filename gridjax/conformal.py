"""The nearly conformal grid of ``constrained`` boundary redistribution (end of
the book's Appendix).

A recipe on top of :mod:`gridjax.boundary` and :func:`gridjax.optimize`; it lives
here, above the solvers, because the boundary module must not import the
solvers (tests/test_layers.py).  ``import gridjax`` also makes it available as
``gj.boundary.nearly_conformal``.
"""
from __future__ import annotations

from . import functionals as F
from .boundary import Boundary, resolve
from .solvers import optimize

__all__ = ["nearly_conformal"]


def nearly_conformal(mesh, *, boundary=None, tol=1e-10, max_iter=20_000, **options):
    """The grid of ``constrained`` boundary redistribution with f = const (end of
    the Appendix): the harmonic functional (4.12) with the boundary nodes sliding
    and the corners fixed approximates the conformal map of a rectangle of the
    domain's conformal modulus onto the domain -- cells orthogonal, all with the
    same aspect ratio.  Returns the OptimizeResult;
    ``gridjax.boundary.modulus(result.mesh)`` the measured modulus."""
    bnd = Boundary(None, "constrained") if boundary is None else \
        resolve(boundary, mesh).with_method("constrained")
    return optimize(mesh, F.harmonic(), tol=tol, max_iter=max_iter, boundary=bnd, **options)
