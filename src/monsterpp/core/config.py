"""Model configurations: frozen dataclasses with the official defaults, plus presets."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from typing import Any, Dict, Optional, Tuple

ENCODERS = ("vitt", "vits", "vitb", "vitl", "vitg")
#: What ``MonsterConfig.variant`` may name; :data:`monsterpp.models.factory.VARIANTS` holds a model class for
#: each (a test holds the two equal). The names live here, not there, because this module sits below the
#: weights catalogue, which builds the releases' configs when it is imported.
VARIANT_NAMES = ("monster", "rt", "mvs")
FUSIONS = ("mgr", "conv", "none")
MONO_UPDATES = ("sga", "conv", "none")
_OPTIONAL_DEFAULTS: Dict[str, Any] = {"mono": None, "feature_sharing": True, "fusion": "mgr", "mono_update": "sga"}

# Channel widths of the official models; the accuracy model can be built narrower (see
# ``MonsterConfig``), the real-time model only with these.
OFFICIAL_STEM_DIMS = (32, 48, 96, 192)
OFFICIAL_FEAT_DIMS = (48, 64, 192, 160)


@dataclass(frozen=True)
class MonsterConfig:
    """Everything that decides the architecture or the default inference behaviour.

    Architecture fields (``encoder``, ``hidden_dims``, ``n_gru_layers``, ``corr_levels``,
    ``corr_radius``, ``variant``) must match the checkpoint; ``max_disp`` and ``iters`` only set
    defaults that ``forward`` can override.

    * ``variant``: ``"monster"`` (accuracy model), ``"rt"`` (real-time model) or ``"mvs"``
      (multi-view stereo: the accuracy model's parts over a plane-sweep variance volume).
    * ``max_disp``: disparity range of the full-resolution cost volume, in pixels
      (the volume holds ``max_disp // 4`` hypotheses at 1/4 resolution). Unused by ``"mvs"``.
    * ``num_depths``: depth hypotheses of the MVS volume (fronto-parallel planes uniform in log
      depth between the call's ``d_min`` and ``d_max``), a multiple of 8 (the 3-D hourglass
      halves that axis three times). Unused by the stereo variants.
    * ``iters``: default number of GRU iterations at inference.
    * ``corr_radius``: lookup radius of the geometry encoding volume (one per stage for RT).

    Widths (defaults: the official models; narrower values give the small CPU models such as
    ``monsterpp_tiny``, accuracy variant only):

    * ``stem_dims``: CNN stem outputs at 1/2, 1/4, 1/8, 1/16.
    * ``feat_dims``: transferred matching features at 1/4, 1/8, 1/16, 1/32 (the matching
      descriptor is ``feat_dims[0] + stem_dims[1]`` wide).
    * ``motion_dim``: motion-encoder output (GRU input); ``head_dim``: hidden width of the
      residual heads; ``refine_dim``: base width of the final refinement (its U-Net runs at
      1.5x, 2x, 3x, 4x of it).
    * ``mutual_iters``: how many final iterations run the mutual SGA/MGR refinement (official 7;
      accuracy model only). The global alignment happens at the first of them.

    The monocular prior and the paper's module ablations (accuracy and MVS models; the defaults are
    MonSter++ itself, and a config at its defaults saves and loads without these fields):

    * ``mono``: the prior (:data:`monsterpp.mono.PRIORS`: ``dav2_vitl``, ``dav1_vitl``,
      ``midas_beit_large_512``, ...); ``None`` is Depth Anything V2 of ``encoder``; ``"none"``: no
      monocular branch (the paper's IGEV baseline). ``encoder`` is then the ViT size the prior is
      closest to (the memory model and names use it).
    * ``feature_sharing``: the stereo branch's features come from the prior's feature pyramid (True) or
      from a CNN of their own (False; the ablation rows without "feature sharing").
    * ``fusion``: how the monocular disparity refines the stereo one in the final iterations: ``"mgr"``
      (Mono Guided Refinement), ``"conv"`` (a convolutional hourglass fusing both disparities after the
      stereo iterations: "Mono+Conv"), ``"none"`` (stereo iterations only: the baseline).
    * ``mono_update``: how the monocular disparity is refined after the global alignment: ``"sga"``
      (Stereo Guided Alignment), ``"conv"`` (a convolutional block per iteration: "Mono+MGR+Conv"),
      ``"none"`` (kept as aligned).
    """

    variant: str = "monster"
    encoder: str = "vitl"
    hidden_dims: Tuple[int, ...] = (128, 128, 128)
    n_gru_layers: int = 3
    corr_levels: int = 2
    corr_radius: Tuple[int, ...] = (4,)
    max_disp: int = 192
    iters: int = 32
    stem_dims: Tuple[int, ...] = OFFICIAL_STEM_DIMS
    feat_dims: Tuple[int, ...] = OFFICIAL_FEAT_DIMS
    motion_dim: int = 128
    head_dim: int = 256
    refine_dim: int = 32
    mutual_iters: int = 7
    num_depths: int = 96
    mono: Optional[str] = None
    feature_sharing: bool = True
    fusion: str = "mgr"
    mono_update: str = "sga"

    def __post_init__(self) -> None:
        if self.variant not in VARIANT_NAMES:
            raise ValueError(f"variant must be one of {VARIANT_NAMES}, got {self.variant!r}")
        if self.encoder not in ENCODERS:
            raise ValueError(f"encoder must be one of {ENCODERS}, got {self.encoder!r}")
        object.__setattr__(self, "hidden_dims", tuple(int(h) for h in self.hidden_dims))
        radius = self.corr_radius
        object.__setattr__(self, "corr_radius", (int(radius),) if isinstance(radius, int) else tuple(int(r) for r in radius))
        for name in ("stem_dims", "feat_dims"):
            dims = tuple(int(d) for d in getattr(self, name))
            if len(dims) != 4 or min(dims) < 1:
                raise ValueError(f"{name} needs four positive widths (1/2..1/16 or 1/4..1/32), got {dims}")
            object.__setattr__(self, name, dims)
        if (self.stem_dims[1] + self.feat_dims[0]) % 8:
            raise ValueError("stem_dims[1] + feat_dims[0] (the matching descriptor) must be divisible by 8 "
                             "(the group-wise volume's groups)")
        if self.motion_dim < 4 or self.motion_dim % 2 or self.head_dim < 1 or self.refine_dim < 2 or self.refine_dim % 2:
            raise ValueError("motion_dim and refine_dim must be even (>= 4 and >= 2), head_dim positive")
        if self.mutual_iters < 1:
            raise ValueError(f"mutual_iters must be >= 1, got {self.mutual_iters}")
        if self.variant == "rt" and (self.widths_changed() or self.mutual_iters != 7):
            raise ValueError("custom widths (stem_dims, feat_dims, motion_dim, head_dim, refine_dim) and "
                             "mutual_iters are supported by the accuracy model only")
        if len(self.hidden_dims) != 3:
            raise ValueError("hidden_dims needs three entries (1/4, 1/8, 1/16 levels)")
        if not 1 <= self.n_gru_layers <= 3:
            raise ValueError("n_gru_layers must be 1, 2 or 3")
        if self.max_disp < 32 or self.max_disp % 32:
            raise ValueError(f"max_disp must be a positive multiple of 32, got {self.max_disp}")
        if self.iters < 1:
            raise ValueError(f"iters must be >= 1, got {self.iters}")
        self._check_ablation()
        if self.variant == "mvs":
            if len(self.corr_radius) != 1:
                raise ValueError("the MVS model has one lookup radius (corr_radius of length 1)")
            if self.num_depths < 8 or self.num_depths % 8:
                raise ValueError(f"num_depths must be a positive multiple of 8 (the hourglass halves the "
                                 f"hypothesis axis three times), got {self.num_depths}")

    def _check_ablation(self) -> None:
        if self.fusion not in FUSIONS:
            raise ValueError(f"fusion must be one of {FUSIONS}, got {self.fusion!r}")
        if self.mono_update not in MONO_UPDATES:
            raise ValueError(f"mono_update must be one of {MONO_UPDATES}, got {self.mono_update!r}")
        if self.variant == "rt" and (self.mono not in (None, f"dav2_{self.encoder}") or not self.is_full()):
            raise ValueError("RT-MonSter++ takes Depth Anything V2 of its encoder and the full model only "
                             "(mono, feature_sharing, fusion and mono_update are accuracy-model options)")
        if self.mono == "none" and (self.feature_sharing or self.fusion != "none" or self.mono_update != "none"):
            raise ValueError("without a monocular branch (mono='none') there is nothing to share or fuse: "
                             "use feature_sharing=False, fusion='none', mono_update='none'")
        if self.mono != "none" and self.fusion == "none":
            raise ValueError("fusion='none' (stereo iterations only) is the baseline without a monocular branch: "
                             "use mono='none'")
        if self.fusion == "conv" and self.mono_update != "none":
            raise ValueError("fusion='conv' fuses once after the stereo iterations, so there is no monocular "
                             "update: use mono_update='none'")

    def is_full(self) -> bool:
        """Whether the ablation fields are MonSter++'s own (feature sharing, MGR, SGA)."""
        return (self.feature_sharing, self.fusion, self.mono_update) == (True, "mgr", "sga")

    def widths_changed(self) -> bool:
        """True when any channel width differs from the official models'."""
        return (self.stem_dims, self.feat_dims, self.motion_dim, self.head_dim, self.refine_dim) != (
            OFFICIAL_STEM_DIMS, OFFICIAL_FEAT_DIMS, 128, 256, 32)

    def replace(self, **changes: Any) -> "MonsterConfig":
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> Dict[str, Any]:
        d = dataclasses.asdict(self)
        d["hidden_dims"] = list(self.hidden_dims)
        d["corr_radius"] = list(self.corr_radius)
        d["stem_dims"] = list(self.stem_dims)
        d["feat_dims"] = list(self.feat_dims)
        # The prior and the ablation fields only when they differ from MonSter++'s own, so that configs
        # saved before they existed and after compare equal.
        for name, default in _OPTIONAL_DEFAULTS.items():
            if d[name] == default:
                del d[name]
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


#: Widths of the small CPU models (``monsterpp_tiny``, ``monsterpp_mvs_tiny``).
TINY_WIDTHS: Dict[str, Any] = dict(hidden_dims=(64, 64, 64), stem_dims=(16, 24, 48, 96), feat_dims=(24, 32, 96, 80),
                                   motion_dim=64, head_dim=128, refine_dim=16, mutual_iters=4)


def tiny_config(**overrides: Any) -> MonsterConfig:
    """The small accuracy model this package trains on CPU and ships as its default
    (``monsterpp_tiny``): ViT-T/8 encoder, GRUs of 64, narrower stems, features and heads, 4 mutual
    iterations; about 10.7M parameters (21 MB in float16). Inference default: 6 iterations (the
    training count; more scored worse on the validation scenes of the shipped run)."""
    base: Dict[str, Any] = dict(TINY_WIDTHS, max_disp=256, iters=6)
    base.update(overrides)
    return MonsterConfig(variant="monster", encoder="vitt", **base)


def mvs_config(encoder: str = "vitl", **overrides: Any) -> MonsterConfig:
    """The MVS model: the accuracy model's widths and schedule over ``num_depths`` = 96 log-depth
    hypotheses at 1/4 resolution (AFNet's count; the paper gives none)."""
    return MonsterConfig(variant="mvs", encoder=encoder, **overrides)


def mvs_tiny_config(**overrides: Any) -> MonsterConfig:
    """The CPU-sized MVS model (``monsterpp_mvs_tiny``): :data:`TINY_WIDTHS`, ViT-T/8, 48 hypotheses,
    12 iterations."""
    base: Dict[str, Any] = dict(TINY_WIDTHS, num_depths=48, iters=12)
    base.update(overrides)
    return MonsterConfig(variant="mvs", encoder="vitt", **base)


def rt_config(encoder: str = "vits", **overrides: Any) -> MonsterConfig:
    """The real-time model (official release: ViT-S, hidden (32, 64, 96), radius (2, 2, 4), 4 iterations)."""
    base = dict(hidden_dims=(32, 64, 96), corr_radius=(2, 2, 4), iters=4)
    base.update(overrides)
    return MonsterConfig(variant="rt", encoder=encoder, **base)
