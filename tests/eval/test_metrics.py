"""Metrics against values computed by hand for each benchmark's definition."""

from __future__ import annotations

import math

import numpy as np
import pytest

from monsterpp.eval import metrics as M

INF = np.inf


def _two_images():
    """Image A: 2x2, one pixel off by 4 px (at d=10, so also a D1 outlier). Image B: 2x8, exact."""
    gt_a = np.full((2, 2), 10.0)
    pr_a = gt_a.copy()
    pr_a[0, 0] = 14.0
    gt_b = np.full((2, 8), 10.0)
    return (pr_a, gt_a), (gt_b.copy(), gt_b)


def test_basic_functions():
    gt = np.array([[1.0, 2.0, 3.0, 4.0]])
    pr = np.array([[1.0, 3.0, 3.0, 8.0]])  # errors 0, 1, 0, 4
    v = np.ones_like(gt, bool)
    assert M.end_point_error(pr, gt, v) == pytest.approx(1.25)
    assert M.bad_pixel_rate(pr, gt, v, 1.0) == pytest.approx(25.0)  # strict: e = 1 is not bad
    assert M.bad_pixel_rate(pr, gt, v, 0.5) == pytest.approx(50.0)
    with pytest.raises(ValueError, match="equal"):
        M.end_point_error(pr, gt[:, :2], v)


def test_d1_needs_both_absolute_and_relative_error():
    gt = np.array([[100.0, 10.0, 10.0, 60.0]])
    pr = np.array([[104.0, 14.0, 12.9, 63.1]])  # 4 px = 4 %: no; 4 px = 40 %: yes; 2.9 px: no; 3.1 px = 5.17 %: yes
    assert M.d1_outlier_mask(pr, gt).tolist() == [[False, True, False, True]]


def test_kitti2015_pooled_vs_kitti2012_per_image():
    (pa, ga), (pb, gb) = _two_images()
    k15 = M.Kitti2015Accumulator()
    k12 = M.Kitti2012Accumulator()
    k12p = M.Kitti2012Accumulator(averaging="pooled")
    for p, g in ((pa, ga), (pb, gb)):
        v = np.ones_like(g, bool)
        k15.update(p, g, v, v)
        k12.update(p, g, v, v)
        k12p.update(p, g, v, v)
    assert k15.result()["D1-all-All"] == pytest.approx(100 * 1 / 20)       # pooled: 1 of 20 pixels
    assert k12.result()["Out-3-All"] == pytest.approx((25.0 + 0.0) / 2)    # per image: (25 % + 0 %) / 2
    assert k12p.result()["Out-3-All"] == pytest.approx(5.0)
    assert k12.result()["Avg-Noc"] == pytest.approx((1.0 + 0.0) / 2)
    assert k15.result()["density"] == pytest.approx(100.0)


def test_kitti2015_bg_fg_and_noc():
    gt = np.full((2, 4), 20.0)
    pr = gt.copy()
    pr[0, 0] = 30.0   # bg, non-occluded outlier
    pr[1, 3] = 30.0   # fg, occluded outlier
    obj = np.zeros((2, 4), np.uint8)
    obj[:, 2:] = 1
    noc = np.ones((2, 4), bool)
    noc[1, 3] = False
    acc = M.Kitti2015Accumulator()
    acc.update(pr, gt, np.ones_like(noc), noc, obj)
    r = acc.result()
    assert r["D1-bg-All"] == pytest.approx(25.0) and r["D1-fg-All"] == pytest.approx(25.0)
    assert r["D1-all-All"] == pytest.approx(25.0)
    assert r["D1-fg-Noc"] == pytest.approx(0.0) and r["D1-all-Noc"] == pytest.approx(100 / 7)


def test_kitti_background_interpolation():
    d = np.array([[0, 5, 0, 0, 9, 0], [0, 0, 0, 0, 0, 0], [3, 0, 0, 0, 0, 7]], np.float32)
    v = d > 0
    out = M.kitti_interpolate_background(d, v)
    assert out[0].tolist() == [5, 5, 5, 5, 9, 9]  # interior gap takes min(5, 9); borders extrapolate
    assert out[2].tolist() == [3, 3, 3, 3, 3, 7]
    assert out[1].tolist() == [0] * 6  # an empty row between filled rows stays (the devkit scores it as error)
    acc = M.Kitti2015Accumulator()
    pred = np.array([[10.0, INF, 20.0]])
    acc.update(pred, np.array([[10.0, 10.0, 20.0]]), np.ones((1, 3), bool))
    assert acc.result()["D1-all-All"] == 0.0 and acc.result()["density"] == pytest.approx(200 / 3)


