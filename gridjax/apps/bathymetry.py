"""Water depth h(x, y) given at the nodes of a square grid and interpolated
bilinearly to the nodes of a moving adaptive grid, as in 13.3.1 of Ivanenko's
lectures ("the values of the water body depth at nodes of a square grid ...
were interpolated to the adaptive grid at each iteration using bilinear
interpolation formulae").

:class:`Bathymetry` is that raster; calling it is pure JAX (traceable in the
points), so the depth can also serve as a control function of
:func:`gridjax.adapt` or of the two-metric functional of 9.5.
:func:`synthetic_bathymetry` makes a plausible depth for a contour without
soundings (deepening away from the shore, a tilted basin); the shipped water
bodies have no measured depths.
"""
from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from ..errors import BathymetryError, ShapeError, count_arg, real_arg, real_array

__all__ = ["Raster", "Bathymetry", "BathymetryError", "resample", "synthetic_bathymetry", "shore_distance", "inside_contour"]


@dataclasses.dataclass(frozen=True, eq=False)
class Raster:
    """Values ``depth[j, i]`` at x = x0 + i * step, y = y0 + j * step (a square
    grid), bilinearly interpolated; outside the raster the value of the nearest
    raster edge is used (clamped), so a grid may reach a little past it.

    :class:`Bathymetry` is the raster of a depth (> 0); a plain ``Raster`` holds
    any finite field, e.g. a solution resampled to serve as a JAX control
    function (:func:`resample`).
    """
    x0: float
    y0: float
    step: float
    depth: np.ndarray

    #: what a value must be, and the message when it is not
    def _invalid(self, d):
        return ~np.isfinite(d), "is not finite"

    def __post_init__(self):
        d = real_array("the raster values", self.depth).copy()
        if d.ndim != 2 or min(d.shape) < 2:
            raise ShapeError(f"depth must be a 2D raster of at least 2 x 2 values, "
                             f"got shape {d.shape}")
        for name in ("x0", "y0", "step"):
            real_arg(f"bathymetry {name}", getattr(self, name), error=ShapeError)
        if not float(self.step) > 0:
            raise BathymetryError(f"the raster step must be > 0, got {self.step}")
        invalid, why = self._invalid(d)
        bad = np.argwhere(invalid)
        if bad.size:
            j, i = (int(t) for t in bad[0])
            raise BathymetryError(f"the value at raster node (i={i}, j={j}) is "
                                  f"{d[j, i]}: {why} ({len(bad)} such node(s))")
        d.setflags(write=False)
        object.__setattr__(self, "depth", d)

    @classmethod
    def from_grid(cls, x, y, depth):
        """From raster coordinates ``x`` (nx,), ``y`` (ny,) (equal steps, the same in
        x and y: a square grid) and ``depth`` (ny, nx)."""
        x, y = real_array("x", x), real_array("y", y)
        d = real_array("depth", depth)
        if x.ndim != 1 or y.ndim != 1 or d.shape != (y.size, x.size):
            raise ShapeError(f"depth must be (len(y), len(x)) = ({y.size}, {x.size}), "
                             f"got {d.shape}")
        if x.size < 2 or y.size < 2:
            raise ShapeError("a raster needs at least 2 x 2 nodes")
        step = x[1] - x[0]
        for name, c in (("x", x), ("y", y)):
            dc = np.diff(c)
            if not np.allclose(dc, step, rtol=1e-9, atol=0):
                k = int(np.argmax(np.abs(dc - step)))
                raise BathymetryError(
                    f"the raster must be square with equal steps: {name} step {k} is "
                    f"{dc[k]}, the x step is {step}")
        return cls(float(x[0]), float(y[0]), float(step), d)

    @property
    def shape(self):
        return self.depth.shape

    def coordinates(self):
        """Raster node coordinates x (nx,), y (ny,)."""
        ny, nx = self.depth.shape
        return self.x0 + self.step * np.arange(nx), self.y0 + self.step * np.arange(ny)

    def __call__(self, x, y=None):
        """Bilinear depth at points: ``h(points)`` with points (p, 2), or ``h(x, y)``
        with coordinate arrays of one shape.  Pure JAX."""
        if y is None:
            pts = jnp.asarray(x)
            x, y = pts[..., 0], pts[..., 1]
        ny, nx = self.depth.shape
        s = jnp.clip((jnp.asarray(x) - self.x0) / self.step, 0.0, nx - 1.0)
        t = jnp.clip((jnp.asarray(y) - self.y0) / self.step, 0.0, ny - 1.0)
        i = jnp.clip(jnp.floor(s).astype(jnp.int32), 0, nx - 2)
        j = jnp.clip(jnp.floor(t).astype(jnp.int32), 0, ny - 2)
        a, b = s - i, t - j
        D = jnp.asarray(self.depth)
        return ((1 - a) * (1 - b) * D[j, i] + a * (1 - b) * D[j, i + 1]
                + a * b * D[j + 1, i + 1] + (1 - a) * b * D[j + 1, i])


class Bathymetry(Raster):
    """Depth ``depth[j, i]`` (> 0, metres) on a square grid (13.3.1)."""

    def _invalid(self, d):
        return (~(np.isfinite(d) & (d > 0)),
                "the stream-function equation (13.9) divides by the depth h, so every "
                "depth must be finite and > 0")


def _square_raster(lo, hi, n, margin):
    """A square raster over the box [lo, hi] with ``margin`` extra steps on every
    side, ``n`` nodes along its longer side: (step, x, y)."""
    step = float((hi - lo).max()) / (int(n) - 1 - 2 * margin)
    x, y = (a - margin * step + step * np.arange(int(np.ceil((b - a) / step)) + 1 + 2 * margin)
            for a, b in zip(lo, hi))
    return step, x, y


