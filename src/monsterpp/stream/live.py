"""A live stereo camera through OpenCV's capture API (``cv2.VideoCapture``): one side-by-side device split in
halves, or two devices paired by capture time. The delivery policy of live sources: **the latest pair wins**.
A thread per device grabs frames as they come and keeps the newest few; the stream takes the newest pair when
it is ready for one, so it never works through a backlog. Frames it did not take are counted as dropped, pairs
whose views are further apart in time than the tolerance as unpaired. Stamps are the capture times (ns since
the epoch, taken when a frame is grabbed).

A device is a camera index (``0``) or anything ``cv2.VideoCapture`` opens (a video file, an RTSP or HTTP URL,
a GStreamer pipeline). A file is replayed at its frame rate, from the start again at its end (``loop``), which
is how the tests drive this code through the same capture API as a camera.
"""

from __future__ import annotations

import collections
import os
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable, Deque, Iterator, List, Optional, Sequence, Tuple, Union

import numpy as np

from monsterpp.core.errors import InputError
from monsterpp.stream.frames import StereoFrame
from monsterpp.stream.sinks import Sink

__all__ = ["CameraFrames", "open_camera", "parse_devices", "PreviewSink", "display_available"]

Device = Union[int, str]
#: How many recent frames a device keeps for pairing (the newest is the one taken).
_KEEP = 4


def parse_devices(text: str) -> List[Device]:
    """``"0"`` -> ``[0]``, ``"0,1"`` -> ``[0, 1]``, a path or URL -> ``[it]`` (``"a.mp4,b.mp4"``: two)."""
    parts = [p.strip() for p in str(text).split(",")] if not os.path.exists(str(text)) else [str(text)]
    if not parts or any(not p for p in parts) or len(parts) > 2:
        raise InputError(f"a camera is one device (0, a video file or URL) or two (0,1), got {text!r}")
    return [int(p) if p.isdigit() else p for p in parts]


def open_camera(device: Device, *, width: Optional[int] = None, height: Optional[int] = None,
                fps: Optional[float] = None, capture: Optional[Callable[[Device], Any]] = None) -> Any:
    """``cv2.VideoCapture(device)``, opened, with the size and rate asked for (a device may pick its nearest);
    a device that does not open, or that declares a frame size above the pixel limit of every input
    (:func:`monsterpp.io.formats.check_pixels`), is one line naming it, before a frame is grabbed."""
    if capture is None:
        import cv2

        capture = cv2.VideoCapture
    cap = capture(device)
    if not cap.isOpened():
        cap.release()
        what = f"camera {device}" if isinstance(device, int) else str(device)
        raise InputError(f"{what} does not open through OpenCV's capture API (no such device, busy, or a format "
                         "OpenCV cannot read)")
    import cv2

    for prop, value in ((cv2.CAP_PROP_FRAME_WIDTH, width), (cv2.CAP_PROP_FRAME_HEIGHT, height),
                        (cv2.CAP_PROP_FPS, fps)):
        if value:
            cap.set(prop, float(value))
    w, h = int(cap.get(cv2.CAP_PROP_FRAME_WIDTH) or 0), int(cap.get(cv2.CAP_PROP_FRAME_HEIGHT) or 0)
    if w > 0 and h > 0:  # a device that says nothing of its size is checked by its frames' arrays
        from monsterpp.io.formats import check_pixels

        try:
            check_pixels(h, w, f"camera {device}" if isinstance(device, int) else str(device), hint="")
        except InputError:
            cap.release()
            raise
    return cap


@dataclass
class _Shot:
    seq: int
    stamp: int
    image: np.ndarray  # BGR, as captured


