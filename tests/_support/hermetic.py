"""An empty machine state for every test and every process it starts (pytest hooks and fixtures that
``tests/conftest.py`` takes in).

* Each test runs with its own ``HOME``, XDG folders, Hugging Face home, ``$MONSTERPP_CACHE``, torch and
  matplotlib folders, all in a fresh temporary folder, and without the variables a caller's shell may have
  set for the library (weights, offline mode, endpoints, torchrun's ranks). Tests start their subprocesses
  with ``os.environ`` (or a copy of it), so those inherit the same empty state. Nothing a test finds was
  left by an earlier test or by this machine's past: no licence already shown, no download, no export.
* Expensive artefacts are shared on purpose, by session or module fixtures that name their folders (the
  runtime tests' export cache, trained toy weights), never through the user's folders.
* The user's real state folders (``HOME`` and its cache and config folders, the Hugging Face home and the
  library's state folder as the environment named them when the session started) are listed before the
  first test and after the last; a file created, changed or removed there fails the run, naming it.
* ``--order reverse`` or ``--order shuffle[:SEED]`` reorders the collected files and the tests within each
  file, to show that no test depends on what another one left behind.
"""

from __future__ import annotations

import os
import pwd
import random
import shutil
import tempfile
from pathlib import Path
from typing import Dict, List, Optional, Tuple

import pytest

#: Variables that point at per-user state; each test gets a fresh folder for every one of them.
STATE_VARS = {
    "HOME": "home",
    "XDG_CACHE_HOME": "home/.cache",
    "XDG_CONFIG_HOME": "home/.config",
    "XDG_DATA_HOME": "home/.local/share",
    "XDG_STATE_HOME": "home/.local/state",
    "HF_HOME": "home/.cache/huggingface",
    "MONSTERPP_CACHE": "monsterpp-state",
    "TORCH_HOME": "home/.cache/torch",
    "MPLCONFIGDIR": "home/.config/matplotlib",
}
#: Variables a caller's shell may set that change what the library or its dependencies do; removed.
CLEARED_VARS = (
    "MONSTERPP_WEIGHTS", "MONSTERPP_DEFAULT_WEIGHTS", "MONSTERPP_THREADS",
    "HF_HUB_CACHE", "HUGGINGFACE_HUB_CACHE", "HF_ENDPOINT", "HF_HUB_OFFLINE", "TRANSFORMERS_OFFLINE",
    "HF_TOKEN", "HUGGING_FACE_HUB_TOKEN",
    "RANK", "WORLD_SIZE", "LOCAL_RANK", "LOCAL_WORLD_SIZE", "MASTER_ADDR", "MASTER_PORT",
    # a sourced ROS 2 (the node's tests set their own domain, discovery range, middleware profile and log folder)
    "ROS_DOMAIN_ID", "ROS_LOCALHOST_ONLY", "ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_STATIC_PEERS", "RMW_IMPLEMENTATION",
    "FASTDDS_DEFAULT_PROFILES_FILE", "FASTRTPS_DEFAULT_PROFILES_FILE", "ROS_LOG_DIR", "ROS_HOME",
)

Snapshot = Dict[str, Tuple[bool, int, int]]

# The session's real state, as the environment named it before any test ran.
_REAL: Dict[str, object] = {}


def real_state_roots() -> Tuple[List[Path], List[Path]]:
    """``(walked, listed)``: the folders whose whole tree is compared (the Hugging Face home, the library's
    state folder) and those compared one level deep (``HOME``, its cache and config folders), as the
    environment names them."""
    env = os.environ
    home = Path(env.get("HOME") or os.path.expanduser("~"))
    cache = Path(env.get("XDG_CACHE_HOME") or home / ".cache")
    hf_home = Path(env.get("HF_HOME") or cache / "huggingface")
    walked = [hf_home, Path(env.get("MONSTERPP_CACHE") or hf_home / "monsterpp")]
    if env.get("HF_HUB_CACHE"):
        walked.append(Path(env["HF_HUB_CACHE"]))
    listed = [home, cache, Path(env.get("XDG_CONFIG_HOME") or home / ".config")]
    # A process started with a cleaned environment finds HOME in the password database instead.
    account = Path(pwd.getpwuid(os.getuid()).pw_dir)
    if account != home:
        walked.append(account / ".cache" / "huggingface")
        listed += [account, account / ".cache", account / ".config"]
    return walked, listed


def _stat(path: Path, snap: Snapshot) -> None:
    try:
        st = os.lstat(path)
    except OSError:
        return
    snap[str(path)] = (os.path.isdir(path) and not os.path.islink(path), st.st_size, st.st_mtime_ns)


def snapshot(walked: List[Path], listed: List[Path]) -> Snapshot:
    """Kind, size and modification time of every entry below ``walked`` and directly in ``listed``."""
    snap: Snapshot = {}
    for root in walked:
        _stat(root, snap)
        for folder, dirs, files in os.walk(root):
            for name in dirs + files:
                _stat(Path(folder) / name, snap)
    for root in listed:
        _stat(root, snap)
        try:
            names = os.listdir(root)
        except OSError:
            continue
        for name in names:
            _stat(root / name, snap)
    return snap


def changes(before: Snapshot, after: Snapshot) -> List[str]:
    """One line per path created, removed or changed between two snapshots, sorted."""
    out = []
    for path in sorted(set(before) | set(after)):
        if path not in before:
            out.append(f"created {path}")
        elif path not in after:
            out.append(f"removed {path}")
        elif before[path] != after[path] and not before[path][0]:
            out.append(f"changed {path}")
        elif before[path] != after[path]:
            out.append(f"changed {path} (its listing)")
    return out


