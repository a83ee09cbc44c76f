"""What every MonSter++ model is built on: the frozen monocular branch, the GRU context split, the
lookup's coordinate grid, the mutual (SGA + MGR) refinement step and the inference options.

:class:`StereoParts` is the base of the accuracy models (:class:`~monsterpp.models.base.AccuracyParts`:
stereo and MVS) and of RT-MonSter++ (:class:`~monsterpp.models.rt.RTMonSter`). A subclass builds its
own modules in :meth:`StereoParts._build` (their attribute names are the checkpoint keys) and composes
the shared steps in ``forward``. The refinement steps see the scene through an
:class:`IterationGeometry`; :class:`StereoGeometry` is the one of a rectified pair.

Inference options (constructor keywords, also :meth:`StereoParts.set_inference_options`; all default
to ``True``, the fast path; ``False`` gives the plain PyTorch path, the benchmarks' "baseline"):

* ``lean_inference``: the blocks' inference-only rewrites (in-place batch norm, oneDNN 3-D
  convolutions, the refinement's in-place blend; :func:`monsterpp.layers.blocks.lean_inference`);
* ``fused_gru``: the ConvGRUs' one z/r gate convolution (:class:`monsterpp.layers.ConvGRU`);
* ``release_volumes`` (accuracy models only): free the volumes before the full-resolution stages.
"""

from __future__ import annotations

from typing import ClassVar, Dict, List, NamedTuple, Optional, Protocol, Sequence, Tuple

import torch
import torch.nn as nn
import torch.nn.functional as F

from monsterpp.core.config import MonsterConfig
from ..layers import freeze_batchnorm
from ..layers.blocks import configure_inference
from ..mono import align_scale_shift, build_prior, prior_name
from ..refine import disp_warp

__all__ = ["StereoParts", "IterationGeometry", "StereoGeometry", "MutualStep", "coords_grid"]


def coords_grid(b: int, h: int, w: int, device: torch.device) -> torch.Tensor:
    """The x coordinate of every pixel of an ``h x w`` map, ``(b, h, w, 1)`` float32: where the
    geometry lookup samples the volumes before shifting by the disparity."""
    return torch.arange(w, device=device, dtype=torch.float32).reshape(1, 1, w, 1).expand(b, h, w, 1)


