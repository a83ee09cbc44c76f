"""Monocular priors: the monocular branch of MonSter++, one interface, several models.

A prior takes both views as the stereo branch normalises them (RGB in ``[-1, 1]``, H and W multiples of
32) and returns the reference view's relative inverse depth and, for every view, a four-level feature
pyramid that the stereo branch's feature-transfer network consumes. It declares the pyramid
(:attr:`MonoPrior.feature_channels` at :attr:`MonoPrior.feature_strides`), so the transfer network is
built from it, and which of its modules are the pretrained network (frozen while MonSter++ trains) and
which is MonSter++'s own feature head (trained, at its own learning rate).

Registered (:data:`PRIORS`, ``create_model(..., mono=NAME)``):

* ``dav2_vitt`` / ``vits`` / ``vitb`` / ``vitl`` / ``vitg``: Depth Anything V2 (:class:`DepthAnythingPrior`),
  the official MonSter++ branch; ``vitt`` is this package's small ViT for CPU-trained models.
* ``dav1_vits`` / ``vitb`` / ``vitl``: Depth Anything V1 (:class:`DepthAnythingPrior` with ``version=1``);
  ``dav1_vitt``: V1's design on the small ViT, for CPU-sized models.
* ``midas_beit_large_512``: MiDaS v3.1 BEiT-L/16 512 (:class:`MidasPrior`); ``midas_beit_tiny``: the
  same design with a narrow BEiT of this package's, for CPU-sized models.

Each prior says where the tensors of its official checkpoint go (:meth:`MonoPrior.official_parts`,
:meth:`MonoPrior.feature_head_init`); :func:`monsterpp.models.checkpoints.load_mono_weights` loads them.
"""

from __future__ import annotations

from typing import Callable, ClassVar, Dict, List, Mapping, Sequence, Tuple

import torch
import torch.nn as nn
import torch.nn.functional as F

from monsterpp.core.registry import Registry
from .dinov2 import build_vit
from .dpt import DPT_CONFIGS, INTERMEDIATE_LAYERS, DPTFeatureHead, DPTHead, FusionBlock
from .midas import MIDAS_HOOKS, MIDAS_OUT_CHANNELS, MidasDPT, Reassemble

__all__ = ["MonoPrior", "DepthAnythingPrior", "MidasPrior", "PRIORS", "build_prior", "prior_name"]

# ImageNet statistics, the input normalisation Depth Anything V1 was trained with.
_IMAGENET_MEAN = (0.485, 0.456, 0.406)
_IMAGENET_STD = (0.229, 0.224, 0.225)

Pyramid = List[torch.Tensor]


class MonoPrior(nn.Module):
    """The interface of a monocular prior (module docstring).

    ``forward(ref (b, 3, H, W), other (b * m, 3, H, W))`` -> ``(depth (b, 1, h, w), feats_ref, feats_other)``:
    the relative inverse depth of ``ref`` (non-negative, at the prior's own resolution; the models
    resample it), and the pyramids ``[1/4, 1/8, 1/16, 1/32]`` of both, level ``i`` with
    ``feature_channels[i]`` channels at ``1 / feature_strides[i]`` of the input.

    Subclasses set ``name``, ``feature_channels`` and ``feature_strides`` and own ``feature_head``
    (MonSter++'s trained decoder); :meth:`pretrained` lists the frozen modules.
    """

    name: str = ""
    feature_strides: Tuple[int, ...] = (4, 8, 16, 32)
    feature_channels: Tuple[int, ...] = ()
    feature_head: nn.Module
    #: The family of the official checkpoint layout: ``"depth_anything"`` (``pretrained.*``,
    #: ``depth_head.*``) or ``"midas"`` (``pretrained.model.*``, ``pretrained.act_postprocess*``, ``scratch.*``).
    official_layout: ClassVar[str] = ""
    #: Key prefixes every official checkpoint of the family has (how a file of another family is told).
    official_prefixes: ClassVar[Tuple[str, ...]] = ()

    def pretrained(self) -> List[nn.Module]:
        """The modules of the pretrained prior, kept frozen while MonSter++ trains."""
        raise NotImplementedError

    def freeze(self) -> None:
        """Freeze the pretrained prior (its feature head stays trainable)."""
        for m in self.pretrained():
            m.requires_grad_(False)

    def official_parts(self) -> List[Tuple[str, str, nn.Module]]:
        """``[(part name, key prefix, module)]``: where the tensors of the prior's official checkpoint go
        (a module takes the keys under its prefix, the prefix removed; prefix ``""``: every key)."""
        raise NotImplementedError

    def feature_head_init(self, sd: Mapping[str, torch.Tensor]) -> Dict[str, torch.Tensor]:
        """The feature head's starting weights from an official checkpoint (its decoder's matching
        tensors), keyed as the feature head's state dict."""
        raise NotImplementedError

    def depth(self, image: torch.Tensor) -> torch.Tensor:
        """The prior alone: ``image (b, 3, H, W)`` as :meth:`forward` takes it -> relative inverse depth
        ``(b, 1, h, w)`` (float32), without the feature head (for training the prior by itself)."""
        raise NotImplementedError

    def official_state_dict(self) -> Dict[str, torch.Tensor]:
        """The pretrained network's tensors under the official checkpoint's key names: a file that
        :func:`monsterpp.models.checkpoints.load_mono_weights` (and the prior's official code) reads."""
        return {prefix + k: v for _, prefix, module in self.official_parts() for k, v in module.state_dict().items()}


