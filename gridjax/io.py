"""Reading and writing meshes through meshio (VTU, Gmsh, VTK, XDMF, ...).

meshio is an optional dependency (``pip install gridjax[io]``); it is imported
only when :func:`write` or :func:`read` is called.

What a file holds besides points and cells:

* ``fixed`` (point data, int8): the mask of nodes that may not move; restored
  by :func:`read` unless a mask is passed explicitly.
* ``i``, ``j`` (point data, int32, 1-based): for a structured mesh, the book's
  indices of every node (numbering (3.4), n(i, j) = i + (j - 1) i*), from which
  :func:`read` restores ``mesh.shape``.  Point data is used rather than meshio's
  ``field_data`` because VTU drops field data and Gmsh reads it as physical
  group names.

2D meshes are written with z = 0 (VTU and Gmsh want three coordinates) and read
back as (n, 2) points when every z is 0.  Point coordinates, cells and the
integer fields round-trip bit for bit through VTU and through ASCII Gmsh 2.2 /
4.1 (meshio writes 17 significant digits).
"""
from __future__ import annotations

import contextlib
import io as _io
import os
import warnings

import numpy as np

from .errors import (EmptyMeshError, GridError, MeshFileError, ShapeError,  # noqa: F401
                     UnsupportedMeshError)
from .mesh import Mesh, QuadMesh, TetMesh, TriMesh

__all__ = ["write", "read", "MeshFileError", "UnsupportedMeshError"]






_RESERVED = ("fixed", "i", "j")
_MESH_TYPES = {"quad": QuadMesh, "triangle": TriMesh, "tetra": TetMesh}
_DIM = {"vertex": 0, "line": 1, "line3": 1, "triangle": 2, "triangle6": 2,
        "triangle7": 2, "quad": 2, "quad8": 2, "quad9": 2, "polygon": 2,
        "tetra": 3, "tetra10": 3, "hexahedron": 3, "hexahedron20": 3,
        "hexahedron27": 3, "wedge": 3, "pyramid": 3}


def _meshio():
    try:
        import meshio
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("gridjax.io needs meshio: pip install gridjax[io]") from exc
    return meshio


def _format(path, file_format):
    if file_format is not None:
        return file_format
    ext = os.path.splitext(os.fspath(path))[1].lower()
    return "gmsh" if ext == ".msh" else None


def _is_gmsh(fmt):
    return fmt is not None and fmt.startswith("gmsh")


def _gmsh_ascii(a):
    """meshio's ASCII Gmsh writer formats values with ``repr``, which for NumPy 2
    scalars gives 'np.float64(...)'; Python floats repr exactly and briefly."""
    a = np.asarray(a, dtype=np.float64)
    return np.array(a.tolist(), dtype=object)


def _check_data(data, n, what):
    out = {}
    for name, arr in (data or {}).items():
        if name in _RESERVED:
            raise ShapeError(f"{what} name {name!r} is reserved by gridjax.io "
                             f"(reserved: {', '.join(_RESERVED)})")
        a = np.asarray(arr)
        if a.ndim == 0 or a.shape[0] != n:
            raise ShapeError(f"{what} {name!r} must have {n} rows, got shape {a.shape}")
        out[str(name)] = a
    return out


