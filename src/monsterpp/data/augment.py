"""Training-time augmentation of stereo samples, following the MonSter++ / RT-MonSter++ recipes.

Both official code bases use the RAFT-Stereo style augmentors: a *dense* one for
datasets with dense GT and a *sparse* one for KITTI / ETH3D / Middlebury-style GT.
The facts we follow (parameters and order of operations; the implementation is ours):

==========================  ==============================  ==============================
step                        dense (:class:`StereoAugmentor`)   sparse (:class:`SparseStereoAugmentor`)
==========================  ==============================  ==============================
colour jitter               brightness 0.4, contrast 0.4,   brightness 0.3, contrast 0.3,
                            saturation ``saturation_range``, saturation ``saturation_range``,
                            hue 0.5/3.14, then gamma         hue 0.3/3.14, then gamma
asymmetric jitter           p = 0.2 (own draw per view),    never (one draw for both)
                            else one draw for both views
eraser (right view only)    p = 0.5: 1-2 rectangles, sides  same
                            in [50, 100) px, filled with
                            the right view's mean colour
pre-downscale               if max(H, W) > 2 max(crop): scale by 1.5 max(crop) / max(H, W)
scale                       s = 2**U(min_scale, max_scale), p = 1.0           p = 0.8
stretch                     p = 0.8: sx, sy *= 2**U(-0.2, 0.2)  none (sx = sy)
scale floor                 s >= (crop + 8) / size          s >= (crop + 1) / size
flips (``do_flip``)         'h': p = 0.5, 'v': p = 0.1      same
crop                        uniform; ``yjitter``: right     uniform with 20 px (y) / 50 px (x)
                            rows offset by U{-2..2}         overshoot, clipped (favours borders)
==========================  ==============================  ==============================

The order is colour -> eraser -> spatial (pre-downscale, scale, flip, crop), as in the
official code; every official config trains with ``do_flip: False`` and ``noyjitter: True``,
and without ``img_gamma`` (gamma = gain = 1).

Colour jitter re-implements torchvision's ``ColorJitter`` on uint8 numpy images (torchvision
is not a dependency): per call a random order of the four operations is drawn (like
``ColorJitter.get_params``), then the factors ``b ~ U[1-B, 1+B]``, ``c ~ U[1-C, 1+C]``,
``s ~ U[s_lo, s_hi]``, ``h ~ U[-H, H]``; after the four operations the gamma step draws
``gain ~ U[gain_lo, gain_hi]`` then ``gamma ~ U[gamma_lo, gamma_hi]``. The operations act like
PIL's: brightness blends with black, contrast with the (integer-rounded) mean of the
ITU-R 601 luma, saturation with the per-pixel luma, hue rotates the HSV hue by ``h`` turns,
gamma maps ``255 gain (x / 255)**gamma``; the image is re-quantised to uint8 after every
operation, like PIL's 8-bit pipeline. (PIL truncates where we round and rotates hue on an
8-bit HSV grid; results agree to within a few grey levels, not bit for bit.) A symmetric
jitter acts on the two views stacked vertically, so contrast uses the mean of both.

Every random draw comes from the ``rng`` argument (a ``numpy.random.Generator``), so a run is
exactly resumable and data-loader workers / DDP ranks can be seeded independently; ``rng=None``
uses the module-level :data:`DEFAULT_RNG`.

Differences from the official code, all deliberate:

* dense GT validity: the dataset's ``valid`` mask is carried through resizing (a resized pixel
  is valid only when all its bilinear contributors were valid; invalid disparities never leak
  into valid ones), then ``|d| < 512`` is applied like the official loader does after
  augmentation;
* sparse rescaling maps a point at pixel centre ``x`` to ``round((x + 0.5) s - 0.5)``, the
  same pixel-centre convention cv2 uses for the images (the official code uses
  ``round(x s)``, a shift of up to (s-1)/2 px, and drops row/column 0); where several points
  land on one pixel the last in raster order wins (as official);
* uniform crop offsets include the last position (official excludes it);
* a crop larger than the (possibly unscaled) image pads it at the bottom/right with zeros
  (images), 0 disparity and ``valid = False``: this only happens when no rescale was drawn and
  the image is within a few pixels of the crop (official would raise);
* horizontal flip ``'h'`` swaps and mirrors the views (left' = mirror(right), right' =
  mirror(left)). Its GT must then be the mirrored *right-view* disparity: with
  ``disp_right`` / ``valid_right`` in the sample they are used; otherwise ``hflip_gt="keep"``
  reproduces the official behaviour (left GT kept as is, which is not the GT of the new left
  view) and the default ``"require"`` raises. ``'v'`` mirrors rows of everything. The optical
  flow mode ``'hf'`` of the shared RAFT code is not supported (it makes disparities negative).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Dict, Mapping, Optional, Sequence, Tuple, Union

import cv2
import numpy as np

__all__ = [
    "DEFAULT_RNG", "ColorJitter", "StereoAugmentor", "SparseStereoAugmentor", "build_augmentor",
    "AUGMENT_PRESETS", "adjust_brightness", "adjust_contrast", "adjust_saturation", "adjust_hue",
    "adjust_gamma", "SeededAugment", "rgb_to_hsv", "hsv_to_rgb", "erase_right", "resize_dense", "resize_sparse",
    "pad_to",
]

#: generator used when a call gets ``rng=None``
DEFAULT_RNG: np.random.Generator = np.random.default_rng()

#: dense GT with |d| >= this is invalid after augmentation (official loader rule)
MAX_VALID_DISP = 512.0

Sample = Dict[str, Any]
RngLike = Optional[np.random.Generator]


def _rng(rng: RngLike) -> np.random.Generator:
    if rng is None:
        return DEFAULT_RNG
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator or None, got {type(rng).__name__}")
    return rng


# ------------------------------------------------------------------------------------------------
# photometric operations on uint8 RGB images
# ------------------------------------------------------------------------------------------------

def _q(x: np.ndarray) -> np.ndarray:
    """Round and clip to uint8."""
    return np.clip(np.rint(x), 0, 255).astype(np.uint8)


def _luma(img: np.ndarray) -> np.ndarray:
    """ITU-R 601-2 luma (PIL ``convert('L')``), rounded to integers, float32."""
    f = img.astype(np.float32)
    return np.rint(f[..., 0] * 0.299 + f[..., 1] * 0.587 + f[..., 2] * 0.114)


def adjust_brightness(img: np.ndarray, factor: float) -> np.ndarray:
    """Blend with black: ``img * factor``."""
    return _q(img.astype(np.float32) * factor)


def adjust_contrast(img: np.ndarray, factor: float) -> np.ndarray:
    """Blend with the image's mean luma (rounded to an integer, like PIL)."""
    mean = float(np.floor(_luma(img).mean() + 0.5))
    return _q(mean + factor * (img.astype(np.float32) - mean))


