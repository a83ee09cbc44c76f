"""Training recipes: the official MonSter++ / RT-MonSter++ setups as overrides of the defaults.

Every number below comes from the official training configurations and scripts (``config/*.yaml``,
``train_*.py``, ``core/stereo_datasets.py`` of the two official repositories) unless the recipe's
``description`` says it is reconstructed. Shared by all of them (official scripts): AdamW with eps
1e-8 and weight decay 1e-5, the DPT feature decoder at half the learning rate, one-cycle schedule
(pct_start 0.01, linear, over max_steps + 100), gradient-norm clipping at 1.0, bf16 autocast,
BatchNorm2d frozen, ``do_flip`` False, no vertical jitter; the batch size is the *global* one.

Dataset mixtures keep the official repeat factors; part roots are relative to ``data.root``
(``data.root=/data/StereoData``) and each can be overridden on its own through
``data.train`` (as JSON). Every dataset of the official mixtures has a loader in
:mod:`monsterpp.data.datasets`; a part whose folder is missing stops the run with a message naming
it, unless ``data.skip_unavailable=true`` (then it is left out with a note).

``synthetic`` / ``synthetic_rt`` train on procedural scenes (:mod:`monsterpp.data.scenes`); they
need no download and are sized for CPU smoke runs and the training benchmark.

MVS recipes (``mvs_ddad``, ``mvs_kitti``) follow the protocol MonSter++ adopts from AFNet
(``shared/reference/mvs.md`` section 5): AdamW at 1e-4, one-cycle over the whole run, 30 epochs on
DDAD (random 448x768 crops, no colour augmentation) and 60 on KITTI Eigen (the 352x1216 KITTI-benchmark
crop, AFNet's colour augmentation), 3 views (reference and the previous / next frames as the
datasets provide them). Epochs are converted to steps from the split sizes (see each description).
``mvs_synthetic`` trains ``monsterpp_mvs_tiny`` on procedural multi-view renders
(:mod:`monsterpp.data.multiview`) on the CPU.
"""

from __future__ import annotations

import json
import os
from typing import Any, Dict, List, Optional, Sequence, Tuple

from monsterpp.core.registry import Registry

from .config import DEFAULTS, ConfigError, apply_overrides, flatten, merge

__all__ = ["RECIPES", "recipe", "recipe_names", "part", "build_config", "expand_short_keys", "run_config"]


def part(dataset: str, root: Optional[str] = None, repeat: int = 1, sparse: Optional[bool] = None,
         **args: Any) -> Dict[str, Any]:
    """One entry of a mixture: ``repeat`` copies of ``dataset`` (registry name) under ``data.root/root``."""
    return {"dataset": dataset, "root": root if root is not None else dataset, "repeat": repeat,
            "sparse": sparse, "args": args}


# ----------------------------------------------------------------------------- dataset mixtures
def _sceneflow() -> Dict[str, Any]:
    return part("sceneflow", "sceneflow", split="TRAIN", dstype="finalpass")


def _kitti(sparse: Optional[bool] = None, repeat: int = 1) -> List[Dict[str, Any]]:
    # Official 'kitti' (class KITTI): KITTI 2012 colored_0/1 + disp_occ and KITTI 2015 image_2/3 +
    # disp_occ_0, all training pairs.
    return [part("kitti2012", "kitti/2012", repeat, sparse, gt="occ"),
            part("kitti2015", "kitti/2015", repeat, sparse, gt="occ")]


def _middlebury_all(mb_repeat: int = 200, eval3_f: bool = False) -> List[Dict[str, Any]]:
    # Official class Middlebury: 2005/2006 with every Illum/Exp variant, 2014 with im1, im1E, im1L
    # (the official list order E, L, ""), 2021, MiddEval3 training (H; and F for fine-tuning).
    out = [part("middlebury_legacy", "middlebury/2005", mb_repeat, illuminations=True),
           part("middlebury_legacy", "middlebury/2006", mb_repeat, illuminations=True),
           part("middlebury2014", "middlebury/2014", mb_repeat, rights=["im1E", "im1L", "im1"]),
           part("middlebury2021", "middlebury/2021", mb_repeat),
           part("middeval3", "middlebury", mb_repeat, split="training", resolution="H", nocc_only=True)]
    if eval3_f:
        out.append(part("middeval3", "middlebury", 2 * mb_repeat, split="training", resolution="F", nocc_only=True))
    return out


