"""Every command that README.md and docs/**/*.md show parses with today's command line.

Commands are taken from fenced code blocks (bash, sh, shell, console, text or no language) and from
inline code spans. Backslash continuations are joined; a leading ``$``, environment assignments
(``HF_HUB_OFFLINE=1 ...``) and comments are dropped; ``&&``, ``||``, ``;``, ``|`` separate commands.
Recognised: ``monsterpp ...`` (any path ending in ``monsterpp``), ``python -m monsterpp ...``,
``torchrun [options] -m monsterpp[.train] ...`` (also after ``srun``), ``python -m monsterpp.train``,
``python -m monsterpp.<module>`` for a module with a ``build_parser()``, and ``bash scripts/demo.sh
...`` (its arguments go to ``monsterpp demo``). Each is parsed strictly by argparse: an unknown,
renamed or removed option, a bad choice or a missing argument fails the test; for training commands
the recipe and the ``KEY=VALUE`` overrides must also make a config (a renamed key fails). Placeholders such as
``L.png`` or ``DIR`` are fine, since parsing does not open files.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import importlib
import importlib.util
import io
import os
import re
import shlex
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Dict, Iterator, List, Optional, Sequence, Tuple

import pytest

ROOT = Path(__file__).resolve().parents[2]
FENCE_LANGUAGES = {"", "bash", "sh", "shell", "console", "text"}
# Lines holding one of these are usage fragments, not commands.
SKIP_MARKERS = ("...", "[options]")
SEPARATORS = {"&&", "||", ";", "|", "&"}
ENV_ASSIGNMENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*=")
FENCE = re.compile(r"^\s*(`{3,}|~{3,})\s*([\w+-]*)")
INLINE_CODE = re.compile(r"(?<!`)(`+)(?!`)(.+?)(?<!`)\1(?!`)", re.S)


@dataclass
class Command:
    path: str
    line: int
    text: str
    inline: bool = False

    def where(self) -> str:
        return f"{self.path}:{self.line}"


# ------------------------------------------------------------------------------- extraction
def _join_continuations(lines: Sequence[Tuple[int, str]]) -> List[Tuple[int, str]]:
    out: List[Tuple[int, str]] = []
    start, buf = None, ""
    for no, line in lines:
        if start is None:
            start = no
        stripped = line.rstrip()
        if stripped.endswith("\\"):
            buf += stripped[:-1] + " "
            continue
        out.append((start, buf + line))
        start, buf = None, ""
    if start is not None:
        out.append((start, buf))
    return out


def extract(text: str, path: str = "<text>") -> List[Command]:
    """The candidate command lines of a Markdown text: code-block lines and inline code spans."""
    commands: List[Command] = []
    lines = text.splitlines()
    i = 0
    prose: List[Tuple[int, str]] = []
    while i < len(lines):
        m = FENCE.match(lines[i])
        if not m:
            prose.append((i + 1, lines[i]))
            i += 1
            continue
        fence, lang = m.group(1), m.group(2).lower()
        body: List[Tuple[int, str]] = []
        i += 1
        while i < len(lines) and not lines[i].strip().startswith(fence):
            body.append((i + 1, lines[i]))
            i += 1
        i += 1  # the closing fence
        prose.append((i, ""))  # a block ends a paragraph
        if lang in FENCE_LANGUAGES:
            commands += [Command(path, no, line) for no, line in _join_continuations(body)]
    # Inline spans may wrap over lines within a paragraph, not across a blank line.
    paragraph: List[Tuple[int, str]] = []
    for no, line in prose + [(len(lines) + 1, "")]:
        if line.strip():
            paragraph.append((no, line))
            continue
        if paragraph:
            joined = "\n".join(l for _, l in paragraph)
            for m in INLINE_CODE.finditer(joined):
                first = paragraph[joined.count("\n", 0, m.start())][0]
                commands.append(Command(path, first, " ".join(m.group(2).split()), inline=True))
        paragraph = []
    return commands


def _tokens(text: str) -> Optional[List[str]]:
    lexer = shlex.shlex(text, posix=True, punctuation_chars=";&|")
    lexer.whitespace_split = True
    lexer.commenters = "#"
    try:
        return list(lexer)
    except ValueError:  # unbalanced quotes: prose, not a command
        return None


def _parts(tokens: List[str]) -> Iterator[List[str]]:
    part: List[str] = []
    for tok in tokens:
        if tok in SEPARATORS:
            if part:
                yield part
            part = []
        else:
            part.append(tok)
    if part:
        yield part


def _is_python(tok: str) -> bool:
    return re.fullmatch(r"(.*/)?python(3(\.\d+)?)?", tok) is not None


# ------------------------------------------------------------------------------------ parsing
@functools.lru_cache(maxsize=None)
def _cli_parser() -> argparse.ArgumentParser:
    from monsterpp.cli import build_parser

    return build_parser()


def _train_parser() -> argparse.ArgumentParser:
    """``monsterpp train``'s own parser, as ``python -m monsterpp.train`` uses it."""
    parser = _cli_parser()
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return action.choices["train"]
    raise AssertionError("monsterpp.cli.build_parser() has no subcommands")


