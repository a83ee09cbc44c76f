"""A user's unlabelled recordings as adaptation data: frames sampled from any stream source into a folder,
with their pseudo-labels, split into the frames that train and a held-back share that judges the result.

``collect_frames(source, folder)`` reads a :class:`~monsterpp.stream.sources.Source` (image pairs, a video,
a bag: what ``monsterpp predict`` reads), keeps at most ``max_frames`` pairs spread evenly over it, and
writes for each ``NAME_left.png``, ``NAME_right.png`` and ``NAME_proxy.png`` (the classical matcher's
confident disparities, :meth:`monsterpp.methods.SGBMPredictor.proxies`, as a 16-bit PNG holding
``disparity * 64``, 0 where there is none). Every ``1 / held_share``-th kept pair is held back. The
manifest ``frames.json`` is written last, so a folder without one is incomplete and collected again; one
with a manifest of the same source and settings is reused (a resumed adaptation sees the same frames).

Only the views are read from a source: a frame's ground truth, where a source has any, is never touched.

:class:`FrameSet` serves one split to the trainer (the ``frames`` data part): ``left``, ``right`` uint8
``(H, W, 3)`` and ``proxy`` float32 ``(H, W)`` (NaN: none), cropped at random to ``augment.crop_size`` by
:class:`FrameCrop` (no scaling and no colour changes: the photometric loss compares the views' own pixels).
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence

import numpy as np

from monsterpp.core.errors import InputError
from monsterpp.io.formats import atomic_write, read_image, read_kitti_disparity, write_image, write_kitti_disparity

__all__ = ["FrameSettings", "FrameSet", "FrameCrop", "collect_frames", "as_source", "read_manifest", "MANIFEST",
           "PROXY_SCALE"]

MANIFEST = "frames.json"
FORMAT = "monsterpp-frames"
VERSION = 1
#: ``NAME_proxy.png`` holds ``round(disparity * PROXY_SCALE)`` (16 bits: up to 1023 px, 1/64 px steps)
PROXY_SCALE = 64.0


@dataclass(frozen=True)
class FrameSettings:
    """How frames are chosen and labelled: at most ``max_frames`` pairs, ``held_share`` of them held back,
    views resized by ``scale`` (as ``predict --scale`` would run them), pseudo-labels kept where the
    matcher's left-right confidence reaches ``min_confidence``, searched over ``max_disp`` px (``None``: 192,
    or the model's range when :func:`monsterpp.train.adapt.adapt` collects them)."""

    max_frames: int = 200
    held_share: float = 0.1
    scale: float = 1.0
    min_confidence: float = 0.5
    max_disp: Optional[int] = None

    def check(self) -> "FrameSettings":
        if self.max_frames < 2:
            raise InputError(f"max_frames must be at least 2 (one to train on, one held back), got {self.max_frames}")
        if not 0.0 < self.held_share < 1.0:
            raise InputError(f"held_share must be between 0 and 1, got {self.held_share}")
        if not 0.0 < self.scale <= 4.0:
            raise InputError(f"scale must be within (0, 4], got {self.scale}")
        if not 0.0 <= self.min_confidence <= 1.0:
            raise InputError(f"min_confidence must be within [0, 1], got {self.min_confidence}")
        if self.max_disp is not None and self.max_disp < 16:
            raise InputError(f"max_disp must be at least 16, got {self.max_disp}")
        return self


def _spread(n: int, k: int) -> List[int]:
    """``k`` indices spread evenly over ``range(n)`` (all of them when ``n <= k``)."""
    if n <= k:
        return list(range(n))
    return sorted({int(round(i * (n - 1) / (k - 1))) for i in range(k)})


def _held(count: int, share: float) -> List[bool]:
    """Which of ``count`` kept pairs are held back: every ``round(1 / share)``-th, at least one, never all."""
    step = max(2, int(round(1.0 / share)))
    held = [(i % step) == step - 1 for i in range(count)]
    if count >= 2 and not any(held):
        held[-1] = True
    return held


