"""Disparity for the stereo pairs of a ROS bag, written as files or into a new bag: what ``monsterpp predict
--bag ...`` runs, as a :mod:`monsterpp.stream` of :class:`~monsterpp.stream.BagFrames`. Reading bags is
:mod:`monsterpp.io.ros.bags`, writing them :mod:`monsterpp.io.ros.bag_writer`::

    import monsterpp
    from monsterpp.jobs.bags import BagOutputOptions, finish_out_bag, predict_bag
    from monsterpp.io.ros.bags import StereoBag
    bag = StereoBag.open("drive.bag", "/cam/left/image_raw", "/cam/right/image_raw", sync_tolerance=0.005)
    opts = BagOutputOptions(out_bag="drive_disp.bag")
    run = predict_bag(monsterpp.Predictor("default", runtime="openvino"), bag, bag.pairs, outputs=opts)
    finish_out_bag(bag, bag.pairs, opts)

The geometry comes from the bag's ``camera_info`` unless ``calib`` / ``focal`` / ``rectify`` of
:class:`~monsterpp.stream.ExtraOptions` give it (they win; a warning says so); raw cameras are
rectified first (:class:`~monsterpp.rig.rectify.StereoRectifier`), and every output is then in the
rectified left camera. Per pair:

* without ``out_bag``: the files of ``monsterpp predict`` named by the pair's stamp in nanoseconds
  (``STAMP.pfm``, ``STAMP.png``, ``STAMP_color.png`` on one colour scale, ``STAMP_conf.*``,
  ``STAMP_depth.*``, ``STAMP.ply``, ``STAMP_rect_left/right.png``); ``STAMP.pfm`` is written last, so it
  marks a complete pair.
* with ``out_bag``: ``PREFIX/disparity`` (``stereo_msgs/DisparityImage``), ``PREFIX/depth`` (32FC1 m, NaN
  where none), and as asked ``PREFIX/confidence`` and ``PREFIX/points2`` (``PointCloud2``), stamped with
  the left image's header (:class:`~monsterpp.stream.BagSink`); spooled per pair into ``OUT_BAG.parts/``
  and merged in stamp order into the bag by :func:`finish_out_bag` (temporary folder, then a rename).

A warm start (``warm_start``) and the colour scale (from the first pair done, unless ``disp_range``)
carry over from pair to pair of one call, so of one rank's block: give ``disp_range`` for one scale.
"""

from __future__ import annotations

import os
import shutil
from dataclasses import dataclass
from typing import Any, Callable, List, Optional, Sequence, Tuple, Union

from monsterpp.core.distributed import ShardEnv
from monsterpp.core.errors import InputError
from monsterpp.core.types import PathLike
from monsterpp.io.formats import FormatError
from monsterpp.io.ros.bags import BagPair, StereoBag
from monsterpp.jobs.base import Job, JobOptions, JobResult, gather_report
from monsterpp.jobs.shards import RunSummary
from monsterpp.stream.options import ExtraOptions, Geometry, resolve_geometry

__all__ = ["BagJob", "BagOutputOptions", "BagRun", "bag_geometry", "bag_sink", "pair_complete", "predict_bag", "finish_out_bag",
           "spool_folder", "spool_path"]


@dataclass(frozen=True)
class BagOutputOptions:
    """Where and what :func:`predict_bag` writes (module docstring).

    ``out``: the folder of the files (without ``out_bag``); ``out_bag``: the output bag (ROS 1 ``NAME.bag``
    for a ROS 1 input, a ROS 2 folder in the input's storage otherwise); ``out_prefix``: its topics' prefix;
    ``out_points``: also ``PointCloud2``; ``color`` / ``save_npy``: the colour PNG / ``.npy`` files;
    ``warm_start``; ``disp_range``: the colour scale (px); ``skip_existing``: keep complete pairs;
    ``keep_going``: record a pair that fails and go on (else stop)."""

    out: str = "out"
    out_bag: Optional[str] = None
    out_prefix: str = "/monsterpp"
    out_points: bool = False
    color: bool = True
    save_npy: bool = False
    warm_start: bool = False
    disp_range: Optional[Tuple[float, float]] = None
    skip_existing: bool = False
    keep_going: bool = False


