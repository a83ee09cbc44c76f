"""monsterpp.runtimes.sessions on its own: ``require``, the :class:`Session` interface, ``open_graph`` for
onnxruntime and OpenVINO (on a two-operation ONNX graph written here with the ``onnx`` helpers, no export),
the one process-wide onnxruntime arena, OpenVINO's configuration and its compiled-model cache, the
one-line errors for missing and damaged files, and ``open_session`` on a hand-built cache entry. What the
runtimes do on real exported models is tests/runtimes/test_runtimes.py's."""

import sys
import warnings
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from monsterpp.core.errors import MonsterError
from monsterpp.core.precision import SlowPrecisionWarning
from monsterpp.runtimes import sessions
from monsterpp.runtimes.cache import CacheCorruptError, CacheEntry, CacheKey
from monsterpp.runtimes.sessions import (OPENVINO_CONFIG, PACKAGES, Session, artefact_for, open_graph, open_session,
                                         openvino_bf16_is_native, require)

SHAPE = (1, 2, 3)
A = np.arange(6, dtype=np.float32).reshape(SHAPE)
B = np.linspace(-1, 1, 6, dtype=np.float32).reshape(SHAPE)


def tiny_graph(path, sub=False):
    """``y = a + 2 b`` (``a - 2 b`` with ``sub``) and ``z = a * b``, on float32 (1, 2, 3) inputs ``a``, ``b``."""
    onnx = pytest.importorskip("onnx")
    from onnx import TensorProto, helper, numpy_helper

    io = lambda n: helper.make_tensor_value_info(n, TensorProto.FLOAT, list(SHAPE))
    two = numpy_helper.from_array(np.array(2.0, np.float32), "two")
    nodes = [helper.make_node("Mul", ["b", "two"], ["b2"], name="double"),
             helper.make_node("Sub" if sub else "Add", ["a", "b2"], ["y"], name="sum"),
             helper.make_node("Mul", ["a", "b"], ["z"], name="product")]
    graph = helper.make_graph(nodes, "tiny", [io("a"), io("b")], [io("y"), io("z")], initializer=[two])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    return Path(path)


def _expected(sub=False):
    return {"y": A - 2 * B if sub else A + 2 * B, "z": A * B}


def _check(out, sub=False):
    assert sorted(out) == ["y", "z"]
    for name, want in _expected(sub).items():
        assert out[name].shape == SHAPE and out[name].dtype == np.float32
        np.testing.assert_allclose(out[name], want, rtol=1e-6, atol=1e-6)


# ------------------------------------------------------------------------------ require, Session
def test_require_imports_or_names_what_to_install(monkeypatch):
    assert require("json", "anything") is sys.modules["json"]
    monkeypatch.setitem(sys.modules, "onnxruntime", None)
    with pytest.raises(MonsterError, match=r"^`runtime` onnxruntime needs the Python package 'onnxruntime', which "
                                           r"is not installed: pip install 'monsterpp\[export\]'$") as e:
        require("onnxruntime", "onnxruntime", extra="export")
    assert e.value.__cause__ is None and e.value.__suppress_context__  # one line, no chained ImportError
    with pytest.raises(MonsterError, match=r"pip install 'monsterpp\[deploy\]'$"):  # the default extra
        require("monsterpp_no_such_package_xyz", "openvino")
    assert PACKAGES == {"onnxruntime": "onnxruntime", "openvino": "openvino"}


