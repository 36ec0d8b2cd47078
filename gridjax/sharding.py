"""Running the assembly and the solvers with the mesh sharded over devices.

Nodes and simplices are partitioned along their first axis over a 1D device
mesh with ``jax.sharding.NamedSharding``; the jitted kernels are unchanged:
XLA's SPMD partitioner turns the gathers of vertex coordinates and the
``segment_sum`` scatter-adds into the collectives that exchange halo data.
There is no message passing of our own, so the same code runs on several
hosts once ``jax.distributed.initialize()`` has been called (``jax.devices()``
then lists every host's devices).

Arrays are padded to a multiple of the device count: extra nodes are fixed
copies that no simplex uses, extra simplices are weight-0 copies of a real one
(finite energy, zero contribution).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh as DeviceMesh
from jax.sharding import NamedSharding, PartitionSpec

from .assemble import Problem
from .errors import GridError


def to_host(a) -> np.ndarray:
    """A NumPy copy of ``a``; an array sharded over the devices of several
    processes (after ``jax.distributed.initialize()``) is gathered from all of
    them first -- a collective: every process makes the same call."""
    if isinstance(a, jax.Array) and not (a.is_fully_addressable or a.is_fully_replicated):
        from jax.experimental import multihost_utils
        return np.asarray(multihost_utils.process_allgather(a, tiled=True))
    return np.asarray(a)


def _pad_rows(a, total, fill_rows):
    a = np.asarray(a)
    extra = total - a.shape[0]
    if extra <= 0:
        return a
    return np.concatenate([a, np.broadcast_to(fill_rows, (extra,) + a.shape[1:])])


def pad_problem(x, prob: Problem, k: int):
    """Pad nodes and simplices to multiples of k; returns (x, prob, n_real)."""
    n = x.shape[0]
    n_tot = -(-(n + 1) // k) * k              # at least one dummy node
    dummy = n                                  # first padded node
    xp = _pad_rows(x, n_tot, np.asarray(x)[0])
    mov = _pad_rows(prob.movable, n_tot, False)
    S = prob.nodes.shape[0]
    S_tot = -(-S // k) * k
    nodes = _pad_rows(prob.nodes, S_tot, np.asarray(prob.nodes)[0])
    weight = _pad_rows(prob.weight, S_tot, 0.0)
    mnodes = _pad_rows(prob.metric_nodes, S_tot, np.asarray(prob.metric_nodes)[0])
    cinv = None if prob.cinv is None else _pad_rows(prob.cinv, S_tot, np.asarray(prob.cinv)[0])
    Sd = prob.deriv_nodes.shape[0]
    Sd_tot = -(-Sd // k) * k
    # padded derivative simplices give their (finite) contribution to the dummy node
    dnodes = _pad_rows(prob.deriv_nodes, Sd_tot, np.asarray(prob.deriv_nodes)[0])
    downers = _pad_rows(prob.deriv_owners, Sd_tot, dummy)
    fv = _pad_rows(prob.fvals, n_tot, 0.0)
    out = prob._replace(nodes=nodes, weight=weight, metric_nodes=mnodes, cinv=cinv,
                        deriv_nodes=dnodes, deriv_owners=downers, movable=mov, fvals=fv)
    return xp, out, n


def check_devices(devices) -> list:
    """``devices`` as a list of distinct ``jax.Device`` objects (all of
    ``jax.devices()`` for None); anything else is a :class:`GridError`."""
    if devices is None:
        return list(jax.devices())
    if isinstance(devices, (str, bytes)) or not hasattr(devices, "__iter__"):
        raise GridError(f"devices must be a sequence of jax devices (e.g. jax.devices()), "
                        f"got {type(devices).__name__} {devices!r}")
    devices = list(devices)
    for k, dev in enumerate(devices):
        if not isinstance(dev, jax.Device):
            raise GridError(f"devices[{k}] is {type(dev).__name__} {dev!r}, not a jax device; "
                            "pass devices from jax.devices() (or jax.local_devices())")
    if not devices:
        raise GridError("devices is empty; pass e.g. jax.devices()")
    if len(set(devices)) < len(devices):
        raise GridError(f"devices lists a device twice: {devices}")
    return devices


def shard(x, prob: Problem, devices=None):
    """Pad and place x and the problem arrays row-sharded over ``devices``."""
    devices = check_devices(devices)
    k = len(devices)
    xp, pp, n = pad_problem(np.asarray(x), prob, k)
    mesh = DeviceMesh(np.array(devices), ("shard",))

    def put(a):
        if a is None:
            return None
        a = jnp.asarray(a)
        if a.ndim == 0:
            return jax.device_put(a, NamedSharding(mesh, PartitionSpec()))
        return jax.device_put(a, NamedSharding(mesh, PartitionSpec("shard")))

    rows = ("nodes", "weight", "cinv", "metric_nodes", "deriv_nodes", "deriv_owners",
            "movable", "fvals")
    pp = pp._replace(**{f: put(getattr(pp, f)) for f in rows},
                     c=jax.device_put(jnp.asarray(pp.c), NamedSharding(mesh, PartitionSpec())),
                     h=put(pp.h))
    return put(xp), pp, n
