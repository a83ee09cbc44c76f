"""Training and validation data: mixtures from config parts, seeded augmentation, resumable sharding.

Determinism: the augmentation of a sample depends only on ``(seed, epoch, index)`` (its generator is
``numpy.random.default_rng([seed, epoch, index])``), and the order of the samples only on
``(seed, epoch)`` (as :class:`torch.utils.data.DistributedSampler`). So what a process sees does
not depend on the number of data-loader workers, and a run resumed mid-epoch (the sampler skips
the samples already consumed) sees exactly what an uninterrupted run would have seen.
"""

from __future__ import annotations

import logging
import os
import random
from typing import Any, Callable, Dict, Iterator, List, Mapping, Optional, Sequence, Tuple

import numpy as np
import torch
from torch.utils.data import Dataset, DistributedSampler

from .config import ConfigError

log = logging.getLogger("monsterpp.train")

__all__ = ["build_part", "build_train_dataset", "build_val_datasets", "TrainDataset", "ValDataset",
           "ResumableSampler", "to_tensors", "seed_worker", "is_mvs"]


def build_part(spec: Mapping[str, Any], data_root: str) -> Any:
    """Instantiate one mixture part (``{"dataset", "root", "args"}``) over ``data_root/root``."""
    name = str(spec["dataset"]).lower()
    args = dict(spec.get("args") or {})
    if name == "synthetic":
        from monsterpp.data.scenes import SyntheticStereo
        return SyntheticStereo(**args)
    if name == "frames":  # a user's unlabelled frames (monsterpp.train.frames): adaptation
        from .frames import FrameSet
        root = str(spec.get("root") or ".")
        return FrameSet(root if os.path.isabs(root) else os.path.join(data_root, root), **args)
    from monsterpp.data.datasets import DATASETS, build_dataset
    if name not in DATASETS:
        raise ConfigError(f"training part {name!r} is not a known dataset (known: synthetic, frames, "
                          f"{', '.join(sorted(DATASETS))}); remove it from data.train or set "
                          "data.skip_unavailable=true")
    root = spec.get("root") or name
    path = root if os.path.isabs(root) else os.path.join(data_root, root)
    return build_dataset(name, path, **args)


def _parts(specs: Sequence[Mapping[str, Any]], data_root: str, skip_unavailable: bool) -> List[Tuple[Any, int, Any]]:
    out = []
    for spec in specs:
        try:
            ds = build_part(spec, data_root)
        except (ConfigError, FileNotFoundError) as e:
            if skip_unavailable:
                log.info("skipping %r: %s", spec.get("dataset"), str(e).splitlines()[0])
                continue
            raise
        out.append((ds, int(spec.get("repeat", 1)), spec))
    if not out:
        raise ConfigError("data.train has no usable part")
    return out


def to_tensors(s: Mapping[str, Any]) -> Dict[str, Any]:
    """Numpy sample -> tensors: left/right (3, H, W) float32 in [0, 255], disp (1, H, W), valid (H, W); an
    unlabelled sample's pseudo-labels ``proxy`` (1, H, W) (NaN: none).

    MVS samples (with ``images``) -> images (N, 3, H, W) float32 in [0, 255], intrinsics (N, 3, 3),
    poses (N, 4, 4), depth_range (2,), depth (1, H, W) and valid (H, W), all float32."""
    if "images" in s:
        return _mvs_to_tensors(s)
    out: Dict[str, Any] = {
        "left": torch.from_numpy(np.ascontiguousarray(np.asarray(s["left"]).transpose(2, 0, 1), dtype=np.float32)),
        "right": torch.from_numpy(np.ascontiguousarray(np.asarray(s["right"]).transpose(2, 0, 1), dtype=np.float32)),
    }
    if "disp" in s:
        out["disp"] = torch.from_numpy(np.ascontiguousarray(s["disp"], dtype=np.float32))[None]
        valid = s.get("valid")
        valid = np.isfinite(s["disp"]) if valid is None else valid
        out["valid"] = torch.from_numpy(np.ascontiguousarray(valid, dtype=np.float32))
    if "proxy" in s:
        out["proxy"] = torch.from_numpy(np.ascontiguousarray(s["proxy"], dtype=np.float32))[None]
    return out


