"""Camera files users bring to MVS: COLMAP (text + binary), MVSNet cam.txt / pair.txt, view selection.

Real-format inputs are written here by hand (text literally, binary with ``struct`` following COLMAP's
documented layout), so the readers are checked against the formats, not against our own writers.
"""

from __future__ import annotations

import math
import os
import struct

import numpy as np
import pytest
import torch

from monsterpp.data import cameras as C
from monsterpp.io.formats import FormatError
from monsterpp.volume.homography import scale_intrinsics

S = math.sqrt(0.5)
# 90 degrees about z: w = cos 45, z = sin 45 -> R = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
R_Z90 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])

CAMERAS_TXT = """# Camera list with one line of data per camera:
#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]
# Number of cameras: 2
1 PINHOLE 640 480 500 510 320 240
7 SIMPLE_PINHOLE 320 200 250.5 160 100
"""
IMAGES_TXT = f"""# Image list with two lines of data per image:
#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME
#   POINTS2D[] as (X, Y, POINT3D_ID)
# Number of images: 2, mean observations per image: 1
3 {S} 0 0 {S} 1 2 3 1 left/a.png
100.5 200.5 11 5.0 6.0 -1
9 1 0 0 0 0 0 0 7 b.jpg

"""
POINTS_TXT = """# 3D point list with one line of data per point:
11 0.5 -1 4 255 128 0 0.25 3 0 9 4
"""


def _write(path, text):
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "w") as f:
        f.write(text)


def _check_model(m):
    assert set(m.cameras) == {1, 7} and set(m.images) == {3, 9}
    views = {v.name: v for v in C.colmap_views(m)}
    a, b = views["left/a.png"], views["b.jpg"]
    # COLMAP's principal point is half a pixel right/down of ours (pixel centres at +0.5)
    np.testing.assert_allclose(a.K, [[500, 0, 319.5], [0, 510, 239.5], [0, 0, 1]])
    np.testing.assert_allclose(b.K, [[250.5, 0, 159.5], [0, 250.5, 99.5], [0, 0, 1]])
    np.testing.assert_allclose(a.pose[:3, :3], R_Z90, atol=1e-15)
    np.testing.assert_allclose(a.pose[:3, 3], [1, 2, 3])
    np.testing.assert_allclose(a.center, -R_Z90.T @ [1, 2, 3])
    np.testing.assert_allclose(b.pose, np.eye(4))
    assert (a.width, a.height, a.id, b.width, b.height) == (640, 480, 3, 320, 200)
    np.testing.assert_array_equal(m.images[3].point3D_ids, [11, -1])
    np.testing.assert_allclose(m.images[3].xys, [[100.5, 200.5], [5.0, 6.0]])
    assert len(m.images[9].point3D_ids) == 0


def test_colmap_text_model_loads_hand_checked_matrices(tmp_path):
    d = str(tmp_path / "sparse")
    _write(os.path.join(d, "cameras.txt"), CAMERAS_TXT)
    _write(os.path.join(d, "images.txt"), IMAGES_TXT)
    _write(os.path.join(d, "points3D.txt"), POINTS_TXT)
    m = C.read_colmap_model(d)
    assert m.format == "txt"
    _check_model(m)
    p = m.points3D[11]
    np.testing.assert_allclose(p.xyz, [0.5, -1, 4])
    assert p.rgb.tolist() == [255, 128, 0] and p.error == 0.25
    assert p.image_ids.tolist() == [3, 9] and p.point2D_idxs.tolist() == [0, 4]


