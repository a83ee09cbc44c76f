"""Rectifying a raw (unrectified, distorted) stereo pair and mapping results back onto the raw image.

OpenCV conventions throughout: ``K1 D1 K2 D2`` intrinsics and distortion of the left and right
cameras, ``R, T`` the pose of the right camera in the left one's frame as ``X_right = R X_left + T``.
:class:`StereoRectifier` calls ``cv2.stereoRectify`` (``CALIB_ZERO_DISPARITY``: both rectified
views share the principal point, so ``doffs = 0``) and ``cv2.initUndistortRectifyMap``; the model
then sees an ordinary rectified pair.

Mapping back (:meth:`StereoRectifier.to_original`): for every pixel of the *original* left image
we compute where it lands in the rectified left image, exactly the inverse of the rectification
map (undistort with ``D1``, rotate by ``R1``, project with ``P1``: ``cv2.undistortPoints`` iterated
to convergence), and read the rectified result there by nearest neighbour (no blending across depth
edges). Pixels that land outside the rectified image, or on an invalid rectified value, are invalid.
Depth is re-expressed in the original camera: the rectified point ``Z_r K_r^-1 (x_r, y_r, 1)`` is
rotated back by ``R1^T`` and its z taken, since rectification rotates the camera.
"""

from __future__ import annotations

from typing import Optional, Tuple

import numpy as np

from monsterpp.core.errors import InputError
from monsterpp.io.calib import StereoCalibration
from monsterpp.io.formats import FormatError

__all__ = ["StereoRectifier"]


def _cv2():
    try:
        import cv2
    except ImportError:
        raise ImportError("rectification needs OpenCV: pip install 'monsterpp[eval]' (opencv-python-headless)") from None
    return cv2


def _undistort_points(cv2, pts: np.ndarray, k: np.ndarray, d: np.ndarray, r: np.ndarray, p: np.ndarray) -> np.ndarray:
    """``cv2.undistortPoints`` iterated to convergence (the default 5 iterations leave errors of a
    pixel or more in the corners of strongly distorted images)."""
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-10)
    src = pts.reshape(-1, 1, 2).astype(np.float64)
    try:
        out = cv2.undistortPoints(src, k, d, R=r, P=p, criteria=crit)
    except (TypeError, cv2.error):  # OpenCV 4.x spells the iterated version undistortPointsIter
        out = cv2.undistortPointsIter(src, k, d, r, p, crit)
    return out.reshape(-1, 2)


