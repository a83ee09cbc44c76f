"""Training configuration: nested dicts of defaults, recipes as overrides, ``key=value`` overrides.

A run's configuration is ``merge(DEFAULTS, recipe overrides, command-line overrides)``. Every key
that can be set exists in :data:`DEFAULTS` (a typo is an error, with a suggestion); values given as
text (``optim.lr=1e-4``, ``augment.crop_size=64,128``, ``train.precision=fp32``) are converted to the
type of the value they replace. The merged configuration is JSON (saved beside and inside every
checkpoint as ``config.json``).

Sections (see :data:`DEFAULTS` for every key and its meaning):

* ``model``: which model, its ``max_disp`` (cost volume range; also the loss's cap), initial weights.
* ``data``: the training mixture (a list of parts: dataset, root, repeat factor, arguments) and loading.
* ``augment``: arguments of :func:`monsterpp.data.augment.build_augmentor` (the official keys).
* ``optim``: AdamW and its schedule (one-cycle, or constant). ``loss``: the sequence loss, or the loss without
  labels of adaptation (``loss.kind``).
* ``train``: batch size (global, over all processes), steps, GRU iterations, precision, seed.
* ``val``: periodic validation. ``log``: TensorBoard / progress bar. ``ckpt``: checkpoints.
"""

from __future__ import annotations

import copy
import difflib
import json
from typing import Any, Dict, Iterable, List, Mapping, Sequence

from monsterpp.core.errors import MonsterError

__all__ = ["DEFAULTS", "ConfigError", "merge", "parse_overrides", "apply_overrides", "get", "set_value",
           "flatten", "to_json", "from_json"]


class ConfigError(MonsterError, ValueError):
    """An unknown key, a value of the wrong type, or a malformed ``key=value`` override."""


