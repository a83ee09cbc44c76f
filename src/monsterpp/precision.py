"""Inference precision: float32, or bfloat16 autocast with channels-last layouts.

bfloat16 pays on CPUs with AMX / AVX512-BF16, where oneDNN's bf16 convolutions are several times
faster than float32 ones, but only with channels-last tensors (NCHW bf16 is barely faster than
float32). Under :func:`autocast` convolutions and matrix products run in bfloat16; the models keep in
float32 what would lose accuracy there: the softmaxes over disparity hypotheses and over the convex
upsampling weights, the disparity regression, the monocular alignment fit, the sampling coordinates
of the lookups and warps, and the disparity iterate itself (every residual is added to a float32
state). See the "Speed and precision" section of the README for measured differences.
"""

from __future__ import annotations

import contextlib
from typing import ContextManager, Tuple

import torch
import torch.nn as nn

from .errors import InputError

__all__ = ["PRECISIONS", "check_precision", "autocast", "channels_last_"]

PRECISIONS: Tuple[str, ...] = ("fp32", "bf16")


def check_precision(precision: str) -> str:
    """Return ``precision`` if it is one of :data:`PRECISIONS`, else raise :class:`InputError` naming it."""
    if not isinstance(precision, str) or precision not in PRECISIONS:
        raise InputError(f"precision must be one of {', '.join(PRECISIONS)}, got {precision!r}")
    return precision


def autocast(device: torch.device, precision: str) -> ContextManager:
    """The autocast region for ``precision`` on ``device`` (a no-op context for ``"fp32"``)."""
    if check_precision(precision) == "fp32":
        return contextlib.nullcontext()
    return torch.autocast(device.type, dtype=torch.bfloat16)


def channels_last_(model: nn.Module) -> nn.Module:
    """2-D convolution weights in channels-last layout, in place (3-D ones keep theirs); returns ``model``.

    Only the memory layout changes, never a value. With inputs in that layout too, oneDNN's bf16
    kernels run several times faster on CPU; the layout propagates through the network from the
    first convolution on.
    """
    for m in model.modules():
        if isinstance(m, (nn.Conv2d, nn.ConvTranspose2d)) and m.weight.dim() == 4:
            m.weight.data = m.weight.data.contiguous(memory_format=torch.channels_last)
    return model
