"""Behaviour of the MonSter++ training augmentation (monsterpp.data.augment)."""

import colorsys
import math

import cv2
import numpy as np
import pytest

from monsterpp.data import augment as A
from monsterpp.data.augment import (SparseStereoAugmentor, StereoAugmentor, build_augmentor, erase_right,
                                    resize_sparse)

NO_COLOR = dict(brightness=0.0, contrast=0.0, saturation_range=(1.0, 1.0), hue=0.0)


def _sample(h=60, w=100, seed=0, disp=None):
    rng = np.random.default_rng(seed)
    left = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    right = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    if disp is None:
        disp = np.broadcast_to(0.1 * np.arange(w, dtype=np.float32) + 3.0, (h, w)).copy()
    return {"left": left, "right": right, "disp": disp, "valid": np.ones((h, w), bool),
            "meta": {"name": "x", "index": 0}}


def _fixed_scale(cls, s, crop, **kw):
    e = math.log2(s)
    return cls(crop, min_scale=e, max_scale=e, stretch_prob=0.0, eraser_aug_prob=0.0, **NO_COLOR, **kw)


# --- spatial -------------------------------------------------------------------------------------

def test_dense_scale_multiplies_disparity_and_crop_matches():
    s, crop = 1.5, (48, 80)
    aug = _fixed_scale(StereoAugmentor, s, crop)
    smp = _sample()
    out = aug(smp, np.random.default_rng(3))
    info = out["meta"]["augment"]
    assert info["scale_x"] == pytest.approx(s) and info["scale_y"] == pytest.approx(s)
    y0, x0 = info["crop"]
    big = cv2.resize(smp["left"], None, fx=s, fy=s, interpolation=cv2.INTER_LINEAR)
    np.testing.assert_array_equal(out["left"], big[y0:y0 + crop[0], x0:x0 + crop[1]])
    assert out["left"].shape == (48, 80, 3) and out["disp"].shape == (48, 80)
    # disparity is a ramp d = 0.1 x + 3: after scaling by s it is s * d(source x) (bilinear is exact on a ramp)
    xs = np.arange(crop[1]) + x0
    src_x = (xs + 0.5) / s - 0.5
    expect = s * (0.1 * src_x + 3.0)
    inner = (src_x >= 0) & (src_x <= smp["left"].shape[1] - 1)
    assert out["valid"][:, inner].all()
    np.testing.assert_allclose(out["disp"][:, inner], np.broadcast_to(expect[inner], (48, inner.sum())), atol=1e-4)


def test_dense_constant_disparity_scaled_and_stretch_uses_horizontal_scale():
    aug = StereoAugmentor((40, 60), min_scale=0.3, max_scale=0.3, stretch_prob=1.0, eraser_aug_prob=0.0, **NO_COLOR)
    out = aug(_sample(disp=np.full((60, 100), 10.0, np.float32)), np.random.default_rng(0))
    sx, sy = out["meta"]["augment"]["scale_x"], out["meta"]["augment"]["scale_y"]
    assert sx != pytest.approx(sy)
    np.testing.assert_allclose(out["disp"][out["valid"]], 10.0 * sx, rtol=1e-5)


def test_dense_invalid_pixels_do_not_leak():
    smp = _sample()
    smp["disp"][20:23, 30:33] = np.inf
    smp["valid"][20:23, 30:33] = False
    aug = _fixed_scale(StereoAugmentor, 1.3, (56, 96))
    out = aug(smp, np.random.default_rng(1))
    assert np.isfinite(out["disp"]).all()
    assert (~out["valid"]).sum() >= 9
    assert (out["disp"][~out["valid"]] == 0).all()
    assert out["disp"][out["valid"]].max() < 0.1 * 100 * 1.3 + 3 * 1.3 + 1e-3


def test_dense_valid_drops_disparities_over_512():
    aug = _fixed_scale(StereoAugmentor, 1.5, (48, 80))
    out = aug(_sample(disp=np.full((60, 100), 400.0, np.float32)), np.random.default_rng(0))
    assert not out["valid"].any() and (out["disp"] == 0).all()