Parse = Callable[[List[str]], argparse.Namespace]


def _no_command_line(module: str) -> Parse:
    def parse(args: List[str]) -> argparse.Namespace:
        print(f"python -m {module}: the module has no command line (no build_parser() or main())", file=sys.stderr)
        raise SystemExit(2)

    return parse


def _module_parser(module: str) -> Optional[Parse]:
    """How ``python -m <module> ARGS`` parses ARGS; None when the module has a ``main()`` but no
    ``build_parser()`` (its arguments cannot be checked)."""
    if module in ("monsterpp", "monsterpp.__main__"):
        module = "monsterpp.cli"
    if module in ("monsterpp.train", "monsterpp.train.__main__"):
        return lambda args: _train_parser().parse_intermixed_args(args)
    mod = importlib.import_module(module)  # a module that no longer exists fails the test
    build = getattr(mod, "build_parser", None)
    if build is None:
        if hasattr(mod, "__path__"):  # a package runs its __main__
            runnable = importlib.util.find_spec(module + ".__main__") is not None
        else:
            runnable = callable(getattr(mod, "main", None))
        return None if runnable else _no_command_line(module)
    return lambda args: build().parse_args(args)


def _cli(args: List[str]) -> argparse.Namespace:
    return _cli_parser().parse_args(args)


def _train_config_error(ns: argparse.Namespace) -> Optional[str]:
    """For a training command: whether its recipe and ``KEY=VALUE`` overrides make a config."""
    if not (hasattr(ns, "overrides") and hasattr(ns, "print_config")) or ns.list:
        return None
    if not ns.config and not ns.overrides:
        return None  # e.g. --resume: the config comes from the run folder
    try:
        from monsterpp.train.recipes import build_config
    except ImportError:
        from monsterpp.train.recipes import build_config

    try:
        build_config(ns.config, ns.overrides or [], base=None if ns.config else {})
    except (ValueError, KeyError, TypeError) as e:  # ConfigError is a ValueError
        return f"config: {e}"
    return None


def recognise(tokens: List[str]) -> Optional[Tuple[Parse, List[str]]]:
    """``(parse, args)`` for a command that runs monsterpp, else None."""
    while tokens and (tokens[0] == "$" or ENV_ASSIGNMENT.match(tokens[0])):
        tokens = tokens[1:]
    if not tokens:
        return None
    head = tokens[0]
    if head == "srun":
        if "torchrun" not in tokens:
            return None
        tokens = tokens[tokens.index("torchrun"):]
        head = "torchrun"
    if os.path.basename(head) == "monsterpp":
        return _cli, tokens[1:]
    if head in ("bash", "sh") and len(tokens) > 1 and tokens[1].endswith("scripts/demo.sh"):
        return _cli, ["demo"] + tokens[2:]
    if head == "torchrun" or _is_python(head):
        if "-m" not in tokens:
            return None
        at = tokens.index("-m")
        if at + 1 >= len(tokens):
            return None
        module, args = tokens[at + 1], tokens[at + 2:]
        if module != "monsterpp" and not module.startswith("monsterpp."):
            return None
        parse = _module_parser(module)
        if parse is None:
            return None
        return parse, args
    return None


