"""Fusion of per-view depth maps into one point cloud with a geometric-consistency filter.

For each pixel ``p`` of a reference depth map with depth ``d``: back-project to ``X``, project ``X``
into a neighbouring view, read that view's depth there (bilinear, only where all four neighbours
are valid), back-project that point and project it into the reference again, landing at ``p'``
with depth ``d'``. The pixel is consistent with the neighbour when

    |p' - p| < reproj_px   and   |d' - d| / d < rel_depth,

and is kept when it is consistent with at least ``min_views`` neighbours (capped at the number of
neighbours it has, so a three-view scene can still fuse). The kept point is placed at the mean of
``d`` and the consistent ``d'`` along the reference ray and coloured from the reference image.

Defaults are those of the MVSNet evaluation code (``MVSNet_pytorch`` / CasMVSNet ``eval.py``,
``check_geometric_consistency``): ``reproj_px = 1``, ``rel_depth = 0.01``, ``min_views = 3``, and the
same depth averaging. (COLMAP's ``stereo_fusion`` defaults are looser in reprojection, 2 px, with the
same 1 % depth error and at least 5 pixels per fused point.) MVSNet additionally drops pixels with a
probability below 0.8; our confidence comes from different models, so ``min_confidence`` is 0
(off) by default. Neighbours default to the ``max_neighbors = 10`` best other views by the
view-selection score (pair.txt holds 10 as well).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import List, Optional, Sequence, Tuple

import numpy as np

from monsterpp.data.cameras import project

__all__ = ["FusionOptions", "DepthView", "FusionResult", "check_consistency", "fuse_depth_maps"]


@dataclass
class FusionOptions:
    reproj_px: float = 1.0
    rel_depth: float = 0.01
    min_views: int = 3
    min_confidence: float = 0.0
    max_neighbors: int = 10


@dataclass
class DepthView:
    """A predicted depth map ``(H, W)`` (0 or non-finite = none) with its camera and image ``(H, W, 3)``."""

    depth: np.ndarray
    K: np.ndarray
    pose: np.ndarray
    image: np.ndarray
    confidence: Optional[np.ndarray] = None

    def valid(self, min_confidence: float = 0.0) -> np.ndarray:
        ok = np.isfinite(self.depth) & (self.depth > 0)
        if self.confidence is not None and min_confidence > 0:
            ok &= self.confidence >= min_confidence
        return ok


@dataclass
class FusionResult:
    points: np.ndarray          # (M, 3) float32 world coordinates
    colors: np.ndarray          # (M, 3) uint8
    masks: List[np.ndarray] = field(default_factory=list)    # per view, the pixels kept
    counts: List[np.ndarray] = field(default_factory=list)   # per view, consistent neighbours per pixel


def _bilinear(depth: np.ndarray, valid: np.ndarray, u: np.ndarray, v: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    h, w = depth.shape
    inside = (u >= 0) & (u <= w - 1) & (v >= 0) & (v <= h - 1)
    uu, vv = np.where(inside, u, 0.0), np.where(inside, v, 0.0)
    x0, y0 = np.floor(uu).astype(np.int64), np.floor(vv).astype(np.int64)
    x1, y1 = np.minimum(x0 + 1, w - 1), np.minimum(y0 + 1, h - 1)
    fx, fy = uu - x0, vv - y0
    ok = inside & valid[y0, x0] & valid[y0, x1] & valid[y1, x0] & valid[y1, x1]
    d = (depth[y0, x0] * (1 - fx) * (1 - fy) + depth[y0, x1] * fx * (1 - fy)
         + depth[y1, x0] * (1 - fx) * fy + depth[y1, x1] * fx * fy)
    return np.where(ok, d, 0.0), ok


def _to_world(u: np.ndarray, v: np.ndarray, d: np.ndarray, K: np.ndarray, pose: np.ndarray) -> np.ndarray:
    cam = np.linalg.solve(np.asarray(K, np.float64), np.stack([u * d, v * d, d], 0))
    return (pose[:3, :3].T @ (cam - pose[:3, 3:4])).T


def check_consistency(ref: DepthView, src: DepthView, ref_valid: np.ndarray, src_valid: np.ndarray,
                      reproj_px: float = 1.0, rel_depth: float = 0.01) -> Tuple[np.ndarray, np.ndarray]:
    """Per reference pixel: consistent with ``src`` (bool (H, W)) and the reprojected depth ``d'`` (0 elsewhere)."""
    h, w = ref.depth.shape
    v, u = np.nonzero(ref_valid)
    d = ref.depth[v, u].astype(np.float64)
    uf, vf = u.astype(np.float64), v.astype(np.float64)
    X = _to_world(uf, vf, d, ref.K, ref.pose)
    uv, z = project(X, src.K, src.pose)
    front = z > 0
    us, vs = np.where(front, uv[:, 0], -1.0), np.where(front, uv[:, 1], -1.0)
    ds, ok = _bilinear(src.depth.astype(np.float64), src_valid, us, vs)
    ok &= front
    X2 = _to_world(us[ok], vs[ok], ds[ok], src.K, src.pose)
    uv2, z2 = project(X2, ref.K, ref.pose)
    err = np.hypot(uv2[:, 0] - uf[ok], uv2[:, 1] - vf[ok])
    rel = np.abs(z2 - d[ok]) / d[ok]
    good = (err < reproj_px) & (rel < rel_depth) & (z2 > 0)
    mask = np.zeros((h, w), bool)
    dre = np.zeros((h, w))
    idx = np.flatnonzero(ok)[good]
    mask[v[idx], u[idx]] = True
    dre[v[idx], u[idx]] = z2[good]
    return mask, dre


def fuse_depth_maps(views: Sequence[DepthView], neighbors: Optional[Sequence[Sequence[int]]] = None,
                    options: Optional[FusionOptions] = None) -> FusionResult:
    """Fuse ``views`` (module docstring); ``neighbors[i]`` lists the views checked against view ``i``
    (default: all others, first ``options.max_neighbors``)."""
    opt = options or FusionOptions()
    n = len(views)
    if neighbors is None:
        neighbors = [[j for j in range(n) if j != i][: opt.max_neighbors] for i in range(n)]
    valids = [v.valid(opt.min_confidence) for v in views]
    pts, cols, masks, counts = [], [], [], []
    for i, ref in enumerate(views):
        nb = [j for j in neighbors[i] if j != i][: opt.max_neighbors]
        count = np.zeros(ref.depth.shape, np.int64)
        dsum = np.where(valids[i], ref.depth, 0.0).astype(np.float64)
        for j in nb:
            m, dre = check_consistency(ref, views[j], valids[i], valids[j], opt.reproj_px, opt.rel_depth)
            count += m
            dsum += dre
        need = max(1, min(opt.min_views, len(nb)))
        keep = valids[i] & (count >= need) if nb else np.zeros_like(valids[i])
        v, u = np.nonzero(keep)
        d = dsum[v, u] / (count[v, u] + 1)
        pts.append(_to_world(u.astype(np.float64), v.astype(np.float64), d, ref.K, ref.pose))
        cols.append(ref.image[v, u])
        masks.append(keep)
        counts.append(count)
    points = np.concatenate(pts).astype(np.float32) if pts else np.zeros((0, 3), np.float32)
    colors = np.concatenate(cols).astype(np.uint8) if cols else np.zeros((0, 3), np.uint8)
    return FusionResult(points, colors, masks, counts)
