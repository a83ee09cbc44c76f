"""The catalogue of named models and weights files: :data:`MODELS` and :data:`WEIGHTS`.

:data:`MODELS` maps a model name (``monsterpp_vitl``, ``rt_monsterpp``, ``monsterpp_tiny``, ...) to the
builder of its :class:`~monsterpp.core.config.MonsterConfig`; :func:`model_config` and
:func:`monsterpp.create_model` take these names.

:data:`WEIGHTS` holds every weights file known by name. Each :class:`Release` records what the file holds
(its :class:`~monsterpp.core.config.MonsterConfig` and the settings it was trained with), where it lives (a
Hugging Face repository, file and revision, a plain URL, or this package), its :class:`Licence`, and its
size and sha256 where they are known. Where they are not, the record says so (``None`` and
:attr:`Release.integrity`), and :mod:`monsterpp.weights` verifies a download against the sha256 and
size the hub reports for the file instead, and records what it observed.

Both are :class:`~monsterpp.core.registry.Registry` tables. This module holds records only: fetching, caching
and verifying the files is the rest of :mod:`monsterpp.weights`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Tuple

from monsterpp.core.config import MonsterConfig, monster_config, mvs_config, mvs_tiny_config, rt_config, tiny_config
from monsterpp.core.errors import WeightsError
from monsterpp.core.registry import Registry


HF_REPO = "cjd24/MonSter-plusplus"
RELEASE_PAGE = f"https://github.com/Junda24/MonSter-plusplus (README, 'Model weights'; files hosted on Hugging Face: {HF_REPO})"


@dataclass(frozen=True)
class Licence:
    """The terms a weights file comes under (summarised; ``url`` is the authoritative text)."""

    name: str
    spdx: str  # an SPDX identifier, or a LicenseRef- for a custom licence
    commercial_use: bool
    summary: str
    url: str


# The official repository's LICENSE file ("MonSter-plusplus Model License v1.0", released 20 October 2025 by
# Autel Robotics Co., Ltd. and Huazhong University of Science and Technology) covers its models, trained
# weights, algorithms and documentation. Summarised here in our own words; the URL has the full terms.
OFFICIAL_LICENCE = Licence(
    name="MonSter-plusplus Model License v1.0",
    spdx="LicenseRef-MonSter-plusplus-Model-License-1.0",
    commercial_use=False,
    summary="non-commercial research and educational use only; no commercial, military, law-enforcement or "
            "safety-critical use (autonomous vehicles, drones, robotics, surveillance); redistribution only in "
            "academic or research contexts, with the licence and its attribution notice",
    url="https://github.com/Junda24/MonSter-plusplus/blob/main/LICENSE",
)

APACHE_LICENCE = Licence(
    name="Apache License 2.0",
    spdx="Apache-2.0",
    commercial_use=True,
    summary="trained by this package on procedurally generated scenes only; same licence as the package",
    url="https://www.apache.org/licenses/LICENSE-2.0",
)

_UNKNOWN = ("sha256 and size not known here: a download is verified against the sha256 and size that the hub "
            "reports for the file (its Git LFS object id), which are then recorded in the local cache")
_FROM_HUB_PAGE = ("sha256 as shown on the file's Hugging Face page (upload commit 0c14035); the page gives the "
                  "size only as 1.56 GB, so the exact byte count is taken from the hub at download time")


@dataclass(frozen=True)
class Release:
    """A weights file known by name: what model it holds and where it comes from.

    ``repo_id`` is the Hugging Face repository (``None``: the file ships inside this package, under
    ``monsterpp/weights/``); ``filename`` is its path in the repository. ``sha256`` (64 hex digits) and
    ``size`` (bytes) are ``None`` where not known; ``size_hint`` is a human-readable size where only that is
    known; ``integrity`` says where the values come from, or why they are missing.
    """

    filename: str
    config: MonsterConfig
    trained_on: str
    notes: str = ""
    repo_id: Optional[str] = HF_REPO
    revision: str = "main"
    sha256: Optional[str] = None
    size: Optional[int] = None
    size_hint: str = ""
    integrity: str = _UNKNOWN
    licence: Licence = OFFICIAL_LICENCE
    aliases: Tuple[str, ...] = ()
    #: ``"stereo"``: a whole model (``--weights``, :func:`monsterpp.load_model`); ``"mono"``: a monocular
    #: prior's official file (``mono_weights``), for the prior ``prior`` of :data:`monsterpp.mono.PRIORS`.
    kind: str = "stereo"
    prior: Optional[str] = None
    #: ``"model"`` or ``"space"`` (a Hugging Face Space holds the file).
    repo_type: str = "model"
    #: A plain URL to download from instead of the hub (a GitHub release asset); ``repo_id`` is then ``""``.
    direct_url: Optional[str] = None

    @property
    def name(self) -> str:
        """The registry name: the file name without its extension (``Mix_all_large``)."""
        return Path(self.filename).stem

    @property
    def embedded(self) -> bool:
        """True for the file that ships inside the package."""
        return self.repo_id is None and self.direct_url is None

    def url(self, endpoint: str = "https://huggingface.co") -> str:
        """Where the file is downloaded from (``{endpoint}/{repo_id}/resolve/{revision}/{filename}``, with
        ``spaces/`` before a Space's id; or the entry's ``direct_url``)."""
        if self.direct_url is not None:
            return self.direct_url
        if self.repo_id is None:
            raise ValueError(f"{self.name} ships with the package and has no download URL")
        space = "spaces/" if self.repo_type == "space" else ""
        return f"{endpoint.rstrip('/')}/{space}{self.repo_id}/resolve/{self.revision}/{self.filename}"

    def describe_model(self) -> str:
        """``MonSter++ ViT-L, max_disp 416``, ``Depth Anything V1 ViT-L prior`` and the like."""
        if self.kind == "mono":
            return f"{_PRIOR_TITLES.get((self.prior or '').split('_')[0], self.prior)} {_size_title(self.prior)} prior"
        cfg = self.config
        kind = "RT-MonSter++" if cfg.variant == "rt" else "MonSter++"
        encoder = cfg.encoder.upper().replace("VIT", "ViT-")  # vitl -> ViT-L
        return f"{kind} {encoder}, max_disp {cfg.max_disp}"


_L = dict(size_hint="1.56 GB")  # the ViT-L releases whose hub pages were found
RELEASES: Dict[str, Release] = {
    r.filename: r
    for r in (
        Release("KITTI_large.pth", monster_config("vitl", max_disp=192, iters=32),
                "Scene Flow, then KITTI 2012 + 2015"),
        Release("ETH3D_large.pth", monster_config("vitl", max_disp=192, iters=32),
                "Basic Training Set, then ETH3D two-view",
                sha256="3eecb62314127f8a0fc969925848f6b1a456953b51e306be77b47c8cb331d611",
                integrity=_FROM_HUB_PAGE, **_L),
        Release("Middlebury_large.pth", monster_config("vitl", max_disp=768, iters=32),
                "Basic Training Set, then Middlebury", "trained with a 768 px volume for full-resolution Middlebury"),
        Release("Mix_all_large.pth", monster_config("vitl", max_disp=416, iters=32),
                "Full Training Set (about 2M pairs)", "the zero-shot / general-purpose model",
                sha256="e86dede921dcd4a169aae0fb32d07293583ea1daff3d5536f59724eeeaa602d9",
                integrity=_FROM_HUB_PAGE, **_L),
        Release("KITTI_2012.pth", rt_config("vits", max_disp=192, iters=4), "RT: Scene Flow, then KITTI 2012"),
        Release("KITTI_2015.pth", rt_config("vits", max_disp=192, iters=4), "RT: Scene Flow, then KITTI 2015"),
        Release("Zero_shot.pth", rt_config("vits", max_disp=416, iters=4), "RT: Full Training Set, zero-shot",
                integrity=_UNKNOWN + "; a third-party model card (huggingface.co/fastforks/rt-monster-plusplus) "
                          "lists a sha256 starting 0741dd6f622b, not recorded here as the full value is not known"),
    )
}

# The official files of the monocular priors (kind "mono": for create_model(..., mono_weights=...) and
# model.mono_weights=, not for --weights).
_PRIOR_TITLES = {"dav1": "Depth Anything V1", "dav2": "Depth Anything V2", "midas": "MiDaS v3.1"}


def _size_title(prior: Optional[str]) -> str:
    size = (prior or "").split("_", 1)[-1]
    return {"beit_large_512": "BEiT-L/16 512"}.get(size, size.upper().replace("VIT", "ViT-"))


DEPTH_ANYTHING_V1_LICENCE = Licence(
    name="Apache License 2.0 (Depth Anything V1)", spdx="Apache-2.0", commercial_use=True,
    summary="Depth Anything V1's code and models, by their authors (LiheYoung/Depth-Anything)",
    url="https://github.com/LiheYoung/Depth-Anything/blob/main/LICENSE")
DEPTH_ANYTHING_V2_SMALL_LICENCE = Licence(
    name="Apache License 2.0 (Depth Anything V2 Small)", spdx="Apache-2.0", commercial_use=True,
    summary="the Small model of Depth Anything V2, by its authors",
    url="https://huggingface.co/depth-anything/Depth-Anything-V2-Small")
DEPTH_ANYTHING_V2_LICENCE = Licence(
    name="CC BY-NC 4.0 (Depth Anything V2 Base and Large)", spdx="CC-BY-NC-4.0", commercial_use=False,
    summary="the Base and Large models of Depth Anything V2: attribution, non-commercial use only",
    url="https://creativecommons.org/licenses/by-nc/4.0/")
MIDAS_LICENCE = Licence(
    name="MIT License (MiDaS)", spdx="MIT", commercial_use=True,
    summary="MiDaS's code and models, by Intel ISL (isl-org/MiDaS)",
    url="https://github.com/isl-org/MiDaS/blob/master/LICENSE")
_TOFU = ("sha256 not published: the first download's sha256 and size are recorded in the local cache "
         "and later uses are verified against them")

MONO_WEIGHTS: Tuple[Release, ...] = (
    *(Release(f"checkpoints/depth_anything_{enc}14.pth", monster_config(enc, mono=f"dav1_{enc}"),
              "Depth Anything V1 (its authors' 1.5M labelled + 62M unlabelled images)", repo_id="LiheYoung/Depth-Anything",
              repo_type="space", licence=DEPTH_ANYTHING_V1_LICENCE, kind="mono", prior=f"dav1_{enc}",
              aliases=(f"dav1_{enc}",), size_hint=hint)
      for enc, hint in (("vits", "99 MB"), ("vitb", "390 MB"), ("vitl", "1.34 GB"))),
    *(Release(f"depth_anything_v2_{enc}.pth", monster_config(enc, mono=f"dav2_{enc}"),
              "Depth Anything V2 (its authors' synthetic + 62M pseudo-labelled images)",
              repo_id=f"depth-anything/Depth-Anything-V2-{title}", kind="mono", prior=f"dav2_{enc}",
              aliases=(f"dav2_{enc}",), licence=lic, size_hint=hint)
      for enc, title, lic, hint in (("vits", "Small", DEPTH_ANYTHING_V2_SMALL_LICENCE, "99 MB"),
                                    ("vitb", "Base", DEPTH_ANYTHING_V2_LICENCE, "390 MB"),
                                    ("vitl", "Large", DEPTH_ANYTHING_V2_LICENCE, "1.34 GB"))),
    Release("dpt_beit_large_512.pt", monster_config("vitl", mono="midas_beit_large_512"),
            "MiDaS v3.1 (its authors' 12-dataset mix)", repo_id="",
            direct_url="https://github.com/isl-org/MiDaS/releases/download/v3_1/dpt_beit_large_512.pt",
            licence=MIDAS_LICENCE, kind="mono", prior="midas_beit_large_512", aliases=("midas_beit_large_512",),
            size_hint="1.6 GB", integrity=_TOFU),
)


# Ours: trained here on generated data, committed to the repository under src/monsterpp/weights/ and shipped
# in the wheel (package data). Its size and sha256 are recorded once the trained file is committed.
DEFAULT_WEIGHTS = Release(
    "monsterpp_tiny.safetensors", tiny_config(),
    "procedurally generated scenes only (monsterpp.data.scenes; no real benchmark image); see docs/default-model.md",
    "the embedded default: runs offline with no download; stored in float16, loaded as float32",
    repo_id=None, licence=APACHE_LICENCE, aliases=("default",),
    sha256="26af55d6b2d6dfe5db92b914616248094c1cc2e11a0a91057ae73f17032b5736", size=21541820,
    integrity="recorded when the file was committed (recipes tiny_stage1, 8000 steps; tiny_stage2, 1400 "
              "steps; tiny, 1200 steps; iters 6; scripts/export_default_weights.py)",
)


_WEIGHT_SUFFIXES = (".pth", ".pt", ".safetensors")


def _weights_key(name: str) -> str:
    """Weights names are case-insensitive and may carry their file's suffix."""
    key = name.strip().lower()
    for suffix in _WEIGHT_SUFFIXES:
        if key.endswith(suffix):
            return key[: -len(suffix)]
    return key


