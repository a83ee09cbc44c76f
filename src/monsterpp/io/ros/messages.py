"""ROS messages and arrays, both ways: camera images (``sensor_msgs/Image``, ``CompressedImage``) and the
stereo geometry of two ``sensor_msgs/CameraInfo`` in (the conventions are in :mod:`monsterpp.io.ros.bags`); the
output messages out (:class:`OutputMessages`).

The readers take any message with the standard fields as attributes: what ``rosbags`` deserialises, or
``rclpy``'s own classes. :class:`OutputMessages` builds through a given constructor, so a bag and a live
node fill their messages in one way. Nothing here needs a ROS install; errors are
:class:`~monsterpp.io.formats.FormatError` naming the topic and frame.

The output messages:

* ``stereo_msgs/DisparityImage``: a 32FC1 image of the disparity (px), ``f`` (px) and ``T`` (baseline, m),
  ``min_disparity`` / ``max_disparity`` (the range searched), the whole image as ``valid_window``, and
  ``delta_d`` (1/256 px: the resolution of the 16-bit KITTI files);
* ``sensor_msgs/Image`` 32FC1: depth in metres with NaN where there is none (REP 118), or a confidence
  in [0, 1];
* ``sensor_msgs/PointCloud2``: the valid points, ``x y z`` float32 (m, the camera's optical frame) and
  ``rgb`` (float32 holding ``0x00RRGGBB``, PCL's packing), unordered (height 1);
* ``sensor_msgs/CameraInfo`` of a rectified view: ``K``, ``P = [K | 0]``, ``R`` the identity, no distortion
  (what the depth image is in).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Dict, List, Optional, Tuple

import numpy as np

from monsterpp.core.errors import InputError
from monsterpp.io.calib import StereoCalibration
from monsterpp.io.formats import FormatError, check_pixels, decode_image_bytes

__all__ = ["IMAGE_ENCODINGS", "CameraInfo", "decode_image", "calibration_from_camera_info", "default_info_topic",
           "header_stamp", "OutputMessages", "result_messages", "OUTPUT_TOPICS", "DISPARITY", "IMAGE", "POINTS",
           "CAMERA_INFO"]

DISPARITY = "stereo_msgs/msg/DisparityImage"
IMAGE = "sensor_msgs/msg/Image"
POINTS = "sensor_msgs/msg/PointCloud2"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
_FLOAT32 = 7  # sensor_msgs/PointField.FLOAT32

#: ``sensor_msgs/Image`` encodings read: channels and bytes per channel.
IMAGE_ENCODINGS: Dict[str, Tuple[int, int]] = {"rgb8": (3, 1), "bgr8": (3, 1), "rgba8": (4, 1), "bgra8": (4, 1),
                                               "mono8": (1, 1), "mono16": (1, 2)}


def header_stamp(msg: Any) -> int:
    """A message's header stamp in nanoseconds."""
    s = msg.header.stamp
    return int(s.sec) * 1_000_000_000 + int(s.nanosec)


# ------------------------------------------------------------------------------------------ decoding
def decode_image(msg: Any, where: str) -> np.ndarray:
    """A ``sensor_msgs/Image`` or ``CompressedImage`` message as uint8 RGB ``(H, W, 3)``; errors name
    ``where`` (the topic and frame)."""
    if hasattr(msg, "format") and not hasattr(msg, "encoding"):
        return _decode_compressed(msg, where)
    enc = str(msg.encoding).lower()
    if enc not in IMAGE_ENCODINGS:
        raise FormatError(f"{where}: unknown image encoding {msg.encoding!r}; read are "
                          f"{', '.join(IMAGE_ENCODINGS)} and CompressedImage (jpeg, png)")
    ch, size = IMAGE_ENCODINGS[enc]
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    data = np.asarray(msg.data, dtype=np.uint8).reshape(-1)
    if h <= 0 or w <= 0:
        raise FormatError(f"{where}: empty image ({w}x{h})")
    check_pixels(h, w, where, hint="")
    if step < w * ch * size or data.size < h * step:
        raise FormatError(f"{where}: {data.size} bytes of data for a {w}x{h} {enc} image with step {step} "
                          f"(needs {h * max(step, w * ch * size)}): the message is truncated")
    rows = data[: h * step].reshape(h, step)[:, : w * ch * size]
    if size == 2:
        big = bool(getattr(msg, "is_bigendian", 0))
        gray = (np.ascontiguousarray(rows).view(">u2" if big else "<u2").astype(np.uint32) >> 8).astype(np.uint8)
        return np.repeat(gray.reshape(h, w, 1), 3, axis=2)
    px = rows.reshape(h, w, ch)
    if ch == 1:
        return np.repeat(px, 3, axis=2)
    if enc.startswith("bgr"):
        px = px[:, :, 2::-1]
    return np.array(px[:, :, :3], dtype=np.uint8, order="C", copy=True)  # writable, not the message's buffer


