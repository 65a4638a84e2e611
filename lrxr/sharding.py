"""Data parallelism over devices and hosts: the mesh, batch placement and multi-host start-up.

Training and evaluation run data-parallel on a one-axis `jax.sharding.Mesh` (axis `DATA_AXIS`,
`"data"`): the episode batch is split over the devices, everything else is replicated. Sharding is
decided at the loop boundary; the env, the rollout and the kernels stay unbatched-then-vmapped:

- The host loop enters the mesh (`use_mesh`, i.e. `jax.set_mesh`) around the jitted chunks and the
  evaluation rollouts, and places their inputs (`replicate`, `put_batch`).
- Inside the jitted update, `shard_batch` constrains the sampled batch to `P("data")` (a
  `jax.lax.with_sharding_constraint` on its leading axis); XLA's partitioner then splits the
  rollout, the loss and the DTW over the devices and all-reduces the gradients. A `jax.vmap` over
  seeds adds its axis in front, unconstrained, so the two compose.
- Parameters and optimizer state are replicated: the models are small (the paper's is about
  10 M parameters, 40 MB in float32), so every device keeps a copy and the only collective of an
  update is the gradient all-reduce; sharding them (FSDP) would add an all-gather of the weights
  at each of the rollout's steps to save memory no device is short of.
- The training set is replicated, placed once: batches are drawn with replacement from anywhere in
  it, so a replicated set lets each device gather its share of the batch locally, without
  communication (sharded, every draw would be an all-to-all); it is small (R2R train: ~20 MB).
- The DTW kernel: under a mesh `lrxr.metrics.batched_dtw` picks the XLA wavefront on CPU too,
  which XLA partitions like any other op and which gives the CPU kernel's values bit for bit.
  The numba kernel is a `jax.pure_callback`: JAX would run it once, on the mesh's first device,
  over the whole gathered batch (with an "involuntary full rematerialization" warning), and
  programs with it hung in the 2-process gloo tests here. Accelerators use the wavefront anyway.
- One device (or a mesh of one): nothing is placed, constrained or entered, so the compiled
  programs and the numbers are those of an unsharded run, bit for bit.

Several hosts: `initialize` starts `jax.distributed` from the environment (`ENV_COORDINATOR`,
`ENV_NUM_PROCESSES`, `ENV_PROCESS_ID`, or a cluster JAX detects by itself: Slurm, Open MPI, TPU).
Every process then loads the same data, builds the same mesh over all processes' devices and runs
the same program; each feeds its own rows of a host batch (`put_batch`, through
`jax.make_array_from_process_local_data`), reads results back with `to_host`, orbax saves
checkpoints collectively, and only the `is_writer` process (0) writes logs and result files.
"""

from __future__ import annotations

import contextlib
import functools
import os
from collections.abc import Callable
from typing import Any

import jax
import numpy as np
from jax.experimental import multihost_utils
from jax.sharding import AxisType, Mesh, NamedSharding, PartitionSpec

__all__ = [
    "DATA_AXIS",
    "ENV_COORDINATOR",
    "ENV_NUM_PROCESSES",
    "ENV_PROCESS_ID",
    "active_mesh",
    "check_batch",
    "describe",
    "gather_outputs",
    "initialize",
    "is_writer",
    "make_mesh",
    "mesh_entered",
    "on_mesh",
    "process_max",
    "put_batch",
    "replicate",
    "rollout_inputs",
    "shard_batch",
    "to_host",
    "use_mesh",
]

DATA_AXIS = "data"
ENV_COORDINATOR = "LRXR_COORDINATOR_ADDRESS"  # host:port of process 0, e.g. "10.0.0.1:1234"
ENV_NUM_PROCESSES = "LRXR_NUM_PROCESSES"
ENV_PROCESS_ID = "LRXR_PROCESS_ID"  # 0 .. LRXR_NUM_PROCESSES - 1


# ----------------------------------------------------------------------------- processes


