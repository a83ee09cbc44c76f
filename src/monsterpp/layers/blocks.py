"""Convolution blocks, attention gates and the ConvGRU cell.

Parameter names inside every block (``conv``, ``bn``, ``IN``, ``feat_att``, ``convz`` ...)
follow the official MonSter++ checkpoints, so the converter only renames module prefixes.
"""

from __future__ import annotations

from typing import Literal, Optional, Sequence

import torch
import torch.nn as nn
import torch.nn.functional as F

Norm = Literal["batch", "instance", "none"]


def lean_inference(enabled: bool = True) -> bool:
    """Whether an inference-only fast path may run: ``enabled`` (a block's ``lean`` switch) and no
    autograd, no tracing and no ONNX export, where an in-place rewrite of a fresh tensor is invisible."""
    return (enabled and not torch.is_grad_enabled() and not torch.jit.is_tracing()
            and not torch.onnx.is_in_onnx_export())


class LeanBlock:
    """Mixin of the blocks with an inference-only fast path that computes the plain path's values with
    less memory or time (:class:`ConvNormAct`, :class:`Conv3d`, the refinement's blend). Each instance's
    ``lean`` attribute (constructor keyword, :func:`configure_inference`) allows it; ``False`` keeps the
    ordinary modules (the "baseline" of ``benchmarks/bench_speed.py`` and ``bench_memory.py``)."""

    lean: bool


def configure_inference(module: nn.Module, *, lean: Optional[bool] = None, fused_gru: Optional[bool] = None) -> None:
    """Set the fast-path switches of every block in ``module``: ``lean`` of each :class:`LeanBlock`,
    ``fused`` of each :class:`ConvGRU` (``None`` leaves that switch as it is)."""
    for m in module.modules():
        if lean is not None and isinstance(m, LeanBlock):
            m.lean = bool(lean)
        if fused_gru is not None and isinstance(m, ConvGRU):
            m.fused = bool(fused_gru)


class ConvNormAct(LeanBlock, nn.Module):
    """Convolution (2-D or 3-D, optionally transposed) without bias, a norm and an activation.

    The official code uses LeakyReLU(0.01) in the matching network and plain ReLU in the
    refinement U-Net (``act="relu"``); both appear here so one block serves every place.

    Shapes: ``(B, C_in, [D,] H, W) -> (B, C_out, [D',] H', W')``. ``lean``: in-place batch norm in
    inference (:func:`_batch_norm`) and, for 3-D convolutions, :class:`Conv3d`'s oneDNN path.
    """

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        *,
        kernel_size=3,
        stride=1,
        padding=1,
        dilation=1,
        deconv: bool = False,
        is_3d: bool = False,
        norm: Norm = "batch",
        act: Optional[str] = "leaky",
        apply_norm: bool = True,
        lean: bool = True,
    ) -> None:
        super().__init__()
        self.lean = lean
        if is_3d:
            conv_cls = nn.ConvTranspose3d if deconv else Conv3d
        else:
            conv_cls = nn.ConvTranspose2d if deconv else nn.Conv2d
        self.conv = conv_cls(
            in_channels, out_channels, kernel_size=kernel_size, stride=stride,
            padding=padding, dilation=dilation, bias=False,
        )
        configure_inference(self.conv, lean=lean)
        # Attribute names decide the checkpoint keys: batch norm is stored as ``bn``; instance
        # norm has no parameters (affine=False) and so adds no keys.
        # ``apply_norm=False`` keeps a constructed-but-unused norm: some official layers carry
        # BatchNorm parameters in the checkpoint that their forward never applies.
        self.norm_kind = norm if apply_norm else "none"
        if norm == "batch":
            self.bn = (nn.BatchNorm3d if is_3d else nn.BatchNorm2d)(out_channels)
        elif norm == "instance":
            self.IN = (nn.InstanceNorm3d if is_3d else nn.InstanceNorm2d)(out_channels)
        self.act = act

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.conv(x)
        if self.norm_kind == "batch":
            x = _batch_norm(self.bn, x, self.lean)
        elif self.norm_kind == "instance":
            x = self.IN(x)
        # In place: x is this block's own fresh tensor, and neither the convolution's nor the norm's
        # backward needs it, so the activation costs no second full-size buffer.
        if self.act == "leaky":
            x = F.leaky_relu_(x, 0.01)
        elif self.act == "relu":
            x = F.relu_(x)
        return x


def _autocast_on(device_type: str) -> bool:
    try:
        return torch.is_autocast_enabled(device_type)
    except TypeError:  # torch < 2.4
        return torch.is_autocast_cpu_enabled() if device_type == "cpu" else torch.is_autocast_enabled()


