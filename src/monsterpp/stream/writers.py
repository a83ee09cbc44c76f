"""The files of one frame's results: confidence, depth, the monocular maps and the disparity itself.

Every writer writes atomically (:func:`monsterpp.io.formats.atomic_write`), so a file under its final name is
complete. The file names, beside the disparity's ``NAME.pfm``, ``NAME.png`` (16-bit, disparity x 256, the KITTI
convention) and ``NAME_color.png`` (``NAME`` = the output name of the pair):

==========================  ====================================================================
``NAME_conf.png`` / ``.pfm``  confidence, 16-bit ``round(c * 65535)`` / float32 in [0, 1] (``--confidence``)
``NAME_depth.pfm``           depth in metres, float32, 0 = invalid (with a calibration)
``NAME_depth.png``           depth in millimetres, 16-bit, 0 = invalid or beyond 65.535 m
``NAME.ply``                 binary little-endian PLY, x y z (m, OpenCV camera frame) + RGB (``--no-ply`` skips)
``NAME_rect_left/right.png`` the rectified views (``--rectify``)
``NAME_orig.pfm`` / ``.png`` disparity mapped onto the original left image (inf / 0 = invalid; ``--rectify``)
``NAME_depth_orig.*``, ``NAME_conf_orig.*``  depth (original camera's z) and confidence there
``NAME_mono.pfm``            the monocular prior's relative inverse depth, float32 (``--save-mono``)
``NAME_mono_disp.pfm``       that map globally aligned to the disparity, pixels (:mod:`monsterpp.inference.results`)
``NAME_mono_color.png``      the aligned map in the disparity's colours (one scale for both)
==========================  ====================================================================
"""

from __future__ import annotations

import os
from typing import Optional, Tuple

import numpy as np

from monsterpp.inference.results import StereoResult
from monsterpp.stream.options import MONO_SUFFIXES

__all__ = ["write_disparity", "write_confidence", "write_depth", "write_mono", "mono_color", "depth_valid_mask",
           "MONO_SUFFIXES", "DISPARITY_SUFFIXES"]

MAX_DEPTH_PNG_MM = 65535
#: What every pair writes (``NAME`` + suffix); ``.npy`` only with ``save_npy``.
DISPARITY_SUFFIXES: Tuple[str, ...] = (".pfm", ".png", "_color.png", ".npy")


def write_disparity(stem: str, disp: np.ndarray, *, color: bool = True, save_npy: bool = False,
                    color_range: Optional[Tuple[float, float]] = None) -> None:
    """``stem.pfm``, ``stem.png`` and, as asked, ``stem_color.png`` (over ``color_range`` px, else the map's
    own 1st-99th percentiles) and ``stem.npy`` of a disparity ``(H, W)``; ``stem.pfm`` last: it marks the
    frame's files complete."""
    from monsterpp.io.formats import atomic_write, write_image, write_kitti_disparity, write_pfm
    from monsterpp.io.viz import colorize_disparity

    os.makedirs(os.path.dirname(stem) or ".", exist_ok=True)
    write_kitti_disparity(stem + ".png", disp)
    if color:
        lo, hi = color_range if color_range is not None else (None, None)
        write_image(stem + "_color.png", colorize_disparity(disp, min_disp=lo, max_disp=hi))
    if save_npy:
        with atomic_write(stem + ".npy") as f:
            np.save(f, disp)
    write_pfm(stem + ".pfm", disp)


def depth_valid_mask(depth: np.ndarray, conf: Optional[np.ndarray], max_depth: Optional[float],
                     min_confidence: Optional[float]) -> np.ndarray:
    """Pixels kept for depth and points: finite positive depth, within ``max_depth``, confidence >= ``min_confidence``."""
    keep = np.isfinite(depth) & (depth > 0)
    if max_depth is not None:
        keep &= depth <= max_depth
    if min_confidence is not None and conf is not None:
        keep &= conf >= min_confidence
    return keep


def write_confidence(stem: str, conf: np.ndarray) -> None:
    """``stem.png`` (16-bit, ``round(c * 65535)``) and ``stem.pfm`` (float32) of a confidence map in [0, 1]."""
    from monsterpp.io.encodings import write_png_uint16
    from monsterpp.io.formats import write_pfm

    c = np.clip(np.asarray(conf, dtype=np.float32), 0.0, 1.0)
    write_png_uint16(stem + ".png", np.rint(c.astype(np.float64) * 65535.0).astype(np.uint16))
    write_pfm(stem + ".pfm", c)


def mono_color(result: StereoResult) -> np.ndarray:
    """The aligned monocular map coloured on the disparity's scale (the 1st-99th percentiles that
    ``NAME_color.png`` uses), so the two images compare."""
    from monsterpp.io.viz import colorize_disparity

    d = result.disparity[np.isfinite(result.disparity)]
    lo, hi = (float(v) for v in np.percentile(d, (1.0, 99.0))) if d.size else (0.0, 1.0)
    return colorize_disparity(result.mono_disparity, min_disp=lo, max_disp=hi)


def write_mono(stem: str, result: StereoResult, suffixes: Tuple[str, str, str] = MONO_SUFFIXES) -> None:
    """``stem_mono.pfm`` (relative inverse depth), ``stem_mono_disp.pfm`` (aligned, pixels) and
    ``stem_mono_color.png`` (:func:`mono_color`), or ``stem`` + other ``suffixes`` in that order."""
    from monsterpp.io.formats import write_image, write_pfm

    write_image(stem + suffixes[2], mono_color(result))
    write_pfm(stem + suffixes[1], np.asarray(result.mono_disparity, dtype=np.float32))
    write_pfm(stem + suffixes[0], np.asarray(result.mono, dtype=np.float32))


def write_depth(stem: str, depth_m: np.ndarray) -> None:
    """``stem.pfm`` (float32 metres) and ``stem.png`` (16-bit millimetres); 0 = invalid in both, and in
    the PNG also beyond 65.535 m (which 16 bits of millimetres cannot hold)."""
    from monsterpp.io.encodings import write_png_uint16
    from monsterpp.io.formats import write_pfm

    z = np.asarray(depth_m, dtype=np.float64)
    z = np.where(np.isfinite(z) & (z > 0), z, 0.0)
    write_pfm(stem + ".pfm", z.astype(np.float32))
    mm = np.rint(z * 1000.0)
    write_png_uint16(stem + ".png", np.where(mm <= MAX_DEPTH_PNG_MM, mm, 0).astype(np.uint16))
