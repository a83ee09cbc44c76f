"""Running a loaded stereo model on image pairs, and turning its disparity into depth and points.

The model contract (see ``monsterpp.models.factory.load_model``): ``model(left, right, iters=None,
test_mode=True, max_disp=None)`` takes float32 RGB tensors ``(B, 3, H, W)`` in ``[0, 255]`` with H and W
multiples of 32 and returns left-view disparity ``(B, 1, H, W)`` in pixels; a model that declares
``supports_confidence = True`` also takes ``return_confidence=True`` and then returns ``(disparity,
confidence)``, both ``(B, 1, H, W)`` (:mod:`monsterpp.models.confidence`). Everything a user would
otherwise redo per script (reading files, dtype and layout checks, padding, devices, no-grad) is here.

:func:`predict` is a pipeline of three steps, each usable on its own, so that another execution
back-end or input source replaces one of them: :func:`prepare_pair` (read, check, move, pad) ->
:func:`run_network` with a runner (:class:`TorchRunner`: the model's forward; one pass or row strips)
-> :func:`finish_outputs` (check, crop, numpy).
"""

from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass
from typing import Any, Callable, Dict, Iterator, List, Optional, Sequence, Tuple, Union

import numpy as np
import torch
import torch.nn.functional as F

from monsterpp.data.formats import read_image
from monsterpp import tiling
from monsterpp.errors import InputError
from monsterpp.precision import autocast, channels_last_, check_precision, resolve_runtime, warn_if_emulated
from monsterpp.results import MonoRunner, StereoResult

__all__ = ["InputPadder", "predict", "PreparedPair", "prepare_pair", "TorchRunner", "run_network", "finish_outputs",
           "disparity_to_depth", "disparity_to_pointcloud"]

ImageInput = Union[np.ndarray, torch.Tensor, str, "os.PathLike[str]"]


