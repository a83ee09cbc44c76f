"""monsterpp.core.registry: the one Registry type (lookup, aliases, errors, the mapping protocol)."""

import pytest

from monsterpp.core.errors import MonsterError, UnknownNameError, WeightsError
from monsterpp.core.registry import Registry


def test_register_get_names_and_aliases():
    reg = Registry("colour", normalize=str.lower)
    reg.register("Red", 1, aliases=("crimson",))

    @reg.register("blue")
    def blue():
        return 2

    assert reg.get("RED") == 1 and reg.get("Crimson") == 1 and reg["blue"] is blue
    assert reg.names() == ["blue", "red"] and len(reg) == 2 and "crimson" in reg and "green" not in reg
    assert reg.key("CRIMSON") == "red" and reg.find("green") is None and reg.get("green", 0) == 0
    with pytest.raises(ValueError, match="colour 'red' is registered already"):
        reg.register("red", 3)
    reg.register("red", 3, replace=True)
    assert reg.get("red") == 3
    assert reg.unregister("blue") is blue and reg.unregister("blue") is None and reg.names() == ["red"]


def test_unknown_names_list_the_known_ones_and_the_closest():
    reg = Registry("recipe")
    for name in ("kitti", "sceneflow"):
        reg.register(name, {})
    with pytest.raises(UnknownNameError) as e:
        reg.get("kiti")
    assert str(e.value) == "unknown recipe 'kiti'; known: kitti, sceneflow (did you mean 'kitti'?)"
    assert isinstance(e.value, (MonsterError, ValueError))
    assert str(reg.unknown("zzz", " (and more)")) == "unknown recipe 'zzz'; known: kitti, sceneflow (and more)"


def test_a_registry_raises_its_own_error_type():
    reg = Registry("weights", error=WeightsError)
    with pytest.raises(WeightsError, match="unknown weights 'x'"):
        reg.get("x")


def test_mapping_protocol_serves_monkeypatch(monkeypatch):
    reg = Registry("thing")
    monkeypatch.setitem(reg, "a", 1)
    assert reg.get("a") == 1
    monkeypatch.undo()
    assert "a" not in reg
    with pytest.raises(KeyError):
        del reg["a"]
