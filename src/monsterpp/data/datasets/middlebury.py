"""Middlebury stereo: MiddEval3 (v3 benchmark), 2014 / 2021 scenes, 2005 / 2006 scenes.

Decodings (benchmarks.md A, D): PFM disparity with ``+inf`` = unknown (stored
as 0 with ``valid = False`` in samples); MiddEval3 ``mask0nocc.png``: 255 =
non-occluded, 128 = occluded, 0 = unknown (SDK ``computemask.cpp``); 2005/2006
``disp1.png`` raw 8-bit values with 0 = unknown. ``calib.txt`` is parsed into
``meta["calib"]`` (:class:`~monsterpp.io.calib.MiddleburyCalib`).
"""

from __future__ import annotations

import os
from typing import Dict, List, Sequence

import numpy as np

from monsterpp.io.calib import read_middlebury_calib
from monsterpp.io.encodings import read_middlebury_legacy_disparity, read_png_gray8
from monsterpp.io.formats import read_pfm

from .base import PairRecord, PathLike, StereoDataset, same_shape, sorted_glob

__all__ = ["MiddEval3", "Middlebury2014", "Middlebury2021", "MiddleburyLegacy"]


def _pfm_gt(path: str) -> Dict[str, np.ndarray]:
    d = read_pfm(path)
    valid = np.isfinite(d) & (d > 0)
    return {"disp": np.where(valid, d, 0.0).astype(np.float32), "valid": valid}


def _masks(out: Dict[str, np.ndarray], mask_png: str, what: str) -> None:
    m = same_shape(what, out["valid"], read_png_gray8(mask_png, what), mask_png)
    out["nocc"] = (m == 255) & out["valid"]
    out["occ"] = (m == 128) & out["valid"]


class MiddEval3(StereoDataset):
    """MiddEval3 ``training{F,H,Q}`` / ``test{F,H,Q}``.

    ``valid`` = finite GT; with ``nocc_only=True`` it is ``mask0nocc == 255``
    (what the MS++ loader trains on). ``meta["calib"]`` holds ``ndisp``/``isint``
    needed by the official scoring. ``gt_resolution="F"`` pairs H/Q images with
    the *full-size* GT of ``trainingF`` (the official scoring is at full
    resolution: :class:`~monsterpp.eval.metrics.MiddleburyAccumulator`); sample
    ``disp``/masks then have the F shape, not the image shape.
    """

    name = "middeval3"
    sparse = True
    layout = ("<root>/training{F,H,Q}/<scene>/im0.png, im1.png, calib.txt, disp0GT.pfm, mask0nocc.png\n"
              "<root>/test{F,H,Q}/<scene>/im0.png, im1.png, calib.txt   (<root> = the MiddEval3 folder)")

    def __init__(self, root: PathLike, split: str = "training", resolution: str = "H",
                 nocc_only: bool = False, gt_resolution: str = "same") -> None:
        if split not in ("training", "test"):
            raise ValueError(f"MiddEval3 split must be 'training' or 'test', got {split!r}")
        if resolution not in ("F", "H", "Q"):
            raise ValueError(f"MiddEval3 resolution must be 'F', 'H' or 'Q', got {resolution!r}")
        if gt_resolution not in ("same", "F"):
            raise ValueError(f"gt_resolution must be 'same' or 'F', got {gt_resolution!r}")
        if os.path.isdir(os.path.join(os.fspath(root), "MiddEval3")):
            root = os.path.join(os.fspath(root), "MiddEval3")  # accept the folder above, too
        self.split, self.resolution, self.nocc_only, self.gt_resolution = split, resolution, nocc_only, gt_resolution
        super().__init__(root)

    @property
    def scale(self) -> int:
        """Image width factor between F and this resolution (1, 2, 4)."""
        return {"F": 1, "H": 2, "Q": 4}[self.resolution]

    def _scan(self) -> List[PairRecord]:
        recs = []
        gt_res = self.resolution if self.gt_resolution == "same" else "F"
        for left in sorted_glob(os.path.join(self.root, f"{self.split}{self.resolution}", "*", "im0.png")):
            d = os.path.dirname(left)
            scene = os.path.basename(d)
            rec = PairRecord(scene, left, os.path.join(d, "im1.png"))
            if os.path.isfile(os.path.join(d, "calib.txt")):
                rec.extra["calib"] = os.path.join(d, "calib.txt")
            if self.split == "training":
                g = os.path.join(self.root, f"training{gt_res}", scene)
                rec.disp = os.path.join(g, "disp0GT.pfm")
                rec.extra["mask0nocc"] = os.path.join(g, "mask0nocc.png")
            recs.append(rec)
        return recs

    def _load_gt(self, rec: PairRecord) -> Dict[str, np.ndarray]:
        d = read_pfm(rec.disp)
        valid = np.isfinite(d)
        out = {"disp": np.where(valid, d, 0.0).astype(np.float32), "valid": valid}
        _masks(out, self._require(rec.extra["mask0nocc"], "mask0nocc.png"), "MiddEval3 mask0nocc.png")
        if self.nocc_only:
            out["valid"] = out["nocc"].copy()
        meta = {"scale": 1 if self.gt_same_size else self.scale}
        if "calib" in rec.extra:
            meta["calib"] = read_middlebury_calib(rec.extra["calib"])
        out["meta"] = meta
        return out

    @property
    def gt_same_size(self) -> bool:  # type: ignore[override]
        return self.gt_resolution == "same" or self.resolution == "F"


