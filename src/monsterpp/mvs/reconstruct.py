"""A posed image set in, depth maps (and a fused point cloud) out: what ``monsterpp mvs`` runs.

:func:`reconstruct` takes a checked :class:`~monsterpp.mvs.scene.MVSScene` and a multi-view predictor
(:mod:`monsterpp.methods`), predicts every reference view from its automatically chosen sources, writes
each view's files (:func:`monsterpp.mvs.outputs.write_view_outputs`) and, with ``fuse``, merges the
depth maps into one point cloud (``fused.ply``, :func:`monsterpp.mvs.fusion.fuse_depth_maps`). A
callback hears about each view as it is done.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple

import numpy as np

from monsterpp.core.errors import InputError

from .fusion import DepthView, FusionOptions
from .scene import MVSScene, check_depth_range

__all__ = ["MVSOptions", "ViewDone", "FusedCloud", "MVSRun", "DEFAULT_NUM_VIEWS", "check_options", "reference_views",
           "output_stems", "check_no_overwrite", "reconstruct", "view_complete", "fuse_written_views"]

#: views per prediction, the reference included (MVSNet's test default)
DEFAULT_NUM_VIEWS = 5


@dataclass(frozen=True)
class MVSOptions:
    """How :func:`reconstruct` runs: ``num_views`` per prediction (reference included), an explicit
    ``depth_range`` (else each view's own), ``max_dim`` (downscale so the longer side fits), and what
    each view writes (``png_scale``: the 16-bit PNG holds ``round(depth * png_scale)``; ``color``,
    ``ply``; ``min_confidence`` for the PLYs and fusion; ``num_depths`` for the cam.txt depth line)."""

    num_views: int = DEFAULT_NUM_VIEWS
    depth_range: Optional[Tuple[float, float]] = None
    max_dim: Optional[int] = None
    png_scale: float = 1000.0
    color: bool = True
    ply: bool = True
    min_confidence: float = 0.0
    num_depths: Optional[int] = None


@dataclass
class ViewDone:
    """One reference view: its ``name``, working ``size`` ``(W, H)``, ``depth_range``, the ``sources``
    used with their visibility, the ``dropped`` sources that see none of it, and ``points`` in its PLY."""

    name: str
    size: Tuple[int, int]
    depth_range: Tuple[float, float]
    sources: List[Tuple[str, float]]
    dropped: List[str]
    points: Optional[int]


@dataclass
class FusedCloud:
    """The fused cloud: ``path``, ``points`` and the ``kept`` share of pixels; ``short``: the views with
    fewer neighbours than ``min_views`` (they needed consistency in all the neighbours they have)."""

    path: str
    points: int
    kept: float
    min_views: int
    short: List[str] = field(default_factory=list)


@dataclass
class MVSRun:
    views: List[ViewDone]
    fused: Optional[FusedCloud] = None


def reference_views(scene: MVSScene, refs: Optional[Sequence[str]] = None, *, fuse: bool = False) -> List[int]:
    """Indices of the reference views: those named in ``refs`` (each once), else every view."""
    if len(scene.views) < 2:
        raise InputError(f"{scene.where} has {len(scene.views)} image; multi-view stereo needs at least 2")
    out = [scene.index(r) for r in refs] if refs else list(range(len(scene.views)))
    out = list(dict.fromkeys(out))
    if fuse and len(out) < 2:
        raise InputError("`fuse` merges several reference views; give `all` or at least two `ref`")
    return out


def output_stems(scene: MVSScene) -> List[str]:
    """Each view's output name (its file name without the extension); two views of one name are refused."""
    from monsterpp.io.inputs import check_distinct_outputs

    names = [v.name for v in scene.views]
    stems = [os.path.splitext(n)[0] for n in names]
    check_distinct_outputs(stems, names, "'{}.*'")
    return stems


def check_options(options: MVSOptions) -> None:
    """Refuse options that cannot work (before a scene is even read)."""
    if options.png_scale <= 0:
        raise InputError(f"`png_scale` must be positive, got {options.png_scale:g}")
    if options.depth_range is not None:
        check_depth_range(options.depth_range, "`depth_range`")
    if options.num_views < 2:
        raise InputError("`num_views` must be at least 2 (the reference and one source)")


def check_no_overwrite(scene: MVSScene, refs: Sequence[int], out: str) -> None:
    """Refuse a run whose outputs would replace one of the scene's images."""
    from .outputs import OUTPUT_SUFFIXES

    stems = output_stems(scene)
    inputs = {os.path.abspath(p) for p in scene.image_paths}
    for i in refs:
        for suf in OUTPUT_SUFFIXES:
            if os.path.abspath(os.path.join(out, stems[i] + suf)) in inputs:
                raise InputError(f"writing {stems[i] + suf} into {out} would overwrite an input image; "
                                 "choose another `out`")


def _predict_view(scene: MVSScene, predictor: Any, i: int, stem: str, out: str, options: MVSOptions
                  ) -> Tuple[ViewDone, DepthView]:
    from .outputs import write_view_outputs
    from .pipeline import predict_depth, prepare_input

    v = scene.views[i]
    rng = scene.depth_range(i, options.depth_range)
    chosen = scene.sources(i, options.num_views - 1, rng)
    if not chosen:
        raise InputError(f"{v.name}: no other view shares any part of its view (no common 3-D points, no "
                         "overlap of the frusta); check the poses or pass views that overlap")
    inp = prepare_input(scene.image_paths, scene.views, i, [j for j, _ in chosen], rng,
                        int(getattr(predictor, "multiple", 32)), options.max_dim)
    depth, conf = predict_depth(predictor, inp)
    npts = write_view_outputs(out, stem, depth, conf, inp.images[0], inp.intrinsics[0], inp.poses[0], rng,
                              num_depths=options.num_depths or 128, png_scale=options.png_scale,
                              color=options.color, ply=options.ply, min_confidence=options.min_confidence)
    done = ViewDone(v.name, (depth.shape[1], depth.shape[0]), rng,
                    [(scene.views[j].name, vis) for j, vis in zip(inp.sources, inp.visibility)],
                    [scene.views[j].name for j, _ in inp.dropped], npts)
    return done, DepthView(depth, inp.intrinsics[0], inp.poses[0], inp.images[0], conf)


def _fuse(scene: MVSScene, done: Dict[int, DepthView], out: str, fusion: FusionOptions,
          depth_range: Optional[Tuple[float, float]]) -> FusedCloud:
    from monsterpp.data.cameras import select_source_views
    from monsterpp.io.pointclouds import write_ply

    from .fusion import fuse_depth_maps

    order = list(done)
    neighbors = []
    for i in order:
        rng = scene.depth_range(i, depth_range)
        ranked = select_source_views(scene.views, i, fusion.max_neighbors, pairs=scene.pairs, model=scene.model,
                                     depth_range=rng, candidates=order)
        neighbors.append([order.index(j) for j, _ in ranked])
    result = fuse_depth_maps([done[i] for i in order], neighbors, fusion)
    short = [scene.views[i].name for k, i in enumerate(order) if len(neighbors[k]) < fusion.min_views]
    path = os.path.join(out, "fused.ply")
    write_ply(path, result.points, result.colors)
    kept = float(np.mean([m.mean() for m in result.masks])) if result.masks else 0.0
    return FusedCloud(path, len(result.points), kept, fusion.min_views, short)


def reconstruct(scene: MVSScene, predictor: Any, out: str, *, refs: Optional[Sequence[int]] = None,
                options: MVSOptions = MVSOptions(), fusion: Optional[FusionOptions] = None,
                on_view: Optional[Callable[[ViewDone], None]] = None,
                progress: Optional[Callable[[Sequence[int]], Any]] = None) -> MVSRun:
    """Predict and write every reference view ``refs`` (indices, default all; see
    :func:`reference_views`) of ``scene`` into ``out``; with ``fusion``, also ``fused.ply``.

    Inputs are checked before any prediction (options, output names, no input overwritten)."""
    check_options(options)
    refs = list(range(len(scene.views))) if refs is None else list(refs)
    if fusion is not None and len(refs) < 2:
        raise InputError("`fuse` merges several reference views; give `all` or at least two `ref`")
    stems = output_stems(scene)
    check_no_overwrite(scene, refs, out)
    os.makedirs(out, exist_ok=True)
    views: List[ViewDone] = []
    maps: Dict[int, DepthView] = {}
    for i in (progress(refs) if progress is not None else refs):
        done, depth_view = _predict_view(scene, predictor, i, stems[i], out, options)
        views.append(done)
        if fusion is not None:
            maps[i] = depth_view
        if on_view is not None:
            on_view(done)
    fused = _fuse(scene, maps, out, fusion, options.depth_range) if fusion is not None else None
    return MVSRun(views, fused)


def view_complete(out: str, stem: str, options: MVSOptions) -> bool:
    """Whether every file of reference view ``stem`` is in ``out`` (each is written atomically), so a
    sharded or resumed run (``--skip-existing``) can keep it."""
    from .outputs import OUTPUT_SUFFIXES

    suffixes = [s for s in OUTPUT_SUFFIXES if (s != "_color.png" or options.color) and (s != ".ply" or options.ply)]
    files = [os.path.join(out, stem + s) for s in suffixes] + [os.path.join(out, "cams", stem + "_cam.txt")]
    return all(os.path.isfile(f) for f in files)


def fuse_written_views(scene: MVSScene, refs: Sequence[int], out: str, fusion: FusionOptions, *,
                       options: MVSOptions = MVSOptions(), multiple: int = 32) -> FusedCloud:
    """``fused.ply`` from the depth maps and confidences that (sharded) runs wrote into ``out`` for ``refs``,
    with each view's camera and image at the working size (``multiple``: the predictor's), as
    :func:`reconstruct` fuses them in one process."""
    from monsterpp.io.formats import read_pfm

    from .pipeline import load_view, working_size

    if len(refs) < 2:
        raise InputError("`fuse` merges several reference views; give `all` or at least two `ref`")
    stems = output_stems(scene)
    maps: Dict[int, DepthView] = {}
    for i in refs:
        v = scene.views[i]
        base = os.path.join(out, stems[i])
        if not view_complete(out, stems[i], options):
            raise InputError(f"{v.name}: its depth map is not complete in {out}; run it again (`skip_existing` "
                             "keeps the finished views)")
        image, K = load_view(scene.image_paths[i], v, working_size(v.width, v.height, multiple, options.max_dim))
        maps[i] = DepthView(read_pfm(base + ".pfm"), K, v.pose, image, read_pfm(base + "_conf.pfm"))
    return _fuse(scene, maps, out, fusion, options.depth_range)