def write(path, mesh: Mesh, point_data=None, cell_data=None, *, file_format=None,
          binary=None) -> None:
    """Write ``mesh`` (and optional data) to ``path`` with meshio.

    Parameters
    ----------
    path:
        output file; the format follows from the extension (``.vtu``, ``.msh``,
        ``.vtk``, ``.xdmf``, ...) unless ``file_format`` names a meshio format
        (e.g. ``"gmsh22"`` for Gmsh 2.2; ``.msh`` alone gives Gmsh 4.1).
    mesh:
        a :class:`~gridjax.QuadMesh`, :class:`~gridjax.TriMesh` or
        :class:`~gridjax.TetMesh`; cells are written as meshio ``quad``,
        ``triangle`` or ``tetra``.
    point_data, cell_data:
        dicts of arrays with one row per node / per cell.  The names ``fixed``,
        ``i`` and ``j`` are reserved (see the module docstring).
    binary:
        passed to meshio; ``None`` means meshio's default, except that Gmsh is
        written as ASCII.
    """
    meshio = _meshio()
    if not isinstance(mesh, Mesh):
        raise ShapeError(f"write expects a gridjax Mesh, got {type(mesh).__name__}")
    if mesh.cell_type not in _MESH_TYPES:
        raise UnsupportedMeshError(f"cannot write cell type {mesh.cell_type!r}")
    fmt = _format(path, file_format)
    gmsh = _is_gmsh(fmt)
    if binary is None and gmsh:
        binary = False
    pts = mesh.points
    if pts.shape[1] == 2:
        pts = np.concatenate([pts, np.zeros((pts.shape[0], 1))], axis=1)
    pdata = _check_data(point_data, mesh.n_nodes, "point data")
    cdata = _check_data(cell_data, mesh.n_cells, "cell data")
    pdata["fixed"] = mesh.fixed.astype(np.int8)
    if mesh.shape is not None:
        istar, jstar = mesh.shape
        i, j = np.meshgrid(np.arange(1, istar + 1), np.arange(1, jstar + 1), indexing="xy")
        pdata["i"] = i.ravel().astype(np.int32)      # node n(i, j) - 1 = (i-1) + (j-1) i*
        pdata["j"] = j.ravel().astype(np.int32)
    if gmsh:
        for name, a in list(pdata.items()):
            if a.ndim == 2 and a.shape[1] == 2:     # Gmsh fields have 1, 3 or 9 components
                a = np.concatenate([a, np.zeros((a.shape[0], 1), a.dtype)], axis=1)
            pdata[name] = _gmsh_ascii(a) if not binary else a.astype(np.float64)
        for name, a in list(cdata.items()):
            if a.ndim == 2 and a.shape[1] == 2:
                a = np.concatenate([a, np.zeros((a.shape[0], 1), a.dtype)], axis=1)
            cdata[name] = _gmsh_ascii(a) if not binary else a.astype(np.float64)
        zeros = np.zeros(mesh.n_cells, dtype=np.int64)
        cdata.setdefault("gmsh:physical", zeros)
        cdata.setdefault("gmsh:geometrical", zeros)
    out = meshio.Mesh(pts, [(mesh.cell_type, mesh.cells)], point_data=pdata,
                      cell_data={k: [v] for k, v in cdata.items()})
    kw = {} if binary is None else {"binary": bool(binary)}
    try:
        meshio.write(os.fspath(path), out, file_format=fmt, **kw)
    except (meshio.ReadError, meshio.WriteError) as exc:  # unknown format, bad field
        raise MeshFileError(f"{os.fspath(path)}: cannot write mesh: {exc}") from exc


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
    if len(types) > 1:
        counts = ", ".join(f"{t}: {sum(len(c.data) for _, c in keep if c.type == t)}"
                           for t in types)
        raise UnsupportedMeshError(f"{path}: mixed {top}D cell blocks ({counts}) are "
                                   "not supported yet; split the mesh by cell type")
    if types[0] not in _MESH_TYPES:
        raise UnsupportedMeshError(f"{path}: cell type {types[0]!r} is not supported "
                                   f"(supported: {', '.join(_MESH_TYPES)})")
    return types[0], keep


def _structured_order(pd, n, n_cells):
    """Permutation putting the nodes in n(i, j) order, and the shape, from the
    point data ``i``, ``j``; None when absent or inconsistent."""
    if "i" not in pd or "j" not in pd:
        return None
    i, j = (np.asarray(pd[k], dtype=np.float64).reshape(-1) for k in ("i", "j"))
    if i.shape != (n,) or j.shape != (n,) or not (np.isfinite(i).all() and np.isfinite(j).all()):
        return None
    ii, jj = np.rint(i).astype(np.int64), np.rint(j).astype(np.int64)
    if (ii != i).any() or (jj != j).any() or ii.min() < 1 or jj.min() < 1:
        return None
    istar, jstar = int(ii.max()), int(jj.max())
    if istar < 2 or jstar < 2 or istar * jstar != n or (istar - 1) * (jstar - 1) != n_cells:
        return None
    new = (ii - 1) + (jj - 1) * istar          # new position of each file node
    if not np.array_equal(np.sort(new), np.arange(n)):
        return None
    return new, (istar, jstar)


