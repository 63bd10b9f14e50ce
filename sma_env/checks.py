"""Type predicates for the argument checks of all three packages: a bool is never a number here,
so that ``True`` is not taken for 1 (Python's ``bool`` is an ``int``)."""

from __future__ import annotations

from typing import Any

import numpy as np


def is_number(value: Any) -> bool:
    """Whether ``value`` is a real int or float, Python's or NumPy's, and not a bool."""
    return not isinstance(value, bool) and isinstance(value, (int, float, np.integer, np.floating))


def is_whole(value: Any, minimum: int | None = None) -> bool:
    """Whether ``value`` is an int, Python's or NumPy's, not a bool, and at least ``minimum``."""
    whole = not isinstance(value, bool) and isinstance(value, (int, np.integer))
    return whole and (minimum is None or value >= minimum)
