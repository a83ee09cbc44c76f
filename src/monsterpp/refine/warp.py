"""Backward warping of the right view into the left view by a disparity map."""

from __future__ import annotations

import torch
import torch.nn.functional as F


def disp_warp(img: torch.Tensor, disp: torch.Tensor, exact: bool = False) -> torch.Tensor:
    """Sample ``img (B, C, H, W)`` at ``(x - disp, y)``; ``disp (B, 1, H, W)``; border padding.

    ``exact=False`` (the models' own warps) follows the official code: it normalises pixel coordinates
    with the corners-aligned convention (``2x / (W - 1) - 1``) but then samples with
    ``align_corners=False``, so the effective sampling position is ``(x - d) * W / (W - 1) - 0.5``
    horizontally and ``y * H / (H - 1) - 0.5`` vertically. The released weights were trained with this,
    so the models reproduce it. ``exact=True`` samples at ``(x - d, y)`` itself, as a photometric loss
    must: there a sampling offset of up to half a pixel would become a bias of the disparity it trains.
    """
    b, _, h, w = img.shape
    xs = torch.arange(w, device=img.device, dtype=torch.float32).view(1, 1, w).expand(b, h, w)
    ys = torch.arange(h, device=img.device, dtype=torch.float32).view(1, h, 1).expand(b, h, w)
    gx = 2 * ((xs - disp[:, 0].float()) / (w - 1)) - 1
    gy = 2 * (ys / (h - 1)) - 1
    grid = torch.stack((gx, gy), dim=-1)
    out = F.grid_sample(img.float(), grid, mode="bilinear", padding_mode="border", align_corners=exact)
    return out.to(img.dtype)
