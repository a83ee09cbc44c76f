"""The accuracy model's parts and its refinement loop, shared by stereo and multi-view stereo.

MonSter++ stereo (:class:`~monsterpp.models.MonSter`) and MonSter++ MVS
(:class:`~monsterpp.models.MonSterMVS`) are the same network (the paper: "the network
architecture remains identical, with the only difference in the cost volume construction").
:class:`AccuracyParts` builds that network once; the two models differ in their ``forward``: which
cost volume feeds the 3-D aggregation, and a small *geometry* object
(:class:`~monsterpp.models.parts.IterationGeometry`) that says, for the quantity being iterated
(disparity for stereo, the depth-hypothesis index for MVS), how to read the geometry encoding volume,
how to align the monocular map to it, how to warp the other views' features by it, how to upsample it
and how the final refinement sees it. What RT-MonSter++ shares with them (the monocular branch, the
context split, the mutual step, the inference options) is :class:`~monsterpp.models.parts.StereoParts`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar, List, Optional, Sequence, Tuple

import torch
import torch.nn as nn
import torch.nn.functional as F

from monsterpp.core.config import MonsterConfig
from ..layers import ConvNormAct, FeatureAttention
from ..layers.blocks import Conv3d
from ..refine import DualMotionEncoder, MotionEncoder, MultiLevelUpdateBlock, ResidualRefinement
from ..volume import Hourglass
from .common import CNNPyramid, ContextTransfer, ConvexUpsampler, FeatureTransfer, stem
from .fusion import FusionHourglass, MonoShiftConv, hourglass_width_for
from .parts import IterationGeometry, StereoParts

__all__ = ["AccuracyParts", "Encoded", "IterationGeometry", "N_MUTUAL_ITERS", "Refinement", "schedule", "STEREO",
           "ALIGN", "MUTUAL"]

# Number of final iterations that run the mutual (SGA + MGR) refinement; the global alignment
# happens at the first of them. Official schedule: the first ``iters - 7`` iterations are
# stereo-only (``MonsterConfig.mutual_iters`` changes the 7 for the small models).
N_MUTUAL_ITERS = 7


def schedule(iters: int, mutual: int = N_MUTUAL_ITERS, always_align: bool = False) -> Tuple[int, Optional[int]]:
    """``(number of stereo-only iterations, iteration index of the global alignment or None)``, the
    schedule :meth:`AccuracyParts.step_kinds` lays out.

    Follows the official loop exactly: with fewer than ``mutual`` iterations every iteration is
    mutual and the alignment never runs (the monocular map enters the refinement unaligned).
    ``always_align`` (the MVS model, whose iterate lives in hypothesis-index units where an
    unaligned monocular map means nothing) aligns at the first iteration in that case.
    """
    n_stereo = max(iters - mutual, 0)
    if iters >= mutual or always_align:
        return n_stereo, n_stereo
    return n_stereo, None


@dataclass
class Encoded:
    """Per-view encodings of one forward call (``b`` = batch, ``m`` = the other views' count).

    * ``depth_mono``: reference relative inverse depth ``(b, 1, H, W)`` (``None`` without a prior).
    * ``mono_ref``: the reference pyramid (1/4 .. 1/32) the transfer and context networks read: the
      prior's (feature sharing) or the model's own CNN's.
    * ``stem2``, ``stem4``, ``stem8``, ``stem16``: reference CNN stems.
    * ``feats_ref``: reference transferred features ``[1/4 (+ stem), 1/8, 1/16, 1/32]``.
    * ``feat_other``: the other views' 1/4 features (+ stem) ``(b * m, C, h, w)``.
    * ``match_ref`` ``(b, C, h, w)``, ``match_other`` ``(b * m, C, h, w)``: matching descriptors.
    """

    depth_mono: Optional[torch.Tensor]
    mono_ref: List[torch.Tensor]
    stem2: torch.Tensor
    stem4: torch.Tensor
    stem8: torch.Tensor
    stem16: torch.Tensor
    feats_ref: List[torch.Tensor]
    feat_other: torch.Tensor
    match_ref: torch.Tensor
    match_other: torch.Tensor


#: The kinds of refinement step (:meth:`AccuracyParts.step`).
STEREO, ALIGN, MUTUAL = "stereo", "align", "mutual"


@dataclass
class Refinement:
    """The refinement loop's state between stages: ``begin`` -> ``step`` x N -> ``finish`` (maps
    ``(B, 1, h, w)`` at 1/4 resolution in the iterate's units, hidden states ``(B, C, h_i, w_i)`` per GRU
    level). A model's ``begin`` returns a subclass that also carries what its ``finish`` needs.

    * ``geometry``: the refinement's view of the scene (:class:`IterationGeometry`).
    * ``state``: the estimate after the last step (not detached: a training loss reaches it).
    * ``mono``: the monocular map after the last step (``None`` without a prior).
    * ``net``, ``net_mono``: the matching and monocular GRUs' hidden states; ``context``: their gates.
    * ``steps``: steps run; ``delta``: the last step's update, ``mask_feat``/``mask_mono``: its mask
      features (``mask_mono`` ``None`` after a stereo step).
    * ``history``: training mode only, ``(state, mask_feat, mono, mask_mono)`` of every step, for the
      loss's per-step predictions.
    """

    geometry: Optional[IterationGeometry] = None
    state: Optional[torch.Tensor] = None
    mono: Optional[torch.Tensor] = None
    net: List[torch.Tensor] = field(default_factory=list)
    net_mono: List[torch.Tensor] = field(default_factory=list)
    context: List[List[torch.Tensor]] = field(default_factory=list)
    test_mode: bool = True
    steps: int = 0
    delta: Optional[torch.Tensor] = None
    mask_feat: Optional[torch.Tensor] = None
    mask_mono: Optional[torch.Tensor] = None
    history: List[Tuple] = field(default_factory=list)

    #: The fields a step changes (what a step graph returns, :mod:`monsterpp.export.staged`).
    loop_fields: ClassVar[Tuple[str, ...]] = ("state", "mono", "net", "net_mono", "mask_feat", "mask_mono", "delta")
    #: The fields a step writes without reading them (cleared before a step graph's inputs are named).
    step_writes: ClassVar[Tuple[str, ...]] = ("mask_feat", "mask_mono", "delta")


class AccuracyParts(StereoParts):
    """The modules of MonSter++ (accuracy model) and the steps every composition of them runs.

    Subclasses set ``variant`` and write ``forward``. Module names follow the package's stereo
    layout, so the MVS model has exactly the stereo model's parameters (a stereo checkpoint can
    initialise it).

    Inference options (keywords, :mod:`monsterpp.models.parts`): ``release_volumes`` frees the volumes
    before the full-resolution stages in test mode (``IterationGeometry.release``; ``False`` keeps them
    to the end), ``lean_inference`` and ``fused_gru`` as for every model. All ``True`` by default.
    """

    variant = "monster"
    INFERENCE_OPTIONS = StereoParts.INFERENCE_OPTIONS + ("release_volumes",)
    #: Whether :meth:`step_kinds` aligns even when every step is mutual (:func:`schedule`).
    always_align: bool = False
    #: ``begin`` keeps the prior's map of the reference view at the input's size (``depth_mono``), which is
    #: the monocular output (:class:`monsterpp.Predictor`, ``mono=True``) without a second prior pass.
    keeps_prior_map = True
    #: The iteration count is the caller's per call (``iters``, and the anytime modes of
    #: :class:`monsterpp.Predictor`): the schedule is stereo steps, then the mutual ones.
    iterations_at_run_time = True

    def __init__(self, config: MonsterConfig, *, release_volumes: bool = True, lean_inference: bool = True,
                 fused_gru: bool = True) -> None:
        super().__init__(config, release_volumes=release_volumes, lean_inference=lean_inference,
                         fused_gru=fused_gru)

    def _build(self, config: MonsterConfig) -> None:
        hd = config.hidden_dims
        sd, fd = config.stem_dims, config.feat_dims
        match_dim = fd[0] + sd[1]  # the 1/4 matching descriptor: transferred features + stem
        self.stem2 = stem(3, sd[0])
        self.stem4 = stem(sd[0], sd[1])
        self.stem8 = stem(sd[1], sd[2])
        self.stem16 = stem(sd[2], sd[3])
        feat = self._pyramid_channels(config)
        if not config.feature_sharing:
            self.cnn_features = CNNPyramid(feat)
        self.feature_transfer = FeatureTransfer(feat, levels=4, dims=fd)
        self.context_transfer = ContextTransfer(feat, (hd[0],) * 3, stem_dims=sd[1:])
        self.context_zqr = nn.ModuleList(nn.Conv2d(hd[0], hd[i] * 3, 3, padding=1) for i in range(config.n_gru_layers))

        self.match = nn.Sequential(ConvNormAct(match_dim, match_dim, kernel_size=3, padding=1, norm="instance"),
                                   nn.Conv2d(match_dim, match_dim, 1))
        self.volume_stem = ConvNormAct(8, 8, kernel_size=3, padding=1, is_3d=True)
        self.volume_att = FeatureAttention(8, match_dim)
        self.aggregation = Hourglass(8, feat_channels=fd[1:])
        self.classifier = Conv3d(8, 1, 3, 1, 1, bias=False)

        self.init_mask = nn.Sequential(
            ConvNormAct(match_dim, 24, kernel_size=3, padding=1, norm="instance"),
            nn.Conv2d(24, 24, 3, 1, 1, bias=False), nn.InstanceNorm2d(24), nn.ReLU(),
        )
        self.init_upsampler = ConvexUpsampler(24, norm="instance", skip_channels=sd[0])
        self.upsampler = ConvexUpsampler(32, norm="batch", skip_channels=sd[0])
        self._build_refinement(config, match_dim)

    def _pyramid_channels(self, config: MonsterConfig) -> Tuple[int, ...]:
        """Widths of the pyramid the transfer networks read: the prior's, or (without a prior) those of
        the Depth Anything V2 decoder of the config's encoder size."""
        if self.mono is not None:
            return tuple(self.mono.feature_channels)
        from ..mono.dpt import DPT_CONFIGS

        return (DPT_CONFIGS[config.encoder].features,) * 4

    def _build_refinement(self, config: MonsterConfig, match_dim: int) -> None:
        """The GRUs (stereo; MGR and SGA, or their ablation stand-ins) and the final refinement."""
        hd = config.hidden_dims
        radius = config.corr_radius[0]
        geo_dim = config.corr_levels * (2 * radius + 1) * (8 + 1)
        md, mw, head = config.motion_dim, config.motion_dim // 2, config.head_dim
        self.gru_stereo = MultiLevelUpdateBlock(MotionEncoder(geo_dim, md, width=mw), hd, config.n_gru_layers, head)
        # MGR refines the stereo disparity, SGA the monocular one; same design, own weights.
        mgr = MultiLevelUpdateBlock(DualMotionEncoder(geo_dim, match_dim, md, width=mw), hd, config.n_gru_layers, head)
        if config.fusion == "mgr":
            self.gru_mgr = mgr
        elif config.fusion == "conv":
            width = hourglass_width_for(match_dim, sum(p.numel() for p in mgr.parameters()))
            self.fusion_conv = FusionHourglass(match_dim, width)
        if config.mono_update == "sga":
            self.gru_sga = MultiLevelUpdateBlock(DualMotionEncoder(geo_dim, match_dim, md, width=mw), hd,
                                                 config.n_gru_layers, head)
        elif config.mono_update == "conv":
            self.mono_conv = MonoShiftConv(geo_dim, match_dim)
        if config.fusion == "mgr":
            self.refinement = ResidualRefinement(config.refine_dim)

    # ------------------------------------------------------------------------------- steps
    def encode(self, image_ref: torch.Tensor, image_other: torch.Tensor) -> Encoded:
        """Monocular branch, stems, feature transfer and matching descriptors.

        ``image_ref (b, 3, H, W)``, ``image_other (b * m, 3, H, W)`` normalised to [-1, 1] (stereo:
        the right view, ``m = 1``; MVS: the source views, sample-major). All views go through the
        frozen encoder, the shared stems and the feature transfer in one batch (identical
        per-sample results, fewer launches); the 1/8 and 1/16 stems only run on the reference.
        """
        b = image_ref.shape[0]
        depth_mono, mono_ref, mono_other = self._pyramids(image_ref, image_other)
        s2 = self.stem2(torch.cat((image_ref, image_other), 0))
        s4 = self.stem4(s2)
        stem2, stem4, stem4_other = s2[:b], s4[:b], s4[b:]
        stem8 = self.stem8(stem4)
        stem16 = self.stem16(stem8)
        feats = self.feature_transfer([torch.cat((r, o), 0) for r, o in zip(mono_ref, mono_other)])
        feats_ref = [f[:b] for f in feats]
        feats_ref[0] = torch.cat((feats_ref[0], stem4), 1)
        feat_other = torch.cat((feats[0][b:], stem4_other), 1)
        match = self.match(torch.cat((feats_ref[0], feat_other), 0))
        return Encoded(depth_mono, mono_ref, stem2, stem4, stem8, stem16, feats_ref, feat_other,
                       match[:b], match[b:])

    def _pyramids(self, image_ref: torch.Tensor, image_other: torch.Tensor
                  ) -> Tuple[Optional[torch.Tensor], List[torch.Tensor], List[torch.Tensor]]:
        """``(depth_mono (b, 1, H, W) or None, pyramid of ref, pyramid of the others)``: the prior's
        pyramids, or (without feature sharing) the model's own CNN's."""
        depth_mono = None
        if self.mono is not None:
            depth_mono, mono_ref, mono_other = self.mono(image_ref, image_other)
            depth_mono = F.interpolate(depth_mono, size=image_ref.shape[-2:], mode="bilinear", align_corners=False)
        if not self.config.feature_sharing:
            b = image_ref.shape[0]
            own = self.cnn_features(torch.cat((image_ref, image_other), 0))
            mono_ref, mono_other = [f[:b] for f in own], [f[b:] for f in own]
        return depth_mono, mono_ref, mono_other

    def aggregate(self, volume: torch.Tensor, feats_ref: Sequence[torch.Tensor], classify: bool = True
                  ) -> Tuple[torch.Tensor, Optional[torch.Tensor]]:
        """Cost volume ``(B, 8, D, h, w)`` -> geometry encoding volume ``(B, 8, D, h, w)`` and the
        classifier's distribution over the D hypotheses ``(B, D, h, w)`` (``None`` unless ``classify``)."""
        volume = self.volume_att(self.volume_stem(volume), feats_ref[0])
        geo_volume = self.aggregation(volume, feats_ref)
        if not classify:
            return geo_volume, None
        # float32 softmax: under bf16 autocast the distribution over hundreds of hypotheses loses
        # the precision the regression needs (see ConvexUpsampler).
        prob = F.softmax(self.classifier(geo_volume).squeeze(1).float(), dim=1)
        return geo_volume, prob

    def context(self, enc: Encoded) -> Tuple[List[torch.Tensor], List[List[torch.Tensor]]]:
        """GRU hidden states ``[h_4, h_8, h_16]`` and their ``(cz, cr, cq)`` context per level."""
        return self.context_split(self.context_transfer(enc.mono_ref, enc.stem4, enc.stem8, enc.stem16))

    def init_weights(self, enc: Encoded) -> torch.Tensor:
        """Convex-upsampling weights ``(B, 9, H, W)`` of the initial (volume regression) estimate."""
        return self.init_upsampler.weights(self.init_mask(enc.feats_ref[0]), enc.stem2).float()

    # ------------------------------------------------------------------- the refinement loop
    def step_kinds(self, iters: int) -> Tuple[str, ...]:
        """The kind of each of ``iters`` refinement steps (:func:`schedule`): ``"stereo"`` steps, then
        ``"align"`` (the global alignment, then a mutual step) and ``"mutual"`` steps (SGA + MGR). Without
        the alignment in the schedule (fewer than ``mutual_iters`` steps) every step is ``"mutual"``. The
        ablation configs ``fusion="conv"`` and the baseline run ``"stereo"`` steps only."""
        if self.config.fusion != "mgr":
            return (STEREO,) * iters
        n_stereo, align_at = schedule(iters, self.config.mutual_iters, self.always_align)
        return tuple(STEREO if i < n_stereo else ALIGN if i == align_at else MUTUAL for i in range(iters))

    def begin_refinement(self, refinement: "Refinement", geometry: IterationGeometry, state: torch.Tensor,
                         mono: Optional[torch.Tensor], net: List[torch.Tensor],
                         context: List[List[torch.Tensor]], test_mode: bool) -> None:
        """Fill the loop's fields of ``refinement`` (:class:`Refinement`) from the initial estimate."""
        refinement.geometry, refinement.state, refinement.mono = geometry, state, mono
        refinement.net, refinement.net_mono, refinement.context = net, list(net), context
        refinement.test_mode = test_mode

    def step(self, r: "Refinement", kind: str) -> "Refinement":
        """One refinement step of kind ``"stereo"``, ``"align"`` or ``"mutual"`` (:meth:`step_kinds`) on
        ``r`` (updated in place and returned). The stereo GRU updates the estimate alone; a mutual step
        runs MGR on it and SGA on the monocular map (:meth:`mutual_step`; the ablation configs replace
        one of them, :meth:`_mutual`), after the global alignment for ``"align"``."""
        state = r.state.detach()
        mono = r.mono
        if r.steps >= 1 and mono is not None:
            mono = mono.detach()
        geo = r.geometry.lookup(state)
        if kind == STEREO:
            r.net, mask_feat, delta = self.gru_stereo(r.net, r.context, state, geo)
            mask_mono = None
        elif kind in (ALIGN, MUTUAL):
            if mono is None:
                raise ValueError(f"a {kind!r} step needs the monocular map; this model has no prior")
            if kind == ALIGN:
                mono = r.geometry.align(mono, state)
            r.net, mask_feat, delta, r.net_mono, mono, mask_mono = self._mutual(
                r.geometry, state, mono, r.net, r.net_mono, r.context, geo)
        else:
            raise ValueError(f"unknown refinement step kind {kind!r}; known: {STEREO}, {ALIGN}, {MUTUAL}")
        r.state = state + delta
        r.mono, r.mask_feat, r.mask_mono, r.delta = mono, mask_feat, mask_mono, delta
        r.steps += 1
        if not r.test_mode:
            r.history.append((r.state, mask_feat, mono, mask_mono))
        return r

    def finish_refinement(self, r: "Refinement"
                          ) -> Tuple[torch.Tensor, List[torch.Tensor], torch.Tensor, Optional[torch.Tensor]]:
        """After the last step: the full-resolution estimate ``(B, 1, H, W)`` (convex upsampling, then
        the final refinement; ``fusion="conv"`` fuses first, :meth:`_fuse`), every prediction in the
        official order (test mode: only the last; training: each step's, a mutual step's monocular map
        before its estimate), the final 1/4-resolution estimate ``(B, 1, h, w)`` and the last upsampled
        monocular map ``(B, 1, H, W)`` (``None`` unless the last step was mutual or fused).

        In test mode the volumes are released first (``release_volumes``), so that the full-resolution
        stages, the peak of a forward pass, do not run beside them."""
        if r.steps < 1:
            raise ValueError("the refinement needs at least one step before finish")
        geometry = r.geometry
        fuse_feat = geometry.feat_left if self.config.fusion == "conv" else None  # read before release()
        if r.test_mode and self.release_volumes:
            geometry.release()
        preds: List[torch.Tensor] = []
        for state, mask_feat, mono, mask_mono in r.history[:-1]:
            if mask_mono is not None:
                preds.append(geometry.upsample(mono, mask_mono))
            preds.append(geometry.upsample(state, mask_feat))
        mono_up = None
        if r.mask_mono is not None:
            mono_up = geometry.upsample(r.mono, r.mask_mono)
            preds.append(mono_up)
        state = r.state
        if self.config.fusion == "conv":
            state, mono_up = self._fuse(geometry, state, r.mono, r.mask_feat, fuse_feat)
        state_up = geometry.upsample(state, r.mask_feat)
        if self.config.fusion == "mgr":
            if mono_up is None:
                raise ValueError("the refinement ended on a stereo step; the final refinement needs a mutual "
                                 "step last (step_kinds)")
            state_up = geometry.finish(mono_up, state_up)
        preds.append(state_up)
        return state_up, preds, state, mono_up

    def _mutual(self, geometry: IterationGeometry, state: torch.Tensor, mono: torch.Tensor,
                net: List[torch.Tensor], net_mono: List[torch.Tensor], context: List[List[torch.Tensor]],
                geo: torch.Tensor) -> Tuple:
        """One mutual iteration: :meth:`mutual_step` (MGR + SGA), or MGR with the monocular map kept as
        aligned (``mono_update="none"``) or refined by :class:`~monsterpp.models.fusion.MonoShiftConv`
        (``"conv"``). Returns ``(net, mask_feat, delta, net_mono, mono, mask_mono)``."""
        if self.config.mono_update == "sga":
            return tuple(self.mutual_step(geometry, state, mono, net, net_mono, context, geo))
        stereo_in, mono_in = self.guidance(geometry, state, mono, geo)
        net, mask_feat, delta = self.gru_mgr(net, context, stereo_in, mono_in)
        if self.config.mono_update == "conv":
            mono = mono + self.mono_conv(mono_in, stereo_in)
        return net, mask_feat, delta, net_mono, mono, mask_feat

    def _fuse(self, geometry: IterationGeometry, state: torch.Tensor, mono: torch.Tensor, mask_feat: torch.Tensor,
              feat: torch.Tensor) -> Tuple[torch.Tensor, torch.Tensor]:
        """``fusion="conv"`` ("Mono+Conv"): the monocular map globally aligned to the final stereo state,
        and a hourglass residual from both and the 1/4 features ``feat``. Returns the fused state and the
        upsampled aligned map."""
        aligned = geometry.align(mono, state.detach())
        fused = state + self.fusion_conv(state, aligned, feat)
        return fused, geometry.upsample(aligned, mask_feat)
