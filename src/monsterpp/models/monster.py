"""MonSter++ (accuracy model): monocular branch, IGEV-style stereo branch, mutual refinement."""

from __future__ import annotations

from typing import List, Optional, Tuple, Union

import torch
import torch.nn as nn
import torch.nn.functional as F

from ..config import MonsterConfig
from ..layers import ConvNormAct, freeze_batchnorm, FeatureAttention
from ..mono import MonoBranch, align_scale_shift
from ..refine import DualMotionEncoder, MotionEncoder, MultiLevelUpdateBlock, ResidualRefinement, disp_warp
from ..volume import GeometryEncodingVolume, Hourglass, build_gwc_volume, disparity_regression
from .common import (ContextTransfer, ConvexUpsampler, FeatureTransfer, StereoOutput, check_confidence_call,
                     context_upsample, normalize_image, resolve_call, stem)
from .confidence import stereo_confidence

# Number of final iterations that run the mutual (SGA + MGR) refinement; the global alignment
# happens at the first of them. Official schedule: the first ``iters - 7`` iterations are
# stereo-only (``MonsterConfig.mutual_iters`` changes the 7 for the small models).
N_MUTUAL_ITERS = 7


def schedule(iters: int, mutual: int = N_MUTUAL_ITERS) -> Tuple[int, Optional[int]]:
    """``(number of stereo-only iterations, iteration index of the global alignment or None)``.

    Follows the official loop exactly: with fewer than ``mutual`` iterations every iteration is
    mutual and the alignment never runs (the monocular map enters the refinement unaligned).
    """
    n_stereo = max(iters - mutual, 0)
    return n_stereo, (iters - mutual if iters >= mutual else None)


