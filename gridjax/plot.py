"""Pictures of meshes and of solver histories (matplotlib, headless).

Nothing here touches matplotlib's global state: figures are
:class:`matplotlib.figure.Figure` objects with an Agg canvas attached, so PNGs
are written without a display and without changing the pyplot backend.

Cell edges are drawn as one :class:`~matplotlib.collections.LineCollection`
(each edge once), so meshes of 10^5 cells and more draw in a second or so.
Folded cells, those with a corner Jacobian J_k <= 0 (3.9, 3.10; the test of
:func:`gridjax.cells.folded_cells`), are filled in red.

TetMeshes and HexMeshes are drawn on a 3D axes (mpl_toolkits.mplot3d) as the
boundary surface of the block -- or, with ``cut=``, of the cells before a
structured grid surface or on one side of a plane -- one polygon per boundary
face (:func:`volume_faces`, gid :data:`FACES_GID`), coloured by a per-cell
measure when one is given, the faces of folded cells in red.

Grids on surfaces (:class:`~gridjax.surfaces.SurfaceMesh`) are drawn in space
on a 3D axes: one :class:`~mpl_toolkits.mplot3d.art3d.Poly3DCollection` of
the cells with their nodes at r(u, v) (gid :data:`CELLS_GID`, one polygon per
cell, optionally coloured by a quality measure on the surface), the cells
folded in the (u, v) plane in red.
"""
from __future__ import annotations

import numpy as np

from .cells import count_folded, folded_cells
from .errors import ShapeError, count_arg, flag_arg, real_arg, real_array
from .mesh import Mesh

__all__ = ["plot_mesh", "compare", "plot_history", "volume_faces", "FOLDED_GID",
           "CELLS_GID", "FACES_GID"]

#: gid of the collection holding the folded cells (one patch per folded cell
#: in 2D; the faces of each folded tetrahedron or hexahedron in 3D)
FOLDED_GID = "gridjax-folded"
#: gid of the edge collection
EDGES_GID = "gridjax-edges"
#: gid of the collection of the cells of a SurfaceMesh drawn in space (one
#: polygon per cell)
CELLS_GID = "gridjax-cells"

#: gid of the faces drawn of a TetMesh or HexMesh (:func:`volume_faces`: one
#: polygon per boundary face of the cells shown)
FACES_GID = "gridjax-faces"



def _save(fig, path, dpi):
    """``fig.savefig(path, dpi=dpi)`` with the arguments checked first: a file
    path (str or os.PathLike) whose extension matplotlib writes, or an open
    binary file; dpi a number > 0 (matplotlib's own errors for these were a
    FreeType RuntimeError or an AttributeError)."""
    import os
    real_arg("dpi", dpi, positive=True, error=ShapeError)
    with np.errstate(over="ignore"):
        w, h = fig.get_size_inches() * float(dpi)
    if not (dpi >= 10 and max(w, h) < 2 ** 16):      # FreeType's smallest text; Agg's size
        raise ShapeError(f"dpi must be >= 10 and give fewer than 65536 pixels a side, got "
                         f"dpi = {dpi!r:.12} ({w:.4g} x {h:.4g} pixels)")
    if isinstance(path, (str, os.PathLike)):
        ext = os.path.splitext(os.fspath(path))[1].lower().lstrip(".")
        supported = fig.canvas.get_supported_filetypes()
        if ext and ext not in supported:
            raise ShapeError(f"cannot write a picture as .{ext}; matplotlib writes "
                             f"{', '.join('.' + e for e in sorted(supported))}")
    elif not hasattr(path, "write"):
        raise ShapeError(f"path must be a file path or an open binary file, got "
                         f"{type(path).__name__}")
    fig.savefig(path, dpi=dpi)

