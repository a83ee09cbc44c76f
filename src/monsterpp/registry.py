"""Named models and the officially released checkpoints with their per-release settings."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Dict, Optional

from .config import MonsterConfig, monster_config, mvs_config, mvs_tiny_config, rt_config, tiny_config

RELEASE_PAGE = "https://github.com/Junda24/MonSter-plusplus (README, 'Pretrained models'; files hosted on Hugging Face: cjd24/MonSter-plusplus)"


@dataclass(frozen=True)
class Release:
    """An officially released checkpoint: which model it is and the settings it was trained with."""

    filename: str
    config: MonsterConfig
    trained_on: str
    notes: str = ""


RELEASES: Dict[str, Release] = {
    r.filename: r
    for r in (
        Release("KITTI_large.pth", monster_config("vitl", max_disp=192, iters=32),
                "Scene Flow, then KITTI 2012 + 2015"),
        Release("ETH3D_large.pth", monster_config("vitl", max_disp=192, iters=32),
                "Basic Training Set, then ETH3D two-view"),
        Release("Middlebury_large.pth", monster_config("vitl", max_disp=768, iters=32),
                "Basic Training Set, then Middlebury", "trained with a 768 px volume for full-resolution Middlebury"),
        Release("Mix_all_large.pth", monster_config("vitl", max_disp=416, iters=32),
                "Full Training Set (about 2M pairs)", "the zero-shot / general-purpose model"),
        Release("KITTI_2012.pth", rt_config("vits", max_disp=192, iters=4), "RT: Scene Flow, then KITTI 2012"),
        Release("KITTI_2015.pth", rt_config("vits", max_disp=192, iters=4), "RT: Scene Flow, then KITTI 2015"),
        Release("Zero_shot.pth", rt_config("vits", max_disp=416, iters=4), "RT: Full Training Set, zero-shot"),
    )
}


def release_for(path: str) -> Optional[Release]:
    """The release whose file name matches ``path`` (case-insensitive), if any."""
    name = Path(path).name.lower()
    for fname, rel in RELEASES.items():
        if fname.lower() == name:
            return rel
    return None


MODELS: Dict[str, Callable[..., MonsterConfig]] = {
    "monsterpp_vits": lambda **kw: monster_config("vits", **kw),
    "monsterpp_vitb": lambda **kw: monster_config("vitb", **kw),
    "monsterpp_vitl": lambda **kw: monster_config("vitl", **kw),
    "monsterpp_vitg": lambda **kw: monster_config("vitg", **kw),
    "rt_monsterpp": lambda **kw: rt_config("vits", **kw),
    "monsterpp_tiny": tiny_config,
    # Multi-view stereo (no official release exists; the paper's third model).
    "monsterpp_mvs_vits": lambda **kw: mvs_config("vits", **kw),
    "monsterpp_mvs_vitb": lambda **kw: mvs_config("vitb", **kw),
    "monsterpp_mvs_vitl": lambda **kw: mvs_config("vitl", **kw),
    "monsterpp_mvs_vitg": lambda **kw: mvs_config("vitg", **kw),
    "monsterpp_mvs_tiny": mvs_tiny_config,
}


def model_config(name: str, **overrides: Any) -> MonsterConfig:
    if name not in MODELS:
        raise ValueError(f"unknown model {name!r}; known: {', '.join(sorted(MODELS))}")
    return MODELS[name](**overrides)
