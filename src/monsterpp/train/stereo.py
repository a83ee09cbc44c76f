"""What the trainer does for the stereo models (MonSter++, RT-MonSter++): loss and validation.

The counterpart of :mod:`monsterpp.train.mvs`; the trainer picks one of the two by the model's
variant. Stereo batches hold ``left``/``right (B, 3, H, W)`` in 0-255, ``disp (B, 1, H, W)`` and
``valid (B, H, W)`` (see :func:`monsterpp.train.data.to_tensors`).
"""

from __future__ import annotations

import contextlib
from typing import Any, Callable, Dict, Mapping, Sequence, Tuple

import torch
import torch.distributed as dist

from .losses import mono_ssi_loss, sequence_loss

__all__ = ["forward_loss", "validate", "score"]


def forward_loss(model: torch.nn.Module, batch: Mapping[str, torch.Tensor], cfg: Mapping[str, Any],
                 device: torch.device, variant: str, autocast: Callable[[], Any]
                 ) -> Tuple[torch.Tensor, Dict[str, torch.Tensor], Any]:
    """Training-mode forward and :func:`~monsterpp.train.losses.sequence_loss` over every prediction,
    plus the scale-and-shift-invariant monocular term when ``loss.mono_weight`` > 0 (the monocular
    branch trains only where it has no pretrained weights, as for the shipped default)."""
    # channels-last inputs keep the convolutions in the layout that is fast for bf16 on CPU (train.channels_last)
    fmt = torch.channels_last if cfg["train"].get("channels_last") else torch.contiguous_format
    left = batch["left"].to(device, non_blocking=True).contiguous(memory_format=fmt)
    right = batch["right"].to(device, non_blocking=True).contiguous(memory_format=fmt)
    disp = batch["disp"].to(device, non_blocking=True)
    valid = batch["valid"].to(device, non_blocking=True)
    with autocast():
        out = model(left, right, iters=int(cfg["train"]["train_iters"]), test_mode=False)
    lcfg, max_disp = cfg["loss"], float(cfg["model"]["max_disp"])
    loss, metrics = sequence_loss(out.disp_preds, out.init_disp, disp, valid, variant=variant,
                                  gamma=float(lcfg["gamma"]), max_disp=max_disp,
                                  init_weight=float(lcfg["init_weight"]), adjusted=lcfg["adjusted_gamma"])
    if float(lcfg.get("mono_weight") or 0.0) > 0 and out.depth_mono is not None:
        mono = mono_ssi_loss(out.depth_mono, disp, valid, max_disp=max_disp)
        loss = loss + float(lcfg["mono_weight"]) * mono
        metrics["train/loss_mono"] = mono.detach()
    return loss, metrics, out


@torch.no_grad()
def validate(trainer: Any) -> Dict[str, float]:
    """:func:`score` of the trainer's model on its validation sets at ``val.iters`` iterations, under the
    run's autocast, each rank scoring a slice. The trainer has put the model in eval mode."""
    return score(trainer.model, trainer.val_sets, int(trainer.cfg["val"]["iters"]), device=trainer.device,
                 autocast=trainer._autocast, rank=trainer.rank, world=trainer.world)


@torch.no_grad()
def score(model: torch.nn.Module, sets: Sequence[Any], iters: int, *, device: torch.device,
          autocast: Callable[[], Any] = contextlib.nullcontext, include_occluded: bool = False,
          rank: int = 0, world: int = 1) -> Dict[str, float]:
    """Per-image EPE and bad-pixel rate (% of pixels with error > the set's threshold), averaged over
    images (the official validation's protocol), this rank scoring images ``rank::world``, sums
    all-reduced when ``world`` > 1. Pixels count where ``valid`` holds, where the GT is below the set's
    ``max_disp`` (if it has one) and, unless ``include_occluded``, where ``nocc`` holds (when the set
    has it). Images with no such pixel are skipped. Keys ``val/<set>/{epe,bad<threshold>,images}``."""
    from monsterpp.inference.steps import InputPadder
    out: Dict[str, float] = {}
    for vs in sets:
        acc = torch.zeros(3, dtype=torch.float64, device=device)  # sum of EPE, sum of bad fraction, images
        for i in range(rank, len(vs), world):
            s = vs[i]
            left, right = s["left"][None].to(device), s["right"][None].to(device)
            padder = InputPadder(left.shape, divis_by=32)
            left, right = padder.pad_tensors(left, right)
            with autocast():
                pred = model(left, right, iters=iters, test_mode=True)
            pred = padder.unpad(pred.float()).cpu()[0, 0]
            gt = s["disp"][0]
            mask = s["valid"] >= 0.5
            if vs.max_disp is not None:
                mask &= gt.abs() < float(vs.max_disp)
            if "nocc" in s and not include_occluded:
                mask &= s["nocc"] >= 0.5
            if not bool(mask.any()):
                continue
            err = (pred - gt).abs()[mask]
            acc += torch.tensor([err.mean().item(), (err > vs.threshold).float().mean().item(), 1.0],
                                dtype=torch.float64, device=device)
        if world > 1:
            dist.all_reduce(acc)
        n = max(acc[2].item(), 1.0)
        out[f"val/{vs.name}/epe"] = acc[0].item() / n
        out[f"val/{vs.name}/bad{vs.threshold:g}"] = 100.0 * acc[1].item() / n
        out[f"val/{vs.name}/images"] = acc[2].item()
    return out
