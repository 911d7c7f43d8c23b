"""Device meshes and shardings for data parallelism (JAX's own `jax.sharding`).

Everything in `cia_jax.parallel` runs on a one-axis `jax.sharding.Mesh` (axis name `"data"`
by default): a batch (TS-CEM candidates, training pairs, trajectories) is split along its
leading axis over the mesh's devices, everything else (parameters, optimiser state, the
search distribution, the demonstration embeddings) is replicated. A mesh of one device is a
valid mesh, so the same code runs unchanged on one GPU or the CPU.

Several hosts: call `initialize_distributed()` first, in every process, before anything
touches a device; `jax.devices()` then lists the devices of all hosts and `make_mesh()`
spans them. It is a no-op unless arguments or the environment ask for it (see there).
`replicate` / `shard_batch` then expect every process to pass the same full host value (as
`jax.device_put` does); data too large for that would go through
`jax.make_array_from_process_local_data` instead (not needed so far: the training sets and
the TS-CEM candidates are small, and are drawn from keys every process holds). The
multi-host path is untested here (one host is all that was available).

Testing on the CPU: `XLA_FLAGS=--xla_force_host_platform_device_count=8` (set before jax is
imported) gives eight CPU devices.
"""

from __future__ import annotations

import os
from collections.abc import Sequence

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

DATA = "data"


def make_mesh(
    n_devices: int | None = None, axis: str = DATA, devices: Sequence[jax.Device] | None = None
) -> Mesh:
    """A one-axis mesh over the first `n_devices` of `devices` (default `jax.devices()`).

    Args:
      n_devices: devices in the mesh; `None` takes all of them.
      axis: the mesh axis name (the batch axis of the sharded functions).
      devices: the devices to pick from (all processes' devices by default).

    Raises:
      ValueError: `n_devices` is not in `[1, len(devices)]`.
    """
    devs = list(jax.devices() if devices is None else devices)
    n = len(devs) if n_devices is None else int(n_devices)
    if not 1 <= n <= len(devs):
        raise ValueError(f"make_mesh: n_devices must be in [1, {len(devs)}], got {n_devices}")
    return Mesh(np.asarray(devs[:n]), (axis,))


def mesh_axis(mesh: Mesh) -> str:
    """The single axis name of a one-axis mesh (raises for a mesh with several axes)."""
    if len(mesh.axis_names) != 1:
        raise ValueError(f"cia_jax.parallel: expected a one-axis mesh, got axes {mesh.axis_names}")
    return mesh.axis_names[0]


def replicated(mesh: Mesh) -> NamedSharding:
    """Sharding that keeps a full copy of an array on every device of `mesh`."""
    return NamedSharding(mesh, P())


def batch_sharding(mesh: Mesh, axis: str | None = None) -> NamedSharding:
    """Sharding that splits the leading axis of an array over the mesh axis `axis`."""
    return NamedSharding(mesh, P(axis or mesh_axis(mesh)))


def check_divisible(n: int, mesh: Mesh, what: str) -> int:
    """`n // mesh.size`; raises a one-line error naming `what` when it does not divide."""
    if n % mesh.size:
        raise ValueError(f"{what}: {n} is not divisible by the {mesh.size} devices of the mesh")
    return n // mesh.size


def replicate(tree, mesh: Mesh):
    """`tree` with every array leaf placed, whole, on every device of `mesh`."""
    return jax.device_put(tree, replicated(mesh))


def shard_batch(tree, mesh: Mesh, axis: str | None = None):
    """`tree` with every array leaf split along its leading axis over the mesh axis.

    Raises:
      ValueError: a leading axis is not divisible by the number of devices.
    """
    for leaf in jax.tree.leaves(tree):
        check_divisible(int(np.shape(leaf)[0]), mesh, "shard_batch leading axis")
    return jax.device_put(tree, batch_sharding(mesh, axis))


def initialize_distributed(
    coordinator_address: str | None = None,
    num_processes: int | None = None,
    process_id: int | None = None,
    environ=None,
) -> bool:
    """`jax.distributed.initialize` for several hosts, only when asked for; returns whether
    it was called.

    It is called when any argument is given, or when the environment names a coordinator
    (`JAX_COORDINATOR_ADDRESS`, read by JAX itself together with `JAX_NUM_PROCESSES` and
    `JAX_PROCESS_ID`), or when `CIA_JAX_DISTRIBUTED=1` asks for JAX's cluster auto-detection
    (SLURM, Open MPI, Kubernetes/GKE, TPU pods). Otherwise (one host, the default) it does
    nothing, so single-host scripts may call it unconditionally. Call it once per process,
    before the first use of a device.

    Args:
      coordinator_address: `host:port` of process 0's coordinator service.
      num_processes: total number of processes.
      process_id: this process's index in `[0, num_processes)`.
      environ: the environment to read (default `os.environ`; tests pass a dict).
    """
    env = os.environ if environ is None else environ
    args = (coordinator_address, num_processes, process_id)
    wanted = (
        any(a is not None for a in args)
        or bool(env.get("JAX_COORDINATOR_ADDRESS"))
        or env.get("CIA_JAX_DISTRIBUTED", "0") == "1"
    )
    if not wanted:
        return False
    if num_processes is None and env.get("JAX_NUM_PROCESSES"):
        num_processes = int(env["JAX_NUM_PROCESSES"])
    if process_id is None and env.get("JAX_PROCESS_ID"):
        process_id = int(env["JAX_PROCESS_ID"])
    jax.distributed.initialize(
        coordinator_address=coordinator_address or env.get("JAX_COORDINATOR_ADDRESS") or None,
        num_processes=num_processes,
        process_id=process_id,
    )
    return True
