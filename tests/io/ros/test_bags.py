"""monsterpp.io.ros.bags and monsterpp.io.ros.bag_writer: stamp matching, image encodings, camera_info geometry,
bag kinds, pair ranges, spool files and the atomic bag writer."""

from __future__ import annotations

import os
from types import SimpleNamespace

import numpy as np
import pytest

from monsterpp.core.errors import InputError
from monsterpp.io.formats import FormatError
from monsterpp.io.ros.bags import (CameraInfo, bag_kind, calibration_from_camera_info, decode_image, default_info_topic,
                                   match_stamps, select_pairs)


# ------------------------------------------------------------------------------------------ matching
def test_exact_matching_pairs_equal_stamps_only():
    assert match_stamps([10, 20, 30], [30, 10, 25], 0) == [(0, 1), (2, 0)]


def test_tolerance_pairs_mutual_nearest_and_never_reuses_a_frame():
    left = [0, 100, 200, 300]
    right = [4, 96, 104, 250, 1000]
    # 96 and 104 are both 4 from 100: the earlier wins; 250 is 50 from 200 and 300: beyond 10
    assert match_stamps(left, right, 10) == [(0, 0), (1, 1)]
    assert match_stamps(left, right, 60) == [(0, 0), (1, 1), (2, 3)]   # 250: nearest left 200 (tie -> earlier)
    # two left frames of one stamp share no right frame
    assert match_stamps([5, 5], [5], 0) == [(0, 0)]
    # the message order does not matter
    assert match_stamps(left[::-1], right[::-1], 10) == [(3, 4), (2, 3)]
    with pytest.raises(InputError, match="`sync_tolerance` must be >= 0"):
        match_stamps([1], [1], -1)


def test_pair_ranges_count_matched_pairs():
    pairs = list(range(10))
    assert select_pairs(pairs, 2, 8, 3) == [2, 5]
    assert select_pairs(pairs) == pairs
    with pytest.raises(InputError, match=r"`end` \(3\) must be greater than `start` \(5\)"):
        select_pairs(pairs, 5, 3)
    with pytest.raises(InputError, match="`every` must be at least 1, got 0"):
        select_pairs(pairs, every=0)
    with pytest.raises(InputError, match="`start` 10 is past the last of the 10 matched pairs"):
        select_pairs(pairs, 10)


# ------------------------------------------------------------------------------------------ encodings
def _image(encoding, data, h, w, step, big=0):
    return SimpleNamespace(encoding=encoding, height=h, width=w, step=step, is_bigendian=big,
                           data=np.frombuffer(bytes(data), np.uint8))


RGB = np.random.default_rng(0).integers(0, 256, (3, 4, 3), dtype=np.uint8)


@pytest.mark.parametrize("encoding, pixels", [
    ("rgb8", RGB), ("bgr8", RGB[:, :, ::-1]),
    ("rgba8", np.concatenate([RGB, np.full((3, 4, 1), 7, np.uint8)], 2)),
    ("bgra8", np.concatenate([RGB[:, :, ::-1], np.full((3, 4, 1), 7, np.uint8)], 2)),
])
def test_colour_encodings_with_row_padding(encoding, pixels):
    ch = pixels.shape[2]
    rows = np.concatenate([pixels.reshape(3, -1), np.full((3, 5), 99, np.uint8)], 1)   # 5 bytes of padding
    out = decode_image(_image(encoding, rows.tobytes(), 3, 4, 4 * ch + 5), "/t frame 0")
    np.testing.assert_array_equal(out, RGB)
    assert out.flags.writeable and out.dtype == np.uint8


def test_mono_encodings_keep_the_top_byte_of_16_bits():
    g = np.array([[0, 255, 256, 65535]], np.uint16)
    for big, dt in ((0, "<u2"), (1, ">u2")):
        out = decode_image(_image("mono16", g.astype(dt).tobytes(), 1, 4, 8, big), "/t frame 0")
        np.testing.assert_array_equal(out[0, :, 0], [0, 0, 1, 255])
        assert (out[..., 0] == out[..., 2]).all()
    out = decode_image(_image("mono8", bytes([1, 2, 3, 4]), 1, 4, 4), "/t frame 0")
    np.testing.assert_array_equal(out[0], [[1] * 3, [2] * 3, [3] * 3, [4] * 3])


