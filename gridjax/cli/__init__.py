"""Command line: ``gridjax demo | domains | smooth | untangle | adapt | quality | surface``.

::

    gridjax [--debug] demo [--domain NAME] [--shape I J [K]] [--out DIR] [--max-iter N] [--tol T]
    gridjax [--debug] domains [--shape I J [K]]
    gridjax [--debug] smooth IN OUT [--functional harmonic|energy_density|module:function] [--solver NAME]
                                    [--tol T] [--max-iter N] [--boundary METHOD] [--quiet]
    gridjax [--debug] untangle IN OUT [--no-optimize] [same options as smooth]
    gridjax [--debug] adapt IN OUT --control EXPR [--c-a C] [--no-scale] [smooth's options]
    gridjax [--debug] quality IN [--png PATH] [--json PATH|-] [--map PATH] [--measure NAME]
    gridjax [--debug] surface NAME [--shape I J] [--curvature C] [--out FILE] [--png FILE]
                              [--solver NAME] [--tol T] [--max-iter N] [--quiet]

IN and OUT are mesh files read and written by :mod:`gridjax.io` (meshio: .vtu,
.msh, .vtk, .xdmf, ...), 2D or 3D: ``smooth``, ``untangle`` and ``quality`` take
hexahedral (and tetrahedral) files as they take quads, with the same progress
line and summary (the summary's quality column: the mean ratio of
:mod:`gridjax.quality3d` in 3D; ``--boundary`` other than fixed is 2D only;
``adapt``'s ``--control`` is a function of x, y and, on a 3D mesh, z).  ``demo --domain``
takes the 3D blocks of :mod:`gridjax.domains` too (e.g. ``dented_cube``, whose
TFI folds; ``--shape I J K``, default 9 9 9).  ``surface`` grids a ready-made surface of
:mod:`gridjax.surfaces` (plane, cylinder, sphere_octant, torus, saddle, bump)
with the harmonic functional of 6.2 (``--curvature C``: the metric of 6.3),
prints the quality measures taken on the surface and writes the grid in space
(point data u, v and the quality measures) and a 3D before/after picture.  The iterative commands print one progress line
(stage, iteration, energy, residual, min J, folded simplices) on stderr unless
``--quiet``, and a summary on stdout.

Exit codes: 0 success; 1 the command ran but did not converge, or the mesh is
still folded (``quality``: the mesh has folded cells); 2 bad input (usage,
unreadable file, :class:`gridjax.GridError`); 3 anything unexpected; 4 the
energy became NaN/inf during the run (OUT holds the last finite iterate);
130 interrupted by Ctrl-C (OUT holds the last completed iterate, and with
``--checkpoint`` the checkpoint is saved: ``--resume`` continues it).

``smooth`` and ``adapt`` (block_jacobi) take ``--checkpoint FILE.npz``: the
state is saved atomically every ``--checkpoint-every`` iterations; ``--resume``
continues from it, bit-identically to an uninterrupted run.  Errors
are one line ``gridjax: error: ...`` on stderr; ``--debug`` adds the traceback.
:func:`main` returns the exit code (``python -m gridjax.cli`` and the
``gridjax`` console script exit with it).

The package: :mod:`gridjax.cli.commands` (the parser, the commands, the
``--functional module:function`` loader :func:`load_density`, :func:`main` and
the exit codes), :mod:`gridjax.cli.expressions` (the safe expression language of
``--control``: :func:`parse_expression`, :func:`check_control`) and
:mod:`gridjax.cli.progress` (the progress line, :class:`Progress`).  At module
level these import only the standard library and :mod:`gridjax.errors`; the
commands import jax and the rest of gridjax when they run.
"""
from ..errors import CommandLineError, ExpressionError, GridError  # noqa: F401
from .commands import (EXIT_BAD_INPUT, EXIT_INTERRUPTED, EXIT_NONFINITE,  # noqa: F401
                       EXIT_NOT_CONVERGED, EXIT_OK, EXIT_UNEXPECTED, adapt_cmd, build_parser,
                       SURFACES, demo, domains_cmd, load_density, main, quality_cmd,
                       smooth_cmd, surface_cmd, untangle_cmd)
from .expressions import (ALIASES, CONSTANTS, FUNCTIONS, check_control,  # noqa: F401
                          parse_expression)
from .progress import STAGES, Progress  # noqa: F401
