"""Where a stream's results go: files per frame (:class:`FileSink`), a colour video (:class:`VideoSink`), the
messages of an output bag (:class:`BagSink`).

A sink has ``write(result)``, ``suffixes`` (the files a frame may write, ``NAME`` + suffix, for the check that
no input is overwritten), ``close()`` after the last frame and ``abort()`` when the run stops on an error or
Ctrl-C. Every file is written atomically, so a file under its final name is complete, and a frame's marker file
is written last (``NAME.pfm``, a bag frame's spool file): what :func:`monsterpp.jobs.pairs.pair_complete` and
:func:`monsterpp.jobs.bags.pair_complete` look for when a run resumes.
"""

from __future__ import annotations

import os
from typing import Optional, Tuple, Union

import numpy as np

from monsterpp.core.errors import InputError
from monsterpp.core.types import PathLike
from monsterpp.stream.frames import FrameResult
from monsterpp.stream.options import MONO_SUFFIXES, ExtraOptions, Geometry
from monsterpp.stream.writers import DISPARITY_SUFFIXES, write_confidence, write_depth, write_disparity, write_mono

__all__ = ["Sink", "FileSink", "VideoSink", "BagSink", "ColorScale", "fixed_disparity_range", "check_range"]


class Sink:
    """The sink interface (module docstring); the methods here do nothing."""

    suffixes: Tuple[str, ...] = ()

    def write(self, result: FrameResult) -> None:
        raise NotImplementedError

    def close(self) -> None:
        pass

    def abort(self) -> None:
        pass


def fixed_disparity_range(disp: np.ndarray, percentiles: Tuple[float, float] = (1.0, 99.0)) -> Tuple[float, float]:
    """The colour range kept for every frame of a stream, from its first disparity map: the percentiles of
    the finite values (``colorize_disparity``'s per-image default), widened to a span of >= 1 px."""
    d = np.asarray(disp, dtype=np.float64)
    d = d[np.isfinite(d)]
    if d.size == 0:
        return 0.0, 1.0
    lo, hi = (float(v) for v in np.percentile(d, percentiles))
    if hi - lo < 1.0:
        mid = 0.5 * (lo + hi)
        lo, hi = mid - 0.5, mid + 0.5
    return lo, hi


def check_range(disp_range: Optional[Tuple[float, float]], name: str = "`disp_range`"
                ) -> Optional[Tuple[float, float]]:
    """``(lo, hi)`` as floats, refusing an empty or non-finite range; ``None`` stays ``None``."""
    if disp_range is None:
        return None
    lo, hi = (float(v) for v in disp_range)
    if not (np.isfinite(lo) and np.isfinite(hi) and hi > lo):
        raise InputError(f"{name} needs MIN < MAX, got {lo} {hi}")
    return lo, hi


class ColorScale:
    """The colour range of a stream's disparity images: ``"frame"`` (each image its own percentiles), or one
    range for all: given as ``(lo, hi)`` px, or taken from the first frame written (``"first"``)."""

    def __init__(self, mode: Union[str, Tuple[float, float]] = "frame") -> None:
        self.per_frame = mode == "frame"
        if not isinstance(mode, str):
            self.range: Optional[Tuple[float, float]] = check_range(mode)
        elif mode in ("frame", "first"):
            self.range = None
        else:
            raise InputError(f"a colour scale is 'frame', 'first' or (MIN, MAX), got {mode!r}")

    def for_frame(self, disp: np.ndarray) -> Optional[Tuple[float, float]]:
        """The range to colour ``disp`` with (``None``: its own percentiles); :meth:`keep` fixes it."""
        if self.per_frame:
            return None
        return self.range if self.range is not None else fixed_disparity_range(disp)

    def keep(self, used: Optional[Tuple[float, float]]) -> None:
        if not self.per_frame and self.range is None:
            self.range = used


