"""Procedural MVS samples, their dataset class, MVS augmentation and tensor conversion."""

import numpy as np
import pytest
import torch

from monsterpp.data.datasets import build_dataset
from monsterpp.data.multiview import SyntheticMVS, render_mvs_sample
from monsterpp.data.mvs_augment import MVSAugmentor, build_mvs_augmentor
from monsterpp.train.data import to_tensors
from monsterpp.volume.homography import homography_warp


def _warp_error(s):
    """Mean |warp(source 1 at GT depth) - reference| over pixels source 1 sees, and that share."""
    t = lambda a: torch.from_numpy(np.ascontiguousarray(a))[None]  # noqa: E731
    imgs = t(s["images"]).permute(0, 1, 4, 2, 3).float()
    K, P = t(s["intrinsics"]).double(), t(s["poses"]).double()
    d = t(s["depth"]).unsqueeze(1).double().clamp(min=1e-3)
    w, v = homography_warp(imgs[:, 1], K[:, 0], K[:, 1], P[:, 0], P[:, 1], d)
    err = (w[0, :, 0] - imgs[0, 0]).abs().mean(0)
    seen = v[0, 0] & torch.from_numpy(s["valid"])
    return err[seen], seen.float().mean()


@pytest.fixture(scope="module")
def sample():
    return render_mvs_sample(48, 64, seed=3, n_views=3)


def test_sample_contract_and_determinism(sample):
    s = sample
    assert s["images"].shape == (3, 48, 64, 3) and s["images"].dtype == np.uint8
    assert s["intrinsics"].shape == (3, 3, 3) and s["poses"].shape == (3, 4, 4)
    assert s["intrinsics"].dtype == s["poses"].dtype == s["depth"].dtype == s["depth_range"].dtype == np.float32
    assert s["depth"].shape == s["valid"].shape == (48, 64) and s["valid"].dtype == bool
    assert (s["depth"][s["valid"]] > 0).all() and (s["depth"][~s["valid"]] == 0).all()
    lo, hi = s["depth_range"]
    assert 0 < lo < hi and np.mean((s["depth"] > lo) & (s["depth"] < hi)) > 0.9
    again = render_mvs_sample(48, 64, seed=3, n_views=3)
    assert all(np.array_equal(s[k], again[k]) for k in ("images", "poses", "depth"))
    # the sources are close to the reference but not at it: general unrectified poses
    centres = [-(p[:3, :3].T @ p[:3, 3]) for p in s["poses"]]
    base = [np.linalg.norm(c - centres[0]) for c in centres[1:]]
    assert all(0.25 < b < 0.85 for b in base)
    assert not np.allclose(s["poses"][1][:3, :3], s["poses"][0][:3, :3], atol=1e-3)


def test_depth_is_exact_warping_reproduces_the_reference(sample):
    err, seen = _warp_error(sample)
    assert seen > 0.5
    assert err.median() < 6.0


def test_dataset_registry_cache_and_copies():
    ds = build_dataset("synthetic_mvs", "ignored", length=2, height=32, width=32, seed=5, n_views=2)
    assert isinstance(ds, SyntheticMVS) and len(ds) == 2
    a = ds[1]
    a["images"][:] = 0                      # a consumer writing into its sample
    b = ds[1]
    assert b["images"].any() and b["meta"]["index"] == 1 and b["images"].shape == (2, 32, 32, 3)
    with pytest.raises(IndexError):
        ds[2]


def test_crop_moves_the_principal_point_with_the_window(sample):
    aug = MVSAugmentor((32, 48))
    out = aug(sample, np.random.default_rng(0))
    assert out["images"].shape == (3, 32, 48, 3) and out["depth"].shape == out["valid"].shape == (32, 48)
    dx = sample["intrinsics"][:, 0, 2] - out["intrinsics"][:, 0, 2]
    dy = sample["intrinsics"][:, 1, 2] - out["intrinsics"][:, 1, 2]
    x0, y0 = int(dx[0]), int(dy[0])
    assert np.all(dx == x0) and np.all(dy == y0)
    assert np.array_equal(out["images"], sample["images"][:, y0:y0 + 32, x0:x0 + 48])
    # geometry stays consistent: the warp at the GT depth still reproduces the cropped reference
    err, _ = _warp_error(out)
    assert err.median() < 6.0
    assert np.array_equal(sample["intrinsics"], render_mvs_sample(48, 64, seed=3, n_views=3)["intrinsics"])


def test_colour_augmentation_is_the_same_for_every_view(sample):
    same = dict(sample, images=np.repeat(sample["images"][:1], 3, axis=0))
    for mode in ("jitter", "afnet"):
        aug = MVSAugmentor((48, 64), color=mode)
        changed = False
        for seed in range(4):
            out = aug(same, np.random.default_rng(seed))
            assert np.array_equal(out["images"][0], out["images"][1]) and np.array_equal(out["images"][0], out["images"][2])
            changed |= not np.array_equal(out["images"][0], same["images"][0])
        assert changed, mode
    with pytest.raises(ValueError, match="must be one of"):
        MVSAugmentor((8, 8), color="rainbow")
    centre = build_mvs_augmentor({"crop_size": [32, 32], "enabled": False, "mvs_color": "jitter"})
    assert centre.color == "none" and not centre.random_crop


def test_to_tensors_for_mvs_samples(sample):
    t = to_tensors(sample)
    assert t["images"].shape == (3, 3, 48, 64) and t["images"].dtype == torch.float32
    assert t["intrinsics"].shape == (3, 3, 3) and t["poses"].shape == (3, 4, 4) and t["depth_range"].shape == (2,)
    assert t["depth"].shape == (1, 48, 64) and t["valid"].shape == (48, 64)
    assert float(t["images"].max()) <= 255 and torch.equal(t["valid"] > 0, torch.from_numpy(sample["valid"]))
