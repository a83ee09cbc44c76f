"""Adapting a stereo model to a user's own cameras without labels: :func:`adapt` (``monsterpp adapt``).

1. The frames: :func:`~monsterpp.train.frames.collect_frames` samples the source into ``OUT/frames`` with
   their pseudo-labels and holds a share back.
2. The input model's held-back objective (:func:`~monsterpp.train.stereo.score_objective`: the loss without
   labels of its final prediction, float32, at the model's own iterations), saved in ``OUT/baseline.json``.
3. The ``adapt`` recipe on the :class:`~monsterpp.train.trainer.Trainer`, run dir ``OUT`` (``checkpoints/``,
   ``metrics.jsonl``, ``config.json``; ``resume`` continues it), for ``steps`` or ``minutes``. Its mixture
   rehearses as many labelled generated scenes of the default's training domain as there are frames, under
   the supervised loss (``loss.rehearse_weight``; 0 drops them), so that the model keeps what it knew.
4. The adapted model's held-back objective. Only if it is lower than the input's is the model written,
   ``OUT/model.safetensors`` (loads as ``--weights`` everywhere); otherwise the result says so in one line
   and the input model stays what to use. ``OUT/summary.json`` records the run either way.

Nothing reads the user's ground truth: the frames are views only; the loss sees their views and
pseudo-labels, and labels of generated scenes only; the held-back objective sees views and pseudo-labels.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass, replace
from typing import Any, Callable, Dict, List, Optional, Sequence

import torch

from monsterpp.core.errors import InputError
from monsterpp.io.formats import atomic_write

from .config import ConfigError
from .frames import FrameSet, FrameSettings, collect_frames, read_manifest

__all__ = ["adapt", "AdaptResult", "held_objective", "BASELINE", "SUMMARY", "RESULT"]

BASELINE, SUMMARY, RESULT = "baseline.json", "summary.json", "model.safetensors"
#: ``train.max_steps`` of a run bounded by time only (the deadline ends it first)
UNBOUNDED_STEPS = 10 ** 7


@dataclass
class AdaptResult:
    """What :func:`adapt` made: ``path`` (``OUT/model.safetensors``, or ``None`` when the adapted model did
    not improve the held-back objective), ``improved``, ``message`` (the one line to tell the user) and
    ``summary`` (what ``OUT/summary.json`` holds)."""

    path: Optional[str]
    improved: bool
    message: str
    summary: Dict[str, Any]


def held_objective(model: torch.nn.Module, frames_dir: str, cfg: Dict[str, Any]) -> Dict[str, float]:
    """The unsupervised objective of ``model`` on the held-back frames of ``frames_dir``, float32, at the
    model's own iterations: ``objective``, ``photo``, ``smooth``, ``proxy``, ``images``."""
    from .data import ValDataset
    from .stereo import score_objective
    from .unsupervised import UnsupervisedWeights

    held = ValDataset(FrameSet(frames_dir, "held"), "held")
    was = model.training
    model.eval()
    try:
        scores = score_objective(model, held, int(model.config.iters),
                                 UnsupervisedWeights.from_config(cfg["loss"]), device=torch.device("cpu"))
    finally:
        model.train(was)
    return {k.rsplit("/", 1)[-1]: v for k, v in scores.items()}


def _config(out: str, weights: str, steps: Optional[int], minutes: Optional[float], train_mono: bool,
            overrides: Sequence[str], resume: bool) -> Dict[str, Any]:
    from .recipes import run_config

    items = [f"model.init={weights}", f"model.train_mono={str(bool(train_mono)).lower()}", f"data.root={out}"]
    if steps is not None:
        items.append(f"train.max_steps={int(steps)}")
    elif minutes is not None:
        items.append(f"train.max_steps={UNBOUNDED_STEPS}")
    return run_config("adapt", items + list(overrides), out, resume=resume)


def _iterations(cfg: Dict[str, Any], model: torch.nn.Module, overrides: Sequence[str]) -> None:
    """Train at the model's own iterations (at most the official 22), validate at them, unless overridden."""
    given = {o.split("=", 1)[0].strip() for o in overrides}
    if "train.train_iters" not in given and "train_iters" not in given:
        cfg["train"]["train_iters"] = min(int(model.config.iters), 22)
    if "val.iters" not in given:
        cfg["val"]["iters"] = int(model.config.iters)