def test_compressed_png_and_jpeg_and_refusals():
    import io

    from PIL import Image

    for fmt in ("png", "jpeg"):
        buf = io.BytesIO()
        Image.fromarray(RGB).save(buf, format=fmt.upper(), quality=100)
        out = decode_image(SimpleNamespace(format=f"rgb8; {fmt} compressed bgr8",
                                           data=np.frombuffer(buf.getvalue(), np.uint8)), "/c frame 2")
        assert out.shape == (3, 4, 3)
        if fmt == "png":
            np.testing.assert_array_equal(out, RGB)
    with pytest.raises(FormatError, match=r"^/c frame 2: cannot decode the CompressedImage \(format 'jpeg'\)"):
        decode_image(SimpleNamespace(format="jpeg", data=np.zeros(10, np.uint8)), "/c frame 2")
    with pytest.raises(FormatError, match="unknown image encoding 'yuv422'; read are rgb8, bgr8"):
        decode_image(_image("yuv422", bytes(24), 3, 4, 8), "/t frame 0")
    with pytest.raises(FormatError, match=r"^/t frame 0: 20 bytes of data for a 4x3 rgb8 image .* truncated"):
        decode_image(_image("rgb8", bytes(20), 3, 4, 12), "/t frame 0")


# ------------------------------------------------------------------------------------------ camera_info
def _info(topic, *, fx=100.0, cx=50.0, cy=40.0, tx=0.0, D=(0.0,) * 5, R=np.eye(3), K=None, w=101, h=81):
    P = np.array([[fx, 0, cx, tx], [0, fx, cy, 0], [0, 0, 1, 0]])
    return CameraInfo(topic, "cam", w, h, "plumb_bob", np.asarray(D, float), P[:, :3] if K is None else K,
                      np.asarray(R, float), P)


def test_rectified_camera_info_gives_focal_baseline_and_doffs():
    c = calibration_from_camera_info(_info("/l/camera_info"), _info("/r/camera_info", cx=53.0, tx=-100.0 * 0.25))
    assert c.has_rectified and not c.has_raw
    assert c.focal == 100.0 and c.baseline == pytest.approx(0.25) and c.doffs == pytest.approx(3.0)
    assert (c.width, c.height) == (101, 81)
    d = np.array([[10.0, 22.0]])
    np.testing.assert_allclose(c.depth(d), 100 * 0.25 / (d + 3.0))      # Z = f B / (d + cx_r - cx_l)


def test_raw_camera_info_gives_the_cameras_for_rectification():
    a = 0.02
    r1 = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    K = np.array([[98.0, 0, 49.0], [0, 99.0, 41.0], [0, 0, 1]])
    c = calibration_from_camera_info(_info("/l", D=(-0.1, 0.01, 0, 0, 0), R=r1, K=K),
                                     _info("/r", tx=-100.0 * 0.3, D=(-0.1, 0, 0, 0, 0), R=r1.T, K=K))
    assert c.has_raw and not c.has_rectified
    np.testing.assert_allclose(c.R, r1 @ r1)
    np.testing.assert_allclose(c.T, -r1 @ np.array([0.3, 0.0, 0.0]))
    np.testing.assert_array_equal(c.K1, K)
    assert c.D1[0] == -0.1
    # any point: rotated into the right rectified frame (R2 X_right, X_right = R X_left + T) it is the left
    # rectified point (R1 X_left) moved by the baseline along x
    X = np.array([0.4, -0.2, 3.0])
    np.testing.assert_allclose(r1.T @ (c.R @ X + c.T), r1 @ X - np.array([0.3, 0.0, 0.0]), atol=1e-12)


def test_camera_info_without_baseline_or_focal_names_the_topic():
    with pytest.raises(FormatError, match=r"^camera_info on /r \(frame_id cam\) has no baseline"):
        calibration_from_camera_info(_info("/l"), _info("/r"))
    with pytest.raises(FormatError, match=r"^camera_info on /l \(frame_id cam\) has no focal length"):
        calibration_from_camera_info(_info("/l", fx=0.0), _info("/r", tx=-1.0))
    with pytest.raises(FormatError, match="negative baseline .* swapped"):
        calibration_from_camera_info(_info("/l"), _info("/r", tx=10.0))


