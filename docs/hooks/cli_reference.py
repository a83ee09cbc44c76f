"""MkDocs hook: the command-line reference, rendered at build time from the real parser.

``docs/reference/cli.md`` holds the marker ``<!-- cli-reference -->``; this hook replaces it with the
``--help`` text of ``monsterpp`` and of every subcommand (and of their own subcommands, such as
``monsterpp weights list``), taken from :func:`monsterpp.cli.build_parser`. The reference therefore
always shows the options of the installed code. Help is formatted at a fixed width, so that the
output does not depend on the terminal that runs ``mkdocs build``.
"""

from __future__ import annotations

import argparse
import os
from typing import Iterator, List, Tuple

MARKER = "<!-- cli-reference -->"
PAGE = "reference/cli.md"
WIDTH = "96"


def _subparsers(parser: argparse.ArgumentParser) -> List[Tuple[str, str, argparse.ArgumentParser]]:
    """``(name, one-line help, parser)`` of each subcommand of ``parser``, in the parser's order."""
    out = []
    for action in parser._actions:  # argparse has no public accessor for its subparsers
        if isinstance(action, argparse._SubParsersAction):
            helps = {a.dest: (a.help or "") for a in action._choices_actions}
            seen = set()
            for name, sub in action.choices.items():
                if id(sub) in seen:  # aliases share one parser
                    continue
                seen.add(id(sub))
                out.append((name, helps.get(name, ""), sub))
    return out


def _walk(parser: argparse.ArgumentParser, path: Tuple[str, ...]) -> Iterator[Tuple[Tuple[str, ...], str, argparse.ArgumentParser]]:
    for name, help_, sub in _subparsers(parser):
        yield path + (name,), help_, sub
        yield from _walk(sub, path + (name,))


def _help(parser: argparse.ArgumentParser) -> str:
    old = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = WIDTH
    try:
        return parser.format_help().rstrip()
    finally:
        if old is None:
            del os.environ["COLUMNS"]
        else:
            os.environ["COLUMNS"] = old


def _block(text: str) -> str:
    return "```text\n" + text.replace("```", "'''") + "\n```\n"


def render() -> str:
    """The Markdown of the reference: a summary table, then one section per (sub)command."""
    from monsterpp.cli import build_parser

    parser = build_parser()
    commands = list(_walk(parser, ("monsterpp",)))
    lines = ["| command | what it does |", "|---|---|"]
    for path, help_, _ in commands:
        anchor = "-".join(path)
        lines.append(f"| [`{' '.join(path)}`](#{anchor}) | {help_.replace('|', '&#124;')} |")
    parts = ["\n".join(lines) + "\n", "## `monsterpp` {#monsterpp}\n", _block(_help(parser))]
    for path, _, sub in commands:
        level = "#" * min(2 + len(path) - 2, 4)
        anchor = "-".join(path)
        parts.append(f"{level} `{' '.join(path)}` {{#{anchor}}}\n")
        parts.append(_block(_help(sub)))
    return "\n".join(parts)


def on_page_markdown(markdown: str, page, config, files) -> str:  # noqa: ARG001 (MkDocs hook signature)
    if page.file.src_uri != PAGE:
        return markdown
    if MARKER not in markdown:
        raise ValueError(f"{PAGE} lost its marker {MARKER}; the command-line reference has nowhere to go")
    return markdown.replace(MARKER, render())
