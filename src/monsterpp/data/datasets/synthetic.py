"""The Basic Training Set of MonSter++ beyond Scene Flow (paper §IV; benchmarks.md A).

FSD (FoundationStereo), CREStereo, TartanAir, Sintel stereo, FallingThings,
InStereo2K, each over the layout MS++ globs. Dense datasets without a mask
get ``valid = finite & |d| < 512`` (MS++); sparse ones use their own rule.
"""

from __future__ import annotations

import os
from typing import Dict, List, Sequence

import numpy as np

from monsterpp.io import encodings as enc

from .base import PairRecord, PathLike, StereoDataset, dense_valid, same_shape, sorted_glob

__all__ = ["FSD", "CREStereo", "TartanAir", "SintelStereo", "FallingThings", "InStereo2K"]


class FSD(StereoDataset):
    """FoundationStereo dataset: RGB-encoded disparity, base 255
    (:func:`~monsterpp.io.encodings.decode_fsd_disparity`)."""

    name = "fsd"
    layout = ("<root>/<part>/<scene>/dataset/data/left/rgb/NAME.jpg, right/rgb/NAME.jpg,\n"
              "<root>/<part>/<scene>/dataset/data/left/disparity/NAME.png (RGB: (R*255^2+G*255+B)/1000)")

    def _scan(self) -> List[PairRecord]:
        recs = []
        for left in sorted_glob(os.path.join(self.root, "*", "*", "dataset", "data", "left", "rgb", "*.jpg")):
            data = os.path.dirname(os.path.dirname(os.path.dirname(left)))
            stem = os.path.splitext(os.path.basename(left))[0]
            recs.append(PairRecord(os.path.relpath(left, self.root), left,
                                   os.path.join(data, "right", "rgb", os.path.basename(left)),
                                   os.path.join(data, "left", "disparity", stem + ".png")))
        return recs

    def _load_gt(self, rec: PairRecord) -> Dict[str, np.ndarray]:
        d = enc.read_fsd_disparity(rec.disp)
        return {"disp": d, "valid": dense_valid(d)}


class CREStereo(StereoDataset):
    """CREStereo synthetic: ``*_left.jpg``, ``*_right.jpg``, ``*_left.disp.png`` (uint16 / 32).

    ``mask_zeros=True`` follows the official loader (valid d > 0); the default
    follows MS++, which keeps zeros valid.
    """

    name = "crestereo"
    layout = "<root>/<subset>/NAME_left.jpg, NAME_right.jpg, NAME_left.disp.png (uint16 = d*32)"

    def __init__(self, root: PathLike, mask_zeros: bool = False) -> None:
        self.mask_zeros = mask_zeros
        super().__init__(root)

    def _scan(self) -> List[PairRecord]:
        recs = []
        for left in sorted_glob(os.path.join(self.root, "*", "*_left.jpg")):
            base = left[: -len("_left.jpg")]
            recs.append(PairRecord(os.path.relpath(base, self.root), left, base + "_right.jpg", base + "_left.disp.png"))
        return recs

    def _load_gt(self, rec: PairRecord) -> Dict[str, np.ndarray]:
        d = enc.read_crestereo_disparity(rec.disp)
        valid = dense_valid(d) & ((d > 0) if self.mask_zeros else True)
        return {"disp": d, "valid": valid}


class TartanAir(StereoDataset):
    """TartanAir: ``depth_left/*.npy`` in metres → d = 320·0.25 / depth (fx 320, B 0.25 m)."""

    name = "tartanair"
    layout = ("<root>/<env>/<Easy|Hard>/<P000>/image_left/NNNNNN_left.png, image_right/NNNNNN_right.png,\n"
              "<root>/<env>/<Easy|Hard>/<P000>/depth_left/NNNNNN_left_depth.npy")

    def _scan(self) -> List[PairRecord]:
        recs = []
        for left in sorted_glob(os.path.join(self.root, "*", "*", "*", "image_left", "*.png")):
            seq = os.path.dirname(os.path.dirname(left))
            stem = os.path.splitext(os.path.basename(left))[0]          # NNNNNN_left
            right = os.path.join(seq, "image_right", stem.replace("_left", "_right") + ".png")
            depth = os.path.join(seq, "depth_left", stem + "_depth.npy")
            recs.append(PairRecord(os.path.relpath(left, self.root), left, right, depth))
        return recs

    def _load_gt(self, rec: PairRecord) -> Dict[str, np.ndarray]:
        d, ok = enc.read_tartanair_disparity(rec.disp)
        return {"disp": d, "valid": ok & dense_valid(d)}


