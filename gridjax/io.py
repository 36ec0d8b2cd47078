"""Reading and writing meshes through meshio (VTU, legacy VTK, Gmsh, XDMF, OBJ).

meshio is an optional dependency (``pip install gridjax[io]``); it is imported
only when :func:`write` or :func:`read` is called.  XDMF also needs h5py (the
heavy data go to an HDF5 side file), part of the same extra.

Formats and what comes back from ``read(write(mesh, point_data, cell_data))``
(tested in ``tests/test_io_formats.py``):

=================  ==========================  ======================================
format             how to choose it            round trip
=================  ==========================  ======================================
VTU                ``.vtu``; ``binary=False``  points, cells, every field and its dtype
                   for ASCII                   bit for bit (ASCII: gridjax rewrites
                                               meshio's 12-digit floats with ``repr``)
legacy VTK 5.1     ``.vtk``                    bit for bit, binary and ASCII; dtypes
legacy VTK 4.2     ``file_format="vtk42"``     kept (byte order made native)
Gmsh 4.1           ``.msh`` (ASCII by          bit for bit (17 significant digits in
                   default, ``binary=True``)   ASCII); every field comes back float64
Gmsh 2.2           ``file_format="gmsh22"``    as Gmsh 4.1
XDMF + HDF5        ``.xdmf`` (and ``.h5``)     bit for bit, dtypes kept; 2D points
                                               are written as XY (as FEniCS does)
OBJ                ``.obj``                    points and triangle/quad cells, bit for
                                               bit; no data, no ``fixed`` mask
=================  ==========================  ======================================

What a file holds besides points and cells:

* ``fixed`` (point data, int8): the mask of nodes that may not move; restored
  by :func:`read` unless a mask is passed explicitly.
* ``i``, ``j`` (point data, int32, 1-based): for a structured mesh, the book's
  indices of every node (numbering (3.4), n(i, j) = i + (j - 1) i*), from which
  :func:`read` restores ``mesh.shape``.  Point data is used rather than meshio's
  ``field_data`` because VTU drops field data and Gmsh reads it as physical
  group names.  A structured :class:`~gridjax.HexMesh` adds ``k`` (numbering
  n(i, j, k) = i + (j - 1) i* + (k - 1) i* j*, :func:`gridjax.mesh.node_number3`);
  ``k`` is a reserved name for hexahedral meshes only.
* with ``write(..., quality=True)``: the cell data of :func:`standard_cell_data`,
  ``J_min`` (float64) and ``folded`` (int8).

Rules for data:

* boolean arrays are stored as int8 (they come back as int8, not bool);
* legacy VTK and Gmsh store vectors with 3 components: a 2-component field of a
  2D mesh is written with a zero third component, and :func:`read` drops the
  third component of a 3-component field of a 2D mesh from those formats when
  it is zero everywhere (a 3-component field of a 2D mesh with a zero third
  column therefore comes back with 2 columns; :func:`write` warns);
* Gmsh stores all data as float64, and only 1, 3 or 9 components (other widths
  raise :class:`MeshFileError`).

2D meshes are written with z = 0 (except XDMF, which stores XY) and read back as
(n, 2) points when every z is 0.

3D meshes: a :class:`~gridjax.TetMesh` is written as one meshio ``tetra``
block, a :class:`~gridjax.HexMesh` as one ``hexahedron`` block (VTK vertex
order, which Gmsh and XDMF share), both with the same point and cell data,
``fixed`` mask and (hexahedra) structured ``i``, ``j``, ``k`` as a 2D mesh, in
VTU, legacy VTK, Gmsh and XDMF (``tests/test_io3d.py``: bit for bit).  OBJ
holds no volume cells (:class:`UnsupportedMeshError`).  :func:`read` of a file
whose cells of the highest dimension are hexahedra gives a HexMesh (the
boundary quads a mesher adds are ignored); a file numbered inside out in every
cell is reordered to VTK orientation with a warning (the HexMesh check).

Grids on surfaces (:class:`~gridjax.surfaces.SurfaceMesh`): the points written
are the nodes in space, ``mesh.xyz`` (n, 3), and the parameters of the nodes
are added as the float64 point data ``u`` and ``v`` (``u``, ``v`` and ``xyz``
are reserved names for a SurfaceMesh; in OBJ, which has no point data, they are the texture
coordinates ``vt``).  ``write(..., quality=True)`` adds, besides ``J_min`` and
``folded`` (in the (u, v) plane, where the solvers test folds), the measures
of :mod:`gridjax.quality` taken on the surface (``min_angle``, ``shape``, ...)
and the cell ``area`` in space.  The surface r itself is code and is not
stored.  :func:`read` of such a file (3D points with some z != 0 and ``u``,
``v`` point data) gives the mesh of the parameter plane: a
:class:`~gridjax.QuadMesh` / :class:`~gridjax.TriMesh` with the (u, v) of the
nodes as its points (``fixed`` and the structured ``shape`` restored as for a
planar mesh), the points in space coming back as the point data ``xyz`` (n, 3)
(``return_data=True``) and ``u``, ``v`` removed from the data.  Pass
``surface=`` (the same :class:`~gridjax.surfaces.Surface`) to get a
SurfaceMesh back; :func:`read` then warns when the stored points are not r at
the stored parameters.  A file whose points all have z = 0 reads as a planar
mesh of its x, y (``u``, ``v`` are then ordinary point data) unless
``surface=`` is given.

Writes are atomic: the file is written into a temporary directory next to the
target and moved onto it with :func:`os.replace`, so an interrupted or failing
write leaves the old file (or no file) in place, never a partial one, and no
temporary files behind.  XDMF has two files: the ``.h5`` side file is moved
first, then the ``.xdmf`` file; each is replaced atomically, but a process
killed exactly between the two renames leaves the new ``.h5`` next to the old
``.xdmf``.  A symbolic link at the target is followed (the file it points to is
replaced), except for XDMF, whose ``.h5`` is named after the path given.

Truncated files raise :class:`MeshFileError` (VTU and XDMF are XML; legacy VTK
section counts and Gmsh ``$End...`` markers are checked), with two known limits:
a legacy VTK or Gmsh file cut exactly between two sections reads as a valid file
without the later sections (e.g. without its point data, so the ``fixed`` mask
falls back to the boundary), and an OBJ file, which has no counts, cut between two
lines reads as a smaller mesh.
"""
from __future__ import annotations

import contextlib
import errno
import gc
import io as _io
import os
import re
import warnings

import numpy as np

from .atomic import atomic_write
from .errors import (EmptyMeshError, GridError, MeshFileError, MeshFileNotFoundError,  # noqa: F401
                     MeshWriteError, NonFiniteError, ShapeError, UnsupportedMeshError,
                     flag_arg)
from .io_groups import PhysicalGroups  # noqa: F401
from .mesh import HexMesh, Mesh, MixedMesh, QuadMesh, TetMesh, TriMesh, boundary_edges

__all__ = ["write", "read", "to_meshio", "from_meshio", "standard_cell_data", "PhysicalGroups",
           "MeshFileError", "MeshFileNotFoundError", "MeshWriteError", "UnsupportedMeshError",
           "FORMATS"]


_RESERVED = ("fixed", "i", "j")
#: also reserved for a HexMesh: the third structured index
_RESERVED_3D = ("k",)
#: the point data of the structured indices, in the order of ``mesh.shape``
_STRUCTURED = ("i", "j", "k")
#: point data names also reserved for a SurfaceMesh: the parameters of the nodes
_SURFACE_RESERVED = ("u", "v", "xyz")
_MESH_TYPES = {"quad": QuadMesh, "triangle": TriMesh, "tetra": TetMesh,
               "hexahedron": HexMesh, "mixed": MixedMesh}
