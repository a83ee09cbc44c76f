"""The convolutional stand-ins of the paper's module ablation (Sec. "Ablation Study").

* :class:`FusionHourglass` ("Mono+Conv"): instead of Mono Guided Refinement, a 2-D hourglass that fuses
  the stereo disparity and the globally aligned monocular disparity, concatenated with the matching
  features, once after the stereo iterations; sized to about the parameters of the MGR block it
  replaces ("a convolution-based hourglass network of equal parameter numbers").
* :class:`MonoShiftConv` ("Mono+MGR+Conv"): instead of Stereo Guided Alignment, a convolutional block
  that predicts the monocular disparity's per-pixel residual shift from the same guidance SGA reads
  (its own and the stereo branch's disparity, geometry lookup and warping residual), at every mutual
  iteration, with no hidden state.

Both return a residual ``(B, 1, h, w)`` that the model adds to the map it refines.
"""

from __future__ import annotations

from typing import Sequence

import torch
import torch.nn as nn

from ..layers import ConvNormAct

__all__ = ["FusionHourglass", "MonoShiftConv", "hourglass_width_for"]


class FusionHourglass(nn.Module):
    """``forward(disp (B, 1, h, w), mono (B, 1, h, w), feat (B, C, h, w)) -> residual (B, 1, h, w)``:
    two stride-2 levels down and up with skips, ``width``, ``2 width``, ``4 width`` channels.
    ``h`` and ``w`` must be multiples of 4 (the 1/4 maps of inputs that are multiples of 32 are)."""

    def __init__(self, feat_channels: int, width: int) -> None:
        super().__init__()
        w = int(width)
        self.inp = ConvNormAct(feat_channels + 2, w, kernel_size=3, padding=1, norm="instance")
        self.down1 = ConvNormAct(w, 2 * w, kernel_size=3, stride=2, padding=1, norm="instance")
        self.down2 = ConvNormAct(2 * w, 4 * w, kernel_size=3, stride=2, padding=1, norm="instance")
        self.mid = ConvNormAct(4 * w, 4 * w, kernel_size=3, padding=1, norm="instance")
        self.up2 = ConvNormAct(4 * w, 2 * w, kernel_size=4, stride=2, padding=1, deconv=True, norm="instance")
        self.up1 = ConvNormAct(2 * w, w, kernel_size=4, stride=2, padding=1, deconv=True, norm="instance")
        self.out = nn.Conv2d(w, 1, 3, padding=1)

    def forward(self, disp: torch.Tensor, mono: torch.Tensor, feat: torch.Tensor) -> torch.Tensor:
        x0 = self.inp(torch.cat((disp, mono, feat.to(disp.dtype)), 1))
        x1 = self.down1(x0)
        x2 = self.mid(self.down2(x1))
        x1 = self.up2(x2) + x1
        return self.out(self.up1(x1) + x0)


def hourglass_width_for(feat_channels: int, target_params: int, widths: Sequence[int] = range(4, 513, 4)) -> int:
    """The :class:`FusionHourglass` width whose parameter count is closest to ``target_params``."""
    def count(w: int) -> int:
        with torch.device("meta"):  # shapes only: no memory, no initialisation
            return sum(p.numel() for p in FusionHourglass(feat_channels, w).parameters())

    return min(widths, key=lambda w: abs(count(w) - target_params))


class MonoShiftConv(nn.Module):
    """``forward(mono_in, stereo_in) -> residual (B, 1, h, w)`` where each input is ``(map (B, 1, h, w),
    lookup (B, geo_dim, h, w), flaw (B, flaw_dim, h, w))``: three 3x3 convolutions over their
    concatenation."""

    def __init__(self, geo_dim: int, flaw_dim: int, width: int = 64) -> None:
        super().__init__()
        cin = 2 * (1 + geo_dim + flaw_dim)
        self.net = nn.Sequential(ConvNormAct(cin, width, kernel_size=3, padding=1, norm="none", act="relu"),
                                 ConvNormAct(width, width, kernel_size=3, padding=1, norm="none", act="relu"),
                                 nn.Conv2d(width, 1, 3, padding=1))

    def forward(self, mono_in: Sequence[torch.Tensor], stereo_in: Sequence[torch.Tensor]) -> torch.Tensor:
        x = torch.cat([t.to(mono_in[0].dtype) for t in (*mono_in, *stereo_in)], 1)
        return self.net(x)
