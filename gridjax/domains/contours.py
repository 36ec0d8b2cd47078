"""Four-sided domains from closed contours.

:func:`from_contour` turns a closed contour -- e.g. a real water-body outline
(:func:`gridjax.domains.water_body`, the kind of domain of the book's chapter
13), which has no marked corners -- into a :class:`~gridjax.domains.Domain`,
with four corners given or picked automatically (:func:`_auto_corners`: sharp
turns with balanced side lengths, scored by the folds of a coarse TFI grid).
"""
from __future__ import annotations

import itertools

import numpy as np

from ..errors import BoundaryError, ScaleError, ShapeError
from .sides import SIDES, Polyline, _as_xy, _drop_repeats
from .transfinite import Domain, boundary_nodes, coons, corner_jacobians_grid

__all__ = ["from_contour"]

_CLOSE_RTOL = 1e-9        # relative gap allowed between a contour's first and last point


def _split_sides(closed: np.ndarray, ids):
    """Four Polyline sides of a closed counter-clockwise contour with corners
    at ``ids`` (increasing, ids[0] == 0 after rotation is not required)."""
    n = len(closed) - 1
    ring = closed[:-1]
    c0, c1, c2, c3 = ids

    def seg(a, b):          # vertices a..b along the ring (b may wrap past n)
        if b <= a:
            b += n
        return ring[np.arange(a, b + 1) % n]

    return dict(bottom=Polyline(seg(c0, c1)), right=Polyline(seg(c1, c2)),
                top=Polyline(seg(c2, c3)[::-1]), left=Polyline(seg(c3, c0)[::-1]))


def _signed_area(ring):
    x, y = ring[:, 0], ring[:, 1]
    return 0.5 * float((x * np.roll(y, -1) - np.roll(x, -1) * y).sum())


# ---------------------------------------------------------------------------
# domains from closed contours
# ---------------------------------------------------------------------------

def _clean_contour(points, rtol):
    """Validate a closed contour; returns (ring without the closing point, map
    from input index to ring index, size, signed area / size^2)."""
    import numbers
    if isinstance(rtol, (bool, np.bool_)) or not isinstance(rtol, numbers.Real) \
            or not 0 <= rtol < 1:
        raise ShapeError(f"rtol must be a number in [0, 1) (the closing gap relative to "
                         f"the contour's size), got {rtol!r}")
    pts = _as_xy(points, "contour")
    n_in = len(pts)
    if n_in < 4:
        raise BoundaryError(f"contour has {n_in} points; a closed contour with four "
                            "corners needs at least 4 distinct points (plus the closing one)")
    scale = float(np.ptp(pts, axis=0).max())
    if not scale > 0:
        raise BoundaryError("contour is degenerate: all points coincide")
    if not 1e-100 <= scale <= 1e100:
        # squares of lengths (areas, Jacobians) leave float64 beyond this
        raise ScaleError(f"the contour is {scale:.3g} wide: gridjax works with sizes in "
                         "1e-100 ... 1e100; rescale the coordinates (e.g. by 1/size) and "
                         "scale the grid back")
    gap = float(np.hypot(*(pts[-1] - pts[0])))
    if gap > rtol * scale:
        # an open contour (most GIS exports): closed implicitly by the edge from
        # the last point back to the first, as shapely and matplotlib do
        pts = np.vstack([pts, pts[:1]])
        n_in += 1
    tol = 1e-12 * scale
    kept, ids = _drop_repeats(pts[:-1], tol)
    # map every input index to the ring index of the kept point it repeats
    imap = np.cumsum(np.isin(np.arange(n_in - 1), ids)) - 1
    if len(kept) > 1 and np.hypot(*(kept[-1] - kept[0])) <= tol:
        kept = kept[:-1]
        imap[imap == len(kept)] = 0
    imap = np.append(imap, 0)      # the closing point is the first
    if len(kept) < 4:
        raise BoundaryError(f"contour has only {len(kept)} distinct points; need at least 4")
    # relative to the centroid and the size: scale-free (1e-200 ... 1e200 wide
    # contours; scale ** 2 overflows, areas far from the origin cancel)
    area = _signed_area((kept - kept.mean(axis=0)) / scale)
    if not abs(area) > 1e-12:
        raise BoundaryError("contour is degenerate: it encloses no area (collinear points?)")
    return kept, imap, scale, area


