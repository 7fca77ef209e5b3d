"""Spreading the batch axis over every device: the host's cores on a CPU, or the GPUs.

The simulation batch (settings x genomes x runs, flattened) is embarrassingly parallel.
`simulate` splits its leading axis over `mesh()`, a 1-D mesh of every device, with
`shard_map`, so that each device runs its own share (its own conditionals too); each
run's arithmetic is unchanged, so results do not depend on the number of devices. On a
CPU, `use_host_cores()` (called by the experiment commands before JAX starts) splits the
host into one XLA device per core.

How a batch is run (block size, whether to spread it over the devices) is an explicit,
static `Execution`, passed to `simulate` and everything above it; it never changes a
result (but for early stop by compaction, which gives each run its own `steps` and
final fraction). The environment variables CDMJAX_BLOCK, CDMJAX_POLICY, CDMJAX_COMPACT
and CDMJAX_HOST_DEVICES are read once, at
the command boundary (`cdmjax/commands/__init__.py`), never while tracing.

Several hosts: start every process with `jax.distributed.initialize(coordinator,
num_processes, process_id)` before any computation; `jax.devices()` then lists the
devices of all hosts and the same mesh spans them (each process feeds its share of
the batch). See docs/devices.md.
"""

from __future__ import annotations

import dataclasses
import os

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from cdmjax.swarm import backend
from cdmjax.swarm.spatial import Spatial

BATCH = "batch"
_FLAG = "--xla_force_host_platform_device_count"
# How long a device waits for the others at a collective before XLA's CPU runtime aborts
# the process (default 40 s; a warning with every thread's stack after 20 s). The devices'
# shares of one early-stopped call end when their own runs have their metrics, which can
# be minutes apart for a large batch on a busy machine: a table search of 9 300 runs
# aborted so. A day, so that only a true hang ends a run; the gloo transport's own
# timeout (multi-process runs) likewise.
COLLECTIVE_TIMEOUT_S = 86400
_WAIT_FLAGS = {"--xla_cpu_collective_call_terminate_timeout_seconds": COLLECTIVE_TIMEOUT_S,
               "--xla_cpu_collective_call_warn_stuck_timeout_seconds": COLLECTIVE_TIMEOUT_S,
               "--xla_cpu_collective_timeout_seconds": COLLECTIVE_TIMEOUT_S}


def _patient_collectives() -> None:
    """Add the _WAIT_FLAGS to XLA_FLAGS (those not set there already)."""
    flags = os.environ.get("XLA_FLAGS", "")
    extra = [f"{k}={v}" for k, v in _WAIT_FLAGS.items() if k not in flags]
    os.environ["XLA_FLAGS"] = " ".join([flags, *extra]).strip()


def use_host_cores(n: int | None = None) -> None:
    """Split the CPU into `n` XLA devices (default: one per core) if JAX has not started yet.

    Only affects the CPU backend and only before its first use; an explicit flag in
    XLA_FLAGS is respected. Set CDMJAX_HOST_DEVICES=1 to keep a single CPU device. Also
    lets the devices wait for each other at a collective for COLLECTIVE_TIMEOUT_S.
    """
    n = int(os.environ.get("CDMJAX_HOST_DEVICES", n or os.cpu_count() or 1))
    flags = os.environ.get("XLA_FLAGS", "")
    if _FLAG not in flags and n > 1:
        os.environ["XLA_FLAGS"] = f"{flags} {_FLAG}={n}".strip()
    _patient_collectives()


DISTRIBUTED_ENV = ("CDMJAX_COORDINATOR", "CDMJAX_NUM_PROCESSES", "CDMJAX_PROCESS_ID")
# What a scheduler sets that jax.distributed.initialize() reads by itself: SLURM's (its
# slurm_cluster's five variables) and Open MPI's mpirun (its ompi_cluster's).
SLURM_ENV = ("SLURM_JOB_ID", "SLURM_STEP_NODELIST", "SLURM_NTASKS", "SLURM_PROCID", "SLURM_LOCALID")