def test_a_session_feeds_its_inputs_as_contiguous_float32_and_names_what_is_missing():
    seen = []
    sess = Session("onnxruntime", lambda feeds: seen.append(feeds) or {"y": feeds["a"]}, ("a", "b"), ("y",),
                   Path("g/model.onnx"))
    assert (sess.inputs, sess.outputs, sess.runtime, sess.path) == (["a", "b"], ["y"], "onnxruntime",
                                                                    Path("g/model.onnx"))
    strided = np.arange(12, dtype=np.float64).reshape(3, 4)[:, ::2]
    out = sess.run({"b": np.ones(2, np.int32), "a": strided, "unused": np.zeros(1)})
    feeds = seen[0]
    assert list(feeds) == ["a", "b"]  # the graph's inputs, in its order; what it does not take is dropped
    for arr in feeds.values():
        assert arr.dtype == np.float32 and arr.flags.c_contiguous
    np.testing.assert_array_equal(feeds["a"], strided.astype(np.float32))
    assert out["y"] is feeds["a"]
    with pytest.raises(MonsterError, match=r"^the graph g/model.onnx takes a, b; missing b$"):
        sess.run({"a": strided})
    with pytest.raises(MonsterError, match=r"takes a, b; missing a, b$"):
        sess.run({})
    assert len(seen) == 1  # nothing ran for the refused calls


@pytest.mark.parametrize("runtime,precision,name", [
    ("onnxruntime", "fp32", "onnx"), ("onnxruntime", "int8", "onnx"), ("openvino", "fp32", "openvino"),
    ("openvino", "bf16", "openvino"), ("openvino", "int8", "openvino-int8")])
def test_artefact_for(runtime, precision, name):
    assert artefact_for(runtime, precision) == name


def test_open_graph_refuses_a_runtime_without_graph_sessions(tmp_path):
    with pytest.raises(MonsterError, match=r"^no graph session for `runtime` torch$"):
        open_graph(tmp_path / "model.onnx", "torch")


# ------------------------------------------------------------------------------ onnxruntime
def test_onnxruntime_runs_the_graph(tmp_path):
    pytest.importorskip("onnxruntime")
    path = tiny_graph(tmp_path / "model.onnx")
    sess = open_graph(path, "onnxruntime", threads=1)
    assert (sess.runtime, sess.path, sess.inputs, sess.outputs) == ("onnxruntime", path, ["a", "b"], ["y", "z"])
    _check(sess.run({"a": A, "b": B.astype(np.float64)}))
    _check(open_graph(path, "onnxruntime").run({"a": A, "b": B}))  # default threads
    assert sessions._ARENA_SHARED == [True]  # the process-wide arena is registered by then
    with pytest.raises(MonsterError, match=r"takes a, b; missing a$"):
        sess.run({"b": B})


@pytest.mark.parametrize("content,code", [(b"not an onnx graph", "INVALID_PROTOBUF"), (None, "NO_SUCHFILE")],
                         ids=["damaged", "missing"])
def test_onnxruntime_cannot_load_is_one_line_naming_the_file(tmp_path, content, code):
    pytest.importorskip("onnxruntime")
    path = tmp_path / "model.onnx"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(MonsterError) as e:
        open_graph(path, "onnxruntime")
    message = str(e.value)
    assert message.startswith(f"onnxruntime cannot load {path}: ") and code in message, message
    assert "\n" not in message and e.value.__cause__ is None


class _FakeOrt:
    """The parts of onnxruntime that open_graph touches, recording what it was asked."""

    class OrtAllocatorType:
        ORT_ARENA_ALLOCATOR = "arena"

    class OrtMemType:
        DEFAULT = "default"

    def __init__(self, register_error=None):
        self.registered, self.sessions, self.register_error = [], [], register_error
        fake = self

        class SessionOptions:
            def __init__(self):
                self.intra_op_num_threads = self.inter_op_num_threads = 0
                self.entries = {}

            def add_session_config_entry(self, key, value):
                self.entries[key] = value

        class InferenceSession:
            def __init__(self, path, opts, providers):
                fake.sessions.append(SimpleNamespace(path=path, opts=opts, providers=providers))

            def get_inputs(self):
                return [SimpleNamespace(name="a")]

            def get_outputs(self):
                return [SimpleNamespace(name="y"), SimpleNamespace(name="z")]

            def run(self, outputs, feeds):
                return [feeds["a"] + 1, feeds["a"] * 0]

        self.SessionOptions, self.InferenceSession = SessionOptions, InferenceSession

    def OrtMemoryInfo(self, *args):
        return ("info",) + args

    def OrtArenaCfg(self, *args):
        return ("cfg",) + args

    def create_and_register_allocator(self, info, cfg):
        self.registered.append((info, cfg))
        if self.register_error:
            raise RuntimeError(self.register_error)


