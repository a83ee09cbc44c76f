"""Checkpoint I/O: the official ``.pth`` layouts, our safetensors format, and the converter.

One converter (:func:`convert_official_state_dict`) recognises an official MonSter++ or
RT-MonSter++ state dict in any of the wrappings seen in the wild (``state_dict`` / ``ckpt`` /
``model`` wrapper dicts, ``module.`` prefixes from DataParallel), infers the variant and the
encoder size from the keys and shapes, and renames keys onto this package's module tree.
Nothing is ever unpickled beyond tensors (``torch.load(weights_only=True)``).

The MVS model (variant ``"mvs"``) has no official release and no official layout: it is saved
and loaded in our format only, where the embedded config names the variant (its tensors are those
of the accuracy model, so official stereo weights can initialise it: ``variant="mvs"``).
"""

from __future__ import annotations

import json
import os
import pickle
import warnings
from pathlib import Path
from typing import Any, Dict, Iterable, Mapping, Optional, Tuple

import torch

from monsterpp.core.config import MonsterConfig
from monsterpp.core.errors import CheckpointError
from monsterpp.core.types import PathLike
from monsterpp.io.formats import atomic_write


# Official prefix -> our prefix, per variant. Longest match wins, so order does not matter.
_COMMON_RULES = {
    "mono_encoder.": "mono.encoder.",
    "mono_decoder.": "mono.depth_head.",
    "feat_decoder.": "mono.feature_head.",
    "feat_transfer.": "feature_transfer.",
    "feat_transfer_cnet.": "context_transfer.",
    "context_zqr_convs.": "context_zqr.",
    "stem_2.": "stem2.",
    "stem_4.": "stem4.",
    "stem_8.": "stem8.",
    "stem_16.": "stem16.",
    "spx_2_gru.": "upsampler.up2.",
    "spx_gru.0.": "upsampler.head.",
    "spx_4.": "init_mask.",
    "spx_2.": "init_upsampler.up2.",
    "spx.0.": "init_upsampler.head.",
    "desc.": "match.1.",
    "corr_stem.": "volume_stem.",
    "classifier.": "classifier.",
    "update_block_mix_stereo.": "gru_mgr.",
    "update_block_mix_mono.": "gru_sga.",
}

# The other priors and the ablations' parts have no official MonSter++ layout: in the official-style
# files that ``convert_checkpoint`` writes they keep names in the official style.
_MONSTER_EXTENSIONS = {
    "mono_midas.": "mono.midas.",
    "mono_intermediate_layers": "mono.intermediate_layers",
    "cnn_features.": "cnn_features.",
    "fusion_conv.": "fusion_conv.",
    "mono_conv.": "mono_conv.",
}

RENAME_RULES: Dict[str, Dict[str, str]] = {
    "monster": {
        **_COMMON_RULES,
        **_MONSTER_EXTENSIONS,
        "conv.": "match.0.",
        "corr_feature_att.": "volume_att.",
        "cost_agg.": "aggregation.",
        "update_block.": "gru_stereo.",
        "REMP.": "refinement.",
    },
    "rt": {
        **{k: v for k, v in _COMMON_RULES.items() if not k.startswith(("spx.", "spx_2.", "spx_4."))},
        "spx.": "unused.spx.",
        "spx_2.": "unused.spx_2.",
        "spx_4.": "unused.spx_4.",
        "spx_16.": "unused.spx_16.",
        "spx_gru_2x.": "stage_up.",
        "spx_gru_list.": "stage_up_head.",
        "conv_list.": "match_convs.",
        "desc.": "match_desc.",
        "corr_feature_att_list.": "volume_atts.",
        "cost_agg.": "aggregations.",
        "update_block_list.": "gru_stages.",
    },
}
# The MVS model is the accuracy model's network over another cost volume: same parameters, same
# names. There is no official MVS release; these rules let official stereo weights initialise it.
RENAME_RULES["mvs"] = dict(RENAME_RULES["monster"])