def parse_error(parse: Parse, args: List[str]) -> Optional[str]:
    """None if ``args`` parse (``--help`` counts as parsing), else argparse's message. For training
    commands the recipe name and the ``KEY=VALUE`` overrides must make a config too."""
    err, out = io.StringIO(), io.StringIO()
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
            ns = parse(args)
    except SystemExit as e:
        if e.code in (0, None):
            return None
        lines = [l for l in err.getvalue().splitlines() if l.strip()]
        return lines[-1] if lines else f"argparse exited with status {e.code}"
    return _train_config_error(ns)


def check_text(text: str, path: str = "<text>") -> Tuple[int, List[str]]:
    """``(number of commands checked, failures as 'file:line: command -> error')``."""
    checked, failures = 0, []
    for cmd in extract(text, path):
        if any(marker in cmd.text for marker in SKIP_MARKERS):
            continue
        tokens = _tokens(cmd.text)
        if not tokens:
            continue
        for part in _parts(tokens):
            found = recognise(part)
            if found is None:
                continue
            parse, args = found
            if cmd.inline and len(args) <= 1 and not any(a.startswith("-") for a in args):
                # Prose naming a command ("`monsterpp mvs` writes ..."): only the name must exist.
                if not args:
                    continue
                error = None if args[0] in _subcommand_names() else f"no subcommand {args[0]!r}"
            else:
                error = parse_error(parse, args)
            checked += 1
            if error:
                failures.append(f"{cmd.where()}: {' '.join(part)}  ->  {error}")
    return checked, failures


def _subcommand_names() -> List[str]:
    for action in _cli_parser()._actions:
        if isinstance(action, argparse._SubParsersAction):
            return list(action.choices)
    return []


def documentation_files() -> List[Path]:
    return [ROOT / "README.md"] + sorted((ROOT / "docs").rglob("*.md"))


# -------------------------------------------------------------------------------------- tests
def _unavailable_subcommands() -> List[str]:
    """Subcommands that are placeholders because an extra is not installed."""
    for action in _cli_parser()._actions:
        if isinstance(action, argparse._SubParsersAction):
            return [name for name, sub in action.choices.items() if sub.get_default("takes_any_arguments")]
    return []


def test_documented_commands_parse():
    unavailable = _unavailable_subcommands()
    assert not unavailable, (f"subcommands {unavailable} are placeholders (an extra is missing), so their documented "
                             "commands cannot be checked; install every extra: bash scripts/setup_env.sh")
    total, failures = 0, []
    per_file: Dict[str, int] = {}
    for path in documentation_files():
        rel = str(path.relative_to(ROOT))
        n, bad = check_text(path.read_text(encoding="utf-8"), rel)
        per_file[rel] = n
        total += n
        failures += bad
    assert not failures, "documented commands that today's command line rejects:\n" + "\n".join(failures)
    assert per_file["README.md"] >= 5, f"the README's commands were not found ({per_file})"
    assert total >= 50, f"only {total} commands found in the documentation ({per_file})"


def test_checker_reports_a_stale_flag():
    snippet = "Some text.\n\n```bash\nmonsterpp predict --no-such-flag x\n```\n"
    checked, failures = check_text(snippet, "snippet.md")
    assert checked == 1
    assert len(failures) == 1 and failures[0].startswith("snippet.md:4: monsterpp predict --no-such-flag x")
    assert "unrecognized arguments: --no-such-flag" in failures[0]


@pytest.mark.parametrize("snippet, expected", [
    ("Run `monsterpp predict --left L --right R --iters 0`.", "snippet.md:1:"),        # bad value (inline)
    ("```console\n$ HF_HUB_OFFLINE=1 monsterpp weights download\n```", "snippet.md:2:"),  # missing argument
    ("```\nmonsterpp train --config synthetic_rt && monsterpp nosuch --a\n```", "monsterpp nosuch"),  # second of two
    ("```sh\ntorchrun --nproc_per_node 2 -m monsterpp.train --config synthetic_rt \\\n  --no-such 1\n```", "--no-such"),
    ("```bash\nsrun torchrun --nnodes 2 -m monsterpp predict --precision fp8\n```", "--precision"),
    ("```bash\npython -m monsterpp.cli demo --weights W --gt\n```", "--gt"),
    ("```bash\nbash scripts/demo.sh --no-such-option\n```", "--no-such-option"),
    ("Prose: `monsterpp nosuchcommand` does things.", "nosuchcommand"),
    ("```bash\nmonsterpp train --config synthetic_rt model.no_such_key=1\n```", "model.no_such_key"),  # override
    ("```bash\nmonsterpp train --config no_such_recipe\n```", "no_such_recipe"),
])
def test_checker_forms(snippet, expected):
    _, failures = check_text(snippet, "snippet.md")
    assert len(failures) == 1 and expected in failures[0], failures


