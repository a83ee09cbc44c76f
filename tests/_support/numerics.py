"""Hand-written numerical references the part tests compare against."""

from __future__ import annotations

import math

import numpy as np


def bilinear_zero(img, px, py):
    """img (C, H, W); sample at float pixel (px, py) with zeros outside."""
    c, h, w = img.shape
    x0, y0 = math.floor(px), math.floor(py)
    out = np.zeros(c)
    for yy, wy in ((y0, 1 - (py - y0)), (y0 + 1, py - y0)):
        for xx, wx in ((x0, 1 - (px - x0)), (x0 + 1, px - x0)):
            if 0 <= yy < h and 0 <= xx < w:
                out += wy * wx * img[:, yy, xx]
    return out
