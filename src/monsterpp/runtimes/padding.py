"""What every way of running a model does to a pair's two views: the one check of their sizes
(:func:`views_differ`) and the padding to multiples of 32, centred, with replicated edges
(:class:`InputPadder`), on numpy arrays (the graph runtimes, the deployed runner) and on torch tensors (eager
PyTorch). Importing this module imports neither torch nor PIL; torch is used only for a tensor."""

from __future__ import annotations

from typing import Any, List, Sequence, Tuple

import numpy as np

from monsterpp.core.errors import InputError
from monsterpp.core.types import is_tensor

__all__ = ["InputPadder", "pad_amounts", "views_differ"]


def views_differ(left: str, right: str) -> InputError:
    """The error of two views of different sizes (``left``, ``right``: their sizes as ``HxW (HxW)``)."""
    return InputError(f"left and right images differ in size: left is {left}, right is {right}; a rectified "
                      "stereo pair has two views of the same size")


def pad_amounts(height: int, width: int, divis_by: int = 32) -> Tuple[int, int, int, int]:
    """``(left, right, top, bottom)`` padding of a ``height`` x ``width`` image (:class:`InputPadder`)."""
    if divis_by < 1:
        raise InputError(f"divis_by must be positive, got {divis_by}")
    pad_h, pad_w = (-int(height)) % divis_by, (-int(width)) % divis_by
    return pad_w // 2, pad_w - pad_w // 2, pad_h // 2, pad_h - pad_h // 2


class InputPadder:
    """Pad ``(B, C, H, W)`` arrays (numpy or torch) to multiples of ``divis_by`` and crop results back exactly.

    The padding is split evenly between top/bottom and left/right (the larger half at the bottom and
    right) with replicated edge pixels: the "sintel" mode of RAFT, RAFT-Stereo and IGEV, which the
    released MonSter++ checkpoints were evaluated with. Centring keeps the image's own borders away from
    the artificial ones on every side, and replication adds no false edges to match against.
    """

    def __init__(self, shape: Sequence[int], divis_by: int = 32) -> None:
        if len(shape) < 2:
            raise InputError(f"InputPadder needs a shape ending in (H, W), got {tuple(shape)}")
        self.height, self.width = int(shape[-2]), int(shape[-1])
        #: ``(left, right, top, bottom)``, the order of ``torch.nn.functional.pad``.
        self.pad: Tuple[int, int, int, int] = pad_amounts(self.height, self.width, divis_by)

    @property
    def padded_shape(self) -> Tuple[int, int]:
        left, right, top, bottom = self.pad
        return self.height + top + bottom, self.width + left + right

    def pad_tensors(self, *arrays: Any) -> List[Any]:
        """Pad each ``(B, C, H, W)`` array to ``(B, C, H', W')`` (numpy in, numpy out; a tensor stays a tensor)."""
        out = []
        for a in arrays:
            if len(a.shape) != 4 or tuple(a.shape[-2:]) != (self.height, self.width):
                raise InputError(
                    f"InputPadder was built for {self.height}x{self.width}, got a tensor of shape {tuple(a.shape)}"
                )
            if not any(self.pad):
                out.append(a)
            elif is_tensor(a):
                import torch.nn.functional as F

                out.append(F.pad(a, self.pad, mode="replicate"))
            else:
                left, right, top, bottom = self.pad
                out.append(np.pad(a, ((0, 0), (0, 0), (top, bottom), (left, right)), mode="edge"))
        return out

    def unpad(self, a: Any) -> Any:
        """Crop ``(..., H', W')`` back to ``(..., H, W)`` (a view)."""
        left, _, top, _ = self.pad
        if tuple(a.shape[-2:]) != self.padded_shape:
            raise InputError(f"unpad expects a padded size of {self.padded_shape}, got {tuple(a.shape[-2:])}")
        return a[..., top : top + self.height, left : left + self.width]
