"""Deterministic stand-in weights in the official checkpoint layouts, and tiny dataset layouts.

Imports: models, io, core.

The golden outputs in ``../shared/parity`` were made by running the official code on pseudo-random
weights drawn by one rule; :func:`seeded_param` is our implementation of that rule, so the same
tensors can be rebuilt here without any file. Every tensor comes from its own ``torch.Generator``
seeded with ``(seed * 1_000_003 + crc32(key)) mod (2**63 - 1)``:

* ``*num_batches_tracked`` -> zeros (int64)
* ``*running_mean`` -> N(0, 0.1^2); ``*running_var`` -> U(0.5, 1.5)
* rank >= 2 -> N(0, 1) / sqrt(prod(shape[1:]))
* rank 1 named ``weight`` or ``gamma`` -> 1 + N(0, 0.1^2)
* everything else -> N(0, 0.02^2)

:func:`parity_model` builds the model :func:`monsterpp.load_model` makes from a file of such
weights (same conversion path, no file), which is what the speed, memory and precision benchmarks
measure: weights of the released layouts, without downloading a release.
"""

from __future__ import annotations

import math
import zlib
from typing import Any, Dict, Iterable, List, Mapping, Optional, Sequence, Tuple

import torch

__all__ = ["seeded_param", "seeded_state_dict", "official_layout", "parity_model", "PARITY_LAYOUTS"]

#: The official layouts the golden cases use, by the names of ``../shared/parity/layouts``.
PARITY_LAYOUTS: Tuple[str, ...] = ("monster_vits", "monster_vitb", "monster_vitl", "rt_vits")


def seeded_param(key: str, shape: Sequence[int], seed: int) -> torch.Tensor:
    """The rule's tensor for parameter ``key`` of ``shape`` (module docstring)."""
    gen = torch.Generator().manual_seed((seed * 1_000_003 + zlib.crc32(key.encode())) % (2**63 - 1))
    shape = tuple(int(s) for s in shape)
    if key.endswith("num_batches_tracked"):
        return torch.zeros(shape, dtype=torch.int64)
    if key.endswith("running_mean"):
        return torch.randn(shape, generator=gen) * 0.1
    if key.endswith("running_var"):
        return torch.rand(shape, generator=gen) + 0.5
    if len(shape) >= 2:
        return torch.randn(shape, generator=gen) / math.sqrt(max(1, math.prod(shape[1:])))
    if len(shape) == 1 and key.rsplit(".", 1)[-1] in ("weight", "gamma"):
        return 1.0 + torch.randn(shape, generator=gen) * 0.1
    return torch.randn(shape, generator=gen) * 0.02


def seeded_state_dict(layout: Iterable[Tuple[str, Sequence[int]]], seed: int) -> Dict[str, torch.Tensor]:
    """``{key: seeded_param(key, shape, seed)}`` for every ``(key, shape)`` of ``layout``."""
    return {key: seeded_param(key, shape, seed) for key, shape in layout}


def _layout_config(name: str) -> Any:
    from monsterpp.core.config import monster_config, rt_config

    variant, _, encoder = name.partition("_")
    if variant not in ("monster", "rt") or not encoder:
        raise ValueError(f"unknown official layout {name!r}; known: {', '.join(PARITY_LAYOUTS)} "
                         "(monster_<encoder> or rt_<encoder>)")
    return monster_config(encoder) if variant == "monster" else rt_config(encoder)


def official_layout(name: str) -> List[Tuple[str, Tuple[int, ...]]]:
    """``[(official key, shape), ...]`` of layout ``name`` (``monster_vitl``, ``rt_vits``, ...), derived
    from our model and the converter's names (``tests/`` checks it against the official layout files)."""
    from monsterpp.models.checkpoints import ours_to_official
    from monsterpp.models.factory import build_model

    cfg = _layout_config(name)
    with torch.device("meta"):  # shapes only
        model = build_model(cfg)
    out = []
    for key, t in model.state_dict().items():
        official = ours_to_official(key, cfg.variant)
        if official is None:
            raise ValueError(f"no official name for {key}")
        out.append((official, tuple(t.shape)))
    return out


def parity_model(name: str, seed: int = 0, *, options: Optional[Mapping[str, bool]] = None,
                 **overrides: Any) -> torch.nn.Module:
    """The model :func:`monsterpp.load_model` builds from a file holding the rule's weights for layout
    ``name`` and ``seed`` (``overrides`` such as ``max_disp`` as for ``load_model``), in eval mode.
    ``options``: the model's inference options (:func:`monsterpp.models.factory.build_model`)."""
    from monsterpp.models.checkpoints import infer_config, load_state_dict_into
    from monsterpp.models.factory import build_model

    sd = seeded_state_dict(official_layout(name), seed)
    model = build_model(infer_config(sd, **overrides), **dict(options or {}))
    load_state_dict_into(model, sd, source=f"parity weights {name} (seed {seed})")
    return model.eval()