def _full_training_set() -> List[Dict[str, Any]]:
    # Official 'mix_all' (MonSter++) / 'zero_shot' (RT) mixture; identical lists and factors.
    return [part("fsd"), part("tartanair"), part("crestereo"), part("3dkenburns"), part("irs"),
            part("dynamic_replica"), part("fallingthings"), _sceneflow(), part("vkitti2", repeat=4),
            part("spring", repeat=4), part("va", repeat=10), part("sintel", "sintelstereo", 10),
            part("instereo2k", repeat=40), part("booster", repeat=60), part("carla_highres", "carla-highres", 100),
            part("stereoblur", repeat=2), part("simsin"), part("unrealstereo4k", repeat=10)]


def _val(name: str, dataset: str, root: str, threshold: float = 3.0, cap: Optional[float] = None,
         **args: Any) -> Dict[str, Any]:
    """A validation set: bad-pixel ``threshold`` (px), GT cap ``|d| < cap`` (None: none)."""
    d = part(dataset, root, **args)
    d.update(name=name, threshold=threshold, max_disp=cap, max_samples=0)
    return d


_VAL_SCENEFLOW = [_val("sceneflow", "sceneflow", "sceneflow", 3.0, 192, split="TEST", dstype="finalpass")]
_VAL_KITTI = [_val("kitti2012", "kitti2012", "kitti/2012", 3.0, gt="occ"),
              _val("kitti2015", "kitti2015", "kitti/2015", 3.0, gt="occ")]
_VAL_ETH3D = [_val("eth3d", "eth3d", "eth3d", 1.0)]
_VAL_MIDDLEBURY = [_val("middlebury", "middeval3", "middlebury", 2.0, split="training", resolution="H",
                        nocc_only=True)]
_VAL_ZERO_SHOT = _VAL_KITTI + _VAL_MIDDLEBURY + _VAL_ETH3D

# ----------------------------------------------------------------------------- recipes
_MONSTER = {"model": {"name": "monsterpp_vitl", "max_disp": 192},
            "train": {"train_iters": 22}, "val": {"iters": 32}}
_RT = {"model": {"name": "rt_monsterpp", "max_disp": 192},
       "train": {"train_iters": 4}, "val": {"iters": 4}}
_AUG_SF = {"crop_size": [320, 736], "min_scale": -0.2, "max_scale": 0.5, "saturation_range": [0.7, 1.3]}
_AUG_REAL = {"min_scale": -0.2, "max_scale": 0.4, "saturation_range": [0.0, 1.4]}


def _r(base: Dict[str, Any], **sections: Any) -> Dict[str, Any]:
    return merge(base, sections, strict=False)


