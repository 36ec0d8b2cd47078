"""Exceptions raised for bad input.

Every error gridjax raises for bad input is a :class:`GridError`; the subclasses
say which kind of input was wrong and the message names the offending cell or
node, so a user can find it in their own data.
"""
import numpy as np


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


class ScaleError(GridError):
    """The mesh's cells are too small or too large for float64 barrier derivatives
    (the second derivative of 1/det J carries det J^3); rescale the coordinates."""


class OrientationError(GridError):
    """Cells have mixed orientation that cannot be repaired by reordering."""


class MeshFileError(GridError):
    """A mesh file could not be parsed (corrupt, truncated or the wrong format)."""


class UnsupportedMeshError(GridError):
    """A mesh file holds something gridjax does not support (yet): mixed cell
    types, higher-order or polyhedral cells, or a 2D cell type in 3D space."""


class NonFiniteEnergyError(NonFiniteError):
    """The energy or residual became NaN/inf during a run (e.g. a control function
    that returns NaN somewhere).  ``.iteration`` is the history row where it
    happened; ``.result`` (set by the solver) is an :class:`OptimizeResult` whose
    mesh is the last iterate with finite coordinates (unfolded if the start was)."""

    def __init__(self, message, *, iteration=None, result=None, state=None):
        super().__init__(message)
        self.iteration, self.result, self.state = iteration, result, state


class CheckpointError(GridError):
    """A checkpoint file cannot be read, or belongs to another input or options."""


class DuplicatePointError(GridError):
    """Two nodes, at least one of them movable, have identical coordinates.

    Not raised by the mesh constructors, which warn (:class:`MeshWarning`): a
    folded TFI start may put two interior nodes on one point, and
    :func:`gridjax.untangle` separates them.  Kept for code that catches it."""


class TopologyError(GridError):
    """The cells do not form a manifold mesh: an edge (face in 3D, node in 1D) is
    shared by more than two cells."""


class ConvergenceWarning(UserWarning):
    """A run stopped at ``max_iter`` before reaching ``tol`` (its ``status`` is
    ``"max_iter"``; the result is the last iterate, unfolded if the start was)."""


class MeshWarning(UserWarning):
    """Valid but suspicious input (e.g. a mesh of several disconnected pieces)."""


# -- raised by one module each (and re-exported there under the same name) ----

class MeshFileNotFoundError(FileNotFoundError, MeshFileError):
    """The mesh file does not exist (both a ``FileNotFoundError`` and a
    :class:`MeshFileError`); :mod:`gridjax.io`."""


class MeshWriteError(OSError, MeshFileError):
    """The operating system refused to write a mesh file (permissions, a full
    disk, a name too long, ...); an ``OSError`` with its ``errno`` and a
    :class:`MeshFileError` whose message names the user's path; :mod:`gridjax.io`."""


class UnknownNameError(GridError, KeyError):
    """No built-in domain, region file or water body of that name;
    :mod:`gridjax.domains`."""

    __str__ = Exception.__str__


class UnknownMethodError(GridError):
    """An unknown boundary method name; :mod:`gridjax.boundary`."""


class UnsupportedBoundaryError(BoundaryError):
    """A boundary method or spec that exists but does not run on this mesh (the
    Appendix's "oned", "constrained" and "parametric" on a 3D mesh);
    :mod:`gridjax.boundary`."""


class ParameterError(GridError):
    """A scalar parameter is out of range: of a 1D grid function (n, a, b, c_a, ...;
    :mod:`gridjax.oned`) or of a surface or curve (a radius, a node count;
    :mod:`gridjax.surfaces`)."""


class OptionError(GridError, TypeError):
    """An unknown keyword option, or a call that does not fit the signature,
    named (also a TypeError, as Python raises for such calls)."""


class WeightError(GridError):
    """An equidistribution weight is negative or has no positive integral;
    :mod:`gridjax.oned`."""


class NonConvexCellError(FoldedMeshError):
    """A cell is not strictly convex (some corner Jacobian J_k <= 0): the
    isoparametric formulas of 11.1 do not apply; :mod:`gridjax.fem`."""


class FEMParameterError(GridError):
    """An FEM option (scheme, quadrature, samples) is not one of the allowed values;
    :mod:`gridjax.fem`."""


class CommandLineError(GridError):
    """A command-line argument is invalid (an option value, an input or output path);
    :mod:`gridjax.cli`."""


class ExpressionError(CommandLineError):
    """A ``--control`` expression does not parse, uses a name that is not allowed,
    or does not evaluate to finite nodal values; :mod:`gridjax.cli`."""


class BathymetryError(GridError):
    """A depth raster that cannot be used (not square, a depth not finite or not
    > 0) or bad synthetic-depth parameters; :mod:`gridjax.apps.bathymetry`."""


class LakeError(GridError):
    """Bad input to the lake model of chapter 13 (time step, wind, latitude,
    depth at a node); :mod:`gridjax.apps.lake`."""


