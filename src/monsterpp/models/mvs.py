"""MonSter++ for multi-view stereo: the accuracy model's parts over a plane-sweep variance volume.

The paper's third model (Sec. "Multi-view stereo"): posed, unrectified views; the source views'
features are warped into the reference view by the homography of fronto-parallel planes spaced
uniformly in log depth, and MVSNet's variance over the views replaces the stereo model's
group-wise correlation. Everything else is the stereo model's network (:class:`AccuracyParts`):
the same Depth Anything V2 branch, stems, feature transfer, context, 3-D hourglass, geometry
lookup, GRUs, SGA/MGR mutual refinement, convex upsampling and final refinement.

Parameterisation (why the iterate is the *hypothesis index*): the geometry lookup reads the
volume along its hypothesis axis, so the natural iterate is the continuous index
``k = (D - 1) * ln(d / d_min) / ln(d_max / d_min)`` -- exactly the role disparity plays in stereo
(stereo disparity at 1/4 resolution *is* the index of the stereo volume). It is log depth in
units of one hypothesis bin, so the GRU steps are relative depth changes and near and far
surfaces get the same resolution. The monocular branch predicts relative *inverse* depth, which is
affine in inverse depth, not in ``k``: the global alignment therefore fits scale and shift against
the normalised inverse depth ``d_min / d`` of the current estimate and converts the aligned map back
to index units. See docs/fidelity.md ("Multi-view stereo") for every choice.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import List, Optional, Tuple, Union

import torch
import torch.nn.functional as F

from monsterpp.core.errors import InputError
from ..mono import align_scale_shift
from ..volume import (GeometryEncodingVolume, disparity_regression, fill_unseen, hypothesis_mass,
                      log_depth_hypotheses, plane_sweep_variance, relative_pose, scale_intrinsics, warp_residual)
from ..volume.homography import check_mvs_inputs
from .base import AccuracyParts, Encoded, Refinement
from .common import context_upsample, normalize_image

__all__ = ["MonSterMVS", "MVSOutput", "MVSGeometry", "MVSRefinement", "check_mvs_inputs", "CONFIDENCE_RADIUS"]

#: Half-width (in hypothesis bins) of the window whose initial-volume probability mass is the confidence.
CONFIDENCE_RADIUS = 2.0
#: Planes swept at a time when building the variance volume (bounds the forward's peak memory).
SWEEP_CHUNK = 16


@dataclass
class MVSOutput:
    """Training-mode outputs; depths are ``(B, 1, H, W)`` metric depth of the reference view.

    * ``depth``: final prediction (same as the last entry of ``depth_preds``).
    * ``init_depth``: the aggregated volume's regression (soft-argmax over the hypotheses), upsampled.
    * ``depth_preds``: every intermediate prediction, in the stereo model's order: the stereo-only
      iterations, then a (monocular, matching) pair per mutual iteration.
    * ``depth_mono``: the monocular branch's relative inverse depth before alignment (not metric).
    """

    depth: torch.Tensor
    init_depth: torch.Tensor
    depth_preds: List[torch.Tensor] = field(default_factory=list)
    depth_mono: Optional[torch.Tensor] = None


class MVSGeometry:
    """The refinement loop's view of posed views: the iterate is the continuous depth-hypothesis
    index ``k`` at 1/4 resolution (0 at ``d_min``, ``D - 1`` at ``d_max``, linear in log depth).
    See :class:`~monsterpp.models.parts.IterationGeometry`.

    ``feat_ref (B, C, h, w)``, ``feat_src (B, S, C, h, w)``: the 1/4 features warped for the
    "flaw" residuals; ``K4``: ``(B, N, 3, 3)`` intrinsics of the 1/4 maps, ``K``: of the images;
    ``rel``: ``(B, S, 4, 4)`` reference-to-source transforms; ``depth_range (B, 2)``.
    """

    def __init__(self, model: "MonSterMVS", geo_fn: GeometryEncodingVolume, feat_ref: torch.Tensor,
                 feat_src: torch.Tensor, K4: torch.Tensor, K: torch.Tensor, rel: torch.Tensor,
                 depth_range: torch.Tensor, num_depths: int, stem2: torch.Tensor, image_ref: torch.Tensor,
                 image_src: torch.Tensor) -> None:
        self.model, self.geo_fn = model, geo_fn
        self.feat_ref, self.feat_src, self.K4, self.K = feat_ref, feat_src, K4, K
        self.eye = torch.eye(4, device=rel.device, dtype=rel.dtype).expand(rel.shape[0], 4, 4)
        self.rel, self.stem2, self.image_ref, self.image_src = rel, stem2, image_ref, image_src
        self.num_depths = num_depths
        lo, hi = depth_range[:, 0].view(-1, 1, 1, 1), depth_range[:, 1].view(-1, 1, 1, 1)
        self.log_lo = lo.log()
        self.bin = (hi.log() - self.log_lo) / (num_depths - 1)       # ln-depth per hypothesis, (B, 1, 1, 1)
        self.q_min = 0.5 * lo / hi                                     # normalised inverse depth of 2 d_max

    def depth(self, index: torch.Tensor) -> torch.Tensor:
        """Metric depth of an index map. Indices are clamped to ``[-2(D-1), 3(D-1)]`` (depths within
        a factor ``(d_max/d_min)^2`` beyond the range) so that a wild estimate cannot overflow."""
        n = float(self.num_depths - 1)
        return torch.exp(self.log_lo + index.clamp(-2.0 * n, 3.0 * n) * self.bin)

    def lookup(self, index: torch.Tensor) -> torch.Tensor:
        return self.geo_fn(index)

    def align(self, mono: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
        # The monocular map is affine in inverse depth: fit it to the current estimate's normalised
        # inverse depth d_min / d = exp(-k * bin) (in (0, 1] inside the range, scale-free), then map
        # the fit back to index units, clamped to depths in [d_min / 2, 2 d_max].
        inv = torch.exp(-index * self.bin)
        q = align_scale_shift(mono, inv)
        q = torch.minimum(torch.maximum(q, self.q_min), torch.full_like(q, 2.0))
        return -q.log() / self.bin

    def flaw(self, index: torch.Tensor) -> torch.Tensor:
        k4 = self.K4
        return warp_residual(self.feat_ref, self.feat_src, k4[:, 0], k4[:, 1:], self.eye, self.rel, self.depth(index))

    def upsample(self, index: torch.Tensor, mask_feat: torch.Tensor) -> torch.Tensor:
        # An index does not change with resolution (no x4 as for disparities).
        return context_upsample(index, self.model.upsampler.weights(mask_feat, self.stem2))

    def release(self) -> None:
        self.geo_fn = self.feat_ref = self.feat_src = None

    def finish(self, mono_up: torch.Tensor, index_up: torch.Tensor) -> torch.Tensor:
        k = self.K
        flaw_mono = warp_residual(self.image_ref, self.image_src, k[:, 0], k[:, 1:], self.eye, self.rel,
                                  self.depth(mono_up))
        flaw = warp_residual(self.image_ref, self.image_src, k[:, 0], k[:, 1:], self.eye, self.rel,
                             self.depth(index_up))
        # leaky_relu(index + residual): a residual correction (without the stereo model's second
        # addition of the input, an official quirk that only released stereo weights need).
        return self.model.refinement.from_flaws(mono_up, index_up, self.image_ref, flaw_mono, flaw)


@dataclass
class MVSRefinement(Refinement):
    """:class:`~monsterpp.models.base.Refinement` of posed views, with what :meth:`MonSterMVS.finish` needs:
    the prior's relative inverse depth ``depth_mono (B, 1, H, W)``, the initial volume's distribution
    ``prob (B, D, h, w)`` (only for the confidence), the initial index ``(B, 1, h, w)``, the encodings
    (training only), whether the confidence was asked for and the image size ``(H, W)``."""

    depth_mono: Optional[torch.Tensor] = None
    prob: Optional[torch.Tensor] = None
    init_index: Optional[torch.Tensor] = None
    enc: Optional[Encoded] = None
    return_confidence: bool = False
    size: Tuple[int, int] = (0, 0)


class MonSterMVS(AccuracyParts):
    """MonSter++ multi-view stereo model (config variant ``"mvs"``).

    ``forward(images, intrinsics, poses, depth_range, iters=None, test_mode=True, return_confidence=False)``:

    * ``images (B, N, 3, H, W)``: float RGB in [0, 255]; view 0 is the reference; N >= 2; H and W
      multiples of 32 (at least 64).
    * ``intrinsics (B, N, 3, 3)``: pinhole K of each view at this H x W (integer pixel centres).
    * ``poses (B, N, 4, 4)``: world-to-camera ``[R | t]`` (OpenCV axes).
    * ``depth_range (B, 2)``: positive ``(d_min, d_max)`` in the poses' units; the
      ``config.num_depths`` hypotheses span it uniformly in log depth.

    Test mode returns the reference view's metric depth ``(B, 1, H, W)`` (with
    ``return_confidence=True`` a tuple ``(depth, confidence)``, confidence ``(B, 1, H, W)`` in [0, 1]:
    the probability mass the aggregated initial volume puts within +-2 hypotheses of the final
    estimate). Train mode returns an :class:`MVSOutput` with every intermediate prediction
    (``return_confidence`` only applies to test mode).
    Bad inputs raise :class:`~monsterpp.core.errors.InputError` (see :func:`check_mvs_inputs`).

    Constructor: ``MonSterMVS(config, *, release_volumes=True, lean_inference=True, fused_gru=True)``
    (inference options, :class:`~monsterpp.models.base.AccuracyParts`).
    """

    variant = "mvs"
    task = "mvs"
    # The iterate is in hypothesis-index units, where an unaligned monocular map means nothing.
    always_align = True

    @classmethod
    def _check_config(cls, config) -> None:
        super()._check_config(config)
        if config.mono == "none" or not config.is_full():
            raise ValueError("the MVS model is the full MonSter++ (a monocular prior, feature sharing, MGR and "
                             "SGA); the module ablations are stereo-model options")

    def forward(
        self,
        images: torch.Tensor,
        intrinsics: torch.Tensor,
        poses: torch.Tensor,
        depth_range: torch.Tensor,
        iters: Optional[int] = None,
        test_mode: bool = True,
        return_confidence: bool = False,
    ) -> Union[torch.Tensor, Tuple[torch.Tensor, torch.Tensor], MVSOutput]:
        check_mvs_inputs(images, intrinsics, poses, depth_range)
        iters = self.config.iters if iters is None else int(iters)
        if iters < 1:
            raise InputError(f"iters must be >= 1, got {iters}")
        st = self.begin(images, intrinsics, poses, depth_range, test_mode=test_mode,
                        return_confidence=return_confidence)
        for kind in self.step_kinds(iters):
            self.step(st, kind)
        return self.finish(st)

    # ------------------------------------------------------------------------------ stages
    def begin(self, images: torch.Tensor, intrinsics: torch.Tensor, poses: torch.Tensor, depth_range: torch.Tensor,
              *, test_mode: bool = True, return_confidence: bool = False) -> "MVSRefinement":
        """The stages before the refinement loop: the prior, the encoders, the plane-sweep volume and its
        aggregation, the GRU context and the initial hypothesis index (the volume's regression). Inputs as
        for ``forward``. Returns the loop's state (:class:`MVSRefinement`) for :meth:`step` and
        :meth:`finish`."""
        check_mvs_inputs(images, intrinsics, poses, depth_range)
        b, n, _, h, w = images.shape
        rel, K, K4, depth_range = self._cameras(intrinsics, poses, depth_range)
        imgs = normalize_image(images.reshape(b * n, 3, h, w)).view(b, n, 3, h, w)
        image_ref = imgs[:, 0].contiguous()
        image_src = imgs[:, 1:]
        enc = self.encode(image_ref, image_src.reshape(b * (n - 1), 3, h, w))
        mono = F.interpolate(enc.depth_mono, size=enc.match_ref.shape[-2:], mode="bilinear", align_corners=False)

        volume = self._sweep(enc, K4, rel, depth_range)
        geo_volume, prob = self.aggregate(volume, enc.feats_ref)
        init_index = disparity_regression(prob, self.config.num_depths)
        net, context = self.context(enc)
        geometry = self._geometry(enc, geo_volume, volume, K4, K, rel, depth_range, image_ref, image_src)
        # The geometry object alone owns the volumes from here (see MonSter.begin).
        del geo_volume, volume
        st = MVSRefinement(depth_mono=enc.depth_mono, prob=prob if return_confidence else None,
                           init_index=init_index, enc=None if test_mode else enc,
                           return_confidence=return_confidence, size=(h, w))
        self.begin_refinement(st, geometry, init_index, mono, net, context, test_mode)
        return st

    def finish(self, st: "MVSRefinement") -> Union[torch.Tensor, Tuple[torch.Tensor, torch.Tensor], MVSOutput]:
        """The stages after the loop: the reference view's metric depth ``(B, 1, H, W)``, with the
        confidence when :meth:`begin` was asked for it; in training an :class:`MVSOutput`."""
        index_up, preds, index, _ = self.finish_refinement(st)
        geometry = st.geometry
        depth = geometry.depth(index_up)
        if st.test_mode:
            if not st.return_confidence:
                return depth
            conf = hypothesis_mass(st.prob.float(), index, CONFIDENCE_RADIUS)
            conf = F.interpolate(conf, size=st.size, mode="bilinear", align_corners=False).clamp(0.0, 1.0)
            return depth, conf
        init_up = context_upsample(st.init_index, self.init_weights(st.enc))
        return MVSOutput(depth=depth, init_depth=geometry.depth(init_up),
                         depth_preds=[geometry.depth(p) for p in preds], depth_mono=st.enc.depth_mono)

    @staticmethod
    def _cameras(intrinsics: torch.Tensor, poses: torch.Tensor, depth_range: torch.Tensor
                 ) -> Tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """Reference-to-source transforms ``(B, S, 4, 4)``, the intrinsics of the images and of the 1/4
        maps ``(B, N, 3, 3)`` and the depth range ``(B, 2)``, all float32."""
        # Relative poses in the caller's precision (float64 poses with large world coordinates
        # stay exact), then float32 for the warps.
        n = poses.shape[1]
        rel = torch.stack([relative_pose(poses[:, 0], poses[:, j]) for j in range(1, n)], 1).float()
        K = intrinsics.float()
        return rel, K, scale_intrinsics(K, 0.25), depth_range.float()

    def _sweep(self, enc: Encoded, K4: torch.Tensor, rel: torch.Tensor, depth_range: torch.Tensor) -> torch.Tensor:
        """The plane-sweep cost volume ``(B, 8, D, h, w)`` over the 1/4 matching descriptors (negated
        group-wise variance over the views, unseen cells filled)."""
        b, _, h4, w4 = enc.match_ref.shape
        eye = torch.eye(4, device=enc.match_ref.device, dtype=torch.float32).expand(b, 4, 4)
        hyp = log_depth_hypotheses(depth_range, self.config.num_depths)                 # (B, D)
        match_src = enc.match_other.view(b, rel.shape[1], -1, h4, w4)
        # float32: the variance E[f^2] - E[f]^2 cancels, which half precision (autocast) cannot afford.
        var, count = plane_sweep_variance(enc.match_ref.float(), match_src.float(), K4[:, 0], K4[:, 1:], eye, rel,
                                          hyp, 8, chunk=SWEEP_CHUNK)
        # Variance is low where the views agree; its negation reads like the stereo correlation
        # (high = match), so both volumes have the same sign convention for the shared parts.
        return -fill_unseen(var, count)

    def _geometry(self, enc: Encoded, geo_volume: torch.Tensor, volume: torch.Tensor, K4: torch.Tensor,
                  K: torch.Tensor, rel: torch.Tensor, depth_range: torch.Tensor, image_ref: torch.Tensor,
                  image_src: torch.Tensor) -> MVSGeometry:
        """The refinement's view of the posed views (:class:`MVSGeometry`)."""
        # The stereo lookup's "all-pairs correlation" part becomes the raw volume itself, read along
        # the hypothesis axis at the same index as the aggregated one.
        geo_fn = GeometryEncodingVolume.along_hypotheses(geo_volume.float(), volume.mean(1, keepdim=True).float(),
                                                         num_levels=self.config.corr_levels,
                                                         radius=self.config.corr_radius[0])
        b, _, h4, w4 = enc.match_ref.shape
        feat_src = enc.feat_other.view(b, rel.shape[1], -1, h4, w4)
        return MVSGeometry(self, geo_fn, enc.feats_ref[0], feat_src, K4, K, rel, depth_range,
                           self.config.num_depths, enc.stem2, image_ref, image_src)
