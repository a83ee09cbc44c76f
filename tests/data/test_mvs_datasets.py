"""DDAD (AFNet's npz layout, and the DGP converter) and KITTI Eigen over tiny folders in the real layouts."""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest
from PIL import Image

import _support.mvs_factory as F
from monsterpp.data.datasets import DATASETS, DatasetLayoutError, build_dataset, ddad_train_crop
from monsterpp.data.datasets.ddad import DDAD
from monsterpp.data.datasets.ddad_dgp import convert_ddad, project_depth, timestamp_us
from monsterpp.data.datasets.kitti_eigen import KITTIEigen


def _marker(d):
    d[384, 584] = 7.0          # first pixel of the centre crop
    d[0, 8] = 9.0              # first pixel of the full-frame crop
    d[383, 584] = 5.0          # just above the centre crop


@pytest.fixture(scope="module")
def ddad_root(tmp_path_factory):
    root = str(tmp_path_factory.mktemp("ddad"))
    entries = [{"timestamp": 200, "timestamp_back": 100, "timestamp_forward": 300, "Camera": "CAMERA_01"},
               {"timestamp": 300, "timestamp_forward": 400, "Camera": "CAMERA_01"}]    # no back: dropped, as AFNet
    return F.make_ddad(root, times=(100, 200, 300), depth_fns={200: _marker}, json_entries=entries)


def test_ddad_centre_crop_views_and_poses(ddad_root):
    ds = build_dataset("ddad", ddad_root)
    assert "ddad" in DATASETS and len(ds) == 1
    s = ds[0]
    assert s["images"].shape == (3, 448, 768, 3) and s["images"].dtype == np.uint8
    assert s["images"][0, 0, 0].tolist() == [30, 20, 10]                 # stored BGR, returned RGB
    np.testing.assert_allclose(s["intrinsics"][:, 0, 2], 968 - 584)        # cols 584..1352
    np.testing.assert_allclose(s["intrinsics"][:, 1, 2], 608 - 384)        # rows 384..832
    for k, ts in enumerate((200, 100, 300)):                               # reference, back, forward
        np.testing.assert_allclose(s["poses"][k], np.linalg.inv(F.ddad_pose(ts)), atol=1e-6)
    assert s["depth"][0, 0] == 7.0 and s["valid"].sum() == 1 and s["depth"].shape == (448, 768)
    assert s["depth_range"].tolist() == [1.0, 80.0]
    assert s["meta"]["name"] == "200_CAMERA_01" and s["meta"]["depth_scale"] == 1.0 and s["meta"]["crop"] == (384, 584)


def test_ddad_full_frame_and_focal_normalisation(ddad_root):
    s = DDAD(ddad_root, crop="full")[0]
    assert s["images"].shape == (3, 1216, 1920, 3) and s["depth"][0, 0] == 9.0
    np.testing.assert_allclose(s["intrinsics"][0, 0, 2], 968 - 8)
    n = DDAD(ddad_root, focal_norm=1060.0)[0]                              # s = 2120 / 1060 = 2
    assert n["meta"]["depth_scale"] == 2.0 and n["depth"][0, 0] == 3.5
    np.testing.assert_allclose(n["poses"][:, :3, 3], s["poses"][:, :3, 3] / 2, atol=1e-6)
    np.testing.assert_allclose(n["poses"][:, :3, :3], s["poses"][:, :3, :3], atol=1e-7)
    np.testing.assert_allclose(n["intrinsics"][:, 0, 0], 2120.0)          # K keeps the real focal length


