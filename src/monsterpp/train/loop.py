"""The trainer's step loop: a step, then its bookkeeping (metrics synchronised over ranks, logs, images,
validation, checkpoints, the stop request), and the end of a run.

:class:`RunLoop` is the part of :class:`~monsterpp.train.trainer.Trainer` that runs once set up; it uses
the trainer's state (``cfg``, ``step``, ``epoch``, ``batch_in_epoch``, ``sampler``, ``optimizer``,
``writer``, ``val_sets``, ...) and its steps (``train_step``, ``validate``, ``save``, ``_record``,
``_images``, ``log``).
"""

from __future__ import annotations

import os
import signal
import sys
import time
from dataclasses import dataclass, field
from typing import Any, Dict, Mapping, Optional, Tuple

import torch
import torch.distributed as dist

from .setup import SignalStop as _SignalStop

__all__ = ["RunLoop"]


@dataclass
class _Run:
    """The bookkeeping of one :meth:`Trainer.fit`: running metric sums, steps run, the stop reason."""

    bar: Any = None
    t0: float = 0.0
    sums: Dict[str, float] = field(default_factory=dict)
    count: int = 0
    ran: int = 0
    stopped: Optional[str] = None
    checkpoint: Optional[str] = None


class RunLoop:
    """The loop of :meth:`Trainer.fit <monsterpp.train.trainer.Trainer.fit>` (module docstring)."""

    def _loop(self, stop: _SignalStop) -> Dict[str, Any]:
        """Steps until ``train.max_steps``, a stop request or the end of the data: a step, its
        bookkeeping (:meth:`_after_step`), and an epoch rolled over when the data runs out."""
        run = self._start_run()
        loader = self._loader()
        max_steps = int(self.cfg["train"]["max_steps"])
        while self.step < max_steps and run.stopped is None:
            if self.batch_in_epoch >= self.steps_per_epoch:
                self.epoch, self.batch_in_epoch = self.epoch + 1, 0
            self.sampler.set_epoch(self.epoch)
            self.sampler.set_start(self.batch_in_epoch * self.per_rank_batch)
            for batch in loader:
                loss, metrics, out = self.train_step(batch)
                self.step += 1
                self.batch_in_epoch += 1
                run.ran += 1
                if self._after_step(run, stop, batch, loss, metrics, out):
                    break
            else:  # the epoch ran out (unless a checkpoint at its last batch already moved past it)
                if self.batch_in_epoch:
                    self.epoch, self.batch_in_epoch = self.epoch + 1, 0
        return self._finish_run(run)

    def _start_run(self) -> "_Run":
        cfg = self.cfg
        max_steps = int(cfg["train"]["max_steps"])
        self.log(f"{cfg.get('recipe') or 'custom'}: {len(self.train_set)} training samples, {self.world} process(es) "
                 f"x batch {self.per_rank_batch}, {self.steps_per_epoch} steps/epoch, device {self.device}, "
                 f"precision {self.precision}, steps {self.step} -> {max_steps}, run dir {self.run_dir}")
        if self.val_sets and cfg["val"]["at_start"] and self.step == 0:
            self._record(self.validate())
        bar = None
        if self.is_main and cfg["log"]["progress"]:
            from tqdm import tqdm
            bar = tqdm(total=max_steps, initial=self.step, dynamic_ncols=True, desc="train", unit="step",
                       file=sys.stderr)
        return _Run(bar=bar, t0=time.perf_counter())

    def _sync(self, run: "_Run", stop: _SignalStop, loss: torch.Tensor, metrics: Dict[str, torch.Tensor]
              ) -> Tuple[Dict[str, float], bool, bool]:
        """One collective per step: the metrics (mean over ranks) and the stop flag (max over ranks).
        Returns ``(values, stop, deadline reached)``."""
        names = sorted(metrics)
        late = self.deadline is not None and time.monotonic() >= self.deadline
        want_stop = (bool(stop.signum) or (self.stop_after is not None and run.ran >= self.stop_after)
                     or (self.stop_at is not None and self.step >= self.stop_at) or late)
        vec = torch.stack([loss.float()] + [metrics[k].float() for k in names]).to(self.device)
        flag = torch.tensor([1.0 if want_stop else 0.0], device=self.device)
        if self.world > 1:
            dist.all_reduce(vec)
            vec /= self.world
            dist.all_reduce(flag, op=dist.ReduceOp.MAX)
        return dict(zip(["train/loss"] + names, vec.tolist())), flag.item() > 0, late

    def _after_step(self, run: "_Run", stop: _SignalStop, batch: Mapping[str, torch.Tensor], loss: torch.Tensor,
                    metrics: Dict[str, torch.Tensor], out: Any) -> bool:
        """Metrics, logs, images, validation and checkpoints after a step; True when the run ends here."""
        cfg = self.cfg
        max_steps = int(cfg["train"]["max_steps"])
        val_every, ckpt_every = int(cfg["val"]["every"]), int(cfg["ckpt"]["every"])
        log_every, img_every = max(1, int(cfg["log"]["every"])), int(cfg["log"]["image_every"])
        values, stop_now, late = self._sync(run, stop, loss, metrics)
        for k, v in values.items():
            run.sums[k] = run.sums.get(k, 0.0) + v
        run.count += 1
        if run.bar is not None:
            run.bar.update(1)
            key = next(k for k in ("train/epe", "train/abs_rel", "train/objective", "train/loss") if k in values)
            run.bar.set_postfix(loss=f"{values['train/loss']:.3f}", **{key[6:]: f"{values[key]:.3f}"},
                                lr=f"{self.optimizer.param_groups[1]['lr']:.2e}")
        if self.step % log_every == 0 or self.step == max_steps:
            avg = {k: v / run.count for k, v in run.sums.items()}
            avg["train/learning_rate"] = self.optimizer.param_groups[0]["lr"]
            avg["train/learning_rate_rest"] = self.optimizer.param_groups[1]["lr"]
            avg["train/seconds_per_step"] = (time.perf_counter() - run.t0) / max(run.ran, 1)
            self._record(avg)
            run.sums, run.count = {}, 0
        if self.writer is not None and img_every and self.step % img_every == 0:
            self._images(batch, out)
        if self.val_sets and val_every and self.step % val_every == 0:
            self._record(self.validate())
        if stop_now:
            run.stopped = (signal.Signals(stop.signum).name if stop.signum
                           else "stop_at" if self.stop_at is not None and self.step >= self.stop_at
                           else "deadline" if late else "stop_after")
        if run.stopped or self.step >= max_steps or (ckpt_every and self.step % ckpt_every == 0):
            if self.batch_in_epoch >= self.steps_per_epoch:
                self.epoch, self.batch_in_epoch = self.epoch + 1, 0
            run.checkpoint = self.save()
        return bool(run.stopped) or self.step >= max_steps

    def _finish_run(self, run: "_Run") -> Dict[str, Any]:
        cfg = self.cfg
        if run.bar is not None:
            run.bar.close()
        seconds = (time.perf_counter() - run.t0) / max(run.ran, 1)
        val_every = int(cfg["val"]["every"])
        if run.stopped is None and self.step >= int(cfg["train"]["max_steps"]):
            if self.val_sets and cfg["val"]["at_end"] and (not val_every or self.step % val_every):
                self._record(self.validate())
            if self.is_main and cfg["ckpt"]["save_final_model"]:
                from monsterpp.models.checkpoints import save_model
                save_model(self.model, os.path.join(self.run_dir, "model.safetensors"))
        if run.stopped:
            self.log(f"stopped by {run.stopped} at step {self.step}; checkpoint {run.checkpoint}; "
                     "continue with `resume`")
        else:
            self.log(f"done: step {self.step}, {seconds:.3f} s/step")
        return {"step": self.step, "stopped": run.stopped, "checkpoint": run.checkpoint, "val": dict(self.last_val),
                "seconds_per_step": seconds}
