"""DrivingStereo (Yang et al., CVPR 2019): the train / test sequences and the four weather subsets.

Layouts (the released archives, unpacked under one root)::

    <root>/train-left-image/<seq>/<frame>.jpg     train-right-image/...    train-disparity-map/<seq>/<frame>.png
    <root>/test-left-image/<seq>/<frame>.jpg      test-right-image/...     test-disparity-map/<seq>/<frame>.png
    <root>/<weather>/left-image-half-size/<frame>.jpg   right-image-half-size/   disparity-map-half-size/<frame>.png
    <root>/<weather>/left-image-full-size/<frame>.png   right-image-full-size/   disparity-map-full-size/<frame>.png

with ``<weather>`` one of ``sunny``, ``cloudy``, ``foggy``, ``rainy`` (2000 frames each). The
sequence sets come at half resolution (881x400). Full-resolution sequence folders are looked up as
``<split>-left-image-full-size/<seq>/`` (or nested, ``<split>-left-image/left-image-full-size/<seq>/``);
that naming is not documented by the dataset and is accepted as found in public download scripts.

GT: uint16 PNG, ``d = v / 256`` at half size and ``v / 128`` at full size, 0 = no LiDAR point
(:func:`~monsterpp.io.encodings.read_drivingstereo_disparity`, the official loader's two readers).
Sparse. The paper's weather table (zero-shot, ">3px All") uses the half-size weather sets, as the
official ``DrivingStereo`` class does.
"""

from __future__ import annotations

import os
from typing import Dict, List, Optional, Tuple

import numpy as np

from monsterpp.io.encodings import read_drivingstereo_disparity

from .base import PairRecord, PathLike, StereoDataset, sorted_glob

__all__ = ["DrivingStereo", "DRIVINGSTEREO_WEATHERS"]

DRIVINGSTEREO_WEATHERS = ("sunny", "cloudy", "foggy", "rainy")
_SPLITS = ("train", "test") + DRIVINGSTEREO_WEATHERS


class DrivingStereo(StereoDataset):
    """``split``: ``train``, ``test`` or a weather (``sunny``, ``cloudy``, ``foggy``, ``rainy``);
    ``resolution``: ``half`` (default) or ``full``."""

    name = "drivingstereo"
    sparse = True
    layout = ("<root>/{train,test}-left-image/<seq>/NAME.jpg, {train,test}-right-image/<seq>/NAME.jpg,\n"
              "<root>/{train,test}-disparity-map/<seq>/NAME.png (uint16 / 256), or for a weather:\n"
              "<root>/<sunny|cloudy|foggy|rainy>/{left-image,right-image,disparity-map}-{half,full}-size/NAME.*")

    def __init__(self, root: PathLike, split: str = "test", resolution: str = "half") -> None:
        if split not in _SPLITS:
            raise ValueError(f"drivingstereo split must be one of {', '.join(_SPLITS)}, got {split!r}")
        if resolution not in ("half", "full"):
            raise ValueError(f"drivingstereo resolution must be 'half' or 'full', got {resolution!r}")
        self.split, self.resolution = split, resolution
        super().__init__(root)

    def _dirs(self) -> Optional[Tuple[str, str, str]]:
        """(left, right, disparity) folders holding this split, or None."""
        r, s = self.root, self.split
        if s in DRIVINGSTEREO_WEATHERS:
            size = f"{self.resolution}-size"
            cands = [tuple(os.path.join(r, s, f"{k}-{size}") for k in ("left-image", "right-image", "disparity-map"))]
        elif self.resolution == "half":
            cands = [tuple(os.path.join(r, f"{s}-{k}") for k in ("left-image", "right-image", "disparity-map"))]
        else:
            cands = [tuple(os.path.join(r, f"{s}-{k}-full-size") for k in ("left-image", "right-image", "disparity-map")),
                     tuple(os.path.join(r, f"{s}-{k}", f"{k}-full-size") for k in ("left-image", "right-image", "disparity-map"))]
        for c in cands:
            if os.path.isdir(c[0]):
                return c  # type: ignore[return-value]
        return None

    def _scan(self) -> List[PairRecord]:
        dirs = self._dirs()
        if dirs is None:
            return []
        ldir, rdir, ddir = dirs
        flat = self.split in DRIVINGSTEREO_WEATHERS
        pats = ["*.jpg", "*.png"] if flat else [os.path.join("*", "*.jpg"), os.path.join("*", "*.png")]
        lefts = sorted(p for pat in pats for p in sorted_glob(os.path.join(ldir, pat)))
        recs = []
        for left in lefts:
            rel = os.path.relpath(left, ldir)
            stem = os.path.splitext(rel)[0]
            right = os.path.join(rdir, rel)
            if not os.path.isfile(right):  # views re-encoded differently (jpg / png)
                other = stem + (".png" if rel.endswith(".jpg") else ".jpg")
                right = os.path.join(rdir, other) if os.path.isfile(os.path.join(rdir, other)) else right
            disp = os.path.join(ddir, stem + ".png")
            recs.append(PairRecord(stem.replace(os.sep, "/"), left, right, disp))
        return recs

    def _load_gt(self, rec: PairRecord) -> Dict[str, np.ndarray]:
        d, v = read_drivingstereo_disparity(rec.disp, full_size=self.resolution == "full")
        return {"disp": d, "valid": v}
