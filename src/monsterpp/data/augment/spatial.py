"""Spatial pieces of the augmentors: the right-view eraser, dense and sparse GT resizing, padding."""

from __future__ import annotations

from typing import Dict, Mapping, Sequence, Tuple

import cv2
import numpy as np

from .common import RngLike, as_rng as _rng

__all__ = ["erase_right", "resize_dense", "resize_sparse", "pad_to"]


def erase_right(right: np.ndarray, rng: RngLike = None, prob: float = 0.5,
                bounds: Tuple[int, int] = (50, 100)) -> Tuple[np.ndarray, list]:
    """With probability ``prob`` fill 1-2 random rectangles of ``right`` with its mean colour.

    Top-left corners are uniform over the image, sides uniform in ``[bounds[0], bounds[1])``;
    rectangles are clipped at the border. The mean is taken once, before erasing, and cast
    to uint8 by truncation (as official). Returns the new image and the boxes ``(y0, x0, dy, dx)``.
    """
    g = _rng(rng)
    out = right.copy()
    boxes = []
    if g.random() < prob:
        h, w = right.shape[:2]
        mean = right.reshape(-1, right.shape[-1]).mean(0).astype(np.uint8)
        for _ in range(int(g.integers(1, 3))):
            x0, y0 = int(g.integers(0, w)), int(g.integers(0, h))
            dx, dy = int(g.integers(bounds[0], bounds[1])), int(g.integers(bounds[0], bounds[1]))
            out[y0:y0 + dy, x0:x0 + dx] = mean
            boxes.append((y0, x0, dy, dx))
    return out, boxes


def _resize_img(img: np.ndarray, sx: float, sy: float, interp: int = cv2.INTER_LINEAR) -> np.ndarray:
    dtype = img.dtype
    src = img.astype(np.uint8) if dtype == bool else img
    out = cv2.resize(src, None, fx=sx, fy=sy, interpolation=interp)
    if img.ndim == 3 and out.ndim == 2:
        out = out[..., None]
    return out.astype(dtype) if dtype == bool else out


def resize_dense(disp: np.ndarray, valid: np.ndarray, sx: float, sy: float) -> Tuple[np.ndarray, np.ndarray]:
    """Bilinear resize of dense disparity by ``(sx, sy)``; values are multiplied by ``sx``.

    A pixel of the result is valid only when every source pixel that contributes to it was
    valid (invalid values, e.g. inf, are zeroed first so they never leak).
    """
    v = valid.astype(np.float32)
    d = np.where(valid, disp, 0).astype(np.float32)
    d1 = cv2.resize(d, None, fx=sx, fy=sy, interpolation=cv2.INTER_LINEAR)
    v1 = cv2.resize(v, None, fx=sx, fy=sy, interpolation=cv2.INTER_LINEAR)
    ok = v1 > 1.0 - 1e-4
    return np.where(ok, d1 * np.float32(sx), 0).astype(np.float32), ok


def resize_sparse(values: Mapping[str, np.ndarray], valid: np.ndarray, sx: float, sy: float,
                  out_shape: Tuple[int, int], scale_keys: Sequence[str] = ("disp",)
                  ) -> Tuple[Dict[str, np.ndarray], np.ndarray]:
    """Rescale sparse GT by scattering its valid points (no interpolation).

    A valid pixel centred at ``(x, y)`` moves to ``(round((x+.5) sx - .5), round((y+.5) sy - .5))``
    (the pixel-centre convention of cv2's resize); points falling outside ``out_shape`` are
    dropped; on collisions the last point in raster order wins. Arrays in ``values`` are
    carried along (those named in ``scale_keys`` are multiplied by ``sx``).
    """
    h1, w1 = out_shape
    ys, xs = np.nonzero(valid)
    xx = np.rint((xs + 0.5) * sx - 0.5).astype(np.int64)
    yy = np.rint((ys + 0.5) * sy - 0.5).astype(np.int64)
    keep = (xx >= 0) & (xx < w1) & (yy >= 0) & (yy < h1)
    xx, yy, ys, xs = xx[keep], yy[keep], ys[keep], xs[keep]
    out: Dict[str, np.ndarray] = {}
    for k, arr in values.items():
        o = np.zeros((h1, w1) + arr.shape[2:], dtype=arr.dtype)
        src = arr[ys, xs]
        o[yy, xx] = src * np.asarray(sx, dtype=arr.dtype) if k in scale_keys else src
        out[k] = o
    new_valid = np.zeros((h1, w1), dtype=bool)
    new_valid[yy, xx] = True
    return out, new_valid


def pad_to(arr: np.ndarray, height: int, width: int) -> np.ndarray:
    """Zero-pad ``arr`` at the bottom/right to at least ``height`` x ``width`` (False for masks)."""
    ph, pw = max(0, height - arr.shape[0]), max(0, width - arr.shape[1])
    if ph == 0 and pw == 0:
        return arr
    pad = [(0, ph), (0, pw)] + [(0, 0)] * (arr.ndim - 2)
    return np.pad(arr, pad, mode="constant", constant_values=0)


