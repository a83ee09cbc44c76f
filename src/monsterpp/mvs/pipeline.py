"""One reference view through a predictor: resize, check that the sources can see it, predict.

**Working size.** The model takes H, W that are multiples of 32 (``predictor.multiple``). The
reference image is scaled so its longer side is at most ``max_dim`` (if given), then each side is
rounded to the nearest multiple (at least one multiple). Every source view is resized to that same
size (a source of another size or aspect ratio is simply scaled anisotropically) and each ``K``
follows its own image with :func:`monsterpp.data.cameras.resize_intrinsics` (``f' = s f``,
``c' = s (c + 1/2) - 1/2``: the pixel-centre rule of PIL's resize, which is used, bilinear with
antialiasing on downscales). Outputs are written at the working size, with the working ``K`` beside
them (``cams/NAME_cam.txt``), so depth, camera and point cloud always agree exactly.

**Visibility.** Before predicting, each source is tested with
:func:`monsterpp.volume.homography.homography_grid` on a coarse grid of reference pixels and eight
log-spaced depths of the range: the share of (pixel, depth) samples that land in front of the
source camera and inside its image. Sources with none are dropped; if none is left (every source
behind the reference, facing away, or looking elsewhere) the view is refused with that reason.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, List, Optional, Sequence, Tuple

import numpy as np
import torch
from PIL import Image

from monsterpp.core.errors import InputError
from monsterpp.data.cameras import View, invert_pose, resize_intrinsics
from monsterpp.io.formats import read_image
from monsterpp.volume.homography import homography_grid, relative_pose

__all__ = ["working_size", "load_view", "source_visibility", "MVSInput", "prepare_input", "predict_depth"]


def working_size(width: int, height: int, multiple: int = 32, max_dim: Optional[int] = None) -> Tuple[int, int]:
    """``(W', H')``: scaled to ``max_dim`` on the longer side (never up), rounded to multiples of ``multiple``."""
    s = 1.0 if not max_dim else min(1.0, float(max_dim) / max(width, height))
    r = lambda x: max(multiple, int(round(x * s / multiple)) * multiple)  # noqa: E731
    return r(width), r(height)


def load_view(path: str, view: View, size: Tuple[int, int]) -> Tuple[np.ndarray, np.ndarray]:
    """The image of ``view`` as uint8 ``(H', W', 3)`` at ``size = (W', H')`` and its ``K`` at that size."""
    img = read_image(path)
    h, w = img.shape[:2]
    if (w, h) != (view.width, view.height):
        raise InputError(f"{path} decodes to {w}x{h}, but its camera is {view.width}x{view.height}")
    if (w, h) != tuple(size):
        img = np.asarray(Image.fromarray(img).resize(tuple(size), Image.BILINEAR))
    return img, resize_intrinsics(view.K, size[0] / w, size[1] / h)


def source_visibility(K_ref: np.ndarray, pose_ref: np.ndarray, Ks: Sequence[np.ndarray], poses: Sequence[np.ndarray],
                      size: Tuple[int, int], depth_range: Tuple[float, float], grid: int = 8,
                      num_depths: int = 8) -> np.ndarray:
    """Share (0..1) of coarse reference samples each source sees (in front of it, inside its image)."""
    w, h = size
    gw, gh = max(2, math.ceil(w / grid)), max(2, math.ceil(h / grid))
    Kc = torch.tensor(resize_intrinsics(K_ref, gw / w, gh / h))[None]
    d = torch.exp(torch.linspace(math.log(depth_range[0]), math.log(depth_range[1]), num_depths,
                                 dtype=torch.float64))[None]
    pref = torch.tensor(np.asarray(pose_ref, np.float64))[None]
    out = []
    for K, pose in zip(Ks, poses):
        rel = relative_pose(pref, torch.tensor(np.asarray(pose, np.float64))[None])
        _, valid = homography_grid(Kc, torch.tensor(np.asarray(K, np.float64))[None], rel, d, gh, gw, src_size=(h, w))
        out.append(float(valid.double().mean()))
    return np.array(out)


@dataclass
class MVSInput:
    """One prediction's views at the working size (view 0 the reference)."""

    images: np.ndarray          # (N, H, W, 3) uint8
    intrinsics: np.ndarray      # (N, 3, 3) float64
    poses: np.ndarray           # (N, 4, 4) float64
    depth_range: Tuple[float, float]
    sources: List[int]          # scene indices of views 1..N-1
    visibility: List[float]     # per source, what source_visibility measured
    dropped: List[Tuple[int, float]]  # sources left out for seeing nothing: (scene index, visibility)