def read_manifest(folder: str) -> Optional[Dict[str, Any]]:
    """The manifest of a frames folder, or ``None`` when there is none (an incomplete folder)."""
    path = os.path.join(folder, MANIFEST)
    if not os.path.isfile(path):
        return None
    try:
        with open(path, encoding="utf-8") as f:
            manifest = json.load(f)
    except (OSError, ValueError) as e:
        raise InputError(f"cannot read {path}: {e}; remove the folder to collect the frames again") from None
    if manifest.get("format") != FORMAT:
        raise InputError(f"{path} is not a frames manifest of monsterpp (format {manifest.get('format')!r})")
    return manifest


def _resized(image: np.ndarray, scale: float) -> np.ndarray:
    if scale == 1.0:
        return image
    import cv2

    h, w = image.shape[:2]
    size = (max(1, round(w * scale)), max(1, round(h * scale)))
    return cv2.resize(image, size, interpolation=cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR)


def as_source(frames: Any) -> Any:
    """A recorded :class:`~monsterpp.stream.sources.Source` as it is; a list of ``(left, right)`` arrays as
    :class:`~monsterpp.stream.sources.ArrayFrames`. A live source has no end to sample from: refused."""
    from monsterpp.stream.sources import ArrayFrames, Source

    if isinstance(frames, Source):
        if frames.live:
            raise InputError("adaptation from recordings takes a recorded source (pairs, a video, a bag); a live "
                             "source adapts while it streams (Stream(..., adapt=...))")
        return frames
    if isinstance(frames, (list, tuple)):
        return ArrayFrames(frames)
    raise InputError(f"frames must be a stream source (monsterpp.stream.PairFiles, VideoFrames, BagFrames, "
                     f"ArrayFrames) or a list of (left, right) arrays, got {type(frames).__name__}")


def collect_frames(source: Any, folder: str, settings: FrameSettings = FrameSettings(), *, description: str = "",
                   say: Callable[[str], Any] = lambda line: None,
                   progress: Optional[Callable[[int], Any]] = None) -> Dict[str, Any]:
    """Sample ``source`` (:func:`as_source`) into ``folder`` (module docstring); ``description`` names the
    source in the manifest (a reused folder must name the same one). Returns the manifest: ``train`` and
    ``held`` (frame names), ``size`` ``[H, W]``, ``source``, ``settings``, ``proxy_density`` (the share of
    pixels with a pseudo-label), ``skipped`` (pairs that could not be read, with why)."""
    from monsterpp.methods.stereo import SGBMPredictor

    settings = settings.check()
    source = as_source(source)
    description = description or f"{type(source).__name__} of {len(source)} pairs"
    wanted = {"source": description, "settings": asdict(settings)}
    manifest = read_manifest(folder)
    if manifest is not None:
        if {k: manifest.get(k) for k in wanted} != wanted:
            raise InputError(f"{folder} holds the frames of another source or other settings ({manifest.get('source')}, "
                             f"{manifest.get('settings')}); choose another output folder or remove that one")
        say(f"reusing the {len(manifest['train'])} + {len(manifest['held'])} frames in {folder}")
        return manifest
    os.makedirs(folder, exist_ok=True)
    matcher = SGBMPredictor(settings.max_disp or SGBMPredictor.DEFAULT_RANGE)
    names: List[str] = []
    skipped: List[str] = []
    size: Optional[tuple] = None
    density = 0.0
    for frame in source.select(_spread(len(source), settings.max_frames)):
        try:
            if frame.error is not None:
                raise frame.error
            frame.load()
            left, right = np.asarray(frame.left), np.asarray(frame.right)
            if left.shape != right.shape or left.ndim != 3 or left.shape[2] != 3 or left.dtype != np.uint8:
                raise InputError(f"the views are {left.shape} {left.dtype} and {right.shape} {right.dtype}; a pair "
                                 "needs two uint8 RGB images of one size")
        except (InputError, OSError, ValueError) as e:
            skipped.append(f"{frame.where or frame.name}: {' '.join(str(e).split())}")
            say(f"skipping {skipped[-1]}")
            continue
        left, right = _resized(left, settings.scale), _resized(right, settings.scale)
        if size is None:
            size = left.shape[:2]
        elif left.shape[:2] != size:
            skipped.append(f"{frame.where or frame.name}: {left.shape[1]}x{left.shape[0]}, the first pair "
                           f"{size[1]}x{size[0]}: one recording has one size")
            say(f"skipping {skipped[-1]}")
            continue
        name = f"{len(names):06d}"
        proxy, _ = matcher.proxies(left, right, settings.min_confidence)
        write_image(os.path.join(folder, f"{name}_left.png"), left)
        write_image(os.path.join(folder, f"{name}_right.png"), right)
        write_kitti_disparity(os.path.join(folder, f"{name}_proxy.png"), proxy * (PROXY_SCALE / 256.0))
        density += float(np.isfinite(proxy).mean())
        names.append(name)
        if progress is not None:
            progress(1)
    if len(names) < 2:
        raise InputError(f"{description}: {len(names)} readable pair{'s' if len(names) != 1 else ''}; adaptation "
                         "needs at least 2 (one to train on, one held back)"
                         + (f" ({len(skipped)} skipped: {skipped[0]})" if skipped else ""))
    held = _held(len(names), settings.held_share)
    manifest = dict(format=FORMAT, version=VERSION, **wanted, size=list(size or ()),
                    train=[n for n, h in zip(names, held) if not h], held=[n for n, h in zip(names, held) if h],
                    proxy_density=density / len(names), proxy_scale=PROXY_SCALE, skipped=skipped)
    with atomic_write(os.path.join(folder, MANIFEST)) as f:
        f.write((json.dumps(manifest, indent=2) + "\n").encode())
    return manifest