def test_sparse_scatter_keeps_points_and_values():
    rng = np.random.default_rng(0)
    h, w, s = 40, 50, 1.7
    valid = rng.random((h, w)) < 0.2
    disp = np.where(valid, rng.uniform(1, 50, (h, w)), 0).astype(np.float32)
    h1, w1 = int(round(h * s)), int(round(w * s))
    vals, nv = resize_sparse({"disp": disp}, valid, s, s, (h1, w1))
    ys, xs = np.nonzero(valid)
    xx = np.rint((xs + 0.5) * s - 0.5).astype(int)
    yy = np.rint((ys + 0.5) * s - 0.5).astype(int)
    keep = (xx < w1) & (yy < h1)
    np.testing.assert_allclose(vals["disp"][yy[keep], xx[keep]], disp[ys[keep], xs[keep]] * s, rtol=1e-6)
    assert nv.sum() == keep.sum()                   # upscaling: one output point per input point
    assert (vals["disp"][~nv] == 0).all()           # nothing interpolated in between


def test_sparse_augmentor_scatters_and_masks_follow():
    rng = np.random.default_rng(5)
    h, w = 60, 100
    smp = _sample(h, w)
    valid = rng.random((h, w)) < 0.3
    smp["valid"] = valid
    smp["disp"] = np.where(valid, rng.uniform(1, 60, (h, w)), 0).astype(np.float32)
    smp["nocc"] = valid & (rng.random((h, w)) < 0.5)
    aug = _fixed_scale(SparseStereoAugmentor, 1.5, (50, 90), spatial_aug_prob=1.0)
    out = aug(smp, np.random.default_rng(2))
    assert out["meta"]["augment"]["scale_x"] == pytest.approx(1.5)
    assert out["valid"].mean() < 0.3 * 0.6           # points scattered, not interpolated (~0.3 / 1.5^2)
    assert (out["disp"][~out["valid"]] == 0).all()
    assert not (out["nocc"] & ~out["valid"]).any()
    src = np.sort(smp["disp"][valid] * np.float32(1.5))
    got = out["disp"][out["valid"]]
    pos = np.clip(np.searchsorted(src, got), 1, len(src) - 1)
    nearest = np.minimum(np.abs(src[pos] - got), np.abs(src[pos - 1] - got))
    assert nearest.max() < 1e-4                      # every GT value is an input value times s


def test_sparse_crop_when_no_rescale_is_a_plain_crop():
    aug = SparseStereoAugmentor((50, 90), spatial_aug_prob=0.0, eraser_aug_prob=0.0, **NO_COLOR)
    smp = _sample()
    out = aug(smp, np.random.default_rng(0))
    y0, x0 = out["meta"]["augment"]["crop"]
    np.testing.assert_array_equal(out["disp"], smp["disp"][y0:y0 + 50, x0:x0 + 90])
    np.testing.assert_array_equal(out["right"], smp["right"][y0:y0 + 50, x0:x0 + 90])


def test_yjitter_moves_only_the_right_view():
    smp = _sample(40, 70)
    aug = StereoAugmentor((30, 50), yjitter=True, spatial_aug_prob=0.0, eraser_aug_prob=0.0, **NO_COLOR)
    shifts = set()
    for seed in range(30):
        out = aug(smp, np.random.default_rng(seed))
        info = out["meta"]["augment"]
        (y0, x0), y1 = info["crop"], info["right_y"]
        assert abs(y1 - y0) <= 2
        np.testing.assert_array_equal(out["left"], smp["left"][y0:y0 + 30, x0:x0 + 50])
        np.testing.assert_array_equal(out["disp"], smp["disp"][y0:y0 + 30, x0:x0 + 50])
        np.testing.assert_array_equal(out["right"], smp["right"][y1:y1 + 30, x0:x0 + 50])
        shifts.add(y1 - y0)
    assert len(shifts) >= 3


def test_pad_when_crop_plus_jitter_margin_does_not_fit():
    smp = _sample(32, 70)
    aug = StereoAugmentor((30, 50), yjitter=True, spatial_aug_prob=0.0, eraser_aug_prob=0.0, **NO_COLOR)
    out = aug(smp, np.random.default_rng(0))
    assert out["left"].shape == (30, 50, 3)
    assert out["meta"]["augment"]["padded"] == (3, 0)