#: the cell types of 3D meshes (volume cells: 3D points, no surface parameters)
_VOLUME = ("tetra", "hexahedron")
_DIM = {"vertex": 0, "line": 1, "line3": 1, "triangle": 2, "triangle6": 2,
        "triangle7": 2, "quad": 2, "quad8": 2, "quad9": 2, "polygon": 2,
        "tetra": 3, "tetra10": 3, "hexahedron": 3, "hexahedron20": 3,
        "hexahedron27": 3, "wedge": 3, "pyramid": 3}
#: meshio bookkeeping fields, not returned as user data
_META_PREFIXES = ("gmsh:", "obj:", "gridjax:")
#: point data of a Gmsh 4.1 file with physical groups: each node's index in the
#: mesh (that format lists nodes entity by entity; :func:`read` restores the order)
_NODE_ORDER = "gridjax:node"

#: file extension -> gridjax format (writer name)
_EXT = {".vtu": "vtu", ".vtk": "vtk", ".msh": "gmsh", ".xdmf": "xdmf", ".xmf": "xdmf",
        ".obj": "obj"}
#: accepted ``file_format`` spellings -> meshio writer name
_WRITER = {"vtu": "vtu", "vtk": "vtk", "vtk51": "vtk", "vtk42": "vtk42",
           "gmsh": "gmsh", "gmsh4": "gmsh", "gmsh41": "gmsh", "msh": "gmsh",
           "gmsh22": "gmsh22", "gmsh2": "gmsh22", "xdmf": "xdmf", "obj": "obj"}
#: meshio writer name -> meshio reader name
_READER = {"vtk42": "vtk", "gmsh22": "gmsh"}

#: the formats gridjax round-trips, with the ``file_format`` names they accept
FORMATS = {
    "vtu": ("vtu",),
    "vtk": ("vtk", "vtk51", "vtk42"),
    "gmsh": ("gmsh", "gmsh41", "gmsh4", "msh", "gmsh22", "gmsh2"),
    "xdmf": ("xdmf",),
    "obj": ("obj",),
}


def _meshio():
    try:
        import meshio
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("gridjax.io needs meshio: pip install gridjax[io]") from exc
    return meshio


def _require_h5py(path):
    try:
        import h5py  # noqa: F401
    except ImportError as exc:
        raise ImportError(f"{path}: XDMF files keep their data in HDF5 and need h5py "
                          "(an optional dependency): pip install gridjax[io] "
                          "(or pip install h5py)") from exc


def _family(fmt):
    """'vtu', 'vtk', 'gmsh', 'xdmf', 'obj' or None (another meshio format)."""
    if fmt is None:
        return None
    if fmt.startswith("gmsh"):
        return "gmsh"
    if fmt.startswith("vtk"):
        return "vtk"
    return fmt if fmt in ("vtu", "xdmf", "obj") else None


def _unknown_extension(path, ext):
    what = f"extension {ext!r}" if ext else "no extension"
    return MeshFileError(
        f"{path}: unknown mesh file format ({what}); gridjax writes and reads .vtu, "
        ".vtk, .msh (Gmsh), .xdmf and .obj (and reads what else meshio knows); "
        "pass file_format= to choose one")


def _fspath(path, what) -> str:
    """``path`` as a str (a str, bytes or os.PathLike); anything else is a
    MeshFileError naming the type."""
    try:
        p = os.fspath(path)
    except TypeError:
        raise MeshFileError(f"{what} needs a file path (str or pathlib.Path), "
                            f"got {type(path).__name__} {path!r}") from None
    return os.fsdecode(p)


def _format(path, file_format, *, reading=False):
    """The meshio writer (or, ``reading``, reader) name for ``path``."""
    if file_format is not None:
        name = str(file_format).lower()
        fmt = _WRITER.get(name, name)
    else:
        ext = os.path.splitext(os.fspath(path))[1].lower()
        fmt = _EXT.get(ext)
        if fmt is None:
            helpers = getattr(_meshio(), "_helpers", None)
            known = getattr(helpers, "extension_to_filetypes", {})
            if ext not in known:
                raise _unknown_extension(os.fspath(path), ext)
            fmt = known[ext][0]        # another meshio format: meshio's choice
    if reading:
        fmt = _READER.get(fmt, fmt)
        if fmt.startswith("gmsh"):
            fmt = "gmsh"
    return fmt


def _gmsh_ascii(a):
    """meshio's ASCII Gmsh writer formats values with ``repr``, which for NumPy 2
    scalars gives 'np.float64(...)'; Python floats repr exactly and briefly."""
    a = np.asarray(a, dtype=np.float64)
    return np.array(a.tolist(), dtype=object)


def _check_data(data, n, what, reserved=_RESERVED):
    if data is not None and not hasattr(data, "items"):
        raise ShapeError(f"{what} must be a dict name -> ({n},) or ({n}, k) array, got "
                         f"{type(data).__name__}")
    out = {}
    for name, arr in (data or {}).items():
        if name in reserved:
            raise ShapeError(f"{what} name {name!r} is reserved by gridjax.io "
                             f"(reserved: {', '.join(reserved)})")
        a = np.asarray(arr)
        if a.ndim == 0 or a.shape[0] != n:
            raise ShapeError(f"{what} {name!r} must have {n} rows, got shape {a.shape}")
        if a.ndim > 2:
            raise ShapeError(f"{what} {name!r} must have shape ({n},) or ({n}, k), got "
                             f"{a.shape}; reshape it to ({n}, -1)")
        if a.dtype == np.bool_:
            a = a.astype(np.int8)
        elif not (np.issubdtype(a.dtype, np.integer) or np.issubdtype(a.dtype, np.floating)):
            raise ShapeError(f"{what} {name!r} must be real numbers, got dtype {a.dtype}")
        elif a.dtype == np.float16:          # no file format has it; float32 holds it exactly
            a = a.astype(np.float32)
        elif a.dtype.kind == "f" and a.dtype.itemsize > 8:
            raise ShapeError(f"{what} {name!r} is {a.dtype}, which the file formats cannot "
                             "store; convert it to float64")
        out[str(name)] = a
    return out


def _is_surface(mesh) -> bool:
    from .surfaces.mesh import SurfaceMesh
    return isinstance(mesh, SurfaceMesh)


def _surface_cell_data(mesh) -> dict:
    """``write(..., quality=True)`` of a SurfaceMesh: the quality measures on the
    surface (:func:`gridjax.quality.measures`) and the cell ``area`` in space."""
    from . import quality
    out = quality.measures(mesh)
    out["area"] = np.asarray(quality.cell_areas(mesh), dtype=np.float64)
    return out


def _points_to_write(mesh):
    """The points of the file: the nodes in space (n, 3) for a SurfaceMesh (a
    curve lifted to R^2 padded to 3), else the mesh's points."""
    if _is_surface(mesh):
        xyz = np.asarray(mesh.xyz, dtype=np.float64)
        if xyz.shape[1] < 3:
            xyz = np.concatenate([xyz, np.zeros((xyz.shape[0], 3 - xyz.shape[1]))], axis=1)
        return xyz
    return np.array(mesh.points)


