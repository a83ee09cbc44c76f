"""Stereo video: disparity for every frame pair of a recording (optionally warm-started from the previous
frame), written as a colour video with one fixed colour scale and, if asked, one PFM per frame::

    from monsterpp.io.video import open_stereo_source
    from monsterpp.jobs.video import predict_video
    source = open_stereo_source("left.mp4", "right.mp4")          # or ("sbs.mp4", side_by_side=True)
    result = predict_video(model, source, "out/left_disp.mp4", warm_start=True, frames_dir="out/frames")

Both run as a :mod:`monsterpp.stream` of :class:`~monsterpp.stream.VideoFrames`; sources and the video
writer are :mod:`monsterpp.io.video` (PyAV, imported on first use).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Iterator, Optional, Sequence, Tuple, Union

from monsterpp.core.types import PathLike
from monsterpp.io.video import Frame, StereoSource

__all__ = ["iter_disparities", "predict_video", "VideoResult", "DEFAULT_FPS"]

DEFAULT_FPS = 10.0  # for image sequences, which carry no frame rate of their own


# ------------------------------------------------------------------------------------------ running
def _stream(model: Any, source: Any, mono: bool, warm_start: bool, overlap: Union[bool, str], precision: str,
            sinks: Sequence[Any] = (), **predict_kw: Any) -> Any:
    from monsterpp.stream.options import ExtraOptions
    from monsterpp.stream.sources import VideoFrames
    from monsterpp.stream.stream import Stream

    kw = {k: v for k, v in predict_kw.items() if v is not None and not (k == "runtime" and v == "torch")}
    if precision != "fp32":
        kw["precision"] = precision
    return Stream(VideoFrames(source), model, sinks, options=ExtraOptions(save_mono=mono), warm_start=warm_start,
                  overlap=overlap, **kw)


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
    run at cuts. ``model``: a model or a bound :class:`monsterpp.Predictor` (then give none of ``iters``,
    ``max_disp``, ``device``, ``precision``, ``runtime``). ``max_memory``, ``mono``, ``until``,
    ``time_budget``: as in :func:`monsterpp.inference.oneshot.predict`; with ``mono`` each item is a
    :class:`~monsterpp.inference.results.StereoResult` (each frame's monocular map aligned to that frame's
    disparity)."""
    stream = _stream(model, source, mono, warm_start, False, precision, runtime=runtime, device=device, iters=iters,
                     max_disp=max_disp, max_memory=max_memory, until=until, time_budget=time_budget)
    for result in stream:
        yield result.prediction if mono else result.disparity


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
                  time_budget: Optional[float] = None, overlap: Union[bool, str] = "auto",
                  adapt: Any = None) -> VideoResult:
    """Run ``model`` (a model or a bound :class:`monsterpp.Predictor`) on every frame pair of ``source`` and
    write the disparity as a Turbo-coloured video.

    ``disp_range=(lo, hi)`` fixes the colour scale (pixels); by default it is taken from the first frame
    (:func:`~monsterpp.stream.sinks.fixed_disparity_range`) and kept for all frames, so colours mean the same disparity
    throughout and do not pulse with the content. ``frames_dir``: also write ``000000.pfm``, ... there.
    ``fps``: output rate (default: the source's, or :data:`DEFAULT_FPS` for image sequences).
    ``precision``: ``"fp32"`` or ``"bf16"``; ``max_memory``: a budget for each frame's forward pass (both
    as in :func:`monsterpp.inference.oneshot.predict`); ``runtime``: what runs the network, ``until``, ``time_budget``:
    the anytime modes (the same).
    ``mono_path``: also write the monocular branch's disparity (each frame's map aligned to its stereo
    disparity, :mod:`monsterpp.inference.results`) as a second video in the same colours, and with ``frames_dir``
    ``000000_mono.pfm`` (relative inverse depth) and ``000000_mono_disp.pfm`` there. ``overlap``: decode and
    encode in threads while the network runs (``"auto"``: when it runs on a GPU). ``adapt``: adapt the model
    as the frames pass (:class:`monsterpp.train.online.OnlineAdapter`, ``Stream(adapt=...)``).
    """
    from monsterpp.stream.sinks import VideoSink, check_range

    disp_range = check_range(disp_range, "the disparity range")
    rate = float(fps or source.fps or DEFAULT_FPS)
    sink = VideoSink(out_path, rate, codec=codec, disp_range=disp_range, frames_dir=frames_dir, mono_path=mono_path)
    try:
        stream = _stream(model, source, mono_path is not None, warm_start, overlap, precision, [sink],
                         runtime=runtime, device=device, iters=iters, max_disp=max_disp, max_memory=max_memory,
                         until=until, time_budget=time_budget, adapt=adapt)
    except BaseException:
        sink.abort()  # nothing of the video is left behind
        raise
    report = stream.run(progress)
    assert sink.disp_range is not None or report.done == 0
    return VideoResult(sink.path, report.done, rate, sink.disp_range or (0.0, 1.0), sink.frames_dir,
                       report.reading + report.network, sink.mono_path)