def test_default_info_topic_and_bag_kinds(tmp_path):
    assert default_info_topic("/stereo/left/image_raw") == "/stereo/left/camera_info"
    assert default_info_topic("/stereo/left/image_rect/compressed") == "/stereo/left/camera_info"
    assert default_info_topic("image") == "/camera_info"
    (tmp_path / "a.bag").write_bytes(b"")
    (tmp_path / "b.mcap").write_bytes(b"")
    os.makedirs(tmp_path / "r2")
    (tmp_path / "r2" / "metadata.yaml").write_text("rosbag2_bagfile_information:\n  storage_identifier: mcap\n")
    assert [bag_kind(tmp_path / n) for n in ("a.bag", "b.mcap", "r2")] == ["ros1", "ros2-mcap", "ros2-mcap"]
    (tmp_path / "x.txt").write_bytes(b"")
    with pytest.raises(FormatError, match="not a ROS bag"):
        bag_kind(tmp_path / "x.txt")
    os.makedirs(tmp_path / "empty")
    with pytest.raises(FormatError, match="folder without metadata.yaml"):
        bag_kind(tmp_path / "empty")
    with pytest.raises(FileNotFoundError, match="bag not found"):
        bag_kind(tmp_path / "nope.bag")


# ------------------------------------------------------------------------------------------ writing
def test_spool_round_trip_and_truncation(tmp_path):
    from monsterpp.io.ros.bag_writer import read_spool, write_spool

    msgs = [("/m/disparity", "stereo_msgs/msg/DisparityImage", 17, b"\x00\x01" * 9), ("/m/depth", "x/y", -3, b"")]
    write_spool(tmp_path / "s" / "0.spool", msgs)
    assert read_spool(tmp_path / "s" / "0.spool") == msgs
    blob = (tmp_path / "s" / "0.spool").read_bytes()
    (tmp_path / "s" / "0.spool").write_bytes(blob[:-5])
    with pytest.raises(FormatError, match="cannot read the spooled messages"):
        read_spool(tmp_path / "s" / "0.spool")


@pytest.mark.parametrize("kind, name", [("ros1", "o.bag"), ("ros2-sqlite3", "o2"), ("ros2-mcap", "o3")])
def test_written_bag_appears_whole_or_not_at_all(tmp_path, kind, name):
    pytest.importorskip("rosbags")
    from pathlib import Path

    from rosbags.highlevel import AnyReader

    from monsterpp.io.ros.bag_writer import BagMessages, write_bag

    m = BagMessages(kind)
    depth = np.array([[1.5, np.nan]], np.float32)
    msgs = [("/m/depth", "sensor_msgs/msg/Image", 5_000_000_001 + k,
             m.serialize(m.out.image32(m.out.header(5_000_000_001 + k, "f"), depth), "sensor_msgs/msg/Image"))
            for k in range(3)]

    def broken():
        yield msgs[0]
        raise RuntimeError("killed")

    with pytest.raises(RuntimeError):
        write_bag(tmp_path / name, kind, broken())
    assert os.listdir(tmp_path) == []                                   # nothing half-written left
    assert write_bag(tmp_path / name, kind, msgs) == 3
    assert os.listdir(tmp_path) == [name]
    with AnyReader([Path(tmp_path / name)]) as r:
        got = [(t, r.deserialize(raw, c.msgtype)) for c, t, raw in r.messages()]
    assert [t for t, _ in got] == [5_000_000_001, 5_000_000_002, 5_000_000_003]
    img = got[0][1]
    assert (img.header.stamp.sec, img.header.stamp.nanosec, img.header.frame_id) == (5, 1, "f")
    vals = np.frombuffer(np.asarray(img.data, np.uint8).tobytes(), "<f4")
    assert vals[0] == 1.5 and np.isnan(vals[1]) and img.encoding == "32FC1"
    with pytest.raises(InputError, match="exists; remove it or choose another name"):
        write_bag(tmp_path / name, kind, msgs)


def test_declared_sizes_above_the_pixel_limit_are_refused_before_any_allocation():
    """A camera_info or an Image that claims 100000x100000 (the bytes of 28 GiB of pixels) is one line naming
    it; nothing of that size is allocated."""
    pytest.importorskip("rosbags")
    from monsterpp.testing.bags import camera_info_message, image_message

    _, info = camera_info_message("ros2", 0, "cam", 100_000, 100_000, fx=50.0, cx=0.0, cy=0.0, tx=0.0)
    with pytest.raises(FormatError, match=r"^camera_info on /l \(frame_id cam\): declared size 100000x100000 "
                                          r"exceeds the 67108864-pixel limit$"):
        CameraInfo.from_message(info, "/l")
    _, msg = image_message("ros2", 0, "cam", np.zeros((4, 4, 3), np.uint8))
    msg.width, msg.height, msg.step = 100_000, 100_000, 300_000
    with pytest.raises(FormatError, match=r"^/l frame 0: declared size 100000x100000 exceeds the 67108864-pixel "
                                          r"limit$"):
        decode_image(msg, "/l frame 0")
