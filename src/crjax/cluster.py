"""Joining a multi-process run on `jax.distributed`, and the few things processes share.

    from crjax import cluster
    c = cluster.settings(coordinator, num_processes, process_id)   # before JAX starts
    cluster.join(c)                  # jax.distributed.initialize (nothing for None)
    cluster.is_main()                # process 0: the one that logs and writes shared files
    cluster.on_main(fn, DatasetError)  # fn on process 0; a failure stops every process
    cluster.barrier("name")          # every process waits here for the others
    cluster.data_mesh()              # the mesh "data" over every process's devices
    cluster.finish()                 # all leave the run together, once its work is done

Where the settings come from, first found wins:
1. the flags `--coordinator HOST:PORT --num-processes N --process-id I` (the arguments);
2. the environment: `CRJAX_COORDINATOR`, `CRJAX_NUM_PROCESSES`, `CRJAX_PROCESS_ID`;
3. a cluster launcher's environment: SLURM (a task of an `srun` step:
   `SLURM_STEP_NUM_TASKS` > 1, `SLURM_PROCID`, the coordinator on the step's first node;
   a batch script outside `srun` has no step variables and is one process, whatever
   `SLURM_NTASKS` the job has) or Open MPI (`mpirun`:
   `OMPI_COMM_WORLD_SIZE` > 1, `OMPI_COMM_WORLD_RANK`), whose coordinator address (and,
   on GPUs, the device of each process) JAX's own cluster detection finds.
One process (no settings, or N = 1) joins nothing: everything runs as before.

On the CPU each process gets `host_devices(c)` XLA devices: its CPUs divided among the
processes that share its machine (all of them when the coordinator is on this host),
and `pin_cores(c)` binds it to its own slice of those CPUs (unless a launcher bound it).

A process that dies makes the others' next collective fail (`lost_peer`); the commands
turn that into one clear error, and `leave` exits without JAX's shutdown barrier (which
would wait out the heartbeat timeout for the dead process and then abort).
"""
from __future__ import annotations

import dataclasses
import math
import os
import socket
import sys
from typing import Callable, Mapping

ENV = ("CRJAX_COORDINATOR", "CRJAX_NUM_PROCESSES", "CRJAX_PROCESS_ID")
HEARTBEAT_S = 60  # a process that sends no heartbeat this long is dead to the others
JOIN_TIMEOUT_S = 300  # how long a process waits for all the others to start
_MESSAGE_BYTES = 1024  # an error broadcast from process 0 is cut to this length


class ClusterError(ValueError):
    """The multi-process settings are invalid or incomplete, or joining failed."""


@dataclasses.dataclass(frozen=True)
class Settings:
    """A multi-process run as this process sees it. coordinator: HOST:PORT of process
    0's coordination service (None: JAX's detection for `source` finds it);
    local_processes: how many of the processes share this machine; local_rank: this
    process's place among them (0..local_processes - 1)."""

    num_processes: int
    process_id: int
    coordinator: str | None
    source: str
    local_processes: int = 1
    local_rank: int = 0


def _int(value, what: str, source: str) -> int:
    try:
        return int(str(value).strip())
    except ValueError:
        raise ClusterError(f"{what} must be an integer (got {value!r} from {source})") from None


def _is_local(host: str) -> bool:
    if host in ("localhost", "127.0.0.1", "::1", "[::1]") or host.startswith("127."):
        return True
    return host in (socket.gethostname(), socket.getfqdn())


def _explicit(coordinator, num, pid, source: str) -> Settings | None:
    """Settings from a coordinator, process count and id (flags or CRJAX_*)."""
    if num is None and pid is None and coordinator is None:
        return None
    if num is None or pid is None:
        raise ClusterError(f"a multi-process run needs both the number of processes and "
                           f"this process's id ({source}); got num_processes={num!r}, "
                           f"process_id={pid!r}")
    num, pid = _int(num, "the number of processes", source), _int(pid, "the process id", source)
    if num < 1:
        raise ClusterError(f"the number of processes must be >= 1 (got {num} from {source})")
    if not 0 <= pid < num:
        raise ClusterError(f"the process id must be in 0..{num - 1} (got {pid} from {source})")
    if num == 1:
        return None
    if not coordinator:
        raise ClusterError(f"a run of {num} processes needs the coordinator's HOST:PORT "
                           f"({source})")
    host, sep, port = str(coordinator).rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ClusterError(f"the coordinator must be HOST:PORT with a port in 1..65535 "
                           f"(got {coordinator!r} from {source})")
    local = _is_local(host)
    return Settings(num, pid, str(coordinator), source, num if local else 1, pid if local else 0)