def _rehearsal(cfg: Dict[str, Any], frames: int) -> None:
    """Give each rehearsal part of the mixture (``rehearse: true``) as many samples as the user's training
    frames (half of every epoch), rendered at the crop size with its disparities scaled to the crop's width
    (the recipe's are for 384 px), or drop them where ``loss.rehearse_weight`` is 0."""
    keep = float(cfg["loss"].get("rehearse_weight") or 0.0) > 0
    ch, cw = (int(v) for v in cfg["augment"]["crop_size"])
    parts = []
    for spec in cfg["data"]["train"]:
        if spec.get("rehearse"):
            if not keep:
                continue
            args = spec["args"]
            if args.get("width") != [cw, cw]:
                args["max_disp"] = [max(4.0, float(d) * cw / float(args["width"][0])) for d in args["max_disp"]]
            args.update(length=max(1, int(frames)), height=[ch, ch], width=[cw, cw])
        parts.append(spec)
    cfg["data"]["train"] = parts


def _baseline(model: torch.nn.Module, out: str, frames_dir: str, weights: str, cfg: Dict[str, Any],
              say: Callable[[str], Any]) -> Dict[str, float]:
    """The held-back objective of the input ``model`` (loaded from ``weights``), measured once per output folder."""
    path = os.path.join(out, BASELINE)
    if os.path.isfile(path):
        with open(path, encoding="utf-8") as f:
            saved = json.load(f)
        if saved.get("weights") == weights and saved.get("loss") == cfg["loss"]:
            return saved["objective"]
    say(f"scoring {weights} on the held-back frames")
    scores = held_objective(model, frames_dir, cfg)
    with atomic_write(path) as f:
        f.write((json.dumps({"weights": weights, "loss": cfg["loss"], "objective": scores}, indent=2) + "\n").encode())
    return scores


def _curves(out: str) -> Dict[str, List[List[float]]]:
    """The run's loss curve and held-back objective curve, from ``OUT/metrics.jsonl``."""
    loss, held = [], []
    path = os.path.join(out, "metrics.jsonl")
    if os.path.isfile(path):
        with open(path, encoding="utf-8") as f:
            for line in f:
                try:
                    rec = json.loads(line)
                except ValueError:  # a line cut by a hard kill
                    continue
                if "train/loss" in rec:
                    loss.append([rec["step"], rec["train/loss"], rec.get("train/objective", float("nan"))])
                if "val/held/objective" in rec:
                    held.append([rec["step"], rec["val/held/objective"]])
    return {"loss": loss, "held_objective": held}