def real_array(what, a, *, finite=False):
    """``a`` as a float64 NumPy array, or a ShapeError naming ``what``: complex
    values are refused (NumPy would keep only their real part), and so are
    strings and other objects that are not numbers.  ``finite``: a NaN or an
    infinity is a :class:`NonFiniteError` naming ``what`` and its first index."""
    try:
        arr = np.asarray(a)
    except (ValueError, TypeError) as e:       # ragged nesting
        raise ShapeError(f"{what} must be an array of real numbers ({e})") from None
    if np.iscomplexobj(arr):
        raise ShapeError(f"{what} must be real, got complex values ({arr.dtype})")
    if arr.dtype.kind not in "biuf":
        raise ShapeError(f"{what} must be real numbers, got {type(a).__name__} "
                         f"{a!r:.60}" if arr.dtype.kind in "OSU" else
                         f"{what} must be real numbers, got dtype {arr.dtype}")
    arr = arr.astype(np.float64)
    if finite and not np.isfinite(arr).all():
        k = tuple(int(i) for i in np.argwhere(~np.isfinite(arr))[0])
        raise NonFiniteError(f"{what}{list(k) if k else ''} is {arr[k]} (not finite)")
    return arr


def real_arg(name, v, *, positive=False, nonneg=False, error=None):
    """A real scalar parameter ``name`` (``positive``: > 0, a size; ``nonneg``:
    >= 0), returned as given: ``error`` (default :class:`ParameterError`) unless a
    real number -- a bool, a string such as ``"0.3"``, a complex number or an
    array is not --, :class:`NonFiniteError` for NaN/inf.  A JAX tracer (inside
    ``jit``/``grad``) passes unchecked: its value is unknown."""
    import math
    import numbers
    import sys
    error = ParameterError if error is None else error
    jax = sys.modules.get("jax")           # not imported here: errors is imported first
    if jax is not None and isinstance(v, jax.core.Tracer):
        return v
    real = isinstance(v, numbers.Real) and not isinstance(v, (bool, np.bool_))
    if not real and hasattr(v, "ndim") and hasattr(v, "dtype"):    # a 0-d NumPy/JAX array
        real = v.ndim == 0 and np.dtype(v.dtype).kind in "iuf"
    if not real:
        raise error(f"{name} must be a real number, got {v!r}")
    try:
        a = float(v)
    except OverflowError:                                    # an int beyond float64
        a = float("inf")
    if not math.isfinite(a):
        raise NonFiniteError(f"{name} must be finite, got {v!r}")
    if positive and not a > 0:
        raise error(f"{name} must be > 0, got {v!r}")
    if nonneg and not a >= 0:
        raise error(f"{name} must be >= 0, got {v!r}")
    return v


def choice_arg(name, v, choices, error=None):
    """``v`` if it is one of the strings ``choices``, else ``error`` (default
    :class:`OptionError`) naming ``name`` and the choices (an array or a list
    is refused here, not by an ambiguous ``v in choices``)."""
    if not isinstance(v, str) or v not in choices:
        raise (OptionError if error is None else error)(
            f"{name} must be one of {', '.join(map(repr, choices))}, got {v!r:.80}")
    return v


def flag_arg(name, v):
    """``v`` as a bool, or an :class:`OptionError` naming ``name`` unless it is
    True or False (a truthy string such as ``"no"`` or a 0/1 is not a flag)."""
    if not (isinstance(v, (bool, np.bool_)) or (
            getattr(v, "shape", None) == () and getattr(v, "dtype", None) == np.bool_)):
        raise OptionError(f"{name} must be True or False, got {v!r}")
    return bool(v)


def count_arg(name, n, least=2, error=None, most=None):
    """``n`` as an int: an integer (not a bool, not a float: 2.5 is an error, not
    2) >= ``least`` (and <= ``most`` if given), else ``error`` (default
    :class:`ParameterError`) naming ``name``."""
    import operator
    error = ParameterError if error is None else error
    if isinstance(n, (bool, np.bool_)) or np.asarray(n).dtype == np.bool_:
        raise error(f"{name} must be an integer, got {n!r}")
    try:
        n = operator.index(n)            # ints, NumPy/JAX integer scalars and 0-d arrays
    except TypeError:
        raise error(f"{name} must be an integer, got {n!r}") from None
    if n < least:
        raise error(f"{name} must be >= {least}, got {n!r}")
    if most is not None and n > most:
        raise error(f"{name} must be <= {most}, got {n!r}")
    return int(n)


def user_stacklevel() -> int:
    """warnings' stacklevel of the first caller outside the gridjax package (the
    entry points reach a warning at different depths)."""
    import os
    import sys
    root = os.path.dirname(os.path.abspath(__file__))
    f, level = sys._getframe(1), 1
    while f is not None and os.path.abspath(f.f_code.co_filename).startswith(root + os.sep):
        f, level = f.f_back, level + 1
    return level