DEFAULTS: Dict[str, Any] = {
    "recipe": "",                 # name of the recipe this config came from
    "description": "",
    "model": {
        "name": "monsterpp_vitl",   # registry name (monsterpp.weights.catalogue.MODELS); "" = the architecture
                                    # of model.init, read from that file (any of our models: adaptation)
        "max_disp": 192,            # cost-volume range in px; the loss ignores GT >= this
        "config": {},               # further MonsterConfig overrides (e.g. {"hidden_dims": [32, 64, 96]})
        "init": None,               # checkpoint to start from (official .pth, ours, or a registered name): restore_ckpt
        "mono": None,               # the monocular prior (monsterpp.mono.PRIORS: dav1_vitl, midas_beit_large_512, none...)
        "mono_weights": None,       # the prior's official file (or its registered name) for the frozen branch
        "train_mono": False,        # also train the ViT encoder and depth head (no Depth Anything weights:
                                    # the CPU models); pair with loss.mono_weight
    },
    "data": {
        "root": "datasets",         # folder that part roots are relative to
        # parts: {"dataset": registry name, "root": folder under data.root, "repeat": k,
        #         "args": {dataset kwargs}, "sparse": null (= the dataset's own) or bool}
        "train": [],
        "skip_unavailable": False,  # drop parts whose loader or files are missing (else an error)
        "num_workers": 4,
        "pin_memory": True,
        "prefetch_factor": 2,
    },
    "augment": {                  # official keys of the augmentor (monsterpp.data.augment)
        "enabled": True,
        "crop_size": [320, 736],
        "min_scale": -0.2,
        "max_scale": 0.5,
        "do_flip": False,
        "yjitter": False,           # official configs: noyjitter=True
        "saturation_range": [0.7, 1.3],
        "img_gamma": None,
        "mvs_color": "none",        # MVS only: "none" | "jitter" (the above, same for all views) | "afnet"
    },
    "optim": {
        "lr": 2e-4,
        "weight_decay": 1e-5,
        "betas": [0.9, 0.999],
        "eps": 1e-8,
        "feature_head_lr_scale": 0.5,   # official: the DPT feature decoder trains at lr / 2
        "grad_clip": 1.0,               # max gradient norm (official clip_grad_norm_ 1.0)
        "pct_start": 0.01,
        "anneal_strategy": "linear",
        "div_factor": 25.0,
        "final_div_factor": 1e4,
        "extra_schedule_steps": 100,    # official: OneCycleLR over total_step + 100 steps
        "schedule": "one_cycle",        # one_cycle (official) | constant (lr throughout: runs cut by time)
    },
    "loss": {
        "kind": "supervised",       # supervised (GT disparity) | unsupervised (no labels: adaptation,
                                    # monsterpp.train.unsupervised; the weights below)
        "gamma": 0.9,
        "adjusted_gamma": None,     # None: by variant (MonSter++ yes, RT no)
        "init_weight": 1.0,         # smooth-L1 term on the initial disparity
        "mono_weight": 0.0,         # scale-and-shift-invariant loss on the raw monocular output (0: off)
        "depth_space": "log",       # MVS only: "log" (L1 on log depth, in hypothesis bins) | "depth" (L1 in metres)
        "photometric_weight": 1.0,  # unsupervised: SSIM + L1 of the left view against the warped right view
        "ssim_share": 0.85,         # unsupervised: SSIM's share of the photometric error (the rest is L1)
        "smooth_weight": 0.1,       # unsupervised: edge-aware smoothness of the disparity
        "smooth_order": 2,          # unsupervised: 1 (first differences) | 2 (second: slants cost nothing)
        "proxy_weight": 0.2,        # unsupervised: smooth-L1 to the classical matcher's confident disparities
        "rehearse_weight": 0.0,     # unsupervised: weight of the supervised loss on the mixture's labelled
                                    # samples (generated scenes replayed so that adaptation does not forget)
        "occlusion_margin": 0.5,    # unsupervised: px by which a nearer pixel must cover a pixel to hide it
    },
    "train": {
        "batch_size": 8,            # global batch (all processes); per process = batch_size / world size
        "max_steps": 200000,
        "train_iters": 22,
        "freeze_bn": "official",    # "official": BatchNorm2d/SyncBatchNorm in eval mode (as the official
                                    # scripts do, every recipe); "all": also BatchNorm3d; "none"
        "precision": "bf16",        # bf16 | fp16 | fp32 on CUDA
        "cpu_precision": "fp32",    # fp32 | bf16 | auto on CPU (bf16 autocast pays on CPUs with AMX / AVX512-BF16;
                                    # auto: bf16 with channels-last where the CPU computes it natively, else fp32)
        "channels_last": False,     # 2-D convolutions in channels-last layout (fast bf16 kernels on CPU)
        "seed": 666,
        "find_unused_parameters": True,
        "device": "auto",           # auto | cpu | cuda
        "threads": 0,               # torch.set_num_threads on CPU (0: leave as is)
    },
    "val": {
        "every": 5000,              # steps between validations (0: never)
        "iters": 32,
        "datasets": [],             # parts like data.train (repeat ignored), plus "name", "max_disp",
                                    # "threshold" (bad-pixel px, default 3), "max_samples"
        "at_start": False,
        "at_end": False,
    },
    "log": {
        "every": 10,                # steps between scalar logs
        "image_every": 100,         # steps between disparity images in TensorBoard (0: never)
        "tensorboard": True,        # when the tensorboard package is installed
        "progress": True,           # tqdm bar on rank 0
    },
    "ckpt": {
        "every": 5000,              # steps between checkpoints (the last step is always saved)
        "keep": 3,                  # newest checkpoints kept (0: all)
        "save_final_model": True,   # model.safetensors (+ json) via monsterpp.save_model at the end
    },
}


def merge(base: Mapping[str, Any], *overrides: Mapping[str, Any], strict: bool = True,
          _path: str = "") -> Dict[str, Any]:
    """Deep merge: dicts merge key by key, anything else replaces. With ``strict``, keys absent from
    ``base`` are an error (except inside free-form dicts: ``model.config`` and list items)."""
    out = copy.deepcopy(dict(base))
    for ov in overrides:
        for k, v in ov.items():
            path = f"{_path}{k}"
            if k not in out:
                if strict and path not in _FREE_FORM and not any(path.startswith(f + ".") for f in _FREE_FORM):
                    raise ConfigError(f"unknown config key {path!r}{_suggest(path, out.keys(), _path)}")
                out[k] = copy.deepcopy(v)
            elif isinstance(out[k], dict) and isinstance(v, Mapping):
                free = path in _FREE_FORM or any(path.startswith(f + ".") for f in _FREE_FORM)
                out[k] = merge(out[k], v, strict=strict and not free, _path=path + ".")
            else:
                out[k] = copy.deepcopy(v)
    return out


_FREE_FORM = {"model.config"}


