"""The named test domains (:func:`names`, :func:`get`, :func:`structured`).

* ``square``: the unit square;
* ``prokopov``: the image of the unit square under Prokopov's harmonic map of
  section 4.1 of the book, x = (xi^2 - eta^2)/2 - 2 xi/3, y = xi eta + xi/2 - eta/3,
  whose Jacobian (xi - 2/3)(xi - 1/3) + (eta + 1/2) eta is negative on eta = 0,
  1/3 < xi < 2/3 (Fig. 4.1): a harmonic map of the square that folds;
* ``step``: a backward-facing step channel (L-shaped);
* ``quarter_annulus``: radii 1 and 2;
* the Roache--Steinberg / Knupp--Steinberg test regions, from the UNAMalla
  contour files shipped in ``gridjax/data/regions/roache`` (MIT licence):
  ``swan``, ``swan3`` (the swan with top y = 1 - 3x + 3x^2), ``horseshoe``,
  ``tie``, ``horn``, ``chevron``, ``dome``, ``plow``, ``shell``, ``annulus``,
  ``airfoil``;
* the 3D blocks of :mod:`gridjax.domains.blocks` (``names(dim=3)``):
  ``cube``, ``twisted_cube``, ``cylinder_sector``, ``sphere_in_box``,
  ``bumped_cube``, ``dented_cube``; :func:`structured` gives their
  :func:`~gridjax.domains.tfi3` grids as :class:`~gridjax.HexMesh`.

:func:`contour` gives a closed contour by name: a water body, a Roache region's
file, or the sampled boundary of a named domain.
"""
from __future__ import annotations

import functools

import numpy as np

from ..errors import BoundaryError, GridError, ShapeError, UnknownNameError, count_arg, real_array
from ..mesh import HexMesh, QuadMesh
from .blocks import get_block, names3
from .contours import _signed_area, _split_sides
from .datafiles import _read_xyz, water_bodies, water_body
from .sides import Curve, Polyline, _segment
from . import transfinite as _transfinite
from .transfinite import Domain, _as_domain, tfi
from .transfinite3d import Block, tfi3

__all__ = ["names", "get", "structured", "contour", "roache_regions", "prokopov_map",
           "prokopov_jacobian"]


# ---------------------------------------------------------------------------
# analytic domains
# ---------------------------------------------------------------------------

def _xi_eta(xi, eta):
    """The parameters of a domain map as broadcast float64 arrays, or a
    ShapeError naming ``xi`` or ``eta`` (strings, complex, shapes that do not
    broadcast)."""
    xi, eta = real_array("xi", xi), real_array("eta", eta)
    try:
        return np.broadcast_arrays(xi, eta)
    except ValueError:
        raise ShapeError(f"xi and eta must broadcast together, got shapes {xi.shape} "
                         f"and {eta.shape}") from None


def prokopov_map(xi, eta) -> np.ndarray:
    """Prokopov's harmonic map of the unit square (book 4.1):
    x = (xi^2 - eta^2)/2 - 2 xi/3,  y = xi eta + xi/2 - eta/3.  Returns (..., 2)."""
    xi, eta = _xi_eta(xi, eta)
    return np.stack([0.5 * (xi ** 2 - eta ** 2) - 2.0 * xi / 3.0,
                     xi * eta + 0.5 * xi - eta / 3.0], axis=-1)


def prokopov_jacobian(xi, eta):
    """J = x_xi y_eta - x_eta y_xi = (xi - 2/3)(xi - 1/3) + (eta + 1/2) eta (book 4.1);
    negative on eta = 0, 1/3 < xi < 2/3."""
    xi, eta = _xi_eta(xi, eta)
    return (xi - 2.0 / 3.0) * (xi - 1.0 / 3.0) + (eta + 0.5) * eta


def _sides_of_map(f):
    return dict(bottom=Curve(lambda t: f(t, 0.0 * t)), right=Curve(lambda t: f(1.0 + 0.0 * t, t)),
                top=Curve(lambda t: f(t, 1.0 + 0.0 * t)), left=Curve(lambda t: f(0.0 * t, t)))


def _identity_map(xi, eta):
    xi, eta = _xi_eta(xi, eta)
    return np.stack([xi, eta], axis=-1)


def _quarter_annulus_map(xi, eta):
    xi, eta = _xi_eta(xi, eta)
    r, a = 1.0 + xi, 0.5 * np.pi * eta
    return np.stack([r * np.cos(a), r * np.sin(a)], axis=-1)


