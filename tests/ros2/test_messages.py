"""The node's messages are ``predict --out-bag``'s: one builder (:func:`monsterpp.io.ros.messages.result_messages`)
with rclpy's classes or rosbags' types, equal field by field on the wire (the CDR padding bytes differ:
rosbags writes zeros, Fast CDR leaves them as they were)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("rosbags", reason="the bag's messages need rosbags (pip install 'monsterpp[ros]')")
pytest.importorskip("rclpy", reason="the node's messages need rclpy (pip install 'monsterpp[ros2]')")
from monsterpp.io.calib import calibration_from_focal_baseline  # noqa: E402
from monsterpp.io.ros.messages import OUTPUT_TOPICS, result_messages  # noqa: E402
from monsterpp.stream.frames import FrameResult, StereoFrame  # noqa: E402


def _result(h=12, w=20):
    rng = np.random.default_rng(3)
    left, right = (rng.integers(0, 256, (h, w, 3), dtype=np.uint8) for _ in range(2))
    disp = rng.uniform(1.0, 9.0, (h, w)).astype(np.float32)
    conf = rng.uniform(0.0, 1.0, (h, w)).astype(np.float32)
    frame = StereoFrame(0, "s", left, right, stamp=1_700_000_000_123_456_789, frame_id="left_optical")
    calib = calibration_from_focal_baseline(50.0, 0.2, 1.5).for_size(w, h)
    result = FrameResult(frame, disp, conf, None, left, right, calib=calib, depth=calib.depth(disp))
    result.keep = conf > 0.3
    return result


def _fields(msg):
    """A rosbags message as nested plain values."""
    import dataclasses

    if dataclasses.is_dataclass(msg):
        return {f.name: _fields(getattr(msg, f.name)) for f in dataclasses.fields(msg) if f.name != "__msgtype__"}
    if isinstance(msg, (list, tuple)):
        return [_fields(v) for v in msg]
    if isinstance(msg, np.ndarray):
        return (msg.dtype.str, msg.tolist())
    return msg


def test_every_output_message_holds_on_the_wire_what_the_bag_holds():
    from rclpy.serialization import serialize_message

    from monsterpp.io.ros.bag_writer import BagMessages
    from monsterpp.ros2.publish import rclpy_messages

    result = _result()
    kw = dict(camera_info=True, confidence=True, points=True, max_disp=192)
    bag = BagMessages("ros2-sqlite3")
    want = [(t, m, bag.serialize(msg, m)) for t, m, msg in result_messages(result, bag.out, **kw)]
    got = [(t, m, serialize_message(msg)) for t, m, msg in result_messages(result, rclpy_messages(), **kw)]
    assert [t for t, _, _ in got] == list(OUTPUT_TOPICS)
    for (t, m, a), (_, _, b) in zip(want, got):
        assert len(a) == len(b), t
        assert _fields(bag.ts.deserialize_cdr(b, m)) == _fields(bag.ts.deserialize_cdr(a, m)), t


def test_the_depth_camera_info_describes_the_rectified_view():
    from monsterpp.ros2.publish import rclpy_messages

    result = _result()
    msgs = {t: msg for t, _, msg in result_messages(result, rclpy_messages(), camera_info=True)}
    info, disp = msgs["depth/camera_info"], msgs["disparity"]
    assert (info.width, info.height, info.header.frame_id) == (20, 12, "left_optical")
    np.testing.assert_allclose(info.k, [50, 0, 9.5, 0, 50, 5.5, 0, 0, 1])
    np.testing.assert_allclose(info.p, [50, 0, 9.5, 0, 0, 50, 5.5, 0, 0, 0, 1, 0])
    assert list(info.d) == [0.0] * 5 and info.distortion_model == "plumb_bob"
    assert (disp.f, disp.t, disp.max_disparity) == pytest.approx((50.0, 0.2, float(result.disparity.max())))
    stamp = disp.header.stamp
    assert (stamp.sec, stamp.nanosec) == (1_700_000_000, 123_456_789)
    depth = np.frombuffer(bytes(msgs["depth"].data), "<f4").reshape(12, 20)
    assert np.isnan(depth[~result.keep]).all()
    np.testing.assert_allclose(depth[result.keep], result.depth[result.keep], rtol=1e-6)
