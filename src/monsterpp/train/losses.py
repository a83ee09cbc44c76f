"""Training loss of MonSter++ and RT-MonSter++, as the official training scripts compute it.

Both variants supervise every entry of the model's ``disp_preds`` (official order, see
:class:`~monsterpp.models.common.StereoOutput`) with an L1 loss weighted exponentially towards the
last prediction, plus a smooth-L1 loss on the initial (cost-volume regression) disparity::

    loss = 1.0 * smooth_l1(init_disp, gt)                      (beta 1, mean over valid pixels)
         + sum_i  w_i * mean(|disp_preds[i] - gt|)              (mean over valid pixels)
    w_i  = g ** (n - i - 1),  n = len(disp_preds)

* MonSter++: ``g = gamma ** (15 / (n - 1))`` ("adjusted gamma"), so the first prediction always
  weighs ``gamma ** 15`` whatever the number of iterations. ``n`` counts *every* entry: with
  ``iters = N`` the model returns ``N - 7`` stereo predictions and then 7 (mono, stereo) pairs, so
  ``n = N + 7`` (29 for the official ``train_iters = 22``). The monocular-branch loss of the paper
  (L_Mono) is exactly the mono entries of those pairs; there is no separate term, and the raw
  ``depth_mono`` is not supervised.
* RT-MonSter++: ``g = gamma`` (no adjustment); ``n`` counts the 1/16, 1/8 and 1/4 predictions and
  the one mono prediction (``iters // 4 + iters // 4 + iters // 2 + 1`` entries).

Valid pixels: ``valid >= 0.5`` and ``|gt| < max_disp``; NaN predictions are excluded per term.
Metrics (last prediction, valid pixels): ``epe`` (mean absolute error) and the *fractions of
pixels with error below* 1, 3 and 5 px (``1px``, ``3px``, ``5px``), as the official scripts log
them under ``train/``.

One deliberate difference: where a term has no valid pixel at all the official code produces a
NaN loss (mean of an empty tensor); here such a term contributes an exact zero that stays attached
to the graph (so distributed training still gets a gradient for every parameter).

Note that the paper's equation writes the weights as ``gamma ** (N1 + N2 - i)``; the released code,
followed here, uses the exponent ``n - i - 1`` and (for MonSter++) the adjusted gamma.

The MVS model (:func:`depth_sequence_loss`) has the same prediction sequence and takes the same
weights (adjusted gamma) and init term; only the error is measured on depth (see there).
"""

from __future__ import annotations

from typing import Dict, Iterable, List, Optional, Sequence, Tuple

import torch
import torch.nn.functional as F

__all__ = ["sequence_loss", "sequence_weights", "valid_mask", "disparity_metrics", "mono_ssi_loss",
           "SEQUENCE_LOSS_VARIANTS",
           "depth_sequence_loss", "depth_train_metrics", "DEPTH_SPACES"]

#: The variants whose training loss is :func:`sequence_loss` (the MVS model's is :func:`depth_sequence_loss`).
SEQUENCE_LOSS_VARIANTS = ("monster", "rt")
#: the exponent the MonSter++ "adjusted gamma" normalises to (official constant)
ADJUSTED_GAMMA_SPAN = 15.0


def sequence_weights(n: int, gamma: float = 0.9, adjusted: bool = True) -> List[float]:
    """Weights of the ``n`` sequence predictions, first to last (the last weighs 1).

    ``adjusted=True`` (MonSter++): ``(gamma ** (15 / (n - 1))) ** (n - i - 1)``; ``adjusted=False``
    (RT-MonSter++): ``gamma ** (n - i - 1)``. A single prediction weighs 1 either way (the official
    adjusted formula divides by zero there).
    """
    if n < 1:
        raise ValueError(f"need at least one prediction, got {n}")
    if n == 1:
        return [1.0]
    g = gamma ** (ADJUSTED_GAMMA_SPAN / (n - 1)) if adjusted else gamma
    return [g ** (n - i - 1) for i in range(n)]


