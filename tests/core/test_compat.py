"""monsterpp.core.compat: the modules' old import paths work for one release, each with a DeprecationWarning
that names the new path, and give the very module (or, for a module split in two, its names)."""

from __future__ import annotations

import importlib
import subprocess
import sys

import pytest

import monsterpp
from monsterpp.core.compat import MOVED


@pytest.mark.parametrize("old", sorted(MOVED))
def test_every_old_path_warns_and_gives_the_new_module(old):
    # A new process: an old path imported once stays in sys.modules, and warns only on its first import.
    code = (f"import warnings, importlib\n"
            f"import monsterpp\n"
            f"with warnings.catch_warnings(record=True) as seen:\n"
            f"    warnings.simplefilter('always')\n"
            f"    module = importlib.import_module({old!r})\n"
            f"print([str(w.message) for w in seen if w.category is DeprecationWarning])\n"
            f"print(module is importlib.import_module({MOVED[old][0]!r}))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    messages, same = out.stdout.splitlines()[-2:]
    assert f"{old} moved to {MOVED[old][0]}; import it from there" in messages
    assert same == ("True" if len(MOVED[old]) == 1 else "False")


def test_a_split_module_finds_each_name_in_its_new_home():
    with pytest.warns(DeprecationWarning, match=r"monsterpp\.shards moved to monsterpp\.jobs\.shards"):
        shards = importlib.import_module("monsterpp.shards")
    from monsterpp.core.device import resolve_device
    from monsterpp.core.distributed import ShardEnv
    from monsterpp.jobs.shards import shard_range

    assert (shards.ShardEnv, shards.shard_range, shards.resolve_device) == (ShardEnv, shard_range, resolve_device)
    with pytest.raises(AttributeError, match=r"moved to monsterpp\.jobs\.shards, .* has no attribute 'nothing'"):
        shards.nothing


def test_the_depth_conversions_from_their_old_module_and_the_facade():
    from monsterpp.io.depth import disparity_to_depth

    with pytest.warns(DeprecationWarning, match=r"monsterpp\.inference\.disparity_to_depth moved to "
                                                r"monsterpp\.io\.depth\.disparity_to_depth"):
        from monsterpp.inference import disparity_to_depth as old
    assert old is disparity_to_depth and monsterpp.disparity_to_depth is disparity_to_depth
    with pytest.raises(ImportError):
        from monsterpp.inference import TorchRunner  # noqa: F401  (dead, removed)


def test_an_old_top_level_module_by_attribute():
    code = ("import warnings, monsterpp\n"
            "warnings.simplefilter('error', DeprecationWarning)\n"
            "try:\n    monsterpp.config.tiny_config\nexcept DeprecationWarning as e:\n    print(e)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert "monsterpp.config moved to monsterpp.core.config" in out.stdout, out.stderr
