"""The named three-dimensional blocks (listed by :func:`gridjax.domains.names`,
built by :func:`gridjax.domains.structured` with an (i*, j*, k*) shape).

Each is a :class:`~gridjax.domains.transfinite3d.Block` whose faces are the
faces of a map x(u, v, w) of the unit cube, right-handed (u along i, v along
j, w along k), so an unfolded grid has positive hexahedra:

* ``cube``: the unit cube [0, 1]^3;
* ``twisted_cube``: the unit square of the bottom rotated about the vertical
  axis x = y = 1/2 by 90 (``TWIST``) degrees at the top, linearly in z;
* ``cylinder_sector``: a quarter of the thick cylindrical shell
  1 <= r <= 2, 0 <= theta <= pi/2, 0 <= z <= 1;
* ``sphere_in_box``: one of the six blocks of the cube [-1, 1]^3 with a
  spherical hole of radius 1/2 at its centre: the block between the spherical
  cap (bottom, w = 0: the central projection of the face z = 1 onto the
  sphere) and the face z = 1 of the cube (top), whose side faces are the planes
  x = -z, x = z, y = -z, y = z (radial segments);
* ``bumped_cube``: the unit cube with a Gaussian bump of height 1/2 and width
  0.2 on its bottom face;
* ``dented_cube``: the unit cube with two deep dents, the top face pushed down
  by 0.8 in the middle and the front face pushed in by 0.3 near z = 1/4; its
  transfinite interpolation folds at every size measured (5^3 to 17^3).

The TFI grids of all but ``dented_cube`` are unfolded (24 tetrahedra of 7.5,
measured at 5^3, (6, 5, 4) and 17^3 in the tests).
"""
from __future__ import annotations

import functools

import numpy as np

from ..errors import UnknownNameError
from . import transfinite3d as _transfinite3d
from .transfinite3d import Block

__all__ = ["names3", "get_block", "TWIST", "cube_map", "twisted_cube_map",
           "cylinder_sector_map", "sphere_in_box_map", "bumped_cube_map", "dented_cube_map"]

#: rotation of the top face of ``twisted_cube`` relative to the bottom, radians
TWIST = np.pi / 2
#: radii and opening angle of ``cylinder_sector``
SECTOR_RADII = (1.0, 2.0)
SECTOR_ANGLE = np.pi / 2
#: radius of the spherical hole of ``sphere_in_box`` (the cube is [-1, 1]^3)
HOLE_RADIUS = 0.5
#: height and width of the Gaussian bump of ``bumped_cube``
BUMP = (0.5, 0.2)
#: depths of the two dents of ``dented_cube`` (top, front) and the power p of
#: their profiles (sin pi x sin pi y)^p, (sin pi x sin pi sqrt z)^p
DENT = (0.8, 0.3, 4)


def _stack(x, y, z):
    x, y, z = np.broadcast_arrays(x, y, z)
    return np.stack([x, y, z], axis=-1).astype(np.float64)


def cube_map(u, v, w):
    """``cube``: the unit cube [0, 1]^3 (the identity map)."""
    return _stack(u, v, w)


def twisted_cube_map(u, v, w):
    """``twisted_cube``: the unit square prism whose horizontal section at height
    z is the bottom square rotated by TWIST z about the axis x = y = 1/2:
    (x, y) = (1/2, 1/2) + R(TWIST w) (u - 1/2, v - 1/2), z = w."""
    a = TWIST * np.asarray(w, np.float64)
    du, dv = np.asarray(u, np.float64) - 0.5, np.asarray(v, np.float64) - 0.5
    return _stack(0.5 + np.cos(a) * du - np.sin(a) * dv,
                  0.5 + np.sin(a) * du + np.cos(a) * dv, w)


def cylinder_sector_map(u, v, w):
    """``cylinder_sector``: the sector 0 <= theta <= SECTOR_ANGLE of the thick
    cylindrical shell r0 <= r <= r1, 0 <= z <= 1: r = r0 + (r1 - r0) u,
    theta = SECTOR_ANGLE v, z = w."""
    r0, r1 = SECTOR_RADII
    r = r0 + (r1 - r0) * np.asarray(u, np.float64)
    t = SECTOR_ANGLE * np.asarray(v, np.float64)
    return _stack(r * np.cos(t), r * np.sin(t), w)


def sphere_in_box_map(u, v, w):
    """``sphere_in_box``: the block of the cube [-1, 1]^3 with a spherical hole
    |x| < HOLE_RADIUS that lies over the face z = 1 (one of six such blocks):
    x = (1 - w) S + w C, C = (2u - 1, 2v - 1, 1) on the face, S = HOLE_RADIUS
    C / |C| its central projection on the sphere (the cap is the bottom face,
    the cube face the top, the sides are the planes x = +-z, y = +-z)."""
    c = _stack(2.0 * np.asarray(u, np.float64) - 1.0, 2.0 * np.asarray(v, np.float64) - 1.0,
               np.ones_like(np.asarray(u, np.float64)))
    s = HOLE_RADIUS * c / np.linalg.norm(c, axis=-1, keepdims=True)
    w = np.asarray(w, np.float64)[..., None]
    return (1.0 - w) * s + w * c


