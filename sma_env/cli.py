"""argparse types shared by the project's commands: numbers checked where they are parsed, so a
bad value is a usage error before any rendering or training, not a traceback after it."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def positive_int(text: str) -> int:
    """A whole number of at least 1."""
    value = _whole(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number of at least 1, got {value}")
    return value


def non_negative_int(text: str) -> int:
    """A whole number of at least 0 (a seed)."""
    value = _whole(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a whole number of at least 0, got {value}")
    return value


def non_negative_float(text: str) -> float:
    """A finite number of at least 0."""
    return _finite_at_least(text, 0)


def positive_float(text: str) -> float:
    """A finite number above 0 (a scale)."""
    value = _finite_at_least(text, 0)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"expected a finite number above 0, got {text}")
    return value


def at_least_one(text: str) -> float:
    """A finite number of at least 1 (an annealing temperature)."""
    return _finite_at_least(text, 1)


def unit_interval(text: str) -> float:
    """A number in (0, 1] (where annealing ends)."""
    value = _finite_at_least(text, 0)
    if not 0 < value <= 1:
        raise argparse.ArgumentTypeError(f"expected a number in (0, 1], got {text}")
    return value


def _finite_at_least(text: str, minimum: float) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (np.isfinite(value) and value >= minimum):
        raise argparse.ArgumentTypeError(f"expected a finite number of at least {minimum:g}, got {text}")
    return value


def folder(text: str) -> str:
    """A folder's path: one that exists as a folder, or one not made yet (a cache or report folder)."""
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a file, not a folder")
    return text


def corruption_spec(text: str) -> str | float:
    """A corruption preset name, or a level in [0, 1] given as a number (checked by the env)."""
    try:
        return float(text)
    except ValueError:
        return text


def _whole(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