def _binary_model(d):
    """The same model as the text files, packed by hand per COLMAP's binary layout."""
    os.makedirs(d, exist_ok=True)
    cams = struct.pack("<Q", 2)
    cams += struct.pack("<iiQQ", 1, 1, 640, 480) + struct.pack("<4d", 500, 510, 320, 240)
    cams += struct.pack("<iiQQ", 7, 0, 320, 200) + struct.pack("<3d", 250.5, 160, 100)
    ims = struct.pack("<Q", 2)
    ims += struct.pack("<i4d3di", 3, S, 0, 0, S, 1, 2, 3, 1) + b"left/a.png\0" + struct.pack("<Q", 2)
    ims += struct.pack("<ddq", 100.5, 200.5, 11) + struct.pack("<ddq", 5.0, 6.0, -1)
    ims += struct.pack("<i4d3di", 9, 1, 0, 0, 0, 0, 0, 0, 7) + b"b.jpg\0" + struct.pack("<Q", 0)
    pts = struct.pack("<Q", 1) + struct.pack("<Q3d3Bd", 11, 0.5, -1, 4, 255, 128, 0, 0.25)
    pts += struct.pack("<Q", 2) + struct.pack("<iiii", 3, 0, 9, 4)
    for name, data in (("cameras.bin", cams), ("images.bin", ims), ("points3D.bin", pts)):
        with open(os.path.join(d, name), "wb") as f:
            f.write(data)


def test_colmap_binary_model_loads_and_is_preferred(tmp_path):
    d = str(tmp_path / "sparse")
    _binary_model(d)
    _write(os.path.join(d, "cameras.txt"), "1 PINHOLE 1 1 1 1 1 1\n")   # decoy: binary wins, as in COLMAP
    _write(os.path.join(d, "images.txt"), "")
    m = C.read_colmap_model(d)
    assert m.format == "bin"
    _check_model(m)
    assert m.points3D[11].point2D_idxs.tolist() == [0, 4]


@pytest.mark.parametrize("binary", [False, True])
def test_known_camera_round_trip(tmp_path, binary):
    from monsterpp.data.scenes import render_multiview_scene

    r = render_multiview_scene(3, 48, 64, seed=3, return_scene=True)
    views = [C.View(f"{i:03d}.png", cam.K, cam.pose, 64, 48) for i, cam in enumerate(r["cameras"])]
    views[2].K = views[2].K.copy()
    views[2].K[1, 1] *= 1.5                                               # a PINHOLE camera beside SIMPLE ones
    pts = np.array([[0.0, 0.5, 1.0], [0.3, 0.9, 0.2], [50.0, 0.0, -100.0]])  # the last one is behind every camera
    model = C.colmap_model_from_views(views, pts)
    C.write_colmap_model(str(tmp_path / "m"), model, binary=binary)
    back = C.read_colmap_model(str(tmp_path / "m"))
    assert back.format == ("bin" if binary else "txt")
    got = C.colmap_views(back)
    assert [c.model for c in back.cameras.values()] == ["SIMPLE_PINHOLE", "PINHOLE"]
    for v, g in zip(views, got):
        assert g.name == v.name and (g.width, g.height) == (64, 48)
        np.testing.assert_allclose(g.K, v.K, rtol=0, atol=1e-12)
        np.testing.assert_allclose(g.pose, v.pose, rtol=0, atol=1e-12)
    # tracks: every view sees the two near points at their projections; the far point has no track
    assert back.points3D[3].image_ids.size == 0
    for iid, v in zip(sorted(back.images), views):
        uv, _ = C.project(pts[:2], v.K, v.pose)
        im = back.images[iid]
        np.testing.assert_array_equal(im.point3D_ids, [1, 2])
        np.testing.assert_allclose(im.xys, uv + 0.5, atol=1e-9)


def test_quaternion_conversions():
    np.testing.assert_allclose(C.qvec_to_rotmat([S, 0, 0, S]), R_Z90, atol=1e-15)
    np.testing.assert_allclose(C.qvec_to_rotmat([2, 0, 0, 0]), np.eye(3))          # normalised first
    # 180 degrees about x: w = 0, the branch that a trace-only formula gets wrong
    np.testing.assert_allclose(C.rotmat_to_qvec(np.diag([1.0, -1.0, -1.0])), [0, 1, 0, 0], atol=1e-15)
    rng = np.random.default_rng(0)
    for _ in range(50):
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        q = q if q[0] >= 0 else -q
        R = C.qvec_to_rotmat(q)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)
        np.testing.assert_allclose(C.rotmat_to_qvec(R), q, atol=1e-12)
    with pytest.raises(ValueError, match="no direction"):
        C.qvec_to_rotmat([0, 0, 0, 0])


