"""Discrete functionals: a per-simplex density plus what fills its context.

A :class:`Functional` names a density from :mod:`.densities`, the control
function(s) whose graph-surface metric is frozen at corner nodes (5.3.3), and
the target shapes (9.3)-(9.5).  It knows nothing of solvers; the assembly
(:mod:`gridjax.assemble`) turns it into energy, residual and nodal blocks.

* :func:`harmonic` -- the barrier harmonic functional (4.10)/(4.12);
* :func:`adaptive` -- adaptive-harmonic (5.18)/(5.19), f scaled by c_a;
* :func:`energy_density` -- energy density of the deformation from target
  shapes (9.3), (9.5), (10.5), optionally on the graph surface of f (9.5);
* :func:`shape_size` -- e^+ plus a size term on the control's graph surface:
  refinement in every direction (a spherical front in 3D);
* :func:`custom` -- any density written to the protocol of :mod:`.densities`.

A :class:`Functional` is a JAX pytree: its numbers (``c_a``, ``target``, nodal
control values, ``control_params``, ``params``) are leaves -- data, so new
values reuse the compiled programs and ``jax.grad`` reaches them -- and its
code (density, control callable, flags) is static.
"""
from . import densities, metric  # noqa: F401
from .functional import (METRIC_MODES, REFERENCE, Functional, adaptive,  # noqa: F401
                         custom, energy_density, harmonic, shape_size,
                         target_references)
from . import orthogonal  # noqa: E402  (9.4: targets for orthogonality near the boundary)
from .orthogonal import boundary_orthogonal, orthogonal_targets  # noqa: E402

# ``orthogonalize`` (listed in __all__) runs the solvers, which sit above the
# functionals: it is defined in gridjax/orthogonalize.py and resolved by name on
# first use (``__getattr__`` below and in .orthogonal; tests/test_layers.py).

__all__ = ["Functional", "harmonic", "adaptive", "energy_density", "shape_size", "custom",
           "densities",
           "metric", "target_references", "REFERENCE", "orthogonal",
           "boundary_orthogonal", "orthogonal_targets", "orthogonalize"]



def __getattr__(name):
    # the recipe ``orthogonalize`` resolves in .orthogonal (see there)
    if name == "orthogonalize":
        return orthogonal.orthogonalize
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