def state_environ(root: Path) -> Dict[str, Optional[str]]:
    """The environment of an empty machine state under ``root``: each state variable a fresh folder there
    (created), each cleared variable ``None`` (to be removed)."""
    env: Dict[str, Optional[str]] = {var: None for var in CLEARED_VARS}
    for var, rel in STATE_VARS.items():
        path = root / rel
        path.mkdir(parents=True, exist_ok=True)
        env[var] = str(path)
    return env


def isolate(monkeypatch: pytest.MonkeyPatch, root: Path) -> Path:
    """Give this test an empty machine state under ``root`` (undone after it); returns its ``HOME``."""
    for var, value in state_environ(root).items():
        if value is None:
            monkeypatch.delenv(var, raising=False)
        else:
            monkeypatch.setenv(var, value)
    return root / STATE_VARS["HOME"]


def _apply(environ: Dict[str, Optional[str]]) -> None:
    for var, value in environ.items():
        if value is None:
            os.environ.pop(var, None)
        else:
            os.environ[var] = value


# ------------------------------------------------------------------------------------ pytest hooks
def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--order", default="", metavar="reverse|shuffle[:SEED]",
                     help="run the collected files, and the tests within each file, reversed or shuffled "
                          "(shuffle without a seed picks one and prints it)")


def _order_spec(config: pytest.Config) -> Tuple[str, Optional[int]]:
    workerinput = getattr(config, "workerinput", None)  # a pytest-xdist worker: the controller's choice
    if workerinput is not None and "monsterpp_order" in workerinput:
        kind, seed = workerinput["monsterpp_order"]
        return kind, seed
    spec = config.getoption("--order") or ""
    kind, _, seed = spec.partition(":")
    if kind not in ("", "reverse", "shuffle") or (seed and (kind != "shuffle" or not seed.isdigit())):
        raise pytest.UsageError(f"--order takes reverse, shuffle or shuffle:SEED, not {spec!r}")
    if kind == "shuffle" and not seed:
        return kind, random.SystemRandom().randrange(1 << 31)
    return kind, int(seed) if seed else None


def pytest_configure(config: pytest.Config) -> None:
    config._monsterpp_order = _order_spec(config)  # type: ignore[attr-defined]
    walked, listed = real_state_roots()
    _REAL.update(home=Path(os.environ.get("HOME") or os.path.expanduser("~")), walked=walked, listed=listed,
                 before=snapshot(walked, listed))
    # Collection and session or module fixtures (which are set up before any test's own state) run on an
    # empty state of the session's, so that not even they reach the user's folders.
    session_root = Path(tempfile.mkdtemp(prefix="monsterpp-test-state-"))
    _REAL.update(saved_environ={var: os.environ.get(var) for var in (*STATE_VARS, *CLEARED_VARS)},
                 session_root=session_root)
    _apply(state_environ(session_root))


def pytest_unconfigure(config: pytest.Config) -> None:
    _apply(_REAL.pop("saved_environ", {}))  # type: ignore[arg-type]
    root = _REAL.pop("session_root", None)
    if root is not None:
        shutil.rmtree(root, ignore_errors=True)


@pytest.hookimpl(optionalhook=True)
def pytest_configure_node(node) -> None:
    """pytest-xdist: every worker orders its collection as the controller chose (one seed for all)."""
    node.workerinput["monsterpp_order"] = list(node.config._monsterpp_order)  # type: ignore[attr-defined]


def pytest_report_header(config: pytest.Config) -> Optional[str]:
    kind, seed = config._monsterpp_order  # type: ignore[attr-defined]
    if kind:
        return f"test order: {kind}" + (f" (seed {seed}; repeat with --order shuffle:{seed})" if seed is not None
                                        else "")
    return None


def pytest_collection_modifyitems(config: pytest.Config, items: List[pytest.Item]) -> None:
    kind, seed = config._monsterpp_order  # type: ignore[attr-defined]
    if not kind:
        return
    files: Dict[str, List[pytest.Item]] = {}
    for item in items:  # grouped by file, so that module fixtures are still built once per file
        files.setdefault(str(item.path), []).append(item)
    groups = list(files.values())
    if kind == "reverse":
        groups = [g[::-1] for g in groups[::-1]]
    else:
        rng = random.Random(seed)
        rng.shuffle(groups)
        for group in groups:
            rng.shuffle(group)
    items[:] = [item for group in groups for item in group]


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    if "before" not in _REAL:
        return
    found = changes(_REAL["before"], snapshot(_REAL["walked"], _REAL["listed"]))  # type: ignore[arg-type]
    if not found:
        return
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    lines = ["the user's real state folders changed while the tests ran: a test wrote there (every test must use "
             "a state of its own), or another process of this user ran meanwhile (a monsterpp command beside the "
             "suite writes its licence notice and caches there):"] + found[:40]
    if len(found) > 40:
        lines.append(f"... and {len(found) - 40} more")
    if reporter is not None:
        reporter.write_sep("=", "machine state touched", red=True)
        for line in lines:
            reporter.write_line(line)
    else:
        print("\n".join(lines))
    session.exitstatus = pytest.ExitCode.TESTS_FAILED


def real_home() -> Path:
    """``HOME`` as it was when the session started (before any test's own)."""
    return _REAL["home"]  # type: ignore[return-value]


@pytest.fixture(autouse=True)
def empty_machine_state(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> Path:
    """This test's own empty ``HOME`` (and every other state folder under the same root; see STATE_VARS)."""
    return isolate(monkeypatch, tmp_path_factory.mktemp("state", numbered=True))