def test_ddad_without_json_pairs_neighbours_within_a_scene(tmp_path):
    os.makedirs(tmp_path / "val")
    for cam in ("CAMERA_05", "CAMERA_01"):
        for ts in (100, 200, 300, 400, 1000, 1100, 1200):
            (tmp_path / "val" / f"{ts}_{cam}.npz").write_bytes(b"")     # the scan reads names only
    (tmp_path / "val" / "notes.txt").write_text("ignored")
    root = str(tmp_path)
    ds = DDAD(root)
    # per camera: 200, 300 (t +- 100) and 1100; 400 and 1000 straddle a scene boundary (gap 600)
    assert [r.name for r in ds.records] == ["200_CAMERA_01", "200_CAMERA_05", "300_CAMERA_01", "300_CAMERA_05",
                                            "1100_CAMERA_01", "1100_CAMERA_05"]
    assert [r.name for r in DDAD(root, cameras=["camera_05"]).records] == ["200_CAMERA_05", "300_CAMERA_05",
                                                                         "1100_CAMERA_05"]
    assert len(ds + ds * 2) == 18


def test_ddad_bad_inputs(tmp_path, ddad_root):
    with pytest.raises(ValueError, match="not ring cameras"):
        DDAD(ddad_root, cameras=["CAMERA_02"])
    with pytest.raises(ValueError, match="crop must be"):
        DDAD(ddad_root, crop="middle")
    with pytest.raises(DatasetLayoutError, match="does not exist"):
        DDAD(ddad_root, split="train")
    root = F.make_ddad(str(tmp_path / "a"), times=(100, 200), json_entries=[
        {"timestamp": 200, "timestamp_back": 100, "timestamp_forward": 300, "Camera": "CAMERA_01"}])
    with pytest.raises(DatasetLayoutError, match="300_CAMERA_01.npz is missing"):
        DDAD(root)[0]
    p = os.path.join(root, "val", "100_CAMERA_01.npz")
    np.savez_compressed(p, rgb=np.zeros((4, 4, 3), np.uint8), depth=np.zeros((4, 4)))
    with pytest.raises(DatasetLayoutError, match="lacks pose, intrinsics"):
        DDAD(root)[0]


def test_ddad_train_crop_follows_afnet_and_keeps_geometry(ddad_root):
    s = DDAD(ddad_root, crop="none")[0]
    rng = np.random.default_rng(0)
    for _ in range(20):
        c = ddad_train_crop(s, rng)
        top, left = c["meta"]["crop"]
        assert c["images"].shape == (3, 448, 768, 3) and 0 <= top <= 1216 - 448 and 0 <= left <= 1930 - 768
        np.testing.assert_allclose(c["intrinsics"][:, :2, 2], s["intrinsics"][:, :2, 2] - [left, top])
        assert c["depth"].shape == (448, 768) and (c["depth"] == s["depth"][top:top + 448, left:left + 768]).all()