def standard_cell_data(mesh: Mesh) -> dict:
    """Per-cell quality fields: ``{"J_min": ..., "folded": ...}``.

    ``J_min`` (float64) is the smallest discrete Jacobian of the cell's simplex
    decomposition (the four corner J_k of a quad (3.9), the doubled area of a
    triangle, six times the volume of a tetrahedron, six times the volumes of
    the 24 tetrahedra of (7.5) of a hexahedron), i.e.
    ``gj.corner_jacobians(mesh).min(axis=1)``; ``folded`` (int8) is 1 where
    ``J_min <= 0`` (the cells of :func:`gridjax.folded_cells`).
    ``write(..., quality=True)`` adds these to the cell data.
    """
    from .cells import corner_jacobians
    jmin = np.asarray(corner_jacobians(mesh), dtype=np.float64).min(axis=1)
    return {"J_min": jmin, "folded": (jmin <= 0).astype(np.int8)}


def _pad3(a):
    """2-component fields -> 3 components (zero last), for legacy VTK and Gmsh."""
    if a.ndim == 2 and a.shape[1] == 2:
        return np.concatenate([a, np.zeros((a.shape[0], 1), a.dtype)], axis=1)
    return a


def _vtu_ascii_exact(path, points, pdata, cdata):
    """meshio writes ASCII VTU floats with 12 significant digits; rewrite every
    Float64 array with ``repr`` (shortest exact) values."""
    import xml.etree.ElementTree as ET
    tree = ET.parse(path)
    piece = tree.getroot().find("UnstructuredGrid/Piece")

    def fix(da, arr):
        if da is None or da.get("format") != "ascii" or da.get("type") != "Float64":
            return
        vals = np.asarray(arr, dtype=np.float64).ravel().tolist()
        da.text = "\n" + "\n".join(map(repr, vals)) + "\n"

    fix(piece.find("Points/DataArray"), points)
    for da in piece.findall("PointData/DataArray"):
        if da.get("Name") in pdata:
            fix(da, pdata[da.get("Name")])
    for da in piece.findall("CellData/DataArray"):
        if da.get("Name") in cdata:
            fix(da, cdata[da.get("Name")])
    tree.write(path, encoding="utf-8", xml_declaration=True)


def _write_error(e: OSError, message: str) -> MeshWriteError:
    """A MeshWriteError with ``e``'s errno (when it has one) and ``message``."""
    return MeshWriteError(message) if e.errno is None else MeshWriteError(e.errno, message)


def _atomic(path, fmt, write_into):
    """``write_into(tmp)`` then an atomic replacement of ``path``
    (:func:`gridjax.atomic.atomic_write`; XDMF's link is not followed, its ``.h5``
    side file is named relative to it); operating-system errors become
    :class:`MeshWriteError` naming ``path`` (not the temporary one)."""
    user_path = os.fspath(path)

    def write(tmp):
        write_into(tmp)
        if fmt == "xdmf":
            gc.collect()        # meshio never closes its h5py.File; make sure it is
        if not os.path.isfile(tmp):  # pragma: no cover - a writer that wrote elsewhere
            raise MeshFileError(f"{user_path}: the meshio writer produced no file")

    atomic_write(
        path, write, follow_links=fmt != "xdmf",
        missing_folder=lambda folder: MeshFileNotFoundError(
            errno.ENOENT, "no such directory to write the mesh into", folder),
        cannot_create=lambda e, folder: _write_error(
            e, f"{user_path}: cannot write the mesh: cannot create a temporary folder in "
               f"{folder} ({e.strerror or e})"),
        cannot_write=lambda e: _write_error(
            e, f"{user_path}: cannot write the mesh ({e.strerror or e})"))


def _user_data(mesh, point_data, cell_data, quality):
    """The user's point and cell data, checked, plus :func:`standard_cell_data`
    (and, for a SurfaceMesh, the measures of :func:`_surface_cell_data`)."""
    flag_arg("quality", quality)
    reserved = _RESERVED + (_RESERVED_3D if mesh.cell_type == "hexahedron" else ())
    pdata = _check_data(point_data, mesh.n_nodes, "point data", reserved)
    cdata = _check_data(cell_data, mesh.n_cells, "cell data")
    if _is_surface(mesh):
        for name in _SURFACE_RESERVED:
            if name in pdata:
                raise ShapeError(f"point data name {name!r} is reserved by gridjax.io for "
                                 "the parameters of a SurfaceMesh's nodes")
    if quality:
        std = standard_cell_data(mesh)
        if _is_surface(mesh):
            std.update(_surface_cell_data(mesh))
        for name, a in std.items():
            if name in cdata:
                raise ShapeError(f"cell data {name!r} is also written by quality=True; "
                                 "rename it or drop quality=True")
            cdata[name] = a
    return pdata, cdata


def _bookkeeping(mesh, pdata):
    """The reserved point data: ``fixed`` (int8), structured ``i``, ``j`` (and ``k``
    for a structured HexMesh) and, for a SurfaceMesh, the parameters ``u``, ``v``
    (float64)."""
    pdata["fixed"] = mesh.fixed.astype(np.int8)
    if _is_surface(mesh):
        uv = np.asarray(mesh.points, dtype=np.float64)
        pdata["u"], pdata["v"] = uv[:, 0].copy(), uv[:, 1].copy()
    if mesh.shape is not None:
        # node n(i, j) - 1 = (i-1) + (j-1) i* (+ (k-1) i* j*): i fastest, so the
        # reversed shape in C order
        idx = np.meshgrid(*(np.arange(1, s + 1) for s in mesh.shape[::-1]), indexing="ij")
        for name, a in zip(_STRUCTURED, idx[::-1]):
            pdata[name] = a.ravel().astype(np.int32)


def _meshio_mesh(meshio, mesh, pts, pdata, cdata, groups=None, gmsh41=False,
                 node_ids=None):
    # one meshio block per cell type, quads first (MixedMesh's own order)
    blocks = mesh.blocks() if mesh.cell_type == "mixed" else [(mesh.cell_type, mesh.cells)]
    cuts = np.cumsum([len(c) for _, c in blocks])[:-1]
    cell_data = {k: np.split(v, cuts) for k, v in cdata.items()}
    if groups is None:
        return meshio.Mesh(pts, blocks, point_data=pdata, cell_data=cell_data)
    from .io_groups import blocks_for_writing, check_groups
    check_groups(groups, mesh)
    top = 3 if mesh.cell_type in _VOLUME else 2
    cells, phys, geo, dim_tags, cell_sets = blocks_for_writing(groups, blocks,
                                                               mesh.n_nodes, top)
    extra = cells[len(blocks):]
    for k, v in list(cell_data.items()):
        if k.startswith("gmsh:"):
            continue
        # the boundary elements carry no user data: zeros of the field's shape
        cell_data[k] = v + [np.zeros((len(c),) + v[0].shape[1:], v[0].dtype)
                            for _, c in extra]
    cell_data["gmsh:physical"] = phys
    cell_data["gmsh:geometrical"] = geo
    if gmsh41:
        # meshio writes the nodes entity by entity but reads node data in tag
        # order: put the nodes in entity order first (file order = tag order) and
        # store each node's index, from which read() restores the mesh's order
        order = np.lexsort((np.arange(mesh.n_nodes), dim_tags[:, 1], dim_tags[:, 0]))
        pos = np.empty_like(order)
        pos[order] = np.arange(order.size)
        pts = np.asarray(pts)[order]
        pdata = {k: np.asarray(v)[order] for k, v in pdata.items()}
        pdata["gmsh:dim_tags"] = dim_tags[order]
        ids = order.astype(np.float64)
        pdata[_NODE_ORDER] = ids if node_ids is None else node_ids(ids)
        cells = [(t, pos[np.asarray(c)]) for t, c in cells]
        have = {tuple(r) for r in np.unique(dim_tags, axis=0)}
        for (t, c), g in zip(extra, geo[len(blocks):]):
            if (_DIM[t], int(g[0])) not in have:
                raise MeshFileError(
                    f"cannot write the physical groups in Gmsh 4.1: the {t} entity "
                    f"{int(g[0])} has no node of its own (all its nodes lie on "
                    "lower-dimensional groups); write Gmsh 2.2 (file_format='gmsh22')")
    return meshio.Mesh(pts, cells, point_data=pdata, cell_data=cell_data,
                       field_data={k: np.array(v) for k, v in groups.names.items()},
                       cell_sets=cell_sets)


