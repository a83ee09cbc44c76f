"""RT-MonSter++ (real-time model): the same parts run coarse to fine over 1/16, 1/8, 1/4.

A full group-wise volume at 1/16 gives the initial disparity; at 1/8 and 1/4 small local
volumes are built around the upsampled previous estimate. The monocular disparity is aligned to
the stereo estimate at every iteration of every stage and conditions each GRU update; the mutual
(SGA + MGR) step runs once, at the last 1/4 iteration. There is no final residual refinement.
"""

from __future__ import annotations

import warnings
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import List, Optional, Tuple, Union

import torch
import torch.nn as nn
import torch.nn.functional as F

from monsterpp.core.config import MonsterConfig
from monsterpp.core.errors import InputError
from ..layers import ConvNormAct, FeatureAttention, UpConcat
from ..layers.blocks import Conv3d
from ..refine import CoarseToFineUpdateBlock, DualMotionEncoder, MultiLevelUpdateBlock
from ..volume import (GeometryEncodingVolume, build_gwc_volume, build_local_gwc_volume, disparity_regression,
                      local_disparity_samples)
from .common import (ContextTransfer, ConvexUpsampler, FeatureTransfer, StereoOutput, check_confidence_call,
                     check_init_disp, context_upsample, downsample_disparity, normalize_image, resolve_call, stem)
from .confidence import stereo_confidence
from .parts import StereoGeometry, StereoParts, coords_grid

# Local volumes at 1/8 and 1/4: number of hypotheses and their spacing (pixels of that level).
LOCAL_SAMPLES = (15, 13)
LOCAL_INTERVALS = (2.0, 1.0)
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def rt_schedule(iters: int, test_mode: bool = False, stacklevel: int = 3) -> Tuple[int, int, int]:
    """GRU iterations at (1/16, 1/8, 1/4), as the official model runs them.

    Training: ``(iters // 4, iters // 4, iters // 2)``. Inference: always ``(1, 1, 2)``, the
    schedule the released real-time checkpoints are evaluated with, whatever ``iters`` is (the
    official model ignores it there; so does this one, with a warning).
    """
    if test_mode:
        if iters != 4:
            warnings.warn(f"RT-MonSter++ runs its fixed (1, 1, 2) inference schedule; iters={iters} "
                          "only changes training-mode (test_mode=False) forwards", stacklevel=stacklevel)
        return 1, 1, 2
    if iters < 4:
        raise InputError(f"RT-MonSter++ needs iters >= 4 (one update per coarse stage), got {iters}")
    return iters // 4, iters // 4, iters // 2


@dataclass
class RTEncoded:
    """Per-forward encodings of a pair (``B`` = batch; "both views" = left then right, ``2B``).

    * ``depth_mono``: left relative inverse depth ``(B, 1, H/2, W/2)``.
    * ``monos``: it resized to each stage ``[1/16, 1/8, 1/4]``, ``(B, 1, h, w)``.
    * ``feats``: transferred features ``[1/4, 1/8, 1/16]`` of both views ``(2B, C, h, w)``.
    * ``stems``: CNN stems per stage ``[1/16, 1/8, 1/4]`` of both views; ``stem2``: the left 1/2 stem.
    * ``net``, ``context``: GRU hidden states ``[h_4, h_8, h_16]`` and their ``(cz, cr, cq)`` per level.
    """

    depth_mono: torch.Tensor
    monos: List[torch.Tensor]
    feats: List[torch.Tensor]
    stems: List[torch.Tensor]
    stem2: torch.Tensor
    net: List[torch.Tensor]
    context: List[List[torch.Tensor]]


#: The kinds of refinement step of RT-MonSter++ (:meth:`RTMonSter.step`): a GRU update at 1/16, 1/8 or 1/4,
#: and the final mutual (SGA + MGR) update at 1/4.
RT_STEP_KINDS = ("s16", "s8", "s4", "mutual")