def test_flips():
    smp = _sample()
    smp["disp_right"] = smp["disp"] + 1
    smp["valid_right"] = smp["valid"].copy()
    aug = StereoAugmentor((60, 100), do_flip="h", h_flip_prob=1.0, spatial_aug_prob=0.0, eraser_aug_prob=0.0,
                          scale_margin=0, **NO_COLOR)
    out = aug(smp, np.random.default_rng(0))
    np.testing.assert_array_equal(out["left"], smp["right"][:, ::-1])
    np.testing.assert_array_equal(out["right"], smp["left"][:, ::-1])
    np.testing.assert_array_equal(out["disp"], smp["disp_right"][:, ::-1])
    del smp["disp_right"], smp["valid_right"]
    with pytest.raises(ValueError, match="right-view GT"):
        aug(smp, np.random.default_rng(0))
    keep = StereoAugmentor((60, 100), do_flip="h", h_flip_prob=1.0, hflip_gt="keep", spatial_aug_prob=0.0,
                           eraser_aug_prob=0.0, **NO_COLOR)
    np.testing.assert_array_equal(keep(smp, np.random.default_rng(0))["disp"], smp["disp"])
    v = StereoAugmentor((60, 100), do_flip="v", v_flip_prob=1.0, spatial_aug_prob=0.0, eraser_aug_prob=0.0,
                        **NO_COLOR)
    out = v(smp, np.random.default_rng(0))
    np.testing.assert_array_equal(out["left"], smp["left"][::-1])
    np.testing.assert_array_equal(out["disp"], smp["disp"][::-1])
    with pytest.raises(ValueError):
        StereoAugmentor((10, 10), do_flip="hf")


# --- photometric ---------------------------------------------------------------------------------

def test_eraser_changes_only_right_with_mean_colour():
    smp = _sample()
    out, boxes = erase_right(smp["right"], np.random.default_rng(0), prob=1.0)
    assert 1 <= len(boxes) <= 2
    mean = smp["right"].reshape(-1, 3).mean(0).astype(np.uint8)
    changed = (out != smp["right"]).any(-1)
    assert changed.any() and (out[changed] == mean).all()
    mask = np.zeros(changed.shape, bool)
    for y0, x0, dy, dx in boxes:
        assert 50 <= dy < 100 and 50 <= dx < 100
        mask[y0:y0 + dy, x0:x0 + dx] = True
    assert not (changed & ~mask).any()
    aug = StereoAugmentor((60, 100), eraser_aug_prob=1.0, spatial_aug_prob=0.0, scale_margin=0, **NO_COLOR)
    res = aug(smp, np.random.default_rng(1))
    np.testing.assert_array_equal(res["left"], smp["left"])
    assert (res["right"] != smp["right"]).any()


def test_colour_ops():
    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (20, 30, 3), dtype=np.uint8)
    gray = A.adjust_saturation(img, 0.0)
    assert (gray[..., 0] == gray[..., 1]).all() and (gray[..., 1] == gray[..., 2]).all()
    np.testing.assert_array_equal(A.adjust_saturation(img, 1.0), img)
    np.testing.assert_array_equal(A.adjust_brightness(img, 0.5), np.rint(img * 0.5).astype(np.uint8))
    c0 = A.adjust_contrast(img, 0.0)
    assert len(np.unique(c0)) == 1
    red = np.zeros((1, 1, 3), np.uint8)
    red[..., 0] = 255
    np.testing.assert_array_equal(A.adjust_hue(red, 1 / 3)[0, 0], [0, 255, 0])
    np.testing.assert_array_equal(A.adjust_gamma(img, 2.0, 1.0), np.rint(255 * (img / 255.0) ** 2).astype(np.uint8))
    x = rng.random((40, 3))
    ref = np.array([colorsys.rgb_to_hsv(*p) for p in x])
    np.testing.assert_allclose(A.rgb_to_hsv(x), ref, atol=1e-9)
    np.testing.assert_allclose(A.hsv_to_rgb(ref), x, atol=1e-9)


def test_symmetric_vs_asymmetric_jitter():
    smp = _sample()
    smp["right"] = smp["left"].copy()
    sym = StereoAugmentor((60, 100), asymmetric_color_aug_prob=0.0, eraser_aug_prob=0.0, spatial_aug_prob=0.0,
                          scale_margin=0)
    for seed in range(5):
        out = sym(smp, np.random.default_rng(seed))
        np.testing.assert_array_equal(out["left"], out["right"])
    asym = StereoAugmentor((60, 100), asymmetric_color_aug_prob=1.0, eraser_aug_prob=0.0, spatial_aug_prob=0.0,
                           scale_margin=0)
    out = asym(smp, np.random.default_rng(0))
    assert out["meta"]["augment"]["asymmetric"] and (out["left"] != out["right"]).any()
    sp = SparseStereoAugmentor((60, 100), eraser_aug_prob=0.0, spatial_aug_prob=0.0, scale_margin=0)
    for seed in range(5):  # sparse recipe never jitters asymmetrically
        out = sp(smp, np.random.default_rng(seed))
        np.testing.assert_array_equal(out["left"], out["right"])


