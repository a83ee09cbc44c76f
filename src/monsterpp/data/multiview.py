"""Procedural multi-view stereo samples: a reference view and close neighbours with exact depth.

Built on :mod:`monsterpp.data.scenes` (analytic ray casting, textures that depend only on surface
coordinates, so a 3-D point has the same colour in every view). Each sample is a room corner with
boxes and pillars (:func:`~monsterpp.data.scenes.make_multiview_scene`) plus free-standing slanted
shapes in front of the reference camera (occluders at varied depths), seen by a reference camera on
an arc in front of the scene and ``n_views - 1`` source cameras a short baseline away -- sideways
(like a moving robot) or along the optical axis (like a driving car, whose epipole lies inside
the image) -- each turned towards a slightly different target, with a small roll: general,
unrectified poses whose parallax is a few pixels to ~15 % of the width.

Samples follow the MVS dataset contract shared with the real datasets: ``images (N, H, W, 3)``
uint8 (view 0 = reference), ``intrinsics (N, 3, 3)`` and ``poses (N, 4, 4)`` (world-to-camera)
float32, ``depth (H, W)`` float32 reference depth (0 = invalid), ``valid (H, W)`` bool,
``depth_range (2,)`` float32 and ``meta``.
"""

from __future__ import annotations

import math
from typing import Any, Dict, Optional, Sequence, Tuple

import numpy as np

from .scenes import Camera, Plane, Shape, look_at, make_multiview_scene, random_texture
from .scenes.geometry import _to_uint8, _unit

__all__ = ["render_mvs_sample", "SyntheticMVS", "SyntheticMVSDataset", "DEFAULT_DEPTH_RANGE"]

#: Depth range of the procedural scenes (scene units): the nearest surfaces are ~1.5 away, the far walls ~14.
DEFAULT_DEPTH_RANGE = (1.0, 16.0)


def _source_camera(ref: Camera, target: np.ndarray, rng: np.random.Generator,
                   baseline: Tuple[float, float], forward_prob: float) -> Camera:
    """A camera ``baseline`` away from ``ref``: sideways (camera x, with some vertical and depth
    component) or, with ``forward_prob``, along the viewing direction; looking at a jittered target."""
    r = ref.R
    x_ax, y_ax, z_ax = r[0], r[1], r[2]                     # camera axes in world coordinates
    if rng.random() < forward_prob:
        d = np.sign(rng.uniform(-1, 1)) * z_ax + 0.3 * rng.uniform(-1, 1) * x_ax + 0.15 * rng.uniform(-1, 1) * y_ax
    else:
        d = np.sign(rng.uniform(-1, 1)) * x_ax + 0.3 * rng.uniform(-1, 1) * y_ax + 0.3 * rng.uniform(-1, 1) * z_ax
    center = ref.center + rng.uniform(*baseline) * _unit(d)
    rot, t = look_at(center, target + rng.uniform(-0.15, 0.15, 3), roll=rng.uniform(-0.05, 0.05))
    return Camera(ref.K.copy(), rot, t)


def _occluders(scene: Any, ref: Camera, rng: np.random.Generator, count: int, px_per_unit: float) -> None:
    """Add ``count`` slanted textured shapes 1.5-5 units in front of the reference camera."""
    r = ref.R
    for _ in range(count):
        dist = rng.uniform(1.5, 5.0)
        # somewhere in the reference view: a ray within ~0.8 of the half field of view
        ray = r[2] + rng.uniform(-0.45, 0.45) * r[0] + rng.uniform(-0.3, 0.35) * r[1]
        origin = ref.center + dist * _unit(ray)
        normal = _unit(-r[2] + rng.uniform(-0.9, 0.9) * r[0] + rng.uniform(-0.6, 0.6) * r[1])
        e1 = _unit(np.cross(normal, r[1] + rng.uniform(-0.3, 0.3, 3)))
        e2 = np.cross(normal, e1)
        size = rng.uniform(0.2, 0.6) * dist / 3.0
        kind = str(rng.choice(["rect", "ellipse", "blob"]))
        lobes: Tuple[Tuple[int, float, float], ...] = ()
        if kind == "blob":
            lobes = tuple((int(rng.integers(2, 6)), float(rng.uniform(0.05, 0.3)), float(rng.uniform(0, 6.3)))
                          for _ in range(int(rng.integers(1, 3))))
        shape = Shape(kind, size, size * rng.uniform(0.5, 1.0), lobes)
        tex = random_texture(rng, low_texture=rng.random() < 0.15)
        scene.surfaces.append(Plane(origin, e1, e2, tex, shape, tex_scale=px_per_unit))