def _launcher(env: Mapping[str, str]) -> Settings | None:
    """Settings from SLURM's or Open MPI's environment (more than one task), else None.
    SLURM: the tasks of the job step (`srun`), not the job's (`SLURM_NTASKS` is also set
    in the batch script, which is one process)."""
    if "SLURM_PROCID" in env and _int(env.get("SLURM_STEP_NUM_TASKS", "1"),
                                      "SLURM_STEP_NUM_TASKS", "SLURM") > 1:
        num = _int(env["SLURM_STEP_NUM_TASKS"], "SLURM_STEP_NUM_TASKS", "SLURM")
        nodes = _int(env.get("SLURM_STEP_NUM_NODES", env.get("SLURM_NNODES", "1")),
                     "SLURM_STEP_NUM_NODES", "SLURM")
        return Settings(num, _int(env["SLURM_PROCID"], "SLURM_PROCID", "SLURM"), None,
                        "slurm", max(1, math.ceil(num / max(nodes, 1))),
                        _int(env.get("SLURM_LOCALID", "0"), "SLURM_LOCALID", "SLURM"))
    if _int(env.get("OMPI_COMM_WORLD_SIZE", "1"), "OMPI_COMM_WORLD_SIZE", "Open MPI") > 1:
        num = _int(env["OMPI_COMM_WORLD_SIZE"], "OMPI_COMM_WORLD_SIZE", "Open MPI")
        local = _int(env.get("OMPI_COMM_WORLD_LOCAL_SIZE", "1"),
                     "OMPI_COMM_WORLD_LOCAL_SIZE", "Open MPI")
        return Settings(num, _int(env.get("OMPI_COMM_WORLD_RANK", "0"),
                                  "OMPI_COMM_WORLD_RANK", "Open MPI"), None, "ompi", local,
                        _int(env.get("OMPI_COMM_WORLD_LOCAL_RANK", "0"),
                             "OMPI_COMM_WORLD_LOCAL_RANK", "Open MPI"))
    return None


def settings(coordinator: str | None = None, num_processes: int | None = None,
             process_id: int | None = None,
             environ: Mapping[str, str] | None = None) -> Settings | None:
    """This process's multi-process settings (see the module docstring for where they
    come from), or None for a run of one process. Raises `ClusterError` naming what is
    missing or invalid."""
    env = os.environ if environ is None else environ
    got = _explicit(coordinator, num_processes, process_id, "the command-line flags")
    if got is not None or any(v is not None for v in (coordinator, num_processes, process_id)):
        return got
    vals = [env.get(k) or None for k in ENV]
    if any(v is not None for v in vals):
        return _explicit(*vals, source=", ".join(ENV))
    return _launcher(env)


def _said(e: BaseException, limit: int) -> str:
    """The exception's type and the first line of its message, cut to `limit`."""
    text = str(e).strip()
    return f"{type(e).__name__}: {text.splitlines()[0][:limit] if text else ''}"