# ----------------------------------------------------------------------------------- DGP scenes
def _dgp_scene(root):
    """One DGP scene: 3 samples of camera_01 (8x12 images) + lidar, a calibration, pose json as DGP writes it."""
    sd = os.path.join(root, "000000")
    os.makedirs(os.path.join(sd, "rgb", "CAMERA_01"), exist_ok=True)
    os.makedirs(os.path.join(sd, "point_cloud", "LIDAR"), exist_ok=True)
    os.makedirs(os.path.join(sd, "calibration"), exist_ok=True)
    with open(os.path.join(sd, "calibration", "cal0.json"), "w") as f:
        json.dump({"names": ["LIDAR", "CAMERA_01"],
                   "intrinsics": [{"fx": 0, "fy": 0, "cx": 0, "cy": 0}, {"fx": 10.0, "fy": 10.0, "cx": 5.5, "cy": 3.5,
                                                                        "skew": 0.0, "k1": 0.0}],
                   "extrinsics": [{}, {}]}, f)
    data, samples = [], []
    for i in range(3):
        ts = f"2019-07-01T10:00:0{i}.{i}5Z"
        img = os.path.join("rgb", "CAMERA_01", f"{i}.png")
        Image.fromarray(np.full((8, 12, 3), 40 + i, np.uint8)).save(os.path.join(sd, img))
        pc = os.path.join("point_cloud", "LIDAR", f"{i}.npz")
        # lidar 1 m behind the world origin along z; camera i at x = i, looking down +z (no rotation)
        pts = np.array([[i, 0.0, 5.0], [i, 0.0, 9.0], [i + 0.5, 0.2, 3.0], [0.0, 0.0, -2.0]])
        np.savez_compressed(os.path.join(sd, pc), data=np.hstack([pts, np.ones((4, 1))]))
        cam = {"filename": img, "height": 8, "width": 12, "channels": 3,
               "pose": {"translation": {"x": float(i), "y": 0.0, "z": 0.0}, "rotation": {"qw": 1.0}}}
        lid = {"filename": pc, "pose": {"translation": {"z": 1.0}, "rotation": {"qw": 1.0}}}
        data.append({"id": {"name": "CAMERA_01", "timestamp": ts}, "key": f"c{i}", "datum": {"image": cam}})
        data.append({"id": {"name": "LIDAR", "timestamp": ts}, "key": f"l{i}", "datum": {"point_cloud": lid}})
        samples.append({"id": {"timestamp": ts}, "datum_keys": [f"c{i}", f"l{i}"], "calibration_key": "cal0"})
    with open(os.path.join(sd, "scene_abc.json"), "w") as f:
        json.dump({"name": "000000", "samples": samples, "data": data}, f)
    with open(os.path.join(root, "ddad.json"), "w") as f:
        json.dump({"scene_splits": {"1": {"filenames": ["000000/scene_abc.json"]}}}, f)
    return os.path.join(root, "ddad.json")


def test_dgp_scene_converts_to_the_npz_layout(tmp_path):
    path = convert_ddad(_dgp_scene(str(tmp_path / "dgp")), str(tmp_path / "npz"), splits=["val"], cameras=["CAMERA_01"])
    split = json.load(open(path))["val"]
    t0 = timestamp_us("2019-07-01T10:00:00.05Z")
    assert t0 % 1_000_000 == 50000 and [e["timestamp"] for e in split] == [t0, t0 + 1_100_000, t0 + 2_200_000]
    assert "timestamp_back" not in split[0] and split[1]["timestamp_back"] == t0 and "timestamp_forward" not in split[2]
    z = np.load(os.path.join(tmp_path, "npz", "val", f"{split[1]['timestamp']}_CAMERA_01.npz"))
    assert z["rgb"].shape == (8, 12, 3) and z["rgb"][0, 0].tolist() == [41, 41, 41]
    np.testing.assert_allclose(z["pose"][:3, 3], [1, 0, 0])
    d = z["depth"]
    # (1, 0, 6) world -> camera (0, 0, 6): pixel (int 5.5, int 3.5) = (5, 3), nearer than the 10 m return there;
    # (1.5, 0.2, 4) -> camera (0.5, 0.2, 4): u = int(10 * 0.125 + 5.5) = 6, v = int(0.5 + 3.5) = 4; behind: dropped
    assert d[3, 5] == 6.0 and d[4, 6] == 4.0 and (d > 0).sum() == 2
    ds = DDAD(str(tmp_path / "npz"), crop="none")
    assert len(ds) == 1
    s = ds[0]
    np.testing.assert_allclose(s["poses"][1][:3, 3], [0, 0, 0], atol=1e-7)  # back: the camera at x = 0
    np.testing.assert_allclose(s["poses"][0][:3, 3], [-1, 0, 0], atol=1e-7)
    assert s["images"][0, 0, 0].tolist() == [41, 41, 41]


def test_project_depth_keeps_the_nearest_return():
    K = np.array([[10.0, 0, 2.0], [0, 10.0, 2.0], [0, 0, 1]])
    pts = np.array([[0, 0, 8.0], [0, 0, 3.0], [0, 0, 5.0]])
    d = project_depth(pts, K, np.eye(4), (4, 4))
    assert d[2, 2] == 3.0 and (d > 0).sum() == 1