_PAPER_RECIPES: Dict[str, Dict[str, Any]] = {
    # ---------------------------------------------------------------- MonSter++ (ViT-L)
    "sceneflow": _r(_MONSTER,
        description="MonSter++ pretraining on Scene Flow (official train_sceneflow.yaml; the paper's text says "
                    "batch 8, the released config 12 over 4 GPUs)",
        data={"train": [_sceneflow()]}, augment=_AUG_SF,
        optim={"lr": 2e-4}, train={"batch_size": 12, "max_steps": 200000, "seed": 666},
        val={"every": 5000, "datasets": _VAL_SCENEFLOW}, ckpt={"every": 5000}),
    "kitti": _r(_MONSTER,
        description="MonSter++ fine-tuning on KITTI 2012 + 2015 from the Scene Flow model (official train_kitti.yaml)",
        model={"init": "sceneflow.pth"}, data={"train": _kitti()}, augment=_AUG_SF,
        optim={"lr": 1e-4}, train={"batch_size": 12, "max_steps": 50000, "seed": 655},
        val={"every": 2000, "datasets": _VAL_KITTI}, ckpt={"every": 2000}),
    "eth3d_stage1": _r(_MONSTER,
        description="RECONSTRUCTED (no official config): ETH3D stage 1 on the paper's Basic Training Set (Scene "
                    "Flow, FSD, CREStereo, TartanAir, Sintel, FallingThings, InStereo2K) with the repeat factors of "
                    "the official RT 'eth3d_train' mixture without ETH3D, pretraining lr/steps, ETH3D-style augmentation",
        data={"train": [part("fsd"), part("tartanair"), _sceneflow(), part("sintel", "sintelstereo", 50),
                        part("instereo2k", repeat=100), part("crestereo", repeat=2), part("fallingthings")]},
        augment=dict(_AUG_REAL, crop_size=[320, 736]),
        optim={"lr": 2e-4}, train={"batch_size": 12, "max_steps": 200000, "train_iters": 21, "seed": 666},
        val={"every": 2500, "datasets": _VAL_ETH3D}, ckpt={"every": 2500}),
    "eth3d": _r(_MONSTER,
        description="MonSter++ ETH3D stage 2: ETH3D x1000 + InStereo2K x10 + CREStereo (official train_eth3d.yaml, "
                    "'eth3d_finetune'); init from stage 1 (the official config names ./sceneflow.pth)",
        model={"init": "eth3d_stage1.pth"},
        data={"train": [part("eth3d", repeat=1000, split="training"), part("instereo2k", repeat=10), part("crestereo")]},
        augment=dict(_AUG_REAL, crop_size=[320, 736]),
        optim={"lr": 1e-4}, train={"batch_size": 12, "max_steps": 100000, "train_iters": 21, "seed": 666},
        val={"every": 2500, "datasets": _VAL_ETH3D}, ckpt={"every": 2500}),
    "middlebury_stage1": _r(_MONSTER,
        description="Middlebury stage 1: the official 'middlebury_train' mixture (TartanAir, Scene Flow, "
                    "FallingThings, InStereo2K x50, CARLA x50, CREStereo, Middlebury 2005/2006/2014/2021/MiddEval3-H "
                    "x200); RECONSTRUCTED hyper-parameters (no official config uses it): train_middlebury.yaml with "
                    "the pretraining lr 2e-4 and 200k steps",
        model={"max_disp": 768},
        data={"train": [part("tartanair"), _sceneflow(), part("fallingthings"), part("instereo2k", repeat=50),
                        part("carla_highres", "carla-highres", 50), part("crestereo")] + _middlebury_all(200)},
        augment=dict(_AUG_REAL, crop_size=[416, 1216]),
        optim={"lr": 2e-4}, train={"batch_size": 8, "max_steps": 200000, "train_iters": 20, "seed": 666},
        val={"every": 2000, "datasets": _VAL_MIDDLEBURY}, ckpt={"every": 2000}),
    "middlebury": _r(_MONSTER,
        description="MonSter++ Middlebury stage 2: official 'middlebury_finetune' (CREStereo, InStereo2K x50, CARLA "
                    "x50, Middlebury x200, MiddEval3-F x400, FallingThings x5, VA, Booster x10), train_middlebury.yaml",
        model={"max_disp": 768, "init": "middlebury_stage1.pth"},
        data={"train": [part("crestereo"), part("instereo2k", repeat=50), part("carla_highres", "carla-highres", 50)]
              + _middlebury_all(200, eval3_f=True)
              + [part("fallingthings", repeat=5), part("va"), part("booster", repeat=10)]},
        augment=dict(_AUG_REAL, crop_size=[416, 1216]),
        optim={"lr": 1e-4}, train={"batch_size": 8, "max_steps": 150000, "train_iters": 20, "seed": 666},
        val={"every": 2000, "datasets": _VAL_MIDDLEBURY}, ckpt={"every": 2000}),
    "mix_all": _r(_MONSTER,
        description="MonSter++ on the Full Training Set (official train_mixall.yaml, 'mix_all'), from the Scene Flow model",
        model={"max_disp": 416, "init": "sceneflow.pth"}, data={"train": _full_training_set()}, augment=_AUG_SF,
        optim={"lr": 1e-5}, train={"batch_size": 64, "max_steps": 200000, "seed": 666},
        val={"every": 2000, "datasets": _VAL_ZERO_SHOT}, ckpt={"every": 2000}),
    # ---------------------------------------------------------------- RT-MonSter++ (ViT-S)
    "rt_sceneflow": _r(_RT,
        description="RT-MonSter++ pretraining on Scene Flow (official RT train_sceneflow.yaml)",
        data={"train": [_sceneflow()]}, augment=_AUG_SF,
        optim={"lr": 2e-4}, train={"batch_size": 12, "max_steps": 250000, "seed": 666},
        val={"every": 5000, "datasets": _VAL_SCENEFLOW}, ckpt={"every": 5000}),
    "rt_kitti": _r(_RT,
        description="RT-MonSter++ on KITTI x200 + Virtual KITTI 2 (official RT train_kitti.yaml, 'driving_scene')",
        model={"init": "rt_sceneflow.pth"},
        data={"train": _kitti(repeat=200) + [part("vkitti2", sparse=True)]},
        augment=dict(_AUG_SF, crop_size=[352, 1216]),
        optim={"lr": 1e-4}, train={"batch_size": 12, "max_steps": 50000, "seed": 655},
        val={"every": 2000, "datasets": _VAL_KITTI}, ckpt={"every": 2000}),
    "rt_eth3d": _r(_RT,
        description="RT-MonSter++ for ETH3D: FSD, TartanAir, Scene Flow, Sintel x50, ETH3D x1000, InStereo2K x100, "
                    "CREStereo x2 (official RT train_eth3d.yaml, 'eth3d_train')",
        model={"init": "rt_sceneflow.pth"},
        data={"train": [part("fsd"), part("tartanair"), _sceneflow(), part("sintel", "sintelstereo", 50),
                        part("eth3d", repeat=1000, split="training"), part("instereo2k", repeat=100),
                        part("crestereo", repeat=2)]},
        augment=dict(_AUG_REAL, crop_size=[416, 800]),
        optim={"lr": 2e-4}, train={"batch_size": 8, "max_steps": 200000, "seed": 666},
        val={"every": 1000, "datasets": _VAL_ETH3D}, ckpt={"every": 1000}),
    "rt_middlebury": _r(_RT,
        description="RT-MonSter++ for Middlebury: official RT 'middlebury_finetune' (no VA/Booster), "
                    "RT train_middlebury.yaml (its validation set is KITTI, kept)",
        model={"max_disp": 768, "init": "rt_sceneflow.pth"},
        data={"train": [part("crestereo"), part("instereo2k", repeat=50), part("carla_highres", "carla-highres", 50)]
              + _middlebury_all(200, eval3_f=True) + [part("fallingthings", repeat=5)]},
        augment=dict(_AUG_REAL, crop_size=[352, 896]),
        optim={"lr": 1e-4}, train={"batch_size": 8, "max_steps": 100000, "seed": 666},
        val={"every": 2000, "datasets": _VAL_KITTI}, ckpt={"every": 2000}),
    "rt_zero_shot": _r(_RT,
        description="RT-MonSter++ on the Full Training Set (official RT train_zeroshot.yaml, 'zero_shot')",
        model={"max_disp": 416, "init": "rt_sceneflow.pth"}, data={"train": _full_training_set()}, augment=_AUG_SF,
        optim={"lr": 2e-4}, train={"batch_size": 128, "max_steps": 500000, "seed": 666},
        val={"every": 2000, "datasets": _VAL_ZERO_SHOT}, ckpt={"every": 2000}),
}

