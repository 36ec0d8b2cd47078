"""The hexahedron's reference tables: vertex order, faces, and its tetrahedra.

Pure NumPy tables in the VTK hexahedron order, read by the mesh (orientation,
topology) and by the simplex decomposition (:mod:`gridjax.cells`).  Vertex v
of the reference cube sits at ``CUBE[v]``:

    0 (0,0,0)  1 (1,0,0)  2 (1,1,0)  3 (0,1,0)      bottom, counter-clockwise
    4 (0,0,1)  5 (1,0,1)  6 (1,1,1)  7 (0,1,1)      top, 4 above 0

Section 7.2.1 (Fig. 7.1, 7.2): a tetrahedron of the decomposition is a path
r_1 -> r_2 -> r_3 -> r_4 along three mutually orthogonal cube edges, so its
edges e_1 = r_2 - r_1, e_2 = r_3 - r_2, e_3 = r_4 - r_3 are the images of the
unit vectors of the basis tetrahedron.  Each cube edge is the middle edge e_2
of two such paths, one right-handed ((e_1 x e_2) . e_3 > 0 on the unit cube)
and one left-handed: 24 tetrahedra of volume 1/6, total volume 4 (every one of
the four main diagonals is the diagonal r_1 r_4 of six of them, a Kuhn
decomposition of the cube).  The discrete positivity of a hexahedral cell,
(7.5), is that all 24 have positive volume with the book's sign (J_right =
(e_1 x e_2) . e_3, J_left = -(e_1 x e_2) . e_3).  We store each tetrahedron
with its vertices ordered so that the plain det[x_1 - x_0, x_2 - x_0, x_3 -
x_0] is that signed volume (a left-handed path has its last two vertices
swapped), and with its reference edge matrix C in cube coordinates, so the
local Jacobian A C^{-1} is the gradient of the affine map from the unit cube:
the identity on the unit cube for all 24.

The 8 corner tetrahedra (8.5, 9.7) are vertex k and its three edge
neighbours, ordered the same way; their positivity is weaker (the Fig. 7.3
cell has all eight positive and is degenerate).
"""
from __future__ import annotations

from itertools import permutations

import numpy as np

#: reference-cube coordinates of the 8 vertices (VTK order)
CUBE = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0],
                 [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], dtype=np.int64)

#: the 6 faces, each counter-clockwise seen from outside (outward normal by the
#: right-hand rule): bottom, top, front (y=0), right (x=1), back (y=1), left (x=0)
FACES = np.array([[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4],
                  [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]])

#: the 12 edges (pairs of vertices one cube edge apart)
EDGES = np.array([[a, b] for a in range(8) for b in range(a + 1, 8)
                  if np.abs(CUBE[a] - CUBE[b]).sum() == 1])

_INDEX = {tuple(c): v for v, c in enumerate(CUBE)}


def _vertex(bits) -> int:
    return _INDEX[tuple(int(b) for b in bits)]


def _oriented(verts):
    """The vertex list with its last two swapped if det C < 0, and C."""
    c = lambda vs: (CUBE[vs[1:]] - CUBE[vs[0]]).T.astype(float)  # noqa: E731
    if np.linalg.det(c(verts)) < 0:
        verts = [verts[0], verts[1], verts[3], verts[2]]
    return verts, c(verts)


def _path_tetrahedra():
    """The 24 tetrahedra of (7.5): paths of three orthogonal edges, each once,
    sorted by their middle edge (two per edge: right-handed first)."""
    seen, rows = set(), []
    for start in range(8):
        for axes in permutations(range(3)):
            path, bits = [start], CUBE[start].copy()
            for a in axes:
                bits[a] ^= 1
                path.append(_vertex(bits))
            key = frozenset(path)
            if key in seen:                # the same path walked backwards
                continue
            seen.add(key)
            e = np.diff(CUBE[path], axis=0).T.astype(float)      # [e1 e2 e3]
            right = np.linalg.det(e) > 0
            middle = tuple(sorted(path[1:3]))
            rows.append((middle, not right, path))
    rows.sort(key=lambda r: (r[0], r[1]))
    verts, refs, hand = [], [], []
    for _, left, path in rows:
        v, c = _oriented(path)
        verts.append(v)
        refs.append(c)
        hand.append(-1 if left else 1)
    return np.array(verts), np.array(refs), np.array(hand)


#: (24, 4) local vertex ids of the tetrahedra of (7.5), positively ordered;
#: (24, 3, 3) their reference edge matrices in cube coordinates; (24,) +1 for
#: the right-handed path, -1 for the left-handed one
TETRAHEDRA, TETRAHEDRA_REFERENCE, TETRAHEDRA_HANDEDNESS = _path_tetrahedra()
#: (24, 4) the same tetrahedra as the book's paths r_1 r_2 r_3 r_4 along three
#: orthogonal cube edges (a left-handed one's last two vertices swapped back)
PATHS = np.where((TETRAHEDRA_HANDEDNESS < 0)[:, None], TETRAHEDRA[:, [0, 1, 3, 2]],
                 TETRAHEDRA)


def _corner_tetrahedra():
    verts, refs = [], []
    for k in range(8):
        nb = []
        for a in range(3):
            bits = CUBE[k].copy()
            bits[a] ^= 1
            nb.append(_vertex(bits))
        v, c = _oriented([k] + nb)
        verts.append(v)
        refs.append(c)
    return np.array(verts), np.array(refs)


#: (8, 4) corner tetrahedra (vertex k first, then its neighbours) and (8, 3, 3)
#: their reference edge matrices
CORNERS, CORNERS_REFERENCE = _corner_tetrahedra()


def signed_volumes(pts, cells, table=TETRAHEDRA):
    """(m, T) six times the signed volumes of the tetrahedra ``table`` of each
    hexahedron, in coordinates relative to the cell's first vertex (NumPy)."""
    v = np.asarray(pts)[np.asarray(cells)]
    v = v - v[:, :1]
    t = v[:, table]                                   # (m, T, 4, 3)
    e = t[:, :, 1:] - t[:, :, :1]                     # (m, T, 3, 3) rows = edges
    return np.linalg.det(e)

