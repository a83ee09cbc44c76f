"""The documentation site builds with ``mkdocs build --strict``, and the README stays short and lists
every page of the site and every extra."""

from __future__ import annotations

import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path
from typing import List

import pytest

ROOT = Path(__file__).resolve().parents[2]
README_MAX_LINES = 250


def _missing_docs_packages() -> list:
    needed = {"mkdocs": "mkdocs", "material": "mkdocs-material", "mkdocstrings": "mkdocstrings",
              "mkdocstrings_handlers.python": "mkdocstrings-python"}
    missing = []
    for module, package in needed.items():
        try:
            found = importlib.util.find_spec(module) is not None
        except ModuleNotFoundError:
            found = False
        if not found:
            missing.append(package)
    return missing


def test_site_builds_strict(tmp_path):
    missing = _missing_docs_packages()
    if missing:
        why = (f"the docs extra installs nothing on Python {sys.version_info[0]}.{sys.version_info[1]} "
               "(its tools need >= 3.11)" if sys.version_info < (3, 11) else "pip install -e '.[docs]'")
        pytest.skip(f"MkDocs is not installed (missing {', '.join(missing)}): {why}")
    site = tmp_path / "site"
    env = dict(os.environ, NO_MKDOCS_2_WARNING="1")
    proc = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(site)],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    log = proc.stdout + proc.stderr
    assert proc.returncode == 0, "mkdocs build --strict failed:\n" + log[-6000:]
    # The generated pages have their generated content.
    cli = (site / "reference" / "cli.html").read_text(encoding="utf-8")
    for command in ("monsterpp predict", "monsterpp train", "monsterpp weights list", "--max-memory"):
        assert command in cli, f"the command-line reference lacks {command!r}"
    assert "cli-reference" not in cli
    dev = (site / "development.html").read_text(encoding="utf-8")
    assert "inference/" in dev and "Jobs: streams over many items" in dev and "package-layout" not in dev
    api = (site / "reference" / "api" / "io.html").read_text(encoding="utf-8")
    assert "disparity_to_pointcloud" in api and "StereoBag" in api
    api = (site / "reference" / "api" / "inference.html").read_text(encoding="utf-8")
    for name in ("Predictor", "padded_runner", "time_budget", "open_predictor", "prepare_pair", "clear_predictors"):
        assert name in api, f"the inference reference lacks {name!r}"
    assert "TorchRunner" not in api


def test_readme_is_short():
    lines = (ROOT / "README.md").read_text(encoding="utf-8").splitlines()
    assert len(lines) <= README_MAX_LINES, (
        f"README.md has {len(lines)} lines (at most {README_MAX_LINES}); move the details into a page under docs/")


def test_readme_links_exist():
    """Relative links of the README (shown on GitHub, outside the site) point at files that exist."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    bad = []
    for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", text):
        if "://" in target:
            continue
        if not (ROOT / target).exists():
            bad.append(target)
    assert not bad, f"README.md links to missing files: {bad}"


def _readme_section(title: str) -> str:
    """The text of the README's ``## title`` section, up to the next ``## `` heading."""
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    m = re.search(rf"^## {re.escape(title)}\n(.*?)(?=^## |\Z)", text, re.M | re.S)
    assert m, f"README.md has no '## {title}' section"
    return m.group(1)


def test_readme_documentation_table_links_every_page():
    """Every page of the site's top level (``docs/*.md``; the reference pages are reached from the
    command-line and Python API pages) is a row of the README's documentation table."""
    pages = sorted(f"docs/{p.name}" for p in (ROOT / "docs").glob("*.md"))
    assert "docs/index.md" in pages
    linked = set(re.findall(r"^\| \[[^\]]+\]\((docs/[^)#\s]+)\)", _readme_section("Documentation"), re.M))
    missing = [page for page in pages if page not in linked]
    assert not missing, f"README.md's documentation table lacks {missing}"


def _extras() -> List[str]:
    """The extras of ``pyproject.toml`` (``[project.optional-dependencies]``), read as text: ``tomllib`` is
    Python 3.11+, and the package supports 3.9."""
    text = (ROOT / "pyproject.toml").read_text(encoding="utf-8")
    m = re.search(r"^\[project\.optional-dependencies\]\n(.*?)(?=^\[|\Z)", text, re.M | re.S)
    assert m, "pyproject.toml has no [project.optional-dependencies]"
    return re.findall(r"^([A-Za-z0-9][A-Za-z0-9._-]*)\s*=", m.group(1), re.M)


def test_readme_extras_table_has_every_extra():
    extras = _extras()
    assert {"dev", "docs"} <= set(extras)
    rows = re.findall(r"^\| `([^`]+)` \|", _readme_section("Install"), re.M)
    missing = [extra for extra in extras if extra not in rows]
    assert not missing, f"README.md's extras table (under Install) lacks {missing}"
    site = re.findall(r"^\| `([^`]+)` \|", (ROOT / "docs" / "index.md").read_text(encoding="utf-8"), re.M)
    missing = [extra for extra in extras if extra not in site]
    assert not missing, f"docs/index.md's extras table lacks {missing}"
