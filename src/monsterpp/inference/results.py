"""What :func:`monsterpp.predict` returns when more than a disparity is asked for, and the monocular maps.

:class:`StereoResult` names its fields (``disparity``, ``confidence``, ``mono``, ``mono_disparity``) and is
also the pair ``(disparity, confidence)``: ``disp, conf = predict(..., confidence=True)`` and ``result[0]`` work.

The monocular maps (``predict(..., mono=True)``) come from the model's own prior on the left view
(:meth:`monsterpp.mono.MonoPrior.depth`, the map its forward computes, resized to the input as the model
resizes it; the map of the model's ``begin`` stage where the model keeps it, ``keeps_prior_map``, else
one more prior pass: :class:`monsterpp.Predictor`):

* ``mono``: the prior's **relative inverse depth** (unitless, known up to scale and shift);
* ``mono_disparity``: that map **globally aligned** to the stereo disparity, in pixels: one scale and one
  shift per image, least squares over the pixels the model's own alignment uses
  (:func:`monsterpp.mono.align_scale_shift`).

In row strips (a memory budget, ``strip_rows``) each strip's prior sees the strip alone, so its relative
depth has a scale and shift of its own: each strip's map is aligned to that strip's stereo disparity and
the aligned strips are blended like the disparity, and ``mono`` is then that blend too (equal to
``mono_disparity``). Video frames are independent: each frame's ``mono`` has its own scale, while
``mono_disparity`` follows the stereo disparity from frame to frame.
"""

from __future__ import annotations

from typing import Any, Optional, Tuple

import numpy as np
import torch

from monsterpp.core.errors import InputError

__all__ = ["StereoResult", "check_mono_model"]



class StereoResult(tuple):
    """``(disparity, confidence)`` with names, and the monocular maps when asked for.

    Fields (float32 numpy, ``(H, W)``, or ``(B, H, W)`` for a batch; ``None`` when not computed):
    ``disparity`` (pixels), ``confidence`` (``[0, 1]``), ``mono`` (relative inverse depth) and
    ``mono_disparity`` (pixels); see the module docstring for what the monocular maps are. From a
    :class:`monsterpp.Predictor` also ``iterations`` (refinement steps run) and ``step_times`` (seconds
    per step); ``None`` and ``()`` otherwise.
    """

    disparity: np.ndarray
    confidence: Optional[np.ndarray]
    mono: Optional[np.ndarray]
    mono_disparity: Optional[np.ndarray]
    iterations: Optional[int]
    step_times: Tuple[float, ...]

    def __new__(cls, disparity: np.ndarray, confidence: Optional[np.ndarray] = None, mono: Optional[np.ndarray] = None,
                mono_disparity: Optional[np.ndarray] = None, iterations: Optional[int] = None,
                step_times: Tuple[float, ...] = ()) -> "StereoResult":
        self = super().__new__(cls, (disparity, confidence))
        self.disparity, self.confidence, self.mono, self.mono_disparity = disparity, confidence, mono, mono_disparity
        self.iterations, self.step_times = iterations, tuple(step_times)
        return self

    def __repr__(self) -> str:
        parts = [f"{k}={'None' if v is None else 'array' + str(tuple(v.shape))}"
                 for k, v in (("disparity", self.disparity), ("confidence", self.confidence), ("mono", self.mono),
                              ("mono_disparity", self.mono_disparity))]
        return f"StereoResult({', '.join(parts)})"

    def __reduce__(self) -> Any:
        return (StereoResult, (self.disparity, self.confidence, self.mono, self.mono_disparity, self.iterations,
                               self.step_times))


def check_mono_model(model: torch.nn.Module) -> None:
    """Refuse a model without a monocular prior (the IGEV-like ablation baseline) in one line."""
    prior = getattr(model, "mono", None)
    if prior is None or not hasattr(prior, "depth"):
        raise InputError(f"{type(model).__name__} has no monocular branch, so there is no monocular output "
                         "(`mono`): its config has mono='none'")
