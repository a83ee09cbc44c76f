"""Stereo matching costs over disparity hypotheses."""

from __future__ import annotations

import torch
import torch.nn.functional as F


def build_gwc_volume(left: torch.Tensor, right: torch.Tensor, max_disp: int, num_groups: int) -> torch.Tensor:
    """Group-wise correlation volume.

    ``left``, ``right``: ``(B, C, H, W)`` with ``C`` divisible by ``num_groups``. Returns
    ``(B, G, max_disp, H, W)`` where entry ``d`` at column ``x`` is the per-group mean of
    ``left[..., x] * right[..., x - d]``, and zero where ``x - d < 0``.
    """
    b, c, h, w = left.shape
    if c % num_groups:
        raise ValueError(f"{c} feature channels cannot be split into {num_groups} groups")
    costs = []
    for d in range(max_disp):
        # Shifting the right features by d with zero fill gives exactly zero cost where the
        # match would fall outside the image, as the reference volume leaves those entries 0.
        shifted = F.pad(right, (d, 0))[..., :w] if d > 0 else right
        costs.append((left * shifted).view(b, num_groups, c // num_groups, h, w).mean(dim=2))
    return torch.stack(costs, dim=2)


def disparity_regression(prob: torch.Tensor, max_disp: int) -> torch.Tensor:
    """Soft-argmin: ``(B, D, H, W)`` probabilities over disparities ``0..D-1`` -> ``(B, 1, H, W)``."""
    values = torch.arange(max_disp, dtype=prob.dtype, device=prob.device).view(1, max_disp, 1, 1)
    return (prob * values).sum(1, keepdim=True)


def hypothesis_mass(prob: torch.Tensor, index: torch.Tensor, radius: float = 2.0) -> torch.Tensor:
    """Probability mass of ``prob (B, D, H, W)`` (a distribution over hypotheses ``0..D-1``) within
    ``index +- radius`` (``index (B, 1, H, W)``, continuous; hypothesis ``k`` stands for the unit
    interval around ``k`` and counts with the part of it inside the window). ``(B, 1, H, W)`` in
    [0, 1]: high where the distribution is peaked at ``index``, low where it is flat or elsewhere."""
    n = prob.shape[1]
    k = torch.arange(n, dtype=prob.dtype, device=prob.device).view(1, n, 1, 1)
    idx = index.to(prob.dtype)
    overlap = (torch.minimum(k + 0.5, idx + radius) - torch.maximum(k - 0.5, idx - radius)).clamp(0.0, 1.0)
    return (prob * overlap).sum(1, keepdim=True).clamp(0.0, 1.0)


def local_disparity_samples(disp: torch.Tensor, num: int, interval: float) -> torch.Tensor:
    """Per-pixel disparity hypotheses around a previous estimate, clipped to the image.

    ``disp (B, 1, H, W)`` in pixels of this resolution -> ``(B, num, H, W)``. The official rule
    (which differs from the paper's symmetric formula): ``d_min = max(0, d - num/2 * interval)``,
    ``d_max = min(W, d_min + (num - 1) * interval)``, samples evenly spaced from ``d_min`` to
    ``d_max``; clipping at the right end shrinks the spacing.
    """
    w = float(disp.shape[-1])
    d_min = (disp - num / 2 * interval).clamp(min=0.0)
    d_max = (d_min + (num - 1) * interval).clamp(max=w)
    step = (d_max - d_min) / (num - 1)
    n = torch.arange(num, device=disp.device, dtype=disp.dtype).view(1, num, 1, 1)
    return d_min + n * step


def build_local_gwc_volume(left: torch.Tensor, right: torch.Tensor, samples: torch.Tensor, num_groups: int) -> torch.Tensor:
    """Group-wise correlation at per-pixel hypotheses ``samples (B, D, H, W)``.

    ``left``, ``right``: ``(B, C, H, W)``. Returns ``(B, G, D, H, W)``; entries whose hypothesis
    exceeds the column index are zero.

    Fidelity note: as in the official real-time model, the right features are sampled at
    ``(x - d, y)`` with corners-aligned normalisation but ``align_corners=False`` sampling
    (zeros outside), i.e. at ``((x - d) * W / (W - 1) - 0.5, y * H / (H - 1) - 0.5)``; the
    released weights were trained on exactly this volume.
    """
    b, c, h, w = right.shape
    d = samples.shape[1]
    ys = torch.arange(h, device=right.device, dtype=right.dtype).view(1, 1, h, 1).expand(b, d, h, w)
    xs = torch.arange(w, device=right.device, dtype=right.dtype).view(1, 1, 1, w).expand(b, d, h, w)
    gx = (xs - samples) / ((w - 1.0) / 2.0) - 1.0
    gy = ys / ((h - 1.0) / 2.0) - 1.0
    grid = torch.stack([gx, gy], dim=4).view(b, d * h, w, 2)
    warped = F.grid_sample(right, grid, mode="bilinear", padding_mode="zeros", align_corners=False)
    warped = warped.view(b, c, d, h, w)
    valid = (xs >= samples).unsqueeze(1)
    ref = torch.where(valid, left.unsqueeze(2), torch.zeros((), dtype=left.dtype, device=left.device))
    cost = (ref * warped).view(b, num_groups, c // num_groups, d, h, w).mean(dim=2)
    return cost.contiguous()
