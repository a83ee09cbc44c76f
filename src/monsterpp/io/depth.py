"""Disparity to metric depth and camera-frame points: the camera-to-3-D path of every output.

Depth is ``f B / d`` (``f B / (d + doffs)`` with Middlebury's ``doffs``), ``inf`` where the disparity is not
positive; points are back-projected through the rectified left camera's intrinsics (x right, y down, z
forward: the OpenCV camera frame).
"""

from __future__ import annotations

from typing import Any, Optional, Tuple

import numpy as np

from monsterpp.core.errors import InputError
from monsterpp.core.types import is_tensor

__all__ = ["disparity_to_depth", "disparity_to_pointcloud"]


def disparity_to_depth(disparity: Any, focal_px: float, baseline_m: float) -> Any:
    """Depth ``focal_px * baseline_m / disparity`` (unit of the baseline), any shape.

    ``inf`` where the disparity is not positive (no parallax means infinitely far) or not finite, the
    convention of :func:`monsterpp.io.encodings.disparity_to_depth`, which the numpy path calls.
    A numpy input gives a float32 array; a tensor gives a tensor of its floating dtype on its device.
    """
    if not (focal_px > 0 and baseline_m > 0):
        raise InputError(f"focal_px and baseline_m must be positive, got {focal_px} and {baseline_m}")
    if is_tensor(disparity):
        import torch

        d = disparity if disparity.is_floating_point() else disparity.float()
        ok = d > 0  # False for NaN as well
        return torch.where(ok, (focal_px * baseline_m) / torch.where(ok, d, torch.ones_like(d)), torch.inf)
    from monsterpp.io.encodings import disparity_to_depth as _depth

    return _depth(np.asarray(disparity), focal_px, baseline_m)


def disparity_to_pointcloud(
    disparity: np.ndarray,
    K: np.ndarray,
    baseline: float,
    image: Optional[np.ndarray] = None,
    *,
    max_depth: Optional[float] = None,
    doffs: float = 0.0,
    valid: Optional[np.ndarray] = None,
) -> Tuple[np.ndarray, Optional[np.ndarray]]:
    """Back-project a left-view disparity map ``(H, W)`` into camera-frame 3-D points.

    Args:
        K: 3x3 intrinsics of the (rectified) left camera; ``fx = K[0,0]``, ``fy = K[1,1]``, ``(cx, cy) = K[:2, 2]``.
        baseline: distance between the camera centres; the points come out in the same unit.
        image: optional uint8 ``(H, W, 3)`` left image to colour the points.
        max_depth: drop points farther than this (far points from tiny disparities are mostly noise).
        doffs: ``cx_right - cx_left`` in pixels (Middlebury ``calib.txt``): depth is ``fx B / (d + doffs)``.
        valid: optional boolean ``(H, W)`` mask; pixels where it is False are dropped (e.g. low confidence).

    Returns:
        ``(points (N, 3) float32, colors (N, 3) uint8 or None)`` for the N valid pixels in row-major order;
        x right, y down, z forward (the OpenCV camera frame).
    """
    d = np.asarray(disparity, dtype=np.float32)
    if d.ndim != 2:
        raise InputError(f"disparity must be (H, W), got shape {tuple(d.shape)}")
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3):
        raise InputError(f"K must be a 3x3 intrinsics matrix, got shape {tuple(K.shape)}")
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    depth = disparity_to_depth(d + np.float32(doffs) if doffs else d, float(fx), float(baseline))
    ok = np.isfinite(depth) & (depth > 0)
    if max_depth is not None:
        ok &= depth <= max_depth
    if valid is not None:
        valid = np.asarray(valid, dtype=bool)
        if valid.shape != d.shape:
            raise InputError(f"valid mask must have the disparity's shape {d.shape}, got {tuple(valid.shape)}")
        ok &= valid
    v, u = np.nonzero(ok)
    z = depth[v, u].astype(np.float64)
    points = np.stack([(u - cx) * z / fx, (v - cy) * z / fy, z], axis=1).astype(np.float32)
    colors = None
    if image is not None:
        image = np.asarray(image)
        if image.shape != d.shape + (3,) or image.dtype != np.uint8:
            raise InputError(
                f"image must be uint8 of shape {d.shape + (3,)} to colour the points, "
                f"got {image.dtype} {tuple(image.shape)}"
            )
        colors = image[v, u]
    return points, colors

