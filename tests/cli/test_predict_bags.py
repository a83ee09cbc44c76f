"""``monsterpp predict --bag``: ROS 1 / ROS 2 (sqlite3, MCAP) bags in, bags or files out (fake model)."""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np
import pytest

from _support.cli import one_error, run_cli
from _support.io import FakeLoader, FakeStereoModel, expected_fake_disparity
from monsterpp.io.formats import read_pfm

pytest.importorskip("rosbags", reason="ROS bags need rosbags (pip install 'monsterpp[ros]')")
from monsterpp.testing.bags import (camera_info_message, image_message, stereo_frames,  # noqa: E402
                                    stereo_sequence_bag, write_test_bag)

FX, B, CX, CY, DOFFS = 50.0, 0.2, 23.5, 15.5, 1.5
L, R = "/cam/left/image_raw", "/cam/right/image_raw"


class ConfidenceFake(FakeStereoModel):
    """The fake model with the confidence contract (red channel / 255) and a recorded warm start."""

    supports_confidence = True

    def __init__(self):
        super().__init__(iters=4)
        self.inits = []

    def forward(self, left, right, iters=None, test_mode=True, max_disp=None, return_confidence=False, init_disp=None):
        self.inits.append(None if init_disp is None else float(init_disp.mean()))
        disp = super().forward(left, right, iters=iters, test_mode=test_mode, max_disp=max_disp)
        return (disp, left[:, :1] / 255.0) if return_confidence else disp


@pytest.fixture
def fake(tmp_path, monkeypatch):
    monkeypatch.delenv("MONSTERPP_WEIGHTS", raising=False)
    return FakeLoader(tmp_path / "w.pth", ConfidenceFake)


def read_bag(path):
    from rosbags.highlevel import AnyReader

    out = {}
    with AnyReader([Path(path)]) as r:
        for c, t, raw in r.messages():
            out.setdefault(c.topic, []).append((t, c.msgtype, r.deserialize(raw, c.msgtype)))
    return out


def stamp(msg):
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def f32(image_msg):
    assert image_msg.encoding == "32FC1" and image_msg.step == 4 * image_msg.width
    return np.frombuffer(np.asarray(image_msg.data, np.uint8).tobytes(), "<f4").reshape(image_msg.height,
                                                                                        image_msg.width)


def decoded(img, encoding):
    """What a view looks like after the round trip through ``encoding`` (JPEG is lossy)."""
    from PIL import Image

    if encoding != "jpeg":
        return img
    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="JPEG", quality=95)
    return np.asarray(Image.open(io.BytesIO(buf.getvalue())).convert("RGB"))


