"""3-D hourglass that turns a correlation volume into the geometry encoding volume."""

from __future__ import annotations

from typing import Sequence

import torch
import torch.nn as nn

from ..layers import ConvNormAct, FeatureAttention


def _conv3d(cin: int, cout: int, k: int = 3, stride: int = 1) -> ConvNormAct:
    return ConvNormAct(cin, cout, kernel_size=k, stride=stride, padding=k // 2, is_3d=True)


class Hourglass(nn.Module):
    """Three stride-2 3-D stages and two up stages, each gated by image features (IGEV-style).

    ``forward(volume (B, C, D, H, W), features)`` where ``features[1..3]`` are the left image
    features at 2x, 4x and 8x the volume's stride with ``feat_channels`` channels. Returns
    ``(B, 8, D, H, W)``. D, H, W must be divisible by 8.
    """

    def __init__(self, in_channels: int, feat_channels: Sequence[int] = (64, 192, 160)) -> None:
        super().__init__()
        c = in_channels
        f8, f16, f32 = feat_channels
        self.conv1 = nn.Sequential(_conv3d(c, 2 * c, stride=2), _conv3d(2 * c, 2 * c))
        self.conv2 = nn.Sequential(_conv3d(2 * c, 4 * c, stride=2), _conv3d(4 * c, 4 * c))
        self.conv3 = nn.Sequential(_conv3d(4 * c, 6 * c, stride=2), _conv3d(6 * c, 6 * c))
        up = dict(kernel_size=4, stride=2, padding=1, deconv=True, is_3d=True)
        self.conv3_up = ConvNormAct(6 * c, 4 * c, **up)
        self.conv2_up = ConvNormAct(4 * c, 2 * c, **up)
        self.conv1_up = ConvNormAct(2 * c, 8, act=None, apply_norm=False, **up)
        self.agg_0 = nn.Sequential(_conv3d(8 * c, 4 * c, k=1), _conv3d(4 * c, 4 * c), _conv3d(4 * c, 4 * c))
        self.agg_1 = nn.Sequential(_conv3d(4 * c, 2 * c, k=1), _conv3d(2 * c, 2 * c), _conv3d(2 * c, 2 * c))
        self.feature_att_8 = FeatureAttention(2 * c, f8)
        self.feature_att_16 = FeatureAttention(4 * c, f16)
        self.feature_att_32 = FeatureAttention(6 * c, f32)
        self.feature_att_up_16 = FeatureAttention(4 * c, f16)
        self.feature_att_up_8 = FeatureAttention(2 * c, f8)

    def forward(self, x: torch.Tensor, features: Sequence[torch.Tensor]) -> torch.Tensor:
        conv1 = self.feature_att_8(self.conv1(x), features[1])
        conv2 = self.feature_att_16(self.conv2(conv1), features[2])
        conv3 = self.feature_att_32(self.conv3(conv2), features[3])
        conv2 = self.agg_0(torch.cat((self.conv3_up(conv3), conv2), dim=1))
        conv2 = self.feature_att_up_16(conv2, features[2])
        conv1 = self.agg_1(torch.cat((self.conv2_up(conv2), conv1), dim=1))
        conv1 = self.feature_att_up_8(conv1, features[1])
        return self.conv1_up(conv1)
