"""Procedural scenes (monsterpp.data.scenes): exact geometry, photo-consistency, occlusions, datasets."""


import numpy as np
import pytest

from monsterpp.data.scenes import (Camera, Plane, Shape, StereoScene, SyntheticStereo, random_texture,
                                   render_multiview_scene, render_stereo_pair)


def _tex(seed=1, **kw):
    return random_texture(np.random.default_rng(seed), **kw)


def test_fronto_parallel_disparity_is_fB_over_Z():
    f, b, z = 300.0, 0.5, 12.5
    sc = StereoScene([Plane.fronto_parallel(z, _tex())], height=32, width=64, focal=f, baseline=b)
    r = sc.render_pair()
    assert r["valid"].all()
    np.testing.assert_array_equal(r["disp"], np.float32(f * b / z))
    np.testing.assert_allclose(r["depth"], z)
    d = f * b / z   # 12: left pixels with x - d < -0.5 leave the right image
    expect_occ = np.broadcast_to(np.arange(64) - d < -0.5, (32, 64))
    np.testing.assert_array_equal(r["occ"], expect_occ)
    np.testing.assert_array_equal(r["nocc"], ~expect_occ)


def test_integer_disparity_shift_reproduces_left_exactly():
    sc = StereoScene([Plane.fronto_parallel(10.0, _tex(3))], height=24, width=80, focal=200.0, baseline=0.5)
    r = sc.render_pair()                       # d = 10 px
    np.testing.assert_allclose(r["right_f"][:, :-10], r["left_f"][:, 10:], atol=1e-3)
    assert np.abs(r["right"][:, :-10].astype(int) - r["left"][:, 10:]).max() <= 1


def test_two_plane_occlusion_mask():
    h, w = 60, 120
    sc = StereoScene([], height=h, width=w, focal=240.0, baseline=1.0)
    bg = sc.plane_from_disparity(4.0, 0.0, 0.0, texture=_tex(1))
    # foreground rectangle of disparity 12 covering pixel columns 45..75 and rows 20..40
    fg = sc.plane_from_disparity(12.0, 60.0, 30.0, texture=_tex(2), shape_px=Shape("rect", 15.5, 10.5))
    sc.surfaces += [bg, fg]
    r = sc.render_pair()
    ys, xs = np.mgrid[0:h, 0:w]
    in_fg = (np.abs(xs - 60) <= 15.5) & (np.abs(ys - 30) <= 10.5)
    np.testing.assert_allclose(r["disp"], np.where(in_fg, 12.0, 4.0), atol=1e-4)
    # background pixel x is hidden when x - 4 falls on the foreground's right-view columns 33..63
    hidden = ~in_fg & (np.abs(ys - 30) <= 10.5) & (np.abs(xs - 4 - 48) <= 15.5)
    out_of_frame = np.where(in_fg, xs - 12, xs - 4) < -0.5
    expect = hidden | out_of_frame
    assert hidden.sum() == 21 * 8            # the 8 columns 37..44 left of the object
    np.testing.assert_array_equal(r["occ"], expect)


def test_slanted_plane_has_linear_disparity():
    sc = StereoScene([], height=40, width=90, focal=150.0, baseline=1.0)
    sc.surfaces.append(sc.plane_from_disparity(20.0, 30.0, 10.0, gx=0.05, gy=-0.1, texture=_tex()))
    r = sc.render_pair()
    ys, xs = np.mgrid[0:40, 0:90]
    np.testing.assert_allclose(r["disp"], 20.0 + 0.05 * (xs - 30) - 0.1 * (ys - 10), atol=1e-4)


def test_random_pair_photo_consistent_and_in_range():
    r = render_stereo_pair(96, 192, seed=11, max_disp=40.0, return_scene=True)
    sc, d = r["scene"], r["disp"]
    assert r["left"].dtype == np.uint8 and r["left"].shape == (96, 192, 3) and r["disp"].dtype == np.float32
    assert r["valid"].all() and d.min() > 0 and d.max() <= 40.0 + 1e-4
    assert 0 < r["occ"].mean() < 0.5 and (r["nocc"] == ~r["occ"]).all()
    ys, xs = np.nonzero(r["nocc"])
    lf = sc.shade_view("left", xs, ys)
    rf = sc.shade_view("right", xs - d[ys, xs].astype(np.float64), ys)
    assert np.abs(lf - rf).max() < 1e-2               # same surface point, same colour
    # occluded pixels: the right view at x - d sees something else (nearer)
    yo, xo = np.nonzero(r["occ"] & (np.arange(192)[None] - d > 2))
    if len(yo):
        cam = sc.right_camera
        depth_r, _, _, _ = sc.cast(cam, xo - d[yo, xo].astype(np.float64), yo)
        assert (depth_r < r["depth"][yo, xo] * (1 - 1e-6)).all()
    # textured: neighbouring pixels differ, images are not flat
    assert r["left"].std() > 10 and np.abs(np.diff(r["left"].astype(int), axis=1)).mean() > 1


