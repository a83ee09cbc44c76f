"""What happens to every frame of every source, written once: the views' sizes, rectification of raw cameras,
the pair checks, the network (with the previous frame's warm start), the confidence, the monocular maps,
depth and the pixels kept for depth and points."""

from __future__ import annotations

import logging
from typing import Any, Dict, Optional, Tuple, Union

import numpy as np

from monsterpp.errors import InputError
from monsterpp.stream.frames import FrameResult, StereoFrame
from monsterpp.stream.options import ExtraOptions, Geometry
from monsterpp.stream.writers import depth_valid_mask

__all__ = ["FrameProcessor", "bind_predictor", "process_pair"]

log = logging.getLogger("monsterpp")


def bind_predictor(model: Any, *, runtime: Any = "torch", device: Any = None, precision: Optional[str] = None,
                   iters: Optional[int] = None, max_disp: Optional[int] = None, strip_rows: Optional[int] = None,
                   threads: Optional[int] = None) -> Any:
    """``model`` as a bound :class:`monsterpp.Predictor` (a predictor is returned as it is, and then takes no
    other option)."""
    from monsterpp.predictor import Predictor

    if isinstance(model, Predictor):
        given = [n for n, v in (("runtime", None if runtime == "torch" else runtime), ("device", device),
                                ("precision", precision), ("iters", iters), ("max_disp", max_disp),
                                ("strip_rows", strip_rows), ("threads", threads)) if v is not None]
        if given:
            raise InputError(f"{', '.join(given)}: a bound Predictor already has them; give them to Predictor(...)")
        return model
    return Predictor(model, runtime=runtime, device=device, precision=precision, iters=iters, max_disp=max_disp,
                     strip_rows=strip_rows, threads=threads)


class FrameProcessor:
    """One frame in, a :class:`~monsterpp.stream.frames.FrameResult` out (module docstring).

    ``predictor``: a bound :class:`monsterpp.Predictor`; ``geometry``: the run's
    (:func:`~monsterpp.stream.options.resolve_geometry`); ``options``: what to compute
    (:class:`~monsterpp.stream.options.ExtraOptions`); ``confidence``: compute the confidence even if no
    option asks for it (the app shows it); ``iters``, ``max_memory``, ``until``, ``time_budget``: per call, as
    for :class:`monsterpp.Predictor` (``None``: the predictor's own)."""

    def __init__(self, predictor: Any, geometry: Geometry = Geometry(), options: ExtraOptions = ExtraOptions(), *,
                 confidence: bool = False, iters: Optional[int] = None, max_memory: Optional[Union[int, str]] = None,
                 until: Optional[float] = None, time_budget: Optional[float] = None) -> None:
        self.predictor, self.geometry, self.options = predictor, geometry, options
        self.confidence = bool(confidence or options.needs_confidence)
        self.preflight = bool(options.preflight or (geometry.raw is not None and not options.no_preflight))
        cfg = getattr(predictor.model, "config", None)
        self.max_disp = predictor.max_disp or getattr(cfg, "max_disp", None)
        self.call_kw: Dict[str, Any] = dict(iters=iters, max_memory=max_memory, until=until, time_budget=time_budget)
        self._rectifiers: Dict[Tuple[int, int], Any] = {}

    def rectifier(self, width: int, height: int) -> Any:
        """The rectifier of the raw cameras at one image size (built once per size)."""
        from monsterpp.rig.rectify import StereoRectifier

        if (width, height) not in self._rectifiers:
            self._rectifiers[(width, height)] = StereoRectifier(self.geometry.raw, width, height,
                                                                alpha=self.options.rectify_alpha or 0.0)
        return self._rectifiers[(width, height)]

    def __call__(self, frame: StereoFrame, init_disp: Optional[np.ndarray] = None) -> FrameResult:
        frame.load()
        left, right = frame.left, frame.right
        if left is None or right is None:
            raise InputError("the frame has no images")
        if left.shape != right.shape:  # before rectifying or checking them, as the predictor would
            from monsterpp.pipeline import views_differ

            raise views_differ(*(f"{v.shape[0]}x{v.shape[1]} (HxW)" for v in (left, right)))
        rect = None
        if self.geometry.raw is not None:
            rect = self.rectifier(left.shape[1], left.shape[0])
            left, right = rect.rectify(left, right)
        if self.preflight:
            from monsterpp.rig.preflight import check_pair

            report = check_pair(left, right, max_disp=self.max_disp)
            for issue in report.warnings:
                log.warning("preflight warning: %s: %s", frame.label or frame.where, issue)
            report.raise_if_unusable(frame.label or frame.where)
        out = self.predictor(left, right, confidence=self.confidence, lr_check=self.options.lr_check,
                             mono=self.options.save_mono, init_disp=init_disp, **self.call_kw)
        result = FrameResult(frame, out.disparity, out.confidence, out, left, right, rect)
        calib = self.geometry.rectified if rect is None else rect.rectified
        if calib is not None:
            disp = out.disparity
            result.calib = calib = calib.for_size(disp.shape[1], disp.shape[0])
            result.depth = calib.depth(disp)
            keep = depth_valid_mask(result.depth, out.confidence, self.options.max_depth, self.options.min_confidence)
            if rect is not None:
                keep &= rect.valid_left  # no depth for the black border of the rectified view
            result.keep = keep
        return result


def process_pair(model: Any, left: np.ndarray, right: np.ndarray, *, runtime: Any = "torch", device: Any = None,
                 precision: str = "fp32", iters: Optional[int] = None, max_disp: Optional[int] = None,
                 options: ExtraOptions = ExtraOptions(), geometry: Geometry = Geometry(),
                 confidence: bool = False) -> FrameResult:
    """One pair in memory through the frame processor, for one-shot callers (the demo, the app): on a graph
    runtime the predictor stays open between calls (:func:`monsterpp.inference.shared_predictor`)."""
    from monsterpp.inference import shared_predictor
    from monsterpp.predictor import split_iters
    from monsterpp.stream.run import iter_results
    from monsterpp.stream.sources import ArrayFrames

    bound, per_call = split_iters(model, iters)
    predictor = shared_predictor(model, runtime, device, precision, bound, max_disp)
    process = FrameProcessor(predictor, geometry, options, confidence=confidence, iters=per_call)
    return next(iter_results(ArrayFrames([(left, right)]), process))
