"""Choosing the device a model runs on."""

from __future__ import annotations

from typing import Optional, Union

import torch

from monsterpp.errors import InputError

__all__ = ["resolve_device"]


def resolve_device(name: Optional[Union[str, torch.device]] = "auto") -> torch.device:
    """``"auto"`` (or ``None``): CUDA when this PyTorch sees a GPU, else the CPU; otherwise the named
    device (``cpu``, ``cuda``, ``cuda:N``, ...). A CUDA device on a machine without one, or a name
    PyTorch does not know, raises :class:`~monsterpp.errors.InputError` naming the ``device`` argument."""
    if name is None or name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(name)
    except (RuntimeError, TypeError):
        raise InputError(f"unknown `device` {name!r}; use auto, cpu, cuda or cuda:N") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise InputError(f"`device` {name} was requested, but this PyTorch build sees no CUDA GPU")
    return device
