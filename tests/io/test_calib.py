"""Calibration files (Middlebury, KITTI, OpenCV) into one rectified geometry, with hand-computed values."""

import json

import numpy as np
import pytest

from _support.camera import write_opencv_yaml
from monsterpp.io.calib import calibration_from_focal_baseline, read_middlebury_calib, read_stereo_calibration
from monsterpp.io.depth import disparity_to_pointcloud
from monsterpp.io.formats import FormatError

# f = 1000 px, B = 0.2 m, doffs = 5 px: disparity 15 px is depth 1000 * 0.2 / (15 + 5) = 10 m
MIDDLEBURY = ("cam0=[1000 0 320.5; 0 1000 240.25; 0 0 1]\ncam1=[1000 0 325.5; 0 1000 240.25; 0 0 1]\n"
              "doffs=5\nbaseline=200\nwidth=640\nheight=480\nndisp=96\nisint=0\nvmin=10\nvmax=90\n")


def _kitti_p(fx, cx, cy, t):
    k = np.array([[fx, 0, cx], [0, fx, cy], [0, 0, 1.0]])
    return k @ np.hstack([np.eye(3), np.asarray(t, float).reshape(3, 1)])


def _fmt(p):
    return " ".join(f"{v:.12e}" for v in p.ravel())


def test_middlebury_calib_gives_metres_and_doffs(tmp_path):
    path = tmp_path / "calib.txt"
    path.write_text(MIDDLEBURY)
    c = read_stereo_calibration(path)
    assert c.kind == "middlebury" and c.has_rectified and not c.has_raw
    assert c.baseline == pytest.approx(0.2) and c.doffs == 5.0 and c.focal == 1000.0
    assert (c.width, c.height, c.ndisp) == (640, 480, 96)
    np.testing.assert_allclose(c.depth(np.array([[15.0, 45.0, -5.0]])), [[10.0, 4.0, np.inf]], rtol=1e-6)
    assert read_stereo_calibration(path, unit="m").baseline == pytest.approx(200.0)
    with pytest.raises(FormatError, match="is for 640x480 images, got 320x240"):
        c.for_size(320, 240)


def test_read_middlebury_calib_keeps_every_field(tmp_path):
    p = tmp_path / "calib.txt"
    p.write_text("cam0=[3997.684 0 1176.728; 0 3997.684 1011.728; 0 0 1]\n"
                 "cam1=[3997.684 0 1307.839; 0 3997.684 1011.728; 0 0 1]\n"
                 "doffs=131.111\nbaseline=193.001\nwidth=2964\nheight=1988\nndisp=280\nisint=0\n"
                 "vmin=31\nvmax=257\ndyavg=0.918\ndymax=1.516\n")
    c = read_middlebury_calib(p)
    assert c.focal == pytest.approx(3997.684) and c.cam1[0, 2] == pytest.approx(1307.839)
    assert (c.doffs, c.baseline, c.width, c.height, c.ndisp, c.isint, c.vmin, c.vmax) == \
        (131.111, 193.001, 2964, 1988, 280, False, 31.0, 257.0)
    assert c.depth_from_disparity(np.array([[100.0]]))[0, 0] == pytest.approx(3997.684 * 193.001 / 231.111, rel=1e-6)
    p.write_text("cam0=[1 0 0; 0 1 0]\ncam1=[1 0 0; 0 1 0; 0 0 1]\nbaseline=1\nwidth=2\nheight=2\n")
    with pytest.raises(FormatError, match="calib.txt.*3x3|3x3"):
        read_middlebury_calib(p)
    p.write_text("cam0=[1 0 0; 0 1 0; 0 0 1]\n")
    with pytest.raises(FormatError, match="lacks cam1"):
        read_middlebury_calib(p)


def test_kitti_cam_to_cam_and_object_calib(tmp_path):
    # KITTI's P_rect_0x = K [I | t] carry a small tz; tx2 - tx3 = 0.06 + 0.48 = 0.54 m
    p2 = _kitti_p(700.0, 600.0, 180.0, (0.06, 0.001, 0.002))
    p3 = _kitti_p(700.0, 600.0, 180.0, (-0.48, 0.001, 0.002))
    raw = tmp_path / "calib_cam_to_cam.txt"
    raw.write_text(f"calib_time: 09-Jan-2012 13:57:47\ncorner_dist: 9.950000e-02\nS_rect_02: 1.242000e+03 3.750000e+02\n"
                   f"P_rect_02: {_fmt(p2)}\nP_rect_03: {_fmt(p3)}\n")
    obj = tmp_path / "000000.txt"
    obj.write_text(f"P0: {_fmt(p2)}\nP1: {_fmt(p3)}\nP2: {_fmt(p2)}\nP3: {_fmt(p3)}\nR0_rect: 1 0 0 0 1 0 0 0 1\n")
    for path, kind in ((raw, "kitti"), (obj, "kitti")):
        c = read_stereo_calibration(path)
        assert c.kind == kind
        assert c.baseline == pytest.approx(0.54, abs=1e-9) and c.doffs == pytest.approx(0.0)
        np.testing.assert_allclose(c.K, [[700, 0, 600], [0, 700, 180], [0, 0, 1]])
        assert c.depth(np.array([[37.8]]))[0, 0] == pytest.approx(10.0, rel=1e-6)   # 700 * 0.54 / 37.8
    assert (read_stereo_calibration(raw).width, read_stereo_calibration(raw).height) == (1242, 375)


