"""The stereo geometry every calibration file is read into (:class:`StereoCalibration`), and what the readers
of :mod:`monsterpp.io.calib` and :mod:`monsterpp.io.calib_opencv` share (units, projections)."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Dict, Optional, Tuple

import numpy as np

from monsterpp.io.formats import FormatError

__all__ = ["StereoCalibration", "calibration_from_focal_baseline", "UNITS"]

#: metres per unit
UNITS: Dict[str, float] = {"m": 1.0, "cm": 0.01, "mm": 0.001}


@dataclass(frozen=True)
class StereoCalibration:
    """Stereo geometry; lengths in metres.

    Rectified part (what depth and point clouds need), ``None`` when the file has only raw cameras:
    ``K`` (3, 3) left rectified intrinsics, ``baseline`` (m), ``doffs`` (px, ``cx_right - cx_left``).
    Raw part (what rectification needs), ``None`` when absent: ``K1, D1, K2, D2`` intrinsics and
    distortion, ``R`` (3, 3), ``T`` (3,) in metres (``X2 = R X1 + T``). ``width``/``height``: the
    image size the calibration is for, when the file says; ``ndisp``: Middlebury's disparity bound.
    """

    K: Optional[np.ndarray] = None
    baseline: Optional[float] = None
    doffs: float = 0.0
    width: Optional[int] = None
    height: Optional[int] = None
    ndisp: Optional[int] = None
    K1: Optional[np.ndarray] = None
    D1: Optional[np.ndarray] = None
    K2: Optional[np.ndarray] = None
    D2: Optional[np.ndarray] = None
    R: Optional[np.ndarray] = None
    T: Optional[np.ndarray] = None
    kind: str = "manual"
    source: str = ""

    @property
    def has_rectified(self) -> bool:
        return self.K is not None and self.baseline is not None

    @property
    def has_raw(self) -> bool:
        return all(x is not None for x in (self.K1, self.K2, self.R, self.T))

    @property
    def focal(self) -> float:
        if self.K is None:
            raise FormatError(f"{self.source or 'calibration'}: no rectified intrinsics")
        return float(self.K[0, 0])

    def depth(self, disparity: np.ndarray) -> np.ndarray:
        """Depth in metres ``fx B / (d + doffs)`` for (H, W) disparity; ``inf`` where ``d + doffs <= 0``."""
        from monsterpp.io.encodings import disparity_to_depth

        if not self.has_rectified:
            raise FormatError(f"{self.source or 'calibration'}: no rectified geometry (focal, baseline) for depth")
        return disparity_to_depth(disparity, self.focal, float(self.baseline), self.doffs)

    def for_size(self, width: int, height: int) -> "StereoCalibration":
        """Check that the images fit this calibration; fill in the principal point when it is unknown."""
        if self.width is not None and self.height is not None and (self.width, self.height) != (width, height):
            raise FormatError(f"{self.source or 'calibration'} is for {self.width}x{self.height} images, "
                              f"got {width}x{height}; scale the calibration or use the original images")
        if self.K is not None and np.isnan(self.K[:2, 2]).any():
            k = self.K.copy()
            k[0, 2], k[1, 2] = (width - 1) / 2.0, (height - 1) / 2.0
            return replace(self, K=k, width=width, height=height)
        return self

    def scaled(self, width: int, height: int) -> "StereoCalibration":
        """The rectified geometry of the views resized from :attr:`width` x :attr:`height` to ``width`` x
        ``height``: focal lengths and ``doffs`` scale with the image, the principal point as pixel centres
        (``c' = (c + 0.5) s - 0.5``), the baseline stays; disparity at the new size is ``s`` times the old."""
        if not self.has_rectified or self.width is None or self.height is None:
            raise FormatError(f"{self.source or 'calibration'}: scaling needs the rectified geometry and its "
                              "image size")
        sx, sy = width / self.width, height / self.height
        k = np.array(self.K, dtype=np.float64)
        k[0, 0], k[0, 1], k[1, 1] = k[0, 0] * sx, k[0, 1] * sx, k[1, 1] * sy
        k[0, 2], k[1, 2] = (k[0, 2] + 0.5) * sx - 0.5, (k[1, 2] + 0.5) * sy - 0.5
        return replace(self, K=k, doffs=self.doffs * sx, width=int(width), height=int(height))


def calibration_from_focal_baseline(focal: float, baseline: float, doffs: float = 0.0,
                                    cx: Optional[float] = None, cy: Optional[float] = None) -> StereoCalibration:
    """A rectified calibration from ``--focal`` (px) and ``--baseline`` (m); the principal point defaults
    to the image centre (filled in by :meth:`StereoCalibration.for_size`)."""
    if not (np.isfinite(focal) and focal > 0):
        raise FormatError(f"focal length must be a positive number of pixels, got {focal}")
    if not (np.isfinite(baseline) and baseline > 0):
        raise FormatError(f"baseline must be a positive number of metres, got {baseline}")
    nan = float("nan")
    k = np.array([[focal, 0, nan if cx is None else cx], [0, focal, nan if cy is None else cy], [0, 0, 1.0]])
    return StereoCalibration(K=k, baseline=float(baseline), doffs=float(doffs), kind="manual",
                             source="--focal/--baseline")


def _metres(unit: Optional[str], default: str) -> float:
    return UNITS[unit or default]


def _from_projections(p1: np.ndarray, p2: np.ndarray, where: str) -> Tuple[np.ndarray, float, float]:
    """Rectified ``(K, baseline, doffs)`` from two 3x4 projections ``K [I | t]`` (module docstring)."""
    fx, fx2 = p1[0, 0], p2[0, 0]
    if not (fx > 0 and fx2 > 0):
        raise FormatError(f"{where}: focal lengths must be positive, got {fx} and {fx2}")
    if abs(fx - fx2) > 1e-6 * fx or abs(p1[1, 1] - p2[1, 1]) > 1e-6 * fx or abs(p1[1, 2] - p2[1, 2]) > 1e-3:
        raise FormatError(f"{where}: the two projections differ in focal length or cy, so the pair is not "
                          "rectified with them")
    tx1 = (p1[0, 3] - p1[0, 2] * p1[2, 3]) / fx
    tx2 = (p2[0, 3] - p2[0, 2] * p2[2, 3]) / fx
    ty2 = (p2[1, 3] - p2[1, 2] * p2[2, 3]) / fx
    baseline = tx1 - tx2
    if abs(ty2) > abs(baseline):
        raise FormatError(f"{where}: a vertical stereo rig (the second camera is above or below the first); "
                          "rotate the images by 90 degrees and calibrate them as a horizontal pair")
    if not baseline > 0:
        raise FormatError(f"{where}: the second camera is not to the right of the first (baseline {baseline:.6g}); "
                          "are the two views swapped?")
    return p1[:3, :3].copy(), float(baseline), float(p2[0, 2] - p1[0, 2])