def to_meshio(mesh: Mesh, point_data=None, cell_data=None, *, quality=False,
              groups=None):
    """The mesh as a ``meshio.Mesh`` in memory (points (n, d) as they are -- a
    SurfaceMesh: the nodes in space with point data ``u``, ``v`` --, one
    cell block per type, point data ``fixed`` / ``i`` / ``j`` as :func:`write`
    stores them, the user's data, ``quality=True``: ``J_min`` and ``folded``;
    ``groups``: the :class:`~gridjax.io_groups.PhysicalGroups` of
    ``read(..., return_groups=True)`` as boundary blocks, ``gmsh:physical``
    tags, ``field_data`` names and ``cell_sets``, which scikit-fem and other
    meshio users read as named boundaries).  :func:`from_meshio` gives the mesh
    and data back."""
    meshio = _meshio()
    if not isinstance(mesh, Mesh):
        raise ShapeError(f"to_meshio expects a gridjax Mesh, got {type(mesh).__name__}")
    if mesh.cell_type not in _MESH_TYPES:
        raise UnsupportedMeshError(f"cannot convert cell type {mesh.cell_type!r}")
    pdata, cdata = _user_data(mesh, point_data, cell_data, quality)
    _bookkeeping(mesh, pdata)
    return _meshio_mesh(meshio, mesh, _points_to_write(mesh), pdata, cdata, groups)


def write(path, mesh: Mesh, point_data=None, cell_data=None, *, file_format=None,
          binary=None, quality=False, groups=None) -> None:
    """Write ``mesh`` (and optional data) to ``path`` with meshio, atomically.

    Parameters
    ----------
    path:
        output file; the format follows from the extension (``.vtu``, ``.vtk``,
        ``.msh``, ``.xdmf``, ``.obj``; another extension meshio knows is passed
        to meshio) unless ``file_format`` names one: ``"vtu"``, ``"vtk"`` (5.1),
        ``"vtk42"``, ``"gmsh"`` / ``"gmsh41"`` (Gmsh 4.1, what ``.msh`` gives),
        ``"gmsh22"``, ``"xdmf"``, ``"obj"``, or any other meshio writer name.
    mesh:
        a :class:`~gridjax.QuadMesh`, :class:`~gridjax.TriMesh`,
        :class:`~gridjax.TetMesh`, :class:`~gridjax.HexMesh` or
        :class:`~gridjax.MixedMesh`; cells are written as meshio ``quad``,
        ``triangle``, ``tetra`` or ``hexahedron`` blocks (a mixed mesh: a quad
        block, then a triangle block).  A
        :class:`~gridjax.surfaces.SurfaceMesh` is written in space: points
        ``mesh.xyz``, the parameters as point data ``u``, ``v`` (OBJ: texture
        coordinates); see the module docstring for what :func:`read` gives back.
    point_data, cell_data:
        dicts of arrays with one row per node / per cell, shape (n,) or (n, k),
        integer, float or bool (stored as int8).  The names ``fixed``, ``i``
        and ``j`` (and ``k`` for a HexMesh) are reserved (see the module docstring).
    binary:
        ``None``: binary VTU/VTK (VTU zlib-compressed), ASCII Gmsh, HDF5 XDMF;
        ``True`` / ``False`` choose.  OBJ is ASCII only; XDMF is HDF5 only.
    quality:
        also write :func:`standard_cell_data` (``J_min`` and ``folded`` per cell);
        for a SurfaceMesh also every measure of :func:`gridjax.quality.measures`
        on the surface and the cell ``area`` in space.

    groups:
        the :class:`~gridjax.io_groups.PhysicalGroups` of
        ``read(..., return_groups=True)``: the boundary elements and physical
        groups (with names) of the file the mesh came from are written with it
        (Gmsh 2.2 and 4.1; VTU keeps the elements and tags, not the names).

    The file is replaced atomically (module docstring); an existing file is
    untouched if writing fails.  Raises :class:`ShapeError` for bad data,
    :class:`UnsupportedMeshError` for what the format cannot hold (tetrahedra,
    hexahedra or data in OBJ), :class:`MeshFileError` for an unknown format, a field the
    format cannot store or any other failure of the meshio writer,
    :class:`MeshFileNotFoundError` for a folder that does not exist, and
    :class:`MeshWriteError` (an ``OSError`` with its ``errno``, naming ``path``)
    for an error of the file system (disk full, permissions, a name over 255
    bytes); ``KeyboardInterrupt`` propagates unchanged.  Each leaves the old
    file in place.
    """
    meshio = _meshio()
    if not isinstance(mesh, Mesh):
        raise ShapeError(f"write expects a gridjax Mesh, got {type(mesh).__name__}")
    if mesh.cell_type not in _MESH_TYPES:
        raise UnsupportedMeshError(f"cannot write cell type {mesh.cell_type!r}")
    if binary is not None:
        flag_arg("binary", binary)
    spath = _fspath(path, "write")
    fmt = _format(spath, file_format)
    fam = _family(fmt)
    pdata, cdata = _user_data(mesh, point_data, cell_data, quality)

    if fam == "obj":
        if mesh.cell_type in _VOLUME:
            what = "tetrahedra" if mesh.cell_type == "tetra" else "hexahedra"
            raise UnsupportedMeshError(f"{spath}: OBJ holds surface faces only, not "
                                       f"{what}; use .vtu, .msh or .xdmf")
        if pdata or cdata:
            raise UnsupportedMeshError(
                f"{spath}: OBJ stores points and faces only, not point or cell data "
                f"({', '.join(list(pdata) + list(cdata))}); use .vtu, .msh or .xdmf")
        if binary:
            raise UnsupportedMeshError(f"{spath}: OBJ files are ASCII only")
        plain = mesh.planar() if _is_surface(mesh) else mesh
        default = type(plain)(plain.points, plain.cells, reorient=False).fixed
        if not np.array_equal(default, mesh.fixed):
            warnings.warn(f"{spath}: OBJ cannot store the fixed mask; read() will fix "
                          "the boundary nodes instead", stacklevel=2)
        binary = None
    if fam == "xdmf":
        _require_h5py(spath)
        if binary is False:
            raise UnsupportedMeshError(f"{spath}: gridjax writes XDMF with its data in "
                                       "an HDF5 side file only (binary=False is not "
                                       "supported); use .vtu or .msh for ASCII")
        binary = None
    if binary is None and fam == "gmsh":
        binary = False

    pts = _points_to_write(mesh)
    if pts.shape[1] == 2 and fam != "xdmf":
        pts = np.concatenate([pts, np.zeros((pts.shape[0], 1))], axis=1)
    if fam != "obj":
        _bookkeeping(mesh, pdata)
    elif _is_surface(mesh):           # OBJ: the parameters as texture coordinates
        pdata["obj:vt"] = np.asarray(mesh.points, dtype=np.float64)
    if fam in ("vtk", "gmsh") and mesh.dim == 2:
        for what, d in (("point data", pdata), ("cell data", cdata)):
            for name, a in d.items():
                if a.ndim == 2 and a.shape[1] == 3 and not a[:, 2].any():
                    warnings.warn(f"{spath}: {what} {name!r} has 3 components with a zero "
                                  "third one; legacy VTK and Gmsh files of 2D meshes read "
                                  "it back with 2 components", stacklevel=2)
                d[name] = _pad3(a)
    elif fam == "vtk":
        for what, d in (("point data", pdata), ("cell data", cdata)):
            for name, a in d.items():
                if a.ndim == 2 and a.shape[1] == 2:
                    raise MeshFileError(
                        f"{spath}: {what} {name!r} has 2 components; legacy VTK pads "
                        "them to 3, which a 3D mesh could not tell apart on reading; "
                        "use .vtu or .xdmf, or pad the field yourself")
    if fam == "gmsh":
        for d in (pdata, cdata):
            for name, a in list(d.items()):
                d[name] = _gmsh_ascii(a) if not binary else a.astype(np.float64)
        zeros = np.zeros(mesh.n_cells, dtype=np.int64)
        if groups is None:
            cdata.setdefault("gmsh:physical", zeros)
        if mesh.cell_type == "mixed" and len(mesh.blocks()) > 1:
            # Gmsh 4.1 needs one entity per element block, and meshio takes the
            # entities from the nodes' (dim, tag): the quads are surface 1, the
            # triangles surface 2, which owns the last node only (nodes are
            # written entity by entity, so this keeps their order)
            cdata.setdefault("gmsh:geometrical", np.where(mesh.is_quad, 1, 2))
            if fmt == "gmsh":
                tags = np.ones(mesh.n_nodes, np.int64)
                tags[-1] = 2
                pdata["gmsh:dim_tags"] = np.stack([np.full(mesh.n_nodes, 2), tags], 1)
        elif groups is None:
            cdata.setdefault("gmsh:geometrical", zeros)
    out = _meshio_mesh(meshio, mesh, pts, pdata, cdata, groups, gmsh41=fmt == "gmsh",
                       node_ids=None if binary else _gmsh_ascii)
    kw = {} if binary is None else {"binary": bool(binary)}

    def write_into(tmp):
        try:
            with warnings.catch_warnings(), contextlib.redirect_stderr(_io.StringIO()):
                warnings.simplefilter("ignore")        # "ASCII files are for debugging"
                meshio.write(tmp, out, file_format=fmt, **kw)
        except OSError:
            raise                      # disk full, permissions: the file system's word
        except (meshio.ReadError, meshio.WriteError) as exc:  # unknown format, bad field
            raise MeshFileError(f"{spath}: cannot write mesh: {exc}") from exc
        except Exception as exc:  # noqa: BLE001 - meshio fails in many ways on odd data
            raise MeshFileError(f"{spath}: cannot write mesh "
                                f"({type(exc).__name__}: {exc})") from exc
        if fam == "vtu" and binary is False:
            _vtu_ascii_exact(tmp, pts, pdata, cdata)

    _atomic(spath, fam or fmt, write_into)