def test_opencv_yaml_json_and_q(tmp_path):
    f, cx, cy, b_mm = 800.0, 319.5, 239.5, 120.0
    p1 = np.array([[f, 0, cx, 0], [0, f, cy, 0], [0, 0, 1, 0]])
    p2 = p1.copy()
    p2[0, 3] = -f * b_mm                              # OpenCV: P2[0,3] = Tx * f with Tx = -baseline
    k = np.array([[790.0, 0, 320], [0, 790, 240], [0, 0, 1]])
    yml = tmp_path / "stereo.yml"
    write_opencv_yaml(yml, K1=k, D1=np.zeros((1, 5)), K2=k, D2=np.zeros((1, 5)), R=np.eye(3),
                      T=np.array([[-b_mm], [0], [0]]), P1=p1, P2=p2, image_width=640, image_height=480)
    c = read_stereo_calibration(yml, unit="mm")
    assert c.kind == "opencv" and c.has_rectified and c.has_raw
    assert c.baseline == pytest.approx(0.12) and c.focal == f and c.doffs == 0.0
    np.testing.assert_allclose(c.T, [-0.12, 0, 0])
    assert (c.width, c.height) == (640, 480)
    with pytest.warns(UserWarning, match="pass --calib-unit mm"):      # 120 "metres" is suspicious
        read_stereo_calibration(yml)
    # cv2.FileStorage's JSON layout, and plain nested lists; Q alone (doffs from Q[3,3])
    js = tmp_path / "stereo.json"
    js.write_text(json.dumps({"P1": {"type_id": "opencv-matrix", "rows": 3, "cols": 4, "dt": "d",
                                     "data": p1.ravel().tolist()}, "P2": p2.tolist()}))
    assert read_stereo_calibration(js, unit="mm").baseline == pytest.approx(0.12)
    q = np.array([[1, 0, 0, -cx], [0, 1, 0, -cy], [0, 0, 0, f], [0, 0, 1 / 0.12, 4 / 0.12]])
    qj = tmp_path / "q.json"
    qj.write_text(json.dumps({"Q": q.tolist()}))
    c = read_stereo_calibration(qj)
    assert c.baseline == pytest.approx(0.12) and c.doffs == pytest.approx(4.0) and c.focal == f
    np.testing.assert_allclose(c.K[:2, 2], [cx, cy])
    assert c.depth(np.array([[76.0]]))[0, 0] == pytest.approx(800 * 0.12 / 80)
    # raw cameras only: usable for rectification, not for depth
    raw = tmp_path / "raw.json"
    raw.write_text(json.dumps({"M1": k.tolist(), "D1": [0.1, 0, 0, 0, 0], "M2": k.tolist(), "D2": [0, 0, 0, 0],
                               "R": [0.0, 0.01, 0.0], "T": [-0.1, 0, 0], "size": [640, 480]}))
    c = read_stereo_calibration(raw)
    assert c.has_raw and not c.has_rectified and (c.width, c.height) == (640, 480)
    assert c.R.shape == (3, 3) and abs(np.linalg.det(c.R) - 1) < 1e-12     # Rodrigues vector accepted