def _decode_compressed(msg: Any, where: str) -> np.ndarray:
    fmt = str(msg.format).lower()
    if "compresseddepth" in fmt:
        raise FormatError(f"{where}: CompressedImage format {msg.format!r} is a compressed depth image, not a view")
    # By the files' rules: the header's size checked against the pixel limit before any pixel is decoded.
    img = decode_image_bytes(np.asarray(msg.data, dtype=np.uint8).tobytes(), where, lambda reason: (
        f"{where}: cannot decode the CompressedImage (format {msg.format!r}): {reason}"))
    if img.format not in ("JPEG", "PNG"):
        raise FormatError(f"{where}: CompressedImage holds {img.format}, read are jpeg and png")
    if img.mode in ("I;16", "I;16B", "I;16L", "I"):
        gray = (np.asarray(img).astype(np.uint32) >> 8).astype(np.uint8)
        return np.repeat(gray[:, :, None], 3, axis=2)
    return np.asarray(img.convert("RGB"), dtype=np.uint8).copy()


# ------------------------------------------------------------------------------------------ calibration
@dataclass(frozen=True)
class CameraInfo:
    """The fields of a ``sensor_msgs/CameraInfo`` used here (ROS 1 and ROS 2 spell them differently)."""

    topic: str
    frame_id: str
    width: int
    height: int
    distortion_model: str
    D: np.ndarray
    K: np.ndarray
    R: np.ndarray
    P: np.ndarray

    @classmethod
    def from_message(cls, msg: Any, topic: str) -> "CameraInfo":
        def arr(name: str, shape: Tuple[int, ...]) -> np.ndarray:
            v = getattr(msg, name, None)
            v = getattr(msg, name.upper(), None) if v is None else v
            a = np.asarray(v if v is not None else [], dtype=np.float64).reshape(-1)
            if shape and a.size != int(np.prod(shape)):
                raise FormatError(f"camera_info on {topic}: {name.upper()} has {a.size} values, expected "
                                  f"{int(np.prod(shape))}")
            return a.reshape(shape) if shape else a

        width, height = int(msg.width), int(msg.height)
        if width or height:  # zero: a camera_info that gives no size
            check_pixels(height, width, f"camera_info on {topic} (frame_id {msg.header.frame_id or '-'})", hint="")
        return cls(topic, str(msg.header.frame_id), width, height,
                   str(msg.distortion_model), arr("d", ()), arr("k", (3, 3)), arr("r", (3, 3)), arr("p", (3, 4)))

    @property
    def rectified(self) -> bool:
        """Whether the images are already rectified: no distortion and ``R`` the identity."""
        return not np.any(self.D) and np.allclose(self.R, np.eye(3), atol=1e-9)


def default_info_topic(image_topic: str) -> str:
    """``NS/camera_info`` beside ``NS/image_raw`` (or ``NS/image_raw/compressed``)."""
    t = image_topic.rstrip("/")
    if t.endswith("/compressed"):
        t = t[: -len("/compressed")]
    ns = t.rsplit("/", 1)[0] if "/" in t else ""
    return f"{ns}/camera_info"


