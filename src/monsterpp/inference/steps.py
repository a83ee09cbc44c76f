"""The steps around the network that every way of running a stereo model shares.

:func:`prepare_pair` (read, check, pad: torch tensors on the model's device for eager PyTorch, numpy arrays
for a graph runtime) -> :func:`run_network` with a runner (``runner(left, right, init) -> (disparity,
confidence or None)`` on padded ``(B, 3, H, W)`` arrays: one pass or row strips) -> :func:`finish_outputs`
(check, crop, numpy). One padder (:class:`~monsterpp.runtimes.padding.InputPadder`) serves both kinds of
array, so a graph runtime's call goes numpy -> graph -> numpy. :class:`monsterpp.Predictor` composes
the steps around a model's stages; another input source or execution back-end replaces one of them.
"""

from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass
from typing import Any, Callable, Iterator, Optional, Tuple, Union

import numpy as np
import torch

from monsterpp.core.errors import InputError
from monsterpp.core.precision import channels_last_, warn_if_emulated
from monsterpp.core.types import is_tensor
from monsterpp.inference import tiling
from monsterpp.inference.results import StereoResult
from monsterpp.io.formats import read_image
from monsterpp.runtimes.padding import InputPadder, views_differ

__all__ = ["InputPadder", "PreparedPair", "prepare_pair", "run_network", "finish_outputs", "ImageInput",
           "views_differ", "eval_mode", "model_device"]

ImageInput = Union[np.ndarray, torch.Tensor, str, "os.PathLike[str]"]


def model_device(model: torch.nn.Module) -> torch.device:
    """The device of the model's first parameter (or buffer); the CPU for a model without any."""
    for tensor in model.parameters():
        return tensor.device
    for tensor in model.buffers():
        return tensor.device
    return torch.device("cpu")


def _to_batch(image: ImageInput, name: str, arrays: bool) -> Tuple[Any, bool]:
    """``(array (B, 3, H, W) float32 in 0..255, was_batched)``: with ``arrays`` numpy (a tensor's copied
    to the host), else a tensor (a numpy array's on the CPU, a tensor's on its own device)."""
    if isinstance(image, (str, os.PathLike)):
        image = read_image(image)
    if isinstance(image, np.ndarray):
        if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            raise InputError(
                f"{name} image as a numpy array must be uint8 RGB of shape (H, W, 3), "
                f"got {image.dtype} of shape {tuple(image.shape)}"
            )
        if arrays:
            return np.ascontiguousarray(image.transpose(2, 0, 1)[None], dtype=np.float32), False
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
        t = (image if batched else image[None]).to(torch.float32)
        return (t.detach().cpu().numpy() if arrays else t), batched
    raise InputError(f"{name} image must be a path, a numpy array or a torch tensor, got {type(image).__name__}")


@dataclass
class PreparedPair:
    """A pair ready for the network: ``left``, ``right`` float32 ``(B, 3, H', W')`` in [0, 255], padded by
    ``padder`` to multiples of 32, and ``init_disp`` ``(B, 1, H', W')`` or ``None``: torch tensors on
    ``device`` (eager PyTorch) or numpy arrays (a graph runtime; ``device`` is then ``None``); ``batched``:
    whether the caller passed a batch (the result keeps the batch axis then)."""

    left: Any
    right: Any
    init_disp: Optional[Any]
    padder: InputPadder
    batched: bool
    device: Optional[torch.device]


