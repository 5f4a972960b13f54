"""Data parallelism with JAX's own runtime: one device mesh, shardings, ``jax.distributed``.

Conventions:

* The mesh has one axis, ``"data"``, over the devices a run uses
  (``train.devices``: ``"all"`` or a count, the first N of ``jax.devices()``,
  which spans every process of a ``jax.distributed`` job).
* ``mesh=None`` means one device in one process: callers then keep the plain
  ``jax.jit`` code path unchanged (bit for bit what madr did before meshes).
* Batches are sharded along ``"data"`` (leading axis); parameters, optimiser
  state and MPC label buffers are replicated; XLA inserts the collectives
  (the gradient all-reduce, the label all-gather).
* Only process 0 writes files and shows progress (``is_main_process``).
"""
from __future__ import annotations

import hashlib
import os
import re
import sys
import threading

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

AXIS = "data"

# Environment variables that say "this process is one task of a multi-process job" for the
# cluster types jax.distributed.initialize() detects by itself (Slurm, Open MPI), plus JAX's own.
_CLUSTER_HINTS = (
    ("SLURM_NTASKS", "SLURM_STEP_NODELIST"),  # srun
    ("OMPI_COMM_WORLD_SIZE", "OMPI_MCA_orte_hnp_uri"),  # mpirun (Open MPI)
)


def select_devices(devices="all") -> list:
    """The devices a run uses: all of ``jax.devices()`` or the first ``devices`` of them."""
    available = jax.devices()
    if devices == "all":
        return list(available)
    if jax.process_count() > 1 and devices != len(available):
        raise ValueError(f"train.devices: a {jax.process_count()}-process run uses all {len(available)} devices; "
                         f"set it to 'all', got {devices}")
    if devices > len(available):
        raise ValueError(f"train.devices: asked for {devices} devices, only {len(available)} available "
                         f"({available[0].platform}); use 'all' or a number <= {len(available)}")
    return list(available[:devices])


def make_mesh(devices="all") -> Mesh | None:
    """A 1-axis ``"data"`` mesh over ``select_devices(devices)``; None for one device in one process."""
    chosen = select_devices(devices)
    if len(chosen) == 1 and jax.process_count() == 1:
        return None
    return Mesh(np.array(chosen), (AXIS,))


def size(mesh: Mesh | None) -> int:
    return 1 if mesh is None else mesh.size


def check_divisible(mesh: Mesh | None, **batches: int) -> None:
    """One-line error unless every named batch size is a multiple of the mesh size."""
    n = size(mesh)
    for name, b in batches.items():
        if b % n:
            raise ValueError(f"{name} ({b}) must be a multiple of the number of devices ({n}); "
                             f"change it or set train.devices to a divisor of it")


def replicated(mesh: Mesh) -> NamedSharding:
    return NamedSharding(mesh, PartitionSpec())


def batch_sharded(mesh: Mesh) -> NamedSharding:
    return NamedSharding(mesh, PartitionSpec(AXIS))


def shard_batch(x, mesh: Mesh | None):
    """Inside a jitted function: ask XLA to split ``x`` along its leading axis (no-op without a mesh)."""
    if mesh is None:
        return x
    return jax.lax.with_sharding_constraint(x, batch_sharded(mesh))


def put(tree, mesh: Mesh | None, sharded: bool = False):
    """Global arrays for ``tree`` on ``mesh`` (replicated, or split along the leading axis).

    Works across processes: every process passes the same host values. Leaves
    already laid out as asked are returned as they are. Without a mesh: unchanged.
    """
    if mesh is None:
        return tree
    sharding = batch_sharded(mesh) if sharded else replicated(mesh)

    def one(leaf):
        if isinstance(leaf, jax.Array) and leaf.sharding == sharding:
            return leaf
        host = np.asarray(leaf)
        return jax.make_array_from_callback(host.shape, sharding, lambda idx: host[idx])

    return jax.tree_util.tree_map(one, tree)


def jit(fn, mesh: Mesh | None, n_args: int, sharded_args: tuple[int, ...] = (), **kw):
    """``jax.jit(fn)`` without a mesh; with one, arguments replicated except ``sharded_args``
    (split along the leading axis), every output replicated."""
    if mesh is None:
        return jax.jit(fn, **kw)
    ins = tuple(batch_sharded(mesh) if i in sharded_args else replicated(mesh) for i in range(n_args))
    return jax.jit(fn, in_shardings=ins, out_shardings=replicated(mesh), **kw)


