"""Final full-resolution refinement of the stereo disparity with the monocular one (REMP)."""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from ..layers import ConvNormAct, UpConcat
from ..layers.blocks import LeanBlock, lean_inference
from .warp import disp_warp


def _cbl(cin: int, cout: int) -> nn.Sequential:
    """3x3 conv (no bias) + BatchNorm + LeakyReLU(0.2): the refinement's input encoders."""
    return nn.Sequential(nn.Conv2d(cin, cout, 3, padding=1, bias=False), nn.BatchNorm2d(cout),
                         nn.LeakyReLU(0.2, inplace=True))


def _down(cin: int, cout: int, dilation: int = 1) -> ConvNormAct:
    return ConvNormAct(cin, cout, kernel_size=3, stride=2, padding=dilation, dilation=dilation, act="relu")


def _unet_up(cin: int, cout: int, deconv: bool) -> UpConcat:
    return UpConcat(cin, cout, deconv=deconv, act="relu", keep_concat=False, nearest_fix=False)


class RefinementUNet(nn.Module):
    """Two stacked 4-level encoder-decoders with skips, ``(B, C, H, W) -> (B, C, H, W)``; H, W
    divisible by 16. Level widths are ``widths`` (official: 48, 64, 96, 128 for C = 32)."""

    def __init__(self, in_channels: int, widths=(48, 64, 96, 128)) -> None:
        super().__init__()
        w1, w2, w3, w4 = widths
        self.conv1a = _down(in_channels, w1)
        self.conv2a = _down(w1, w2)
        self.conv3a = _down(w2, w3, dilation=2)
        self.conv4a = _down(w3, w4, dilation=2)
        self.deconv4a = _unet_up(w4, w3, True)
        self.deconv3a = _unet_up(w3, w2, True)
        self.deconv2a = _unet_up(w2, w1, True)
        self.deconv1a = _unet_up(w1, in_channels, True)
        self.conv1b = _unet_up(in_channels, w1, False)
        self.conv2b = _unet_up(w1, w2, False)
        self.conv3b = _unet_up(w2, w3, False)
        self.conv4b = _unet_up(w3, w4, False)
        self.deconv4b = _unet_up(w4, w3, True)
        self.deconv3b = _unet_up(w3, w2, True)
        self.deconv2b = _unet_up(w2, w1, True)
        self.deconv1b = _unet_up(w1, in_channels, True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        rem0 = x
        rem1 = x = self.conv1a(x)
        rem2 = x = self.conv2a(x)
        rem3 = x = self.conv3a(x)
        rem4 = x = self.conv4a(x)
        rem3 = x = self.deconv4a(x, rem3)
        rem2 = x = self.deconv3a(x, rem2)
        rem1 = x = self.deconv2a(x, rem1)
        rem0 = x = self.deconv1a(x, rem0)
        rem1 = x = self.conv1b(x, rem1)
        rem2 = x = self.conv2b(x, rem2)
        rem3 = x = self.conv3b(x, rem3)
        x = self.conv4b(x, rem4)
        x = self.deconv4b(x, rem3)
        x = self.deconv3b(x, rem2)
        x = self.deconv2b(x, rem1)
        return self.deconv1b(x, rem0)


class ResidualRefinement(LeanBlock, nn.Module):
    """Full-resolution correction from photometric warping errors of both disparities.

    ``channels`` sets every width (official 32; the input encoders use half of it).

    ``forward(disp_mono, disp_stereo, left, right)``: disparities ``(B, 1, H, W)``, images
    ``(B, 3, H, W)`` normalised to [-1, 1]. Returns ``leaky_relu(disp_stereo + r)`` for a learned
    residual ``r``.

    Fidelity note: the official model *adds* this output to ``disp_stereo`` once more, so the
    final disparity is ``disp_stereo + leaky_relu(disp_stereo + r)``; the released weights have
    learned to compensate. :class:`~monsterpp.models.MonSter` reproduces that sum.

    ``lean`` (default ``True``): the final blend in place in inference (:func:`lean_inference`).
    """

    def __init__(self, channels: int = 32, *, lean: bool = True) -> None:
        super().__init__()
        self.lean = lean
        half = channels // 2
        self.conv1_mono = _cbl(6, half)
        self.conv1_stereo = _cbl(6, half)
        self.conv2_mono = _cbl(1, half)
        self.conv2_stereo = _cbl(1, half)
        self.conv_start = ConvNormAct(4 * half, channels, kernel_size=3, padding=2, dilation=2, act="relu")
        # Official widths for channels=32: 48, 64, 96, 128.
        self.RefinementBlock = RefinementUNet(channels, (3 * half, 2 * channels, 3 * channels, 4 * channels))
        self.LFE = nn.Sequential(  # global (pooled) branch
            nn.Conv2d(channels, channels * 2, 1), nn.ReLU(inplace=True),
            nn.Conv2d(channels * 2, channels, 1), nn.Sigmoid(),
        )
        self.LMC = nn.Sequential(  # per-pixel mixing weights between global and local features
            nn.Conv2d(channels, channels, 3, padding=1), nn.Conv2d(channels, channels * 2, 3, padding=1),
            nn.ReLU(inplace=True), nn.Conv2d(channels * 2, channels, 3, padding=1), nn.Sigmoid(),
        )
        self.final_conv = nn.Conv2d(channels, 1, 3, 1, 1)

    def forward(self, disp_mono: torch.Tensor, disp_stereo: torch.Tensor, left: torch.Tensor,
                right: torch.Tensor) -> torch.Tensor:
        flaw_mono = disp_warp(right, disp_mono) - left
        flaw_stereo = disp_warp(right, disp_stereo) - left
        return self.from_flaws(disp_mono, disp_stereo, left, flaw_mono, flaw_stereo)

    def from_flaws(self, disp_mono: torch.Tensor, disp_stereo: torch.Tensor, left: torch.Tensor,
                   flaw_mono: torch.Tensor, flaw_stereo: torch.Tensor) -> torch.Tensor:
        """The refinement given the photometric residuals ``flaw_* (B, 3, H, W)`` of both estimates
        (the MVS model warps its source views by depth instead of shifting a right view)."""
        x = torch.cat((
            self.conv1_mono(torch.cat((flaw_mono, left), 1)), self.conv2_mono(disp_mono),
            self.conv1_stereo(torch.cat((flaw_stereo, left), 1)), self.conv2_stereo(disp_stereo),
        ), dim=1)
        x = self.conv_start(x)
        x = self.RefinementBlock(x)
        low = self.LFE(F.adaptive_avg_pool2d(x, 1))
        motif = self.LMC(x)
        if not lean_inference(self.lean):
            x = (1 - motif) * low + motif * x
        else:  # the same blend with one full-resolution temporary instead of three (inference peak)
            x = torch.rsub(motif, 1).mul_(low).addcmul_(motif, x)
        del motif
        return F.leaky_relu(disp_stereo + self.final_conv(x), 0.01)
