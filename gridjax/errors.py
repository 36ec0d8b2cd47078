"""Exceptions raised for bad input.

Every error gridjax raises for bad input is a :class:`GridError`; the subclasses
say which kind of input was wrong and the message names the offending cell or
node, so a user can find it in their own data.
"""


class GridError(ValueError):
    """Base class of every gridjax input error."""


class ShapeError(GridError):
    """An array has the wrong shape or dtype (points, cells, masks, targets)."""


class NonFiniteError(GridError):
    """Coordinates contain NaN or infinity."""


class CellIndexError(GridError):
    """A cell references a node that does not exist, or repeats a node."""


class EmptyMeshError(GridError):
    """A mesh has no nodes or no cells."""


class BoundaryError(GridError):
    """A boundary contour is not closed, too short, or degenerate."""


class FoldedMeshError(GridError):
    """A barrier solver was given a folded start (use ``gridjax.untangle``)."""


class OrientationError(GridError):
    """Cells have mixed orientation that cannot be repaired by reordering."""


class MeshFileError(GridError):
    """A mesh file could not be parsed (corrupt, truncated or the wrong format)."""


class UnsupportedMeshError(GridError):
    """A mesh file holds something gridjax does not support (yet): mixed cell
    types, higher-order or polyhedral cells, or a 2D cell type in 3D space."""
