"""One trainer for every recipe: single process or ``torchrun`` (DDP), exactly resumable.

What it does, following the official training scripts (facts, not code):

* AdamW (betas 0.9/0.999, eps 1e-8, weight decay 1e-5) over two groups: the monocular branch's DPT
  *feature* head at ``lr * 0.5`` and every other trainable parameter at ``lr``; the frozen ViT
  encoder and depth head (``requires_grad=False``) are not optimised.
* One-cycle schedule (max lr per group, over ``max_steps + 100`` steps, pct_start 0.01, linear
  annealing, no momentum cycling), stepped after every optimizer step.
* Gradient-norm clipping at 1.0; ``model.train()`` then BatchNorm2d layers in eval mode before
  every step (``train.freeze_bn``); bf16 autocast on CUDA (``train.precision``); on CPU fp32 unless
  ``train.cpu_precision=bf16`` (with ``train.channels_last``: fast on CPUs with AMX).
* The loss of :mod:`monsterpp.train.losses` on every prediction of the training-mode forward (the
  variant-specific parts, batch keys, loss and validation, are in :mod:`.stereo` and :mod:`.mvs`).

Distributed: under ``torchrun`` (``WORLD_SIZE`` > 1) a process group is initialised from the
environment (NCCL on CUDA, gloo on CPU), the model is wrapped in DDP (gradients averaged), and each
process reads its own shard of every epoch (:class:`~monsterpp.train.data.ResumableSampler`).
``train.batch_size`` is the global batch.

Checkpoints (``<run_dir>/checkpoints/step_XXXXXXXX.pt``, written atomically: temporary file +
``os.replace``) hold the model, optimizer, scheduler, grad scaler, step, epoch and position in the
epoch, every rank's Python / NumPy / torch RNG states and the merged config; they load with
``torch.load(weights_only=True)``, and the CPU thread count (:meth:`Trainer._match_threads`).
Resuming restores all of it, so on CPU a resumed run continues bit for bit like an uninterrupted
one, also after a hard kill (the newest periodic checkpoint is as complete as a SIGTERM one). SIGTERM / SIGINT make every rank stop after the current step;
a checkpoint is written and :meth:`Trainer.fit` returns normally.
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import random
from typing import Any, Dict, List, Mapping, Optional, Tuple

import numpy as np
import torch
import torch.distributed as dist
import torch.nn as nn

from monsterpp.core.errors import MonsterError
from monsterpp.core.precision import bf16_is_native, channels_last_, warn_if_emulated
from monsterpp.io.formats import atomic_write

from . import mvs, stereo
from .checkpointing import (CHECKPOINT_FORMAT, CHECKPOINT_VERSION, find_checkpoints, latest_checkpoint,
                            load_checkpoint, remove_stale_temporaries, rng_state, save_checkpoint, set_rng_state)
from .config import ConfigError, merge, DEFAULTS, to_json
from .loop import RunLoop
from .unsupervised import LOSS_KINDS
from .setup import (SignalStop as _SignalStop, build_optimizer, build_scheduler, freeze_batchnorm,
                    init_distributed, log_images, param_groups)

# the trainer module's public names include its helpers in .setup and .checkpointing

log = logging.getLogger("monsterpp.train")

__all__ = ["Trainer", "TrainingDiverged", "build_optimizer", "build_scheduler", "freeze_batchnorm", "find_checkpoints",
           "latest_checkpoint", "load_checkpoint", "save_checkpoint", "init_distributed", "param_groups",
           "CHECKPOINT_FORMAT", "CHECKPOINT_VERSION"]


# ----------------------------------------------------------------------------- trainer
class TrainingDiverged(MonsterError):
    """The loss or the predictions of a training step are not finite."""


class Trainer(RunLoop):
    """Train ``cfg`` (a merged config, see :mod:`monsterpp.train.config`) into ``run_dir``.

    ``resume``: ``False`` (a run dir that already has checkpoints is an error), ``True`` / ``"auto"``
    (continue from the newest checkpoint of ``run_dir`` if there is one), or a checkpoint path.
    ``stop_after``: stop (with a checkpoint, like SIGTERM) once this many steps have run in this
    call; for tests and time-boxed jobs. ``stop_at``: stop the same way once the global step reaches
    this value, with the learning-rate schedule of ``train.max_steps`` unchanged (so a run stopped at
    step N is the same run as a longer one, up to N: how the shipped default is reproduced).
    ``deadline``: stop the same way after the first step that ends past this ``time.monotonic()``
    value (a guard for time-boxed machines: the run is cut short, not its schedule shortened).
    """

    def __init__(self, cfg: Mapping[str, Any], run_dir: str, resume: Any = False,
                 stop_after: Optional[int] = None, stop_at: Optional[int] = None,
                 deadline: Optional[float] = None) -> None:
        self.cfg = merge(DEFAULTS, cfg)
        self.run_dir = os.path.abspath(run_dir)
        self.resume = resume
        self.stop_after = stop_after
        self.stop_at = stop_at
        self.deadline = deadline
        self.rank = 0
        self.world = 1
        self.device = torch.device("cpu")
        self.step = 0
        self.epoch = 0
        self.batch_in_epoch = 0
        self.last_val: Dict[str, float] = {}
        self.writer = None
        self._resume_state: Optional[Dict[str, Any]] = None

    # ------------------------------------------------------------------ setup
    @property
    def is_main(self) -> bool:
        return self.rank == 0

    def log(self, msg: str) -> None:
        """A progress line on the ``monsterpp.train`` logger (rank 0 only)."""
        if self.is_main:
            if msg.startswith("warning: "):
                log.warning(msg)
            else:
                log.info(msg)

    def _setup(self) -> None:
        cfg = self.cfg
        tcfg = cfg["train"]
        self.rank, self.world, self.local_rank, self.device = init_distributed(str(tcfg["device"]))
        if tcfg.get("threads"):
            torch.set_num_threads(int(tcfg["threads"]))
        ckpt_path = self._resume_path()
        if ckpt_path is not None:
            self._resume_state = load_checkpoint(ckpt_path)
            self._match_threads(int(self._resume_state.get("threads") or 0), bool(tcfg.get("threads")))
            saved = self._resume_state["config"]
            changed = {k for k in ("model", "optim", "loss") if saved.get(k) != cfg.get(k)}
            if saved["train"].get("max_steps") != tcfg["max_steps"]:
                changed.add("train.max_steps")
            if changed:
                self.log(f"warning: resuming with changed settings {sorted(changed)} (the schedule and "
                         "optimizer state come from the checkpoint)")
        seed = int(tcfg["seed"])
        random.seed(seed)
        np.random.seed(seed)
        torch.manual_seed(seed)

        self.precision = str(tcfg["precision"])
        if self.precision not in ("bf16", "fp16", "fp32"):
            raise ConfigError(f"train.precision must be bf16, fp16 or fp32, got {self.precision!r}")
        self.channels_last = bool(tcfg.get("channels_last"))
        if self.device.type != "cuda":
            self.precision = str(tcfg.get("cpu_precision") or "fp32")
            if self.precision == "auto":  # bf16 only where it is fast; emulated bf16 is several times slower
                self.precision = "bf16" if bf16_is_native(self.device) else "fp32"
                self.channels_last = self.channels_last or self.precision == "bf16"
            if self.precision not in ("bf16", "fp32"):
                raise ConfigError(f"train.cpu_precision must be bf16, fp32 or auto, got {self.precision!r}")
        if self.is_main:
            warn_if_emulated(self.device, self.precision)  # the shipped recipes ask for bf16 on CPU

        self.model = self._build_model().to(self.device)
        if self.channels_last:
            channels_last_(self.model)
        self.variant = self.model.config.variant
        kind = str(cfg["loss"]["kind"])
        if kind not in LOSS_KINDS:
            raise ConfigError(f"loss.kind must be one of {', '.join(LOSS_KINDS)}, got {kind!r}")
        if kind == "unsupervised" and self.variant == "mvs":
            raise ConfigError("loss.kind=unsupervised trains rectified stereo models; the MVS model trains on depth")
        self.optimizer = build_optimizer(self.model, cfg["optim"])
        self.scheduler = build_scheduler(self.optimizer, cfg["optim"], int(tcfg["max_steps"]))
        self.scaler = torch.amp.GradScaler("cuda", enabled=self.precision == "fp16")
        if self.world > 1:
            self.ddp = nn.parallel.DistributedDataParallel(
                self.model, device_ids=[self.device.index] if self.device.type == "cuda" else None,
                find_unused_parameters=bool(tcfg["find_unused_parameters"]))
        else:
            self.ddp = self.model

        bs = int(tcfg["batch_size"])
        if bs % self.world:
            raise ConfigError(f"train.batch_size={bs} is not divisible by the {self.world} processes")
        self.per_rank_batch = bs // self.world
        from .data import ResumableSampler, build_train_dataset, build_val_datasets
        self.train_set = build_train_dataset(cfg)
        self.sampler = ResumableSampler(self.train_set, num_replicas=self.world, rank=self.rank, shuffle=True,
                                        seed=int(tcfg["seed"]), drop_last=False)
        self.steps_per_epoch = len(self.sampler) // self.per_rank_batch
        if self.steps_per_epoch < 1:
            raise ConfigError(f"the training set ({len(self.train_set)} samples) is smaller than one batch per process")
        self.val_sets = build_val_datasets(cfg) if cfg["val"]["datasets"] else []

        if self._resume_state is not None:
            self._restore(self._resume_state, ckpt_path)
            self._resume_state = None
        if self.is_main:
            os.makedirs(os.path.join(self.run_dir, "checkpoints"), exist_ok=True)
            remove_stale_temporaries(self.run_dir)
            with atomic_write(os.path.join(self.run_dir, "config.json")) as f:
                f.write((to_json(self.cfg) + "\n").encode())
        self._open_writer()

    def _match_threads(self, saved: int, explicit: bool) -> None:
        """Resume with the CPU thread count of the interrupted run.

        CPU kernels split reductions (convolution weight gradients, sums, norms) across the intra-op
        threads, so the same step computed with 1 and with 2 threads differs in the last bits, and the
        difference grows through training (~1e-4 on the weights after 10 steps). Every other piece of
        state is restored exactly; this one lives in the process (``OMP_NUM_THREADS``, the machine's
        core count, ``torch.set_num_threads`` by a caller), so a resume from another shell, job
        scheduler or test harness silently changed it. With ``train.threads`` unset the checkpoint's
        count is adopted; an explicit different value wins, with a warning.
        """
        now = torch.get_num_threads()
        if self.device.type != "cpu" or not saved or saved == now:
            return
        if explicit:
            self.log(f"warning: the checkpoint was trained with {saved} CPU threads, this run uses "
                     f"train.threads={now}: results will not be bit-identical to an uninterrupted run")
            return
        torch.set_num_threads(saved)
        self.log(f"using {saved} CPU threads like the run being resumed (this process had {now}; "
                 "set train.threads to override)")

    def _resume_path(self) -> Optional[str]:
        existing = find_checkpoints(self.run_dir)
        if self.resume in (False, None, ""):
            if existing:
                raise ConfigError(f"{self.run_dir} already has checkpoints; pass `resume` to continue that run "
                                  "or choose another `run_dir`")
            return None
        if self.resume in (True, "auto", "latest"):
            return latest_checkpoint(self.run_dir)
        path = str(self.resume)
        if not os.path.isfile(path):
            raise FileNotFoundError(f"checkpoint to resume from not found: {path}")
        return path

    def _build_model(self) -> nn.Module:
        from monsterpp.models.checkpoints import load_state_dict_into, read_state_dict
        from monsterpp.models.factory import create_model
        mcfg = self.cfg["model"]
        if not mcfg.get("name"):
            return self._model_of_init(mcfg)
        overrides = dict(mcfg.get("config") or {})
        overrides["max_disp"] = int(mcfg["max_disp"])
        if mcfg.get("mono"):
            overrides["mono"] = str(mcfg["mono"])
        model = create_model(mcfg["name"], **overrides)
        if mcfg.get("mono_weights"):
            from monsterpp.models.checkpoints import load_mono_weights
            from monsterpp.weights import resolve_weights

            load_mono_weights(model, resolve_weights(mcfg["mono_weights"], kind="mono"))
            self.log(f"monocular branch initialised from {mcfg['mono_weights']}")
        if mcfg.get("train_mono") and model.mono is not None:
            # No pretrained prior to keep: the monocular branch learns jointly (with loss.mono_weight).
            for part in model.mono.pretrained():
                part.requires_grad_(True)
        if mcfg.get("init") and self._resume_state is None:
            from ..weights import resolve_weights  # a file or a registered name (e.g. Zero_shot, default)

            sd, _ = read_state_dict(resolve_weights(mcfg["init"], kind="stereo"))
            load_state_dict_into(model, sd, source=mcfg["init"])
            self.log(f"model initialised from {mcfg['init']}")
        return model

    def _model_of_init(self, mcfg: Mapping[str, Any]) -> nn.Module:
        """``model.name`` empty: the model ``model.init`` holds, with the architecture saved in it (any of our
        stereo models, the RT one too; what adaptation fine-tunes). ``model.config`` overrides its fields."""
        from monsterpp.models.factory import load_model

        if not mcfg.get("init"):
            raise ConfigError("model.name is empty, so the model comes from model.init, which is not set either")
        model = load_model(mcfg["init"], **dict(mcfg.get("config") or {}))
        if getattr(model, "task", "stereo") != "stereo":
            raise ConfigError(f"{mcfg['init']} holds an MVS model; adaptation without labels takes stereo models")
        if mcfg.get("train_mono") and model.mono is not None:
            for part in model.mono.pretrained():
                part.requires_grad_(True)
        if self._resume_state is None:
            self.log(f"model initialised from {mcfg['init']}")
        return model.train()

    def _restore(self, st: Mapping[str, Any], path: str) -> None:
        self.model.load_state_dict(st["model"], strict=True)
        self.optimizer.load_state_dict(st["optimizer"])
        self.scheduler.load_state_dict(st["scheduler"])
        if st.get("scaler"):
            self.scaler.load_state_dict(st["scaler"])
        self.step, self.epoch, self.batch_in_epoch = int(st["step"]), int(st["epoch"]), int(st["batch_in_epoch"])
        self.last_val = dict(st.get("val") or {})
        rngs = st["rng"]
        if int(st.get("world_size", len(rngs))) != self.world:
            self.log(f"warning: checkpoint from {st.get('world_size')} processes, resuming on {self.world}: "
                     "the data order and RNG streams differ from an uninterrupted run")
            self.batch_in_epoch = 0
            self.epoch += 1
        set_rng_state(rngs[self.rank % len(rngs)], self.device)
        self.log(f"resumed from {path} at step {self.step} (epoch {self.epoch}, batch {self.batch_in_epoch})")

    def _open_writer(self) -> None:
        if not self.is_main or not self.cfg["log"]["tensorboard"]:
            return
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:  # tensorboard not installed: metrics.jsonl only
            self.log("tensorboard is not installed; logging to metrics.jsonl only (pip install 'monsterpp[train]')")
            return
        self.writer = SummaryWriter(os.path.join(self.run_dir, "tb"), purge_step=self.step or None)

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self) -> Dict[str, Any]:
        return {
            "format": CHECKPOINT_FORMAT, "version": CHECKPOINT_VERSION,
            "step": self.step, "epoch": self.epoch, "batch_in_epoch": self.batch_in_epoch,
            "model": self.model.state_dict(), "optimizer": self.optimizer.state_dict(),
            "scheduler": self.scheduler.state_dict(), "scaler": self.scaler.state_dict(),
            "world_size": self.world, "config": json.loads(to_json(self.cfg)), "val": dict(self.last_val),
            # part of the numerical state on the CPU (see _match_threads)
            "threads": torch.get_num_threads(),
        }

    def save(self) -> Optional[str]:
        """Collective: gathers every rank's RNG state; rank 0 writes the checkpoint and prunes old ones."""
        rng = rng_state(self.device)
        if self.world > 1:
            rngs: List[Any] = [None] * self.world
            dist.all_gather_object(rngs, rng)
        else:
            rngs = [rng]
        path = None
        if self.is_main:
            st = self.state_dict()
            st["rng"] = rngs
            path = os.path.join(self.run_dir, "checkpoints", f"step_{self.step:08d}.pt")
            save_checkpoint(path, st)
            keep = int(self.cfg["ckpt"]["keep"])
            if keep > 0:
                for old in find_checkpoints(self.run_dir)[:-keep]:
                    with contextlib.suppress(OSError):
                        os.unlink(old)
        if self.world > 1:
            dist.barrier()
        return path

    # ------------------------------------------------------------------ validation
    @torch.no_grad()
    def validate(self) -> Dict[str, float]:
        """The metrics of every validation set (:func:`monsterpp.train.stereo.validate`: per-image EPE
        and bad-pixel rate; MVS models: :func:`monsterpp.train.mvs.validate`, depth metrics), with the
        model in eval mode for the duration."""
        self.model.eval()
        try:
            return (mvs if self.variant == "mvs" else stereo).validate(self)
        finally:
            self.model.train()
            freeze_batchnorm(self.model, str(self.cfg["train"]["freeze_bn"]))

    # ------------------------------------------------------------------ training
    def _autocast(self):
        if self.precision == "fp32":
            return contextlib.nullcontext()
        return torch.autocast(self.device.type, dtype=torch.bfloat16 if self.precision == "bf16" else torch.float16)

    def _loader(self) -> torch.utils.data.DataLoader:
        from .data import seed_worker
        d = self.cfg["data"]
        workers = int(d["num_workers"])
        g = torch.Generator()
        g.manual_seed(int(self.cfg["train"]["seed"]) * 1000 + self.rank)
        kw: Dict[str, Any] = {}
        if workers > 0:
            kw["prefetch_factor"] = int(d["prefetch_factor"])
        return torch.utils.data.DataLoader(
            self.train_set, batch_size=self.per_rank_batch, sampler=self.sampler, num_workers=workers,
            pin_memory=bool(d["pin_memory"]) and self.device.type == "cuda", drop_last=True,
            worker_init_fn=seed_worker, generator=g, **kw)

    def train_step(self, batch: Mapping[str, torch.Tensor]) -> Tuple[torch.Tensor, Dict[str, torch.Tensor], Any]:
        cfg = self.cfg
        self.ddp.train()
        freeze_batchnorm(self.model, str(cfg["train"]["freeze_bn"]))
        if self.variant == "mvs":
            loss, metrics, out = mvs.forward_loss(self.ddp, batch, cfg, self.device, self.model.config.num_depths,
                                                  self._autocast)
        elif cfg["loss"]["kind"] == "unsupervised":
            loss, metrics, out = stereo.forward_unsupervised(self.ddp, batch, cfg, self.device, self.variant,
                                                             self._autocast, self.channels_last)
        else:
            loss, metrics, out = stereo.forward_loss(self.ddp, batch, cfg, self.device, self.variant, self._autocast)
        return self._optimize(loss, metrics, out)

    def _check_finite(self, loss: torch.Tensor, out: Any) -> None:
        """Stop, naming the step, when the loss or a prediction is not finite: the run has diverged, and a
        backward pass through NaN sampling positions crashes the process (PyTorch's CPU ``grid_sample``)."""
        preds = list(getattr(out, "disp_preds", None) or getattr(out, "depth_preds", None) or [])
        if bool(torch.stack([torch.isfinite(t.detach()).all() for t in [loss] + preds]).all()):
            return
        raise TrainingDiverged(f"step {self.step + 1}: the loss or the model's predictions are not finite, so the run "
                               f"has diverged; lower `optim.lr` (now {self.cfg['optim']['lr']:g}) or resume from an "
                               "earlier checkpoint")

    def _optimize(self, loss: torch.Tensor, metrics: Dict[str, torch.Tensor], out: Any
                  ) -> Tuple[torch.Tensor, Dict[str, torch.Tensor], Any]:
        cfg = self.cfg
        self._check_finite(loss, out)
        self.scaler.scale(loss).backward()
        self.scaler.unscale_(self.optimizer)
        gnorm = torch.nn.utils.clip_grad_norm_(self.model.parameters(), float(cfg["optim"]["grad_clip"]))
        self.scaler.step(self.optimizer)
        self.scaler.update()
        self.scheduler.step()
        self.optimizer.zero_grad(set_to_none=True)
        metrics["train/grad_norm"] = gnorm.detach().float()
        return loss.detach(), metrics, out

    def fit(self) -> Dict[str, Any]:
        """Train to ``train.max_steps`` (or until a signal / ``stop_after``). Returns a summary dict
        (``step``, ``stopped`` signal name or None, ``checkpoint``, ``val`` metrics, ``seconds_per_step``)."""
        threads_before = torch.get_num_threads()
        with _SignalStop() as stop:
            try:
                self._setup()
                return self._loop(stop)
            finally:
                torch.set_num_threads(threads_before)  # train.threads / a resumed count is this run's only
                if self.writer is not None:
                    self.writer.close()
                if dist.is_initialized():
                    dist.destroy_process_group()

    # ------------------------------------------------------------------ logging
    def _record(self, values: Mapping[str, float]) -> None:
        if any(k.startswith("val/") for k in values):
            self.last_val = {k: float(v) for k, v in values.items()}
            if self.is_main:
                self.log(f"step {self.step}: " + ", ".join(f"{k[4:]} {v:.4f}" for k, v in values.items()
                                                            if not k.endswith("/images")))
        if not self.is_main:
            return
        if self.writer is not None:
            for k, v in values.items():
                if isinstance(v, (int, float)) and math.isfinite(v):
                    self.writer.add_scalar(k, v, self.step)
        line = json.dumps({"step": self.step, **{k: float(v) for k, v in values.items()}})
        with open(os.path.join(self.run_dir, "metrics.jsonl"), "a") as f:
            f.write(line + "\n")

    def _images(self, batch: Mapping[str, torch.Tensor], out: Any) -> None:
        if self.variant == "mvs":
            for k, v in mvs.image_summaries(batch, out).items():
                self.writer.add_image(f"images/{k}", v, self.step, dataformats="HWC")
            return
        log_images(self.writer, self.step, batch, out)