def calibration_from_camera_info(left: CameraInfo, right: CameraInfo, *, raw: Optional[bool] = None
                                 ) -> StereoCalibration:
    """The pair's geometry from the two ``camera_info`` (module docstring): rectified, or the raw cameras
    when the images are not rectified. Errors name the topic and frame.

    ``raw``: ``None`` decides by the messages (the raw cameras when ``D`` is not zero or ``R`` not the
    identity); ``False`` takes the rectified geometry of ``P`` alone, as for ``image_rect`` topics, whose
    ``camera_info`` is the raw camera's; ``True`` the raw cameras, to rectify ``image_raw``."""
    where = f"camera_info on {right.topic} (frame_id {right.frame_id or '-'})"
    for info in (left, right):
        if info.P[0, 0] <= 0 or info.P[1, 1] <= 0:
            raise FormatError(f"camera_info on {info.topic} (frame_id {info.frame_id or '-'}) has no focal "
                              "length in P (all zero: an uncalibrated camera)")
    tx = float(right.P[0, 3])
    if tx == 0.0:
        raise FormatError(f"{where} has no baseline: the right camera's P has Tx = 0 (Tx = -fx B); give a "
                          "calibration of the stereo pair (`calib` or `focal` and `baseline`)")
    baseline = -tx / float(right.P[0, 0])
    if baseline <= 0:
        raise FormatError(f"{where}: P gives a negative baseline ({baseline:g} m); are the left and right "
                          "topics swapped?")
    src = f"camera_info {left.topic} + {right.topic}"
    size = (left.width or None, left.height or None)
    if (right.width, right.height) != (left.width, left.height):
        raise FormatError(f"{where} is for {right.width}x{right.height} images, {left.topic} for "
                          f"{left.width}x{left.height}; a stereo pair has views of one size")
    if not raw and (raw is False or (left.rectified and right.rectified)):
        k = np.array(left.P[:3, :3], dtype=np.float64)
        doffs = float(right.P[0, 2] - left.P[0, 2])
        return StereoCalibration(K=k, baseline=baseline, doffs=doffs, width=size[0], height=size[1],
                                 kind="camera_info", source=src)
    for info in (left, right):
        if info.distortion_model not in ("plumb_bob", "rational_polynomial", ""):
            raise FormatError(f"camera_info on {info.topic} (frame_id {info.frame_id or '-'}): distortion model "
                              f"{info.distortion_model!r} cannot be rectified here (plumb_bob, rational_polynomial)")
    r1, r2 = left.R, right.R
    R = r2.T @ r1
    T = -r2.T @ np.array([baseline, 0.0, 0.0])
    return StereoCalibration(width=size[0], height=size[1], K1=left.K.copy(), D1=left.D.copy(), K2=right.K.copy(),
                             D2=right.D.copy(), R=R, T=T, kind="camera_info", source=src)


# ------------------------------------------------------------------------------------------ output messages
def _uint8_view(data: bytes) -> np.ndarray:
    return np.frombuffer(data, dtype=np.uint8)


class OutputMessages:
    """The output messages (module docstring) built with ``make(typename, **fields)`` (``typename`` as
    ``"sensor_msgs/msg/Image"``): ``rosbags``' types for a bag, ``rclpy``'s classes for a live node.
    ``ros1``: ROS 1 field names (``Header.seq``, ``DisparityImage.T``); ``buffer``: how byte arrays are
    given to ``make`` (default: a uint8 array over the bytes)."""

    def __init__(self, make: Callable[..., Any], *, ros1: bool = False,
                 buffer: Callable[[bytes], Any] = _uint8_view) -> None:
        self.make, self.ros1, self.buffer = make, ros1, buffer

    def header(self, stamp: int, frame_id: str) -> Any:
        """A ``std_msgs/Header`` of ``stamp`` (ns) and ``frame_id``."""
        time = self.make("builtin_interfaces/msg/Time", sec=stamp // 1_000_000_000, nanosec=stamp % 1_000_000_000)
        if self.ros1:
            return self.make("std_msgs/msg/Header", seq=0, stamp=time, frame_id=frame_id)
        return self.make("std_msgs/msg/Header", stamp=time, frame_id=frame_id)

    def image32(self, header: Any, values: np.ndarray) -> Any:
        """A 32FC1 ``sensor_msgs/Image`` of ``(H, W)`` ``values``."""
        a = np.ascontiguousarray(np.asarray(values, dtype="<f4"))
        if a.ndim != 2:
            raise FormatError(f"a 32FC1 image takes (H, W) values, got shape {tuple(a.shape)}")
        h, w = a.shape
        return self.make(IMAGE, header=header, height=h, width=w, encoding="32FC1", is_bigendian=0, step=4 * w,
                         data=self.buffer(a.tobytes()))

    def disparity(self, header: Any, disp: np.ndarray, *, focal: float, baseline: float, min_disparity: float,
                  max_disparity: float, delta_d: float = 1.0 / 256.0) -> Any:
        """A ``stereo_msgs/DisparityImage`` of ``disp`` ``(H, W)`` px."""
        h, w = np.asarray(disp).shape
        roi = self.make("sensor_msgs/msg/RegionOfInterest", x_offset=0, y_offset=0, height=h, width=w,
                        do_rectify=False)
        fields = dict(header=header, image=self.image32(header, disp), f=float(focal), valid_window=roi,
                      min_disparity=float(min_disparity), max_disparity=float(max_disparity), delta_d=float(delta_d))
        fields["T" if self.ros1 else "t"] = float(baseline)
        return self.make(DISPARITY, **fields)

    def points(self, header: Any, xyz: np.ndarray, rgb: Optional[np.ndarray]) -> Any:
        """A ``sensor_msgs/PointCloud2`` of ``xyz`` ``(N, 3)`` m and uint8 ``rgb`` ``(N, 3)``."""
        pts = np.asarray(xyz, dtype="<f4").reshape(-1, 3)
        n = pts.shape[0]
        rec = np.zeros(n, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("rgb", "<u4")])
        rec["x"], rec["y"], rec["z"] = pts[:, 0], pts[:, 1], pts[:, 2]
        if rgb is not None:
            c = np.asarray(rgb, dtype=np.uint32).reshape(-1, 3)
            rec["rgb"] = (c[:, 0] << 16) | (c[:, 1] << 8) | c[:, 2]
        fields = [self.make("sensor_msgs/msg/PointField", name=nm, offset=4 * k, datatype=_FLOAT32, count=1)
                  for k, nm in enumerate(("x", "y", "z", "rgb"))]
        return self.make(POINTS, header=header, height=1, width=n, fields=fields, is_bigendian=False, point_step=16,
                         row_step=16 * n, data=self.buffer(rec.tobytes()), is_dense=True)

    def camera_info(self, header: Any, calib: StereoCalibration, width: int, height: int) -> Any:
        """The ``sensor_msgs/CameraInfo`` of a ``width`` x ``height`` rectified left view of ``calib`` (its ``K``)."""
        if calib.K is None:
            raise FormatError(f"{calib.source or 'calibration'}: a camera_info needs the rectified intrinsics")
        k = np.asarray(calib.K, dtype=np.float64)
        p = np.concatenate([k, np.zeros((3, 1))], axis=1)
        roi = self.make("sensor_msgs/msg/RegionOfInterest", x_offset=0, y_offset=0, height=0, width=0,
                        do_rectify=False)
        names = ("D", "K", "R", "P") if self.ros1 else ("d", "k", "r", "p")
        values = (np.zeros(5), k.reshape(-1), np.eye(3).reshape(-1), p.reshape(-1))
        fields: Dict[str, Any] = dict(header=header, height=int(height), width=int(width),
                                      distortion_model="plumb_bob", binning_x=0, binning_y=0, roi=roi)
        for name, value in zip(names, values):
            fields[name] = np.array(value, dtype=np.float64)
        return self.make(CAMERA_INFO, **fields)


