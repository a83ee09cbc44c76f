"""MkDocs hook: where things live, drawn at build time from ``src/monsterpp/``.

``docs/development.md`` holds the marker ``<!-- package-layout -->`` and, below it, the table of layers; this
hook replaces the marker with the package's tree, top layer first in the order of that table, one line per
package: the first line of its ``__init__`` docstring, read from the source (nothing is imported), so the
tree can neither omit a package nor drift from what the package says of itself.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path
from typing import List, Tuple

MARKER = "<!-- package-layout -->"
PAGE = "development.md"
PACKAGE = Path(__file__).resolve().parents[2] / "src" / "monsterpp"
TOP = [("__init__.py", "The public API, its names loaded on first use."),
       ("__main__.py", "`python -m monsterpp`."), ("version.py", "The version.")]


def summary(path: Path) -> str:
    """The first line of the docstring of ``path``, Sphinx roles and double backticks made plain code."""
    try:
        doc = ast.get_docstring(ast.parse(path.read_text(encoding="utf-8"))) or ""
    except (SyntaxError, UnicodeDecodeError, OSError):
        return ""
    line = doc.strip().split("\n")[0].strip().replace("``", "`")
    return re.sub(r":(?:py:)?\w+:`~?([^`]+)`", r"`\1`", line)


def layer_order(markdown: str) -> List[str]:
    """The packages of the page's table of layers (``| layer | parts | ... |``), top to bottom."""
    order: List[str] = []
    section = markdown.split("## Layers", 1)[-1]
    for row in section.splitlines():
        cells = [c.strip() for c in row.strip().strip("|").split("|")]
        if len(cells) < 3 or not row.lstrip().startswith("|"):
            continue
        order += [name.rstrip("/") for name in re.findall(r"`([a-z0-9_]+)/`", cells[1])]
    return order


def entries(order: List[str], root: Path = PACKAGE) -> List[Tuple[str, str]]:
    """``(name/, summary)`` for each package of ``root``: those of ``order`` first, in its order, then any other."""
    packages = sorted(p.name for p in root.iterdir() if (p / "__init__.py").is_file())
    ranked = [p for p in order if p in packages] + [p for p in packages if p not in order]
    return [(f"{p}/", summary(root / p / "__init__.py")) for p in ranked]


def render(markdown: str) -> str:
    rows = TOP + entries(layer_order(markdown))
    width = max(len(name) for name, _ in rows) + 2
    lines = ["```text", "src/monsterpp/"] + [f"  {name.ljust(width)}{text}" for name, text in rows] + ["```"]
    return "\n".join(lines) + "\n"


def on_page_markdown(markdown: str, page, config, files) -> str:  # noqa: ARG001 (MkDocs hook signature)
    if page.file.src_uri != PAGE:
        return markdown
    if MARKER not in markdown:
        raise ValueError(f"{PAGE} lost its marker {MARKER}; the package layout has nowhere to go")
    return markdown.replace(MARKER, render(markdown))
