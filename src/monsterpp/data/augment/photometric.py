"""Photometric operations on uint8 RGB images and the colour jitter of the official recipes
(torchvision's ``ColorJitter`` re-implemented on numpy; see :mod:`monsterpp.data.augment`)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Dict, Mapping, Tuple

import cv2
import numpy as np

from .common import RngLike, as_rng as _rng

__all__ = ["ColorJitter", "adjust_brightness", "adjust_contrast", "adjust_saturation", "adjust_hue", "adjust_gamma",
           "rgb_to_hsv", "hsv_to_rgb"]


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


