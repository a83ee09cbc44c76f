"""Disparity for the stereo pairs of a ROS bag, written as files or into a new bag: what ``monsterpp predict
--bag ...`` runs. Reading bags is :mod:`monsterpp.data.bags`, writing them :mod:`monsterpp.data.bag_writer`::

    from monsterpp.bags import BagOutputOptions, finish_out_bag, predict_bag
    from monsterpp.data.bags import StereoBag
    bag = StereoBag.open("drive.bag", "/cam/left/image_raw", "/cam/right/image_raw", sync_tolerance=0.005)
    opts = BagOutputOptions(out_bag="drive_disp.bag")
    summary = predict_bag(model, bag, bag.pairs, outputs=opts)
    finish_out_bag(bag, bag.pairs, opts)

The geometry comes from the bag's ``camera_info`` unless ``calib`` / ``focal`` / ``rectify`` of
:class:`~monsterpp.camera.outputs.ExtraOptions` give it (they win; a warning says so); raw cameras are
rectified first (:class:`~monsterpp.camera.rectify.StereoRectifier`), and every output is then in the
rectified left camera. Per pair:

* without ``out_bag``: the files of ``monsterpp predict`` named by the pair's stamp in nanoseconds
  (``STAMP.pfm``, ``STAMP.png``, ``STAMP_color.png`` on one colour scale, ``STAMP_conf.*``,
  ``STAMP_depth.*``, ``STAMP.ply``, ``STAMP_rect_left/right.png``); ``STAMP.pfm`` is written last, so it
  marks a complete pair.
* with ``out_bag``: ``PREFIX/disparity`` (``stereo_msgs/DisparityImage``), ``PREFIX/depth`` (32FC1 m, NaN
  where none), and as asked ``PREFIX/confidence`` and ``PREFIX/points`` (``PointCloud2``), stamped with
  the left image's header; spooled per pair into ``OUT_BAG.parts/`` and merged in stamp order into the
  bag by :func:`finish_out_bag` (temporary folder, then a rename).

A warm start (``warm_start``) and the colour scale (from the first pair done, unless ``disp_range``)
carry over from pair to pair of one call, so of one rank's block: give ``disp_range`` for one scale.
"""

from __future__ import annotations

import logging
import os
import shutil
import time
from dataclasses import dataclass
from typing import Any, Callable, Dict, Optional, Sequence, Tuple

import numpy as np

from monsterpp.camera.outputs import ExtraOptions, depth_valid_mask
from monsterpp.data.bags import BagPair, StereoBag
from monsterpp.data.calib import StereoCalibration
from monsterpp.data.formats import FormatError
from monsterpp.errors import InputError, MonsterError
from monsterpp.shards import RunSummary

__all__ = ["BagOutputOptions", "BagGeometry", "BagRun", "bag_geometry", "pair_complete", "predict_bag", "finish_out_bag",
           "spool_folder", "spool_path"]

log = logging.getLogger("monsterpp")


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


@dataclass(frozen=True)
class BagGeometry:
    """The pair's geometry: ``rectified`` (depth, points) or ``raw`` cameras (rectify first), and where it
    comes from (``source``: ``camera_info``, a file, or ``--focal``)."""

    rectified: Optional[StereoCalibration] = None
    raw: Optional[StereoCalibration] = None
    source: str = ""

    @property
    def known(self) -> bool:
        return self.rectified is not None or self.raw is not None


