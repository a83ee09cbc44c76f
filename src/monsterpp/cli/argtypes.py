"""argparse ``type=`` validators shared by the subcommands: a bad value becomes argparse's one-line
usage error (exit status 2) naming the option and the value, never a traceback."""

from __future__ import annotations

import argparse
import math

__all__ = ["positive_int", "positive_float", "finite_float", "non_negative_float", "unit_float", "memory_size",
           "memory_budget"]


def _number(text: str, kind: type, what: str):
    try:
        return kind(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None


def positive_int(text: str) -> int:
    v = _number(text, int, "a positive integer")
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {v}")
    return v


def positive_float(text: str) -> float:
    v = _number(text, float, "a positive number")
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {v}")
    return v


def finite_float(text: str) -> float:
    v = _number(text, float, "a number")
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {v}")
    return v


def non_negative_float(text: str) -> float:
    v = finite_float(text)
    if v < 0:
        raise argparse.ArgumentTypeError(f"expected a number >= 0, got {v}")
    return v


def unit_float(text: str) -> float:
    v = _number(text, float, "a number in [0, 1]")
    if not 0.0 <= v <= 1.0:
        raise argparse.ArgumentTypeError(f"expected a number in [0, 1], got {v}")
    return v


def memory_size(text: str) -> int:
    """A memory budget such as ``8G`` or ``512M`` (:func:`monsterpp.inference.tiling.parse_memory`) in bytes."""
    from monsterpp.core.errors import InputError
    from monsterpp.inference.tiling import parse_memory

    try:
        return parse_memory(text)
    except InputError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def memory_budget(text: str) -> str:
    """A memory budget as a long-running command takes it: a size (:func:`memory_size`), ``auto`` (this
    machine's memory) or ``none``; kept as text, resolved by the library."""
    if text.strip().lower() in ("auto", "none"):
        return text.strip().lower()
    memory_size(text)
    return text
