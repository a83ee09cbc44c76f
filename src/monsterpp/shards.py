"""Sharded, resumable runs: the work of ``predict``, ``evaluate`` and ``mvs`` split by rank under ``torchrun``.

``torchrun --nproc_per_node=N -m monsterpp predict ...`` starts N processes with ``RANK``, ``WORLD_SIZE``,
``LOCAL_RANK`` and ``LOCAL_WORLD_SIZE`` set (:class:`ShardEnv`; ``srun torchrun ...`` under SLURM sets them
for every node). Each rank takes one contiguous block of the work items, in their order
(:func:`shard_range`, the same for every run with the same items and world size), so a warm start or a
colour scale carries over within a block and stops at its edges. :func:`resolve_device` gives each rank
its device: ``auto`` (and ``cuda``) means ``cuda:LOCAL_RANK`` where CUDA exists, otherwise the CPU with its
cores divided among the ranks of the machine (``MONSTERPP_THREADS`` sets the count instead).
:class:`ProcessGroup` is the small coordination the runs need (gloo: a barrier, gathering Python objects
in rank order), with a long timeout since ranks finish at different times.

``skip_existing`` is a filter on complete outputs: every output is written atomically and the file a run
writes last for an item marks it complete, so an item is either complete (kept, skipped) or redone.
:class:`RunSummary` counts what was done, skipped and failed, and merges the ranks' counts.
:class:`ResultStore` keeps per-item arrays (``evaluate``'s predictions) in a folder, atomically.
"""

from __future__ import annotations

import io
import os
from dataclasses import dataclass, field
from datetime import timedelta
from typing import Any, Iterable, List, Mapping, Optional, Sequence, Tuple, TypeVar

import numpy as np

from monsterpp.errors import InputError

__all__ = ["ShardEnv", "shard_range", "shard", "threads_per_rank", "resolve_device", "ProcessGroup",
           "RunSummary", "ResultStore", "init_process_group", "THREADS_ENV", "DEFAULT_TIMEOUT"]

T = TypeVar("T")
THREADS_ENV = "MONSTERPP_THREADS"
#: how long a rank waits for the others at a barrier (a resumed rank may have far more left to do)
DEFAULT_TIMEOUT = timedelta(days=2)


