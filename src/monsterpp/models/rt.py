"""RT-MonSter++ (real-time model): the same parts run coarse to fine over 1/16, 1/8, 1/4.

A full group-wise volume at 1/16 gives the initial disparity; at 1/8 and 1/4 small local
volumes are built around the upsampled previous estimate. The monocular disparity is aligned to
the stereo estimate at every iteration of every stage and conditions each GRU update; the mutual
(SGA + MGR) step runs once, at the last 1/4 iteration. There is no final residual refinement.
"""

from __future__ import annotations

import warnings
from collections import OrderedDict
from typing import List, Optional, Tuple, Union

import torch
import torch.nn as nn
import torch.nn.functional as F

from ..config import MonsterConfig
from ..errors import InputError
from ..layers import ConvNormAct, freeze_batchnorm, FeatureAttention, UpConcat
from ..layers.blocks import Conv3d
from ..mono import MonoBranch, align_scale_shift
from ..refine import CoarseToFineUpdateBlock, DualMotionEncoder, MultiLevelUpdateBlock, disp_warp
from ..volume import (GeometryEncodingVolume, build_gwc_volume, build_local_gwc_volume, disparity_regression,
                      local_disparity_samples)
from .common import (ContextTransfer, ConvexUpsampler, FeatureTransfer, StereoOutput, check_confidence_call,
                     check_init_disp, context_upsample, downsample_disparity, normalize_image, resolve_call, stem)
from .confidence import stereo_confidence

# Local volumes at 1/8 and 1/4: number of hypotheses and their spacing (pixels of that level).
LOCAL_SAMPLES = (15, 13)
LOCAL_INTERVALS = (2.0, 1.0)
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def rt_schedule(iters: int, test_mode: bool = False) -> Tuple[int, int, int]:
    """GRU iterations at (1/16, 1/8, 1/4), as the official model runs them.

    Training: ``(iters // 4, iters // 4, iters // 2)``. Inference: always ``(1, 1, 2)``, the
    schedule the released real-time checkpoints are evaluated with, whatever ``iters`` is (the
    official model ignores it there; so does this one, with a warning).
    """
    if test_mode:
        if iters != 4:
            warnings.warn(f"RT-MonSter++ runs its fixed (1, 1, 2) inference schedule; iters={iters} "
                          "only changes training-mode (test_mode=False) forwards", stacklevel=3)
        return 1, 1, 2
    if iters < 4:
        raise InputError(f"RT-MonSter++ needs iters >= 4 (one update per coarse stage), got {iters}")
    return iters // 4, iters // 4, iters // 2