def bumped_cube_map(u, v, w):
    """``bumped_cube``: the unit cube with a Gaussian bump b = A exp(-((x-1/2)^2 +
    (y-1/2)^2)/s^2), (A, s) = BUMP, on its bottom face: x = u, y = v,
    z = (1 - w) b(u, v) + w."""
    a, s = BUMP
    u, v, w = (np.asarray(t, np.float64) for t in (u, v, w))
    b = a * np.exp(-((u - 0.5) ** 2 + (v - 0.5) ** 2) / s ** 2)
    return _stack(u, v, (1.0 - w) * b + w)


def dented_cube_map(u, v, w):
    """``dented_cube``: the unit cube with its top face pushed down by D in the
    middle and its front face pushed in by E near z = 1/4, (D, E, p) = DENT:
    x = u, y = v + (1 - v) E h(u, w), z = w (1 - D g(u, v)) with
    g = (sin pi u sin pi v)^p, h = (sin pi u sin pi sqrt w)^p: the top face is
    z = 1 - D g(x, y), the front face y = E h(x, z), the others plane.  The map
    itself folds (it is the block's TFI); only its faces define the block."""
    d, e, p = DENT
    u, v, w = (np.asarray(t, np.float64) for t in (u, v, w))
    g = (np.sin(np.pi * u) * np.sin(np.pi * v)) ** p
    h = (np.sin(np.pi * u) * np.sin(np.pi * np.sqrt(w))) ** p
    return _stack(u, v + (1.0 - v) * e * h, w * (1.0 - d * g))


def _faces_of_map(m):
    """The six faces (left, right, front, back, bottom, top) of a map of the cube."""
    zero = lambda a: 0.0 * np.asarray(a, np.float64)  # noqa: E731
    one = lambda a: zero(a) + 1.0                      # noqa: E731
    return dict(left=lambda v, w: m(zero(v), v, w), right=lambda v, w: m(one(v), v, w),
                front=lambda u, w: m(u, zero(u), w), back=lambda u, w: m(u, one(u), w),
                bottom=lambda u, v: m(u, v, zero(u)), top=lambda u, v: m(u, v, one(u)))


#: name -> (map of the unit cube, description, whether the map is one-to-one:
#: then it is the block's ``mapping``); the maps' docstrings say what each block is
_BLOCKS = {
    "cube": (cube_map, "the unit cube [0, 1]^3", True),
    "twisted_cube": (twisted_cube_map,
                     f"unit square prism, top face rotated {np.degrees(TWIST):g} degrees "
                     "about x = y = 1/2 relative to the bottom (linearly in z)", True),
    "cylinder_sector": (cylinder_sector_map,
                        f"cylindrical shell sector {SECTOR_RADII[0]:g} <= r <= "
                        f"{SECTOR_RADII[1]:g}, 0 <= theta <= {np.degrees(SECTOR_ANGLE):g} deg, "
                        "0 <= z <= 1; i radial, j angular", True),
    "sphere_in_box": (sphere_in_box_map,
                      f"block of the cube [-1, 1]^3 with a spherical hole r = "
                      f"{HOLE_RADIUS:g}: between the cap (bottom, k = 1) and the face z = 1 "
                      "(top); sides the planes x = -z, x = z, y = -z, y = z", True),
    "bumped_cube": (bumped_cube_map,
                    f"unit cube with the bottom face z = {BUMP[0]:g} exp(-((x-1/2)^2 + "
                    f"(y-1/2)^2) / {BUMP[1]:g}^2)", True),
    "dented_cube": (dented_cube_map,
                    f"unit cube with the top face z = 1 - {DENT[0]:g} (sin pi x sin pi y)^"
                    f"{DENT[2]} and the front face y = {DENT[1]:g} (sin pi x sin pi sqrt z)^"
                    f"{DENT[2]}; its TFI folds", False),
}


def names3() -> list[str]:
    """Names of the built-in 3D blocks."""
    return list(_BLOCKS)


def get_block(name: str) -> Block:
    """The named :class:`Block` (see :func:`names3`)."""
    if not isinstance(name, str):       # a list would be unhashable for the cache
        raise UnknownNameError(f"a block name must be a string, got {name!r:.60}")
    return _get_block(name)


@functools.lru_cache(maxsize=None)
def _get_block(name: str) -> Block:
    if name not in _BLOCKS:
        raise UnknownNameError(f"unknown block {name!r}; known: {', '.join(_BLOCKS)}")
    m, description, bijective = _BLOCKS[name]
    return Block(name, mapping=m if bijective else None, description=description,
                 **_faces_of_map(m))


_transfinite3d._named_block = get_block     # tfi3("cube") resolves through get_block