class FileSink(Sink):
    """The files of ``monsterpp predict`` under ``out``, named by the frame's ``name``
    (:mod:`monsterpp.stream.writers` lists them): the disparity (``NAME.pfm`` last: it marks the frame
    complete), and as ``options`` ask the confidence, depth, point cloud, rectified views and monocular maps.

    ``color``/``save_npy``: the colour PNG / ``.npy``; ``color_scale``: :class:`ColorScale`'s mode;
    ``original_frame``: for raw cameras also map the results onto the original left image (``NAME_orig.*``)
    and write the point cloud in the original camera's frame (else every output is in the rectified one)."""

    def __init__(self, out: PathLike, options: ExtraOptions = ExtraOptions(), geometry: Geometry = Geometry(), *,
                 color: bool = True, save_npy: bool = False, color_scale: Union[str, Tuple[float, float]] = "frame",
                 original_frame: bool = True) -> None:
        self.out, self.options, self.geometry = os.fspath(out), options, geometry
        self.color, self.save_npy, self.original_frame = color, save_npy, original_frame
        self.scale = ColorScale(color_scale)

    @property
    def suffixes(self) -> Tuple[str, ...]:
        o, raw = self.options, self.geometry.raw is not None
        out = list(DISPARITY_SUFFIXES) + (["_conf.png", "_conf.pfm"] if o.needs_confidence else [])
        if self.geometry.known:
            out += ["_depth.pfm", "_depth.png", ".ply"]
        if raw:
            out += ["_rect_left.png", "_rect_right.png"]
        if raw and self.original_frame:
            out += ["_orig.pfm", "_orig.png", "_depth_orig.pfm", "_depth_orig.png", "_conf_orig.png", "_conf_orig.pfm"]
        if o.save_mono:
            out += list(MONO_SUFFIXES)
        return tuple(out)

    def write(self, result: FrameResult) -> None:
        from monsterpp.io.formats import write_image

        o, rect, disp = self.options, result.rectifier, result.disparity
        stem = os.path.join(self.out, result.frame.name)
        os.makedirs(os.path.dirname(stem) or ".", exist_ok=True)
        if rect is not None:
            write_image(stem + "_rect_left.png", result.left)
            write_image(stem + "_rect_right.png", result.right)
        if o.save_mono:
            write_mono(stem, result.prediction)
        if o.writes_confidence:
            write_confidence(stem + "_conf", result.confidence)
        if result.calib is not None:
            write_depth(stem + "_depth", np.where(result.keep, result.depth, 0.0))
            if not o.no_ply:
                from monsterpp.io.pointclouds import write_ply

                write_ply(stem + ".ply", *result.points(original_frame=self.original_frame))
        if rect is not None and self.original_frame:
            self._write_original(stem, result)
        used = self.scale.for_frame(disp)
        write_disparity(stem, disp, color=self.color, save_npy=self.save_npy, color_range=used)
        self.scale.keep(used)

    def _write_original(self, stem: str, result: FrameResult) -> None:
        from monsterpp.io.formats import write_kitti_disparity, write_pfm

        rect, disp, conf = result.rectifier, result.disparity, result.confidence
        disp_o = rect.to_original(np.where(rect.valid_left, disp, np.inf))
        write_pfm(stem + "_orig.pfm", disp_o)
        write_kitti_disparity(stem + "_orig.png", np.where(np.isfinite(disp_o), disp_o, 0.0), np.isfinite(disp_o))
        write_depth(stem + "_depth_orig", rect.depth_to_original(np.where(result.keep, result.depth, 0.0)))
        if conf is not None and self.options.writes_confidence:
            write_confidence(stem + "_conf_orig", np.nan_to_num(rect.to_original(conf, invalid=0.0)))