def test_distorted_camera_refused_with_undistort_command(tmp_path):
    d = str(tmp_path / "sparse")
    _write(os.path.join(d, "cameras.txt"), "1 OPENCV 640 480 500 500 320 240 0.1 0.01 0 0\n")
    _write(os.path.join(d, "images.txt"), "1 1 0 0 0 0 0 0 1 a.png\n\n")
    m = C.read_colmap_model(d)
    with pytest.raises(C.UnsupportedCameraError) as e:
        C.colmap_views(m, image_dir="photos")
    msg = str(e.value)
    assert "OPENCV" in msg and "colmap image_undistorter --image_path photos" in msg and f"--input_path {d}" in msg
    assert isinstance(e.value, FormatError)


@pytest.mark.parametrize("name,text,match", [
    ("cameras.txt", "1 PINHOLE 640 480 500 500 320\n", "PINHOLE has 4 parameters, the line gives 3"),
    ("cameras.txt", "1 FISHEYE_X 640 480 1 2 3\n", "unknown camera model"),
    ("cameras.txt", "1 PINHOLE 640 0 1 1 1 1\n", "empty size"),
    ("cameras.txt", "x PINHOLE 640 480 1 1 1 1\n", "CAMERA_ID 'x' is not an integer"),
    ("images.txt", "1 1 0 0 0 0 0 0 1 a.png\n1 2\n", "not a multiple of 3"),
    ("images.txt", "1 0 0 0 0 0 0 0 1 a.png\n\n", "no direction"),
    ("images.txt", "1 1 0 0 0 0 0 0 5 a.png\n\n", "uses camera 5, which cameras.txt does not define"),
    ("images.txt", "1 1 0 0 0 0 0 0\n", "expected 'IMAGE_ID QW"),
    ("points3D.txt", "1 0 0 0 300 0 0 0.1\n", "outside 0..255"),
    ("points3D.txt", "1 0 0 0 1 2 3 0.1 5\n", "POINT3D_ID X Y Z"),
])
def test_malformed_text_files_are_named(tmp_path, name, text, match):
    d = str(tmp_path / "sparse")
    files = {"cameras.txt": "1 PINHOLE 640 480 500 500 320 240\n", "images.txt": "1 1 0 0 0 0 0 0 1 a.png\n\n",
             "points3D.txt": ""}
    files[name] = text
    for k, v in files.items():
        _write(os.path.join(d, k), v)
    with pytest.raises(C.CameraFormatError, match=match) as e:
        C.read_colmap_model(d)
    assert d in str(e.value)


def test_malformed_binary_files_are_named(tmp_path):
    d = str(tmp_path / "sparse")
    _binary_model(d)
    path = os.path.join(d, "images.bin")
    data = open(path, "rb").read()
    for bad, match in ((data[:-10], "truncated"), (data + b"\0\0", "unexpected bytes"),
                       (struct.pack("<Q", 10 ** 9) + data[8:], "header says 1000000000 images")):
        with open(path, "wb") as f:
            f.write(bad)
        with pytest.raises(C.CameraFormatError, match=match):
            C.read_colmap_model(d)
    _binary_model(d)
    with open(os.path.join(d, "cameras.bin"), "wb") as f:
        f.write(struct.pack("<Q", 1) + struct.pack("<iiQQ", 1, 42, 10, 10))
    with pytest.raises(C.CameraFormatError, match="model id 42, unknown"):
        C.read_colmap_model(d)
    with pytest.raises(FileNotFoundError, match="holds no COLMAP model"):
        C.read_colmap_model(str(tmp_path))


CAM_TXT = """extrinsic
0 -1 0 1
1 0 0 2
0 0 1 3
0 0 0 1

intrinsic
361.54 0 82.9
0 360.4 66.4
0 0 1

425 2.5
"""


