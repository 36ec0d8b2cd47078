"""Re-export of :mod:`gridjax.small` (the small-matrix helpers moved to the lowest
layer so that :mod:`gridjax.cells` can use them without an upward import)."""
from ..small import (adjugate, as_lists, det, dim, mm, to_array, tr_adj,  # noqa: F401
                     trace, transpose)
