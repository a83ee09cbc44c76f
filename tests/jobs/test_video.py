"""Stereo video: reading pairs (two videos, side by side, image sequences), the fixed colour scale,
warm starts from the previous frame, the written video and PFM frames, and the errors for bad input."""

from __future__ import annotations

import os
import re

import numpy as np
import pytest
import torch

from _support.cli import one_error, run_cli
from _support.io import FakeLoader, FakeStereoModel, expected_fake_disparity
from monsterpp.core.errors import InputError
from monsterpp.io.formats import read_pfm, write_image
from monsterpp.io.viz import colorize_disparity

pytest.importorskip("av", reason="video support needs PyAV (pip install av)")
from monsterpp.io.video import VideoWriter, open_stereo_source, read_video_frames  # noqa: E402
from monsterpp.jobs.video import predict_video  # noqa: E402
from monsterpp.stream.sinks import fixed_disparity_range  # noqa: E402

H, W, T = 96, 128, 5


def smooth_frames(n=T, h=H, w=W, step=25.0, seed=0):
    """Smooth images (a video codec keeps them nearly intact) that brighten from frame to frame, so the
    fake model's disparity (mean RGB / 8 + 2) rises over time."""
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    phase = np.random.default_rng(seed).uniform(0, 6.3, 3)
    base = [60 + 40 * np.sin(xx / 20 + phase[c]) + 30 * np.cos(yy / 16 + phase[c]) for c in range(3)]
    return [np.clip(np.stack(base, -1) + step * t, 0, 255).astype(np.uint8) for t in range(n)]


def write_video(path, frames, fps=12.0, codec="h264"):
    with VideoWriter(path, fps, codec=codec) as w:
        for f in frames:
            w.write(f)
    return str(path)


class WarmFake(FakeStereoModel):
    """The fake model, taking (and recording) a warm start."""

    def __init__(self):
        super().__init__(iters=4)
        self.inits = []

    def forward(self, left, right, iters=None, test_mode=True, max_disp=None, init_disp=None):
        self.inits.append(None if init_disp is None else init_disp.clone())
        return super().forward(left, right, iters=iters, test_mode=test_mode, max_disp=max_disp)


@pytest.fixture
def fake_loader(tmp_path):
    return FakeLoader(tmp_path / "fake_weights.pth", WarmFake)


# ---------------------------------------------------------------------------------------- round trip
def test_video_round_trip_keeps_frames_size_and_one_colour_scale(capsys, fake_loader, tmp_path):
    weights, models = fake_loader
    frames = smooth_frames()
    # Lossless inputs keep the disparity smooth, so the output's own H.264 loss stays small and known.
    left = write_video(tmp_path / "cam_left.mkv", frames, codec="ffv1")
    right = write_video(tmp_path / "cam_right.mkv", smooth_frames(seed=1), codec="ffv1")
    rc, out, err = run_cli(capsys, fake_loader.load, "predict", "--weights", weights, "--video", left, right,
                           "--out", tmp_path / "out", "--save-frames")
    assert rc == 0, err
    pfms = [read_pfm(tmp_path / "out" / "cam_left_frames" / f"{t:06d}.pfm") for t in range(T)]
    for t in range(T):
        np.testing.assert_allclose(pfms[t], expected_fake_disparity(frames[t]), atol=1e-5)
    assert [m is None for m in models[0].inits] == [True] * T  # no warm start unless asked

    result = list(read_video_frames(tmp_path / "out" / "cam_left_disp.mp4"))
    assert len(result) == T and all(f.shape == (H, W, 3) for f in result)
    lo, hi = fixed_disparity_range(pfms[0])
    assert f"--disp-range {lo:.2f} {hi:.2f}" in out
    for t in range(T):
        expected = colorize_disparity(pfms[t], min_disp=lo, max_disp=hi).astype(np.float64)
        assert np.abs(result[t].astype(np.float64) - expected).mean() < 6.0, t  # H.264 4:2:0 costs ~3.5 levels
    # The last frame is much brighter (larger disparity): on the first frame's scale it is mostly red,
    # where a per-frame scale would have given it the first frame's colours again.
    per_frame = colorize_disparity(pfms[-1]).astype(np.float64)
    assert np.abs(result[-1].astype(np.float64) - per_frame).mean() > 20.0
    assert np.abs(result[-1].astype(np.float64) - result[0].astype(np.float64)).mean() > 20.0