def resample(mesh, values, *, n: int = 129) -> Raster:
    """Nodal ``values`` (n,) of a quad ``mesh`` on a square raster over its bounding
    box (``n`` nodes along the longer side, bilinear on the mesh's cells; points
    outside the mesh take the value of the nearest cell edge): a field computed
    on one grid as a JAX callable on any other, e.g. a control function."""
    from ..fem.pointwise import evaluate
    from ..mesh import QuadMesh

    if not isinstance(mesh, QuadMesh):
        raise ShapeError(f"resample needs a gridjax QuadMesh, got {type(mesh).__name__}")
    n = count_arg("n (raster nodes)", n, least=2, error=ShapeError, most=10 ** 5)
    p = np.asarray(mesh.points, np.float64)
    lo, hi = p.min(0), p.max(0)
    step, x, y = _square_raster(lo, hi, n, margin=0)
    X, Y = np.meshgrid(x, y)
    v = evaluate(mesh, values, np.stack([X.ravel(), Y.ravel()], 1))
    return Raster(float(x[0]), float(y[0]), step, v.reshape(X.shape))


def _segments(contour):
    c = real_array("contour", contour, finite=True)
    if c.ndim != 2 or c.shape[1] != 2 or len(c) < 3:
        raise ShapeError(f"contour must be (k >= 3, 2), got shape {c.shape}")
    if not np.array_equal(c[0], c[-1]):
        c = np.vstack([c, c[:1]])
    return c[:-1], c[1:]


def _points(points):
    p = real_array("points", points)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ShapeError(f"points must have shape (p, 2), got {p.shape}")
    return p


def inside_contour(contour, points) -> np.ndarray:
    """Even-odd (crossing-number) test of ``points`` (p, 2) against a closed contour."""
    a, b = _segments(contour)
    p = _points(points)
    out = np.zeros(len(p), bool)
    for lo in range(0, len(p), 4096):          # chunks: (4096, segments) at a time
        q = p[lo:lo + 4096, None, :]
        ya, yb = a[None, :, 1], b[None, :, 1]
        crosses = (ya > q[..., 1]) != (yb > q[..., 1])
        with np.errstate(divide="ignore", invalid="ignore"):
            xc = a[None, :, 0] + (q[..., 1] - ya) * (b[None, :, 0] - a[None, :, 0]) / (yb - ya)
        out[lo:lo + 4096] = (crosses & (q[..., 0] < xc)).sum(1) % 2 == 1
    return out


def shore_distance(contour, points) -> np.ndarray:
    """Euclidean distance of ``points`` (p, 2) to the contour polyline."""
    a, b = _segments(contour)
    p = _points(points)
    ab = b - a
    L2 = np.where((ab ** 2).sum(1) == 0, 1.0, (ab ** 2).sum(1))
    out = np.empty(len(p))
    for lo in range(0, len(p), 4096):
        q = p[lo:lo + 4096, None, :]
        t = np.clip(((q - a) * ab).sum(-1) / L2, 0.0, 1.0)
        d = q - (a + t[..., None] * ab)
        out[lo:lo + 4096] = np.sqrt((d ** 2).sum(-1)).min(1)
    return out


def synthetic_bathymetry(contour, *, n: int = 129, h_shore: float = 1.0,
                         h_max: float = 30.0, width: float = 0.12, tilt: float = 0.4,
                         tilt_direction: float = 0.0) -> Bathymetry:
    """A plausible depth raster for a lake with no soundings.

    h = h_shore + (h_max - h_shore) * tanh(d / (width * D)) * (1 + tilt * s), where
    d is the distance to the shore (0 outside), D the diameter of the contour's
    bounding box, and s in [-1, 1] the position along ``tilt_direction`` (radians)
    across the lake: a shelf along the shore, a basin deepening towards one side
    (real lakes are rarely symmetric, and a symmetric basin gives symmetric gyres).
    The raster is square, ``n`` nodes along the longer side, with a margin of two
    steps around the contour.
    """
    h_shore, h_max, width, tilt, tilt_direction = (
        float(real_arg(k, v, error=BathymetryError)) for k, v in (
            ("h_shore", h_shore), ("h_max", h_max), ("width", width), ("tilt", tilt),
            ("tilt_direction", tilt_direction)))
    n = count_arg("n (raster nodes)", n, least=2, error=ShapeError, most=10 ** 5)
    if not (np.isfinite(h_shore) and np.isfinite(h_max) and 0 < h_shore <= h_max):
        raise BathymetryError(f"need 0 < h_shore <= h_max, got {h_shore}, {h_max}")
    if not 0 <= tilt < 1:
        raise BathymetryError(f"tilt must be in [0, 1) (depths stay positive), got {tilt}")
    if not width > 0:
        raise BathymetryError(f"width must be > 0, got {width}")
    a, _ = _segments(contour)
    lo, hi = a.min(0), a.max(0)
    D = float(np.hypot(*(hi - lo)))
    step, x, y = _square_raster(lo, hi, n, margin=2)
    X, Y = np.meshgrid(x, y)                        # (ny, nx)
    P = np.stack([X.ravel(), Y.ravel()], 1)
    d = np.where(inside_contour(contour, P), shore_distance(contour, P), 0.0)
    e = np.array([np.cos(tilt_direction), np.sin(tilt_direction)])
    proj = (P - 0.5 * (lo + hi)) @ e
    s = np.clip(proj / (0.5 * np.abs(hi - lo) @ np.abs(e)), -1, 1)
    h = h_shore + (h_max - h_shore) * np.tanh(d / (width * D)) * (1 + tilt * s)
    return Bathymetry(float(x[0]), float(y[0]), step, h.reshape(X.shape))
