"""Finding the images a user means: files, folders, globs, image sequences, and how they pair up.

``predict``, the video mode, ``mvs`` and the app all take image inputs through this module, so the
same specs mean the same files everywhere:

* a file is itself; a folder is its images (:data:`IMAGE_EXTENSIONS`, any case); a spec with ``*``,
  ``?`` or ``[`` is a glob (``**`` recursive); results are sorted;
* two folders pair by file name (KITTI's ``image_2``/``image_3``); anything else pairs in sorted order,
  and the counts must agree;
* each pair's output name is the left file's stem, keeping subfolders below the common folder, so the
  Middlebury layout ``*/im0.png`` gives ``SCENE/im0`` rather than one ``im0`` written over and over.

Errors name the parameter that holds the spec (``left`` / ``right``) in backticks, which the command
line shows as its flag.
"""

from __future__ import annotations

import glob
import os
from typing import Dict, List, Sequence, Tuple

from monsterpp.core.errors import InputError

__all__ = ["IMAGE_EXTENSIONS", "is_image_spec", "has_glob", "expand_images", "output_names", "check_distinct_outputs",
           "pair_inputs", "image_size", "common_image_size"]

#: File extensions read as images (compared case-insensitively).
IMAGE_EXTENSIONS: Tuple[str, ...] = (".png", ".jpg", ".jpeg", ".bmp", ".ppm", ".pgm", ".tif", ".tiff", ".webp")


def has_glob(spec: str) -> bool:
    """Whether ``spec`` is a glob pattern (holds ``*``, ``?`` or ``[``)."""
    return any(c in spec for c in "*?[")


def is_image_spec(spec: str) -> bool:
    """Whether ``spec`` names images (a folder, a glob or an image file) rather than a video file."""
    return os.path.isdir(spec) or has_glob(spec) or spec.lower().endswith(IMAGE_EXTENSIONS)


def expand_images(spec: str, param: str = "images") -> Tuple[List[str], str]:
    """The image files ``spec`` names, sorted, and its kind (``"file"``, ``"folder"`` or ``"glob"``).

    ``param`` is the name of the argument that holds ``spec``, for the error messages."""
    spec = os.fspath(spec)
    if os.path.isdir(spec):
        files = [os.path.join(spec, n) for n in os.listdir(spec) if n.lower().endswith(IMAGE_EXTENSIONS)]
        kind = "folder"
    elif os.path.isfile(spec):
        return [spec], "file"
    elif has_glob(spec):
        files = glob.glob(spec, recursive=True)
        kind = "glob"
    else:
        raise FileNotFoundError(f"`{param}` {spec}: no such file or folder")
    files = sorted(p for p in files if os.path.isfile(p))
    if not files:
        raise InputError(f"`{param}` {spec} matches no image files")
    return files, kind


def output_names(lefts: Sequence[str]) -> List[str]:
    """Output names from the left paths: the stem, keeping subfolders below the common folder.

    Raises :class:`InputError` when two inputs would get the same name."""
    if len(lefts) == 1:
        return [os.path.splitext(os.path.basename(lefts[0]))[0]]
    base = os.path.commonpath([os.path.dirname(os.path.abspath(p)) for p in lefts])
    names = [os.path.splitext(os.path.relpath(os.path.abspath(p), base))[0] for p in lefts]
    check_distinct_outputs(names, lefts)
    return names


def check_distinct_outputs(names: Sequence[str], sources: Sequence[str], written_as: str = "'{}'") -> None:
    """Refuse two inputs (``sources``) whose outputs would get the same name (``names``, in order);
    ``written_as`` shows a name in the message."""
    seen: Dict[str, str] = {}
    for name, source in zip(names, sources):
        if name in seen:
            raise InputError(f"{seen[name]} and {source} would both be written as {written_as.format(name)}; "
                             "rename one of them")
        seen[name] = source


def pair_inputs(left: str, right: str) -> List[Tuple[str, str, str]]:
    """Resolve a left and a right spec into ``(name, left_path, right_path)`` triples (module docstring)."""
    lefts, lkind = expand_images(left, "left")
    rights, rkind = expand_images(right, "right")
    if lkind == "folder" and rkind == "folder":
        by_name = {os.path.basename(p): p for p in rights}
        left_names = {os.path.basename(p) for p in lefts}
        only_left = sorted(left_names - set(by_name))
        only_right = sorted(set(by_name) - left_names)
        if only_left or only_right:
            example, where = (only_left[0], left) if only_left else (only_right[0], right)
            raise InputError(
                f"`left` {left} and `right` {right} must hold the same file names, but {example} is only in {where}"
            )
        rights = [by_name[os.path.basename(p)] for p in lefts]
    elif len(lefts) != len(rights):
        raise InputError(
            f"`left` matches {len(lefts)} images but `right` matches {len(rights)}; "
            "pairs are matched in sorted order, so the counts must agree"
        )
    return list(zip(output_names(lefts), lefts, rights))


def image_size(path: str) -> Tuple[int, int]:
    """``(height, width)`` of an image from its header (no decoding); :class:`InputError` if unreadable."""
    from PIL import Image

    try:
        with Image.open(path) as im:
            return im.height, im.width
    except OSError as e:
        raise InputError(f"cannot read image {path}: {e}") from None


def common_image_size(pairs: Sequence[Tuple[str, str, str]]) -> Tuple[int, int]:
    """The one ``(height, width)`` of every image of ``pairs`` (headers only, so a wrong size is reported
    before any inference); :class:`InputError` naming the first image of another size."""
    size = first = None
    for _, lp, rp in pairs:
        for p in (lp, rp):
            s = image_size(p)
            if size is None:
                size, first = s, p
            elif s != size:
                raise InputError(f"{p} is {s[0]}x{s[1]} (HxW) but {first} is {size[0]}x{size[1]}; "
                                 "every frame of both sequences must have the same size")
    if size is None:
        raise InputError("no image pairs were given")
    return size