def valid_mask(disp_gt: torch.Tensor, valid: torch.Tensor, max_disp: float) -> torch.Tensor:
    """``(B, 1, H, W)`` bool: ``valid >= 0.5`` and ``|gt| < max_disp``.

    ``disp_gt`` is ``(B, 1, H, W)``; ``valid`` is ``(B, H, W)`` or ``(B, 1, H, W)`` (float or bool).
    """
    if disp_gt.dim() != 4 or disp_gt.shape[1] != 1:
        raise ValueError(f"disp_gt must be (B, 1, H, W), got {tuple(disp_gt.shape)}")
    if valid.dim() == 3:
        valid = valid.unsqueeze(1)
    if valid.shape != disp_gt.shape:
        raise ValueError(f"valid {tuple(valid.shape)} does not match disp_gt {tuple(disp_gt.shape)}")
    return (valid.float() >= 0.5) & (disp_gt.abs() < max_disp)


def _masked_mean(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    if bool(mask.any()):
        return x[mask].mean()
    return (x.nan_to_num(0.0) * 0.0).sum()  # empty: exact zero, still on the graph


def _sequence_total(init_err: Optional[torch.Tensor], init_weight: float, errors: Iterable[torch.Tensor],
                    weights: Sequence[float], mask: torch.Tensor) -> Tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The sequence loss both parameterisations share: ``init_weight`` x smooth-L1 of the initial
    estimate's signed error, then ``w_i`` x mean |error| of every prediction, accumulated in the
    official order (init term first). NaN errors are left out of the masks. Returns
    ``(loss, loss_init, loss_seq)``; ``errors`` may be a generator (evaluated one at a time)."""
    loss_init = mask.new_zeros((), dtype=torch.float32)
    if init_err is not None and init_weight:
        m = mask & ~torch.isnan(init_err)
        if bool(m.any()):
            e = init_err[m]
            loss_init = init_weight * F.smooth_l1_loss(e, torch.zeros_like(e), reduction="mean")
        else:
            loss_init = (init_err.nan_to_num(0.0) * 0.0).sum()
    loss = loss_init
    loss_seq = mask.new_zeros((), dtype=torch.float32)
    for w, err in zip(weights, errors):
        err = err.abs()
        term = w * _masked_mean(err, mask & ~torch.isnan(err))
        loss = loss + term
        loss_seq = loss_seq + term.detach()
    return loss, loss_init, loss_seq


@torch.no_grad()
def disparity_metrics(pred: torch.Tensor, disp_gt: torch.Tensor, mask: torch.Tensor,
                      prefix: str = "train/") -> Dict[str, torch.Tensor]:
    """EPE and the fractions of valid pixels with error < 1, 3, 5 px (0-d float tensors).

    Without any valid pixel the official code reports ``epe = 0`` (and so fractions of 1); same here.
    """
    epe = (pred.detach().float() - disp_gt.float()).abs()[mask]
    if epe.numel() == 0:
        epe = torch.zeros(1, device=pred.device)
    return {
        f"{prefix}epe": epe.mean(),
        f"{prefix}1px": (epe < 1).float().mean(),
        f"{prefix}3px": (epe < 3).float().mean(),
        f"{prefix}5px": (epe < 5).float().mean(),
    }


def sequence_loss(
    disp_preds: Sequence[torch.Tensor],
    init_disp: Optional[torch.Tensor],
    disp_gt: torch.Tensor,
    valid: torch.Tensor,
    *,
    variant: str = "monster",
    gamma: float = 0.9,
    max_disp: float = 192,
    init_weight: float = 1.0,
    adjusted: Optional[bool] = None,
) -> Tuple[torch.Tensor, Dict[str, torch.Tensor]]:
    """The official training loss; returns ``(loss, metrics)``.

    ``disp_preds``: list of ``(B, 1, H, W)`` predictions in the model's official order;
    ``init_disp``: ``(B, 1, H, W)`` (or None to leave the smooth-L1 term out); ``disp_gt``:
    ``(B, 1, H, W)``; ``valid``: ``(B, H, W)`` or ``(B, 1, H, W)``. ``variant`` picks the weighting
    ("monster": adjusted gamma, "rt": plain gamma); ``adjusted`` overrides that choice. Everything
    is computed in float32 (predictions from a bf16/fp16 forward are cast up first).
    Metrics also hold ``train/loss_init`` and ``train/loss_seq`` (detached parts of the loss).
    """
    if variant not in SEQUENCE_LOSS_VARIANTS:
        raise ValueError(f"variant must be one of {SEQUENCE_LOSS_VARIANTS}, got {variant!r}")
    n = len(disp_preds)
    if n < 1:
        raise ValueError("disp_preds is empty")
    gt = disp_gt.float()
    mask = valid_mask(gt, valid, max_disp)
    if bool(torch.isinf(gt[mask]).any()):
        raise ValueError("ground truth has infinite values at valid pixels")
    weights = sequence_weights(n, gamma, variant == "monster" if adjusted is None else adjusted)

    def error(pred: torch.Tensor) -> torch.Tensor:
        if pred.shape != gt.shape:
            raise ValueError(f"prediction {tuple(pred.shape)} does not match ground truth {tuple(gt.shape)}")
        return pred.float() - gt

    init_err = None if init_disp is None else init_disp.float() - gt
    loss, loss_init, loss_seq = _sequence_total(init_err, init_weight, map(error, disp_preds), weights, mask)
    metrics = disparity_metrics(disp_preds[-1], gt, mask)
    metrics["train/loss_init"] = loss_init.detach()
    metrics["train/loss_seq"] = loss_seq.detach()
    return loss, metrics


def _median_mad(x: torch.Tensor, mask: torch.Tensor) -> Tuple[torch.Tensor, torch.Tensor]:
    """Per-sample median and mean absolute deviation over ``mask``: ``(B, N)`` -> two ``(B, 1)``."""
    med = x.masked_fill(~mask, float("nan")).nanmedian(dim=1, keepdim=True).values
    dev = ((x - med).abs() * mask).sum(1, keepdim=True) / mask.sum(1, keepdim=True).clamp(min=1)
    return med.nan_to_num(0.0), dev


def mono_ssi_loss(depth_mono: torch.Tensor, disp_gt: torch.Tensor, valid: torch.Tensor, *,
                  max_disp: float = 192, eps: float = 1e-6) -> torch.Tensor:
    """Scale-and-shift-invariant L1 loss of the monocular branch (MiDaS / Depth Anything style).

    Not part of the official recipes (there the monocular branch is a frozen Depth Anything V2);
    the models this package trains from scratch use it to teach the branch relative inverse depth.
    A rectified pair's disparity is proportional to inverse depth, so the GT disparity is the
    target up to scale and shift. Per sample, prediction and target are each normalised by their
    median and mean absolute deviation over the valid pixels, and the mean absolute difference of
    the normalised maps is returned (a scalar; samples with fewer than 16 valid pixels count zero).

    ``depth_mono (B, 1, h, w)`` (resized bilinearly to the GT size when it differs), ``disp_gt
    (B, 1, H, W)``, ``valid (B, H, W)`` or ``(B, 1, H, W)``.
    """
    gt = disp_gt.float()
    pred = depth_mono.float()
    if pred.shape[-2:] != gt.shape[-2:]:
        pred = F.interpolate(pred, size=gt.shape[-2:], mode="bilinear", align_corners=False)
    mask = valid_mask(gt, valid, max_disp).flatten(1) & torch.isfinite(pred).flatten(1)
    p, g = pred.flatten(1).nan_to_num(0.0), gt.flatten(1)
    pm, ps = _median_mad(p, mask)
    gm, gs = _median_mad(g, mask)
    diff = ((p - pm) / (ps + eps) - (g - gm) / (gs + eps)).abs() * mask
    enough = (mask.sum(1) >= 16).float()
    per = diff.sum(1) / mask.sum(1).clamp(min=1)
    return (per * enough).sum() / enough.sum().clamp(min=1)


DEPTH_SPACES = ("log", "depth")


@torch.no_grad()
def depth_train_metrics(pred: torch.Tensor, depth_gt: torch.Tensor, mask: torch.Tensor,
                        prefix: str = "train/") -> Dict[str, torch.Tensor]:
    """AbsRel, RMSE and the share of pixels with ``max(p/g, g/p) < 1.25`` over ``mask`` (0-d tensors,
    pooled over the batch's valid pixels). Without any valid pixel: 0, 0 and 1."""
    p = pred.detach().float()[mask].clamp(min=1e-6)
    g = depth_gt.float()[mask]
    if g.numel() == 0:
        z = torch.zeros((), device=pred.device)
        return {f"{prefix}abs_rel": z, f"{prefix}rmse": z, f"{prefix}a1": z + 1.0}
    ratio = torch.maximum(p / g, g / p)
    return {f"{prefix}abs_rel": ((p - g).abs() / g).mean(), f"{prefix}rmse": ((p - g) ** 2).mean().sqrt(),
            f"{prefix}a1": (ratio < 1.25).float().mean()}


def depth_sequence_loss(
    depth_preds: Sequence[torch.Tensor],
    init_depth: Optional[torch.Tensor],
    depth_gt: torch.Tensor,
    valid: torch.Tensor,
    depth_range: torch.Tensor,
    num_depths: int,
    *,
    gamma: float = 0.9,
    init_weight: float = 1.0,
    adjusted: bool = True,
    space: str = "log",
) -> Tuple[torch.Tensor, Dict[str, torch.Tensor]]:
    """The MVS model's training loss: the stereo sequence loss with depth errors; ``(loss, metrics)``.

    ``depth_preds``: the model's ``(B, 1, H, W)`` metric depths (:class:`~monsterpp.models.mvs.MVSOutput`
    order); ``init_depth`` ``(B, 1, H, W)`` or None; ``depth_gt (B, 1, H, W)``; ``valid (B, H, W)`` or
    ``(B, 1, H, W)``; ``depth_range (B, 2)``; ``num_depths``: the model's hypotheses::

        loss = init_weight * smooth_l1(e(init_depth))  +  sum_i w_i * mean(|e(depth_preds[i])|)
        w_i  = sequence_weights(n, gamma, adjusted)         (the stereo model's weights)

    ``space="log"`` (default): ``e(p) = (ln p - ln g) * (D - 1) / ln(d_max / d_min)``, the log-depth
    error in hypothesis bins -- the units the model iterates in, as disparity pixels are for the
    stereo loss (so the smooth-L1 threshold of 1 means one bin); relative, so near and far pixels
    weigh alike (AbsRel and delta are relative too). ``space="depth"``: ``e(p) = p - g`` in the
    poses' units (AFNet's L1 on depth). Valid pixels: ``valid >= 0.5`` and ``gt > 0`` (finite); GT
    beyond the hypothesis range still counts (AFNet does not cap the loss either).
    Metrics (last prediction): ``abs_rel``, ``rmse``, ``a1``, plus ``loss_init`` and ``loss_seq``.
    """
    if space not in DEPTH_SPACES:
        raise ValueError(f"loss.depth_space must be one of {DEPTH_SPACES}, got {space!r}")
    n = len(depth_preds)
    if n < 1:
        raise ValueError("depth_preds is empty")
    gt = depth_gt.float()
    if gt.dim() != 4 or gt.shape[1] != 1:
        raise ValueError(f"depth_gt must be (B, 1, H, W), got {tuple(gt.shape)}")
    if valid.dim() == 3:
        valid = valid.unsqueeze(1)
    mask = (valid.float() >= 0.5) & (gt > 0) & torch.isfinite(gt)
    safe_gt = torch.where(mask, gt, torch.ones_like(gt))
    rng = depth_range.float()
    per_bin = ((num_depths - 1) / (rng[:, 1].log() - rng[:, 0].log())).view(-1, 1, 1, 1)

    def error(pred: torch.Tensor) -> torch.Tensor:
        if pred.shape != gt.shape:
            raise ValueError(f"prediction {tuple(pred.shape)} does not match ground truth {tuple(gt.shape)}")
        p = pred.float()
        if space == "log":
            return (p.clamp(min=1e-12).log() - safe_gt.log()) * per_bin
        return p - safe_gt

    weights = sequence_weights(n, gamma, adjusted)
    init_err = None if init_depth is None else error(init_depth)
    loss, loss_init, loss_seq = _sequence_total(init_err, init_weight, map(error, depth_preds), weights, mask)
    metrics = depth_train_metrics(depth_preds[-1], gt, mask)
    metrics["train/loss_init"] = loss_init.detach()
    metrics["train/loss_seq"] = loss_seq.detach()
    return loss, metrics
