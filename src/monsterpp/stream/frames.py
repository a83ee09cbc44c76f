"""What flows through a stream: a :class:`StereoFrame` from a source, a :class:`FrameResult` to the sinks."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Dict, Optional, Tuple

import numpy as np

from monsterpp.inference.results import StereoResult

__all__ = ["StereoFrame", "FrameResult", "frame_error_message"]


@dataclass
class StereoFrame:
    """One stereo pair of a source.

    ``index``: its position in the source (frame ``index + 1`` follows it directly, which is when a warm start
    carries over); ``name``: the stem of its output files; ``left``, ``right``: uint8 RGB ``(H, W, 3)`` views,
    or ``None`` until :meth:`load` reads them through ``loader``; ``stamp``: nanoseconds (a bag's header
    stamp, a live source's capture time), or ``None``; ``frame_id``: the camera frame of the outputs.
    ``where``: how messages name the frame; ``mentions``: texts whose presence in an error's message means
    it already names the frame; ``label``: the name the pair checks report it by; ``error``: why the source
    could not read it (the frame is then a failure, not a pair); ``item``: the source's own record (a
    ``BagPair``, a path pair); ``geometry``: the frame's own :class:`~monsterpp.stream.options.Geometry`
    (a live source whose ``camera_info`` comes with the frames), replacing the run's, or ``None``."""

    index: int
    name: str
    left: Optional[np.ndarray] = None
    right: Optional[np.ndarray] = None
    stamp: Optional[int] = None
    frame_id: str = ""
    where: str = ""
    mentions: Tuple[str, ...] = ()
    label: str = ""
    error: Optional[BaseException] = None
    item: Any = None
    geometry: Any = None
    loader: Optional[Callable[[], Tuple[np.ndarray, np.ndarray]]] = field(default=None, repr=False)

    def load(self) -> "StereoFrame":
        """Read the views (once); a frame built with its views returns at once."""
        if self.left is None and self.loader is not None:
            self.left, self.right = self.loader()
        return self


def frame_error_message(frame: StereoFrame, error: BaseException) -> str:
    """``error``'s message naming ``frame`` (``WHERE: message`` unless it already does)."""
    text = str(error) or type(error).__name__
    if not frame.where or any(m and m in text for m in frame.mentions):
        return text
    return f"{frame.where}: {text}"


@dataclass
class FrameResult:
    """What the processor made of a frame (:class:`~monsterpp.stream.process.FrameProcessor`).

    ``disparity`` ``(H, W)`` float32 px, ``confidence`` ``(H, W)`` in [0, 1] or ``None``, ``prediction`` the
    predictor's :class:`~monsterpp.inference.results.StereoResult` (``mono`` maps, ``iterations``), ``left``/``right``
    the views the network saw (rectified when the rig is raw), ``rectifier`` (raw rigs) or ``None``,
    ``calib`` the rectified calibration at the disparity's size (or ``None``: no depth), ``depth`` ``(H, W)``
    metres and ``keep`` the pixels kept for depth and points (finite, in range, confident, inside the
    rectified view)."""

    frame: StereoFrame
    disparity: np.ndarray
    confidence: Optional[np.ndarray]
    prediction: StereoResult
    left: np.ndarray
    right: np.ndarray
    rectifier: Any = None
    calib: Any = None
    depth: Optional[np.ndarray] = None
    keep: Optional[np.ndarray] = None
    _points: Dict[bool, Tuple[np.ndarray, np.ndarray]] = field(default_factory=dict, repr=False)

    def points(self, *, original_frame: bool = False) -> Tuple[np.ndarray, np.ndarray]:
        """``(xyz (N, 3) float32 m, rgb (N, 3) uint8)`` of the kept pixels, in the rectified left camera,
        or with ``original_frame`` (raw rigs) in the original left camera (``X_o = R1^T X_r``)."""
        if self.calib is None:
            raise ValueError("points need a calibration (the frame has no depth)")
        original_frame = bool(original_frame and self.rectifier is not None)
        if original_frame not in self._points:
            from monsterpp.io.depth import disparity_to_pointcloud

            c = self.calib
            pts, colors = disparity_to_pointcloud(self.disparity, c.K, float(c.baseline), self.left, doffs=c.doffs,
                                                  valid=self.keep)
            if original_frame:
                pts = (pts.astype(np.float64) @ self.rectifier.R1).astype(np.float32)
            self._points[original_frame] = (pts, colors)
        return self._points[original_frame]