def test_determinism():
    a = render_stereo_pair(256, 512, seed=4)
    b = render_stereo_pair(256, 512, seed=4)
    c = render_stereo_pair(256, 512, seed=5)
    for k in ("left", "right", "disp", "occ"):
        np.testing.assert_array_equal(a[k], b[k])
    assert (a["left"] != c["left"]).any()


def test_low_texture_regions():
    flat = _tex(0, low_texture=True)
    rich = _tex(0)
    u, v = np.meshgrid(np.arange(64.0), np.arange(64.0))
    assert flat(u, v).std(axis=(0, 1)).max() < 6 < rich(u, v).std(axis=(0, 1)).max()


def test_multiview_reprojection_consistent():
    n, h, w = 3, 60, 80
    r = render_multiview_scene(n, h, w, seed=2, return_scene=True)
    assert r["images"].shape == (n, h, w, 3) and r["images"].dtype == np.uint8
    assert r["depths"].shape == (n, h, w) and r["K"].shape == (n, 3, 3) and r["poses"].shape == (n, 4, 4)
    for p in r["poses"]:
        np.testing.assert_allclose(p[:3, :3] @ p[:3, :3].T, np.eye(3), atol=1e-5)
    assert not np.allclose(r["poses"][0], r["poses"][1])
    assert r["valid"].mean() > 0.9 and (r["depths"][r["valid"]] > 0).all()
    scene = r["scene"]
    # lift view-0 pixels with depth 0 and pose 0, project into view 1 with the returned K / pose
    ys, xs = np.nonzero(r["valid"][0])
    z = r["depths"][0][ys, xs].astype(np.float64)
    k0, k1 = r["K"][0].astype(np.float64), r["K"][1].astype(np.float64)
    p0, p1 = r["poses"][0].astype(np.float64), r["poses"][1].astype(np.float64)
    cam_pts = (np.stack([xs, ys, np.ones_like(xs)], 1) @ np.linalg.inv(k0).T) * z[:, None]
    world = (cam_pts - p0[:3, 3]) @ p0[:3, :3]
    c1 = world @ p1[:3, :3].T + p1[:3, 3]
    pix = c1 @ k1.T
    x1, y1, z1 = pix[:, 0] / pix[:, 2], pix[:, 1] / pix[:, 2], c1[:, 2]
    inside = (z1 > 0) & (x1 >= 0) & (x1 <= w - 1) & (y1 >= 0) & (y1 <= h - 1)
    cam1 = Camera(k1, p1[:3, :3], p1[:3, 3])
    depth1, _, _, _ = scene.cast(cam1, x1[inside], y1[inside])
    visible = np.abs(depth1 - z1[inside]) < 1e-3 * z1[inside]
    assert visible.mean() > 0.5                      # most of view 0 is seen by view 1
    col0 = r["images"][0][ys, xs][inside][visible].astype(np.float64)
    col1 = scene.shade_at(cam1, x1[inside][visible], y1[inside][visible])
    assert np.abs(col0 - col1).max() <= 1.5          # same texture value (uint8 rounding + float32 poses)
    # and the depth map of view 1 agrees where the reprojection lands near a pixel centre
    xi, yi = np.rint(x1[inside][visible]).astype(int), np.rint(y1[inside][visible]).astype(int)
    near = (np.abs(x1[inside][visible] - xi) < 0.05) & (np.abs(y1[inside][visible] - yi) < 0.05)
    if near.any():
        np.testing.assert_allclose(r["depths"][1][yi[near], xi[near]], z1[inside][visible][near], rtol=0.05)


def test_synthetic_dataset_interface_and_registry():
    from monsterpp.data.datasets import DATASETS, TorchStereoDataset, build_dataset

    ds = SyntheticStereo(length=3, height=48, width=96, seed=7, max_disp=24.0)
    s = ds[1]
    assert set(s) >= {"left", "right", "disp", "valid", "nocc", "occ", "meta"}
    assert s["left"].shape == (48, 96, 3) and s["valid"].dtype == bool and s["disp"].dtype == np.float32
    assert s["meta"]["dataset"] == "synthetic" and s["meta"]["index"] == 1
    np.testing.assert_array_equal(ds[1]["left"], s["left"])
    assert (ds[0]["left"] != s["left"]).any()
    with pytest.raises(IndexError):
        ds[3]
    assert "synthetic" in DATASETS
    reg = build_dataset("synthetic", "", length=3, height=48, width=96, seed=7, max_disp=24.0)
    np.testing.assert_array_equal(reg[1]["disp"], s["disp"])
    mix = ds * 2 + reg
    assert len(mix) == 9
    sp = SyntheticStereo(length=2, height=48, width=96, sparse_fraction=0.2)
    assert sp.sparse and 0.1 < sp[0]["valid"].mean() < 0.3 and (sp[0]["disp"][~sp[0]["valid"]] == 0).all()
    item = TorchStereoDataset(ds)[0]
    assert tuple(item["left"].shape) == (3, 48, 96)
