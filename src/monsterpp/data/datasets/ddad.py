"""DDAD in the per-frame extracted layout AFNet reads (``../shared/reference/mvs.md`` 1a).

Layout::

    <root>/{train,val}/<timestamp>_<CAMERA_XX>.npz     rgb (H, W, 3) uint8 BGR, depth (H, W) float (0 = none),
                                                       pose (4, 4) camera-to-world, intrinsics (3, 3)
    <root>/DDAD_video.json (or --split-file)           {"train": [...], "val": [...]}, entries
                                                       {"timestamp", "timestamp_back", "timestamp_forward", "Camera"}

AFNet's extraction script and its json are not public (AFNet issue #2; the json is on OneDrive
only); :mod:`.ddad_dgp` writes this layout from the released DGP scenes. Without a json, the
samples are built from the files: per camera, frames in timestamp order, the previous and next
frame as sources, where the gap to them is at most 1.5x the camera's median gap (so the last frame
of one scene is not paired with the first of the next); this is almost surely what the json holds
(t-1 / t+1 at 10 Hz), but unverified.

Views: reference ``t``, then ``t_back``, ``t_forward`` (AFNet's 3 frames); all six ring cameras
(``CAMERA_01, 05, 06, 07, 08, 09``) unless ``cameras`` restricts them (AFNet's evaluation applies no
filter; MonSter++ "evaluate[s] all ring cameras").

Two options where the protocol is ambiguous (mvs.md 1a, 8):

* ``crop``: ``"center"`` (default) = AFNet's released evaluation, the central 448x768 (rows
  384-832, cols 584-1352 of 1216x1936); ``"full"`` = 1216x1920 (columns 8-1928, what AFNet's
  ``DDAD_forward`` and its ``eval_height/width`` describe); ``"none"`` = native 1216x1936 (not a
  multiple of 32: for training crops, see :func:`ddad_train_crop`). The centre crop is the default
  because it is what the released code evaluates, and the AbsRel AFNet reports in its paper and
  in its README agree (0.088), which a different crop would hardly give.
* ``focal_norm``: ``None`` (default) keeps metres; a number ``F`` (AFNet: 1060) divides depth and
  pose translations by ``s = fx / F``, so the network works in a "virtual fx = F" space and the 1-80
  caps apply to scaled depth (AFNet's code, evaluation included). Off by default because the
  paper's DDAD numbers look metric: for AFNet the MonSter++ table gives SqRel 1.41 / RMSE 7.23 while
  AFNet's README (its code, with the normalisation) gives 0.979 / 4.60 at the same AbsRel 0.088 -
  exactly the pattern of a depth rescaling, which leaves AbsRel unchanged. ``meta["depth_scale"]`` is
  ``s`` (1 when off), so predictions can be mapped back to metres.
"""

from __future__ import annotations

import json
import os
import re
from collections import defaultdict
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np

from .base import DatasetLayoutError, PathLike, Sample
from .mvs_base import MVSDataset, MVSRecord, crop_views

__all__ = ["DDAD", "DDAD_CAMERAS", "ddad_train_crop", "read_ddad_npz"]

DDAD_CAMERAS = ("CAMERA_01", "CAMERA_05", "CAMERA_06", "CAMERA_07", "CAMERA_08", "CAMERA_09")
_NPZ = re.compile(r"^(\d+)_(CAMERA_\d+)\.npz$")
_CROPS = {"center": (448, 768), "full": (1216, 1920)}


def read_ddad_npz(path: str) -> Dict[str, np.ndarray]:
    """One extracted frame: ``rgb`` converted to RGB, ``depth`` float32, ``pose`` and ``intrinsics`` float64."""
    try:
        with np.load(path) as z:
            missing = [k for k in ("rgb", "depth", "pose", "intrinsics") if k not in z.files]
            if missing:
                raise DatasetLayoutError(f"ddad: {path} lacks {', '.join(missing)} (has {', '.join(z.files)}); "
                                         "expected rgb, depth, pose, intrinsics")
            rgb, depth = np.asarray(z["rgb"]), np.asarray(z["depth"], np.float32)
            pose, K = np.asarray(z["pose"], np.float64), np.asarray(z["intrinsics"], np.float64)
    except (OSError, ValueError) as e:
        raise DatasetLayoutError(f"ddad: cannot read {path}: {e}") from None
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise DatasetLayoutError(f"ddad: {path}: rgb is {rgb.dtype} {rgb.shape}, expected uint8 (H, W, 3)")
    if depth.shape != rgb.shape[:2] or pose.shape != (4, 4) or K.shape not in ((3, 3), (4, 4)):
        raise DatasetLayoutError(f"ddad: {path}: depth {depth.shape}, pose {pose.shape}, intrinsics {K.shape} do "
                                 f"not fit an image of {rgb.shape[:2]}")
    return {"rgb": rgb[:, :, ::-1], "depth": depth, "pose": pose, "intrinsics": K[:3, :3]}


