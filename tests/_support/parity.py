"""The official layouts and golden cases of ``tests/fixtures/parity`` (copies of ``../shared/parity``), with
the deterministic weights of :mod:`monsterpp.testing` in those layouts."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Dict, List, Tuple

import torch

from monsterpp.testing import parity_model, seeded_state_dict  # noqa: F401  (parity_model: re-exported)

DATA = Path(__file__).resolve().parents[1] / "fixtures" / "parity"


def load_layout(name: str) -> List[Tuple[str, List[int], str]]:
    """``[(key, shape, dtype), ...]`` of an official layout file, in the official order."""
    return [tuple(x) for x in json.loads((DATA / f"{name}.json").read_text())]


def official_state_dict(layout_name: str, seed: int) -> Dict[str, torch.Tensor]:
    """The official-named state dict the golden runs used for ``layout_name`` and ``seed``."""
    return seeded_state_dict(((k, s) for k, s, _ in load_layout(layout_name)), seed)
