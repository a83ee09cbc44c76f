"""Disparity for the stereo pairs of a ROS bag, written as files or into a new bag: :class:`BagJob`, what
``monsterpp predict --bag ...`` runs, a :class:`~monsterpp.stream.Stream` of
:class:`~monsterpp.stream.BagFrames`, sharded by pair range under torchrun and resumable. Reading bags is
:mod:`monsterpp.io.ros.bags`, writing them :mod:`monsterpp.io.ros.bag_writer`::

    import monsterpp
    from monsterpp.jobs import BagJob

    job = BagJob("drive.bag", "/cam/left/image_raw", "/cam/right/image_raw", out_bag="drive_disp.bag",
                 sync_tolerance=0.005)
    print(job.describe())                                       # what the bag holds, what runs
    job.run(monsterpp.Predictor("default", runtime="openvino"))   # writes drive_disp.bag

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
carry over from pair to pair of one rank's block: give ``disp_range`` for one scale.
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

__all__ = ["BagJob", "BagOutputOptions", "pair_complete", "finish_out_bag", "spool_folder", "spool_path"]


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

    def check(self, options: ExtraOptions) -> Optional[Tuple[float, float]]:
        """Refuse what these outputs cannot write with ``options`` (one line each); returns the colour range
        given, if any."""
        from monsterpp.stream.sinks import check_range

        if options.save_mono:
            raise InputError("`save_mono` applies to image pairs and videos; a bag run writes the stereo outputs")
        if self.out_bag and (self.save_npy or not self.color):
            raise InputError("`save_npy` and `no_color` apply to the files; `out_bag` writes messages")
        if self.out_points and not self.out_bag:
            raise InputError("`out_points` applies to `out_bag` (the files already hold NAME.ply)")
        if self.out_bag and options.no_ply:
            raise InputError("`no_ply` applies to the files; an `out_bag` holds points only with `out_points`")
        return check_range(self.disp_range)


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
    seconds, ``start``/``end``/``every`` of them) into files under ``out`` or into ``out_bag`` (module
    docstring), sharded by pair range and resumable; rank 0 writes the output bag once every rank is done.

    The output options are checked and the bag opened and its pairs matched when it is built
    (:meth:`describe` says what it holds); the selection, the geometry and the output's place are checked by
    :meth:`prepare` (which :meth:`run` calls), so every refusal comes before a model is loaded."""

    def __init__(self, bag: PathLike, left_topic: str, right_topic: str, *, out: PathLike = "out",
                 out_bag: Optional[PathLike] = None, out_prefix: str = "/monsterpp", out_points: bool = False,
                 options: ExtraOptions = ExtraOptions(), left_info_topic: Optional[str] = None,
                 right_info_topic: Optional[str] = None, sync_tolerance: float = 0.0, start: Optional[int] = None,
                 end: Optional[int] = None, every: Optional[int] = None, color: bool = True, save_npy: bool = False,
                 warm_start: bool = False, disp_range: Optional[Tuple[float, float]] = None,
                 job: JobOptions = JobOptions(), env: Optional[ShardEnv] = None) -> None:
        from monsterpp.io.ros.bags import StereoBag, select_pairs

        self.options = options
        self.outputs = BagOutputOptions(out=os.fspath(out), out_bag=None if out_bag is None else os.fspath(out_bag),
                                        out_prefix=out_prefix, out_points=out_points, color=color, save_npy=save_npy,
                                        warm_start=warm_start, disp_range=disp_range,
                                        skip_existing=job.skip_existing, keep_going=job.continues)
        self.color_range = self.outputs.check(options)
        self.job = Job(job, env)
        self.bag = StereoBag.open(bag, left_topic, right_topic, left_info_topic=left_info_topic,
                                  right_info_topic=right_info_topic, sync_tolerance=sync_tolerance)
        self.selected = select_pairs(self.bag.pairs, start, end, every)
        self.sync_tolerance = sync_tolerance
        self.finished = False
        self.geometry: Optional[Geometry] = None
        self.mine: List[Any] = []
        self._prepared = False

    def prepare(self) -> "BagJob":
        """Refuse an empty selection, resolve the geometry (an output bag needs one), check the output bag's
        place and take this rank's pairs, less the complete ones with ``skip_existing`` (once).
        ``finished``: the output bag exists and ``skip_existing`` keeps it."""
        from monsterpp.stream.sources import BagFrames

        if self._prepared:
            return self
        if not self.selected:
            raise InputError(f"no pairs to run in {self.bag.path}: {len(self.bag.pairs)} matched"
                             + ("" if self.bag.pairs else "; no stamps match: give `sync_tolerance` SECONDS"))
        out_bag = self.outputs.out_bag
        self.finished = bool(out_bag and self.job.options.skip_existing and os.path.exists(out_bag))
        if not self.finished:
            self.geometry = resolve_geometry(self.options, BagFrames.geometry_of(self.bag), needed=bool(out_bag))
        if out_bag and not self.finished:
            from monsterpp.io.ros.bag_writer import check_bag_target

            check_bag_target(out_bag, self.bag.kind)
        self.mine = [] if self.finished else self.job.select(self.selected,
                                                             lambda pair: pair_complete(pair, self.outputs))
        self._prepared = True
        return self

    def describe(self) -> str:
        """One line: what the bag holds and what runs."""
        b = self.bag
        tol = f" within {self.sync_tolerance:g} s" if self.sync_tolerance else " (equal stamps)"
        return (f"{b.path}: {len(b.pairs)} matched pair{'' if len(b.pairs) == 1 else 's'}{tol} of "
                f"{b.frames_left} {b.left_topic} and {b.frames_right} {b.right_topic} frames; unmatched: "
                f"{b.unmatched_left} left, {b.unmatched_right} right; running {len(self.selected)}")

    def sink(self, max_disp: Optional[float]) -> Any:
        """The sink of the run: a :class:`~monsterpp.stream.BagSink` (``out_bag``; ``max_disp``: the
        ``DisparityImage``'s maximum disparity) or the files (:class:`~monsterpp.stream.FileSink`, rectified
        frame, one colour scale)."""
        from monsterpp.stream.sinks import BagSink, FileSink

        o = self.outputs
        if o.out_bag:
            return BagSink(o.out_bag, self.bag.kind, prefix=o.out_prefix, points=o.out_points,
                           confidence=self.options.writes_confidence, max_disp=max_disp)
        return FileSink(o.out, self.options, self.prepare().geometry, color=o.color, save_npy=o.save_npy,
                        color_scale=self.color_range or "first", original_frame=False)

    def run(self, model: Any, *, progress: Optional[Callable[[int], None]] = None, overlap: Union[bool, str] = "auto",
            **stream_kw: Any) -> JobResult:
        """Run this rank's pairs with ``model`` (a model, a weights file or name, or a bound
        :class:`monsterpp.Predictor`), gather every rank's counts, and (rank 0, nothing failed) write the
        output bag. ``stream_kw``: as for :meth:`monsterpp.jobs.pairs.PairsJob.run`. ``progress(n)`` hears
        after each pair; a pair that fails is recorded with ``keep_going`` (or ``skip_existing``), else its
        error (naming the topic and frame) is raised. ``overlap``: decode and write in threads while the
        network runs (``"auto"``: when it runs on a GPU)."""
        from monsterpp.stream.process import bind_predictor
        from monsterpp.stream.sources import BagFrames
        from monsterpp.stream.stream import Stream

        try:
            if self.prepare().finished:
                return JobResult(RunSummary(), None, self.job.env.is_main)
            bound = {k: stream_kw.pop(k) for k in ("runtime", "device", "precision", "max_disp", "strip_rows",
                                                    "threads") if k in stream_kw}
            predictor = bind_predictor(model, **bound)
            sink = self.sink(predictor.max_disparity)
            stream = Stream(BagFrames(self.bag, self.mine), predictor, [sink], options=self.options,
                            geometry=self.geometry, warm_start=self.outputs.warm_start,
                            keep_going=self.outputs.keep_going, overlap=overlap, **stream_kw)
            report = stream.run(progress)
            total = gather_report(self.job, report)
            scale = getattr(sink, "scale", None)
            result = JobResult(total, report, self.job.env.is_main, None if scale is None else scale.range)
            if self.outputs.out_bag and not total.failed:
                if self.job.env.is_main:
                    result.messages = finish_out_bag(self.bag, self.selected, self.outputs)
                self.job.group.barrier()
            return result
        finally:
            self.job.close()