def bag_geometry(bag: StereoBag, extras: ExtraOptions, *, needed: bool = False) -> BagGeometry:
    """The geometry a run over ``bag`` uses (module docstring); ``needed``: refuse to go on without one."""
    from monsterpp.camera.outputs import PredictExtras

    explicit = extras.calib or extras.focal is not None or extras.baseline is not None or extras.doffs is not None \
        or extras.rectify
    if extras.preflight and extras.no_preflight:
        raise InputError("`preflight` and `no_preflight` contradict each other; give one")
    if explicit:
        geo = PredictExtras(ExtraOptions(calib=extras.calib, calib_unit=extras.calib_unit, focal=extras.focal,
                                         baseline=extras.baseline, doffs=extras.doffs, rectify=extras.rectify,
                                         rectify_alpha=extras.rectify_alpha))
        if bag.calibration is not None or bag.calibration_error is not None:
            log.warning("warning: the calibration given (%s) replaces the bag's camera_info (%s)",
                        extras.calib or extras.rectify or "focal/baseline", " + ".join(t for t in bag.info_topics if t)
                        or "its camera_info topics")
        return BagGeometry(geo.calib, geo.raw, extras.calib or extras.rectify or "focal/baseline")
    if extras.calib_unit:
        raise InputError("`calib_unit` applies to `calib` or `rectify` files")
    calib = bag.calibration
    if calib is None:
        depth_opts = [f"`{n}`" for n in ("max_depth", "min_confidence", "no_ply")
                      if getattr(extras, n) not in (None, False)]
        if bag.calibration_error is not None and (needed or depth_opts):
            raise FormatError(bag.calibration_error)
        if needed or depth_opts:
            what = " and ".join(depth_opts) + " need" if depth_opts else "this needs"
            raise InputError(f"{what} the focal length and baseline, and {bag.path} has no camera_info beside "
                             f"{bag.left_topic} and {bag.right_topic}; give `left_info_topic` and "
                             "`right_info_topic`, or `calib` FILE, or `focal` and `baseline`")
        if extras.rectify_alpha is not None:
            raise InputError("`rectify_alpha` applies to raw cameras (`rectify` CALIB, or a camera_info of "
                             "unrectified images)")
        return BagGeometry()
    if extras.rectify_alpha is not None and calib.has_rectified:
        raise InputError("`rectify_alpha` applies to raw cameras; the bag's camera_info describe rectified images")
    if calib.has_rectified:
        return BagGeometry(rectified=calib, source=calib.source)
    return BagGeometry(raw=calib, source=calib.source)


def spool_folder(out_bag: str) -> str:
    """Where the pairs of ``out_bag`` are spooled until the bag is written."""
    return os.path.abspath(out_bag).rstrip(os.sep) + ".parts"


def spool_path(out_bag: str, pair: BagPair) -> str:
    return os.path.join(spool_folder(out_bag), f"{pair.index:08d}.spool")


def pair_complete(pair: BagPair, outputs: BagOutputOptions) -> bool:
    """Whether ``pair``'s outputs are complete (its spool file, or ``STAMP.pfm``, which is written last)."""
    if outputs.out_bag:
        return os.path.isfile(spool_path(outputs.out_bag, pair))
    return os.path.isfile(os.path.join(outputs.out, pair.name + ".pfm"))


class _PairRunner:
    """One pair: (rectify) -> (preflight) -> model -> disparity, confidence, depth, points."""

    def __init__(self, model: Any, bag: StereoBag, geometry: BagGeometry, extras: ExtraOptions,
                 outputs: BagOutputOptions, predict_kw: Dict[str, Any]) -> None:
        self.model, self.bag, self.geo, self.extras, self.outputs = model, bag, geometry, extras, outputs
        self.predict_kw = predict_kw
        self.need_conf = bool(extras.confidence or extras.lr_check or extras.min_confidence is not None)
        self.write_conf = bool(extras.confidence or extras.lr_check)
        self.preflight = bool(extras.preflight or (geometry.raw is not None and not extras.no_preflight))
        cfg = getattr(model, "config", None)
        self.max_disp = predict_kw.get("max_disp") or getattr(cfg, "max_disp", None)
        self._rect: Dict[Tuple[int, int], Any] = {}

    def rectifier(self, w: int, h: int) -> Any:
        from monsterpp.camera.rectify import StereoRectifier

        if (w, h) not in self._rect:
            self._rect[(w, h)] = StereoRectifier(self.geo.raw, w, h, alpha=self.extras.rectify_alpha or 0.0)
        return self._rect[(w, h)]

    def __call__(self, pair: BagPair, left: np.ndarray, right: np.ndarray, init: Optional[np.ndarray]
                 ) -> Dict[str, Any]:
        from monsterpp.inference import predict

        rect = None
        if self.geo.raw is not None:
            rect = self.rectifier(left.shape[1], left.shape[0])
            left, right = rect.rectify(left, right)
        if self.preflight:
            from monsterpp.camera.preflight import check_pair

            report = check_pair(left, right, max_disp=self.max_disp)
            for issue in report.warnings:
                log.warning("preflight warning: %s: %s", pair.left.where(), issue)
            report.raise_if_unusable(pair.left.where())
        out = predict(self.model, left, right, confidence=self.need_conf, lr_check=self.extras.lr_check,
                      init_disp=init, **self.predict_kw)
        disp, conf = out if self.need_conf else (out, None)
        res: Dict[str, Any] = {"disp": disp, "conf": conf, "left": left, "right": right, "rect": rect}
        calib = self.geo.rectified if rect is None else rect.rectified
        if calib is not None:
            calib = calib.for_size(disp.shape[1], disp.shape[0])
            depth = calib.depth(disp)
            keep = depth_valid_mask(depth, conf, self.extras.max_depth, self.extras.min_confidence)
            if rect is not None:
                keep &= rect.valid_left
            res.update(calib=calib, depth=depth, keep=keep)
        return res


