"""Raw cameras: rectifying a pair rendered with known rotation and distortion, mapping back, preflight."""

import numpy as np
import pytest

from _support.camera import render_in_camera, render_raw_rig
from monsterpp.core.errors import InputError
from monsterpp.data.scenes import render_stereo_pair
from monsterpp.io.calib import StereoCalibration
from monsterpp.io.formats import FormatError
from monsterpp.methods import SGBMPredictor
from monsterpp.rig.preflight import PreflightError, check_pair
from monsterpp.rig.rectify import StereoRectifier


@pytest.fixture(scope="module")
def rig():
    r = render_raw_rig(192, 320)
    calib = StereoCalibration(K1=r["K1"], D1=r["D1"], K2=r["K2"], D2=r["D2"], R=r["R"], T=r["T"], source="rig")
    rect = StereoRectifier(calib, 320, 192)
    r["rect"] = rect
    r["rectified"] = rect.rectify(r["left"], r["right"])
    # exact rectified-frame disparity: the scene seen by the rectified left camera (rotation R1, intrinsics P1)
    z = render_in_camera(r["scene"], rect.P1[:3, :3], rect.R1, 192, 320)
    r["z_rect"] = z
    r["disp_rect"] = np.where(np.isfinite(z), rect.rectified.focal * rect.rectified.baseline / np.where(
        np.isfinite(z), z, 1.0), np.nan)
    return r


def test_rectified_geometry(rig):
    rect = rig["rect"]
    c = rect.rectified
    assert c.baseline == pytest.approx(np.linalg.norm([1.0, 0.03, -0.02]), rel=1e-9)  # |C_right - C_left|
    assert c.doffs == 0.0 and c.K[0, 0] == c.K[1, 1] > 0
    # the rectified views share rows: the right camera centre lies on the rectified x axis
    centre = rect.R1 @ np.array([1.0, 0.03, -0.02])
    assert abs(centre[1]) < 1e-9 and abs(centre[2]) < 1e-9 and centre[0] > 0
    # alpha=1 keeps every raw pixel, so the rectified view gets a black border outside valid_left
    wide = StereoRectifier(StereoCalibration(K1=rig["K1"], D1=rig["D1"], K2=rig["K2"], D2=rig["D2"], R=rig["R"],
                                             T=rig["T"]), 320, 192, alpha=1.0)
    assert rect.valid_left.mean() > 0.95 and wide.valid_left.mean() < 0.95
    border = wide.rectify(rig["left"], rig["right"])[0][~wide.valid_left]
    assert np.mean(np.all(border == 0, axis=-1)) > 0.9           # black, but for the blended edge


def test_rectification_recovers_the_rectified_disparity(rig):
    left_r, right_r = rig["rectified"]
    gt = rig["disp_rect"]
    # photometric check of the geometry: the rectified right view at (x - d, y) shows the left pixel
    import cv2

    h, w = gt.shape
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float32)
    d = np.nan_to_num(gt).astype(np.float32)
    warped = cv2.remap(right_r, xs - d, ys, cv2.INTER_LINEAR).astype(np.float64)
    shifted = cv2.remap(right_r, xs - d, ys + 2.0, cv2.INTER_LINEAR).astype(np.float64)
    inner = np.isfinite(gt) & (left_r.sum(-1) > 0) & (warped.sum(-1) > 0)
    inner[:8], inner[-8:], inner[:, :40], inner[:, -8:] = False, False, False, False
    aligned = np.abs(warped - left_r)[inner].mean()
    assert aligned < 3.0 and aligned < 0.5 * np.abs(shifted - left_r)[inner].mean()   # grey levels
    # a matcher on the rectified pair finds the rectified disparity; on the raw pair it cannot
    sgbm = SGBMPredictor(32)
    est = sgbm(left_r, right_r)
    ok = np.isfinite(est) & inner
    assert ok.mean() > 0.8 * inner.mean()
    assert np.median(np.abs(est - gt)[ok]) < 0.3 and np.mean(np.abs(est - gt)[ok] > 1.0) < 0.1


