"""monsterpp.runtimes.quantize on its own: the generated calibration pairs (their seeds, sizes and types),
the feeds made of them, which ONNX nodes belong to which module (``module_scopes``), which OpenVINO
operations stay float32 (``float_ops``), what ``quantize_entry`` calibrates on and asks for, and one
end-to-end NNCF quantisation of a two-convolution graph written here with the ``onnx`` helpers (the int8 run
of a real model is tests/runtimes/test_runtimes.py::test_int8_quantisation_at_toy_size)."""

import sys
from types import GeneratorType, SimpleNamespace

import numpy as np
import pytest

from monsterpp.core.errors import MonsterError
from monsterpp.data.scenes import render_rich_pair
from monsterpp.runtimes import quantize
from monsterpp.runtimes.cache import CacheEntry, CacheKey
from monsterpp.runtimes.quantize import (CALIBRATION_SEED, DYNAMIC_CALIBRATION_SIZE, FLOAT_MODULES, QUANTISED_TYPES,
                                         calibration_pairs, float_ops, module_scopes, quantize_entry)

SCOPES = "pkg.torch.onnx.name_scopes"


# ------------------------------------------------------------------------------ calibration pairs
def test_calibration_pairs_are_generated_lazily_at_the_graph_size():
    pairs = calibration_pairs(3, 16, 24)
    assert isinstance(pairs, GeneratorType)  # nothing rendered until asked for
    pairs = list(pairs)
    assert len(pairs) == 3
    for left, right, disp in pairs:
        assert left.shape == right.shape == (16, 24, 3) and left.dtype == right.dtype == np.uint8
        assert disp.shape == (16, 24) and disp.dtype == np.float32 and np.isfinite(disp).all()
    assert not np.array_equal(pairs[0][0], pairs[1][0]) and not np.array_equal(pairs[1][0], pairs[2][0])
    assert list(calibration_pairs(0, 16, 24)) == []


def test_pair_i_is_the_scene_of_seed_plus_i():
    assert CALIBRATION_SEED == 9_100_000  # apart from the benchmarks' held-out scenes, seeds 7_000_000+
    default = list(calibration_pairs(3, 16, 24, max_disp=6))
    shifted = list(calibration_pairs(2, 16, 24, seed=CALIBRATION_SEED + 1, max_disp=6))
    for a, b in zip(default[1:], shifted):
        for x, y in zip(a, b):
            np.testing.assert_array_equal(x, y)
    ref = render_rich_pair(16, 24, seed=CALIBRATION_SEED + 2, max_disp=6.0)
    for got, key in zip(default[2], ("left", "right", "disp")):
        np.testing.assert_array_equal(got, ref[key])


def test_without_max_disp_each_pair_draws_its_own_range_from_its_seed():
    w = 200
    got = list(calibration_pairs(2, 16, w, seed=123))
    for i, (left, _, disp) in enumerate(got):
        md = np.random.default_rng(123 + i).uniform(16, max(24.0, w / 5))  # the documented draw
        assert 16 <= md <= 40
        ref = render_rich_pair(16, w, seed=123 + i, max_disp=float(md))
        np.testing.assert_array_equal(left, ref["left"])
        np.testing.assert_array_equal(disp, ref["disp"])
    # A fixed range is another scene than the drawn one.
    assert not np.array_equal(next(calibration_pairs(1, 16, w, seed=123, max_disp=4))[2], got[0][2])


@pytest.mark.parametrize("inputs", [["left", "right"], ["right", "left", "init_disp"], ["left"]])
def test_feeds_are_the_graph_inputs_in_nchw_float32(inputs):
    rng = np.random.default_rng(0)
    left, right = (rng.integers(0, 256, (4, 5, 3), dtype=np.uint8) for _ in range(2))
    disp = rng.uniform(0, 8, (4, 5)).astype(np.float32)
    feeds = quantize.graph_feeds(inputs, left, right, disp)
    assert list(feeds) == inputs
    for name, arr in feeds.items():
        assert arr.dtype == np.float32
        assert arr.shape == ((1, 1, 4, 5) if name == "init_disp" else (1, 3, 4, 5))
    if "left" in feeds:
        assert feeds["left"][0, 2, 3, 1] == left[3, 1, 2]  # channel c of pixel (y, x)
        np.testing.assert_array_equal(feeds["left"][0].transpose(1, 2, 0), left)
    if "right" in feeds:
        np.testing.assert_array_equal(feeds["right"][0].transpose(1, 2, 0), right)
    if "init_disp" in feeds:  # a warm-start graph starts from the truth
        np.testing.assert_array_equal(feeds["init_disp"][0, 0], disp)


# ------------------------------------------------------------------------------ module scopes, float ops
def _entry(root, shape=(16, 16), max_disp=16):
    return CacheEntry(root, CacheKey(weights="ab" * 32, variant="rt", encoder="vits", iters=1, max_disp=max_disp,
                                     shape=shape))