def _with_fake(monkeypatch, fake, name):
    real = sessions.require
    monkeypatch.setattr(sessions, "require", lambda package, *a, **k: fake if package == name else real(package, *a, **k))


def test_onnxruntime_sessions_share_one_arena_and_take_the_thread_count(monkeypatch, tmp_path):
    fake = _FakeOrt()
    _with_fake(monkeypatch, fake, "onnxruntime")
    monkeypatch.setattr(sessions, "_ARENA_SHARED", [])
    sess = open_graph(tmp_path / "begin.onnx", "onnxruntime", threads=3)
    open_graph(tmp_path / "finish.onnx", "onnxruntime")
    # One arena allocator for the process (a CPU arena with onnxruntime's default settings), registered once.
    assert fake.registered == [(("info", "Cpu", "arena", 0, "default"), ("cfg", 0, -1, -1, -1))]
    assert sessions._ARENA_SHARED == [True]
    first, second = fake.sessions
    assert first.path == str(tmp_path / "begin.onnx") and first.providers == ["CPUExecutionProvider"]
    assert (first.opts.intra_op_num_threads, first.opts.inter_op_num_threads) == (3, 1)
    assert (second.opts.intra_op_num_threads, second.opts.inter_op_num_threads) == (0, 0)  # runtime default
    for s in (first, second):
        assert s.opts.entries == {"session.use_env_allocators": "1"}
    assert (sess.inputs, sess.outputs) == (["a"], ["y", "z"])
    out = sess.run({"a": np.ones(2)})
    assert sorted(out) == ["y", "z"]  # results by output name
    np.testing.assert_array_equal(out["y"], [2, 2])
    np.testing.assert_array_equal(out["z"], [0, 0])


def test_an_arena_registered_already_by_another_user_is_taken(monkeypatch, tmp_path):
    fake = _FakeOrt(register_error="allocator ALREADY registered for this device")
    _with_fake(monkeypatch, fake, "onnxruntime")
    monkeypatch.setattr(sessions, "_ARENA_SHARED", [])
    open_graph(tmp_path / "model.onnx", "onnxruntime")
    open_graph(tmp_path / "model.onnx", "onnxruntime")
    assert len(fake.registered) == 1 and sessions._ARENA_SHARED == [True] and len(fake.sessions) == 2


def test_another_arena_error_is_raised_and_tried_again_next_time(monkeypatch, tmp_path):
    fake = _FakeOrt(register_error="out of memory")
    _with_fake(monkeypatch, fake, "onnxruntime")
    monkeypatch.setattr(sessions, "_ARENA_SHARED", [])
    for attempt in (1, 2):
        with pytest.raises(RuntimeError, match="^out of memory$"):
            open_graph(tmp_path / "model.onnx", "onnxruntime")
        assert len(fake.registered) == attempt and sessions._ARENA_SHARED == [] and fake.sessions == []