# ------------------------------------------------------------------ the paper's module ablation
# Table "Ablation study of the effectiveness of proposed modules on the Scene Flow test set": each row
# is the Scene Flow recipe with the model's ablation fields (monsterpp.core.config.MonsterConfig), evaluated
# at 32 iterations. The IGEV-like baseline has no monocular branch; rows 2-5 take the stereo features
# from the model's own CNN (no feature sharing); the full model is MonSter++ itself.
ABLATION_ROWS: Dict[str, Tuple[str, Dict[str, Any]]] = {
    "baseline": ("Baseline (IGEV-like): no monocular branch, stereo iterations only",
                 {"mono": "none", "feature_sharing": False, "fusion": "none", "mono_update": "none"}),
    "mono_conv": ("Mono+Conv: the aligned monocular disparity fused by a convolutional hourglass of MGR's size",
                  {"feature_sharing": False, "fusion": "conv", "mono_update": "none"}),
    "mono_mgr": ("Mono+MGR: Mono Guided Refinement, the monocular disparity kept as globally aligned",
                 {"feature_sharing": False, "mono_update": "none"}),
    "mono_mgr_conv": ("Mono+MGR+Conv: scale and shift refined by a convolutional block instead of SGA",
                      {"feature_sharing": False, "mono_update": "conv"}),
    "mono_mgr_sga": ("Mono+MGR+SGA: the mutual refinement without feature sharing", {"feature_sharing": False}),
    "full": ("Full model (MonSter++): feature sharing, MGR, SGA", {}),
}
for _row, (_text, _fields) in ABLATION_ROWS.items():
    _PAPER_RECIPES[f"sceneflow_ablation_{_row}"] = _r(
        _PAPER_RECIPES["sceneflow"], description=f"Scene Flow module ablation, {_text} (paper Tab. ablation)",
        model={"config": dict(_fields)})


#: Training recipes by name: overrides of :data:`~monsterpp.train.config.DEFAULTS` (``recipe(name)`` merges them).
RECIPES: Registry[Dict[str, Any]] = Registry("recipe", error=ConfigError)
for _name, _recipe in _PAPER_RECIPES.items():
    RECIPES.register(_name, _recipe)