def scheduler_processes() -> tuple[str, int] | None:
    """(scheduler, processes) when a SLURM step or an Open MPI run of more than one process
    started this one, else None: the environments jax.distributed.initialize() detects."""
    try:
        # a step's own task count where srun set it: a batch script run without srun has the
        # job's SLURM_NTASKS but a step of one task, and must not wait for peers
        tasks = int(os.environ.get("SLURM_STEP_NUM_TASKS", os.environ.get("SLURM_NTASKS", "1")))
        if all(k in os.environ for k in SLURM_ENV) and tasks > 1:
            return "slurm", tasks
        if "OMPI_MCA_orte_hnp_uri" in os.environ and int(os.environ.get("OMPI_COMM_WORLD_SIZE", "1")) > 1:
            return "openmpi", int(os.environ["OMPI_COMM_WORLD_SIZE"])
    except ValueError:
        raise ValueError("SLURM_NTASKS, SLURM_STEP_NUM_TASKS or OMPI_COMM_WORLD_SIZE is not an integer") from None
    return None


def init_distributed_from_env() -> bool:
    """Join a multi-process run if CDMJAX_NUM_PROCESSES > 1 or, without CDMJAX_NUM_PROCESSES,
    if a scheduler started several processes (`scheduler_processes`: SLURM, Open MPI);
    call before JAX starts.

    Reads CDMJAX_COORDINATOR (host:port of process 0), CDMJAX_NUM_PROCESSES and
    CDMJAX_PROCESS_ID, or leaves them to jax.distributed.initialize()'s own detection of
    the scheduler; selects CPU collectives over gloo and calls jax.distributed.initialize.
    Each process then contributes its own devices (on a CPU one device per process: the
    host is not split) and `mesh()` spans them all. Returns whether it joined one;
    ValueError on incomplete or bad values."""
    env = {k: os.environ.get(k, "").strip() for k in DISTRIBUTED_ENV}
    if env["CDMJAX_NUM_PROCESSES"] == "" and scheduler_processes() is not None:
        _join()
        return True
    if env["CDMJAX_NUM_PROCESSES"] in ("", "1"):
        return False
    try:
        n, pid = int(env["CDMJAX_NUM_PROCESSES"]), int(env["CDMJAX_PROCESS_ID"])
    except ValueError:
        raise ValueError("CDMJAX_NUM_PROCESSES and CDMJAX_PROCESS_ID must be integers, got "
                         f"{env['CDMJAX_NUM_PROCESSES']!r} and {env['CDMJAX_PROCESS_ID']!r}") from None
    if n < 1 or not 0 <= pid < n:
        raise ValueError(f"CDMJAX_PROCESS_ID must lie in [0, {n}), got {pid}")
    if ":" not in env["CDMJAX_COORDINATOR"]:
        raise ValueError(f"CDMJAX_COORDINATOR must be host:port of process 0, got {env['CDMJAX_COORDINATOR']!r}")
    _join(env["CDMJAX_COORDINATOR"], num_processes=n, process_id=pid)
    return True


def _join(*args, **kwargs) -> None:
    """jax.distributed.initialize(*args, **kwargs) with one CPU device per process and CPU
    collectives over gloo (no arguments: JAX reads the scheduler's environment)."""
    # one CPU device per process: drop a host split inherited through XLA_FLAGS
    os.environ["XLA_FLAGS"] = " ".join(f for f in os.environ.get("XLA_FLAGS", "").split() if not f.startswith(_FLAG))
    _patient_collectives()
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(*args, **kwargs)


def is_writer() -> bool:
    """Whether this process writes results: always, except the processes other than 0 of
    a multi-process run (every process holds the whole result; one writes it)."""
    return jax.process_count() == 1 or jax.process_index() == 0


AUTO = "auto"


