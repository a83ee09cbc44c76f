"""What the subcommands share: the run context, common options, loading ``--weights``, and turning the
library's parameter names into this command line's flags.

The library names a parameter in backticks in its messages (``"`focal` and `baseline` go together"``);
:func:`flag_message` replaces each name with the flag of the running parser that sets it
(``"--focal and --baseline go together"``), so a message says what the person typed.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import re
from dataclasses import dataclass, field
from typing import Any, Callable, Dict, Iterable, Iterator, Optional

__all__ = ["Context", "WEIGHTS_ENV", "WEIGHTS_HELP", "add_weights_argument", "add_device_argument",
           "add_precision_argument", "weights_label", "flag_names", "flag_message", "progress_bar",
           "progress_counter", "extra_options"]

WEIGHTS_ENV = "MONSTERPP_WEIGHTS"
WEIGHTS_HELP = ("checkpoint file, or a registered name: default (the embedded model), Mix_all_large, KITTI_large, "
                "ETH3D_large, Middlebury_large, Zero_shot, KITTI_2012, KITTI_2015 (downloaded into the Hugging "
                "Face cache on first use; monsterpp weights list)")


def _load_model(path: str, **kw: Any) -> Any:
    from monsterpp.models.factory import load_model

    return load_model(path, **kw)


@dataclass
class Context:
    """What a subcommand gets besides its parsed arguments.

    ``load_model(path, device=..., max_disp=...)``: loads a checkpoint file (default
    :func:`monsterpp.load_model`); tests pass a fake to run the command line without a network."""

    load_model: Callable[..., Any] = field(default=_load_model)


def add_weights_argument(p: argparse.ArgumentParser, help: Optional[str] = None) -> None:
    """``--weights W`` with the default rule of :func:`weights_label`."""
    p.add_argument("--weights", metavar="W",
                   help=help or f"{WEIGHTS_HELP}; default: ${WEIGHTS_ENV}, else the embedded default model")


def add_device_argument(p: argparse.ArgumentParser, default: str = "auto") -> None:
    if default == "auto":
        p.add_argument("--device", default="auto", help="auto (default: cuda if available), cpu, cuda, cuda:N")
    else:
        p.add_argument("--device", default=default, help=f"{default} (default), cuda, cuda:N")


def add_precision_argument(p: argparse.ArgumentParser) -> None:
    """``--precision {fp32,bf16,int8}`` (predict, demo, evaluate)."""
    from monsterpp.core.precision import ALL_PRECISIONS

    p.add_argument("--precision", choices=ALL_PRECISIONS, default="fp32",
                   help="fp32 (default) or bf16: bfloat16 autocast with channels-last layouts, several times "
                        "faster on CPUs with AMX, disparity within a fraction of a pixel of fp32; int8: "
                        "--runtime openvino only, post-training quantisation (docs: deployment)")


def weights_label(weights: Optional[str]) -> str:
    """What ``--weights`` names: the option, else ``$MONSTERPP_WEIGHTS``, else ``default``."""
    return weights or os.environ.get(WEIGHTS_ENV) or "default"


def progress_bar(unit: str, *, total: Optional[int] = None, disable: Optional[bool] = None
                 ) -> Callable[[Iterable[Any]], Iterable[Any]]:
    """A wrapper that shows a tqdm bar on stderr over an iterable (``disable=None``: only on a terminal)."""
    import sys

    from tqdm import tqdm

    return lambda items: tqdm(items, unit=unit, total=total, file=sys.stderr, disable=disable)


@contextlib.contextmanager
def progress_counter(unit: str, total: int) -> Iterator[Callable[[int], None]]:
    """A tqdm bar on stderr (only on a terminal, and not for one item) as a ``progress(n)`` callback."""
    import sys

    from tqdm import tqdm

    with tqdm(total=total, unit=unit, file=sys.stderr, disable=True if total <= 1 else None) as bar:
        yield lambda n: bar.update(n - bar.n)


def extra_options(args: argparse.Namespace) -> Any:
    """The :class:`~monsterpp.stream.ExtraOptions` of the command's flags."""
    from dataclasses import fields

    from monsterpp.stream.options import ExtraOptions

    return ExtraOptions(**{f.name: getattr(args, f.name) for f in fields(ExtraOptions)})


# ------------------------------------------------------------------------------ parameter -> flag
_PARAM = re.compile(r"`([A-Za-z_][A-Za-z0-9_]*)`")


def flag_names(parser: argparse.ArgumentParser) -> Dict[str, str]:
    """``{dest: flag}`` of every option of ``parser`` and its subparsers (the first parser that has a
    dest wins, so pass the running subcommand's parser first in :func:`flag_message`)."""
    names: Dict[str, str] = {}
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                for k, v in flag_names(sub).items():
                    names.setdefault(k, v)
        elif action.option_strings and action.dest not in names:
            longs = [o for o in action.option_strings if o.startswith("--")]
            names[action.dest] = (longs or action.option_strings)[0]
    return names


def flag_message(message: str, *parsers: argparse.ArgumentParser) -> str:
    """``message`` with each backticked parameter name replaced by its flag (the first of ``parsers``
    that has one); names no parser sets keep their backticks."""
    names: Dict[str, str] = {}
    for p in parsers:
        for k, v in flag_names(p).items():
            names.setdefault(k, v)
    return _PARAM.sub(lambda m: names.get(m.group(1), m.group(0)), message)