@dataclass
class RTRefinement:
    """RT-MonSter++ between its stages (:meth:`RTMonSter.begin` -> :meth:`RTMonSter.step` x N ->
    :meth:`RTMonSter.finish`); maps ``(B, 1, h, w)`` at the current stage's resolution.

    * ``enc``: the pair's encodings (:class:`RTEncoded`); ``max_disp``, ``size`` ``(H, W)``: the call's.
    * ``stage`` (0: 1/16, 1: 1/8, 2: 1/4), ``geometry``: its lookup; ``disp``: the estimate, ``mono``: the
      monocular map aligned to it; ``mask_feat``: the last update's mask features.
    * ``net``, ``net_mono``: the matching and monocular GRUs' hidden states; ``context``: their gates.
    * ``preds``: every prediction so far (test mode: the last only); ``disp_up``, ``mono_up``: the latest
      full-resolution disparity and monocular map.
    * ``regressed``: the 1/16 volume's regression (``None`` where unused), ``vol_prob``: its distribution
      (confidence only); ``depth_mono``: the prior's relative inverse depth ``(B, 1, H/2, W/2)``.
    """

    enc: RTEncoded
    max_disp: int
    size: Tuple[int, int]
    geometry: StereoGeometry
    disp: torch.Tensor
    mono: torch.Tensor
    net: List[torch.Tensor]
    net_mono: List[torch.Tensor]
    context: List[List[torch.Tensor]]
    test_mode: bool = True
    return_confidence: bool = False
    regressed: Optional[torch.Tensor] = None
    vol_prob: Optional[torch.Tensor] = None
    stage: int = 0
    steps: int = 0
    mask_feat: Optional[torch.Tensor] = None
    preds: List[torch.Tensor] = field(default_factory=list)
    disp_up: Optional[torch.Tensor] = None
    mono_up: Optional[torch.Tensor] = None

    @property
    def depth_mono(self) -> torch.Tensor:
        return self.enc.depth_mono


