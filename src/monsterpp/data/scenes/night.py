"""A scene family the default model never saw in training, to measure adaptation without labels: tunnels and
yards at night, lit by a lamp on the camera rig and seen by a noisy monochrome (near-infrared) camera.

How it differs from :mod:`.rich`, the default model's training domain:

* **layouts**: a tunnel (floor, side walls and ceiling running away from the camera into darkness, with
  crates, pillars and cable ducts along the walls), or a yard (rough ground, a far fence of posts, stacked
  containers), instead of objects before a wall, a street and a room;
* **materials**: grey cellular stone (Voronoi cobbles with dark joints), streaked rust and speckled concrete,
  instead of photographs, colour noise, periodic patterns and flat colours;
* **lighting**: one lamp between the two lenses and nothing else: brightness falls with the square of the
  distance, so far surfaces fade to black; no sky, no sun, no ambient light, no reflections;
* **optics and sensor**: monochrome, under-exposed and lifted by a strong tone curve (gamma about 0.45), heavy
  shot and read noise, a fixed column pattern of its own in each camera, strong vignetting and a faint bloom,
  instead of colour cameras with mild per-view differences.

Disparities stay within the default's ``max_disp`` (about 6 to 160 px at 320x512). Geometry and ground truth
are exact, as in :mod:`.rich`; everything is deterministic in the seed.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Dict, Iterator, Optional, Sequence, Tuple

import numpy as np

from .geometry import Camera, Cylinder, Plane, Shape, groups_by_id
from .rich import Material, RichStereoScene, _add_box, _depth
from .textures import RasterTexture, noise_field

__all__ = ["NightStereoScene", "make_night_scene", "render_night_pair", "render_night_sequence", "NIGHT_LAYOUTS"]

NIGHT_LAYOUTS = ("tunnel", "yard")


def _voronoi(rng: np.random.Generator, size: int = 256) -> np.ndarray:
    """Cobbles: cells of random grey levels with dark joints and a little grain."""
    n = int(rng.integers(40, 160))
    pts = rng.uniform(0, size, (n, 2))
    y, x = np.mgrid[0:size, 0:size].astype(np.float32)
    d = np.full((size, size), np.inf, np.float32)
    d2 = np.full((size, size), np.inf, np.float32)
    cell = np.zeros((size, size), np.int64)
    for k, (px, py) in enumerate(pts):  # distances on a torus: the texture tiles without seams
        dx = np.minimum(np.abs(x - px), size - np.abs(x - px))
        dy = np.minimum(np.abs(y - py), size - np.abs(y - py))
        dk = np.sqrt(dx * dx + dy * dy)
        nearer = dk < d
        d2 = np.where(nearer, d, np.minimum(d2, dk))
        cell = np.where(nearer, k, cell)
        d = np.minimum(d, dk)
    tone = rng.uniform(70, 200, n)[cell]
    joint = np.clip((d2 - d) / rng.uniform(1.5, 4.0), 0, 1)
    img = tone * (0.25 + 0.75 * joint) + rng.uniform(4, 14) * noise_field(rng, 1.2)[:size, :size, 0]
    return np.clip(img, 0, 255).astype(np.float32)


def _rust(rng: np.random.Generator, size: int = 256) -> np.ndarray:
    """Streaks running down a plate: noise stretched along one axis over a blotchy base."""
    base = rng.uniform(60, 170) + rng.uniform(20, 50) * noise_field(rng, 2.4)[:size, :size, 0]
    streak = noise_field(rng, 1.6)[:size, :size, 0]
    streak = np.cumsum(streak, axis=0) / np.sqrt(np.arange(1, size + 1, dtype=np.float32))[:, None]
    img = base + rng.uniform(15, 45) * streak
    return np.clip(img, 0, 255).astype(np.float32)


def _concrete(rng: np.random.Generator, size: int = 256) -> np.ndarray:
    """Speckled concrete: fine grain, pits and faint stains."""
    grain = noise_field(rng, 0.6)[:size, :size, 0]
    stains = noise_field(rng, 3.0)[:size, :size, 0]
    pits = (rng.random((size, size)) < rng.uniform(0.003, 0.02)) * rng.uniform(-90, -40)
    img = rng.uniform(90, 190) + rng.uniform(12, 30) * grain + rng.uniform(10, 35) * stains + pits
    return np.clip(img, 0, 255).astype(np.float32)


def _texture(rng: np.random.Generator) -> RasterTexture:
    grey = {"cobbles": _voronoi, "rust": _rust, "concrete": _concrete}[str(
        rng.choice(["cobbles", "rust", "concrete"], p=[0.4, 0.3, 0.3]))](rng)
    img = np.repeat(grey[..., None], 3, axis=2)
    k = float(np.exp(rng.uniform(np.log(0.5), np.log(1.8))))
    return RasterTexture(img, k, float(rng.uniform(0, 2 * np.pi)), tuple(rng.uniform(0, 1e4, 2)))


@dataclass
class NightStereoScene(RichStereoScene):
    """A :class:`~.rich.RichStereoScene` lit only by a lamp midway between the cameras (module docstring):
    Lambertian, ``power / distance^2``; what no surface covers is black."""

    power: float = 1.0e3  # brightness of a surface facing the lamp at unit distance (before the sensor)

    def _shade_lamp(self, hits: Dict[str, np.ndarray], center: np.ndarray) -> np.ndarray:
        sid, u, v, dirs, nrm, depth = hits["sid"], hits["u"], hits["v"], hits["dirs"], hits["normals"], hits["depth"]
        out = np.zeros(sid.shape + (3,), np.float32)
        lamp = (self.left_camera.center + np.array([self.baseline / 2, 0.0, 0.0])).reshape(3, 1)  # on the rig
        for i, m in groups_by_id(sid):
            pts = center.reshape(3, 1) + dirs[:, m] * (depth[m] / dirs[2, m])
            to_lamp = lamp - pts
            dist2 = (to_lamp * to_lamp).sum(0)
            lam = np.clip((nrm[:, m] * to_lamp).sum(0) / np.sqrt(dist2), 0.0, None)
            surf = self.surfaces[i]
            cos = np.maximum(np.abs((nrm[:, m] * dirs[:, m]).sum(0)), 0.2)
            albedo = surf.texture(u[m], v[m], footprint=surf.tex_scale * depth[m] / (self.focal * cos))
            out[m] = albedo * (self.power * lam / dist2)[:, None]
        return out

    def render_view(self, view: str) -> Dict[str, np.ndarray]:
        h, w = self.height, self.width
        ys, xs = np.mgrid[0:h, 0:w]
        cam = self.camera(view)
        hits = self.cast_hits(cam, xs, ys)
        return {"image": self._shade_lamp(hits, cam.center).reshape(h, w, 3), "depth": hits["depth"].reshape(h, w)}


def _tunnel(scene: NightStereoScene, rng: np.random.Generator, d_near: float) -> None:
    """Floor, side walls and ceiling along the view, crates and pillars along the walls, cable ducts."""
    h, w = scene.height, scene.width
    half_w = scene.baseline * rng.uniform(2.0, 5.0)
    half_h = half_w * rng.uniform(0.5, 0.9) * h / w * 2
    x_off, y_off = rng.uniform(-0.3, 0.3) * half_w, rng.uniform(0.0, 0.4) * half_h
    for origin, e1, e2 in ((np.array([0.0, y_off + half_h, 0.0]), np.array([1.0, 0, 0]), np.array([0, 0, 1.0])),
                           (np.array([0.0, y_off - half_h, 0.0]), np.array([1.0, 0, 0]), np.array([0, 0, 1.0])),
                           (np.array([x_off - half_w, 0.0, 0.0]), np.array([0, 0, 1.0]), np.array([0, 1.0, 0])),
                           (np.array([x_off + half_w, 0.0, 0.0]), np.array([0, 0, 1.0]), np.array([0, 1.0, 0]))):
        scene.add(Plane(origin, e1, e2, _texture(rng), tex_scale=scene.focal / (4 * half_w)), Material())
    for _ in range(int(rng.integers(3, 9))):  # crates and pillars along the walls, near to far
        d = float(np.exp(rng.uniform(np.log(6.0), np.log(d_near))))
        z = _depth(scene, d)
        side = rng.choice([-1.0, 1.0])
        px = scene.cx + scene.focal * (x_off + side * half_w * rng.uniform(0.55, 0.85)) / z
        if rng.random() < 0.5:
            _add_box(scene, rng, d, px, scene.cy + scene.focal * (y_off + half_h) / z, rng.uniform(0.1, 0.3) * w)
            for surf in scene.surfaces[-6:]:
                surf.texture = _texture(rng)
        else:
            rad = rng.uniform(0.1, 0.3) * half_w
            x0 = (px - scene.cx) * z / scene.focal
            scene.add(Cylinder(x0, z + rad, rad, _texture(rng), (y_off - half_h, y_off + half_h), scene.focal / z),
                      Material())
    for _ in range(int(rng.integers(1, 4))):  # cable ducts: thin bars high on a wall, running away
        side = rng.choice([-1.0, 1.0])
        y = y_off - half_h * rng.uniform(0.3, 0.9)
        scene.add(Plane(np.array([x_off + side * half_w * 0.98, y, 0.0]), np.array([0, 0, 1.0]),
                        np.array([0, 1.0, 0]), _texture(rng), Shape("rect", 1e3, half_h * rng.uniform(0.01, 0.04)),
                        scene.focal / (4 * half_w)), Material())


def _yard(scene: NightStereoScene, rng: np.random.Generator, d_near: float) -> None:
    """Rough ground, a far fence of posts before a black night, stacked containers."""
    h, w = scene.height, scene.width
    d_bottom = rng.uniform(0.4, 0.9) * d_near
    cam_h = scene.baseline * (h - 1 - scene.cy) / d_bottom
    scene.add(Plane(np.array([0.0, cam_h, 0.0]), np.array([1.0, 0, 0]), np.array([0, 0, 1.0]), _texture(rng),
                    tex_scale=scene.focal / (4 * cam_h)), Material())
    d_fence = rng.uniform(6.0, 12.0)
    z = _depth(scene, d_fence)
    spacing = rng.uniform(0.4, 1.2) * scene.baseline
    for k in range(-12, 13):
        x0 = k * spacing + rng.uniform(-0.1, 0.1) * spacing
        scene.add(Cylinder(x0, z, 0.04 * spacing, _texture(rng), (cam_h - z * 0.3, cam_h), scene.focal / z),
                  Material())
    for _ in range(int(rng.integers(2, 7))):
        d = float(np.exp(rng.uniform(np.log(d_fence * 1.2), np.log(d_near))))
        z = _depth(scene, d)
        px = rng.uniform(-0.1, 1.1) * w
        _add_box(scene, rng, d, px, scene.cy + d * cam_h / scene.baseline, rng.uniform(0.2, 0.5) * w)
        for surf in scene.surfaces[-6:]:
            surf.texture = _texture(rng)


def make_night_scene(height: int, width: int, *, seed: int, layout: Optional[str] = None) -> NightStereoScene:
    """A random scene of the family (module docstring); ``layout``: one of :data:`NIGHT_LAYOUTS` (default:
    random, the tunnel two times in three)."""
    rng = np.random.default_rng([seed, 4242])
    layout = layout or str(rng.choice(NIGHT_LAYOUTS, p=[2 / 3, 1 / 3]))
    if layout not in NIGHT_LAYOUTS:
        raise ValueError(f"layout must be one of {NIGHT_LAYOUTS}, got {layout!r}")
    focal = width * rng.uniform(0.7, 1.1)
    scene = NightStereoScene([], height=height, width=width, focal=focal, baseline=1.0,
                             cx=(width - 1) / 2 + rng.uniform(-0.03, 0.03) * width,
                             cy=(height - 1) / 2 + rng.uniform(-0.03, 0.03) * height)
    scene.layout, scene.background = layout, (0.0, 0.0, 0.0)
    d_near = float(min(160.0, 0.3 * width) * rng.uniform(0.6, 1.0))
    scene.power = float(rng.uniform(0.6, 1.6)) * (scene.focal * scene.baseline / 40.0) ** 2  # ~full scale at 40 px
    (_tunnel if layout == "tunnel" else _yard)(scene, rng, d_near)
    return scene


def _sensor(img: np.ndarray, rng: np.random.Generator, columns: np.ndarray) -> np.ndarray:
    """One monochrome night camera: vignetting and bloom on linear light, shot and read noise, a fixed column
    pattern, a strong tone curve, 8 bits (module docstring)."""
    import cv2

    h, w = img.shape[:2]
    x = img[..., 0].astype(np.float32) / 255.0
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    r2 = ((xx - (w - 1) / 2) / (w / 2)) ** 2 + ((yy - (h - 1) / 2) / (h / 2)) ** 2
    x = x * (1.0 - 0.35 * r2)
    bright = np.clip(x - 0.6, 0, None)
    x = x + 0.5 * cv2.GaussianBlur(bright, (0, 0), sigmaX=6.0)
    x = x * 0.35  # under-exposed
    x = x + rng.standard_normal(x.shape).astype(np.float32) * (np.sqrt(np.clip(x, 0, None)) * 0.05 + 0.012)
    x = x + columns[None, :]
    x = np.clip(x, 0.0, 1.0) ** np.float32(0.45)
    out = np.clip(np.rint(x * 255.0), 0, 255).astype(np.uint8)
    return np.repeat(out[..., None], 3, axis=2)


def _render(scene: NightStereoScene, rng: np.random.Generator, columns: Sequence[np.ndarray]) -> Dict[str, Any]:
    out: Dict[str, Any] = scene.render_pair()
    for view, pattern in zip(("left", "right"), columns):
        out[view] = _sensor(out.pop(f"{view}_f"), rng, pattern)
    out.update(focal=scene.focal, baseline=scene.baseline, layout=scene.layout)
    return out


def _patterns(rng: np.random.Generator, width: int) -> Tuple[np.ndarray, np.ndarray]:
    """Each camera's own fixed column pattern."""
    return tuple(rng.normal(0.0, 0.006, width).astype(np.float32) for _ in range(2))  # type: ignore[return-value]


