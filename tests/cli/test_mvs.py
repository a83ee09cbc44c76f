"""``monsterpp mvs`` end to end on generated scenes written as COLMAP / MVSNet files.

The depth comes from :class:`monsterpp.mvs.synthetic.SceneOracle` (the true depth, ray-cast at the
working resolution with the working intrinsics), so every output can be checked exactly: depth
maps, 16-bit PNGs, the cam.txt of the working size, per-view PLYs and the fused cloud, which must lie
on the true surfaces.
"""

from __future__ import annotations

import importlib.util
import os
import shutil

import numpy as np
import pytest
import torch
from PIL import Image

import _support.mvs as H
from monsterpp import methods as P
from monsterpp.cli import main
from monsterpp.data import cameras as C
from monsterpp.data.scenes import Camera
from monsterpp.io.formats import read_pfm, write_image
from monsterpp.mvs.outputs import read_depth_png
from monsterpp.mvs.synthetic import SceneOracle, surface_distance, write_synthetic_colmap

N, HGT, WID, SEED = 4, 70, 100, 2          # 100x70 -> working size 96x64 (multiples of 32)


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    root = str(tmp_path_factory.mktemp("scene"))
    info = write_synthetic_colmap(root, N, HGT, WID, seed=SEED)
    info["oracle"] = SceneOracle(N, HGT, WID, seed=SEED)
    return info


@pytest.fixture
def oracle(scene):
    P.MVS_METHODS.register("oracle", lambda o: scene["oracle"])
    yield scene["oracle"]
    P.MVS_METHODS.unregister("oracle")


def _truth(oracle, K, pose, h, w):
    ys, xs = np.mgrid[0:h, 0:w]
    d = oracle.scene.cast(Camera(K, pose[:3, :3], pose[:3, 3]), xs, ys)[0].reshape(h, w)
    return np.where(np.isfinite(d), d, 0.0)


def _run(capsys, argv, load=None):
    rc = main(["mvs", "--no-progress"] + argv, load_model=load)
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def test_colmap_scene_end_to_end_and_fused_cloud_on_true_surfaces(scene, oracle, tmp_path, capsys):
    out = str(tmp_path / "out")
    rc, stdout, err = _run(capsys, ["--colmap", scene["colmap"], "--images", scene["images"], "--method", "oracle",
                                    "--num-views", "3", "--out", out, "--fuse"])
    assert rc == 0, err
    model = C.read_colmap_model(scene["colmap"])
    views = C.colmap_views(model)
    for v in views:
        stem = os.path.join(out, v.name[:-4])
        depth = read_pfm(stem + ".pfm")
        assert depth.shape == (64, 96)                                      # working size, not 70x100
        cam = C.read_cam_txt(os.path.join(out, "cams", v.name[:-4] + "_cam.txt"))
        np.testing.assert_allclose(cam.K, C.resize_intrinsics(v.K, 96 / 100, 64 / 70), atol=1e-12)
        np.testing.assert_allclose(cam.pose, v.pose, atol=1e-12)
        lo, hi = cam.depth_range()
        assert (lo, hi) == pytest.approx(C.depth_range_from_points(model, v))
        # the depth is the oracle's at the working camera: re-project and compare with the scene
        np.testing.assert_allclose(depth, _truth(oracle, cam.K, v.pose, 64, 96), rtol=1e-6)
        png = read_depth_png(stem + ".png")
        np.testing.assert_allclose(png, np.clip(np.rint(depth.astype(np.float64) * 1000), 1, 65535) / 1000, atol=1e-6)
        assert np.asarray(Image.open(stem + "_conf.png")).max() == 255
        assert np.asarray(Image.open(stem + "_color.png")).shape == (64, 96, 3)
        pts = H.ply_points(stem + ".ply")
        assert len(pts) == int((depth > 0).sum())
        assert np.median(surface_distance(oracle.scene, pts)) < 1e-5       # float32 rounding only
    fused = H.ply_points(os.path.join(out, "fused.ply"))
    dist = surface_distance(oracle.scene, fused)
    assert len(fused) > 0.2 * N * 64 * 96
    assert np.median(dist) < 1e-3 and np.percentile(dist, 99) < 0.02       # scene spans ~10 units
    assert "fused" in stdout and "sources" in err