def adjust_saturation(img: np.ndarray, factor: float) -> np.ndarray:
    """Blend with the per-pixel luma (factor 0 gives grey)."""
    gray = _luma(img)[..., None]
    return _q(gray + factor * (img.astype(np.float32) - gray))


def rgb_to_hsv(rgb: np.ndarray) -> np.ndarray:
    """float RGB in [0, 1] -> HSV, all channels in [0, 1] (hue in turns)."""
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    mx = rgb.max(-1)
    mn = rgb.min(-1)
    delta = mx - mn
    safe = np.where(delta > 0, delta, 1.0)
    h = np.where(mx == r, ((g - b) / safe) % 6.0,
                 np.where(mx == g, (b - r) / safe + 2.0, (r - g) / safe + 4.0))
    h = np.where(delta > 0, h / 6.0, 0.0)
    s = np.where(mx > 0, delta / np.where(mx > 0, mx, 1.0), 0.0)
    return np.stack([h, s, mx], -1)


def hsv_to_rgb(hsv: np.ndarray) -> np.ndarray:
    """Inverse of :func:`rgb_to_hsv`."""
    h, s, v = hsv[..., 0] % 1.0, hsv[..., 1], hsv[..., 2]
    h6 = h * 6.0
    i = np.floor(h6).astype(np.int64) % 6
    f = h6 - np.floor(h6)
    p, q, t = v * (1 - s), v * (1 - s * f), v * (1 - s * (1 - f))
    choices_r = [v, q, p, p, t, v]
    choices_g = [t, v, v, q, p, p]
    choices_b = [p, p, t, v, v, q]
    r = np.choose(i, choices_r)
    g = np.choose(i, choices_g)
    b = np.choose(i, choices_b)
    return np.stack([r, g, b], -1)