class _Grabber:
    """One device's capture thread: grabs every frame, keeps the newest :data:`_KEEP`, counts those never
    taken. A file is paced at its own rate (``pace`` s per frame) and restarted at its end with ``loop``."""

    def __init__(self, cap: Any, name: str, *, pace: Optional[float], loop: bool) -> None:
        self.cap, self.name, self.pace, self.loop = cap, name, pace, loop
        self.recent: Deque[_Shot] = collections.deque(maxlen=_KEEP)
        self.cond = threading.Condition()
        self.grabbed = 0
        self.ended = False
        self.error: Optional[str] = None
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, name=f"monsterpp-capture-{name}", daemon=True)
        self.thread.start()

    def _next(self) -> Optional[np.ndarray]:
        ok, image = self.cap.read()
        if not ok and self.loop:
            import cv2

            self.cap.set(cv2.CAP_PROP_POS_FRAMES, 0)
            ok, image = self.cap.read()
        return image if ok else None

    def _run(self) -> None:
        due = time.perf_counter()
        try:
            while not self._stop.is_set():
                image = self._next()
                stamp = time.time_ns()
                if image is None:
                    break
                with self.cond:
                    self.recent.append(_Shot(self.grabbed, stamp, image))
                    self.grabbed += 1
                    self.cond.notify_all()
                if self.pace:
                    due += self.pace
                    self._stop.wait(max(0.0, due - time.perf_counter()))
        except Exception as e:  # a device that fails mid-stream ends it; the stream says why
            self.error = f"{self.name}: {type(e).__name__}: {e}"
        finally:
            with self.cond:
                self.ended = True
                self.cond.notify_all()

    def newest_after(self, seq: int, timeout: float) -> Optional[_Shot]:
        """The newest frame later than ``seq``, waiting up to ``timeout`` s; ``None`` when the device ended."""
        deadline = time.perf_counter() + timeout
        with self.cond:
            while not (self.recent and self.recent[-1].seq > seq):
                left = deadline - time.perf_counter()
                if self.ended or left <= 0:
                    return None
                self.cond.wait(left)
            return self.recent[-1]

    def stop(self) -> None:
        self._stop.set()
        self.thread.join(timeout=5.0)
        self.cap.release()