def test_mvsnet_cam_txt_two_and_four_depth_values(tmp_path):
    p = tmp_path / "00000000_cam.txt"
    p.write_text(CAM_TXT)
    cam = C.read_cam_txt(p)
    np.testing.assert_allclose(cam.pose[:3, :3], R_Z90)
    np.testing.assert_allclose(cam.pose[:3, 3], [1, 2, 3])
    np.testing.assert_allclose(cam.K, [[361.54, 0, 82.9], [0, 360.4, 66.4], [0, 0, 1]])
    assert cam.depth == (425.0, 2.5)
    # README rule with MVSNet's DTU defaults: 425 + 1.06 * 2.5 * (192 - 1) = 931.15
    assert cam.depth_range() == pytest.approx((425.0, 931.15))
    assert cam.depth_range(depth_num=128, interval_scale=1.0) == pytest.approx((425.0, 425 + 2.5 * 127))
    p.write_text(CAM_TXT.replace("425 2.5", "425 2.5 192 935"))      # colmap2mvsnet's four values
    assert C.read_cam_txt(p).depth_range() == (425.0, 935.0)
    p.write_text(CAM_TXT.replace("\n425 2.5\n", ""))
    assert C.read_cam_txt(p).depth_range() is None
    # round trip through our writer
    C.write_cam_txt(tmp_path / "w.txt", cam.pose, cam.K, (425, 2.5, 192, 935))
    back = C.read_cam_txt(tmp_path / "w.txt")
    np.testing.assert_array_equal(back.pose, cam.pose)
    np.testing.assert_array_equal(back.K, cam.K)
    assert back.depth == (425, 2.5, 192, 935)


@pytest.mark.parametrize("text,match", [
    (CAM_TXT.replace("intrinsic", "intrinsics"), "no 'intrinsic' line"),
    (CAM_TXT.replace("425 2.5", "425 2.5 192"), "depth line has 3 values"),
    (CAM_TXT.replace("425 2.5", "-1 2.5"), "positive range"),
    (CAM_TXT.replace("0 -1 0 1", "0 -2 0 1"), "not a rotation"),
    (CAM_TXT.replace("0 0 0 1\n\nintrinsic", "\nintrinsic"), "'extrinsic' block has|a row of the 'extrinsic'"),
    (CAM_TXT.replace("0 0 1 3", "0 0 1 x"), "expected numbers"),
    (CAM_TXT.replace("361.54 0 82.9", "-361.54 0 82.9"), "focal lengths must be positive"),
])
def test_mvsnet_cam_txt_malformed(tmp_path, text, match):
    p = tmp_path / "00000001_cam.txt"
    p.write_text(text)
    with pytest.raises(C.CameraFormatError, match=match) as e:
        C.read_cam_txt(p)
    assert str(p) in str(e.value)


def test_pair_txt(tmp_path):
    p = tmp_path / "pair.txt"
    p.write_text("2\n0\n3 10 2036.53 1 1243.89 11 1052.87\n1\n2 0 1243.89 2 1000\n")
    pairs = C.read_pair_txt(p)
    assert pairs == {0: [(10, 2036.53), (1, 1243.89), (11, 1052.87)], 1: [(0, 1243.89), (2, 1000.0)]}
    C.write_pair_txt(tmp_path / "w.txt", pairs)
    assert C.read_pair_txt(tmp_path / "w.txt") == pairs
    for bad, match in (("2\n0\n1 10 5\n", "truncated"), ("1\n0\n1 10 5\n7\n", "1 values after"),
                       ("1\n0\n1 x 5\n", "token 4")):
        p.write_text(bad)
        with pytest.raises(C.CameraFormatError, match=match):
            C.read_pair_txt(p)


def _look(center, target):
    z = np.asarray(target, float) - center
    z /= np.linalg.norm(z)
    x = np.cross([0.0, 1.0, 0.0], z)
    x /= np.linalg.norm(x)
    R = np.stack([x, np.cross(z, x), z])
    pose = np.eye(4)
    pose[:3, :3], pose[:3, 3] = R, -R @ center
    return pose