def adjust_hue(img: np.ndarray, factor: float) -> np.ndarray:
    """Rotate the HSV hue by ``factor`` turns (``factor`` in [-0.5, 0.5])."""
    if factor == 0:
        return img.copy()
    # cv2's float HSV (hue in degrees) is the same transform as rgb_to_hsv/hsv_to_rgb, much faster
    hsv = cv2.cvtColor(np.ascontiguousarray(img, dtype=np.float32) / np.float32(255.0), cv2.COLOR_RGB2HSV)
    hsv[..., 0] = (hsv[..., 0] + np.float32(factor * 360.0)) % np.float32(360.0)
    return _q(cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB) * np.float32(255.0))


def adjust_gamma(img: np.ndarray, gamma: float, gain: float = 1.0) -> np.ndarray:
    """``255 * gain * (img / 255) ** gamma`` through a 256-entry lookup table."""
    if gamma == 1.0 and gain == 1.0:
        return img.copy()
    lut = _q(255.0 * gain * (np.arange(256, dtype=np.float64) / 255.0) ** gamma)
    return lut[img]


@dataclass
class ColorJitter:
    """torchvision ``ColorJitter(brightness, contrast, saturation, hue)`` + ``AdjustGamma``.

    ``saturation`` is a ``(lo, hi)`` range (the official configs give ``saturation_range``);
    ``gamma`` is ``(gamma_lo, gamma_hi, gain_lo, gain_hi)`` (the official ``img_gamma``).
    """

    brightness: float = 0.4
    contrast: float = 0.4
    saturation: Tuple[float, float] = (0.6, 1.4)
    hue: float = 0.5 / 3.14
    gamma: Tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)

    def __post_init__(self) -> None:
        self.saturation = tuple(float(v) for v in self.saturation)  # type: ignore[assignment]
        g = tuple(float(v) for v in self.gamma)
        if len(self.saturation) != 2 or len(g) not in (2, 4):
            raise ValueError("saturation must be (lo, hi); gamma (gamma_lo, gamma_hi[, gain_lo, gain_hi])")
        self.gamma = g if len(g) == 4 else g + (1.0, 1.0)  # type: ignore[assignment]
        if not 0 <= self.hue <= 0.5:
            raise ValueError(f"hue must be in [0, 0.5], got {self.hue}")

    def sample_params(self, rng: RngLike = None) -> Dict[str, Any]:
        """Draw one set of jitter parameters (order of the four ops, factors, gain, gamma)."""
        g = _rng(rng)
        order = g.permutation(4)
        b = g.uniform(max(0.0, 1 - self.brightness), 1 + self.brightness)
        c = g.uniform(max(0.0, 1 - self.contrast), 1 + self.contrast)
        s = g.uniform(self.saturation[0], self.saturation[1])
        h = g.uniform(-self.hue, self.hue)
        gain = g.uniform(self.gamma[2], self.gamma[3])
        gam = g.uniform(self.gamma[0], self.gamma[1])
        return {"order": [int(i) for i in order], "brightness": float(b), "contrast": float(c),
                "saturation": float(s), "hue": float(h), "gain": float(gain), "gamma": float(gam)}

    @staticmethod
    def apply(img: np.ndarray, p: Mapping[str, Any]) -> np.ndarray:
        """Apply drawn parameters: ops in ``p['order']`` (0 brightness, 1 contrast, 2 saturation, 3 hue), then gamma."""
        out = np.asarray(img, dtype=np.uint8)
        for i in p["order"]:
            if i == 0:
                out = adjust_brightness(out, p["brightness"])
            elif i == 1:
                out = adjust_contrast(out, p["contrast"])
            elif i == 2:
                out = adjust_saturation(out, p["saturation"])
            else:
                out = adjust_hue(out, p["hue"])
        return adjust_gamma(out, p["gamma"], p["gain"])

    def __call__(self, img: np.ndarray, rng: RngLike = None) -> np.ndarray:
        return self.apply(img, self.sample_params(rng))


# ------------------------------------------------------------------------------------------------
# occlusion eraser, resizing, padding
# ------------------------------------------------------------------------------------------------