def test_side_by_side_is_split_into_its_halves(tmp_path):
    lefts, rights = smooth_frames(3), smooth_frames(3, seed=7)
    sbs = write_video(tmp_path / "sbs.mkv", [np.concatenate(p, axis=1) for p in zip(lefts, rights)], codec="ffv1")
    source = open_stereo_source(sbs, side_by_side=True)
    assert (len(source), source.size, source.name) == (3, (H, W), "sbs")
    assert source.fps == pytest.approx(12.0)
    pairs = list(source)
    for (l, r), el, er in zip(pairs, lefts, rights):  # FFV1 is lossless: the halves come back exactly
        np.testing.assert_array_equal(l, el)
        np.testing.assert_array_equal(r, er)


def test_image_sequences_with_warm_start_and_a_given_range(capsys, fake_loader, tmp_path):
    weights, models = fake_loader
    frames = smooth_frames(4, h=40, w=50)  # not multiples of 32: predict pads frames and warm starts
    (tmp_path / "L").mkdir()
    (tmp_path / "R").mkdir()
    for t, f in enumerate(frames):
        write_image(tmp_path / "L" / f"{t:04d}.png", f)
        write_image(tmp_path / "R" / f"{t:04d}.png", f)
    rc, out, err = run_cli(capsys, fake_loader.load, "predict", "--weights", weights, "--video", tmp_path / "L", tmp_path / "R",
                           "--out", tmp_path / "out", "--warm-start", "--disp-range", "0", "100", "--fps", "5")
    assert rc == 0, err
    inits = models[0].inits
    assert inits[0] is None and all(i is not None for i in inits[1:])
    for t in range(1, 4):  # frame t starts from frame t-1's result, padded to 64x64 like the images
        assert inits[t].shape == (1, 1, 64, 64)
        np.testing.assert_allclose(inits[t][0, 0, 12:52, 7:57].numpy(), expected_fake_disparity(frames[t - 1]),
                                   atol=1e-5)
    video = tmp_path / "out" / "L_disp.mp4"
    result = list(read_video_frames(video))
    assert len(result) == 4 and result[0].shape == (40, 50, 3)
    for t in range(4):
        expected = colorize_disparity(expected_fake_disparity(frames[t]), min_disp=0, max_disp=100)
        assert np.abs(result[t].astype(np.float64) - expected).mean() < 6.0  # H.264 4:2:0 costs ~3 levels
    assert "colour range 0.00..100.00 px" in out
    assert not (tmp_path / "out" / "L_frames").exists()


def test_predict_video_api_odd_size_and_atomic_writer(tmp_path):
    frames = smooth_frames(2, h=33, w=45)
    src = open_stereo_source(write_video(tmp_path / "a.mkv", frames, codec="ffv1"),
                             write_video(tmp_path / "b.mkv", frames, codec="ffv1"))
    res = predict_video(FakeStereoModel(), src, tmp_path / "o" / "d.mp4", frames_dir=tmp_path / "o" / "f")
    assert (res.frames, res.fps) == (2, pytest.approx(12.0))
    back = list(read_video_frames(res.path))
    assert back[0].shape == (34, 46, 3)  # H.264 4:2:0 needs even sizes: one replicated row and column
    assert sorted(os.listdir(tmp_path / "o" / "f")) == ["000000.pfm", "000001.pfm"]
    with pytest.raises(RuntimeError):
        with VideoWriter(tmp_path / "broken.mp4", 10) as w:
            w.write(frames[0][:32, :44])
            raise RuntimeError("interrupted")
    assert not [n for n in os.listdir(tmp_path) if "broken" in n]  # neither the file nor its temporary