def render_mvs_sample(height: int, width: int, *, seed: int, n_views: int = 3,
                      baseline: Tuple[float, float] = (0.3, 0.8), forward_prob: float = 0.3,
                      max_occluders: int = 3, depth_range: Sequence[float] = DEFAULT_DEPTH_RANGE) -> Dict[str, Any]:
    """One procedural MVS sample (deterministic in ``seed``); see the module docstring for the keys.

    ``baseline``: range of the reference-to-source camera distance (scene units; the scene lies
    ~2-14 away); ``forward_prob``: share of sources displaced along the optical axis;
    ``max_occluders``: up to that many free-standing shapes in front of the reference view.
    """
    if n_views < 2:
        raise ValueError(f"n_views must be >= 2 (a reference and a source), got {n_views}")
    rng = np.random.default_rng([int(seed), 20250])
    scene, _ = make_multiview_scene(1, height, width, seed=int(seed), n_boxes=int(rng.integers(2, 7)),
                                    n_pillars=int(rng.integers(0, 3)))
    f = 0.9 * width
    K = np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1.0]])
    phi, rho = rng.uniform(-0.7, 0.7), rng.uniform(3.5, 5.5)
    center = np.array([rho * math.sin(phi), -rng.uniform(0.3, 1.4), -rho * math.cos(phi) + 0.5])
    target = np.array([0.0, 0.3, 0.5]) + rng.uniform(-0.4, 0.4, 3)
    ref = Camera(K, *look_at(center, target, roll=rng.uniform(-0.1, 0.1)))
    _occluders(scene, ref, rng, int(rng.integers(0, max_occluders + 1)), 0.9 * width / 8.0)
    cams = [ref] + [_source_camera(ref, target, rng, baseline, forward_prob) for _ in range(n_views - 1)]
    images = []
    depth = None
    for i, cam in enumerate(cams):
        out = scene.render(cam, height, width)
        images.append(_to_uint8(out["image"]))
        if i == 0:
            depth = out["depth"]
    valid = np.isfinite(depth)
    return {
        "images": np.stack(images),
        "intrinsics": np.stack([c.K for c in cams]).astype(np.float32),
        "poses": np.stack([c.pose for c in cams]).astype(np.float32),
        "depth": np.where(valid, depth, 0.0).astype(np.float32),
        "valid": valid,
        "depth_range": np.asarray(depth_range, np.float32),
        "meta": {"seed": int(seed)},
    }


class SyntheticMVS:
    """Dataset of procedural MVS samples: sample ``i`` is ``render_mvs_sample(..., seed=seed * 1_000_003 + i)``.

    ``cache=True`` keeps rendered samples in memory (a sample is ~100 KB at 96x128 with 3 views), so
    epochs after the first cost no rendering. ``render_kw`` go to :func:`render_mvs_sample`.
    """

    name = "synthetic_mvs"
    layout = "(procedural: no files)"
    sparse = False
    task = "mvs"

    def __init__(self, length: int = 1000, height: int = 96, width: int = 128, seed: int = 0, *, n_views: int = 3,
                 cache: bool = True, **render_kw: Any) -> None:
        if length < 1:
            raise ValueError(f"length must be >= 1, got {length}")
        self.length, self.height, self.width, self.seed = int(length), int(height), int(width), int(seed)
        self.n_views, self.render_kw = int(n_views), render_kw
        self.root = None
        self._cache: Optional[Dict[int, Dict[str, Any]]] = {} if cache else None

    def __len__(self) -> int:
        return self.length

    def __getitem__(self, index: int) -> Dict[str, Any]:
        if not -self.length <= index < self.length:
            raise IndexError(f"{self.name}: index {index} out of range for {self.length} samples")
        index %= self.length
        if self._cache is not None and index in self._cache:
            s = self._cache[index]
        else:
            seed = self.seed * 1_000_003 + index
            s = render_mvs_sample(self.height, self.width, seed=seed, n_views=self.n_views, **self.render_kw)
            s["meta"] = {"dataset": self.name, "name": f"synthetic_mvs_{self.seed}_{index:06d}", "index": index,
                         "seed": seed, "files": {}}
            if self._cache is not None:
                self._cache[index] = s
        # copies: augmentation must not change the cached arrays
        return {k: (v.copy() if isinstance(v, np.ndarray) else dict(v) if isinstance(v, dict) else v)
                for k, v in s.items()}

    def __repr__(self) -> str:
        return f"SyntheticMVS(n={self.length}, {self.n_views} views, {self.height}x{self.width}, seed={self.seed})"


class SyntheticMVSDataset(SyntheticMVS):
    """Registry entry (``build_dataset("synthetic_mvs", root, **kw)``): ``root`` is ignored."""

    def __init__(self, root: Any = None, **kwargs: Any) -> None:
        super().__init__(**kwargs)