def erase_right(right: np.ndarray, rng: RngLike = None, prob: float = 0.5,
                bounds: Tuple[int, int] = (50, 100)) -> Tuple[np.ndarray, list]:
    """With probability ``prob`` fill 1-2 random rectangles of ``right`` with its mean colour.

    Top-left corners are uniform over the image, sides uniform in ``[bounds[0], bounds[1])``;
    rectangles are clipped at the border. The mean is taken once, before erasing, and cast
    to uint8 by truncation (as official). Returns the new image and the boxes ``(y0, x0, dy, dx)``.
    """
    g = _rng(rng)
    out = right.copy()
    boxes = []
    if g.random() < prob:
        h, w = right.shape[:2]
        mean = right.reshape(-1, right.shape[-1]).mean(0).astype(np.uint8)
        for _ in range(int(g.integers(1, 3))):
            x0, y0 = int(g.integers(0, w)), int(g.integers(0, h))
            dx, dy = int(g.integers(bounds[0], bounds[1])), int(g.integers(bounds[0], bounds[1]))
            out[y0:y0 + dy, x0:x0 + dx] = mean
            boxes.append((y0, x0, dy, dx))
    return out, boxes


def _resize_img(img: np.ndarray, sx: float, sy: float, interp: int = cv2.INTER_LINEAR) -> np.ndarray:
    dtype = img.dtype
    src = img.astype(np.uint8) if dtype == bool else img
    out = cv2.resize(src, None, fx=sx, fy=sy, interpolation=interp)
    if img.ndim == 3 and out.ndim == 2:
        out = out[..., None]
    return out.astype(dtype) if dtype == bool else out


def resize_dense(disp: np.ndarray, valid: np.ndarray, sx: float, sy: float) -> Tuple[np.ndarray, np.ndarray]:
    """Bilinear resize of dense disparity by ``(sx, sy)``; values are multiplied by ``sx``.

    A pixel of the result is valid only when every source pixel that contributes to it was
    valid (invalid values, e.g. inf, are zeroed first so they never leak).
    """
    v = valid.astype(np.float32)
    d = np.where(valid, disp, 0).astype(np.float32)
    d1 = cv2.resize(d, None, fx=sx, fy=sy, interpolation=cv2.INTER_LINEAR)
    v1 = cv2.resize(v, None, fx=sx, fy=sy, interpolation=cv2.INTER_LINEAR)
    ok = v1 > 1.0 - 1e-4
    return np.where(ok, d1 * np.float32(sx), 0).astype(np.float32), ok


def resize_sparse(values: Mapping[str, np.ndarray], valid: np.ndarray, sx: float, sy: float,
                  out_shape: Tuple[int, int], scale_keys: Sequence[str] = ("disp",)
                  ) -> Tuple[Dict[str, np.ndarray], np.ndarray]:
    """Rescale sparse GT by scattering its valid points (no interpolation).

    A valid pixel centred at ``(x, y)`` moves to ``(round((x+.5) sx - .5), round((y+.5) sy - .5))``
    (the pixel-centre convention of cv2's resize); points falling outside ``out_shape`` are
    dropped; on collisions the last point in raster order wins. Arrays in ``values`` are
    carried along (those named in ``scale_keys`` are multiplied by ``sx``).
    """
    h1, w1 = out_shape
    ys, xs = np.nonzero(valid)
    xx = np.rint((xs + 0.5) * sx - 0.5).astype(np.int64)
    yy = np.rint((ys + 0.5) * sy - 0.5).astype(np.int64)
    keep = (xx >= 0) & (xx < w1) & (yy >= 0) & (yy < h1)
    xx, yy, ys, xs = xx[keep], yy[keep], ys[keep], xs[keep]
    out: Dict[str, np.ndarray] = {}
    for k, arr in values.items():
        o = np.zeros((h1, w1) + arr.shape[2:], dtype=arr.dtype)
        src = arr[ys, xs]
        o[yy, xx] = src * np.asarray(sx, dtype=arr.dtype) if k in scale_keys else src
        out[k] = o
    new_valid = np.zeros((h1, w1), dtype=bool)
    new_valid[yy, xx] = True
    return out, new_valid


def pad_to(arr: np.ndarray, height: int, width: int) -> np.ndarray:
    """Zero-pad ``arr`` at the bottom/right to at least ``height`` x ``width`` (False for masks)."""
    ph, pw = max(0, height - arr.shape[0]), max(0, width - arr.shape[1])
    if ph == 0 and pw == 0:
        return arr
    pad = [(0, ph), (0, pw)] + [(0, 0)] * (arr.ndim - 2)
    return np.pad(arr, pad, mode="constant", constant_values=0)


# ------------------------------------------------------------------------------------------------
# the augmentors
# ------------------------------------------------------------------------------------------------

_IMAGE_KEYS = ("left", "right")
_DISP_KEYS = ("disp", "disp_right")
_VALID_OF = {"disp": "valid", "disp_right": "valid_right"}