class InputPadder:
    """Pad ``(B, C, H, W)`` tensors to multiples of ``divis_by`` and crop results back exactly.

    The padding is split evenly between top/bottom and left/right (the larger half at the bottom and
    right) with replicated edge pixels: the "sintel" mode of RAFT, RAFT-Stereo and IGEV, which the
    released MonSter++ checkpoints were evaluated with. Centring keeps the image's own borders away from
    the artificial ones on every side, and replication adds no false edges to match against.
    """

    def __init__(self, shape: Sequence[int], divis_by: int = 32) -> None:
        if len(shape) < 2:
            raise InputError(f"InputPadder needs a shape ending in (H, W), got {tuple(shape)}")
        if divis_by < 1:
            raise InputError(f"divis_by must be positive, got {divis_by}")
        self.height, self.width = int(shape[-2]), int(shape[-1])
        pad_h = (-self.height) % divis_by
        pad_w = (-self.width) % divis_by
        # F.pad order: (left, right, top, bottom).
        self.pad: Tuple[int, int, int, int] = (pad_w // 2, pad_w - pad_w // 2, pad_h // 2, pad_h - pad_h // 2)

    @property
    def padded_shape(self) -> Tuple[int, int]:
        left, right, top, bottom = self.pad
        return self.height + top + bottom, self.width + left + right

    def pad_tensors(self, *tensors: torch.Tensor) -> List[torch.Tensor]:
        """Pad each ``(B, C, H, W)`` tensor to ``(B, C, H', W')``."""
        out = []
        for t in tensors:
            if t.dim() != 4 or tuple(t.shape[-2:]) != (self.height, self.width):
                raise InputError(
                    f"InputPadder was built for {self.height}x{self.width}, got a tensor of shape {tuple(t.shape)}"
                )
            out.append(F.pad(t, self.pad, mode="replicate") if any(self.pad) else t)
        return out

    def unpad(self, t: torch.Tensor) -> torch.Tensor:
        """Crop ``(..., H', W')`` back to ``(..., H, W)``."""
        left, _, top, _ = self.pad
        if tuple(t.shape[-2:]) != self.padded_shape:
            raise InputError(f"unpad expects a padded size of {self.padded_shape}, got {tuple(t.shape[-2:])}")
        return t[..., top : top + self.height, left : left + self.width]


def _model_device(model: torch.nn.Module) -> torch.device:
    for tensor in model.parameters():
        return tensor.device
    for tensor in model.buffers():
        return tensor.device
    return torch.device("cpu")


def _to_batch(image: ImageInput, name: str) -> Tuple[torch.Tensor, bool]:
    """Return ``(tensor (B, 3, H, W) float32 0..255 on the CPU or its own device, was_batched)``."""
    if isinstance(image, (str, os.PathLike)):
        image = read_image(image)
    if isinstance(image, np.ndarray):
        if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            raise InputError(
                f"{name} image as a numpy array must be uint8 RGB of shape (H, W, 3), "
                f"got {image.dtype} of shape {tuple(image.shape)}"
            )
        return torch.from_numpy(np.ascontiguousarray(image)).permute(2, 0, 1)[None].float(), False
    if isinstance(image, torch.Tensor):
        batched = image.dim() == 4
        if image.dim() not in (3, 4) or image.shape[-3] != 3:
            raise InputError(
                f"{name} image as a tensor must be (3, H, W) or (B, 3, H, W) RGB, got shape {tuple(image.shape)}"
            )
        if image.dtype == torch.uint8:
            image = image.float()
        elif not image.is_floating_point():
            raise InputError(f"{name} image tensor must be uint8 or floating point in [0, 255], got {image.dtype}")
        t = image if batched else image[None]
        return t.to(torch.float32), batched
    raise InputError(f"{name} image must be a path, a numpy array or a torch tensor, got {type(image).__name__}")


def _check_call(model: torch.nn.Module, runtime: Any, precision: str, device: Any, mono: bool, confidence: bool,
                iters: Optional[int], max_disp: Optional[int]) -> Tuple[Any, str, bool]:
    """:func:`predict`'s options checked against the model and the runtime: ``(runtime or None for this
    module's own TorchRunner, precision, confidence)``; what does not fit raises one line."""
    rt = resolve_runtime(runtime)
    precision = check_precision(precision, *(() if rt is None else (rt.precisions, rt.name)))
    if rt is not None and rt.exported:
        rt.check_device(device)
        if mono and not rt.supports_mono_output:
            raise InputError(f"`runtime` {rt.name} does not export the monocular branch's maps; they need "
                             "`runtime` torch")
    if confidence and not getattr(model, "supports_confidence", False):
        raise InputError(f"{type(model).__name__} does not compute a confidence (it does not declare "
                         "supports_confidence); use a MonSter++ or RT-MonSter++ model")
    if iters is not None and int(iters) < 1:
        raise InputError(f"iters must be at least 1, got {iters}")
    if max_disp is not None and int(max_disp) < 1:
        raise InputError(f"max_disp must be at least 1, got {max_disp}")
    return rt, precision, confidence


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
            ``"512M"``): runtime, weights and working memory, as :func:`monsterpp.tiling.estimate_bytes`
            estimates them from measured per-pixel figures.
            When the whole image would exceed it, the pair runs as overlapping full-width row strips
            (:mod:`monsterpp.tiling`; each strip keeps every epipolar line whole) whose height fits it.
            ``None``: the whole image in one pass.
        strip_rows, strip_overlap: run in row strips of exactly ``strip_rows`` rows (a multiple of 32,
            of the padded image) sharing ``strip_overlap`` rows (default 64, at most half a strip), blended
            linearly; ``strip_rows`` overrides ``max_memory``.
        runtime: what runs the network: ``"torch"`` (default, the model's forward), ``"onnxruntime"`` or
            ``"openvino"`` (the model's exported graph, cached under ``$MONSTERPP_CACHE``; CPU), by name
            (:data:`monsterpp.precision.RUNTIMES`) or as a configured object
            (:mod:`monsterpp.runtimes`: threads, weights file, dynamic shape). ``precision="int8"`` is
            OpenVINO's; a runtime refuses what it does not support in one line.
        mono: also return the monocular branch's maps of the left view: the prior's relative inverse
            depth and that map globally aligned to the disparity (:mod:`monsterpp.results`; in row strips
            the maps are aligned per strip). Needs a model with a monocular prior.

    Returns:
        float32 disparity in pixels: ``(H, W)`` for unbatched inputs, ``(B, H, W)`` for ``(B, 3, H, W)`` tensors;
        with ``confidence`` (or ``lr_check``) or ``mono`` a :class:`~monsterpp.results.StereoResult` with fields
        ``disparity``, ``confidence`` (in [0, 1]), ``mono`` and ``mono_disparity`` of that shape (``None``
        where not asked for), which is also the pair ``(disparity, confidence)``.
    """
    rt, precision, confidence = _check_call(model, runtime, precision, device, mono, confidence or lr_check,
                                            iters, max_disp)
    exported = rt is not None and rt.exported
    eager_precision = "fp32" if exported else precision  # a graph runtime applies its precision itself
    pair = prepare_pair(model, left, right, device=device, init_disp=init_disp, precision=eager_precision)
    rows, overlap = tiling.resolve_strips(model, pair.left.shape, max_memory, strip_rows, strip_overlap)
    if max_memory is not None:
        from monsterpp.hostmem import limit_heap_retention

        limit_heap_retention()  # a memory budget asked for: freed maps go back to the OS at once
    call = dict(iters=iters, max_disp=max_disp, confidence=confidence, lr_check=lr_check)
    runner = TorchRunner(model, **call) if rt is None else rt.runner(model, precision=precision, **call)
    if mono:
        runner = MonoRunner(runner, model)
    with _eval_mode(model), torch.inference_mode(), autocast(pair.device, eager_precision):
        out, conf = run_network(runner, pair, rows, overlap)
    if not mono:
        return finish_outputs(pair, out, conf, as_result=confidence)
    strips = rows is not None and len(tiling.plan_strips(pair.left.shape[-2], rows, overlap)) > 1
    out, mono_disp, mono_depth = MonoRunner.split(out, strips)
    return finish_outputs(pair, out, conf, mono=(mono_depth, mono_disp))


# ------------------------------------------------------------------------------ the pipeline's steps
@dataclass
class PreparedPair:
    """A pair ready for the network: ``left``, ``right`` float32 ``(B, 3, H', W')`` in [0, 255] on
    ``device``, padded by ``padder`` to multiples of 32; ``init_disp`` ``(B, 1, H', W')`` or ``None``;
    ``batched``: whether the caller passed a batch (the result keeps the batch axis then)."""

    left: torch.Tensor
    right: torch.Tensor
    init_disp: Optional[torch.Tensor]
    padder: InputPadder
    batched: bool
    device: torch.device


def prepare_pair(model: torch.nn.Module, left: ImageInput, right: ImageInput, *,
                 device: Optional[Union[str, torch.device]] = None,
                 init_disp: Optional[Union[np.ndarray, torch.Tensor]] = None,
                 precision: str = "fp32") -> PreparedPair:
    """Step 1 of :func:`predict`: read and check the views, move the model and them to the device, pad.

    Under ``precision="bf16"`` the model's 2-D convolution weights and the views are made
    channels-last, the layout of oneDNN's fast bf16 kernels."""
    lt, batched = _to_batch(left, "left")
    rt, _ = _to_batch(right, "right")
    if lt.shape != rt.shape:
        raise InputError(
            f"left and right images differ in size: left is {_describe(lt)}, right is {_describe(rt)}; "
            "a rectified stereo pair has two views of the same size"
        )
    if device is not None:
        try:
            device = torch.device(device)
        except (RuntimeError, TypeError) as e:
            raise InputError(f"invalid device {device!r}: {e}") from None
        model.to(device)
    target = _model_device(model)
    padder = InputPadder(lt.shape, divis_by=32)
    lt, rt = padder.pad_tensors(lt.to(target), rt.to(target))
    init = None
    if init_disp is not None:
        (init,) = padder.pad_tensors(_init_batch(init_disp, lt.shape[0], padder).to(target))
    if precision == "bf16":
        warn_if_emulated(target, precision)
        channels_last_(model)
        lt, rt = (t.contiguous(memory_format=torch.channels_last) for t in (lt, rt))
    return PreparedPair(lt, rt, init, padder, batched, target)


class TorchRunner:
    """Step 2 of :func:`predict`, the network itself: the model's test-mode forward on a padded batch.

    ``runner(left, right, init_disp) -> (disparity, confidence or None)``, all ``(B, 1, H, W)`` at the
    padded size (``init_disp`` may be ``None``). With ``confidence`` the model's own confidence comes
    back; ``lr_check`` multiplies it by a left-right consistency factor from a second pass on the
    mirrored, swapped pair. Another execution back-end replaces this object."""

    def __init__(self, model: torch.nn.Module, *, iters: Optional[int] = None, max_disp: Optional[int] = None,
                 confidence: bool = False, lr_check: bool = False) -> None:
        self.model, self.iters, self.max_disp = model, iters, max_disp
        self.confidence, self.lr_check = confidence or lr_check, lr_check

    def __call__(self, left: torch.Tensor, right: torch.Tensor, init: Optional[torch.Tensor]
                 ) -> Tuple[torch.Tensor, Optional[torch.Tensor]]:
        kw: Dict[str, Any] = {} if init is None else {"init_disp": init}
        call = dict(iters=self.iters, test_mode=True, max_disp=self.max_disp)
        if not self.confidence:
            return self.model(left, right, **call, **kw), None
        out, conf = self.model(left, right, return_confidence=True, **call, **kw)
        return out, self._lr_checked(left, right, out, conf)

    def with_prior(self, left: torch.Tensor, right: torch.Tensor, init: Optional[torch.Tensor]
                   ) -> Tuple[torch.Tensor, Optional[torch.Tensor], torch.Tensor]:
        """The same pass through the model's stages (``begin`` -> ``step`` x N -> ``finish``), also
        returning the prior's relative inverse depth of the left view ``(B, 1, H, W)`` that ``begin``
        computed (for a model that declares ``keeps_prior_map``)."""
        model = self.model
        kw: Dict[str, Any] = {} if init is None else {"init_disp": init}
        st = model.begin(left, right, max_disp=self.max_disp, test_mode=True, return_confidence=self.confidence,
                         **kw)
        for kind in model.step_kinds(model.config.iters if self.iters is None else int(self.iters)):
            model.step(st, kind)
        out = model.finish(st)
        out, conf = out if self.confidence else (out, None)
        return out, self._lr_checked(left, right, out, conf), st.depth_mono

    def _lr_checked(self, left: torch.Tensor, right: torch.Tensor, out: torch.Tensor,
                    conf: Optional[torch.Tensor]) -> Optional[torch.Tensor]:
        if self.lr_check:
            conf = conf * _lr_factor(self.model, left, right, out, iters=self.iters, max_disp=self.max_disp)
        return conf


def run_network(runner: Callable[..., Tuple[torch.Tensor, Optional[torch.Tensor]]], pair: PreparedPair,
                rows: Optional[int] = None, overlap: int = tiling.DEFAULT_OVERLAP
                ) -> Tuple[torch.Tensor, Optional[torch.Tensor]]:
    """Step 2 around the runner: one whole-image pass (``rows=None``) or overlapping row strips of
    ``rows`` rows (:func:`monsterpp.tiling.predict_in_strips`). Returns ``(B, 1, H', W')`` maps."""
    if rows is None:
        return runner(pair.left, pair.right, pair.init_disp)
    return tiling.predict_in_strips(runner, pair.left, pair.right, rows, overlap, pair.init_disp)


def finish_outputs(pair: PreparedPair, out: Any, conf: Any, *, mono: Optional[Tuple[torch.Tensor, torch.Tensor]] = None,
                   as_result: bool = True) -> Union[np.ndarray, StereoResult]:
    """Step 3 of :func:`predict`: check what the network returned, crop the padding, float32 numpy
    ``(H, W)`` (or ``(B, H, W)`` for a batch). With a confidence or ``mono`` maps (``(mono, mono_disparity)``,
    each ``(B, 1, H', W')``), a :class:`~monsterpp.results.StereoResult` (unless ``as_result`` is False: then
    the pair ``(disparity, confidence)`` or the disparity alone)."""
    expected = (pair.left.shape[0], 1) + pair.padder.padded_shape
    for what, t in (("disparity", out), ("confidence", conf)):
        if (t is not None or what == "disparity") and (not isinstance(t, torch.Tensor) or tuple(t.shape) != expected):
            got = tuple(t.shape) if isinstance(t, torch.Tensor) else type(t).__name__
            raise InputError(f"the model returned {got}, expected {what} of shape {expected} (B, 1, H, W)")

    def crop(t: Optional[torch.Tensor]) -> Optional[np.ndarray]:
        if t is None:
            return None
        a = pair.padder.unpad(t)[:, 0].float().cpu().numpy()
        return a if pair.batched else a[0]

    disp, c = crop(out), crop(conf)
    if mono is None and (conf is None or not as_result):
        return disp if conf is None else (disp, c)
    m, md = (None, None) if mono is None else (crop(mono[0]), crop(mono[1]))
    return StereoResult(disp, c, m, md)


@contextlib.contextmanager
def _eval_mode(model: torch.nn.Module) -> Iterator[None]:
    """Eval mode for the call (BatchNorm/dropout in training mode would make results depend on the
    batch), restored afterwards."""
    was_training = model.training
    model.eval()
    try:
        yield
    finally:
        model.train(was_training)


def _lr_factor(model: torch.nn.Module, left: torch.Tensor, right: torch.Tensor, disp_left: torch.Tensor,
               **kw: Any) -> torch.Tensor:
    """Left-right consistency of ``disp_left`` against the right-view disparity, which the model gives
    for the mirrored pair with the views swapped (the mirrored right view is then a left view)."""
    from monsterpp.models.confidence import left_right_consistency

    flipped = model(right.flip(-1), left.flip(-1), test_mode=True, **kw)
    return left_right_consistency(disp_left, flipped.flip(-1))


def _init_batch(init_disp: Union[np.ndarray, torch.Tensor], batch: int, padder: InputPadder) -> torch.Tensor:
    """A warm-start disparity as float32 ``(B, 1, H, W)``, checked against the images' batch and size."""
    t = torch.as_tensor(np.asarray(init_disp) if not isinstance(init_disp, torch.Tensor) else init_disp)
    size = (padder.height, padder.width)
    if t.dim() == 2:
        t = t[None, None]
    elif t.dim() == 3:
        t = t[:, None]
    if t.dim() != 4 or t.shape[1] != 1 or tuple(t.shape[-2:]) != size or t.shape[0] not in (1, batch):
        raise InputError(f"init_disp must be a disparity map of the images' size {size[0]}x{size[1]} "
                         f"((H, W), (B, H, W) or (B, 1, H, W) with B = {batch}), got shape {tuple(t.shape)}")
    if t.is_complex() or t.dtype == torch.bool:
        raise InputError(f"init_disp must hold real disparities in pixels, got {t.dtype}")
    t = t.to(torch.float32)
    if not bool(torch.isfinite(t).all()):
        raise InputError("init_disp holds NaN or infinite values; a warm start needs a finite disparity everywhere")
    return t.expand(batch, 1, *size).contiguous()


def _describe(t: torch.Tensor) -> str:
    size = f"{t.shape[-2]}x{t.shape[-1]} (HxW)"
    return size if t.shape[0] == 1 else f"{size} with batch {t.shape[0]}"


def disparity_to_depth(
    disparity: Union[np.ndarray, torch.Tensor], focal_px: float, baseline_m: float
) -> Union[np.ndarray, torch.Tensor]:
    """Depth ``focal_px * baseline_m / disparity`` (unit of the baseline), any shape.

    ``inf`` where the disparity is not positive (no parallax means infinitely far) or not finite, the
    convention of :func:`monsterpp.data.encodings.disparity_to_depth`, which the numpy path calls.
    A numpy input gives a float32 array; a tensor gives a tensor of its floating dtype on its device.
    """
    if not (focal_px > 0 and baseline_m > 0):
        raise InputError(f"focal_px and baseline_m must be positive, got {focal_px} and {baseline_m}")
    if isinstance(disparity, torch.Tensor):
        d = disparity if disparity.is_floating_point() else disparity.float()
        ok = d > 0  # False for NaN as well
        return torch.where(ok, (focal_px * baseline_m) / torch.where(ok, d, torch.ones_like(d)), torch.inf)
    from monsterpp.data.encodings import disparity_to_depth as _depth

    return _depth(np.asarray(disparity), focal_px, baseline_m)


def disparity_to_pointcloud(
    disparity: np.ndarray,
    K: np.ndarray,
    baseline: float,
    image: Optional[np.ndarray] = None,
    *,
    max_depth: Optional[float] = None,
    doffs: float = 0.0,
    valid: Optional[np.ndarray] = None,
) -> Tuple[np.ndarray, Optional[np.ndarray]]:
    """Back-project a left-view disparity map ``(H, W)`` into camera-frame 3-D points.

    Args:
        K: 3x3 intrinsics of the (rectified) left camera; ``fx = K[0,0]``, ``fy = K[1,1]``, ``(cx, cy) = K[:2, 2]``.
        baseline: distance between the camera centres; the points come out in the same unit.
        image: optional uint8 ``(H, W, 3)`` left image to colour the points.
        max_depth: drop points farther than this (far points from tiny disparities are mostly noise).
        doffs: ``cx_right - cx_left`` in pixels (Middlebury ``calib.txt``): depth is ``fx B / (d + doffs)``.
        valid: optional boolean ``(H, W)`` mask; pixels where it is False are dropped (e.g. low confidence).

    Returns:
        ``(points (N, 3) float32, colors (N, 3) uint8 or None)`` for the N valid pixels in row-major order;
        x right, y down, z forward (the OpenCV camera frame).
    """
    d = np.asarray(disparity, dtype=np.float32)
    if d.ndim != 2:
        raise InputError(f"disparity must be (H, W), got shape {tuple(d.shape)}")
    K = np.asarray(K, dtype=np.float64)
    if K.shape != (3, 3):
        raise InputError(f"K must be a 3x3 intrinsics matrix, got shape {tuple(K.shape)}")
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    depth = disparity_to_depth(d + np.float32(doffs) if doffs else d, float(fx), float(baseline))
    ok = np.isfinite(depth) & (depth > 0)
    if max_depth is not None:
        ok &= depth <= max_depth
    if valid is not None:
        valid = np.asarray(valid, dtype=bool)
        if valid.shape != d.shape:
            raise InputError(f"valid mask must have the disparity's shape {d.shape}, got {tuple(valid.shape)}")
        ok &= valid
    v, u = np.nonzero(ok)
    z = depth[v, u].astype(np.float64)
    points = np.stack([(u - cx) * z / fx, (v - cy) * z / fy, z], axis=1).astype(np.float32)
    colors = None
    if image is not None:
        image = np.asarray(image)
        if image.shape != d.shape + (3,) or image.dtype != np.uint8:
            raise InputError(
                f"image must be uint8 of shape {d.shape + (3,)} to colour the points, "
                f"got {image.dtype} {tuple(image.shape)}"
            )
        colors = image[v, u]
    return points, colors
