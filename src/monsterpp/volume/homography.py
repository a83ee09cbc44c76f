"""Plane-sweep geometry for unrectified posed views (the MVS cost volume's parameter-free part).

Conventions (those of COLMAP, MVSNet and OpenCV): pinhole intrinsics ``K`` for the resolution of
the maps being warped, pixel centres at integer coordinates (column ``x``, row ``y``), camera axes
x right, y down, z forward, poses world-to-camera ``[R | t; 0 0 0 1]`` (``X_cam = R X_world + t``).
Depth is the camera-frame ``z`` of the reference view.

Depth hypotheses are fronto-parallel planes of the reference camera, spaced uniformly in log depth
between ``d_min`` and ``d_max`` (endpoints included), as the paper specifies. Every function here is
batched tensor math without host synchronisation, so it runs inside a ``forward`` that is exported
or compiled.
"""

from __future__ import annotations

from typing import Sequence, Tuple

import torch
import torch.nn.functional as F

from monsterpp.core.errors import InputError

__all__ = ["log_depth_hypotheses", "depth_to_index", "index_to_depth", "relative_pose", "scale_intrinsics",
           "homography_grid", "homography_warp", "variance_volume", "plane_sweep_variance", "fill_unseen",
           "warp_residual", "check_mvs_inputs"]


def log_depth_hypotheses(depth_range: torch.Tensor, num: int) -> torch.Tensor:
    """``depth_range (B, 2)`` of positive ``(d_min, d_max)`` -> ``(B, num)`` depths, uniform in log depth."""
    if num < 2:
        raise ValueError(f"need at least 2 depth hypotheses, got {num}")
    lo, hi = depth_range[:, :1].log(), depth_range[:, 1:2].log()
    t = torch.linspace(0.0, 1.0, num, device=depth_range.device, dtype=depth_range.dtype).view(1, num)
    return torch.exp(lo + (hi - lo) * t)


def depth_to_index(depth: torch.Tensor, depth_range: torch.Tensor, num: int) -> torch.Tensor:
    """Continuous hypothesis index of ``depth`` (any shape ``(B, ...)``): 0 at ``d_min``, ``num - 1`` at
    ``d_max``, linear in log depth (so it extrapolates beyond the range). Depths must be positive."""
    shape = (-1,) + (1,) * (depth.dim() - 1)
    lo = depth_range[:, 0].log().view(shape)
    hi = depth_range[:, 1].log().view(shape)
    return (depth.log() - lo) / (hi - lo) * (num - 1)


def index_to_depth(index: torch.Tensor, depth_range: torch.Tensor, num: int) -> torch.Tensor:
    """Inverse of :func:`depth_to_index`."""
    shape = (-1,) + (1,) * (index.dim() - 1)
    lo = depth_range[:, 0].log().view(shape)
    hi = depth_range[:, 1].log().view(shape)
    return torch.exp(lo + index / (num - 1) * (hi - lo))


def relative_pose(pose_ref: torch.Tensor, pose_src: torch.Tensor) -> torch.Tensor:
    """Reference-camera to source-camera transform ``pose_src @ inv(pose_ref)``; ``(B, 4, 4)`` each.

    The inverse of a rigid transform is written out (``[R^T | -R^T t]``), which is exact and avoids a
    general matrix inverse."""
    r, t = pose_ref[:, :3, :3], pose_ref[:, :3, 3:]
    inv = torch.zeros_like(pose_ref)
    inv[:, :3, :3] = r.transpose(1, 2)
    inv[:, :3, 3:] = -r.transpose(1, 2) @ t
    inv[:, 3, 3] = 1.0
    return pose_src @ inv


def scale_intrinsics(K: torch.Tensor, factor: float) -> torch.Tensor:
    """Intrinsics ``(..., 3, 3)`` for maps ``factor`` times the size (e.g. 0.25 for 1/4 features).

    With integer pixel centres, a map downsampled by ``s = 1 / factor`` (a pixel of it averaging an
    ``s x s`` block) has its pixel ``x'`` centred on full-resolution ``s x' + (s - 1) / 2``; hence
    ``f' = f / s`` and ``c' = (c - (s - 1) / 2) / s``."""
    s = 1.0 / factor
    out = K.clone()
    out[..., :2, :2] = K[..., :2, :2] / s
    out[..., :2, 2] = (K[..., :2, 2] - (s - 1.0) / 2.0) / s
    return out


