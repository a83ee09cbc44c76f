"""One trainer for every recipe: single process or ``torchrun`` (DDP), exactly resumable.

What it does, following the official training scripts (facts, not code):

* AdamW (betas 0.9/0.999, eps 1e-8, weight decay 1e-5) over two groups: the monocular branch's DPT
  *feature* head at ``lr * 0.5`` and every other trainable parameter at ``lr``; the frozen ViT
  encoder and depth head (``requires_grad=False``) are not optimised.
* One-cycle schedule (max lr per group, over ``max_steps + 100`` steps, pct_start 0.01, linear
  annealing, no momentum cycling), stepped after every optimizer step.
* Gradient-norm clipping at 1.0; ``model.train()`` then BatchNorm2d layers in eval mode before
  every step (``train.freeze_bn``); bf16 autocast on CUDA (``train.precision``; fp32 on CPU).
* The loss of :mod:`monsterpp.train.losses` on every prediction of the training-mode forward.

Distributed: under ``torchrun`` (``WORLD_SIZE`` > 1) a process group is initialised from the
environment (NCCL on CUDA, gloo on CPU), the model is wrapped in DDP (gradients averaged), and each
process reads its own shard of every epoch (:class:`~monsterpp.train.data.ResumableSampler`).
``train.batch_size`` is the global batch.

Checkpoints (``<run_dir>/checkpoints/step_XXXXXXXX.pt``, written atomically: temporary file +
``os.replace``) hold the model, optimizer, scheduler, grad scaler, step, epoch and position in the
epoch, every rank's Python / NumPy / torch RNG states and the merged config; they load with
``torch.load(weights_only=True)``. Resuming restores all of it, so on CPU a resumed run continues
bit for bit like an uninterrupted one. SIGTERM / SIGINT make every rank stop after the current step;
a checkpoint is written and :meth:`Trainer.fit` returns normally.
"""

from __future__ import annotations

import contextlib
import glob
import json
import math
import os
import random
import signal
import sys
import time
from typing import Any, Dict, List, Mapping, Optional, Tuple

import numpy as np
import torch
import torch.distributed as dist
import torch.nn as nn

from monsterpp.data.formats import atomic_write
from monsterpp.layers import freeze_batchnorm as _freeze_batchnorm

from .config import ConfigError, merge, DEFAULTS, to_json
from .losses import mono_ssi_loss, sequence_loss

__all__ = ["Trainer", "build_optimizer", "build_scheduler", "freeze_batchnorm", "find_checkpoints",
           "latest_checkpoint", "load_checkpoint", "save_checkpoint", "init_distributed", "CHECKPOINT_FORMAT"]

CHECKPOINT_FORMAT = "monsterpp-train"
CHECKPOINT_VERSION = 1


# ----------------------------------------------------------------------------- pieces
def freeze_batchnorm(model: nn.Module, mode: str = "official") -> None:
    """:func:`monsterpp.layers.freeze_batchnorm` with the config's error type."""
    try:
        _freeze_batchnorm(model, mode)
    except ValueError as e:
        raise ConfigError(f"train.freeze_bn: {e}") from None


def param_groups(model: nn.Module, lr: float, feature_head_scale: float) -> List[Dict[str, Any]]:
    """Official grouping: the DPT feature head (``mono.feature_head``) at ``lr * scale``, the rest of the
    trainable parameters at ``lr``. Frozen parameters are left out."""
    head = [p for p in model.mono.feature_head.parameters() if p.requires_grad]
    ids = {id(p) for p in head}
    rest = [p for p in model.parameters() if p.requires_grad and id(p) not in ids]
    return [{"params": head, "lr": lr * feature_head_scale, "name": "feature_head"},
            {"params": rest, "lr": lr, "name": "rest"}]


def build_optimizer(model: nn.Module, optim_cfg: Mapping[str, Any]) -> torch.optim.AdamW:
    groups = param_groups(model, float(optim_cfg["lr"]), float(optim_cfg["feature_head_lr_scale"]))
    return torch.optim.AdamW(groups, lr=float(optim_cfg["lr"]), betas=tuple(optim_cfg["betas"]),
                             eps=float(optim_cfg["eps"]), weight_decay=float(optim_cfg["weight_decay"]))


def build_scheduler(optimizer: torch.optim.Optimizer, optim_cfg: Mapping[str, Any], max_steps: int):
    return torch.optim.lr_scheduler.OneCycleLR(
        optimizer, max_lr=[g["lr"] for g in optimizer.param_groups],
        total_steps=int(max_steps) + int(optim_cfg["extra_schedule_steps"]),
        pct_start=float(optim_cfg["pct_start"]), cycle_momentum=False,
        anneal_strategy=str(optim_cfg["anneal_strategy"]), div_factor=float(optim_cfg["div_factor"]),
        final_div_factor=float(optim_cfg["final_div_factor"]))


