"""Six-faced blocks and three-dimensional transfinite interpolation.

A :class:`Block` is a region of space bounded by six faces, the images of the
six faces of the parametric unit cube 0 <= u, v, w <= 1 (u along i, v along j,
w along k of an (i*, j*, k*) grid, as :meth:`gridjax.HexMesh.structured`):

    left(v, w)   = x(0, v, w),   right(v, w) = x(1, v, w),
    front(u, w)  = x(u, 0, w),   back(u, w)  = x(u, 1, w),
    bottom(u, v) = x(u, v, 0),   top(u, v)   = x(u, v, 1),

named :data:`FACES3` in that order (the names of the faces of
:data:`gridjax.hexahedra.FACES`).  Each face is a callable of its two
parameters (NumPy or JAX arrays of any common shape) returning (..., 3)
points.  A block whose (u, v, w) is right-handed in (x, y, z) gives positive
hexahedra.

:func:`transfinite3` is the classical trilinearly blended transfinite
interpolation (Gordon and Hall 1973; Knupp and Steinberg 1993; not in the
book, which starts its 3D iterations from a given grid) of the boundary nodes
of an (i*, j*, k*, 3) array: the Boolean sum of the three linear projectors

    P = P_u + P_v + P_w - P_u P_v - P_u P_w - P_v P_w + P_u P_v P_w
      = I - (I - P_u)(I - P_v)(I - P_w),
    (P_u X)(u, v, w) = (1 - u) X(0, v, w) + u X(1, v, w),   ...

(six faces, minus twelve edges, plus eight corners).  It reproduces the six
faces exactly (bit for bit: (I - P_u) X vanishes identically on u = 0, 1)
and every trilinear map -- an affine one in particular -- up to rounding.
:func:`tfi3` builds a block's grid from its faces (or from six face arrays,
or from one array of boundary nodes); it may fold on non-convex blocks, which
is what the barrier methods of chapter 7 are for.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..errors import (BoundaryError, GridError, NonFiniteError, ShapeError, flag_arg,
                      real_array)
from ..mesh import HexMesh, _check_shape
from .transfinite import _check_spacing_array

__all__ = ["FACES3", "Block", "transfinite3", "face_nodes", "tfi3", "mapped3"]

#: the six faces: u = 0, u = 1, v = 0, v = 1, w = 0, w = 1
FACES3 = ("left", "right", "front", "back", "bottom", "top")

#: the grid axis (0: i, 1: j, 2: k) and end (0 or -1) of each face
_FACE_AXIS = {"left": (0, 0), "right": (0, -1), "front": (1, 0), "back": (1, -1),
              "bottom": (2, 0), "top": (2, -1)}

_EDGE_TOL = 1e-9          # relative (to the block's size) mismatch allowed on edges


def _xp(a):
    """numpy, or jax.numpy for a JAX array (the interpolation is array-generic)."""
    import jax
    import jax.numpy as jnp
    return jnp if isinstance(a, jax.Array) else np


def _complement(x, axis, s):
    """(I - P_axis) x with the linear blending P x = (1 - s) x[0] + s x[-1] along
    ``axis`` (s the (n,) blending coordinates, s[0] = 0, s[-1] = 1)."""
    xp = _xp(x)
    n = x.shape[axis]
    shape = [1] * x.ndim
    shape[axis] = n
    s = xp.reshape(s, shape)
    first = xp.take(x, xp.asarray([0]), axis=axis)
    last = xp.take(x, xp.asarray([n - 1]), axis=axis)
    return x - ((1.0 - s) * first + s * last)


def transfinite3(grid, u=None, v=None, w=None):
    """Trilinearly blended transfinite interpolation of the boundary nodes of an
    (i*, j*, k*, d) array (the interior entries are ignored).

    ``u``, ``v``, ``w``: the (i*,), (j*,), (k*,) blending coordinates, from 0 to
    1 (default equally spaced).  Returns X - (I - P_u)(I - P_v)(I - P_w) X, the
    Boolean sum of faces minus edges plus corners: the boundary nodes are
    returned unchanged and a trilinear map of (u, v, w) is reproduced.  NumPy
    in, NumPy out; a JAX array in, a JAX array out (differentiable).
    """
    xp = _xp(grid)
    x = real_array("transfinite3 grid", grid) if xp is np else xp.asarray(grid, xp.float64)
    if x.ndim != 4 or min(x.shape[:3]) < 2:
        raise ShapeError(f"transfinite3 needs an (i*, j*, k*, d) array with i*, j*, k* "
                         f">= 2, got shape {x.shape}")
    s = [np.linspace(0.0, 1.0, n) if c is None else _check_spacing_array(c, n, name)
         for c, n, name in zip((u, v, w), x.shape[:3], ("i", "j", "k"))]
    # the interior is not data: zero it so that it cannot leak into the result
    # through rounding (or a NaN placeholder)
    inner = np.zeros(x.shape[:3], bool)
    inner[1:-1, 1:-1, 1:-1] = True
    x = xp.where(xp.asarray(inner)[..., None], 0.0, x)
    q = x
    for axis in range(3):
        q = _complement(q, axis, xp.asarray(s[axis]))
    return x - q


def _params(shape, spacing):
    """(u, v, w) node parameters: equally spaced, or given increasing arrays."""
    if spacing is None:
        spacing = (None, None, None)
    try:
        su, sv, sw = spacing
    except (TypeError, ValueError) as exc:
        raise ShapeError(f"spacing must be None or a triple (s_i, s_j, s_k) of "
                         f"parameter arrays (None entries equally spaced), got "
                         f"{spacing!r}") from exc
    return tuple(np.linspace(0.0, 1.0, n) if c is None else _check_spacing_array(c, n, name)
                 for c, n, name in zip((su, sv, sw), shape, ("i", "j", "k")))


def _eval_face(fn, a, b, name):
    """fn on the (len(a), len(b)) parameter mesh, as a float64 (len a, len b, 3)."""
    A, B = np.meshgrid(a, b, indexing="ij")
    out = np.asarray(fn(A, B), dtype=np.float64)
    if out.shape != A.shape + (3,):
        raise ShapeError(f"face {name!r} must map parameter arrays of shape {A.shape} "
                         f"to points of shape {A.shape + (3,)}, got {out.shape}")
    if not np.isfinite(out).all():
        raise NonFiniteError(f"face {name!r} gives non-finite points")
    return out


@dataclass(frozen=True, eq=False)
class Block:
    """A six-faced region of space, the image of the parametric unit cube.

    Faces (callables, see the module docstring): ``left(v, w) = x(0, v, w)``,
    ``right(v, w) = x(1, v, w)``, ``front(u, w) = x(u, 0, w)``,
    ``back(u, w) = x(u, 1, w)``, ``bottom(u, v) = x(u, v, 0)``,
    ``top(u, v) = x(u, v, 1)``; neighbouring faces must agree on their common
    edge (checked at construction, BoundaryError otherwise).

    mapping:     optional map (u, v, w) -> (..., 3) of the unit cube whose
                 faces these are (:func:`mapped3`);
    description: what the block is.
    """

    name: str
    left: Callable
    right: Callable
    front: Callable
    back: Callable
    bottom: Callable
    top: Callable
    mapping: Callable | None = None
    description: str = ""

    def __post_init__(self):
        for f in FACES3:
            if not callable(getattr(self, f)):
                raise GridError(f"block {self.name!r}: face {f!r} is not callable")
        if self.mapping is not None and not callable(self.mapping):
            raise GridError(f"block {self.name!r}: mapping must be None or a callable "
                            f"(u, v, w) -> points, got {type(self.mapping).__name__}")
        nodes = face_nodes(self, (9, 9, 9), check=False)
        scale = float(np.ptp(np.concatenate([n.reshape(-1, 3) for n in nodes.values()]),
                             axis=0).max())
        if not scale > 0:
            raise BoundaryError(f"block {self.name!r} is degenerate (all faces at one point)")
        # every edge is shared by two faces: compare their nodes
        for a in FACES3:
            for b in FACES3:
                ax_a, end_a = _FACE_AXIS[a]
                ax_b, end_b = _FACE_AXIS[b]
                if ax_a >= ax_b:
                    continue
                ea = np.take(nodes[a], end_b, axis=ax_b - 1)     # a's edge at b's end
                eb = np.take(nodes[b], end_a, axis=ax_a)         # b's edge at a's end
                gap = float(np.linalg.norm(ea - eb, axis=-1).max())
                if gap > _EDGE_TOL * scale:
                    raise BoundaryError(f"block {self.name!r}: faces {a!r} and {b!r} do not "
                                        f"meet on their common edge ({gap:.3g} apart)")

    @property
    def faces(self) -> tuple:
        """(left, right, front, back, bottom, top)."""
        return tuple(getattr(self, f) for f in FACES3)

    @property
    def corners(self) -> np.ndarray:
        """(8, 3): the corners in VTK order (x(0,0,0), x(1,0,0), x(1,1,0),
        x(0,1,0), then the same at w = 1)."""
        uv = np.array([0.0, 1.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0, 1.0])
        return np.concatenate([np.asarray(self.bottom(*uv), dtype=np.float64),
                               np.asarray(self.top(*uv), dtype=np.float64)])

    def tfi(self, shape=(17, 17, 17), spacing=None) -> HexMesh:
        """:func:`tfi3` of this block."""
        return tfi3(self, shape, spacing)

    def fold_count(self, shape=(17, 17, 17), spacing=None) -> int:
        """Number of the 24 tetrahedra of (7.5) per cell with J <= 0 in the TFI
        grid at ``shape`` (measured, not stored)."""
        from ..cells import count_folded
        return count_folded(tfi3(self, shape, spacing))

    def folds(self, shape=(17, 17, 17), spacing=None) -> bool:
        """Whether the TFI grid at ``shape`` folds (measured)."""
        return self.fold_count(shape, spacing) > 0

    def __repr__(self):
        return f"Block({self.name!r})"


def face_nodes(block, shape, spacing=None, check=True) -> dict:
    """The nodes of the six faces of a :class:`Block` (or six face callables in
    the order of :data:`FACES3`) on the (i*, j*, k*) grid: a dict face name ->
    (j*, k*, 3), (i*, k*, 3) or (i*, j*, 3) array, the face's parameters at the
    node parameters ``spacing`` (see :func:`tfi3`)."""
    shape = _check_shape(shape, 3) if flag_arg("check", check) else tuple(shape)
    u, v, w = _params(shape, spacing)
    fns = block.faces if isinstance(block, Block) else block
    if not isinstance(block, Block) and not (
            isinstance(fns, (list, tuple)) and len(fns) == 6 and all(map(callable, fns))):
        raise ShapeError(f"face_nodes needs a Block or six face callables (left, right, "
                         f"front, back, bottom, top), got {block!r:.80}")
    par = {"left": (v, w), "right": (v, w), "front": (u, w), "back": (u, w),
           "bottom": (u, v), "top": (u, v)}
    return {name: _eval_face(fn, *par[name], name) for name, fn in zip(FACES3, fns)}


def _assemble(faces: dict, shape) -> np.ndarray:
    """An (i*, j*, k*, 3) array holding the face nodes (interior zero); on an edge
    the face assigned last (bottom/top, then front/back) wins."""
    x = np.zeros(tuple(shape) + (3,))
    for name in FACES3:
        axis, end = _FACE_AXIS[name]
        idx = [slice(None)] * 3
        idx[axis] = end
        x[tuple(idx)] = faces[name]
    return x


_named_block = None       # name -> Block; set by the catalogue (downward registration)


def _as_faces(obj, shape, spacing):
    """(boundary-node array, (u, v, w)) from any accepted form of :func:`tfi3`."""
    if isinstance(obj, str):
        obj = _named_block(obj)
    if isinstance(obj, Block):
        shape = _check_shape(shape, 3)
        return _assemble(face_nodes(obj, shape, spacing), shape), _params(shape, spacing)
    if isinstance(obj, np.ndarray) or hasattr(obj, "shape"):
        x = real_array("tfi3 boundary-node array", obj)
        if x.ndim != 4 or x.shape[3] != 3:
            raise ShapeError(f"a boundary-node array must have shape (i*, j*, k*, 3), "
                             f"got {x.shape}")
        shape = _check_shape(x.shape[:3], 3)
        return x, _params(shape, spacing)
    try:
        items = tuple(obj)
    except TypeError as exc:
        raise ShapeError("tfi3 needs a Block, a block name, six faces (left, right, "
                         "front, back, bottom, top) or an (i*, j*, k*, 3) array") from exc
    if len(items) != 6:
        raise ShapeError(f"tfi3 needs six faces (left, right, front, back, bottom, top), "
                         f"got {len(items)}")
    if all(callable(f) for f in items):
        shape = _check_shape(shape, 3)
        nodes = face_nodes(items, shape, spacing)
        return _assemble(nodes, shape), _params(shape, spacing)
    arrs = [real_array(f"tfi3 face {name!r}", a) for name, a in zip(FACES3, items)]
    if any(a.ndim != 3 or a.shape[2] != 3 for a in arrs):
        raise ShapeError("face arrays must have shape (n1, n2, 3), got "
                         + ", ".join(str(a.shape) for a in arrs))
    istar, jstar, kstar = arrs[2].shape[0], arrs[0].shape[0], arrs[0].shape[1]
    want = {"left": (jstar, kstar), "right": (jstar, kstar), "front": (istar, kstar),
            "back": (istar, kstar), "bottom": (istar, jstar), "top": (istar, jstar)}
    for name, a in zip(FACES3, arrs):
        if a.shape[:2] != want[name]:
            raise ShapeError(f"face {name!r} must have shape {want[name] + (3,)} on the "
                             f"({istar}, {jstar}, {kstar}) grid, got {a.shape}")
    shape = _check_shape((istar, jstar, kstar), 3)
    return _assemble(dict(zip(FACES3, arrs)), shape), _params(shape, spacing)


def tfi3(faces, shape=(17, 17, 17), spacing=None) -> HexMesh:
    """Transfinite interpolation (:func:`transfinite3`) of a block's faces.

    faces: a :class:`Block`, a 3D block name of :func:`gridjax.domains.names`,
    six face callables (left, right, front, back, bottom, top; see the module
    docstring), six face node arrays ((j*, k*, 3) for left/right, (i*, k*, 3)
    for front/back, (i*, j*, 3) for bottom/top; ``shape`` is then theirs), or
    one (i*, j*, k*, 3) array whose boundary nodes are used (interior ignored).
    shape: (i*, j*, k*) for callables and blocks.
    spacing: None (nodes equally spaced in the face parameters) or a triple
    (s_i, s_j, s_k) of increasing parameter arrays from 0 to 1 (None entries
    equally spaced); the faces are evaluated there and the same arrays are the
    blending coordinates.

    Returns ``HexMesh.structured(grid)`` with the boundary nodes fixed.
    """
    x, (u, v, w) = _as_faces(faces, shape, spacing)
    return HexMesh.structured(transfinite3(x, u, v, w))


def mapped3(block, shape=(17, 17, 17)) -> HexMesh:
    """The grid x(u_i, v_j, w_k) of a block's analytic ``mapping`` on equally
    spaced parameters."""
    if isinstance(block, str):
        block = _named_block(block)
    if not isinstance(block, Block):
        raise ShapeError(f"mapped3 needs a 3D block (gridjax.domains.Block or a name of "
                         f"gj.domains.names(dim=3)), got {type(block).__name__}")
    if block.mapping is None:
        raise GridError(f"block {block.name!r} has no analytic mapping")
    shape = _check_shape(shape, 3)
    U, V, W = np.meshgrid(*(np.linspace(0.0, 1.0, n) for n in shape), indexing="ij")
    return HexMesh.structured(np.asarray(block.mapping(U, V, W), dtype=np.float64))
