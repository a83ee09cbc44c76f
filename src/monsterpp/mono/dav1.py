"""Depth Anything V1 (``DPT_DINOv2``): a DINOv2 ViT and a DPT depth head, as a standalone prior.

The network is the Depth Anything V2 one of :mod:`.dinov2` and :mod:`.dpt` with two differences:

* the head reads the encoder's **last four** blocks (V2 reads fixed, spread-out blocks);
* the head's output (at 14 x the patch grid) is resized to the input size (bilinear, corners
  aligned) before the final ReLU, so inputs that are not multiples of 14 still get a full-size map.

The released configurations use neither the class token (``use_clstoken``) nor batch norm in the
fusion blocks (``use_bn``), exactly as V2, so neither is modelled here.

Key names follow the official checkpoints: ``pretrained.*`` (DINOv2), ``depth_head.*`` (DPT).
"""

from __future__ import annotations

from typing import Optional, Sequence

import torch
import torch.nn as nn
import torch.nn.functional as F

from .dinov2 import build_vit
from .dpt import DPT_CONFIGS, DPTConfig, DPTHead

#: ImageNet statistics of the network input: ``(image / 255 - mean) / std``.
DAV1_MEAN = (0.485, 0.456, 0.406)
DAV1_STD = (0.229, 0.224, 0.225)

#: Encoder sizes Depth Anything V1 was released in.
DAV1_ENCODERS = ("vits", "vitb", "vitl")


class DepthAnythingV1(nn.Module):
    """Depth Anything V1 relative inverse depth.

    ``forward(x)``: ``x`` ``(B, 3, H, W)`` ImageNet-normalised RGB (see :data:`DAV1_MEAN`), ``H`` and
    ``W`` ideally multiples of 14 (the patch size; otherwise the ViT drops the remainder and the
    output is resized up to ``H x W``). Returns ``(B, H, W)``, non-negative.

    ``features`` / ``out_channels`` default to the released values for ``encoder``
    (vits 64 / [48, 96, 192, 384], vitb 128 / [96, 192, 384, 768], vitl 256 / [256, 512, 1024, 1024]).
    """

    def __init__(
        self,
        encoder: str = "vitl",
        features: Optional[int] = None,
        out_channels: Optional[Sequence[int]] = None,
    ) -> None:
        super().__init__()
        if encoder not in DAV1_ENCODERS:
            raise ValueError(f"Depth Anything V1 has no {encoder!r} encoder; expected one of {DAV1_ENCODERS}")
        default = DPT_CONFIGS[encoder]
        cfg = DPTConfig(
            default.features if features is None else int(features),
            default.out_channels if out_channels is None else tuple(int(c) for c in out_channels),
        )
        self.encoder_name = encoder
        self.pretrained = build_vit(encoder)
        depth = len(self.pretrained.blocks)
        self.layers = tuple(range(depth - 4, depth))
        self.depth_head = DPTHead(self.pretrained.embed_dim, cfg)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h, w = x.shape[-2:]
        patch = self.pretrained.patch_size
        tokens = self.pretrained.get_intermediate_layers(x, self.layers)
        depth = self.depth_head(tokens, h // patch, w // patch)
        if tuple(depth.shape[-2:]) != (h, w):
            # Corner-aligned resampling to the same size is the identity, so it is only done when
            # the input is not a multiple of the patch size.
            depth = F.interpolate(depth, size=(h, w), mode="bilinear", align_corners=True)
        return F.relu(depth).squeeze(1)


def dav1_input(image: torch.Tensor) -> torch.Tensor:
    """Network input from RGB ``image`` ``(B, 3, H, W)`` in 0..255: ``(image/255 - mean) / std``."""
    mean = torch.tensor(DAV1_MEAN, dtype=image.dtype, device=image.device).view(1, 3, 1, 1)
    std = torch.tensor(DAV1_STD, dtype=image.dtype, device=image.device).view(1, 3, 1, 1)
    return (image / 255.0 - mean) / std