def _synthetic(model: Dict[str, Any], iters: int, val_iters: int, description: str) -> Dict[str, Any]:
    return {
        "description": description,
        "model": model,
        "data": {"root": ".", "num_workers": 0, "pin_memory": False,
                 "train": [part("synthetic", ".", 1, False, length=2000, height=96, width=160, seed=0, max_disp=40.0)]},
        "augment": {"crop_size": [64, 128], "min_scale": -0.2, "max_scale": 0.4, "saturation_range": [0.7, 1.3]},
        "optim": {"lr": 2e-4},
        "train": {"batch_size": 2, "max_steps": 300, "train_iters": iters, "precision": "fp32", "seed": 0},
        "val": {"every": 100, "iters": val_iters, "at_end": True,
                "datasets": [dict(_val("synthetic", "synthetic", ".", 3.0, None, length=8, height=64, width=128, max_disp=40.0,
                                       seed=12345))]},
        "log": {"every": 10, "image_every": 50},
        "ckpt": {"every": 100, "keep": 2},
    }


RECIPES["synthetic_rt"] = _synthetic(
    {"name": "rt_monsterpp", "max_disp": 64}, 4, 4,
    "RT-MonSter++ on procedural stereo scenes (monsterpp.data.scenes), CPU-sized: smoke runs and benchmarks")
RECIPES["synthetic"] = _synthetic(
    {"name": "monsterpp_vits", "max_disp": 64}, 8, 8,
    "MonSter++ (ViT-S encoder) on procedural stereo scenes, CPU-sized")


# ----------------------------------------------------------------------------- MonSter++ MVS
_MVS = {"model": {"name": "monsterpp_mvs_vitl"}, "train": {"train_iters": 22}, "val": {"iters": 32},
        "augment": {"min_scale": 0.0, "max_scale": 0.0}}
RECIPES["mvs_ddad"] = _r(
    _MVS,
    description="MonSter++ MVS on DDAD (AFNet protocol: AdamW 1e-4, one-cycle, 30 epochs, random 448x768 crops, no "
                "colour augmentation, 3 views). 30 epochs of the 75,900 train images (12,650 samples x 6 ring "
                "cameras) at AFNet's global batch 12 (4 per GPU x 3) = 189,750 steps; validation on DDAD val every "
                "epoch (6,325 steps). The frozen monocular branch needs Depth Anything V2 weights "
                "(model.mono_weights=depth_anything_v2_vitl.pth)",
    data={"train": [part("ddad", "ddad", split="train")]},
    augment={"crop_size": [448, 768], "mvs_color": "none"},
    optim={"lr": 1e-4}, train={"batch_size": 12, "max_steps": 189750, "seed": 666},
    val={"every": 6325, "datasets": [_val("ddad", "ddad", "ddad", split="val")]}, ckpt={"every": 6325})
RECIPES["mvs_kitti"] = _r(
    _MVS,
    description="MonSter++ MVS on the KITTI Eigen split (AFNet protocol: AdamW 1e-4, one-cycle, 60 epochs as "
                "AFNet's train.sh, full 352x1216 KITTI-benchmark crop, AFNet's colour augmentation, frames t-2/t/t+2). "
                "60 epochs of the 22,285 training entries at AFNet's global batch 9 (3 per GPU x 3) = 148,560 "
                "steps; validation on the 652-image test list every epoch (2,476 steps), as AFNet does. Needs "
                "model.mono_weights=depth_anything_v2_vitl.pth",
    data={"train": [part("kitti_eigen", "kitti", split="train")]},
    augment={"crop_size": [352, 1216], "mvs_color": "afnet"},
    optim={"lr": 1e-4}, train={"batch_size": 9, "max_steps": 148560, "seed": 666},
    val={"every": 2476, "datasets": [_val("kitti_eigen", "kitti_eigen", "kitti", split="test")]},
    ckpt={"every": 2476})
