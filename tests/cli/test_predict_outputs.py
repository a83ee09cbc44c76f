"""``monsterpp predict`` with --confidence, --calib / --focal, --rectify and --preflight (fake model)."""

import os

import numpy as np
import pytest
from PIL import Image

from _support.camera import render_raw_rig, write_opencv_yaml
from _support.cli import one_error
from _support.cli import run_cli as run
from _support.io import FakeLoader, FakeStereoModel, expected_fake_disparity, random_rgb
from monsterpp import cli
from monsterpp.data.scenes import render_stereo_pair
from monsterpp.io.formats import read_pfm, write_image

MIDDLEBURY = ("cam0=[100 0 34.5; 0 100 19.5; 0 0 1]\ncam1=[100 0 36.5; 0 100 19.5; 0 0 1]\n"
              "doffs=2\nbaseline=300\nwidth=70\nheight=40\nndisp=64\n")   # f 100 px, B 0.3 m, doffs 2 px


class ConfidenceFake(FakeStereoModel):
    """:class:`FakeStereoModel` plus the confidence contract: confidence = red channel / 255."""

    supports_confidence = True

    def forward(self, left, right, iters=None, test_mode=True, max_disp=None, return_confidence=False):
        disp = super().forward(left, right, iters=iters, test_mode=test_mode, max_disp=max_disp)
        return (disp, left[:, :1] / 255.0) if return_confidence else disp


@pytest.fixture
def fake(tmp_path):
    return FakeLoader(tmp_path / "w.pth", lambda: ConfidenceFake(iters=4))


def read_ply(path):
    data = open(path, "rb").read()
    head, body = data.split(b"end_header\n", 1)
    lines = head.decode().splitlines()
    assert lines[1] == "format binary_little_endian 1.0"
    n = int(lines[2].split()[-1])
    dt = np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("red", "u1"), ("green", "u1"), ("blue", "u1")])
    assert len(body) == n * dt.itemsize
    return np.frombuffer(body, dt)


@pytest.fixture
def pair(tmp_path):
    left, right = random_rgb(40, 70, 0), random_rgb(40, 70, 1)
    lp, rp = tmp_path / "in" / "l.png", tmp_path / "in" / "r.png"
    os.makedirs(lp.parent)
    write_image(lp, left)
    write_image(rp, right)
    return str(lp), str(rp), left


def test_confidence_files_and_unchanged_disparity(capsys, fake, pair, tmp_path):
    lp, rp, left = pair
    out = tmp_path / "out"
    rc, _, err = run(capsys, fake.load, "predict", "--weights", fake[0], "--left", lp, "--right", rp, "--out", out, "--confidence")
    assert rc == 0, err
    np.testing.assert_array_equal(read_pfm(out / "l.pfm"), expected_fake_disparity(left))
    conf = left[..., 0].astype(np.float64) / 255.0
    np.testing.assert_allclose(read_pfm(out / "l_conf.pfm"), conf, atol=1e-6)
    png = np.asarray(Image.open(out / "l_conf.png"))
    assert png.dtype == np.uint16 and png.shape == (40, 70)
    np.testing.assert_array_equal(png, np.rint(conf.astype(np.float32).astype(np.float64) * 65535).astype(np.uint16))
    assert sorted(os.listdir(out)) == ["l.pfm", "l.png", "l_color.png", "l_conf.pfm", "l_conf.png"]