def _new_figure(figsize):
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise ImportError("gridjax.plot needs matplotlib: pip install gridjax[plot]") from exc

    fig = Figure(figsize=figsize, layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _figsize(figsize):
    """(width, height) in inches: two finite numbers > 0, else a ShapeError."""
    f = real_array("figsize", figsize, finite=True)
    if f.shape != (2,) or not (f > 0).all():
        raise ShapeError(f"figsize must be (width, height) in inches, both > 0, got "
                         f"{figsize!r:.60}")
    return tuple(float(v) for v in f)


def _colour(name, v):
    """``v`` if matplotlib takes it as a colour, else a ShapeError naming ``name``."""
    import matplotlib.colors as mc
    if not mc.is_color_like(v):
        raise ShapeError(f"{name} must be a matplotlib colour (a name, '#rrggbb', an RGB "
                         f"tuple, ...), got {v!r:.60}")
    return v


def _colormap(cmap):
    """A matplotlib Colormap from a name or a Colormap, else a ShapeError."""
    import matplotlib as mpl
    if isinstance(cmap, mpl.colors.Colormap):
        return cmap
    if isinstance(cmap, str) and cmap in mpl.colormaps:
        return mpl.colormaps[cmap]
    raise ShapeError(f"cmap must be a matplotlib colour map or its name (e.g. 'viridis'), "
                     f"got {cmap!r:.60}")


def _optional(name, v, check):
    """None, or ``check(name, v)``."""
    return None if v is None else check(name, v)


def _check_ax(ax):
    if ax is not None and not hasattr(ax, "add_collection"):
        raise ShapeError(f"ax must be matplotlib axes, got {type(ax).__name__}")


def _check_drawable(mesh, who):
    """ShapeError unless ``mesh`` is a Mesh that :func:`plot_mesh` draws."""
    if not isinstance(mesh, Mesh):
        raise ShapeError(f"{who} expects a gridjax Mesh, got {type(mesh).__name__}")
    if mesh.dim == 1 and not _is_surface(mesh):
        raise ShapeError(f"{who} draws 2D and 3D meshes and grids on surfaces; a "
                         "LineMesh's nodes are gridjax.oned.points(mesh)")


def _polygons(mesh: Mesh) -> np.ndarray:
    """Cells as polygon node rows: a MixedMesh's triangles repeat their third
    node (a degenerate quad draws the same triangle)."""
    return mesh.polygons() if mesh.cell_type == "mixed" else mesh.cells


def _edges(mesh: Mesh) -> np.ndarray:
    """Unique undirected edges (E, 2) of all cells of a 2D mesh."""
    c = _polygons(mesh)
    k = c.shape[1]
    pairs = np.stack([np.arange(k), (np.arange(k) + 1) % k], axis=1)
    e = c[:, pairs].reshape(-1, 2)
    e = np.sort(e, axis=1)
    e = e[e[:, 0] != e[:, 1]]             # the padded edge of a mixed mesh's triangle
    key = np.unique(e[:, 0] * np.int64(mesh.n_nodes) + e[:, 1])
    return np.stack([key // mesh.n_nodes, key % mesh.n_nodes], axis=1)


def _is_surface(mesh) -> bool:
    from .surfaces.mesh import SurfaceMesh
    return isinstance(mesh, SurfaceMesh)


def _quality_values(mesh, measure):
    """(values (m,), colour-bar label) of a measure name or an array of values."""
    from . import quality
    if isinstance(measure, str):     # 3D names (gridjax.quality3d) label themselves
        label = _QUALITY_LABELS.get(measure, measure) if mesh.dim == 2 else measure
        return quality.measures(mesh, [measure])[measure], label
    values = real_array("measure", measure).reshape(-1)
    if values.shape != (mesh.n_cells,):
        raise ShapeError(f"measure values must have shape ({mesh.n_cells},), "
                         f"got {np.shape(measure)}")
    return values, "value"


def _colour_by(pc, values, measure, cmap, bad_color, vmin, vmax, log):
    """Map ``values`` onto the faces of collection ``pc`` (non-finite: ``bad_color``;
    ``log`` default: the measures of _QUALITY_LOG spanning more than a decade)."""
    import matplotlib as mpl
    pc.set_cmap(_colormap(cmap).with_extremes(bad=_colour("bad_color", bad_color)))
    pc.set_array(np.ma.masked_invalid(values))
    finite = values[np.isfinite(values)]
    if finite.size:
        lo = float(finite.min()) if vmin is None else vmin
        hi = float(finite.max()) if vmax is None else vmax
        hi = hi if hi > lo else lo + 1e-12
        if log is None:
            log = measure in _QUALITY_LOG if isinstance(measure, str) else False
            log = log and lo > 0 and hi / lo > 10
        if log and lo > 0:
            pc.set_norm(mpl.colors.LogNorm(lo, hi))
        else:
            pc.set_clim(lo, hi)


def _new_axes(three_d, figsize=(6, 6)):
    # through pyplot when it is available, so the figure shows in notebooks
    try:
        import matplotlib.pyplot as plt
        fig = plt.figure(figsize=figsize)
    except ImportError:  # pragma: no cover
        fig = _new_figure(figsize)
    return fig.add_subplot(projection="3d" if three_d else None)


def _set_3d_limits(ax, pts):
    lo, hi = pts.min(0), pts.max(0)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    try:
        ax.set_box_aspect(hi - lo + (hi == lo))
    except Exception:  # noqa: BLE001 - older matplotlib
        pass


def _plot_in_space(mesh, ax, xyz, polys, owner, folded_polys, n_bad, gid, *, folded, color,
                   linewidth, folded_color, title, measure, cmap, colorbar, facecolor,
                   bad_color="red", vmin=None, vmax=None, log=None, where=""):
    """Polygons in space on a 3D axes: ``polys`` (F, k) node rows of the points
    ``xyz``, polygon f showing cell ``owner[f]`` (its colour: the cell's value of
    ``measure``, or ``facecolor`` / ``folded_color`` for a folded cell), and,
    ``folded``, the ``folded_polys`` of the ``n_bad`` folded cells on top (gid
    :data:`FOLDED_GID`).  What :func:`plot_mesh` draws of a SurfaceMesh (one
    polygon per cell) and of a TetMesh / HexMesh (the faces of
    :func:`volume_faces`)."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection
    if ax is None:
        ax = _new_axes(True, (6.5, 5.5) if measure is not None else (6, 6))
    if not hasattr(ax, "get_zlim"):
        raise ShapeError(f"a {type(mesh).__name__} is drawn in space: it needs a 3D axes "
                         "(projection='3d')")
    if linewidth is None:
        n = len(polys)
        linewidth = 0.5 if n <= 2_000 else 0.25 if n <= 50_000 else 0.1
    label = None
    if measure is not None:
        values, label = _quality_values(mesh, measure)
        pc = Poly3DCollection(xyz[polys], edgecolors=color, linewidths=linewidth)
        _colour_by(pc, values[owner], measure, cmap, bad_color, vmin, vmax, log)
    else:
        from matplotlib.colors import to_rgba
        faces = np.tile(np.asarray(to_rgba(facecolor)), (len(polys), 1))
        if folded and n_bad:
            faces[np.isin(owner, folded_cells(mesh))] = to_rgba(folded_color)
            if mesh.dim == 3:     # see through to the folded cells inside the block
                faces[:, 3] = np.minimum(faces[:, 3], 0.35)
        # the faces of a block shaded by their direction, so its sides tell apart
        pc = Poly3DCollection(xyz[polys], facecolors=faces, edgecolors=color,
                              linewidths=linewidth, shade=mesh.dim == 3)
    pc.set_gid(gid)
    ax.add_collection3d(pc)
    if folded:
        fc = Poly3DCollection(xyz[folded_polys], facecolors=folded_color,
                              edgecolors=folded_color, linewidths=2.5 * linewidth + 0.5,
                              alpha=0.8)
        fc.set_gid(FOLDED_GID)
        fc.set_label(f"folded cells ({n_bad})")
        ax.add_collection3d(fc)
    _set_3d_limits(ax, xyz)
    if measure is not None and colorbar:
        ax.figure.colorbar(pc, ax=ax, label=label, shrink=0.7)
    if title is not None:
        ax.set_title(title)
    elif measure is not None:
        ax.set_title(f"{label}{where}: {mesh.n_cells} cells")
    return ax


def _plot_surface(mesh, ax, **kw):
    """:func:`plot_mesh` of a SurfaceMesh: its cells in space on a 3D axes."""
    xyz = np.asarray(mesh.xyz, dtype=np.float64)
    if xyz.shape[1] < 3:            # pragma: no cover - surfaces are in R^3
        xyz = np.concatenate([xyz, np.zeros((xyz.shape[0], 3 - xyz.shape[1]))], axis=1)
    cells = _polygons(mesh)
    bad = folded_cells(mesh) if kw["folded"] else np.zeros(0, np.int64)
    return _plot_in_space(mesh, ax, xyz, cells, np.arange(mesh.n_cells), cells[bad], bad.size,
                          CELLS_GID, where=" on the surface", **kw)


def _cut_cells(mesh, cut):
    """The cells :func:`volume_faces` keeps for ``cut`` (module docstring of
    :func:`plot_mesh`): all, those before a structured grid surface, or those
    on the negative side of a plane."""
    if cut is None:
        return np.arange(mesh.n_cells)
    if isinstance(cut, (tuple, list)) and len(cut) == 2 and isinstance(cut[0], str):
        axis, index = cut
        if axis not in ("i", "j", "k"):
            raise ShapeError(f"cut=({axis!r}, ...): the index must be 'i', 'j' or 'k'")
        if mesh.shape is None or len(mesh.shape) != 3:
            raise ShapeError(f"cut=({axis!r}, {index!r}) needs a structured HexMesh "
                             "(shape (i*, j*, k*)); cut an unstructured mesh by a plane, "
                             "cut=(point, normal)")
        a = "ijk".index(axis)
        size = mesh.shape[a]
        if isinstance(index, bool) or not isinstance(index, (int, np.integer)) \
                or not 2 <= index <= size:
            raise ShapeError(f"cut=({axis!r}, {index!r}): the grid surface {axis} = const "
                             f"must be an integer in 2..{size} ({axis}* = {size})")
        # cell N(i, j, k) - 1 = (i-1) + (j-1)(i*-1) + (k-1)(i*-1)(j*-1)
        per = [s - 1 for s in mesh.shape]
        r = np.arange(mesh.n_cells)
        pos = (r // int(np.prod(per[:a]))) % per[a] + 1      # the cell's 1-based index
        return r[pos < index]
    try:
        point, normal = (np.asarray(v, dtype=np.float64).reshape(3) for v in cut)
    except (TypeError, ValueError) as exc:
        raise ShapeError(f"cut must be ('i'|'j'|'k', index) or (point, normal) with two "
                         f"3-vectors, got {cut!r}") from exc
    if not np.isfinite(point).all() or not np.isfinite(normal).all() or not normal.any():
        raise ShapeError(f"cut=(point, normal) needs finite vectors and a non-zero normal, "
                         f"got {cut!r}")
    centre = np.asarray(mesh.points, dtype=np.float64)[mesh.cells].mean(axis=1)
    return np.flatnonzero((centre - point) @ normal <= 0)


def volume_faces(mesh: Mesh, cut=None):
    """The faces :func:`plot_mesh` draws of a TetMesh or HexMesh: the boundary
    faces (triangles, quads; outward, in ``mesh.facets`` order) of the cells
    kept by ``cut``, and the cell each face belongs to.

    ``cut=None`` keeps every cell: the boundary surface of the block.
    ``cut=("i", i0)`` (or ``"j"``, ``"k"``; a structured HexMesh, the book's
    1-based index, 2 <= i0 <= i*) keeps the cells between the grid surfaces
    i = 1 and i = i0, so that the grid surface i = i0 shows.  ``cut=(point,
    normal)`` keeps the cells whose centre c has (c - point) . normal <= 0:
    the block clipped by the plane, the faces of the cells it crosses showing.
    Returns ``(faces (F, k) node ids, owner (F,) cell ids)``.
    """
    if not isinstance(mesh, Mesh) or mesh.dim != 3:
        raise ShapeError(f"volume_faces needs a TetMesh or HexMesh, got a "
                         f"{type(mesh).__name__}")
    keep = _cut_cells(mesh, cut)
    nf, kf = mesh.facets.shape
    f = mesh.cells[keep][:, mesh.facets].reshape(-1, kf)
    _, inv, cnt = np.unique(np.sort(f, axis=1), axis=0, return_inverse=True,
                            return_counts=True)
    one = np.flatnonzero(cnt[inv.ravel()] == 1)
    return f[one], keep[one // nf]


def _plot_volume(mesh, ax, cut=None, **kw):
    """:func:`plot_mesh` of a TetMesh / HexMesh: the faces of :func:`volume_faces`."""
    faces, owner = volume_faces(mesh, cut)
    bad = folded_cells(mesh) if kw["folded"] else np.zeros(0, np.int64)
    folded_polys = mesh.cells[bad][:, mesh.facets].reshape(-1, mesh.facets.shape[1])
    return _plot_in_space(mesh, ax, np.asarray(mesh.points, dtype=np.float64), faces, owner,
                          folded_polys, bad.size, FACES_GID, **kw)


def _fill_folded_2d(ax, mesh, folded_color, linewidth):
    """The folded cells of a 2D mesh as one PolyCollection (gid FOLDED_GID)."""
    from matplotlib.collections import PolyCollection
    bad = folded_cells(mesh)
    polys = mesh.points[_polygons(mesh)[bad]]                   # (k, nodes, 2)
    # drawn above the edges with a thick outline: folded cells are often
    # slivers that a fill alone would not show
    pc = PolyCollection(polys, facecolors=folded_color, edgecolors=folded_color,
                        linewidths=2.5 * linewidth + 0.5, alpha=0.8, zorder=3)
    pc.set_gid(FOLDED_GID)
    pc.set_label(f"folded cells ({bad.size})")
    ax.add_collection(pc)


def plot_mesh(mesh: Mesh, ax=None, *, folded: bool = True, color="k", linewidth=None,
              folded_color="red", title=None, measure=None, cmap="viridis",
              colorbar=True, facecolor="0.85", cut=None):
    """Draw the cell edges of ``mesh`` and fill its folded cells.

    Parameters
    ----------
    mesh:
        a QuadMesh or TriMesh (drawn in the plane), a TetMesh or HexMesh (drawn
        on a 3D axes: the boundary faces of the block, or of the part ``cut``
        keeps, as one Poly3DCollection with gid :data:`FACES_GID`, one polygon
        per face of :func:`volume_faces`, in ``facecolor``; faces of folded
        cells in ``folded_color``, and then all faces translucent so that the
        folded cells inside show) or a :class:`~gridjax.surfaces.SurfaceMesh`
        (drawn in space on a 3D axes: its cells as one Poly3DCollection, gid
        :data:`CELLS_GID`, one polygon per cell with the nodes at r(u, v),
        faces in ``facecolor``; the cells folded in the (u, v) plane filled in
        ``folded_color``).  matplotlib draws 3D polygons by depth sorting
        (painter's algorithm), which is right for the convex blocks of these
        pictures and fast enough up to ~10^5 faces; for large or intricate 3D
        grids, pyvista/ParaView (which read the files of :func:`gridjax.io.write`
        as they are) render with a real depth buffer -- gridjax does not depend
        on them.
    cut:
        3D meshes only: which cells to show, :func:`volume_faces` --
        ``("i", i0)`` / ``("j", j0)`` / ``("k", k0)`` for a structured HexMesh
        (the cells up to the grid surface of that 1-based index, which shows),
        or ``(point, normal)`` (the cells whose centre is on the side of the
        plane opposite ``normal``, so the faces of the cells the plane crosses
        show).
    measure:
        colour the cells by a quality measure (a name of
        :data:`gridjax.quality.NAMES`, taken on the surface for a SurfaceMesh,
        or an (m,) array of values), with the colour map ``cmap`` and a colour
        bar unless ``colorbar=False`` (non-finite values in red).  For a planar
        mesh this is :func:`plot_quality`, with the folded cells filled on top;
        for a 3D mesh every face takes its cell's value (names need the 3D
        measures of :mod:`gridjax.quality`; an array of per-cell values, e.g.
        cell data read from a file, always works).
    ax:
        matplotlib axes to draw on; by default a new headless figure is made
        (``ax.figure.savefig(...)`` writes it).
    folded:
        fill the cells with a non-positive corner Jacobian (3.10) in
        ``folded_color``; the collection has gid :data:`FOLDED_GID` and one
        polygon per folded cell (in 3D, each face of a folded cell: four per
        tetrahedron, six per hexahedron, whether ``cut`` keeps the cell or not).
    color, linewidth:
        edge colour and width (the width defaults to a value that keeps large
        meshes readable).
    title:
        axes title.

    Returns the axes.
    """
    _check_drawable(mesh, "plot_mesh")
    _check_ax(ax)
    for k, v in (("folded", folded), ("colorbar", colorbar)):
        flag_arg(k, v)
    _colour("color", color)
    _colour("folded_color", folded_color)
    linewidth = _optional("linewidth", linewidth, lambda k, v: real_arg(k, v, nonneg=True,
                                                                       error=ShapeError))
    style = dict(folded=folded, color=color, linewidth=linewidth, folded_color=folded_color,
                 title=title, measure=measure, cmap=cmap, colorbar=colorbar,
                 facecolor=facecolor)
    if cut is not None and mesh.dim != 3:
        raise ShapeError("cut= selects the cells of a TetMesh or HexMesh; a 2D mesh is "
                         "drawn whole")
    if _is_surface(mesh):
        return _plot_surface(mesh, ax, **style)
    if mesh.dim == 3:
        return _plot_volume(mesh, ax, cut, **style)
    if measure is not None:
        ax = plot_quality(mesh, measure, ax, cmap, colorbar=colorbar, title=title)
        if folded:
            _fill_folded_2d(ax, mesh, folded_color, 0.8 if linewidth is None else linewidth)
        return ax
    if ax is None:
        ax = _new_axes(False)
    if linewidth is None:
        linewidth = 0.8 if mesh.n_cells <= 2_000 else 0.4 if mesh.n_cells <= 50_000 else 0.15
    pts = mesh.points
    from matplotlib.collections import LineCollection
    lc = LineCollection(pts[_edges(mesh)], colors=color, linewidths=linewidth, zorder=2)
    lc.set_gid(EDGES_GID)
    if folded:
        _fill_folded_2d(ax, mesh, folded_color, linewidth)
    ax.add_collection(lc)
    lo, hi = pts.min(0), pts.max(0)
    pad = 0.02 * float(max((hi - lo).max(), 1e-300))
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal")
    if title is not None:
        ax.set_title(title)
    return ax


def compare(before: Mesh, after: Mesh, path, titles=("before", "after"), suptitle=None,
            *, dpi=150, figsize=None):
    """Write a side-by-side PNG of two meshes (e.g. a start grid and the result).

    Each panel shows its mesh with the folded cells (3.10) in red, titled
    ``titles[k]`` followed by the number of cells, of folded cells and of
    simplices (corner triangles for quads) with J <= 0.  Grids on surfaces
    (:class:`~gridjax.surfaces.SurfaceMesh`) and TetMeshes are drawn on 3D
    axes (surfaces in space, folds counted in the (u, v) plane).
    Returns ``path``.
    """
    meshes = (before, after)
    for m in meshes:
        _check_drawable(m, "compare")
    three_d = [m.dim == 3 or _is_surface(m) for m in meshes]
    if three_d[0] != three_d[1]:
        raise ShapeError(f"compare draws two planar meshes or two in space, got a "
                         f"{type(before).__name__} and a {type(after).__name__}")
    three_d = three_d[0]
    if isinstance(titles, str) or not hasattr(titles, "__len__") or len(titles) != 2:
        raise ShapeError(f"titles must be two titles (before, after), got {titles!r:.60}")
    if figsize is not None:
        figsize = _figsize(figsize)
    if figsize is None:
        figsize = (12.0, 6.0)
        if not three_d:   # fit the panels to the meshes' aspect ratio
            pts = np.concatenate([before.points, after.points])
            w, h = np.ptp(pts, axis=0)
            if w > 0 and h > 0:
                figsize = (12.0, float(np.clip(6.0 * h / w + 1.2, 3.0, 12.0)))
    fig = _new_figure(figsize)
    for k, (m, t) in enumerate(zip(meshes, titles)):
        ax = fig.add_subplot(1, 2, k + 1, projection="3d" if three_d else None)
        n_bad = folded_cells(m).size
        n_tri = count_folded(m)
        plot_mesh(m, ax, title=f"{t}\n{m.n_cells} cells, {n_bad} folded cells "
                               f"({n_tri} simplices with J <= 0)")
    if not three_d:   # common limits so the panels are comparable
        axes = fig.axes
        xl = [min(a.get_xlim()[0] for a in axes), max(a.get_xlim()[1] for a in axes)]
        yl = [min(a.get_ylim()[0] for a in axes), max(a.get_ylim()[1] for a in axes)]
        for a in axes:
            a.set_xlim(xl)
            a.set_ylim(yl)
    if suptitle is not None:
        fig.suptitle(suptitle)
    _save(fig, path, dpi)
    return path


#: history series plotted by :func:`plot_history`: (label, accepted keys, y scale)
_SERIES = (
    ("energy", ("energy", "E"), "log"),
    ("residual", ("residual", "res", "grad_norm"), "log"),
    ("min J", ("min_J", "min_jacobian", "minJ", "min J", "jmin"), "symlog"),
    ("tau", ("tau", "step"), "log"),
    ("eps", ("eps",), "log"),
    ("folded", ("folded", "n_folded"), "count"),
)


def plot_history(history: dict, path, *, title=None, dpi=120):
    """Plot solver history against the iteration number into a PNG.

    ``history`` is a dict of 1D arrays (e.g. ``OptimizeResult.history`` or
    :attr:`gridjax.fd.FDResult.history`) or a result holding one; the series energy, residual, min J,
    tau, eps (the untangling regularisation) and folded are plotted when
    present (missing keys are skipped; ``min_jacobian`` and ``min_J`` both name
    min J).
    Energy, residual and tau use a log scale when they are positive; min J a
    symmetric log scale when it changes sign; the fold count a linear scale
    (symmetric log above 100).  Non-finite entries are left out.  An
    ``iteration`` entry, when present, gives the x values.  Returns ``path``.
    """
    if isinstance(getattr(history, "history", None), dict):   # a solver's result
        history = history.history
    if not isinstance(history, dict):
        raise ShapeError(f"history must be a dict of arrays (or a result with .history), "
                         f"got {type(history).__name__}")
    series = []
    for label, keys, scale in _SERIES:
        for key in keys:
            if key in history and history[key] is not None:
                try:
                    y = np.asarray(history[key], dtype=np.float64).reshape(-1)
                except (TypeError, ValueError):
                    raise ShapeError(f"history[{key!r}] must be numbers, got "
                                     f"{type(history[key]).__name__}") from None
                if y.size and np.isfinite(y).any():
                    series.append((label, y, scale))
                break
    if not series:
        raise ShapeError("plot_history: none of the keys energy, residual, min_J, tau, "
                         f"folded holds data (got keys {sorted(history)})")
    xs_all = history.get("iteration")
    fig = _new_figure((7, 1.9 * len(series) + 0.6))
    axes = fig.subplots(len(series), 1, sharex=True, squeeze=False)[:, 0]
    for ax, (label, y, scale) in zip(axes, series):
        x = (np.asarray(xs_all, dtype=np.float64).reshape(-1)
             if xs_all is not None and len(xs_all) == y.size else np.arange(1, y.size + 1))
        ok = np.isfinite(y)
        x, y = x[ok], y[ok]
        if scale == "count":
            ax.step(x, y, where="post")
            if y.max() > 100:
                ax.set_yscale("symlog", linthresh=1.0)
        else:
            ax.plot(x, y, lw=1.2)
            if scale == "log" and (y > 0).all():
                ax.set_yscale("log")
            elif scale == "symlog":
                if (y > 0).all() and y.max() / y.min() > 100:
                    ax.set_yscale("log")
                elif (y <= 0).any() and (y > 0).any():
                    ax.axhline(0.0, color="r", lw=0.6)
                    nz = np.abs(y[y != 0])
                    lt = float(nz.min()) if nz.size else 1.0
                    ax.set_yscale("symlog", linthresh=max(lt, 1e-300))
        ax.set_ylabel(label)
        ax.grid(True, which="both", alpha=0.3)
    axes[-1].set_xlabel("iteration")
    if title is not None:
        fig.suptitle(title)
    _save(fig, path, dpi)
    return path


# -- quality measures (gridjax.quality) ----------------------------------------
#: gid of the collection of cells coloured by :func:`plot_quality`
QUALITY_GID = "gridjax-quality"

_QUALITY_LABELS = {
    "min_angle": "min angle (deg)", "max_angle": "max angle (deg)",
    "shape": "shape 1/e (9.2)", "aspect_ratio": "aspect ratio (8.4.1)",
    "skewness": "skewness (8.4.2)", "orthogonality": "orthogonality max|cos| (8.4.3)",
    "conformality": "conformality (8.4.4)", "warping": "warping (8.4.5)",
    "size_ratio": "neighbour size ratio (1.1)",
}


#: measures in [1, inf) drawn on a log scale when they span more than a decade
_QUALITY_LOG = ("aspect_ratio", "conformality", "size_ratio")


def plot_quality(mesh: Mesh, measure="shape", ax=None, cmap="viridis", *, vmin=None,
                 vmax=None, log=None, edges=True, colorbar=True, bad_color="red",
                 title=None):
    """Fill every cell of a 2D mesh with the colour of a quality measure (a
    :class:`~gridjax.surfaces.SurfaceMesh`: in space, on a 3D axes, the measure
    taken on the surface; a TetMesh / HexMesh: its boundary faces on a 3D axes,
    each in the colour of its cell, as :func:`plot_mesh` with ``measure=``;
    the collection has the gid :data:`QUALITY_GID`).

    ``measure`` is a name from :data:`gridjax.quality.NAMES` (default ``"shape"``,
    the 1/e of 9.2) or an (m,) array of per-cell values.  Non-finite values (the
    +inf conformality of folded cells) are drawn in ``bad_color``.  A colour bar
    is added (``colorbar=False`` leaves it out); ``edges`` draws the cell edges
    thinly on top.  ``log`` (default: for aspect ratio, conformality and size
    ratio when they span more than a decade) uses a logarithmic colour scale.
    The cell collection has gid :data:`QUALITY_GID` (restyle it with
    ``set_cmap``, ``set_clim``, ``set_norm``, ...).  Returns the axes.
    """
    from matplotlib.collections import PolyCollection

    from . import quality
    _check_ax(ax)
    _colormap(cmap)
    _colour("bad_color", bad_color)
    vmin, vmax = (_optional(k, v, lambda k, v: float(real_arg(k, v, error=ShapeError)))
                  for k, v in (("vmin", vmin), ("vmax", vmax)))
    log = _optional("log", log, flag_arg)
    for k, v in (("edges", edges), ("colorbar", colorbar)):
        flag_arg(k, v)
    if isinstance(mesh, Mesh) and mesh.dim == 3:    # a measure name is checked when taken
        draw = _plot_volume
    else:
        quality._check(mesh)
        draw = _plot_surface if _is_surface(mesh) else None
    if draw is not None:
        ax = draw(mesh, ax, folded=False, color="k" if edges else "none",
                  linewidth=None, folded_color="red", title=title,
                  measure=measure, cmap=cmap, colorbar=colorbar, facecolor=None,
                  bad_color=bad_color, vmin=vmin, vmax=vmax, log=log)
        ax.collections[-1].set_gid(QUALITY_GID)
        return ax
    values, label = _quality_values(mesh, measure)
    if ax is None:
        ax = _new_axes(False, (6.5, 5.5))
    pc = PolyCollection(mesh.points[_polygons(mesh)], edgecolors="none")
    _colour_by(pc, values, measure, cmap, bad_color, vmin, vmax, log)
    pc.set_gid(QUALITY_GID)
    ax.add_collection(pc)
    if edges:
        plot_mesh(mesh, ax, folded=False, color="k",
                  linewidth=0.3 if mesh.n_cells <= 2_000 else 0.1)
    else:
        lo_, hi_ = mesh.points.min(0), mesh.points.max(0)
        ax.set_xlim(lo_[0], hi_[0])
        ax.set_ylim(lo_[1], hi_[1])
        ax.set_aspect("equal")
    if colorbar:
        ax.figure.colorbar(pc, ax=ax, label=label)
    ax.set_title(title if title is not None else f"{label}: {mesh.n_cells} cells")
    return ax


def plot_quality_histogram(mesh: Mesh, measures=None, path=None, *, bins=40, dpi=120,
                           ncols=None):
    """Histograms of quality measures, one panel per measure.

    ``measures``: names from :data:`gridjax.quality.NAMES` (default: all that
    the cell type has; tetrahedra and hexahedra: the names of
    :mod:`gridjax.quality3d`, ideals from its ``IDEAL``).  Each panel shows the
    finite values, a dashed line at the ideal value, and the number of infinite
    values (folded cells) in its title.
    Writes a PNG when ``path`` is given.  Returns the
    :class:`~matplotlib.figure.Figure` (``fig.axes`` are the panels).
    """
    from . import quality
    ms = quality.measures(mesh, measures)        # checks the mesh (2D, surface or 3D)
    ideal_of = quality.IDEAL
    if mesh.dim == 3:
        from .quality3d import IDEAL as ideal_of
    k = 0 if mesh.cell_type in ("quad", "hexahedron") else 1
    n = len(ms)
    if n == 0:
        raise ShapeError("measures must name at least one measure, got none")
    bins = count_arg("bins", bins, least=1, most=10 ** 4, error=ShapeError)
    ncols = min(n, 4) if ncols is None else count_arg("ncols", ncols, least=1, most=100,
                                                       error=ShapeError)
    nrows = -(-n // ncols)
    fig = _new_figure((3.2 * ncols, 2.6 * nrows + 0.6))
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
    for ax, (name, v) in zip(axes, ms.items()):
        ok = np.isfinite(v)
        f = v[ok]
        if f.size:
            lo, hi = float(f.min()), float(f.max())
            if name in _QUALITY_LOG and lo > 0 and hi / lo > 10:
                ax.hist(f, bins=np.geomspace(lo, hi, bins + 1), color="tab:blue")
                ax.set_xscale("log")
            else:
                # values equal up to rounding (a uniform grid): one bin around them
                flat = not hi - lo > 1e-9 * max(abs(lo), abs(hi))
                ax.hist(f, bins=bins, range=(lo - 0.5, lo + 0.5) if flat else (lo, hi),
                        color="tab:blue")
        ideals = ideal_of.get(name, (None, None))
        ideals = set(ideals) if mesh.cell_type == "mixed" else {ideals[k]}
        for ideal in ideals - {None}:        # a mixed mesh: the quad and triangle ideals
            ax.axvline(ideal, color="k", ls="--", lw=0.8)
        t = _QUALITY_LABELS.get(name, name) if mesh.dim == 2 else name
        if (~ok).any():
            t += f"\n({int((~ok).sum())} infinite)"
        ax.set_title(t, fontsize=9)
        ax.set_ylabel("cells", fontsize=8)
        ax.tick_params(labelsize=8)
    for ax in axes[n:]:
        ax.set_visible(False)
    fig.suptitle(f"{mesh.n_cells} {mesh.cell_type} cells, "
                 f"{folded_cells(mesh).size} folded")
    if path is not None:
        _save(fig, path, dpi)
    return fig


__all__ += ["plot_quality", "plot_quality_histogram", "QUALITY_GID"]


# -- the barrier surface of Fig. 4.2 -------------------------------------------
#: gid of the colour mesh of energy values drawn by :func:`barrier_surface`
BARRIER_GID = "gridjax-barrier"


def fig42_mesh():
    """The 3 x 3 grid of Fig. 4.2: one movable node (id 4, the centre) whose set of
    convex grids D is the unit square with corners at the mid-side nodes (2,1),
    (3,2), (2,3), (1,2) -- the uniform grid of a square rotated by 45 degrees."""
    from .mesh import QuadMesh
    s = np.linspace(-0.5, 0.5, 3)
    g = np.stack(np.meshgrid(s, s, indexing="ij"), -1) * np.sqrt(2.0)
    c = np.cos(np.pi / 4)
    g = g @ np.array([[c, -c], [c, c]]).T + 0.5
    g[1, 1] = (0.5, 0.5)
    return QuadMesh.structured(g)


def _check_node(mesh, node):
    node = count_arg("node", node, least=0, error=ShapeError)
    if not 0 <= node < mesh.n_nodes:
        raise ShapeError(f"node {node} does not exist (the mesh has nodes "
                         f"0..{mesh.n_nodes - 1})")
    return node


def barrier_values(mesh: Mesh, node: int, xs, ys, functional=None) -> np.ndarray:
    """The discrete functional I^h with node ``node`` moved to every (xs[i], ys[j]):
    an (len(ys), len(xs)) array (rows = y), +inf where the grid is folded (the
    barrier, Theorem 4.1) -- the values of Fig. 4.2.  One jitted, vmapped call
    of :func:`gridjax.assemble.energy` (the library's energy, active simplices)."""
    import jax
    import jax.numpy as jnp

    from . import assemble as asm
    from . import functionals as F
    if not isinstance(mesh, Mesh):
        raise ShapeError(f"barrier_values expects a gridjax Mesh, got {type(mesh).__name__}")
    if mesh.dim != 2:
        raise ShapeError(f"barrier_values needs a 2D mesh, got dim {mesh.dim}")
    node = _check_node(mesh, node)
    from .solvers.api import resolve_functional
    prob, spec = asm.build(mesh, resolve_functional(functional))
    xs = real_array("xs", xs, finite=True).reshape(-1)
    ys = real_array("ys", ys, finite=True).reshape(-1)
    X, Y = np.meshgrid(xs, ys)
    P = jnp.asarray(np.stack([X.ravel(), Y.ravel()], 1))
    x0 = jnp.asarray(mesh.points)

    @jax.jit
    def energies(P):
        return jax.vmap(lambda p: asm.energy(x0.at[node].set(p), prob, spec))(P)

    E = np.asarray(energies(P)).reshape(X.shape)
    return np.where(np.isfinite(E), E, np.inf)


def barrier_surface(mesh: Mesh | None = None, node: int | None = None, functional=None,
                    *, n: int = 51, extent=None, path=None, levels: int = 20,
                    zmax: float | None = None, dpi: int = 120):
    """Fig. 4.2: the functional as a function of one node's position.

    With no arguments: the 3 x 3 grid of Fig. 4.2 (:func:`fig42_mesh`), whose set
    of convex grids D is the unit square, and the harmonic functional (4.12)
    sampled on an n x n grid of positions of the centre node.  Panel (a): the
    values on D (colour, log scale, gid :data:`BARRIER_GID`; positions outside D,
    where the barrier is +inf, are masked), their contours, the boundary of D in
    red and the grid's other cells; panel (b): the same values as a surface,
    cut at ``zmax`` (default: 4x the minimum) so that the infinite wall at the
    boundary of D shows.

    ``mesh``/``node``: any 2D mesh and the id of the node to move (default: its
    only movable node); ``extent`` (xmin, xmax, ymin, ymax) defaults to the
    bounding box of the cells around the node.  Writes a PNG when ``path`` is
    given.  Returns ``(fig, (ax_contours, ax_surface))``.
    """
    if mesh is None:
        mesh = fig42_mesh()
        if extent is None:            # D = the unit square, and a margin outside it
            extent = (-0.06, 1.06, -0.06, 1.06)
    if not isinstance(mesh, Mesh) or mesh.dim != 2:
        raise ShapeError(f"barrier_surface needs a 2D gridjax Mesh, got {type(mesh).__name__}"
                         + (f" in {mesh.dim}D" if isinstance(mesh, Mesh) else ""))
    n = count_arg("n", n, least=2, most=2000, error=ShapeError)
    levels = count_arg("levels", levels, least=1, most=1000, error=ShapeError)
    if zmax is not None:
        zmax = float(real_arg("zmax", zmax, error=ShapeError))
    if extent is not None:
        e = real_array("extent", extent, finite=True)
        if e.shape != (4,) or not (e[0] < e[1] and e[2] < e[3]):
            raise ShapeError(f"extent must be (xmin, xmax, ymin, ymax) with xmin < xmax and "
                             f"ymin < ymax, got {extent!r:.80}")
        extent = tuple(float(v) for v in e)
    if node is None:
        mov = np.flatnonzero(mesh.movable)
        if mov.size != 1:
            raise ShapeError(f"the mesh has {mov.size} movable nodes: pass node=")
        node = int(mov[0])
    node = _check_node(mesh, node)
    poly = _polygons(mesh)
    around = np.unique(poly[(poly == node).any(axis=1)])
    if extent is None:
        lo, hi = mesh.points[around].min(0), mesh.points[around].max(0)
        pad = 0.02 * float((hi - lo).max())
        extent = (lo[0] - pad, hi[0] + pad, lo[1] - pad, hi[1] + pad)
    xs = np.linspace(extent[0], extent[1], n)
    ys = np.linspace(extent[2], extent[3], n)
    E = barrier_values(mesh, node, xs, ys, functional)
    inside = np.isfinite(E)
    X, Y = np.meshgrid(xs, ys)
    Zm = np.ma.masked_invalid(E)
    fig = _new_figure((11.0, 5.0))
    ax = fig.add_subplot(1, 2, 1)
    if inside.any():
        import matplotlib as mpl
        emin = float(E[inside].min())
        emax = float(E[inside].max())
        qm = ax.pcolormesh(X, Y, Zm, shading="nearest", cmap="viridis",
                           norm=mpl.colors.LogNorm(emin, max(emax, emin * (1 + 1e-12))))
        qm.set_gid(BARRIER_GID)
        fig.colorbar(qm, ax=ax, label="I^h (4.12)")
        if min(emax, 8 * emin) > emin * 1.0005:       # not a flat set of values
            lv = np.geomspace(emin * 1.0005, min(emax, 8 * emin), levels)
            ax.contour(X, Y, Zm, levels=lv, colors="w", linewidths=0.6)
        ax.contour(X, Y, inside.astype(float), levels=[0.5], colors="r", linewidths=1.5)
        k = np.unravel_index(np.argmin(np.where(inside, E, np.inf)), E.shape)
        ax.plot(X[k], Y[k], "w+", ms=10, label="minimum")
    plot_mesh(mesh, ax, folded=False, color="0.4", linewidth=0.8)
    ax.plot(*mesh.points[node], "ko", ms=4)
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    ax.set_title("(a) I^h over the position of the node;\nred: boundary of the "
                 "convex grids D (barrier)", fontsize=9)
    ax3 = fig.add_subplot(1, 2, 2, projection="3d")
    if inside.any():
        cap = 4.0 * emin if zmax is None else zmax
        if not emin < cap <= 1e12 * emin:        # beyond, matplotlib cannot tick the axis
            raise ShapeError(f"zmax = {zmax!r} must be above the minimum {emin:.6g} of I^h "
                             f"and at most 1e12 times it")
        Zs = np.where(inside, np.minimum(E, cap), np.nan)
        ax3.plot_surface(X, Y, Zs, cmap="viridis", rstride=1, cstride=1,
                         linewidth=0, antialiased=False, vmin=emin, vmax=cap)
        ax3.set_zlim(emin, cap)
    ax3.set_xlabel("x")
    ax3.set_ylabel("y")
    ax3.set_title("(b) I^h as a surface (cut at zmax)", fontsize=9)
    if path is not None:
        _save(fig, path, dpi)
    return fig, (ax, ax3)


__all__ += ["barrier_surface", "barrier_values", "fig42_mesh", "BARRIER_GID"]
