"""The command line's side of sharded, resumable runs (:mod:`monsterpp.jobs`): ``--skip-existing``, the job of
a command's options, and the summary that rank 0 prints for the whole job."""

from __future__ import annotations

import argparse
import sys
from typing import Any, Optional

from monsterpp.core.errors import InputError

__all__ = ["add_skip_existing_argument", "job_from_args", "say", "finish", "add_evaluate_shard_arguments",
           "check_evaluate_sharding"]

_SHOWN_FAILURES = 20


def add_skip_existing_argument(p: argparse.ArgumentParser, what: str = "outputs") -> None:
    p.add_argument("--skip-existing", action="store_true",
                   help=f"keep the complete {what} of an earlier (killed) run and do the rest; a pair that fails is "
                        "listed in the summary and the run goes on (exit status 2 at the end)")


def job_options(args: argparse.Namespace) -> Any:
    from monsterpp.jobs.base import JobOptions

    return JobOptions(skip_existing=bool(getattr(args, "skip_existing", False)))


def job_from_args(args: argparse.Namespace) -> Any:
    """The :class:`monsterpp.jobs.base.Job` of a command (``--skip-existing``; torchrun's ranks from the
    environment)."""
    from monsterpp.jobs.base import Job

    return Job(job_options(args))


def say(job: Any, line: str, *, err: bool = False) -> None:
    """A line printed once for the job (by rank 0)."""
    if job.env.is_main:
        print(line, file=sys.stderr if err else sys.stdout)


def finish(job: Any, unit: str, plain: str, summary: Optional[Any] = None) -> int:
    """Print the job's summary (``plain`` when the run is neither sharded nor resumable), close the job and
    return the exit status; failures raise one line naming the first."""
    total = job.gather() if summary is None else summary
    job.close()
    if not job.reports:
        print(plain)
        return 0
    if job.env.is_main:
        print(f"monsterpp: {total.line(unit)}" + (f" by {job.env.world_size} ranks" if job.env.distributed
                                                  else "") + f"; {plain[len('monsterpp: '):]}")
        for name, why in total.failed[:_SHOWN_FAILURES]:
            print(f"monsterpp: failed: {name}: {why}")
        if len(total.failed) > _SHOWN_FAILURES:
            print(f"monsterpp: ... and {len(total.failed) - _SHOWN_FAILURES} more")
    if total.failed:
        if not job.env.is_main:
            return 2
        name, why = total.failed[0]
        raise InputError(f"{len(total.failed)} of {total.total} {unit}s failed (listed above; rerun with "
                         f"--skip-existing to retry them); the first: {why}")
    return 0


# ------------------------------------------------------------------------------------------ evaluate
def add_evaluate_shard_arguments(p: argparse.ArgumentParser) -> None:
    """``--skip-existing`` and ``--work-dir`` of ``evaluate``."""
    p.add_argument("--skip-existing", action="store_true",
                   help="keep the per-image predictions an earlier (killed) run left in --work-dir and predict "
                        "the rest; the metrics are computed over all of them")
    p.add_argument("--work-dir", metavar="DIR",
                   help="keep the per-image predictions here (under torchrun: a folder every rank sees; default "
                        "OUT.parts beside --out, removed after a run without --skip-existing)")


def check_evaluate_sharding(args: argparse.Namespace, stereo: bool) -> None:
    """Refuse what runs in one process only (a suite, the multi-view benchmarks) under torchrun."""
    from monsterpp.core.distributed import ShardEnv

    if not stereo and (ShardEnv.from_environ().distributed or args.skip_existing or args.work_dir):
        raise InputError("--suite and the multi-view benchmarks run in one process; torchrun, --skip-existing "
                         "and --work-dir apply to one stereo --dataset")
