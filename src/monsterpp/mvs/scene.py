"""A posed image set from the files users have: a COLMAP model or an MVSNet ``cams/`` folder, plus images.

Checks done here, each with a message that names the file and the fix: every image the cameras
list exists and decodes; its size matches the camera (COLMAP records it; for MVSNet the principal
point must lie inside the image, which catches ``K`` written for another resolution such as the 1/4
feature maps of Yao's DTU training cams); depth ranges are positive.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence, Tuple

from PIL import Image, UnidentifiedImageError

from monsterpp.core.errors import InputError
from monsterpp.data.cameras import (ColmapModel, View, colmap_views, depth_range_from_points, read_cams_folder,
                                    read_colmap_model, read_pair_txt, select_source_views)
from monsterpp.io.formats import FormatError
from monsterpp.io.inputs import IMAGE_EXTENSIONS

__all__ = ["MVSScene", "load_colmap_scene", "load_mvsnet_scene", "image_size", "check_depth_range"]

def image_size(path: str) -> Tuple[int, int]:
    """``(width, height)`` from the image header (no decoding)."""
    try:
        with Image.open(path) as im:
            return int(im.size[0]), int(im.size[1])
    except (UnidentifiedImageError, OSError, ValueError) as e:
        raise FormatError(f"cannot read image {path}: {e}") from None


def check_depth_range(rng: Sequence[float], where: str) -> Tuple[float, float]:
    """``(d_min, d_max)`` as floats with ``0 < d_min < d_max``, or :class:`InputError` naming ``where``."""
    lo, hi = float(rng[0]), float(rng[1])
    if not (lo > 0 and hi > 0):
        raise InputError(f"{where}: depth range {lo:g} .. {hi:g} is not positive; depths are distances in front "
                         "of the camera, so both ends must be > 0")
    if not hi > lo:
        raise InputError(f"{where}: depth range {lo:g} .. {hi:g} is empty or reversed (need MIN < MAX)")
    return lo, hi


@dataclass
class MVSScene:
    """Views with their image files; ``pairs`` (MVSNet ``pair.txt``) and ``model`` (COLMAP) feed view selection."""

    views: List[View]
    image_paths: List[str]
    pairs: Optional[Dict[int, List[Tuple[int, float]]]] = None
    model: Optional[ColmapModel] = None
    where: str = ""

    def index(self, name: str) -> int:
        """The view named ``name`` (its file name as the cameras record it, its basename, or its stem)."""
        for key in (lambda v: v.name, lambda v: os.path.basename(v.name),
                    lambda v: os.path.splitext(os.path.basename(v.name))[0]):
            hits = [i for i, v in enumerate(self.views) if key(v) == name]
            if len(hits) == 1:
                return hits[0]
            if len(hits) > 1:
                raise InputError(f"`ref` {name} matches {len(hits)} images in {self.where}; give the full name, "
                                 f"e.g. {self.views[hits[0]].name}")
        some = ", ".join(v.name for v in self.views[:5])
        raise InputError(f"`ref` {name}: no such image in {self.where} (it has {len(self.views)}: {some}"
                         f"{', ...' if len(self.views) > 5 else ''})")

    def depth_range(self, i: int, override: Optional[Sequence[float]] = None) -> Tuple[float, float]:
        """Depth range of view ``i``: ``override`` (``depth_range``), else the camera file's, else the
        COLMAP points' (percentiles with margin, see :mod:`monsterpp.data.cameras.selection`)."""
        v = self.views[i]
        if override is not None:
            return check_depth_range(override, "`depth_range`")
        if v.depth_range is not None:
            return check_depth_range(v.depth_range, f"{self.where}: {v.name}")
        if self.model is not None:
            rng = depth_range_from_points(self.model, v)
            if rng is not None:
                return check_depth_range(rng, f"{self.where}: depth range of {v.name} from its 3-D points")
        raise InputError(f"no depth range for {v.name}: {self.where} has no 3-D points it sees (points3D) and no "
                         "depth line; pass `depth_range` MIN MAX in the units of the poses")

    def sources(self, i: int, num: int, depth_range: Tuple[float, float]) -> List[Tuple[int, float]]:
        """Automatic source views of view ``i`` (pair.txt, shared COLMAP points, or the poses)."""
        return select_source_views(self.views, i, num, pairs=self.pairs, model=self.model, depth_range=depth_range)


