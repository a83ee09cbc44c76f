"""Adaptation while streaming: :class:`OnlineAdapter`, handed to a stream as ``Stream(..., adapt=adapter)``.

After a frame's result has gone to the sinks (published, written), the adapter may take one optimizer
step of the loss without labels (:mod:`monsterpp.train.unsupervised`) on the predictor's own model, so the
next frames run on the adapted weights. When: every ``every`` frames, or (``every=0``) whenever the time
spent adapting is below ``share`` of the stream's time so far, so that the stream's output rate stays at
about ``1 - share`` of its rate without adaptation. A step never delays a result that is already computed;
a live source keeps replacing its pending pair meanwhile, so the next frame is the latest.

A step trains on a frame drawn from the last ``memory`` frames (a random ``crop`` of it, the classical
matcher's pseudo-labels computed once per frame), so that consecutive, near-identical frames do not pull the
model one way. Only the eager runtime trains: a graph runtime's graphs would have to be exported again after
every step, so :meth:`OnlineAdapter.attach` refuses them. The weights are saved atomically to ``save_to``
every ``save_every`` steps and when the stream ends, also on Ctrl-C (:meth:`OnlineAdapter.close`); they load
as ``--weights`` next time.
"""

from __future__ import annotations

import collections
import os
import time
from dataclasses import dataclass
from typing import Any, Callable, Deque, Dict, Optional, Tuple

import numpy as np
import torch

from monsterpp.core.errors import InputError

from .unsupervised import UnsupervisedWeights, unsupervised_loss

__all__ = ["OnlineAdapter", "OnlineOptions"]


@dataclass(frozen=True)
class OnlineOptions:
    """How a stream adapts (module docstring). ``lr``: AdamW's rate (constant); ``train_iters``: iterations of
    the training forward (``None``: the model's own, at most 22); ``train_mono``: also adapt the monocular
    branch's encoder and depth head; ``min_confidence``: of the pseudo-labels; ``weights``: the loss's
    (:class:`~monsterpp.train.unsupervised.UnsupervisedWeights`)."""

    save_to: Optional[str] = None
    every: int = 0
    share: float = 0.4
    crop: Tuple[int, int] = (256, 384)
    memory: int = 16
    lr: float = 1e-4
    train_iters: Optional[int] = None
    train_mono: bool = False
    min_confidence: float = 0.5
    save_every: int = 100
    seed: int = 0
    weights: UnsupervisedWeights = UnsupervisedWeights()

    def check(self) -> "OnlineOptions":
        if self.every < 0:
            raise InputError(f"adapt every must be >= 0 frames (0: by time share), got {self.every}")
        if not self.every and not 0.0 < self.share < 1.0:
            raise InputError(f"the adaptation's time share must be between 0 and 1, got {self.share}")
        if min(self.crop) < 32 or self.memory < 1 or self.save_every < 0 or not self.lr > 0:
            raise InputError(f"invalid adaptation options: crop {self.crop} (>= 32 px), memory {self.memory} (>= 1), "
                             f"save_every {self.save_every} (>= 0), lr {self.lr} (> 0)")
        return self


