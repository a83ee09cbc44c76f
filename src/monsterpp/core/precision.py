"""Inference precision: float32, or bfloat16 autocast with channels-last layouts.

bfloat16 pays on CPUs with AMX / AVX512-BF16, where oneDNN's bf16 convolutions are several times
faster than float32 ones, but only with channels-last tensors (NCHW bf16 is barely faster than
float32). Under :func:`autocast` convolutions and matrix products run in bfloat16; the models keep in
float32 what would lose accuracy there: the softmaxes over disparity hypotheses and over the convex
upsampling weights, the disparity regression, the monocular alignment fit, the sampling coordinates
of the lookups and warps, and the disparity iterate itself (every residual is added to a float32
state). The documentation's performance page ("Speed and precision") has the measured differences.

``int8`` (:data:`ALL_PRECISIONS`) is post-training quantisation, which only an exported-graph runtime
does (OpenVINO with NNCF). Which runtime runs which precisions each runtime declares
(:data:`monsterpp.runtimes.RUNTIMES`; :func:`monsterpp.runtimes.check_precision`). This module imports
torch only inside the functions that need it, so that a deployment without torch can read these tables.
"""

from __future__ import annotations

import contextlib
import warnings
from typing import TYPE_CHECKING, ContextManager, Sequence, Tuple, Union

from .errors import InputError

if TYPE_CHECKING:
    import torch
    import torch.nn as nn

__all__ = ["PRECISIONS", "ALL_PRECISIONS", "check_precision", "autocast",
           "channels_last_", "bf16_is_native", "cpu_isa", "warn_if_emulated", "SlowPrecisionWarning"]

#: What eager PyTorch runs (``runtime="torch"``).
PRECISIONS: Tuple[str, ...] = ("fp32", "bf16")
#: Every precision some runtime runs: ``int8`` is OpenVINO's post-training quantisation.
ALL_PRECISIONS: Tuple[str, ...] = ("fp32", "bf16", "int8")


def check_precision(precision: str, allowed: Sequence[str] = PRECISIONS, runtime: str = "torch",
                    elsewhere: Sequence[str] = ()) -> str:
    """Return ``precision`` if it is one of ``allowed`` (default :data:`PRECISIONS`), else raise
    :class:`InputError` naming it: a precision of :data:`ALL_PRECISIONS` says which runtimes run it
    (``elsewhere``; :func:`monsterpp.runtimes.check_precision` passes the registered ones)."""
    if not isinstance(precision, str) or precision not in allowed:
        if precision in ALL_PRECISIONS:
            others = [n for n in elsewhere if n != runtime]
            where = f" (`runtime` {' or '.join(others)})" if others else ""
            raise InputError(f"`runtime` {runtime} does not run `precision` {precision}{where}; it runs "
                             f"{', '.join(allowed)}")
        raise InputError(f"precision must be one of {', '.join(allowed)}, got {precision!r}")
    return precision


class SlowPrecisionWarning(UserWarning):
    """bf16 was asked for on a device that has no native bf16 arithmetic (it works, but slowly)."""


def bf16_is_native(device: Union[str, torch.device]) -> bool:
    """Whether ``device`` computes bf16 natively: a CUDA GPU that supports it, or a CPU on which oneDNN
    has bf16 kernels (AVX-512 with BF16 / AMX on x86, or Arm's bf16 extension). On other CPUs (AVX2-only
    x86, for one) oneDNN falls back to reference kernels: on a 2-core AVX2 AMD EPYC, RT-MonSter++ at
    384x1248 took 72 s in bf16 against 11.6 s in fp32 (``benchmarks/bench_speed.py --models rt``), and a
    training step of the default model's recipe about 160 s against 20-40 s. Devices this cannot tell
    about count as native (no warning rather than a false one)."""
    import torch

    device = torch.device(device)
    if device.type == "cuda":
        return bool(torch.cuda.is_available() and torch.cuda.is_bf16_supported())
    if device.type == "cpu":
        try:
            return bool(torch.ops.mkldnn._is_mkldnn_bf16_supported())
        except (AttributeError, RuntimeError):  # an op that a future PyTorch may rename
            return True
    return True


def cpu_isa(cpuinfo: str = "/proc/cpuinfo") -> str:
    """The best of the instruction sets that decide CPU speed here, as ``/proc/cpuinfo`` names them:
    ``amx_bf16`` (fast bf16), ``avx512_bf16`` (native bf16), ``avx512f``, ``avx2``; ``unknown`` where the file
    cannot be read (not Linux) or names none of them. Benchmarks and run summaries record it."""
    try:
        with open(cpuinfo, encoding="utf-8", errors="replace") as f:
            flags = set()
            for line in f:
                if line.startswith("flags"):
                    flags.update(line.split(":", 1)[-1].split())
                    break
    except OSError:
        return "unknown"
    return next((isa for isa in ("amx_bf16", "avx512_bf16", "avx512f", "avx2") if isa in flags), "unknown")


def warn_if_emulated(device: Union[str, torch.device], precision: str) -> bool:
    """Warn (:class:`SlowPrecisionWarning`) when ``precision`` is ``"bf16"`` and ``device`` has no native
    bf16 (:func:`bf16_is_native`); returns whether it warned. The result is still correct, only slow."""
    import torch

    if precision != "bf16" or bf16_is_native(device):
        return False
    device = torch.device(device)
    what = ("this CPU has no native bfloat16 kernels (no AVX-512 BF16 / AMX)" if device.type == "cpu"
            else "this device has no native bfloat16 arithmetic")
    fix = "training: train.cpu_precision=fp32" if device.type == "cpu" else "training: train.precision=fp32"
    warnings.warn(f"bf16 on {device}: {what}, so bf16 runs far slower than fp32 here; use precision fp32 "
                  f"(CLI: --precision fp32, {fix})", SlowPrecisionWarning, stacklevel=3)
    return True


def autocast(device: torch.device, precision: str) -> ContextManager:
    """The autocast region for ``precision`` on ``device`` (a no-op context for ``"fp32"``)."""
    if check_precision(precision) == "fp32":
        return contextlib.nullcontext()
    import torch

    return torch.autocast(device.type, dtype=torch.bfloat16)


def channels_last_(model: nn.Module) -> nn.Module:
    """2-D convolution weights in channels-last layout, in place (3-D ones keep theirs); returns ``model``.

    Only the memory layout changes, never a value. With inputs in that layout too, oneDNN's bf16
    kernels run several times faster on CPU; the layout propagates through the network from the
    first convolution on.
    """
    import torch
    import torch.nn as nn

    for m in model.modules():
        if isinstance(m, (nn.Conv2d, nn.ConvTranspose2d)) and m.weight.dim() == 4:
            m.weight.data = m.weight.data.contiguous(memory_format=torch.channels_last)
    return model