def _check_images(views: List[View], images_dir: str, where: str, sizes_known: bool) -> List[str]:
    if not os.path.isdir(images_dir):
        raise FileNotFoundError(f"`images` {images_dir}: no such folder")
    paths = [os.path.join(images_dir, v.name) for v in views]
    missing = [v.name for v, p in zip(views, paths) if not os.path.isfile(p)]
    if missing:
        raise InputError(f"{len(missing)} of the {len(views)} images that {where} lists are missing from {images_dir}, "
                         f"e.g. {', '.join(missing[:3])}; pass the folder the model was made from (`images`)")
    for v, p in zip(views, paths):
        w, h = image_size(p)
        if sizes_known and (w, h) != (v.width, v.height):
            raise InputError(f"{p} is {w}x{h}, but {where} says its camera is {v.width}x{v.height}; use the images "
                             "the model was made from (or those image_undistorter wrote), not resized copies")
        if not sizes_known:
            v.width, v.height = w, h
        cx, cy = v.K[0, 2], v.K[1, 2]
        if not (-0.5 <= cx <= w - 0.5 and -0.5 <= cy <= h - 0.5):
            raise InputError(f"{where}: the principal point ({cx:g}, {cy:g}) of {v.name} lies outside its {w}x{h} "
                             "image: the intrinsics are for another resolution (Yao's DTU training cams are for "
                             "1/4-size maps: multiply the first two rows of K by 4)")
    return paths


def load_colmap_scene(colmap_dir: str, images_dir: str) -> MVSScene:
    """Views of a COLMAP model (pinhole cameras only) with their images checked."""
    model = read_colmap_model(colmap_dir)
    views = colmap_views(model, images_dir)
    return MVSScene(views, _check_images(views, images_dir, colmap_dir, True), None, model, colmap_dir)


def _find_image(images_dir: str, index: int) -> Optional[str]:
    stem = f"{index:08d}"
    for ext in IMAGE_EXTENSIONS:
        for e in (ext, ext.upper()):
            if os.path.isfile(os.path.join(images_dir, stem + e)):
                return stem + e
    return None


def load_mvsnet_scene(cams_dir: str, images_dir: str, pair_path: Optional[str] = None) -> MVSScene:
    """Views of an MVSNet folder (``cams/NNNNNNNN_cam.txt`` + ``images/NNNNNNNN.jpg``), with ``pair.txt``
    from ``pair_path`` or, if it exists, ``pair.txt`` beside or inside ``cams_dir``."""
    cams = read_cams_folder(cams_dir)
    if not os.path.isdir(images_dir):
        raise FileNotFoundError(f"`images` {images_dir}: no such folder")
    views = []
    missing = []
    for idx, cam in sorted(cams.items()):
        name = _find_image(images_dir, idx)
        if name is None:
            missing.append(f"{idx:08d}.*")
            continue
        views.append(View(name, cam.K, cam.pose, 0, 0, id=idx, depth_range=cam.depth_range()))
    if missing:
        raise InputError(f"{len(missing)} of the {len(cams)} cameras in {cams_dir} have no image in {images_dir}, "
                         f"e.g. {', '.join(missing[:3])}")
    if pair_path is None:
        for cand in (os.path.join(os.path.dirname(os.path.abspath(cams_dir)), "pair.txt"),
                     os.path.join(cams_dir, "pair.txt")):
            if os.path.isfile(cand):
                pair_path = cand
                break
    pairs = read_pair_txt(pair_path) if pair_path else None
    if pairs is not None:
        known = {v.id for v in views}
        bad = sorted({s for srcs in pairs.values() for s, _ in srcs if s not in known} | (set(pairs) - known))
        if bad:
            raise InputError(f"{pair_path} names views {bad[:5]} that {cams_dir} has no camera for")
    return MVSScene(views, _check_images(views, images_dir, cams_dir, False), pairs, None, cams_dir)