# -- reading --------------------------------------------------------------------
def _cell_blocks(m, path):
    """The blocks of the top topological dimension, all of one supported type."""
    tdim = getattr(_meshio(), "topological_dimension", {})
    blocks = [(k, c) for k, c in enumerate(m.cells) if len(c.data) > 0]
    if not blocks:
        raise EmptyMeshError(f"{path}: the file has no cells")
    dims = []
    for _, c in blocks:
        d = _DIM.get(c.type, tdim.get(c.type))
        if d is None:
            raise UnsupportedMeshError(f"{path}: unknown cell type {c.type!r}")
        dims.append(d)
    top = max(dims)
    if top < 2:
        raise EmptyMeshError(f"{path}: the file has no area or volume cells (only "
                             f"{', '.join(sorted({c.type for _, c in blocks}))})")
    keep = [(k, c) for (k, c), d in zip(blocks, dims) if d == top]
    types = sorted({c.type for _, c in keep})
    if types == ["quad", "triangle"]:
        # a MixedMesh keeps its quads first: stable reorder of the blocks
        keep = [b for b in keep if b[1].type == "quad"] + \
            [b for b in keep if b[1].type == "triangle"]
        return "mixed", keep, top
    if len(types) > 1:
        counts = " and ".join(f"{sum(len(c.data) for _, c in keep if c.type == t)} {t}"
                              for t in types)
        raise UnsupportedMeshError(
            f"{path}: this mix of cell types is not supported: the file has {counts} "
            f"cells ({top}D cells of more than one type); gridjax reads quads mixed "
            "with triangles (a MixedMesh) and meshes of one cell type")
    if types[0] not in _MESH_TYPES:
        raise UnsupportedMeshError(f"{path}: cell type {types[0]!r} is not supported "
                                   f"(supported: {', '.join(_MESH_TYPES)})")
    return types[0], keep, top


def _structured_order(pd, n, n_cells, dim=2):
    """Permutation putting the nodes in n(i, j) order (n(i, j, k) for ``dim=3``),
    and the shape, from the point data ``i``, ``j`` (, ``k``); None when absent
    or inconsistent."""
    names = _STRUCTURED[:dim]
    if any(k not in pd for k in names):
        return None
    raw = [np.asarray(pd[k], dtype=np.float64).reshape(-1) for k in names]
    if any(a.shape != (n,) or not np.isfinite(a).all() for a in raw):
        return None
    idx = [np.rint(a).astype(np.int64) for a in raw]
    if any((b != a).any() or b.min() < 1 for a, b in zip(raw, idx)):
        return None
    shape = tuple(int(b.max()) for b in idx)
    if (min(shape) < 2 or int(np.prod(shape)) != n
            or int(np.prod([s - 1 for s in shape])) != n_cells):
        return None
    new = np.zeros(n, np.int64)                # new position of each file node
    for b, stride in zip(idx, np.cumprod((1,) + shape[:-1])):
        new += (b - 1) * int(stride)
    if not np.array_equal(np.sort(new), np.arange(n)):
        return None
    return new, shape


def _native(a):
    a = np.asarray(a)
    if a.dtype.byteorder not in ("=", "|"):
        a = a.astype(a.dtype.newbyteorder("="))
    return a


_VTK_COUNT = {k: re.compile(rb"^" + k + rb"[ \t]+(\d+)", re.M)
              for k in (b"POINTS", b"CELLS", b"CELL_TYPES", b"POINT_DATA", b"CELL_DATA")}


def _check_vtk_counts(path, m):
    """meshio reads a legacy VTK file cut inside a section as a smaller mesh:
    compare what it read with the counts the file's section headers declare."""
    with open(path, "rb") as f:
        raw = f.read()
    found = {k.decode(): [int(x) for x in r.findall(raw)] for k, r in _VTK_COUNT.items()}
    n_cells = sum(len(c.data) for c in m.cells)

    def bad(what):
        return MeshFileError(f"{path}: truncated or corrupt VTK file ({what})")

    if found["POINTS"] and found["POINTS"][0] != len(m.points):
        raise bad(f"POINTS declares {found['POINTS'][0]} points, read {len(m.points)}")
    if found["CELLS"] and not found["CELL_TYPES"]:
        raise bad("CELLS without CELL_TYPES")
    if found["CELL_TYPES"] and found["CELL_TYPES"][0] != n_cells:
        raise bad(f"CELL_TYPES declares {found['CELL_TYPES'][0]} cells, read {n_cells}")
    if found["POINT_DATA"] and not m.point_data:
        raise bad("POINT_DATA section without fields")
    if found["CELL_DATA"] and not m.cell_data:
        raise bad("CELL_DATA section without fields")