def _points(res: Dict[str, Any]) -> Tuple[np.ndarray, np.ndarray]:
    from monsterpp.inference import disparity_to_pointcloud

    calib = res["calib"]
    pts, colors = disparity_to_pointcloud(res["disp"], calib.K, float(calib.baseline), res["left"],
                                          doffs=calib.doffs, valid=res["keep"])
    return pts, colors


def _write_files(stem: str, res: Dict[str, Any], runner: _PairRunner, disp_range: Tuple[float, float]) -> None:
    from monsterpp.camera.outputs import write_confidence, write_depth
    from monsterpp.data.formats import atomic_write, write_image, write_kitti_disparity, write_pfm
    from monsterpp.data.pointclouds import write_ply
    from monsterpp.viz import colorize_disparity

    o = runner.outputs
    disp = res["disp"]
    os.makedirs(os.path.dirname(stem) or ".", exist_ok=True)
    if runner.write_conf:
        write_confidence(stem + "_conf", res["conf"])
    if "depth" in res:
        write_depth(stem + "_depth", np.where(res["keep"], res["depth"], 0.0))
        if not runner.extras.no_ply:
            write_ply(stem + ".ply", *_points(res))
    if res["rect"] is not None:
        write_image(stem + "_rect_left.png", res["left"])
        write_image(stem + "_rect_right.png", res["right"])
    write_kitti_disparity(stem + ".png", disp)
    if o.color:
        write_image(stem + "_color.png", colorize_disparity(disp, min_disp=disp_range[0], max_disp=disp_range[1]))
    if o.save_npy:
        with atomic_write(stem + ".npy") as f:
            np.save(f, disp)
    write_pfm(stem + ".pfm", disp)  # last: marks the pair complete


def _spool(pair: BagPair, res: Dict[str, Any], runner: _PairRunner, messages: Any) -> None:
    from monsterpp.data.bag_writer import DISPARITY, IMAGE, POINTS, write_spool

    o = runner.outputs
    prefix = "/" + o.out_prefix.strip("/") if o.out_prefix.strip("/") else ""
    calib = res["calib"]
    stamp, frame = pair.stamp, pair.frame_id
    disp = res["disp"]
    hi = float(runner.max_disp) if runner.max_disp else float(np.nanmax(np.where(np.isfinite(disp), disp, 0.0)))
    msgs = [(f"{prefix}/disparity", DISPARITY, stamp,
             messages.disparity(stamp, frame, disp, focal=calib.focal, baseline=float(calib.baseline),
                                min_disparity=0.0, max_disparity=hi)),
            (f"{prefix}/depth", IMAGE, stamp,
             messages.image32(stamp, frame, np.where(res["keep"], res["depth"], np.nan)))]
    if runner.write_conf:
        msgs.append((f"{prefix}/confidence", IMAGE, stamp, messages.image32(stamp, frame, res["conf"])))
    if o.out_points:
        msgs.append((f"{prefix}/points", POINTS, stamp, messages.points(stamp, frame, *_points(res))))
    write_spool(spool_path(o.out_bag, pair), msgs)


