"""The command line's side of sharded, resumable runs (:mod:`monsterpp.shards`): ``--skip-existing``, the
rank's device, the work of this rank, and the summary that rank 0 prints for the whole job."""

from __future__ import annotations

import argparse
import sys
from typing import Any, Callable, List, Optional, Sequence, Tuple, TypeVar

from monsterpp.errors import InputError

__all__ = ["add_skip_existing_argument", "Job", "add_evaluate_shard_arguments", "check_evaluate_sharding",
           "evaluate_stereo", "run_mvs_job"]

T = TypeVar("T")
_SHOWN_FAILURES = 20


def add_skip_existing_argument(p: argparse.ArgumentParser, what: str = "outputs") -> None:
    p.add_argument("--skip-existing", action="store_true",
                   help=f"keep the complete {what} of an earlier (killed) run and do the rest; a pair that fails is "
                        "listed in the summary and the run goes on (exit status 2 at the end)")


class Job:
    """One command's run over work items, sharded by rank under torchrun (outside it: one rank).

    ``device(name)``: this rank's device; ``select(items, complete)``: this rank's block, less the complete
    items with ``--skip-existing``; ``failed(name, error)``: record a failure; ``finish(...)``: gather the
    ranks' counts, print the summary on rank 0, and return the exit status."""

    def __init__(self, args: argparse.Namespace) -> None:
        from monsterpp.shards import ProcessGroup, RunSummary, ShardEnv

        self.env = ShardEnv.from_environ()
        self.skip_existing = bool(getattr(args, "skip_existing", False))
        self.group = ProcessGroup(self.env).__enter__()
        self.summary = RunSummary()

    @property
    def reports(self) -> bool:
        """Whether the run ends with the done/skipped/failed summary (sharded or resumable)."""
        return self.env.distributed or self.skip_existing

    def device(self, name: Optional[str]) -> Any:
        from monsterpp.shards import resolve_device

        return resolve_device(name, self.env)

    def device_name(self, name: Optional[str]) -> Optional[str]:
        """``name`` as this rank's device under torchrun (``auto`` -> ``cuda:LOCAL_RANK`` or ``cpu``, threads
        set); outside it ``auto`` resolved, any other name unchanged."""
        return str(self.device(name)) if self.env.distributed or name in (None, "auto") else name

    def select(self, items: Sequence[T], complete: Optional[Callable[[T], bool]] = None) -> List[T]:
        from monsterpp.shards import shard

        mine = shard(items, self.env)
        if not self.skip_existing or complete is None:
            return mine
        todo = [it for it in mine if not complete(it)]
        self.summary.skipped += len(mine) - len(todo)
        return todo

    def failed(self, name: str, error: Exception) -> None:
        self.summary.failed.append((name, str(error)))

    def say(self, line: str, *, err: bool = False) -> None:
        """A line printed once for the job (by rank 0)."""
        if self.env.is_main:
            print(line, file=sys.stderr if err else sys.stdout)

    def gather(self) -> Any:
        from monsterpp.shards import RunSummary

        return RunSummary.merge(self.group.gather(self.summary))

    def finish(self, unit: str, plain: str, summary: Any = None) -> int:
        """Print the job's summary (``plain`` when the run is neither sharded nor resumable) and close."""
        total = self.gather() if summary is None else summary
        self.close()
        if not self.reports:
            print(plain)
            return 0
        if self.env.is_main:
            print(f"monsterpp: {total.line(unit)}" + (f" by {self.env.world_size} ranks" if self.env.distributed
                                                      else "") + f"; {plain[len('monsterpp: '):]}")
            for name, why in total.failed[:_SHOWN_FAILURES]:
                print(f"monsterpp: failed: {name}: {why}")
            if len(total.failed) > _SHOWN_FAILURES:
                print(f"monsterpp: ... and {len(total.failed) - _SHOWN_FAILURES} more")
        if total.failed:
            if not self.env.is_main:
                return 2
            name, why = total.failed[0]
            raise InputError(f"{len(total.failed)} of {total.total} {unit}s failed (listed above; rerun with "
                             f"--skip-existing to retry them); the first: {why}")
        return 0

    def close(self) -> None:
        self.group.__exit__(None, None, None)


# ------------------------------------------------------------------------------------------ evaluate, mvs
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
    from monsterpp.shards import ShardEnv

    if not stereo and (ShardEnv.from_environ().distributed or args.skip_existing or args.work_dir):
        raise InputError("--suite and the multi-view benchmarks run in one process; torchrun, --skip-existing "
                         "and --work-dir apply to one stereo --dataset")


def evaluate_stereo(job: Job, args: argparse.Namespace, predictor: Any, regions: Sequence[str]) -> Optional[dict]:
    """``evaluate`` of one stereo benchmark: in one process as before, or sharded/resumable through a
    work folder (:mod:`monsterpp.eval.sharded`); ``None`` on ranks other than 0."""
    import os
    import shutil
    import tempfile

    from monsterpp.eval.evaluate import evaluate
    from monsterpp.eval.sharded import evaluate_sharded
    from monsterpp.shards import ResultStore

    kw = dict(split=args.split, protocol=args.protocol, max_samples=args.max_samples, progress=not args.no_progress,
              submission_dir=args.submission, regions=regions, distance_split=args.distance_split)
    if not (job.reports or args.work_dir):
        job.close()
        return evaluate(predictor, args.dataset, args.root, **kw)
    folder, temporary = args.work_dir, False
    if folder is None and args.out:
        folder = os.path.abspath(args.out) + ".parts"
    if folder is None:
        if args.skip_existing:
            raise InputError("--skip-existing keeps per-image predictions: give --work-dir DIR (or --out JSON)")
        made = tempfile.mkdtemp(prefix="monsterpp-eval-") if job.env.is_main else None  # one machine: all ranks see it
        folder, temporary = job.group.broadcast(made), True
    result, mine = evaluate_sharded(predictor, args.dataset, args.root, store=ResultStore(folder), group=job.group,
                                    skip_existing=args.skip_existing, **kw)
    job.summary = mine
    total = job.gather()
    job.close()
    if result is None:
        return None
    if (temporary or not (args.skip_existing or args.work_dir)) and os.path.isdir(folder):
        shutil.rmtree(folder, ignore_errors=True)
    print(f"monsterpp: {total.line('image')}" + (f" by {job.env.world_size} ranks" if job.env.distributed else "")
          + ("" if temporary or not os.path.isdir(folder) else f"; per-image predictions in {folder}"),
          file=sys.stderr)
    return result


def run_mvs_job(job: Job, args: argparse.Namespace, scene: Any, refs: Sequence[int], predictor: Any, options: Any,
                fusion: Any, on_view: Callable[[Any], None], progress: Any) -> Tuple[Any, Optional[Any]]:
    """``mvs`` sharded by reference view (and resumable): each rank writes its views, then rank 0 fuses
    every view's written depth map. Returns ``(views written by this rank, fused cloud or None)``."""
    from monsterpp.mvs.reconstruct import fuse_written_views, output_stems, reconstruct, view_complete

    stems = output_stems(scene)
    todo = job.select(refs, lambda i: view_complete(args.out, stems[i], options))
    result = reconstruct(scene, predictor, args.out, refs=todo, options=options, fusion=None, on_view=on_view,
                         progress=progress)
    job.summary.done += len(result.views)
    total = job.gather()  # every rank's views are written
    fused = None
    if fusion is not None and job.env.is_main:
        fused = fuse_written_views(scene, refs, args.out, fusion, options=options,
                                   multiple=int(getattr(predictor, "multiple", 32)))
    return total, fused