class SintelStereo(StereoDataset):
    """MPI Sintel stereo training: clean and/or final passes; valid = ``occlusions == 0`` & d > 0.

    The occlusion mask also gives ``occ`` (occluded) and ``nocc``.
    """

    name = "sintel"
    sparse = True
    layout = ("<root>/training/{clean,final}_left/<scene>/frame_NNNN.png, {clean,final}_right/<scene>/...,\n"
              "<root>/training/disparities/<scene>/frame_NNNN.png (RGB: 4R + G/2^6 + B/2^14),\n"
              "<root>/training/occlusions/<scene>/frame_NNNN.png")

    def __init__(self, root: PathLike, passes: Sequence[str] = ("clean", "final")) -> None:
        bad = [p for p in passes if p not in ("clean", "final")]
        if bad:
            raise ValueError(f"Sintel passes must be among 'clean', 'final', got {bad}")
        self.passes = tuple(passes)
        super().__init__(root)

    def _scan(self) -> List[PairRecord]:
        recs = []
        tr = os.path.join(self.root, "training")
        for p in self.passes:
            for left in sorted_glob(os.path.join(tr, f"{p}_left", "*", "frame_*.png")):
                scene, fn = os.path.basename(os.path.dirname(left)), os.path.basename(left)
                recs.append(PairRecord(f"{p}/{scene}/{fn}", left, os.path.join(tr, f"{p}_right", scene, fn),
                                       os.path.join(tr, "disparities", scene, fn),
                                       {"occlusions": os.path.join(tr, "occlusions", scene, fn)}))
        return recs

    def _load_gt(self, rec: PairRecord) -> Dict[str, np.ndarray]:
        d = enc.read_sintel_disparity(rec.disp)
        occ_png = self._require(rec.extra["occlusions"], "Sintel occlusion mask")
        occ = same_shape("Sintel occlusion PNG", d, enc.read_png_gray8(occ_png, "Sintel occlusion PNG"), occ_png) > 0
        valid = ~occ & (d > 0)
        return {"disp": d, "valid": valid, "nocc": valid.copy(), "occ": occ & (d > 0)}


class FallingThings(StereoDataset):
    """FallingThings (FAT): depth PNG → d = fx·600 / depth, fx from ``_camera_settings.json``."""

    name = "fallingthings"
    layout = ("<root>/{mixed,single}/<scene>[/<sub>]/NNNNNN.left.jpg, NNNNNN.right.jpg, NNNNNN.left.depth.png,\n"
              "and _camera_settings.json in the same folder")

    def _scan(self) -> List[PairRecord]:
        lefts = sorted_glob(os.path.join(self.root, "*", "*", "*left.jpg"))
        lefts += sorted_glob(os.path.join(self.root, "*", "*", "*", "*left.jpg"))
        recs = []
        for left in lefts:
            d = os.path.dirname(left)
            base = left[: -len("left.jpg")]
            recs.append(PairRecord(os.path.relpath(left, self.root), left, base + "right.jpg", base + "left.depth.png",
                                   {"camera_settings": os.path.join(d, "_camera_settings.json")}))
        return recs

    def _load_gt(self, rec: PairRecord) -> Dict[str, np.ndarray]:
        cam = self._require(rec.extra["camera_settings"], "camera settings json")
        d, ok = enc.read_fallingthings_disparity(rec.disp, cam)
        return {"disp": d, "valid": ok & dense_valid(d)}


class InStereo2K(StereoDataset):
    """InStereo2K: ``left_disp.png`` uint16 / 100, valid d > 0; train and test folders."""

    name = "instereo2k"
    sparse = True
    layout = "<root>/train/<part>/<scene>/left.png, right.png, left_disp.png and <root>/test/<scene>/..."

    def _scan(self) -> List[PairRecord]:
        lefts = sorted_glob(os.path.join(self.root, "train", "*", "*", "left.png"))
        lefts += sorted_glob(os.path.join(self.root, "test", "*", "left.png"))
        return [PairRecord(os.path.relpath(os.path.dirname(p), self.root), p,
                           os.path.join(os.path.dirname(p), "right.png"),
                           os.path.join(os.path.dirname(p), "left_disp.png")) for p in lefts]

    def _load_gt(self, rec: PairRecord) -> Dict[str, np.ndarray]:
        d, v = enc.read_instereo2k_disparity(rec.disp)
        return {"disp": d, "valid": v}
