"""Jobs: a stream over many items, sharded by rank under ``torchrun``, resumable, with a summary. The command
line builds these; a Python user runs them the same way::

    from monsterpp.jobs import BagJob, JobOptions, PairsJob
    from monsterpp.stream import ExtraOptions

    job = PairsJob("left/", "right/", "out", options=ExtraOptions(confidence=True),
                   job=JobOptions(skip_existing=True))          # complete pairs of an earlier run are kept
    result = job.run("default", runtime="openvino")              # a model, a weights name or a Predictor
    print(result.summary.line("pair"))                           # done 3, skipped 2 (complete already), ...

    bag = BagJob("drive.bag", "/cam/left/image_raw", "/cam/right/image_raw", out_bag="drive_disp.bag")
    bag.run("default")                                           # writes drive_disp.bag

Under ``torchrun --nproc_per_node=N`` every rank runs the same script: each takes its block of the items
(:func:`monsterpp.shards.shard`), and ``result.summary`` holds every rank's counts (on each rank).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any, Callable, List, Optional, Sequence, Tuple, TypeVar, Union

from monsterpp.errors import InputError
from monsterpp.shards import ProcessGroup, RunSummary, ShardEnv
from monsterpp.stream.options import ExtraOptions
from monsterpp.types import PathLike

__all__ = ["JobOptions", "Job", "JobResult", "PairsJob", "BagJob", "evaluate_job", "reconstruct_job"]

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
        from monsterpp.shards import resolve_device

        return resolve_device(name, self.env)

    def device_name(self, name: Optional[str]) -> Optional[str]:
        """``name`` as this rank's device under torchrun (``auto`` -> ``cuda:LOCAL_RANK`` or ``cpu``, threads
        set); outside it ``auto`` resolved, any other name unchanged."""
        return str(self.device(name)) if self.env.distributed or name in (None, "auto") else name

    def select(self, items: Sequence[T], complete: Optional[Callable[[T], bool]] = None) -> List[T]:
        from monsterpp.shards import shard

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


def _merge(job: Job, report: Any) -> RunSummary:
    job.summary.done += report.done
    job.summary.failed += list(report.failed)
    return job.gather()


class PairsJob:
    """Image pairs (``left``/``right``: files, folders or globs, :func:`monsterpp.data.inputs.pair_inputs`) into
    the files of ``monsterpp predict`` under ``out`` (:func:`monsterpp.pairs.predict_pair_files`), sharded and
    resumable. The pairs are found and the outputs checked against the inputs when it is built."""

    def __init__(self, left: PathLike, right: PathLike, out: PathLike, *, options: ExtraOptions = ExtraOptions(),
                 color: bool = True, save_npy: bool = False, job: JobOptions = JobOptions(),
                 env: Optional[ShardEnv] = None) -> None:
        from monsterpp.data.inputs import pair_inputs
        from monsterpp.pairs import check_no_overwrite, pair_complete, pair_sink

        self.out, self.options, self.color, self.save_npy = os.fspath(out), options, color, save_npy
        _, sink = pair_sink(out, options, color=color, save_npy=save_npy)  # checks the options
        self.pairs = pair_inputs(os.fspath(left), os.fspath(right))
        check_no_overwrite(self.pairs, out, sink.suffixes)
        self.job = Job(job, env)
        self.todo = self.job.select(self.pairs, lambda pair: pair_complete(self.out, pair[0]))

    def run(self, model: Any, *, progress: Optional[Callable[[int], None]] = None, overlap: Union[bool, str] = "auto",
            **predict_kw: Any) -> JobResult:
        """Run this rank's pairs with ``model`` (a model, a weights file or name, or a bound Predictor;
        ``predict_kw`` as for :func:`monsterpp.pairs.predict_pair_files`), gather every rank's counts."""
        from monsterpp.pairs import predict_pair_files

        try:
            report = predict_pair_files(model, self.todo, self.out, options=self.options, color=self.color,
                                        save_npy=self.save_npy, progress=progress,
                                        keep_going=self.job.options.continues, overlap=overlap, **predict_kw)
            return JobResult(_merge(self.job, report), report, self.job.env.is_main)
        finally:
            self.job.close()


