"""What the trainer does differently for the MVS model: batch keys, loss, validation, images.

The trainer itself is variant-agnostic: a stereo run calls :mod:`monsterpp.train.stereo`, an MVS run
(``model.name`` of variant ``"mvs"``) these. MVS batches hold ``images (B, N, 3, H, W)``,
``intrinsics (B, N, 3, 3)``, ``poses (B, N, 4, 4)``, ``depth_range (B, 2)``, ``depth (B, 1, H, W)``
and ``valid (B, H, W)`` (see :func:`monsterpp.train.data.to_tensors`).
"""

from __future__ import annotations

import math
from typing import Any, Callable, Dict, Mapping, Optional, Tuple

import numpy as np
import torch
import torch.distributed as dist
import torch.nn.functional as F

from .losses import depth_sequence_loss, mono_ssi_loss

__all__ = ["MVS_KEYS", "forward_loss", "validate", "predict_depth", "score_depth", "image_summaries"]

MVS_KEYS = ("images", "intrinsics", "poses", "depth_range", "depth", "valid")
#: Validation metrics reported per set (from :func:`monsterpp.eval.metrics.depth_metrics`).
VAL_METRICS = ("abs_rel", "sq_rel", "rmse", "a1")


def forward_loss(model: torch.nn.Module, batch: Mapping[str, torch.Tensor], cfg: Mapping[str, Any],
                 device: torch.device, num_depths: int, autocast: Callable[[], Any]
                 ) -> Tuple[torch.Tensor, Dict[str, torch.Tensor], Any]:
    """Training-mode forward and :func:`~monsterpp.train.losses.depth_sequence_loss` (plus the
    optional scale-and-shift-invariant monocular term against the inverse GT depth)."""
    x = {k: batch[k].to(device, non_blocking=True) for k in MVS_KEYS}
    with autocast():
        out = model(x["images"], x["intrinsics"], x["poses"], x["depth_range"],
                    iters=int(cfg["train"]["train_iters"]), test_mode=False)
    lcfg = cfg["loss"]
    adjusted = True if lcfg.get("adjusted_gamma") is None else bool(lcfg["adjusted_gamma"])
    loss, metrics = depth_sequence_loss(out.depth_preds, out.init_depth, x["depth"], x["valid"], x["depth_range"],
                                        num_depths, gamma=float(lcfg["gamma"]), init_weight=float(lcfg["init_weight"]),
                                        adjusted=adjusted, space=str(lcfg.get("depth_space", "log")))
    if float(lcfg.get("mono_weight") or 0.0) > 0 and out.depth_mono is not None:
        # The monocular branch predicts relative inverse depth: its target is 1 / depth up to scale and shift.
        gt, ok = x["depth"], (x["valid"].unsqueeze(1) >= 0.5) & (x["depth"] > 0)
        inv = torch.where(ok, 1.0 / torch.where(ok, gt, torch.ones_like(gt)), torch.zeros_like(gt))
        mono = mono_ssi_loss(out.depth_mono, inv, ok.float(), max_disp=math.inf)
        loss = loss + float(lcfg["mono_weight"]) * mono
        metrics["train/loss_mono"] = mono.detach()
    return loss, metrics, out


def _pad32(x: torch.Tensor) -> Tuple[torch.Tensor, Tuple[int, int]]:
    """Pad ``(B, N, 3, H, W)`` at the bottom/right to multiples of 32 (replicated): pixel coordinates
    and hence the intrinsics stay as they are."""
    h, w = x.shape[-2:]
    ph, pw = (-h) % 32, (-w) % 32
    if ph or pw:
        b, n = x.shape[:2]
        x = F.pad(x.reshape(b * n, 3, h, w), (0, pw, 0, ph), mode="replicate").view(b, n, 3, h + ph, w + pw)
    return x, (h, w)


