"""The model's own stages in eager PyTorch: the stage runner a :class:`monsterpp.Predictor` drives for
``runtime="torch"`` (:class:`TorchStages`)."""

from __future__ import annotations

from typing import Any, Dict, Optional, Tuple

import torch

__all__ = ["TorchStages"]


class TorchStages:
    """The model's own stages in eager PyTorch: what a :class:`monsterpp.Predictor` drives for ``runtime="torch"``.

    ``begin(left, right, init, confidence) -> state``; ``step(state, kind)``; ``finish(state) -> (disparity,
    confidence or None)`` ``(B, 1, H, W)``; ``prior(state)``: the prior's map ``(B, 1, H, W)`` or ``None``;
    ``update_size(state)``: the last step's mean absolute update (a host synchronisation)."""

    exported = False

    def __init__(self, model: torch.nn.Module, max_disp: Optional[int] = None) -> None:
        self.model, self.max_disp = model, max_disp
        #: A model without stages (a plug-in that has only ``forward``): the whole pass is one call, :meth:`run`.
        self.fused = not all(hasattr(model, n) for n in ("begin", "step", "finish", "step_kinds"))

    def kinds(self, iters: Optional[int]) -> Tuple[str, ...]:
        if self.fused:
            return ()
        return tuple(self.model.step_kinds(self.model.config.iters if iters is None else int(iters)))

    def run(self, left: torch.Tensor, right: torch.Tensor, init: Optional[torch.Tensor], confidence: bool,
            iters: Optional[int]) -> Tuple[torch.Tensor, Optional[torch.Tensor]]:
        """The model's ``forward`` (the contract of :mod:`monsterpp.inference`), for a model without stages."""
        kw: Dict[str, Any] = {} if init is None else {"init_disp": init}
        if confidence:
            kw["return_confidence"] = True
        out = self.model(left, right, iters=iters, test_mode=True, max_disp=self.max_disp, **kw)
        return out if confidence else (out, None)

    def begin(self, left: torch.Tensor, right: torch.Tensor, init: Optional[torch.Tensor], confidence: bool) -> Any:
        return self.model.begin(left, right, max_disp=self.max_disp, init_disp=init, test_mode=True,
                                return_confidence=confidence)

    def step(self, state: Any, kind: str) -> None:
        self.model.step(state, kind)

    def finish(self, state: Any) -> Tuple[torch.Tensor, Optional[torch.Tensor]]:
        out = self.model.finish(state)
        return out if isinstance(out, tuple) else (out, None)

    def prior(self, state: Any) -> Optional[torch.Tensor]:
        return state.depth_mono if getattr(self.model, "keeps_prior_map", False) else None

    @staticmethod
    def update_size(state: Any) -> float:
        delta = getattr(state, "delta", None)
        return float("nan") if delta is None else float(delta.abs().mean())

    def prepare(self, height: int, width: int, confidence: bool, warm_start: bool) -> None:
        """Nothing to build: the first call's allocations are the predictor's warm-up pass."""

    def close(self) -> None:
        """Nothing to release beyond the model, which the caller owns."""