def test_checker_accepts_good_forms():
    snippet = "\n".join([
        "```bash",
        "monsterpp predict --weights W --left L --right R   # a comment",
        "HF_HUB_OFFLINE=1 .venv/bin/monsterpp weights path Zero_shot",
        "python -m monsterpp.train max_steps=2 --config synthetic_rt --run-dir runs/x",
        "torchrun --nproc_per_node 4 -m monsterpp.train --config rt_sceneflow data.root=/data",
        "monsterpp evaluate --help | head",
        "```",
        "Inline: `monsterpp mvs` and `python -m monsterpp demo --out DIR`.",
        "```python",
        "monsterpp predict --not-checked-in-python-blocks",
        "```",
    ])
    checked, failures = check_text(snippet, "snippet.md")
    assert not failures, failures
    assert checked == 7


def python_blocks(text: str) -> Iterator[Tuple[int, str]]:
    """``(first line, code)`` of each fenced ``python`` block."""
    lines = text.splitlines()
    i = 0
    while i < len(lines):
        m = FENCE.match(lines[i])
        if not m:
            i += 1
            continue
        fence, lang = m.group(1), m.group(2).lower()
        start, body = i + 2, []
        i += 1
        while i < len(lines) and not lines[i].strip().startswith(fence):
            body.append(lines[i])
            i += 1
        i += 1
        if lang in ("python", "py"):
            yield start, "\n".join(body)


def test_documented_python_imports_work():
    """Every ``import`` / ``from ... import`` in a Python block of the README and the docs works."""
    import ast
    import textwrap

    failures = []
    for path in documentation_files():
        rel = str(path.relative_to(ROOT))
        for start, code in python_blocks(path.read_text(encoding="utf-8")):
            try:
                tree = ast.parse(textwrap.dedent(code))
            except SyntaxError as e:
                failures.append(f"{rel}:{start + (e.lineno or 1) - 1}: not Python: {e.msg}")
                continue
            for node in ast.walk(tree):
                if not isinstance(node, (ast.Import, ast.ImportFrom)):
                    continue
                where = f"{rel}:{start + node.lineno - 1}"
                try:
                    if isinstance(node, ast.Import):
                        for alias in node.names:
                            importlib.import_module(alias.name)
                    else:
                        mod = importlib.import_module(node.module or "")
                        for alias in node.names:
                            if not hasattr(mod, alias.name):
                                importlib.import_module(f"{node.module}.{alias.name}")  # a submodule
                except ImportError as e:
                    failures.append(f"{where}: {ast.unparse(node)}  ->  {e}")
    assert not failures, "documented imports that fail:\n" + "\n".join(failures)


def _resolve(dotted: str) -> object:
    parts = dotted.split(".")
    for i in range(len(parts), 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:i]))
            break
        except ImportError:
            continue
    else:
        raise ImportError(f"no module {parts[0]}")
    for name in parts[i:]:
        obj = getattr(obj, name)
    return obj


def test_documented_names_resolve():
    """Every dotted name ``monsterpp.x.y`` in inline code of the README and the docs exists."""
    failures = []
    for path in documentation_files():
        rel = str(path.relative_to(ROOT))
        for no, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            for m in re.finditer(r"`(monsterpp(?:\.[A-Za-z_]\w*)+)", line):
                try:
                    _resolve(m.group(1))
                except (ImportError, AttributeError) as e:
                    failures.append(f"{rel}:{no}: {m.group(1)}  ->  {type(e).__name__}: {e}")
    assert not failures, "documented names that do not exist:\n" + "\n".join(failures)
