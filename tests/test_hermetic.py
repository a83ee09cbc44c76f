"""The suite's empty machine state (tests/_support/hermetic.py): each test's own folders, inherited by its
subprocesses; the licence notice on a new and on a used machine; the guard over the user's real folders;
--order."""

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from monsterpp.runtimes.cache import cache_root
from monsterpp.weights.catalogue import WEIGHTS
from monsterpp.weights.env import hub_cache_dir, show_licence_once, state_dir

from _support.hermetic import CLEARED_VARS, STATE_VARS, isolate, real_home

TESTS = Path(__file__).resolve().parent
NOTICE = "are licensed under the Apache License 2.0"
WHERE = ("from monsterpp.weights.env import state_dir, hub_cache_dir\n"
         "from monsterpp.runtimes.cache import cache_root\n"
         "import os\n"
         "print(os.path.expanduser('~'), state_dir(), hub_cache_dir(), cache_root(), sep='\\n')\n")


def test_every_state_folder_is_this_tests_own_empty_one_and_subprocesses_inherit_it(empty_machine_state):
    home = empty_machine_state
    root = home.parent
    assert os.environ["HOME"] == str(home) and real_home() != home
    assert [f for _, _, files in os.walk(root) for f in files] == []  # nothing left by anyone
    for var in STATE_VARS:
        assert Path(os.environ[var]).is_relative_to(root), var
    assert not set(CLEARED_VARS) & set(os.environ)
    here = [os.path.expanduser("~"), str(state_dir()), str(hub_cache_dir()), str(cache_root())]
    assert all(Path(p).is_relative_to(root) for p in here), here
    out = subprocess.run([sys.executable, "-c", WHERE], capture_output=True, text=True, check=True).stdout
    assert out.split() == here


def _load_default() -> str:
    """stderr of a new process that loads the embedded default model."""
    code = "import monsterpp\nmonsterpp.load_model('default')\n"
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    return res.stderr


def test_the_licence_notice_on_a_new_machine_then_never_again(tmp_path, monkeypatch):
    first = _load_default()
    assert NOTICE in first and "(shown once per machine)" in first, first
    assert NOTICE not in _load_default()
    # A machine where the notice was shown before (here, in this process): the first command is silent.
    isolate(monkeypatch, tmp_path / "used")
    show_licence_once(WEIGHTS["default"])
    assert NOTICE not in _load_default()


# ------------------------------------------------------------------------- the guard and --order
CONFTEST = f"""
import sys
sys.path.insert(0, {str(TESTS)!r})
from _support.hermetic import (empty_machine_state, pytest_addoption, pytest_collection_modifyitems,
                               pytest_configure, pytest_report_header, pytest_sessionfinish, pytest_unconfigure)
"""
CASES = """
import os
from _support.hermetic import real_home

def test_a_writes_in_its_own_home():
    with open(os.path.join(os.environ["HOME"], "notes"), "w") as f:
        f.write("mine")
    assert "MONSTERPP_WEIGHTS" not in os.environ

def test_b_leaks_into_the_real_hub_cache():
    path = real_home() / ".cache" / "huggingface" / "token"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("leaked")

def test_c():
    pass

def test_d():
    pass
"""


@pytest.fixture
def inner_suite(tmp_path):
    suite = tmp_path / "suite"
    suite.mkdir()
    (suite / "conftest.py").write_text(textwrap.dedent(CONFTEST))
    (suite / "test_cases.py").write_text(textwrap.dedent(CASES))

    def run(*args):
        env = dict(os.environ, MONSTERPP_WEIGHTS="/set/by/the/caller")
        return subprocess.run([sys.executable, "-m", "pytest", "-p", "no:cacheprovider", *args, str(suite)],
                              capture_output=True, text=True, cwd=suite, env=env, timeout=120)
    return run


def test_a_write_into_the_real_state_folders_fails_the_run_and_names_the_file(inner_suite, empty_machine_state):
    res = inner_suite("-q")
    assert res.returncode == 1 and "4 passed" in res.stdout, res.stdout + res.stderr
    hf = empty_machine_state / ".cache" / "huggingface"
    assert "machine state touched" in res.stdout and f"created {hf / 'token'}" in res.stdout, res.stdout
    assert "notes" not in res.stdout  # the test's own HOME is not the user's


def test_a_clean_run_passes(inner_suite):
    res = inner_suite("-q", "-k", "not leaks")
    assert res.returncode == 0 and "3 passed" in res.stdout and "touched" not in res.stdout, res.stdout


def _order(res):
    return [line.split("::")[1].split()[0] for line in res.stdout.splitlines() if "::test_" in line]


def test_order_reverse_and_shuffle(inner_suite):
    assert _order(inner_suite("-v", "-k", "not leaks")) == ["test_a_writes_in_its_own_home", "test_c", "test_d"]
    assert _order(inner_suite("-v", "-k", "not leaks", "--order", "reverse")) == [
        "test_d", "test_c", "test_a_writes_in_its_own_home"]
    shuffled = [_order(inner_suite("-v", "--order", f"shuffle:{seed}")) for seed in (1, 1, 2, 3, 4)]
    assert shuffled[0] == shuffled[1] and len({tuple(s) for s in shuffled}) > 1
    assert all(sorted(s) == ["test_a_writes_in_its_own_home", "test_b_leaks_into_the_real_hub_cache", "test_c",
                             "test_d"] for s in shuffled)
    res = inner_suite("--order", "sideways")
    assert res.returncode == 4 and "--order takes reverse, shuffle or shuffle:SEED, not 'sideways'" in res.stderr