@dataclasses.dataclass(frozen=True)
class Execution:
    """How a batch of runs is executed; results are the same for every choice (tested).

    Attributes:
        block_size: runs per device in one block of a rollout; None simulates the whole
            batch at once; "auto" is 256 on a CPU (the step of 256 swarms per core stays
            in its cache: without blocks the rate falls from about 28 M to 20 M
            robot-steps/s between batch 1024 and 8192 on this project's 2-core machine,
            with blocks it stays at 27-29 M) and None on a GPU.
        shard: spread the batch over every local device (False: the default device only).
        policy: the forms of the step's backend-sensitive operations
            (cdmjax/swarm/backend.py): "cpu", "plain", or "auto" ("cpu" on a CPU,
            "plain" on a GPU). The same results whichever.
        spatial: how robots find their neighbours (cdmjax/swarm/spatial.py: all pairs
            or cell lists, and the cell lists' capacities). The same results whichever.
        compact: early stop by compaction (`simulate(..., early_stop=True)`): the batch
            advances a chunk at a time, and the runs whose metrics are final leave it at
            the end of their chunk, the others going on in buckets of fixed, smaller
            sizes, so that a few slow runs do not hold their whole block. The same T_N,
            E_N and consensus opinions; RunResult.steps and final_correct_fraction are
            then each run's own (at the end of the chunk it finished in) instead of its
            block's. False (the default) stops each block once all its runs are final.
    """

    block_size: int | None | str = AUTO
    shard: bool = True
    policy: str = AUTO
    spatial: Spatial = Spatial()
    compact: bool = False

    def __post_init__(self):
        b = self.block_size
        if not (b is None or b == AUTO or (isinstance(b, int) and not isinstance(b, bool) and b >= 1)):
            raise ValueError(f"block_size must be a positive int, None or {AUTO!r}; got {b!r}")
        backend.check(self.policy)  # a clear error for an unknown policy (before JAX starts)
        if not isinstance(self.compact, bool):
            raise ValueError(f"compact is True or False, got {self.compact!r}")
        if not isinstance(self.spatial, Spatial):
            raise TypeError(f"spatial must be a Spatial, got {type(self.spatial).__name__}")

    def resolved(self) -> "Execution":
        """This execution with each "auto" replaced by the default backend's choice."""
        block = self.block_size
        if block == AUTO:
            block = 256 if jax.default_backend() == "cpu" else None
        return dataclasses.replace(self, block_size=block, policy=backend.resolve(self.policy))

    @property
    def devices(self) -> int:
        """Number of devices the batch is spread over."""
        return device_count() if self.shard else 1

    @classmethod
    def from_env(cls) -> "Execution":
        """The execution that CDMJAX_BLOCK (n: blocks of n runs, 0: no blocks; unset: auto),
        CDMJAX_POLICY (cpu, plain; unset: auto) and CDMJAX_COMPACT (1: early stop by
        compaction; unset or 0: not) ask for."""
        policy = backend.check(os.environ.get("CDMJAX_POLICY", "").strip() or AUTO)
        compact = os.environ.get("CDMJAX_COMPACT", "").strip() or "0"
        if compact not in ("0", "1"):
            raise ValueError(f"CDMJAX_COMPACT must be 0 or 1, got {compact!r}")
        env = os.environ.get("CDMJAX_BLOCK")
        if env is None or env.strip() == "":
            return cls(policy=policy, compact=compact == "1")
        try:
            n = int(env)
        except ValueError:
            raise ValueError(f"CDMJAX_BLOCK must be an integer, got {env!r}") from None
        return cls(block_size=n or None, policy=policy, compact=compact == "1")


_default = Execution()


def default_execution() -> Execution:
    """The execution used where none is given (set once by the commands, `set_default_execution`)."""
    return _default


def set_default_execution(execution: Execution) -> None:
    """Make `execution` the default of this process (the commands call it once at start)."""
    global _default
    if not isinstance(execution, Execution):
        raise TypeError(f"expected an Execution, got {type(execution).__name__}")
    _default = execution


def device_count() -> int:
    """Number of devices the batch is spread over."""
    return jax.device_count()


def mesh() -> Mesh:
    """1-D mesh over every device, axis name 'batch'."""
    return Mesh(np.array(jax.devices()), (BATCH,))


def replicated() -> NamedSharding:
    """Every array whole on every device of the batch mesh."""
    return NamedSharding(mesh(), PartitionSpec())


def put_replicated(x: np.ndarray) -> jax.Array:
    """A host array placed as `replicated()` (in several processes, each passes the same
    value and holds its own devices' copies)."""
    if jax.process_count() == 1:
        return jax.device_put(x, replicated())
    return jax.make_array_from_callback(x.shape, replicated(), lambda index: x[index])


def gather_results(tree):
    """Inside jit: with several processes (jax.distributed), make every array of `tree`
    replicated on all devices, so that each process can read the whole result (a
    batch sharded over other hosts' devices cannot be fetched); a no-op in one process."""
    if jax.process_count() == 1:
        return tree
    replicated = NamedSharding(mesh(), PartitionSpec())
    return jax.tree_util.tree_map(lambda x: jax.lax.with_sharding_constraint(x, replicated), tree)


def pad_to(tree, batch: int, size: int):
    """Repeat the last of `batch` entries along the leading axis up to `size` entries."""
    extra = size - batch
    if extra == 0:
        return tree
    return jax.tree_util.tree_map(lambda x: jnp.concatenate([x, jnp.repeat(x[-1:], extra, axis=0)]), tree)
