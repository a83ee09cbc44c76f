"""This process's place in a ``torchrun`` job, and the little coordination sharded runs and training need.

``torchrun --nproc_per_node=N -m monsterpp predict ...`` starts N processes with ``RANK``, ``WORLD_SIZE``,
``LOCAL_RANK`` and ``LOCAL_WORLD_SIZE`` set (:class:`ShardEnv`; ``srun torchrun ...`` under SLURM sets them
for every node). On the CPU the machine's cores are divided among its ranks (:func:`threads_per_rank`;
``MONSTERPP_THREADS`` sets the count instead). :class:`ProcessGroup` is the coordination the sharded jobs
need (gloo: a barrier, gathering Python objects in rank order), with a long timeout since ranks finish at
different times; :func:`init_process_group` starts ``torch.distributed`` for training as well.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from datetime import timedelta
from typing import Any, List, Mapping, Optional

from monsterpp.core.errors import InputError

__all__ = ["ShardEnv", "threads_per_rank", "ProcessGroup", "init_process_group", "THREADS_ENV", "DEFAULT_TIMEOUT"]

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