def homography_grid(K_ref: torch.Tensor, K_src: torch.Tensor, ref_to_src: torch.Tensor, depths: torch.Tensor,
                    height: int, width: int, src_size: Tuple[int, int] = None,
                    eps: float = 1e-6) -> Tuple[torch.Tensor, torch.Tensor]:
    """Where each reference pixel lands in a source view for each depth hypothesis.

    ``K_ref``, ``K_src``: ``(B, 3, 3)``; ``ref_to_src``: ``(B, 4, 4)``; ``depths``: ``(B, D)`` (one
    plane per hypothesis) or ``(B, D, H, W)`` (per-pixel hypotheses). Returns ``grid (B, D, H, W, 2)``
    in ``grid_sample``'s normalised coordinates (corners aligned, so integer pixel centres map
    exactly) and ``valid (B, D, H, W)`` bool: the point is in front of the source camera and
    projects inside the source image (``src_size = (h, w)``, default the reference size).
    Invalid entries get coordinates far outside ``[-1, 1]`` so any sampling reads padding there.
    """
    b = K_ref.shape[0]
    hs, ws = src_size if src_size is not None else (height, width)
    dev, dt = K_ref.device, K_ref.dtype
    ys, xs = torch.meshgrid(torch.arange(height, device=dev, dtype=dt), torch.arange(width, device=dev, dtype=dt),
                            indexing="ij")
    pix = torch.stack([xs, ys, torch.ones_like(xs)], 0).view(1, 3, height * width)       # (1, 3, HW)
    rays = torch.linalg.solve(K_ref, pix.expand(b, 3, height * width))                  # z = 1 rays
    rot, trans = ref_to_src[:, :3, :3], ref_to_src[:, :3, 3:]
    # X_src = R (d * ray) + t = d * (R ray) + t, then project with K_src: linear in d per pixel.
    a = K_src @ (rot @ rays)                                                             # (B, 3, HW)
    c = K_src @ trans                                                                    # (B, 3, 1)
    if depths.dim() == 2:
        d = depths.view(b, -1, 1, 1)                                                     # (B, D, 1, 1)
        proj = a.unsqueeze(1) * d + c.unsqueeze(1)                                        # (B, D, 3, HW)
    else:
        d = depths.reshape(b, depths.shape[1], 1, height * width)
        proj = a.unsqueeze(1) * d + c.unsqueeze(1)
    z = proj[:, :, 2]
    front = z > eps
    zs = torch.where(front, z, torch.ones_like(z))
    u, v = proj[:, :, 0] / zs, proj[:, :, 1] / zs
    inside = (u >= 0) & (u <= ws - 1) & (v >= 0) & (v <= hs - 1)
    valid = front & inside
    gx = 2.0 * u / max(ws - 1, 1) - 1.0
    gy = 2.0 * v / max(hs - 1, 1) - 1.0
    far = torch.full_like(gx, 4.0)
    gx, gy = torch.where(valid, gx, far), torch.where(valid, gy, far)
    n_d = proj.shape[1]
    grid = torch.stack([gx, gy], dim=-1).view(b, n_d, height, width, 2)
    return grid, valid.view(b, n_d, height, width)


def homography_warp(src: torch.Tensor, K_ref: torch.Tensor, K_src: torch.Tensor, pose_ref: torch.Tensor,
                    pose_src: torch.Tensor, depths: torch.Tensor, ref_size: Tuple[int, int] = None
                    ) -> Tuple[torch.Tensor, torch.Tensor]:
    """Warp source-view maps ``src (B, C, h, w)`` into the reference view at every depth hypothesis.

    Intrinsics are those of the maps (see :func:`scale_intrinsics`); poses world-to-camera
    ``(B, 4, 4)``; ``depths (B, D)`` or ``(B, D, H, W)``; ``ref_size = (H, W)`` (default the source
    size). Returns ``warped (B, C, D, H, W)`` (bilinear, zeros where invalid) and ``valid
    (B, D, H, W)`` bool (in front of the source camera and inside its image).
    """
    b, ch, hs, ws = src.shape
    h, w = ref_size if ref_size is not None else (hs, ws)
    grid, valid = homography_grid(K_ref.float(), K_src.float(), relative_pose(pose_ref.float(), pose_src.float()),
                                  depths.float(), h, w, src_size=(hs, ws))
    n_d = grid.shape[1]
    warped = F.grid_sample(src, grid.view(b, n_d * h, w, 2).to(src.dtype), mode="bilinear",
                           padding_mode="zeros", align_corners=True)
    return warped.view(b, ch, n_d, h, w), valid


