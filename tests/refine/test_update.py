"""monsterpp.refine.update on its own: the motion encoders (stereo-only, dual-branch, mono-aware) and the two
ConvGRU update blocks, checked against hand-written computations with the modules' own weights: the GRU
equations (z, r, q), which state each level's GRU reads and in which order the levels update, the heads,
the checkpoint-compatible parameter shapes, and determinism. Tiny widths and 1/4-resolution maps of 8x12.
(The fused z/r convolution against the three-convolution cell is tests/core/test_precision.py's.)"""

import pytest
import torch
import torch.nn.functional as F

from monsterpp.layers import pool2x, resize_to
from monsterpp.refine import (CoarseToFineUpdateBlock, DualMotionEncoder, MonoAwareMotionEncoder, MotionEncoder,
                              MultiLevelUpdateBlock)

B, H, W = 2, 8, 12
GEO, ENC, WIDTH, HEAD = 5, 8, 4, 8
HIDDEN = (6, 7, 9)  # distinct widths (dim_1/4, dim_1/8, dim_1/16 as documented), to tell the levels apart


def conv(x, layer):
    return F.conv2d(x, layer.weight, layer.bias, padding=layer.padding)


def gru_step(cell, h, context, *inputs):
    """One ConvGRU step written out: z = s(Wz [h, x] + cz), r = s(Wr [h, x] + cr), q = tanh(Wq [r h, x] + cq),
    h' = (1 - z) h + z q."""
    cz, cr, cq = context
    x = torch.cat(inputs, 1)
    z = torch.sigmoid(conv(torch.cat([h, x], 1), cell.convz) + cz)
    r = torch.sigmoid(conv(torch.cat([h, x], 1), cell.convr) + cr)
    q = torch.tanh(conv(torch.cat([r * h, x], 1), cell.convq) + cq)
    return (1 - z) * h + z * q


def encode(enc, disp, geo):
    cor = F.relu(conv(F.relu(conv(geo, enc.convc1)), enc.convc2))
    d = F.relu(conv(F.relu(conv(disp, enc.convd1)), enc.convd2))
    return torch.cat([F.relu(conv(torch.cat([cor, d], 1), enc.conv)), disp], 1)


def close(a, b):
    torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-5)