# Every weights file known by name, keyed by lower-case name. Tests add stand-in entries here.
WEIGHTS: Registry[Release] = Registry("weights", normalize=_weights_key, error=WeightsError)
for _release in (DEFAULT_WEIGHTS, *RELEASES.values(), *MONO_WEIGHTS):
    WEIGHTS.register(_release.name, _release, aliases=_release.aliases)


def find_weights(name: str) -> Optional[Release]:
    """The registered weights called ``name``: case-insensitive, with or without ``.pth`` / ``.safetensors``,
    or an alias (``default``), including aliases of entries added later. ``None`` if there is none."""
    entry = WEIGHTS.find(name)
    if entry is not None:
        return entry
    key = _weights_key(name)
    for rel in WEIGHTS.values():
        if key in (a.lower() for a in rel.aliases):
            return rel
    return None


def weights_names(kind: Optional[str] = None) -> List[str]:
    """Registered names for messages: the embedded default first, then the hub files; only those of
    ``kind`` (``"stereo"``, ``"mono"``) when given."""
    rels = sorted((r for r in WEIGHTS.values() if kind is None or r.kind == kind),
                  key=lambda r: (not r.embedded, r.name.lower()))
    return [n for r in rels for n in ((*r.aliases, r.name) if r.aliases else (r.name,))]


