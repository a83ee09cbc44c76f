"""Training: the official recipes of MonSter++ / RT-MonSter++ on one trainer (single process or DDP).

Imports: eval, methods, stream, inference, models, weights, mono, refine, layers, data, io, core.

* :func:`~monsterpp.train.losses.sequence_loss`: the official loss (both variants).
* :func:`~monsterpp.train.recipes.recipe` / :data:`~monsterpp.train.recipes.RECIPES`: configs.
* :class:`~monsterpp.train.trainer.Trainer`: ``Trainer(cfg, run_dir, resume=...).fit()``.
* adaptation without labels: :func:`~monsterpp.train.adapt.adapt` (``monsterpp adapt``) on frames that
  :mod:`~monsterpp.train.frames` collects, with the losses of :mod:`~monsterpp.train.unsupervised`, and
  :class:`~monsterpp.train.online.OnlineAdapter` while a stream runs (``--adapt``).
* command line: ``monsterpp train --config NAME [--run-dir DIR] [--resume] [key=value ...]``.
"""

from .config import DEFAULTS, ConfigError, apply_overrides, merge
from .losses import disparity_metrics, sequence_loss, sequence_weights
from .recipes import RECIPES, recipe, recipe_names


def __getattr__(name):
    # the trainer pulls in torch.distributed and the model zoo; load on first use
    if name in ("Trainer", "freeze_batchnorm", "build_optimizer", "build_scheduler", "load_checkpoint",
                "latest_checkpoint", "save_checkpoint"):
        from . import trainer
        return getattr(trainer, name)
    raise AttributeError(f"module 'monsterpp.train' has no attribute {name!r}")


__all__ = ["DEFAULTS", "ConfigError", "RECIPES", "Trainer", "apply_overrides", "disparity_metrics", "merge",
           "recipe", "recipe_names", "sequence_loss", "sequence_weights", "freeze_batchnorm", "build_optimizer",
           "build_scheduler", "load_checkpoint", "latest_checkpoint", "save_checkpoint"]