def test_binary_model_ref_subset_and_depth_range(scene, oracle, tmp_path, capsys):
    model = C.read_colmap_model(scene["colmap"])
    C.write_colmap_model(str(tmp_path / "bin"), model, binary=True)
    out = str(tmp_path / "out")
    rc, _, err = _run(capsys, ["--colmap", str(tmp_path / "bin"), "--images", scene["images"], "--method", "oracle",
                               "--ref", "001", "--ref", "002.png", "--num-views", "2", "--depth-range", "1.5", "12",
                               "--out", out, "--no-ply", "--no-color"])
    assert rc == 0, err
    assert sorted(os.listdir(out)) == ["001.pfm", "001.png", "001_conf.pfm", "001_conf.png", "002.pfm", "002.png",
                                       "002_conf.pfm", "002_conf.png", "cams"]
    assert C.read_cam_txt(os.path.join(out, "cams", "001_cam.txt")).depth_range() == (1.5, 12.0)
    assert err.count("sources") == 2 and err.count("visible") == 2          # one source each


def test_mvsnet_folder_with_pair_txt(scene, oracle, tmp_path, capsys):
    root = tmp_path / "scan"
    (root / "images").mkdir(parents=True)
    (root / "cams").mkdir()
    views = C.colmap_views(C.read_colmap_model(scene["colmap"]))
    for i, v in enumerate(views):
        shutil.copy(os.path.join(scene["images"], v.name), root / "images" / f"{i:08d}.png")
        C.write_cam_txt(root / "cams" / C.cam_file_name(i), v.pose, v.K, (1.5, 0.1, 128, 12.0))
    C.write_pair_txt(root / "pair.txt", {0: [(3, 1.0), (1, 0.5)], 1: [(2, 1.0)], 2: [(1, 1.0)], 3: [(2, 1.0)]})
    out = str(tmp_path / "out")
    rc, _, err = _run(capsys, ["--cams", str(root / "cams"), "--images", str(root / "images"), "--method", "oracle",
                               "--ref", "00000000", "--num-views", "3", "--out", out])
    assert rc == 0, err
    line = next(ln for ln in err.splitlines() if ln.startswith("monsterpp: 00000000.png"))
    assert line.index("00000003.png") < line.index("00000001.png")          # pair.txt's order, best first
    assert "depth 1.5..12" in line
    depth = read_pfm(os.path.join(out, "00000000.pfm"))
    assert depth.shape == (64, 96) and (depth > 0).mean() > 0.99


def test_model_path_through_the_contract(scene, tmp_path, capsys):
    fake = H.ContractModel(scene["oracle"])
    weights = tmp_path / "mvs.safetensors"
    weights.write_bytes(b"stand-in")
    out = str(tmp_path / "out")
    rc, _, err = _run(capsys, ["--colmap", scene["colmap"], "--images", scene["images"], "--weights", str(weights),
                               "--ref", "000", "--iters", "7", "--num-views", "3", "--out", out, "--device", "cpu"],
                      load=lambda path, device="cpu", **kw: fake)
    assert rc == 0, err
    (call,) = fake.calls
    assert call["shape"] == (1, 3, 3, 64, 96) and call["iters"] == 7 and call["test_mode"] and call["return_confidence"]
    assert read_pfm(os.path.join(out, "000.pfm")).shape == (64, 96)
    # a stereo checkpoint is named, not run
    rc, _, err = _run(capsys, ["--colmap", scene["colmap"], "--images", scene["images"], "--weights", str(weights),
                               "--out", out], load=lambda path, device="cpu", **kw: H.StereoLike())
    assert rc == 2 and "holds a stereo model" in err and "monsterpp predict" in err