@dataclass
class BagRun:
    """What :func:`predict_bag` did: the ``summary`` (done, skipped, failed pairs), the colour scale
    ``disp_range`` used (``None`` when no pair was done) and the ``seconds`` spent reading and predicting."""

    summary: RunSummary
    disp_range: Optional[Tuple[float, float]]
    seconds: float


def predict_bag(model: Any, bag: StereoBag, pairs: Sequence[BagPair], *, outputs: BagOutputOptions = BagOutputOptions(),
                extras: ExtraOptions = ExtraOptions(), progress: Optional[Callable[[int], None]] = None,
                **predict_kw: Any) -> BagRun:
    """Run ``model`` on ``pairs`` (of ``bag.pairs``) and write their outputs (module docstring).

    ``predict_kw`` go to :func:`monsterpp.inference.predict` (``iters``, ``max_disp``, ``device``,
    ``precision``, ``max_memory``, ``strip_rows``); ``progress(n)`` hears after each pair. Pairs already
    complete are skipped with ``skip_existing``; a pair that fails is recorded with ``keep_going``, else its
    error (naming the topic and frame) is raised."""
    from monsterpp.video import fixed_disparity_range

    geometry = bag_geometry(bag, extras, needed=bool(outputs.out_bag))
    if outputs.out_points and not outputs.out_bag:
        raise InputError("`out_points` applies to `out_bag` (the files already hold NAME.ply)")
    if outputs.out_bag and extras.no_ply:
        raise InputError("`no_ply` applies to the files; an `out_bag` holds points only with `out_points`")
    if outputs.disp_range is not None:
        lo, hi = (float(v) for v in outputs.disp_range)
        if not (np.isfinite(lo) and np.isfinite(hi) and hi > lo):
            raise InputError(f"`disp_range` needs MIN < MAX, got {lo} {hi}")
    runner = _PairRunner(model, bag, geometry, extras, outputs, predict_kw)
    messages = None
    if outputs.out_bag:
        from monsterpp.data.bag_writer import BagMessages

        messages = BagMessages(bag.kind)
        os.makedirs(spool_folder(outputs.out_bag), exist_ok=True)
    summary = RunSummary()
    todo = []
    for pair in pairs:
        if outputs.skip_existing and pair_complete(pair, outputs):
            summary.skipped += 1
        else:
            todo.append(pair)

    def failed(pair: BagPair, e: Exception) -> None:
        where = pair.left.where()
        message = str(e) if (where in str(e) or pair.right.where() in str(e)) else f"{where}: {e}"
        if not outputs.keep_going:
            raise (e if message == str(e) else InputError(message)) from None
        if all(name != pair.name for name, _ in summary.failed):
            summary.failed.append((pair.name, message))

    disp_range = outputs.disp_range
    prev: Optional[np.ndarray] = None
    last = -2
    t0 = time.perf_counter()
    for pair, left, right in bag.frames(todo, on_error=failed):
        init = prev if outputs.warm_start and last == pair.index - 1 else None
        try:
            res = runner(pair, left, right, init)
            scale = disp_range if disp_range is not None else fixed_disparity_range(res["disp"])
            if outputs.out_bag:
                _spool(pair, res, runner, messages)
            else:
                _write_files(os.path.join(outputs.out, pair.name), res, runner, scale)
        except (MonsterError, OSError, ValueError) as e:
            failed(pair, e)
            prev, last = None, -2
            continue
        disp_range = scale
        prev, last = res["disp"], pair.index
        summary.done += 1
        if progress is not None:
            progress(summary.done)
    return BagRun(summary, disp_range, time.perf_counter() - t0)


def finish_out_bag(bag: StereoBag, pairs: Sequence[BagPair], outputs: BagOutputOptions) -> int:
    """Write ``outputs.out_bag`` from the spooled messages of ``pairs`` (every rank's, all done), in stamp
    order, then remove the spool folder. Returns the number of messages written."""
    from monsterpp.data.bag_writer import read_spool, write_bag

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
