"""Procedural stereo and multi-view scenes with exact ground truth (no downloads needed).

A scene is a set of textured surfaces (bounded or unbounded planes, vertical cylinders) in
3-D. Each view is rendered by casting one ray per pixel and keeping the nearest hit (a
z-buffer over analytic ray/surface intersections), so occlusions are real and depth is exact
to float64 precision. A surface's colour is a function of its own surface coordinates
``(u, v)`` only, so a 3-D point has the same colour in every view: for a left pixel that the
right camera also sees, the right view evaluated at ``x - disp`` is the left colour up to
float rounding (``StereoScene.shade_at`` evaluates a view at continuous pixel positions).
No lighting, no anti-aliasing (point sampling; textures are band-limited to >= ~4 px).

Conventions: pixel centres at integer coordinates (column ``x``, row ``y``); camera axes x
right, y down, z forward; ``K = [[f, 0, cx], [0, f, cy], [0, 0, 1]]``; poses are world-to-camera
``[R | t]``. The stereo rig is rectified: the left camera is the world frame, the right camera
sits at ``(B, 0, 0)``; a left pixel at depth ``Z`` has disparity ``d = f B / Z`` and appears in
the right view at ``x - d`` on the same row.

* :func:`render_stereo_pair` -> ``left, right`` uint8, ``disp`` float32 (left view, exact),
  ``valid``, ``occ`` (left pixels that the right camera does not see: hidden behind a nearer
  surface or outside the right image), ``nocc = valid & ~occ``.
* :class:`SyntheticStereo` -> a dataset of such pairs with the sample-dict interface of
  :mod:`monsterpp.data.datasets` (registered there as ``"synthetic"``).
* :func:`render_multiview_scene` -> posed views of a 3-D scene (ground, walls, boxes, pillars)
  for multi-view stereo: images, exact per-view depth, ``K``, world-to-camera poses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np

__all__ = [
    "Texture", "Shape", "Plane", "Cylinder", "Camera", "Scene", "StereoScene", "random_texture",
    "make_stereo_scene", "render_stereo_pair", "SyntheticStereo", "SyntheticStereoDataset",
    "make_multiview_scene", "render_multiview_scene", "look_at",
]

_EPS_T = 1e-9


# ------------------------------------------------------------------------------------------------
# textures
# ------------------------------------------------------------------------------------------------

@dataclass
class Texture:
    """Colour as a function of surface coordinates ``(u, v)`` (texture units; ~1 px at the
    surface's reference depth for the stereo generator).

    ``base + sum_k amps[k] * valuenoise_k(u / wavelengths[k])`` (value noise on a periodic random
    lattice per octave, smoothstep-interpolated, RGB) plus optional smoothed stripes and checker.
    """

    base: np.ndarray                      # (3,) mean colour, 0..255
    lattices: List[np.ndarray]            # per octave (S, S, 3) in [-1, 1]
    wavelengths: List[float]              # texture units per lattice cell
    amps: List[float]                     # per octave amplitude (grey levels)
    offset: Tuple[float, float] = (0.0, 0.0)
    stripes: Optional[Tuple[float, float, float, np.ndarray]] = None   # (period, angle, sharpness, rgb amp)
    checker: Optional[Tuple[float, np.ndarray]] = None                  # (period, rgb amp)

    def __call__(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        u = np.asarray(u, np.float64) + self.offset[0]
        v = np.asarray(v, np.float64) + self.offset[1]
        out = np.broadcast_to(self.base.astype(np.float32), u.shape + (3,)).copy()
        for lat, wl, amp in zip(self.lattices, self.wavelengths, self.amps):
            if amp != 0:
                out += np.float32(amp) * _value_noise(lat, u / wl, v / wl)
        if self.stripes is not None:
            period, ang, sharp, rgb = self.stripes
            ph = 2 * np.pi * (u * math.cos(ang) + v * math.sin(ang)) / period
            out += np.tanh(sharp * np.sin(ph)).astype(np.float32)[..., None] * rgb.astype(np.float32)
        if self.checker is not None:
            period, rgb = self.checker
            s = np.sin(np.pi * u / period) * np.sin(np.pi * v / period)
            out += np.tanh(3.0 * s).astype(np.float32)[..., None] * rgb.astype(np.float32)
        return np.clip(out, 0.0, 255.0)


def _value_noise(lat: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Smoothstep-interpolated lattice noise at continuous lattice coordinates; (..., 3) float32.

    Cell indices and fractions are computed in float64; only the blend runs in float32."""
    s = lat.shape[0]
    x0, y0 = np.floor(x), np.floor(y)
    fx, fy = (x - x0).astype(np.float32), (y - y0).astype(np.float32)
    fx, fy = fx * fx * (3 - 2 * fx), fy * fy * (3 - 2 * fy)
    i0, j0 = x0.astype(np.int64) % s, y0.astype(np.int64) % s
    i1, j1 = (i0 + 1) % s, (j0 + 1) % s
    flat = lat.reshape(s * s, 3)
    r0, r1 = j0 * s, j1 * s
    fx, fy = fx[..., None], fy[..., None]
    a, b = flat[r0 + i0], flat[r0 + i1]
    top = a + (b - a) * fx
    a, b = flat[r1 + i0], flat[r1 + i1]
    bot = a + (b - a) * fx
    return top + (bot - top) * fy


def random_texture(rng: np.random.Generator, low_texture: bool = False, finest: float = 4.0,
                   coarsest: float = 160.0, lattice: int = 48) -> Texture:
    """A random multi-scale texture: 5-6 noise octaves from ``finest`` to ``coarsest`` texture
    units, a random base colour, and (often) stripes or a checker. ``low_texture`` keeps only
    faint coarse variation (hard, nearly uniform regions)."""
    n_oct = 6
    wls = list(np.geomspace(finest, coarsest, n_oct) * rng.uniform(0.9, 1.2))
    base = rng.uniform(50, 205, 3)
    if low_texture:
        amps = [0.0] * (n_oct - 2) + list(rng.uniform(1.0, 4.0, 2))
        lats = [rng.uniform(-1, 1, (lattice, lattice, 3)).astype(np.float32) for _ in range(n_oct)]
        return Texture(base, lats, wls, amps, tuple(rng.uniform(0, 1e3, 2)))
    # pink-ish spectrum with random emphasis; grey-correlated noise plus colour noise
    amps = list(rng.uniform(15, 35) * (np.asarray(wls) / wls[-1]) ** rng.uniform(0.0, 0.3)
                * rng.uniform(0.5, 1.5, n_oct))
    lats = []
    for _ in range(n_oct):
        grey = rng.uniform(-1, 1, (lattice, lattice, 1))
        col = rng.uniform(-1, 1, (lattice, lattice, 3))
        w = rng.uniform(0.3, 0.8)
        lats.append((w * grey + (1 - w) * col).astype(np.float32))
    stripes = checker = None
    r = rng.random()
    if r < 0.35:
        stripes = (float(rng.uniform(8, 48)), float(rng.uniform(0, np.pi)), float(rng.uniform(1, 4)),
                   rng.uniform(-40, 40, 3))
    elif r < 0.55:
        checker = (float(rng.uniform(8, 40)), rng.uniform(-40, 40, 3))
    return Texture(base, lats, wls, amps, tuple(rng.uniform(0, 1e3, 2)), stripes, checker)


# ------------------------------------------------------------------------------------------------
# surfaces
# ------------------------------------------------------------------------------------------------

@dataclass
class Shape:
    """Outline in a plane's ``(u, v)`` world coordinates, centred on its origin.

    ``kind``: ``"rect"`` (half-sizes ``a, b``), ``"ellipse"`` (semi-axes ``a, b``) or ``"blob"``
    (radius ``a * (1 + sum_i amp_i sin(k_i theta + phase_i))``; ``lobes`` holds (k, amp, phase)).
    """

    kind: str
    a: float
    b: float = 0.0
    lobes: Tuple[Tuple[int, float, float], ...] = ()

    def inside(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        if self.kind == "rect":
            return (np.abs(u) <= self.a) & (np.abs(v) <= self.b)
        if self.kind == "ellipse":
            return (u / self.a) ** 2 + (v / self.b) ** 2 <= 1.0
        if self.kind == "blob":
            th = np.arctan2(v, u)
            r = np.full_like(th, 1.0)
            for k, amp, ph in self.lobes:
                r += amp * np.sin(k * th + ph)
            return u * u + v * v <= (self.a * r) ** 2
        raise ValueError(f"unknown shape kind {self.kind!r}")


@dataclass
class Plane:
    """Plane through ``origin`` spanned by orthonormal ``e1, e2``; bounded by ``shape`` if given.

    Texture coordinates are ``(u, v) * tex_scale`` with ``u = (P - origin) . e1``, ``v = (P - origin) . e2``.
    """

    origin: np.ndarray
    e1: np.ndarray
    e2: np.ndarray
    texture: Texture
    shape: Optional[Shape] = None
    tex_scale: float = 1.0

    def __post_init__(self) -> None:
        self.origin = np.asarray(self.origin, np.float64)
        self.e1 = _unit(np.asarray(self.e1, np.float64))
        e2 = np.asarray(self.e2, np.float64)
        self.e2 = _unit(e2 - (e2 @ self.e1) * self.e1)
        self.normal = np.cross(self.e1, self.e2)

    @classmethod
    def fronto_parallel(cls, depth: float, texture: Texture, center: Sequence[float] = (0.0, 0.0),
                        shape: Optional[Shape] = None, tex_scale: float = 1.0) -> "Plane":
        """Plane ``Z = depth`` (in the frame of the rays), origin at ``(center[0], center[1], depth)``."""
        return cls(np.array([center[0], center[1], depth], np.float64), np.array([1.0, 0, 0]),
                   np.array([0, 1.0, 0]), texture, shape, tex_scale)

    def intersect(self, c: np.ndarray, d: np.ndarray) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Ray parameters ``t`` (inf where missed), and texture coordinates, for rays ``c + t d``
        (``c`` (3,), ``d`` (3, N))."""
        den = _dot(d, self.normal)
        num = float((self.origin - c) @ self.normal)
        with np.errstate(divide="ignore", invalid="ignore"):
            t = num / den
        ok = np.isfinite(t) & (t > _EPS_T)
        tt = np.where(ok, t, 0.0)
        o = c - self.origin
        # (c + t d - origin) . e  =  (c - origin) . e + t (d . e)
        u = float(o @ self.e1) + tt * _dot(d, self.e1)
        v = float(o @ self.e2) + tt * _dot(d, self.e2)
        if self.shape is not None:
            ok &= self.shape.inside(u, v)
        return np.where(ok, t, np.inf), u * self.tex_scale, v * self.tex_scale


@dataclass
class Cylinder:
    """Cylinder with a vertical axis (world y) through ``(x0, z0)``, radius ``radius``, limited to
    ``y_range``; the nearest hit in front of the ray wins (so the camera may be inside it: a curved
    wall). Texture coordinates: ``u = radius * angle``, ``v = y`` (times ``tex_scale``)."""

    x0: float
    z0: float
    radius: float
    texture: Texture
    y_range: Tuple[float, float] = (-np.inf, np.inf)
    tex_scale: float = 1.0

    def intersect(self, c: np.ndarray, d: np.ndarray) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        ox, oz = c[0] - self.x0, c[2] - self.z0
        a = d[0] ** 2 + d[2] ** 2
        b = 2 * (ox * d[0] + oz * d[2])
        cc = ox * ox + oz * oz - self.radius ** 2
        disc = b * b - 4 * a * cc
        sq = np.sqrt(np.maximum(disc, 0.0))
        best = np.full(d.shape[1], np.inf)
        for sign in (-1.0, 1.0):  # near root first; the far one only where the near one fails
            with np.errstate(divide="ignore", invalid="ignore"):
                t = (-b + sign * sq) / (2 * a)
            y = c[1] + t * d[1]
            ok = (disc >= 0) & (t > _EPS_T) & (y >= self.y_range[0]) & (y <= self.y_range[1]) & np.isinf(best)
            best = np.where(ok, t, best)
        tt = np.where(np.isfinite(best), best, 0.0)
        px, py, pz = c[0] + tt * d[0], c[1] + tt * d[1], c[2] + tt * d[2]
        ang = np.arctan2(px - self.x0, pz - self.z0)
        return best, self.radius * ang * self.tex_scale, py * self.tex_scale


Surface = Union[Plane, Cylinder]


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _dot(d: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Row-wise dot of directions ``d`` (3, N) with a vector (elementwise: no BLAS threads)."""
    return d[0] * n[0] + d[1] * n[1] + d[2] * n[2]


# ------------------------------------------------------------------------------------------------
# cameras and generic rendering
# ------------------------------------------------------------------------------------------------

@dataclass
class Camera:
    """Pinhole camera: intrinsics ``K`` (3, 3), world-to-camera rotation ``R`` and translation ``t``."""

    K: np.ndarray
    R: np.ndarray = field(default_factory=lambda: np.eye(3))
    t: np.ndarray = field(default_factory=lambda: np.zeros(3))

    @property
    def center(self) -> np.ndarray:
        return -self.R.T @ self.t

    @property
    def pose(self) -> np.ndarray:
        """World-to-camera 4x4 matrix."""
        m = np.eye(4)
        m[:3, :3], m[:3, 3] = self.R, self.t
        return m

    def rays(self, xs: np.ndarray, ys: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """Centre (3,) and world directions (3, N) through pixels; directions have camera-z = 1,
        so the ray parameter of a hit is its depth in this camera."""
        xs, ys = np.asarray(xs, np.float64).ravel(), np.asarray(ys, np.float64).ravel()
        ki = np.linalg.inv(self.K)
        cam = [ki[i, 0] * xs + ki[i, 1] * ys + ki[i, 2] for i in range(3)]   # camera-frame direction
        rt = self.R.T
        return self.center, np.stack([rt[j, 0] * cam[0] + rt[j, 1] * cam[1] + rt[j, 2] * cam[2] for j in range(3)])

    def project(self, pts: np.ndarray) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """World points (N, 3) -> pixel x, y and depth."""
        pc = pts @ self.R.T + self.t
        pix = pc @ self.K.T
        return pix[:, 0] / pix[:, 2], pix[:, 1] / pix[:, 2], pc[:, 2]


@dataclass
class Scene:
    """Surfaces plus a background colour for rays that hit nothing."""

    surfaces: List[Surface]
    background: Tuple[float, float, float] = (0.0, 0.0, 0.0)

    def cast(self, cam: Camera, xs: np.ndarray, ys: np.ndarray
             ) -> Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Nearest hit per pixel: depth (inf = miss), surface id (-1 = miss), texture u, v."""
        c, d = cam.rays(xs, ys)
        n = d.shape[1]
        depth = np.full(n, np.inf)
        sid = np.full(n, -1, np.int64)
        uu, vv = np.zeros(n), np.zeros(n)
        for i, s in enumerate(self.surfaces):
            t, u, v = s.intersect(c, d)
            closer = t < depth
            depth = np.where(closer, t, depth)
            sid = np.where(closer, i, sid)
            uu, vv = np.where(closer, u, uu), np.where(closer, v, vv)
        return depth, sid, uu, vv

    def shade(self, sid: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Float RGB (N, 3) in [0, 255] from surface ids and texture coordinates."""
        out = np.empty(sid.shape + (3,), np.float32)
        out[:] = self.background
        for i in np.unique(sid[sid >= 0]):
            m = sid == i
            out[m] = self.surfaces[int(i)].texture(u[m], v[m])
        return out

    def shade_at(self, cam: Camera, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        """Float colours (N, 3) seen by ``cam`` at continuous pixel positions."""
        _, sid, u, v = self.cast(cam, xs, ys)
        return self.shade(sid, u, v)

    def render(self, cam: Camera, height: int, width: int) -> Dict[str, np.ndarray]:
        """Whole image: ``image`` float (H, W, 3), ``depth`` (H, W) float64 (inf = miss), ``sid``."""
        ys, xs = np.mgrid[0:height, 0:width]
        depth, sid, u, v = self.cast(cam, xs, ys)
        img = self.shade(sid, u, v)
        return {"image": img.reshape(height, width, 3), "depth": depth.reshape(height, width),
                "sid": sid.reshape(height, width)}


def _to_uint8(img: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


# ------------------------------------------------------------------------------------------------
# stereo
# ------------------------------------------------------------------------------------------------

@dataclass
class StereoScene(Scene):
    """A :class:`Scene` seen by a rectified pair (focal ``focal`` px, baseline ``baseline``)."""

    height: int = 256
    width: int = 512
    focal: float = 400.0
    baseline: float = 1.0
    cx: Optional[float] = None
    cy: Optional[float] = None

    def __post_init__(self) -> None:
        self.cx = (self.width - 1) / 2.0 if self.cx is None else float(self.cx)
        self.cy = (self.height - 1) / 2.0 if self.cy is None else float(self.cy)
        self.K = np.array([[self.focal, 0, self.cx], [0, self.focal, self.cy], [0, 0, 1.0]])
        self.left_camera = Camera(self.K)
        self.right_camera = Camera(self.K, np.eye(3), np.array([-self.baseline, 0.0, 0.0]))

    def camera(self, view: str) -> Camera:
        if view not in ("left", "right"):
            raise ValueError(f"view must be 'left' or 'right', got {view!r}")
        return self.left_camera if view == "left" else self.right_camera

    def shade_view(self, view: str, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        """Float colours of ``view`` at continuous pixel positions."""
        return self.shade_at(self.camera(view), xs, ys)

    def render_pair(self) -> Dict[str, np.ndarray]:
        """``left, right`` uint8, ``disp`` float32, ``valid``, ``occ``, ``nocc`` bool, ``depth`` float32,
        and float renders ``left_f``/``right_f`` (before quantisation)."""
        h, w = self.height, self.width
        lft = self.render(self.left_camera, h, w)
        rgt = self.render(self.right_camera, h, w)
        z = lft["depth"]
        valid = np.isfinite(z)
        fb = self.focal * self.baseline
        disp = np.where(valid, fb / np.where(valid, z, 1.0), 0.0)
        # visibility in the right view: cast the right ray through the left point's projection
        ys, xs = np.mgrid[0:h, 0:w]
        xr = xs - disp
        idx = valid.ravel()
        zr, _, _, _ = self.cast(self.right_camera, xr.ravel()[idx], ys.ravel()[idx])
        seen = np.zeros(h * w, bool)
        seen[idx] = np.abs(zr - z.ravel()[idx]) <= 1e-7 * z.ravel()[idx]
        seen = seen.reshape(h, w) & (xr >= -0.5) & (xr <= w - 0.5)
        occ = valid & ~seen
        return {"left": _to_uint8(lft["image"]), "right": _to_uint8(rgt["image"]),
                "disp": disp.astype(np.float32), "valid": valid, "occ": occ, "nocc": valid & ~occ,
                "depth": np.where(valid, z, 0).astype(np.float32),
                "left_f": lft["image"].astype(np.float32), "right_f": rgt["image"].astype(np.float32)}

    def plane_from_disparity(self, d0: float, px: float, py: float, gx: float = 0.0, gy: float = 0.0,
                             texture: Optional[Texture] = None, shape_px: Optional[Shape] = None,
                             in_plane_angle: float = 0.0) -> Plane:
        """The plane whose left-view disparity is ``d0 + gx (x - px) + gy (y - py)`` (a 3-D plane has
        linear disparity), with origin on the ray through ``(px, py)`` and texture units of one
        pixel at that depth. ``shape_px`` is given in pixels there (converted to world units)."""
        f, b = self.focal, self.baseline
        gamma = d0 - gx * (px - self.cx) - gy * (py - self.cy)      # disparity at the principal point
        n = np.array([gx, gy, gamma / f])                          # plane n . X = B
        z0 = f * b / d0
        origin = z0 * np.array([(px - self.cx) / f, (py - self.cy) / f, 1.0])
        nu = _unit(n)
        e1 = _unit(np.array([1.0, 0, 0]) - nu[0] * nu)
        e2 = np.cross(nu, e1)
        ca, sa = math.cos(in_plane_angle), math.sin(in_plane_angle)
        e1, e2 = ca * e1 + sa * e2, -sa * e1 + ca * e2
        shape = None
        if shape_px is not None:
            k = z0 / f
            shape = Shape(shape_px.kind, shape_px.a * k, shape_px.b * k, shape_px.lobes)
        tex = texture if texture is not None else random_texture(np.random.default_rng(0))
        return Plane(origin, e1, e2, tex, shape, tex_scale=f / z0)


def _random_background(scene: StereoScene, rng: np.random.Generator, lo: float, hi: float,
                       low_texture: bool, curved_prob: float) -> Surface:
    h, w = scene.height, scene.width
    tex = random_texture(rng, low_texture=low_texture)
    if rng.random() < curved_prob:
        # concave vertical cylinder around the camera: a curved wall, nearer at the sides
        for _ in range(50):
            dc = rng.uniform(lo, 0.6 * hi)
            zc = scene.focal * scene.baseline / dc
            radius = zc * rng.uniform(0.9, 3.0)
            x0 = rng.uniform(-0.3, 0.3) * zc
            z0 = zc - math.sqrt(max(radius ** 2 - x0 ** 2, 0.0))
            if x0 ** 2 + z0 ** 2 >= radius ** 2 * 0.95:
                continue
            cyl = Cylinder(x0, z0, radius, tex, tex_scale=scene.focal / zc)
            ys, xs = np.mgrid[0:h:8, 0:w:8]
            t, _, _ = cyl.intersect(*scene.left_camera.rays(np.r_[xs.ravel(), w - 1], np.r_[ys.ravel(), h - 1]))
            if np.all(np.isfinite(t)):
                d = scene.focal * scene.baseline / t
                if d.max() <= hi and d.min() >= 0.5 * lo:
                    return cyl
    # slanted plane: disparities at three corners, the fourth follows (disparity is linear)
    for _ in range(100):
        d_tl, d_tr, d_bl = rng.uniform(lo, hi, 3)
        gx, gy = (d_tr - d_tl) / (w - 1), (d_bl - d_tl) / (h - 1)
        if lo * 0.5 <= d_tr + d_bl - d_tl <= hi:
            break
    else:
        d_tl = d_tr = d_bl = (lo + hi) / 2
        gx = gy = 0.0
    return scene.plane_from_disparity(d_tl, 0.0, 0.0, gx, gy, tex)


def _random_shape(rng: np.random.Generator, radius: float) -> Shape:
    kind = rng.choice(["rect", "ellipse", "blob"])
    a = radius * rng.uniform(0.6, 1.0)
    b = radius * rng.uniform(0.4, 1.0)
    if kind == "blob":
        lobes = tuple((int(rng.integers(2, 7)), float(rng.uniform(0.05, 0.3)), float(rng.uniform(0, 6.3)))
                      for _ in range(int(rng.integers(1, 4))))
        return Shape("blob", a, 0.0, lobes)
    return Shape(str(kind), a, b)


def make_stereo_scene(height: int, width: int, *, seed: int, max_disp: float = 64.0, min_disp: float = 1.0,
                      n_objects: int = 6, focal: Optional[float] = None, baseline: float = 1.0,
                      low_texture_prob: float = 0.15, curved_prob: float = 0.3, slant_prob: float = 0.6,
                      max_slant: float = 0.25) -> StereoScene:
    """A random scene: a slanted plane or curved wall as background (disparity in
    ``[min_disp, 0.35 max_disp]``) and ``n_objects`` planar shapes (rectangles, ellipses, blobs;
    fronto-parallel or, with ``slant_prob``, slanted with relative disparity gradient up to
    ``max_slant`` across their radius) in front, up to ``max_disp``. Deterministic in ``seed``."""
    rng = np.random.default_rng(seed)
    f = float(focal) if focal is not None else 0.8 * width
    scene = StereoScene([], height=height, width=width, focal=f, baseline=baseline)
    bg_hi = max(min_disp * 1.5, 0.35 * max_disp)
    scene.surfaces.append(_random_background(scene, rng, min_disp, bg_hi, rng.random() < low_texture_prob,
                                             curved_prob))
    for _ in range(n_objects):
        r_px = rng.uniform(0.06, 0.3) * min(height, width)
        px, py = rng.uniform(-0.1, 1.1) * (width - 1), rng.uniform(-0.1, 1.1) * (height - 1)
        d0 = rng.uniform(bg_hi, max_disp / (1 + max_slant * 2.0))
        gx = gy = 0.0
        if rng.random() < slant_prob:
            g = rng.uniform(0, max_slant) * d0 / r_px
            ang = rng.uniform(0, 2 * np.pi)
            gx, gy = g * math.cos(ang), g * math.sin(ang)
        tex = random_texture(rng, low_texture=rng.random() < low_texture_prob)
        scene.surfaces.append(scene.plane_from_disparity(d0, px, py, gx, gy, tex, _random_shape(rng, r_px),
                                                         in_plane_angle=rng.uniform(0, np.pi)))
    return scene


def render_stereo_pair(height: int, width: int, *, seed: int, max_disp: float = 64.0, min_disp: float = 1.0,
                       n_objects: int = 6, focal: Optional[float] = None, baseline: float = 1.0,
                       low_texture_prob: float = 0.15, curved_prob: float = 0.3, slant_prob: float = 0.6,
                       return_scene: bool = False) -> Dict[str, Any]:
    """Render a random rectified pair (see :func:`make_stereo_scene` and
    :meth:`StereoScene.render_pair`): ``left, right`` uint8 (H, W, 3), ``disp`` float32 (left view,
    ``f B / Z``), ``valid``, ``occ``, ``nocc`` bool, ``depth`` float32, ``focal``, ``baseline``
    (and ``scene`` with ``return_scene``). Disparities lie in about ``[min_disp / 2, max_disp]``."""
    scene = make_stereo_scene(height, width, seed=seed, max_disp=max_disp, min_disp=min_disp,
                              n_objects=n_objects, focal=focal, baseline=baseline,
                              low_texture_prob=low_texture_prob, curved_prob=curved_prob, slant_prob=slant_prob)
    out: Dict[str, Any] = scene.render_pair()
    del out["left_f"], out["right_f"]
    out["focal"], out["baseline"] = scene.focal, scene.baseline
    if return_scene:
        out["scene"] = scene
    return out


class SyntheticStereo:
    """Dataset of procedural pairs: sample ``i`` is ``render_stereo_pair(..., seed=seed * 1_000_003 + i)``.

    Samples follow :mod:`monsterpp.data.datasets` (``left``, ``right``, ``disp``, ``valid``,
    ``nocc``, ``occ``, ``meta``). ``sparse_fraction`` (0 < p < 1) keeps a random fraction of the
    valid GT (a KITTI-like sparse target; the dataset then reports ``sparse = True``).
    ``render_kw`` go to :func:`render_stereo_pair`. Composes with ``+`` / ``*`` like the others.
    """

    name = "synthetic"
    layout = "(procedural: no files)"
    sparse = False  # per instance: True with 0 < sparse_fraction < 1
    gt_same_size = True

    def __init__(self, length: int = 1000, height: int = 256, width: int = 512, seed: int = 0, *,
                 max_disp: float = 64.0, sparse_fraction: Optional[float] = None, **render_kw: Any) -> None:
        if length < 1:
            raise ValueError(f"length must be >= 1, got {length}")
        self.length, self.height, self.width, self.seed = int(length), int(height), int(width), int(seed)
        self.max_disp, self.sparse_fraction, self.render_kw = float(max_disp), sparse_fraction, render_kw
        self.sparse = sparse_fraction is not None and sparse_fraction < 1.0
        self.root = None

    def __len__(self) -> int:
        return self.length

    def __getitem__(self, index: int) -> Dict[str, Any]:
        if not -self.length <= index < self.length:
            raise IndexError(f"{self.name}: index {index} out of range for {self.length} samples")
        index %= self.length
        seed = self.seed * 1_000_003 + index
        r = render_stereo_pair(self.height, self.width, seed=seed, max_disp=self.max_disp, **self.render_kw)
        valid = r["valid"]
        if self.sparse:
            keep = np.random.default_rng([seed, 7]).random(valid.shape) < float(self.sparse_fraction)
            valid = valid & keep
        sample = {"left": r["left"], "right": r["right"], "disp": np.where(valid, r["disp"], 0).astype(np.float32),
                  "valid": valid, "nocc": r["nocc"] & valid, "occ": r["occ"] & valid,
                  "meta": {"dataset": self.name, "name": f"synthetic_{self.seed}_{index:06d}", "index": index,
                           "seed": seed, "focal": r["focal"], "baseline": r["baseline"], "files": {}}}
        return sample

    def __repr__(self) -> str:
        return f"SyntheticStereo(n={self.length}, {self.height}x{self.width}, seed={self.seed})"

    # composition like StereoDataset (imported lazily: monsterpp.data.datasets imports this module)
    def __mul__(self, times: int) -> Any:
        from monsterpp.data.datasets.base import MixtureDataset
        return MixtureDataset([(self, times)])

    __rmul__ = __mul__

    def __add__(self, other: Any) -> Any:
        from monsterpp.data.datasets.base import MixtureDataset
        return MixtureDataset([(self, 1)]) + other


class SyntheticStereoDataset(SyntheticStereo):
    """Registry entry (``build_dataset("synthetic", root, **kw)``): ``root`` is ignored."""

    def __init__(self, root: Any = None, **kwargs: Any) -> None:
        super().__init__(**kwargs)


# ------------------------------------------------------------------------------------------------
# multi-view
# ------------------------------------------------------------------------------------------------

def look_at(center: np.ndarray, target: np.ndarray, roll: float = 0.0) -> Tuple[np.ndarray, np.ndarray]:
    """World-to-camera ``R, t`` of a camera at ``center`` looking at ``target`` (world y is down)."""
    z = _unit(np.asarray(target, np.float64) - center)
    x = _unit(np.cross(np.array([0.0, 1.0, 0.0]), z))
    y = np.cross(z, x)
    cr, sr = math.cos(roll), math.sin(roll)
    x, y = cr * x + sr * y, -sr * x + cr * y
    r = np.stack([x, y, z])
    return r, -r @ np.asarray(center, np.float64)


def make_multiview_scene(n_views: int, height: int, width: int, *, seed: int, n_boxes: int = 4,
                         n_pillars: int = 1) -> Tuple[Scene, List[Camera]]:
    """A room corner (ground plane ``y = 1``, back wall at z ~ 3, side wall at |x| ~ 5), ``n_boxes``
    rotated textured boxes on the ground and ``n_pillars`` cylinders (all within ~1.5 of the origin),
    seen by ``n_views`` cameras on an arc of radius 4-5 in front of the scene, each looking at a
    jittered target with a random roll (general, unrectified poses)."""
    rng = np.random.default_rng(seed)
    px_per_unit = 0.9 * width / 8.0   # texture units ~ pixels at a distance of ~8 (the far walls)
    surfaces: List[Surface] = []

    def tex() -> Texture:
        return random_texture(rng, low_texture=rng.random() < 0.1)

    surfaces.append(Plane(np.array([0, 1.0, 0]), np.array([1.0, 0, 0]), np.array([0, 0, 1.0]), tex(),
                          tex_scale=px_per_unit))                                       # ground
    ang = rng.uniform(-0.3, 0.3)
    surfaces.append(Plane(np.array([0, 0, rng.uniform(2.5, 4.0)]), np.array([math.cos(ang), 0, math.sin(ang)]),
                          np.array([0, 1.0, 0]), tex(), tex_scale=px_per_unit))         # back wall
    surfaces.append(Plane(np.array([rng.choice([-1, 1]) * rng.uniform(4.5, 6.0), 0, 0]), np.array([0, 0, 1.0]),
                          np.array([0, 1.0, 0]), tex(), tex_scale=px_per_unit))         # side wall
    for _ in range(n_boxes):
        cx, cz = rng.uniform(-1.5, 1.5, 2)
        sx, sy, sz = rng.uniform(0.2, 0.6, 3)
        yaw = rng.uniform(0, np.pi)
        ax = np.array([math.cos(yaw), 0, math.sin(yaw)])
        az = np.array([-math.sin(yaw), 0, math.cos(yaw)])
        ay = np.array([0, 1.0, 0])
        ctr = np.array([cx, 1.0 - sy, cz])
        t = tex()
        for axis, o1, o2, half, h1, h2 in ((ax, az, ay, sx, sz, sy), (az, ax, ay, sz, sx, sy), (ay, ax, az, sy, sx, sz)):
            for sgn in (-1.0, 1.0):
                surfaces.append(Plane(ctr + sgn * half * axis, o1, o2, t, Shape("rect", h1, h2), px_per_unit))
    for _ in range(n_pillars):
        surfaces.append(Cylinder(rng.uniform(-1.5, 1.5), rng.uniform(-1.0, 1.5), rng.uniform(0.15, 0.35), tex(),
                                 y_range=(rng.uniform(-1.0, 0.2), 1.0), tex_scale=px_per_unit))
    scene = Scene(surfaces, background=(128.0, 160.0, 200.0))
    f = 0.9 * width
    k = np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1.0]])
    cams = []
    phis = np.linspace(-0.6, 0.6, n_views) + rng.uniform(-0.1, 0.1, n_views) if n_views > 1 else rng.uniform(-0.3, 0.3, 1)
    for phi in phis:
        rho = rng.uniform(4.0, 5.0)
        center = np.array([rho * math.sin(phi), -rng.uniform(0.3, 1.2), -rho * math.cos(phi) + 0.5])
        target = np.array([0.0, 0.3, 0.5]) + rng.uniform(-0.3, 0.3, 3)
        r, t = look_at(center, target, roll=rng.uniform(-0.1, 0.1))
        cams.append(Camera(k.copy(), r, t))
    return scene, cams


def render_multiview_scene(n_views: int, height: int, width: int, *, seed: int, n_boxes: int = 4,
                           n_pillars: int = 1, return_scene: bool = False) -> Dict[str, Any]:
    """Render :func:`make_multiview_scene`: ``images`` (N, H, W, 3) uint8, ``depths`` (N, H, W)
    float32 (camera-z depth, 0 where invalid), ``K`` (N, 3, 3), ``poses`` (N, 4, 4) world-to-camera,
    ``valid`` (N, H, W) bool (pixels that hit a surface); plus ``scene``/``cameras`` with
    ``return_scene``."""
    scene, cams = make_multiview_scene(n_views, height, width, seed=seed, n_boxes=n_boxes, n_pillars=n_pillars)
    imgs, depths, valids = [], [], []
    for cam in cams:
        r = scene.render(cam, height, width)
        v = np.isfinite(r["depth"])
        imgs.append(_to_uint8(r["image"]))
        depths.append(np.where(v, r["depth"], 0).astype(np.float32))
        valids.append(v)
    out: Dict[str, Any] = {"images": np.stack(imgs), "depths": np.stack(depths),
                           "K": np.stack([c.K for c in cams]).astype(np.float32),
                           "poses": np.stack([c.pose for c in cams]).astype(np.float32), "valid": np.stack(valids)}
    if return_scene:
        out["scene"], out["cameras"] = scene, cams
    return out
