"""Argument types shared by every ``afc-mj`` subcommand: one message for each mistake."""

from __future__ import annotations

import argparse
import math
from pathlib import Path


def _int_at_least(text: str, low: int) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < low:
        raise argparse.ArgumentTypeError(f"must be >= {low}, got {text!r}")
    return value


def positive_int(text: str) -> int:
    """An integer >= 1 (``--jobs``, ``--workers``)."""
    return _int_at_least(text, 1)


def nonnegative_int(text: str) -> int:
    """An integer >= 0 (``--seed``)."""
    return _int_at_least(text, 0)


def positive_float(text: str, what: str = "a positive number") -> float:
    """A finite number > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be {what}, got {text!r}")
    return value


def positive_seconds(text: str) -> float:
    """A finite number of seconds > 0 (``--duration``)."""
    return positive_float(text, "a positive number of seconds")


def out_path(text: str) -> Path:
    """An output folder or file (``--out``): any non-empty path (``--out ""`` would be the
    working folder, which afc-mj never writes into unasked)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("an empty path; give a folder (e.g. --out results), or "
                                         "for render an .mp4 file")
    return Path(text)
