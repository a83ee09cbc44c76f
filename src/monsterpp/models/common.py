"""Parts shared by the stereo models: stems, feature transfer, context, upsampling."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import List, Optional, Sequence, Tuple

import torch
import torch.nn as nn
import torch.nn.functional as F

from monsterpp.core.errors import InputError
from ..layers import ConvNormAct, UpConcat


@dataclass
class StereoOutput:
    """Training-mode outputs. Disparities are ``(B, 1, H, W)`` at input resolution, in pixels.

    * ``disp``: final prediction (same as the last entry of ``disp_preds``).
    * ``init_disp``: the geometry-encoding-volume regression, upsampled.
    * ``disp_preds``: every intermediate prediction in official order (used by the loss).
    * ``depth_mono``: the monocular branch's relative inverse depth before alignment.
    """

    disp: torch.Tensor
    init_disp: torch.Tensor
    disp_preds: List[torch.Tensor] = field(default_factory=list)
    depth_mono: Optional[torch.Tensor] = None


def resolve_call(config, left: torch.Tensor, right: torch.Tensor, iters: Optional[int],
                 max_disp: Optional[int], min_size: int = 32) -> Tuple[int, int]:
    """Validate a forward call (shapes only, no host sync) and fill in defaults.

    Returns ``(iters, max_disp)``; raises :class:`~monsterpp.core.errors.InputError` naming the problem.
    """
    if left.dim() != 4 or left.shape[1] != 3 or left.shape != right.shape:
        raise InputError(f"expected left and right of equal shape (B, 3, H, W), got "
                         f"{tuple(left.shape)} and {tuple(right.shape)}")
    h, w = left.shape[-2:]
    if h % 32 or w % 32:
        raise InputError(f"H and W must be multiples of 32 (pad the images), got {h}x{w}")
    if h < min_size or w < min_size:
        raise InputError(f"images must be at least {min_size}x{min_size} pixels for this model "
                         f"(its coarsest feature level is 1/32), got {h}x{w}")
    iters = config.iters if iters is None else int(iters)
    if iters < 1:
        raise InputError(f"iters must be >= 1, got {iters}")
    max_disp = config.max_disp if max_disp is None else int(max_disp)
    if max_disp < 32 or max_disp % 32:
        raise InputError(f"max_disp must be a positive multiple of 32, got {max_disp}")
    return iters, max_disp


def check_init_disp(init_disp: Optional[torch.Tensor], left: torch.Tensor) -> None:
    """A warm-start disparity must be ``(B, 1, H, W)`` like the images (shape check only, no host sync)."""
    if init_disp is None:
        return
    b, _, h, w = left.shape
    if init_disp.dim() != 4 or tuple(init_disp.shape) != (b, 1, h, w):
        raise InputError(f"init_disp must be (B, 1, H, W) = {(b, 1, h, w)} like the images, "
                         f"got {tuple(init_disp.shape)}")
    if not init_disp.is_floating_point():
        raise InputError(f"init_disp must be a floating-point disparity in pixels, got {init_disp.dtype}")


def downsample_disparity(disp: torch.Tensor, factor: int) -> torch.Tensor:
    """Full-resolution disparity ``(B, 1, H, W)`` in pixels -> ``(B, 1, H/f, W/f)`` in pixels of that level.

    Area averaging, the adjoint of the convex upsamplers' footprint: every coarse pixel summarises
    exactly the ``f x f`` block it will be upsampled back onto (bilinear sampling at stride ``f``
    would read only a few of those pixels and alias thin structures). Values are divided by ``f``
    because disparity is measured in pixels of the level.
    """
    return F.avg_pool2d(disp.float(), factor) / factor


def check_confidence_call(return_confidence: bool, test_mode: bool) -> None:
    """Confidence is a test-mode output; training-mode forwards return a :class:`StereoOutput`."""
    if return_confidence and not test_mode:
        raise InputError("return_confidence=True needs test_mode=True (training-mode forwards return StereoOutput)")


def normalize_image(img: torch.Tensor) -> torch.Tensor:
    """RGB in [0, 255] -> [-1, 1]. The official model feeds this (not ImageNet statistics) to
    both the CNN stems and the DINOv2 encoder, and the released weights expect it."""
    return (2 * (img / 255.0) - 1.0).contiguous()


def stem(cin: int, cout: int) -> nn.Sequential:
    """Stride-2 conv + IN + LeakyReLU, then 3x3 conv + IN + ReLU."""
    return nn.Sequential(
        ConvNormAct(cin, cout, kernel_size=3, stride=2, padding=1, norm="instance"),
        nn.Conv2d(cout, cout, 3, 1, 1, bias=False), nn.InstanceNorm2d(cout), nn.ReLU(),
    )


def _conv_in_relu(cin: int, cout: int, k: int) -> nn.Sequential:
    return nn.Sequential(nn.Conv2d(cin, cout, k, 1, k // 2), nn.InstanceNorm2d(cout), nn.ReLU())


def _per_level(features: "int | Sequence[int]", levels: int) -> Tuple[int, ...]:
    return (int(features),) * levels if isinstance(features, int) else tuple(int(f) for f in features)


class FeatureTransfer(nn.Module):
    """Turns a four-level feature pyramid (the prior's, ``features`` channels per level: one number for
    all, or one per level) into matching features ``[1/4, 1/8, 1/16, (1/32)]`` of ``dims`` channels
    (official: 48, 64, 192, 160) by a top-down path with residual 1x1 skips.

    ``levels=4`` (accuracy model) starts at 1/32; ``levels=3`` (real-time model) at 1/16.
    """

    def __init__(self, features: "int | Sequence[int]", levels: int = 4,
                 dims: Sequence[int] = (48, 64, 192, 160)) -> None:
        super().__init__()
        self.levels = levels
        f4, f8, f16, f32 = _per_level(features, 4) if levels == 4 else _per_level(features, 3) + (0,)
        d4, d8, d16, d32 = dims
        self.conv4x = _conv_in_relu(d4 + f4, d4, 5)
        self.conv8x = _conv_in_relu(d8 + f8, d8, 5)
        if levels == 4:
            self.conv16x = _conv_in_relu(d16 + f16, d16, 5)
            self.conv32x = _conv_in_relu(f32, d32, 3)
            self.conv_up_32x = nn.ConvTranspose2d(d32, d16, 3, padding=1, output_padding=1, stride=2, bias=False)
        else:
            self.conv16x = _conv_in_relu(f16, d16, 5)
        self.conv_up_16x = nn.ConvTranspose2d(d16, d8, 3, padding=1, output_padding=1, stride=2, bias=False)
        self.conv_up_8x = nn.ConvTranspose2d(d8, d4, 3, padding=1, output_padding=1, stride=2, bias=False)
        self.res_16x = nn.Conv2d(f16, d16, 1)
        self.res_8x = nn.Conv2d(f8, d8, 1)
        self.res_4x = nn.Conv2d(f4, d4, 1)

    def forward(self, feats: Sequence[torch.Tensor]) -> List[torch.Tensor]:
        if self.levels == 4:
            f32 = self.conv32x(feats[3])
            f16 = self.conv16x(torch.cat((feats[2], self.conv_up_32x(f32)), 1)) + self.res_16x(feats[2])
        else:
            f16 = self.conv16x(feats[2]) + self.res_16x(feats[2])
        f8 = self.conv8x(torch.cat((feats[1], self.conv_up_16x(f16)), 1)) + self.res_8x(feats[1])
        f4 = self.conv4x(torch.cat((feats[0], self.conv_up_8x(f8)), 1)) + self.res_4x(feats[0])
        return [f4, f8, f16, f32] if self.levels == 4 else [f4, f8, f16]


class ContextTransfer(nn.Module):
    """GRU context per level from the prior's features (``features``: one width or one per level) and
    the CNN stems (1/4, 1/8, 1/16).

    ``stem_dims``: the stems' widths at (1/4, 1/8, 1/16). Returns ``[c4, c8, c16]``, each
    ``(B, out_dims[i], ., .)``.
    """

    def __init__(self, features: "int | Sequence[int]", out_dims: Sequence[int],
                 stem_dims: Sequence[int] = (48, 96, 192)) -> None:
        super().__init__()
        f = _per_level(features, 3)
        self.res_16x = nn.Conv2d(f[2] + stem_dims[2], out_dims[2], 3, padding=1)
        self.res_8x = nn.Conv2d(f[1] + stem_dims[1], out_dims[1], 3, padding=1)
        self.res_4x = nn.Conv2d(f[0] + stem_dims[0], out_dims[0], 3, padding=1)

    def forward(self, feats: Sequence[torch.Tensor], stem4, stem8, stem16) -> List[torch.Tensor]:
        return [
            self.res_4x(torch.cat((feats[0], stem4), 1)),
            self.res_8x(torch.cat((feats[1], stem8), 1)),
            self.res_16x(torch.cat((feats[2], stem16), 1)),
        ]


class CNNPyramid(nn.Module):
    """The stereo branch's own features where the prior's are not shared (the ablation rows without
    "feature sharing", and the baseline without a monocular branch): a plain convolutional encoder,
    ``(B, 3, H, W)`` in [-1, 1] -> ``[1/4, 1/8, 1/16, 1/32]`` with ``channels`` channels each (the widths
    the feature transfer and context networks take from a prior)."""

    def __init__(self, channels: Sequence[int]) -> None:
        super().__init__()
        c4, c8, c16, c32 = (int(c) for c in channels)
        self.stem = nn.Sequential(ConvNormAct(3, c4, kernel_size=3, stride=2, padding=1, norm="instance"),
                                  ConvNormAct(c4, c4, kernel_size=3, stride=2, padding=1, norm="instance"))
        self.down8 = ConvNormAct(c4, c8, kernel_size=3, stride=2, padding=1, norm="instance")
        self.down16 = ConvNormAct(c8, c16, kernel_size=3, stride=2, padding=1, norm="instance")
        self.down32 = ConvNormAct(c16, c32, kernel_size=3, stride=2, padding=1, norm="instance")
        self.refine = nn.ModuleList(ConvNormAct(c, c, kernel_size=3, padding=1, norm="instance")
                                    for c in (c4, c8, c16, c32))

    def forward(self, x: torch.Tensor) -> List[torch.Tensor]:
        f4 = self.stem(x)
        f8 = self.down8(f4)
        f16 = self.down16(f8)
        f32 = self.down32(f16)
        return [r(f) for r, f in zip(self.refine, (f4, f8, f16, f32))]


def neighbourhood3x3(x: torch.Tensor) -> torch.Tensor:
    """The 3x3 neighbourhood of every pixel, zero padded: ``(B, 1, h, w) -> (B, 9, h, w)``.

    Same values and channel order as ``F.unfold(x, 3, padding=1)`` (row-major over the window),
    written as shifted slices so it exports to ONNX and compiles without an im2col kernel.
    """
    h, w = x.shape[-2:]
    p = F.pad(x, (1, 1, 1, 1))
    return torch.cat([p[:, :, dy:dy + h, dx:dx + w] for dy in range(3) for dx in range(3)], dim=1)


def context_upsample(disp_low: torch.Tensor, weights: torch.Tensor, factor: int = 4) -> torch.Tensor:
    """Convex upsampling: each output pixel mixes the 3x3 neighbourhood of its low-res pixel.

    ``disp_low (B, 1, h, w)``, ``weights (B, 9, factor*h, factor*w)`` (softmax over 9) ->
    ``(B, 1, factor*h, factor*w)``. The caller scales disparities to the new resolution.
    """
    h, w = disp_low.shape[-2:]
    patches = F.interpolate(neighbourhood3x3(disp_low), (h * factor, w * factor), mode="nearest")
    return (patches * weights).sum(1, keepdim=True)


class ConvexUpsampler(nn.Module):
    """Learned 4x upsampling of a 1/4 disparity from GRU mask features and the 1/2 stem.

    ``forward(disp (B, 1, h, w), mask_feat (B, C, h, w), stem2 (B, S, 2h, 2w))`` -> ``(B, 1, 4h, 4w)``
    with disparities multiplied by 4 (from 1/4-resolution pixels to full-resolution pixels);
    ``C = in_channels``, ``S = skip_channels`` (official 32).
    """

    def __init__(self, in_channels: int = 32, norm: str = "batch", skip_channels: int = 32) -> None:
        super().__init__()
        self.up2 = UpConcat(in_channels, skip_channels, deconv=True, norm=norm)
        self.head = nn.ConvTranspose2d(2 * skip_channels, 9, kernel_size=4, stride=2, padding=1)

    def weights(self, mask_feat: torch.Tensor, stem2: torch.Tensor) -> torch.Tensor:
        # float32 softmax: under bf16 autocast the mixing weights would carry ~0.4 % relative error,
        # i.e. that fraction of the disparity itself
        return F.softmax(self.head(self.up2(mask_feat, stem2)).float(), 1)

    def forward(self, disp: torch.Tensor, mask_feat: torch.Tensor, stem2: torch.Tensor) -> torch.Tensor:
        return context_upsample(disp * 4.0, self.weights(mask_feat, stem2))
