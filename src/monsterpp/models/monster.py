"""MonSter++ (accuracy model): monocular branch, IGEV-style stereo branch, mutual refinement."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Tuple, Union

import torch
import torch.nn.functional as F

from ..volume import GeometryEncodingVolume, build_gwc_volume, disparity_regression
from .base import N_MUTUAL_ITERS, AccuracyParts, Encoded, Refinement, schedule
from .common import (StereoOutput, check_confidence_call, check_init_disp, context_upsample, downsample_disparity,
                     normalize_image, resolve_call)
from .confidence import stereo_confidence
from .parts import StereoGeometry, coords_grid

__all__ = ["MonSter", "StereoGeometry", "StereoRefinement", "schedule", "N_MUTUAL_ITERS"]


@dataclass
class StereoRefinement(Refinement):
    """:class:`~monsterpp.models.base.Refinement` of a rectified pair, with what :meth:`MonSter.finish`
    needs: the prior's relative inverse depth ``depth_mono (B, 1, H, W)`` (``None`` without a prior), the
    volume's regression ``(B, 1, h, w)`` and distribution ``vol_prob (B, D, h, w)`` (each ``None`` where
    unused), the encodings (training only) and whether the confidence was asked for."""

    depth_mono: Optional[torch.Tensor] = None
    regressed: Optional[torch.Tensor] = None
    vol_prob: Optional[torch.Tensor] = None
    enc: Optional[Encoded] = None
    return_confidence: bool = False


class MonSter(AccuracyParts):
    """MonSter++ stereo model.

    ``forward(left, right, iters=None, test_mode=True, max_disp=None, init_disp=None,
    return_confidence=False)``: ``left``/``right`` are ``(B, 3, H, W)`` float RGB in [0, 255] with H
    and W multiples of 32. In test mode it returns the disparity ``(B, 1, H, W)``; otherwise a
    :class:`StereoOutput` with every intermediate prediction for the loss.

    ``init_disp`` (optional, ``(B, 1, H, W)`` in full-resolution pixels) is a warm start: it replaces
    the cost-volume regression as the iterations' starting estimate (area-averaged to 1/4, divided
    by 4). The volume is still built, because the geometry lookup of every iteration samples it; in
    test mode its regression head is skipped. ``StereoOutput.init_disp`` stays the regression, so a
    training loss keeps supervising the volume.

    ``return_confidence=True`` (test mode only) returns ``(disp, confidence)``, both
    ``(B, 1, H, W)``, confidence in [0, 1], higher = more reliable: the mass of the initial
    (1/4-resolution) volume distribution within one hypothesis (+-4 px) of the final disparity,
    times ``exp(-|disp - disp_mono| / 2 px)`` with ``disp_mono`` the aligned, mutually refined
    monocular disparity of the last iteration (:mod:`monsterpp.models.confidence`). The
    disparity is the same as without it.

    Constructor: ``MonSter(config, *, release_volumes=True, lean_inference=True, fused_gru=True)``
    (inference options, :class:`~monsterpp.models.base.AccuracyParts`).
    """

    variant = "monster"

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
        # The 1/32 feature level needs at least 2x2 pixels (instance norm over one pixel is undefined).
        iters, max_disp = resolve_call(self.config, left, right, iters, max_disp, min_size=64)
        st = self.begin(left, right, max_disp=max_disp, init_disp=init_disp, test_mode=test_mode,
                        return_confidence=return_confidence)
        for kind in self.step_kinds(iters):
            self.step(st, kind)
        return self.finish(st)

    # ------------------------------------------------------------------------------ stages
    def begin(self, left: torch.Tensor, right: torch.Tensor, *, max_disp: Optional[int] = None,
              init_disp: Optional[torch.Tensor] = None, test_mode: bool = True,
              return_confidence: bool = False) -> "StereoRefinement":
        """The stages before the refinement loop: the monocular prior, the encoders, the geometry encoding
        volume, the GRU context and the initial estimate (the volume's regression, or ``init_disp``
        area-averaged to 1/4). ``left``, ``right``, ``init_disp`` as for ``forward``. Returns the loop's
        state (:class:`StereoRefinement`) for :meth:`step` and :meth:`finish`."""
        check_confidence_call(return_confidence, test_mode)
        _, max_disp = resolve_call(self.config, left, right, None, max_disp, min_size=64)
        check_init_disp(init_disp, left)

        image1 = normalize_image(left)
        image2 = normalize_image(right)
        enc = self.encode(image1, image2)
        disp_mono = None if enc.depth_mono is None else F.interpolate(
            enc.depth_mono, size=enc.match_ref.shape[-2:], mode="bilinear", align_corners=False)
        # With a warm start in test mode the regression head is skipped (its result would be unused),
        # unless the confidence needs the volume's distribution.
        classify = init_disp is None or not test_mode or return_confidence
        geo_volume, regressed, vol_prob = self._volume(enc, max_disp // 4, classify, return_confidence)
        net, context = self.context(enc)
        geometry = self._geometry(enc, geo_volume, image1, image2)
        # From here on the geometry object is the only owner of the volumes and matching features, so
        # that its release() before the full-resolution refinement frees them (test mode; in training
        # autograd keeps them for the backward pass anyway).
        del geo_volume
        st = StereoRefinement(depth_mono=enc.depth_mono, regressed=regressed, vol_prob=vol_prob,
                              enc=None if test_mode else enc, return_confidence=return_confidence)
        start = regressed if init_disp is None else downsample_disparity(init_disp, 4)
        self.begin_refinement(st, geometry, start, disp_mono, net, context, test_mode)
        return st

    def finish(self, st: "StereoRefinement") -> Union[torch.Tensor, Tuple[torch.Tensor, torch.Tensor], StereoOutput]:
        """The stages after the loop (:meth:`finish_refinement`): the disparity ``(B, 1, H, W)``, with the
        confidence when :meth:`begin` was asked for it; in training a :class:`StereoOutput`."""
        disp_up, disp_preds, _, disp_mono_up = self.finish_refinement(st)
        if st.test_mode:
            if st.return_confidence:
                return disp_up, stereo_confidence(st.vol_prob, disp_up, disp_mono_up, scale=4)
            return disp_up
        init_up = context_upsample(st.regressed * 4.0, self.init_weights(st.enc))
        return StereoOutput(disp=disp_up, init_disp=init_up, disp_preds=disp_preds, depth_mono=st.enc.depth_mono)

    def _volume(self, enc: Encoded, d4: int, classify: bool, keep_prob: bool
                ) -> Tuple[torch.Tensor, Optional[torch.Tensor], Optional[torch.Tensor]]:
        """Group-wise correlation over ``d4`` disparities at 1/4, aggregated: the geometry encoding
        volume ``(B, 8, d4, h, w)``, the regressed disparity ``(B, 1, h, w)`` (``None`` unless ``classify``)
        and the distribution ``(B, d4, h, w)`` it came from (``None`` unless ``keep_prob``: D x h x w floats)."""
        volume = build_gwc_volume(enc.match_ref, enc.match_other, d4, 8)
        geo_volume, prob = self.aggregate(volume, enc.feats_ref, classify=classify)
        regressed = None if prob is None else disparity_regression(prob, d4)
        return geo_volume, regressed, prob if keep_prob else None

    def _geometry(self, enc: Encoded, geo_volume: torch.Tensor, image1: torch.Tensor, image2: torch.Tensor
                  ) -> StereoGeometry:
        """The refinement's view of the pair: lookups in ``geo_volume`` and the 1/4 correlation
        pyramid, flaws of the 1/4 features, upsampling with the 1/2 stem, images for the final step."""
        geo_fn = GeometryEncodingVolume(enc.match_ref.float(), enc.match_other.float(), geo_volume.float(),
                                        num_levels=self.config.corr_levels, radius=self.config.corr_radius[0])
        b, _, h4, w4 = enc.match_ref.shape
        coords = coords_grid(b, h4, w4, enc.match_ref.device)
        return StereoGeometry(self, geo_fn, coords, enc.feats_ref[0], enc.feat_other, enc.stem2, image1, image2)
