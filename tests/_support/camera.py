"""A raw (unrectified, distorted) stereo rig rendered from a procedural scene, with exact geometry.

The scene (:func:`monsterpp.data.scenes.make_stereo_scene`) lives in the left camera's frame. Each raw
view is rendered by undistorting its pixel grid (OpenCV's model, iterated to convergence) into
normalised rays and casting them into the scene, so the images follow the stated intrinsics,
distortion and pose exactly; depth of the raw left view comes with it.
"""

from __future__ import annotations

from typing import Any, Dict

import numpy as np

from monsterpp.data.scenes import Camera, make_stereo_scene


def rodrigues(rx: float, ry: float, rz: float) -> np.ndarray:
    v = np.array([rx, ry, rz], np.float64)
    theta = np.linalg.norm(v)
    if theta == 0:
        return np.eye(3)
    k = v / theta
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(theta) * kx + (1 - np.cos(theta)) * kx @ kx


def _undistort_normalised(xs: np.ndarray, ys: np.ndarray, K: np.ndarray, D: np.ndarray):
    import cv2

    pts = np.stack([xs.ravel(), ys.ravel()], 1).reshape(-1, 1, 2).astype(np.float64)
    crit = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    try:
        n = cv2.undistortPoints(pts, K, D, criteria=crit)
    except (TypeError, cv2.error):
        n = cv2.undistortPointsIter(pts, K, D, None, None, crit)
    return n[:, 0, 0], n[:, 0, 1]


def render_raw_rig(h: int = 120, w: int = 200, seed: int = 5, max_disp: float = 24.0) -> Dict[str, Any]:
    """``left, right`` raw uint8 views, ``depth_left`` (z in the raw left camera, inf = miss) and the
    OpenCV calibration ``K1 D1 K2 D2 R T`` (``X_right = R X_left + T``, baseline 1 scene unit), plus
    ``scene`` for rendering other cameras."""
    scene = make_stereo_scene(h, w, seed=seed, max_disp=max_disp, low_texture_prob=0.0)
    f = scene.focal
    K1 = np.array([[f, 0, w / 2 - 3.0], [0, f * 1.01, h / 2 + 2.0], [0, 0, 1]])
    K2 = np.array([[f * 0.99, 0, w / 2 + 4.0], [0, f, h / 2 - 1.5], [0, 0, 1]])
    D1 = np.array([-0.15, 0.05, 0.001, -0.0008, 0.0])
    D2 = np.array([-0.10, 0.02, -0.0006, 0.0005, 0.0])
    R = rodrigues(0.012, -0.02, 0.025)
    centre2 = np.array([1.0, 0.03, -0.02])            # right camera centre in the left frame
    T = -R @ centre2
    out: Dict[str, Any] = {"K1": K1, "D1": D1, "K2": K2, "D2": D2, "R": R, "T": T, "scene": scene}
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    for name, K, D, cam in (("left", K1, D1, Camera(np.eye(3))), ("right", K2, D2, Camera(np.eye(3), R, T))):
        nx, ny = _undistort_normalised(xs, ys, K, D)
        depth, sid, u, v = scene.cast(cam, nx, ny)
        img = scene.shade(sid, u, v).reshape(h, w, 3)
        out[name] = np.clip(np.rint(img), 0, 255).astype(np.uint8)
        if name == "left":
            out["depth_left"] = depth.reshape(h, w)
    return out


def render_in_camera(scene: Any, K: np.ndarray, R: np.ndarray, h: int, w: int) -> np.ndarray:
    """Depth (z) seen by an undistorted camera at the left camera's centre rotated by ``R`` (world->camera)."""
    ys, xs = np.mgrid[0:h, 0:w]
    depth, _, _, _ = scene.cast(Camera(np.asarray(K, np.float64), np.asarray(R, np.float64)), xs, ys)
    return depth.reshape(h, w)


def write_opencv_yaml(path: str, **mats: Any) -> None:
    import cv2

    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    for k, v in mats.items():
        if isinstance(v, (int, float)):
            fs.write(k, v)
        else:
            fs.write(k, np.asarray(v, np.float64))
    fs.release()