def _rename(key: str, rules: Mapping[str, str]) -> Optional[str]:
    best = None
    for src in rules:
        if key.startswith(src) and (best is None or len(src) > len(best)):
            best = src
    if best is None:
        return None
    return rules[best] + key[len(best):]


def official_to_ours(key: str, variant: str) -> Optional[str]:
    """Our parameter name for an official key, or ``None`` if no rule covers it."""
    return _rename(key, RENAME_RULES[variant])


def ours_to_official(key: str, variant: str) -> Optional[str]:
    """Inverse of :func:`official_to_ours`."""
    inverse = {v: k for k, v in RENAME_RULES[variant].items()}
    return _rename(key, inverse)


# ----------------------------------------------------------------------------- reading files

def _unwrap(obj: Any, path: str) -> Dict[str, torch.Tensor]:
    """Find the state dict inside the wrappers official and third-party scripts save."""
    for _ in range(3):
        if isinstance(obj, Mapping) and not _looks_like_state_dict(obj):
            for name in ("state_dict", "model_state_dict", "ckpt", "model", "module", "net"):
                if name in obj and isinstance(obj[name], Mapping):
                    obj = obj[name]
                    break
            else:
                break
    if not isinstance(obj, Mapping) or not _looks_like_state_dict(obj):
        raise CheckpointError(f"{path}: no state dict found (expected a mapping of parameter names to tensors, "
                              f"possibly under 'state_dict', 'ckpt' or 'model')")
    sd = {k: v for k, v in obj.items() if isinstance(v, torch.Tensor)}
    if sd and all(k.startswith("module.") for k in sd):
        sd = {k[len("module."):]: v for k, v in sd.items()}
    return sd


def _looks_like_state_dict(obj: Mapping) -> bool:
    tensors = sum(isinstance(v, torch.Tensor) for v in obj.values())
    return len(obj) > 0 and tensors >= max(1, len(obj) // 2)


def read_state_dict(path: PathLike) -> Tuple[Dict[str, torch.Tensor], Optional[Dict[str, Any]]]:
    """Read tensors (and, for our format, the embedded config) from ``.pth``/``.pt``/``.safetensors``.

    Returns ``(state_dict, config_dict_or_None)``. Raises ``FileNotFoundError`` for a missing
    file and :class:`CheckpointError` for one that cannot be read as a checkpoint.
    """
    path = str(path)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"checkpoint not found: {path}")
    if path.endswith(".safetensors"):
        from safetensors import SafetensorError
        from safetensors.torch import load_file
        try:
            sd = load_file(path)
        except (SafetensorError, OSError, ValueError) as e:
            raise CheckpointError(f"{path}: not a readable safetensors file ({e})") from None
        cfg = _read_safetensors_config(path)
        return sd, cfg
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # pickle-protocol chatter from the safe unpickler
            obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - torch raises many types for corrupt / unsafe files
        text = str(e)
        if "Weights only load failed" in text or "weights_only" in text:
            raise CheckpointError(
                f"{path}: cannot be read with weights_only=True: it holds pickled Python objects besides "
                "tensors, which monsterpp never unpickles. If you trust the file, re-save just its tensors "
                "(torch.save(state_dict, 'clean.pth')) and load that") from None
        first = text.strip().splitlines()[0] if text.strip() else type(e).__name__
        if "zip archive" in first or "PytorchStreamReader" in first or isinstance(e, (EOFError, pickle.UnpicklingError)):
            first = "corrupt or truncated file"
        raise CheckpointError(f"{path}: cannot be read as a PyTorch checkpoint ({first})") from None
    return _unwrap(obj, path), None


def _read_safetensors_config(path: str) -> Optional[Dict[str, Any]]:
    from safetensors import safe_open
    with safe_open(path, framework="pt") as f:
        meta = f.metadata() or {}
    if "monsterpp_config" in meta:
        return json.loads(meta["monsterpp_config"])
    side = Path(path).with_suffix(".json")
    if side.is_file():
        return json.loads(side.read_text())
    return None


# ------------------------------------------------------------------------------- detection