class BagJob:
    """The matched pairs of a ROS bag (``left_topic``/``right_topic``, matched within ``sync_tolerance``
    seconds, ``start``/``end``/``every`` of them) into files under ``out`` or into ``out_bag``
    (:func:`monsterpp.bags.predict_bag`), sharded by pair range and resumable; rank 0 writes the output bag
    once every rank is done. The bag is opened and its pairs matched when it is built (:meth:`describe` says
    what it holds), the selection and the output checked by :meth:`prepare`."""

    def __init__(self, bag: PathLike, left_topic: str, right_topic: str, *, out: PathLike = "out",
                 out_bag: Optional[PathLike] = None, out_prefix: str = "/monsterpp", out_points: bool = False,
                 options: ExtraOptions = ExtraOptions(), left_info_topic: Optional[str] = None,
                 right_info_topic: Optional[str] = None, sync_tolerance: float = 0.0, start: Optional[int] = None,
                 end: Optional[int] = None, every: Optional[int] = None, color: bool = True, save_npy: bool = False,
                 warm_start: bool = False, disp_range: Optional[Tuple[float, float]] = None,
                 job: JobOptions = JobOptions(), env: Optional[ShardEnv] = None) -> None:
        from monsterpp.bags import BagOutputOptions
        from monsterpp.data.bags import StereoBag, select_pairs

        if options.save_mono:
            raise InputError("`save_mono` applies to image pairs and videos; a bag run writes the stereo outputs")
        if out_bag and (save_npy or not color):
            raise InputError("`save_npy` and `no_color` apply to the files; `out_bag` writes messages")
        self.options = options
        self.outputs = BagOutputOptions(out=os.fspath(out), out_bag=None if out_bag is None else os.fspath(out_bag),
                                        out_prefix=out_prefix, out_points=out_points, color=color, save_npy=save_npy,
                                        warm_start=warm_start, disp_range=disp_range,
                                        skip_existing=job.skip_existing, keep_going=job.continues)
        self.job = Job(job, env)
        self.bag = StereoBag.open(bag, left_topic, right_topic, left_info_topic=left_info_topic,
                                  right_info_topic=right_info_topic, sync_tolerance=sync_tolerance)
        self.selected = select_pairs(self.bag.pairs, start, end, every)
        self.sync_tolerance = sync_tolerance
        self.finished = False
        self.mine: List[Any] = []
        self._prepared = False

    def prepare(self) -> "BagJob":
        """Refuse an empty selection, check the output bag's place and take this rank's pairs (once; ``run``
        calls it). ``finished``: the output bag exists and ``skip_existing`` keeps it."""
        if self._prepared:
            return self
        if not self.selected:
            raise InputError(f"no pairs to run in {self.bag.path}: {len(self.bag.pairs)} matched"
                             + ("" if self.bag.pairs else "; no stamps match: give `sync_tolerance` SECONDS"))
        out_bag = self.outputs.out_bag
        self.finished = bool(out_bag and self.job.options.skip_existing and os.path.exists(out_bag))
        if out_bag and not self.finished:
            from monsterpp.data.bag_writer import check_bag_target

            check_bag_target(out_bag, self.bag.kind)
        self.mine = [] if self.finished else self.job.select(self.selected)
        self._prepared = True
        return self

    def describe(self) -> str:
        """One line: what the bag holds and what runs."""
        b = self.bag
        tol = f" within {self.sync_tolerance:g} s" if self.sync_tolerance else " (equal stamps)"
        return (f"{b.path}: {len(b.pairs)} matched pair{'' if len(b.pairs) == 1 else 's'}{tol} of "
                f"{b.frames_left} {b.left_topic} and {b.frames_right} {b.right_topic} frames; unmatched: "
                f"{b.unmatched_left} left, {b.unmatched_right} right; running {len(self.selected)}")

    def run(self, model: Any, *, progress: Optional[Callable[[int], None]] = None, overlap: Union[bool, str] = "auto",
            **predict_kw: Any) -> JobResult:
        """Run this rank's pairs with ``model`` (``predict_kw`` as for :func:`monsterpp.bags.predict_bag`),
        gather every rank's counts, and (rank 0, nothing failed) write the output bag."""
        from monsterpp.bags import finish_out_bag, predict_bag

        try:
            if self.prepare().finished:
                return JobResult(RunSummary(), None, self.job.env.is_main)
            run = predict_bag(model, self.bag, self.mine, outputs=self.outputs, extras=self.options,
                              progress=progress, overlap=overlap, **predict_kw)
            self.job.summary.skipped += run.summary.skipped
            total = _merge(self.job, run.report)
            result = JobResult(total, run.report, self.job.env.is_main, run.disp_range)
            if self.outputs.out_bag and not total.failed:
                if self.job.env.is_main:
                    result.messages = finish_out_bag(self.bag, self.selected, self.outputs)
                self.job.group.barrier()
            return result
        finally:
            self.job.close()