def bag_geometry(bag: StereoBag, extras: ExtraOptions, *, needed: bool = False) -> Geometry:
    """The geometry a run over ``bag`` uses (module docstring); ``needed``: refuse to go on without one."""
    from monsterpp.stream.sources import BagFrames

    return resolve_geometry(extras, BagFrames(bag, ()).geometry, needed=needed)


def spool_folder(out_bag: str) -> str:
    """Where the pairs of ``out_bag`` are spooled until the bag is written."""
    from monsterpp.stream.sinks import BagSink

    return BagSink.spool_folder_of(out_bag)


def spool_path(out_bag: str, pair: BagPair) -> str:
    """The spool file of ``pair`` (:meth:`~monsterpp.stream.BagSink.spool_file_of`)."""
    from monsterpp.stream.sinks import BagSink

    return BagSink.spool_file_of(out_bag, pair.index)


def pair_complete(pair: BagPair, outputs: BagOutputOptions) -> bool:
    """Whether ``pair``'s outputs are complete (its spool file, or ``STAMP.pfm``, which is written last)."""
    from monsterpp.jobs.pairs import pair_complete as files_complete

    if outputs.out_bag:
        return os.path.isfile(spool_path(outputs.out_bag, pair))
    return files_complete(outputs.out, pair.name)


def bag_sink(bag: StereoBag, geometry: Geometry, extras: ExtraOptions, outputs: BagOutputOptions,
             max_disp: Optional[float]) -> Any:
    """The sink of a bag run: a :class:`~monsterpp.stream.BagSink` (``out_bag``) or the files
    (:class:`~monsterpp.stream.FileSink`, rectified frame, one colour scale)."""
    from monsterpp.stream.sinks import BagSink, FileSink

    scale = _check_outputs(extras, outputs) or "first"
    if outputs.out_bag:
        return BagSink(outputs.out_bag, bag.kind, prefix=outputs.out_prefix, points=outputs.out_points,
                       confidence=extras.writes_confidence, max_disp=max_disp)
    return FileSink(outputs.out, extras, geometry, color=outputs.color, save_npy=outputs.save_npy,
                    color_scale=scale, original_frame=False)


def _check_outputs(extras: ExtraOptions, outputs: BagOutputOptions) -> Optional[Tuple[float, float]]:
    """Refuse output options that contradict each other; returns the colour range given, if any."""
    from monsterpp.stream.sinks import check_range

    if outputs.out_points and not outputs.out_bag:
        raise InputError("`out_points` applies to `out_bag` (the files already hold NAME.ply)")
    if outputs.out_bag and extras.no_ply:
        raise InputError("`no_ply` applies to the files; an `out_bag` holds points only with `out_points`")
    return check_range(outputs.disp_range)


@dataclass
class BagRun:
    """What :func:`predict_bag` did: the ``summary`` (done, skipped, failed pairs), the colour scale
    ``disp_range`` used (``None`` when no pair was done or the run wrote a bag) and the ``seconds`` spent
    reading and predicting; ``report``: the stream's counts and times."""

    summary: RunSummary
    disp_range: Optional[Tuple[float, float]]
    seconds: float
    report: Any = None


def predict_bag(model: Any, bag: StereoBag, pairs: Sequence[BagPair], *, outputs: BagOutputOptions = BagOutputOptions(),
                extras: ExtraOptions = ExtraOptions(), progress: Optional[Callable[[int], None]] = None,
                overlap: Union[bool, str] = "auto", **predict_kw: Any) -> BagRun:
    """Run ``model`` (a model or a bound :class:`monsterpp.Predictor`) on ``pairs`` (of ``bag.pairs``) and
    write their outputs (module docstring).

    ``predict_kw``: ``runtime``, ``device``, ``precision``, ``iters``, ``max_disp``, ``strip_rows``,
    ``max_memory``, ``until``, ``time_budget`` (:class:`~monsterpp.stream.Stream`). ``progress(n)`` hears
    after each pair. Pairs already complete are skipped with ``skip_existing``; a pair that fails is
    recorded with ``keep_going``, else its error (naming the topic and frame) is raised. ``overlap``: decode
    and write in threads while the network runs (``"auto"``: when it runs on a GPU)."""
    from monsterpp.stream.sources import BagFrames
    from monsterpp.stream.stream import Stream

    geometry = bag_geometry(bag, extras, needed=bool(outputs.out_bag))
    _check_outputs(extras, outputs)
    todo: List[BagPair] = [p for p in pairs if not (outputs.skip_existing and pair_complete(p, outputs))]
    stream = Stream(BagFrames(bag, todo), model, options=extras, geometry=geometry, warm_start=outputs.warm_start,
                    keep_going=outputs.keep_going, overlap=overlap, **predict_kw)
    sink = bag_sink(bag, geometry, extras, outputs, stream.processor.max_disp)
    stream.sinks = [sink]
    report = stream.run(progress)
    summary = RunSummary(report.done, len(pairs) - len(todo), list(report.failed))
    scale = getattr(sink, "scale", None)
    return BagRun(summary, None if scale is None else scale.range, report.seconds, report)