# ------------------------------------------------------------------------------ OpenVINO, configuration
class _FakeCore:
    """The parts of ``openvino.Core`` that open_graph touches; ``fail``: how many compiles raise first."""

    def __init__(self, capabilities=("FP32", "INT8"), fail=0, static=False):
        self.capabilities, self.fail, self.static = capabilities, fail, static
        self.output_tensors = []
        self.properties, self.compiles, self.released = {}, [], 0

    def set_property(self, props):
        self.properties.update(props)

    def get_property(self, device, name):
        assert (device, name) == ("CPU", "OPTIMIZATION_CAPABILITIES")
        if isinstance(self.capabilities, Exception):
            raise self.capabilities
        return list(self.capabilities)

    def compile_model(self, path, device, config):
        self.compiles.append((path, device, dict(config)))
        if len(self.compiles) <= self.fail:
            raise RuntimeError(f"Exception from src/inference/src/cpp/core.cpp:132:\ncompile failure {len(self.compiles)}\n\n")
        # Ports of an open shape (default): the session copies its outputs out of the request's buffer.
        port = lambda n: SimpleNamespace(get_any_name=lambda: n, get_shape=lambda: (2,),
                                         get_element_type=lambda: SimpleNamespace(to_dtype=lambda: np.float32),
                                         get_partial_shape=lambda: SimpleNamespace(is_static=self.static))
        buffer = np.zeros(2, np.float32)
        given = {}

        def set_output_tensor(i, tensor):
            given[i] = tensor
            self.output_tensors.append(tensor)

        def infer(feeds, share_inputs):
            target = given.get(0, buffer)  # the request's own buffer unless it was handed one
            target[:] = feeds["a"]
            return {"out:y": target}

        def release_memory():
            self.released += 1

        return SimpleNamespace(inputs=[port("a")], outputs=[port("y")], output=lambda n: "out:" + n,
                               create_infer_request=lambda: SimpleNamespace(infer=infer,
                                                                            set_output_tensor=set_output_tensor),
                               release_memory=release_memory)


def _fake_openvino(monkeypatch, core):
    _with_fake(monkeypatch, SimpleNamespace(Core=lambda: core, Tensor=lambda a, shared_memory: a), "openvino")


@pytest.mark.parametrize("precision,hint", [("fp32", "f32"), ("int8", "f32"), ("bf16", "bf16")])
def test_openvino_asks_for_one_latency_stream_and_an_explicit_precision(monkeypatch, tmp_path, precision, hint):
    core = _FakeCore(capabilities=("FP32", "BF16"))
    _fake_openvino(monkeypatch, core)
    sess = open_graph(tmp_path / "model.xml", "openvino", precision)
    assert core.compiles == [(str(tmp_path / "model.xml"), "CPU", {"PERFORMANCE_HINT": "LATENCY", "NUM_STREAMS": 1,
                                                                    "INFERENCE_PRECISION_HINT": hint})]
    assert core.properties == {}  # no compiled-model cache without `blobs`
    assert OPENVINO_CONFIG == {"PERFORMANCE_HINT": "LATENCY", "NUM_STREAMS": 1}  # not changed by the call
    assert (sess.runtime, sess.inputs, sess.outputs) == ("openvino", ["a"], ["y"])


def test_openvino_threads_blobs_and_the_entry_config(monkeypatch, tmp_path):
    core = _FakeCore()
    _fake_openvino(monkeypatch, core)
    open_graph(tmp_path / "m.xml", "openvino", "fp32", threads=2, blobs=tmp_path / "blobs",
               openvino_config={"NUM_STREAMS": 2, "EXTRA": "x"})
    assert core.properties == {"CACHE_DIR": str(tmp_path / "blobs")}
    assert core.compiles[0][2] == {"PERFORMANCE_HINT": "LATENCY", "NUM_STREAMS": 2, "EXTRA": "x",
                                   "INFERENCE_PRECISION_HINT": "f32", "INFERENCE_NUM_THREADS": 2}


def test_openvino_outputs_are_copies_of_the_request_buffers(monkeypatch, tmp_path):
    _fake_openvino(monkeypatch, _FakeCore())
    sess = open_graph(tmp_path / "m.xml", "openvino")
    first = sess.run({"a": np.array([1.0, 2.0])})["y"]
    second = sess.run({"a": np.array([5.0, 6.0])})["y"]
    np.testing.assert_array_equal(first, [1, 2])  # not overwritten by the second run
    np.testing.assert_array_equal(second, [5, 6])