class DDAD(MVSDataset):
    """DDAD frames with their previous and next frame (module docstring for the layout and options)."""

    name = "ddad"
    layout = ("<root>/{train,val}/<timestamp>_<CAMERA_XX>.npz (rgb BGR, depth, pose camera-to-world, intrinsics)\n"
              "<root>/DDAD_video.json (optional; AFNet's split: {'val': [{'timestamp', 'timestamp_back', "
              "'timestamp_forward', 'Camera'}, ...]})")
    depth_range = (1.0, 80.0)

    def __init__(self, root: PathLike, split: str = "val", split_file: Optional[str] = None,
                 cameras: Optional[Sequence[str]] = None, crop: str = "center", focal_norm: Optional[float] = None,
                 crop_size: Optional[Tuple[int, int]] = None) -> None:
        if split not in ("train", "val"):
            raise ValueError(f"ddad split must be 'train' or 'val' (the test split has no public depth), got {split!r}")
        if crop not in ("center", "full", "none"):
            raise ValueError(f"ddad crop must be 'center' (448x768), 'full' (1216x1920) or 'none', got {crop!r}")
        if focal_norm is not None and not focal_norm > 0:
            raise ValueError(f"ddad focal_norm must be a positive focal length in pixels, got {focal_norm!r}")
        cams = [c.upper() for c in (cameras or DDAD_CAMERAS)]
        bad = [c for c in cams if c not in DDAD_CAMERAS]
        if bad:
            raise ValueError(f"ddad cameras {bad} are not ring cameras; known: {', '.join(DDAD_CAMERAS)}")
        self.split, self.split_file, self.cameras = split, split_file, cams
        self.crop, self.focal_norm = crop, focal_norm
        self.crop_size = tuple(crop_size) if crop_size else _CROPS.get(crop)
        super().__init__(root)

    def _json(self) -> Optional[str]:
        if self.split_file is not None:
            if not os.path.isfile(self.split_file):
                raise DatasetLayoutError(f"ddad: split file {self.split_file} not found")
            return self.split_file
        for cand in (os.path.join(self.root, "DDAD_video.json"), os.path.join(self.root, "data_split", "DDAD_video.json")):
            if os.path.isfile(cand):
                return cand
        return None

    def _scan(self) -> List[MVSRecord]:
        folder = os.path.join(self.root, self.split)
        if not os.path.isdir(folder):
            raise DatasetLayoutError(f"ddad: {folder} does not exist. Expected layout:\n{self.layout}")
        path = self._json()
        triples = self._from_json(path) if path else self._from_files(folder)
        recs = []
        for ts, back, fwd, cam in triples:
            if cam.upper() not in self.cameras:
                continue
            f = lambda t: os.path.join(folder, f"{t}_{cam}.npz")  # noqa: E731
            recs.append(MVSRecord(f"{ts}_{cam}", {"ref": f(ts), "sources": [f(back), f(fwd)], "camera": cam}))
        return recs

    def _from_json(self, path: str) -> List[Tuple[str, str, str, str]]:
        try:
            with open(path, "r", encoding="utf-8") as fh:
                data = json.load(fh)
        except (OSError, ValueError) as e:
            raise DatasetLayoutError(f"ddad: cannot read split file {path}: {e}") from None
        if not isinstance(data, dict) or self.split not in data:
            raise DatasetLayoutError(f"ddad: split file {path} has no '{self.split}' list")
        out = []
        for e in data[self.split]:
            # AFNet drops entries without both neighbours (first / last frame of a scene)
            if not all(k in e for k in ("timestamp", "timestamp_back", "timestamp_forward", "Camera")):
                continue
            out.append((str(e["timestamp"]), str(e["timestamp_back"]), str(e["timestamp_forward"]), str(e["Camera"])))
        return out

    def _from_files(self, folder: str) -> List[Tuple[str, str, str, str]]:
        by_cam: Dict[str, List[int]] = defaultdict(list)
        for fn in os.listdir(folder):
            m = _NPZ.match(fn)
            if m:
                by_cam[m.group(2)].append(int(m.group(1)))
        out = []
        for cam, ts in sorted(by_cam.items()):
            ts.sort()
            if len(ts) < 3:
                continue
            gaps = np.diff(ts)
            limit = 1.5 * float(np.median(gaps))
            for i in range(1, len(ts) - 1):
                if gaps[i - 1] <= limit and gaps[i] <= limit:
                    out.append((str(ts[i]), str(ts[i - 1]), str(ts[i + 1]), cam))
        out.sort(key=lambda t: (int(t[0]), t[3]))
        return out

    def _load(self, rec: MVSRecord) -> Sample:
        paths = [rec.files["ref"]] + list(rec.files["sources"])
        frames = [read_ddad_npz(self._require(p, "frame")) for p in paths]
        h, w = frames[0]["rgb"].shape[:2]
        for p, fr in zip(paths[1:], frames[1:]):
            if fr["rgb"].shape[:2] != (h, w):
                raise DatasetLayoutError(f"ddad: {p} is {fr['rgb'].shape[:2]}, the reference {paths[0]} is {(h, w)}")
        images = np.stack([fr["rgb"] for fr in frames])
        K = np.stack([fr["intrinsics"] for fr in frames])
        poses = np.stack([np.linalg.inv(fr["pose"]) for fr in frames])      # camera-to-world -> world-to-camera
        depth = frames[0]["depth"]
        top = left = 0
        if self.crop != "none":
            ch, cw = self.crop_size
            if ch > h or cw > w:
                raise DatasetLayoutError(f"ddad: crop {ch}x{cw} is larger than the {h}x{w} frame {paths[0]}")
            top, left = (h - ch) // 2, (w - cw) // 2
            images, K = crop_views(images, K, top, left, ch, cw)
            depth = depth[top:top + ch, left:left + cw]
        scale = 1.0
        if self.focal_norm is not None:
            scale = float(K[0, 0, 0]) / float(self.focal_norm)
            depth = depth / scale
            poses[:, :3, 3] /= scale
        meta: Dict[str, Any] = {"camera": rec.files["camera"], "crop": (top, left), "depth_scale": scale}
        return {"images": images, "intrinsics": K, "poses": poses, "depth": depth, "meta": meta}


