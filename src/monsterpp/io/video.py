"""Stereo recordings in and videos out: frame pairs from two videos, one side-by-side video or two image
sequences (:func:`open_stereo_source`), and an atomic video writer (:class:`VideoWriter`).

Videos are read and written with PyAV (``pip install av``; its wheels bundle FFmpeg), imported on first
use so the rest of the package works without it. Every count and size is checked when the source is
opened, so a mismatched pair fails at once with a message naming both files instead of after minutes of
inference. Running a model over a source is :mod:`monsterpp.jobs.video`.
"""

from __future__ import annotations

import contextlib
import os
import uuid
from dataclasses import dataclass, field
from fractions import Fraction
from typing import Any, Callable, Iterator, Optional, Tuple

import numpy as np

from monsterpp.core.errors import InputError
from monsterpp.core.types import PathLike
from monsterpp.io.formats import read_image
from monsterpp.io.inputs import common_image_size, is_image_spec, pair_inputs

__all__ = ["StereoSource", "open_stereo_source", "VideoWriter", "read_video_frames", "Frame"]

Frame = np.ndarray  # uint8 (H, W, 3) RGB


def _av() -> Any:
    try:
        import av
    except ImportError:
        raise InputError("reading and writing video needs PyAV: pip install av "
                         "(or the package's extra: pip install 'monsterpp[app]')") from None
    return av


# ------------------------------------------------------------------------------------------ reading
@dataclass
class _VideoInfo:
    path: str
    frames: int
    height: int
    width: int
    fps: Optional[float]


def _probe_video(path: str) -> _VideoInfo:
    """Frame count, size and rate of a video's first video stream, without decoding it."""
    av = _av()
    if not os.path.isfile(path):
        raise FileNotFoundError(f"video not found: {path}")
    try:
        with av.open(path) as container:
            if not container.streams.video:
                raise InputError(f"{path} holds no video stream")
            stream = container.streams.video[0]
            width, height = stream.codec_context.width, stream.codec_context.height
            rate = stream.average_rate or stream.guessed_rate
            frames = int(stream.frames or 0)
            if frames <= 0:
                # Some containers (raw streams, some mkv/avi) do not record the count: count the packets.
                frames = sum(1 for p in container.demux(stream) if p.size)
    except av.FFmpegError as e:
        raise InputError(f"cannot read video {path}: {e}") from None
    if frames <= 0 or not (width and height):
        raise InputError(f"{path} holds no readable video frames")
    return _VideoInfo(path, frames, int(height), int(width), float(rate) if rate else None)


def read_video_frames(path: PathLike) -> Iterator[Frame]:
    """Decode the first video stream of ``path`` as uint8 RGB ``(H, W, 3)`` frames, in order."""
    av = _av()
    path = os.fspath(path)
    try:
        with av.open(path) as container:
            for frame in container.decode(container.streams.video[0]):
                yield frame.to_ndarray(format="rgb24")
    except av.FFmpegError as e:
        raise InputError(f"cannot decode video {path}: {e}") from None


@dataclass
class StereoSource:
    """Frame pairs of one stereo recording. ``len(source)`` frames of ``size = (H, W)`` per view;
    ``fps`` from the video (``None`` for image sequences). Iterating yields ``(left, right)`` uint8
    RGB ``(H, W, 3)`` pairs; ``name`` names the outputs (the left file's stem)."""

    name: str
    frames: int
    size: Tuple[int, int]
    fps: Optional[float]
    _open: Callable[[], Iterator[Tuple[Frame, Frame]]] = field(repr=False)

    def __len__(self) -> int:
        return self.frames

    def __iter__(self) -> Iterator[Tuple[Frame, Frame]]:
        count = 0
        for left, right in self._open():
            if left.shape[:2] != self.size or right.shape[:2] != self.size:
                raise InputError(f"{self.name}: frame {count} is {left.shape[0]}x{left.shape[1]} / "
                                 f"{right.shape[0]}x{right.shape[1]}, expected {self.size[0]}x{self.size[1]} "
                                 "(the frame size changes within the recording)")
            yield left, right
            count += 1
        if count != self.frames:
            raise InputError(f"{self.name}: decoded {count} frames where {self.frames} were announced")


def _two_videos(left: str, right: str) -> StereoSource:
    a, b = _probe_video(left), _probe_video(right)
    if (a.height, a.width) != (b.height, b.width):
        raise InputError(f"the two videos differ in size: {left} is {a.height}x{a.width} (HxW), {right} is "
                         f"{b.height}x{b.width}; a stereo pair needs views of the same size")
    if a.frames != b.frames:
        raise InputError(f"the two videos differ in length: {left} has {a.frames} frames, {right} has "
                         f"{b.frames}; trim them to the same synchronised range")

    def frames() -> Iterator[Tuple[Frame, Frame]]:
        yield from zip(read_video_frames(left), read_video_frames(right))

    return StereoSource(_stem(left), a.frames, (a.height, a.width), a.fps, frames)


def _side_by_side(path: str) -> StereoSource:
    info = _probe_video(path)
    if info.width % 2:
        raise InputError(f"{path} is {info.width} pixels wide; a side-by-side video holds two views of equal "
                         "width, so its width must be even")
    half = info.width // 2

    def frames() -> Iterator[Tuple[Frame, Frame]]:
        for frame in read_video_frames(path):
            yield frame[:, :half], frame[:, half:]

    return StereoSource(_stem(path), info.frames, (info.height, half), info.fps, frames)