def _group_nodes(m, path, groups, top, option="fixed_groups"):
    """Node ids (file numbering) of the elements in the Gmsh physical ``groups``
    (given as ``option``, which the messages name)."""
    if isinstance(groups, (str, int, np.integer)) and not isinstance(groups, (bool, np.bool_)):
        groups = (groups,)
    if isinstance(groups, (bytes, dict)) or not hasattr(groups, "__iter__"):  # entries: below
        raise GridError(f"{path}: {option} must be a physical group name or tag, or a list "
                        f"of them, got {groups!r:.60}")
    groups = list(groups)
    if not groups:
        raise GridError(f"{path}: {option} is empty; name at least one physical group "
                        "(or leave it out)")
    phys = m.cell_data.get("gmsh:physical")
    names = {str(k): (int(v[0]), int(v[1])) for k, v in (m.field_data or {}).items()
             if np.asarray(v).size >= 2}
    if phys is None:
        raise GridError(f"{path}: {option} needs a Gmsh file whose elements carry "
                        "physical tags; this file has none")
    tdim = getattr(_meshio(), "topological_dimension", {})
    dims = [_DIM.get(c.type, tdim.get(c.type, -1)) for c in m.cells]
    avail = ", ".join(f"{k!r} (dim {d}, tag {t})" for k, (t, d) in names.items()) or "none"
    nodes = []
    for g in groups:
        if isinstance(g, str):
            if g not in names:
                raise GridError(f"{path}: no physical group named {g!r} (named groups: "
                                f"{avail})")
            tag, dim = names[g]
            sel = [k for k, d in enumerate(dims) if d == dim]
        elif isinstance(g, (int, np.integer)) and not isinstance(g, bool):
            tag = int(g)
            sel = [k for k, d in enumerate(dims) if 0 <= d < top]
        else:
            raise GridError(f"{path}: {option} entries must be group names or integer "
                            f"physical tags, got {g!r}")
        found = [np.asarray(m.cells[k].data)[np.asarray(phys[k]).reshape(-1) == tag]
                 for k in sel]
        found = [f.reshape(-1) for f in found if f.size]
        if not found:
            what = (f"physical group {g!r} (dim {names[g][1]}, tag {tag}) has no elements"
                    if isinstance(g, str) else
                    f"no elements of dimension below {top} have physical tag {tag}")
            raise GridError(f"{path}: {what} (named groups: {avail})")
        nodes.extend(found)
    return np.unique(np.concatenate(nodes)).astype(np.int64)


def _split_by_blocks(cells, raw):
    """Element data split at the cell blocks' lengths (what meshio means)."""
    cs = np.cumsum([len(c[1]) if isinstance(c, tuple) else len(c) for c in cells])[:-1]
    return {name: np.split(d, cs) for name, d in raw.items()}


def _gmsh22_splits_wrongly(split) -> bool:
    """Whether meshio's ``cell_data_from_raw`` has the bug below: two blocks of
    3 cells each, given as the (type, array) tuples its Gmsh 2.2 reader passes."""
    blocks = [("triangle", np.zeros((3, 3), int)), ("quad", np.zeros((3, 4), int))]
    try:
        parts = split(blocks, {"x": np.arange(6)})["x"]
    except Exception:                                   # noqa: BLE001 - any failure
        return True
    return [len(q) for q in parts] != [3, 3]


@contextlib.contextmanager
def _gmsh22_cell_data_fix(fam):
    """meshio 5.3's Gmsh 2.2 reader splits element data by ``len`` of its
    (type, array) tuples, i.e. after 2 cells, so a file with more than one cell
    block (a MixedMesh) and cell data fails to read; split by block lengths.

    Contained: only while :func:`read` reads a Gmsh file, only when the
    installed meshio still splits wrongly (checked on a two-block example, so a
    fixed meshio is used as it is), and the original is put back afterwards
    (tests/test_io_formats.py).  It replaces a name in meshio's private
    ``meshio.gmsh._gmsh22``: meshio has no public hook for the splitter."""
    mod = None
    if fam == "gmsh":
        with contextlib.suppress(ImportError):
            from meshio.gmsh import _gmsh22 as mod
    if (mod is None or not hasattr(mod, "cell_data_from_raw")
            or not _gmsh22_splits_wrongly(mod.cell_data_from_raw)):
        yield
        return
    orig = mod.cell_data_from_raw
    mod.cell_data_from_raw = _split_by_blocks
    try:
        yield
    finally:
        mod.cell_data_from_raw = orig


