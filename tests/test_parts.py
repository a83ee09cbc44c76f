"""Individual parts against hand-written references."""

import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from monsterpp.mono import align_scale_shift
from monsterpp.mono.dinov2 import build_vit
from monsterpp.models.common import context_upsample
from monsterpp.models.monster import schedule
from monsterpp.models.rt import rt_schedule
from monsterpp.refine.warp import disp_warp
from monsterpp.volume import build_gwc_volume, build_local_gwc_volume, disparity_regression, local_disparity_samples
from monsterpp.errors import InputError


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


def _bilinear_zero(img, px, py):
    """img (C, H, W); sample at float pixel (px, py) with zeros outside."""
    c, h, w = img.shape
    x0, y0 = math.floor(px), math.floor(py)
    out = np.zeros(c)
    for yy, wy in ((y0, 1 - (py - y0)), (y0 + 1, py - y0)):
        for xx, wx in ((x0, 1 - (px - x0)), (x0 + 1, px - x0)):
            if 0 <= yy < h and 0 <= xx < w:
                out += wy * wx * img[:, yy, xx]
    return out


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
                warped = _bilinear_zero(r, (x - s) * w / (w - 1) - 0.5, y * h / (h - 1) - 0.5)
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


def _official_align_reference(mono, stereo):
    """Float64 re-statement of the official rule, one sample at a time."""
    x = mono.flatten().double()
    y = stereo.flatten().double()
    thr = torch.sort(x).values[int(0.2 * x.numel())]
    m = (y > 0) & (x > 1e-2) & (x > thr)
    X = torch.stack([x[m], torch.ones_like(x[m])], 1)
    A = X.T @ X + 1e-6 * torch.eye(2, dtype=torch.float64)
    s, t = torch.linalg.solve(A, X.T @ y[m])
    return s * mono.double() + t


def test_alignment_matches_least_squares_per_sample():
    torch.manual_seed(2)
    mono = torch.rand(2, 1, 16, 24) * 3
    stereo = torch.stack([2.5 * mono[0] + 4, -1.0 * mono[1] + 10]) + 0.05 * torch.randn(2, 1, 16, 24)
    stereo[0, 0, :2] = -1  # excluded by stereo > 0
    out = align_scale_shift(mono, stereo)
    for i in range(2):
        ref = _official_align_reference(mono[i], stereo[i])
        assert torch.allclose(out[i].double(), ref, atol=1e-4), (out[i] - ref).abs().max()


def test_alignment_solvers_agree_when_well_conditioned():
    torch.manual_seed(3)
    mono = torch.rand(2, 1, 20, 30) * 2 + 0.5
    stereo = 30 * mono + 5 + torch.randn_like(mono)
    a = align_scale_shift(mono, stereo, solver="stable")
    b = align_scale_shift(mono, stereo, solver="official")
    ref = torch.stack([_official_align_reference(mono[i], stereo[i]) for i in range(2)])
    assert torch.allclose(a.double(), ref, rtol=1e-5, atol=1e-4)
    # the official rule solves the normal equations in float32: a relative error of about cond(X^T X) * eps
    # (2.4e-5 on an AVX2 CPU, whose summation order differs from AVX-512's), so the bound is looser
    assert torch.allclose(b.double(), ref, rtol=1e-4, atol=1e-4)
    assert not torch.equal(a, b)  # two different solvers, not one called twice
    with pytest.raises(ValueError, match="solver"):
        align_scale_shift(mono, stereo, solver="magic")


def test_alignment_empty_mask_gives_zero_like_official():
    mono = torch.full((1, 1, 4, 4), 0.001)  # all below the 1e-2 floor
    for solver in ("stable", "official"):
        assert torch.equal(align_scale_shift(mono, torch.ones_like(mono), solver=solver), torch.zeros_like(mono))


def test_disp_warp_reproduces_official_convention():
    img = torch.arange(20.0).view(1, 1, 4, 5)
    out = disp_warp(img, torch.zeros(1, 1, 4, 5))
    # With zero disparity the official warp samples at x*W/(W-1)-0.5, y*H/(H-1)-0.5 (border).
    px = torch.arange(5.0) * 5 / 4 - 0.5
    py = torch.arange(4.0) * 4 / 3 - 0.5
    for yi in range(4):
        for xi in range(5):
            x = px[xi].clamp(0, 4).item(); y = py[yi].clamp(0, 3).item()
            expect = _bilinear_zero(img[0].numpy(), x, y)[0]
            assert abs(out[0, 0, yi, xi].item() - expect) < 1e-5


def test_schedules():
    assert schedule(32) == (25, 25)
    assert schedule(10) == (3, 3)
    assert schedule(7) == (0, 0)
    assert schedule(5) == (0, None)  # official: no alignment with fewer than 7 iterations
    assert rt_schedule(4) == (1, 1, 2) and rt_schedule(8) == (2, 2, 4)
    assert rt_schedule(4, test_mode=True) == (1, 1, 2)
    with pytest.warns(UserWarning, match="fixed"):
        assert rt_schedule(8, test_mode=True) == (1, 1, 2)
    with pytest.raises(InputError, match="iters >= 4"):
        rt_schedule(3)


def test_vit_position_embeddings_follow_input_size():
    vit = build_vit("vits").eval()
    n = 37 * 37 + 1
    assert vit.interpolate_pos_encoding(n, 518, 518) is vit.pos_embed
    pe = vit.interpolate_pos_encoding(1 + 8 * 20, 112, 280)
    assert pe.shape == (1, 1 + 8 * 20, 384)
    toks = vit.get_intermediate_layers(torch.randn(1, 3, 112, 280), (2, 11))
    assert [t.shape for t in toks] == [(1, 160, 384)] * 2


def test_vit_sizes_match_official_layouts():
    from parity_weights import load_layout
    import math as _m

    for enc, layout in (("vits", "monster_vits"), ("vitb", "monster_vitb"), ("vitl", "monster_vitl")):
        with torch.device("meta"):
            vit = build_vit(enc)
        expected = sum(_m.prod(s) for k, s, _ in load_layout(layout) if k.startswith("mono_encoder."))
        assert sum(p.numel() for p in vit.parameters()) == expected, enc
    with torch.device("meta"):
        g = build_vit("vitg")
    # ViT-g/14 as in DINOv2: 40 blocks of width 1536, 24 heads, SwiGLU MLP of hidden width 4096.
    assert len(g.blocks) == 40 and g.blocks[0].attn.num_heads == 24
    assert tuple(g.blocks[0].mlp.w12.weight.shape) == (8192, 1536)
    assert tuple(g.blocks[0].mlp.w3.weight.shape) == (1536, 4096)
