"""monsterpp.refine.warp: the disparity warp against the official convention."""


import torch
from _support.numerics import bilinear_zero

from monsterpp.refine.warp import disp_warp


def test_disp_warp_reproduces_official_convention():
    img = torch.arange(20.0).view(1, 1, 4, 5)
    out = disp_warp(img, torch.zeros(1, 1, 4, 5))
    # With zero disparity the official warp samples at x*W/(W-1)-0.5, y*H/(H-1)-0.5 (border).
    px = torch.arange(5.0) * 5 / 4 - 0.5
    py = torch.arange(4.0) * 4 / 3 - 0.5
    for yi in range(4):
        for xi in range(5):
            x = px[xi].clamp(0, 4).item(); y = py[yi].clamp(0, 3).item()
            expect = bilinear_zero(img[0].numpy(), x, y)[0]
            assert abs(out[0, 0, yi, xi].item() - expect) < 1e-5