# ----- several processes -------------------------------------------------------
def is_main_process() -> bool:
    """True in process 0 (the only one that writes the run directory and shows progress)."""
    return jax.process_index() == 0


def cluster_detected(environ=None) -> bool:
    """Whether the environment describes a multi-process job ``jax.distributed`` can join by itself."""
    env = os.environ if environ is None else environ
    if env.get("JAX_COORDINATOR_ADDRESS"):
        return True
    for count, marker in _CLUSTER_HINTS:
        if marker in env and env.get(count, "1").isdigit() and int(env.get(count, "1")) > 1:
            return True
    return False


JOIN_TIMEOUT_S = 45.0  # seconds for every process to join; $MADR_JOIN_TIMEOUT_S overrides it
_ADDRESS = re.compile(r"^(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9][A-Za-z0-9.\-]*):(\d{1,5})$")


_JOINED = threading.Event()


def joined() -> bool:
    """Whether this process joined a ``jax.distributed`` job through ``initialize``."""
    return _JOINED.is_set()


def _join(timeout_s: float, where: str, **kwargs) -> None:
    """``jax.distributed.initialize(**kwargs)``, bounded: JAX aborts the process with a C++ stack when a peer
    never comes, so a watchdog ends it first with one ``madr: error:`` line (exit code 2)."""
    done = threading.Event()

    def watchdog():
        if not done.wait(timeout_s):
            sys.stderr.write(f"madr: error: not every process joined the job at {where} within {timeout_s:g} s "
                             f"(a peer missing, started with another --num-processes, or a duplicate "
                             f"--process-id); stopped\n")
            sys.stderr.flush()
            os._exit(2)

    threading.Thread(target=watchdog, daemon=True, name="madr-join-watchdog").start()
    try:
        jax.distributed.initialize(initialization_timeout=int(timeout_s) + 60, **kwargs)
        _JOINED.set()
    finally:
        done.set()


def check_agreement(payload: str, what: str = "config") -> None:
    """Every process of the job passes the same ``payload`` (the run's config, seed and process count as
    text), or every process gets one ``ValueError`` naming the processes that differ from process 0,
    before anything is trained or written. One process: nothing to check."""
    if jax.process_count() == 1:
        return
    from jax.experimental import multihost_utils

    words = np.frombuffer(hashlib.sha256(payload.encode()).digest(), np.uint32).copy()
    every = np.asarray(multihost_utils.process_allgather(words)).reshape(jax.process_count(), -1)
    differ = [i for i in range(1, every.shape[0]) if not np.array_equal(every[i], every[0])]
    if differ:
        raise ValueError(f"the processes of this job disagree: the {what} of process(es) "
                         f"{', '.join(map(str, differ))} differs from process 0's; start every process with the "
                         f"same arguments")


def initialize(coordinator: str | None = None, num_processes: int | None = None,
               process_id: int | None = None, timeout_s: float | None = None) -> bool:
    """Join a ``jax.distributed`` job: from explicit settings, else from the cluster environment
    (Slurm ``srun``, Open MPI ``mpirun``, ``JAX_COORDINATOR_ADDRESS``); returns whether it did.

    Must run before JAX touches a device. A single process without such an
    environment does nothing (the one-process code path). A job whose processes
    do not all join within ``timeout_s`` ends this process with one line (exit 2).
    """
    if timeout_s is None:
        try:
            timeout_s = float(os.environ.get("MADR_JOIN_TIMEOUT_S", JOIN_TIMEOUT_S))
        except ValueError:
            raise ValueError(f"MADR_JOIN_TIMEOUT_S must be seconds, got {os.environ['MADR_JOIN_TIMEOUT_S']!r}") from None
    explicit = (coordinator, num_processes, process_id)
    if any(v is not None for v in explicit):
        if coordinator is None or num_processes is None or process_id is None:
            raise ValueError("`coordinator`, `num_processes` and `process_id` go together (or none: cluster autodetect)")
        if num_processes < 1 or not 0 <= process_id < num_processes:
            raise ValueError(f"process_id must be in [0, {num_processes}) with `num_processes` >= 1, "
                             f"got {process_id} of {num_processes}")
        m = _ADDRESS.match(coordinator)
        if not m or not 1 <= int(m.group(2)) <= 65535:
            raise ValueError(f"coordinator must be HOST:PORT (a host name or address and a port in 1..65535), "
                             f"got {coordinator!r}")
        _join(timeout_s, coordinator, coordinator_address=coordinator, num_processes=num_processes,
              process_id=process_id)
        return True
    if cluster_detected():
        _join(timeout_s, "the cluster's coordinator")
        return True
    return False
