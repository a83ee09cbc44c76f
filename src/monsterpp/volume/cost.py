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
