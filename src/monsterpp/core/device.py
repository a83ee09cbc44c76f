"""Choosing the device a model runs on, in one process or on one rank of a ``torchrun`` job."""

from __future__ import annotations

from typing import TYPE_CHECKING, Optional, Union

import torch

from monsterpp.core.errors import InputError

if TYPE_CHECKING:
    from monsterpp.core.distributed import ShardEnv

__all__ = ["resolve_device"]


def _named(name: Optional[Union[str, torch.device]]) -> torch.device:
    if name is None or name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(name)
    except (RuntimeError, TypeError):
        raise InputError(f"unknown `device` {name!r}; use auto, cpu, cuda or cuda:N") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise InputError(f"`device` {name} was requested, but this PyTorch build sees no CUDA GPU")
    return device


def resolve_device(name: Optional[Union[str, torch.device]] = "auto", env: Optional["ShardEnv"] = None
                   ) -> torch.device:
    """The device called ``name``: ``"auto"`` (or ``None``) is CUDA when this PyTorch sees a GPU, else the
    CPU; otherwise the named device (``cpu``, ``cuda``, ``cuda:N``, ...). A CUDA device on a machine
    without one, or a name PyTorch does not know, raises :class:`~monsterpp.core.errors.InputError` naming the
    ``device`` argument.

    ``env``: this process's rank in a sharded run (:class:`~monsterpp.core.distributed.ShardEnv`). With
    several ranks, ``auto`` and ``cuda`` mean ``cuda:LOCAL_RANK`` where CUDA exists and ``auto`` the CPU
    otherwise, which then runs :func:`~monsterpp.core.distributed.threads_per_rank` threads (set here); an
    explicit ``cuda:N`` or ``cpu`` is kept."""
    if env is None or not env.distributed:
        return _named(name)
    if name in (None, "auto", "cuda"):
        if torch.cuda.is_available():
            if env.local_rank >= torch.cuda.device_count():
                raise InputError(f"LOCAL_RANK {env.local_rank} has no GPU of its own: this machine has "
                                 f"{torch.cuda.device_count()}; start at most that many processes per node")
            device = torch.device(f"cuda:{env.local_rank}")
        elif name == "cuda":
            return _named(name)  # the error: no CUDA
        else:
            device = torch.device("cpu")
    else:
        device = _named(name)
    if device.type == "cpu":
        from monsterpp.core.distributed import threads_per_rank

        torch.set_num_threads(threads_per_rank(env))
    return device
