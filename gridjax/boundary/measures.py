"""Where the nodes lie relative to their boundary curves, and the conformal
modulus of a grid (the book's Appendix).

:func:`snap` moves every segment node onto its curve (the start of every
redistribution run), :func:`distance` measures how far the nodes are from
their curves, and :func:`modulus` is the conformal modulus of a structured
quad grid, the number the nearly conformal grid of ``constrained``
redistribution with f = const (end of the Appendix,
``gj.boundary.nearly_conformal``) is compared with.
"""
from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from ..errors import GridError, ShapeError, real_array
from .projection import _locate, _project
from .segments import Boundary

__all__ = ["snap", "distance", "modulus"]


@partial(jax.jit, static_argnums=0)
def _snap_points(K, arr, p):
    t = _locate(K, arr, p) if K.kind == "param" else jnp.zeros(p.shape[0], p.dtype)
    return _project(K, arr, p, t)[0]


def snap(bnd: Boundary, points) -> np.ndarray:
    """Points with every segment node moved to the nearest point of its curve
    (corners included); a copy."""
    x = np.asarray(points, dtype=np.float64)   # host gathers: no per-shape eager programs
    out = x.copy()
    for s in bnd.segments:
        out[s.nodes] = np.asarray(_snap_points(s.curve.kernel(), s.curve.arrays(),
                                               x[np.asarray(s.nodes)]))
    return out


def distance(bnd: Boundary, points) -> np.ndarray:
    """Per segment node, |p - nearest point of its curve| (max over segments: use .max())."""
    if not isinstance(bnd, Boundary) or bnd.segments is None:
        raise GridError(f"distance needs a gridjax.boundary.Boundary with segments, got "
                        f"{bnd!r:.60}")
    x = real_array("points", points)
    if x.ndim != 2 or x.shape[1] != 2 or (len(x) <= max(int(s.nodes.max()) for s in bnd.segments)):
        raise ShapeError(f"points must be (n, 2) covering every segment node, got {x.shape}")
    return np.concatenate([np.hypot(*(snap(Boundary([s]), x)[s.nodes] - x[s.nodes]).T)
                           for s in bnd.segments])


def modulus(mesh) -> float:
    """Mean cell aspect ratio (i* - 1)/(j* - 1)-scaled: the conformal modulus
    m = (mean width / mean height) (i* - 1)/(j* - 1) of a structured quad grid."""
    g = mesh.grid()
    w = np.hypot(*np.diff(g, axis=0).transpose(2, 0, 1)).mean()
    h = np.hypot(*np.diff(g, axis=1).transpose(2, 0, 1)).mean()
    I, J = mesh.shape
    return float(w / h * (I - 1) / (J - 1))
