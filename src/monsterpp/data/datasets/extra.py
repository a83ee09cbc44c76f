"""Full Training Set members with public formats (paper §IV; benchmarks.md A).

3D Ken Burns, IRS, Booster, CARLA high-res, Virtual KITTI 2. The other extras (VA, SimSIN,
UnrealStereo4K, Spring, StereoBlur, Dynamic Replica) are in :mod:`.fts`, DrivingStereo in
:mod:`.drivingstereo`.
"""

from __future__ import annotations

import os
import re
from typing import Dict, List, Sequence

import numpy as np

from monsterpp.io import encodings as enc
from monsterpp.io.formats import read_pfm

from .base import PairRecord, PathLike, StereoDataset, dense_valid, sorted_glob

__all__ = ["KenBurns3D", "IRS", "Booster", "CARLAHighRes", "VirtualKITTI2"]


class KenBurns3D(StereoDataset):
    """3D Ken Burns: ``NNNNN-{t,b}l-image.png`` + ``-{t,b}r-image.png``, ``-{t,b}l-depth.exr``, ``NNNNN-meta.json``.

    d = f·40 / depth with f = 256 / tan(fltFov/2) (needs the ``openexr`` package).
    """

    name = "3dkenburns"
    layout = "<root>/<scene>/NNNNN-tl-image.png, NNNNN-tr-image.png, NNNNN-tl-depth.exr, NNNNN-meta.json (also bl/br)"
    _re = re.compile(r"^(.*)-([tb])l-image\.png$")

    def _scan(self) -> List[PairRecord]:
        recs = []
        for left in sorted_glob(os.path.join(self.root, "*", "*l-image.png")):
            m = self._re.match(left)
            if not m:
                continue
            stem, row = m.groups()
            recs.append(PairRecord(os.path.relpath(left, self.root), left, f"{stem}-{row}r-image.png",
                                   f"{stem}-{row}l-depth.exr", {"meta_json": f"{stem}-meta.json"}))
        return recs

    def _load_gt(self, rec: PairRecord) -> Dict[str, np.ndarray]:
        d, ok = enc.read_kenburns_disparity(rec.disp, self._require(rec.extra["meta_json"], "meta json"))
        return {"disp": d, "valid": ok & dense_valid(d)}


class IRS(StereoDataset):
    """IRS (MS++ re-layout): EXR files hold *disparity* directly; valid d < 512.

    Skips ``QAOfficeAndSecurityRoom2_Night`` as MS++ does.
    """

    name = "irs"
    layout = "<root>/<scene>/left_image/l_N.png, right_image/r_N.png, depth/d_N.exr (EXR = disparity)"
    SKIP = ("QAOfficeAndSecurityRoom2_Night",)

    def _scan(self) -> List[PairRecord]:
        recs = []
        for left in sorted_glob(os.path.join(self.root, "*", "left_image", "l_*.png")):
            scene = os.path.dirname(os.path.dirname(left))
            if os.path.basename(scene) in self.SKIP:
                continue
            idx = os.path.basename(left)[2:-4]
            recs.append(PairRecord(os.path.relpath(left, self.root), left,
                                   os.path.join(scene, "right_image", f"r_{idx}.png"),
                                   os.path.join(scene, "depth", f"d_{idx}.exr")))
        return recs

    def _load_gt(self, rec: PairRecord) -> Dict[str, np.ndarray]:
        d = enc.read_exr(rec.disp)
        return {"disp": d, "valid": dense_valid(d)}


class Booster(StereoDataset):
    """Booster ``train/balanced``: every left exposure × right exposure pair of a scene; GT ``disp_00.npy``."""

    name = "booster"
    layout = "<root>/train/balanced/<scene>/camera_00/im*.png (left), camera_02/im*.png (right), disp_00.npy"

    def _scan(self) -> List[PairRecord]:
        recs = []
        for scene in sorted_glob(os.path.join(self.root, "train", "balanced", "*")):
            lefts = sorted_glob(os.path.join(scene, "camera_00", "im*.png"))
            rights = sorted_glob(os.path.join(scene, "camera_02", "im*.png"))
            for lft in lefts:
                for rgt in rights:
                    name = f"{os.path.basename(scene)}/{os.path.basename(lft)}|{os.path.basename(rgt)}"
                    recs.append(PairRecord(name, lft, rgt, os.path.join(scene, "disp_00.npy")))
        return recs

    def _load_gt(self, rec: PairRecord) -> Dict[str, np.ndarray]:
        d = enc.read_npy_disparity(rec.disp, "Booster disp_00.npy")
        return {"disp": d, "valid": dense_valid(d)}


class CARLAHighRes(StereoDataset):
    """CARLA high-resolution stereo: ``trainingF/<scene>/im0.png, im1.png, disp0GT.pfm``; valid d < 512."""

    name = "carla_highres"
    layout = "<root>/trainingF/<scene>/im0.png, im1.png, disp0GT.pfm"

    def _scan(self) -> List[PairRecord]:
        return [PairRecord(os.path.basename(os.path.dirname(p)), p, os.path.join(os.path.dirname(p), "im1.png"),
                           os.path.join(os.path.dirname(p), "disp0GT.pfm"))
                for p in sorted_glob(os.path.join(self.root, "trainingF", "*", "im0.png"))]

    def _load_gt(self, rec: PairRecord) -> Dict[str, np.ndarray]:
        d = read_pfm(rec.disp)
        v = dense_valid(d)
        return {"disp": np.where(v, d, 0.0).astype(np.float32), "valid": v}


class VirtualKITTI2(StereoDataset):
    """Virtual KITTI 2: depth in cm → d = 725.0087·0.532725 / Z, valid 0 < Z < 655 m."""

    name = "vkitti2"
    layout = ("<root>/Scene*/<variation>/frames/rgb/Camera_0/rgb_NNNNN.jpg, Camera_1/rgb_NNNNN.jpg,\n"
              "<root>/Scene*/<variation>/frames/depth/Camera_0/depth_NNNNN.png")

    def __init__(self, root: PathLike, variations: Sequence[str] = ()) -> None:
        self.variations = tuple(variations)
        super().__init__(root)

    def _scan(self) -> List[PairRecord]:
        recs = []
        for left in sorted_glob(os.path.join(self.root, "Scene*", "*", "frames", "rgb", "Camera_0", "rgb_*.jpg")):
            frames = os.path.dirname(os.path.dirname(os.path.dirname(left)))
            if self.variations and os.path.basename(os.path.dirname(frames)) not in self.variations:
                continue
            idx = os.path.basename(left)[4:-4]
            recs.append(PairRecord(os.path.relpath(left, self.root), left,
                                   os.path.join(frames, "rgb", "Camera_1", f"rgb_{idx}.jpg"),
                                   os.path.join(frames, "depth", "Camera_0", f"depth_{idx}.png")))
        return recs

    def _load_gt(self, rec: PairRecord) -> Dict[str, np.ndarray]:
        d, v = enc.read_vkitti2_disparity(rec.disp)
        return {"disp": d, "valid": v}
