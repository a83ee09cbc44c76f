"""MiDaS v3.1 DPT on BEiT-L/16 512 (``DPTDepthModel(backbone="beitl16_512", non_negative=True)``).

A BEiT encoder (:mod:`.beit`) whose blocks 5, 11, 17 and 23 are reassembled into a four-level
pyramid, fused by the DPT refinement blocks of :mod:`.dpt` and decoded to relative inverse depth.
Key names follow the official checkpoints: ``pretrained.model.*`` (BEiT), ``pretrained.act_postprocessN.*``
(reassembly), ``scratch.*`` (neck, fusion, output head).

Compared with the Depth Anything heads: the class token is *projected* into every patch token
(``readout="project"``, MiDaS's default, used by this model); the reassembly lives in the
backbone (``act_postprocessN``) rather than in the head; the head doubles the resolution inside
``output_conv`` (to 16 x the patch grid, i.e. the input size) instead of resizing to 14 x the grid.
"""

from __future__ import annotations

from typing import Optional

import torch
import torch.nn as nn

from .beit import build_beit
from .dpt import FusionBlock

#: Blocks whose tokens feed the four levels, and the channels of those levels.
MIDAS_HOOKS = {"beitl16_512": (5, 11, 17, 23), "beitt16": (0, 1, 2, 3)}
MIDAS_OUT_CHANNELS = {"beitl16_512": (256, 512, 1024, 1024), "beitt16": (24, 48, 96, 96)}
#: The DPT features of each backbone (256 for the released model).
MIDAS_FEATURES = {"beitl16_512": 256, "beitt16": 32}
#: Network input normalisation: ``(image / 255 - 0.5) / 0.5``.
MIDAS_MEAN = (0.5, 0.5, 0.5)
MIDAS_STD = (0.5, 0.5, 0.5)


class ProjectReadout(nn.Module):
    """``(B, 1 + N, D) -> (B, N, D)``: each patch token concatenated with the class token, then
    ``Linear(2D, D)`` and GELU."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        self.project = nn.Sequential(nn.Linear(2 * dim, dim), nn.GELU())

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        patches = x[:, 1:]
        readout = x[:, :1].expand_as(patches)
        return self.project(torch.cat((patches, readout), dim=-1))


class Reassemble(nn.Module):
    """One pyramid level: readout, tokens to a map, 1x1 projection, then resampling (or none).

    ``forward(tokens (B, 1 + gh * gw, D), gh, gw) -> (B, C, s * gh, s * gw)``. The children are
    named ``0``, ``3`` and ``4`` after their places in the official ``nn.Sequential`` (whose ``1``
    and ``2`` are the parameter-free transpose and unflatten done here in ``forward``).
    """

    def __init__(self, dim: int, channels: int, resample: Optional[nn.Module]) -> None:
        super().__init__()
        self.add_module("0", ProjectReadout(dim))
        self.add_module("3", nn.Conv2d(dim, channels, 1))
        if resample is not None:
            self.add_module("4", resample)

    def forward(self, tokens: torch.Tensor, gh: int, gw: int) -> torch.Tensor:
        x = self._modules["0"](tokens)
        x = x.transpose(1, 2).reshape(x.shape[0], x.shape[-1], gh, gw)
        x = self._modules["3"](x)
        resample = self._modules.get("4")
        return x if resample is None else resample(x)


class MidasDPT(nn.Module):
    """MiDaS v3.1 DPT relative inverse depth.

    ``forward(x)``: ``x`` ``(B, 3, H, W)`` RGB normalised to ``[-1, 1]`` (:func:`midas_input`), ``H``
    and ``W`` multiples of 16 (the patch size; MiDaS's own resizing makes them multiples of 32).
    Returns ``(B, H, W)``, non-negative when ``non_negative`` (the released model).
    """

    def __init__(self, backbone: str = "beitl16_512", features: Optional[int] = None, non_negative: bool = True) -> None:
        super().__init__()
        features = MIDAS_FEATURES.get(backbone, 256) if features is None else int(features)
        if backbone not in MIDAS_HOOKS:
            raise ValueError(f"unsupported MiDaS backbone {backbone!r}; expected one of {sorted(MIDAS_HOOKS)}")
        self.hooks = MIDAS_HOOKS[backbone]
        oc = MIDAS_OUT_CHANNELS[backbone]
        self.pretrained = nn.Module()
        self.pretrained.model = build_beit(backbone)
        dim = self.pretrained.model.embed_dim
        resamplers = (
            nn.ConvTranspose2d(oc[0], oc[0], kernel_size=4, stride=4),
            nn.ConvTranspose2d(oc[1], oc[1], kernel_size=2, stride=2),
            None,
            nn.Conv2d(oc[3], oc[3], kernel_size=3, stride=2, padding=1),
        )
        for i, (c, resample) in enumerate(zip(oc, resamplers), start=1):
            setattr(self.pretrained, f"act_postprocess{i}", Reassemble(dim, c, resample))
        self.scratch = nn.Module()
        for i, c in enumerate(oc, start=1):
            setattr(self.scratch, f"layer{i}_rn", nn.Conv2d(c, features, 3, padding=1, bias=False))
            setattr(self.scratch, f"refinenet{i}", FusionBlock(features))
        self.scratch.output_conv = nn.Sequential(
            nn.Conv2d(features, features // 2, 3, padding=1),
            nn.Upsample(scale_factor=2, mode="bilinear", align_corners=True),
            nn.Conv2d(features // 2, 32, 3, padding=1),
            nn.ReLU(True),
            nn.Conv2d(32, 1, 1),
            nn.ReLU(True) if non_negative else nn.Identity(),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        patch = self.pretrained.model.patch_size
        gh, gw = x.shape[-2] // patch, x.shape[-1] // patch
        return self.decode(self.pretrained.model.forward_blocks(x, self.hooks), gh, gw)

    def decode(self, tokens, gh: int, gw: int) -> torch.Tensor:
        """The DPT part: the four hooked blocks' tokens ``(B, 1 + gh * gw, D)`` -> depth ``(B, 16 gh, 16 gw)``."""
        p, s = self.pretrained, self.scratch
        posts = (p.act_postprocess1, p.act_postprocess2, p.act_postprocess3, p.act_postprocess4)
        rns = (s.layer1_rn, s.layer2_rn, s.layer3_rn, s.layer4_rn)
        l1, l2, l3, l4 = (rn(post(t, gh, gw)) for rn, post, t in zip(rns, posts, tokens))
        p4 = s.refinenet4(l4, size=l3.shape[2:])
        p3 = s.refinenet3(p4, l3, size=l2.shape[2:])
        p2 = s.refinenet2(p3, l2, size=l1.shape[2:])
        p1 = s.refinenet1(p2, l1)
        return s.output_conv(p1).squeeze(1)


def midas_input(image: torch.Tensor) -> torch.Tensor:
    """Network input from RGB ``image`` ``(B, 3, H, W)`` in 0..255: ``(image/255 - 0.5) / 0.5``."""
    mean = torch.tensor(MIDAS_MEAN, dtype=image.dtype, device=image.device).view(1, 3, 1, 1)
    std = torch.tensor(MIDAS_STD, dtype=image.dtype, device=image.device).view(1, 3, 1, 1)
    return (image / 255.0 - mean) / std


__all__ = ["MidasDPT", "ProjectReadout", "Reassemble", "midas_input", "MIDAS_HOOKS"]
