"""Geometry encoding volume lookup (IGEV): samples of the aggregated volume and of the
all-pairs correlation around the current disparity, over a small pyramid.

The same lookup serves the MVS model (:meth:`GeometryEncodingVolume.along_hypotheses`): there
the lookup axis is the depth-hypothesis index and the raw plane-sweep cost takes the place of
the all-pairs correlation."""

from __future__ import annotations

from typing import List, Optional

import torch
import torch.nn.functional as F


def _sample_1d(volume: torch.Tensor, x: torch.Tensor, padding_mode: str = "zeros") -> torch.Tensor:
    """Linear interpolation along the last axis (zeros or clamped values outside).

    ``volume (N, C, 1, L)``, ``x (N, 1, K, 1)`` positions in samples -> ``(N, C, 1, K)``.
    grid_sample with corners aligned maps -1..1 to the first..last sample, as the reference does.
    """
    length = volume.shape[-1]
    gx = 2 * x / (length - 1) - 1
    grid = torch.cat([gx, torch.zeros_like(gx)], dim=-1)
    return F.grid_sample(volume, grid, mode="bilinear", padding_mode=padding_mode, align_corners=True)


class GeometryEncodingVolume:
    """Precomputed pyramids; calling it with a disparity map returns the lookup features.

    ``left``, ``right``: matching features ``(B, C, H, W)``; ``volume``: ``(B, G, D, H, W)``.
    ``__call__(disp (B, 1, H, W), coords (B, H, W, 1))`` returns
    ``(B, levels * (G + 1) * (2r + 1), H, W)``: per level, G x (2r+1) volume samples around ``disp``
    and (2r+1) correlation samples around the matched column ``x - disp``.

    ``padding_mode``: ``"zeros"`` (accuracy model) or ``"border"`` (real-time model), as the
    respective official models sample. ``fixed_center``: for a *local* volume whose hypotheses
    are already centred on the previous estimate, the real-time model reads the volume at this
    constant index (``D // 2``) instead of at ``disp``; only the correlation part follows ``disp``.
    """

    def __init__(self, left: Optional[torch.Tensor], right: Optional[torch.Tensor], volume: torch.Tensor,
                 num_levels: int = 2, radius: int = 4, padding_mode: str = "zeros",
                 fixed_center: Optional[int] = None, cost: Optional[torch.Tensor] = None) -> None:
        self.num_levels = num_levels
        self.radius = radius
        self.padding_mode = padding_mode
        self.fixed_center = fixed_center
        b, c, d, h, w = volume.shape
        geo = volume.permute(0, 3, 4, 1, 2).reshape(b * h * w, c, 1, d)
        # ``cost`` given: the second part is read along the hypothesis axis at the same index as
        # the volume (MVS); otherwise it is the stereo all-pairs correlation read at ``x - disp``.
        self.corr_along_index = cost is not None
        if cost is not None:
            corr = cost.permute(0, 3, 4, 1, 2).reshape(b * h * w, 1, 1, d)
        else:
            corr = torch.einsum("bchw,bchv->bhwv", left, right).reshape(b * h * w, 1, 1, right.shape[-1])
        self.geo_pyramid: List[torch.Tensor] = [geo]
        self.corr_pyramid: List[torch.Tensor] = [corr]
        for _ in range(num_levels - 1):
            geo = F.avg_pool2d(geo, [1, 2], stride=[1, 2])
            corr = F.avg_pool2d(corr, [1, 2], stride=[1, 2])
            self.geo_pyramid.append(geo)
            self.corr_pyramid.append(corr)

    @classmethod
    def along_hypotheses(cls, volume: torch.Tensor, cost: torch.Tensor, num_levels: int = 2,
                         radius: int = 4) -> "GeometryEncodingVolume":
        """The MVS lookup: ``volume (B, G, D, H, W)`` (aggregated) and ``cost (B, 1, D, H, W)`` (the raw
        plane-sweep similarity), both sampled around a continuous hypothesis index; call it as
        ``geo(index (B, 1, H, W))``. Same output layout as the stereo lookup."""
        if cost.dim() != 5 or cost.shape[1] != 1 or cost.shape[2:] != volume.shape[2:]:
            raise ValueError(f"cost must be (B, 1, D, H, W) matching the volume {tuple(volume.shape)}, "
                             f"got {tuple(cost.shape)}")
        return cls(None, None, volume, num_levels=num_levels, radius=radius, cost=cost)

    def __call__(self, disp: torch.Tensor, coords: Optional[torch.Tensor] = None) -> torch.Tensor:
        r = self.radius
        b, _, h, w = disp.shape
        dx = torch.linspace(-r, r, 2 * r + 1, device=disp.device, dtype=disp.dtype).view(1, 1, 2 * r + 1, 1)
        d = disp.reshape(b * h * w, 1, 1, 1)
        x = None if self.corr_along_index else coords.reshape(b * h * w, 1, 1, 1)
        out = []
        pad = self.padding_mode
        for i in range(self.num_levels):
            f = 2 ** i
            if self.fixed_center is None:
                centre = dx + d / f
            else:
                centre = (dx + float(self.fixed_center)).expand(b * h * w, 1, 2 * r + 1, 1)
            out.append(_sample_1d(self.geo_pyramid[i], centre, pad).view(b, h, w, -1))
            pos = d / f + dx if x is None else x / f - d / f + dx
            out.append(_sample_1d(self.corr_pyramid[i], pos, pad).view(b, h, w, -1))
        return torch.cat(out, dim=-1).permute(0, 3, 1, 2).contiguous().float()