def test_view_selection_shared_points_score_by_hand():
    """One 3-D point at the origin seen by the reference from 10 units and by sources at known angles:
    score = exp(-(theta - 5)^2 / (2 sigma^2)), sigma 1 below 5 degrees, 10 above."""
    K = np.array([[100.0, 0, 50], [0, 100, 50], [0, 0, 1]])
    views = []
    for i, deg in enumerate((0.0, 15.0, 5.0, 1.0)):
        a = math.radians(deg)
        c = 10 * np.array([math.sin(a), 0.0, -math.cos(a)])
        views.append(C.View(f"{i}.png", K, _look(c, [0, 0, 0]), 101, 101, id=i + 1))
    model = C.colmap_model_from_views(views, np.zeros((1, 3)))
    model_views = C.colmap_views(model)
    scores = C.score_shared_points(model, model_views[0], model_views[1:])
    np.testing.assert_allclose(scores, [math.exp(-100 / 200), 1.0, math.exp(-16 / 2)], rtol=1e-9)
    chosen = C.select_source_views(model_views, 0, 2, model=model)
    assert [i for i, _ in chosen] == [2, 1]
    # pair.txt overrides the geometry, in the file's order
    assert [i for i, _ in C.select_source_views(model_views, 0, 2, pairs={1: [(4, 9.0), (2, 1.0)]})] == [3, 1]


def test_view_selection_from_poses_skips_views_that_see_nothing():
    K = np.array([[100.0, 0, 50], [0, 100, 50], [0, 0, 1]])
    ref = C.View("r", K, _look(np.zeros(3), [0, 0, 1]), 101, 101, id=1)
    near = C.View("n", K, _look(np.array([0.4, 0, 0]), [0, 0, 5]), 101, 101, id=2)
    back = C.View("b", K, _look(np.array([0.4, 0, 0]), [0.4, 0, -5]), 101, 101, id=3)   # faces away
    same = C.View("s", K, ref.pose.copy(), 101, 101, id=4)                              # zero baseline
    chosen = C.select_source_views([ref, back, same, near], 0, 3, depth_range=(2.0, 10.0))
    assert [i for i, _ in chosen][0] == 3 and 1 not in [i for i, _ in chosen]
    # zero parallax still "sees" the points, but every angle is 0: weight exp(-25/2) per point
    s_same = C.score_virtual_points(ref, [same], (2.0, 10.0))[0]
    count = s_same / math.exp(-12.5)          # the number of virtual points seen (grid-border ones may fall out)
    assert count == pytest.approx(round(count), abs=0.01) and 0.9 * 12 * 16 * 4 <= round(count) <= 12 * 16 * 4


def test_depth_range_from_points_percentiles_and_margin():
    K = np.array([[100.0, 0, 50], [0, 100, 50], [0, 0, 1]])
    view = C.View("r", K, np.eye(4), 101, 101, id=1)
    depths = np.arange(1, 101, dtype=float)
    pts = np.stack([np.zeros(100), np.zeros(100), depths], 1)
    model = C.colmap_model_from_views([view], pts)
    v = C.colmap_views(model)[0]
    lo, hi = C.depth_range_from_points(model, v)
    assert lo == pytest.approx(np.percentile(depths, 1) / 1.1) and hi == pytest.approx(np.percentile(depths, 99) * 1.1)
    assert lo == pytest.approx(1.99 / 1.1) and hi == pytest.approx(99.01 * 1.1)
    # without tracks, all points that project inside the image in front of it are used
    model.images[1].point3D_ids = np.zeros(0, np.int64)
    assert C.depth_range_from_points(model, v, margin=0.0) == pytest.approx((1.99, 99.01))
    model.points3D = {}
    assert C.depth_range_from_points(model, v) is None


def test_resize_intrinsics_matches_the_homography_convention():
    K = np.array([[500.0, 0, 319.5], [0, 480, 239.5], [0, 0, 1]])
    np.testing.assert_allclose(C.resize_intrinsics(K, 0.25, 0.25),
                               scale_intrinsics(torch.tensor(K), 0.25).numpy(), atol=1e-12)
    # anisotropic: the image centre (319.5, 239.5) of 640x480 stays the centre of 320x240
    K2 = C.resize_intrinsics(K, 0.5, 0.5)
    assert (K2[0, 2], K2[1, 2]) == (159.5, 119.5) and (K2[0, 0], K2[1, 1]) == (250, 240)
    K3 = C.resize_intrinsics(K, 1.5, 0.5)
    assert (K3[0, 0], K3[0, 2], K3[1, 2]) == (750, 479.5, 119.5)