@dataclass
class StereoAugmentor:
    """Dense-GT augmentor (official dense recipe; see the module docstring for every number).

    ``__call__(sample, rng)`` takes a dataset sample dict (``left``, ``right`` uint8 HxWx3,
    optional ``disp`` float32 HxW with ``valid`` bool HxW, optional HxW masks such as ``nocc``,
    ``occ``, ``obj_map``, and ``meta``) and returns a new dict with every HxW array transformed
    consistently and cropped to ``crop_size``; ``meta["augment"]`` records what was drawn.
    Plug it in as ``TorchStereoDataset(ds, transform=aug)`` (it then uses :data:`DEFAULT_RNG`)
    or wrap it with a per-sample generator.
    """

    crop_size: Tuple[int, int]
    min_scale: float = -0.2
    max_scale: float = 0.5
    do_flip: Union[bool, str] = False
    yjitter: bool = False
    saturation_range: Tuple[float, float] = (0.6, 1.4)
    gamma: Tuple[float, ...] = (1.0, 1.0, 1.0, 1.0)
    hflip_gt: str = "require"
    # recipe constants (dense defaults)
    brightness: float = 0.4
    contrast: float = 0.4
    hue: float = 0.5 / 3.14
    spatial_aug_prob: float = 1.0
    stretch_prob: float = 0.8
    max_stretch: float = 0.2
    h_flip_prob: float = 0.5
    v_flip_prob: float = 0.1
    asymmetric_color_aug_prob: float = 0.2
    eraser_aug_prob: float = 0.5
    eraser_bounds: Tuple[int, int] = (50, 100)
    scale_margin: int = 8
    sparse: bool = field(default=False, init=False)

    def __post_init__(self) -> None:
        self.crop_size = (int(self.crop_size[0]), int(self.crop_size[1]))
        if self.do_flip not in (False, None, "h", "v"):
            raise ValueError(f"do_flip must be False, 'h' (stereo: swap + mirror views) or 'v', got {self.do_flip!r}")
        if self.hflip_gt not in ("require", "keep"):
            raise ValueError(f"hflip_gt must be 'require' or 'keep', got {self.hflip_gt!r}")
        self.photo = ColorJitter(self.brightness, self.contrast, tuple(self.saturation_range), self.hue,
                                 tuple(self.gamma))

    # --- photometric ---------------------------------------------------------------------------
    def color_transform(self, left: np.ndarray, right: np.ndarray, rng: RngLike = None
                        ) -> Tuple[np.ndarray, np.ndarray, bool]:
        """Jitter both views; returns ``(left, right, asymmetric)``."""
        g = _rng(rng)
        if not self.sparse and g.random() < self.asymmetric_color_aug_prob:
            return self.photo(left, g), self.photo(right, g), True
        both = self.photo(np.concatenate([left, right], 0), g)
        return both[:left.shape[0]], both[left.shape[0]:], False

    # --- spatial ---------------------------------------------------------------------------------
    def _draw_scale(self, h: int, w: int, g: np.random.Generator) -> Tuple[float, float, bool]:
        ch, cw = self.crop_size
        floor = max((ch + self.scale_margin) / float(h), (cw + self.scale_margin) / float(w))
        s = 2.0 ** g.uniform(self.min_scale, self.max_scale)
        sx = sy = s
        if not self.sparse and g.random() < self.stretch_prob:
            sx *= 2.0 ** g.uniform(-self.max_stretch, self.max_stretch)
            sy *= 2.0 ** g.uniform(-self.max_stretch, self.max_stretch)
        sx, sy = max(sx, floor), max(sy, floor)
        do = bool(g.random() < self.spatial_aug_prob) or h < ch or w < cw
        return float(sx), float(sy), do

    def _resize(self, s: Sample, sx: float, sy: float) -> Sample:
        out = dict(s)
        for k in _IMAGE_KEYS:
            out[k] = _resize_img(s[k], sx, sy)
        h1, w1 = out["left"].shape[:2]
        hw = s["left"].shape[:2]
        others = [k for k, v in s.items() if k not in _IMAGE_KEYS and k not in _DISP_KEYS
                  and k not in _VALID_OF.values() and isinstance(v, np.ndarray) and v.shape[:2] == hw]
        for dk, vk in _VALID_OF.items():
            if dk not in s:
                continue
            valid = s.get(vk, np.isfinite(s[dk]))
            if self.sparse:
                masks = {k: s[k] for k in others if s[k].dtype == bool} if dk == "disp" else {}
                vals, nv = resize_sparse({dk: s[dk].astype(np.float32), **masks}, valid, sx, sy, (h1, w1),
                                         scale_keys=(dk,))
                out.update(vals)
                out[vk] = nv
            else:
                out[dk], out[vk] = resize_dense(s[dk], valid, sx, sy)
        for k in others:
            if self.sparse and "disp" in s and s[k].dtype == bool:
                continue  # scattered with the GT points above
            out[k] = _resize_img(s[k], sx, sy, cv2.INTER_NEAREST)
        return out

    def _flip(self, s: Sample, g: np.random.Generator, info: Dict[str, Any]) -> Sample:
        if not self.do_flip:
            return s
        out = dict(s)
        if self.do_flip == "h" and g.random() < self.h_flip_prob:
            out["left"], out["right"] = s["right"][:, ::-1], s["left"][:, ::-1]
            hw = s["left"].shape[:2]
            has_right_gt = "disp_right" in s
            if "disp" in s:
                if "disp_right" in s:
                    out["disp"], out["disp_right"] = s["disp_right"][:, ::-1], s["disp"][:, ::-1]
                    out["valid"], out["valid_right"] = s["valid_right"][:, ::-1], s["valid"][:, ::-1]
                elif self.hflip_gt == "require":
                    raise ValueError("do_flip='h' swaps the views, so it needs the right-view GT "
                                     "('disp_right'/'valid_right'); pass hflip_gt='keep' for the official "
                                     "behaviour (left GT kept unchanged)")
            if has_right_gt:  # other left-view masks (nocc, occ, ...) do not describe the new left view
                for k, v in s.items():
                    if k not in _IMAGE_KEYS + _DISP_KEYS + tuple(_VALID_OF.values()) \
                            and isinstance(v, np.ndarray) and v.shape[:2] == hw:
                        out.pop(k)
            info["hflip"] = True
        if self.do_flip == "v" and g.random() < self.v_flip_prob:
            hw = s["left"].shape[:2]
            for k, v in list(out.items()):
                if isinstance(v, np.ndarray) and v.shape[:2] == hw:
                    out[k] = v[::-1]
            info["vflip"] = True
        return out

    def _crop_offsets(self, h: int, w: int, g: np.random.Generator) -> Tuple[int, int, int]:
        ch, cw = self.crop_size
        if self.sparse:
            y0 = int(g.integers(0, h - ch + 20))
            x0 = int(g.integers(-50, w - cw + 50))
            y0, x0 = min(max(y0, 0), h - ch), min(max(x0, 0), w - cw)
            return y0, x0, y0
        if self.yjitter:
            y0 = int(g.integers(2, h - ch - 2 + 1))
            x0 = int(g.integers(2, w - cw - 2 + 1))
            return y0, x0, y0 + int(g.integers(-2, 3))
        y0 = int(g.integers(0, h - ch + 1))
        x0 = int(g.integers(0, w - cw + 1))
        return y0, x0, y0

    def spatial_transform(self, s: Sample, rng: RngLike = None, info: Optional[Dict[str, Any]] = None) -> Sample:
        """Pre-downscale, scale/stretch, flip and crop every HxW array of ``s``."""
        g = _rng(rng)
        info = {} if info is None else info
        ch, cw = self.crop_size
        h, w = s["left"].shape[:2]
        pre = 1.0
        if max(h, w) > 2.0 * max(ch, cw):
            pre = max(ch, cw) * 1.5 / max(h, w)
            s = self._resize(s, pre, pre)
            h, w = s["left"].shape[:2]
        sx, sy, do = self._draw_scale(h, w, g)
        if do:
            s = self._resize(s, sx, sy)
        else:
            sx = sy = 1.0
        info.update(pre_scale=pre, scale_x=sx, scale_y=sy)
        s = self._flip(s, g, info)
        # pad (bottom/right) when the crop, plus the y-jitter margin, does not fit
        margin = 5 if (self.yjitter and not self.sparse) else 0
        h, w = s["left"].shape[:2]
        if h < ch + margin or w < cw + margin:
            hw = (h, w)
            s = {k: (pad_to(v, ch + margin, cw + margin) if isinstance(v, np.ndarray) and v.shape[:2] == hw else v)
                 for k, v in s.items()}
            info["padded"] = (max(0, ch + margin - h), max(0, cw + margin - w))
            h, w = s["left"].shape[:2]
        y0, x0, y1 = self._crop_offsets(h, w, g)
        info.update(crop=(y0, x0), right_y=y1)
        hw = (h, w)
        out = {}
        for k, v in s.items():
            if isinstance(v, np.ndarray) and v.shape[:2] == hw:
                yy = y1 if k == "right" else y0
                out[k] = np.ascontiguousarray(v[yy:yy + ch, x0:x0 + cw])
            else:
                out[k] = v
        return out

    # --- the whole recipe ----------------------------------------------------------------------
    def __call__(self, sample: Sample, rng: RngLike = None) -> Sample:
        g = _rng(rng)
        s = dict(sample)
        left, right = np.asarray(s["left"]), np.asarray(s["right"])
        if left.dtype != np.uint8 or right.dtype != np.uint8 or left.shape != right.shape or left.ndim != 3:
            raise ValueError("augmentation expects uint8 HxWx3 'left' and 'right' of equal shape, got "
                             f"{left.dtype} {left.shape} and {right.dtype} {right.shape}")
        info: Dict[str, Any] = {"sparse": self.sparse}
        s["left"], s["right"], info["asymmetric"] = self.color_transform(left, right, g)
        s["right"], info["erased"] = erase_right(s["right"], g, self.eraser_aug_prob, self.eraser_bounds)
        for dk, vk in _VALID_OF.items():
            if dk in s and vk not in s:
                s[vk] = np.isfinite(s[dk])
        out = self.spatial_transform(s, g, info)
        if not self.sparse:
            for dk, vk in _VALID_OF.items():
                if dk in out:
                    out[vk] = out[vk] & (np.abs(out[dk]) < MAX_VALID_DISP)
        for dk, vk in _VALID_OF.items():
            if dk in out:
                out[dk] = np.where(out[vk], out[dk], 0).astype(np.float32)
                for mk in ("nocc", "occ"):
                    if dk == "disp" and mk in out and out[mk].dtype == bool:
                        out[mk] = out[mk] & out[vk]
        meta = dict(sample.get("meta", {}))
        meta["augment"] = info
        out["meta"] = meta
        return out


