"""Losses without labels, for adapting a stereo model to a user's own unlabelled recordings.

Three terms, each weighted by the run's ``loss`` section (:data:`~monsterpp.train.config.DEFAULTS`):

* **photometric reconstruction** (``photometric_weight``): the right view warped into the left one by the
  predicted disparity (exact sub-pixel sampling, :func:`~monsterpp.refine.warp.disp_warp` with
  ``exact=True``) is compared with the left view, ``ssim_share * (1 - SSIM) / 2 + (1 - ssim_share) * L1``
  on intensities in [0, 1] over 3x3 windows (the Monodepth form). Pixels are left out where the
  prediction itself says the right camera cannot see them: their match falls outside the right image, or a
  nearer surface lands on or beyond it in the right view (:func:`visible_mask`, a left-right visibility
  check of the one disparity map).
* **edge-aware smoothness** (``smooth_weight``): first or second differences (``smooth_order``) of the
  disparity divided by its mean, weighted by ``exp(-10 |image gradient|)``, so that the map may change
  where the image does. The second order (default) does not penalise slanted surfaces.
* **sparse pseudo-labels** (``proxy_weight``): smooth-L1 to a classical matcher's disparities where they
  passed its left-right check and confidence threshold
  (:meth:`monsterpp.methods.SGBMPredictor.proxies`), in the spirit of confidence-guided adaptation
  (Tonioni et al., ICCV 2017). They anchor the scale where the photometric term is ambiguous.

Every prediction of the training-mode forward is scored, weighted like the supervised sequence loss
(:func:`~monsterpp.train.losses.sequence_weights`), and the initial disparity with ``init_weight``.
:func:`objective` is the same loss on one final prediction: the held-back figure that decides whether an
adapted model is better than the one it started from. Nothing here reads ground truth.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, Mapping, Optional, Sequence, Tuple

import torch
import torch.nn.functional as F

from monsterpp.refine.warp import disp_warp

from .losses import SEQUENCE_LOSS_VARIANTS, sequence_weights

__all__ = ["UnsupervisedWeights", "ssim_dissimilarity", "photometric_error", "visible_mask", "smoothness",
           "proxy_error", "unsupervised_loss", "objective", "LOSS_KINDS"]

#: ``loss.kind``: training against labels (the paper's recipes) or without them (adaptation).
LOSS_KINDS = ("supervised", "unsupervised")


@dataclass(frozen=True)
class UnsupervisedWeights:
    """The weights and settings of the three terms (module docstring), read from a run's ``loss`` section."""

    photometric: float = 1.0
    ssim_share: float = 0.85
    smooth: float = 0.1
    smooth_order: int = 2
    proxy: float = 0.2
    occlusion_margin: float = 0.5

    @classmethod
    def from_config(cls, loss: Mapping[str, object]) -> "UnsupervisedWeights":
        w = cls(float(loss["photometric_weight"]), float(loss["ssim_share"]), float(loss["smooth_weight"]),
                int(loss["smooth_order"]), float(loss["proxy_weight"]), float(loss["occlusion_margin"]))
        if w.smooth_order not in (1, 2):
            raise ValueError(f"loss.smooth_order must be 1 or 2, got {w.smooth_order}")
        if not 0.0 <= w.ssim_share <= 1.0:
            raise ValueError(f"loss.ssim_share must be within [0, 1], got {w.ssim_share}")
        if min(w.photometric, w.smooth, w.proxy) < 0 or w.photometric + w.smooth + w.proxy <= 0:
            raise ValueError("the unsupervised loss needs weights >= 0, not all of them 0 (loss.photometric_weight, "
                             "loss.smooth_weight, loss.proxy_weight)")
        return w


def _finite(disp: torch.Tensor) -> torch.Tensor:
    """``disp`` in float32 with non-finite values as 0, which pass no gradient back (a diverged prediction must
    not turn every gradient into NaN; the masks leave such pixels out)."""
    return disp.float().nan_to_num(0.0, posinf=0.0, neginf=0.0)


def _intensity(img: torch.Tensor) -> torch.Tensor:
    """``(B, 3, H, W)`` in 0-255 -> float32 in [0, 1]."""
    return img.float() / 255.0