# ------------------------------------------------------------------------------------------ bags out
@pytest.mark.parametrize("kind, name, encoding, compression", [
    ("ros1", "in.bag", "bgr8", "lz4"),
    ("ros2-sqlite3", "in_db", "png", "file"),
    ("ros2-mcap", "in_mcap", "jpeg", "storage"),
])
def test_bag_in_bag_out_disparity_depth_points(capsys, fake, tmp_path, kind, name, encoding, compression):
    suffix = "/compressed" if encoding in ("jpeg", "png") else ""
    bag, truth = stereo_sequence_bag(str(tmp_path / name), kind, n=3, encoding=encoding, compression=compression,
                                     fx=FX, baseline=B, cx=CX, cy=CY, doffs=DOFFS)
    out = str(tmp_path / ("out.bag" if kind == "ros1" else "out"))
    rc, text, err = run_cli(capsys, fake.load, "predict", "--weights", fake[0], "--bag", bag, "--left-topic",
                            L + suffix, "--right-topic", R + suffix, "--out-bag", out, "--confidence",
                            "--out-points", "--max-depth", "0.5")
    assert rc == 0, err
    assert "3 matched pairs (equal stamps)" in text and "unmatched: 0 left, 0 right; running 3" in text
    assert f"to {out}" in text
    msgs = read_bag(out)
    assert sorted(msgs) == ["/monsterpp/confidence", "/monsterpp/depth", "/monsterpp/disparity", "/monsterpp/points2"]
    assert os.path.isdir(out) == (kind != "ros1") and not os.path.exists(out + ".parts")
    if kind != "ros1":  # the input's storage
        assert any(f.endswith(".mcap" if kind == "ros2-mcap" else ".db3") for f in os.listdir(out))
    for k, (st, left, _) in enumerate(truth):
        left = decoded(left, encoding)
        want = expected_fake_disparity(left)
        t, msgtype, d = msgs["/monsterpp/disparity"][k]
        assert msgtype == "stereo_msgs/msg/DisparityImage" and t == st and stamp(d) == st
        assert d.header.frame_id == "cam_left_optical"
        assert d.f == FX and (d.T if kind == "ros1" else d.t) == pytest.approx(B)
        assert d.min_disparity == 0.0 and d.max_disparity == 192.0
        np.testing.assert_allclose(f32(d.image), want, atol=1e-5)
        _, _, depth_msg = msgs["/monsterpp/depth"][k]
        assert stamp(depth_msg) == st and depth_msg.header.frame_id == "cam_left_optical"
        depth = f32(depth_msg)
        hand = FX * B / (want.astype(np.float64) + DOFFS)          # Z = f B / (d + doffs), doffs = cx_r - cx_l
        far = hand > 0.5
        assert far.any() and (~far).any()
        assert np.isnan(depth[far]).all()                          # REP 118: NaN where there is no depth
        np.testing.assert_allclose(depth[~far], hand[~far], rtol=1e-5)
        conf = f32(msgs["/monsterpp/confidence"][k][2])
        np.testing.assert_allclose(conf, left[:, :, 0] / 255.0, atol=1e-6)
        pc = msgs["/monsterpp/points2"][k][2]
        assert [f.name for f in pc.fields] == ["x", "y", "z", "rgb"] and pc.point_step == 16 and pc.height == 1
        rec = np.frombuffer(np.asarray(pc.data, np.uint8).tobytes(),
                            [("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("rgb", "<u4")])
        v, u = np.nonzero(~far)
        assert pc.width == len(v) == len(rec)
        z = hand[v, u]
        np.testing.assert_allclose(rec["z"], z, rtol=1e-5)
        np.testing.assert_allclose(rec["x"], (u - CX) * z / FX, rtol=1e-4, atol=1e-6)
        np.testing.assert_allclose(rec["y"], (v - CY) * z / FX, rtol=1e-4, atol=1e-6)
        rgb = left[v, u].astype(np.uint32)
        np.testing.assert_array_equal(rec["rgb"], (rgb[:, 0] << 16) | (rgb[:, 1] << 8) | rgb[:, 2])


def test_files_named_by_stamp_with_depth_from_camera_info_and_one_colour_scale(capsys, fake, tmp_path):
    from monsterpp.io.viz import colorize_disparity
    from monsterpp.stream.sinks import fixed_disparity_range
    from PIL import Image

    bag, truth = stereo_sequence_bag(str(tmp_path / "in.bag"), "ros1", n=4, fx=FX, baseline=B, cx=CX, cy=CY,
                                     doffs=DOFFS)
    out = tmp_path / "o"
    rc, text, err = run_cli(capsys, fake.load, "predict", "--weights", fake[0], "--bag", bag, "--left-topic", L,
                            "--right-topic", R, "--out", out, "--start", "1", "--every", "2", "--warm-start")
    assert rc == 0, err
    names = sorted(p for p in os.listdir(out) if p.endswith(".pfm") and "_" not in p)
    assert names == [f"{truth[1][0]}.pfm", f"{truth[3][0]}.pfm"]           # pairs 1 and 3 (--start 1 --every 2)
    first = expected_fake_disparity(truth[1][1])
    lo, hi = fixed_disparity_range(first)
    assert f"--disp-range {lo:.2f} {hi:.2f}" in text
    for k in (1, 3):
        st, left, _ = truth[k]
        want = expected_fake_disparity(left)
        np.testing.assert_allclose(read_pfm(out / f"{st}.pfm"), want, atol=1e-5)
        np.testing.assert_allclose(read_pfm(out / f"{st}_depth.pfm"), FX * B / (want + DOFFS), rtol=1e-5)
        assert (out / f"{st}.ply").is_file()
        color = np.asarray(Image.open(out / f"{st}_color.png").convert("RGB"))
        np.testing.assert_array_equal(color, colorize_disparity(want, min_disp=lo, max_disp=hi))  # one scale
    # pairs 1 and 3 are not neighbours: no warm start between them
    assert fake[1][0].inits == [None, None]


def test_warm_start_carries_from_pair_to_pair(capsys, fake, tmp_path):
    bag, truth = stereo_sequence_bag(str(tmp_path / "in.bag"), "ros1", n=3)
    rc, _, err = run_cli(capsys, fake.load, "predict", "--weights", fake[0], "--bag", bag, "--left-topic", L,
                         "--right-topic", R, "--out", tmp_path / "o", "--warm-start", "--no-color")
    assert rc == 0, err
    inits = fake[1][0].inits
    assert inits[0] is None
    for k in (1, 2):  # the previous pair's disparity (padded by replication: the mean is close to it)
        assert inits[k] == pytest.approx(float(expected_fake_disparity(truth[k - 1][1]).mean()), abs=0.5)


def test_sync_tolerance_pairs_nearest_frames_and_counts_the_rest(capsys, fake, tmp_path):
    frames = stereo_frames(3, 32, 48)
    t0 = 1_700_000_000_000_000_000
    records = []
    for k, (left, right) in enumerate(frames):
        for topic, img, t in ((L, left, t0 + k * 10**8), (R, right, t0 + k * 10**8 + 3_000_000)):
            mt, msg = image_message("ros2-sqlite3", t, "cam", img)
            records.append((topic, mt, t, msg))
    extra = image_message("ros2-sqlite3", t0 + 5 * 10**7, "cam", frames[0][1])   # a right frame between two left
    records.append((R, extra[0], t0 + 5 * 10**7, extra[1]))
    bag = write_test_bag(str(tmp_path / "b"), "ros2-sqlite3", records)
    argv = ["predict", "--weights", fake[0], "--bag", bag, "--left-topic", L, "--right-topic", R,
            "--out", tmp_path / "o"]
    rc, _, err = run_cli(capsys, fake.load, *argv)
    assert rc == 2 and one_error(err) == (
        f"monsterpp: error: no pairs to run in {bag}: 0 matched; no stamps match: give --sync-tolerance SECONDS")
    rc, text, err = run_cli(capsys, fake.load, *argv, "--sync-tolerance", "0.005")
    assert rc == 0, err
    assert "3 matched pairs within 0.005 s of 3 /cam/left/image_raw and 4 /cam/right/image_raw frames; " \
           "unmatched: 0 left, 1 right" in text
    # named by the left stamps; the extra right frame (47 ms from the nearest left) was not used
    assert sorted(p for p in os.listdir(tmp_path / "o") if p.endswith(".pfm")) == \
        [f"{t0 + k * 10**8}.pfm" for k in range(3)]


def test_explicit_focal_wins_over_camera_info_with_a_warning(capsys, fake, tmp_path):
    bag, truth = stereo_sequence_bag(str(tmp_path / "in.bag"), "ros1", n=1, fx=FX, baseline=B, doffs=DOFFS)
    out = tmp_path / "o"
    rc, _, err = run_cli(capsys, fake.load, "predict", "--weights", fake[0], "--bag", bag, "--left-topic", L,
                         "--right-topic", R, "--out", out, "--focal", "100", "--baseline", "0.5")
    assert rc == 0, err
    assert "monsterpp: warning: the calibration given (focal/baseline) replaces the bag's camera_info" in err
    st, left, _ = truth[0]
    want = expected_fake_disparity(left)
    np.testing.assert_allclose(read_pfm(out / f"{st}_depth.pfm"), 100 * 0.5 / want, rtol=1e-5)


def test_camera_info_of_raw_cameras_goes_through_rectification(capsys, fake, tmp_path):
    from monsterpp.io.ros.bags import StereoBag

    frames = stereo_frames(1, 48, 64)
    records = []
    t = 1_700_000_000_000_000_000
    ang = 0.01
    Rl = np.array([[np.cos(ang), 0, np.sin(ang)], [0, 1, 0], [-np.sin(ang), 0, np.cos(ang)]])
    for topic, img, side in ((L, frames[0][0], "left"), (R, frames[0][1], "right")):
        mt, msg = image_message("ros1", t, "cam", img)
        records.append((topic, mt, t, msg))
        mt, msg = camera_info_message("ros1", t, "cam", 64, 48, fx=60.0, cx=31.5, cy=23.5,
                                      tx=-60.0 * 0.3 if side == "right" else 0.0, D=(-0.05, 0.01, 0, 0, 0),
                                      R=Rl if side == "left" else Rl.T)
        records.append((f"/cam/{side}/camera_info", mt, t, msg))
    bag = write_test_bag(str(tmp_path / "raw.bag"), "ros1", records)
    calib = StereoBag.open(bag, L, R).calibration
    assert calib.has_raw and not calib.has_rectified
    np.testing.assert_allclose(calib.R, Rl @ Rl, atol=1e-12)              # R = R2^T R1
    np.testing.assert_allclose(calib.T, -Rl @ np.array([0.3, 0, 0]), atol=1e-12)  # T = -R2^T (B, 0, 0)
    out = tmp_path / "o"
    rc, _, err = run_cli(capsys, fake.load, "predict", "--weights", fake[0], "--bag", bag, "--left-topic", L,
                         "--right-topic", R, "--out", out, "--no-preflight")
    assert rc == 0, err
    for suffix in ("_rect_left.png", "_rect_right.png", "_depth.pfm", ".ply", ".pfm"):
        assert (out / f"{t}{suffix}").is_file(), suffix


def test_skip_existing_keeps_complete_pairs_and_does_the_rest(capsys, fake, tmp_path):
    bag, truth = stereo_sequence_bag(str(tmp_path / "in.bag"), "ros1", n=4)
    out = tmp_path / "o"
    argv = ["predict", "--weights", fake[0], "--bag", bag, "--left-topic", L, "--right-topic", R, "--out", out]
    assert run_cli(capsys, fake.load, *argv, "--end", "2")[0] == 0
    before = {p: os.stat(out / p).st_mtime_ns for p in os.listdir(out)}
    (out / f"{truth[1][0]}.pfm").unlink()                                   # pair 1 incomplete: redone
    rc, text, err = run_cli(capsys, fake.load, *argv, "--skip-existing")
    assert rc == 0, err
    assert "monsterpp: done 3, skipped 1 (complete already), failed 0 of 4 pairs" in text
    for p, t in before.items():
        if p.startswith(str(truth[0][0])):
            assert os.stat(out / p).st_mtime_ns == t, p                     # pair 0 untouched
    assert sorted(p for p in os.listdir(out) if p.endswith(".pfm") and "_" not in p) == \
        [f"{st}.pfm" for st, _, _ in truth]
    # a complete --out-bag is kept as it is
    ob = tmp_path / "o.bag"
    assert run_cli(capsys, fake.load, *argv, "--out-bag", ob)[0] == 0
    size = ob.stat().st_size
    rc, text, _ = run_cli(capsys, fake.load, *argv, "--out-bag", ob, "--skip-existing")
    assert rc == 0 and "is complete; nothing to do" in text and ob.stat().st_size == size


# ------------------------------------------------------------------------------------------ bad input
def test_missing_topic_lists_the_bag_topics(capsys, fake, tmp_path):
    bag, _ = stereo_sequence_bag(str(tmp_path / "in.bag"), "ros1", n=1)
    rc, _, err = run_cli(capsys, fake.load, "predict", "--weights", fake[0], "--bag", bag, "--left-topic", L,
                         "--right-topic", "/cam/rigth/image_raw", "--out", tmp_path / "o")
    assert rc == 2 and one_error(err) == (
        f"monsterpp: error: {bag} has no topic /cam/rigth/image_raw (--right-topic); its topics: /cam/left/camera_info "
        "(CameraInfo), /cam/left/image_raw (Image), /cam/right/camera_info (CameraInfo), /cam/right/image_raw (Image)")
    assert not os.path.exists(tmp_path / "o")


def _bag_with(tmp_path, kind, name, left_frames, right_frames, info=True, right_tx=-10.0):
    records = []
    t0 = 1_700_000_000_000_000_000
    for k, ((limg, lenc), (rimg, renc)) in enumerate(zip(left_frames, right_frames)):
        t = t0 + k * 10**8
        for topic, img, enc in ((L, limg, lenc), (R, rimg, renc)):
            mt, msg = image_message(kind, t, "cam_" + topic.split("/")[2], img, enc)
            records.append((topic, mt, t, msg))
        if info:
            for side, tx in (("left", 0.0), ("right", right_tx)):
                mt, msg = camera_info_message(kind, t, f"cam_{side}", limg.shape[1], limg.shape[0], fx=50.0, cx=23.5,
                                              cy=15.5, tx=tx)
                records.append((f"/cam/{side}/camera_info", mt, t, msg))
    return write_test_bag(str(tmp_path / name), kind, records)


def test_unknown_encoding_names_topic_and_frame_and_keeps_what_was_written(capsys, fake, tmp_path):
    frames = stereo_frames(3, 32, 48)
    bag = _bag_with(tmp_path, "ros1", "enc.bag", [(l, "rgb8") for l, _ in frames],
                    [(frames[0][1], "rgb8"), (frames[1][1], "yuv422"), (frames[2][1], "rgb8")])
    out = tmp_path / "o"
    argv = ["predict", "--weights", fake[0], "--bag", bag, "--left-topic", L, "--right-topic", R, "--out", out]
    rc, _, err = run_cli(capsys, fake.load, *argv)
    assert rc == 2 and one_error(err) == (
        "monsterpp: error: /cam/right/image_raw frame 1 (stamp 1700000000.100000000, frame_id cam_right): unknown "
        "image encoding 'yuv422'; read are rgb8, bgr8, rgba8, bgra8, mono8, mono16 and CompressedImage (jpeg, png)")
    assert sorted(p for p in os.listdir(out) if p.endswith(".pfm") and "_" not in p) == ["1700000000000000000.pfm"]
    # --skip-existing: the bad pair is listed, the others are done, and the exit status says so
    rc, text, err = run_cli(capsys, fake.load, *argv, "--skip-existing")
    assert rc == 2
    assert "monsterpp: done 1, skipped 1 (complete already), failed 1 of 3 pairs" in text
    assert "monsterpp: failed: 1700000000100000000: /cam/right/image_raw frame 1" in text
    assert one_error(err).startswith("monsterpp: error: 1 of 3 pairs failed (listed above; rerun with "
                                     "--skip-existing to retry them); the first: /cam/right/image_raw frame 1")
    assert (out / "1700000000200000000.pfm").is_file()


def test_image_size_change_within_a_stream(capsys, fake, tmp_path):
    frames = stereo_frames(2, 32, 48)
    small = stereo_frames(1, 30, 48)[0]
    bag = _bag_with(tmp_path, "ros2-mcap", "size", [(frames[0][0], "rgb8"), (small[0], "rgb8")],
                    [(frames[0][1], "rgb8"), (small[1], "rgb8")], info=False)
    rc, _, err = run_cli(capsys, fake.load, "predict", "--weights", fake[0], "--bag", bag, "--left-topic", L,
                         "--right-topic", R, "--out", tmp_path / "o")
    assert rc == 2 and one_error(err) == (
        "monsterpp: error: /cam/left/image_raw frame 1 (stamp 1700000000.100000000, frame_id cam_left) is 48x30, "
        "the stream's first frame 48x32 (the image size changes within the stream)")
    assert not os.path.exists(tmp_path / "o")  # found before any inference


def test_camera_info_without_baseline(capsys, fake, tmp_path):
    frames = stereo_frames(1, 32, 48)
    bag = _bag_with(tmp_path, "ros1", "nob.bag", [(frames[0][0], "rgb8")], [(frames[0][1], "rgb8")], right_tx=0.0)
    argv = ["predict", "--weights", fake[0], "--bag", bag, "--left-topic", L, "--right-topic", R]
    rc, _, err = run_cli(capsys, fake.load, *argv, "--out-bag", tmp_path / "o.bag")
    assert rc == 2 and one_error(err) == (
        "monsterpp: error: camera_info on /cam/right/camera_info (frame_id cam_right) has no baseline: the right "
        "camera's P has Tx = 0 (Tx = -fx B); give a calibration of the stereo pair (--calib or --focal and "
        "--baseline)")
    assert not os.path.exists(tmp_path / "o.bag") and not os.path.exists(tmp_path / "o.bag.parts")
    # disparity alone needs no baseline
    rc, _, err = run_cli(capsys, fake.load, *argv, "--out", tmp_path / "o")
    assert rc == 0, err


@pytest.mark.parametrize("damage", ["truncated", "garbage"])
def test_corrupt_or_truncated_bag(capsys, fake, tmp_path, damage):
    bag, _ = stereo_sequence_bag(str(tmp_path / "in.bag"), "ros1", n=3)
    data = Path(bag).read_bytes()
    Path(bag).write_bytes(data[: len(data) * 2 // 3] if damage == "truncated" else b"#ROSBAG V2.0\n" + b"\x07" * 500)
    rc, _, err = run_cli(capsys, fake.load, "predict", "--weights", fake[0], "--bag", bag, "--left-topic", L,
                         "--right-topic", R, "--out", tmp_path / "o")
    assert rc == 2
    line = one_error(err)
    assert line.startswith(f"monsterpp: error: cannot read bag {bag}") and "corrupt or truncated" in line


def test_out_bag_that_exists_is_not_touched(capsys, fake, tmp_path):
    bag, _ = stereo_sequence_bag(str(tmp_path / "in.bag"), "ros1", n=1)
    ob = tmp_path / "o.bag"
    ob.write_bytes(b"precious")
    argv = ["predict", "--weights", fake[0], "--bag", bag, "--left-topic", L, "--right-topic", R, "--out-bag"]
    rc, _, err = run_cli(capsys, fake.load, *argv, ob)
    assert rc == 2 and one_error(err) == f"monsterpp: error: --out-bag {ob} exists; remove it or choose another name"
    assert ob.read_bytes() == b"precious"
    rc, _, err = run_cli(capsys, fake.load, *argv, tmp_path / "ros2_folder")
    assert rc == 2 and "the input is a ROS 1 bag, so the output is one too; name it NAME.bag" in one_error(err)


def test_bag_options_need_a_bag(capsys, fake, tmp_path):
    rc, _, err = run_cli(capsys, fake.load, "predict", "--left", "a.png", "--right", "b.png", "--left-topic", L)
    assert rc == 2 and one_error(err) == "monsterpp: error: --left-topic applies to --bag only"