def _mvs_to_tensors(s: Mapping[str, Any]) -> Dict[str, Any]:
    f32 = lambda a: torch.from_numpy(np.ascontiguousarray(a, dtype=np.float32))  # noqa: E731
    out: Dict[str, Any] = {"images": f32(np.asarray(s["images"]).transpose(0, 3, 1, 2)),
                           "intrinsics": f32(s["intrinsics"]), "poses": f32(s["poses"]),
                           "depth_range": f32(s["depth_range"])}
    if "depth" in s:
        depth = np.asarray(s["depth"], np.float32)
        valid = s.get("valid")
        valid = (np.isfinite(depth) & (depth > 0)) if valid is None else np.asarray(valid, bool) & (depth > 0)
        out["depth"] = f32(np.where(valid, depth, 0.0))[None]
        out["valid"] = f32(valid)
    return out


def is_mvs(cfg: Mapping[str, Any]) -> bool:
    """Whether the run trains an MVS model (its samples and augmentation are multi-view)."""
    from monsterpp.weights.catalogue import model_config
    try:
        return model_config(str(cfg["model"]["name"])).variant == "mvs"
    except ValueError:
        return False


class TrainDataset(Dataset):
    """A mixture of ``(dataset, repeat)`` parts with a per-part augmentor.

    Indexed by ``(index, epoch)`` pairs (what :class:`ResumableSampler` yields); the sample's
    augmentation generator is seeded with ``[seed, epoch, index]``.
    """

    def __init__(self, parts: Sequence[Tuple[Any, int]], augmentors: Sequence[Optional[Callable]], seed: int = 0) -> None:
        if len(parts) != len(augmentors):
            raise ValueError("need one augmentor (or None) per part")
        self.parts = [(ds, int(k)) for ds, k in parts]
        self.augmentors = list(augmentors)
        self.seed = int(seed)
        self.ends: List[int] = []
        total = 0
        for ds, k in self.parts:
            total += len(ds) * k
            self.ends.append(total)
        if total == 0:
            raise ConfigError("the training mixture is empty")
        unlabelled = [bool(getattr(ds, "unlabelled", False)) for ds, _ in self.parts]
        # labelled and unlabelled parts in one mixture (adaptation with rehearsal): every sample gets both
        # kinds of target, empty where it has none, so that any two samples collate into one batch
        self.mixed = any(unlabelled) and not all(unlabelled)

    def __len__(self) -> int:
        return self.ends[-1]

    def locate(self, index: int) -> Tuple[int, int]:
        import bisect
        part = bisect.bisect_right(self.ends, index)
        start = self.ends[part - 1] if part else 0
        return part, (index - start) % len(self.parts[part][0])

    def __getitem__(self, key: Any) -> Dict[str, Any]:
        index, epoch = key if isinstance(key, tuple) else (key, 0)
        index = int(index)
        if not 0 <= index < len(self):
            raise IndexError(f"index {index} out of range for {len(self)} samples")
        part, local = self.locate(index)
        sample = self.parts[part][0][local]
        aug = self.augmentors[part]
        if aug is not None:
            sample = aug(sample, np.random.default_rng([self.seed, int(epoch), index]))
        out = to_tensors(sample)
        if self.mixed:
            _fill_targets(out)
        out["index"] = index
        return out


def _fill_targets(out: Dict[str, Any]) -> None:
    """A stereo sample of a mixed mixture: no ground truth -> ``disp`` 0 with ``valid`` 0 everywhere; no
    pseudo-labels -> ``proxy`` NaN everywhere."""
    h, w = out["left"].shape[-2:]
    if "disp" not in out:
        out["disp"] = torch.zeros(1, h, w)
        out["valid"] = torch.zeros(h, w)
    if "proxy" not in out:
        out["proxy"] = torch.full((1, h, w), float("nan"))


class ValDataset(Dataset):
    """Full-size, un-augmented samples of one dataset (``max_samples`` > 0 keeps the first ones)."""

    def __init__(self, dataset: Any, name: str, threshold: float = 3.0, max_disp: Optional[float] = None,
                 max_samples: int = 0) -> None:
        self.dataset, self.name, self.threshold, self.max_disp = dataset, name, float(threshold), max_disp
        n = len(dataset)
        self.n = min(n, int(max_samples)) if max_samples else n

    def __len__(self) -> int:
        return self.n

    def __getitem__(self, index: int) -> Dict[str, Any]:
        s = self.dataset[index]
        out = to_tensors(s)
        for k in ("nocc",):
            if k in s:
                out[k] = torch.from_numpy(np.ascontiguousarray(s[k], dtype=np.float32))
        return out