class MonSter(nn.Module):
    """MonSter++ stereo model.

    ``forward(left, right, iters=None, test_mode=True, max_disp=None, return_confidence=False)``:
    ``left``/``right`` are ``(B, 3, H, W)`` float RGB in [0, 255] with H and W multiples of 32.
    In test mode it returns the disparity ``(B, 1, H, W)``; otherwise a :class:`StereoOutput`
    with every intermediate prediction for the loss.

    ``return_confidence=True`` (test mode only) returns ``(disp, confidence)``, both
    ``(B, 1, H, W)``, confidence in [0, 1], higher = more reliable: the mass of the initial
    (1/4-resolution) volume distribution within one hypothesis (+-4 px) of the final disparity,
    times ``exp(-|disp - disp_mono| / 2 px)`` with ``disp_mono`` the aligned, mutually refined
    monocular disparity of the last iteration (:mod:`monsterpp.models.confidence`). The
    disparity is the same as without it.
    """

    def __init__(self, config: MonsterConfig) -> None:
        super().__init__()
        if config.variant != "monster":
            raise ValueError("MonSter needs a config with variant='monster'")
        self.config = config
        hd = config.hidden_dims
        self.mono = MonoBranch(config.encoder)
        feat = self.mono.features
        # The frozen Depth Anything V2 encoder and depth head keep their pretrained behaviour;
        # the feature head is trained with the stereo network.
        self.mono.encoder.requires_grad_(False)
        self.mono.depth_head.requires_grad_(False)

        sd, fd = config.stem_dims, config.feat_dims
        match_dim = fd[0] + sd[1]  # the 1/4 matching descriptor: transferred features + stem
        self.stem2 = stem(3, sd[0])
        self.stem4 = stem(sd[0], sd[1])
        self.stem8 = stem(sd[1], sd[2])
        self.stem16 = stem(sd[2], sd[3])
        self.feature_transfer = FeatureTransfer(feat, levels=4, dims=fd)
        self.context_transfer = ContextTransfer(feat, (hd[0],) * 3, stem_dims=sd[1:])
        self.context_zqr = nn.ModuleList(nn.Conv2d(hd[0], hd[i] * 3, 3, padding=1) for i in range(config.n_gru_layers))

        self.match = nn.Sequential(ConvNormAct(match_dim, match_dim, kernel_size=3, padding=1, norm="instance"),
                                   nn.Conv2d(match_dim, match_dim, 1))
        self.volume_stem = ConvNormAct(8, 8, kernel_size=3, padding=1, is_3d=True)
        self.volume_att = FeatureAttention(8, match_dim)
        self.aggregation = Hourglass(8, feat_channels=fd[1:])
        self.classifier = nn.Conv3d(8, 1, 3, 1, 1, bias=False)

        self.init_mask = nn.Sequential(
            ConvNormAct(match_dim, 24, kernel_size=3, padding=1, norm="instance"),
            nn.Conv2d(24, 24, 3, 1, 1, bias=False), nn.InstanceNorm2d(24), nn.ReLU(),
        )
        self.init_upsampler = ConvexUpsampler(24, norm="instance", skip_channels=sd[0])
        self.upsampler = ConvexUpsampler(32, norm="batch", skip_channels=sd[0])

        radius = config.corr_radius[0]
        geo_dim = config.corr_levels * (2 * radius + 1) * (8 + 1)
        md, mw, head = config.motion_dim, config.motion_dim // 2, config.head_dim
        self.gru_stereo = MultiLevelUpdateBlock(MotionEncoder(geo_dim, md, width=mw), hd, config.n_gru_layers, head)
        # MGR refines the stereo disparity, SGA the monocular one; same design, own weights.
        self.gru_mgr = MultiLevelUpdateBlock(DualMotionEncoder(geo_dim, match_dim, md, width=mw), hd,
                                             config.n_gru_layers, head)
        self.gru_sga = MultiLevelUpdateBlock(DualMotionEncoder(geo_dim, match_dim, md, width=mw), hd,
                                             config.n_gru_layers, head)
        self.refinement = ResidualRefinement(config.refine_dim)

    def freeze_bn(self, mode: str = "official") -> None:
        """BatchNorm in eval mode as the official fine-tuning recipes do (2-D only; see
        :func:`monsterpp.layers.freeze_batchnorm`)."""
        freeze_batchnorm(self, mode)

    def forward(
        self,
        left: torch.Tensor,
        right: torch.Tensor,
        iters: Optional[int] = None,
        test_mode: bool = True,
        max_disp: Optional[int] = None,
        return_confidence: bool = False,
    ) -> Union[torch.Tensor, Tuple[torch.Tensor, torch.Tensor], StereoOutput]:
        check_confidence_call(return_confidence, test_mode)
        # The 1/32 feature level needs at least 2x2 pixels (instance norm over one pixel is undefined).
        iters, max_disp = resolve_call(self.config, left, right, iters, max_disp, min_size=64)
        d4 = max_disp // 4

        image1 = normalize_image(left)
        image2 = normalize_image(right)
        depth_mono, mono_left, mono_right = self.mono(image1, image2)
        depth_mono = F.interpolate(depth_mono, size=image1.shape[-2:], mode="bilinear", align_corners=False)
        h4, w4 = depth_mono.shape[-2] // 4, depth_mono.shape[-1] // 4
        disp_mono = F.interpolate(depth_mono, size=(h4, w4), mode="bilinear", align_corners=False)

        # Shared stems on both views in one batch (identical per-sample results, fewer launches).
        b = left.shape[0]
        s2 = self.stem2(torch.cat((image1, image2), 0))
        s4 = self.stem4(s2)
        stem2_l, stem4_l, stem4_r = s2[:b], s4[:b], s4[b:]
        stem8_l = self.stem8(stem4_l)
        stem16_l = self.stem16(stem8_l)

        feats = self.feature_transfer([torch.cat((l, r), 0) for l, r in zip(mono_left, mono_right)])
        feats_l = [f[:b] for f in feats]
        feats_r = [f[b:] for f in feats]
        feats_l[0] = torch.cat((feats_l[0], stem4_l), 1)
        feats_r[0] = torch.cat((feats_r[0], stem4_r), 1)

        match = self.match(torch.cat((feats_l[0], feats_r[0]), 0))
        match_l, match_r = match[:b], match[b:]
        volume = build_gwc_volume(match_l, match_r, d4, 8)
        volume = self.volume_att(self.volume_stem(volume), feats_l[0])
        geo_volume = self.aggregation(volume, feats_l)
        prob = F.softmax(self.classifier(geo_volume).squeeze(1), dim=1)
        init_disp = disparity_regression(prob, d4)
        vol_prob = prob if return_confidence else None  # only kept when asked for (D x H/4 x W/4 floats)
        del prob, volume

        ctx = self.context_transfer(mono_left, stem4_l, stem8_l, stem16_l)
        net = [torch.tanh(c) for c in ctx]
        context = [list(conv(F.relu(c)).chunk(3, dim=1)) for c, conv in zip(ctx, self.context_zqr)]
        net_mono = list(net)

        geo_fn = GeometryEncodingVolume(match_l.float(), match_r.float(), geo_volume.float(),
                                        num_levels=self.config.corr_levels, radius=self.config.corr_radius[0])
        coords = torch.arange(w4, device=left.device, dtype=torch.float32).reshape(1, 1, w4, 1).expand(b, h4, w4, 1)

        n_stereo, align_at = schedule(iters, self.config.mutual_iters)
        disp = init_disp
        disp_preds: List[torch.Tensor] = []
        disp_up = disp_mono_up = None
        for itr in range(iters):
            disp = disp.detach()
            if itr >= 1:
                disp_mono = disp_mono.detach()
            geo = geo_fn(disp, coords)
            last = itr == iters - 1
            if itr < n_stereo:
                net, mask_feat, delta = self.gru_stereo(net, context, disp, geo)
            else:
                if itr == align_at:
                    disp_mono = align_scale_shift(disp_mono, disp)
                flaw_mono = disp_warp(feats_r[0], disp_mono) - feats_l[0]
                flaw_stereo = disp_warp(feats_r[0], disp) - feats_l[0]
                geo_mono = geo_fn(disp_mono, coords)
                net, mask_feat, delta = self.gru_mgr(net, context, (disp, geo, flaw_stereo),
                                                     (disp_mono, geo_mono, flaw_mono))
                net_mono, mask_mono, delta_mono = self.gru_sga(net_mono, context, (disp_mono, geo_mono, flaw_mono),
                                                               (disp, geo, flaw_stereo))
                disp_mono = disp_mono + delta_mono
                if not test_mode or last:
                    disp_mono_up = self.upsampler(disp_mono, mask_mono, stem2_l)
                    disp_preds.append(disp_mono_up)
            disp = disp + delta
            if test_mode and not last:
                continue
            disp_up = self.upsampler(disp, mask_feat, stem2_l)
            if last:
                # Official output: disp + leaky_relu(disp + residual) (see ResidualRefinement).
                disp_up = disp_up + self.refinement(disp_mono_up, disp_up, image1, image2)
            disp_preds.append(disp_up)

        if test_mode:
            if return_confidence:
                return disp_up, stereo_confidence(vol_prob, disp_up, disp_mono_up, scale=4)
            return disp_up
        weights = self.init_upsampler.weights(self.init_mask(feats_l[0]), stem2_l)
        init_up = context_upsample(init_disp * 4.0, weights.float())
        return StereoOutput(disp=disp_up, init_disp=init_up, disp_preds=disp_preds, depth_mono=depth_mono)