def initialize() -> None:
    """Starts `jax.distributed` from the environment; nothing if it is already started.

    With `ENV_COORDINATOR`, `ENV_NUM_PROCESSES` and `ENV_PROCESS_ID` set (all three), those are the
    coordinator address, the process count and this process's id; with none set, JAX detects the
    cluster (Slurm, Open MPI, TPU pods). Must run before anything touches a JAX device.

    Raises:
      ValueError: only some of the variables are set, or a count / id is not an integer.
    """
    if jax.distributed.is_initialized():
        return
    names = (ENV_COORDINATOR, ENV_NUM_PROCESSES, ENV_PROCESS_ID)
    given = {name: os.environ.get(name) for name in names}
    missing = [name for name, value in given.items() if not value]
    if len(missing) == len(names):
        jax.distributed.initialize()
        return
    if missing:
        raise ValueError(f"distributed run: set {', '.join(missing)} too (or none of {names})")
    numbers = {}
    for name in (ENV_NUM_PROCESSES, ENV_PROCESS_ID):
        try:
            numbers[name] = int(given[name])
        except ValueError:
            raise ValueError(f"{name}={given[name]!r} is not an integer") from None
    jax.distributed.initialize(
        coordinator_address=given[ENV_COORDINATOR],
        num_processes=numbers[ENV_NUM_PROCESSES],
        process_id=numbers[ENV_PROCESS_ID],
    )


def is_writer() -> bool:
    """Whether this process writes logs, result files and `config.json` (process 0)."""
    return jax.process_index() == 0


def process_max(value: int) -> int:
    """The largest of every process's `value` (each process must call it at the same point):
    one all-gather of one integer; `value` itself in a single-process run. The training loop
    agrees on a stop signal with it, so that every process stops at the same step."""
    if jax.process_count() == 1:
        return int(value)
    return int(np.max(multihost_utils.process_allgather(np.int32(value))))


# ----------------------------------------------------------------------------- the mesh


def make_mesh(devices: int | None = None) -> Mesh:
    """A `data` mesh of the first `devices` local devices of every process (None: all of them).

    Raises:
      ValueError: `devices` is not between 1 and this process's device count.
    """
    local = jax.local_devices()
    count = len(local) if devices is None else devices
    if isinstance(count, bool) or not isinstance(count, int) or not 1 <= count <= len(local):
        raise ValueError(
            f"devices={devices!r}: choose 1 to {len(local)} (the {local[0].platform} devices "
            f"of this process) or None for all"
        )
    by_process: dict[int, list] = {}
    for device in sorted(jax.devices(), key=lambda d: (d.process_index, d.id)):
        by_process.setdefault(device.process_index, []).append(device)
    chosen = [d for p in sorted(by_process) for d in by_process[p][:count]]
    return Mesh(np.array(chosen), (DATA_AXIS,), axis_types=(AxisType.Auto,))


def describe(mesh: Mesh) -> str:
    """One line naming the devices and the mesh, e.g. `devices: 4 x cpu, mesh data=4`."""
    platform = mesh.devices.flat[0].platform
    processes = jax.process_count()
    hosts = f" over {processes} processes" if processes > 1 else ""
    return f"devices: {mesh.size} x {platform}{hosts}, mesh {DATA_AXIS}={mesh.shape[DATA_AXIS]}"


def check_batch(batch_size: int, mesh: Mesh, option: str) -> None:
    """Raises a `ValueError` naming `option` when `batch_size` does not divide by the mesh.

    Batches are not padded: a padded row would change the batch-mean loss and baseline.
    """
    if batch_size % mesh.size:
        raise ValueError(
            f"{option}={batch_size} must be a multiple of the {mesh.size} devices of the mesh "
            f"(choose another batch size or fewer devices)"
        )


def use_mesh(mesh: Mesh | None) -> contextlib.AbstractContextManager:
    """`jax.set_mesh(mesh)` for a mesh of several devices; no context otherwise (one device runs
    exactly the unsharded programs)."""
    if mesh is None or mesh.size == 1:
        return contextlib.nullcontext()
    return jax.set_mesh(mesh)


def on_mesh(mesh: Mesh | None, fn: Callable) -> Callable:
    """`fn` run under `use_mesh(mesh)`."""

    @functools.wraps(fn)
    def run(*args, **kwargs):
        with use_mesh(mesh):
            return fn(*args, **kwargs)

    return run