def render_night_pair(height: int, width: int, *, seed: int, layout: Optional[str] = None) -> Dict[str, Any]:
    """A pair of the family with exact ground truth: ``left, right`` uint8 (H, W, 3) (grey in three channels),
    ``disp`` float32, ``valid``, ``occ``, ``nocc``, ``depth``, ``focal``, ``baseline``, ``layout``."""
    scene = make_night_scene(height, width, seed=seed, layout=layout)
    rng = np.random.default_rng([seed, 77])
    return _render(scene, rng, _patterns(rng, width))


def render_night_sequence(height: int, width: int, *, seed: int, frames: int, step: float = 0.015,
                          layout: Optional[str] = "tunnel") -> Iterator[Dict[str, Any]]:
    """A recording of the family: the rig moving forward ``step`` baselines per frame through one scene, the
    same two sensors (column patterns) throughout, fresh noise per frame; each item as
    :func:`render_night_pair`'s."""
    scene = make_night_scene(height, width, seed=seed, layout=layout)
    rng = np.random.default_rng([seed, 78])
    columns = _patterns(rng, width)
    for i in range(int(frames)):
        z = i * step * scene.baseline  # world-to-camera translation of a camera at (x, 0, z): (-x, 0, -z)
        scene.left_camera = Camera(scene.K, np.eye(3), np.array([0.0, 0.0, -z]))
        scene.right_camera = Camera(scene.K, np.eye(3), np.array([-scene.baseline, 0.0, -z]))
        yield _render(scene, rng, columns)