def prepare_input(paths: Sequence[str], views: Sequence[View], ref: int, sources: Sequence[int],
                  depth_range: Tuple[float, float], multiple: int = 32, max_dim: Optional[int] = None,
                  size: Optional[Tuple[int, int]] = None) -> MVSInput:
    """Load and resize the reference and its sources, dropping sources that cannot see the reference."""
    v = views[ref]
    size = size or working_size(v.width, v.height, multiple, max_dim)
    img, K = load_view(paths[ref], v, size)
    srcK = [resize_intrinsics(views[j].K, size[0] / views[j].width, size[1] / views[j].height) for j in sources]
    vis = source_visibility(K, v.pose, srcK, [views[j].pose for j in sources], size, depth_range)
    keep = [k for k in range(len(sources)) if vis[k] > 0]
    if not keep:
        detail = ", ".join(f"{views[j].name} ({_why(K, v.pose, views[j], depth_range)})" for j in sources)
        raise InputError(f"{v.name}: no source view sees any point in front of it between depth {depth_range[0]:g} "
                         f"and {depth_range[1]:g}: {detail}. Check that the poses are world-to-camera "
                         "(x right, y down, z forward) and the depth range")
    images, Ks, poses = [img], [K], [v.pose]
    for k in keep:
        j = sources[k]
        im, Kj = load_view(paths[j], views[j], size)
        images.append(im)
        Ks.append(Kj)
        poses.append(views[j].pose)
    dropped = [(sources[k], float(vis[k])) for k in range(len(sources)) if k not in keep]
    return MVSInput(np.stack(images), np.stack(Ks), np.stack(poses), depth_range, [sources[k] for k in keep],
                    [float(vis[k]) for k in keep], dropped)


def _why(K_ref: np.ndarray, pose_ref: np.ndarray, src: View, depth_range: Tuple[float, float]) -> str:
    """A short reason for a blind source: the reference's view is behind it, or outside its image."""
    mid = math.sqrt(depth_range[0] * depth_range[1])
    ahead = np.linalg.solve(K_ref, [K_ref[0, 2], K_ref[1, 2], 1.0]) * mid            # on the reference's axis
    world = pose_ref[:3, :3].T @ (ahead - pose_ref[:3, 3])
    if src.pose[2, :3] @ world + src.pose[2, 3] <= 0:
        return "what the reference sees is behind this camera"
    return "what the reference sees falls outside its image"


def predict_depth(predictor: Callable[..., Tuple[torch.Tensor, torch.Tensor]], inp: MVSInput
                  ) -> Tuple[np.ndarray, np.ndarray]:
    """Run ``predictor`` on one :class:`MVSInput`; returns float32 ``(H, W)`` depth and confidence."""
    images = torch.from_numpy(np.ascontiguousarray(inp.images.transpose(0, 3, 1, 2), dtype=np.float32))[None]
    K = torch.from_numpy(inp.intrinsics.astype(np.float32))[None]
    # Re-centre the world on the reference camera in float64 before the float32 cast: relative poses
    # (all the geometry depends on) are unchanged, and large world coordinates lose no precision.
    P = torch.from_numpy((inp.poses @ invert_pose(inp.poses[0])).astype(np.float32))[None]
    rng = torch.tensor([inp.depth_range], dtype=torch.float32)
    depth, conf = predictor(images, K, P, rng)
    h, w = inp.images.shape[1:3]
    for what, t in (("depth", depth), ("confidence", conf)):
        if tuple(t.shape[-2:]) != (h, w) or t.numel() != h * w:
            raise InputError(f"the method returned {what} of shape {tuple(t.shape)} for views of {w}x{h}; "
                             f"expected (1, 1, {h}, {w})")
    depth = depth.detach().float().cpu().numpy().reshape(-1, h, w)[0]
    conf = conf.detach().float().cpu().numpy().reshape(-1, h, w)[0]
    return depth, np.clip(conf, 0.0, 1.0)
