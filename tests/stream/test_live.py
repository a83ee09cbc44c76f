"""The live camera source (monsterpp.stream.live) and ``predict --camera``, driven through OpenCV's capture API
on video files replayed at their frame rate (the camera a machine without one can have)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from _support.cli import one_error, run_cli
from _support.io import FakeLoader
from _support.snapshot import SnapshotFake
from monsterpp.core.errors import InputError

pytest.importorskip("cv2")
pytest.importorskip("av", reason="the test videos are written with PyAV")

from monsterpp.stream.live import CameraFrames, parse_devices  # noqa: E402

H, W = 32, 48


def _video(path, frames, fps):
    from monsterpp.io.video import VideoWriter

    with VideoWriter(str(path), fps) as w:
        for f in frames:
            w.write(f)
    return str(path)


def _sbs_frames(n):
    """Left half red-ish with a brightness ramp over the frames, right half green: the order of the channels
    and of the halves shows in the means."""
    out = []
    for k in range(n):
        f = np.zeros((H, 2 * W, 3), np.uint8)
        f[:, :W, 0] = 200
        f[:, :W, 2] = 10 * k
        f[:, W:, 1] = 200
        out.append(f)
    return out


@pytest.fixture
def sbs(tmp_path):
    return _video(tmp_path / "sbs.mp4", _sbs_frames(8), 25.0)


def test_a_side_by_side_file_gives_rgb_halves_in_capture_order(sbs):
    with CameraFrames([sbs], frames=4) as cam:
        frames = list(cam)
    assert [f.index for f in frames] == [0, 1, 2, 3] and cam.delivered == 4
    for f in frames:
        assert f.left.shape == f.right.shape == (H, W, 3) and f.left.dtype == np.uint8
        assert f.left[..., 0].mean() > 150 > f.left[..., 1].mean()      # red on the left, in RGB order
        assert f.right[..., 1].mean() > 150 > f.right[..., 0].mean()    # green on the right
        assert f.name == str(f.stamp) and f.frame_id == "sbs"
    stamps = [f.stamp for f in frames]
    assert stamps == sorted(stamps) and len(set(stamps)) == 4
    assert abs(stamps[0] - time.time_ns()) < 60e9  # capture times: nanoseconds since the epoch


def test_the_latest_frame_wins_and_drops_are_counted(sbs):
    """A consumer slower than the camera gets the newest frame each time, never a backlog."""
    period = 1 / 25.0
    with CameraFrames([sbs], frames=3) as cam:
        got = []
        for f in cam:
            got.append(f.stamp)
            time.sleep(5 * period)
    gaps = np.diff(got) / 1e9
    assert cam.dropped >= 4 and np.all(gaps > 3 * period), (cam.dropped, gaps)


def test_two_devices_are_paired_by_capture_time(tmp_path):
    left = _video(tmp_path / "l.mp4", [f[:, :W].copy() for f in _sbs_frames(6)], 25.0)
    right = _video(tmp_path / "r.mp4", [f[:, W:].copy() for f in _sbs_frames(6)], 25.0)
    with CameraFrames([left, right], frames=3, tolerance=0.02) as cam:
        frames = list(cam)
    assert len(frames) == 3 and cam.unpaired == 0
    assert frames[0].left[..., 0].mean() > 150 and frames[0].right[..., 1].mean() > 150


def test_a_time_limit_ends_the_stream(sbs):
    t0 = time.perf_counter()
    with CameraFrames([sbs], seconds=0.3) as cam:
        n = sum(1 for _ in cam)
    assert 1 <= n <= 12 and time.perf_counter() - t0 < 3.0


def test_stop_ends_the_stream_after_the_frame_in_progress(sbs):
    cam = CameraFrames([sbs])
    seen = 0
    for _ in cam:
        seen += 1
        if seen == 2:
            cam.stop()
    assert seen == 2


def test_bad_devices_are_one_line(tmp_path, sbs):
    with pytest.raises(InputError, match="does not open through OpenCV's capture API"):
        CameraFrames([str(tmp_path / "missing.mp4")])
    with pytest.raises(InputError, match="one side-by-side device or two"):
        CameraFrames([sbs, sbs, sbs])
    odd = _video(tmp_path / "odd.mp4", [np.zeros((H, 2 * W + 2, 3), np.uint8)] * 2, 25.0)
    # H.264 keeps even sizes: crop one column in the capture instead
    import cv2

    class Odd:
        def __init__(self, d):
            self.cap = cv2.VideoCapture(d)

        def __getattr__(self, name):
            return getattr(self.cap, name)

        def read(self):
            ok, img = self.cap.read()
            return ok, (img[:, :-1] if ok else img)

    with pytest.raises(InputError, match="must be even"):
        list(CameraFrames([odd], capture=Odd))

    class Huge(Odd):
        def get(self, prop):
            return 100_000.0 if prop in (cv2.CAP_PROP_FRAME_WIDTH, cv2.CAP_PROP_FRAME_HEIGHT) else self.cap.get(prop)

    with pytest.raises(InputError, match=r"declared size 100000x100000 exceeds the 67108864-pixel limit$"):
        CameraFrames([odd], capture=Huge)  # said before a frame is grabbed
    assert parse_devices("0,1") == [0, 1] and parse_devices(sbs) == [sbs] and parse_devices("2") == [2]
    with pytest.raises(InputError, match="one device"):
        parse_devices("0,1,2")


def test_predict_camera_writes_the_video_and_every_frames_files(capsys, tmp_path, sbs):
    fake = FakeLoader(tmp_path / "w.pth", SnapshotFake)
    out = tmp_path / "out"
    rc, printed, err = run_cli(capsys, fake.load, "predict", "--weights", fake[0], "--camera", sbs, "--frames", "3",
                               "--save-frames", "--confidence", "--focal", "50", "--baseline", "0.2", "--warm-start",
                               "--out", out)
    assert rc == 0, err
    assert f"wrote 3 frames to {out / 'sbs_disp.mp4'} and every frame's files to {out / 'sbs_frames'}" in printed
    assert "dropped" in printed
    from monsterpp.io.video import read_video_frames

    assert len(list(read_video_frames(out / "sbs_disp.mp4"))) == 3
    names = sorted(p.name for p in (out / "sbs_frames").iterdir())
    stems = sorted({n.split(".")[0].split("_")[0] for n in names})
    assert len(stems) == 3 and all(s.isdigit() for s in stems)
    assert {n[len(stems[0]):] for n in names if n.startswith(stems[0])} == {
        ".pfm", ".png", "_color.png", "_conf.pfm", "_conf.png", "_depth.pfm", "_depth.png", ".ply"}
    # the second frame started from the first one's disparity (the fake adds a quarter of it)
    from monsterpp.io.formats import read_pfm

    d0, d1 = (read_pfm(out / "sbs_frames" / f"{s}.pfm") for s in stems[:2])
    assert float(np.mean(d1)) > float(np.mean(d0)) + 0.2 * float(np.mean(d0)) - 1.0


def test_camera_option_errors_are_one_line(capsys, tmp_path, sbs):
    fake = FakeLoader(tmp_path / "w.pth", SnapshotFake)
    rc, _, err = run_cli(capsys, fake.load, "predict", "--weights", fake[0], "--camera", sbs, "--left", sbs)
    assert rc == 2 and "give one input" in one_error(err)
    rc, _, err = run_cli(capsys, fake.load, "predict", "--weights", fake[0], "--left", "a", "--right", "b",
                         "--frames", "3")
    assert rc == 2 and "--frames, --seconds and --preview apply to --camera" in one_error(err)
    rc, _, err = run_cli(capsys, fake.load, "predict", "--weights", fake[0], "--camera", sbs, "--left-topic", "/l")
    assert rc == 2 and "--left-topic: bag options" in one_error(err)