def free_port() -> int:
    """A TCP port on localhost that nothing listens on now: a coordinator port for a
    run of several processes on this machine."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def host_devices(c: Settings | None, cpus: int | None = None) -> int:
    """XLA CPU devices for this process: its CPUs shared among the processes on its
    machine (at least 1)."""
    cpus = cpus or os.cpu_count() or 1
    return max(1, cpus // (c.local_processes if c is not None else 1))


GIVEN_CORES = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None
"""The cores this process could run on when crjax.cluster was imported (before
`pin_cores`): what a process it starts to work alone should get back (`unpin`)."""


def pin_cores(c: Settings | None) -> list[int] | None:
    """Bind this process to its own share of the machine's cores when several processes
    of the run share it (share `local_rank` of `local_processes` equal slices), so their
    thread pools do not contend for every core; call it before JAX starts its threads.
    Returns the cores, or None where nothing was done: one process on this machine, a
    launcher that bound the process already (its cores are not all of the machine's),
    fewer cores than processes, a local rank beyond the estimated number of processes
    (SLURM's tasks spread unevenly over nodes), or no `sched_setaffinity` (not Linux)."""
    if c is None or c.local_processes <= 1 or not hasattr(os, "sched_setaffinity"):
        return None
    cores = sorted(os.sched_getaffinity(0))
    k = len(cores) // c.local_processes
    if len(cores) < (os.cpu_count() or 0) or k == 0:
        return None
    share = cores[c.local_rank * k:(c.local_rank + 1) * k]
    if not share:
        return None
    os.sched_setaffinity(0, share)
    return share


def unpin() -> None:
    """Give the calling thread back the cores the process started with (`GIVEN_CORES`),
    so that a process it starts next (which inherits them) can use them all."""
    if GIVEN_CORES is not None:
        os.sched_setaffinity(0, GIVEN_CORES)


# ------------------------------------------------------------------ the run itself
_joined: Settings | None = None


def join(c: Settings | None, *, heartbeat_s: int = HEARTBEAT_S,
         timeout_s: int = JOIN_TIMEOUT_S) -> None:
    """Start `jax.distributed` for the settings `c` (nothing for None, or when already
    joined). Raises `ClusterError` when the processes cannot find each other."""
    global _joined
    if c is None or _joined is not None:
        return
    import jax

    # cross-process collectives on the CPU (the GPU uses NCCL whatever this says)
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    kw = dict(initialization_timeout=int(timeout_s), heartbeat_timeout_seconds=int(heartbeat_s))
    try:
        if c.coordinator is None:
            jax.distributed.initialize(cluster_detection_method=c.source, **kw)
        else:
            jax.distributed.initialize(c.coordinator, c.num_processes, c.process_id, **kw)
    except Exception as e:  # jaxlib raises its own runtime errors for a failed start
        raise ClusterError(f"process {c.process_id} of {c.num_processes} could not join the "
                           f"run ({c.source}): {_said(e, 300)}") from None
    if jax.process_count() != c.num_processes:
        raise ClusterError(f"joined a run of {jax.process_count()} processes, not the "
                           f"{c.num_processes} of the settings ({c.source})")
    _joined = c


def joined() -> Settings | None:
    """The settings of the multi-process run this process joined, or None."""
    return _joined


def process_count() -> int:
    return 1 if _joined is None else _joined.num_processes


def process_index() -> int:
    """This process's id (0 for the only process)."""
    return 0 if _joined is None else _joined.process_id


def is_main() -> bool:
    """Whether this is process 0 (or the only process)."""
    return process_index() == 0


def data_mesh():
    """The 1-D mesh "data" over every device of the run, of all its processes (the
    training's data-parallel axis)."""
    import jax
    import numpy as np
    from jax.sharding import Mesh

    return Mesh(np.array(jax.devices()), ("data",))


def barrier(name: str) -> None:
    """Wait until every process has reached the barrier `name` (nothing for one process)."""
    if _joined is None:
        return
    from jax.experimental import multihost_utils

    multihost_utils.sync_global_devices(name)


def gather(x):
    """(processes, *x.shape): every process's NumPy array `x` (the same shape on all), in
    process order, on every process."""
    import numpy as np

    if _joined is None:
        return np.asarray(x)[None]
    from jax.experimental import multihost_utils

    return np.asarray(multihost_utils.process_allgather(np.asarray(x), tiled=False))


def _broadcast_message(msg: str) -> str:
    """Process 0's `msg` on every process (cut to `_MESSAGE_BYTES` bytes)."""
    import numpy as np
    from jax.experimental import multihost_utils

    buf = np.zeros((_MESSAGE_BYTES,), np.uint8)
    raw = msg.encode("utf-8")[:_MESSAGE_BYTES]
    buf[:len(raw)] = np.frombuffer(raw, np.uint8)
    got = np.asarray(multihost_utils.broadcast_one_to_all(buf))
    return bytes(got[got != 0].tolist()).decode("utf-8", "replace")


def on_main(fn: Callable[[], object], error: type[Exception] = RuntimeError):
    """Run `fn` on process 0 only; every process returns once it has finished. If it
    raised, process 0 raises that and every other process raises `error` with its
    message, so all of them stop together. Returns fn's result on process 0 (None on
    the others)."""
    if _joined is None:
        return fn()
    result, failure, msg = None, None, ""
    if is_main():
        try:
            result = fn()
        except Exception as e:  # re-raised below, after the others have been told
            failure = e
            msg = str(e).strip() or type(e).__name__
    msg = _broadcast_message(msg)
    if failure is not None:
        raise failure
    if msg:
        raise error(f"process 0 stopped the run: {msg}")
    return result


def lost_peer(e: BaseException) -> bool:
    """Whether `e` is JAX's runtime error from a collective or barrier of a multi-process
    run (another process died or lost contact)."""
    if _joined is None:
        return False
    import jax

    return isinstance(e, jax.errors.JaxRuntimeError)


def lost_message(e: BaseException, kept: str) -> str:
    """The error a process gives when it has lost the others (`lost_peer(e)`): which
    process, what JAX said, what is `kept` and how to go on."""
    return (f"process {process_index()} of {process_count()} lost the others "
            f"({_said(e, 200)}); {kept}: start every process again to resume")


def finish() -> None:
    """Leave the multi-process run together, once its shared work is done: every
    process waits for the others, then JAX's distributed service shuts down, and each
    goes on as a process of its own (`joined()` is None) that must not run JAX again;
    nothing for one process."""
    global _joined
    if _joined is None:
        return
    import jax

    barrier("crjax-finish")
    jax.distributed.shutdown()
    _joined = None


def leave(status: int) -> None:
    """End this process now with `status`, after flushing its output, skipping JAX's
    shutdown barrier (after a lost peer it would wait out the heartbeat timeout and
    abort). Only for a joined process that stops with an error."""
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(status)
