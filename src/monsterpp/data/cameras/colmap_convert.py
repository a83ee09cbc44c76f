"""COLMAP models <-> :class:`View` s: pinhole intrinsics in this package's pixel convention, the
refusal of distorted cameras (with the ``colmap image_undistorter`` command to run), and models built
from views (to convert an MVSNet folder or a synthetic scene into COLMAP files).

COLMAP puts the centre of the top-left pixel at ``(0.5, 0.5)`` (its docs; colmap/colmap#2587, #4566),
one half pixel from the integer-centre convention used here, so the principal point loses 0.5 on the
way in (:func:`colmap_intrinsics`) and gains it back on the way out (:func:`camera_from_intrinsics`).
"""

from __future__ import annotations

from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from .colmap import ColmapCamera, ColmapImage, ColmapModel, ColmapPoint3D
from .common import CameraFormatError, UnsupportedCameraError, View, check_pose, project, rotmat_to_qvec

__all__ = ["COLMAP_PIXEL_OFFSET", "undistort_command", "colmap_intrinsics", "camera_from_intrinsics",
           "image_from_pose", "colmap_views", "colmap_model_from_views"]

#: COLMAP principal point minus ours (pixel centres at +0.5 in COLMAP, at integers here)
COLMAP_PIXEL_OFFSET = 0.5


def undistort_command(model_dir: str, image_dir: str = "IMAGES") -> str:
    """The COLMAP command that turns a distorted model into PINHOLE cameras with undistorted images."""
    return (f"colmap image_undistorter --image_path {image_dir} --input_path {model_dir} "
            f"--output_path UNDISTORTED --output_type COLMAP  "
            "(then use --colmap UNDISTORTED/sparse --images UNDISTORTED/images)")


def colmap_intrinsics(camera: ColmapCamera, where: str = "", image_dir: str = "IMAGES") -> np.ndarray:
    """``K`` (3, 3) of a pinhole COLMAP camera in this package's integer-pixel-centre convention."""
    if camera.model == "SIMPLE_PINHOLE":
        f, cx, cy = camera.params
        fx = fy = f
    elif camera.model == "PINHOLE":
        fx, fy, cx, cy = camera.params
    else:
        raise UnsupportedCameraError(
            f"{where or 'COLMAP model'}: camera {camera.id} is {camera.model}, a model with lens distortion; "
            "multi-view stereo needs undistorted PINHOLE or SIMPLE_PINHOLE cameras. Run: "
            + undistort_command(where or "SPARSE_MODEL", image_dir))
    return np.array([[fx, 0.0, cx - COLMAP_PIXEL_OFFSET], [0.0, fy, cy - COLMAP_PIXEL_OFFSET], [0.0, 0.0, 1.0]])


def camera_from_intrinsics(camera_id: int, K: np.ndarray, width: int, height: int) -> ColmapCamera:
    """A ``PINHOLE`` camera (``SIMPLE_PINHOLE`` when ``fx == fy``) from an integer-centre ``K``."""
    k = np.asarray(K, np.float64)
    if abs(k[0, 1]) > 1e-12:
        raise CameraFormatError(f"camera {camera_id}: COLMAP pinhole models have no skew, K[0, 1] = {k[0, 1]}")
    cx, cy = k[0, 2] + COLMAP_PIXEL_OFFSET, k[1, 2] + COLMAP_PIXEL_OFFSET
    if k[0, 0] == k[1, 1]:
        return ColmapCamera(camera_id, "SIMPLE_PINHOLE", int(width), int(height), np.array([k[0, 0], cx, cy]))
    return ColmapCamera(camera_id, "PINHOLE", int(width), int(height), np.array([k[0, 0], k[1, 1], cx, cy]))


def image_from_pose(image_id: int, pose: np.ndarray, camera_id: int, name: str) -> ColmapImage:
    """A :class:`ColmapImage` (no 2-D points) from a world-to-camera 4x4."""
    p = np.asarray(pose, np.float64)
    return ColmapImage(image_id, rotmat_to_qvec(p[:3, :3]), p[:3, 3].copy(), camera_id, name)


def colmap_views(model: ColmapModel, image_dir: str = "IMAGES") -> List[View]:
    """One :class:`View` per registered image, in image-id order; distorted cameras are refused."""
    where = model.path or "COLMAP model"
    views = []
    for iid in sorted(model.images):
        im = model.images[iid]
        cam = model.cameras[im.camera_id]
        K = colmap_intrinsics(cam, where, image_dir)
        pose = check_pose(im.pose, f"{where}: image {iid} ({im.name})")
        views.append(View(im.name, K, pose, cam.width, cam.height, id=iid, extra={"camera_id": im.camera_id}))
    if not views:
        raise CameraFormatError(f"{where}: the model has no registered images")
    return views


def colmap_model_from_views(views: Sequence[View], points_xyz: Optional[np.ndarray] = None,
                            points_rgb: Optional[np.ndarray] = None) -> ColmapModel:
    """A COLMAP model of ``views`` (one pinhole camera per distinct ``K`` and size, images numbered
    from 1 in order), e.g. to convert an MVSNet folder or a synthetic scene to COLMAP files.

    ``points_xyz`` (M, 3) become ``points3D`` (colours ``points_rgb`` (M, 3) uint8, grey by default),
    each tracked by the views it projects into, in front of them; the images get matching 2-D points.
    """
    cams: Dict[int, ColmapCamera] = {}
    key_to_cam: Dict[tuple, int] = {}
    images: Dict[int, ColmapImage] = {}
    for i, v in enumerate(views):
        key = (tuple(np.round(np.asarray(v.K, np.float64).ravel(), 12)), int(v.width), int(v.height))
        if key not in key_to_cam:
            key_to_cam[key] = len(cams) + 1
            cams[key_to_cam[key]] = camera_from_intrinsics(key_to_cam[key], v.K, v.width, v.height)
        images[i + 1] = image_from_pose(i + 1, v.pose, key_to_cam[key], v.name)
    points = None
    if points_xyz is not None:
        xyz = np.asarray(points_xyz, np.float64).reshape(-1, 3)
        rgb = (np.full((len(xyz), 3), 128, np.uint8) if points_rgb is None
               else np.asarray(points_rgb, np.uint8).reshape(-1, 3))
        tracks: List[List[Tuple[int, int]]] = [[] for _ in range(len(xyz))]
        for iid, v in zip(images, views):
            uv, z = project(xyz, v.K, v.pose)
            ok = np.flatnonzero((z > 0) & (uv[:, 0] >= -0.5) & (uv[:, 0] <= v.width - 0.5)
                                & (uv[:, 1] >= -0.5) & (uv[:, 1] <= v.height - 0.5))
            im = images[iid]
            im.xys = uv[ok] + COLMAP_PIXEL_OFFSET
            im.point3D_ids = (ok + 1).astype(np.int64)
            for j, pid in enumerate(ok):
                tracks[pid].append((iid, j))
        points = {}
        for j in range(len(xyz)):
            tr = np.array(tracks[j], np.int32).reshape(-1, 2)
            points[j + 1] = ColmapPoint3D(j + 1, xyz[j].copy(), rgb[j].copy(), 0.0, tr[:, 0].copy(), tr[:, 1].copy())
    return ColmapModel(cams, images, points)