# ---------------------------------------------------------------------------------------- errors
def test_mismatched_videos_fail_before_loading_the_model(capsys, fake_loader, tmp_path):
    weights, models = fake_loader
    five = write_video(tmp_path / "five.mp4", smooth_frames(5))
    four = write_video(tmp_path / "four.mp4", smooth_frames(4))
    wide = write_video(tmp_path / "wide.mp4", smooth_frames(5, w=80))
    text = tmp_path / "notes.mp4"
    text.write_text("not a video")
    odd = write_video(tmp_path / "odd.mkv", smooth_frames(2, w=129), codec="ffv1")
    (tmp_path / "seq").mkdir()
    write_image(tmp_path / "seq" / "0.png", smooth_frames(1)[0])
    cases = [
        ((five, four), "differ in length: .*five.mp4 has 5 frames, .*four.mp4 has 4"),
        ((five, wide), r"differ in size: .*five.mp4 is 96x128 \(HxW\), .*wide.mp4 is 96x80"),
        ((text, five), "cannot read video .*notes.mp4"),
        ((five,), "pass the right view's video too, or --side-by-side"),
        ((five, tmp_path / "seq"), "must both be videos or both be image sequences"),
        ((five, four, wide), "one side-by-side video or two"),
        ((tmp_path / "missing.mp4", five), "video not found: .*missing.mp4"),
    ]
    for paths, message in cases:
        rc, _, err = run_cli(capsys, fake_loader.load, "predict", "--weights", weights, "--video", *paths, "--out", tmp_path / "o")
        assert rc == 2
        line = one_error(err)
        assert re.search(message, line), (message, line)
    rc, _, err = run_cli(capsys, fake_loader.load, "predict", "--weights", weights, "--video", odd, "--side-by-side")
    assert rc == 2 and "129 pixels wide" in one_error(err) and "must be even" in err
    assert models == []  # every problem was found before a model was loaded
    assert not (tmp_path / "o").exists()


def test_option_combinations_are_checked(capsys, fake_loader, tmp_path):
    weights, _ = fake_loader
    five = write_video(tmp_path / "five.mp4", smooth_frames(2))
    for argv, message in [
        (("--video", five, five, "--left", "a.png", "--right", "b.png"), "either --video or --left/--right"),
        (("--left", "a.png", "--right", "b.png", "--warm-start"), "apply to --video (--warm-start, --save-frames and --fps also to --camera)"),
        (("--video", five, five, "--save-npy"), "apply to image pairs"),
        ((), "needs --left and --right"),
    ]:
        rc, _, err = run_cli(capsys, fake_loader.load, "predict", "--weights", weights, *argv)
        assert rc == 2 and message in one_error(err), err
    rc, _, err = run_cli(capsys, fake_loader.load, "predict", "--weights", weights, "--video", five, five, "--disp-range", "5", "5")
    assert rc == 2 and "MIN < MAX, got 5.0 5.0" in one_error(err)


def test_sequences_of_different_sizes_are_refused(tmp_path):
    for side, w in (("L", 50), ("R", 52)):
        (tmp_path / side).mkdir()
        write_image(tmp_path / side / "0.png", smooth_frames(1, h=40, w=w)[0])
    with pytest.raises(InputError, match=r"0.png is 40x52 \(HxW\) but .*0.png is 40x50"):
        open_stereo_source(str(tmp_path / "L"), str(tmp_path / "R"))


def test_warm_start_reaches_the_model_through_iter_disparities():
    from monsterpp.jobs.video import iter_disparities

    m = WarmFake()
    frames = smooth_frames(3)
    out = list(iter_disparities(m, list(zip(frames, frames)), warm_start=True))
    assert m.inits[0] is None
    torch.testing.assert_close(m.inits[2][0, 0], torch.from_numpy(out[1]))  # 96x128 needs no padding
