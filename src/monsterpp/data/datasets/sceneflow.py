"""Scene Flow (Freiburg): FlyingThings3D, Monkaa, Driving.

Two on-disk layouts are accepted (benchmarks.md A):

* **Freiburg** (as downloaded): ``<root>/FlyingThings3D/frames_finalpass/{TRAIN,TEST}/{A,B,C}/NNNN/{left,right}/*.png``,
  ``<root>/Monkaa/frames_finalpass/<scene>/{left,right}``,
  ``<root>/Driving/frames_finalpass/<focal>/<dir>/<speed>/{left,right}``, disparities in the same trees
  with ``frames_finalpass`` → ``disparity`` and ``.png`` → ``.pfm``.
* **merged** (what MS++/IGEV glob): one ``<root>/frames_finalpass/TRAIN/`` holding Things (``A/NNNN``,
  two levels), Monkaa (``<scene>``, one level) and Driving (three levels); Things TEST in ``TEST/``.

GT = left-view PFM; valid = finite & d < 512 (MS++ rule for dense data).
"""

from __future__ import annotations

import os
from typing import Dict, Iterable, List, Optional, Sequence, Union

import numpy as np

from monsterpp.io.formats import read_pfm

from .base import PairRecord, PathLike, StereoDataset, dense_valid, sorted_glob

__all__ = ["FlyingThings3D", "Monkaa", "Driving", "SceneFlow", "raft_things_subset"]

_PASSES = ("frames_finalpass", "frames_cleanpass")


def _pass(dstype: str) -> str:
    d = dstype if dstype.startswith("frames_") else f"frames_{dstype}"
    if d not in _PASSES:
        raise ValueError(f"dstype must be one of {_PASSES} (or 'finalpass'/'cleanpass'), got {dstype!r}")
    return d


def _records(root: str, dstype: str, pattern: str) -> List[PairRecord]:
    recs = []
    for left in sorted_glob(os.path.join(root, dstype, pattern, "left", "*.png")):
        rel = os.path.relpath(left, os.path.join(root, dstype))
        right = os.path.join(os.path.dirname(os.path.dirname(left)), "right", os.path.basename(left))
        disp = os.path.join(root, "disparity", os.path.splitext(rel)[0] + ".pfm")
        recs.append(PairRecord(name=rel, left=left, right=right, disp=disp))
    return recs


def raft_things_subset(n_pairs: int, size: int = 400, seed: int = 1000) -> List[int]:
    """Indices (sorted order) of RAFT-Stereo's "standard 400" FlyingThings3D TEST subset.

    RAFT ``_add_things``: ``np.random.seed(1000); set(np.random.permutation(len(left_images))[:400])``
    over the sorted TEST left images; kept pairs keep their sorted order.
    """
    keep = set(np.random.RandomState(seed).permutation(n_pairs)[:size].tolist())
    return [i for i in range(n_pairs) if i in keep]


class _SceneFlowBase(StereoDataset):
    def _load_gt(self, rec: PairRecord) -> Dict[str, np.ndarray]:
        d = read_pfm(rec.disp)
        if d.ndim == 3:  # some PFMs are stored 3-channel; disparity is the first
            d = d[..., 0]
        d = np.ascontiguousarray(d, dtype=np.float32)
        return {"disp": d, "valid": dense_valid(d)}


class FlyingThings3D(_SceneFlowBase):
    """FlyingThings3D, ``split`` TRAIN or TEST.

    ``subset="raft400"`` keeps RAFT-Stereo's 400-pair TEST subset; the default
    keeps all TEST pairs (4370 in the release: MS++/IGEV ``things_test=True``,
    PSMNet ``sceneflow_test.txt``). ``exclude``: a file with one relative name
    per line (e.g. a list made from Freiburg's unused-samples list) or an
    iterable of names like ``TEST/A/0000/left/0006.png`` to drop.
    """

    name = "flyingthings3d"
    layout = ("<root>/frames_finalpass/{TRAIN,TEST}/{A,B,C}/NNNN/{left,right}/NNNN.png\n"
              "<root>/disparity/{TRAIN,TEST}/{A,B,C}/NNNN/left/NNNN.pfm\n"
              "(<root> = the FlyingThings3D folder, or the merged SceneFlow folder)")

    def __init__(self, root: PathLike, split: str = "TRAIN", dstype: str = "finalpass",
                 subset: Optional[str] = None, exclude: Union[None, str, Iterable[str]] = None) -> None:
        if split not in ("TRAIN", "TEST"):
            raise ValueError(f"FlyingThings3D split must be 'TRAIN' or 'TEST', got {split!r}")
        if subset not in (None, "raft400"):
            raise ValueError(f"subset must be None or 'raft400', got {subset!r}")
        self.split, self.dstype, self.subset = split, _pass(dstype), subset
        if isinstance(exclude, str):
            with open(exclude, "r", encoding="utf-8") as f:
                exclude = [ln.strip() for ln in f if ln.strip()]
        self.exclude = set(exclude or ())
        super().__init__(root)

    def _scan(self) -> List[PairRecord]:
        recs = _records(self.root, self.dstype, os.path.join(self.split, "*", "*"))
        if self.subset == "raft400":
            recs = [recs[i] for i in raft_things_subset(len(recs))]
        return [r for r in recs if r.name not in self.exclude]