class StereoRectifier:
    """Rectification of one raw camera pair at one image size.

    Args:
        calib: a calibration with the raw part (``K1 D1 K2 D2 R T``,
        :func:`monsterpp.io.calib.read_stereo_calibration`).
        width, height: size of the raw images (must match the calibration's size when it gives one).
        alpha: ``cv2.stereoRectify``'s free scaling: 0 (default) keeps only valid pixels (zoomed in),
            1 keeps every source pixel (black borders).

    Attributes: ``R1, R2, P1, P2, Q`` as ``cv2.stereoRectify`` returns them, ``rectified``: the
    :class:`StereoCalibration` of the rectified pair (for depth and point clouds), ``valid_left``:
    ``(H, W)`` bool, the rectified left pixels that come from inside the raw left image.
    """

    def __init__(self, calib: StereoCalibration, width: int, height: int, alpha: float = 0.0) -> None:
        if not calib.has_raw:
            raise FormatError(f"{calib.source or 'calibration'}: rectification needs the raw cameras "
                              "(K1, D1, K2, D2, R, T in OpenCV conventions); this file has none")
        if calib.width is not None and calib.height is not None and (calib.width, calib.height) != (width, height):
            raise InputError(f"{calib.source} was calibrated for {calib.width}x{calib.height} images, "
                             f"got {width}x{height}")
        cv2 = self._cv2 = _cv2()
        self.width, self.height = int(width), int(height)
        self.K1, self.D1 = np.asarray(calib.K1, np.float64), np.asarray(calib.D1, np.float64)
        self.K2, self.D2 = np.asarray(calib.K2, np.float64), np.asarray(calib.D2, np.float64)
        size = (self.width, self.height)
        self.R1, self.R2, self.P1, self.P2, self.Q, _, _ = cv2.stereoRectify(
            self.K1, self.D1, self.K2, self.D2, size, np.asarray(calib.R, np.float64),
            np.asarray(calib.T, np.float64).reshape(3, 1), flags=cv2.CALIB_ZERO_DISPARITY, alpha=alpha)
        if abs(self.P2[1, 3]) > abs(self.P2[0, 3]):
            raise InputError(f"{calib.source}: a vertical stereo rig (T is mostly along y); rotate both images "
                             "by 90 degrees and calibrate them as a horizontal pair")
        if self.P2[0, 3] >= 0:
            raise InputError(f"{calib.source}: the second camera is to the left of the first (T[0] = "
                             f"{float(np.asarray(calib.T).reshape(-1)[0]):.4g} > 0 in OpenCV conventions); "
                             "exchange --left and --right, or the camera order of the calibration")
        fx = float(self.P1[0, 0])
        self.rectified = StereoCalibration(
            K=self.P1[:3, :3].copy(), baseline=float(-self.P2[0, 3] / fx), doffs=float(self.P2[0, 2] - self.P1[0, 2]),
            width=self.width, height=self.height, kind="rectified", source=f"{calib.source} (rectified)")
        self._maps = [cv2.initUndistortRectifyMap(k, d, r, p, size, cv2.CV_32FC1)
                      for k, d, r, p in ((self.K1, self.D1, self.R1, self.P1), (self.K2, self.D2, self.R2, self.P2))]
        self._inverse: Optional[np.ndarray] = None
        mx, my = self._maps[0]
        # Rectified left pixels that sample inside the raw left image (the rest is black border).
        self.valid_left = (mx >= 0) & (mx <= self.width - 1) & (my >= 0) & (my <= self.height - 1)

    def rectify(self, left: np.ndarray, right: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """Rectified ``(left, right)`` uint8 ``(H, W, 3)`` (bilinear; black where no source pixel)."""
        cv2 = self._cv2
        out = []
        for img, (mx, my), name in ((left, self._maps[0], "left"), (right, self._maps[1], "right")):
            img = np.asarray(img)
            if img.shape[:2] != (self.height, self.width):
                raise InputError(f"{name} image is {img.shape[1]}x{img.shape[0]}, the rectifier was built for "
                                 f"{self.width}x{self.height}")
            out.append(cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0))
        return out[0], out[1]

    def original_to_rectified(self) -> np.ndarray:
        """``(H, W, 2)`` float64: where each original left pixel ``(x, y)`` lands in the rectified left image."""
        if self._inverse is None:
            ys, xs = np.mgrid[0:self.height, 0:self.width]
            pts = np.stack([xs.ravel(), ys.ravel()], 1).astype(np.float64)
            self._inverse = _undistort_points(self._cv2, pts, self.K1, self.D1, self.R1, self.P1).reshape(
                self.height, self.width, 2)
        return self._inverse

    def to_original(self, values: np.ndarray, invalid: float = np.inf) -> np.ndarray:
        """Rectified-frame ``(H, W)`` values (disparity, confidence) read at each original left pixel.

        Nearest neighbour at the inverse map; ``invalid`` where the pixel falls outside the rectified
        image or the rectified value is not finite. Disparities stay rectified-frame disparities.
        """
        v = np.asarray(values, dtype=np.float32)
        if v.shape != (self.height, self.width):
            raise InputError(f"expected rectified values of shape {(self.height, self.width)}, got {v.shape}")
        pos = self.original_to_rectified()
        xi, yi = np.rint(pos[..., 0]).astype(np.int64), np.rint(pos[..., 1]).astype(np.int64)
        inside = (xi >= 0) & (xi < self.width) & (yi >= 0) & (yi < self.height)
        out = np.full(v.shape, invalid, dtype=np.float32)
        picked = v[yi[inside], xi[inside]]
        out[inside] = np.where(np.isfinite(picked), picked, invalid)
        return out

    def depth_to_original(self, depth: np.ndarray) -> np.ndarray:
        """Rectified-frame depth ``(H, W)`` (m; 0 or non-finite = invalid) as depth of the *original* left
        camera at each original pixel; 0 where invalid (module docstring)."""
        z = np.asarray(depth, dtype=np.float64)
        z = np.where(np.isfinite(z) & (z > 0), z, np.nan)
        zr = self.to_original(z.astype(np.float32), invalid=np.nan).astype(np.float64)
        pos = self.original_to_rectified()
        k = self.P1
        ray = np.stack([(pos[..., 0] - k[0, 2]) / k[0, 0], (pos[..., 1] - k[1, 2]) / k[1, 1],
                        np.ones(pos.shape[:2])], -1)
        # X_orig = R1^T X_rect; only its z is needed: (R1^T)[2] . X_rect = R1[:, 2] . X_rect
        z_orig = zr * (ray @ self.R1[:, 2])
        return np.where(np.isfinite(z_orig) & (z_orig > 0), z_orig, 0.0).astype(np.float32)