def init_distributed(device_pref: str = "auto") -> Tuple[int, int, int, torch.device]:
    """``(rank, world_size, local_rank, device)``; initialises the process group under torchrun."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local = int(os.environ.get("LOCAL_RANK", "0"))
    use_cuda = torch.cuda.is_available() if device_pref == "auto" else device_pref.startswith("cuda")
    if use_cuda and not torch.cuda.is_available():
        raise ConfigError("train.device=cuda but CUDA is not available")
    device = torch.device(f"cuda:{local}") if use_cuda else torch.device("cpu")
    if use_cuda:
        torch.cuda.set_device(device)
    if world > 1 and not dist.is_initialized():
        dist.init_process_group(backend="nccl" if use_cuda else "gloo", init_method="env://")
    if dist.is_initialized():
        rank, world = dist.get_rank(), dist.get_world_size()
    return rank, world, local, device


# ----------------------------------------------------------------------------- RNG and checkpoints
def _rng_state(device: torch.device) -> Dict[str, Any]:
    """This process's RNG states in types ``torch.load(weights_only=True)`` accepts."""
    kind, keys, pos, has_gauss, gauss = np.random.get_state()
    st: Dict[str, Any] = {
        "python": random.getstate(),
        "numpy": {"kind": kind, "keys": torch.from_numpy(keys.astype(np.int64)), "pos": int(pos),
                  "has_gauss": int(has_gauss), "cached_gaussian": float(gauss)},
        "torch": torch.get_rng_state(),
    }
    if device.type == "cuda":
        st["cuda"] = torch.cuda.get_rng_state(device)
    return st


def _set_rng_state(st: Mapping[str, Any], device: torch.device) -> None:
    py = st["python"]
    random.setstate((py[0], tuple(py[1]), py[2]))
    n = st["numpy"]
    np.random.set_state((n["kind"], n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"],
                         n["cached_gaussian"]))
    torch.set_rng_state(st["torch"])
    if device.type == "cuda" and "cuda" in st:
        torch.cuda.set_rng_state(st["cuda"], device)


