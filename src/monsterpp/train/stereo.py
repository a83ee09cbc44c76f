"""What the trainer does for the stereo models (MonSter++, RT-MonSter++): loss and validation.

The counterpart of :mod:`monsterpp.train.mvs`; the trainer picks one of the two by the model's
variant. Stereo batches hold ``left``/``right (B, 3, H, W)`` in 0-255, ``disp (B, 1, H, W)`` and
``valid (B, H, W)`` (see :func:`monsterpp.train.data.to_tensors`); unlabelled batches (adaptation,
``loss.kind=unsupervised``) hold ``proxy (B, 1, H, W)`` pseudo-labels (NaN: none) instead of the last two.
"""

from __future__ import annotations

import contextlib
from typing import Any, Callable, Dict, Mapping, Sequence, Tuple

import torch
import torch.distributed as dist

from .losses import mono_ssi_loss, sequence_loss
from .unsupervised import UnsupervisedWeights, objective, unsupervised_loss

__all__ = ["forward_loss", "forward_unsupervised", "validate", "score", "score_objective"]


def _views(batch: Mapping[str, torch.Tensor], device: torch.device, channels_last: bool
           ) -> Tuple[torch.Tensor, torch.Tensor]:
    # channels-last inputs keep the convolutions in the layout that is fast for bf16 on CPU (train.channels_last)
    fmt = torch.channels_last if channels_last else torch.contiguous_format
    return tuple(batch[k].to(device, non_blocking=True).contiguous(memory_format=fmt)  # type: ignore[return-value]
                 for k in ("left", "right"))


def forward_loss(model: torch.nn.Module, batch: Mapping[str, torch.Tensor], cfg: Mapping[str, Any],
                 device: torch.device, variant: str, autocast: Callable[[], Any]
                 ) -> Tuple[torch.Tensor, Dict[str, torch.Tensor], Any]:
    """Training-mode forward and :func:`~monsterpp.train.losses.sequence_loss` over every prediction,
    plus the scale-and-shift-invariant monocular term when ``loss.mono_weight`` > 0 (the monocular
    branch trains only where it has no pretrained weights, as for the shipped default)."""
    left, right = _views(batch, device, bool(cfg["train"].get("channels_last")))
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


def forward_unsupervised(model: torch.nn.Module, batch: Mapping[str, torch.Tensor], cfg: Mapping[str, Any],
                         device: torch.device, variant: str, autocast: Callable[[], Any], channels_last: bool
                         ) -> Tuple[torch.Tensor, Dict[str, torch.Tensor], Any]:
    """Training-mode forward and :func:`~monsterpp.train.unsupervised.unsupervised_loss` over every
    prediction: the views and their pseudo-labels. A batch of a mixture with labelled generated scenes
    (rehearsal) also carries ``disp``/``valid`` (0 where a sample has none); ``loss.rehearse_weight`` x the
    supervised :func:`~monsterpp.train.losses.sequence_loss` on those pixels is added."""
    left, right = _views(batch, device, channels_last)
    proxy = batch["proxy"].to(device, non_blocking=True) if "proxy" in batch else None
    with autocast():
        out = model(left, right, iters=int(cfg["train"]["train_iters"]), test_mode=False)
    lcfg = cfg["loss"]
    seq = dict(variant=variant, gamma=float(lcfg["gamma"]), init_weight=float(lcfg["init_weight"]),
               adjusted=lcfg["adjusted_gamma"])
    loss, metrics = unsupervised_loss(out.disp_preds, out.init_disp, left, right, proxy,
                                      UnsupervisedWeights.from_config(lcfg), **seq)
    rehearse = float(lcfg.get("rehearse_weight") or 0.0)
    if rehearse > 0 and "disp" in batch:
        sup, _ = sequence_loss(out.disp_preds, out.init_disp, batch["disp"].to(device, non_blocking=True),
                               batch["valid"].to(device, non_blocking=True), max_disp=float(cfg["model"]["max_disp"]),
                               **seq)
        loss = loss + rehearse * sup
        metrics["train/loss_rehearse"] = sup.detach()
    return loss, metrics, out


