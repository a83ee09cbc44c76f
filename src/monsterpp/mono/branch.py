"""The monocular branch as MonSter++ runs it: one frozen ViT pass over both views."""

from __future__ import annotations

from typing import List, Tuple

import torch
import torch.nn as nn
import torch.nn.functional as F

from .dinov2 import build_vit
from .dpt import DPT_CONFIGS, INTERMEDIATE_LAYERS, DPTFeatureHead, DPTHead


class MonoBranch(nn.Module):
    """DINOv2 encoder + Depth Anything V2 depth head + MonSter++ feature head.

    ``forward(left, right)`` takes both views normalised to ``[-1, 1]``, ``(B, 3, H, W)``, with
    ``H * scale`` and ``W * scale`` multiples of 14 (``scale = 14/16`` and H, W multiples of 16
    gives a 1/16 patch grid). Returns the left view's relative inverse depth
    ``(B, 1, 14 * ph, 14 * pw)`` (non-negative, at the ViT input resolution) and the feature
    pyramids of both views, each a list ``[1/4, 1/8, 1/16, 1/32]`` of ``(B, F, ., .)`` maps.

    The feature head's projections take ``out_channels[-1]`` input channels (as the official
    decoder is built), which equals the ViT width for every encoder size.
    """

    def __init__(self, encoder: str, scale: float = 14 / 16) -> None:
        super().__init__()
        self.encoder_name = encoder
        self.layers = INTERMEDIATE_LAYERS[encoder]
        self.scale = scale
        self.encoder = build_vit(encoder)
        cfg = DPT_CONFIGS[encoder]
        self.depth_head = DPTHead(self.encoder.embed_dim, cfg)
        self.feature_head = DPTFeatureHead(cfg.out_channels[-1], cfg)
        self.features = cfg.features

    def forward(
        self, left: torch.Tensor, right: torch.Tensor
    ) -> Tuple[torch.Tensor, List[torch.Tensor], List[torch.Tensor]]:
        b = left.shape[0]
        # Both views in one batch: the encoder is the most expensive part of the model and the
        # views are independent, so batching halves the kernel launches for the same result.
        x = torch.cat((left, right), 0)
        # With align_corners=True the sampling grid depends only on the output size, which
        # PyTorch derives from the scale factor exactly as the official code does.
        x = F.interpolate(x, scale_factor=self.scale, mode="bilinear", align_corners=True)
        ph, pw = x.shape[-2] // 14, x.shape[-1] // 14
        tokens = self.encoder.get_intermediate_layers(x, self.layers)
        # float32 even under bf16 autocast: the monocular map becomes a disparity (tens of pixels)
        # that the refinement iterates on, where bf16's 8-bit mantissa would cost ~0.25 px.
        depth = F.relu(self.depth_head([t[:b] for t in tokens], ph, pw)).float()
        feats = self.feature_head(tokens, ph, pw)
        return depth, [f[:b] for f in feats], [f[b:] for f in feats]