def _node(helper, op, inputs, outputs, name, scopes=None, **attrs):
    node = helper.make_node(op, inputs, outputs, name=name, **attrs)
    if scopes is not None:
        prop = node.metadata_props.add()
        prop.key, prop.value = SCOPES, scopes if isinstance(scopes, str) else repr(scopes)
    return node


def _write_onnx(entry, nodes, inputs, outputs, initializers=()):
    onnx = pytest.importorskip("onnx")
    from onnx import helper

    graph = helper.make_graph(nodes, "tiny", inputs, outputs, initializer=list(initializers))
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    with entry.building("onnx", exporter="test") as tmp:
        onnx.save(model, str(tmp / "model.onnx"))
    return entry


def _scoped_entry(root):
    pytest.importorskip("onnx")
    from onnx import TensorProto, helper

    x = helper.make_tensor_value_info("x", TensorProto.FLOAT, [1])
    y = helper.make_tensor_value_info("y", TensorProto.FLOAT, [1])
    names = ["agg", "aggs", "feat", "up_head", "noscope", "short", "bad", "outside"]
    scopes = {
        "agg": ["", "model", "model.aggregation", "model.aggregation.conv1", "conv2d"],
        "aggs": ["", "model", "model.aggregations.0", "conv2d_1"],     # the RT model's ModuleList
        "feat": ["", "model", "model.feature.stem", "conv2d_2"],
        "up_head": ["", "model", "model.stage_up_head.1", "conv2d_3"],
        "noscope": None,                                                # no metadata at all
        "short": ["conv2d_4"],                                          # the graph itself: no module
        "bad": "['', 'model'",                                          # unreadable metadata
        "outside": ["", "wrapper", "wrapper.aggregation", "conv2d_5"],  # not under the wrapper's `model`
    }
    nodes, prev = [], "x"
    for i, name in enumerate(names):
        out = "y" if i == len(names) - 1 else f"t{i}"
        nodes.append(_node(helper, "Identity", [prev], [out], f"node_{name}", scopes[name]))
        prev = out
    return _write_onnx(_entry(root), nodes, [x], [y])


def test_module_scopes_map_nodes_to_their_innermost_module(tmp_path):
    entry = _scoped_entry(tmp_path)
    assert module_scopes(entry) == {"node_agg": "model.aggregation.conv1", "node_aggs": "model.aggregations.0",
                                    "node_feat": "model.feature.stem", "node_up_head": "model.stage_up_head.1",
                                    "node_outside": "wrapper.aggregation"}


def _op(name, kind):
    return SimpleNamespace(get_friendly_name=lambda: name, get_type_name=lambda: kind)


def test_float_ops_are_the_convolutions_and_matmuls_of_the_float_modules(tmp_path):
    entry = _scoped_entry(tmp_path)
    ops = [_op("node_agg", "Convolution"), _op("node_agg/fq_weights_1", "MatMul"),  # an op NNCF derived from it
           _op("node_aggs", "GroupConvolution"), _op("node_up_head", "ConvolutionBackpropData"),
           _op("node_agg_add", "Add"), _op("node_agg", "Add"),  # not a quantised type: ignored by type anyway
           _op("node_feat", "Convolution"), _op("node_noscope", "Convolution"), _op("node_short", "MatMul"),
           _op("node_bad", "Convolution"), _op("node_outside", "Convolution"), _op("unknown", "Convolution")]
    model = SimpleNamespace(get_ordered_ops=lambda: ops)
    assert float_ops(entry, model) == ["node_agg", "node_agg/fq_weights_1", "node_aggs", "node_up_head"]


def test_the_quantised_types_and_float_modules():
    assert QUANTISED_TYPES == ("Convolution", "GroupConvolution", "ConvolutionBackpropData", "MatMul")
    assert FLOAT_MODULES == ("aggregation", "classifier", "volume_att", "volume_stem", "refinement", "upsampler",
                             "stage_up")
    assert DYNAMIC_CALIBRATION_SIZE == (256, 512)


# ------------------------------------------------------------------------------ quantize_entry
def test_quantize_entry_names_nncf_when_it_is_missing(monkeypatch, tmp_path):
    pytest.importorskip("openvino")
    monkeypatch.setitem(sys.modules, "nncf", None)
    entry = _entry(tmp_path)
    with pytest.raises(MonsterError, match=r"^`runtime` openvino \(`precision` int8\) needs the Python package "
                                           r"'nncf', which is not installed: pip install 'monsterpp\[deploy\]'$"):
        quantize_entry(entry, 2)
    assert not entry.path.exists()  # nothing written


class _Stop(Exception):
    pass