RECIPES["mvs_synthetic"] = {
    "description": "MonSter++ MVS (tiny, ViT-T/8, from scratch: the monocular branch trains jointly with the "
                   "scale-and-shift-invariant loss) on procedural 3-view renders (monsterpp.data.multiview), "
                   "CPU-sized: smoke runs and benchmarks/bench_train_mvs.py",
    "model": {"name": "monsterpp_mvs_tiny", "train_mono": True},
    "data": {"root": ".", "num_workers": 0, "pin_memory": False,
             "train": [part("synthetic_mvs", ".", 1, False, length=600, height=96, width=128, seed=0)]},
    "augment": {"crop_size": [64, 96], "mvs_color": "jitter", "saturation_range": [0.7, 1.3]},
    "loss": {"mono_weight": 0.1},
    "optim": {"lr": 2e-4},
    "train": {"batch_size": 2, "max_steps": 2000, "train_iters": 6, "precision": "fp32", "seed": 0},
    "val": {"every": 500, "iters": 6, "at_end": True,
            "datasets": [dict(_val("synthetic_mvs", "synthetic_mvs", ".", length=8, height=96, width=128,
                                   seed=12345))]},
    "log": {"every": 10, "image_every": 100},
    "ckpt": {"every": 500, "keep": 2},
}


def recipe_names() -> List[str]:
    return RECIPES.names()


def recipe(name: str) -> Dict[str, Any]:
    """The full configuration of recipe ``name``: ``merge(DEFAULTS, RECIPES[name])``."""
    cfg = merge(DEFAULTS, RECIPES.get(name))
    cfg["recipe"] = name
    return cfg


# ---------------------------------------------------------------- the shipped default (monsterpp_tiny)
# Trained here on CPU, from scratch, on varied procedural scenes only (monsterpp.data.scenes.rich):
# no real image enters training or model selection. The monocular branch has no Depth Anything V2
# weights to start from, so it trains jointly with the stereo network (model.train_mono) under a
# scale-and-shift-invariant loss against the GT disparity (loss.mono_weight). Validation sets are
# held-out procedural scenes of each layout (other seeds).
def _rich(length: int, seed: int, height, width, max_disp, **kw: Any) -> Dict[str, Any]:
    return part("synthetic_rich", ".", 1, False, length=length, seed=seed, height=list(height), width=list(width),
                max_disp=list(max_disp), **kw)


def _val_rich(layout: str, seed: int) -> Dict[str, Any]:
    d = part("synthetic_rich", ".", 1, None, length=12, seed=seed, height=[256, 256], width=[448, 448],
             max_disp=[16, 160], layouts=[layout])
    d.update(name=f"rich_{layout}", threshold=3.0, max_disp=None, max_samples=0)
    return d


_TINY = {
    "model": {"name": "monsterpp_tiny", "max_disp": 192, "train_mono": True},
    "loss": {"mono_weight": 2.0},
    "data": {"root": ".", "num_workers": 2, "pin_memory": False, "prefetch_factor": 2},
    "augment": {"min_scale": -0.3, "max_scale": 0.3, "saturation_range": [0.6, 1.4], "do_flip": False,
                "yjitter": True},
    "train": {"batch_size": 2, "train_iters": 6, "cpu_precision": "bf16", "channels_last": True,
              "precision": "bf16", "seed": 2026, "threads": 2},
    "val": {"every": 1000, "iters": 12, "at_end": True,
            "datasets": [_val_rich(k, 900 + i) for i, k in enumerate(("floating", "ground", "room"))]},
    "log": {"every": 50, "image_every": 500},
    "ckpt": {"every": 500, "keep": 2},
}
RECIPES["tiny_stage1"] = _r(_TINY,
    description="monsterpp_tiny stage 1 (CPU, from scratch): varied procedural scenes (photo/noise/pattern/flat "
                "textures, three layouts, shading, reflections, camera effects), renders 160-288 x 288-576, "
                "128x256 crops, bf16 + channels-last on CPU, joint monocular training",
    data={"train": [_rich(200000, 1, (160, 288), (288, 576), (12, 256))]},
    augment={"crop_size": [128, 256]},
    optim={"lr": 4e-4}, train={"max_steps": 8000})


def _tiny_large(description: str, init: str, data_seed: int, min_disp: int, lr: float, steps: int,
                seed: int) -> Dict[str, Any]:
    """A later tiny stage: renders 256-384 x 448-768 cropped to 224x448, disparities min_disp-320 px."""
    return _r(_TINY, description=description, model={"init": init, "max_disp": 320},
              data={"train": [_rich(200000, data_seed, (256, 384), (448, 768), (min_disp, 320))]},
              augment={"crop_size": [224, 448]}, optim={"lr": lr}, train={"max_steps": steps, "seed": seed})


RECIPES["tiny_stage2"] = _tiny_large(
    "monsterpp_tiny stage 2: from tiny_stage1, larger crops (224x448) and disparities up to 320 px, "
    "renders 256-384 x 448-768; 1400 steps (~2 h on 2 CPU cores)",
    "runs/tiny_stage1/model.safetensors", data_seed=2, min_disp=16, lr=1.5e-4, steps=1400, seed=2027)