class OnlineAdapter:
    """Adapts a stream's predictor as frames pass (module docstring). ``say``: one line when the weights are
    saved. ``steps``, ``seconds`` (spent adapting), ``frames`` (seen) and ``last_loss`` tell how it went."""

    def __init__(self, options: OnlineOptions = OnlineOptions(), *, say: Callable[[str], Any] = lambda line: None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.options, self.say, self.clock = options.check(), say, clock
        self.stopped: Optional[str] = None  # why adaptation stopped (the weights diverged), or None
        self.predictor: Any = None
        self.steps = self.frames = self.saved_steps = 0
        self.seconds = 0.0
        self.last_loss = float("nan")
        self._since = 0
        self._start: Optional[float] = None
        self._memory: Deque[Dict[str, Any]] = collections.deque(maxlen=options.memory)
        self._rng = np.random.default_rng(options.seed)
        self._optimizer: Optional[torch.optim.Optimizer] = None
        self._matcher: Any = None
        self._good: Optional[Dict[str, torch.Tensor]] = None  # the weights before the last step

    # ------------------------------------------------------------------------------ the stream's calls
    @staticmethod
    def check_runtime(name: str) -> None:
        """Refuse a runtime other than eager PyTorch (``torch``), before anything is loaded."""
        if name != "torch":
            raise InputError(f"adaptation while streaming runs on the eager runtime (torch); {name}'s graphs would "
                             "be exported again after every step")

    def attach(self, predictor: Any) -> "OnlineAdapter":
        """Bind to the stream's predictor: its model trains from now on. A graph runtime is refused."""
        if getattr(predictor.stages, "exported", False):
            self.check_runtime(predictor.runtime.name)
        from monsterpp.methods.stereo import SGBMPredictor

        from .setup import param_groups

        model = predictor.model
        if model.mono is not None:
            for part in model.mono.pretrained():
                part.requires_grad_(bool(self.options.train_mono))
        groups = [g for g in param_groups(model, self.options.lr, 0.5) if g["params"]]
        self._optimizer = torch.optim.AdamW(groups, lr=self.options.lr, weight_decay=1e-5)
        self._matcher = SGBMPredictor(predictor.max_disparity or SGBMPredictor.DEFAULT_RANGE)
        self.predictor = predictor
        return self

    def observe(self, result: Any) -> None:
        """A frame's result has gone to the sinks: remember its views and take a step if one is due."""
        now = self.clock()
        if self._start is None:
            self._start = now
        self.frames += 1
        self._since += 1
        self._memory.append({"left": result.left, "right": result.right, "proxy": None})
        o = self.options
        due = self._since >= o.every if o.every else self.seconds <= o.share * (now - self._start)
        if due and self.stopped is None:
            self.step()

    def close(self) -> Optional[str]:
        """Save the weights if any step ran since the last save (atomically); returns the path written."""
        if self.predictor is None or self.steps == self.saved_steps or not self.options.save_to:
            return None
        return self.save()

    # ------------------------------------------------------------------------------ the work
    def save(self) -> str:
        """Write the adapted weights to ``save_to`` (atomically, with the config beside them)."""
        from monsterpp.models.checkpoints import save_model

        path = str(save_model(self.predictor.model, os.fspath(self.options.save_to),
                              metadata={"adapted_online_steps": str(self.steps)}))
        self.saved_steps = self.steps
        self.say(f"saved the weights adapted in {self.steps} steps over {self.frames} frames to {path} "
                 f"(load them next time with --weights {path})")
        return path

    def _sample(self) -> Tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """A random crop of a remembered frame: ``left``, ``right`` ``(1, 3, h, w)`` 0-255 and ``proxy``
        ``(1, 1, h, w)``."""
        item = self._memory[int(self._rng.integers(len(self._memory)))]
        if item["proxy"] is None:
            item["proxy"], _ = self._matcher.proxies(item["left"], item["right"], self.options.min_confidence)
        h, w = item["left"].shape[:2]
        ch, cw = min(self.options.crop[0], h), min(self.options.crop[1], w)
        ch, cw = max(32, ch - ch % 32), max(32, cw - cw % 32)
        ch, cw = min(ch, h), min(cw, w)
        y0, x0 = int(self._rng.integers(0, h - ch + 1)), int(self._rng.integers(0, w - cw + 1))

        def crop(a: np.ndarray) -> torch.Tensor:
            return torch.from_numpy(np.ascontiguousarray(a[y0:y0 + ch, x0:x0 + cw]))

        left, right = (crop(item[k]).permute(2, 0, 1)[None].float() for k in ("left", "right"))
        return left, right, crop(item["proxy"])[None, None].float()

    def step(self) -> float:
        """One optimizer step on a remembered frame, with the predictor held; returns the loss (NaN, and
        adaptation stops with the weights restored, when the forward pass is no longer finite)."""
        from monsterpp.core.precision import autocast

        from .setup import freeze_batchnorm

        t0 = self.clock()
        predictor, model = self.predictor, self.predictor.model
        left, right, proxy = (t.to(predictor.device) for t in self._sample())
        iters = self.options.train_iters or min(int(model.config.iters), 22)
        assert self._optimizer is not None
        with predictor.exclusive():
            was = model.training
            model.train()
            freeze_batchnorm(model, "official")
            try:
                with autocast(predictor.device, predictor.precision):
                    out = model(left, right, iters=iters, test_mode=False)
                loss, _ = unsupervised_loss(out.disp_preds, out.init_disp, left, right, proxy, self.options.weights,
                                            variant=model.config.variant)
                if self._diverged(loss, out):
                    return float("nan")
                self._optimizer.zero_grad(set_to_none=True)
                loss.backward()
                torch.nn.utils.clip_grad_norm_([p for g in self._optimizer.param_groups for p in g["params"]], 1.0)
                self._good = {k: v.detach().clone() for k, v in model.state_dict().items()}
                self._optimizer.step()
            finally:
                self._optimizer.zero_grad(set_to_none=True)
                model.train(was)
                self.seconds += self.clock() - t0
        self.steps += 1
        self._since = 0
        self.last_loss = float(loss.detach())
        if self.options.save_to and self.options.save_every and self.steps % self.options.save_every == 0:
            self.save()
        return self.last_loss

    def _diverged(self, loss: torch.Tensor, out: Any) -> bool:
        """Whether the weights no longer give finite predictions; then the last good ones come back and
        adaptation stops (a backward pass through them would crash: PyTorch's CPU ``grid_sample``)."""
        if bool(torch.stack([torch.isfinite(t.detach()).all() for t in [loss] + list(out.disp_preds)]).all()):
            return False
        if self._good is not None:
            self.predictor.model.load_state_dict(self._good)
        self.stopped = (f"adaptation stopped after {self.steps} steps: the predictions were no longer finite; the "
                        "weights of the step before are restored (lower the rate)")
        self.say(self.stopped)
        return True

    def describe(self) -> str:
        """One line: the steps taken and the time they took."""
        now = self.clock()
        share = self.seconds / max(now - (self._start if self._start is not None else now), 1e-9)
        return (f"adapted in {self.steps} steps over {self.frames} frames ({self.seconds:.1f} s, "
                f"{100 * share:.0f} % of the stream's time)")