class IterationGeometry(Protocol):
    """What the refinement steps need to know about the quantity they iterate (``state`` and the
    monocular ``mono`` are ``(B, 1, h, w)`` maps in that quantity's units)."""

    def lookup(self, state: torch.Tensor) -> torch.Tensor:
        """Geometry-encoding features around ``state``: ``(B, geo_dim, h, w)``."""

    def align(self, mono: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
        """The monocular map globally aligned to ``state``, in ``state``'s units."""

    def flaw(self, state: torch.Tensor) -> torch.Tensor:
        """Feature-warping residual of the other view(s) at ``state``: ``(B, flaw_dim, h, w)``."""

    def upsample(self, state: torch.Tensor, mask_feat: torch.Tensor) -> torch.Tensor:
        """Convex upsampling to full resolution: ``(B, 1, H, W)``."""

    def finish(self, mono_up: torch.Tensor, state_up: torch.Tensor) -> torch.Tensor:
        """The final full-resolution refinement of the last estimate."""

    def release(self) -> None:
        """Drop what only ``lookup`` and ``flaw`` read (volume pyramids, matching features). The test-mode
        loop calls it once the last iteration has read them, so that the full-resolution upsampling and
        refinement, the peak of a forward pass, do not run beside the 1/4-resolution volumes."""


class StereoGeometry:
    """A rectified pair: the iterate is the left-view disparity in pixels of the lookup's level.

    ``geo_fn`` the level's :class:`~monsterpp.volume.GeometryEncodingVolume`, ``coords`` its
    :func:`coords_grid`; ``feat_left``, ``feat_right`` ``(B, C, h, w)`` the features warped for the
    flaw residual; ``stem2 (B, S, 2h, 2w)`` the upsampler's skip; ``left``, ``right`` the normalised
    images, needed only by :meth:`finish` (the accuracy model's final refinement).
    """

    def __init__(self, model: nn.Module, geo_fn, coords: torch.Tensor, feat_left: torch.Tensor,
                 feat_right: torch.Tensor, stem2: torch.Tensor, left: Optional[torch.Tensor] = None,
                 right: Optional[torch.Tensor] = None) -> None:
        self.model, self.geo_fn, self.coords = model, geo_fn, coords
        self.feat_left, self.feat_right, self.stem2 = feat_left, feat_right, stem2
        self.left, self.right = left, right

    def lookup(self, disp: torch.Tensor) -> torch.Tensor:
        return self.geo_fn(disp, self.coords)

    def align(self, mono: torch.Tensor, disp: torch.Tensor) -> torch.Tensor:
        # Relative inverse depth is affine in disparity: fit scale and shift directly.
        return align_scale_shift(mono, disp)

    def flaw(self, disp: torch.Tensor) -> torch.Tensor:
        return disp_warp(self.feat_right, disp) - self.feat_left

    def upsample(self, disp: torch.Tensor, mask_feat: torch.Tensor) -> torch.Tensor:
        return self.model.upsampler(disp, mask_feat, self.stem2)  # x4: pixels of the full resolution

    def release(self) -> None:
        self.geo_fn = self.feat_left = self.feat_right = None

    def finish(self, mono_up: torch.Tensor, disp_up: torch.Tensor) -> torch.Tensor:
        # Official output: disp + leaky_relu(disp + residual) (see ResidualRefinement).
        return disp_up + self.model.refinement(mono_up, disp_up, self.left, self.right)


class MutualStep(NamedTuple):
    """One mutual refinement step's results (``(B, C, h, w)`` hidden states per GRU level, ``(B, 32, h, w)``
    mask features, ``(B, 1, h, w)`` maps)."""

    net: List[torch.Tensor]        # MGR hidden states (matching branch)
    mask_feat: torch.Tensor        # MGR upsampling-mask features
    delta: torch.Tensor            # MGR residual of the stereo state (the caller adds it)
    net_mono: List[torch.Tensor]   # SGA hidden states (monocular branch)
    mono: torch.Tensor             # the monocular map after SGA's residual
    mask_mono: torch.Tensor        # SGA upsampling-mask features


class StereoParts(nn.Module):
    """Base of the MonSter++ models: the monocular branch (``mono``, its DINOv2 encoder and depth head
    frozen), :meth:`freeze_bn`, :meth:`context_split`, :meth:`mutual_step` and the inference options.

    Subclasses set ``variant`` and ``INFERENCE_OPTIONS``, build their modules in :meth:`_build` and
    must own ``context_zqr`` (one ``(zqr)`` conv per GRU level) and ``gru_mgr``, ``gru_sga``
    (:class:`~monsterpp.refine.MultiLevelUpdateBlock` with dual motion encoders).
    """

    variant: ClassVar[str] = ""
    #: The call contract (:mod:`monsterpp.methods`): ``"stereo"`` takes a rectified pair, ``"mvs"`` posed views.
    task: ClassVar[str] = "stereo"
    #: Whether ``forward`` takes ``return_confidence=True`` (checked by :func:`monsterpp.inference.oneshot.predict`).
    supports_confidence: ClassVar[bool] = True
    #: Whether ``begin`` keeps the prior's map of the left view at the input's size, so that the monocular
    #: output needs no second prior pass (RT-MonSter++'s prior sees a square half-width resize instead).
    keeps_prior_map: ClassVar[bool] = False
    #: Whether the iteration count may change per call (the accuracy models); RT-MonSter++ runs its fixed
    #: coarse-to-fine schedule.
    iterations_at_run_time: ClassVar[bool] = False
    #: The keyword options this model takes (module docstring); each is stored as an attribute.
    INFERENCE_OPTIONS: ClassVar[Tuple[str, ...]] = ("lean_inference", "fused_gru")

    context_zqr: nn.ModuleList
    gru_mgr: nn.Module
    gru_sga: nn.Module

    def __init__(self, config: MonsterConfig, **options: bool) -> None:
        super().__init__()
        self._check_config(config)
        self.config = config
        self.mono = None if config.mono == "none" else build_prior(prior_name(config.mono, config.encoder))
        if self.mono is not None:
            # The frozen prior keeps its pretrained behaviour; its feature head is trained with the
            # stereo network.
            self.mono.freeze()
        self._build(config)
        self.set_inference_options(**dict(dict.fromkeys(self.INFERENCE_OPTIONS, True), **options))

    @classmethod
    def _check_config(cls, config: MonsterConfig) -> None:
        """Refuse a config this model cannot be built from (``ValueError``)."""
        if config.variant != cls.variant:
            raise ValueError(f"{cls.__name__} needs a config with variant={cls.variant!r}, got {config.variant!r}")

    def _build(self, config: MonsterConfig) -> None:
        """Create every module after ``mono``, in checkpoint order."""
        raise NotImplementedError

    # ---------------------------------------------------------------------------- options
    def set_inference_options(self, **options: bool) -> None:
        """Set some of :attr:`INFERENCE_OPTIONS` (module docstring) on the model and its blocks."""
        unknown = sorted(set(options) - set(self.INFERENCE_OPTIONS))
        if unknown:
            raise TypeError(f"{type(self).__name__} has no inference option {', '.join(unknown)} "
                            f"(its options: {', '.join(self.INFERENCE_OPTIONS)})")
        for name, value in options.items():
            setattr(self, name, bool(value))
        configure_inference(self, lean=options.get("lean_inference"), fused_gru=options.get("fused_gru"))

    @classmethod
    def baseline_options(cls) -> Dict[str, bool]:
        """Every inference option off: the plain PyTorch path the benchmarks compare against."""
        return dict.fromkeys(cls.INFERENCE_OPTIONS, False)

    def freeze_bn(self, mode: str = "official") -> None:
        """BatchNorm in eval mode as the official fine-tuning recipes do (2-D only; see
        :func:`monsterpp.layers.freeze_batchnorm`)."""
        freeze_batchnorm(self, mode)

    # ------------------------------------------------------------------------------ steps
    def context_split(self, ctx: Sequence[torch.Tensor]) -> Tuple[List[torch.Tensor], List[List[torch.Tensor]]]:
        """Context maps ``[c_4, c_8, c_16]`` (``(B, C_i, h_i, w_i)``) -> the GRUs' initial hidden states
        ``tanh(c_i)`` and their gate biases ``(cz, cr, cq)`` per level (``context_zqr[i](relu(c_i))`` in
        three)."""
        net = [torch.tanh(c) for c in ctx]
        context = [list(conv(F.relu(c)).chunk(3, dim=1)) for c, conv in zip(ctx, self.context_zqr)]
        return net, context

    @staticmethod
    def guidance(geometry: IterationGeometry, state: torch.Tensor, mono: torch.Tensor, geo: torch.Tensor
                 ) -> Tuple[Tuple[torch.Tensor, ...], Tuple[torch.Tensor, ...]]:
        """What the mutual GRUs read of each branch: ``(map, geometry lookup, warping residual)`` of the
        stereo ``state`` (whose lookup ``geo`` is given) and of the monocular ``mono``."""
        flaw_mono = geometry.flaw(mono)
        flaw_state = geometry.flaw(state)
        geo_mono = geometry.lookup(mono)
        return (state, geo, flaw_state), (mono, geo_mono, flaw_mono)

    def mutual_step(self, geometry: IterationGeometry, state: torch.Tensor, mono: torch.Tensor,
                    net: Sequence[torch.Tensor], net_mono: Sequence[torch.Tensor],
                    context: Sequence[Sequence[torch.Tensor]], geo: torch.Tensor,
                    update_coarse: bool = True) -> MutualStep:
        """MGR refines ``state`` guided by ``mono``, SGA refines ``mono`` guided by ``state``.

        ``state``, ``mono``: ``(B, 1, h, w)``; ``geo = geometry.lookup(state)``. Each GRU block sees
        ``(map, lookup, flaw)`` of its own branch first, the other's second. ``update_coarse=False``
        runs only the blocks' 1/4 GRU (RT-MonSter++, whose coarse levels belong to earlier stages).
        """
        stereo_in, mono_in = self.guidance(geometry, state, mono, geo)
        net, mask_feat, delta = self.gru_mgr(net, context, stereo_in, mono_in, update_coarse=update_coarse)
        net_mono, mask_mono, delta_mono = self.gru_sga(net_mono, context, mono_in, stereo_in,
                                                       update_coarse=update_coarse)
        return MutualStep(net, mask_feat, delta, net_mono, mono + delta_mono, mask_mono)
