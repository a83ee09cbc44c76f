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

from typing import Any, Dict, Mapping, Optional, Union

import numpy as np

from .common import DEFAULT_RNG, MAX_VALID_DISP, Sample
from .photometric import (ColorJitter, adjust_brightness, adjust_contrast, adjust_gamma, adjust_hue,
                          adjust_saturation, hsv_to_rgb, rgb_to_hsv)
from .spatial import erase_right, pad_to, resize_dense, resize_sparse
from .stereo import SparseStereoAugmentor, StereoAugmentor

__all__ = [
    "DEFAULT_RNG", "MAX_VALID_DISP", "ColorJitter", "StereoAugmentor", "SparseStereoAugmentor", "build_augmentor",
    "AUGMENT_PRESETS", "adjust_brightness", "adjust_contrast", "adjust_saturation", "adjust_hue",
    "adjust_gamma", "SeededAugment", "rgb_to_hsv", "hsv_to_rgb", "erase_right", "resize_dense", "resize_sparse",
    "pad_to",
]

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