def read(path, *, fixed=None, file_format=None, return_data=False, fixed_groups=None,
         sliding_groups=None, surface=None, return_groups=False):
    """Read a mesh written by :func:`write` or by any tool meshio understands.

    Lower-dimensional cell blocks (Gmsh boundary lines and vertices, boundary
    triangles of a tetrahedral mesh, boundary quads of a hexahedral one) are
    ignored; the cells of the highest dimension must all be ``quad``,
    ``triangle``, ``tetra`` or ``hexahedron`` (a :class:`~gridjax.HexMesh`), or
    quads and triangles together, which give a :class:`~gridjax.MixedMesh` (its quads
    first, then its triangles, each in file order; cell data follow the same
    order, so ``read(write(mixed))`` gives the mesh and its data back).  Other
    mixes raise :class:`UnsupportedMeshError`.

    Parameters
    ----------
    fixed:
        boolean mask (n,), in the file's node order, overriding the file's
        ``fixed`` point data.  Without ``fixed``, ``fixed_groups`` or a stored
        mask, the nodes on the boundary (edges of one cell only in 2D, faces --
        triangles or quads -- of one tetrahedron or hexahedron only in 3D) and
        nodes used by no cell are fixed (the :class:`~gridjax.Mesh` default).
        A structured mesh whose nodes another tool renumbered is put back in
        n(i, j) (n(i, j, k)) order (points, mask, point data and cells together).
    fixed_groups:
        Gmsh physical groups whose nodes are fixed: names (``$PhysicalNames``,
        matched with their dimension) or integer physical tags (matched among
        the elements of lower dimension than the mesh: lines and points in 2D;
        triangles, lines and points in 3D).  The rule: fixed = the nodes of those
        groups ∪ the file's ``fixed`` mask if it has one, else ∪ the boundary
        nodes; every other node is movable.  So boundary nodes stay fixed (to
        let some slide along the boundary, see ``sliding_groups``) and a group inside the
        domain (a baffle, an embedded curve) freezes its nodes.  Cannot be
        combined with ``fixed``.
    sliding_groups:
        Gmsh physical groups (as ``fixed_groups``) of boundary nodes that may
        slide along the boundary: their mask is returned as the point data
        ``"sliding"`` (use ``return_data=True``) for
        ``gj.boundary.from_mesh(mesh, sliding=point_data["sliding"])``; the
        nodes stay in ``fixed`` (a boundary method moves them along their
        curve).  A group node off the boundary raises a ``GridError`` naming it.
    file_format:
        a meshio reader name (``"vtu"``, ``"vtk"``, ``"gmsh"``, ``"xdmf"``, ...)
        or a writer name of :func:`write`, when the extension does not tell.
    return_data:
        also return the remaining point and cell data as dicts of arrays
        (``(mesh, point_data, cell_data)``), with meshio bookkeeping fields
        (``gmsh:*``, ``obj:*``) removed.
    return_groups:
        also return the file's boundary elements and physical groups as a
        :class:`~gridjax.io_groups.PhysicalGroups` (last in the returned tuple:
        ``(mesh, groups)`` or ``(mesh, point_data, cell_data, groups)``), in the
        mesh's node numbering; ``write(..., groups=groups)`` writes them again.
    surface:
        a :class:`~gridjax.surfaces.Surface`: return a
        :class:`~gridjax.surfaces.SurfaceMesh` on it, whose parameters are the
        file's ``u``, ``v`` point data (OBJ: texture coordinates), or the points
        of a planar file.  Without it, a file written from a SurfaceMesh (3D
        points, some z != 0, with ``u``, ``v``) reads as the planar mesh of the
        parameters, its points in space in the point data ``xyz`` (module
        docstring): the surface r is code, a file cannot hold it.  With
        ``surface=`` the points in space are ``mesh.xyz`` (no ``xyz`` data).

    Raises
    ------
    MeshFileNotFoundError
        (a ``FileNotFoundError``) when ``path`` does not exist;
    MeshFileError
        for a file meshio cannot parse (corrupt, truncated, not a mesh, an
        unknown extension, a directory) or whose data have the wrong length;
    UnsupportedMeshError
        for mixed or unsupported cells or 2D cells with non-zero z and no
        ``u``, ``v`` point data;
    EmptyMeshError
        for a file without points or cells;
    NonFiniteError, CellIndexError, ...
        the :class:`~gridjax.Mesh` checks, prefixed with the path;
    ImportError
        for XDMF without h5py (``pip install gridjax[io]``).
    """
    flag_arg("return_data", return_data)
    flag_arg("return_groups", return_groups)
    meshio = _meshio()
    path = _fspath(path, "read")
    if not os.path.exists(path):
        raise MeshFileNotFoundError(errno.ENOENT, "no such mesh file", path)
    if os.path.isdir(path):
        raise MeshFileError(f"{path}: is a directory, not a mesh file")
    if fixed is not None and fixed_groups is not None:
        raise GridError("read: give fixed or fixed_groups, not both")
    fmt = _format(path, file_format, reading=True)
    fam = _family(fmt)
    if fam == "xdmf":
        _require_h5py(path)
    out, err = _io.StringIO(), _io.StringIO()
    try:
        # meshio prints its parse errors and then calls sys.exit(1)
        with warnings.catch_warnings(), contextlib.redirect_stdout(out), \
                contextlib.redirect_stderr(err), _gmsh22_cell_data_fix(fam):
            warnings.simplefilter("ignore")
            m = meshio.read(path, file_format=fmt)
    except (Exception, SystemExit) as exc:  # noqa: BLE001 - meshio raises many kinds
        said = " ".join((out.getvalue() + " " + err.getvalue()).split())
        exit_ = isinstance(exc, SystemExit)
        detail = "" if exit_ else f"{type(exc).__name__}: {exc}"
        msg = "; ".join(filter(None, [detail, said])) or "unknown format"
        cause = None if exit_ else exc
        raise MeshFileError(f"{path}: cannot read mesh ({msg})") from cause
    said = " ".join((out.getvalue() + " " + err.getvalue()).split())
    if "not closed by" in said:        # Gmsh: a section cut off by the end of the file
        raise MeshFileError(f"{path}: truncated or corrupt mesh file ({said})")
    if fam == "vtk":
        _check_vtk_counts(path, m)
    return _from_meshio(m, path, fam, fixed, fixed_groups, sliding_groups, return_data,
                        surface, return_groups)


def from_meshio(m, *, fixed=None, return_data=False, fixed_groups=None, sliding_groups=None,
                surface=None, return_groups=False):
    """A gridjax mesh from a ``meshio.Mesh`` in memory, with the rules and options
    of :func:`read` (``fixed`` point data, structured order, Gmsh physical groups
    in ``m.field_data``/``gmsh:physical``, lower-dimensional blocks ignored; the
    parameters ``u``, ``v`` of a grid on a surface and ``surface=``)."""
    flag_arg("return_data", return_data)
    flag_arg("return_groups", return_groups)
    meshio = _meshio()
    if not isinstance(m, meshio.Mesh):
        raise ShapeError(f"from_meshio expects a meshio.Mesh, got {type(m).__name__}")
    if fixed is not None and fixed_groups is not None:
        raise GridError("from_meshio: give fixed or fixed_groups, not both")
    return _from_meshio(m, "meshio.Mesh", None, fixed, fixed_groups, sliding_groups,
                        return_data, surface, return_groups)


def _surface_parameters(m, pts, force):
    """The (n, 2) parameters of a file written from a SurfaceMesh -- point data
    ``u``, ``v``, or OBJ texture coordinates ``obj:vt`` -- and the point data
    names they came from; None when the file is planar (every z is 0) and
    ``force`` (``surface=`` given) is off, or when there are none."""
    n = pts.shape[0]
    if not force and not pts[:, 2].any():
        return None, ()
    pd = m.point_data

    def column(name):
        a = np.asarray(pd[name])
        return a.reshape(-1) if a.size == n and a.shape[:1] == (n,) else None

    if "u" in pd and "v" in pd:
        u, v = column("u"), column("v")
        if u is not None and v is not None:
            return np.stack([u, v], axis=1).astype(np.float64), ("u", "v")
    vt = pd.get("obj:vt")
    if vt is not None:
        vt = np.asarray(vt)
        if vt.ndim == 2 and vt.shape[0] == n and vt.shape[1] >= 2:
            return vt[:, :2].astype(np.float64), ("obj:vt",)
    return None, ()


def _attach_surface(mesh, surface, xyz, path):
    """The SurfaceMesh of ``read(..., surface=)``; warns when the file's points
    (``xyz``, or None for a planar file) are not r at its parameters."""
    from .errors import MeshWarning
    from .surfaces.mesh import SurfaceMesh
    from .surfaces.surface import Curve, Surface
    if not isinstance(surface, Surface) or isinstance(surface, Curve):
        raise ShapeError(f"{path}: surface= must be a gridjax.surfaces.Surface, got "
                         f"{type(surface).__name__}")
    out = SurfaceMesh(surface, mesh.points, mesh.cells, fixed=mesh.fixed, shape=mesh.shape,
                      reorient=False)
    if xyz is not None:
        r = np.asarray(out.xyz, dtype=np.float64)
        k = min(r.shape[1], xyz.shape[1])
        err = float(np.abs(r[:, :k] - xyz[:, :k]).max())
        scale = 1.0 + float(np.abs(xyz).max())
        if err > 1e-8 * scale:
            warnings.warn(f"{path}: the file's points differ from r(u, v) of surface "
                          f"{surface.name!r} by up to {err:.3g}: is it the surface the "
                          "grid was written from?", MeshWarning, stacklevel=4)
    return out


def _restore_node_order(m):
    """The meshio mesh with its nodes in the order of the ``gridjax:node`` point
    data (Gmsh 4.1 files gridjax wrote with physical groups), else ``m``."""
    ids = m.point_data.get(_NODE_ORDER)
    if ids is None:
        return m
    ids = np.asarray(ids, dtype=np.float64).reshape(-1)
    n = len(m.points)
    if ids.shape != (n,) or not np.array_equal(np.sort(ids), np.arange(n)):
        return m                                   # not ours, or edited: keep the file's
    new = ids.astype(np.int64)                     # new index of each file node
    inv = np.empty(n, np.int64)
    inv[new] = np.arange(n)
    return _meshio().Mesh(
        np.asarray(m.points)[inv], [(c.type, new[np.asarray(c.data)]) for c in m.cells],
        point_data={k: np.asarray(v)[inv] for k, v in m.point_data.items()},
        cell_data=m.cell_data, field_data=m.field_data, cell_sets=m.cell_sets)