def test_jitter_ranges():
    cj = A.ColorJitter(0.4, 0.4, (0.0, 1.4), 0.5 / 3.14, (0.8, 1.2, 0.9, 1.1))
    g = np.random.default_rng(0)
    ps = [cj.sample_params(g) for _ in range(300)]
    b = np.array([p["brightness"] for p in ps])
    s = np.array([p["saturation"] for p in ps])
    hue = np.array([p["hue"] for p in ps])
    gam = np.array([p["gamma"] for p in ps])
    assert b.min() >= 0.6 and b.max() <= 1.4 and b.max() - b.min() > 0.7
    assert s.min() >= 0.0 and s.max() <= 1.4 and s.min() < 0.1
    assert np.abs(hue).max() <= 0.5 / 3.14
    assert gam.min() >= 0.8 and gam.max() <= 1.2
    assert len({tuple(p["order"]) for p in ps}) > 10


# --- determinism, config, integration ---------------------------------------------------------------

def test_determinism_and_seed_dependence():
    aug = StereoAugmentor((40, 64), yjitter=True)
    smp = _sample()
    a = aug(smp, np.random.default_rng(7))
    b = aug(smp, np.random.default_rng(7))
    c = aug(smp, np.random.default_rng(8))
    for k in ("left", "right", "disp", "valid"):
        np.testing.assert_array_equal(a[k], b[k])
    assert any((a[k] != c[k]).any() for k in ("left", "right", "disp"))
    assert aug(smp)["left"].shape == (40, 64, 3)      # rng=None uses the module default
    seeded = A.SeededAugment(aug, seed=3)
    np.testing.assert_array_equal(seeded(smp)["left"], seeded(smp)["left"])
    seeded.set_epoch(1)
    assert (seeded(smp)["left"] != A.SeededAugment(aug, seed=3)(smp)["left"]).any()


def test_input_not_modified():
    smp = _sample()
    copy = {k: v.copy() for k, v in smp.items() if isinstance(v, np.ndarray)}
    StereoAugmentor((40, 64), eraser_aug_prob=1.0)(smp, np.random.default_rng(0))
    for k, v in copy.items():
        np.testing.assert_array_equal(smp[k], v)


def test_build_augmentor_from_official_keys():
    yaml_cfg = {"image_size": [320, 736], "spatial_scale": [-0.2, 0.4], "saturation_range": [0.0, 1.4],
                "do_flip": False, "noyjitter": True}
    aug = build_augmentor(yaml_cfg)
    assert type(aug) is StereoAugmentor and aug.crop_size == (320, 736)
    assert (aug.min_scale, aug.max_scale, aug.yjitter, aug.do_flip) == (-0.2, 0.4, False, False)
    assert aug.saturation_range == (0.0, 1.4)
    aug = build_augmentor({"crop_size": [64, 96], "min_scale": 0, "max_scale": 0.2, "yjitter": True,
                           "gamma": [0.9, 1.1, 1, 1], "sparse": True})
    assert isinstance(aug, SparseStereoAugmentor) and aug.yjitter and aug.photo.gamma == (0.9, 1.1, 1.0, 1.0)
    assert aug.brightness == 0.3 and aug.spatial_aug_prob == 0.8
    k = build_augmentor("kitti", sparse=True)
    assert isinstance(k, SparseStereoAugmentor) and k.crop_size == (320, 736)
    assert build_augmentor("rt_middlebury").crop_size == (352, 896)
    with pytest.raises(ValueError, match="unknown augmentation keys"):
        build_augmentor({"crop_size": [8, 8], "lr": 1e-4})
    assert build_augmentor({"crop_size": [8, 8], "lr": 1e-4}, ignore_unknown=True).crop_size == (8, 8)
    with pytest.raises(ValueError):
        build_augmentor("nope")


def test_plugs_into_torch_adapter():
    from monsterpp.data.datasets import TorchStereoDataset

    data = [_sample(seed=i) for i in range(2)]
    t = TorchStereoDataset(data, transform=build_augmentor({"crop_size": [32, 48]}))
    item = t[1]
    assert tuple(item["left"].shape) == (3, 32, 48) and tuple(item["disp"].shape) == (1, 32, 48)
    assert tuple(item["valid"].shape) == (32, 48)