class Monkaa(_SceneFlowBase):
    """Monkaa (train only). Freiburg ``frames_*/<scene>/left`` or merged ``frames_*/TRAIN/<scene>/left``."""

    name = "monkaa"
    layout = ("<root>/frames_finalpass/<scene>/{left,right}/NNNN.png and <root>/disparity/<scene>/left/NNNN.pfm\n"
              "(or the merged tree: frames_finalpass/TRAIN/<scene>/left)")

    def __init__(self, root: PathLike, dstype: str = "finalpass") -> None:
        self.dstype = _pass(dstype)
        super().__init__(root)

    def _scan(self) -> List[PairRecord]:
        merged = os.path.isdir(os.path.join(self.root, self.dstype, "TRAIN"))
        return _records(self.root, self.dstype, os.path.join("TRAIN", "*") if merged else "*")


class Driving(_SceneFlowBase):
    """Driving (train only): ``frames_*/<focal>/<direction>/<speed>/left`` (+ ``TRAIN/`` when merged)."""

    name = "driving"
    layout = ("<root>/frames_finalpass/{15mm,35mm}_focallength/scene_{forwards,backwards}/{fast,slow}/{left,right}/NNNN.png\n"
              "<root>/disparity/<same>/left/NNNN.pfm (or the merged tree under frames_finalpass/TRAIN/)")

    def __init__(self, root: PathLike, dstype: str = "finalpass") -> None:
        self.dstype = _pass(dstype)
        super().__init__(root)

    def _scan(self) -> List[PairRecord]:
        merged = os.path.isdir(os.path.join(self.root, self.dstype, "TRAIN"))
        pat = os.path.join(*(["TRAIN"] if merged else []), "*", "*", "*")
        return _records(self.root, self.dstype, pat)


class SceneFlow(_SceneFlowBase):
    """The SceneFlow training (or Things TEST) set over either layout.

    ``split="TRAIN"``: Things TRAIN + Monkaa + Driving. ``split="TEST"``: Things
    TEST only (MS++ ``things_test=True``; ``subset="raft400"`` for RAFT's subset).
    ``parts`` selects among ``("things", "monkaa", "driving")``.
    """

    name = "sceneflow"
    layout = ("either <root>/{FlyingThings3D,Monkaa,Driving}/{frames_finalpass,disparity}/... (Freiburg download)\n"
              "or the merged tree <root>/{frames_finalpass,disparity}/{TRAIN,TEST}/... (MS++/IGEV)")

    def __init__(self, root: PathLike, split: str = "TRAIN", dstype: str = "finalpass",
                 subset: Optional[str] = None, parts: Sequence[str] = ("things", "monkaa", "driving"),
                 exclude: Union[None, str, Iterable[str]] = None) -> None:
        if split not in ("TRAIN", "TEST"):
            raise ValueError(f"SceneFlow split must be 'TRAIN' or 'TEST', got {split!r}")
        self.split, self.dstype, self.subset, self.exclude = split, _pass(dstype), subset, exclude
        self.parts = tuple(parts) if split == "TRAIN" else ("things",)
        super().__init__(root)

    def _scan(self) -> List[PairRecord]:
        freiburg = os.path.isdir(os.path.join(self.root, "FlyingThings3D"))
        recs: List[PairRecord] = []
        build = {
            "things": lambda r: FlyingThings3D(r, self.split, self.dstype, self.subset, self.exclude),
            "monkaa": lambda r: Monkaa(r, self.dstype),
            "driving": lambda r: Driving(r, self.dstype),
        }
        folders = {"things": "FlyingThings3D", "monkaa": "Monkaa", "driving": "Driving"}
        for part in self.parts:
            sub = os.path.join(self.root, folders[part]) if freiburg else self.root
            if not os.path.isdir(os.path.join(sub, self.dstype)):
                continue  # a part that is not downloaded; an empty total still raises
            try:
                ds = build[part](sub)
            except FileNotFoundError:
                continue
            prefix = f"{folders[part]}/" if freiburg else ""
            recs += [PairRecord(prefix + r.name, r.left, r.right, r.disp, r.extra) for r in ds.records]
        return recs