def ddad_train_crop(sample: Sample, rng: np.random.Generator, size: Tuple[int, int] = (448, 768)) -> Sample:
    """AFNet's random training crop of a full-frame sample (``crop="none"``), same crop for every view.

    The bottom edge ``y1`` is uniform in ``[c - 70, c + 50]`` (``c = (H + h) / 2``) with probability 8/11,
    otherwise uniform in ``[h, H]``; the left edge is uniform in ``[0, W - 6 - w]`` (AFNet's 1930 bound
    on 1936-wide frames). Intrinsics shift with the crop."""
    ch, cw = size
    n, H, W = sample["images"].shape[:3]
    c = (H + ch) // 2
    if rng.integers(0, 11) < 8:
        y1 = int(rng.integers(max(ch, c - 70), min(H, c + 50) + 1))
    else:
        y1 = int(rng.integers(ch, H + 1))
    x1 = int(rng.integers(0, max(0, W - 6 - cw) + 1))
    out = dict(sample)
    out["images"], K = crop_views(sample["images"], sample["intrinsics"], y1 - ch, x1, ch, cw)
    out["intrinsics"] = K.astype(np.float32)
    out["depth"] = sample["depth"][y1 - ch:y1, x1:x1 + cw]
    out["valid"] = out["depth"] > 0
    out["meta"] = dict(sample.get("meta", {}), crop=(y1 - ch, x1))
    return out