class FrameCrop:
    """A random ``crop_size`` window (the same for both views and the pseudo-labels); a frame smaller than
    the crop in a dimension keeps that dimension whole. Nothing else changes."""

    def __init__(self, crop_size: Sequence[int]) -> None:
        self.h, self.w = int(crop_size[0]), int(crop_size[1])

    def __call__(self, sample: Dict[str, Any], rng: np.random.Generator) -> Dict[str, Any]:
        h, w = sample["left"].shape[:2]
        ch, cw = min(self.h, h), min(self.w, w)
        y0, x0 = int(rng.integers(0, h - ch + 1)), int(rng.integers(0, w - cw + 1))
        return {k: np.ascontiguousarray(v[y0:y0 + ch, x0:x0 + cw]) for k, v in sample.items()}


class FrameSet:
    """One split (``"train"`` or ``"held"``) of a frames folder (module docstring), as a dataset of samples
    ``{"left", "right", "proxy"}``; ``unlabelled`` tells the trainer there is no ``disp``."""

    unlabelled = True
    sparse = True

    def __init__(self, root: str, split: str = "train") -> None:
        manifest = read_manifest(root)
        if manifest is None:
            raise InputError(f"{root} holds no collected frames ({MANIFEST} is missing): collect them with "
                             "monsterpp adapt or monsterpp.train.frames.collect_frames")
        if split not in ("train", "held"):
            raise InputError(f"split must be train or held, got {split!r}")
        self.root, self.split, self.manifest = root, split, manifest
        self.names: List[str] = list(manifest[split])
        self.scale = float(manifest.get("proxy_scale", PROXY_SCALE))

    def __len__(self) -> int:
        return len(self.names)

    def __getitem__(self, index: int) -> Dict[str, Any]:
        name = self.names[index]
        path = os.path.join(self.root, name)
        raw, has = read_kitti_disparity(f"{path}_proxy.png")
        proxy = np.where(has, raw * (256.0 / self.scale), np.nan).astype(np.float32)
        return {"left": read_image(f"{path}_left.png"), "right": read_image(f"{path}_right.png"), "proxy": proxy}

    @staticmethod
    def augmentor(augment: Mapping[str, Any]) -> FrameCrop:
        """The training crop of this data (``augment.crop_size``)."""
        return FrameCrop(augment["crop_size"])