def test_results_map_back_onto_the_original_left_image(rig):
    rect = rig["rect"]
    depth_o = rect.depth_to_original(np.where(np.isfinite(rig["z_rect"]), rig["z_rect"], 0.0))
    truth = rig["depth_left"]                  # z of the raw (distorted, unrotated) left camera
    m = depth_o > 0
    assert m.mean() > 0.7                       # alpha=0 crops the rectified view; the rest is invalid
    rel = np.abs(depth_o - truth)[m] / truth[m]
    assert np.median(rel) < 0.005 and np.percentile(rel, 90) < 0.02
    # the inverse map is the inverse of the rectification map: a rectified coordinate image comes back
    pos = rect.original_to_rectified()
    xr = np.tile(np.arange(320, dtype=np.float32), (192, 1))
    back = rect.to_original(xr)
    inside = np.isfinite(back)
    np.testing.assert_allclose(back[inside], np.rint(pos[..., 0][inside]), atol=1e-4)
    corner = pos[0, 0]
    assert not (0 <= corner[0] < 320 and 0 <= corner[1] < 192) and not np.isfinite(back[0, 0])
    with pytest.raises(InputError, match="expected rectified values of shape"):
        rect.to_original(np.zeros((10, 10)))


def test_rectifier_refuses_what_it_cannot_rectify(rig):
    base = dict(K1=rig["K1"], D1=rig["D1"], K2=rig["K2"], D2=rig["D2"], R=np.eye(3), source="c.yml")
    with pytest.raises(FormatError, match="needs the raw cameras"):
        StereoRectifier(StereoCalibration(K=rig["K1"], baseline=1.0, source="c.yml"), 320, 192)
    with pytest.raises(InputError, match="second camera is to the left"):
        StereoRectifier(StereoCalibration(T=np.array([1.0, 0, 0]), **base), 320, 192)
    with pytest.raises(InputError, match="vertical stereo rig"):
        StereoRectifier(StereoCalibration(T=np.array([0.0, -1.0, 0]), **base), 320, 192)
    with pytest.raises(InputError, match="calibrated for 640x480 images, got 320x192"):
        StereoRectifier(StereoCalibration(T=np.array([-1.0, 0, 0]), width=640, height=480, **base), 320, 192)


# ----------------------------------------------------------------------------- preflight
@pytest.fixture(scope="module")
def good_pair():
    return render_stereo_pair(192, 320, seed=3, max_disp=32, low_texture_prob=0.0)


def test_preflight_passes_a_good_pair_and_measures_it(good_pair):
    rep = check_pair(good_pair["left"], good_pair["right"], max_disp=192)
    assert rep.ok and rep.issues == []
    assert rep.stats["n_matches"] >= 50 and rep.stats["median_abs_dy"] < 0.3 and rep.stats["frac_negative"] < 0.1
    assert rep.stats["disp_p95"] <= good_pair["disp"].max() + 1
    rep.raise_if_unusable()


def test_preflight_flags_swapped_views(good_pair):
    rep = check_pair(good_pair["right"], good_pair["left"], max_disp=192)
    assert [i.code for i in rep.errors] == ["swapped"]
    assert "exchange --left and --right" in rep.errors[0].suggestion
    with pytest.raises(PreflightError, match=r"preflight: p looks unusable: error: \d+% of the matches lie to the "
                                             r"right in the right view .*views look swapped"):
        rep.raise_if_unusable("p")


def test_preflight_flags_a_vertical_shift_and_the_raw_rig(good_pair, rig):
    right = np.roll(good_pair["right"], 4, axis=0)
    rep = check_pair(good_pair["left"], right, max_disp=192)
    assert [i.code for i in rep.errors] == ["vertical"]
    assert 3.5 < rep.stats["median_abs_dy"] < 4.5 and "--rectify CALIB" in rep.errors[0].suggestion
    raw = check_pair(rig["left"], rig["right"], max_disp=192)
    assert "vertical" in [i.code for i in raw.errors]
    assert check_pair(*rig["rectified"], max_disp=192).ok                  # ... and rectified it passes


def test_preflight_flags_range_and_exposure(good_pair):
    rep = check_pair(good_pair["left"], good_pair["right"], max_disp=4)
    assert [i.code for i in rep.errors] == ["range"]
    assert "--max-disp 32" in rep.errors[0].suggestion or "--max-disp 64" in rep.errors[0].suggestion
    dark = (good_pair["right"].astype(np.float32) * 0.25).astype(np.uint8)
    rep = check_pair(good_pair["left"], dark, max_disp=192)
    assert "exposure" in [i.code for i in rep.errors]
    assert "left view is" in rep.errors[0].message and "auto-exposure" in rep.errors[0].suggestion
    mild = (good_pair["right"].astype(np.float32) * 0.55).astype(np.uint8)
    assert [(i.code, i.severity) for i in check_pair(good_pair["left"], mild).issues] == [("exposure", "warning")]


def test_preflight_textureless_pair_is_a_warning():
    flat = np.full((64, 64, 3), 120, np.uint8)
    rep = check_pair(flat, flat)
    assert rep.ok and [i.code for i in rep.warnings] == ["matches"]
    with pytest.raises(InputError, match="uint8 RGB"):
        check_pair(flat[..., 0], flat)