def test_fixed_shape_openvino_outputs_are_written_into_new_arrays_not_copied(monkeypatch, tmp_path):
    core = _FakeCore(static=True)
    _fake_openvino(monkeypatch, core)
    sess = open_graph(tmp_path / "m.xml", "openvino")
    first = sess.run({"a": np.array([1.0, 2.0])})["y"]
    second = sess.run({"a": np.array([5.0, 6.0])})["y"]
    # Each run hands the request a new array and returns it: no second copy in the request's own buffers.
    assert len(core.output_tensors) == 2 and first is core.output_tensors[0] and second is core.output_tensors[1]
    np.testing.assert_array_equal(first, [1, 2])
    np.testing.assert_array_equal(second, [5, 6])


def test_an_openvino_session_hands_its_memory_back_through_the_compiled_model(monkeypatch, tmp_path):
    core = _FakeCore()
    _fake_openvino(monkeypatch, core)
    sess = open_graph(tmp_path / "m.xml", "openvino")
    sess.run({"a": np.array([1.0, 2.0])})
    assert core.released == 0  # a run keeps its buffers
    sess.release()
    assert core.released == 1
    np.testing.assert_array_equal(sess.run({"a": np.array([3.0, 4.0])})["y"], [3, 4])  # and runs on after it


def test_a_damaged_compiled_blob_is_dropped_and_compiled_afresh(monkeypatch, tmp_path):
    blobs = tmp_path / "openvino-blobs" / "fp32-t0"
    blobs.mkdir(parents=True)
    (blobs / "stale.blob").write_bytes(b"x")
    core = _FakeCore(fail=1)
    _fake_openvino(monkeypatch, core)
    sess = open_graph(tmp_path / "m.xml", "openvino", blobs=blobs)
    assert len(core.compiles) == 2 and core.compiles[0] == core.compiles[1]
    assert not blobs.exists()  # the damaged cache is gone; OpenVINO writes a new one
    assert sess.outputs == ["y"]


@pytest.mark.parametrize("with_blobs,compiles", [(False, 1), (True, 2)])
def test_openvino_cannot_compile_is_one_line(monkeypatch, tmp_path, with_blobs, compiles):
    core = _FakeCore(fail=2)
    _fake_openvino(monkeypatch, core)
    path = tmp_path / "m.xml"
    with pytest.raises(MonsterError) as e:
        open_graph(path, "openvino", blobs=tmp_path / "blobs" if with_blobs else None)
    # Without a compiled-model cache there is nothing to retry; with one, the second failure is reported.
    assert str(e.value) == f"OpenVINO cannot compile {path}: compile failure {compiles}"
    assert len(core.compiles) == compiles and e.value.__cause__ is None


@pytest.mark.parametrize("capabilities,native", [(("FP32", "BF16", "INT8"), True), (("FP32", "INT8"), False),
                                                 (RuntimeError("no such property"), True)])
def test_bf16_warns_only_where_the_cpu_has_no_native_bf16(monkeypatch, tmp_path, capabilities, native):
    core = _FakeCore(capabilities=capabilities)
    assert openvino_bf16_is_native(core) is native
    _fake_openvino(monkeypatch, core)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        open_graph(tmp_path / "m.xml", "openvino", "bf16")
        open_graph(tmp_path / "m.xml", "openvino", "fp32")  # fp32 never asks
    slow = [w for w in caught if issubclass(w.category, SlowPrecisionWarning)]
    assert len(slow) == (0 if native else 1)
    if slow:
        assert str(slow[0].message).startswith("bf16 on cpu: this CPU has no native bfloat16 kernels")
        assert "use precision fp32 (CLI: --precision fp32)" in str(slow[0].message)


