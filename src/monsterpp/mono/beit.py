"""BEiT vision transformer with per-block relative position bias, for any input size.

Written to the timm BEiT checkpoint layout that MiDaS v3.1 stores under ``pretrained.model``:
``patch_embed.proj``, ``cls_token``, ``blocks.N.{norm1, attn.{qkv.weight, q_bias, v_bias,
relative_position_bias_table, relative_position_index, proj}, gamma_1, norm2, mlp.{fc1, fc2},
gamma_2}``, ``fc_norm``, ``head``. There is no absolute position embedding: positions enter only
through each block's relative position bias.

Each block's bias table is trained for one window (the patch grid of the pre-training size,
32 x 32 for BEiT-L/16 512). For another window the table of relative offsets is resampled
bilinearly to the new offset range and the offset index is rebuilt for that window, as MiDaS
does; the stored ``relative_position_index`` buffer is kept for the checkpoint layout only.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import List, Sequence, Tuple

import torch
import torch.nn as nn
import torch.nn.functional as F

from .dinov2 import Mlp, PatchEmbed


@dataclass(frozen=True)
class BeitConfig:
    embed_dim: int
    depth: int
    num_heads: int
    img_size: int
    patch_size: int = 16
    init_values: float = 1e-5
    num_classes: int = 1000


BEIT_CONFIGS = {
    # BEiT-L/16 at 512 px, MiDaS v3.1's most accurate backbone (``beit_large_patch16_512`` in timm).
    "beitl16_512": BeitConfig(1024, 24, 16, 512),
    # Not a MiDaS release: a narrow BEiT of the same design, for the models this package trains and tests on CPU.
    "beitt16": BeitConfig(96, 4, 3, 512),
}


def relative_position_index(window: Tuple[int, int]) -> torch.Tensor:
    """``(1 + wh * ww, 1 + wh * ww)`` int64 rows of the bias table for each (query, key) pair.

    Patch pairs index the ``(2 wh - 1) x (2 ww - 1)`` grid of offsets row-major; the last three
    rows of the table hold class-token-to-patch, patch-to-class-token and class-to-class.
    """
    wh, ww = int(window[0]), int(window[1])
    ys, xs = torch.meshgrid(torch.arange(wh), torch.arange(ww), indexing="ij")
    ys, xs = ys.flatten(), xs.flatten()
    dy = ys[:, None] - ys[None, :] + (wh - 1)
    dx = xs[:, None] - xs[None, :] + (ww - 1)
    n_offsets = (2 * wh - 1) * (2 * ww - 1)
    index = torch.empty(wh * ww + 1, wh * ww + 1, dtype=torch.int64)
    index[1:, 1:] = dy * (2 * ww - 1) + dx
    index[0, :] = n_offsets
    index[:, 0] = n_offsets + 1
    index[0, 0] = n_offsets + 2
    return index


def resample_bias_table(table: torch.Tensor, trained: Tuple[int, int], window: Tuple[int, int]) -> torch.Tensor:
    """Bias table ``((2 th - 1)(2 tw - 1) + 3, heads)`` of window ``trained`` resampled to ``window``.

    The offset grid is resized bilinearly (half-pixel centres, no antialiasing); the three class
    token entries are kept. (MiDaS views the trained grid as width x height; released BEiT windows
    are square, where that is the same grid.)
    """
    th, tw = 2 * trained[0] - 1, 2 * trained[1] - 1
    nh, nw = 2 * window[0] - 1, 2 * window[1] - 1
    if (th, tw) == (nh, nw):
        return table  # a half-pixel bilinear resize to the same size is the identity
    grid = table[: th * tw].reshape(1, th, tw, -1).permute(0, 3, 1, 2)
    grid = F.interpolate(grid, size=(nh, nw), mode="bilinear", align_corners=False)
    return torch.cat((grid.permute(0, 2, 3, 1).reshape(nh * nw, -1), table[th * tw:]), dim=0)


class BeitAttention(nn.Module):
    """Multi-head attention with a relative position bias; ``(B, N, D) -> (B, N, D)``.

    The key projection has no bias (only ``q_bias`` and ``v_bias`` are learnt).
    """

    def __init__(self, dim: int, num_heads: int, window: Tuple[int, int]) -> None:
        super().__init__()
        self.num_heads = num_heads
        self.window = (int(window[0]), int(window[1]))
        self.qkv = nn.Linear(dim, dim * 3, bias=False)
        self.q_bias = nn.Parameter(torch.zeros(dim))
        self.v_bias = nn.Parameter(torch.zeros(dim))
        n_table = (2 * window[0] - 1) * (2 * window[1] - 1) + 3
        self.relative_position_bias_table = nn.Parameter(torch.zeros(n_table, num_heads))
        self.register_buffer("relative_position_index", relative_position_index(window))
        self.proj = nn.Linear(dim, dim)

    def position_bias(self, window: Tuple[int, int], index: torch.Tensor) -> torch.Tensor:
        """``(1, heads, N, N)`` additive attention bias for a ``window`` patch grid (``N = 1 + wh * ww``);
        ``index`` is :func:`relative_position_index` of ``window``."""
        table = resample_bias_table(self.relative_position_bias_table, self.window, window)
        n = index.shape[0]
        return table[index.reshape(-1)].reshape(n, n, -1).permute(2, 0, 1).unsqueeze(0)

    def forward(self, x: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
        b, n, c = x.shape
        qkv_bias = torch.cat((self.q_bias, torch.zeros_like(self.q_bias), self.v_bias))
        qkv = F.linear(x, self.qkv.weight, qkv_bias)
        qkv = qkv.reshape(b, n, 3, self.num_heads, c // self.num_heads).permute(2, 0, 3, 1, 4)
        # A float mask is added to the scaled scores before the softmax: the bias of BEiT.
        x = F.scaled_dot_product_attention(qkv[0], qkv[1], qkv[2], attn_mask=bias.to(qkv.dtype))
        return self.proj(x.transpose(1, 2).reshape(b, n, c))


class BeitBlock(nn.Module):
    """Pre-norm transformer block with layer scale (``gamma_1``, ``gamma_2``) on both branches."""

    def __init__(self, dim: int, num_heads: int, window: Tuple[int, int], init_values: float) -> None:
        super().__init__()
        self.norm1 = nn.LayerNorm(dim, eps=1e-6)
        self.attn = BeitAttention(dim, num_heads, window)
        self.norm2 = nn.LayerNorm(dim, eps=1e-6)
        self.mlp = Mlp(dim, 4 * dim)
        self.gamma_1 = nn.Parameter(torch.full((dim,), float(init_values)))
        self.gamma_2 = nn.Parameter(torch.full((dim,), float(init_values)))

    def forward(self, x: torch.Tensor, window: Tuple[int, int], index: torch.Tensor) -> torch.Tensor:
        x = x + self.gamma_1 * self.attn(self.norm1(x), self.attn.position_bias(window, index))
        return x + self.gamma_2 * self.mlp(self.norm2(x))


class Beit(nn.Module):
    """BEiT encoder returning the raw tokens of chosen blocks.

    ``forward_blocks(x (B, 3, H, W), layers)`` returns one ``(B, 1 + H/16 * W/16, D)`` tensor
    (class token first, no final norm) per requested block, in block order. ``fc_norm`` and ``head``
    (the ImageNet classifier) are part of the checkpoint but unused by dense prediction.
    """

    def __init__(self, cfg: BeitConfig) -> None:
        super().__init__()
        self.cfg = cfg
        self.embed_dim = cfg.embed_dim
        self.patch_size = cfg.patch_size
        grid = cfg.img_size // cfg.patch_size
        self.patch_embed = PatchEmbed(cfg.patch_size, 3, cfg.embed_dim)
        self.cls_token = nn.Parameter(torch.zeros(1, 1, cfg.embed_dim))
        self.blocks = nn.ModuleList(
            BeitBlock(cfg.embed_dim, cfg.num_heads, (grid, grid), cfg.init_values) for _ in range(cfg.depth)
        )
        self.fc_norm = nn.LayerNorm(cfg.embed_dim, eps=1e-6)
        self.head = nn.Linear(cfg.embed_dim, cfg.num_classes)
        nn.init.trunc_normal_(self.cls_token, std=0.02)

    def forward_blocks(self, x: torch.Tensor, layers: Sequence[int]) -> List[torch.Tensor]:
        window = (x.shape[-2] // self.patch_size, x.shape[-1] // self.patch_size)
        # One index serves every block: it depends on the window only, not on the weights.
        index = relative_position_index(window).to(x.device)
        tokens = self.patch_embed(x)
        tokens = torch.cat((self.cls_token.expand(tokens.shape[0], -1, -1), tokens), dim=1)
        wanted = set(layers)
        outputs = []
        for i, blk in enumerate(self.blocks):
            tokens = blk(tokens, window, index)
            if i in wanted:
                outputs.append(tokens)
            if i >= max(layers):
                break  # later blocks do not contribute to any requested output
        return outputs


def build_beit(name: str) -> Beit:
    if name not in BEIT_CONFIGS:
        raise ValueError(f"unknown BEiT {name!r}; expected one of {sorted(BEIT_CONFIGS)}")
    return Beit(BEIT_CONFIGS[name])