def test_depth_and_points_from_a_known_calibration(tmp_path):
    path = tmp_path / "calib.txt"
    path.write_text(MIDDLEBURY)
    c = read_stereo_calibration(path)
    disp = np.full((480, 640), 15.0, np.float32)
    disp[0, 0] = 45.0
    disp[479, 639] = -20.0                            # d + doffs < 0: no depth, no point
    keep = np.ones_like(disp, bool)
    keep[1, 1] = False
    pts, _ = disparity_to_pointcloud(disp, c.K, c.baseline, doffs=c.doffs, valid=keep)
    assert len(pts) == 480 * 640 - 2
    # pixel (0, 0): Z = 1000 * 0.2 / 50 = 4 m, X = (0 - 320.5) * 4 / 1000, Y = (0 - 240.25) * 4 / 1000
    np.testing.assert_allclose(pts[0], [-1.282, -0.961, 4.0], rtol=1e-6)
    # pixel (x=10, y=3): Z = 10 m; one dropped pixel, (1, 1), comes before it in row-major order
    i = 3 * 640 + 10 - 1                               # (1, 1) dropped before it
    np.testing.assert_allclose(pts[i], [(10 - 320.5) * 0.01, (3 - 240.25) * 0.01, 10.0], rtol=1e-6)


def test_focal_baseline_uses_the_image_centre():
    c = calibration_from_focal_baseline(500.0, 0.1, doffs=2.0).for_size(101, 51)
    np.testing.assert_allclose(c.K, [[500, 0, 50], [0, 500, 25], [0, 0, 1]])
    assert c.depth(np.array([[48.0]]))[0, 0] == pytest.approx(1.0)
    with pytest.raises(FormatError, match="baseline must be a positive number of metres"):
        calibration_from_focal_baseline(500.0, 0.0)


@pytest.mark.parametrize("text, message", [
    ("hello world\n", "not a calibration file this package knows"),
    ("cam0=[1 0 0; 0 1 0; 0 0 1]\ncam1=[1 0 0; 0 1 0; 0 0 1]\nwidth=4\nheight=4\n", "calib.txt lacks baseline"),
    ("cam0=[1 0 0; 0 1 0]\ncam1=[1 0 0; 0 1 0; 0 0 1]\nbaseline=1\nwidth=4\nheight=4\n", "cam0 must be a 3x3"),
    ("P_rect_02: 1 0 0 0 0 1 0 0 0 0 1\nP_rect_03: 1 0 0 0 0 1 0 0 0 0 1 0\n", "P_rect_02 must hold 12 numbers, got 11"),
    ("P2: 700 0 600 0 0 700 180 0 0 0 1 0\n", "lacks P2 and P3"),
    ("P2: 700 0 600 0 0 700 180 0 0 0 1 0\nP3: 700 0 600 70 0 700 180 0 0 0 1 0\n", "not to the right"),
    ("P2: 700 0 600 0 0 700 180 0 0 0 1 0\nP3: 700 0 600 0 0 700 180 -70 0 0 1 0\n", "vertical stereo rig"),
    ("P2: 700 0 600 0 0 700 180 0 0 0 1 0\nP3: 700 0 600 -70 0 710 180 0 0 0 1 0\n", "not rectified"),
    ('{"K1": [[1, 0], [0, 1]], "K2": [[1,0,0],[0,1,0],[0,0,1]], "R": [0,0,0], "T": [1,0,0]}', "K1 must be 3x3, got 4"),
    ('{"K1": [[1,0,0],[0,1,0],[0,0,1]], "D1": [0, 0, 0], "K2": [[1,0,0],[0,1,0],[0,0,1]], "R": [0,0,0], "T": [1,0,0]}',
     "D1 must hold 4, 5, 8, 12 or 14"),
    ('{"K1": [[1,0,0],[0,1,0],[0,0,1]], "R": [0,0,0]}', "lacks K2, T"),
    ('{"P1": [[1,0,0,0],[0,1,0,0],[0,0,1,0]]}', "only one of P1 and P2"),
    ('{"foo": 1}', "no stereo calibration found"),
    ('[1, 2]', "must be an object"),
    ('{"P1": {"rows": 3}}', "opencv-matrix object"),
    ("{not json", "cannot parse JSON calibration"),
])
def test_bad_calibration_files_get_named_errors(tmp_path, text, message):
    path = tmp_path / ("c.json" if text.lstrip().startswith(("{", "[")) else "calib.txt")
    path.write_text(text)
    with pytest.raises(FormatError, match=message) as e:
        read_stereo_calibration(path)
    assert str(path) in str(e.value)


def test_bad_opencv_yaml_and_missing_file(tmp_path):
    path = tmp_path / "broken.yml"
    path.write_text("%YAML:1.0\nK1: !!opencv-matrix\n   rows: 3\n   cols: [\n")
    with pytest.raises(FormatError, match="cannot parse OpenCV calibration .*broken.yml"):
        read_stereo_calibration(path)
    with pytest.raises(FileNotFoundError, match="calibration file not found"):
        read_stereo_calibration(tmp_path / "nope.txt")
    with pytest.raises(FormatError, match="unknown length unit 'inch'"):
        read_stereo_calibration(path, unit="inch")
