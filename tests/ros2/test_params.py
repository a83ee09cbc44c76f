"""The node's parameters: one table for the ROS parameters, the flags and the params YAML; every value
checked with a message naming the parameter (:mod:`monsterpp.ros2.params`)."""

from __future__ import annotations

import argparse
import dataclasses

import pytest

from monsterpp.cli.ros2 import add_flags, flag_values
from monsterpp.core.errors import InputError
from monsterpp.ros2.params import PARAMS, NodeParams, params_yaml

yaml = pytest.importorskip("yaml", reason="reads the params YAML (pip install pyyaml)")


def test_the_dataclass_has_one_field_per_parameter_with_its_default():
    fields = {f.name: f.default for f in dataclasses.fields(NodeParams)}
    assert fields == {p.name: p.default for p in PARAMS}
    assert NodeParams.from_values({}) == NodeParams()


@pytest.mark.parametrize("values, message", [
    ({"scale": 0.0}, "parameter scale must be above 0, got 0.0"),
    ({"scale": 1.5}, "parameter scale must be at most 1, got 1.5"),
    ({"iters": 2.5}, "parameter iters takes a number (an integer), got 2.5"),
    ({"warm_start": "yes"}, "parameter warm_start takes bool, got 'yes'"),
    ({"qos": "fast"}, "parameter qos is one of sensor_data, reliable, system_default, got 'fast'"),
    ({"runtime": "tensorrt"}, "parameter runtime is one of onnxruntime, openvino, torch, got 'tensorrt'"),
    ({"scael": 0.5}, "unknown parameter scael; the node's: weights, runtime"),
    ({"focal": 500.0}, "parameters focal and baseline go together"),
    ({"width": 640}, "parameters width and height go together"),
    ({"rectify": True, "focal": 1.0, "baseline": 0.1}, "parameter rectify takes the raw cameras from camera_info"),
    ({"lr_check": True}, "parameter lr_check multiplies the published confidence"),
])
def test_bad_values_are_refused_naming_the_parameter(values, message):
    with pytest.raises(InputError) as e:
        NodeParams.from_values(values)
    assert str(e.value).startswith(message)


def test_an_integer_is_a_double_and_the_options_follow_the_parameters():
    p = NodeParams.from_values({"scale": 1, "focal": 700, "baseline": 0.12, "max_depth": 30,
                                "publish_confidence": True, "min_confidence": 0.5})
    assert p.scale == 1.0 and isinstance(p.scale, float)
    o = p.extra_options()
    assert (o.focal, o.baseline, o.doffs, o.max_depth, o.min_confidence, o.confidence) == (700.0, 0.12, 0.0, 30.0,
                                                                                          0.5, True)
    assert NodeParams().extra_options().explicit_geometry is False
    assert p.changed() == {"focal": 700.0, "baseline": 0.12, "max_depth": 30.0, "publish_confidence": True,
                           "min_confidence": 0.5}


def test_every_parameter_is_a_flag_that_sets_it():
    parser = argparse.ArgumentParser()
    add_flags(parser)
    args = parser.parse_args(["--scale", "0.5", "--no-warm-start", "--publish-points", "--runtime", "openvino",
                              "--iters", "6"])
    assert flag_values(args) == {"scale": 0.5, "warm_start": False, "publish_points": True, "runtime": "openvino",
                                 "iters": 6}
    assert flag_values(parser.parse_args([])) == {}
    for p in PARAMS:
        assert ("--" + p.name.replace("_", "-")) in parser.format_help()


def test_the_params_yaml_holds_every_parameter_and_reads_back_as_ros_reads_it():
    text = params_yaml(values={"runtime": "openvino", "scale": 0.5})
    data = yaml.safe_load(text)["/**"]["ros__parameters"]
    assert list(data) == [p.name for p in PARAMS]
    assert NodeParams.from_values(data) == NodeParams(runtime="openvino", scale=0.5)


def test_the_shipped_params_file_is_the_defaults_and_the_launch_file_runs_the_node_with_it(monkeypatch):
    """The launch file is run against stand-ins of ROS's launch classes (no ROS installation here): its
    command is ``monsterpp ros2`` in the namespace with the params file beside it."""
    import runpy
    import sys
    import types

    from monsterpp.ros2 import LAUNCH_FILE, PARAMS_FILE

    with open(PARAMS_FILE) as f:
        assert f.read() == params_yaml()

    class Arg:
        def __init__(self, name, default_value="", description=""):
            self.name, self.default = name, default_value

    class Config:
        def __init__(self, name):
            self.name = name

    class Process:
        def __init__(self, cmd, **kw):
            self.cmd, self.kw = cmd, kw

    stubs = {"launch": types.SimpleNamespace(LaunchDescription=list),
             "launch.actions": types.SimpleNamespace(DeclareLaunchArgument=Arg, ExecuteProcess=Process),
             "launch.substitutions": types.SimpleNamespace(LaunchConfiguration=Config)}
    for name, module in stubs.items():
        monkeypatch.setitem(sys.modules, name, module)
    actions = runpy.run_path(LAUNCH_FILE)["generate_launch_description"]()
    defaults = {a.name: a.default for a in actions if isinstance(a, Arg)}
    (proc,) = [a for a in actions if isinstance(a, Process)]

    def resolve(part):
        if isinstance(part, list):
            return "".join(resolve(p) for p in part)
        return defaults[part.name] if isinstance(part, Config) else part

    assert [resolve(p) for p in proc.cmd] == ["monsterpp", "ros2", "--ros-args", "-r", "__ns:=/stereo",
                                              "--params-file", PARAMS_FILE]


def test_the_dds_profile_is_used_unless_the_environment_names_one_or_another_middleware(monkeypatch):
    from monsterpp.ros2 import DDS_PROFILE, use_dds_profile

    for name in ("FASTDDS_DEFAULT_PROFILES_FILE", "RMW_IMPLEMENTATION"):
        monkeypatch.delenv(name, raising=False)
    use_dds_profile()
    import os

    assert os.environ["FASTDDS_DEFAULT_PROFILES_FILE"] == DDS_PROFILE and os.path.isfile(DDS_PROFILE)
    monkeypatch.setenv("FASTDDS_DEFAULT_PROFILES_FILE", "/mine.xml")
    use_dds_profile()
    assert os.environ["FASTDDS_DEFAULT_PROFILES_FILE"] == "/mine.xml"
    monkeypatch.delenv("FASTDDS_DEFAULT_PROFILES_FILE")
    monkeypatch.setenv("RMW_IMPLEMENTATION", "rmw_cyclonedds_cpp")
    use_dds_profile()
    assert "FASTDDS_DEFAULT_PROFILES_FILE" not in os.environ


def test_the_docs_table_lists_every_parameter_with_its_default():
    import re
    from pathlib import Path

    from monsterpp.ros2.params import yaml_value

    text = (Path(__file__).resolve().parents[2] / "docs" / "ros2.md").read_text()
    rows = {}
    for line in text.splitlines():
        m = re.match(r"^\| ((?:`\w+`(?:, )?)+) \| `([^`]*)` \|", line)
        if m:
            for name in re.findall(r"`(\w+)`", m.group(1)):
                rows[name] = m.group(2)
    for p in PARAMS:
        assert p.name in rows, f"docs/ros2.md has no row for {p.name}"
        want = yaml_value(p.default)  # a string without its quotes, except the empty one
        assert rows[p.name] == (want if p.default == "" else want.strip('"')), p.name
