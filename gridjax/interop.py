"""Hand a gridjax mesh to a finite element library.

:func:`to_skfem` gives a scikit-fem mesh (``MeshQuad1``, ``MeshTri1``,
``MeshTet1``, ``MeshHex1``) with the file's physical groups as named
boundaries (``mesh.boundaries``) and subdomains, by scikit-fem's own meshio
importer (:func:`skfem.io.meshio.from_meshio`, which knows its vertex orders)
fed by :func:`gridjax.io.to_meshio`.  Firedrake and FEniCS read the Gmsh or
XDMF files of :func:`gridjax.io.write` (``groups=`` keeps the physical groups).
"""
from __future__ import annotations

from .errors import GridError
from .mesh import Mesh

__all__ = ["to_skfem"]


def to_skfem(mesh: Mesh, groups=None):
    """A scikit-fem mesh of ``mesh`` (a quad, triangle, tetrahedral or hexahedral
    mesh); ``groups`` (from ``gridjax.io.read(..., return_groups=True)``): named
    boundaries from the boundary elements of each named group of dimension d - 1,
    subdomains from named groups of cells.  Needs ``pip install scikit-fem``."""
    try:
        from skfem.io.meshio import from_meshio
    except ImportError as exc:                       # pragma: no cover - optional
        raise ImportError("to_skfem needs scikit-fem: pip install scikit-fem") from exc
    from .io import to_meshio

    if not isinstance(mesh, Mesh) or mesh.cell_type not in ("quad", "triangle", "tetra",
                                                            "hexahedron"):
        raise GridError(f"to_skfem takes a QuadMesh, TriMesh, TetMesh or HexMesh, got "
                        f"{getattr(mesh, 'cell_type', type(mesh).__name__)!r}")
    m = to_meshio(mesh, groups=groups)
    if mesh.points.shape[1] == 2:
        m.points = m.points[:, :2]
    return from_meshio(m)