# Stage 3 is a warm restart (a fresh one-cycle schedule) on new scenes: validation mean EPE 1.51 -> 1.45 px
# for 1.6 h more (running stage 2 longer instead is untried). Its disparities start at 8 px to include
# small, near views; the 128x256 confidence benchmark's EPE did not improve with it (1.55 -> 1.59 px).
RECIPES["tiny"] = _tiny_large(
    "monsterpp_tiny stage 3 (the shipped default): a warm restart from tiny_stage2 on new scenes "
    "(data seed 3), disparities 8-320 px, lr 1e-4, 1200 steps (~1.6 h on 2 CPU cores)",
    "runs/tiny_stage2/model.safetensors", data_seed=3, min_disp=8, lr=1e-4, steps=1200, seed=2028)

# ------------------------------------------------------- the module ablation at CPU scale (tiny models)
# The paper's order on generated scenes: a ViT-T Depth Anything V2 prior trained alone on generated
# monocular data (left views and their disparity, other scenes than the stereo rows'), then frozen inside
# the rows that have a monocular branch; the baseline has none. Each row trains the same steps on the same
# scenes; `monsterpp train --config tiny_ablation_ROW --resume` continues a row trained in parts, and
# scripts/replicate_ablation.py runs them all and scores them on held-out generated scenes.
ABLATION_PRIOR_FILE = "runs/tiny_ablation_prior/prior.pth"
_ABLATION = _r(_TINY, model={"max_disp": 192, "train_mono": False, "mono_weights": ABLATION_PRIOR_FILE},
               loss={"mono_weight": 0.0},
               data={"train": [_rich(200000, 11, (160, 288), (288, 576), (12, 192))]},
               augment={"crop_size": [128, 256]}, optim={"lr": 4e-4},
               train={"max_steps": 700, "seed": 2031},
               val={"every": 0, "at_end": False})
RECIPES["tiny_ablation_prior"] = _r(_ABLATION,
    description="the ablation's prior: dav2_vitt trained alone (scale-and-shift-invariant loss) on generated "
                "monocular data (left views, data seed 12), 128x256 crops; writes runs/tiny_ablation_prior/prior.pth",
    model={"name": "dav2_vitt", "mono_weights": None},
    data={"train": [_rich(200000, 12, (160, 288), (288, 576), (12, 192))]},
    optim={"lr": 2e-4}, train={"max_steps": 800, "batch_size": 4})
for _row in ("baseline", "mono_mgr", "mono_mgr_sga", "full"):
    _fields = dict(ABLATION_ROWS[_row][1])
    RECIPES[f"tiny_ablation_{_row}"] = _r(_ABLATION,
        description=f"module ablation at CPU scale (monsterpp_tiny widths, generated scenes, data seed 11), "
                    f"{ABLATION_ROWS[_row][0]}"
                    + ("" if _row == "baseline" else "; prior from tiny_ablation_prior, frozen"),
        model={"config": _fields, "mono_weights": None if _row == "baseline" else ABLATION_PRIOR_FILE})


# The GPU quarter-hour of the default-weights issue: scripts/train_default_gpu.py runs this recipe on one
# GPU, with train.max_steps sized to a time budget from a measured step rate and data.num_workers from the
# machine's cores. The procedural renders are made on its CPUs: 0.9 s per rendered and augmented 256x512
# sample per core on an AVX2 EPYC, so 14 workers give ~15 samples/s, ~2 steps/s at batch 8: the run is
# likely data-bound, which the summary's step time will show. A warm restart from the shipped file at a
# 4x larger batch, on scenes of another data seed.
RECIPES["tiny_gpu"] = _r(_TINY,
    description="monsterpp_tiny on one GPU for minutes (scripts/train_default_gpu.py sizes the steps): a warm "
                "restart from the shipped default, batch 8, 256x512 crops of 288-384 x 512-768 renders, "
                "disparities 8-320 px, lr 2e-4, bf16 autocast",
    model={"init": "default", "max_disp": 320},
    data={"train": [_rich(400000, 5, (288, 384), (512, 768), (8, 320))], "num_workers": 8, "pin_memory": True,
          "prefetch_factor": 4},
    augment={"crop_size": [256, 512]},
    optim={"lr": 2e-4},
    train={"batch_size": 8, "max_steps": 2000, "seed": 2030, "device": "cuda", "threads": 0},
    val={"every": 0, "at_end": True},
    ckpt={"every": 0, "keep": 1})