@dataclass
class SparseStereoAugmentor(StereoAugmentor):
    """Sparse-GT augmentor (KITTI / ETH3D / Middlebury recipe): milder jitter, never asymmetric,
    no stretch, rescale with p = 0.8, GT rescaled by scattering points, border-biased crop."""

    saturation_range: Tuple[float, float] = (0.7, 1.3)
    brightness: float = 0.3
    contrast: float = 0.3
    hue: float = 0.3 / 3.14
    spatial_aug_prob: float = 0.8
    scale_margin: int = 1

    def __post_init__(self) -> None:
        super().__post_init__()
        self.sparse = True


# ------------------------------------------------------------------------------------------------
# construction from configs
# ------------------------------------------------------------------------------------------------

#: augmentation parts of the official training configs (MonSter++ ``config/*.yaml``; ``rt_*`` RT-MonSter++)
AUGMENT_PRESETS: Dict[str, Dict[str, Any]] = {
    "sceneflow": {"crop_size": (320, 736), "min_scale": -0.2, "max_scale": 0.5, "saturation_range": (0.7, 1.3)},
    "kitti": {"crop_size": (320, 736), "min_scale": -0.2, "max_scale": 0.5, "saturation_range": (0.7, 1.3)},
    "mixall": {"crop_size": (320, 736), "min_scale": -0.2, "max_scale": 0.5, "saturation_range": (0.7, 1.3)},
    "eth3d": {"crop_size": (320, 736), "min_scale": -0.2, "max_scale": 0.4, "saturation_range": (0.0, 1.4)},
    "middlebury": {"crop_size": (416, 1216), "min_scale": -0.2, "max_scale": 0.4, "saturation_range": (0.0, 1.4)},
    "rt_sceneflow": {"crop_size": (320, 736), "min_scale": -0.2, "max_scale": 0.5, "saturation_range": (0.7, 1.3)},
    "rt_kitti": {"crop_size": (352, 1216), "min_scale": -0.2, "max_scale": 0.5, "saturation_range": (0.7, 1.3)},
    "rt_zeroshot": {"crop_size": (320, 736), "min_scale": -0.2, "max_scale": 0.5, "saturation_range": (0.7, 1.3)},
    "rt_eth3d": {"crop_size": (416, 800), "min_scale": -0.2, "max_scale": 0.4, "saturation_range": (0.0, 1.4)},
    "rt_middlebury": {"crop_size": (352, 896), "min_scale": -0.2, "max_scale": 0.4, "saturation_range": (0.0, 1.4)},
}

