"""The steps around the network that every way of running a stereo model shares.

:func:`prepare_pair` (read, check, move, pad) -> :func:`run_network` with a runner (``runner(left, right,
init) -> (disparity, confidence or None)`` on padded ``(B, 3, H, W)`` tensors: one pass or row strips)
-> :func:`finish_outputs` (check, crop, numpy). :class:`monsterpp.Predictor` composes them around a
model's stages; another input source or execution back-end replaces one of them.
"""

from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass
from typing import Any, Callable, Iterator, List, Optional, Sequence, Tuple, Union

import numpy as np
import torch
import torch.nn.functional as F

from monsterpp.core.errors import InputError
from monsterpp.core.precision import channels_last_, warn_if_emulated
from monsterpp.inference import tiling
from monsterpp.inference.results import StereoResult
from monsterpp.io.formats import read_image

__all__ = ["InputPadder", "PreparedPair", "prepare_pair", "run_network", "finish_outputs", "ImageInput", "views_differ"]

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
    """Step 1: read and check the views, move the model and them to the device, pad.

    Under ``precision="bf16"`` the model's 2-D convolution weights and the views are made
    channels-last, the layout of oneDNN's fast bf16 kernels."""
    lt, batched = _to_batch(left, "left")
    rt, _ = _to_batch(right, "right")
    if lt.shape != rt.shape:
        raise views_differ(_describe(lt), _describe(rt))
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


def run_network(runner: Callable[..., Tuple[torch.Tensor, Optional[torch.Tensor]]], pair: PreparedPair,
                rows: Optional[int] = None, overlap: int = tiling.DEFAULT_OVERLAP
                ) -> Tuple[torch.Tensor, Optional[torch.Tensor]]:
    """Step 2 around the runner: one whole-image pass (``rows=None``) or overlapping row strips of
    ``rows`` rows (:func:`monsterpp.inference.tiling.predict_in_strips`). Returns ``(B, 1, H', W')`` maps."""
    if rows is None:
        return runner(pair.left, pair.right, pair.init_disp)
    return tiling.predict_in_strips(runner, pair.left, pair.right, rows, overlap, pair.init_disp)


def finish_outputs(pair: PreparedPair, out: Any, conf: Any, *, mono: Optional[Tuple[torch.Tensor, torch.Tensor]] = None,
                   as_result: bool = True) -> Union[np.ndarray, StereoResult]:
    """Step 3: check what the network returned, crop the padding, float32 numpy
    ``(H, W)`` (or ``(B, H, W)`` for a batch). With a confidence or ``mono`` maps (``(mono, mono_disparity)``,
    each ``(B, 1, H', W')``), a :class:`~monsterpp.inference.results.StereoResult` (unless ``as_result`` is False: then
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


def views_differ(left: str, right: str) -> InputError:
    """The error of two views of different sizes (``left``, ``right``: their sizes as ``HxW (HxW)``)."""
    return InputError(f"left and right images differ in size: left is {left}, right is {right}; a rectified "
                      "stereo pair has two views of the same size")


def _describe(t: torch.Tensor) -> str:
    size = f"{t.shape[-2]}x{t.shape[-1]} (HxW)"
    return size if t.shape[0] == 1 else f"{size} with batch {t.shape[0]}"
