"""What happens to every frame of every source, written once: the views' sizes, rectification of raw cameras,
the pair checks, the network (with the previous frame's warm start), the confidence, the monocular maps,
depth and the pixels kept for depth and points."""

from __future__ import annotations

import logging
from typing import Any, Dict, List, Optional, Tuple, Union

import numpy as np

from monsterpp.core.errors import InputError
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
    from monsterpp.inference.predictor import Predictor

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
    (:func:`~monsterpp.stream.options.resolve_geometry`), unless a frame carries its own
    (:attr:`StereoFrame.geometry <monsterpp.stream.frames.StereoFrame>`, a live source's ``camera_info``);
    ``options``: what to compute (:class:`~monsterpp.stream.options.ExtraOptions`); ``confidence``: compute the
    confidence even if no option asks for it (the app shows it); ``iters``, ``max_memory``, ``until``,
    ``time_budget``: per call, as for :class:`monsterpp.Predictor` (``None``: the predictor's own).

    ``scale``: resize the (rectified) views by this factor, in (0, 1], before the network, for speed; every
    output is then at the resized size, with the geometry to match (:meth:`StereoCalibration.scaled
    <monsterpp.io.calib.StereoCalibration.scaled>`), and nothing is mapped back onto the original image."""

    def __init__(self, predictor: Any, geometry: Geometry = Geometry(), options: ExtraOptions = ExtraOptions(), *,
                 confidence: bool = False, iters: Optional[int] = None, max_memory: Optional[Union[int, str]] = None,
                 until: Optional[float] = None, time_budget: Optional[float] = None, scale: float = 1.0) -> None:
        if not (isinstance(scale, (int, float)) and 0.0 < float(scale) <= 1.0):
            raise InputError(f"`scale` must be in (0, 1] (the views are shrunk for speed), got {scale}")
        self.predictor, self.geometry, self.options, self.scale = predictor, geometry, options, float(scale)
        self.confidence = bool(confidence or options.needs_confidence)
        self.max_disp = predictor.max_disparity
        self.call_kw: Dict[str, Any] = dict(iters=iters, max_memory=max_memory, until=until, time_budget=time_budget)
        self._rectifiers: List[Tuple[Any, int, int, Any]] = []

    def preflight(self, geometry: Geometry) -> bool:
        """Whether the pair checks run for frames of ``geometry`` (asked for, or raw cameras unless refused)."""
        return bool(self.options.preflight or (geometry.raw is not None and not self.options.no_preflight))

    def rectifier(self, width: int, height: int, raw: Any = None) -> Any:
        """The rectifier of the raw cameras ``raw`` (default: the run's) at one image size, built once (the
        last few are kept: a live source's calibration may change)."""
        from monsterpp.rig.rectify import StereoRectifier

        raw = self.geometry.raw if raw is None else raw
        for cal, w, h, rect in self._rectifiers:
            if cal is raw and (w, h) == (width, height):
                return rect
        rect = StereoRectifier(raw, width, height, alpha=self.options.rectify_alpha or 0.0)
        self._rectifiers = [(raw, width, height, rect)] + self._rectifiers[:3]
        return rect

    def __call__(self, frame: StereoFrame, init_disp: Optional[np.ndarray] = None) -> FrameResult:
        frame.load()
        left, right = frame.left, frame.right
        if left is None or right is None:
            raise InputError("the frame has no images")
        if left.shape != right.shape:  # before rectifying or checking them, as the predictor would
            from monsterpp.runtimes.padding import views_differ

            raise views_differ(*(f"{v.shape[0]}x{v.shape[1]} (HxW)" for v in (left, right)))
        geometry = self.geometry if frame.geometry is None else frame.geometry
        rect = None
        if geometry.raw is not None:
            rect = self.rectifier(left.shape[1], left.shape[0], geometry.raw)
            left, right = rect.rectify(left, right)
        valid = None if rect is None else rect.valid_left
        view_size = (left.shape[1], left.shape[0])
        if self.scale != 1.0:
            left, right, valid = _shrink(left, right, valid, self.scale)
        if self.preflight(geometry):
            from monsterpp.rig.preflight import check_pair

            report = check_pair(left, right, max_disp=self.max_disp)
            for issue in report.warnings:
                log.warning("preflight warning: %s: %s", frame.label or frame.where, issue)
            report.raise_if_unusable(frame.label or frame.where)
        if init_disp is not None and np.shape(init_disp)[-2:] != left.shape[:2]:
            init_disp = None  # the previous frame was of another size (a camera that changed it): start cold
        out = self.predictor(left, right, confidence=self.confidence, lr_check=self.options.lr_check,
                             mono=self.options.save_mono, init_disp=init_disp, **self.call_kw)
        # A shrunk frame stays in its own (rectified, resized) frame: the rectifier's maps are full size.
        result = FrameResult(frame, out.disparity, out.confidence, out, left, right,
                             rect if self.scale == 1.0 else None)
        calib = geometry.rectified if rect is None else rect.rectified
        if calib is not None:
            disp = out.disparity
            calib = calib.for_size(*view_size)
            result.calib = calib = calib if self.scale == 1.0 else calib.scaled(disp.shape[1], disp.shape[0])
            result.depth = calib.depth(disp)
            keep = depth_valid_mask(result.depth, out.confidence, self.options.max_depth, self.options.min_confidence)
            if valid is not None:
                keep &= valid  # no depth for the black border of the rectified view
            result.keep = keep
        return result


def _shrink(left: np.ndarray, right: np.ndarray, valid: Optional[np.ndarray], scale: float
            ) -> Tuple[np.ndarray, np.ndarray, Optional[np.ndarray]]:
    """The views resized by ``scale`` (box filter) and the valid-pixel mask with them (nearest)."""
    from PIL import Image

    h, w = left.shape[:2]
    size = (max(1, int(round(w * scale))), max(1, int(round(h * scale))))
    views = [np.array(Image.fromarray(v).resize(size, Image.BOX)) for v in (left, right)]
    if valid is not None:
        valid = np.asarray(Image.fromarray(valid.astype(np.uint8) * 255).resize(size, Image.NEAREST)) > 0
    return views[0], views[1], valid


def process_pair(model: Any, left: np.ndarray, right: np.ndarray, *, runtime: Any = "torch", device: Any = None,
                 precision: str = "fp32", iters: Optional[int] = None, max_disp: Optional[int] = None,
                 options: ExtraOptions = ExtraOptions(), geometry: Geometry = Geometry(),
                 confidence: bool = False, max_memory: Optional[Union[int, str]] = None) -> FrameResult:
    """One pair in memory through the frame processor, for one-shot callers (the demo, the app);
    ``max_memory``: the pair's memory budget (row strips that fit it, or one line refusing it). ``model``: a
    bound :class:`monsterpp.Predictor` (then ``iters`` alone may be given, per call), or a model, bound with
    ``runtime``, ``device``, ``precision``, ``iters`` and ``max_disp``; on a graph runtime its predictor stays
    open between calls (:func:`monsterpp.inference.oneshot.shared_predictor`)."""
    from monsterpp.inference.oneshot import shared_predictor
    from monsterpp.inference.predictor import Predictor, split_iters
    from monsterpp.stream.run import iter_results
    from monsterpp.stream.sources import ArrayFrames

    if isinstance(model, Predictor):
        predictor = bind_predictor(model, runtime=runtime, device=device, precision=None if precision == "fp32"
                                   else precision, max_disp=max_disp)  # refuses what the predictor already has
        per_call = iters
    else:
        bound, per_call = split_iters(model, iters)
        predictor = shared_predictor(model, runtime, device, precision, bound, max_disp)
    process = FrameProcessor(predictor, geometry, options, confidence=confidence, iters=per_call,
                             max_memory=max_memory)
    return next(iter_results(ArrayFrames([(left, right)]), process))