def variance_volume(ref: torch.Tensor, warped: Sequence[torch.Tensor], valid: Sequence[torch.Tensor],
                    num_groups: int) -> Tuple[torch.Tensor, torch.Tensor]:
    """MVSNet's variance cost over the views that see each voxel, pooled into channel groups.

    ``ref (B, C, H, W)`` reference features; ``warped``: per source view ``(B, C, D, H, W)``;
    ``valid``: per source view ``(B, D, H, W)``. For each voxel the mean and variance of the
    features are taken over the reference and the source views valid there (a source that does not
    see the voxel would otherwise add a spurious zero feature), and the variance is averaged over
    the ``C / num_groups`` channels of each group, giving ``(B, num_groups, D, H, W)`` -- the shape
    of the stereo model's group-wise correlation volume. Also returns the number of views used per
    voxel ``(B, 1, D, H, W)`` (1 means only the reference: the variance there carries no evidence).
    """
    b, c, h, w = ref.shape
    if c % num_groups:
        raise ValueError(f"{c} feature channels cannot be split into {num_groups} groups")
    n_d = warped[0].shape[2]
    r = ref.unsqueeze(2)
    total = r.expand(b, c, n_d, h, w)
    total_sq = (r * r).expand(b, c, n_d, h, w)
    count = torch.ones(b, 1, n_d, h, w, device=ref.device, dtype=ref.dtype)
    for f, m in zip(warped, valid):
        m = m.unsqueeze(1).to(ref.dtype)
        fm = f * m
        total = total + fm
        total_sq = total_sq + fm * f
        count = count + m
    mean = total / count
    var = (total_sq / count - mean * mean).clamp(min=0.0)
    var = var.view(b, num_groups, c // num_groups, n_d, h, w).mean(dim=2)
    return var, count


def plane_sweep_variance(ref: torch.Tensor, srcs: torch.Tensor, K_ref: torch.Tensor, K_srcs: torch.Tensor,
                         pose_ref: torch.Tensor, pose_srcs: torch.Tensor, depths: torch.Tensor, num_groups: int,
                         chunk: int = 0) -> Tuple[torch.Tensor, torch.Tensor]:
    """The N-view group-wise variance volume over plane hypotheses (:func:`variance_volume` of every
    source warped by :func:`homography_warp`).

    ``ref (B, C, h, w)``, ``srcs (B, S, C, h, w)`` feature maps; ``K_ref (B, 3, 3)``, ``K_srcs (B, S, 3, 3)``
    for the maps' resolution; ``pose_ref (B, 4, 4)``, ``pose_srcs (B, S, 4, 4)`` world-to-camera;
    ``depths (B, D)``. Returns ``(variance (B, G, D, h, w), count (B, 1, D, h, w))``.

    ``chunk`` > 0 sweeps that many planes at a time: the warped ``(B, C, chunk, h, w)`` source volumes
    then never exist for all D planes at once (forward peak memory; results are identical).
    """
    n_src, n_d = srcs.shape[1], depths.shape[1]
    step = chunk if chunk > 0 else n_d
    variances, counts = [], []
    for start in range(0, n_d, step):
        planes = depths[:, start:start + step]
        warped, valid = [], []
        for j in range(n_src):
            w, v = homography_warp(srcs[:, j], K_ref, K_srcs[:, j], pose_ref, pose_srcs[:, j], planes)
            warped.append(w)
            valid.append(v)
        var, cnt = variance_volume(ref, warped, valid, num_groups)
        variances.append(var)
        counts.append(cnt)
    if len(variances) == 1:
        return variances[0], counts[0]
    return torch.cat(variances, 2), torch.cat(counts, 2)


def fill_unseen(volume: torch.Tensor, count: torch.Tensor) -> torch.Tensor:
    """Replace the voxels no source view sees (``count == 1``: the variance of the reference alone is
    0, which would read as a perfect match) by a neutral value: the mean over the hypotheses of the
    same pixel that some source sees, or, for a pixel no source sees at any depth, the mean over all
    seen voxels of the sample. ``volume (B, G, D, h, w)``, ``count (B, 1, D, h, w)`` -> same shape.
    """
    seen = count > 1.5
    w = seen.to(volume.dtype)
    n_pix = w.sum(2, keepdim=True)                                                    # (B, 1, 1, h, w)
    pix_mean = (volume * w).sum(2, keepdim=True) / n_pix.clamp(min=1.0)               # (B, G, 1, h, w)
    all_mean = (volume * w).sum((2, 3, 4), keepdim=True) / w.sum((2, 3, 4), keepdim=True).clamp(min=1.0)
    fill = torch.where(n_pix > 0, pix_mean, all_mean)
    return torch.where(seen, volume, fill)


def warp_residual(ref: torch.Tensor, srcs: torch.Tensor, K_ref: torch.Tensor, K_srcs: torch.Tensor,
                  pose_ref: torch.Tensor, pose_srcs: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
    """Mean over the source views of ``warp(src, depth) - ref``, where the source sees the point.

    The multi-view form of the stereo "flaw" (feature-warping residual): ``ref (B, C, H, W)``,
    ``srcs (B, S, C, h, w)``, intrinsics of those maps ``K_ref (B, 3, 3)``, ``K_srcs (B, S, 3, 3)``,
    poses ``(B, 4, 4)`` / ``(B, S, 4, 4)``, per-pixel reference ``depth (B, 1, H, W)`` (positive).
    Returns ``(B, C, H, W)``; zero where no source sees the pixel at that depth.
    """
    total = torch.zeros_like(ref)
    count = torch.zeros_like(ref[:, :1])
    size = tuple(ref.shape[-2:])
    for j in range(srcs.shape[1]):
        w, v = homography_warp(srcs[:, j], K_ref, K_srcs[:, j], pose_ref, pose_srcs[:, j], depth, ref_size=size)
        m = v.to(ref.dtype)                                                           # (B, 1, H, W)
        total = total + (w[:, :, 0] - ref) * m
        count = count + m
    return total / count.clamp(min=1.0)


def _values_checkable(t: torch.Tensor) -> bool:
    """Value checks read tensors on the host: only where that costs no device sync and no graph break."""
    return t.device.type == "cpu" and not (torch.compiler.is_compiling() or torch.compiler.is_exporting())


def check_mvs_inputs(images: torch.Tensor, intrinsics: torch.Tensor, poses: torch.Tensor,
                     depth_range: torch.Tensor, multiple: int = 32, min_size: int = 64) -> None:
    """Raise :class:`~monsterpp.core.errors.InputError` naming what is wrong with an MVS call
    (``images (B, N, 3, H, W)``, ``intrinsics (B, N, 3, 3)``, ``poses (B, N, 4, 4)``,
    ``depth_range (B, 2)``; N >= 2; H and W multiples of ``multiple`` and at least ``min_size``).

    Shapes are always checked. The depth range's values (positive, finite, ``d_min < d_max``) are
    checked when ``depth_range`` is a CPU tensor outside graph capture; on an accelerator that would
    be a host synchronisation, so there the caller is trusted (the CLI and datasets check it).
    """
    if not isinstance(images, torch.Tensor) or images.dim() != 5 or images.shape[2] != 3:
        got = tuple(images.shape) if isinstance(images, torch.Tensor) else type(images).__name__
        raise InputError(f"expected images of shape (B, N, 3, H, W) (view 0 = reference), got {got}")
    b, n, _, h, w = images.shape
    if n < 2:
        raise InputError(f"multi-view stereo needs the reference and at least one source view (N >= 2), got N={n}")
    if multiple > 1 and (h % multiple or w % multiple):
        raise InputError(f"H and W must be multiples of {multiple} (pad or crop the views, adjusting K), "
                         f"got {h}x{w}")
    if h < min_size or w < min_size:
        raise InputError(f"images must be at least {min_size}x{min_size} pixels here, got {h}x{w}")
    for name, t, tail in (("intrinsics", intrinsics, (3, 3)), ("poses", poses, (4, 4))):
        if not isinstance(t, torch.Tensor) or tuple(t.shape) != (b, n) + tail:
            got = tuple(t.shape) if isinstance(t, torch.Tensor) else type(t).__name__
            raise InputError(f"{name} must be (B, N, {tail[0]}, {tail[1]}) = {(b, n) + tail} for images "
                             f"{tuple(images.shape)}, got {got}")
    if not isinstance(depth_range, torch.Tensor) or tuple(depth_range.shape) != (b, 2):
        got = tuple(depth_range.shape) if isinstance(depth_range, torch.Tensor) else type(depth_range).__name__
        raise InputError(f"depth_range must be (B, 2) = ({b}, 2) of (d_min, d_max), got {got}")
    if _values_checkable(depth_range):
        lo, hi = depth_range[:, 0], depth_range[:, 1]
        if not bool(torch.isfinite(depth_range).all()) or bool((lo <= 0).any()):
            raise InputError(f"depth_range must be positive and finite, got {depth_range.tolist()}")
        if bool((hi <= lo).any()):
            raise InputError(f"depth_range needs d_min < d_max, got {depth_range.tolist()}")
