"""The inference-only fast paths of the building blocks (in-place norm/activation, oneDNN 3-D
convolutions): same values as the autograd path, and out of the way of training and export."""

import pytest
import torch
import torch.nn as nn

from monsterpp.layers import ConvNormAct
from monsterpp.layers import blocks
from monsterpp.layers.blocks import Conv3d


@pytest.mark.parametrize("norm", ["batch", "instance", "none"])
@pytest.mark.parametrize("act", ["leaky", "relu", None])
def test_in_place_inference_blocks_compute_what_the_autograd_path_does(norm, act):
    torch.manual_seed(0)
    block = ConvNormAct(5, 7, norm=norm, act=act)
    if norm == "batch":
        block.bn.running_mean.normal_()
        block.bn.running_var.uniform_(0.5, 2.0)
        block.bn.weight.data.normal_()
        block.bn.bias.data.normal_()
    block.eval()
    x = torch.randn(2, 5, 9, 11)
    with torch.enable_grad():
        ref = block(x)
    with torch.inference_mode():
        fast = block(x)
    torch.testing.assert_close(fast, ref.detach(), rtol=1e-5, atol=1e-6)
    # and training still backpropagates through the in-place activation
    block.train()
    xg = x.clone().requires_grad_(True)
    block(xg).sum().backward()
    assert xg.grad is not None and bool(torch.isfinite(xg.grad).all())




@pytest.mark.parametrize("cin,cout,shape,stride", [(16, 16, (24, 48, 40), 1), (8, 8, (12, 24, 20), 2),
                                                   (32, 32, (6, 12, 10), 1)])
def test_small_3d_convolutions_take_onednn_in_inference_with_the_same_result(cin, cout, shape, stride):
    """These sizes are below PyTorch's N*C*D*H <= 20480 rule, where nn.Conv3d uses its slow kernel."""
    torch.manual_seed(0)
    conv = Conv3d(cin, cout, 3, stride=stride, padding=1, bias=False)
    plain = nn.Conv3d(cin, cout, 3, stride=stride, padding=1, bias=False)
    plain.load_state_dict(conv.state_dict())  # same parameters, same keys
    x = torch.randn(1, cin, *shape)
    calls, hooked = [], []
    conv.register_forward_hook(lambda m, i, o: hooked.append(1))
    real = torch.mkldnn_convolution

    def spy(*a, **k):
        calls.append(a[0].shape)
        return real(*a, **k)

    torch.mkldnn_convolution = spy
    try:
        with torch.inference_mode():
            fast = conv(x)
        ref = plain(x).detach()
        with torch.enable_grad():
            trained = conv(x.requires_grad_(True))  # autograd: the ordinary kernel
    finally:
        torch.mkldnn_convolution = real
    assert calls == [x.shape]  # only the inference call went to oneDNN directly
    assert len(hooked) == 2  # still a module call: forward hooks fire
    torch.testing.assert_close(fast, ref, rtol=1e-5, atol=1e-5)
    assert trained.requires_grad and trained.shape == fast.shape


def test_fast_paths_switch_off_together():
    torch.manual_seed(0)
    conv = Conv3d(4, 4, 3, padding=1, bias=False)
    plain = nn.Conv3d(4, 4, 3, padding=1, bias=False)
    plain.load_state_dict(conv.state_dict())
    x = torch.randn(1, 4, 6, 8, 8)
    blocks.configure_inference(conv, lean=False)
    with torch.inference_mode():
        assert not blocks.lean_inference(conv.lean)
        torch.testing.assert_close(conv(x), plain(x), rtol=0, atol=0)