def prepare_pair(model: Optional[torch.nn.Module], left: ImageInput, right: ImageInput, *,
                 device: Optional[Union[str, torch.device]] = None,
                 init_disp: Optional[Union[np.ndarray, torch.Tensor]] = None,
                 precision: str = "fp32") -> PreparedPair:
    """Step 1: read and check the views, pad. With a ``model`` (eager PyTorch) the model and the views go
    to ``device`` (default: the model's) as tensors; ``model=None`` (a graph runtime) gives numpy arrays.

    Under ``precision="bf16"`` the model's 2-D convolution weights and the views are made
    channels-last, the layout of oneDNN's fast bf16 kernels."""
    lt, batched = _to_batch(left, "left", model is None)
    rt, _ = _to_batch(right, "right", model is None)
    if lt.shape != rt.shape:
        raise views_differ(_describe(lt), _describe(rt))
    padder = InputPadder(lt.shape, divis_by=32)
    init = None if init_disp is None else _init_batch(init_disp, lt.shape[0], padder)
    if model is None:
        lt, rt = padder.pad_tensors(lt, rt)
        if init is not None:
            (init,) = padder.pad_tensors(init.numpy())
        return PreparedPair(lt, rt, init, padder, batched, None)
    if device is not None:
        try:
            device = torch.device(device)
        except (RuntimeError, TypeError) as e:
            raise InputError(f"invalid device {device!r}: {e}") from None
        model.to(device)
    target = model_device(model)
    lt, rt = padder.pad_tensors(lt.to(target), rt.to(target))
    if init is not None:
        (init,) = padder.pad_tensors(init.to(target))
    if precision == "bf16":
        warn_if_emulated(target, precision)
        channels_last_(model)
        lt, rt = (t.contiguous(memory_format=torch.channels_last) for t in (lt, rt))
    return PreparedPair(lt, rt, init, padder, batched, target)


def run_network(runner: Callable[..., Tuple[Any, Optional[Any]]], pair: PreparedPair, rows: Optional[int] = None,
                overlap: int = tiling.DEFAULT_OVERLAP) -> Tuple[Any, Optional[Any]]:
    """Step 2 around the runner: one whole-image pass (``rows=None``) or overlapping row strips of
    ``rows`` rows (:func:`monsterpp.inference.tiling.predict_in_strips`). Returns ``(B, C, H', W')`` maps of
    the pair's kind of array."""
    if rows is None:
        return runner(pair.left, pair.right, pair.init_disp)
    return tiling.predict_in_strips(runner, pair.left, pair.right, rows, overlap, pair.init_disp)


def finish_outputs(pair: PreparedPair, out: Any, conf: Any, *,
                   mono: Optional[Tuple[Any, Any]] = None) -> StereoResult:
    """Step 3: check what the network returned, crop the padding, float32 numpy ``(H, W)`` (or ``(B, H, W)``
    for a batch): a :class:`~monsterpp.inference.results.StereoResult` of the disparity, the confidence and
    the ``mono`` maps (``(mono, mono_disparity)``, each ``(B, 1, H', W')``) where given, else ``None``."""
    expected = (pair.left.shape[0], 1) + pair.padder.padded_shape
    for what, t in (("disparity", out), ("confidence", conf)):
        array = isinstance(t, np.ndarray) or is_tensor(t)
        if (t is not None or what == "disparity") and (not array or tuple(t.shape) != expected):
            got = tuple(t.shape) if array else type(t).__name__
            raise InputError(f"the model returned {got}, expected {what} of shape {expected} (B, 1, H, W)")

    def crop(t: Any) -> Optional[np.ndarray]:
        if t is None:
            return None
        a = pair.padder.unpad(t)[:, 0]
        a = a.float().cpu().numpy() if is_tensor(a) else np.ascontiguousarray(a, dtype=np.float32)
        return a if pair.batched else a[0]

    m, md = (None, None) if mono is None else (crop(mono[0]), crop(mono[1]))
    return StereoResult(crop(out), crop(conf), m, md)


@contextlib.contextmanager
def eval_mode(model: torch.nn.Module) -> Iterator[None]:
    """Eval mode for the call (BatchNorm/dropout in training mode would make results depend on the
    batch), restored afterwards."""
    was_training = model.training
    model.eval()
    try:
        yield
    finally:
        model.train(was_training)


def _init_batch(init_disp: Union[np.ndarray, torch.Tensor], batch: int, padder: InputPadder) -> torch.Tensor:
    """A warm-start disparity as float32 ``(B, 1, H, W)`` (on the CPU unless given on a device), checked against
    the images' batch and size."""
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


def _describe(t: Any) -> str:
    size = f"{t.shape[-2]}x{t.shape[-1]} (HxW)"
    return size if t.shape[0] == 1 else f"{size} with batch {t.shape[0]}"