class DepthAnythingPrior(MonoPrior):
    """Depth Anything (DINOv2 ViT + DPT head) with MonSter++'s DPT feature head.

    * ``version=2`` (Depth Anything V2, the official MonSter++ branch): the head reads fixed, spread-out
      blocks (:data:`~monsterpp.mono.dpt.INTERMEDIATE_LAYERS`); the input is the stereo branch's
      ``[-1, 1]`` normalisation, as the official model feeds it and its released weights expect.
    * ``version=1`` (Depth Anything V1): the head reads the last four blocks; the input is converted to
      the ImageNet normalisation V1 was trained with. A persistent buffer ``intermediate_layers``
      records the blocks, so a checkpoint tells V1 from V2 (their parameters are the same layout).

    Resize rule (both): bilinear with corners aligned by 14/16, so the 14-pixel patch grid is 1/16 of
    the input; the DPT heads then give depth at 14 x the grid and features at 1/4 ... 1/32 of the
    input. ``encoder``: ``vitt`` (this package's small ViT), ``vits``, ``vitb``, ``vitl``, ``vitg``.
    """

    official_layout = "depth_anything"
    official_prefixes = ("pretrained.", "depth_head.")

    def __init__(self, encoder: str, version: int = 2, scale: float = 14 / 16) -> None:
        super().__init__()
        if version not in (1, 2):
            raise ValueError(f"Depth Anything version must be 1 or 2, got {version!r}")
        self.version = version
        self.encoder_name = encoder
        self.scale = scale
        self.encoder = build_vit(encoder)
        depth = len(self.encoder.blocks)
        self.layers = INTERMEDIATE_LAYERS[encoder] if version == 2 else tuple(range(depth - 4, depth))
        cfg = DPT_CONFIGS[encoder]
        self.depth_head = DPTHead(self.encoder.embed_dim, cfg)
        # The feature head's projections take ``out_channels[-1]`` input channels (as the official
        # decoder is built), which equals the ViT width for every encoder size.
        self.feature_head = DPTFeatureHead(cfg.out_channels[-1], cfg)
        self.features = cfg.features
        self.feature_channels = (cfg.features,) * 4
        self.name = f"dav{version}_{encoder}"
        if version == 1:
            self.register_buffer("intermediate_layers", torch.tensor(self.layers, dtype=torch.int64))
            self.register_buffer("_mean", torch.tensor(_IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
            self.register_buffer("_std", torch.tensor(_IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

    def pretrained(self) -> List[nn.Module]:
        return [self.encoder, self.depth_head]

    def _prepare(self, x: torch.Tensor) -> torch.Tensor:
        # With align_corners=True the sampling grid depends only on the output size, which PyTorch
        # derives from the scale factor exactly as the official code does.
        x = F.interpolate(x, scale_factor=self.scale, mode="bilinear", align_corners=True)
        if self.version == 1:
            x = ((x + 1.0) * 0.5 - self._mean) / self._std
        return x

    def _tokens(self, image: torch.Tensor) -> Tuple[List[torch.Tensor], int, int]:
        x = self._prepare(image)
        ph, pw = x.shape[-2] // 14, x.shape[-1] // 14
        return self.encoder.get_intermediate_layers(x, self.layers), ph, pw

    def _depth(self, tokens: Sequence[torch.Tensor], ph: int, pw: int) -> torch.Tensor:
        # float32 even under bf16 autocast: the monocular map becomes a disparity (tens of pixels)
        # that the refinement iterates on, where bf16's 8-bit mantissa would cost ~0.25 px.
        return F.relu(self.depth_head(tokens, ph, pw)).float()

    def forward(self, ref: torch.Tensor, other: torch.Tensor) -> Tuple[torch.Tensor, Pyramid, Pyramid]:
        b = ref.shape[0]
        # Both views in one batch: the encoder is the most expensive part of the model and the views
        # are independent, so batching halves the kernel launches for the same result.
        tokens, ph, pw = self._tokens(torch.cat((ref, other), 0))
        depth = self._depth([t[:b] for t in tokens], ph, pw)
        feats = self.feature_head(tokens, ph, pw)
        return depth, [f[:b] for f in feats], [f[b:] for f in feats]

    def depth(self, image: torch.Tensor) -> torch.Tensor:
        return self._depth(*self._tokens(image))

    def official_parts(self) -> List[Tuple[str, str, nn.Module]]:
        return [("encoder", "pretrained.", self.encoder), ("depth_head", "depth_head.", self.depth_head)]

    def feature_head_init(self, sd: Mapping[str, torch.Tensor]) -> Dict[str, torch.Tensor]:
        # As the official MonSter++ constructor does: the feature head starts from the depth head's
        # weights (all its layers but the output convolutions).
        keys = self.feature_head.state_dict().keys()
        head = {k[len("depth_head."):]: v for k, v in sd.items() if k.startswith("depth_head.")}
        return {k: v for k, v in head.items() if k in keys}


class MidasFeatureHead(nn.Module):
    """MonSter++'s feature decoder over MiDaS's BEiT tokens: its own copies of MiDaS's reassembly
    (``act_postprocessN``: readout projection, 1x1 projection, resampling), 3x3 projections
    (``layerN_rn``) and fusion blocks (``refinenetN``), each fusion block keeping its level's resolution
    (as :class:`~monsterpp.mono.dpt.DPTFeatureHead` does for Depth Anything). Returns
    ``[1/4, 1/8, 1/16, 1/32]`` of the input, ``features`` channels each."""

    def __init__(self, dim: int, out_channels: Sequence[int], features: int) -> None:
        super().__init__()
        resamplers = (nn.ConvTranspose2d(out_channels[0], out_channels[0], kernel_size=4, stride=4),
                      nn.ConvTranspose2d(out_channels[1], out_channels[1], kernel_size=2, stride=2), None,
                      nn.Conv2d(out_channels[3], out_channels[3], kernel_size=3, stride=2, padding=1))
        for i, (c, resample) in enumerate(zip(out_channels, resamplers), start=1):
            setattr(self, f"act_postprocess{i}", Reassemble(dim, c, resample))
            setattr(self, f"layer{i}_rn", nn.Conv2d(c, features, 3, padding=1, bias=False))
            setattr(self, f"refinenet{i}", FusionBlock(features))

    def forward(self, tokens: Sequence[torch.Tensor], gh: int, gw: int) -> Pyramid:
        levels = [getattr(self, f"layer{i}_rn")(getattr(self, f"act_postprocess{i}")(t, gh, gw))
                  for i, t in enumerate(tokens, start=1)]

        def up(x: torch.Tensor, ref: torch.Tensor) -> torch.Tensor:
            return F.interpolate(x, size=ref.shape[2:], mode="bilinear", align_corners=True)

        l1, l2, l3, l4 = levels
        p4 = self.refinenet4(l4, size=l4.shape[2:])
        p3 = self.refinenet3(up(p4, l3), l3, size=l3.shape[2:])
        p2 = self.refinenet2(up(p3, l2), l2, size=l2.shape[2:])
        p1 = self.refinenet1(up(p2, l1), l1, size=l1.shape[2:])
        return [p1, p2, p3, p4]


# Registry names of the MiDaS backbones (the BEiT names of monsterpp.mono.beit).
_MIDAS_NAMES = {"beitl16_512": "midas_beit_large_512", "beitt16": "midas_beit_tiny"}


class MidasPrior(MonoPrior):
    """MiDaS v3.1 BEiT-L/16 512 (:class:`~monsterpp.mono.midas.MidasDPT`) with a MonSter++ feature head.

    Preprocessing: none beyond the stereo branch's: MiDaS normalises RGB to ``[-1, 1]``, as the stereo
    branch does, and its 16-pixel patches make the grid 1/16 of an input whose sides are multiples of
    32, so no resize is needed (BEiT's relative position bias is resampled to that grid). The depth is
    at the input size. The feature head (:class:`MidasFeatureHead`) reads the same four blocks (5, 11,
    17, 23) and starts from MiDaS's reassembly and fusion weights.
    """

    official_layout = "midas"
    official_prefixes = ("pretrained.model.", "scratch.")

    def __init__(self, backbone: str = "beitl16_512") -> None:
        super().__init__()
        self.midas = MidasDPT(backbone)
        features = self.midas.scratch.layer1_rn.out_channels
        self.feature_head = MidasFeatureHead(self.midas.pretrained.model.embed_dim, MIDAS_OUT_CHANNELS[backbone],
                                             features)
        self.hooks = MIDAS_HOOKS[backbone]
        self.features = features
        self.feature_channels = (features,) * 4
        self.name = _MIDAS_NAMES[backbone]

    def pretrained(self) -> List[nn.Module]:
        return [self.midas]

    def _tokens(self, x: torch.Tensor) -> Tuple[List[torch.Tensor], int, int]:
        patch = self.midas.pretrained.model.patch_size
        gh, gw = x.shape[-2] // patch, x.shape[-1] // patch
        return self.midas.pretrained.model.forward_blocks(x, self.hooks), gh, gw

    def forward(self, ref: torch.Tensor, other: torch.Tensor) -> Tuple[torch.Tensor, Pyramid, Pyramid]:
        b = ref.shape[0]
        tokens, gh, gw = self._tokens(torch.cat((ref, other), 0))
        depth = self.midas.decode([t[:b] for t in tokens], gh, gw).unsqueeze(1).float()
        feats = self.feature_head(tokens, gh, gw)
        return depth, [f[:b] for f in feats], [f[b:] for f in feats]

    def depth(self, image: torch.Tensor) -> torch.Tensor:
        return self.midas.decode(*self._tokens(image)).unsqueeze(1).float()

    def official_parts(self) -> List[Tuple[str, str, nn.Module]]:
        # The attention's relative position index is rebuilt for every window size; the stored one is
        # kept only so that the layout loads.
        return [("midas", "", self.midas)]

    def feature_head_init(self, sd: Mapping[str, torch.Tensor]) -> Dict[str, torch.Tensor]:
        head = {}
        for k, v in sd.items():
            if k.startswith("pretrained.act_postprocess"):
                head[k[len("pretrained."):]] = v
            elif k.startswith(("scratch.layer", "scratch.refinenet")):
                head[k[len("scratch."):]] = v
        return head


#: Prior name -> builder (``builder() -> MonoPrior``).
PRIORS: Registry[Callable[[], MonoPrior]] = Registry("monocular prior")
for _enc in ("vitt", "vits", "vitb", "vitl", "vitg"):
    PRIORS.register(f"dav2_{_enc}", lambda _e=_enc: DepthAnythingPrior(_e, version=2))
# dav1_vitt is no release: Depth Anything V1's design on this package's small ViT, for CPU-sized models and tests.
for _enc in ("vitt", "vits", "vitb", "vitl"):
    PRIORS.register(f"dav1_{_enc}", lambda _e=_enc: DepthAnythingPrior(_e, version=1))
# midas_beit_tiny is not a MiDaS release: the same design with a narrow BEiT (monsterpp.mono.beit), for
# CPU-sized models and tests.
for _backbone, _name in _MIDAS_NAMES.items():
    PRIORS.register(_name, lambda _b=_backbone: MidasPrior(_b))


def prior_name(mono: "str | None", encoder: str) -> str:
    """The prior a config names: ``mono``, or Depth Anything V2 of the config's ``encoder`` when ``None``."""
    return mono if mono is not None else f"dav2_{encoder}"


def build_prior(name: str) -> MonoPrior:
    """A fresh (randomly initialised) prior by its registry name (:data:`PRIORS`)."""
    return PRIORS.get(name)()
