"""Deterministic pseudo-random weights for an official state-dict layout.

Our own implementation of the rule used to produce the golden outputs (shared/parity): every
tensor is drawn from its own ``torch.Generator`` seeded with
``(seed * 1_000_003 + crc32(key)) mod (2**63 - 1)``:

* ``*num_batches_tracked`` -> zeros (int64)
* ``*running_mean`` -> N(0, 0.1^2); ``*running_var`` -> U(0.5, 1.5)
* rank >= 2 -> N(0, 1) / sqrt(prod(shape[1:]))
* rank 1 named ``weight`` or ``gamma`` -> 1 + N(0, 0.1^2)
* everything else -> N(0, 0.02^2)
"""

from __future__ import annotations

import json
import math
import zlib
from pathlib import Path
from typing import Dict, List, Sequence, Tuple

import torch

DATA = Path(__file__).parent / "data" / "parity"


def load_layout(name: str) -> List[Tuple[str, List[int], str]]:
    return [tuple(x) for x in json.loads((DATA / f"{name}.json").read_text())]


def param(key: str, shape: Sequence[int], seed: int) -> torch.Tensor:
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


def official_state_dict(layout_name: str, seed: int) -> Dict[str, torch.Tensor]:
    """The official-named state dict the golden runs used for ``layout_name`` and ``seed``."""
    return {k: param(k, s, seed) for k, s, _ in load_layout(layout_name)}


def parity_model(layout_name: str, seed: int = 0, **overrides) -> torch.nn.Module:
    """The model ``monsterpp.load_model`` builds from a file holding :func:`official_state_dict`
    (``overrides`` such as ``max_disp`` as for ``load_model``), in eval mode, without the file."""
    from monsterpp.checkpoints import build_model, infer_config, load_state_dict_into

    sd = official_state_dict(layout_name, seed)
    model = build_model(infer_config(sd, **overrides))
    load_state_dict_into(model, sd, source=f"parity weights {layout_name} (seed {seed})")
    return model.eval()