class RTMonSter(StereoParts):
    """RT-MonSter++. Same call contract as :class:`~monsterpp.models.MonSter`.

    ``init_disp`` (``(B, 1, H, W)``, full-resolution pixels) replaces the 1/16 volume's regression
    as the starting estimate of the 1/16 stage (area-averaged to 1/16, divided by 16); the 1/16
    volume is still built for the lookup. ``StereoOutput.init_disp`` stays the regression.

    With ``return_confidence=True`` the volume term reads the full 1/16-resolution volume (the
    only one with a distribution over all disparities; +-1 hypothesis is +-16 px) and the
    agreement term compares with the monocular disparity after the final mutual step.

    Constructor: ``RTMonSter(config, *, lean_inference=True, fused_gru=True)`` (inference options,
    :mod:`monsterpp.models.parts`).
    """

    variant = "rt"

    def __init__(self, config: MonsterConfig, *, lean_inference: bool = True, fused_gru: bool = True) -> None:
        super().__init__(config, lean_inference=lean_inference, fused_gru=fused_gru)

    @classmethod
    def _check_config(cls, config: MonsterConfig) -> None:
        super()._check_config(config)
        if len(config.corr_radius) != 3:
            raise ValueError("RT-MonSter++ needs one lookup radius per stage (corr_radius of length 3)")

    def _build(self, config: MonsterConfig) -> None:
        h16, h8, h4 = config.hidden_dims
        feat = self.mono.features
        self.register_buffer("pixel_mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("pixel_std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

        self.stem2 = stem(3, 32)
        self.stem4 = stem(32, 48)
        self.stem8 = stem(48, 96)
        self.stem16 = stem(96, 192)
        self.feature_transfer = FeatureTransfer(feat, levels=3)
        self.context_transfer = ContextTransfer(feat, (h4, h8, h16))
        self.context_zqr = nn.ModuleList(nn.Conv2d(c, 3 * c, 3, padding=1) for c in (h4, h8, h16))

        # Per stage (1/16, 1/8, 1/4): matching-feature conv over [transferred features, stem].
        stage_in = (192 + 192, 64 + 96, 48 + 48)
        self.match_convs = nn.ModuleList(ConvNormAct(c, 96, kernel_size=3, padding=1, norm="instance") for c in stage_in)
        self.match_desc = nn.Conv2d(96, 96, 1)
        self.volume_stem = ConvNormAct(8, 8, kernel_size=3, padding=1, is_3d=True)
        self.volume_atts = nn.ModuleList(FeatureAttention(8, c) for c in stage_in)
        # "Lightweight aggregation": one 3-D conv per stage (named conv1 as in the checkpoints).
        self.aggregations = nn.ModuleList(
            nn.Sequential(OrderedDict(conv1=ConvNormAct(8, 8, kernel_size=3, padding=1, is_3d=True)))
            for _ in range(3))
        self.classifier = Conv3d(8, 1, 3, 1, 1, bias=False)

        self.gru_stages = nn.ModuleList(CoarseToFineUpdateBlock(config.hidden_dims, config.corr_radius) for _ in range(3))
        geo4 = 9 * (2 * config.corr_radius[2] + 1)
        self.gru_mgr = MultiLevelUpdateBlock(DualMotionEncoder(geo4, 96), config.hidden_dims, 3)
        self.gru_sga = MultiLevelUpdateBlock(DualMotionEncoder(geo4, 96), config.hidden_dims, 3)

        self.upsampler = ConvexUpsampler(32, norm="batch")
        # x2 convex upsamplers between stages (1/16 -> 1/8 with the 1/8 stem, 1/8 -> 1/4 with the 1/4 stem).
        self.stage_up = nn.ModuleList([UpConcat(32, 96, deconv=True, keep_concat=False),
                                       UpConcat(32, 48, deconv=True, keep_concat=False)])
        self.stage_up_head = nn.ModuleList([nn.Conv2d(96, 9, 1), nn.Conv2d(48, 9, 1)])
        self._build_unused()

    def _build_unused(self) -> None:
        """Layers the official model constructs but never runs; kept so released checkpoints load
        strictly and convert back losslessly."""
        self.unused = nn.Module()
        self.unused.spx = nn.Sequential(nn.ConvTranspose2d(64, 9, kernel_size=4, stride=2, padding=1))
        self.unused.spx_2 = UpConcat(24, 32, deconv=True, norm="instance")
        self.unused.spx_4 = nn.Sequential(ConvNormAct(96, 24, kernel_size=3, padding=1, norm="instance"),
                                          nn.Conv2d(24, 24, 3, 1, 1, bias=False), nn.InstanceNorm2d(24), nn.ReLU())
        self.unused.spx_16 = nn.Sequential(ConvNormAct(192, 96, kernel_size=3, padding=1, norm="instance"),
                                           nn.Conv2d(96, 96, 3, 1, 1, bias=False), nn.InstanceNorm2d(96), nn.ReLU())

    def forward(
        self,
        left: torch.Tensor,
        right: torch.Tensor,
        iters: Optional[int] = None,
        test_mode: bool = True,
        max_disp: Optional[int] = None,
        init_disp: Optional[torch.Tensor] = None,
        return_confidence: bool = False,
    ) -> Union[torch.Tensor, Tuple[torch.Tensor, torch.Tensor], StereoOutput]:
        check_confidence_call(return_confidence, test_mode)
        iters, max_disp = resolve_call(self.config, left, right, iters, max_disp)
        kinds = self.step_kinds(iters, test_mode)
        st = self.begin(left, right, max_disp=max_disp, init_disp=init_disp, test_mode=test_mode,
                        return_confidence=return_confidence)
        for kind in kinds:
            self.step(st, kind)
        return self.finish(st)

    # ------------------------------------------------------------------------------ stages
    def step_kinds(self, iters: int, test_mode: bool = True) -> Tuple[str, ...]:
        """The kind of each refinement step (:data:`RT_STEP_KINDS`) of :func:`rt_schedule`: the 1/16,
        1/8 and 1/4 updates, the last 1/4 one mutual. Test mode: always ``("s16", "s8", "s4", "mutual")``."""
        n16, n8, n4 = rt_schedule(iters, test_mode, stacklevel=4)
        return ("s16",) * n16 + ("s8",) * n8 + ("s4",) * (n4 - 1) + ("mutual",)

    def begin(self, left: torch.Tensor, right: torch.Tensor, *, max_disp: Optional[int] = None,
              init_disp: Optional[torch.Tensor] = None, test_mode: bool = True,
              return_confidence: bool = False) -> RTRefinement:
        """The stages before the refinement: the prior, the encoders, the GRU context, the 1/16 volume and
        its initial disparity (or ``init_disp`` area-averaged to 1/16). Inputs as for ``forward``."""
        check_confidence_call(return_confidence, test_mode)
        _, max_disp = resolve_call(self.config, left, right, None, max_disp)
        check_init_disp(init_disp, left)
        enc = self._encode(left, right)
        geometry, geo_volume = self._stage_volume(0, enc, max_disp, None)
        disp, regressed, vol_prob = self._initial_disparity(geo_volume, max_disp, init_disp, test_mode,
                                                            return_confidence)
        del geo_volume
        return RTRefinement(enc=enc, max_disp=max_disp, size=tuple(left.shape[-2:]), geometry=geometry, disp=disp,
                            mono=enc.monos[0], net=enc.net, net_mono=list(enc.net), context=enc.context,
                            test_mode=test_mode, return_confidence=return_confidence, regressed=regressed,
                            vol_prob=vol_prob)

    def step(self, st: RTRefinement, kind: str) -> RTRefinement:
        """One GRU update of kind ``kind`` (:data:`RT_STEP_KINDS`) on ``st`` (updated in place and
        returned). The first update of a finer stage first carries the estimate there (convex x2
        upsampling) and builds that stage's local volume around it. The monocular map is aligned to the
        estimate before every update; ``"mutual"`` (the last 1/4 update) runs SGA + MGR."""
        if kind not in RT_STEP_KINDS:
            raise ValueError(f"unknown RT-MonSter++ step kind {kind!r}; known: {', '.join(RT_STEP_KINDS)}")
        i = min(RT_STEP_KINDS.index(kind), 2)
        if i not in (st.stage, st.stage + 1) or (i == st.stage + 1 and st.steps == 0):
            raise ValueError(f"a {kind!r} step cannot follow stage {st.stage} after {st.steps} steps")
        if i != st.stage:
            b = st.enc.stem2.shape[0]
            st.disp = self._upsample2(st.stage, st.disp, st.mask_feat, st.enc.stems[i][:b])
            st.geometry, geo_volume = self._stage_volume(i, st.enc, st.max_disp, st.disp)
            del geo_volume
            st.stage, st.mono = i, st.enc.monos[i]
        self._update(st, i, last=kind == "mutual")
        st.steps += 1
        return st

    def finish(self, st: RTRefinement) -> Union[torch.Tensor, Tuple[torch.Tensor, torch.Tensor], StereoOutput]:
        """After the last (mutual) step: the disparity ``(B, 1, H, W)``, with the confidence when
        :meth:`begin` was asked for it; in training a :class:`StereoOutput`."""
        if st.disp_up is None or st.mono_up is None:
            raise ValueError("RT-MonSter++ finishes after its mutual step (step_kinds)")
        if st.test_mode:
            if st.return_confidence:
                return st.disp_up, stereo_confidence(st.vol_prob, st.disp_up, st.mono_up, scale=16)
            return st.disp_up
        init_up = F.interpolate(st.regressed * 16, size=st.size, mode="bilinear", align_corners=True)
        return StereoOutput(disp=st.disp_up, init_disp=init_up, disp_preds=st.preds, depth_mono=st.enc.depth_mono)

    # ------------------------------------------------------------------------------ steps
    def _mono_inputs(self, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        """Both views at half resolution, ImageNet-normalised, ``(2B, 3, W/2, W/2)``.

        Fidelity note: the official model resizes to a *square* of side W/2 (both sides from the
        width) with corners aligned; the released weights were trained with that distortion.
        """
        w = left.shape[-1]
        x = F.interpolate(torch.cat((left, right), 0), size=(w // 2, w // 2), mode="bilinear", align_corners=True)
        return ((x / 255.0) - self.pixel_mean) / self.pixel_std

    def _encode(self, left: torch.Tensor, right: torch.Tensor) -> RTEncoded:
        """Monocular branch, its features resampled to each level, stems, feature transfer and GRU
        context of a pair ``(B, 3, H, W)`` in [0, 255]."""
        b = left.shape[0]
        hgt, wid = left.shape[-2:]
        vit_in = self._mono_inputs(left, right)
        depth_mono, mono_l, mono_r = self.mono(vit_in[:b], vit_in[b:])
        depth_mono = F.interpolate(depth_mono, size=(hgt // 2, wid // 2), mode="bilinear", align_corners=False)
        # The square mono features are resampled to each level's true aspect ratio.
        levels = [(hgt // 4, wid // 4), (hgt // 8, wid // 8), (hgt // 16, wid // 16)]
        mono_feats = [F.interpolate(torch.cat((l, r), 0), size=s, mode="bilinear", align_corners=False)
                      for l, r, s in zip(mono_l[:3], mono_r[:3], levels)]
        monos = [F.interpolate(depth_mono, size=s, mode="bilinear", align_corners=False) for s in levels[::-1]]

        feats = self.feature_transfer(mono_feats)  # [f4, f8, f16] for both views
        s2 = self.stem2(torch.cat((normalize_image(left), normalize_image(right)), 0))
        s4 = self.stem4(s2)
        s8 = self.stem8(s4)
        s16 = self.stem16(s8)
        ctx = self.context_transfer([f[:b] for f in mono_feats], s4[:b], s8[:b], s16[:b])
        net, context = self.context_split(ctx)
        return RTEncoded(depth_mono, monos, feats, [s16, s8, s4], s2[:b], net, context)

    def _stage_volume(self, i: int, enc: RTEncoded, max_disp: int, disp: Optional[torch.Tensor]
                      ) -> Tuple[StereoGeometry, torch.Tensor]:
        """Stage ``i`` (0: 1/16, 1: 1/8, 2: 1/4): matching descriptors, the cost volume (global over
        ``max_disp / 16`` disparities at 1/16; at 1/8 and 1/4 local around ``disp (B, 1, h, w)``, the
        previous stage's estimate upsampled), its aggregation ``(B, 8, D, h, w)`` and the stage's lookup
        geometry."""
        b = enc.stem2.shape[0]
        feat = torch.cat((enc.feats[2 - i], enc.stems[i]), 1)
        feat_l, feat_r = feat[:b], feat[b:]
        match = self.match_desc(self.match_convs[i](feat))
        match_l, match_r = match[:b], match[b:]
        if i == 0:
            volume = build_gwc_volume(match_l, match_r, max_disp // 16, 8)
        else:
            samples = local_disparity_samples(disp, LOCAL_SAMPLES[i - 1], LOCAL_INTERVALS[i - 1])
            volume = build_local_gwc_volume(match_l, match_r, samples, 8)
        volume = self.volume_atts[i](self.volume_stem(volume), feat_l)
        geo_volume = self.aggregations[i](volume)
        geo_fn = GeometryEncodingVolume(
            match_l.float(), match_r.float(), geo_volume.float(), num_levels=1,
            radius=self.config.corr_radius[i], padding_mode="border",
            fixed_center=None if i == 0 else LOCAL_SAMPLES[i - 1] // 2)
        h, w = match_l.shape[-2:]
        coords = coords_grid(b, h, w, match_l.device)
        return StereoGeometry(self, geo_fn, coords, feat_l, feat_r, enc.stem2), geo_volume

    def _initial_disparity(self, geo_volume: torch.Tensor, max_disp: int, init_disp: Optional[torch.Tensor],
                           test_mode: bool, return_confidence: bool
                           ) -> Tuple[torch.Tensor, Optional[torch.Tensor], Optional[torch.Tensor]]:
        """The 1/16 stage's start ``(B, 1, h, w)``, the 1/16 volume's regression (``None`` when a warm
        start in test mode makes it unused) and its distribution ``(B, D, h, w)`` for the confidence."""
        regressed = vol_prob = None
        if init_disp is None or not test_mode or return_confidence:
            prob = F.softmax(self.classifier(geo_volume).squeeze(1).float(), dim=1)
            regressed = disparity_regression(prob, max_disp // 16)
            if return_confidence:
                vol_prob = prob
        disp = regressed if init_disp is None else downsample_disparity(init_disp, 16)
        return disp, regressed, vol_prob

    def _update(self, st: RTRefinement, i: int, last: bool) -> None:
        """One GRU update of stage ``i`` on ``st``: the monocular map aligned to the estimate, then the
        stage's GRU (``last``: the mutual SGA + MGR step) and, where this update's prediction is kept
        (training; test mode: the last), the full-resolution disparity."""
        geometry = st.geometry
        disp = st.disp.detach()
        geo = geometry.lookup(disp)
        mono = geometry.align(st.mono, disp)
        if not last:
            st.net, mask_feat, delta = self.gru_stages[i](i, st.net, st.context, disp, mono, geo)
        else:
            st.net, mask_feat, delta, st.net_mono, mono, mask_mono = self.mutual_step(
                geometry, disp, mono, st.net, st.net_mono, st.context, geo, update_coarse=False)
            st.mono_up = geometry.upsample(mono, mask_mono)
            st.preds.append(st.mono_up)
        disp = disp + delta
        st.disp, st.mono, st.mask_feat = disp, mono, mask_feat
        if st.test_mode and not last:
            return
        if i < 2:
            st.disp_up = F.interpolate(disp * (2 ** (4 - i)), size=st.size, mode="bilinear", align_corners=True)
        else:
            st.disp_up = geometry.upsample(disp, mask_feat)
        st.preds.append(st.disp_up)

    def _upsample2(self, i: int, disp: torch.Tensor, mask_feat: torch.Tensor, stem_next: torch.Tensor) -> torch.Tensor:
        """Stage ``i``'s disparity ``(B, 1, h, w)`` to the next level ``(B, 1, 2h, 2w)`` (pixels of that
        level) by convex upsampling from its mask features and the next level's left stem."""
        weights = F.softmax(self.stage_up_head[i](self.stage_up[i](mask_feat, stem_next)).float(), 1)
        return context_upsample(disp * 2.0, weights, factor=2)