def _suggest(key: str, candidates: Iterable[str], prefix: str = "") -> str:
    names = [prefix + c for c in candidates]
    close = difflib.get_close_matches(key, names, n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def flatten(cfg: Mapping[str, Any], prefix: str = "") -> Dict[str, Any]:
    """``{"a": {"b": 1}}`` -> ``{"a.b": 1}`` (lists and free-form dicts stay values)."""
    out: Dict[str, Any] = {}
    for k, v in cfg.items():
        key = prefix + k
        if isinstance(v, Mapping) and v and key not in _FREE_FORM:
            out.update(flatten(v, key + "."))
        else:
            out[key] = v
    return out


def get(cfg: Mapping[str, Any], key: str) -> Any:
    node: Any = cfg
    for part in key.split("."):
        if not isinstance(node, Mapping) or part not in node:
            raise ConfigError(f"unknown config key {key!r}{_suggest(key, flatten(DEFAULTS).keys())}")
        node = node[part]
    return node


def _parse_bool(text: str) -> bool:
    t = text.strip().lower()
    if t in ("1", "true", "yes", "on"):
        return True
    if t in ("0", "false", "no", "off"):
        return False
    raise ValueError(f"expected a boolean (true/false), got {text!r}")


def _parse_like(text: str, like: Any, key: str) -> Any:
    """Convert ``text`` to the type of ``like`` (the value it replaces)."""
    t = text.strip()
    if t.lower() in ("none", "null"):
        return None
    try:
        if isinstance(like, bool):
            return _parse_bool(t)
        if isinstance(like, int):
            f = float(t)
            if f != int(f):
                raise ValueError(f"expected an integer, got {text!r}")
            return int(f)
        if isinstance(like, float):
            return float(t)
        if isinstance(like, str):
            return t
        if isinstance(like, (list, tuple)):
            if t.startswith("["):
                value = json.loads(t)
                if not isinstance(value, list):
                    raise ValueError(f"expected a list, got {text!r}")
                return value
            items = [s for s in (p.strip() for p in t.split(",")) if s] if t else []
            elem = like[0] if like else None
            return [_parse_like(s, elem, key) if elem is not None else _parse_json_or_str(s) for s in items]
        if isinstance(like, dict):
            value = json.loads(t)
            if not isinstance(value, dict):
                raise ValueError(f"expected a JSON object, got {text!r}")
            return value
    except (ValueError, json.JSONDecodeError) as e:
        raise ConfigError(f"bad value for {key}: {e}") from None
    return _parse_json_or_str(t)  # default None: JSON if it parses, else the text


def _parse_json_or_str(t: str) -> Any:
    try:
        return json.loads(t)
    except json.JSONDecodeError:
        return t


def parse_overrides(items: Sequence[str]) -> List[tuple]:
    """``["a.b=1", ...]`` -> ``[("a.b", "1"), ...]`` (values still text)."""
    out = []
    for item in items:
        if "=" not in item:
            raise ConfigError(f"override {item!r} is not of the form key=value (e.g. optim.lr=1e-4)")
        k, v = item.split("=", 1)
        k = k.strip()
        if not k:
            raise ConfigError(f"override {item!r} has an empty key")
        out.append((k, v))
    return out


def set_value(cfg: Dict[str, Any], key: str, value: Any) -> None:
    """Set dotted ``key`` in place; the key must exist (or lie inside a free-form dict)."""
    parts = key.split(".")
    node: Any = cfg
    for i, part in enumerate(parts[:-1]):
        sub = ".".join(parts[: i + 1])
        if not isinstance(node, dict) or part not in node:
            raise ConfigError(f"unknown config key {key!r}{_suggest(key, flatten(cfg).keys())}")
        node = node[part]
        if sub in _FREE_FORM:
            rest = parts[i + 1:]
            for p in rest[:-1]:
                node = node.setdefault(p, {})
            node[rest[-1]] = value
            return
    if not isinstance(node, dict) or parts[-1] not in node:
        raise ConfigError(f"unknown config key {key!r}{_suggest(key, flatten(cfg).keys())}")
    node[parts[-1]] = value


def apply_overrides(cfg: Mapping[str, Any], items: Sequence[str]) -> Dict[str, Any]:
    """A copy of ``cfg`` with ``key=value`` overrides applied, each typed by the value it replaces
    (a value that is ``None`` by default is read as JSON, or kept as text)."""
    out = copy.deepcopy(dict(cfg))
    for key, text in parse_overrides(items):
        try:
            like = get(out, key)
        except ConfigError:
            if any(key.startswith(f + ".") for f in _FREE_FORM):
                like = None
            else:
                raise
        set_value(out, key, _parse_like(text, like, key))
    return out


def to_json(cfg: Mapping[str, Any]) -> str:
    return json.dumps(cfg, indent=2, sort_keys=True)


def from_json(text: str) -> Dict[str, Any]:
    return merge(DEFAULTS, json.loads(text))