def test_planesweep_method(scene, tmp_path, capsys):
    """The CLI's --method planesweep is plane_sweep_depth on the harness's inputs (its accuracy is the
    baseline's own test); without the baseline installed, the error says so."""
    out = str(tmp_path / "out")
    argv = ["--colmap", scene["colmap"], "--images", scene["images"], "--method", "planesweep", "--ref", "001",
            "--num-views", "3", "--num-depths", "24", "--max-dim", "60", "--out", out]
    if importlib.util.find_spec("monsterpp.volume.planesweep") is None:
        rc, _, err = _run(capsys, argv)
        assert rc == 2 and "needs monsterpp.volume.planesweep" in err
        return
    rc, _, err = _run(capsys, argv)
    assert rc == 0, err
    depth = read_pfm(os.path.join(out, "001.pfm"))
    assert depth.shape == (42, 60)                  # any size for the baseline: 100x70 scaled to 60 wide, no rounding
    from monsterpp.mvs.pipeline import predict_depth, prepare_input
    from monsterpp.mvs.scene import load_colmap_scene
    import re
    sc = load_colmap_scene(scene["colmap"], scene["images"])
    line = next(ln for ln in err.splitlines() if ln.startswith("monsterpp: 001.png"))
    srcs = [sc.index(n) for n in re.findall(r"(\d{3}\.png) \(", line)]
    inp = prepare_input(sc.image_paths, sc.views, sc.index("001"), srcs, sc.depth_range(sc.index("001")), 1, 60)
    want, _ = predict_depth(P.PlaneSweepPredictor("cpu", 24), inp)
    np.testing.assert_allclose(depth, want, rtol=1e-6)


def _toy_colmap(root, src_poses, size=(64, 48)):
    """A reference at the origin looking down +z and sources with the given poses, textured images."""
    w, h = size
    K = np.array([[50.0, 0, (w - 1) / 2], [0, 50, (h - 1) / 2], [0, 0, 1]])
    views = [C.View("ref.png", K, np.eye(4), w, h)] + [C.View(f"s{i}.png", K, p, w, h) for i, p in enumerate(src_poses)]
    os.makedirs(os.path.join(root, "images"), exist_ok=True)
    rng = np.random.default_rng(0)
    for v in views:
        write_image(os.path.join(root, "images", v.name), rng.integers(0, 255, (h, w, 3), dtype=np.uint8))
    C.write_colmap_model(os.path.join(root, "sparse"), C.colmap_model_from_views(views))
    return os.path.join(root, "sparse"), os.path.join(root, "images")


def _pose(R, center):
    p = np.eye(4)
    p[:3, :3], p[:3, 3] = R, -R @ np.asarray(center, float)
    return p


FLIP = np.diag([-1.0, 1.0, -1.0])   # 180 degrees about y: looking down -z


@pytest.fixture
def const_method():
    P.MVS_METHODS.register("const", lambda o: (lambda im, K, Pz, r: (torch.full_like(im[:, 0, :1], 3.0),
                                                                  torch.ones_like(im[:, 0, :1]))))
    yield
    P.MVS_METHODS.unregister("const")


