"""Stereo video: disparity for every frame pair of a recording (optionally warm-started from the previous
frame), written as a colour video with one fixed colour scale and, if asked, one PFM per frame::

    from monsterpp.video import open_stereo_source, predict_video
    source = open_stereo_source("left.mp4", "right.mp4")          # or ("sbs.mp4", side_by_side=True)
    result = predict_video(model, source, "out/left_disp.mp4", warm_start=True, frames_dir="out/frames")

Sources and the video writer are :mod:`monsterpp.data.video` (PyAV, imported on first use).
"""

from __future__ import annotations

import contextlib
import os
import time
from dataclasses import dataclass
from typing import Any, Callable, Iterator, Optional, Sequence, Tuple, Union

import numpy as np

from monsterpp.data.formats import write_pfm
from monsterpp.data.video import Frame, StereoSource, VideoWriter, open_stereo_source, read_video_frames
from monsterpp.errors import InputError
from monsterpp.types import PathLike

__all__ = ["StereoSource", "open_stereo_source", "iter_disparities", "predict_video", "VideoResult",
           "VideoWriter", "read_video_frames", "fixed_disparity_range", "DEFAULT_FPS"]

DEFAULT_FPS = 10.0  # for image sequences, which carry no frame rate of their own


# ------------------------------------------------------------------------------------------ running
def fixed_disparity_range(disp: np.ndarray, percentiles: Tuple[float, float] = (1.0, 99.0)) -> Tuple[float, float]:
    """The colour range a video keeps for every frame, from its first disparity map: the percentiles
    of the finite values (``colorize_disparity``'s per-image default), widened to a span of >= 1 px."""
    d = np.asarray(disp, dtype=np.float64)
    d = d[np.isfinite(d)]
    if d.size == 0:
        return 0.0, 1.0
    lo, hi = (float(v) for v in np.percentile(d, percentiles))
    if hi - lo < 1.0:
        mid = 0.5 * (lo + hi)
        lo, hi = mid - 0.5, mid + 0.5
    return lo, hi


def iter_disparities(model: Any, source: Union[StereoSource, Sequence[Tuple[Frame, Frame]]], *,
                     iters: Optional[int] = None, max_disp: Optional[int] = None, device: Any = None,
                     warm_start: bool = False, precision: str = "fp32",
                     max_memory: Optional[Union[int, str]] = None, runtime: Any = "torch",
                     mono: bool = False, until: Optional[float] = None,
                     time_budget: Optional[float] = None) -> Iterator[Any]:
    """Disparity ``(H, W)`` float32 of every frame pair, in order. With ``warm_start`` each frame's
    iterations start from the previous frame's result (``predict(init_disp=...)``) instead of the
    cost volume's regression: fewer iterations reach the same error on smooth motion, and the
    estimate flickers less. A scene cut is then corrected by the iterations alone, so start a new
    run at cuts. ``precision``, ``max_memory``, ``runtime``, ``mono``, ``until``, ``time_budget``: as in
    :func:`monsterpp.inference.predict`; with ``mono`` each item is a :class:`~monsterpp.results.StereoResult`
    (each frame's monocular map aligned to that frame's disparity)."""
    from monsterpp.inference import predict

    prev: Optional[np.ndarray] = None
    for i, (left, right) in enumerate(source):
        try:
            out = predict(model, left, right, iters=iters, max_disp=max_disp, device=device,
                          init_disp=prev if warm_start else None, precision=precision, max_memory=max_memory,
                          runtime=runtime, mono=mono, until=until, time_budget=time_budget)
        except InputError as e:
            raise InputError(f"frame {i}: {e}") from e
        prev = out.disparity if mono else out
        yield out


@dataclass
class VideoResult:
    """What :func:`predict_video` wrote: ``frames`` frames to ``path`` at ``fps``, coloured over
    ``disp_range`` (pixels), PFMs in ``frames_dir`` (or None), ``seconds`` spent decoding and estimating;
    ``mono_path``: the monocular video (``mono``), or None."""

    path: str
    frames: int
    fps: float
    disp_range: Tuple[float, float]
    frames_dir: Optional[str]
    seconds: float
    mono_path: Optional[str] = None


