"""The one-shot :func:`predict`: a loaded stereo model on one pair (or a batch), on any runtime.

The model contract (see ``monsterpp.models.factory.load_model``): ``model(left, right, iters=None,
test_mode=True, max_disp=None)`` takes float32 RGB tensors ``(B, 3, H, W)`` in ``[0, 255]`` with H and W
multiples of 32 and returns left-view disparity ``(B, 1, H, W)`` in pixels; a model that declares
``supports_confidence = True`` also takes ``return_confidence=True`` and then returns ``(disparity,
confidence)``, both ``(B, 1, H, W)`` (:mod:`monsterpp.models.confidence`). Everything a user would
otherwise redo per script (reading files, dtype and layout checks, padding, devices, no-grad) is here.

:func:`predict` runs on :class:`monsterpp.Predictor` (a model bound to a runtime, called per pair;
:mod:`monsterpp.inference.predictor`): a loop of ``predict`` calls with one model and one graph runtime
reuses one predictor (the last few are kept per process), so the graphs are opened once. The steps it
runs are :mod:`monsterpp.inference.steps`.
"""

from __future__ import annotations

import collections
import threading
from typing import Any, Optional, Tuple, Union

import numpy as np
import torch

from monsterpp.core.errors import InputError
from monsterpp.inference.predictor import Predictor, split_iters
from monsterpp.inference.results import StereoResult
from monsterpp.inference.steps import ImageInput

__all__ = ["predict", "clear_predictors", "shared_predictor"]

#: The predictors of the latest ``predict`` calls on a graph runtime (eager ones cost nothing to build).
_MAX_PREDICTORS = 2
_PREDICTORS: "collections.OrderedDict[Tuple[Any, ...], Predictor]" = collections.OrderedDict()
_PREDICTORS_LOCK = threading.Lock()


def clear_predictors() -> None:
    """Forget the predictors :func:`predict` keeps (their open graph sessions and their models)."""
    with _PREDICTORS_LOCK:
        _PREDICTORS.clear()


def shared_predictor(model: torch.nn.Module, runtime: Any = "torch", device: Any = None, precision: str = "fp32",
                     iters: Optional[int] = None, max_disp: Optional[int] = None) -> Predictor:
    """The predictor of one-shot calls (``predict``, the app): for a graph runtime one of the last
    :data:`_MAX_PREDICTORS` kept (its graphs stay open between calls), else a new one."""
    from monsterpp.runtimes import resolve_runtime

    rt = resolve_runtime(runtime)
    if not rt.exported:
        return Predictor(model, runtime=rt, device=device, precision=precision, iters=iters, max_disp=max_disp)
    # A runtime by name is the same for every call; an object is its own (a new one opens its graphs anew).
    which = rt.name if isinstance(runtime, str) else id(runtime)
    key = (id(model), which, None if device is None else str(device), precision, iters, max_disp)
    with _PREDICTORS_LOCK:
        kept = _PREDICTORS.get(key)
        if kept is None or kept.model is not model or (not isinstance(runtime, str) and kept.runtime is not runtime):
            kept = _PREDICTORS[key] = Predictor(model, runtime=rt, device=device, precision=precision, iters=iters,
                                                max_disp=max_disp)
            while len(_PREDICTORS) > _MAX_PREDICTORS:
                _PREDICTORS.popitem(last=False)
        _PREDICTORS.move_to_end(key)
        return kept