class RTMonSter(nn.Module):
    """RT-MonSter++. Same call contract as :class:`~monsterpp.models.MonSter`.

    ``init_disp`` (``(B, 1, H, W)``, full-resolution pixels) replaces the 1/16 volume's regression
    as the starting estimate of the 1/16 stage (area-averaged to 1/16, divided by 16); the 1/16
    volume is still built for the lookup. ``StereoOutput.init_disp`` stays the regression.

    With ``return_confidence=True`` the volume term reads the full 1/16-resolution volume (the
    only one with a distribution over all disparities; +-1 hypothesis is +-16 px) and the
    agreement term compares with the monocular disparity after the final mutual step.
    """

    def __init__(self, config: MonsterConfig) -> None:
        super().__init__()
        if config.variant != "rt":
            raise ValueError("RTMonSter needs a config with variant='rt'")
        if len(config.corr_radius) != 3:
            raise ValueError("RT-MonSter++ needs one lookup radius per stage (corr_radius of length 3)")
        self.config = config
        h16, h8, h4 = config.hidden_dims
        self.mono = MonoBranch(config.encoder)
        feat = self.mono.features
        self.mono.encoder.requires_grad_(False)
        self.mono.depth_head.requires_grad_(False)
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

        # Layers the official model constructs but never runs; kept so released checkpoints load
        # strictly and convert back losslessly.
        self.unused = nn.Module()
        self.unused.spx = nn.Sequential(nn.ConvTranspose2d(64, 9, kernel_size=4, stride=2, padding=1))
        self.unused.spx_2 = UpConcat(24, 32, deconv=True, norm="instance")
        self.unused.spx_4 = nn.Sequential(ConvNormAct(96, 24, kernel_size=3, padding=1, norm="instance"),
                                          nn.Conv2d(24, 24, 3, 1, 1, bias=False), nn.InstanceNorm2d(24), nn.ReLU())
        self.unused.spx_16 = nn.Sequential(ConvNormAct(192, 96, kernel_size=3, padding=1, norm="instance"),
                                           nn.Conv2d(96, 96, 3, 1, 1, bias=False), nn.InstanceNorm2d(96), nn.ReLU())

    def freeze_bn(self, mode: str = "official") -> None:
        """BatchNorm in eval mode as the official fine-tuning recipes do (2-D only; see
        :func:`monsterpp.layers.freeze_batchnorm`)."""
        freeze_batchnorm(self, mode)

    def _mono_inputs(self, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        """Both views at half resolution, ImageNet-normalised, ``(2B, 3, W/2, W/2)``.

        Fidelity note: the official model resizes to a *square* of side W/2 (both sides from the
        width) with corners aligned; the released weights were trained with that distortion.
        """
        w = left.shape[-1]
        x = F.interpolate(torch.cat((left, right), 0), size=(w // 2, w // 2), mode="bilinear", align_corners=True)
        return ((x / 255.0) - self.pixel_mean) / self.pixel_std

    def _upsample2(self, i: int, disp: torch.Tensor, mask_feat: torch.Tensor, stem_next: torch.Tensor) -> torch.Tensor:
        weights = F.softmax(self.stage_up_head[i](self.stage_up[i](mask_feat, stem_next)).float(), 1)
        return context_upsample(disp * 2.0, weights, factor=2)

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
        check_init_disp(init_disp, left)
        n_iters = rt_schedule(iters, test_mode)
        hgt, wid = left.shape[-2:]
        b = left.shape[0]
        size = (hgt, wid)

        vit_in = self._mono_inputs(left, right)
        depth_mono, mono_l, mono_r = self.mono(vit_in[:b], vit_in[b:])
        depth_mono = F.interpolate(depth_mono, size=(hgt // 2, wid // 2), mode="bilinear", align_corners=False)
        # The square mono features are resampled to each level's true aspect ratio.
        levels = [(hgt // 4, wid // 4), (hgt // 8, wid // 8), (hgt // 16, wid // 16)]
        mono_feats = [F.interpolate(torch.cat((l, r), 0), size=s, mode="bilinear", align_corners=False)
                      for l, r, s in zip(mono_l[:3], mono_r[:3], levels)]
        mono_l = [f[:b] for f in mono_feats]
        monos = [F.interpolate(depth_mono, size=s, mode="bilinear", align_corners=False) for s in levels[::-1]]

        image1 = normalize_image(left)
        image2 = normalize_image(right)
        feats = self.feature_transfer(mono_feats)  # [f4, f8, f16] for both views
        s2 = self.stem2(torch.cat((image1, image2), 0))
        s4 = self.stem4(s2)
        s8 = self.stem8(s4)
        s16 = self.stem16(s8)
        stems = [s16, s8, s4]  # per stage, both views
        stem2_l = s2[:b]

        ctx = self.context_transfer(mono_l, s4[:b], s8[:b], s16[:b])
        net = [torch.tanh(c) for c in ctx]
        context = [list(conv(F.relu(c)).chunk(3, dim=1)) for c, conv in zip(ctx, self.context_zqr)]
        net_mono = list(net)

        disp_preds: List[torch.Tensor] = []
        disp_next = regressed = disp_up = mono_up = vol_prob = None
        for i in range(3):
            feat = torch.cat((feats[2 - i], stems[i]), 1)
            feat_l, feat_r = feat[:b], feat[b:]
            match = self.match_desc(self.match_convs[i](feat))
            match_l, match_r = match[:b], match[b:]
            if i == 0:
                d16 = max_disp // 16
                volume = build_gwc_volume(match_l, match_r, d16, 8)
            else:
                samples = local_disparity_samples(disp_next, LOCAL_SAMPLES[i - 1], LOCAL_INTERVALS[i - 1])
                volume = build_local_gwc_volume(match_l, match_r, samples, 8)
            volume = self.volume_atts[i](self.volume_stem(volume), feat_l)
            geo_volume = self.aggregations[i](volume)
            if i == 0:
                if init_disp is None or not test_mode or return_confidence:
                    prob = F.softmax(self.classifier(geo_volume).squeeze(1).float(), dim=1)
                    regressed = disparity_regression(prob, d16)
                    if return_confidence:
                        vol_prob = prob
                disp = regressed if init_disp is None else downsample_disparity(init_disp, 16)
            else:
                disp = disp_next
            geo_fn = GeometryEncodingVolume(
                match_l.float(), match_r.float(), geo_volume.float(), num_levels=1,
                radius=self.config.corr_radius[i], padding_mode="border",
                fixed_center=None if i == 0 else LOCAL_SAMPLES[i - 1] // 2)
            h, w = match_l.shape[-2:]
            coords = torch.arange(w, device=left.device, dtype=torch.float32).reshape(1, 1, w, 1).expand(b, h, w, 1)

            for itr in range(n_iters[i]):
                disp = disp.detach()
                geo = geo_fn(disp, coords)
                monos[i] = align_scale_shift(monos[i], disp)
                # The mutual (SGA + MGR) step is the last 1/4 iteration, the one test mode returns.
                last = i == 2 and itr == n_iters[2] - 1
                if not last:
                    net, mask_feat, delta = self.gru_stages[i](i, net, context, disp, monos[i], geo)
                else:
                    flaw_mono = disp_warp(feat_r, monos[i]) - feat_l
                    flaw_stereo = disp_warp(feat_r, disp) - feat_l
                    geo_mono = geo_fn(monos[i], coords)
                    net, mask_feat, delta = self.gru_mgr(net, context, (disp, geo, flaw_stereo),
                                                         (monos[i], geo_mono, flaw_mono), update_coarse=False)
                    net_mono, mask_mono, delta_mono = self.gru_sga(net_mono, context, (monos[i], geo_mono, flaw_mono),
                                                                   (disp, geo, flaw_stereo), update_coarse=False)
                    monos[i] = monos[i] + delta_mono
                    mono_up = self.upsampler(monos[i], mask_mono, stem2_l)
                    disp_preds.append(mono_up)
                disp = disp + delta
                if test_mode and not last:
                    continue
                if i < 2:
                    disp_up = F.interpolate(disp * (2 ** (4 - i)), size=size, mode="bilinear", align_corners=True)
                else:
                    disp_up = self.upsampler(disp, mask_feat, stem2_l)
                disp_preds.append(disp_up)
            if i < 2:
                disp_next = self._upsample2(i, disp, mask_feat, stems[i + 1][:b])

        if test_mode:
            if return_confidence:
                return disp_up, stereo_confidence(vol_prob, disp_up, mono_up, scale=16)
            return disp_up
        init_up = F.interpolate(regressed * 16, size=size, mode="bilinear", align_corners=True)
        return StereoOutput(disp=disp_up, init_disp=init_up, disp_preds=disp_preds, depth_mono=depth_mono)