# ------------------------------------------------------------------------------ OpenVINO, for real
def test_openvino_compiles_onnx_and_ir_and_fills_its_blob_cache(tmp_path):
    ov = pytest.importorskip("openvino")
    path = tiny_graph(tmp_path / "model.onnx")
    sess = open_graph(path, "openvino", threads=1)
    assert (sess.inputs, sess.outputs) == (["a", "b"], ["y", "z"])
    _check(sess.run({"a": A, "b": B}))
    ov.save_model(ov.convert_model(str(path)), str(tmp_path / "model.xml"), compress_to_fp16=False)
    blobs = tmp_path / "blobs"
    sess = open_graph(tmp_path / "model.xml", "openvino", "fp32", threads=1, blobs=blobs)
    first = sess.run({"a": A, "b": B})
    _check(first)
    sess.run({"a": -A, "b": B})
    _check(first)  # the first results were copied out of the request's buffers
    assert blobs.is_dir() and any(blobs.iterdir())  # OpenVINO wrote its compiled model there


def test_a_repeated_openvino_graph_opens_its_batch_and_computes_the_same(tmp_path):
    ov = pytest.importorskip("openvino")
    path = tiny_graph(tmp_path / "model.onnx")
    ov.save_model(ov.convert_model(str(path)), str(tmp_path / "model.xml"), compress_to_fp16=False)
    model = sessions._open_batch(ov, ov.Core(), tmp_path / "model.xml")
    assert [str(i.get_partial_shape()) for i in model.inputs] == ["[?,2,3]", "[?,2,3]"]
    assert [str(o.get_partial_shape()) for o in model.outputs] == ["[?,2,3]", "[?,2,3]"]
    blobs = tmp_path / "blobs"
    sess = open_graph(tmp_path / "model.xml", "openvino", threads=1, blobs=blobs, repeated=True)
    _check(sess.run({"a": A, "b": B}))
    sess.release()
    _check(sess.run({"a": A, "b": B}))  # its buffers allocated again after being handed back
    assert not blobs.exists()  # no compiled blob: a graph with an open batch compiles at once


def test_a_fixed_shape_openvino_graph_writes_each_run_into_arrays_of_its_own(tmp_path):
    ov = pytest.importorskip("openvino")
    path = tiny_graph(tmp_path / "model.onnx")
    ov.save_model(ov.convert_model(str(path)), str(tmp_path / "model.xml"), compress_to_fp16=False)
    sess = open_graph(tmp_path / "model.xml", "openvino", threads=1)
    first = sess.run({"a": A, "b": B})
    second = sess.run({"a": B, "b": A})
    _check(first)  # not overwritten by the second run
    np.testing.assert_allclose(second["y"], B + 2 * A, rtol=1e-6)
    assert not np.shares_memory(first["y"], second["y"]) and first["y"].flags.writeable
    sess.release()
    _check(sess.run({"a": A, "b": B}))


def test_openvino_cannot_compile_a_damaged_file(tmp_path):
    pytest.importorskip("openvino")
    path = tmp_path / "model.onnx"
    path.write_bytes(b"not an onnx graph")
    with pytest.raises(MonsterError) as e:
        open_graph(path, "openvino")
    assert str(e.value).startswith(f"OpenVINO cannot compile {path}: Unable to read the model: ")
    assert "\n" not in str(e.value) and "Exception from" not in str(e.value)  # the cause, not a source location
    with pytest.raises(MonsterError, match=r"OpenVINO cannot compile .*missing.xml: ir: Could not open the file"):
        open_graph(tmp_path / "missing.xml", "openvino")
    with pytest.raises(MonsterError, match=r"OpenVINO cannot compile .*missing.xml: ir: Could not open the file"):
        open_graph(tmp_path / "missing.xml", "openvino", repeated=True)


# ------------------------------------------------------------------------------ open_session on an entry
def _entry(root):
    return CacheEntry(root, CacheKey(weights="ab" * 32, variant="rt", encoder="vits", iters=2, max_disp=16,
                                     shape=(2, 3)))