def test_calib_writes_metric_depth_and_a_coloured_ply(capsys, fake, pair, tmp_path):
    lp, rp, left = pair
    calib = tmp_path / "calib.txt"
    calib.write_text(MIDDLEBURY)
    out = tmp_path / "out"
    rc, _, err = run(capsys, fake.load, "predict", "--weights", fake[0], "--left", lp, "--right", rp, "--out", out,
                     "--calib", calib, "--max-depth", "1.6")
    assert rc == 0, err
    d = expected_fake_disparity(left).astype(np.float64)
    z = 100 * 0.3 / (d + 2)                                      # metres
    kept = z <= 1.6
    assert 0.1 < kept.mean() < 0.9                               # the cut does something
    np.testing.assert_allclose(read_pfm(out / "l_depth.pfm"), np.where(kept, z, 0), rtol=1e-5)
    mm = np.asarray(Image.open(out / "l_depth.png"))
    assert mm.dtype == np.uint16
    np.testing.assert_array_equal(mm, np.where(kept, np.rint(z * 1000), 0).astype(np.uint16))
    ply = read_ply(out / "l.ply")
    v, u = np.nonzero(kept)
    assert len(ply) == kept.sum()
    np.testing.assert_allclose(ply["z"], z[v, u], rtol=1e-5)
    np.testing.assert_allclose(ply["x"], (u - 34.5) * z[v, u] / 100, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(ply["y"], (v - 19.5) * z[v, u] / 100, rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(np.stack([ply["red"], ply["green"], ply["blue"]], 1), left[v, u])


def test_focal_baseline_and_min_confidence(capsys, fake, pair, tmp_path):
    lp, rp, left = pair
    out = tmp_path / "out"
    rc, _, err = run(capsys, fake.load, "predict", "--weights", fake[0], "--left", lp, "--right", rp, "--out", out,
                     "--focal", "50", "--baseline", "0.1", "--min-confidence", "0.5", "--no-ply")
    assert rc == 0, err
    z = 50 * 0.1 / expected_fake_disparity(left).astype(np.float64)
    keep = left[..., 0] / 255.0 >= 0.5
    np.testing.assert_allclose(read_pfm(out / "l_depth.pfm"), np.where(keep, z, 0), rtol=1e-5)
    assert not os.path.exists(out / "l.ply") and not os.path.exists(out / "l_conf.png")


@pytest.mark.parametrize("extra, message", [
    (["--focal", "100"], "--focal and --baseline go together"),
    (["--max-depth", "5"], "--max-depth applies to depth and point clouds: it needs --calib FILE"),
    (["--calib", "CALIB", "--focal", "1", "--baseline", "1"], "--calib and --focal/--baseline both give the geometry"),
    (["--calib", "RAW"], "holds raw camera parameters .* pass it as --rectify"),
    (["--rectify", "CALIB"], "has no raw cameras"),
    (["--calib", "BAD"], "not a calibration file this package knows"),
    (["--preflight", "--no-preflight"], "contradict each other"),
    (["--rectify-alpha", "0.5"], "--rectify-alpha applies to --rectify CALIB"),
    (["--calib-unit", "mm"], "--calib-unit applies to --calib or --rectify files"),
])
def test_option_errors_are_one_line(capsys, fake, pair, tmp_path, extra, message):
    (tmp_path / "calib.txt").write_text(MIDDLEBURY)
    (tmp_path / "bad.txt").write_text("nothing here\n")
    (tmp_path / "raw.json").write_text('{"K1": [[1,0,0],[0,1,0],[0,0,1]], "K2": [[1,0,0],[0,1,0],[0,0,1]], '
                                       '"R": [0,0,0], "T": [-1,0,0]}')
    names = {"CALIB": tmp_path / "calib.txt", "BAD": tmp_path / "bad.txt", "RAW": tmp_path / "raw.json"}
    extra = [str(names.get(a, a)) for a in extra]
    lp, rp, _ = pair
    rc, _, err = run(capsys, fake.load, "predict", "--weights", fake[0], "--left", lp, "--right", rp, "--out", tmp_path / "o", *extra)
    assert rc == 2
    import re
    assert re.search(message, one_error(err)), err
    assert not os.path.exists(tmp_path / "o")


def test_out_of_range_confidence_threshold_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["predict", "--left", "a", "--right", "b", "--min-confidence", "2"])
    assert e.value.code == 2 and "expected a number in [0, 1], got 2.0" in capsys.readouterr().err


def test_rectify_writes_both_frames(capsys, fake, tmp_path):
    rig = render_raw_rig(192, 320)
    yml = tmp_path / "rig.yml"
    write_opencv_yaml(yml, K1=rig["K1"], D1=rig["D1"].reshape(1, -1), K2=rig["K2"], D2=rig["D2"].reshape(1, -1),
                      R=rig["R"], T=rig["T"].reshape(3, 1), image_width=320, image_height=192)
    lp, rp = tmp_path / "left.png", tmp_path / "right.png"
    write_image(lp, rig["left"])
    write_image(rp, rig["right"])
    out = tmp_path / "out"
    rc, _, err = run(capsys, fake.load, "predict", "--weights", fake[0], "--left", lp, "--right", rp, "--out", out,
                     "--rectify", yml, "--confidence")
    assert rc == 0, err
    assert "preflight" not in err                                # the rectified pair passes the check
    from monsterpp.io.calib import read_stereo_calibration
    from monsterpp.rig.rectify import StereoRectifier

    rect = StereoRectifier(read_stereo_calibration(yml), 320, 192)
    left_r, _ = rect.rectify(rig["left"], rig["right"])
    np.testing.assert_array_equal(np.asarray(Image.open(out / "left_rect_left.png")), left_r)
    disp = read_pfm(out / "left.pfm")
    np.testing.assert_array_equal(disp, expected_fake_disparity(left_r))   # the model saw the rectified pair
    disp_o = read_pfm(out / "left_orig.pfm")
    np.testing.assert_array_equal(disp_o, rect.to_original(np.where(rect.valid_left, disp, np.inf)))
    assert disp_o.shape == (192, 320) and 0.6 < np.isfinite(disp_o).mean() < 1.0
    depth = read_pfm(out / "left_depth.pfm")
    c = rect.rectified
    np.testing.assert_allclose(depth, np.where(rect.valid_left, c.focal * c.baseline / disp, 0), rtol=1e-5)
    assert rect.valid_left.mean() > 0.95                       # alpha=0 crops to (nearly) valid pixels
    np.testing.assert_allclose(read_pfm(out / "left_depth_orig.pfm"), rect.depth_to_original(depth), rtol=1e-6)
    for name in ("left_conf_orig.png", "left_conf_orig.pfm", "left_orig.png", "left_depth_orig.png", "left.ply"):
        assert os.path.isfile(out / name), name
    ply = read_ply(out / "left.ply")                            # in the original left camera's frame
    assert len(ply) == np.count_nonzero(depth > 0) and np.all(ply["z"] > 0)


def test_preflight_stops_a_swapped_pair_before_the_forward_pass(capsys, fake, tmp_path):
    r = render_stereo_pair(192, 320, seed=3, max_disp=32, low_texture_prob=0.0)
    lp, rp = tmp_path / "l.png", tmp_path / "r.png"
    write_image(lp, r["left"])
    write_image(rp, r["right"])
    out = tmp_path / "out"
    rc, _, err = run(capsys, fake.load, "predict", "--weights", fake[0], "--left", rp, "--right", lp, "--out", out, "--preflight")
    assert rc == 2
    line = one_error(err)
    assert "preflight: r looks unusable" in line and "views look swapped" in line and "exchange --left and --right" in line
    assert fake[1][0].calls == [] and not out.exists()  # nothing written for a pair that stops
    rc, _, err = run(capsys, fake.load, "predict", "--weights", fake[0], "--left", lp, "--right", rp, "--out", out, "--preflight")
    assert rc == 0 and err == "" and os.path.isfile(out / "l.pfm")
