"""Image pairs on disk in, disparity files out: what ``monsterpp predict --left ... --right ...`` runs.

For each pair ``(name, left, right)`` (from :func:`monsterpp.data.inputs.pair_inputs`) it writes, under
``out``: ``NAME.pfm`` (float32 disparity), ``NAME.png`` (16-bit, disparity x 256, the KITTI convention),
``NAME_color.png`` (unless ``color=False``), ``NAME.npy`` (with ``save_npy``), and whatever the
:class:`~monsterpp.camera.outputs.PredictExtras` of the run add (confidence, depth, point clouds,
rectified views). Every file is written atomically, and ``NAME.pfm`` last, so it marks a complete pair
(:func:`pair_complete`, for ``--skip-existing``).
"""

from __future__ import annotations

import os
from typing import Any, Callable, Iterable, Optional, Sequence, Tuple

import numpy as np

from monsterpp.errors import InputError
from monsterpp.types import PathLike

__all__ = ["DISPARITY_SUFFIXES", "output_suffixes", "check_no_overwrite", "predict_pair_files", "write_disparity",
           "pair_complete"]

#: What every pair writes (``NAME`` + suffix); ``.npy`` only with ``save_npy``.
DISPARITY_SUFFIXES: Tuple[str, ...] = (".pfm", ".png", "_color.png", ".npy")

Pair = Tuple[str, str, str]


def output_suffixes(extras: Any = None) -> Tuple[str, ...]:
    """Every suffix a run may write: the disparity's and those of ``extras`` (a ``PredictExtras``)."""
    return DISPARITY_SUFFIXES + (tuple(extras.suffixes) if extras is not None else ())


def check_no_overwrite(pairs: Sequence[Pair], out: PathLike, suffixes: Sequence[str]) -> None:
    """Refuse a run whose outputs would replace one of its input images (before anything is computed)."""
    inputs = {os.path.abspath(p) for _, lp, rp in pairs for p in (lp, rp)}
    for name, _, _ in pairs:
        for suffix in suffixes:
            target = os.path.abspath(os.path.join(os.fspath(out), name + suffix))
            if target in inputs:
                raise InputError(f"writing {target} would overwrite an input image; choose another `out`")


def pair_complete(out: PathLike, name: str) -> bool:
    """Whether the pair ``name`` under ``out`` is complete: its ``NAME.pfm``, written last, exists."""
    return os.path.isfile(os.path.join(os.fspath(out), name + ".pfm"))


def write_disparity(stem: str, disp: np.ndarray, *, color: bool = True, save_npy: bool = False) -> None:
    """``stem.pfm``, ``stem.png`` and, as asked, ``stem_color.png`` and ``stem.npy`` of a disparity ``(H, W)``;
    ``stem.pfm`` last (:func:`pair_complete`)."""
    from monsterpp.data.formats import atomic_write, write_image, write_kitti_disparity, write_pfm
    from monsterpp.viz import colorize_disparity

    os.makedirs(os.path.dirname(stem) or ".", exist_ok=True)
    write_kitti_disparity(stem + ".png", disp)
    if color:
        write_image(stem + "_color.png", colorize_disparity(disp))
    if save_npy:
        with atomic_write(stem + ".npy") as f:
            np.save(f, disp)
    write_pfm(stem + ".pfm", disp)


def predict_pair_files(model: Any, pairs: Sequence[Pair], out: PathLike, *, extras: Any = None, color: bool = True,
                       save_npy: bool = False, progress: Optional[Callable[[Iterable[Pair]], Iterable[Pair]]] = None,
                       on_error: Optional[Callable[[str, InputError], None]] = None, **predict_kw: Any) -> int:
    """Run ``model`` on every pair and write its files (module docstring); returns the number of pairs.

    ``extras``: a bound :class:`~monsterpp.camera.outputs.PredictExtras`, or ``None`` for the disparity
    alone. ``predict_kw`` go to :func:`monsterpp.inference.predict` (``iters``, ``max_disp``, ``device``,
    ``precision``, ``max_memory``, ``strip_rows``). ``progress`` wraps the iteration (a progress bar).
    An error about one pair is raised naming both of its files; with ``on_error(name, error)`` it is
    reported there instead and the run goes on (the count is of the pairs written)."""
    from monsterpp.inference import predict

    out = os.fspath(out)
    count = 0
    for name, left, right in (progress(pairs) if progress is not None else pairs):
        stem = os.path.join(out, name)
        try:
            if extras is None:
                disp = predict(model, left, right, **predict_kw)
            else:
                disp = extras.run(name, left, right, stem, **predict_kw)
        except InputError as e:
            err = e if (left in str(e) or right in str(e)) else InputError(f"{left} and {right}: {e}")
            if on_error is None:
                raise err from (None if err is e else e)
            on_error(name, err)
            continue
        write_disparity(stem, disp, color=color, save_npy=save_npy)
        count += 1
    return count