def read(path, *, fixed=None, file_format=None, return_data=False):
    """Read a mesh written by :func:`write` or by any tool meshio understands.

    Lower-dimensional cell blocks (Gmsh boundary lines and vertices, boundary
    triangles of a tetrahedral mesh) are ignored; the cells of the highest
    dimension must all be ``quad``, ``triangle`` or ``tetra``.

    Parameters
    ----------
    fixed:
        boolean mask (n,), in the file's node order, overriding the file's
        ``fixed`` point data; without either, the boundary nodes are fixed (the
        :class:`~gridjax.Mesh` default).  A structured mesh whose nodes another
        tool renumbered is put back in n(i, j) order (points, mask, point data
        and cells together).
    return_data:
        also return the remaining point and cell data as dicts of arrays
        (``(mesh, point_data, cell_data)``), with Gmsh bookkeeping fields removed.

    Raises :class:`MeshFileError` for a file meshio cannot parse,
    :class:`UnsupportedMeshError` for mixed or unsupported cells or 2D cells
    with non-zero z, :class:`~gridjax.errors.EmptyMeshError` for a file without
    cells; the :class:`~gridjax.Mesh` constructor validates the rest.
    """
    meshio = _meshio()
    path = os.fspath(path)
    if not os.path.exists(path):
        raise FileNotFoundError(path)
    if file_format is not None and file_format.startswith("gmsh"):
        file_format = "gmsh"             # gmsh22 / gmsh41 are writer names
    elif file_format in ("vtk42", "vtk51"):
        file_format = "vtk"
    out, err = _io.StringIO(), _io.StringIO()
    try:
        # meshio prints its parse errors and then calls sys.exit(1)
        with warnings.catch_warnings(), contextlib.redirect_stdout(out), \
                contextlib.redirect_stderr(err):
            warnings.simplefilter("ignore")
            m = meshio.read(path, file_format=file_format)
    except OSError:
        raise
    except (Exception, SystemExit) as exc:  # noqa: BLE001 - meshio raises many kinds
        said = " ".join((out.getvalue() + " " + err.getvalue()).split())
        exit_ = isinstance(exc, SystemExit)
        detail = "" if exit_ else f"{type(exc).__name__}: {exc}"
        msg = "; ".join(filter(None, [detail, said])) or "unknown format"
        cause = None if exit_ else exc
        raise MeshFileError(f"{path}: cannot read mesh ({msg})") from cause
    ctype, blocks = _cell_blocks(m, path)
    cells = np.concatenate([np.asarray(c.data) for _, c in blocks])
    pts = np.asarray(m.points)
    if pts.ndim != 2 or pts.shape[0] == 0:
        raise EmptyMeshError(f"{path}: the file has no points")
    if ctype == "tetra":
        if pts.shape[1] != 3:
            raise ShapeError(f"{path}: tetrahedra need 3D points, got shape {pts.shape}")
    elif pts.shape[1] == 3:
        z = pts[:, 2]
        if (z != 0).any():
            k = int(np.flatnonzero(z != 0)[0])
            raise UnsupportedMeshError(
                f"{path}: {ctype} cells with z != 0 (node {k} has z = {z[k]!r}); "
                "surface meshes in 3D are not supported")
        pts = pts[:, :2]
    elif pts.shape[1] != 2:
        raise ShapeError(f"{path}: expected 2D or 3D points, got shape {pts.shape}")

    pd = {k: np.asarray(v) for k, v in m.point_data.items() if not k.startswith("gmsh:")}
    cd = {}
    for name, per_block in m.cell_data.items():
        if name.startswith("gmsh:"):
            continue
        cd[name] = np.concatenate([np.asarray(per_block[k]) for k, _ in blocks])

    n = pts.shape[0]
    mask = None
    if fixed is not None:
        mask = np.asarray(fixed)
    elif "fixed" in pd:
        f = np.asarray(pd["fixed"]).reshape(-1)
        if f.shape != (n,):
            raise ShapeError(f"{path}: point data 'fixed' has shape {f.shape}, "
                             f"expected ({n},)")
        mask = f != 0
    shape = None
    if ctype == "quad":
        order = _structured_order(pd, n, cells.shape[0])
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
            pd.pop("i")
            pd.pop("j")
    pd.pop("fixed", None)
    cls = _MESH_TYPES[ctype]
    mesh = cls(pts, cells, fixed=mask, shape=shape)
    if return_data:
        return mesh, pd, cd
    return mesh