@dataclass(frozen=True)
class ShardEnv:
    """This process's place in a ``torchrun`` job (all zero / one outside torchrun)."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    local_world_size: int = 1

    @classmethod
    def from_environ(cls, environ: Optional[Mapping[str, str]] = None) -> "ShardEnv":
        env = os.environ if environ is None else environ
        try:
            world = int(env.get("WORLD_SIZE", "1"))
            rank = int(env.get("RANK", "0"))
            local = int(env.get("LOCAL_RANK", "0"))
            local_world = int(env.get("LOCAL_WORLD_SIZE", str(world)))
        except ValueError:
            raise InputError("RANK, WORLD_SIZE, LOCAL_RANK and LOCAL_WORLD_SIZE must be integers (as torchrun "
                             "sets them)") from None
        if not (world >= 1 and 0 <= rank < world and 0 <= local < max(local_world, 1)):
            raise InputError(f"RANK {rank} / WORLD_SIZE {world} / LOCAL_RANK {local} do not fit together")
        return cls(rank, world, local, max(local_world, 1))

    @property
    def distributed(self) -> bool:
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        return self.rank == 0


def shard_range(n: int, rank: int, world_size: int) -> range:
    """Rank ``rank``'s contiguous block of ``n`` items: blocks in rank order, sizes differing by at most one."""
    return range(rank * n // world_size, (rank + 1) * n // world_size)


def shard(items: Sequence[T], env: ShardEnv) -> List[T]:
    """This rank's block of ``items`` (:func:`shard_range`)."""
    return [items[i] for i in shard_range(len(items), env.rank, env.world_size)]


def threads_per_rank(env: ShardEnv, environ: Optional[Mapping[str, str]] = None) -> int:
    """CPU threads for one rank: ``MONSTERPP_THREADS`` if set, else this machine's cores (those the
    process may use) divided among its ``LOCAL_WORLD_SIZE`` ranks, at least one."""
    env_vars = os.environ if environ is None else environ
    if env_vars.get(THREADS_ENV):
        try:
            n = int(env_vars[THREADS_ENV])
        except ValueError:
            n = 0
        if n < 1:
            raise InputError(f"{THREADS_ENV} must be a positive integer, got {env_vars[THREADS_ENV]!r}")
        return n
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, cores // env.local_world_size)


def resolve_device(name: Optional[str] = "auto", env: Optional[ShardEnv] = None) -> Any:
    """The device of this rank: outside torchrun :func:`monsterpp.device.resolve_device`; under torchrun
    ``auto`` and ``cuda`` mean ``cuda:LOCAL_RANK`` where CUDA exists, ``auto`` the CPU otherwise, which then
    runs :func:`threads_per_rank` threads (set here). An explicit ``cuda:N`` or ``cpu`` is kept."""
    import torch

    from monsterpp.device import resolve_device as plain

    env = ShardEnv.from_environ() if env is None else env
    if not env.distributed:
        return plain(name)
    if name in (None, "auto", "cuda"):
        if torch.cuda.is_available():
            if env.local_rank >= torch.cuda.device_count():
                raise InputError(f"LOCAL_RANK {env.local_rank} has no GPU of its own: this machine has "
                                 f"{torch.cuda.device_count()}; start at most that many processes per node")
            device = torch.device(f"cuda:{env.local_rank}")
        elif name == "cuda":
            return plain(name)  # the error: no CUDA
        else:
            device = torch.device("cpu")
    else:
        device = plain(name)
    if device.type == "cpu":
        torch.set_num_threads(threads_per_rank(env))
    return device


def init_process_group(env: ShardEnv, backend: str, timeout: Optional[timedelta] = None) -> bool:
    """Start ``torch.distributed`` from torchrun's environment when there are several ranks and it is not
    running yet; returns whether this call started it."""
    import torch.distributed as dist

    if not env.distributed or dist.is_initialized():
        return False
    kw = {} if timeout is None else {"timeout": timeout}
    dist.init_process_group(backend=backend, init_method="env://", **kw)
    return True


class ProcessGroup:
    """The coordination of a sharded run (module docstring): ``with ProcessGroup(env) as group: ...``.
    With one rank every call is local."""

    def __init__(self, env: Optional[ShardEnv] = None, timeout: timedelta = DEFAULT_TIMEOUT) -> None:
        self.env = ShardEnv.from_environ() if env is None else env
        self.timeout = timeout
        self._owned = False

    def __enter__(self) -> "ProcessGroup":
        self._owned = init_process_group(self.env, "gloo", self.timeout)
        return self

    def __exit__(self, *exc: Any) -> None:
        if self._owned:
            import torch.distributed as dist

            if exc[0] is None:
                dist.barrier()
            dist.destroy_process_group()
            self._owned = False

    def barrier(self) -> None:
        if self.env.distributed:
            import torch.distributed as dist

            dist.barrier()

    def gather(self, obj: Any) -> List[Any]:
        """Every rank's ``obj``, in rank order (on every rank)."""
        if not self.env.distributed:
            return [obj]
        import torch.distributed as dist

        out: List[Any] = [None] * self.env.world_size
        dist.all_gather_object(out, obj)
        return out

    def broadcast(self, obj: Any) -> Any:
        """Rank 0's ``obj`` on every rank."""
        if not self.env.distributed:
            return obj
        import torch.distributed as dist

        box = [obj]
        dist.broadcast_object_list(box, src=0)
        return box[0]


@dataclass
class RunSummary:
    """What a run did with its items: ``done``, ``skipped`` (complete already) and ``failed`` (name, reason)."""

    done: int = 0
    skipped: int = 0
    failed: List[Tuple[str, str]] = field(default_factory=list)

    @classmethod
    def merge(cls, parts: Iterable["RunSummary"]) -> "RunSummary":
        out = cls()
        for p in parts:
            out.done += p.done
            out.skipped += p.skipped
            out.failed += p.failed
        return out

    @property
    def total(self) -> int:
        return self.done + self.skipped + len(self.failed)

    def line(self, unit: str = "item") -> str:
        """``done 3, skipped 2 (complete already), failed 0 of 5 pairs``."""
        plural = unit if self.total == 1 else unit + "s"
        return (f"done {self.done}, skipped {self.skipped} (complete already), failed {len(self.failed)} "
                f"of {self.total} {plural}")


class ResultStore:
    """Per-item arrays in ``folder``: ``KEY.npz`` with ``value`` (an array), ``name`` and ``runtime_s``,
    each written atomically, so a stored item is complete."""

    def __init__(self, folder: str) -> None:
        self.folder = os.fspath(folder)

    def path(self, key: int) -> str:
        return os.path.join(self.folder, f"{int(key):08d}.npz")

    def has(self, key: int) -> bool:
        return os.path.isfile(self.path(key))

    def save(self, key: int, name: str, value: np.ndarray, runtime_s: float) -> None:
        from monsterpp.data.formats import atomic_write

        os.makedirs(self.folder, exist_ok=True)
        buf = io.BytesIO()
        np.savez(buf, value=np.asarray(value), name=np.asarray(name), runtime_s=np.asarray(float(runtime_s)))
        with atomic_write(self.path(key)) as f:
            f.write(buf.getvalue())

    def load(self, key: int, name: Optional[str] = None) -> Tuple[np.ndarray, float]:
        """``(value, runtime_s)`` of item ``key``; ``name`` (when given) must be the stored one."""
        from monsterpp.data.formats import FormatError

        p = self.path(key)
        try:
            with np.load(p, allow_pickle=False) as z:
                value, stored, dt = z["value"], str(z["name"]), float(z["runtime_s"])
        except FileNotFoundError:
            raise FormatError(f"{p} is missing: the rank that held item {key} did not finish") from None
        except (OSError, ValueError, KeyError) as e:
            raise FormatError(f"cannot read {p}: {e}") from None
        if name is not None and stored != name:
            raise FormatError(f"{p} holds the result of {stored}, not {name}: the folder holds another run's "
                              "results; give an empty one")
        return value, dt