def evaluate_job(method: Any, dataset: str, root: PathLike, *, job: Optional[Job] = None,
                 work_dir: Optional[PathLike] = None, out: Optional[PathLike] = None, **evaluate_kw: Any
                 ) -> Tuple[Optional[dict], RunSummary, Optional[str]]:
    """One stereo benchmark, sharded and resumable: each rank predicts its block of the images into a work
    folder (``work_dir``; default ``OUT.parts`` beside ``out``, else a temporary folder removed at the end),
    and rank 0 scores all of them (:func:`monsterpp.eval.sharded.evaluate_sharded`). Without sharding,
    ``skip_existing`` or ``work_dir`` it is :func:`monsterpp.eval.evaluate.evaluate` in one process.

    ``method``: a stereo method (``(left, right) -> disparity``); ``evaluate_kw``: ``split``, ``protocol``,
    ``max_samples``, ``progress``, ``submission_dir``, ``regions``, ``distance_split``. Returns ``(result or
    None on ranks other than 0, every rank's counts, the folder that keeps the predictions or None)``."""
    import shutil
    import tempfile

    from monsterpp.eval.evaluate import evaluate
    from monsterpp.eval.sharded import evaluate_sharded
    from monsterpp.shards import ResultStore

    job = job or Job()
    skip = job.options.skip_existing
    if not (job.reports or work_dir):
        job.close()
        return evaluate(method, dataset, os.fspath(root), **evaluate_kw), RunSummary(), None
    folder, temporary = (None if work_dir is None else os.fspath(work_dir)), False
    if folder is None and out:
        folder = os.path.abspath(os.fspath(out)) + ".parts"
    if folder is None:
        if skip:
            raise InputError("`skip_existing` keeps per-image predictions: give `work_dir` DIR (or `out` JSON)")
        made = tempfile.mkdtemp(prefix="monsterpp-eval-") if job.env.is_main else None  # one machine: all ranks see it
        folder, temporary = job.group.broadcast(made), True
    try:
        result, mine = evaluate_sharded(method, dataset, os.fspath(root), store=ResultStore(folder), group=job.group,
                                        skip_existing=skip, **evaluate_kw)
        job.summary = mine
        total = job.gather()
    finally:
        job.close()
    if result is None:
        return None, total, None
    if (temporary or not (skip or work_dir)) and os.path.isdir(folder):
        shutil.rmtree(folder, ignore_errors=True)
    return result, total, (None if temporary or not os.path.isdir(folder) else folder)


def reconstruct_job(scene: Any, refs: Sequence[int], method: Any, out: PathLike, *, job: Optional[Job] = None,
                    options: Any = None, fusion: Any = None, on_view: Optional[Callable[[Any], None]] = None,
                    progress: Any = None) -> Tuple[RunSummary, Optional[Any]]:
    """MonSter++ MVS over the reference views ``refs`` of ``scene``, sharded by view and resumable: each rank
    writes its views (:func:`monsterpp.mvs.reconstruct.reconstruct`), then rank 0 fuses every view's written
    depth map (``fusion``: :class:`~monsterpp.mvs.fusion.FusionOptions`, or ``None``). Returns ``(every rank's
    counts, the fused cloud on rank 0 or None)``."""
    from monsterpp.mvs.reconstruct import MVSOptions, fuse_written_views, output_stems, reconstruct, view_complete

    job = job or Job()
    options = options or MVSOptions()
    out = os.fspath(out)
    try:
        stems = output_stems(scene)
        todo = job.select(refs, lambda i: view_complete(out, stems[i], options))
        result = reconstruct(scene, method, out, refs=todo, options=options, fusion=None, on_view=on_view,
                             progress=progress)
        job.summary.done += len(result.views)
        total = job.gather()  # every rank's views are written
        fused = None
        if fusion is not None and job.env.is_main:
            fused = fuse_written_views(scene, refs, out, fusion, options=options,
                                       multiple=int(getattr(method, "multiple", 32)))
        return total, fused
    finally:
        job.close()