def predict(
    model: torch.nn.Module,
    left: ImageInput,
    right: ImageInput,
    *,
    iters: Optional[int] = None,
    max_disp: Optional[int] = None,
    device: Optional[Union[str, torch.device]] = None,
    init_disp: Optional[Union[np.ndarray, torch.Tensor]] = None,
    confidence: bool = False,
    lr_check: bool = False,
    precision: str = "fp32",
    max_memory: Optional[Union[int, str]] = None,
    strip_rows: Optional[int] = None,
    strip_overlap: Optional[int] = None,
    runtime: Any = "torch",
    mono: bool = False,
    until: Optional[float] = None,
    time_budget: Optional[float] = None,
) -> Union[np.ndarray, StereoResult]:
    """Estimate left-view disparity for a rectified stereo pair.

    Args:
        model: a stereo model following the contract in this module's docstring (``load_model``'s result).
        left, right: file paths, uint8 numpy ``(H, W, 3)`` RGB arrays, or tensors ``(3, H, W)`` /
            ``(B, 3, H, W)`` (uint8, or float in ``[0, 255]``). Both views must have the same size.
        iters, max_disp: passed to the model; ``None`` keeps ``model.config``'s defaults.
        device: where to run; the model is moved there (``Module.to``). ``None`` uses the model's device.
        init_disp: optional warm start, a disparity in pixels of the images' size: ``(H, W)``, ``(B, H, W)``
            or ``(B, 1, H, W)`` (numpy or tensor), e.g. the previous video frame's result. It is padded like
            the images (replicated borders: padding moves both views alike, so disparities keep their
            values) and passed to the model as its starting estimate.
        confidence: also return the model's per-pixel confidence (``forward(..., return_confidence=True)``,
            defined in :mod:`monsterpp.models.confidence`).
        lr_check: multiply the confidence by a left-right consistency factor from a second forward pass
            on the mirrored, swapped pair (twice the time; :func:`~monsterpp.models.confidence.left_right_consistency`).
            Implies ``confidence``.
        precision: ``"fp32"`` (default, the reference numerics) or ``"bf16"``: bfloat16 autocast with
            channels-last convolution weights and inputs (the model's weights are re-laid out in place,
            their values unchanged). Several times faster on CPUs with AMX; the disparity differs from
            float32 by a fraction of a pixel on average (docs: performance, "Speed and precision"). The result
            is float32 either way.
        max_memory: a budget for the peak memory of the process (bytes, or a string such as ``"8G"``/
            ``"512M"``): runtime, weights and working memory, as :func:`monsterpp.models.memory.estimate_bytes`
            estimates them from measured per-pixel figures.
            When the whole image would exceed it, the pair runs as overlapping full-width row strips
            (:mod:`monsterpp.inference.tiling`; each strip keeps every epipolar line whole) whose height fits it.
            ``None``: the whole image in one pass.
        strip_rows, strip_overlap: run in row strips of exactly ``strip_rows`` rows (a multiple of 32,
            of the padded image) sharing ``strip_overlap`` rows (default 64, at most half a strip), blended
            linearly; ``strip_rows`` overrides ``max_memory``.
        runtime: what runs the network: ``"torch"`` (default, the model's forward), ``"onnxruntime"`` or
            ``"openvino"`` (the model's exported graphs, cached under ``$MONSTERPP_CACHE``; CPU), by name
            (:data:`monsterpp.runtimes.RUNTIMES`) or as a configured object
            (:mod:`monsterpp.runtimes`: threads, weights file, dynamic shape). ``precision="int8"`` is
            OpenVINO's; a runtime refuses what it does not support in one line.
        mono: also return the monocular branch's maps of the left view: the prior's relative inverse
            depth and that map globally aligned to the disparity (:mod:`monsterpp.inference.results`; in row strips
            the maps are aligned per strip). Needs a model with a monocular prior; every runtime.
        until, time_budget: the anytime modes of the accuracy models (:class:`monsterpp.Predictor`): stop the
            stereo-only steps once the mean update falls below ``until`` pixels, or fit the pair into
            ``time_budget`` milliseconds; ``iters`` is then the most steps.

    Returns:
        float32 disparity in pixels: ``(H, W)`` for unbatched inputs, ``(B, H, W)`` for ``(B, 3, H, W)`` tensors;
        with ``confidence`` (or ``lr_check``) or ``mono`` a :class:`~monsterpp.inference.results.StereoResult` with
        fields
        ``disparity``, ``confidence`` (in [0, 1]), ``mono`` and ``mono_disparity`` of that shape (``None``
        where not asked for), which is also the pair ``(disparity, confidence)``.
    """
    if device is not None and not isinstance(device, torch.device):
        try:
            device = torch.device(device)
        except (RuntimeError, TypeError) as e:
            raise InputError(f"invalid device {device!r}: {e}") from None
    # The accuracy models take the count per call (one predictor, one set of graphs for every count).
    bound, per_call = split_iters(model, iters)
    predictor = shared_predictor(model, runtime, device, precision, bound, max_disp)
    if device is not None:
        model.to(device)
    result = predictor(left, right, confidence=confidence, mono=mono, init_disp=init_disp, lr_check=lr_check,
                       max_memory=max_memory, strip_rows=strip_rows, strip_overlap=strip_overlap,
                       iters=per_call, until=until, time_budget=time_budget)
    return result if confidence or lr_check or mono else result.disparity