def active_mesh() -> Mesh | None:
    """The mesh `use_mesh` entered, or None (outside `jax.jit` only)."""
    mesh = jax.sharding.get_mesh()
    return None if mesh.empty or DATA_AXIS not in mesh.axis_names else mesh


# ----------------------------------------------------------------------------- placement


def mesh_entered() -> bool:
    """Whether `use_mesh` entered a mesh of several devices (inside `jax.jit` too)."""
    mesh = jax.sharding.get_abstract_mesh()
    return not mesh.empty and DATA_AXIS in mesh.axis_names


def shard_batch(tree: Any) -> Any:
    """Inside `jax.jit`: `tree`'s leading (episode) axis sharded over `data` when a mesh is
    entered, `tree` itself otherwise."""
    if not mesh_entered():
        return tree
    return jax.lax.with_sharding_constraint(tree, PartitionSpec(DATA_AXIS))


def _multiprocess(mesh: Mesh) -> bool:
    return mesh.devices.size > len(mesh.local_devices)


def _put(tree: Any, sharding: NamedSharding, local_rows: Callable[[np.ndarray], np.ndarray]):
    """Places every array leaf of `tree` (the same value on every process) with `sharding`."""
    mesh = sharding.mesh
    if not _multiprocess(mesh):
        return jax.device_put(tree, sharding)

    def put(leaf):
        if jax.dtypes.issubdtype(getattr(leaf, "dtype", None), jax.dtypes.prng_key):
            impl = jax.random.key_impl(leaf)
            return jax.random.wrap_key_data(put(jax.random.key_data(leaf)), impl=impl)
        value = np.asarray(leaf)
        return jax.make_array_from_process_local_data(sharding, local_rows(value), value.shape)

    return jax.tree.map(put, tree)


def replicate(tree: Any, mesh: Mesh | None) -> Any:
    """`tree` (host or device arrays, the same on every process) copied to every device of a
    mesh of several devices; unchanged for one device."""
    if mesh is None or mesh.size == 1:
        return tree
    return _put(tree, NamedSharding(mesh, PartitionSpec()), lambda value: value)


def put_batch(tree: Any, mesh: Mesh) -> Any:
    """A host batch (every process holds all of it) split over `data` by its leading axis; each
    process feeds only the rows of its own devices (`jax.make_array_from_process_local_data`)."""
    sharding = NamedSharding(mesh, PartitionSpec(DATA_AXIS))
    order = list(mesh.devices.flat)
    local = sorted(order.index(d) for d in mesh.local_devices)  # contiguous (`make_mesh`)

    def local_rows(value: np.ndarray) -> np.ndarray:
        per_device = value.shape[0] // mesh.size
        return value[local[0] * per_device : (local[-1] + 1) * per_device]

    return _put(tree, sharding, local_rows)


def rollout_inputs(key, params, graphs, features, batch):
    """The evaluation rollout's inputs on the entered mesh: the batch split over `data`, the rest
    replicated; unchanged without a mesh."""
    mesh = active_mesh()
    if mesh is None:
        return key, params, graphs, features, batch
    check_batch(int(np.shape(jax.tree.leaves(batch)[0])[0]), mesh, "eval batch_size")
    replicated = replicate((key, params, graphs, features), mesh)
    return (*replicated, put_batch(batch, mesh))


def to_host(tree: Any) -> Any:
    """Device arrays as NumPy arrays on every process: a replicated array from a local copy, a
    sharded one gathered whole across processes (one leaf at a time, after the computation that
    made them: gloo, JAX's CPU collectives, can deadlock when two processes interleave
    collectives of programs in flight)."""

    def fetch(leaf):
        if not isinstance(leaf, jax.Array) or leaf.is_fully_addressable:
            return jax.device_get(leaf)
        if leaf.is_fully_replicated:
            return np.asarray(leaf.addressable_data(0))
        return np.asarray(multihost_utils.process_allgather(leaf, tiled=True))

    return jax.tree.map(fetch, jax.block_until_ready(tree))


def gather_outputs(tree: Any) -> Any:
    """A rollout's outputs back on the host when a mesh is entered; unchanged otherwise."""
    return tree if active_mesh() is None else to_host(tree)
