"""What :func:`monsterpp.predict` returns when more than a disparity is asked for, and the monocular maps.

:class:`StereoResult` names its fields (``disparity``, ``confidence``, ``mono``, ``mono_disparity``) and is
still the pair ``(disparity, confidence)`` that ``predict(..., confidence=True)`` has always returned:
``disp, conf = predict(...)`` and ``result[0]`` keep working.

The monocular maps (``predict(..., mono=True)``) come from the model's own prior on the left view
(:meth:`monsterpp.mono.MonoPrior.depth`, the map its forward computes, resized to the input as the model
resizes it):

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

from typing import Any, Callable, Optional, Tuple

import numpy as np
import torch
import torch.nn.functional as F

from monsterpp.errors import InputError

__all__ = ["StereoResult", "MonoRunner", "check_mono_model"]

Runner = Callable[..., Tuple[torch.Tensor, Optional[torch.Tensor]]]


class StereoResult(tuple):
    """``(disparity, confidence)`` with names, and the monocular maps when asked for.

    Fields (float32 numpy, ``(H, W)``, or ``(B, H, W)`` for a batch; ``None`` when not computed):
    ``disparity`` (pixels), ``confidence`` (``[0, 1]``), ``mono`` (relative inverse depth) and
    ``mono_disparity`` (pixels); see the module docstring for what the monocular maps are.
    """

    disparity: np.ndarray
    confidence: Optional[np.ndarray]
    mono: Optional[np.ndarray]
    mono_disparity: Optional[np.ndarray]

    def __new__(cls, disparity: np.ndarray, confidence: Optional[np.ndarray] = None, mono: Optional[np.ndarray] = None,
                mono_disparity: Optional[np.ndarray] = None) -> "StereoResult":
        self = super().__new__(cls, (disparity, confidence))
        self.disparity, self.confidence, self.mono, self.mono_disparity = disparity, confidence, mono, mono_disparity
        return self

    def __repr__(self) -> str:
        parts = [f"{k}={'None' if v is None else 'array' + str(tuple(v.shape))}"
                 for k, v in (("disparity", self.disparity), ("confidence", self.confidence), ("mono", self.mono),
                              ("mono_disparity", self.mono_disparity))]
        return f"StereoResult({', '.join(parts)})"

    def __reduce__(self) -> Any:
        return (StereoResult, (self.disparity, self.confidence, self.mono, self.mono_disparity))


def check_mono_model(model: torch.nn.Module) -> None:
    """Refuse a model without a monocular prior (the IGEV-like ablation baseline) in one line."""
    prior = getattr(model, "mono", None)
    if prior is None or not hasattr(prior, "depth"):
        raise InputError(f"{type(model).__name__} has no monocular branch, so there is no monocular output "
                         "(`mono`): its config has mono='none'")


class MonoRunner:
    """A runner (:class:`monsterpp.inference.TorchRunner` or a runtime's) plus the prior's maps of the left
    view: ``runner(left, right, init) -> (maps (B, 3, H, W): disparity, mono_disparity, mono; confidence)``,
    so that row strips blend the three like one map (:func:`monsterpp.tiling.predict_in_strips`).

    The prior's map is the one the model's own ``begin`` computed where the runner can return it
    (``runner.with_prior``) and the model declares ``keeps_prior_map`` (the prior saw the left view as the
    output promises it: at the input's size); otherwise the prior runs once more on the left view."""

    def __init__(self, runner: Runner, model: torch.nn.Module) -> None:
        check_mono_model(model)
        self.runner, self.prior = runner, model.mono
        self.from_begin = hasattr(runner, "with_prior") and getattr(model, "keeps_prior_map", False)

    def __call__(self, left: torch.Tensor, right: torch.Tensor, init: Optional[torch.Tensor]
                 ) -> Tuple[torch.Tensor, Optional[torch.Tensor]]:
        from monsterpp.models.common import normalize_image
        from monsterpp.mono import align_scale_shift

        if self.from_begin:
            disp, conf, depth = self.runner.with_prior(left, right, init)
        else:
            disp, conf = self.runner(left, right, init)
            depth = self.prior.depth(normalize_image(left))
            # The models resize the prior's map to the input the same way before aligning it.
            depth = F.interpolate(depth, size=left.shape[-2:], mode="bilinear", align_corners=False)
        aligned = align_scale_shift(depth, disp.float())
        return torch.cat((disp.float(), aligned, depth), 1), conf

    @staticmethod
    def split(maps: torch.Tensor, strips: bool) -> Tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(disparity, mono_disparity, mono)`` from the runner's ``(B, 3, H, W)`` (after blending, for
        ``strips``: ``mono`` is then the blend of the aligned strips, module docstring)."""
        disp, aligned, depth = maps[:, :1], maps[:, 1:2], maps[:, 2:]
        return disp, aligned, aligned if strips else depth