def _turning(ring, window):
    """Signed turning angle (radians, > 0 turning left) at each vertex of a closed
    ring, measured between the chords to the points at arc length -/+ window."""
    n = len(ring)
    closed = np.vstack([ring, ring[:1]])
    seg = np.hypot(*np.diff(closed, axis=0).T)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    per = s[-1]

    def at(q):
        return np.stack([np.interp(q, s[:-1], ring[:, 0], period=per),
                         np.interp(q, s[:-1], ring[:, 1], period=per)], axis=-1)

    a, b = at(s[:-1] - window), at(s[:-1] + window)
    d1, d2 = ring - a, b - ring
    ang = np.arctan2(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0], (d1 * d2).sum(1))
    return ang, s[:n], per


def _auto_corners(ring, n_candidates=12, n_refine=60):
    """Four corner indices (increasing) of a closed counter-clockwise ring.

    Candidates: the vertices with the sharpest left turns (turning angle measured
    over a window of 1/60 of the perimeter, at least 1.5 mean segments; local
    maxima only), plus 16 vertices at equal arc-length steps (the fallback for
    smooth contours).  Each 4-subset is scored by

        sum_k min(theta_k, pi/2) / (pi/2)  +  1.5 * balance  +  0.25 * aspect,

    balance = (r_13 + r_24)/2 * min(1, min_k f_k / 0.05), where f_k are the arc-length
    fractions of the four sides and r_13, r_24 the short/long ratios of opposite
    sides, and aspect = the short/long ratio of f_1 + f_3 and f_2 + f_4.  Of the
    ``n_refine`` best subsets, the one with the fewest corners that turn right at
    a fine scale (1/1280 ... 1/320 of the perimeter, ~1-4 boundary node spacings
    of an 81^2 grid: there the corner triangle of three fixed nodes is folded and
    no interior move unfolds it), then the fewest folded corner triangles of its
    21x21 TFI grid, wins (ties: the higher score).
    """
    n = len(ring)
    closed = np.vstack([ring, ring[:1]])
    seg = np.hypot(*np.diff(closed, axis=0).T)
    per = seg.sum()
    window = max(per / 60.0, 1.5 * per / n)
    theta, s, per = _turning(ring, window)
    # local maxima of theta within +-window (periodic arc distance)
    is_max = np.ones(n, bool)
    idx = np.arange(n)
    for d in range(1, n // 2 + 1):       # neighbours within the window, O(n) memory
        live = False
        for j in ((idx + d) % n, (idx - d) % n):
            gap = np.abs(s[j] - s)
            near = np.minimum(gap, per - gap) <= window
            is_max &= ~(near & (theta[j] > theta))
            live = live or near.any()
        if not live:
            break
    peaks = np.flatnonzero(is_max & (theta > 0))
    peaks = peaks[np.argsort(-theta[peaks])][:n_candidates]
    even = np.unique(np.searchsorted(s, np.linspace(0, per, 16, endpoint=False)) % n)
    cand = np.unique(np.concatenate([peaks, even]))
    # the turning at the scale of fine grids' boundary spacing (see the docstring;
    # presa_valledebravo's corner at 81^2 turned right there)
    fine = np.min([_turning(ring, per / k)[0] for k in (1280, 640, 320)], axis=0)
    if len(cand) < 4:
        cand = np.unique(np.linspace(0, n, 4, endpoint=False).astype(int))
    combos = np.array(list(itertools.combinations(cand, 4)))
    sc = s[combos]
    f = np.diff(np.concatenate([sc, sc[:, :1] + per], axis=1), axis=1) / per
    r13 = np.minimum(f[:, 0], f[:, 2]) / np.maximum(f[:, 0], f[:, 2])
    r24 = np.minimum(f[:, 1], f[:, 3]) / np.maximum(f[:, 1], f[:, 3])
    balance = 0.5 * (r13 + r24) * np.minimum(1.0, f.min(axis=1) / 0.05)
    sharp = (np.clip(theta[combos], 0.0, 0.5 * np.pi) / (0.5 * np.pi)).sum(axis=1)
    total13, total24 = f[:, 0] + f[:, 2], f[:, 1] + f[:, 3]
    aspect = np.minimum(total13, total24) / np.maximum(total13, total24)
    score = sharp + 1.5 * balance + 0.25 * aspect
    order = np.argsort(-score, kind="stable")[:max(1, n_refine)]
    best, best_key = None, None
    for k in order:
        ids = tuple(int(i) for i in combos[k])
        try:
            sd = _split_sides(closed, ids)
            grid = coons(*boundary_nodes(tuple(sd[k] for k in SIDES), (21, 21), "arc"))
        except Exception:  # noqa: BLE001 (a degenerate candidate side)
            continue
        folded = int((corner_jacobians_grid(grid) <= 0).sum())
        key = (int((fine[list(ids)] <= 0).sum()), folded, -score[k])
        if best_key is None or key < best_key:
            best, best_key = ids, key
    if best is None:
        raise BoundaryError("could not choose four corners on the contour")
    return best


def from_contour(points, corners=None, name: str = "contour", *, rtol: float = _CLOSE_RTOL,
                 spacing: str = "arc") -> Domain:
    """A four-sided :class:`Domain` from a closed contour.

    points:  (n, 2) contour; closed (the first point repeated at the end, within
             ``rtol`` times the contour's size) or open (then closed implicitly by
             the edge from the last point to the first, as shapely does);
             consecutive repeated points are dropped; a clockwise contour is
             reversed (counter-clockwise sides).
    corners: None (chosen automatically, see :func:`_auto_corners`: sharp turns
             with balanced side lengths, quarter arc-length splits on smooth
             contours), four integer indices into ``points``, or a (4, 2) array of
             points each snapped to the nearest contour point.  The first corner
             becomes corner00; the others follow counter-clockwise along the
             contour (their order in the argument is otherwise ignored).
    Raises BoundaryError (fewer than 4 distinct points, no area,
    repeated corners), NonFiniteError (NaN/inf) or ShapeError (bad shapes).
    """
    ring, imap, scale, area = _clean_contour(points, rtol)
    n = len(ring)
    if area < 0:                          # clockwise: reverse, keep vertex 0 first
        order = (-np.arange(n)) % n       # new ring index -> old ring index
        ring = ring[order]
        imap = (-imap) % n                # old ring index -> new ring index
    if corners is None:
        ids = list(_auto_corners(ring))
        first = ids[int(np.argmin(ring[ids].sum(axis=1)))]   # lower-left corner first
    else:
        c = np.asarray(corners)
        if c.shape == (4,) and np.issubdtype(c.dtype, np.integer):
            n_in = len(imap)
            if ((c < -n_in) | (c >= n_in)).any():
                raise ShapeError(f"corner indices {c.tolist()} out of range for a "
                                 f"contour of {n_in} points")
            ids = [int(imap[int(i)]) for i in c]
        elif c.shape == (4, 2):
            c = _as_xy(c, "corners")
            d = np.hypot(ring[None, :, 0] - c[:, None, 0], ring[None, :, 1] - c[:, None, 1])
            ids = [int(i) for i in d.argmin(axis=1)]
        else:
            raise ShapeError(f"corners must be 4 indices or a (4, 2) array of points, "
                             f"got shape {c.shape}")
        if len(set(ids)) < 4:
            raise BoundaryError(f"corners {list(corners) if c.ndim == 1 else c.tolist()} "
                                f"are not 4 distinct contour points (ring indices {ids})")
        first = ids[0]
    # rotate so that corner00 is vertex 0, then order the corners along the ring
    ring = np.roll(ring, -first, axis=0)
    ids = sorted((i - first) % n for i in ids)
    closed = np.vstack([ring, ring[:1]])
    sides = _split_sides(closed, ids)
    return Domain(name, description=f"from a closed contour of {n} points, corners at "
                  f"{[tuple(np.round(ring[i], 6).tolist()) for i in ids]}",
                  spacing=spacing, **sides)