# ----------------------------------------------------------------------------------- KITTI Eigen
@pytest.fixture(scope="module")
def kitti_root(tmp_path_factory):
    return F.make_kitti(str(tmp_path_factory.mktemp("kitti")), yaw={3: 0.1})


def test_kitti_eigen_kb_crop_calibration_and_oxts_poses(kitti_root):
    ds = build_dataset("kitti_eigen", kitti_root)
    assert len(ds) == 1
    s = ds[0]
    top, left = 375 - 352, (1242 - 1216) // 2                               # 23, 13
    assert s["meta"]["crop"] == (top, left) and s["images"].shape == (3, 352, 1216, 3)
    assert s["images"][0, 0, 0].tolist() == [left, top, 5] and s["images"][1, 0, 0, 2] == 3 and s["images"][2, 0, 0, 2] == 7
    np.testing.assert_allclose(s["intrinsics"][0], [[700, 0, 600 - left], [0, 700, 180 - top], [0, 0, 1]])
    assert s["depth"][25 - top, 16 - left] == 12.5 and s["valid"].sum() == 1
    assert s["depth_range"].tolist() == [1.0, 60.0] and s["meta"]["name"] == f"{F.SEQ}/0000000005"
    # hand-built expectation: T_cam2_imu = [R_velo_cam | (0.06, 0, 0)]; T_w_imu(f) = [Rz(yaw_f) | ((f - 3) / 2, 0, 0)]
    def w2c(f, yaw):
        Tw = np.eye(4)
        Tw[:3, :3] = [[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]]
        Tw[0, 3] = (f - 3) * 0.5
        Tc = np.eye(4)
        Tc[:3, :3], Tc[0, 3] = F.R_VELO_CAM, 0.06
        return Tc @ np.linalg.inv(Tw)
    for k, (f, yaw) in enumerate(((5, 0.0), (3, 0.1), (7, 0.0))):
        np.testing.assert_allclose(s["poses"][k], w2c(f, yaw), atol=1e-5)
    # t + 2 is 1 m further along the drive, i.e. 1 m ahead along the camera's z
    rel = s["poses"][2].astype(np.float64) @ np.linalg.inv(s["poses"][0].astype(np.float64))
    np.testing.assert_allclose(rel, [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, -1], [0, 0, 0, 1]], atol=1e-5)


def test_kitti_eigen_bad_inputs(tmp_path, kitti_root):
    with pytest.raises(DatasetLayoutError, match="MaGNet"):
        KITTIEigen(kitti_root, split="train")
    bad = tmp_path / "list.txt"
    bad.write_text(f"{F.DATE} {F.DRIVE} val 5\n{F.DATE} {F.DRIVE} test 5\n")
    with pytest.raises(DatasetLayoutError, match="list.txt:2: expected"):
        KITTIEigen(kitti_root, split_file=str(bad))
    bad.write_text(f"{F.DATE} {F.DRIVE} val 9\n")
    with pytest.raises(DatasetLayoutError, match="image .*0000000009.png is missing"):
        KITTIEigen(kitti_root, split_file=str(bad))[0]
    bad.write_text(f"{F.DATE} {F.DRIVE} train 5\n")
    with pytest.raises(DatasetLayoutError, match="ground-truth depth map .*train"):
        KITTIEigen(kitti_root, split_file=str(bad))[0]


def test_dgp_converter_command_line(tmp_path, capsys):
    from monsterpp.cli.ddad_dgp import main as dgp_main

    js = _dgp_scene(str(tmp_path / "dgp"))
    assert dgp_main([js, str(tmp_path / "npz"), "--splits", "val", "--cameras", "CAMERA_01"]) == 0
    assert os.path.isfile(tmp_path / "npz" / "DDAD_video.json") and "wrote" in capsys.readouterr().out
    assert dgp_main([js, str(tmp_path / "npz"), "--splits", "train"]) == 2
    assert "has no 'train' split" in capsys.readouterr().err
