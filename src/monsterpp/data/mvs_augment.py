"""Augmentation of multi-view stereo samples (the MVS dataset contract of :mod:`monsterpp.data.multiview`).

Geometry stays exact: every view is cropped with the same window and its intrinsics move with
it (``cx -= x0``, ``cy -= y0``), so the poses, the GT depth and the warps remain consistent.
Colour changes are drawn once per sample and applied identically to every view (the photometric
consistency that matching relies on). No flips (they would need mirrored poses) and no rescaling
(AFNet trains DDAD and KITTI at native resolution).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Dict, Mapping, Optional, Sequence, Tuple

import numpy as np

from .augment import ColorJitter

__all__ = ["MVSAugmentor", "build_mvs_augmentor", "COLOR_MODES"]

#: ``"none"``; ``"jitter"``: the stereo colour jitter (brightness, contrast, saturation, hue, gamma),
#: symmetric; ``"afnet"``: AFNet's KITTI augmentation (with probability 0.5: gamma, brightness and
#: per-channel colour factors, each uniform in [0.9, 1.1], clipped).
COLOR_MODES = ("none", "jitter", "afnet")


@dataclass
class MVSAugmentor:
    """``augmentor(sample, rng)`` -> a new sample cropped to ``crop_size`` (random window, or the
    centre one with ``random_crop=False``; views smaller than the crop are zero-padded at the
    bottom/right with ``valid`` False there) and colour-augmented by ``color`` (see :data:`COLOR_MODES`)."""

    crop_size: Tuple[int, int]
    color: str = "none"
    saturation_range: Tuple[float, float] = (0.7, 1.3)
    gamma: Optional[Tuple[float, ...]] = None
    random_crop: bool = True

    def __post_init__(self) -> None:
        if self.color not in COLOR_MODES:
            raise ValueError(f"MVS colour augmentation must be one of {COLOR_MODES}, got {self.color!r}")
        self.crop_size = (int(self.crop_size[0]), int(self.crop_size[1]))
        if min(self.crop_size) < 1:
            raise ValueError(f"crop_size must be positive, got {self.crop_size}")
        gamma = tuple(self.gamma) if self.gamma is not None else (1.0, 1.0, 1.0, 1.0)
        self._jitter = ColorJitter(saturation=tuple(self.saturation_range), gamma=gamma)

    def crop(self, s: Mapping[str, Any], rng: np.random.Generator) -> Dict[str, Any]:
        images = np.asarray(s["images"])
        n, h, w = images.shape[:3]
        ch, cw = self.crop_size
        if self.random_crop:
            y0 = int(rng.integers(0, max(h - ch, 0) + 1))
            x0 = int(rng.integers(0, max(w - cw, 0) + 1))
        else:
            y0, x0 = max(h - ch, 0) // 2, max(w - cw, 0) // 2
        out = dict(s)
        ph, pw = max(ch - h, 0), max(cw - w, 0)
        imgs = images[:, y0:y0 + ch, x0:x0 + cw]
        depth = np.asarray(s["depth"])[y0:y0 + ch, x0:x0 + cw]
        valid = np.asarray(s["valid"], bool)[y0:y0 + ch, x0:x0 + cw]
        if ph or pw:
            imgs = np.pad(imgs, [(0, 0), (0, ph), (0, pw), (0, 0)])
            depth = np.pad(depth, [(0, ph), (0, pw)])
            valid = np.pad(valid, [(0, ph), (0, pw)])
        K = np.array(s["intrinsics"], np.float32, copy=True)
        K[:, 0, 2] -= x0
        K[:, 1, 2] -= y0
        out.update(images=np.ascontiguousarray(imgs), depth=np.ascontiguousarray(depth),
                   valid=np.ascontiguousarray(valid), intrinsics=K)
        return out

    def colour(self, images: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        if self.color == "jitter":
            p = self._jitter.sample_params(rng)
            return np.stack([ColorJitter.apply(v, p) for v in images])
        if self.color == "afnet":
            if rng.random() >= 0.5:
                return images
            gamma, bright = rng.uniform(0.9, 1.1), rng.uniform(0.9, 1.1)
            colours = rng.uniform(0.9, 1.1, 3)
            x = (images.astype(np.float32) / 255.0) ** gamma * bright * colours.astype(np.float32)
            return np.clip(np.rint(np.clip(x, 0.0, 1.0) * 255.0), 0, 255).astype(np.uint8)
        return images

    def __call__(self, sample: Mapping[str, Any], rng: Any = None) -> Dict[str, Any]:
        g = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        out = self.crop(sample, g)
        out["images"] = self.colour(out["images"], g)
        return out


def build_mvs_augmentor(cfg: Mapping[str, Any]) -> MVSAugmentor:
    """From the trainer's ``augment`` section: ``crop_size``, ``mvs_color``, ``saturation_range``,
    ``img_gamma`` and ``enabled`` (False: centre crop, no colour change). The stereo-only keys
    (scaling, flips, vertical jitter) do not apply to posed views and are ignored."""
    enabled = bool(cfg.get("enabled", True))
    sat: Sequence[float] = cfg.get("saturation_range") or (0.7, 1.3)
    gamma = cfg.get("img_gamma")
    return MVSAugmentor(tuple(cfg["crop_size"]), color=str(cfg.get("mvs_color", "none")) if enabled else "none",
                        saturation_range=tuple(sat), gamma=tuple(gamma) if gamma is not None else None,
                        random_crop=enabled)
