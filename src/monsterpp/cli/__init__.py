"""The ``monsterpp`` command line: every parser, every line printed for a person, every exit status.

Imports: every layer below.

The library below never parses arguments or prints; this package maps flags to typed arguments, calls
the library, and prints what happened. Each subcommand is a module of this package listed in
:data:`SUBCOMMANDS` with ``add_parser(subparsers)``, which adds its parser and sets ``func=`` to
``run(args, ctx) -> exit status`` (``ctx`` is a :class:`~monsterpp.cli.common.Context`). A subcommand
whose optional dependencies are missing becomes a placeholder that says what to install.

Errors a user can fix (the package's own :class:`~monsterpp.core.errors.MonsterError`, ``OSError``,
``ValueError``) print one line, ``monsterpp: error: ...``, with the library's parameter names shown as
this command line's flags, and exit with status 2; anything else is a bug and keeps its traceback.
The library's log (``monsterpp`` logger: strips, licences, preflight warnings) is shown as
``monsterpp: ...`` lines on stderr, and its advice warnings as ``monsterpp: warning: ...``.

Entry points: the ``monsterpp`` console script and ``python -m monsterpp`` (:func:`main`), ``python -m
monsterpp.train`` (the ``torchrun`` entry, :func:`monsterpp.cli.train.main`), ``python -m
monsterpp.cli.ddad_dgp`` (the DDAD converter).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import logging
import sys
import warnings
from types import ModuleType
from typing import Any, Callable, Dict, Iterator, Optional, Sequence, Union

from monsterpp.core.errors import MonsterError

from .common import WEIGHTS_ENV, Context, flag_message

__all__ = ["main", "build_parser", "SUBCOMMANDS", "WEIGHTS_ENV", "Context", "plain_warnings", "log_to_stderr"]

#: Subcommand name -> its module (an import path, or a function returning the module), in ``--help`` order.
SUBCOMMANDS: Dict[str, Union[str, Callable[[], ModuleType]]] = {
    "predict": "monsterpp.cli.predict",
    "demo": "monsterpp.cli.demo",
    "evaluate": "monsterpp.cli.evaluate",
    "export": "monsterpp.cli.export",
    "mvs": "monsterpp.cli.mvs",
    "train": "monsterpp.cli.train",
    "adapt": "monsterpp.cli.adapt",
    "app": "monsterpp.cli.app",
    "ros2": "monsterpp.cli.ros2",
    "ros2-play": "monsterpp.cli.ros2_play",
    "weights": "monsterpp.cli.weights",
    "cache": "monsterpp.cli.cache",
}
_EXTRAS = "dev,export,eval,train,video,app,docs,ros,ros2,deploy"


def _placeholder(name: str, missing: str) -> Callable[[argparse.Namespace, Context], int]:
    def run(args: argparse.Namespace, ctx: Context) -> int:
        raise MonsterError(
            f"monsterpp {name} needs the Python module '{missing}', which is not installed; "
            f"install the extras with: pip install -e '.[{_EXTRAS}]'"
        )

    return run


def _add_subcommands(subparsers: Any, subcommands: Dict[str, Union[str, Callable[[], ModuleType]]]) -> None:
    for name, spec in subcommands.items():
        try:
            module = importlib.import_module(spec) if isinstance(spec, str) else spec()
            module.add_parser(subparsers)
        except ModuleNotFoundError as e:
            if isinstance(spec, str) and e.name and (spec == e.name or spec.startswith(e.name + ".")):
                continue  # no such subcommand module
            p = subparsers.add_parser(name, help=f"(unavailable: needs {e.name})")
            p.set_defaults(func=_placeholder(name, str(e.name)), takes_any_arguments=True)


def build_parser(subcommands: Optional[Dict[str, Union[str, Callable[[], ModuleType]]]] = None
                 ) -> argparse.ArgumentParser:
    """The ``monsterpp`` parser with every subcommand of ``subcommands`` (default :data:`SUBCOMMANDS`)."""
    from monsterpp.version import __version__

    parser = argparse.ArgumentParser(prog="monsterpp", description="MonSter++ stereo matching.")
    parser.add_argument("--version", action="version", version=f"monsterpp {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    _add_subcommands(subparsers, SUBCOMMANDS if subcommands is None else subcommands)
    return parser


@contextlib.contextmanager
def log_to_stderr(name: str = "monsterpp", prefix: str = "monsterpp: ", stream: Any = None,
                  level: int = logging.INFO) -> Iterator[None]:
    """Show logger ``name``'s records as ``PREFIX message`` lines (on stderr unless ``stream``) while
    the block runs."""
    handler = logging.StreamHandler(stream if stream is not None else sys.stderr)
    handler.setFormatter(logging.Formatter(f"{prefix}%(message)s"))
    logger = logging.getLogger(name)
    old_level, old_propagate = logger.level, logger.propagate
    logger.addHandler(handler)
    logger.setLevel(level)
    logger.propagate = False
    try:
        yield
    finally:
        logger.removeHandler(handler)
        logger.setLevel(old_level)
        logger.propagate = old_propagate


@contextlib.contextmanager
def plain_warnings(*parsers: argparse.ArgumentParser) -> Iterator[None]:
    """The library's advice warnings (:class:`~monsterpp.core.precision.SlowPrecisionWarning`) as one
    ``monsterpp: warning: ...`` line on stderr, instead of Python's file-and-line format."""
    from monsterpp.core.precision import SlowPrecisionWarning

    shown = warnings.showwarning

    def show(message, category, filename, lineno, file=None, line=None):
        if issubclass(category, SlowPrecisionWarning):
            print(f"monsterpp: warning: {flag_message(str(message), *parsers)}",
                  file=sys.stderr if file is None else file)
        else:
            shown(message, category, filename, lineno, file, line)

    warnings.showwarning = show
    try:
        yield
    finally:
        warnings.showwarning = shown


def _running_parser(parser: argparse.ArgumentParser, args: argparse.Namespace) -> argparse.ArgumentParser:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return action.choices.get(getattr(args, "command", None), parser)
    return parser


def main(argv: Optional[Sequence[str]] = None, *, load_model: Optional[Callable[..., Any]] = None,
         subcommands: Optional[Dict[str, Union[str, Callable[[], ModuleType]]]] = None) -> int:
    """Run the command line; returns the exit status (argparse usage errors exit with 2 themselves).

    ``load_model`` replaces the checkpoint loader of every subcommand (:class:`Context`) and
    ``subcommands`` the table of subcommands: both for tests and embedding."""
    parser = build_parser(subcommands)
    args, unknown = parser.parse_known_args(argv)
    if unknown and not getattr(args, "takes_any_arguments", False):
        parser.error(f"unrecognized arguments: {' '.join(unknown)}")
    ctx = Context() if load_model is None else Context(load_model=load_model)
    running = _running_parser(parser, args)
    try:
        with log_to_stderr(), plain_warnings(running, parser):
            return int(args.func(args, ctx) or 0)
    except (MonsterError, OSError, ValueError) as e:
        message = " ".join(line.strip() for line in str(e).splitlines() if line.strip()) or type(e).__name__
        print(f"monsterpp: error: {flag_message(message, running, parser)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("monsterpp: interrupted", file=sys.stderr)
        return 130
