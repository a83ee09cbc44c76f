"""monsterpp.volume.cost: group-wise and local correlation volumes, the soft-argmin regression (and the
convex upsampling of monsterpp.models.common it feeds), against hand-written references."""

import numpy as np
import torch
import torch.nn.functional as F
from _support.numerics import bilinear_zero

from monsterpp.models.common import context_upsample
from monsterpp.volume import (
    build_gwc_volume,
    build_local_gwc_volume,
    disparity_regression,
    local_disparity_samples,
)


def test_gwc_volume_matches_loops():
    torch.manual_seed(0)
    left, right = torch.randn(2, 1, 8, 3, 7, dtype=torch.float64)
    vol = build_gwc_volume(left, right, 5, num_groups=2)
    assert vol.shape == (1, 2, 5, 3, 7)
    for d in range(5):
        for x in range(7):
            for g in range(2):
                sl = slice(4 * g, 4 * g + 4)
                expect = (left[0, sl, :, x] * right[0, sl, :, x - d]).mean(0) if x >= d else torch.zeros(3, dtype=torch.float64)
                assert torch.allclose(vol[0, g, d, :, x], expect)


def test_local_volume_matches_reference_sampling():
    torch.manual_seed(1)
    b, c, h, w, d = 1, 4, 5, 9, 3
    left, right = torch.randn(2, b, c, h, w, dtype=torch.float64)
    samples = torch.rand(b, d, h, w, dtype=torch.float64) * 6
    vol = build_local_gwc_volume(left, right, samples, num_groups=2)
    r = right[0].numpy()
    for n in range(d):
        for y in range(h):
            for x in range(w):
                s = samples[0, n, y, x].item()
                # Official convention: corners-aligned normalisation, align_corners=False sampling.
                warped = bilinear_zero(r, (x - s) * w / (w - 1) - 0.5, y * h / (h - 1) - 0.5)
                ref = left[0, :, y, x].numpy() * (x >= s)
                expect = (ref * warped).reshape(2, 2).mean(1)
                np.testing.assert_allclose(vol[0, :, n, y, x].numpy(), expect, atol=1e-12)


def test_local_samples_follow_official_clipping():
    disp = torch.tensor([[[[3.0, 20.0, 30.0]]]])
    s = local_disparity_samples(disp, num=5, interval=2.0)  # W = 3
    # d_min = max(0, d - 5); d_max = min(W, d_min + 8)
    assert torch.allclose(s[0, :, 0, 0], torch.linspace(0, 3, 5))
    assert torch.allclose(s[0, :, 0, 1], torch.linspace(15, 3, 5))  # clipped above: spacing shrinks/negates
    assert s.shape == (1, 5, 1, 3)


def test_disparity_regression_and_context_upsample():
    prob = torch.zeros(1, 4, 1, 2)
    prob[0, 1, 0, 0] = 1
    prob[0, 2, 0, 1] = prob[0, 3, 0, 1] = 0.5
    assert disparity_regression(prob, 4).flatten().tolist() == [1.0, 2.5]
    low = torch.arange(6.0).view(1, 1, 2, 3)
    weights = torch.zeros(1, 9, 8, 12)
    weights[:, 4] = 1  # centre tap only -> nearest-neighbour upsampling
    assert torch.equal(context_upsample(low, weights), F.interpolate(low, scale_factor=4, mode="nearest"))
    weights = torch.zeros(1, 9, 8, 12)
    weights[:, 5] = 1  # right neighbour, zero padding past the edge
    up = context_upsample(low, weights)
    assert up[0, 0, 0, 0] == 1 and up[0, 0, 0, -1] == 0
