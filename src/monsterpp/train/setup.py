"""Optimizer, schedule, BatchNorm freezing and process-group setup of the trainer (official settings).

AdamW over two groups (the monocular DPT feature head at ``lr * feature_head_lr_scale``, every other
trainable parameter at ``lr``), the one-cycle schedule over ``max_steps + extra_schedule_steps``, and
``init_distributed`` for ``torchrun`` (NCCL on CUDA, gloo on CPU), the SIGTERM/SIGINT flag the loop polls and
the TensorBoard image logging.
"""

from __future__ import annotations

import signal
from typing import Any, Dict, List, Mapping, Tuple

import numpy as np
import torch
import torch.distributed as dist
import torch.nn as nn

from monsterpp.layers import freeze_batchnorm as _freeze_batchnorm

from .config import ConfigError

__all__ = ["freeze_batchnorm", "param_groups", "build_optimizer", "build_scheduler", "init_distributed", "SignalStop",
           "log_images"]

def freeze_batchnorm(model: nn.Module, mode: str = "official") -> None:
    """:func:`monsterpp.layers.freeze_batchnorm` with the config's error type."""
    try:
        _freeze_batchnorm(model, mode)
    except ValueError as e:
        raise ConfigError(f"train.freeze_bn: {e}") from None


def param_groups(model: nn.Module, lr: float, feature_head_scale: float) -> List[Dict[str, Any]]:
    """Official grouping: the DPT feature head (``mono.feature_head``) at ``lr * scale``, the rest of the
    trainable parameters at ``lr``. Frozen parameters are left out."""
    mono = getattr(model, "mono", None)
    head = [] if mono is None else [p for p in mono.feature_head.parameters() if p.requires_grad]
    ids = {id(p) for p in head}
    rest = [p for p in model.parameters() if p.requires_grad and id(p) not in ids]
    return [{"params": head, "lr": lr * feature_head_scale, "name": "feature_head"},
            {"params": rest, "lr": lr, "name": "rest"}]


def build_optimizer(model: nn.Module, optim_cfg: Mapping[str, Any]) -> torch.optim.AdamW:
    groups = param_groups(model, float(optim_cfg["lr"]), float(optim_cfg["feature_head_lr_scale"]))
    return torch.optim.AdamW(groups, lr=float(optim_cfg["lr"]), betas=tuple(optim_cfg["betas"]),
                             eps=float(optim_cfg["eps"]), weight_decay=float(optim_cfg["weight_decay"]))


def build_scheduler(optimizer: torch.optim.Optimizer, optim_cfg: Mapping[str, Any], max_steps: int):
    """``optim.schedule``: the official one-cycle schedule over ``max_steps + extra_schedule_steps``, or
    ``constant`` (each group at its ``lr`` throughout: a run cut short by time has no schedule to finish)."""
    kind = str(optim_cfg.get("schedule") or "one_cycle")
    if kind == "constant":
        return torch.optim.lr_scheduler.LambdaLR(optimizer, lambda step: 1.0)
    if kind != "one_cycle":
        raise ConfigError(f"optim.schedule must be one_cycle or constant, got {kind!r}")
    return torch.optim.lr_scheduler.OneCycleLR(
        optimizer, max_lr=[g["lr"] for g in optimizer.param_groups],
        total_steps=int(max_steps) + int(optim_cfg["extra_schedule_steps"]),
        pct_start=float(optim_cfg["pct_start"]), cycle_momentum=False,
        anneal_strategy=str(optim_cfg["anneal_strategy"]), div_factor=float(optim_cfg["div_factor"]),
        final_div_factor=float(optim_cfg["final_div_factor"]))


def init_distributed(device_pref: str = "auto") -> Tuple[int, int, int, torch.device]:
    """``(rank, world_size, local_rank, device)``; initialises the process group under torchrun (torchrun's
    environment as :class:`monsterpp.core.distributed.ShardEnv` reads it for every sharded command)."""
    from monsterpp.core.distributed import ShardEnv, init_process_group

    env = ShardEnv.from_environ()
    rank, world, local = env.rank, env.world_size, env.local_rank
    use_cuda = torch.cuda.is_available() if device_pref == "auto" else device_pref.startswith("cuda")
    if use_cuda and not torch.cuda.is_available():
        raise ConfigError("train.device=cuda but CUDA is not available")
    device = torch.device(f"cuda:{local}") if use_cuda else torch.device("cpu")
    if use_cuda:
        torch.cuda.set_device(device)
    init_process_group(env, "nccl" if use_cuda else "gloo")
    if dist.is_initialized():
        rank, world = dist.get_rank(), dist.get_world_size()
    return rank, world, local, device


class SignalStop:
    """Turns SIGTERM / SIGINT into a flag the loop polls (a second SIGINT interrupts at once)."""

    def __init__(self) -> None:
        self.signum = 0
        self._old: Dict[int, Any] = {}

    def __enter__(self) -> "SignalStop":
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


def log_images(writer: Any, step: int, batch: Mapping[str, torch.Tensor], out: Any) -> None:
    """TensorBoard images of the first sample of a batch: left view, predicted / GT disparity, mono depth."""
    from monsterpp.io.viz import colorize_disparity
    if "disp" not in batch:  # unlabelled frames: the pseudo-labels stand in for the missing ground truth
        batch = dict(batch, disp=batch["proxy"].nan_to_num(0.0), valid=torch.isfinite(batch["proxy"][:, 0]).float())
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
        writer.add_image(f"images/{k}", v, step, dataformats="HWC")