def test_middlebury_full_resolution_scoring():
    gt = np.array([[2.0, 2.0, 4.0, 4.0],
                   [2.0, INF, 4.0, 9.0]])          # full resolution, one unknown
    half = np.array([[1.0, INF]])                  # H-res prediction: x2 replicated, x2 valued
    acc = M.MiddleburyAccumulator()
    nocc = np.ones_like(gt, bool)
    nocc[1, 3] = False
    m = acc.update(half, gt, nocc, maxdisp=10)
    # left block -> 2 (exact on 3 known px); right block -> inf (4 invalid px)
    assert m["invalid-all"] == pytest.approx(100 * 4 / 7)
    assert m["bad2-all"] == pytest.approx(100 * 4 / 7)      # total bad includes invalid
    assert m["avgerr-all"] == pytest.approx(0.0) and m["rms-all"] == pytest.approx(0.0)
    assert m["invalid-nonocc"] == pytest.approx(100 * 3 / 6)
    # clipping to scale * maxdisp and rounding for isint scenes
    m = acc.image_metrics(np.array([[7.0, 1.26]]), np.array([[3.0, 1.0]]), maxdisp=3, rounddisp=True)
    assert m["avgerr-all"] == pytest.approx((0.0 + 0.0) / 2)
    m = acc.image_metrics(np.array([[1.0, 1.3]]), np.array([[2.0, 1.0]]))
    assert m["bad0.5-all"] == pytest.approx(50.0) and m["rms-all"] == pytest.approx(math.sqrt((1 + 0.09) / 2))
    assert acc.result()["n_images"] == 1
    with pytest.raises(ValueError, match="1/2"):
        acc.image_metrics(np.zeros((1, 3)), np.zeros((1, 9)))


def test_middlebury_weighted_mean():
    acc = M.MiddleburyAccumulator()
    acc.update(np.array([[0.0]]), np.array([[1.0]]), weight=3.0)   # avgerr 1
    acc.update(np.array([[0.0]]), np.array([[5.0]]), weight=1.0)   # avgerr 5
    assert acc.result()["avgerr-all"] == pytest.approx((3 * 1 + 5) / 4)


def test_eth3d_coverage_and_quantiles():
    gt = np.array([[1.0, 1.0, 1.0, 1.0, 1.0, INF]])
    pr = np.array([[1.0, 1.6, 3.5, INF, 99.0, 1.0]])   # 99 > width 6: not estimated
    nocc = np.array([[True, True, False, True, True, True]])
    acc = M.ETH3DAccumulator()
    m = acc.update(pr, gt, nocc)
    assert m["coverage-all"] == pytest.approx(60.0)     # 3 of 5 known GT pixels estimated
    assert m["bad0.5-all"] == pytest.approx(200 / 3)   # errors 0, 0.6, 2.5 over estimated pixels
    assert m["bad2-all"] == pytest.approx(100 / 3)
    assert m["avgerr-all"] == pytest.approx(3.1 / 3)
    assert m["rms-all"] == pytest.approx(math.sqrt((0.36 + 6.25) / 3))
    assert m["A50-all"] == pytest.approx(0.6) and m["A99-all"] == pytest.approx(2.5)
    assert m["coverage-nocc"] == pytest.approx(50.0) and m["avgerr-nocc"] == pytest.approx(0.3)
    acc.update(np.array([[2.0, 1.0]]), np.array([[1.0, 1.0]]))  # no mask: its nocc keys are absent
    r = acc.result()
    assert r["avgerr-all"] == pytest.approx((3.1 / 3 + 0.5) / 2)  # per-image mean
    assert r["avgerr-nocc"] == pytest.approx(0.3)


def test_stereo_accumulator_sceneflow_protocol():
    (pa, ga), (pb, gb) = _two_images()
    acc = M.StereoAccumulator.sceneflow()
    acc.update(pa, ga, np.ones_like(ga, bool))
    acc.update(pb, gb, np.ones_like(gb, bool))
    big = np.full((1, 2), 300.0)
    acc.update(big + 1, big, np.ones((1, 2), bool))            # |d| >= 192: no pixel left -> skipped
    acc.update(np.full((1, 1), np.nan), np.ones((1, 1)), np.ones((1, 1), bool))  # NaN image skipped
    r = acc.result()
    assert r["epe"] == pytest.approx((1.0 + 0.0) / 2)           # mean of per-image means
    assert r["bad3"] == pytest.approx(5.0)                      # pooled 1/20
    assert (r["n_images"], r["n_skipped"]) == (2, 2)
    per = M.StereoAccumulator((3.0,), bad_pooling="per_image", epe_pooling="pooled")
    per.update(pa, ga, np.ones_like(ga, bool))
    per.update(pb, gb, np.ones_like(gb, bool))
    assert per.result()["bad3"] == pytest.approx(12.5) and per.result()["epe"] == pytest.approx(4 / 20)


def test_depth_metrics_hand_values():
    g = np.array([[1.0, 2.0, 4.0, 0.0]])
    p = np.array([[1.0, 4.0, 2.0, 5.0]])   # last pixel: gt 0 -> ignored
    m = M.depth_metrics(p, g)
    assert m["abs_rel"] == pytest.approx((0 + 1 + 0.5) / 3)
    assert m["sq_rel"] == pytest.approx((0 + 2 + 1) / 3)
    assert m["rmse"] == pytest.approx(math.sqrt((0 + 4 + 4) / 3))
    assert m["rmse_log"] == pytest.approx(math.sqrt(2 * math.log(2) ** 2 / 3))
    # ratios 1, 2, 2 and 2 > 1.25**3 = 1.953: only the exact pixel passes every delta
    assert m["a1"] == pytest.approx(1 / 3) and m["a2"] == pytest.approx(1 / 3) and m["a3"] == pytest.approx(1 / 3)
    assert m["silog"] == pytest.approx(100 * math.sqrt(2 * math.log(2) ** 2 / 3))  # mean e = 0
    acc = M.DepthAccumulator(min_depth=0.5, max_depth=10, min_valid=0)
    acc.update(p, g)
    acc.update(np.array([[2.0]]), np.array([[1.0]]))
    assert acc.result()["abs_rel"] == pytest.approx(((1.5 / 3) + 1.0) / 2)