def finish_out_bag(bag: StereoBag, pairs: Sequence[BagPair], outputs: BagOutputOptions) -> int:
    """Write ``outputs.out_bag`` from the spooled messages of ``pairs`` (every rank's, all done), in stamp
    order, then remove the spool folder. Returns the number of messages written."""
    from monsterpp.io.ros.bag_writer import read_spool, write_bag

    assert outputs.out_bag
    missing = [p for p in pairs if not pair_complete(p, outputs)]
    if missing:
        raise FormatError(f"{len(missing)} of {len(pairs)} pairs have no spooled messages in "
                          f"{spool_folder(outputs.out_bag)} (e.g. {missing[0].left.where()}); rerun with "
                          "`skip_existing` to finish them")

    def messages():
        for pair in sorted(pairs, key=lambda p: (p.stamp, p.index)):
            yield from read_spool(spool_path(outputs.out_bag, pair))

    n = write_bag(outputs.out_bag, bag.kind, messages())
    shutil.rmtree(spool_folder(outputs.out_bag), ignore_errors=True)
    return n


class BagJob:
    """The matched pairs of a ROS bag (``left_topic``/``right_topic``, matched within ``sync_tolerance``
    seconds, ``start``/``end``/``every`` of them) into files under ``out`` or into ``out_bag``
    (:func:`monsterpp.jobs.bags.predict_bag`), sharded by pair range and resumable; rank 0 writes the output bag
    once every rank is done. The bag is opened and its pairs matched when it is built (:meth:`describe` says
    what it holds), the selection and the output checked by :meth:`prepare`."""

    def __init__(self, bag: PathLike, left_topic: str, right_topic: str, *, out: PathLike = "out",
                 out_bag: Optional[PathLike] = None, out_prefix: str = "/monsterpp", out_points: bool = False,
                 options: ExtraOptions = ExtraOptions(), left_info_topic: Optional[str] = None,
                 right_info_topic: Optional[str] = None, sync_tolerance: float = 0.0, start: Optional[int] = None,
                 end: Optional[int] = None, every: Optional[int] = None, color: bool = True, save_npy: bool = False,
                 warm_start: bool = False, disp_range: Optional[Tuple[float, float]] = None,
                 job: JobOptions = JobOptions(), env: Optional[ShardEnv] = None) -> None:
        from monsterpp.io.ros.bags import StereoBag, select_pairs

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
            from monsterpp.io.ros.bag_writer import check_bag_target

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
        """Run this rank's pairs with ``model`` (``predict_kw`` as for :func:`monsterpp.jobs.bags.predict_bag`),
        gather every rank's counts, and (rank 0, nothing failed) write the output bag."""
        try:
            if self.prepare().finished:
                return JobResult(RunSummary(), None, self.job.env.is_main)
            run = predict_bag(model, self.bag, self.mine, outputs=self.outputs, extras=self.options,
                              progress=progress, overlap=overlap, **predict_kw)
            self.job.summary.skipped += run.summary.skipped
            total = gather_report(self.job, run.report)
            result = JobResult(total, run.report, self.job.env.is_main, run.disp_range)
            if self.outputs.out_bag and not total.failed:
                if self.job.env.is_main:
                    result.messages = finish_out_bag(self.bag, self.selected, self.outputs)
                self.job.group.barrier()
            return result
        finally:
            self.job.close()

