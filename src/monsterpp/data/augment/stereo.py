"""The dense and sparse stereo augmentors (order and parameters: :mod:`monsterpp.data.augment`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Dict, Optional, Tuple, Union

import cv2
import numpy as np

from .common import MAX_VALID_DISP, RngLike, Sample, as_rng as _rng
from .photometric import ColorJitter
from .spatial import _resize_img, erase_right, pad_to, resize_dense, resize_sparse

__all__ = ["StereoAugmentor", "SparseStereoAugmentor"]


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