class Middlebury2014(StereoDataset):
    """Middlebury 2014 scenes: ``<root>/<scene>/im0.png``, right ``im1``/``im1E``/``im1L``, GT ``disp0.pfm``.

    valid = finite & d > 0 (MS++ uses d > 0 alone, so +inf would pass it; its
    loss cap then removes it: benchmarks.md A). ``mask0nocc.png`` is used when present.
    """

    name = "middlebury2014"
    sparse = True
    layout = "<root>/<scene>/im0.png, im1.png (im1E.png, im1L.png), disp0.pfm, calib.txt"

    def __init__(self, root: PathLike, rights: Sequence[str] = ("im1",)) -> None:
        bad = [r for r in rights if r not in ("im1", "im1E", "im1L")]
        if bad:
            raise ValueError(f"Middlebury2014 rights must be among im1, im1E, im1L, got {bad}")
        self.rights = tuple(rights)
        super().__init__(root)

    _scenes_dir = ""  # sub-folder of root holding the scene folders

    def _scan(self) -> List[PairRecord]:
        recs = []
        for left in sorted_glob(os.path.join(self.root, self._scenes_dir, "*", "im0.png")):
            d = os.path.dirname(left)
            for r in self.rights:
                rec = PairRecord(f"{os.path.basename(d)}/{r}", left, os.path.join(d, f"{r}.png"),
                                 os.path.join(d, "disp0.pfm"))
                for k, fn in (("calib", "calib.txt"), ("mask0nocc", "mask0nocc.png")):
                    if os.path.isfile(os.path.join(d, fn)):
                        rec.extra[k] = os.path.join(d, fn)
                recs.append(rec)
        return recs

    def _load_gt(self, rec: PairRecord) -> Dict[str, np.ndarray]:
        out = _pfm_gt(rec.disp)
        if "mask0nocc" in rec.extra:
            _masks(out, rec.extra["mask0nocc"], "Middlebury mask0nocc.png")
        if "calib" in rec.extra:
            out["meta"] = {"calib": read_middlebury_calib(rec.extra["calib"])}
        return out


class Middlebury2021(Middlebury2014):
    """Middlebury 2021 mobile scenes: ``<root>/data/<scene>/im0.png, im1.png, disp0.pfm`` (ambient/ views not used)."""

    name = "middlebury2021"
    layout = "<root>/data/<scene>/im0.png, im1.png, disp0.pfm, calib.txt"

    _scenes_dir = "data"

    def __init__(self, root: PathLike) -> None:
        super().__init__(root, ("im1",))


class MiddleburyLegacy(StereoDataset):
    """Middlebury 2005 / 2006: ``<root>/<scene>/view1.png`` (left), ``view5.png`` (right), GT ``disp1.png``.

    With ``illuminations=True`` every ``Illum{1,2,3}/Exp{0,1,2}/view1.png`` pair is added too.
    """

    name = "middlebury_legacy"
    sparse = True
    layout = "<root>/<scene>/view1.png, view5.png, disp1.png [, Illum{1,2,3}/Exp{0,1,2}/view{1,5}.png]"

    def __init__(self, root: PathLike, illuminations: bool = False) -> None:
        self.illuminations = illuminations
        super().__init__(root)

    def _scan(self) -> List[PairRecord]:
        recs = []
        for disp in sorted_glob(os.path.join(self.root, "*", "disp1.png")):
            d = os.path.dirname(disp)
            lefts = [os.path.join(d, "view1.png")]
            if self.illuminations:
                lefts += sorted_glob(os.path.join(d, "Illum*", "Exp*", "view1.png"))
            for left in lefts:
                if os.path.isfile(left):
                    name = os.path.relpath(os.path.dirname(left), self.root)
                    recs.append(PairRecord(name, left, os.path.join(os.path.dirname(left), "view5.png"), disp))
        return recs

    def _load_gt(self, rec: PairRecord) -> Dict[str, np.ndarray]:
        d, v = read_middlebury_legacy_disparity(rec.disp)
        return {"disp": d, "valid": v}