def save_checkpoint(path: str, state: Mapping[str, Any]) -> str:
    """Write ``state`` with ``torch.save`` atomically (a temporary file beside ``path``, fsync,
    ``os.replace``): ``path`` is either the previous file or the complete new one, never partial."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with atomic_write(path) as f:
        torch.save(dict(state), f)
    return path


def load_checkpoint(path: str) -> Dict[str, Any]:
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - corrupt files raise many kinds
        raise ConfigError(f"{path}: not a readable training checkpoint ({str(e).splitlines()[0] if str(e) else type(e).__name__})") from None
    if not isinstance(obj, dict) or obj.get("format") != CHECKPOINT_FORMAT:
        raise ConfigError(f"{path}: not a monsterpp training checkpoint (use model.init for model weights)")
    return obj


def find_checkpoints(run_dir: str) -> List[str]:
    """Checkpoints of a run, oldest first (temporary files of interrupted writes are not listed)."""
    files = glob.glob(os.path.join(run_dir, "checkpoints", "step_*.pt"))
    return sorted(files, key=lambda p: int(os.path.basename(p)[5:-3]) if os.path.basename(p)[5:-3].isdigit() else -1)


def latest_checkpoint(run_dir: str) -> Optional[str]:
    """The newest checkpoint of the run that loads (a corrupt newest one is skipped with a warning)."""
    for path in reversed(find_checkpoints(run_dir)):
        try:
            load_checkpoint(path)
            return path
        except ConfigError as e:
            print(f"monsterpp train: warning: skipping {e}", file=sys.stderr, flush=True)
    return None


def _remove_stale_temporaries(run_dir: str) -> None:
    for p in glob.glob(os.path.join(run_dir, "checkpoints", ".step_*.tmp")):
        with contextlib.suppress(OSError):
            os.unlink(p)


# ----------------------------------------------------------------------------- trainer
class _SignalStop:
    """Turns SIGTERM / SIGINT into a flag the loop polls (a second SIGINT interrupts at once)."""

    def __init__(self) -> None:
        self.signum = 0
        self._old: Dict[int, Any] = {}

    def __enter__(self) -> "_SignalStop":
        import threading
        if threading.current_thread() is threading.main_thread():
            for s in (signal.SIGTERM, signal.SIGINT):
                self._old[s] = signal.signal(s, self._handle)
        return self

    def _handle(self, signum: int, frame: Any) -> None:
        if self.signum and signum == signal.SIGINT:
            raise KeyboardInterrupt
        self.signum = signum

    def __exit__(self, *exc: Any) -> None:
        for s, h in self._old.items():
            signal.signal(s, h)


class Trainer:
    """Train ``cfg`` (a merged config, see :mod:`monsterpp.train.config`) into ``run_dir``.

    ``resume``: ``False`` (a run dir that already has checkpoints is an error), ``True`` / ``"auto"``
    (continue from the newest checkpoint of ``run_dir`` if there is one), or a checkpoint path.
    ``stop_after``: stop (with a checkpoint, like SIGTERM) once this many steps have run in this
    call; for tests and time-boxed jobs.
    """

    def __init__(self, cfg: Mapping[str, Any], run_dir: str, resume: Any = False,
                 stop_after: Optional[int] = None) -> None:
        self.cfg = merge(DEFAULTS, cfg)
        self.run_dir = os.path.abspath(run_dir)
        self.resume = resume
        self.stop_after = stop_after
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
        if self.is_main:
            print(f"monsterpp train: {msg}", flush=True)

    def _setup(self) -> None:
        cfg = self.cfg
        tcfg = cfg["train"]
        self.rank, self.world, self.local_rank, self.device = init_distributed(str(tcfg["device"]))
        if tcfg.get("threads"):
            torch.set_num_threads(int(tcfg["threads"]))
        ckpt_path = self._resume_path()
        if ckpt_path is not None:
            self._resume_state = load_checkpoint(ckpt_path)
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
        if self.device.type != "cuda" and self.precision != "fp32":
            self.log(f"precision {self.precision} is for CUDA; training in fp32 on {self.device.type}")
            self.precision = "fp32"

        self.model = self._build_model().to(self.device)
        self.variant = self.model.config.variant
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
            _remove_stale_temporaries(self.run_dir)
            with atomic_write(os.path.join(self.run_dir, "config.json")) as f:
                f.write((to_json(self.cfg) + "\n").encode())
        self._open_writer()

    def _resume_path(self) -> Optional[str]:
        existing = find_checkpoints(self.run_dir)
        if self.resume in (False, None, ""):
            if existing:
                raise ConfigError(f"{self.run_dir} already has checkpoints; pass --resume to continue that run "
                                  "or choose another --run-dir")
            return None
        if self.resume in (True, "auto", "latest"):
            return latest_checkpoint(self.run_dir)
        path = str(self.resume)
        if not os.path.isfile(path):
            raise FileNotFoundError(f"checkpoint to resume from not found: {path}")
        return path

    def _build_model(self) -> nn.Module:
        import monsterpp
        from monsterpp.checkpoints import load_state_dict_into, read_state_dict
        mcfg = self.cfg["model"]
        overrides = dict(mcfg.get("config") or {})
        overrides["max_disp"] = int(mcfg["max_disp"])
        model = monsterpp.create_model(mcfg["name"], **overrides)
        if mcfg.get("mono_weights"):
            from monsterpp.checkpoints import load_depth_anything
            load_depth_anything(model, mcfg["mono_weights"])
            self.log(f"monocular branch initialised from {mcfg['mono_weights']}")
        if mcfg.get("train_mono"):
            # No pretrained prior to keep: the monocular branch learns jointly (with loss.mono_weight).
            model.mono.encoder.requires_grad_(True)
            model.mono.depth_head.requires_grad_(True)
        if mcfg.get("init") and self._resume_state is None:
            sd, _ = read_state_dict(mcfg["init"])
            load_state_dict_into(model, sd, source=mcfg["init"])
            self.log(f"model initialised from {mcfg['init']}")
        return model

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
        _set_rng_state(rngs[self.rank % len(rngs)], self.device)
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
        }

    def save(self) -> Optional[str]:
        """Collective: gathers every rank's RNG state; rank 0 writes the checkpoint and prunes old ones."""
        rng = _rng_state(self.device)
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
        """Per-image EPE and bad-pixel rate (% of pixels with error > threshold), averaged over images
        (the official validation's protocol); each rank scores a slice, sums are all-reduced.
        MVS models: per-image depth metrics (:func:`monsterpp.train.mvs.validate`)."""
        if self.variant == "mvs":
            from . import mvs
            return mvs.validate(self)
        from monsterpp.inference import InputPadder
        model = self.model
        model.eval()
        out: Dict[str, float] = {}
        iters = int(self.cfg["val"]["iters"])
        for vs in self.val_sets:
            acc = torch.zeros(3, dtype=torch.float64, device=self.device)
            for i in range(self.rank, len(vs), self.world):
                s = vs[i]
                left, right = s["left"][None].to(self.device), s["right"][None].to(self.device)
                padder = InputPadder(left.shape, divis_by=32)
                left, right = padder.pad_tensors(left, right)
                with self._autocast():
                    pred = model(left, right, iters=iters, test_mode=True)
                pred = padder.unpad(pred.float()).cpu()[0, 0]
                gt = s["disp"][0]
                mask = s["valid"] >= 0.5
                if vs.max_disp is not None:
                    mask &= gt.abs() < float(vs.max_disp)
                if "nocc" in s:
                    mask &= s["nocc"] >= 0.5
                if not bool(mask.any()):
                    continue
                err = (pred - gt).abs()[mask]
                acc += torch.tensor([err.mean().item(), (err > vs.threshold).float().mean().item(), 1.0],
                                    dtype=torch.float64, device=self.device)
            if self.world > 1:
                dist.all_reduce(acc)
            n = max(acc[2].item(), 1.0)
            out[f"val/{vs.name}/epe"] = acc[0].item() / n
            out[f"val/{vs.name}/bad{vs.threshold:g}"] = 100.0 * acc[1].item() / n
            out[f"val/{vs.name}/images"] = acc[2].item()
        model.train()
        freeze_batchnorm(model, str(self.cfg["train"]["freeze_bn"]))
        return out

    # ------------------------------------------------------------------ training
    def _autocast(self):
        if self.precision == "fp32" or self.device.type != "cuda":
            return contextlib.nullcontext()
        return torch.autocast("cuda", dtype=torch.bfloat16 if self.precision == "bf16" else torch.float16)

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
            from . import mvs
            loss, metrics, out = mvs.forward_loss(self.ddp, batch, cfg, self.device, self.model.config.num_depths,
                                                  self._autocast)
            return self._optimize(loss, metrics, out)
        left = batch["left"].to(self.device, non_blocking=True)
        right = batch["right"].to(self.device, non_blocking=True)
        disp = batch["disp"].to(self.device, non_blocking=True)
        valid = batch["valid"].to(self.device, non_blocking=True)
        with self._autocast():
            out = self.ddp(left, right, iters=int(cfg["train"]["train_iters"]), test_mode=False)
        lcfg = cfg["loss"]
        loss, metrics = sequence_loss(out.disp_preds, out.init_disp, disp, valid, variant=self.variant,
                                      gamma=float(lcfg["gamma"]), max_disp=float(cfg["model"]["max_disp"]),
                                      init_weight=float(lcfg["init_weight"]), adjusted=lcfg["adjusted_gamma"])
        if float(lcfg.get("mono_weight") or 0.0) > 0 and out.depth_mono is not None:
            mono = mono_ssi_loss(out.depth_mono, disp, valid, max_disp=float(cfg["model"]["max_disp"]))
            loss = loss + float(lcfg["mono_weight"]) * mono
            metrics["train/loss_mono"] = mono.detach()
        return self._optimize(loss, metrics, out)

    def _optimize(self, loss: torch.Tensor, metrics: Dict[str, torch.Tensor], out: Any
                  ) -> Tuple[torch.Tensor, Dict[str, torch.Tensor], Any]:
        cfg = self.cfg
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
        with _SignalStop() as stop:
            try:
                self._setup()
                return self._loop(stop)
            finally:
                if self.writer is not None:
                    self.writer.close()
                if dist.is_initialized():
                    dist.destroy_process_group()

    def _loop(self, stop: _SignalStop) -> Dict[str, Any]:
        cfg = self.cfg
        max_steps = int(cfg["train"]["max_steps"])
        val_every, ckpt_every = int(cfg["val"]["every"]), int(cfg["ckpt"]["every"])
        log_every, img_every = max(1, int(cfg["log"]["every"])), int(cfg["log"]["image_every"])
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
        loader = self._loader()
        sums: Dict[str, float] = {}
        count = 0
        ran = 0
        stopped: Optional[str] = None
        ckpt_path: Optional[str] = None
        t0 = time.perf_counter()
        while self.step < max_steps and stopped is None:
            if self.batch_in_epoch >= self.steps_per_epoch:
                self.epoch, self.batch_in_epoch = self.epoch + 1, 0
            self.sampler.set_epoch(self.epoch)
            self.sampler.set_start(self.batch_in_epoch * self.per_rank_batch)
            for batch in loader:
                loss, metrics, out = self.train_step(batch)
                self.step += 1
                self.batch_in_epoch += 1
                ran += 1
                # one collective per step: the stop flag (max over ranks) and the metrics (mean)
                names = sorted(metrics)
                want_stop = bool(stop.signum) or (self.stop_after is not None and ran >= self.stop_after)
                vec = torch.stack([loss.float()] + [metrics[k].float() for k in names]).to(self.device)
                flag = torch.tensor([1.0 if want_stop else 0.0], device=self.device)
                if self.world > 1:
                    dist.all_reduce(vec)
                    vec /= self.world
                    dist.all_reduce(flag, op=dist.ReduceOp.MAX)
                values = dict(zip(["train/loss"] + names, vec.tolist()))
                for k, v in values.items():
                    sums[k] = sums.get(k, 0.0) + v
                count += 1
                if bar is not None:
                    bar.update(1)
                    key = "train/epe" if "train/epe" in values else "train/abs_rel"
                    bar.set_postfix(loss=f"{values['train/loss']:.3f}", **{key[6:]: f"{values[key]:.3f}"},
                                    lr=f"{self.optimizer.param_groups[1]['lr']:.2e}")
                if self.step % log_every == 0 or self.step == max_steps:
                    avg = {k: v / count for k, v in sums.items()}
                    avg["train/learning_rate"] = self.optimizer.param_groups[0]["lr"]
                    avg["train/learning_rate_rest"] = self.optimizer.param_groups[1]["lr"]
                    avg["train/seconds_per_step"] = (time.perf_counter() - t0) / max(ran, 1)
                    self._record(avg)
                    sums, count = {}, 0
                if self.writer is not None and img_every and self.step % img_every == 0:
                    self._images(batch, out)
                if self.val_sets and val_every and self.step % val_every == 0:
                    self._record(self.validate())
                if flag.item() > 0:
                    stopped = signal.Signals(stop.signum).name if stop.signum else "stop_after"
                if stopped or self.step >= max_steps or (ckpt_every and self.step % ckpt_every == 0):
                    if self.batch_in_epoch >= self.steps_per_epoch:
                        self.epoch, self.batch_in_epoch = self.epoch + 1, 0
                    ckpt_path = self.save()
                if stopped or self.step >= max_steps:
                    break
            else:  # the epoch ran out (unless a checkpoint at its last batch already moved past it)
                if self.batch_in_epoch:
                    self.epoch, self.batch_in_epoch = self.epoch + 1, 0
        if bar is not None:
            bar.close()
        seconds = (time.perf_counter() - t0) / max(ran, 1)
        if stopped is None and self.step >= max_steps:
            if self.val_sets and cfg["val"]["at_end"] and (not val_every or self.step % val_every):
                self._record(self.validate())
            if self.is_main and cfg["ckpt"]["save_final_model"]:
                import monsterpp
                monsterpp.save_model(self.model, os.path.join(self.run_dir, "model.safetensors"))
        if stopped:
            self.log(f"stopped by {stopped} at step {self.step}; checkpoint {ckpt_path}; continue with --resume")
        else:
            self.log(f"done: step {self.step}, {seconds:.3f} s/step")
        return {"step": self.step, "stopped": stopped, "checkpoint": ckpt_path, "val": dict(self.last_val),
                "seconds_per_step": seconds}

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
            from . import mvs
            for k, v in mvs.image_summaries(batch, out).items():
                self.writer.add_image(f"images/{k}", v, self.step, dataformats="HWC")
            return
        from monsterpp.viz import colorize_disparity
        gt = batch["disp"][0, 0].numpy()
        valid = batch["valid"][0].numpy() >= 0.5
        pred = out.disp_preds[-1][0, 0].detach().float().cpu().numpy()
        lo, hi = (float(gt[valid].min()), float(gt[valid].max())) if valid.any() else (None, None)
        imgs = {"left": batch["left"][0].permute(1, 2, 0).numpy().clip(0, 255).astype(np.uint8),
                "disp_pred": colorize_disparity(pred, min_disp=lo, max_disp=hi),
                "disp_gt": colorize_disparity(gt, valid=valid, min_disp=lo, max_disp=hi)}
        if out.depth_mono is not None:
            imgs["depth_mono"] = colorize_disparity(out.depth_mono[0, 0].detach().float().cpu().numpy())
        for k, v in imgs.items():
            self.writer.add_image(f"images/{k}", v, self.step, dataformats="HWC")
