"""Gmsh physical groups carried through gridjax: read -> optimise -> write keeps
the boundary lines / faces / points of a file and every physical group with its
name, so the result is a file a solver can put boundary conditions on.

A :class:`PhysicalGroups` holds what a gridjax mesh itself has no room for: the
lower-dimensional element blocks of the file (boundary lines and points of a 2D
mesh; triangles, quads, lines and points of a 3D one) in the mesh's node
numbering, the physical tag of every element, and the names (Gmsh
``$PhysicalNames``, meshio ``field_data``).  Optimising a grid moves nodes but
never renumbers them, so the groups of the input fit the output.

Writing (:func:`blocks_for_writing`): one meshio cell block per (cell type,
physical tag), each its own geometrical entity, which is what meshio's Gmsh 4.1
writer needs to give every entity its physical tag (it takes the entities from
the nodes' ``gmsh:dim_tags``; each node is put in the lowest-dimensional entity
that holds it).  Gmsh 4.1 lists nodes entity by entity, and meshio reads the
node data back in tag order, so gridjax writes the nodes in entity order with
each node's index as the point data ``gridjax:node``, from which
:func:`gridjax.io.read` restores the mesh's order; Gmsh 2.2 and VTU keep it as
it is.  VTU keeps the tags (cell data ``gmsh:physical``) but has no place for
names.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from .errors import ShapeError, UnknownNameError

__all__ = ["PhysicalGroups"]

#: meshio cell types by topological dimension, for the lower-dimensional blocks
_LOWER = {"vertex": 0, "line": 1, "triangle": 2, "quad": 2}


@dataclasses.dataclass(frozen=True, eq=False)
class PhysicalGroups:
    """``cell_tags`` (m,) int: the physical tag of every mesh cell (0: none);
    ``blocks``: tuple of (meshio cell type, cells (k, v) int64 node ids of the
    mesh, tags (k,) int64); ``names``: {name: (tag, dim)}."""
    cell_tags: np.ndarray
    blocks: tuple = ()
    names: dict = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        t = np.asarray(self.cell_tags)
        if t.ndim != 1 or t.dtype.kind not in "iu":
            raise ShapeError(f"PhysicalGroups cell_tags must be a 1-D integer array (one "
                             f"tag per cell), got {self.cell_tags!r:.60}")
        if not isinstance(self.names, dict) or not all(
                isinstance(k, str) and np.shape(v) == (2,) for k, v in self.names.items()):
            raise ShapeError(f"PhysicalGroups names must be a dict name -> (tag, dim), got "
                             f"{self.names!r:.60}")
        if not isinstance(self.blocks, (tuple, list)) or not all(
                isinstance(b, (tuple, list)) and len(b) == 3 and isinstance(b[0], str)
                for b in self.blocks):
            raise ShapeError(f"PhysicalGroups blocks must be a tuple of (cell type, cells, "
                             f"tags), got {self.blocks!r:.60}")

    def group(self, name):
        """(cell type, cells) of the elements of the named group (lower-dimensional
        elements, or the mesh cells for a group of the mesh's dimension: type
        ``"cells"``, cells = their indices)."""
        if not isinstance(name, str) or name not in self.names:
            raise UnknownNameError(f"no physical group named {name!r} (named: "
                                   f"{', '.join(map(repr, self.names)) or 'none'})")
        tag, dim = self.names[name]
        found = [(t, c[g == tag]) for t, c, g in self.blocks
                 if _LOWER.get(t) == dim and (g == tag).any()]
        if not found:
            return "cells", np.flatnonzero(self.cell_tags == tag)
        kind = found[0][0]                     # one element type per group
        return kind, np.concatenate([c for t, c in found if t == kind])

    def nodes(self, name) -> np.ndarray:
        """Sorted node ids of the named group."""
        kind, c = self.group(name)
        return np.unique(c) if kind != "cells" else np.array([], np.int64)

    @property
    def empty(self) -> bool:
        """No boundary element, no name and no cell tag: nothing a file would keep."""
        return not self.blocks and not self.names and not self.cell_tags.any()

    def renumbered(self, new):
        """The groups with node ids mapped by ``new`` (old id -> new id)."""
        new = np.asarray(new)
        return PhysicalGroups(self.cell_tags,
                              tuple((t, new[c], g) for t, c, g in self.blocks), self.names)


def from_meshio_blocks(m, top_blocks, top):
    """The groups of a meshio mesh: tags of the cells in ``top_blocks`` (the block
    ids the mesh was built from, in order) and every block of lower dimension."""
    phys = m.cell_data.get("gmsh:physical")

    def tags(k, n):
        if phys is None or k >= len(phys):
            return np.zeros(n, np.int64)
        return np.asarray(phys[k], np.int64).reshape(-1)

    cell_tags = np.concatenate([tags(k, len(m.cells[k].data)) for k in top_blocks]) \
        if top_blocks else np.zeros(0, np.int64)
    blocks = []
    for k, c in enumerate(m.cells):
        d = _LOWER.get(c.type)
        if d is None or d >= top or k in top_blocks or len(c.data) == 0:
            continue
        blocks.append((c.type, np.asarray(c.data, np.int64), tags(k, len(c.data))))
    names = {str(k): (int(v[0]), int(v[1])) for k, v in (m.field_data or {}).items()
             if np.asarray(v).size >= 2}
    return PhysicalGroups(cell_tags, tuple(blocks), names)


def check_groups(groups, mesh):
    if not isinstance(groups, PhysicalGroups):
        raise ShapeError(f"groups must be a gridjax.io.PhysicalGroups (from "
                         f"read(..., return_groups=True)), got {type(groups).__name__}")
    if groups.cell_tags.shape != (mesh.n_cells,):
        raise ShapeError(f"groups have {groups.cell_tags.size} cell tags, the mesh has "
                         f"{mesh.n_cells} cells")
    for t, c, _ in groups.blocks:
        if c.size and (c.min() < 0 or c.max() >= mesh.n_nodes):
            k = int(np.flatnonzero((c < 0) | (c >= mesh.n_nodes))[0])
            raise ShapeError(f"a {t} element of the groups references node "
                             f"{int(c.reshape(-1)[k])}, the mesh has {mesh.n_nodes}")


def blocks_for_writing(groups, mesh_blocks, n_nodes, top):
    """meshio (cells, physical, geometrical, dim_tags, cell_sets) for ``mesh_blocks``
    (the mesh's own [(type, cells)], tagged from ``groups.cell_tags``) followed by one
    block per (type, tag) of the lower-dimensional elements."""
    cuts = np.cumsum([len(c) for _, c in mesh_blocks])[:-1]
    cells = list(mesh_blocks)
    phys = list(np.split(groups.cell_tags, cuts))
    geo = [np.full(len(c), 1, np.int64) for _, c in mesh_blocks]
    dim_tags = np.tile([top, 1], (n_nodes, 1))
    next_geo = {}
    # highest dimension first, so that a node ends in its lowest-dimensional entity
    order = sorted(groups.blocks, key=lambda b: -_LOWER[b[0]])
    for t, c, g in order:
        d = _LOWER[t]
        for tag in np.unique(g):
            sel = c[g == tag]
            ent = next_geo.get(d, 1)
            next_geo[d] = ent + 1
            cells.append((t, sel))
            phys.append(np.full(len(sel), tag, np.int64))
            geo.append(np.full(len(sel), ent, np.int64))
            dim_tags[np.unique(sel)] = (d, ent)
    cell_sets = {}
    for name, (tag, _) in groups.names.items():
        cell_sets[name] = [np.flatnonzero(p == tag) for p in phys]
    return cells, phys, geo, dim_tags, cell_sets