def _onnx_entry(root):
    entry = _entry(root)
    with entry.building("onnx", exporter="test") as tmp:
        tiny_graph(tmp / "model.onnx")
        tiny_graph(tmp / "begin.onnx", sub=True)
    return entry


def test_open_session_opens_the_checked_onnx_graph(tmp_path):
    pytest.importorskip("onnxruntime")
    entry = _onnx_entry(tmp_path)
    sess = open_session(entry, "onnxruntime", threads=1)
    assert sess.path == entry.artefact("onnx") / "model.onnx"
    _check(sess.run({"a": A, "b": B}))
    begin = open_session(entry, "onnxruntime", graph="begin")
    assert begin.path == entry.artefact("onnx") / "begin.onnx"
    _check(begin.run({"a": A, "b": B}), sub=True)


def test_open_session_refuses_a_damaged_or_missing_artefact(tmp_path):
    pytest.importorskip("onnxruntime")
    entry = _onnx_entry(tmp_path)
    manifest = entry.verify("onnx")
    graph = entry.artefact("onnx") / "model.onnx"
    tiny_graph(graph, sub=True)  # another valid graph of the same size: only the sha256 tells
    with pytest.raises(CacheCorruptError, match=r": onnx/model.onnx does not match the sha256 its manifest records$"):
        open_session(entry, "onnxruntime")
    # A manifest the caller has checked already is not checked again (DeployedModel checks once per entry).
    _check(open_session(entry, "onnxruntime", verified=manifest).run({"a": A, "b": B}), sub=True)
    with pytest.raises(FileNotFoundError, match=r"has no openvino-int8 artefact$"):
        open_session(entry, "openvino", "int8")


@pytest.mark.parametrize("precision,artefact", [("fp32", "openvino"), ("bf16", "openvino"),
                                                ("int8", "openvino-int8")])
def test_open_session_gives_openvino_a_blob_cache_per_precision_and_threads(monkeypatch, tmp_path, precision,
                                                                           artefact):
    entry = _entry(tmp_path)
    with entry.building(artefact, openvino_config={"NUM_STREAMS": 1}) as tmp:
        (tmp / "model.xml").write_text("<net/>")
        (tmp / "model.bin").write_bytes(b"\0" * 8)
    calls = []
    monkeypatch.setattr(sessions, "open_graph", lambda *args: calls.append(args) or "session")
    assert open_session(entry, "openvino", precision, threads=2, graph="step-stereo", repeated=True) == "session"
    assert open_session(entry, "openvino", precision) == "session"
    folder = entry.artefact(artefact)
    assert calls == [
        (folder / "step-stereo.xml", "openvino", precision, 2, entry.path / "openvino-blobs" / f"{precision}-t2",
         {"NUM_STREAMS": 1}, True),
        (folder / "model.xml", "openvino", precision, None, entry.path / "openvino-blobs" / f"{precision}-t0",
         {"NUM_STREAMS": 1}, False),
    ]
    (folder / "model.bin").write_bytes(b"\1" * 8)
    with pytest.raises(CacheCorruptError, match=rf"{artefact}/model.bin does not match the sha256"):
        open_session(entry, "openvino", precision)
    assert len(calls) == 2  # nothing opened from a damaged artefact


def test_open_session_runs_an_openvino_entry(tmp_path):
    ov = pytest.importorskip("openvino")
    entry = _onnx_entry(tmp_path)
    with entry.building("openvino") as tmp:
        ov.save_model(ov.convert_model(str(entry.artefact("onnx") / "model.onnx")), str(tmp / "model.xml"),
                      compress_to_fp16=False)
    sess = open_session(entry, "openvino", "fp32", threads=1)
    assert sess.path == entry.artefact("openvino") / "model.xml"
    _check(sess.run({"a": A, "b": B}))
    assert (entry.path / "openvino-blobs" / "fp32-t1").is_dir()
