"""Training a monocular prior by itself, before MonSter++ (the paper's order: a pretrained prior, frozen).

Where no pretrained prior is at hand (a CPU-sized ``dav2_vitt``, a prior of one's own design),
:func:`train_prior` teaches :meth:`~monsterpp.mono.MonoPrior.depth` relative inverse depth from a
stereo training mixture's left views and their disparity (proportional to inverse depth), with the
scale-and-shift-invariant loss of :func:`monsterpp.train.losses.mono_ssi_loss`; the feature head is not
trained (MonSter++ starts it from the decoder, :meth:`~monsterpp.mono.MonoPrior.feature_head_init`).
The result is written in the prior's official layout (:meth:`~monsterpp.mono.MonoPrior.official_state_dict`),
so ``model.mono_weights=FILE`` (or ``create_model(..., mono_weights=FILE)``) loads it like a released file.

The configuration is a training recipe's (:data:`monsterpp.train.recipes.RECIPES`): ``model.name`` names
the prior (:data:`monsterpp.mono.PRIORS`; ``monsterpp train`` runs this for such a recipe), ``model.max_disp`` caps the disparities the loss reads, and ``data``, ``augment``, ``optim``
(lr, betas, weight decay, clipping, one-cycle schedule) and ``train`` (batch size, ``max_steps``,
``cpu_precision``, ``channels_last``, ``threads``, seed) mean what they mean for the stereo trainer.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path
from typing import Any, Dict, Mapping

import torch

from monsterpp.core.types import PathLike
from monsterpp.io.formats import atomic_write

from .config import ConfigError

__all__ = ["train_prior", "is_prior_run", "PRIOR_FILE"]

#: The file :func:`train_prior` writes in a run folder (``monsterpp train``).
PRIOR_FILE = "prior.pth"


def is_prior_run(cfg: Mapping[str, Any]) -> bool:
    """Whether a run configuration trains a monocular prior (``model.name`` is a prior's name)."""
    from monsterpp.mono import PRIORS

    return str(cfg["model"]["name"]) in PRIORS

log = logging.getLogger("monsterpp.train")


def _loader(cfg: Mapping[str, Any]) -> Any:
    from .data import ResumableSampler, build_train_dataset, seed_worker

    dataset = build_train_dataset(cfg)
    seed = int(cfg["train"]["seed"])
    sampler = ResumableSampler(dataset, shuffle=True, seed=seed)
    workers = int(cfg["data"]["num_workers"])
    kw: Dict[str, Any] = {"prefetch_factor": int(cfg["data"]["prefetch_factor"])} if workers > 0 else {}
    g = torch.Generator().manual_seed(seed)
    return sampler, torch.utils.data.DataLoader(dataset, batch_size=int(cfg["train"]["batch_size"]), sampler=sampler,
                                                num_workers=workers, drop_last=True, worker_init_fn=seed_worker,
                                                generator=g, **kw)


def _start_alive(prior: torch.nn.Module) -> None:
    """A randomly initialised depth head ends in a 1-channel convolution and a ReLU; on the nearly uniform
    features of an untrained encoder that convolution can be negative at every pixel, leaving the ReLU
    with no gradient to learn from. A bias of 1 starts every output on the ReLU's live side."""
    last = [m for m in prior.modules() if isinstance(m, torch.nn.Conv2d) and m.out_channels == 1]
    if last and last[-1].bias is not None:
        with torch.no_grad():
            last[-1].bias.fill_(1.0)


def train_prior(cfg: Mapping[str, Any], out: PathLike) -> Dict[str, float]:
    """Train the prior ``cfg["model"]["name"]`` alone for ``cfg["train"]["max_steps"]`` steps on CPU and write it to
    ``out`` (official layout, written atomically at the end). Returns ``steps``, ``seconds`` and the mean
    loss of the last 10% of steps (``loss``)."""
    from monsterpp.core.precision import autocast, channels_last_
    from monsterpp.mono import PRIORS, build_prior

    from .losses import mono_ssi_loss
    from .setup import build_scheduler

    name = str(cfg["model"]["name"])
    if name not in PRIORS:
        raise ConfigError(f"model.name must name a monocular prior to train ({', '.join(PRIORS)}), got {name!r}")
    tcfg, ocfg = cfg["train"], cfg["optim"]
    steps = int(tcfg["max_steps"])
    if steps < 1:
        raise ConfigError(f"train.max_steps must be at least 1, got {steps}")
    if int(tcfg.get("threads") or 0) > 0:
        torch.set_num_threads(int(tcfg["threads"]))
    precision = str(tcfg.get("cpu_precision") or "fp32")
    device = torch.device("cpu")
    torch.manual_seed(int(tcfg["seed"]))
    prior = build_prior(name)
    _start_alive(prior)
    prior.train()
    if tcfg.get("channels_last"):
        channels_last_(prior)
    params = [p for m in prior.pretrained() for p in m.parameters()]
    optimizer = torch.optim.AdamW(params, lr=float(ocfg["lr"]), betas=tuple(ocfg["betas"]), eps=float(ocfg["eps"]),
                                  weight_decay=float(ocfg["weight_decay"]))
    scheduler = build_scheduler(optimizer, ocfg, steps)
    sampler, loader = _loader(cfg)
    memory_format = torch.channels_last if tcfg.get("channels_last") else torch.contiguous_format
    losses, step, epoch, start = [], 0, 0, time.monotonic()
    while step < steps:
        sampler.set_epoch(epoch)
        for batch in loader:
            x = (batch["left"] / 127.5 - 1.0).contiguous(memory_format=memory_format)
            with autocast(device, precision):
                depth = prior.depth(x)
            loss = mono_ssi_loss(depth, batch["disp"], batch["valid"], max_disp=float(cfg["model"]["max_disp"]))
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(params, float(ocfg["grad_clip"]))
            optimizer.step()
            scheduler.step()
            losses.append(loss.item())
            step += 1
            if step % int(cfg["log"]["every"]) == 0 or step == steps:
                log.info("prior %s step %d/%d: ssi loss %.4f (%.2f s/step)", name, step, steps,
                         sum(losses[-50:]) / len(losses[-50:]), (time.monotonic() - start) / step)
            if step >= steps:
                break
        epoch += 1
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(out) as f:
        torch.save({k: v.detach().contiguous() for k, v in prior.official_state_dict().items()}, f)
    tail = losses[-max(1, steps // 10):]
    return {"steps": float(step), "seconds": time.monotonic() - start, "loss": sum(tail) / len(tail)}
