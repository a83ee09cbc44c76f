"""What ``monsterpp mvs`` writes per reference view (every file atomically)::

    NAME.pfm            float32 depth (little-endian PFM), 0 = no estimate
    NAME.png            16-bit PNG, round(depth * png_scale) clipped to 1..65535, 0 = none
                        (png_scale 1000: millimetres when the poses are in metres)
    NAME_color.png      inverse depth in the Turbo colormap over the depth range (near red, far blue)
    NAME_conf.pfm       float32 confidence in [0, 1];  NAME_conf.png: the same as 8-bit grey
    NAME.ply            binary little-endian PLY, world coordinates, coloured from the image
    cams/NAME_cam.txt   MVSNet cam.txt of the working resolution (extrinsic, intrinsic, depth line
                        d_min interval num d_max), so the depth map can be re-projected exactly
"""

from __future__ import annotations

import os
from typing import Optional, Tuple

import numpy as np
from PIL import Image

from monsterpp.core.errors import InputError
from monsterpp.data.cameras import backproject, write_cam_txt
from monsterpp.io.formats import atomic_write, write_image, write_pfm
from monsterpp.io.pointclouds import write_ply
from monsterpp.io.viz import turbo

__all__ = ["write_depth_png", "read_depth_png", "colorize_depth", "write_view_outputs", "OUTPUT_SUFFIXES"]

OUTPUT_SUFFIXES = (".pfm", ".png", "_color.png", "_conf.pfm", "_conf.png", ".ply")


def write_depth_png(path: str, depth: np.ndarray, scale: float = 1000.0) -> None:
    """16-bit PNG of ``round(depth * scale)``, clipped to ``[1, 65535]`` where valid; 0 where not."""
    d = np.asarray(depth, np.float64)
    if d.ndim != 2:
        raise InputError(f"depth must be (H, W), got shape {d.shape}")
    ok = np.isfinite(d) & (d > 0)
    raw = np.zeros(d.shape, np.uint16)
    raw[ok] = np.clip(np.rint(d[ok] * scale), 1, 65535).astype(np.uint16)
    with atomic_write(path) as f:
        Image.fromarray(raw).save(f, format="PNG")


def read_depth_png(path: str, scale: float = 1000.0) -> np.ndarray:
    """Inverse of :func:`write_depth_png`: float32 depth, 0 where the PNG holds 0."""
    with Image.open(path) as im:
        raw = np.asarray(im, dtype=np.uint16)
    return (raw.astype(np.float32) / np.float32(scale))


def colorize_depth(depth: np.ndarray, depth_range: Tuple[float, float]) -> np.ndarray:
    """uint8 RGB ``(H, W, 3)`` of inverse depth over ``depth_range`` (Turbo: near red, far blue; none black)."""
    d = np.asarray(depth, np.float64)
    ok = np.isfinite(d) & (d > 0)
    out = np.zeros(d.shape + (3,), np.uint8)
    lo, hi = 1.0 / depth_range[1], 1.0 / depth_range[0]
    out[ok] = turbo((1.0 / d[ok] - lo) / (hi - lo))
    return out


def write_view_outputs(out_dir: str, stem: str, depth: np.ndarray, confidence: np.ndarray, image: np.ndarray,
                       K: np.ndarray, pose: np.ndarray, depth_range: Tuple[float, float], *,
                       num_depths: int = 128, png_scale: float = 1000.0, color: bool = True, ply: bool = True,
                       min_confidence: float = 0.0) -> Optional[int]:
    """Write every output of one reference view under ``out_dir`` (``stem`` may hold subfolders).

    Returns the number of points written to the PLY (``None`` without one); the PLY skips pixels
    with confidence below ``min_confidence``."""
    base = os.path.join(out_dir, stem)
    os.makedirs(os.path.dirname(base) or ".", exist_ok=True)
    write_pfm(base + ".pfm", np.where(np.isfinite(depth), depth, 0).astype(np.float32))
    write_depth_png(base + ".png", depth, png_scale)
    write_pfm(base + "_conf.pfm", confidence.astype(np.float32))
    write_image(base + "_conf.png", np.rint(np.clip(confidence, 0, 1) * 255).astype(np.uint8))
    if color:
        write_image(base + "_color.png", colorize_depth(depth, depth_range))
    cam = os.path.join(out_dir, "cams", stem + "_cam.txt")
    os.makedirs(os.path.dirname(cam), exist_ok=True)
    lo, hi = depth_range
    write_cam_txt(cam, pose, K, (lo, (hi - lo) / max(num_depths - 1, 1), num_depths, hi))
    if not ply:
        return None
    mask = np.isfinite(depth) & (depth > 0) & (confidence >= min_confidence)
    pts, (v, u) = backproject(depth, K, pose, mask)
    write_ply(base + ".ply", pts.astype(np.float32), image[v, u])
    return int(len(pts))