def predict_video(model: Any, source: StereoSource, out_path: PathLike, *, iters: Optional[int] = None,
                  max_disp: Optional[int] = None, device: Any = None, warm_start: bool = False,
                  disp_range: Optional[Tuple[float, float]] = None, frames_dir: Optional[PathLike] = None,
                  fps: Optional[float] = None, codec: str = "h264",
                  progress: Optional[Callable[[int], None]] = None, precision: str = "fp32",
                  max_memory: Optional[Union[int, str]] = None, runtime: Any = "torch",
                  mono_path: Optional[PathLike] = None, until: Optional[float] = None,
                  time_budget: Optional[float] = None) -> VideoResult:
    """Run ``model`` on every frame pair of ``source`` and write the disparity as a Turbo-coloured video.

    ``disp_range=(lo, hi)`` fixes the colour scale (pixels); by default it is taken from the first frame
    (:func:`fixed_disparity_range`) and kept for all frames, so colours mean the same disparity
    throughout and do not pulse with the content. ``frames_dir``: also write ``000000.pfm``, ... there.
    ``fps``: output rate (default: the source's, or :data:`DEFAULT_FPS` for image sequences).
    ``precision``: ``"fp32"`` or ``"bf16"``; ``max_memory``: a budget for each frame's forward pass (both
    as in :func:`monsterpp.inference.predict`); ``runtime``: what runs the network, ``until``, ``time_budget``:
    the anytime modes (the same).
    ``mono_path``: also write the monocular branch's disparity (each frame's map aligned to its stereo
    disparity, :mod:`monsterpp.results`) as a second video in the same colours, and with ``frames_dir``
    ``000000_mono.pfm`` (relative inverse depth) and ``000000_mono_disp.pfm`` there.
    """
    from monsterpp.viz import colorize_disparity

    if disp_range is not None:
        lo, hi = (float(v) for v in disp_range)
        if not (np.isfinite(lo) and np.isfinite(hi) and hi > lo):
            raise InputError(f"the disparity range needs MIN < MAX, got {lo} {hi}")
        disp_range = (lo, hi)
    rate = float(fps or source.fps or DEFAULT_FPS)
    out_path = os.fspath(out_path)
    os.makedirs(os.path.dirname(os.path.abspath(out_path)), exist_ok=True)
    if frames_dir is not None:
        frames_dir = os.fspath(frames_dir)
        os.makedirs(frames_dir, exist_ok=True)
    seconds = 0.0
    count = 0
    with contextlib.ExitStack() as stack:
        writer = stack.enter_context(VideoWriter(out_path, rate, codec=codec))
        mono_writer = None if mono_path is None else stack.enter_context(VideoWriter(os.fspath(mono_path), rate,
                                                                                     codec=codec))
        it = iter_disparities(model, source, iters=iters, max_disp=max_disp, device=device, warm_start=warm_start,
                              precision=precision, max_memory=max_memory, runtime=runtime, mono=mono_path is not None,
                              until=until, time_budget=time_budget)
        while True:
            t0 = time.perf_counter()
            out = next(it, None)
            seconds += time.perf_counter() - t0
            if out is None:
                break
            disp = out.disparity if mono_writer is not None else out
            if disp_range is None:
                disp_range = fixed_disparity_range(disp)
            writer.write(colorize_disparity(disp, min_disp=disp_range[0], max_disp=disp_range[1]))
            if mono_writer is not None:
                mono_writer.write(colorize_disparity(out.mono_disparity, min_disp=disp_range[0], max_disp=disp_range[1]))
            if frames_dir is not None:
                if mono_writer is not None:
                    write_pfm(os.path.join(frames_dir, f"{count:06d}_mono.pfm"), out.mono)
                    write_pfm(os.path.join(frames_dir, f"{count:06d}_mono_disp.pfm"), out.mono_disparity)
                write_pfm(os.path.join(frames_dir, f"{count:06d}.pfm"), disp)
            count += 1
            if progress is not None:
                progress(count)
    assert disp_range is not None
    return VideoResult(out_path, count, rate, disp_range, frames_dir, seconds,
                       None if mono_path is None else os.fspath(mono_path))