def _square():
    c = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    return Domain("square", _segment(c[0], c[1]), _segment(c[1], c[2]),
                  _segment(c[3], c[2]), _segment(c[0], c[3]), mapping=_identity_map,
                  description="the unit square [0, 1]^2")


def _prokopov():
    return Domain("prokopov", mapping=prokopov_map,
                  description="image of the unit square under Prokopov's harmonic map "
                              "(book 4.1, Fig. 4.1); the map folds near eta = 0",
                  **_sides_of_map(prokopov_map))


def _quarter_annulus():
    s = _sides_of_map(_quarter_annulus_map)
    return Domain("quarter_annulus", bottom=_segment([1.0, 0.0], [2.0, 0.0]), right=s["right"],
                  top=_segment([0.0, 1.0], [0.0, 2.0]), left=s["left"],
                  mapping=_quarter_annulus_map,
                  description="quarter annulus 1 <= r <= 2, 0 <= theta <= pi/2; "
                              "xi radial, eta angular")


def _step():
    # inlet [0, 1] x [1, 2] (height 1), step down at x = 1 to the channel
    # [1, 4] x [0, 2] (height 2).  The reflex corner (1, 1) lies inside the
    # bottom side (0,1) -> (1,1) -> (1,0) -> (4,0), not at a grid corner.
    bottom = Polyline(np.array([[0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [4.0, 0.0]]))
    return Domain("step", bottom, _segment([4.0, 0.0], [4.0, 2.0]),
                  _segment([0.0, 2.0], [4.0, 2.0]), _segment([0.0, 1.0], [0.0, 2.0]),
                  description="backward-facing step: inlet height 1 on 0 <= x <= 1, "
                              "channel height 2 on 1 <= x <= 4; the reflex corner "
                              "(1, 1) is inside the bottom side")


# ---------------------------------------------------------------------------
# the Roache--Steinberg regions (data/regions/roache)
# ---------------------------------------------------------------------------

#: Roache--Steinberg region name -> file stem in data/regions/roache
_ROACHE_FILES = {"swan": "swan", "horseshoe": "nhorseshoe", "tie": "tie", "horn": "horn",
                 "chevron": "chevron", "dome": "dome", "plow": "plow", "shell": "shell",
                 "annulus": "annulus", "airfoil": "airfoil"}

#: corner indices where the file does not follow the 0, m, 2m, 3m convention:
#: airfoil.xyz has 95 points (94 segments) with sides of 38, 9, 38, 9 segments;
#: its corners are the right-angle turns at indices 0, 38, 47, 85 (0 and 38 are
#: the same point (0, 1), the two ends of the cut along y = 1).
_ROACHE_CORNERS = {"airfoil": (0, 38, 47, 85)}

_ROACHE_TEXT = {
    "swan": "Knupp-Steinberg swan: y = 0, x = 1 + 2y - 2y^2, top y = 1 - 2x + 2x^2, x = 0",
    "horseshoe": "horseshoe: half circle r = 1 inside a half ellipse (semi-axes 2, 8)",
    "tie": "bow tie", "horn": "horn", "chevron": "chevron (V-shaped band)",
    "dome": "dome", "plow": "plow", "shell": "shell",
    "annulus": "half annulus, radii 1 and 2",
    "airfoil": "airfoil in the box [0, 4] x [0, 2], cut along y = 1 (C-type grid)",
}

#: default node distribution of the Roache regions: the files tabulate every side at
#: equal steps of its published parameter (swan: equal x or y steps; horseshoe:
#: equal angle on the circle and on the ellipse x = 2 cos a, y = 8 sin a), so
#: "native" is the published construction.  It matters: finite-difference Winslow
#: from the native horseshoe folds, from the arc-length one it does not.
_SPACING_ROACHE = "native"


def roache_regions() -> list[str]:
    """Names of the Roache--Steinberg regions shipped as data (plus swan3)."""
    return list(_ROACHE_FILES) + ["swan3"]


def _roache_corner_ids(name, pts):
    n = len(pts) - 1                     # segments; pts[-1] == pts[0]
    if name in _ROACHE_CORNERS:
        return _ROACHE_CORNERS[name]
    if n % 4:
        raise BoundaryError(f"{name}: {n} segments is not divisible by 4; the corners "
                            "are not at 0, m, 2m, 3m")
    m = n // 4
    return (0, m, 2 * m, 3 * m)


def _roache(name):
    pts = _read_xyz("roache", _ROACHE_FILES[name])
    if np.hypot(*(pts[0] - pts[-1])) > 0:
        raise BoundaryError(f"{name}: contour file is not closed")
    if _signed_area(pts[:-1]) <= 0:    # every shipped file is counter-clockwise
        raise BoundaryError(f"{name}: contour file is not counter-clockwise")
    ids = _roache_corner_ids(name, pts)
    return Domain(name, description=_ROACHE_TEXT[name] + f" (data/regions/roache/"
                  f"{_ROACHE_FILES[name]}.xyz, UNAMalla, MIT)", spacing=_SPACING_ROACHE,
                  **_split_sides(pts, ids))


def _swan3():
    swan = get("swan")
    top = Curve(lambda t: np.stack([t, 1.0 - 3.0 * t + 3.0 * t ** 2], axis=-1))
    return Domain("swan3", swan.bottom, swan.right, top, swan.left, spacing=_SPACING_ROACHE,
                  description="swan with top y = 1 - 3x + 3x^2 (the published swan has "
                              "1 - 2x + 2x^2); sides other than the top from swan.xyz")


_REGISTRY = {
    "square": _square,
    "prokopov": _prokopov,
    "step": _step,
    "quarter_annulus": _quarter_annulus,
    **{k: functools.partial(_roache, k) for k in _ROACHE_FILES},
    "swan3": _swan3,
}


def names(dim: int | None = None) -> list[str]:
    """Names of the built-in domains, for :func:`get` and :func:`structured`:
    the planar ones (``dim=2``), the 3D blocks of :mod:`~gridjax.domains.blocks`
    (``dim=3``), or both (the default; the planar ones first)."""
    if dim is not None:
        dim = count_arg("dim", dim, least=2, most=3, error=GridError)
    return (list(_REGISTRY) if dim in (None, 2) else []) + (names3() if dim in (None, 3) else [])


def get(name: str) -> Domain | Block:
    """The named :class:`Domain` or 3D :class:`Block` (see :func:`names`)."""
    if not isinstance(name, str):       # a list would be unhashable for the cache
        raise UnknownNameError(f"a domain name must be a string, got {name!r:.60}")
    return _get(name)


@functools.lru_cache(maxsize=None)
def _get(name: str) -> Domain | Block:
    if name in _REGISTRY:
        return _REGISTRY[name]()
    if name in names3():
        return get_block(name)
    raise UnknownNameError(f"unknown domain {name!r}; known: {', '.join(names())}")


def _get2(name: str) -> Domain:
    """A planar domain by name (for :func:`tfi`); a 3D name is refused."""
    if name in names3():
        raise GridError(f"{name!r} is a 3D block: use gridjax.domains.tfi3 or "
                        "gridjax.domains.structured(name, shape=(i*, j*, k*))")
    return get(name)


_transfinite._named_domain = _get2    # tfi("swan") etc. resolve names through get


def structured(name, shape=None, spacing=None) -> QuadMesh | HexMesh:
    """The TFI grid of a named domain: :func:`tfi` of a planar one (or of a
    :class:`Domain`; default shape (41, 41)), :func:`tfi3` of a 3D block (or of
    a :class:`Block`; default shape (17, 17, 17)), boundary nodes fixed.
    ``spacing``: of :func:`~gridjax.domains.boundary_nodes` for a planar domain,
    e.g. ``structured("horseshoe", (41, 21), spacing=("curvature", 1.0))`` for
    the boundary nodes placed by curvature (book 6.3); of :func:`tfi3` for a
    block."""
    if isinstance(name, Block) or (isinstance(name, str) and name in names3()):
        return tfi3(name, (17, 17, 17) if shape is None else shape, spacing)
    return tfi(_as_domain(name), (41, 41) if shape is None else shape, spacing)


def contour(name: str) -> np.ndarray:
    """A closed contour (n, 2) by name: a water body, a Roache region's file
    (``horseshoe`` or ``nhorseshoe``, ...), or the sampled boundary of another
    named domain (counter-clockwise, first point repeated last)."""
    if not isinstance(name, str):
        raise UnknownNameError(f"a contour name must be a string, got {name!r:.60}")
    if name in water_bodies():
        return water_body(name)
    stem = _ROACHE_FILES.get(name, name)
    if stem in _ROACHE_FILES.values():
        return _read_xyz("roache", stem)
    if name in _REGISTRY:
        return get(name).boundary()
    raise UnknownNameError(f"unknown contour {name!r}")
