"""Model configurations: frozen dataclasses with the official defaults, plus presets."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from typing import Any, Dict, Tuple

ENCODERS = ("vits", "vitb", "vitl", "vitg")


@dataclass(frozen=True)
class MonsterConfig:
    """Everything that decides the architecture or the default inference behaviour.

    Architecture fields (``encoder``, ``hidden_dims``, ``n_gru_layers``, ``corr_levels``,
    ``corr_radius``, ``variant``) must match the checkpoint; ``max_disp`` and ``iters`` only set
    defaults that ``forward`` can override.

    * ``variant``: ``"monster"`` (accuracy model) or ``"rt"`` (real-time model).
    * ``max_disp``: disparity range of the full-resolution cost volume, in pixels
      (the volume holds ``max_disp // 4`` hypotheses at 1/4 resolution).
    * ``iters``: default number of GRU iterations at inference.
    * ``corr_radius``: lookup radius of the geometry encoding volume (one per stage for RT).
    """

    variant: str = "monster"
    encoder: str = "vitl"
    hidden_dims: Tuple[int, ...] = (128, 128, 128)
    n_gru_layers: int = 3
    corr_levels: int = 2
    corr_radius: Tuple[int, ...] = (4,)
    max_disp: int = 192
    iters: int = 32

    def __post_init__(self) -> None:
        if self.variant not in ("monster", "rt"):
            raise ValueError(f"variant must be 'monster' or 'rt', got {self.variant!r}")
        if self.encoder not in ENCODERS:
            raise ValueError(f"encoder must be one of {ENCODERS}, got {self.encoder!r}")
        object.__setattr__(self, "hidden_dims", tuple(int(h) for h in self.hidden_dims))
        radius = self.corr_radius
        object.__setattr__(self, "corr_radius", (int(radius),) if isinstance(radius, int) else tuple(int(r) for r in radius))
        if len(self.hidden_dims) != 3:
            raise ValueError("hidden_dims needs three entries (1/4, 1/8, 1/16 levels)")
        if not 1 <= self.n_gru_layers <= 3:
            raise ValueError("n_gru_layers must be 1, 2 or 3")
        if self.max_disp < 32 or self.max_disp % 32:
            raise ValueError(f"max_disp must be a positive multiple of 32, got {self.max_disp}")
        if self.iters < 1:
            raise ValueError(f"iters must be >= 1, got {self.iters}")

    def replace(self, **changes: Any) -> "MonsterConfig":
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> Dict[str, Any]:
        d = dataclasses.asdict(self)
        d["hidden_dims"] = list(self.hidden_dims)
        d["corr_radius"] = list(self.corr_radius)
        return d

    @classmethod
    def from_dict(cls, d: Dict[str, Any]) -> "MonsterConfig":
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ValueError(f"unknown config fields: {sorted(unknown)}")
        return cls(**d)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=True)


def monster_config(encoder: str = "vitl", **overrides: Any) -> MonsterConfig:
    """The accuracy model (official defaults: hidden 128x3, 3 GRU levels, 2 levels, radius 4)."""
    return MonsterConfig(variant="monster", encoder=encoder, **overrides)


def rt_config(encoder: str = "vits", **overrides: Any) -> MonsterConfig:
    """The real-time model (official release: ViT-S, hidden (32, 64, 96), radius (2, 2, 4), 4 iterations)."""
    base = dict(hidden_dims=(32, 64, 96), corr_radius=(2, 2, 4), iters=4)
    base.update(overrides)
    return MonsterConfig(variant="rt", encoder=encoder, **base)