def release_for(path: str) -> Optional[Release]:
    """The official release whose file name matches ``path`` (case-insensitive), if any."""
    name = Path(path).name.lower()
    for fname, rel in RELEASES.items():
        if fname.lower() == name:
            return rel
    return None


#: Model names -> config builders (``builder(**overrides) -> MonsterConfig``); :func:`model_config` and
#: :func:`monsterpp.create_model` take these names.
MODELS: Registry[Callable[..., MonsterConfig]] = Registry("model")
for _enc in ("vits", "vitb", "vitl", "vitg"):
    MODELS.register(f"monsterpp_{_enc}", lambda _e=_enc, **kw: monster_config(_e, **kw))
    # Multi-view stereo (no official release exists; the paper's third model).
    MODELS.register(f"monsterpp_mvs_{_enc}", lambda _e=_enc, **kw: mvs_config(_e, **kw))
MODELS.register("rt_monsterpp", lambda **kw: rt_config("vits", **kw))
# The paper's compatibility study: the ViT-L Depth Anything V1 and MiDaS v3.1 BEiT-L 512 priors.
MODELS.register("monsterpp_vitl_dav1", lambda **kw: monster_config("vitl", **{"mono": "dav1_vitl", **kw}))
MODELS.register("monsterpp_beitl_midas", lambda **kw: monster_config("vitl", **{"mono": "midas_beit_large_512", **kw}))
MODELS.register("monsterpp_tiny", tiny_config)
MODELS.register("monsterpp_mvs_tiny", mvs_tiny_config)


def model_config(name: str, **overrides: Any) -> MonsterConfig:
    """The config of registered model ``name`` (:data:`MODELS`) with field ``overrides``."""
    return MODELS.get(name)(**overrides)