class VideoSink(Sink):
    """A Turbo-coloured disparity video at ``path`` (``fps``, ``codec``) on one colour scale (``disp_range``
    px, else the first frame's: :func:`fixed_disparity_range`), and as asked ``000000.pfm``, ... in
    ``frames_dir`` and the monocular branch's video at ``mono_path`` (same colours; with ``frames_dir`` also
    ``000000_mono.pfm`` and ``000000_mono_disp.pfm``). The video exists under its name only once
    :meth:`close` finished it."""

    def __init__(self, path: PathLike, fps: float, *, codec: str = "h264",
                 disp_range: Optional[Tuple[float, float]] = None, frames_dir: Optional[PathLike] = None,
                 mono_path: Optional[PathLike] = None) -> None:
        from monsterpp.io.video import VideoWriter

        self.path = os.fspath(path)
        self.scale = ColorScale(check_range(disp_range, "the disparity range") or "first")
        os.makedirs(os.path.dirname(os.path.abspath(self.path)), exist_ok=True)
        self.frames_dir = None if frames_dir is None else os.fspath(frames_dir)
        if self.frames_dir is not None:
            os.makedirs(self.frames_dir, exist_ok=True)
        self.mono_path = None if mono_path is None else os.fspath(mono_path)
        self.count = 0
        self._writers = [VideoWriter(self.path, fps, codec=codec)]
        if self.mono_path is not None:
            self._writers.append(VideoWriter(self.mono_path, fps, codec=codec))

    @property
    def disp_range(self) -> Optional[Tuple[float, float]]:
        return self.scale.range

    def write(self, result: FrameResult) -> None:
        from monsterpp.io.formats import write_pfm
        from monsterpp.io.viz import colorize_disparity

        disp = result.disparity
        lo, hi = self.scale.for_frame(disp)
        self.scale.keep((lo, hi))
        self._writers[0].write(colorize_disparity(disp, min_disp=lo, max_disp=hi))
        mono = result.prediction if self.mono_path is not None else None
        if mono is not None:
            self._writers[1].write(colorize_disparity(mono.mono_disparity, min_disp=lo, max_disp=hi))
        if self.frames_dir is not None:
            if mono is not None:
                write_pfm(os.path.join(self.frames_dir, f"{self.count:06d}_mono.pfm"), mono.mono)
                write_pfm(os.path.join(self.frames_dir, f"{self.count:06d}_mono_disp.pfm"), mono.mono_disparity)
            write_pfm(os.path.join(self.frames_dir, f"{self.count:06d}.pfm"), disp)
        self.count += 1

    def close(self) -> None:
        for w in self._writers:
            w.close()

    def abort(self) -> None:
        for w in self._writers:
            w.abort()


class BagSink(Sink):
    """The messages of an output bag, spooled per frame into ``OUT_BAG.parts/`` (a frame's spool file is its
    marker) and merged into the bag by :func:`monsterpp.jobs.bags.finish_out_bag`: ``PREFIX/disparity``
    (``stereo_msgs/DisparityImage``, maximum disparity ``max_disp`` or the map's largest), ``PREFIX/depth``
    (32FC1 m, NaN where none), ``PREFIX/confidence`` (``confidence``) and ``PREFIX/points2`` (``points``:
    ``PointCloud2`` xyz + rgb), stamped with the frame's stamp and frame id (:func:`result_messages`)."""

    def __init__(self, out_bag: PathLike, kind: str, *, prefix: str = "/monsterpp", points: bool = False,
                 confidence: bool = False, max_disp: Optional[float] = None) -> None:
        from monsterpp.io.ros.bag_writer import BagMessages

        self.out_bag = os.fspath(out_bag)
        self.prefix = "/" + prefix.strip("/") if prefix.strip("/") else ""
        self.points, self.confidence, self.max_disp = points, confidence, max_disp
        self.messages = BagMessages(kind)
        os.makedirs(self.spool_folder, exist_ok=True)

    @staticmethod
    def spool_folder_of(out_bag: PathLike) -> str:
        """Where the frames of ``out_bag`` are spooled until the bag is written."""
        return os.path.abspath(os.fspath(out_bag)).rstrip(os.sep) + ".parts"

    @staticmethod
    def spool_file_of(out_bag: PathLike, index: int) -> str:
        """The spool file of frame ``index`` of ``out_bag`` (written last for the frame: its marker)."""
        return os.path.join(BagSink.spool_folder_of(out_bag), f"{index:08d}.spool")

    @property
    def spool_folder(self) -> str:
        return self.spool_folder_of(self.out_bag)

    def write(self, result: FrameResult) -> None:
        from monsterpp.io.ros.bag_writer import write_spool
        from monsterpp.io.ros.messages import result_messages

        m, stamp = self.messages, result.frame.stamp
        msgs = result_messages(result, m.out, confidence=self.confidence, points=self.points, max_disp=self.max_disp)
        write_spool(self.spool_file_of(self.out_bag, result.frame.index),
                    [(f"{self.prefix}/{topic}", typename, stamp, m.serialize(msg, typename))
                     for topic, typename, msg in msgs])