@torch.no_grad()
def predict_depth(model: torch.nn.Module, sample: Mapping[str, torch.Tensor], device: torch.device, iters: int,
                  autocast: Callable[[], Any]) -> torch.Tensor:
    """Test-mode depth ``(H, W)`` (CPU) of one un-batched sample (tensors as :func:`to_tensors` makes them)."""
    images, (h, w) = _pad32(sample["images"][None].to(device))
    with autocast():
        depth = model(images, sample["intrinsics"][None].to(device), sample["poses"][None].to(device),
                      sample["depth_range"][None].to(device), iters=iters, test_mode=True)
    return depth.float()[0, 0, :h, :w].cpu()


def score_depth(pred: np.ndarray, sample: Mapping[str, torch.Tensor]) -> Optional[Dict[str, float]]:
    """:func:`monsterpp.eval.metrics.depth_metrics` of one ``(H, W)`` prediction against a sample's GT
    within its ``(d_min, d_max)`` (AFNet's mask); None when at most 5 pixels are valid (AFNet skips those)."""
    from monsterpp.eval.metrics import depth_metrics
    gt, lo, hi = sample["depth"][0].numpy(), float(sample["depth_range"][0]), float(sample["depth_range"][1])
    mask = (sample["valid"].numpy() >= 0.5) & (gt > lo) & (gt < hi)
    if mask.sum() <= 5:
        return None
    return depth_metrics(pred, gt, mask)


@torch.no_grad()
def validate(trainer: Any) -> Dict[str, float]:
    """Per-image depth metrics averaged over images (AFNet's protocol: GT within the sample's
    ``(d_min, d_max)``), each rank scoring a slice, sums all-reduced. Keys
    ``val/<set>/{abs_rel,sq_rel,rmse,a1,images}``. The trainer has put the model in eval mode."""
    model, rank, world, device = trainer.model, trainer.rank, trainer.world, trainer.device
    out: Dict[str, float] = {}
    iters = int(trainer.cfg["val"]["iters"])
    for vs in trainer.val_sets:
        acc = torch.zeros(len(VAL_METRICS) + 1, dtype=torch.float64, device=device)
        for i in range(rank, len(vs), world):
            s = vs[i]
            m = score_depth(predict_depth(model, s, device, iters, trainer._autocast).numpy(), s)
            if m is None:
                continue
            acc += torch.tensor([m[k] for k in VAL_METRICS] + [1.0], dtype=torch.float64, device=device)
        if world > 1:
            dist.all_reduce(acc)
        n = max(acc[-1].item(), 1.0)
        for j, k in enumerate(VAL_METRICS):
            out[f"val/{vs.name}/{k}"] = acc[j].item() / n
        out[f"val/{vs.name}/images"] = acc[-1].item()
    return out


def image_summaries(batch: Mapping[str, torch.Tensor], out: Any) -> Dict[str, np.ndarray]:
    """TensorBoard images of the first sample: reference view, predicted and GT depth (as inverse
    depth in the Turbo colormap, near = red), the monocular map."""
    from monsterpp.io.viz import colorize_disparity
    gt = batch["depth"][0, 0].numpy()
    valid = (batch["valid"][0].numpy() >= 0.5) & (gt > 0)
    pred = out.depth_preds[-1][0, 0].detach().float().cpu().numpy()
    inv_gt = np.where(valid, 1.0 / np.where(valid, gt, 1.0), 0.0)
    inv_pred = 1.0 / np.maximum(pred, 1e-6)
    lo, hi = (float(inv_gt[valid].min()), float(inv_gt[valid].max())) if valid.any() else (None, None)
    imgs: Dict[str, np.ndarray] = {
        "reference": batch["images"][0, 0].permute(1, 2, 0).numpy().clip(0, 255).astype(np.uint8),
        "inv_depth_pred": colorize_disparity(inv_pred, min_disp=lo, max_disp=hi),
        "inv_depth_gt": colorize_disparity(inv_gt, valid=valid, min_disp=lo, max_disp=hi),
    }
    if out.depth_mono is not None:
        imgs["depth_mono"] = colorize_disparity(out.depth_mono[0, 0].detach().float().cpu().numpy())
    return imgs