def detect_variant(keys: Iterable[str]) -> str:
    """``"rt"`` for RT-MonSter++ keys (per-stage update blocks), ``"monster"`` for the accuracy model.

    The MVS model has exactly the accuracy model's parameters, so keys alone say ``"monster"`` for it
    too: an MVS checkpoint is recognised by the config embedded in our ``.safetensors`` (or by
    ``load_model(..., variant="mvs")`` / ``config=``), never by its tensors."""
    keys = set(keys)
    if any(k.startswith("update_block_list.") for k in keys):
        return "rt"
    if any(k.startswith("update_block.") for k in keys) or any(k.startswith("REMP.") for k in keys):
        return "monster"
    # Our own names.
    if any(k.startswith("gru_stages.") for k in keys):
        return "rt"
    if any(k.startswith("gru_stereo.") for k in keys):
        return "monster"
    if any(k.startswith(("pretrained.", "depth_head.", "scratch.")) for k in keys):
        raise CheckpointError("this is the checkpoint of a monocular prior (the Depth Anything or MiDaS layout: "
                              "'pretrained.*', 'depth_head.*' / 'scratch.*'), not of a MonSter++ model; use it as "
                              "the prior's weights (Python: create_model(..., mono_weights=PATH); training: "
                              "model.mono_weights=PATH)")
    raise CheckpointError("keys match neither MonSter++ nor RT-MonSter++ "
                          "(no 'update_block.*' or 'update_block_list.*' parameters)")


_WIDTH_TO_ENCODER = {192: "vitt", 384: "vits", 768: "vitb", 1024: "vitl", 1536: "vitg"}


_FEATURES_TO_ENCODER = {32: "vitt", 64: "vits", 128: "vitb", 256: "vitl", 384: "vitg"}
_MIDAS_EMBED_KEYS = ("mono_midas.pretrained.model.patch_embed.proj.weight",
                     "mono.midas.pretrained.model.patch_embed.proj.weight")
# BEiT width -> (the ViT size it stands beside, the prior)
_MIDAS_WIDTHS = {1024: ("vitl", "midas_beit_large_512"), 96: ("vitt", "midas_beit_tiny")}


def detect_encoder(sd: Mapping[str, torch.Tensor]) -> str:
    """Encoder size from the ViT patch embedding width (for MiDaS's BEiT the ViT size it matches; without
    a prior, the size whose decoder width the model's own CNN features have)."""
    for key in ("mono_encoder.patch_embed.proj.weight", "mono.encoder.patch_embed.proj.weight"):
        if key in sd:
            width = int(sd[key].shape[0])
            if width not in _WIDTH_TO_ENCODER:
                raise CheckpointError(f"unknown ViT width {width} in {key}")
            return _WIDTH_TO_ENCODER[width]
    for key in _MIDAS_EMBED_KEYS:
        if key in sd:
            width = int(sd[key].shape[0])
            if width not in _MIDAS_WIDTHS:
                raise CheckpointError(f"unknown BEiT width {width} in {key}")
            return _MIDAS_WIDTHS[width][0]
    key = "cnn_features.stem.0.conv.weight"
    if key in sd and int(sd[key].shape[0]) in _FEATURES_TO_ENCODER:
        return _FEATURES_TO_ENCODER[int(sd[key].shape[0])]
    raise CheckpointError("no ViT patch embedding ('mono_encoder.patch_embed.proj.weight') in the checkpoint")


