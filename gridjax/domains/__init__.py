"""Domains: four-sided boundaries, transfinite interpolation, named test regions.

A :class:`Domain` is a region of the plane bounded by four sides (bottom,
right, top, left: the images of the sides of the parametric unit square,
counter-clockwise, the orientation of :meth:`gridjax.QuadMesh.structured`),
each a :class:`Polyline` (tabulated) or a :class:`Curve` (analytic).
:func:`tfi` builds the algebraic starting grid by transfinite interpolation
(the bilinearly blended Coons patch; not in the book: Gordon and Hall 1973,
Knupp and Steinberg 1993), which may fold on the harder regions -- which is
what the book's barrier methods are for.

Three-dimensional blocks (:class:`Block`, six faces) get the trilinearly
blended TFI (:func:`tfi3`, a :class:`~gridjax.HexMesh`); ``names(dim=3)``
lists the named ones (cube, twisted cube, cylinder sector, sphere in a box,
bumped cube, dented cube).

Named domains (:func:`names`, :func:`get`, :func:`structured`): the unit
square, Prokopov's folding harmonic map of the square (book 4.1, Fig. 4.1), a
backward-facing step, the quarter annulus, and the Roache--Steinberg /
Knupp--Steinberg test regions shipped in ``gridjax/data/regions/roache``.
Real water-body outlines (``gridjax/data/regions/water_bodies``, the kind of
domain of the book's chapter 13) load with :func:`water_body`; they have no
marked corners, and :func:`from_contour` picks four.

The modules of the package, lowest first:

* :mod:`~gridjax.domains.sides`: :class:`Polyline`, :class:`Curve`, :data:`SIDES`;
* :mod:`~gridjax.domains.transfinite`: :class:`Domain`, :func:`coons`,
  :func:`boundary_nodes`, :func:`tfi`, :func:`mapped`;
* :mod:`~gridjax.domains.datafiles`: the shipped contour files, the water bodies;
* :mod:`~gridjax.domains.contours`: :func:`from_contour`;
* :mod:`~gridjax.domains.transfinite3d`: six-faced 3D :class:`Block`,
  :func:`transfinite3` (trilinearly blended TFI of boundary nodes),
  :func:`tfi3`, :func:`mapped3`;
* :mod:`~gridjax.domains.blocks`: the named 3D blocks;
* :mod:`~gridjax.domains.catalogue`: the named domains, planar and 3D
  (:func:`names`, :func:`get`, :func:`structured`), :func:`contour`.

Every name is also available here, as ``gridjax.domains.<name>``.
"""
from __future__ import annotations

from ..errors import (BoundaryError, GridError, NonFiniteError, ShapeError,  # noqa: F401
                      UnknownNameError)
from ..mesh import QuadMesh, _check_shape  # noqa: F401
from .catalogue import (_REGISTRY, _ROACHE_CORNERS, _ROACHE_FILES, _ROACHE_TEXT,  # noqa: F401
                        _SPACING_ROACHE, _identity_map, _prokopov, _quarter_annulus,
                        _quarter_annulus_map, _roache, _roache_corner_ids, _sides_of_map,
                        _square, _step, _swan3, contour, get, names, prokopov_jacobian,
                        prokopov_map, roache_regions, structured)
from .contours import (_CLOSE_RTOL, _auto_corners, _clean_contour,  # noqa: F401
                       _signed_area, _split_sides, _turning, from_contour)
from .datafiles import _data_dir, _list_xyz, _read_xyz, water_bodies, water_body  # noqa: F401
from .sides import (SIDES, Curve, Polyline, _as_side, _as_xy, _drop_repeats,  # noqa: F401
                    _segment)
from .transfinite import (_CORNER_TOL, Domain, _as_domain,  # noqa: F401
                          _check_spacing_array, boundary_nodes, coons,
                          corner_jacobians_grid, mapped, tfi)
from .transfinite3d import FACES3, Block, face_nodes, mapped3, tfi3, transfinite3  # noqa: F401
from . import blocks  # noqa: F401

__all__ = [
    "Domain", "Polyline", "Curve", "tfi", "coons", "boundary_nodes",
    "names", "get", "structured", "mapped", "from_contour", "contour",
    "water_body", "water_bodies", "roache_regions", "prokopov_map",
    "prokopov_jacobian", "corner_jacobians_grid", "UnknownNameError",
    "Block", "FACES3", "transfinite3", "tfi3", "face_nodes", "mapped3", "blocks",
]
