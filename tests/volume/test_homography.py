"""Plane-sweep geometry (volume.homography) on procedural multi-view renders with exact depth."""

import numpy as np
import pytest
import torch

from monsterpp.data.scenes import render_multiview_scene
from monsterpp.volume.homography import (depth_to_index, homography_warp, index_to_depth, log_depth_hypotheses,
                                         relative_pose, scale_intrinsics, variance_volume)


@pytest.fixture(scope="module")
def views():
    r = render_multiview_scene(3, 48, 64, seed=3)
    t = lambda a: torch.from_numpy(np.ascontiguousarray(a))
    imgs = t(r["images"]).permute(0, 3, 1, 2).float()[None]           # (1, N, 3, H, W)
    return imgs, t(r["K"]).double()[None], t(r["poses"]).double()[None], t(r["depths"]).float()[None], r


def _visible(K, poses, depths, i):
    """Reference pixels whose true 3-D point is seen by source view ``i`` (not occluded, inside)."""
    h, w = depths.shape[-2:]
    d = depths[:, 0].unsqueeze(1).double()
    z_src, inside = homography_warp(depths[:, i:i + 1], K[:, 0], K[:, i], poses[:, 0], poses[:, i], d)
    rel = relative_pose(poses[:, 0], poses[:, i])
    ys, xs = torch.meshgrid(torch.arange(float(h)), torch.arange(float(w)), indexing="ij")
    rays = torch.linalg.solve(K[0, 0], torch.stack([xs, ys, torch.ones_like(xs)]).reshape(3, -1).double())
    z_expect = (rel[0, :3, :3] @ (rays * d.reshape(1, -1)) + rel[0, :3, 3:])[2].reshape(h, w)
    return inside[0, 0] & (depths[0, 0] > 0) & ((z_src[0, 0, 0] - z_expect).abs() < 1e-2 * z_expect)


def test_log_hypotheses_and_index_round_trip():
    rng = torch.tensor([[0.5, 80.0], [2.0, 4.0]], dtype=torch.float64)
    d = log_depth_hypotheses(rng, 9)
    assert d.shape == (2, 9)
    assert torch.allclose(d[:, 0], rng[:, 0]) and torch.allclose(d[:, -1], rng[:, 1])
    ratio = d[:, 1:] / d[:, :-1]
    assert torch.allclose(ratio, ratio[:, :1].expand_as(ratio))          # uniform in log depth
    idx = depth_to_index(d, rng, 9)
    assert torch.allclose(idx, torch.arange(9.0, dtype=torch.float64).expand(2, 9))
    assert torch.allclose(index_to_depth(idx + 0.3, rng, 9), d * ratio[:, :1] ** 0.3)


def test_relative_pose_is_src_times_inverse_ref(views):
    _, _, poses, _, _ = views
    rel = relative_pose(poses[:, 0], poses[:, 1])
    assert torch.allclose(rel, poses[:, 1] @ torch.linalg.inv(poses[:, 0]), atol=1e-10)


def test_scale_intrinsics_keeps_block_centres():
    K = torch.tensor([[100.0, 0, 31.5], [0, 100.0, 23.5], [0, 0, 1]])
    k4 = scale_intrinsics(K, 0.25)
    # full-res pixel centre 1.5 (centre of block 0..3) is quarter-res pixel 0
    assert k4[0, 0] == 25.0 and k4[0, 2] == pytest.approx((31.5 - 1.5) / 4)


def test_warp_at_true_depth_reproduces_the_reference_where_visible(views):
    imgs, K, poses, depths, r = views
    ref, src = imgs[:, 0], imgs[:, 1]
    d = depths[:, 0].unsqueeze(1).double()                               # per-pixel true depth (B, 1, H, W)
    d = torch.where(d > 0, d, torch.ones_like(d))
    warped, valid = homography_warp(src, K[:, 0], K[:, 1], poses[:, 0], poses[:, 1], d)
    seen = valid[0, 0] & _visible(K, poses, depths, 1)
    assert seen.float().mean() > 0.5
    err = (warped[0, :, 0] - ref[0]).abs().mean(0)[seen]
    # textures are band-limited: bilinear resampling of a point-sampled render agrees closely
    assert err.median() < 6.0 and err.mean() < 12.0
    # at a wrong depth the same pixels do not match
    wrong, _ = homography_warp(src, K[:, 0], K[:, 1], poses[:, 0], poses[:, 1], d * 1.3)
    assert (wrong[0, :, 0] - ref[0]).abs().mean(0)[seen].median() > 2 * err.median()