def detect_mono(sd: Mapping[str, torch.Tensor], encoder: str) -> Dict[str, Any]:
    """The prior and ablation fields of a config (:class:`~monsterpp.core.config.MonsterConfig`) from a state
    dict's keys (official-style or ours): MiDaS, Depth Anything V1 (its ``intermediate_layers`` buffer),
    V2, or none; own CNN features; MGR / hourglass / no fusion; SGA / convolutional / no update.
    Fields at MonSter++'s own values are left out."""
    keys = list(sd.keys())

    def has(*prefixes: str) -> bool:
        return any(k.startswith(prefixes) for k in keys)

    out: Dict[str, Any] = {}
    if has("mono_midas.", "mono.midas."):
        width = next(int(sd[k].shape[0]) for k in _MIDAS_EMBED_KEYS if k in sd)
        out["mono"] = _MIDAS_WIDTHS[width][1]
    elif has("mono_intermediate_layers", "mono.intermediate_layers"):
        out["mono"] = f"dav1_{encoder}"
    elif not has("mono_encoder.", "mono.encoder."):
        out["mono"] = "none"
    if has("cnn_features."):
        out["feature_sharing"] = False
    if has("fusion_conv."):
        out["fusion"] = "conv"
    elif not has("gru_mgr.", "update_block_mix_stereo."):
        out["fusion"] = "none"
    if has("mono_conv."):
        out["mono_update"] = "conv"
    elif not has("gru_sga.", "update_block_mix_mono."):
        out["mono_update"] = "none"
    return out


