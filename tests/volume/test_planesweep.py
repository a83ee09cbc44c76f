"""Plane-sweep baseline on procedural multi-view scenes with exact depth."""

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from monsterpp.core.errors import InputError
from monsterpp.data.scenes import Camera, Plane, Scene, Shape, random_texture
from monsterpp.volume.planesweep import plane_sweep_depth


def _controlled_scene(h=64, w=96):
    """A slanted textured wall (4-8 away) behind a floating textured rectangle (2.5 away), seen by a
    reference camera and two sources 0.5 to its left and right (slightly rotated); non-periodic
    noise textures. Returns tensors and the reference pixels both sources see unoccluded."""
    rng = np.random.default_rng(5)

    def noise():
        tex = random_texture(rng)
        tex.stripes = tex.checker = None                       # no periodic patterns: one true match
        return tex

    wall = Plane(np.array([0.0, 0.0, 6.0]), np.array([1.0, 0.0, 0.6]), np.array([0.0, 1.0, 0.0]), noise(),
                 tex_scale=12.0)
    box = Plane(np.array([-0.3, 0.1, 2.5]), np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]), noise(),
                Shape("rect", 0.35, 0.3), tex_scale=12.0)
    scene = Scene([wall, box])
    f = 0.9 * w
    K = np.array([[f, 0, (w - 1) / 2], [0, f, (h - 1) / 2], [0, 0, 1.0]])
    cams = [Camera(K)]
    for x, yaw in ((0.5, 0.04), (-0.5, -0.03)):
        c, s_ = np.cos(yaw), np.sin(yaw)
        R = np.array([[c, 0, -s_], [0, 1, 0], [s_, 0, c]])
        cams.append(Camera(K, R, -R @ np.array([x, 0.05, 0.0])))
    imgs = np.stack([np.clip(np.rint(scene.render(c, h, w)["image"]), 0, 255) for c in cams]).astype(np.float32)
    depth = scene.render(cams[0], h, w)["depth"]
    ys, xs = np.mgrid[0:h, 0:w]
    ctr, dirs = cams[0].rays(xs, ys)
    pts = (ctr[:, None] + dirs * depth.ravel()).T
    seen = np.isfinite(depth.ravel())
    for cam in cams[1:]:
        u, v, z = cam.project(np.where(seen[:, None], pts, 0.0))
        inside = (u >= 2) & (u <= w - 3) & (v >= 2) & (v <= h - 3) & (z > 0)
        zc, _, _, _ = scene.cast(cam, np.where(inside, u, 0), np.where(inside, v, 0))
        seen &= inside & (np.abs(zc - z) < 1e-6 * z)
    t = lambda a: torch.from_numpy(np.ascontiguousarray(a))[None]  # noqa: E731
    return (t(imgs).permute(0, 1, 4, 2, 3), t(np.stack([c.K for c in cams])), t(np.stack([c.pose for c in cams])),
            torch.tensor([[1.0, 16.0]]), t(depth.astype(np.float32)), t(seen.reshape(h, w)))


@pytest.fixture(scope="module")
def scene():
    return _controlled_scene()


@pytest.mark.parametrize("cost", ["zncc", "census"])
def test_recovers_known_depth_on_textured_surfaces(scene, cost):
    imgs, K, P, rng, gt, seen = scene
    depth, conf = plane_sweep_depth(imgs, K, P, rng, num_depths=64, cost=cost, window=5)
    assert depth.shape == conf.shape == (1, 1, 64, 96)
    assert conf.min() >= 0 and conf.max() <= 1
    # away from the occlusion boundary (a 5x5 window straddling it sees two surfaces)
    edge = F.max_pool2d(gt[:, None], 5, 1, 2) / -F.max_pool2d(-gt[:, None], 5, 1, 2) > 1.1
    ok = seen[0] & ~edge[0, 0]
    assert ok.float().mean() > 0.5
    rel = ((depth[0, 0] - gt[0]).abs() / gt[0])[ok]
    ratio = torch.maximum(depth[0, 0] / gt[0], gt[0] / depth[0, 0])[ok]
    assert rel.median() < 0.02, f"median relative error {rel.median():.3f}"
    assert (ratio < 1.25).float().mean() > 0.95
    sure = conf[0, 0][ok] > 0.5
    assert sure.float().mean() > 0.5 and (ratio[sure] < 1.25).float().mean() > 0.97


def test_flat_images_give_low_confidence_and_min_confidence_masks(scene):
    imgs, K, P, rng, _, _ = scene
    flat = torch.full_like(imgs, 128.0)
    depth, conf = plane_sweep_depth(flat, K, P, rng, num_depths=32)
    assert conf.max() < 0.3 and torch.isfinite(depth).all()
    masked, _ = plane_sweep_depth(flat, K, P, rng, num_depths=32, min_confidence=0.5)
    assert (masked == 0).all()


def test_sources_that_see_nothing_give_zero_confidence(scene):
    imgs, K, _, rng, _, _ = scene
    poses = torch.eye(4, dtype=torch.float64).repeat(1, 3, 1, 1)
    poses[:, 1:, 2, 3] = -1000.0       # sources 1000 units ahead: every hypothesis lies behind them
    _, conf = plane_sweep_depth(imgs, K, poses, rng, num_depths=16)
    assert (conf == 0).all()


def test_bad_arguments_are_named(scene):
    imgs, K, P, rng, _, _ = scene
    with pytest.raises(InputError, match="cost must be one of"):
        plane_sweep_depth(imgs, K, P, rng, cost="sad")
    with pytest.raises(InputError, match="window must be an odd size"):
        plane_sweep_depth(imgs, K, P, rng, window=4)
    with pytest.raises(InputError, match="N >= 2"):
        plane_sweep_depth(imgs[:, :1], K[:, :1], P[:, :1], rng)
    with pytest.raises(InputError, match="positive and finite"):
        plane_sweep_depth(imgs, K, P, -rng)
