"""monsterpp.mono.dinov2: position embeddings per input size, and the ViT sizes of the official layouts."""

import torch

from monsterpp.mono.dinov2 import build_vit


def test_vit_position_embeddings_follow_input_size():
    vit = build_vit("vits").eval()
    n = 37 * 37 + 1
    assert vit.interpolate_pos_encoding(n, 518, 518) is vit.pos_embed
    pe = vit.interpolate_pos_encoding(1 + 8 * 20, 112, 280)
    assert pe.shape == (1, 1 + 8 * 20, 384)
    toks = vit.get_intermediate_layers(torch.randn(1, 3, 112, 280), (2, 11))
    assert [t.shape for t in toks] == [(1, 160, 384)] * 2


def test_vit_sizes_match_official_layouts():
    import math as _m

    from _support.parity import load_layout

    for enc, layout in (("vits", "monster_vits"), ("vitb", "monster_vitb"), ("vitl", "monster_vitl")):
        with torch.device("meta"):
            vit = build_vit(enc)
        expected = sum(_m.prod(s) for k, s, _ in load_layout(layout) if k.startswith("mono_encoder."))
        assert sum(p.numel() for p in vit.parameters()) == expected, enc
    with torch.device("meta"):
        g = build_vit("vitg")
    # ViT-g/14 as in DINOv2: 40 blocks of width 1536, 24 heads, SwiGLU MLP of hidden width 4096.
    assert len(g.blocks) == 40 and g.blocks[0].attn.num_heads == 24
    assert tuple(g.blocks[0].mlp.w12.weight.shape) == (8192, 1536)
    assert tuple(g.blocks[0].mlp.w3.weight.shape) == (1536, 4096)
