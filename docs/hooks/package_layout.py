"""MkDocs hook: the package layout, listed at build time from ``src/monsterpp/``.

``docs/development.md`` holds the marker ``<!-- package-layout -->``; this hook replaces it with a table
of every subpackage and top-level module of ``monsterpp`` and the first sentence of its docstring,
read from the source files (nothing is imported), so the list cannot omit a package.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path
from typing import List, Tuple

MARKER = "<!-- package-layout -->"
PAGE = "development.md"
PACKAGE = Path(__file__).resolve().parents[2] / "src" / "monsterpp"


def _summary(path: Path) -> str:
    try:
        doc = ast.get_docstring(ast.parse(path.read_text(encoding="utf-8"))) or ""
    except (SyntaxError, UnicodeDecodeError, OSError):
        return ""
    paragraph = doc.strip().split("\n\n")[0]
    text = " ".join(paragraph.split()).replace("``", "`")
    # The first sentence: up to the first ". " outside inline code.
    for m in re.finditer(r"\. ", text):
        if text.count("`", 0, m.start()) % 2 == 0:
            text = text[: m.start() + 1]
            break
    if text.endswith("::"):
        text = text[:-2] + "."
    text = re.sub(r":(?:py:)?\w+:`~?([^`]+)`", r"`\1`", text)  # Sphinx roles -> code
    return text.replace("|", "&#124;")


def entries(root: Path = PACKAGE) -> List[Tuple[str, str]]:
    """``(name, summary)`` for each subpackage (``name/``) and module (``name.py``) of ``root``."""
    out = []
    for path in sorted(root.iterdir(), key=lambda p: p.name):
        if path.name.startswith((".", "_")) or path.name == "__pycache__":
            continue
        if path.is_dir() and (path / "__init__.py").is_file():
            out.append((path.name + "/", _summary(path / "__init__.py")))
        elif path.suffix == ".py":
            out.append((path.name, _summary(path)))
    return out


def render() -> str:
    lines = ["| `src/monsterpp/...` | what it holds |", "|---|---|"]
    for name, summary in entries():
        lines.append(f"| `{name}` | {summary} |")
    return "\n".join(lines) + "\n"


def on_page_markdown(markdown: str, page, config, files) -> str:  # noqa: ARG001 (MkDocs hook signature)
    if page.file.src_uri != PAGE:
        return markdown
    if MARKER not in markdown:
        raise ValueError(f"{PAGE} lost its marker {MARKER}; the package layout has nowhere to go")
    return markdown.replace(MARKER, render())