#: The output topics of a frame, relative to a bag's prefix or a node's namespace (:func:`result_messages`).
OUTPUT_TOPICS = ("disparity", "depth", "depth/camera_info", "confidence", "points2")


def result_messages(result: Any, out: Any, *, depth: bool = True, camera_info: bool = False,
                    confidence: bool = False, points: bool = False, max_disp: Optional[float] = None
                    ) -> List[Tuple[str, str, Any]]:
    """The output messages of ``result`` (a stream's :class:`~monsterpp.stream.frames.FrameResult`) built by ``out``
    (an :class:`OutputMessages`),
    as ``[(topic, typename, message)]`` with topics of :data:`OUTPUT_TOPICS`, every header the frame's stamp and
    frame id: ``disparity`` (maximum disparity ``max_disp``, else the map's largest), ``depth`` (32FC1 m, NaN
    where none), and as asked ``depth/camera_info``, ``confidence`` and ``points2`` (xyz + rgb)."""
    frame, disp, calib = result.frame, result.disparity, result.calib
    if calib is None or frame.stamp is None:
        raise InputError(f"{frame.where or 'the frame'}: ROS messages need a stamp and the focal length and "
                         "baseline (a camera_info, `calib`, or `focal` and `baseline`)")
    header = out.header(frame.stamp, frame.frame_id)
    hi = float(max_disp) if max_disp else float(np.nanmax(np.where(np.isfinite(disp), disp, 0.0)))
    msgs = [("disparity", DISPARITY, out.disparity(header, disp, focal=calib.focal, baseline=float(calib.baseline),
                                                   min_disparity=0.0, max_disparity=hi))]
    if depth:
        msgs.append(("depth", IMAGE, out.image32(header, np.where(result.keep, result.depth, np.nan))))
    if camera_info:
        msgs.append(("depth/camera_info", CAMERA_INFO, out.camera_info(header, calib, disp.shape[1], disp.shape[0])))
    if confidence:
        msgs.append(("confidence", IMAGE, out.image32(header, result.confidence)))
    if points:
        msgs.append(("points2", POINTS, out.points(header, *result.points())))
    return msgs

