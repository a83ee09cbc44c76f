"""ETH3D low-res two-view (benchmarks.md A; layout as torchvision ``ETH3DStereo``).

``<root>/two_view_training/<scene>/im0.png, im1.png, calib.txt`` and
``<root>/two_view_training_gt/<scene>/disp0GT.pfm, mask0nocc.png``; test pairs in
``two_view_test/<scene>/``. valid = finite GT (``inf`` = unknown); ``nocc`` =
``mask0nocc == 255``. (MS++ trains with ``valid = d < 512`` and uses nocc at eval.)
"""

from __future__ import annotations

import os
from typing import Dict, List

import numpy as np

from monsterpp.io.calib import read_middlebury_calib
from monsterpp.io.encodings import read_png_gray8
from monsterpp.io.formats import read_pfm

from .base import PairRecord, PathLike, StereoDataset, same_shape, sorted_glob

__all__ = ["ETH3D"]


class ETH3D(StereoDataset):
    """ETH3D two-view, ``split`` ``"training"`` or ``"test"``."""

    name = "eth3d"
    sparse = True
    layout = ("<root>/two_view_training/<scene>/im0.png, im1.png, calib.txt\n"
              "<root>/two_view_training_gt/<scene>/disp0GT.pfm, mask0nocc.png\n"
              "<root>/two_view_test/<scene>/im0.png, im1.png")

    def __init__(self, root: PathLike, split: str = "training") -> None:
        if split not in ("training", "test"):
            raise ValueError(f"ETH3D split must be 'training' or 'test', got {split!r}")
        self.split = split
        super().__init__(root)

    def _scan(self) -> List[PairRecord]:
        recs = []
        for left in sorted_glob(os.path.join(self.root, f"two_view_{self.split}", "*", "im0.png")):
            scene_dir = os.path.dirname(left)
            scene = os.path.basename(scene_dir)
            rec = PairRecord(scene, left, os.path.join(scene_dir, "im1.png"))
            calib = os.path.join(scene_dir, "calib.txt")
            if os.path.isfile(calib):
                rec.extra["calib"] = calib
            if self.split == "training":
                gt = os.path.join(self.root, "two_view_training_gt", scene)
                rec.disp = os.path.join(gt, "disp0GT.pfm")
                if os.path.isfile(os.path.join(gt, "mask0nocc.png")):
                    rec.extra["mask0nocc"] = os.path.join(gt, "mask0nocc.png")
            recs.append(rec)
        return recs

    def _load_gt(self, rec: PairRecord) -> Dict[str, np.ndarray]:
        d = read_pfm(rec.disp)
        valid = np.isfinite(d)
        out = {"disp": np.where(valid, d, 0.0).astype(np.float32), "valid": valid}
        if "mask0nocc" in rec.extra:
            m = read_png_gray8(rec.extra["mask0nocc"], "ETH3D mask0nocc.png")
            out["nocc"] = (same_shape("ETH3D mask0nocc.png", valid, m, rec.extra["mask0nocc"]) == 255) & valid
            out["occ"] = valid & ~out["nocc"]
        if "calib" in rec.extra:
            out["meta"] = {"calib": read_middlebury_calib(rec.extra["calib"])}
        return out
