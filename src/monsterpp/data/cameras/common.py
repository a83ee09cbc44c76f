"""What every camera format turns into: :class:`View` (pinhole ``K``, world-to-camera pose, size),
the errors for malformed camera files, and the small pinhole geometry shared by the readers,
view selection, the ``monsterpp mvs`` harness and fusion.

Conventions (those of :mod:`monsterpp.volume.homography`): ``K`` maps camera coordinates to pixels
whose centres are at integer coordinates (the top-left pixel centre is ``(0, 0)``, OpenCV's
convention); poses are world-to-camera ``[R | t; 0 0 0 1]`` with ``X_cam = R X_world + t``; camera
axes x right, y down, z forward; depth is the camera-frame ``z``. All arrays are float64 numpy.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Dict, Optional, Tuple

import numpy as np

from monsterpp.io.formats import FormatError

__all__ = ["CameraFormatError", "UnsupportedCameraError", "View", "qvec_to_rotmat", "rotmat_to_qvec",
           "camera_center", "invert_pose", "resize_intrinsics", "backproject", "project", "check_pose",
           "check_intrinsics"]


class CameraFormatError(FormatError):
    """A camera file (COLMAP model, MVSNet ``cam.txt`` / ``pair.txt``) that is malformed or inconsistent."""


class UnsupportedCameraError(CameraFormatError):
    """A camera model the MVS pipeline cannot use as is (a distorted COLMAP model): undistort first."""


@dataclass
class View:
    """One posed image.

    ``name``: the image file name (relative to the image folder, as the camera file records it);
    ``K`` (3, 3) float64 for an image of ``width`` x ``height`` pixels; ``pose`` (4, 4) float64
    world-to-camera; ``depth_range``: ``(d_min, d_max)`` when the camera file gives one (MVSNet
    ``cam.txt``); ``id``: the image id of the source format (COLMAP ``IMAGE_ID``, the MVSNet index).
    """

    name: str
    K: np.ndarray
    pose: np.ndarray
    width: int
    height: int
    id: int = -1
    depth_range: Optional[Tuple[float, float]] = None
    extra: Dict[str, Any] = field(default_factory=dict)

    @property
    def center(self) -> np.ndarray:
        """Camera centre in world coordinates, ``-R^T t``."""
        return camera_center(self.pose)


# --------------------------------------------------------------------------------- rotations
def qvec_to_rotmat(qvec: np.ndarray) -> np.ndarray:
    """Unit quaternion ``(w, x, y, z)`` (Hamilton convention, as COLMAP and Eigen) -> rotation (3, 3).

    The quaternion is normalised first (files store ~16 digits; a slightly off norm is harmless);
    a zero quaternion raises ``ValueError``."""
    q = np.asarray(qvec, dtype=np.float64).reshape(4)
    n = float(np.linalg.norm(q))
    if not np.isfinite(n) or n < 1e-12:
        raise ValueError(f"quaternion {q.tolist()} has no direction (norm {n})")
    w, x, y, z = q / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def rotmat_to_qvec(R: np.ndarray) -> np.ndarray:
    """Rotation (3, 3) -> unit quaternion ``(w, x, y, z)`` with ``w >= 0``.

    Branches on the largest of ``w, x, y, z`` (computed from the trace and the diagonal) so the
    square root is always taken of a value >= 1/4 of the maximum: no precision loss near 180 deg."""
    m = np.asarray(R, dtype=np.float64).reshape(3, 3)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    cand = [1 + tr, 1 + m[0, 0] - m[1, 1] - m[2, 2], 1 - m[0, 0] + m[1, 1] - m[2, 2], 1 - m[0, 0] - m[1, 1] + m[2, 2]]
    k = int(np.argmax(cand))
    s = 2.0 * np.sqrt(max(cand[k], 1e-300))  # s = 4 * (the largest component)
    if k == 0:
        q = [s / 4, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif k == 1:
        q = [(m[2, 1] - m[1, 2]) / s, s / 4, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif k == 2:
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, s / 4, (m[1, 2] + m[2, 1]) / s]
    else:
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, s / 4]
    qv = np.asarray(q)
    qv /= np.linalg.norm(qv)
    return -qv if qv[0] < 0 else qv


# ---------------------------------------------------------------------------------- geometry
def camera_center(pose: np.ndarray) -> np.ndarray:
    """World position (3,) of the camera of a world-to-camera ``pose`` (4, 4)."""
    p = np.asarray(pose, dtype=np.float64)
    return -p[:3, :3].T @ p[:3, 3]


def invert_pose(pose: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4x4 transform, written out (``[R^T | -R^T t]``)."""
    p = np.asarray(pose, dtype=np.float64)
    out = np.eye(4)
    out[:3, :3] = p[:3, :3].T
    out[:3, 3] = -p[:3, :3].T @ p[:3, 3]
    return out