def ssim_dissimilarity(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """``(1 - SSIM) / 2`` of two ``(B, C, H, W)`` images in [0, 1] over 3x3 windows (reflected at the border),
    averaged over channels: ``(B, 1, H, W)`` in [0, 1]."""
    c1, c2 = 0.01 ** 2, 0.03 ** 2
    xp, yp = F.pad(x, (1, 1, 1, 1), mode="reflect"), F.pad(y, (1, 1, 1, 1), mode="reflect")
    mx, my = F.avg_pool2d(xp, 3, 1), F.avg_pool2d(yp, 3, 1)
    sx = F.avg_pool2d(xp * xp, 3, 1) - mx * mx
    sy = F.avg_pool2d(yp * yp, 3, 1) - my * my
    sxy = F.avg_pool2d(xp * yp, 3, 1) - mx * my
    ssim = ((2 * mx * my + c1) * (2 * sxy + c2)) / ((mx * mx + my * my + c1) * (sx + sy + c2))
    return ((1 - ssim) / 2).clamp(0, 1).mean(1, keepdim=True)


def photometric_error(left: torch.Tensor, right: torch.Tensor, disp: torch.Tensor,
                      ssim_share: float = 0.85) -> torch.Tensor:
    """Per-pixel error ``(B, 1, H, W)`` of the left view ``(B, 3, H, W)`` (0-255) against the right view
    warped by ``disp (B, 1, H, W)`` (module docstring)."""
    lf, rf = _intensity(left), _intensity(right)
    # Finite sampling positions only: grid_sample's backward on the CPU writes out of bounds for NaN ones.
    w = disp.shape[-1]
    warped = disp_warp(rf, _finite(disp).clamp(-w, 2 * w), exact=True)
    l1 = (lf - warped).abs().mean(1, keepdim=True)
    if ssim_share <= 0:
        return l1
    return ssim_share * ssim_dissimilarity(lf, warped) + (1 - ssim_share) * l1


@torch.no_grad()
def visible_mask(disp: torch.Tensor, margin: float = 0.5) -> torch.Tensor:
    """``(B, 1, H, W)`` bool: the left pixels that the right camera sees, by ``disp (B, 1, H, W)`` alone.

    A pixel ``x`` lands at ``r(x) = x - d(x)`` in the right view. It is out of view when ``r(x) < 0``, and
    hidden when a pixel to its right lands at or left of it, ``min over x' > x of r(x') <= r(x) - margin``:
    that pixel has the larger disparity, so it is the nearer surface and covers ``x`` (a running minimum
    along each row from the right). NaN disparities count as not visible."""
    d = disp.float()
    w = d.shape[-1]
    xs = torch.arange(w, device=d.device, dtype=torch.float32).view(1, 1, 1, w)
    r = xs - d.nan_to_num(float("inf"))
    after = torch.flip(torch.cummin(torch.flip(r, dims=[-1]), dim=-1).values, dims=[-1])
    nearest_after = torch.cat([after[..., 1:], torch.full_like(after[..., :1], float("inf"))], dim=-1)
    return (r >= 0) & (nearest_after > r - margin) & torch.isfinite(d)


def smoothness(disp: torch.Tensor, image: torch.Tensor, order: int = 2) -> torch.Tensor:
    """Edge-aware smoothness of ``disp (B, 1, H, W)`` guided by ``image (B, 3, H, W)`` (0-255): the mean of
    ``|diff^order (d / mean d)| * exp(-10 |diff image|)`` along rows and columns, a scalar."""
    d = _finite(disp)
    d = d / d.detach().abs().mean(dim=(2, 3), keepdim=True).clamp(min=1e-3)
    img = _intensity(image).mean(1, keepdim=True)

    def diffs(t: torch.Tensor, dim: int, n: int) -> torch.Tensor:
        for _ in range(n):
            t = t.diff(dim=dim)
        return t

    total = d.new_zeros(())
    for dim in (-1, -2):
        dd = diffs(d, dim, order).abs()
        edge = torch.exp(-10.0 * diffs(img, dim, 1).abs())
        if order == 2:  # the image gradient on both sides of the second difference's centre
            edge = torch.minimum(edge.narrow(dim, 0, edge.shape[dim] - 1), edge.narrow(dim, 1, edge.shape[dim] - 1))
        total = total + (dd * edge).mean()
    return total


def proxy_error(disp: torch.Tensor, proxy: torch.Tensor) -> Tuple[torch.Tensor, torch.Tensor]:
    """Smooth-L1 (beta 1 px) of ``disp`` against ``proxy`` (both ``(B, 1, H, W)``; NaN in ``proxy``: no
    pseudo-label) and the mask of pixels that have one."""
    mask = torch.isfinite(proxy) & torch.isfinite(disp)
    err = F.smooth_l1_loss(_finite(disp), proxy.float().nan_to_num(0.0), reduction="none", beta=1.0)
    return err, mask


def _masked_mean(x: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean of ``x`` over ``mask``; an exact zero still on the graph where the mask is empty."""
    x = torch.where(mask, x, torch.zeros_like(x))
    return x.sum() / mask.sum().clamp(min=1)


def _terms(disp: torch.Tensor, left: torch.Tensor, right: torch.Tensor, proxy: Optional[torch.Tensor],
           w: UnsupervisedWeights) -> Dict[str, torch.Tensor]:
    """The three terms of one prediction ``(B, 1, H, W)`` and its visible share."""
    disp = disp.float()
    seen = visible_mask(disp.detach(), w.occlusion_margin)
    out = {"visible": seen.float().mean()}
    out["photo"] = _masked_mean(photometric_error(left, right, disp, w.ssim_share), seen) if w.photometric \
        else disp.new_zeros(())
    out["smooth"] = smoothness(disp, left, w.smooth_order) if w.smooth else disp.new_zeros(())
    if proxy is not None and w.proxy:
        err, mask = proxy_error(disp, proxy)
        out["proxy"] = _masked_mean(err, mask)
    else:
        out["proxy"] = disp.new_zeros(())
    out["total"] = w.photometric * out["photo"] + w.smooth * out["smooth"] + w.proxy * out["proxy"]
    return out


def unsupervised_loss(disp_preds: Sequence[torch.Tensor], init_disp: Optional[torch.Tensor], left: torch.Tensor,
                      right: torch.Tensor, proxy: Optional[torch.Tensor], weights: UnsupervisedWeights, *,
                      variant: str = "monster", gamma: float = 0.9, init_weight: float = 1.0,
                      adjusted: Optional[bool] = None) -> Tuple[torch.Tensor, Dict[str, torch.Tensor]]:
    """The adaptation loss of a training-mode forward; returns ``(loss, metrics)``.

    ``disp_preds``: the model's ``(B, 1, H, W)`` predictions in its official order; ``init_disp`` ``(B, 1, H,
    W)`` or None; ``left``, ``right`` ``(B, 3, H, W)`` in 0-255; ``proxy`` ``(B, 1, H, W)`` pseudo-labels
    (NaN: none) or None. The predictions are weighted as :func:`~monsterpp.train.losses.sequence_loss`
    weighs them (``variant``, ``gamma``, ``adjusted``). Metrics (``train/``): ``loss_photo``,
    ``loss_smooth``, ``loss_proxy`` and ``visible`` of the last prediction, and ``objective``, its total."""
    if variant not in SEQUENCE_LOSS_VARIANTS:
        raise ValueError(f"variant must be one of {SEQUENCE_LOSS_VARIANTS}, got {variant!r}")
    if not disp_preds:
        raise ValueError("disp_preds is empty")
    for name, t in (("left", left), ("right", right)) + ((("proxy", proxy),) if proxy is not None else ()):
        if t.shape[-2:] != disp_preds[-1].shape[-2:]:
            raise ValueError(f"{name} {tuple(t.shape)} does not match the predictions {tuple(disp_preds[-1].shape)}")
    seq_w = sequence_weights(len(disp_preds), gamma, variant == "monster" if adjusted is None else adjusted)
    loss = left.new_zeros((), dtype=torch.float32)
    if init_disp is not None and init_weight:
        loss = loss + init_weight * _terms(init_disp, left, right, proxy, weights)["total"]
    last: Dict[str, torch.Tensor] = {}
    for i, (wi, pred) in enumerate(zip(seq_w, disp_preds)):
        terms = _terms(pred, left, right, proxy, weights)
        loss = loss + wi * terms["total"]
        if i == len(disp_preds) - 1:
            last = terms
    metrics = {f"train/loss_{k}": last[k].detach() for k in ("photo", "smooth", "proxy")}
    metrics["train/visible"] = last["visible"].detach()
    metrics["train/objective"] = last["total"].detach()
    return loss, metrics


def objective(disp: torch.Tensor, left: torch.Tensor, right: torch.Tensor, proxy: Optional[torch.Tensor],
              weights: UnsupervisedWeights) -> Dict[str, torch.Tensor]:
    """The unsupervised objective of one final prediction ``disp (B, 1, H, W)``: ``objective`` (the weighted
    total), ``photo``, ``smooth``, ``proxy`` and ``visible`` (0-d tensors): what a held-back share of the
    user's frames scores a model by."""
    terms = _terms(disp, left, right, proxy, weights)
    return {"objective" if k == "total" else k: v.detach() for k, v in terms.items()}