class Conv3d(LeanBlock, nn.Conv3d):
    """``nn.Conv3d`` (same parameters and state-dict keys) whose float32 CPU inference uses oneDNN.

    PyTorch sends a convolution to its fallback (im2col) kernel when ``N*C*D*H <= 20480`` and the kernel
    is at most 3x3: a size rule written for 4-D inputs, which for volumes counts four of the five
    dimensions, so every 3x3x3 convolution of the coarse hourglass levels (e.g. 16 channels x 24
    disparities x 48 rows) takes it, 7-10x slower than oneDNN on this project's CPU
    (``benchmarks/bench_speed.py``). Results agree to float32 rounding (~3e-6 here). Only with no
    autograd, tracing or export (:func:`lean_inference`), no autocast and ``lean`` (keyword, default
    ``True``); the module is still called as a module, so hooks see it.
    """

    def __init__(self, *args, lean: bool = True, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.lean = lean

    def _conv_forward(self, input: torch.Tensor, weight: torch.Tensor, bias: Optional[torch.Tensor]) -> torch.Tensor:
        if (input.device.type == "cpu" and input.dtype == torch.float32 and weight.dtype == torch.float32
                and self.padding_mode == "zeros" and isinstance(self.padding, tuple) and lean_inference(self.lean)
                and not _autocast_on("cpu") and torch.backends.mkldnn.is_available()
                and torch.backends.mkldnn.enabled):
            return torch.mkldnn_convolution(input.contiguous(), weight, bias, self.padding, self.stride,
                                            self.dilation, self.groups)
        return super()._conv_forward(input, weight, bias)


def _batch_norm(bn: nn.modules.batchnorm._BatchNorm, x: torch.Tensor, lean: bool = True) -> torch.Tensor:
    """``bn(x)``; in inference with running statistics the same affine map ``x * a + b`` (as PyTorch's
    eval kernel computes it, a = weight / sqrt(var + eps), b = bias - mean * a) is applied in place when
    :func:`lean_inference` allows it (``lean``), so that the convolution output and the normalised copy
    never coexist (full-resolution blocks)."""
    # Only where x has the statistics' precision: a bf16 copy of ``a`` would lose what the native
    # kernel (which computes in float32 for bf16 inputs) keeps.
    if (bn.training or bn.running_mean is None or bn.weight is None or x.dtype != bn.running_var.dtype
            or not lean_inference(lean)):
        return bn(x)
    scale = bn.weight * torch.rsqrt(bn.running_var + bn.eps)
    shift = bn.bias - bn.running_mean * scale
    shape = (1, -1) + (1,) * (x.dim() - 2)
    return x.mul_(scale.view(shape)).add_(shift.view(shape))


class UpConcat(nn.Module):
    """Stride-2 (transposed) convolution, concatenation with a skip tensor, then a 3x3 block.

    ``deconv=True`` upsamples (kernel 4), else downsamples (kernel 3). When ``nearest_fix`` is
    set and the result does not match the skip tensor's size, it is resized with nearest
    neighbour first, as the official matching network does; the refinement U-Net instead
    requires equal sizes (the caller guarantees inputs divisible by 16).

    Shapes: ``x (B, C_in, h, w)``, ``skip (B, C_out, H, W) -> (B, C_out * (2 if keep_concat else 1), H, W)``.
    """

    def __init__(
        self,
        in_channels: int,
        out_channels: int,
        *,
        deconv: bool,
        norm: Norm = "batch",
        act: str = "leaky",
        keep_concat: bool = True,
        nearest_fix: bool = True,
    ) -> None:
        super().__init__()
        kernel = 4 if deconv else 3
        self.conv1 = ConvNormAct(in_channels, out_channels, kernel_size=kernel, stride=2, padding=1,
                                 deconv=deconv, norm=norm, act=act)
        mul = 2 if keep_concat else 1
        self.conv2 = ConvNormAct(out_channels * 2, out_channels * mul, kernel_size=3, stride=1, padding=1,
                                 norm=norm, act=act)
        self.nearest_fix = nearest_fix

    def forward(self, x: torch.Tensor, skip: torch.Tensor) -> torch.Tensor:
        x = self.conv1(x)
        if self.nearest_fix and x.shape[-2:] != skip.shape[-2:]:
            x = F.interpolate(x, size=skip.shape[-2:], mode="nearest")
        x = torch.cat((x, skip), 1)  # rebinding x frees the upsampled map before conv2 runs
        return self.conv2(x)


class FeatureAttention(nn.Module):
    """Gate a cost volume (or a feature map) with a sigmoid computed from image features.

    For a 5-D cost volume ``cv (B, C, D, H, W)`` and ``feat (B, F, H, W)`` the gate is broadcast
    over disparities. With ``cv=None`` the features gate themselves (refinement U-Net).
    """

    def __init__(self, cv_channels: int, feat_channels: int, *, act: str = "leaky") -> None:
        super().__init__()
        self.feat_att = nn.Sequential(
            ConvNormAct(feat_channels, feat_channels // 2, kernel_size=1, padding=0, act=act),
            nn.Conv2d(feat_channels // 2, cv_channels, 1),
        )

    def forward(self, cv: torch.Tensor, feat: torch.Tensor) -> torch.Tensor:
        att = self.feat_att(feat)
        if cv.dim() == 5:
            att = att.unsqueeze(2)
        return torch.sigmoid(att) * cv


class DispHead(nn.Module):
    """Two 3x3 convolutions that decode a GRU hidden state into a residual. ``(B, C, H, W) -> (B, 1, H, W)``."""

    def __init__(self, input_dim: int, hidden_dim: int = 256, output_dim: int = 1) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(input_dim, hidden_dim, 3, padding=1)
        self.conv2 = nn.Conv2d(hidden_dim, output_dim, 3, padding=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.conv2(F.relu(self.conv1(x)))


class ConvGRU(nn.Module):
    """Convolutional GRU cell whose gates also receive precomputed context biases ``cz, cr, cq``.

    ``h (B, Ch, H, W)``; ``cz, cr, cq (B, Ch, H, W)``; inputs ``(B, Ci_k, H, W)`` concatenated
    to ``Ci = sum Ci_k`` channels. Returns the new hidden state ``(B, Ch, H, W)``.

    The parameters are the official three gate convolutions (``convz``, ``convr``, ``convq``) and
    the state dict keeps them. With ``fused`` (keyword, default ``True``) the forward runs the z and r
    gates, which read the same input ``[h, x]``, as *one* convolution whose weight is the two
    weights stacked along the output channels, built at call time (a few MB copied per call, a
    differentiable view of the parameters, so training and weight updates need no cache
    invalidation). One wider convolution keeps oneDNN's kernels busier than two narrow ones and
    reads the input once. The result equals the unfused cell up to float rounding. ``fused=False``
    runs the three convolutions as written (the benchmarks' baseline; :func:`configure_inference`).
    """

    def __init__(self, hidden_dim: int, input_dim: int, kernel_size: int = 3, *, fused: bool = True) -> None:
        super().__init__()
        self.fused = bool(fused)
        pad = kernel_size // 2
        self.convz = nn.Conv2d(hidden_dim + input_dim, hidden_dim, kernel_size, padding=pad)
        self.convr = nn.Conv2d(hidden_dim + input_dim, hidden_dim, kernel_size, padding=pad)
        self.convq = nn.Conv2d(hidden_dim + input_dim, hidden_dim, kernel_size, padding=pad)


    def forward(self, h: torch.Tensor, context: Sequence[torch.Tensor], *inputs: torch.Tensor) -> torch.Tensor:
        cz, cr, cq = context
        x = torch.cat(inputs, dim=1)
        hx = torch.cat([h, x], dim=1)
        if self.fused:
            weight = torch.cat([self.convz.weight, self.convr.weight], dim=0)
            bias = torch.cat([self.convz.bias, self.convr.bias], dim=0)
            zr = F.conv2d(hx, weight, bias, padding=self.convz.padding)
            z_pre, r_pre = zr.split(h.shape[1], dim=1)
            z = torch.sigmoid(z_pre + cz)
            r = torch.sigmoid(r_pre + cr)
        else:
            z = torch.sigmoid(self.convz(hx) + cz)
            r = torch.sigmoid(self.convr(hx) + cr)
        q = torch.tanh(self.convq(torch.cat([r * h, x], dim=1)) + cq)
        return (1 - z) * h + z * q


def pool2x(x: torch.Tensor) -> torch.Tensor:
    """3x3 average pooling with stride 2 (padding counted), the GRU pyramid's downsampler."""
    return F.avg_pool2d(x, 3, stride=2, padding=1)


def resize_to(x: torch.Tensor, ref: torch.Tensor) -> torch.Tensor:
    """Bilinear resize (corners aligned) of ``x`` to the spatial size of ``ref``, computed in float32."""
    out = F.interpolate(x.float(), ref.shape[2:], mode="bilinear", align_corners=True)
    return out.to(x.dtype)


def freeze_batchnorm(module: nn.Module, mode: str = "official") -> None:
    """Put BatchNorm layers in eval mode (call after ``module.train()``).

    ``"official"``: ``BatchNorm2d`` and ``SyncBatchNorm``, what the official ``freeze_bn`` does (its
    BatchNorm3d layers keep updating their statistics); ``"all"``: also ``BatchNorm3d``; ``"none"``.
    """
    if mode == "none":
        return
    kinds: tuple = (nn.BatchNorm2d, nn.SyncBatchNorm)
    if mode == "all":
        kinds = kinds + (nn.BatchNorm3d,)
    elif mode != "official":
        raise ValueError(f"freeze_bn mode must be 'official', 'all' or 'none', got {mode!r}")
    for m in module.modules():
        if isinstance(m, kinds):
            m.eval()