@torch.no_grad()
def validate(trainer: Any) -> Dict[str, float]:
    """:func:`score` of the trainer's model on its validation sets at ``val.iters`` iterations, under the
    run's autocast, each rank scoring a slice (:func:`score_objective` for unlabelled sets). The trainer
    has put the model in eval mode."""
    iters, kw = int(trainer.cfg["val"]["iters"]), dict(device=trainer.device, autocast=trainer._autocast,
                                                        rank=trainer.rank, world=trainer.world)
    labelled = [vs for vs in trainer.val_sets if not getattr(vs.dataset, "unlabelled", False)]
    out = score(trainer.model, labelled, iters, **kw) if labelled else {}
    weights = UnsupervisedWeights.from_config(trainer.cfg["loss"])
    for vs in trainer.val_sets:
        if getattr(vs.dataset, "unlabelled", False):
            out.update(score_objective(trainer.model, vs, iters, weights, **kw))
    return out


def _predict_padded(model: torch.nn.Module, left: torch.Tensor, right: torch.Tensor, iters: int,
                    autocast: Callable[[], Any]) -> torch.Tensor:
    """The model's test-mode disparity ``(B, 1, H, W)`` of views padded to a multiple of 32, unpadded."""
    from monsterpp.inference.steps import InputPadder
    padder = InputPadder(left.shape, divis_by=32)
    left, right = padder.pad_tensors(left, right)
    with autocast():
        pred = model(left, right, iters=iters, test_mode=True)
    return padder.unpad(pred.float())


@torch.no_grad()
def score_objective(model: torch.nn.Module, vs: Any, iters: int, weights: UnsupervisedWeights, *,
                    device: torch.device, autocast: Callable[[], Any] = contextlib.nullcontext, rank: int = 0,
                    world: int = 1) -> Dict[str, float]:
    """The unsupervised objective (:func:`~monsterpp.train.unsupervised.objective`) of the model's final
    prediction, averaged over the images of the unlabelled set ``vs`` (this rank scoring ``rank::world``):
    keys ``val/<set>/{objective,photo,smooth,proxy,images}``. Lower is better."""
    names = ("objective", "photo", "smooth", "proxy")
    acc = torch.zeros(len(names) + 1, dtype=torch.float64, device=device)
    for i in range(rank, len(vs), world):
        s = vs[i]
        left, right = s["left"][None].to(device), s["right"][None].to(device)
        pred = _predict_padded(model, left, right, iters, autocast)
        proxy = s["proxy"][None].to(device) if "proxy" in s else None
        terms = objective(pred, left, right, proxy, weights)
        acc += torch.tensor([terms[k].item() for k in names] + [1.0], dtype=torch.float64, device=device)
    if world > 1:
        dist.all_reduce(acc)
    n = max(acc[-1].item(), 1.0)
    out = {f"val/{vs.name}/{k}": acc[j].item() / n for j, k in enumerate(names)}
    out[f"val/{vs.name}/images"] = acc[-1].item()
    return out


@torch.no_grad()
def score(model: torch.nn.Module, sets: Sequence[Any], iters: int, *, device: torch.device,
          autocast: Callable[[], Any] = contextlib.nullcontext, include_occluded: bool = False,
          rank: int = 0, world: int = 1) -> Dict[str, float]:
    """Per-image EPE and bad-pixel rate (% of pixels with error > the set's threshold), averaged over
    images (the official validation's protocol), this rank scoring images ``rank::world``, sums
    all-reduced when ``world`` > 1. Pixels count where ``valid`` holds, where the GT is below the set's
    ``max_disp`` (if it has one) and, unless ``include_occluded``, where ``nocc`` holds (when the set
    has it). Images with no such pixel are skipped. Keys ``val/<set>/{epe,bad<threshold>,images}``."""
    out: Dict[str, float] = {}
    for vs in sets:
        acc = torch.zeros(3, dtype=torch.float64, device=device)  # sum of EPE, sum of bad fraction, images
        for i in range(rank, len(vs), world):
            s = vs[i]
            left, right = s["left"][None].to(device), s["right"][None].to(device)
            pred = _predict_padded(model, left, right, iters, autocast).cpu()[0, 0]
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