def adapt(frames: Any, out: str, *, weights: str = "default", steps: Optional[int] = None,
          minutes: Optional[float] = None, resume: bool = False, train_mono: bool = False,
          settings: FrameSettings = FrameSettings(), overrides: Sequence[str] = (), description: str = "",
          say: Callable[[str], Any] = lambda line: None, progress: bool = False) -> AdaptResult:
    """Adapt ``weights`` (a file or registered name; any of our stereo models) to ``frames`` without labels
    and write the result under ``out`` (module docstring).

    ``frames``: a recorded stream source (:class:`~monsterpp.stream.PairFiles`, ``VideoFrames``,
    ``BagFrames``, ``ArrayFrames``) or a list of ``(left, right)`` uint8 RGB arrays; ``description`` names it
    in ``OUT/frames/frames.json``. ``steps``: optimizer steps (default: the recipe's); ``minutes``: stop
    training after this long (with ``steps``: whichever comes first); ``resume``: continue the run in
    ``out``. ``train_mono``: adapt the monocular branch's encoder and depth head too (else frozen).
    ``settings``: how frames are sampled and labelled (``settings.max_disp`` defaults to the model's range).
    ``overrides``: ``key=value`` settings of the ``adapt`` recipe (``optim.lr=2e-5``). ``say``: progress
    lines; ``progress``: a step bar on stderr.
    """
    from monsterpp.models.checkpoints import save_model
    from monsterpp.models.factory import load_model
    from monsterpp.weights import resolve_weights

    if steps is not None and int(steps) < 1:
        raise InputError(f"steps must be at least 1, got {steps}")
    if minutes is not None and not minutes > 0:
        raise InputError(f"minutes must be > 0, got {minutes}")
    started = time.monotonic()
    out = os.path.abspath(os.fspath(out))
    weights_file = str(resolve_weights(weights, kind="stereo"))
    model = load_model(weights_file)
    if getattr(model, "task", "stereo") != "stereo":
        raise InputError(f"{weights} is a multi-view model; adaptation without labels takes stereo models")
    has_run = os.path.isdir(os.path.join(out, "checkpoints"))
    if resume and not has_run:
        raise InputError(f"nothing to resume in {out} (no checkpoints/); run without --resume to start there")
    if has_run and not resume:
        raise InputError(f"{out} holds an adaptation run already: --resume (resume=True) continues it, or choose "
                         "another output folder")
    cfg = _config(out, weights, steps, minutes, train_mono, overrides, resume)
    _iterations(cfg, model, overrides)
    if settings.max_disp is None:
        settings = replace(settings, max_disp=int(model.config.max_disp))
    frames_dir = os.path.join(out, "frames")
    manifest = read_manifest(frames_dir) if resume else None
    if manifest is None:
        manifest = collect_frames(frames, frames_dir, settings, description=description, say=say)
    say(f"{len(manifest['train'])} frames to adapt on, {len(manifest['held'])} held back "
        f"({manifest['size'][1]}x{manifest['size'][0]}, pseudo-labels on {100 * manifest['proxy_density']:.0f} % of "
        "the pixels)")
    _rehearsal(cfg, len(manifest["train"]))
    before = _baseline(model, out, frames_dir, weights, cfg, say)
    del model  # the trainer builds its own from the same weights
    result = _train(cfg, out, resume, minutes, progress)
    trainer, summary_run = result
    after = held_objective(trainer.model, frames_dir, cfg)
    improved = after["objective"] < before["objective"]
    path = os.path.join(out, RESULT)
    change = f"{before['objective']:.4f} -> {after['objective']:.4f}"
    if improved:
        save_model(trainer.model, path, metadata={"adapted_from": weights, "adapt_steps": str(trainer.step)})
        message = f"adapted {weights} in {trainer.step} steps: held-back objective {change}; wrote {path}"
    else:
        kept = f" ({path} from an earlier run stays)" if os.path.isfile(path) else ""
        message = (f"the adapted model does not lower the held-back objective ({change}), so it is not written"
                   f"{kept}: keep using {weights}")
    summary = _summary(cfg, out, weights, manifest, trainer, summary_run, before, after, improved,
                       path if improved else None, time.monotonic() - started)
    with atomic_write(os.path.join(out, SUMMARY)) as f:
        f.write((json.dumps(summary, indent=2) + "\n").encode())
    return AdaptResult(path if improved else None, improved, message, summary)


def _train(cfg: Dict[str, Any], out: str, resume: bool, minutes: Optional[float], progress: bool) -> Any:
    """The trainer run of the ``adapt`` recipe; returns ``(trainer, fit summary)``."""
    from .trainer import Trainer

    cfg["log"]["progress"] = bool(progress)
    deadline = None if minutes is None else time.monotonic() + 60.0 * float(minutes)
    try:
        trainer = Trainer(cfg, out, resume="auto" if resume else False, deadline=deadline)
    except ConfigError as e:
        raise InputError(str(e)) from None
    t0 = time.monotonic()
    fit = trainer.fit()
    fit["seconds"] = time.monotonic() - t0
    return trainer, fit


def _summary(cfg: Dict[str, Any], out: str, weights: str, manifest: Dict[str, Any], trainer: Any,
             fit: Dict[str, Any], before: Dict[str, float], after: Dict[str, float], improved: bool,
             path: Optional[str], seconds: float) -> Dict[str, Any]:
    from monsterpp.core.precision import cpu_isa

    per_step = float(fit.get("seconds_per_step") or 0.0)
    return {
        "weights": weights, "result": path, "improved": improved,
        "objective_before": before, "objective_after": after,
        "steps": trainer.step, "stopped": fit.get("stopped"), "seconds_training": fit["seconds"],
        "seconds_per_step": per_step, "steps_per_hour": 3600.0 / per_step if per_step else None,
        "seconds_total": seconds, "precision": trainer.precision, "cpu": cpu_isa(),
        "threads": torch.get_num_threads(),
        "frames": dict({k: manifest[k] for k in ("source", "size", "proxy_density", "skipped")},
                       train=len(manifest["train"]), held=len(manifest["held"])),
        "curves": _curves(out), "train_mono": bool(cfg["model"]["train_mono"]),
        "recipe": {k: cfg[k] for k in ("loss", "optim", "augment", "train")},
    }