class CameraFrames:
    """Frames of a live stereo camera (module docstring), a source of the stream (``live = True``).

    ``devices``: one device with both views side by side (left view in the left half), or two (left, right)
    whose frames are paired by capture time within ``tolerance`` seconds. ``width``/``height``/``fps``: asked
    of the device(s). ``frames``: stop after so many pairs; ``seconds``: after so long; else it runs until
    :meth:`stop` (the command line's Ctrl-C) or the device ends. ``loop``: restart a video file at its end
    (default: for files). ``wait``: seconds to wait for a device's next frame before it counts as ended.
    ``dropped``: frames grabbed but never taken (a newer one was there first); ``unpaired``: left frames with
    no right frame within the tolerance."""

    live = True
    geometry = None

    def __init__(self, devices: Sequence[Device], *, tolerance: float = 0.02, frames: Optional[int] = None,
                 seconds: Optional[float] = None, width: Optional[int] = None, height: Optional[int] = None,
                 fps: Optional[float] = None, loop: Optional[bool] = None, wait: float = 5.0,
                 capture: Optional[Callable[[Device], Any]] = None) -> None:
        import cv2

        devices = list(devices)
        if len(devices) not in (1, 2):
            raise InputError(f"a stereo camera is one side-by-side device or two devices, got {len(devices)}")
        if not (np.isfinite(tolerance) and tolerance >= 0):
            raise InputError(f"`sync_tolerance` must be a number of seconds >= 0, got {tolerance}")
        for name, value in (("frames", frames), ("seconds", seconds)):
            if value is not None and not value > 0:
                raise InputError(f"`{name}` must be positive, got {value}")
        self.devices, self.tolerance, self.limit, self.seconds, self.wait = devices, tolerance, frames, seconds, wait
        self.dropped = self.unpaired = self.delivered = 0
        self._stop = threading.Event()
        caps = []
        try:
            for d in devices:
                caps.append(open_camera(d, width=width, height=height, fps=fps, capture=capture))
        except BaseException:
            for c in caps:
                c.release()
            raise
        self.fps = float(caps[0].get(cv2.CAP_PROP_FPS) or 0.0) or None
        self.name = "camera" if isinstance(devices[0], int) else os.path.splitext(os.path.basename(str(devices[0])))[0]
        self._grabbers = []
        for d, cap in zip(devices, caps):
            is_file = isinstance(d, str) and os.path.isfile(d)
            rate = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
            self._grabbers.append(_Grabber(cap, f"camera {d}" if isinstance(d, int) else str(d),
                                           pace=(1.0 / rate) if is_file and rate > 0 else None,
                                           loop=is_file if loop is None else bool(loop)))

    def stop(self) -> None:
        """End the stream after the frame in progress (safe from a signal handler)."""
        self._stop.set()

    def close(self) -> None:
        self._stop.set()
        for g in self._grabbers:
            g.stop()

    def __enter__(self) -> "CameraFrames":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def _views(self, shot: _Shot) -> Tuple[np.ndarray, np.ndarray]:
        image = shot.image[:, :, ::-1]  # OpenCV's BGR -> RGB
        if image.shape[1] % 2:
            raise InputError(f"{self._grabbers[0].name} gives {image.shape[1]}-pixel-wide frames; a side-by-side "
                             "camera holds two views of equal width, so its width must be even")
        half = image.shape[1] // 2
        return np.ascontiguousarray(image[:, :half]), np.ascontiguousarray(image[:, half:])

    def _pair(self, left: _Shot) -> Optional[Tuple[np.ndarray, np.ndarray, int]]:
        """The right frame nearest ``left`` in capture time, waiting up to the tolerance for a newer one."""
        right = self._grabbers[1]
        tol_ns = int(round(self.tolerance * 1e9))
        deadline = time.perf_counter() + self.tolerance
        with right.cond:
            while True:
                shot = min(right.recent, key=lambda s: abs(s.stamp - left.stamp), default=None)
                if shot is not None and abs(shot.stamp - left.stamp) <= tol_ns:
                    return left.image[:, :, ::-1].copy(), shot.image[:, :, ::-1].copy(), shot.seq
                wait = deadline - time.perf_counter()
                newer = bool(right.recent) and right.recent[-1].stamp > left.stamp  # no closer one will come
                if newer or wait <= 0 or right.ended:
                    return None
                right.cond.wait(wait)

    def _frame(self, index: int, left: np.ndarray, right: np.ndarray, stamp: int) -> StereoFrame:
        where = f"{self.name} frame {index}"
        return StereoFrame(index, str(stamp), left, right, stamp=stamp, frame_id=self.name, where=where, label=where)

    def __iter__(self) -> Iterator[StereoFrame]:
        start = time.perf_counter()
        seq = -1
        taken_right = -1
        lead = self._grabbers[0]
        try:
            while not self._stop.is_set():
                if self.limit is not None and self.delivered >= self.limit:
                    return
                if self.seconds is not None and time.perf_counter() - start >= self.seconds:
                    return
                shot = lead.newest_after(seq, self.wait)
                if shot is None:
                    if lead.error:
                        raise InputError(lead.error)
                    return
                self.dropped += shot.seq - seq - 1
                seq = shot.seq
                if len(self._grabbers) == 1:
                    left, right = self._views(shot)
                else:
                    paired = self._pair(shot)
                    if paired is None:
                        self.unpaired += 1
                        continue
                    left, right, rseq = paired
                    self.dropped += max(0, rseq - taken_right - 1)
                    taken_right = rseq
                self.delivered += 1
                yield self._frame(self.delivered - 1, left, right, shot.stamp)
        finally:
            self.close()


def display_available() -> bool:
    """Whether a window can be shown (an X or Wayland display on Linux; assumed elsewhere)."""
    import sys

    if sys.platform.startswith("linux"):
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True


class PreviewSink(Sink):
    """A window showing the left view beside the colour disparity of every frame (``cv2.imshow``); ``q`` in
    the window calls ``on_quit``. Only built when asked for and a display exists."""

    def __init__(self, title: str = "monsterpp", on_quit: Optional[Callable[[], None]] = None) -> None:
        from monsterpp.stream.sinks import ColorScale

        self.title, self.on_quit, self.scale = title, on_quit, ColorScale("first")

    def write(self, result: Any) -> None:
        import cv2

        from monsterpp.io.viz import colorize_disparity

        lo_hi = self.scale.for_frame(result.disparity)
        self.scale.keep(lo_hi)
        color = colorize_disparity(result.disparity, min_disp=lo_hi[0], max_disp=lo_hi[1])
        cv2.imshow(self.title, np.concatenate([result.left, color], axis=1)[:, :, ::-1])
        if cv2.waitKey(1) & 0xFF == ord("q") and self.on_quit is not None:
            self.on_quit()

    def close(self) -> None:
        import cv2

        cv2.destroyWindow(self.title)

    abort = close