# ------------------------------------------------------------------------ a run's configuration
def expand_short_keys(items: Sequence[str]) -> List[str]:
    """``max_steps=2`` -> ``train.max_steps=2`` where the last component names exactly one key."""
    keys = list(flatten(DEFAULTS).keys())
    out = []
    for item in items:
        k, sep, v = item.partition("=")
        if sep and "." not in k and k not in DEFAULTS:
            hits = [full for full in keys if full.rsplit(".", 1)[-1] == k]
            if len(hits) == 1:
                item = f"{hits[0]}={v}"
            elif len(hits) > 1:
                raise ConfigError(f"override key {k!r} is ambiguous: {', '.join(hits)}")
        out.append(item)
    return out


def build_config(name: Optional[str], overrides: Sequence[str] = (), base: Optional[Dict[str, Any]] = None) -> Dict[str, Any]:
    """Recipe ``name`` (or ``base``, e.g. a saved config) with ``key=value`` overrides applied
    (dotted keys, or a last component that names one key: ``max_steps=2``)."""
    if base is not None:
        cfg = merge(DEFAULTS, base)
    elif name:
        cfg = recipe(name)
    else:
        raise ConfigError("`config` NAME is required (see monsterpp train --list)")
    return apply_overrides(cfg, expand_short_keys(overrides))


def run_config(name: Optional[str], overrides: Sequence[str], run_dir: str, *, resume: bool = False,
               resume_from: Optional[str] = None) -> Dict[str, Any]:
    """A run's config. Resuming starts from the *saved* config (``run_dir/config.json`` or the training
    checkpoint ``resume_from``'s) and applies ``overrides`` on top, so repeating the original command
    with ``resume`` (a preemptible job) continues the same run."""
    saved = None
    if resume_from:
        from .checkpointing import load_checkpoint
        saved = load_checkpoint(resume_from)["config"]
    elif resume and os.path.isfile(os.path.join(run_dir, "config.json")):
        with open(os.path.join(run_dir, "config.json")) as f:
            saved = json.load(f)
    if saved is not None and name and saved.get("recipe") not in (name, "", None):
        raise ConfigError(f"the run to resume used recipe {saved.get('recipe')!r}, not {name!r}")
    if saved is None and resume and not name:
        raise ConfigError(f"`resume` without `config` needs a run dir holding a run ({run_dir}/config.json)")
    return build_config(name, list(overrides), base=saved)


# ------------------------------------------------------------ adaptation without labels (monsterpp adapt)
# Any of our stereo models (model.init; model.name "" = its own architecture) on a user's unlabelled frames
# (monsterpp.train.frames, collected into <run dir>/frames), with the loss of monsterpp.train.unsupervised.
# A constant rate: a run cut by --minutes has no schedule left unfinished. The numbers were chosen on
# generated scenes only (docs: adapting to your cameras). Half of the samples are generated scenes of the
# default's training domain with their labels (rehearse=True: adapt() gives the part as many samples as the
# frames have), so that the model keeps what it knew while it learns the user's cameras.
REHEARSE = 0.5
RECIPES["adapt"] = {
    "description": "Adaptation without labels of a stereo model (the default unless model.init says) to a "
                   "user's own rectified frames: photometric reconstruction, edge-aware smoothness and SGBM "
                   "pseudo-labels, with as many labelled generated scenes of the default's training domain replayed "
                   "(loss.rehearse_weight); 256x384 crops, bf16 where the CPU computes it natively; the monocular "
                   "branch's encoder and depth head frozen unless model.train_mono",
    "model": {"name": "", "init": "default", "train_mono": False},
    "data": {"root": ".", "num_workers": 0, "pin_memory": False,
             "train": [part("frames", "frames", split="train"),
                       dict(_rich(180, 7, (256, 256), (384, 384), (12, 192)), rehearse=True)]},
    "augment": {"crop_size": [256, 384]},
    "loss": {"kind": "unsupervised", "rehearse_weight": REHEARSE},
    "optim": {"lr": 5e-5, "schedule": "constant"},
    "train": {"batch_size": 2, "max_steps": 500, "train_iters": 6, "cpu_precision": "auto", "seed": 0},
    "val": {"every": 100, "iters": 6,
            "datasets": [dict(_val("held", "frames", "frames", split="held"))]},
    "log": {"every": 10, "image_every": 0},
    "ckpt": {"every": 50, "keep": 2, "save_final_model": False},
}