def _image_sequences(left: str, right: str) -> StereoSource:
    pairs = pair_inputs(left, right)  # folders paired by file name, globs in sorted order, counts checked
    size = common_image_size(pairs)

    def frames() -> Iterator[Tuple[Frame, Frame]]:
        for _, lp, rp in pairs:
            yield read_image(lp), read_image(rp)

    name = _stem(left.rstrip("/")) if os.path.isdir(left) else _stem(pairs[0][1])
    return StereoSource(name, len(pairs), size, None, frames)


def _stem(path: str) -> str:
    return os.path.splitext(os.path.basename(path))[0] or "video"


def open_stereo_source(left: str, right: Optional[str] = None, *, side_by_side: bool = False) -> StereoSource:
    """Open a stereo recording.

    * ``left`` and ``right`` videos (any container/codec FFmpeg reads), same size and frame count;
    * ``left`` alone with ``side_by_side=True``: one video with the left view in its left half;
    * ``left`` and ``right`` image sequences: two folders (paired by file name) or two glob patterns
      (paired in sorted order), as ``monsterpp predict --left/--right`` takes them.
    """
    left = os.fspath(left)
    if side_by_side:
        if right is not None:
            raise InputError("a side-by-side video holds both views: give one video, not two")
        if is_image_spec(left):
            raise InputError(f"`side_by_side` needs a video file, got {left}")
        return _side_by_side(left)
    if right is None:
        raise InputError(f"one video ({left}) was given: pass the right view's video too, or `side_by_side` "
                         "if both views are side by side in this one")
    right = os.fspath(right)
    kinds = (is_image_spec(left), is_image_spec(right))
    if kinds == (True, True):
        return _image_sequences(left, right)
    if kinds == (False, False):
        return _two_videos(left, right)
    raise InputError(f"{left} and {right} must both be videos or both be image sequences (folders or globs)")


# ------------------------------------------------------------------------------------------ writing
class VideoWriter:
    """Write uint8 RGB frames ``(H, W, 3)`` to a video file, atomically (a hidden temporary file beside
    the target, renamed over it by :meth:`close`; :meth:`abort` or an exception inside ``with`` removes it).

    ``codec="h264"`` (default: H.264 in yuv420p, which players and browsers show; ``crf`` sets the quality,
    lower is better, 0 is lossless in luma) or ``"ffv1"`` (lossless RGB, use a ``.mkv`` name). H.264's
    4:2:0 chroma needs even sizes: odd frames get one replicated row/column at the bottom/right.
    """

    def __init__(self, path: PathLike, fps: float, *, codec: str = "h264", crf: int = 16) -> None:
        av = _av()
        if not fps or fps <= 0:
            raise InputError(f"the frame rate must be positive, got {fps}")
        if codec not in ("h264", "ffv1"):
            raise InputError(f"unknown codec {codec!r}; use h264 or ffv1")
        self.path = os.fspath(path)
        base, ext = os.path.splitext(os.path.basename(self.path))
        # The temporary name keeps the extension: FFmpeg picks the container from it.
        self._tmp = os.path.join(os.path.dirname(os.path.abspath(self.path)), f".{base}.{uuid.uuid4().hex[:12]}.tmp{ext}")
        self.codec, self.crf = codec, int(crf)
        self.rate = Fraction(fps).limit_denominator(1001)
        try:
            self._container = av.open(self._tmp, mode="w")
        except (av.FFmpegError, ValueError) as e:
            raise InputError(f"cannot write video {self.path}: {e}") from None
        self._stream: Any = None
        self.frames = 0

    def _start(self, h: int, w: int) -> None:
        if self.codec == "h264":
            stream = self._container.add_stream("libx264", rate=self.rate)
            stream.pix_fmt = "yuv420p"
            stream.options = {"crf": str(self.crf), "preset": "medium"}
            h, w = h + h % 2, w + w % 2
        else:
            stream = self._container.add_stream("ffv1", rate=self.rate)
            stream.pix_fmt = "bgr0"
        stream.height, stream.width = h, w
        self._stream = stream

    def write(self, frame: np.ndarray) -> None:
        av = _av()
        frame = np.asarray(frame)
        if frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[2] != 3:
            raise InputError(f"video frames must be uint8 (H, W, 3), got {frame.dtype} {tuple(frame.shape)}")
        if self._stream is None:
            self._start(*frame.shape[:2])
            self._size = frame.shape[:2]
        if frame.shape[:2] != self._size:
            raise InputError(f"frame {self.frames} is {frame.shape[0]}x{frame.shape[1]}, the video is "
                             f"{self._size[0]}x{self._size[1]}")
        pad = (self._stream.height - frame.shape[0], self._stream.width - frame.shape[1])
        if any(pad):
            frame = np.pad(frame, ((0, pad[0]), (0, pad[1]), (0, 0)), mode="edge")
        vf = av.VideoFrame.from_ndarray(np.ascontiguousarray(frame), format="rgb24")
        for packet in self._stream.encode(vf):
            self._container.mux(packet)
        self.frames += 1

    def close(self) -> None:
        """Flush the encoder and move the finished file into place."""
        if self._container is None:
            return
        if self._stream is None:
            self.abort()
            raise InputError(f"no frames were written to {self.path}")
        for packet in self._stream.encode():
            self._container.mux(packet)
        self._container.close()
        self._container = None
        os.replace(self._tmp, self.path)

    def abort(self) -> None:
        if self._container is not None:
            with contextlib.suppress(Exception):
                self._container.close()
            self._container = None
        with contextlib.suppress(OSError):
            os.unlink(self._tmp)

    def __enter__(self) -> "VideoWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()
