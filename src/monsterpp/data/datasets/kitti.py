"""KITTI 2012 and 2015 stereo (benchmarks.md A; devkit ``io_disp.h``).

Only the ``_10`` frames carry disparity GT. ``gt="occ"`` (all pixels,
``disp_occ``/``disp_occ_0``; the MS++ ``KITTI`` training class) or ``gt="noc"``
(non-occluded only, ``disp_noc``/``disp_noc_0``; the MS++ validation classes).
When both GT folders exist, samples also carry ``nocc`` (= noc GT valid) and
``occ`` (= all valid & not nocc), which the official evaluation needs; KITTI
2015 samples carry ``obj_map`` (0 = background) when ``obj_map/`` exists.
"""

from __future__ import annotations

import os
from typing import Dict, List

import numpy as np

from monsterpp.io.encodings import read_png_gray8
from monsterpp.io.formats import read_kitti_disparity

from .base import PairRecord, PathLike, StereoDataset, same_shape, sorted_glob

__all__ = ["KITTI2012", "KITTI2015"]


class _KITTI(StereoDataset):
    sparse = True
    _dirs: Dict[str, str] = {}      # left/right image folders per image kind
    _gt: Dict[str, str] = {}        # "occ"/"noc" -> folder

    def __init__(self, root: PathLike, split: str = "training", gt: str = "occ", images: str = "color") -> None:
        if split not in ("training", "testing"):
            raise ValueError(f"{self.name} split must be 'training' or 'testing', got {split!r}")
        if gt not in ("occ", "noc"):
            raise ValueError(f"{self.name} gt must be 'occ' (all pixels) or 'noc' (non-occluded), got {gt!r}")
        if images not in self._dirs:
            raise ValueError(f"{self.name} images must be one of {sorted(self._dirs)}, got {images!r}")
        self.split, self.gt, self.images = split, gt, images
        super().__init__(root)

    def _scan(self) -> List[PairRecord]:
        base = os.path.join(self.root, self.split)
        ldir, rdir = self._dirs[self.images]
        recs = []
        for left in sorted_glob(os.path.join(base, ldir, "*_10.png")):
            fn = os.path.basename(left)
            rec = PairRecord(name=fn[:-4], left=left, right=os.path.join(base, rdir, fn))
            if self.split == "training":
                rec.disp = os.path.join(base, self._gt[self.gt], fn)
                for k, folder in self._gt.items():
                    p = os.path.join(base, folder, fn)
                    if os.path.isfile(p):
                        rec.extra[f"disp_{k}"] = p
                obj = os.path.join(base, "obj_map", fn)
                if os.path.isfile(obj):
                    rec.extra["obj_map"] = obj
            recs.append(rec)
        return recs

    def _load_gt(self, rec: PairRecord) -> Dict[str, np.ndarray]:
        disp, valid = read_kitti_disparity(rec.disp)
        out: Dict[str, np.ndarray] = {"disp": disp, "valid": valid}
        if "disp_noc" in rec.extra and "disp_occ" in rec.extra:
            noc = valid if self.gt == "noc" else same_shape("KITTI noc GT", valid, read_kitti_disparity(
                rec.extra["disp_noc"])[1], rec.extra["disp_noc"])
            occ_valid = valid if self.gt == "occ" else same_shape("KITTI occ GT", valid, read_kitti_disparity(
                rec.extra["disp_occ"])[1], rec.extra["disp_occ"])
            out["nocc"] = noc
            out["occ"] = occ_valid & ~noc
        if "obj_map" in rec.extra:
            out["obj_map"] = read_png_gray8(rec.extra["obj_map"], "KITTI obj_map PNG")
        return out


class KITTI2015(_KITTI):
    """KITTI 2015: ``{training,testing}/image_2|image_3/NNNNNN_10.png``, GT ``disp_{occ,noc}_0/``, ``obj_map/``."""

    name = "kitti2015"
    layout = ("<root>/training/image_2/NNNNNN_10.png, image_3/NNNNNN_10.png,\n"
              "<root>/training/disp_occ_0/NNNNNN_10.png, disp_noc_0/NNNNNN_10.png, obj_map/NNNNNN_10.png\n"
              "<root>/testing/image_2, image_3 (16-bit PNG GT = disparity * 256)")
    _dirs = {"color": ("image_2", "image_3")}
    _gt = {"occ": "disp_occ_0", "noc": "disp_noc_0"}


class KITTI2012(_KITTI):
    """KITTI 2012: ``colored_0/colored_1`` (``images="color"``) or ``image_0/image_1`` (``"gray"``), GT ``disp_{occ,noc}/``."""

    name = "kitti2012"
    layout = ("<root>/training/colored_0/NNNNNN_10.png, colored_1/NNNNNN_10.png (or image_0/image_1 gray),\n"
              "<root>/training/disp_occ/NNNNNN_10.png, disp_noc/NNNNNN_10.png\n"
              "<root>/testing/colored_0, colored_1")
    _dirs = {"color": ("colored_0", "colored_1"), "gray": ("image_0", "image_1")}
    _gt = {"occ": "disp_occ", "noc": "disp_noc"}