def _from_meshio(m, path, fam, fixed, fixed_groups, sliding_groups, return_data,
                 surface=None, return_groups=False):
    """:func:`read` after meshio: checks, cells, the fixed mask, data (``path``
    labels the messages)."""
    if getattr(m, "cells", None) is None or getattr(m, "points", None) is None:
        raise MeshFileError(f"{path}: a meshio.Mesh needs points and cells, got "
                            f"{type(m).__name__} without them")
    m = _restore_node_order(m)
    pts = _native(m.points)
    if pts.ndim != 2 or pts.shape[0] == 0:
        raise EmptyMeshError(f"{path}: the file has no points")
    if pts.dtype.kind not in "iuf":
        raise MeshFileError(f"{path}: the points must be real numbers, got dtype {pts.dtype}")
    n = pts.shape[0]
    for name, v in m.point_data.items():
        if np.asarray(v).shape[:1] != (n,):
            raise MeshFileError(f"{path}: truncated or corrupt file: point data {name!r} "
                                f"has shape {np.asarray(v).shape}, the file has {n} points")
    for name, per_block in m.cell_data.items():
        for k, c in enumerate(m.cells):
            v = np.asarray(per_block[k]) if k < len(per_block) else None
            if v is None or v.shape[:1] != (len(c.data),):
                raise MeshFileError(f"{path}: truncated or corrupt file: cell data "
                                    f"{name!r} does not match the {len(c.data)} "
                                    f"{c.type} cells")
    ctype, blocks, top = _cell_blocks(m, path)
    if ctype == "mixed":
        cells = np.concatenate([
            np.asarray(c.data) if c.type == "quad" else
            np.c_[np.asarray(c.data), np.full(len(c.data), -1, np.int64)]
            for _, c in blocks])
    else:
        cells = np.concatenate([np.asarray(c.data) for _, c in blocks])
    bad = ~np.isfinite(pts).all(axis=1)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        raise NonFiniteError(f"{path}: node {k} has non-finite coordinates "
                             f"{pts[k].tolist()}"
                             + (f" ({int(bad.sum())} such nodes)" if bad.sum() > 1 else ""))
    xyz, from_params = None, ()
    if ctype in _VOLUME:
        what = "tetrahedra" if ctype == "tetra" else "hexahedra"
        if surface is not None:
            raise UnsupportedMeshError(f"{path}: surface= needs quad or triangle cells, "
                                       f"the file has {what}")
        if pts.shape[1] != 3:
            raise ShapeError(f"{path}: {what} need 3D points, got shape {pts.shape}")
    elif pts.shape[1] == 3:
        params, from_params = _surface_parameters(m, pts, surface is not None)
        z = pts[:, 2]
        if params is not None:                 # a grid on a surface: (u, v) are the points
            xyz, pts = pts, params
        elif (z != 0).any():
            k = int(np.flatnonzero(z != 0)[0])
            raise UnsupportedMeshError(
                f"{path}: {ctype} cells with z != 0 (node {k} has z = {z[k]!r}) and no "
                "'u', 'v' point data; gridjax reads a grid on a surface from a file "
                "gridjax.io.write wrote from a SurfaceMesh (it stores the parameters)")
        else:
            pts = pts[:, :2]
    elif pts.shape[1] != 2:
        raise ShapeError(f"{path}: expected 2D or 3D points, got shape {pts.shape}")
    padded = fam in ("vtk", "gmsh") and pts.shape[1] == 2

    def user(a):
        a = _native(a)
        if padded and a.ndim == 2 and a.shape[1] == 3 and not a[:, 2].any():
            a = a[:, :2]
        return a

    pd = {k: user(v) for k, v in m.point_data.items()
          if not k.startswith(_META_PREFIXES) and k not in from_params}
    if xyz is not None:
        pd["xyz"] = xyz
    cd = {}
    for name, per_block in m.cell_data.items():
        if name.startswith(_META_PREFIXES):
            continue
        cd[name] = user(np.concatenate([np.asarray(per_block[k]) for k, _ in blocks]))

    cls = _MESH_TYPES[ctype]
    mask = None
    if fixed is not None:
        mask = np.asarray(fixed)
    elif "fixed" in pd:
        f = np.asarray(pd["fixed"]).reshape(-1)
        if f.shape != (n,):
            raise ShapeError(f"{path}: point data 'fixed' has shape {f.shape}, "
                             f"expected ({n},)")
        bad = np.flatnonzero(~np.isin(f, (0, 1)))   # NaN, 0.5, 7: not a mask
        if bad.size:
            raise MeshFileError(f"{path}: point data 'fixed' must be 0 or 1, node "
                                f"{int(bad[0])} has {f[bad[0]]!r}")
        mask = f != 0
    if fixed_groups is not None:
        base = mask
        if base is None:
            base = np.ones(n, bool)
            c64 = np.asarray(cells, np.int64)
            base[c64[c64 >= 0]] = False                      # unused nodes fixed
            if ctype == "mixed":
                base[MixedMesh._boundary_edges(c64).ravel()] = True
            else:
                base[boundary_edges(c64, cls.facets).ravel()] = True
        mask = base.copy()
        mask[_group_nodes(m, path, fixed_groups, top)] = True
    if sliding_groups is not None:
        sl = np.zeros(n, bool)
        sl[_group_nodes(m, path, sliding_groups, top, "sliding_groups")] = True
        pd["sliding"] = sl
    groups = None
    if return_groups:
        from .io_groups import from_meshio_blocks
        groups = from_meshio_blocks(m, [k for k, _ in blocks], top)
    shape = None
    if ctype in ("quad", "hexahedron"):
        order = _structured_order(pd, n, cells.shape[0], 3 if ctype == "hexahedron" else 2)
        if order is not None:
            new, shape = order
            if not np.array_equal(new, np.arange(n)):   # renumbered by another tool
                inv = np.empty(n, np.int64)
                inv[new] = np.arange(n)
                pts = pts[inv]
                cells = new[cells]
                if mask is not None:
                    mask = np.asarray(mask)
                    if mask.shape == (n,):
                        mask = mask[inv]
                pd = {k: v[inv] if v.shape[:1] == (n,) else v for k, v in pd.items()}
                if groups is not None:
                    groups = groups.renumbered(new)
            for name in _STRUCTURED[:len(shape)]:
                pd.pop(name)
    pd.pop("fixed", None)
    try:
        mesh = cls(pts, cells, fixed=mask, shape=shape)
    except GridError as exc:
        raise type(exc)(f"{path}: {exc}") from exc
    if "sliding" in pd and sliding_groups is not None:
        off = np.setdiff1d(np.flatnonzero(pd["sliding"]), mesh.boundary_nodes())
        if off.size:
            raise GridError(f"{path}: sliding_groups node {int(off[0])} is not on the "
                            "boundary (only boundary nodes can slide)")
    if surface is not None:
        mesh = _attach_surface(mesh, surface, pd.pop("xyz", None), path)
    out = (mesh, pd, cd) if return_data else (mesh,)
    if return_groups:
        out += (groups,)
    return out if len(out) > 1 else mesh
