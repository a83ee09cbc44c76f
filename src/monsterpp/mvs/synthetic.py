"""Generated multi-view scenes as the files users have, with exact geometry to check against.

* :func:`write_synthetic_colmap`: render :func:`monsterpp.data.scenes.make_multiview_scene` and write
  it as a COLMAP project (``images/``, ``sparse/`` text or binary, with 3-D points sampled from the
  true surfaces so depth ranges and view selection work as on a real reconstruction).
* :class:`SceneOracle`: a predictor (the harness's contract) that ray-casts the true depth of the
  reference view at whatever resolution and intrinsics it is given: ``monsterpp mvs`` end to end
  with perfect depth, so fusion and the geometry of the harness can be checked exactly.
* :func:`surface_distance`: distance from points to the nearest true surface of the scene.
"""

from __future__ import annotations

import os
from typing import Any, Dict, Tuple

import numpy as np
import torch

from monsterpp.data.cameras import View, backproject, colmap_model_from_views, invert_pose, write_colmap_model
from monsterpp.data.scenes import Camera, Cylinder, Plane, Scene, make_multiview_scene, render_multiview_scene
from monsterpp.io.formats import write_image

__all__ = ["write_synthetic_colmap", "SceneOracle", "surface_distance"]


def write_synthetic_colmap(root: str, n_views: int = 5, height: int = 96, width: int = 128, *, seed: int = 0,
                           binary: bool = False, n_points: int = 2000, **scene_kwargs: Any) -> Dict[str, Any]:
    """Write a generated scene as ``root/images/NNN.png`` + ``root/sparse/`` (COLMAP, text or binary).

    Returns ``{"colmap", "images", "render"}``: the two folders and the render dict
    (images, depths, K, poses, valid, scene, cameras)."""
    r = render_multiview_scene(n_views, height, width, seed=seed, return_scene=True, **scene_kwargs)
    img_dir, sparse = os.path.join(root, "images"), os.path.join(root, "sparse")
    os.makedirs(img_dir, exist_ok=True)
    views = []
    for i, cam in enumerate(r["cameras"]):
        name = f"{i:03d}.png"
        write_image(os.path.join(img_dir, name), r["images"][i])
        views.append(View(name, cam.K, cam.pose, width, height))
    rng = np.random.default_rng(seed)
    pts, cols = [], []
    for i, cam in enumerate(r["cameras"]):   # points on the true surfaces, as SfM would triangulate them
        xyz, (v, u) = backproject(r["depths"][i], cam.K, cam.pose, r["valid"][i])
        take = rng.choice(len(xyz), size=min(len(xyz), max(1, n_points // n_views)), replace=False)
        pts.append(xyz[take])
        cols.append(r["images"][i][v[take], u[take]])
    model = colmap_model_from_views(views, np.concatenate(pts), np.concatenate(cols))
    write_colmap_model(sparse, model, binary=binary)
    return {"colmap": sparse, "images": img_dir, "render": r}


class SceneOracle:
    """Predictor returning the true depth of the reference view of a generated scene.

    Built with the arguments of :func:`make_multiview_scene`. The reference camera's world pose is
    recovered from the inputs: the harness may re-centre the world on the reference (poses are then
    relative), so the oracle finds the scene camera whose relative poses to the others match the
    sources'. Confidence is 1 wherever a surface is hit; depth 0 where the ray hits nothing."""

    multiple = 32

    def __init__(self, n_views: int, height: int, width: int, *, seed: int, **scene_kwargs: Any) -> None:
        self.scene, self.cameras = make_multiview_scene(n_views, height, width, seed=seed, **scene_kwargs)
        self.world = [c.pose for c in self.cameras]

    def _world_pose(self, poses: np.ndarray) -> np.ndarray:
        rel = [poses[j] @ invert_pose(poses[0]) for j in range(1, len(poses))]
        for P in self.world:
            cands = [Q @ invert_pose(P) for Q in self.world]
            if all(any(np.allclose(r, c, atol=1e-4) for c in cands) for r in rel):
                return P
        raise ValueError("SceneOracle: the input poses match no camera of the scene it was built for")

    def __call__(self, images: torch.Tensor, intrinsics: torch.Tensor, poses: torch.Tensor,
                 depth_range: torch.Tensor) -> Tuple[torch.Tensor, torch.Tensor]:
        h, w = images.shape[-2:]
        P = self._world_pose(poses[0].double().numpy())
        K = intrinsics[0, 0].double().numpy()
        cam = Camera(K, P[:3, :3], P[:3, 3])
        ys, xs = np.mgrid[0:h, 0:w]
        depth, _, _, _ = self.scene.cast(cam, xs, ys)
        depth = np.where(np.isfinite(depth), depth, 0.0).reshape(1, 1, h, w)
        d = torch.from_numpy(depth.astype(np.float32))
        return d, (d > 0).float()


def _plane_distance(pl: Plane, p: np.ndarray) -> np.ndarray:
    rel = p - pl.origin
    if pl.shape is None or pl.shape.kind != "rect":
        # unbounded plane (a lower bound of the distance for non-rectangular outlines)
        return np.abs(rel @ pl.normal)
    u = np.clip(rel @ pl.e1, -pl.shape.a, pl.shape.a)
    v = np.clip(rel @ pl.e2, -pl.shape.b, pl.shape.b)
    closest = pl.origin + u[:, None] * pl.e1 + v[:, None] * pl.e2
    return np.linalg.norm(p - closest, axis=1)


def _cylinder_distance(c: Cylinder, p: np.ndarray) -> np.ndarray:
    radial = np.hypot(p[:, 0] - c.x0, p[:, 2] - c.z0) - c.radius
    dy = np.maximum(0.0, np.maximum(c.y_range[0] - p[:, 1], p[:, 1] - c.y_range[1]))
    return np.hypot(radial, dy)   # an open tube: off its height the nearest point is on a rim


def surface_distance(scene: Scene, points: np.ndarray, chunk: int = 200000) -> np.ndarray:
    """Euclidean distance (M,) from world points (M, 3) to the nearest surface of ``scene``."""
    p = np.asarray(points, np.float64).reshape(-1, 3)
    out = np.empty(len(p))
    for s in range(0, len(p), chunk):
        q = p[s:s + chunk]
        best = np.full(len(q), np.inf)
        for surf in scene.surfaces:
            d = _plane_distance(surf, q) if isinstance(surf, Plane) else _cylinder_distance(surf, q)
            best = np.minimum(best, d)
        out[s:s + chunk] = best
    return out