def test_invalid_samples_are_flagged_and_zero():
    K = torch.tensor([[[50.0, 0, 15.5], [0, 50.0, 11.5], [0, 0, 1]]])
    eye = torch.eye(4)[None]
    src_pose = eye.clone()
    src_pose[0, 0, 3] = -1.0                                   # source camera 1 unit to the right
    back = eye.clone()
    back[0, 2, 2] = -1.0
    back[0, 0, 0] = -1.0                                       # source looking backwards
    img = torch.ones(1, 3, 24, 32)
    d = torch.tensor([[0.5, 100.0]])
    w, v = homography_warp(img, K, K, eye, src_pose, d)
    # near plane: x shifts by f * B / d = 100 px, outside the 32-px image; far plane: 0.5 px, inside
    assert not v[0, 0].any() and v[0, 1, :, 1:].all()
    assert (w[0, :, 0] == 0).all()
    _, vb = homography_warp(img, K, K, eye, back, d)
    assert not vb.any()                                        # everything behind the source camera


def test_variance_volume_minimum_at_true_depth_bin(views):
    imgs, K, poses, depths, _ = views
    rng = torch.tensor([[2.0, 12.0]], dtype=torch.float64)
    n = 48
    hyp = log_depth_hypotheses(rng, n)
    ref = imgs[:, 0]
    warped, valid = [], []
    for i in (1, 2):
        w, v = homography_warp(imgs[:, i], K[:, 0], K[:, i], poses[:, 0], poses[:, i], hyp)
        warped.append(w)
        valid.append(v)
    var, count = variance_volume(ref, warped, valid, num_groups=3)
    assert var.shape == (1, 3, n, 48, 64) and count.shape == (1, 1, n, 48, 64)
    assert count.min() >= 1 and count.max() <= 3
    # a voxel some view does not see has no evidence (the variance of the reference alone is 0)
    cost = torch.where(count[0, 0] >= 3, var.mean(1)[0], torch.full_like(count[0, 0], 1e6))
    best = cost.argmin(0).double()
    gt = depths[0, 0].double()
    true_idx = depth_to_index(gt.clamp(min=1e-3)[None], rng, n)[0]
    # textured pixels (the reference varies around them) whose point both sources see
    local_var = (torch.nn.functional.avg_pool2d(ref[0] ** 2, 5, 1, 2) - torch.nn.functional.avg_pool2d(ref[0], 5, 1, 2) ** 2)
    textured = local_var.clamp(min=0).sqrt().mean(0) > 8.0
    ok = (gt > 2.2) & (gt < 11.0) & textured & _visible(K, poses, depths, 1) & _visible(K, poses, depths, 2)
    assert ok.sum() > 150
    hit = ((best - true_idx).abs() <= 1.5)[ok].float().mean()
    assert hit > 0.7, f"variance minimum within 1.5 bins of the true depth on only {hit:.0%} of pixels"


def test_variance_volume_ignores_views_that_do_not_see_a_voxel():
    ref = torch.ones(1, 2, 1, 1)
    seen = torch.full((1, 2, 1, 1, 1), 1.0)
    unseen = torch.zeros(1, 2, 1, 1, 1)
    var, count = variance_volume(ref, [seen, unseen], [torch.ones(1, 1, 1, 1, dtype=torch.bool),
                                                      torch.zeros(1, 1, 1, 1, dtype=torch.bool)], 1)
    assert var.item() == 0.0 and count.item() == 2.0           # the unseen zero features do not count