def _state(hidden=HIDDEN, seed=0):
    """``net = [h_4, h_8, h_16]`` (widths hidden[2], hidden[1], hidden[0]: the official quirk) and contexts."""
    g = torch.Generator().manual_seed(seed)
    sizes = [(hidden[2], H, W), (hidden[1], H // 2, W // 2), (hidden[0], H // 4, W // 4)]
    net = [torch.rand(B, *s, generator=g) * 2 - 1 for s in sizes]
    context = [[torch.randn(B, *s, generator=g) for _ in range(3)] for s in sizes]
    disp = torch.rand(B, 1, H, W, generator=g) * 8
    geo = torch.randn(B, GEO, H, W, generator=g)
    return net, context, disp, geo


def _block(n_gru_layers=3, hidden=HIDDEN):
    torch.manual_seed(1)
    return MultiLevelUpdateBlock(MotionEncoder(GEO, ENC, width=WIDTH), hidden, n_gru_layers, head_dim=HEAD).eval()


# ------------------------------------------------------------------------------ motion encoders
def test_motion_encoder_is_the_two_branch_encoding_then_the_disparity():
    torch.manual_seed(0)
    enc = MotionEncoder(GEO, ENC, width=WIDTH)
    _, _, disp, geo = _state()
    out = enc(disp, geo)
    assert out.shape == (B, ENC, H, W) and enc.out_dim == ENC
    assert torch.equal(out[:, -1:], disp)  # the last channel is the disparity itself
    assert (out[:, :-1] >= 0).all()
    close(out, encode(enc, disp, geo))
    assert enc.conv.in_channels == 2 * WIDTH and enc.conv.out_channels == ENC - 1
    assert MotionEncoder(GEO, ENC, n_disp_inputs=2, width=WIDTH).conv.in_channels == 3 * WIDTH


def test_mono_aware_encoder_adds_the_monocular_branch():
    torch.manual_seed(0)
    enc = MonoAwareMotionEncoder(GEO)
    _, _, disp, geo = _state()
    mono = torch.rand(B, 1, H, W) * 8
    out = enc(disp, mono, geo)
    assert out.shape == (B, 128, H, W) and torch.equal(out[:, -1:], disp)
    cor = F.relu(conv(F.relu(conv(geo, enc.convc1)), enc.convc2))
    d = F.relu(conv(F.relu(conv(disp, enc.convd1)), enc.convd2))
    m = F.relu(conv(F.relu(conv(mono, enc.convd1_mono)), enc.convd2_mono))
    close(out[:, :-1], F.relu(conv(torch.cat([cor, d, m], 1), enc.conv)))
    assert not torch.allclose(enc(disp, mono + 1, geo)[:, :-1], out[:, :-1])  # the prior is read


def test_dual_encoder_lays_out_own_then_other_each_with_its_own_weights():
    torch.manual_seed(0)
    enc = DualMotionEncoder(GEO, 3, ENC, width=WIDTH)
    g = torch.Generator().manual_seed(3)
    own = (torch.rand(B, 1, H, W, generator=g), torch.randn(B, GEO, H, W, generator=g),
           torch.randn(B, 3, H, W, generator=g))
    other = (torch.rand(B, 1, H, W, generator=g), torch.randn(B, GEO, H, W, generator=g),
             torch.randn(B, 3, H, W, generator=g))
    out = enc(own, other)
    half = ENC // 2
    assert out.shape == (B, ENC, H, W) and enc.out_dim == ENC
    assert torch.equal(out[:, half - 1:half], own[0]) and torch.equal(out[:, -1:], other[0])

    def branch(sfx, disp, geo, flaw):
        cor = F.relu(conv(F.relu(conv(torch.cat([geo, flaw], 1), getattr(enc, "convc1" + sfx))),
                          getattr(enc, "convc2" + sfx)))
        d = F.relu(conv(F.relu(conv(disp, getattr(enc, "convd1" + sfx))), getattr(enc, "convd2" + sfx)))
        return F.relu(conv(torch.cat([cor, d], 1), getattr(enc, "conv" + sfx)))

    close(out[:, :half - 1], branch("", *own))
    close(out[:, half:-1], branch("_mono", *other))
    # The un-suffixed weights encode whichever branch comes first: with both sets equal, swapping the
    # branches swaps the halves.
    with torch.no_grad():
        for name in ("convc1", "convc2", "convd1", "convd2", "conv"):
            getattr(enc, name + "_mono").load_state_dict(getattr(enc, name).state_dict())
    a, b = enc(own, other), enc(other, own)
    close(a[:, :half], b[:, half:])
    close(a[:, half:], b[:, :half])


# ------------------------------------------------------------------------------ the multi-level block
def test_parameter_shapes_keep_the_official_hidden_width_quirk():
    h = HIDDEN
    block = _block()
    # The 1/4 GRU is hidden_dims[2] wide and reads the motion and the 1/8 state; the 1/16 GRU is hidden_dims[0].
    assert block.gru04.convz.weight.shape == (h[2], h[2] + ENC + h[1], 3, 3)
    assert block.gru08.convz.weight.shape == (h[1], h[1] + h[0] + h[2], 3, 3)
    assert block.gru16.convz.weight.shape == (h[0], h[0] + h[1], 3, 3)
    assert block.disp_head.conv1.weight.shape == (HEAD, h[2], 3, 3)
    assert block.disp_head.conv2.weight.shape == (1, HEAD, 3, 3)
    assert block.mask_feat_4[0].weight.shape == (32, h[2], 3, 3)
    assert _block(2).gru04.convz.in_channels == h[2] + ENC + h[1]
    assert _block(2).gru08.convz.in_channels == h[1] + h[2]   # no 1/16 input with two levels
    assert _block(1).gru04.convz.in_channels == h[2] + ENC    # no 1/8 input with one level


def test_three_levels_update_coarse_to_fine_and_follow_the_gru_equations():
    block = _block()
    net, context, disp, geo = _state()
    given = list(net)
    out, mask_feat, delta = block(net, context, disp, geo)
    assert net == given and out is not net  # a new list; the caller's is left alone
    # 1/16 first (from the old 1/8 state), then 1/8 (from the old 1/4 state and the new 1/16), then 1/4.
    h16 = gru_step(block.gru16, net[2], context[2], pool2x(net[1]))
    h8 = gru_step(block.gru08, net[1], context[1], pool2x(net[0]), resize_to(h16, net[1]))
    h4 = gru_step(block.gru04, net[0], context[0], encode(block.encoder, disp, geo), resize_to(h8, net[0]))
    for got, want in zip(out, (h4, h8, h16)):
        assert got.shape == want.shape
        close(got, want)
    assert mask_feat.shape == (B, 32, H, W) and delta.shape == (B, 1, H, W)
    close(mask_feat, F.relu(conv(h4, block.mask_feat_4[0])))
    close(delta, conv(F.relu(conv(h4, block.disp_head.conv1)), block.disp_head.conv2))
    # The update is a convex step between the old state and a tanh candidate: it stays within [-1, 1].
    assert all(o.abs().max() <= 1 for o in out)
    assert all(not torch.allclose(o, n) for o, n in zip(out, net))


def test_update_coarse_false_runs_only_the_quarter_resolution_gru():
    block = _block()
    net, context, disp, geo = _state()
    out, _, delta = block(net, context, disp, geo, update_coarse=False)
    assert out[1] is net[1] and out[2] is net[2]
    close(out[0], gru_step(block.gru04, net[0], context[0], encode(block.encoder, disp, geo),
                           resize_to(net[1], net[0])))
    _, _, delta_full = block(net, context, disp, geo)
    assert not torch.allclose(delta, delta_full)  # the coarse updates did change the residual


def test_two_levels_leave_the_sixteenth_state_alone():
    block = _block(2)
    net, context, disp, geo = _state()
    out, _, _ = block(net, context, disp, geo)
    assert out[2] is net[2]
    h8 = gru_step(block.gru08, net[1], context[1], pool2x(net[0]))
    close(out[1], h8)
    close(out[0], gru_step(block.gru04, net[0], context[0], encode(block.encoder, disp, geo), resize_to(h8, net[0])))


def test_one_level_needs_only_the_quarter_state_and_trains_only_its_gru():
    block = _block(1).train()
    net, context, disp, geo = _state()
    out, mask_feat, delta = block(net[:1], context[:1], disp, geo)
    assert len(out) == 1
    close(out[0], gru_step(block.gru04, net[0], context[0], encode(block.encoder, disp, geo)))
    (out[0].sum() + mask_feat.sum() + delta.sum()).backward()
    for name, p in block.named_parameters():
        unused = name.startswith(("gru08.", "gru16."))
        assert (p.grad is None) == unused, name


@pytest.mark.parametrize("cz,kept", [(-40.0, True), (40.0, False)])
def test_the_update_gate_keeps_the_state_or_takes_the_candidate(cz, kept):
    block = _block(1)
    net, context, disp, geo = _state()
    cell = block.gru04
    context = [[torch.full_like(context[0][0], cz), context[0][1], context[0][2]]]
    out, _, _ = block(net[:1], context, disp, geo)
    x = encode(block.encoder, disp, geo)
    r = torch.sigmoid(conv(torch.cat([net[0], x], 1), cell.convr) + context[0][1])
    q = torch.tanh(conv(torch.cat([r * net[0], x], 1), cell.convq) + context[0][2])
    close(out[0], net[0] if kept else q)  # z = sigmoid(-40) ~ 0: h' = h; z ~ 1: h' = q
    assert not torch.allclose(net[0], q, atol=1e-2)


def test_inputs_of_the_wrong_width_or_size_are_refused():
    block = _block()
    net, context, disp, geo = _state()
    with pytest.raises(RuntimeError, match="channels"):  # geometry features of another width
        block(net, context, disp, geo[:, :-1])
    with pytest.raises(RuntimeError, match="channels"):  # a state of another width
        block([net[0][:, :-1], net[1], net[2]], context, disp, geo)
    with pytest.raises(RuntimeError):  # a 1/8 state that is not half the 1/4 size
        block([net[0], net[1][..., :-1], net[2]], context, disp, geo)


def test_the_block_is_deterministic_and_per_sample():
    block = _block()
    net, context, disp, geo = _state()
    a = block(net, context, disp, geo)
    b = block(net, context, disp, geo)
    block.train()  # no batch norm or dropout: training mode computes the same
    c = block(net, context, disp, geo)
    flat = lambda r: [*r[0], r[1], r[2]]
    for x, y, z in zip(flat(a), flat(b), flat(c)):
        assert torch.equal(x, y) and torch.equal(x, z)
    one = block([n[1:] for n in net], [[t[1:] for t in c_] for c_ in context], disp[1:], geo[1:])
    for x, y in zip(flat(a), flat(one)):
        close(x[1:], y)  # the second sample alone gives its part of the batch's result


# ------------------------------------------------------------------------------ the coarse-to-fine block
HID_RT = (5, 6, 7)  # (1/16, 1/8, 1/4) here
RADII = (0, 1, 2)


@pytest.fixture(scope="module")
def rt_block():
    torch.manual_seed(2)
    return CoarseToFineUpdateBlock(HID_RT, RADII).eval()


def _rt_inputs(level, seed=0):
    g = torch.Generator().manual_seed(seed)
    sizes = [(HID_RT[2], H, W), (HID_RT[1], H // 2, W // 2), (HID_RT[0], H // 4, W // 4)]
    net = [torch.rand(B, *s, generator=g) * 2 - 1 for s in sizes]
    context = [[torch.randn(B, *s, generator=g) for _ in range(3)] for s in sizes]
    h, w = sizes[2 - level][1:]
    disp, mono = (torch.rand(B, 1, h, w, generator=g) * 4 for _ in range(2))
    geo = torch.randn(B, 9 * (2 * RADII[level] + 1), h, w, generator=g)
    return net, context, disp, mono, geo


def test_coarse_to_fine_keeps_every_level_for_the_checkpoints(rt_block):
    keys = {k.split(".")[0] for k in rt_block.state_dict()}
    assert keys == {"encoder16", "encoder8", "encoder4", "gru16_m", "gru08_m", "gru04", "disp_head_16x",
                    "disp_head_8x", "disp_head_4x", "mask_feat_16", "mask_feat_8", "mask_feat_4"}
    # Each level's encoder reads its lookup of radius r: 9 (2 r + 1) channels; the GRUs read 128 + the coarser state.
    assert [rt_block.encoder16.convc1.in_channels, rt_block.encoder8.convc1.in_channels,
            rt_block.encoder4.convc1.in_channels] == [9, 27, 45]
    assert rt_block.gru16_m.convz.weight.shape == (5, 5 + 128, 3, 3)
    assert rt_block.gru08_m.convz.weight.shape == (6, 6 + 128 + 5, 3, 3)
    assert rt_block.gru04.convz.weight.shape == (7, 7 + 128 + 6, 3, 3)


@pytest.mark.parametrize("level", [0, 1, 2])
def test_coarse_to_fine_updates_only_its_level(rt_block, level):
    net, context, disp, mono, geo = _rt_inputs(level)
    with torch.no_grad():
        out, mask_feat, delta = rt_block(level, net, context, disp, mono, geo)
    i = 2 - level  # the state this level updates (net = [h_4, h_8, h_16])
    suffix = ("16", "8", "4")[level]
    enc = getattr(rt_block, f"encoder{suffix}")
    cell = (rt_block.gru16_m, rt_block.gru08_m, rt_block.gru04)[level]
    motion = enc(disp, mono, geo)
    coarser = () if level == 0 else (resize_to(net[i + 1], net[i]),)
    want = gru_step(cell, net[i], context[i], motion, *coarser)
    close(out[i], want)
    assert all(out[j] is net[j] for j in range(3) if j != i)
    h, w = net[i].shape[2:]
    assert mask_feat.shape == (B, 32, h, w) and delta.shape == (B, 1, h, w)
    close(mask_feat, F.relu(conv(want, getattr(rt_block, f"mask_feat_{suffix}")[0])))
    head = getattr(rt_block, f"disp_head_{suffix}x")
    close(delta, conv(F.relu(conv(want, head.conv1)), head.conv2))


def test_coarse_to_fine_is_deterministic(rt_block):
    net, context, disp, mono, geo = _rt_inputs(1, seed=4)
    with torch.no_grad():
        a = rt_block(1, net, context, disp, mono, geo)
        b = rt_block(1, net, context, disp, mono, geo)
    for x, y in zip([*a[0], a[1], a[2]], [*b[0], b[1], b[2]]):
        assert torch.equal(x, y)
