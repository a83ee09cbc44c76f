"""Colourising disparity maps for people to look at (never for metrics)."""

from __future__ import annotations

from typing import Optional, Sequence, Tuple

import numpy as np

__all__ = ["turbo", "colorize_disparity", "labelled_grid"]

# Google's Turbo colormap (A. Mikhailov, 2019, Apache-2.0) sampled at 33 evenly spaced points as 8-bit RGB;
# linear interpolation between them stays within 3/255 of the full 256-entry table. Turbo is close to
# perceptually uniform, unlike jet, starts at a dark blue that is still distinguishable from the black of
# invalid pixels, and needs no matplotlib.
_TURBO_ANCHORS = np.array(
    [
        [48, 18, 59], [57, 42, 115], [64, 64, 162], [68, 86, 199], [70, 107, 227], [70, 128, 246],
        [66, 148, 255], [55, 168, 250], [40, 188, 235], [28, 205, 216], [24, 221, 194], [31, 233, 175],
        [50, 242, 152], [78, 249, 125], [109, 254, 98], [139, 255, 75], [164, 252, 60], [183, 247, 53],
        [203, 237, 52], [221, 224, 55], [236, 209, 58], [247, 193, 58], [253, 174, 53], [254, 153, 44],
        [251, 129, 34], [245, 105, 24], [236, 83, 15], [225, 65, 9], [210, 49, 5], [193, 35, 2],
        [172, 23, 1], [149, 13, 1], [122, 4, 3],
    ],
    dtype=np.float64,
)
_ANCHOR_POS = np.rint(np.linspace(0, 255, len(_TURBO_ANCHORS)))
# Tabulated once: 256 entries are as many as an 8-bit output can tell apart.
_TURBO_LUT = np.rint(
    np.stack([np.interp(np.arange(256), _ANCHOR_POS, _TURBO_ANCHORS[:, c]) for c in range(3)], axis=1)
).astype(np.uint8)  # (256, 3)


def turbo(x: np.ndarray) -> np.ndarray:
    """Map values in ``[0, 1]`` (clipped) of any shape ``S`` to uint8 RGB of shape ``S + (3,)``."""
    idx = np.rint(np.clip(np.asarray(x, dtype=np.float64), 0.0, 1.0) * 255.0).astype(np.intp)
    return _TURBO_LUT[idx]


def colorize_disparity(
    disparity: np.ndarray,
    *,
    valid: Optional[np.ndarray] = None,
    min_disp: Optional[float] = None,
    max_disp: Optional[float] = None,
    percentiles: Tuple[float, float] = (1.0, 99.0),
) -> np.ndarray:
    """Colourise a disparity map ``(H, W)`` to uint8 RGB ``(H, W, 3)``: far (small) blue, near (large) red.

    The range is ``[min_disp, max_disp]`` where given, otherwise the ``percentiles`` of the valid values, so
    a few outliers do not wash out the whole image. Pixels that are non-finite, or False in ``valid``, are
    black.
    """
    disp = np.asarray(disparity, dtype=np.float64)
    if disp.ndim != 2:
        raise ValueError(f"colorize_disparity takes an (H, W) map, got shape {tuple(disp.shape)}")
    ok = np.isfinite(disp)
    if valid is not None:
        valid = np.asarray(valid, dtype=bool)
        if valid.shape != disp.shape:
            raise ValueError(f"valid mask shape {tuple(valid.shape)} differs from disparity shape {tuple(disp.shape)}")
        ok &= valid
    out = np.zeros(disp.shape + (3,), dtype=np.uint8)
    if not ok.any():
        return out
    values = disp[ok]
    lo = float(np.percentile(values, percentiles[0])) if min_disp is None else float(min_disp)
    hi = float(np.percentile(values, percentiles[1])) if max_disp is None else float(max_disp)
    # A constant map (or a range given backwards) still gets a colour instead of a division by zero.
    span = hi - lo if hi > lo else 1.0
    out[ok] = turbo((values - lo) / span)
    return out


def labelled_grid(panels: Sequence[Tuple[str, np.ndarray]], columns: int, *, label_height: int = 22) -> np.ndarray:
    """Tile uint8 RGB images ``(H, W, 3)`` of one size into a grid, each under a dark strip with its label.

    Returns uint8 RGB ``(rows * (H + label_height), columns * W, 3)``; empty cells stay black.
    """
    from PIL import Image, ImageDraw, ImageFont

    if not panels or columns < 1:
        raise ValueError("labelled_grid needs at least one panel and one column")
    h, w = panels[0][1].shape[:2]
    for label, img in panels:
        if img.shape != (h, w, 3) or img.dtype != np.uint8:
            raise ValueError(f"panel {label!r} is {img.dtype} {tuple(img.shape)}, expected uint8 {(h, w, 3)}")
    rows = -(-len(panels) // columns)
    canvas = Image.new("RGB", (columns * w, rows * (h + label_height)), (0, 0, 0))
    draw = ImageDraw.Draw(canvas)
    try:  # a scalable font where Pillow has FreeType (>= 10.1), else its fixed bitmap font
        font = ImageFont.load_default(size=max(10, label_height - 8))
    except TypeError:
        font = ImageFont.load_default()
    for i, (label, img) in enumerate(panels):
        x, y = (i % columns) * w, (i // columns) * (h + label_height)
        draw.rectangle([x, y, x + w - 1, y + label_height - 1], fill=(32, 32, 32))
        draw.text((x + 6, y + 3), label, fill=(255, 255, 255), font=font)
        canvas.paste(Image.fromarray(img), (x, y + label_height))
    return np.asarray(canvas)