_AUG_KEYS = {"crop_size", "min_scale", "max_scale", "do_flip", "yjitter", "saturation_range", "gamma",
             "img_gamma", "sparse", "hflip_gt", "image_size", "spatial_scale", "noyjitter"}


def build_augmentor(name_or_cfg: Union[str, Mapping[str, Any]], *, sparse: Optional[bool] = None,
                    ignore_unknown: bool = False, **overrides: Any) -> StereoAugmentor:
    """Build an augmentor from a preset name (:data:`AUGMENT_PRESETS`) or a config dict.

    Accepted keys are those of the official ``aug_params`` (``crop_size``, ``min_scale``,
    ``max_scale``, ``do_flip``, ``yjitter``, ``saturation_range``, ``gamma``) and of the official
    YAML configs (``image_size``, ``spatial_scale: [min, max]``, ``noyjitter``, ``img_gamma``),
    plus ``sparse`` (pick :class:`SparseStereoAugmentor`; in the official code this is a property
    of the dataset: KITTI, ETH3D, Middlebury, Sintel, InStereo2K are sparse) and ``hflip_gt``.
    ``do_flip: False``/``None`` disables flips. Other keys raise unless ``ignore_unknown``
    (e.g. when passing a whole training config). ``sparse=``/``overrides`` win over the config.
    """
    if isinstance(name_or_cfg, str):
        key = name_or_cfg.lower().replace("-", "_").replace("++", "")
        if key not in AUGMENT_PRESETS:
            raise ValueError(f"unknown augmentation preset {name_or_cfg!r}; known: {', '.join(sorted(AUGMENT_PRESETS))}")
        cfg: Dict[str, Any] = dict(AUGMENT_PRESETS[key])
    else:
        cfg = dict(name_or_cfg)
    cfg.update(overrides)
    unknown = set(cfg) - _AUG_KEYS
    if unknown and not ignore_unknown:
        raise ValueError(f"unknown augmentation keys {sorted(unknown)}; known: {sorted(_AUG_KEYS)}")
    kw: Dict[str, Any] = {}
    crop = cfg.get("crop_size", cfg.get("image_size"))
    if crop is None:
        raise ValueError("augmentation config needs 'crop_size' (or the YAML 'image_size')")
    kw["crop_size"] = tuple(int(v) for v in crop)
    if "spatial_scale" in cfg:
        kw["min_scale"], kw["max_scale"] = (float(v) for v in cfg["spatial_scale"])
    for k in ("min_scale", "max_scale"):
        if k in cfg:
            kw[k] = float(cfg[k])
    if "noyjitter" in cfg:
        kw["yjitter"] = not bool(cfg["noyjitter"])
    if "yjitter" in cfg:
        kw["yjitter"] = bool(cfg["yjitter"])
    if cfg.get("do_flip") not in (None, False):
        kw["do_flip"] = cfg["do_flip"]
    if cfg.get("saturation_range") is not None:
        kw["saturation_range"] = tuple(float(v) for v in cfg["saturation_range"])
    gam = cfg.get("gamma", cfg.get("img_gamma"))
    if gam is not None:
        kw["gamma"] = tuple(float(v) for v in gam)
    if "hflip_gt" in cfg:
        kw["hflip_gt"] = cfg["hflip_gt"]
    use_sparse = bool(cfg.get("sparse", False)) if sparse is None else bool(sparse)
    return (SparseStereoAugmentor if use_sparse else StereoAugmentor)(**kw)


class SeededAugment:
    """``transform(sample)`` for :class:`TorchStereoDataset`: runs ``augmentor`` with a generator
    derived from ``(seed, epoch, meta['index'])``, so a sample's augmentation depends only on
    those (exactly reproducible and resumable, independent of worker / rank scheduling).
    Call :meth:`set_epoch` each epoch; pass a distinct ``seed`` per run."""

    def __init__(self, augmentor: StereoAugmentor, seed: int = 0, epoch: int = 0) -> None:
        self.augmentor, self.seed, self.epoch = augmentor, int(seed), int(epoch)

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def rng_for(self, index: int) -> np.random.Generator:
        return np.random.default_rng([self.seed, self.epoch, int(index)])

    def __call__(self, sample: Sample) -> Sample:
        meta = sample.get("meta", {})
        index = meta.get("index", 0) + 1_000_003 * meta.get("mixture_part", 0)
        return self.augmentor(sample, self.rng_for(index))