class ResumableSampler(DistributedSampler):
    """:class:`DistributedSampler` (same shuffling: ``randperm`` seeded with ``seed + epoch``; same
    sharding) that yields ``(index, epoch)`` and can start part-way into an epoch."""

    def __init__(self, dataset: Dataset, num_replicas: int = 1, rank: int = 0, shuffle: bool = True,
                 seed: int = 0, drop_last: bool = False) -> None:
        super().__init__(dataset, num_replicas=num_replicas, rank=rank, shuffle=shuffle, seed=seed,
                         drop_last=drop_last)
        self.start = 0

    def set_start(self, start: int) -> None:
        """Skip the first ``start`` samples of this rank's shard in the current epoch."""
        self.start = int(start)

    def __iter__(self) -> Iterator[Tuple[int, int]]:  # type: ignore[override]
        indices = list(super().__iter__())[self.start:]
        return iter([(int(i), self.epoch) for i in indices])

    def __len__(self) -> int:
        return max(0, self.num_samples - self.start)


def seed_worker(worker_id: int) -> None:
    """DataLoader ``worker_init_fn``: seeds Python and NumPy from the worker's torch seed (which the
    loader derives from its seeded generator), so any global randomness in datasets is reproducible."""
    s = torch.initial_seed() % 2**32
    random.seed(s)
    np.random.seed(s)


def _augmentor(cfg: Mapping[str, Any], sparse: bool) -> Optional[Callable]:
    if is_mvs(cfg):
        from monsterpp.data.mvs_augment import build_mvs_augmentor
        return build_mvs_augmentor(cfg["augment"])
    aug = dict(cfg["augment"])
    aug.pop("mvs_color", None)
    if not aug.pop("enabled", True):
        return _CenterCrop(aug["crop_size"])
    from monsterpp.data.augment import build_augmentor
    return build_augmentor(aug, sparse=sparse)


class _CenterCrop:
    """Augmentation off: crop (or zero-pad) to ``crop_size`` around the centre, nothing random."""

    def __init__(self, crop_size: Sequence[int]) -> None:
        self.h, self.w = int(crop_size[0]), int(crop_size[1])

    def __call__(self, s: Dict[str, Any], rng: Any = None) -> Dict[str, Any]:
        h, w = np.asarray(s["left"]).shape[:2]
        out = dict(s)
        y0, x0 = max(0, (h - self.h) // 2), max(0, (w - self.w) // 2)
        for k, v in s.items():
            if isinstance(v, np.ndarray) and v.shape[:2] == (h, w):
                v = v[y0:y0 + self.h, x0:x0 + self.w]
                ph, pw = self.h - v.shape[0], self.w - v.shape[1]
                if ph or pw:
                    v = np.pad(v, [(0, ph), (0, pw)] + [(0, 0)] * (v.ndim - 2))
                out[k] = np.ascontiguousarray(v)
        return out


def build_train_dataset(cfg: Mapping[str, Any]) -> TrainDataset:
    """The training mixture of ``cfg["data"]["train"]`` with one augmentor per part (sparse or dense as
    the part's dataset is, unless the part sets ``sparse``)."""
    data = cfg["data"]
    parts = _parts(data["train"], data["root"], bool(data.get("skip_unavailable", False)))
    augs = []
    for ds, _, spec in parts:
        if hasattr(ds, "augmentor"):  # data with its own augmentation (unlabelled frames: a crop only)
            augs.append(ds.augmentor(cfg["augment"]) if cfg["augment"].get("enabled", True) else None)
            continue
        sparse = spec.get("sparse")
        sparse = bool(getattr(ds, "sparse", False)) if sparse is None else bool(sparse)
        augs.append(_augmentor(cfg, sparse))
    return TrainDataset([(ds, k) for ds, k, _ in parts], augs, seed=int(cfg["train"]["seed"]))


def build_val_datasets(cfg: Mapping[str, Any]) -> List[ValDataset]:
    out = []
    for spec in cfg["val"]["datasets"]:
        ds = build_part(spec, cfg["data"]["root"])
        out.append(ValDataset(ds, spec.get("name") or spec["dataset"], spec.get("threshold", 3.0),
                              spec.get("max_disp"), int(spec.get("max_samples") or 0)))
    return out