def resize_intrinsics(K: np.ndarray, sx: float, sy: float) -> np.ndarray:
    """``K`` of an image resized by ``sx`` horizontally and ``sy`` vertically (new size / old size).

    With integer pixel centres and a resampler that aligns pixel *edges* (PIL, OpenCV ``resize``,
    ``F.interpolate(align_corners=False)``), new pixel ``x'`` is centred on old ``(x' + 0.5) / sx - 0.5``,
    so ``f' = sx f`` and ``c' = sx (c + 0.5) - 0.5``. For ``sx = sy = 1/s`` with integer ``s`` this is
    exactly :func:`monsterpp.volume.homography.scale_intrinsics` (a pixel averaging an ``s x s`` block)."""
    out = np.array(K, dtype=np.float64, copy=True)
    out[0, 0] *= sx
    out[0, 1] *= sx
    out[1, 1] *= sy
    out[0, 2] = sx * (out[0, 2] + 0.5) - 0.5
    out[1, 2] = sy * (out[1, 2] + 0.5) - 0.5
    return out


def backproject(depth: np.ndarray, K: np.ndarray, pose: np.ndarray, mask: Optional[np.ndarray] = None
                ) -> Tuple[np.ndarray, np.ndarray]:
    """World points of the pixels of a depth map ``(H, W)`` (where ``mask``, default ``depth > 0``).

    Returns ``(points (M, 3) float64, (rows, cols))`` in row-major order."""
    d = np.asarray(depth, dtype=np.float64)
    m = (np.isfinite(d) & (d > 0)) if mask is None else (np.asarray(mask, bool) & np.isfinite(d) & (d > 0))
    v, u = np.nonzero(m)
    z = d[v, u]
    pix = np.stack([u * z, v * z, z], 0)                                    # (3, M)
    cam = np.linalg.solve(np.asarray(K, np.float64), pix)
    p = np.asarray(pose, dtype=np.float64)
    world = p[:3, :3].T @ (cam - p[:3, 3:4])
    return world.T, (v, u)


def project(points: np.ndarray, K: np.ndarray, pose: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """World points ``(M, 3)`` -> pixel coordinates ``(M, 2)`` and camera depth ``(M,)``
    (coordinates are ``nan`` where the depth is not positive)."""
    p = np.asarray(pose, dtype=np.float64)
    cam = np.asarray(points, dtype=np.float64) @ p[:3, :3].T + p[:3, 3]
    pix = cam @ np.asarray(K, np.float64).T
    z = cam[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = pix[:, :2] / np.where(z > 0, z, np.nan)[:, None]
    return uv, z


def check_pose(pose: np.ndarray, where: str, tol: float = 1e-3) -> np.ndarray:
    """A (4, 4) world-to-camera matrix with a rotation block, or :class:`CameraFormatError` naming ``where``."""
    p = np.asarray(pose, dtype=np.float64)
    if p.shape != (4, 4) or not np.all(np.isfinite(p)):
        raise CameraFormatError(f"{where}: the extrinsic must be a finite 4x4 matrix, got shape {p.shape}")
    if not np.allclose(p[3], [0, 0, 0, 1], atol=tol):
        raise CameraFormatError(f"{where}: the last row of the extrinsic is {p[3].tolist()}, expected [0, 0, 0, 1] "
                                "(is this a 3x4 projection matrix P = K [R | t]?)")
    r = p[:3, :3]
    err = float(np.abs(r @ r.T - np.eye(3)).max())
    if err > tol or np.linalg.det(r) < 0:
        raise CameraFormatError(f"{where}: the extrinsic's 3x3 block is not a rotation (|R R^T - I| = {err:.2g}, "
                                f"det {np.linalg.det(r):.3g}); a world-to-camera [R | t] is expected")
    return p


def check_intrinsics(K: np.ndarray, where: str) -> np.ndarray:
    """A pinhole (3, 3) ``K`` with positive focal lengths, or :class:`CameraFormatError` naming ``where``."""
    k = np.asarray(K, dtype=np.float64)
    if k.shape != (3, 3) or not np.all(np.isfinite(k)):
        raise CameraFormatError(f"{where}: the intrinsic must be a finite 3x3 matrix, got shape {k.shape}")
    if not np.allclose(k[2], [0, 0, 1], atol=1e-9) or abs(k[1, 0]) > 1e-9:
        raise CameraFormatError(f"{where}: the intrinsic {k.tolist()} is not [[fx, s, cx], [0, fy, cy], [0, 0, 1]]")
    if k[0, 0] <= 0 or k[1, 1] <= 0:
        raise CameraFormatError(f"{where}: focal lengths must be positive, got fx={k[0, 0]}, fy={k[1, 1]}")
    return k
