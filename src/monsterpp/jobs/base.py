"""The job type every job shares: sharded by rank under ``torchrun``, resumable, with a summary. The command
line builds the jobs of :mod:`monsterpp.jobs`; a Python user runs them the same way::

    from monsterpp.jobs import BagJob, JobOptions, PairsJob
    from monsterpp.stream import ExtraOptions

    job = PairsJob("left/", "right/", "out", options=ExtraOptions(confidence=True),
                   job=JobOptions(skip_existing=True))          # complete pairs of an earlier run are kept
    result = job.run("default", runtime="openvino")              # a model, a weights name or a Predictor
    print(result.summary.line("pair"))                           # done 3, skipped 2 (complete already), ...

    bag = BagJob("drive.bag", "/cam/left/image_raw", "/cam/right/image_raw", out_bag="drive_disp.bag")
    bag.run("default")                                           # writes drive_disp.bag

Under ``torchrun --nproc_per_node=N`` every rank runs the same script: each takes its block of the items
(:func:`monsterpp.jobs.shards.shard`), and ``result.summary`` holds every rank's counts (on each rank).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, List, Optional, Sequence, Tuple, TypeVar

from monsterpp.core.distributed import ProcessGroup, ShardEnv
from monsterpp.jobs.shards import RunSummary

__all__ = ["JobOptions", "Job", "JobResult", "gather_report"]

T = TypeVar("T")


@dataclass(frozen=True)
class JobOptions:
    """How a job treats its items: ``skip_existing`` keeps the complete outputs of an earlier (killed) run and
    does the rest; ``keep_going`` records an item that fails and goes on (default: with ``skip_existing``)."""

    skip_existing: bool = False
    keep_going: Optional[bool] = None

    @property
    def continues(self) -> bool:
        return self.skip_existing if self.keep_going is None else bool(self.keep_going)


class Job:
    """One run over work items, sharded by rank under torchrun (outside it: one rank).

    ``device(name)``: this rank's device; ``select(items, complete)``: this rank's block, less the complete
    items with ``skip_existing``; ``failed(name, error)``: record a failure; ``gather()``: every rank's counts;
    ``close()``: leave the process group (also on ``with`` exit)."""

    def __init__(self, options: JobOptions = JobOptions(), env: Optional[ShardEnv] = None) -> None:
        self.options = options
        self.env = env or ShardEnv.from_environ()
        self.group = ProcessGroup(self.env).__enter__()
        self.summary = RunSummary()
        self._closed = False

    @property
    def reports(self) -> bool:
        """Whether the run ends with the done/skipped/failed summary (sharded or resumable)."""
        return self.env.distributed or self.options.skip_existing

    def device(self, name: Optional[str]) -> Any:
        from monsterpp.core.device import resolve_device

        return resolve_device(name, self.env)

    def device_name(self, name: Optional[str]) -> Optional[str]:
        """``name`` as this rank's device under torchrun (``auto`` -> ``cuda:LOCAL_RANK`` or ``cpu``, threads
        set); outside it ``auto`` resolved, any other name unchanged."""
        return str(self.device(name)) if self.env.distributed or name in (None, "auto") else name

    def select(self, items: Sequence[T], complete: Optional[Callable[[T], bool]] = None) -> List[T]:
        from monsterpp.jobs.shards import shard

        mine = shard(items, self.env)
        if not self.options.skip_existing or complete is None:
            return mine
        todo = [it for it in mine if not complete(it)]
        self.summary.skipped += len(mine) - len(todo)
        return todo

    def failed(self, name: str, error: Any) -> None:
        self.summary.failed.append((name, str(error)))

    def gather(self) -> RunSummary:
        return RunSummary.merge(self.group.gather(self.summary))

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self.group.__exit__(None, None, None)

    def __enter__(self) -> "Job":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


@dataclass
class JobResult:
    """What a job did: ``summary`` (every rank's done, skipped and failed items), ``report`` (this rank's
    :class:`~monsterpp.stream.StreamReport`), ``is_main`` (rank 0), ``disp_range`` (the colour scale of a
    bag's files, or ``None``) and ``messages`` (written into an output bag, by rank 0)."""

    summary: RunSummary
    report: Any = None
    is_main: bool = True
    disp_range: Optional[Tuple[float, float]] = None
    messages: Optional[int] = None


def gather_report(job: Job, report: Any) -> RunSummary:
    """Add this rank's stream ``report`` (done, failed) to the job's counts; every rank's counts."""
    job.summary.done += report.done
    job.summary.failed += list(report.failed)
    return job.gather()


