"""Building models: variant -> class, name -> model, file -> model.

* :data:`VARIANTS`: the model class of each :attr:`MonsterConfig.variant <monsterpp.core.config.MonsterConfig.variant>`.
* :func:`build_model`: a model with fresh weights from a config.
* :func:`create_model`: a model from a registered name (:data:`monsterpp.weights.catalogue.MODELS`) or a config,
  optionally with its monocular branch initialised from official Depth Anything V2 weights.
* :func:`load_model`: a model from a checkpoint file or a registered weights name (the one path every
  command, predictor and script takes to a trained model).
* :func:`convert_checkpoint`: official ``.pth`` <-> our ``.safetensors``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Optional, Tuple, Union

import torch
import torch.nn as nn

from monsterpp.core.config import MonsterConfig
from monsterpp.core.errors import CheckpointError
from monsterpp.core.registry import Registry
from monsterpp.core.types import PathLike
from monsterpp.io.formats import atomic_write
from ..weights.catalogue import model_config
from .checkpoints import (infer_config, load_depth_anything, load_mono_weights, load_state_dict_into, read_state_dict,
                          save_model, to_official_state_dict)
from .monster import MonSter
from .mvs import MonSterMVS
from .rt import RTMonSter

__all__ = ["VARIANTS", "build_model", "create_model", "load_model", "convert_checkpoint"]

#: ``MonsterConfig.variant`` -> model class (each class takes the config, then its inference options as
#: keywords: :mod:`monsterpp.models.parts`).
VARIANTS: Registry[type] = Registry("model variant")
VARIANTS.register("monster", MonSter)
VARIANTS.register("rt", RTMonSter)
VARIANTS.register("mvs", MonSterMVS)


def build_model(config: MonsterConfig, **options: bool) -> nn.Module:
    """A model of ``config`` (class from :data:`VARIANTS`) with freshly initialised weights; ``options``
    are the class's inference options (``release_volumes``, ``lean_inference``, ``fused_gru``: see
    :mod:`monsterpp.models.parts`), all ``True`` when not given."""
    return VARIANTS.get(config.variant)(config, **options)


def create_model(name_or_config: Union[str, MonsterConfig] = "monsterpp_vitl", *, mono: Optional[str] = None,
                 mono_weights: Optional[PathLike] = None, depth_anything: Optional[PathLike] = None,
                 **overrides: Any) -> nn.Module:
    """Build a model from a registry name (``monsterpp_vits`` ... ``rt_monsterpp``;
    :data:`monsterpp.weights.catalogue.MODELS`) or a config; ``overrides`` change its config fields (all at
    once, so that fields checked together can change together).

    ``mono``: the monocular prior (:data:`monsterpp.mono.PRIORS`: ``dav1_vitl``, ``midas_beit_large_512``,
    ...; default: the config's, Depth Anything V2 of its encoder). ``mono_weights``: optional path of the
    prior's official checkpoint (or a registered name such as ``dav1_vitl``, downloaded on first use)
    that initialises it (for training from scratch; :func:`monsterpp.models.checkpoints.load_mono_weights`);
    otherwise all weights are random. ``depth_anything`` is the same for a Depth Anything file.
    """
    if mono is not None:
        overrides["mono"] = mono  # with the other fields at once: the ablation fields are checked together
    if isinstance(name_or_config, MonsterConfig):
        cfg = name_or_config.replace(**overrides) if overrides else name_or_config
    else:
        cfg = model_config(name_or_config, **overrides)
    model = build_model(cfg)
    weights = mono_weights if mono_weights is not None else depth_anything
    if weights is not None:
        from ..weights import resolve_weights

        path = resolve_weights(weights, kind="mono")
        (load_depth_anything if depth_anything is not None else load_mono_weights)(model, path)
    return model


def load_model(
    path: PathLike,
    *,
    device: Union[str, torch.device] = "cpu",
    max_disp: Optional[int] = None,
    iters: Optional[int] = None,
    config: Optional[MonsterConfig] = None,
    **overrides: Any,
) -> nn.Module:
    """Load a MonSter++ / RT-MonSter++ / MonSter++ MVS model from an official ``.pth``, our
    ``.safetensors``, or a registered name (``"default"``, ``"Mix_all_large"``, ...: see
    :func:`monsterpp.weights.resolve_weights`, which downloads released checkpoints into the Hugging
    Face cache on first use).

    The variant, encoder size and GRU widths are read off the tensors (for our format: from the
    embedded config, which is the only way an MVS checkpoint is recognised); ``max_disp`` and
    ``iters`` default to the settings of the matching official release (by file name) or to
    the values saved with our format, and can be overridden, as can other config fields
    (``variant="mvs"`` builds the MVS model over accuracy-model weights). Parameters are float32
    whatever the file stores (the embedded default is saved in float16). Returns the model in eval mode.
    """
    from ..weights import resolve_weights

    path = str(resolve_weights(path, kind="stereo"))
    sd, saved_cfg = read_state_dict(path)
    # Files may store half precision (the embedded default does, to stay small); the models compute in
    # float32, so widen here rather than rely on load_state_dict's implicit cast into float32 parameters.
    sd = {k: v.float() if v.is_floating_point() and v.dtype != torch.float32 else v for k, v in sd.items()}
    if config is None:
        if saved_cfg is not None:
            try:
                config = MonsterConfig.from_dict(saved_cfg)
            except (TypeError, ValueError) as e:
                raise CheckpointError(f"{path}: invalid embedded config ({e})") from None
            changes = {k: v for k, v in dict(overrides, max_disp=max_disp, iters=iters).items() if v is not None}
            config = config.replace(**changes) if changes else config
        else:
            try:
                config = infer_config(sd, path, max_disp=max_disp, iters=iters, **overrides)
            except ValueError as e:
                if isinstance(e, CheckpointError):
                    raise CheckpointError(f"{path}: {e}") from None
                raise
    model = build_model(config)
    load_state_dict_into(model, sd, source=path)
    model = model.to(device).eval()
    model._loaded_from = (path, state_stamp(model))
    return model


def state_stamp(model: nn.Module) -> Tuple[int, ...]:
    """Where every tensor of the state dict lives and its in-place version counter: changes whenever a
    weight is replaced or modified in place (not a content hash: equal weights elsewhere differ)."""
    return tuple(v for t in model.state_dict().values() for v in (t.data_ptr(), t._version))


def loaded_from(model: nn.Module) -> Optional[str]:
    """The weights file :func:`load_model` read into ``model``, while none of its tensors has changed since
    (:func:`state_stamp`); else ``None``."""
    record = getattr(model, "_loaded_from", None)
    if record is None or record[1] != state_stamp(model):
        return None
    return record[0]


def convert_checkpoint(src: PathLike, dst: PathLike, **overrides: Any) -> Path:
    """Official ``.pth`` -> our ``.safetensors`` (+ JSON), or ours -> official ``.pth`` when ``dst``
    ends in ``.pth``/``.pt``."""
    dst = Path(dst)
    model = load_model(src, **overrides)
    if dst.suffix in (".pth", ".pt"):
        official = to_official_state_dict(model.state_dict(), model.config.variant)
        dst.parent.mkdir(parents=True, exist_ok=True)
        with atomic_write(dst) as f:
            torch.save(official, f)
        return dst
    return save_model(model, dst)