def test_sources_behind_the_reference_are_named(tmp_path, capsys, const_method):
    sparse, images = _toy_colmap(str(tmp_path), [_pose(FLIP, [0.3, 0, -2]), _pose(FLIP, [-0.3, 0, -2])])
    rc, _, err = _run(capsys, ["--colmap", sparse, "--images", images, "--method", "const", "--ref", "ref",
                               "--depth-range", "1", "10", "--out", str(tmp_path / "o")])
    # pose-based selection already finds no overlap: neither source sees the reference's frustum
    assert rc == 2 and "ref.png: no other view shares any part of its view" in err
    # named sources (a pair.txt-like explicit choice) reach the homography check, which names each
    from monsterpp.mvs.pipeline import prepare_input
    from monsterpp.mvs.scene import load_colmap_scene
    sc = load_colmap_scene(sparse, images)
    with pytest.raises(Exception, match="no source view sees any point in front of it between depth 1 and 10: "
                                        "s0.png \\(what the reference sees is behind this camera\\)"):
        prepare_input(sc.image_paths, sc.views, 0, [1, 2], (1.0, 10.0))
    # one good source among blind ones: the blind one is dropped and reported
    sparse, images = _toy_colmap(str(tmp_path / "b"), [_pose(np.eye(3), [0.3, 0, 0]), _pose(FLIP, [0, 0, -2])])
    sc = load_colmap_scene(sparse, images)
    inp = prepare_input(sc.image_paths, sc.views, 0, [1, 2], (1.0, 10.0))
    assert inp.sources == [1] and [j for j, _ in inp.dropped] == [2] and inp.images.shape == (2, 64, 64, 3)


@pytest.mark.parametrize("case,match", [
    ("missing", "1 of the 3 images that .* lists are missing from"),
    ("size", "s0.png is 32x48, but .* says its camera is 64x48"),
    ("zero", "depth range 0 .. 5 is not positive"),
    ("reversed", "depth range 5 .. 1 is empty or reversed"),
    ("distorted", "camera 1 is SIMPLE_RADIAL.*colmap image_undistorter"),
    ("badref", "--ref nope: no such image"),
    ("nomethod", "no method: pass --weights PATH"),
    ("fuseone", "--fuse merges several reference views"),
    ("nodepth", "no depth range for ref.png"),
])
def test_bad_input_is_named(tmp_path, capsys, const_method, monkeypatch, case, match):
    monkeypatch.delenv("MONSTERPP_WEIGHTS", raising=False)
    sparse, images = _toy_colmap(str(tmp_path), [_pose(np.eye(3), [0.3, 0, 0]), _pose(np.eye(3), [-0.3, 0, 0])])
    argv = ["--colmap", sparse, "--images", images, "--method", "const", "--out", str(tmp_path / "o"),
            "--depth-range", "1", "10"]
    if case == "missing":
        os.remove(os.path.join(images, "s1.png"))
    elif case == "size":
        write_image(os.path.join(images, "s0.png"), np.zeros((48, 32, 3), np.uint8))
    elif case in ("zero", "reversed"):
        argv[-2:] = ["0", "5"] if case == "zero" else ["5", "1"]
    elif case == "distorted":
        with open(os.path.join(sparse, "cameras.txt"), "w") as f:
            f.write("1 SIMPLE_RADIAL 64 48 50 32 24 0.01\n")
    elif case == "badref":
        argv += ["--ref", "nope"]
    elif case == "nomethod":
        argv.remove("--method")
        argv.remove("const")
    elif case == "fuseone":
        argv += ["--ref", "ref", "--fuse"]
    elif case == "nodepth":
        argv = argv[:-3]
    rc, _, err = _run(capsys, argv)
    assert rc == 2
    assert err.startswith("monsterpp: error: ") and len(err.strip().splitlines()) == 1
    import re
    assert re.search(match, err), err


def test_a_method_returning_the_wrong_shape_is_named(tmp_path, capsys):
    P.MVS_METHODS.register("small", lambda o: (lambda im, K, Pz, r: (torch.ones(1, 1, 8, 8), torch.ones(1, 1, 8, 8))))
    try:
        sparse, images = _toy_colmap(str(tmp_path), [_pose(np.eye(3), [0.3, 0, 0])])
        rc, _, err = _run(capsys, ["--colmap", sparse, "--images", images, "--method", "small", "--depth-range", "1",
                                   "10", "--out", str(tmp_path / "o")])
    finally:
        P.MVS_METHODS.unregister("small")
    assert rc == 2 and "returned depth of shape (1, 1, 8, 8) for views of 64x64" in err