@pytest.mark.parametrize("shape,max_disp,size,pair_disp", [((16, 40), 16, (16, 40), 10.0),   # 40 / 4 < 0.8 * 16
                                                            ((32, 64), 16, (32, 64), 12.8),  # 0.8 * 16 < 64 / 4
                                                            (None, 192, (256, 512), 128.0)])  # dynamic: 256x512
def test_quantize_entry_calibrates_at_the_graph_size_below_its_volume(monkeypatch, tmp_path, shape, max_disp, size,
                                                                      pair_disp):
    ov = pytest.importorskip("openvino")
    pytest.importorskip("nncf")
    entry = _conv_entry(tmp_path, ov, shape=shape, max_disp=max_disp)
    asked = []

    def spy(n, h, w, **kw):
        asked.append((n, h, w, kw))
        raise _Stop

    monkeypatch.setattr(quantize, "calibration_pairs", spy)
    with pytest.raises(_Stop):
        quantize_entry(entry, 5)
    assert asked == [(5, *size, {"max_disp": pair_disp})]
    assert not entry.has("openvino-int8")


def _conv_entry(root, ov, shape=(16, 16), max_disp=16):
    """left, right -> Sub -> Conv (model.feature) -> Relu -> Conv (model.aggregation) -> Relu -> disp."""
    pytest.importorskip("onnx")
    from onnx import TensorProto, helper, numpy_helper

    rng = np.random.default_rng(0)
    dims = [1, 3, "height", "width"] if shape is None else [1, 3, *shape]
    io = lambda n, c: helper.make_tensor_value_info(n, TensorProto.FLOAT, [dims[0], c, *dims[2:]])
    inits = [numpy_helper.from_array((0.1 * rng.standard_normal(s)).astype(np.float32), n)
             for n, s in (("w_feat", (4, 3, 3, 3)), ("w_agg", (1, 4, 3, 3)))]
    nodes = [_node(helper, "Sub", ["left", "right"], ["diff"], "node_sub"),
             _node(helper, "Conv", ["diff", "w_feat"], ["c1"], "node_feat_conv",
                   ["", "model", "model.feature.conv", "conv2d"], pads=[1, 1, 1, 1]),
             _node(helper, "Relu", ["c1"], ["r1"], "node_relu"),
             _node(helper, "Conv", ["r1", "w_agg"], ["c2"], "node_agg_conv",
                   ["", "model", "model.aggregation.conv", "conv2d_1"], pads=[1, 1, 1, 1]),
             _node(helper, "Relu", ["c2"], ["disp"], "node_out")]
    entry = _write_onnx(_entry(root, shape, max_disp), nodes, [io("left", 3), io("right", 3)], [io("disp", 1)], inits)
    with entry.building("openvino") as tmp:
        ov.save_model(ov.convert_model(str(entry.artefact("onnx") / "model.onnx")), str(tmp / "model.xml"),
                      compress_to_fp16=False)
    return entry


def test_quantize_entry_writes_an_int8_ir_that_keeps_the_float_modules_float(tmp_path):
    ov = pytest.importorskip("openvino")
    nncf = pytest.importorskip("nncf")
    entry = _conv_entry(tmp_path, ov)
    record = quantize_entry(entry, 2)
    assert record == {"method": "nncf.quantize (PERFORMANCE preset, fast bias correction)", "calibration_pairs": 2,
                      "calibration_seed": CALIBRATION_SEED, "calibration_size": "16x16", "nncf": nncf.__version__,
                      "int8_ops": list(QUANTISED_TYPES), "float_modules": list(FLOAT_MODULES), "float_ops": 1}
    manifest = entry.verify("openvino-int8")
    assert {k: manifest[k] for k in record} == record
    assert sorted(manifest["files"]) == ["model.bin", "model.xml"]
    model = ov.Core().read_model(str(entry.artefact("openvino-int8") / "model.xml"))
    ops = {op.get_friendly_name(): op for op in model.get_ordered_ops()}
    feeding = lambda name: [v.get_node().get_type_name() for v in ops[name].input_values()]
    assert feeding("node_feat_conv")[0] == "FakeQuantize"  # the features' convolution runs in int8
    assert feeding("node_agg_conv") == ["Relu", "Constant"]  # the aggregation's stays float32
    assert "FakeQuantize" not in feeding("node_sub")  # element-wise inputs are never quantised
    # The float32 IR it started from is untouched, and the quantised graph still runs.
    assert entry.verify("openvino") and "FakeQuantize" not in (entry.artefact("openvino") / "model.xml").read_text()
    left, right, _ = next(calibration_pairs(1, 16, 16, seed=5, max_disp=4))
    feeds = quantize.graph_feeds(["left", "right"], left, right, None)
    out = ov.Core().compile_model(model, "CPU")(feeds)
    assert next(iter(out.values())).shape == (1, 1, 16, 16)
