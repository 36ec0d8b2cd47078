"""Run in a subprocess with XLA_FLAGS=--xla_force_host_platform_device_count=4."""
import json
import sys

import jax
import jax.numpy as jnp
import numpy as np

import gridjax as gj
from gridjax import assemble as asm
from gridjax import sharding

assert len(jax.devices()) == 4, jax.devices()
out = {}
m = gj.domains.structured("horseshoe", (21, 21))
for name, fn in [("harmonic", gj.functionals.harmonic()),
                 ("adaptive", gj.functionals.adaptive(lambda x: jnp.tanh(3 * x[:, 1]), c_a=0.3))]:
    prob, spec = asm.build(m, fn)
    x = jnp.asarray(m.points)
    f = jax.jit(lambda x, p: asm.energy_residual_blocks(x, p, spec, asm.nodal_metric(x, p, spec)))
    E1, R1, B1 = f(x, prob)
    xs, ps, n = sharding.shard(x, prob)
    E2, R2, B2 = f(xs, ps)
    out[name + "_assembly"] = max(abs(float(E1 - E2)) / abs(float(E1)),
                                  float(jnp.abs(R1 - R2[:n]).max() / jnp.abs(R1).max()),
                                  float(jnp.abs(B1 - B2[:n]).max() / jnp.abs(B1).max()))
    out[name + "_sharded_kind"] = str(R2.sharding)
a = gj.optimize(m, max_iter=40)
b = gj.optimize(m, max_iter=40, devices=jax.devices())
out["block_jacobi_40"] = float(np.abs(a.mesh.points - b.mesh.points).max())
a = gj.optimize(m, solver="newton", tol=1e-12)
b = gj.optimize(m, solver="newton", tol=1e-12, devices=jax.devices())
out["newton_converged"] = float(np.abs(a.mesh.points - b.mesh.points).max())
out["converged"] = bool(a.converged and b.converged)
json.dump(out, sys.stdout)