def detect_hidden_dims(sd: Mapping[str, torch.Tensor]) -> Tuple[int, int, int]:
    """GRU widths from the context convolutions.

    ``context_zqr.i`` outputs ``3 x`` the hidden width at level i (i = 0 is 1/4); ``hidden_dims``
    lists the widths from 1/16 to 1/4, as the official configs do (``[32, 64, 96]`` for RT).
    """
    out = []
    for i in range(3):
        for key in (f"context_zqr_convs.{i}.weight", f"context_zqr.{i}.weight"):
            if key in sd:
                out.append(int(sd[key].shape[0]) // 3)
                break
    if len(out) != 3:
        raise CheckpointError("cannot find the three context convolutions ('context_zqr_convs.{0,1,2}')")
    return tuple(reversed(out))  # type: ignore[return-value]


# ------------------------------------------------------------------------------ conversion

def convert_official_state_dict(sd: Mapping[str, torch.Tensor], variant: Optional[str] = None) -> Dict[str, torch.Tensor]:
    """Rename an official (unwrapped, unprefixed) state dict onto our module names.

    Keys already in our naming pass through unchanged, so the function is idempotent. Keys no
    rule covers are kept as they are and reported by the strict load.
    """
    variant = variant or detect_variant(sd.keys())
    out = {}
    for k, v in sd.items():
        new = official_to_ours(k, variant)
        out[new if new is not None else k] = v
    return out


def to_official_state_dict(sd: Mapping[str, torch.Tensor], variant: str) -> Dict[str, torch.Tensor]:
    """Our state dict -> official key names (for use with the official code)."""
    if variant == "mvs":
        raise CheckpointError("there is no official MVS checkpoint layout (the official code has no MVS model); "
                              "save MVS models with monsterpp.save_model (.safetensors with the embedded config)")
    out = {}
    for k, v in sd.items():
        new = ours_to_official(k, variant)
        if new is None:
            raise CheckpointError(f"no official name for parameter {k!r}")
        out[new] = v
    return out


def _is_ours(keys: Iterable[str]) -> bool:
    return any(k.startswith(("mono.encoder.", "mono.midas.", "gru_stereo.", "gru_stages.")) for k in keys)


def check_fits(model: torch.nn.Module, sd: Mapping[str, torch.Tensor], source: str, limit: int = 8) -> None:
    """Strict key and shape comparison; raises :class:`CheckpointError` listing the first problems."""
    expected = model.state_dict()
    missing = [k for k in expected if k not in sd]
    unexpected = [k for k in sd if k not in expected]
    mismatched = [f"{k}: checkpoint {tuple(sd[k].shape)} vs model {tuple(v.shape)}"
                  for k, v in expected.items() if k in sd and tuple(sd[k].shape) != tuple(v.shape)]
    if not (missing or unexpected or mismatched):
        return
    parts = []
    for label, items in (("missing", missing), ("unexpected", unexpected), ("shape mismatch", mismatched)):
        if items:
            more = f" (+{len(items) - limit} more)" if len(items) > limit else ""
            parts.append(f"{len(items)} {label}: " + ", ".join(items[:limit]) + more)
    raise CheckpointError(f"{source} does not fit {_describe(model)}: " + "; ".join(parts))


def _describe(model: torch.nn.Module) -> str:
    cfg = getattr(model, "config", None)
    if not isinstance(cfg, MonsterConfig):
        return type(model).__name__
    name = {"rt": "RT-MonSter++", "mvs": "MonSter++ MVS"}.get(cfg.variant, "MonSter++")
    return f"{name} ({cfg.encoder}, hidden_dims={list(cfg.hidden_dims)})"


def infer_config(sd: Mapping[str, torch.Tensor], path: str = "", **overrides: Any) -> MonsterConfig:
    """Config for a state dict: architecture from the tensors, defaults from the release table.

    ``variant="mvs"`` builds the MVS model over an accuracy-model state dict (e.g. to start MVS
    training from released stereo weights); keys cannot tell the two apart."""
    from monsterpp.core.config import monster_config, mvs_config, rt_config
    from monsterpp.weights.catalogue import release_for

    variant = detect_variant(sd.keys())
    wanted = overrides.pop("variant", None)
    if wanted not in (None, variant):
        if not (wanted == "mvs" and variant == "monster"):
            raise CheckpointError(f"cannot build variant {wanted!r} from {variant!r} weights "
                                  "(the MVS model shares the accuracy model's layout, not the real-time one's)")
        variant = "mvs"
    encoder = detect_encoder(sd)
    hidden = detect_hidden_dims(sd)
    rel = release_for(path) if path else None
    if rel is not None and rel.config.variant == variant and rel.config.encoder == encoder:
        base = rel.config
    elif variant == "mvs":
        base = mvs_config(encoder)
    else:
        base = rt_config(encoder) if variant == "rt" else monster_config(encoder)
    base = base.replace(hidden_dims=hidden)
    if variant != "rt":
        found = detect_mono(sd, encoder)
        base = base.replace(**found) if found else base
    overrides = {k: v for k, v in overrides.items() if v is not None}
    return base.replace(**overrides) if overrides else base


def load_state_dict_into(model: torch.nn.Module, sd: Mapping[str, torch.Tensor], source: str = "checkpoint") -> None:
    """Convert (if official) and load strictly, with readable errors."""
    variant = model.config.variant
    if not _is_ours(sd.keys()):
        sd = convert_official_state_dict(sd, variant)
    check_fits(model, sd, source)
    model.load_state_dict(sd, strict=True)


# --------------------------------------------------------------------------------- writing

def save_model(model: torch.nn.Module, path: PathLike, *, dtype: Optional[torch.dtype] = None,
               metadata: Optional[Mapping[str, str]] = None) -> Path:
    """Save as ``.safetensors`` with the config embedded in the metadata and beside it as JSON.

    ``dtype`` (e.g. ``torch.float16``) stores the floating-point tensors in that type to halve the
    file; :func:`load_model` copies them into the float32 model, so inference runs in float32 either
    way. ``metadata``: extra text fields for the file header (provenance, licence).
    """
    import safetensors.torch

    path = Path(path)
    if path.suffix != ".safetensors":
        path = path.with_suffix(".safetensors")
    path.parent.mkdir(parents=True, exist_ok=True)
    cfg_json = model.config.to_json()
    sd = {k: v.detach().contiguous().cpu() for k, v in model.state_dict().items()}
    if dtype is not None:
        sd = {k: v.to(dtype) if v.is_floating_point() else v for k, v in sd.items()}
    meta = {str(k): str(v) for k, v in (metadata or {}).items()}
    meta.update({"monsterpp_config": cfg_json, "format": "monsterpp"})
    blob = safetensors.torch.save(sd, metadata=meta)
    with atomic_write(path) as f:
        f.write(blob)
    with atomic_write(path.with_suffix(".json")) as f:
        f.write((cfg_json + "\n").encode())
    return path


# ------------------------------------------------------------------- Depth Anything V2 weights

def load_mono_weights(model: torch.nn.Module, path: PathLike) -> Dict[str, int]:
    """Initialise a model's monocular prior (``model.mono``, or a :class:`~monsterpp.mono.MonoPrior`
    itself) from the prior's official checkpoint: Depth Anything V1 / V2 (``depth_anything_*.pth``:
    ``pretrained.*``, ``depth_head.*``) or MiDaS (``dpt_beit_large_512.pt``: ``pretrained.*``,
    ``scratch.*``).

    As the official MonSter++ constructor does for Depth Anything V2: the pretrained network is loaded
    strictly, and the feature head starts from the matching decoder weights
    (:meth:`~monsterpp.mono.MonoPrior.feature_head_init`). The rest of the model is untouched. For
    training from scratch; released MonSter++ checkpoints already contain these weights. Returns counts
    of loaded tensors per part.
    """
    path = str(path)
    sd, _ = read_state_dict(path)
    return _load_prior_state(_prior_of(model, path), sd, path)


def _prior_of(model: torch.nn.Module, path: str) -> Any:
    prior = getattr(model, "mono", model)
    if prior is None or not hasattr(prior, "official_parts"):
        raise CheckpointError(f"{path}: the model has no monocular prior to load it into")
    return prior


def _load_prior_state(prior: Any, sd: Mapping[str, torch.Tensor], path: str) -> Dict[str, int]:
    counts: Dict[str, int] = {}
    taken = set()
    family = prior.official_layout.replace("_", " ")
    for prefix in prior.official_prefixes:
        if not any(k.startswith(prefix) for k in sd):
            raise CheckpointError(f"{path}: not a checkpoint of the {prior.name} prior (no {prefix!r} keys; a "
                                  f"{family} file is expected)")
    for name, prefix, module in prior.official_parts():
        part = {k[len(prefix):]: v for k, v in sd.items() if k.startswith(prefix)}
        check_fits(module, part, f"{path} ({prefix or 'all'}*)")
        module.load_state_dict(part, strict=True)
        counts[name] = len(part)
        taken |= {prefix + k for k in part}
    other = [k for k in sd if k not in taken]
    if other:
        raise CheckpointError(f"{path}: not a checkpoint of the {prior.name} prior (unexpected keys such as {other[:3]})")
    head = prior.feature_head_init(sd)
    check_fits(prior.feature_head, head, f"{path} (the decoder's weights for the feature head)")
    prior.feature_head.load_state_dict(head, strict=True)
    counts["feature_head"] = len(head)
    return counts


def load_depth_anything(model: torch.nn.Module, path: PathLike) -> Dict[str, int]:
    """:func:`load_mono_weights` for a Depth Anything checkpoint (``depth_anything_v2_vit{s,b,l,g}.pth``,
    ``depth_anything_vit{s,b,l}14.pth``: keys ``pretrained.*`` and ``depth_head.*``) into a model whose
    prior is Depth Anything, with the file's ViT width checked against the model's encoder first."""
    path = str(path)
    sd, _ = read_state_dict(path)
    enc = [k for k in sd if k.startswith("pretrained.")]
    head = [k for k in sd if k.startswith("depth_head.")]
    other = [k for k in sd if not k.startswith(("pretrained.", "depth_head."))]
    if not enc or not head or other:
        detail = f"unexpected keys such as {other[:3]}" if other else "no 'pretrained.*' / 'depth_head.*' keys"
        raise CheckpointError(f"{path}: not a Depth Anything V2 checkpoint ({detail})")
    prior = _prior_of(model, path)
    if getattr(prior, "official_layout", "") != "depth_anything":
        raise CheckpointError(f"{path}: a Depth Anything checkpoint, but the model's prior is {prior.name}")
    expected_width = prior.encoder.embed_dim
    key = "pretrained.patch_embed.proj.weight"
    width = int(sd[key].shape[0]) if key in sd else -1
    if width != expected_width:
        raise CheckpointError(f"{path}: ViT width {width} does not match the model's {prior.encoder_name} "
                              f"encoder (width {expected_width})")
    return _load_prior_state(prior, sd, path)
