"""Type predicates and checks shared by the argument checks of all three packages: a bool is
never a number here, so that ``True`` is not taken for 1 (Python's ``bool`` is an ``int``)."""

from __future__ import annotations

from typing import Any

import numpy as np


def is_number(value: Any) -> bool:
    """Whether ``value`` is a real int or float, Python's or NumPy's, and not a bool."""
    return not isinstance(value, bool) and isinstance(value, (int, float, np.integer, np.floating))


def is_finite_number(value: Any) -> bool:
    """Whether ``value`` is a number (``is_number``) and finite as a float: not NaN, an infinity or
    an int too large for a float (10**400)."""
    try:
        return is_number(value) and bool(np.isfinite(float(value)))
    except OverflowError:
        return False


def is_whole(value: Any, minimum: int | None = None) -> bool:
    """Whether ``value`` is an int, Python's or NumPy's, not a bool, and at least ``minimum``."""
    whole = not isinstance(value, bool) and isinstance(value, (int, np.integer))
    return whole and (minimum is None or value >= minimum)


def real_array(values: Any, what: str) -> np.ndarray:
    """``values`` as a float64 array, or a ValueError naming ``what`` for booleans, text, complex
    numbers, None or ragged lists, which ``np.asarray(values, dtype=np.float64)`` would take as
    1.0, as 30.0 for "30", or without their imaginary part, or fail on with NumPy's own words."""
    try:
        raw = np.asarray(values)
    except ValueError:
        raise ValueError(f"expected {what} as real numbers in a regular array, got ragged lists") from None
    numbers = raw.dtype.kind in "iuf" or (raw.dtype.kind == "O" and all(is_number(v) for v in raw.ravel()))
    if not numbers:
        kind = "booleans" if raw.dtype == bool else "complex numbers" if raw.dtype.kind == "c" else "text or objects"
        raise ValueError(f"expected {what} as real numbers, got {kind} ({str(values)[:40]!r})")
    return raw.astype(np.float64)


def covariance_and_cholesky(matrix: Any, what: str, dim: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(matrix as float64, its lower Cholesky factor), or a ValueError naming ``what`` unless the
    matrix is square (``dim`` x ``dim`` when given), finite, symmetric (the factor reads only the
    lower triangle, so an asymmetric one would pass for another) and positive definite."""
    array = np.asarray(matrix, dtype=np.float64)
    if array.ndim != 2 or array.shape[0] != array.shape[1] or (dim is not None and array.shape[0] != dim):
        size = "square (d, d)" if dim is None else f"({dim}, {dim})"
        raise ValueError(f"expected a finite {size} {what}, got shape {array.shape}")
    if not np.isfinite(array).all():
        raise ValueError(f"expected a finite {what}, got NaN or infinity")
    if not np.allclose(array, array.T, rtol=1e-9, atol=1e-12):
        raise ValueError(f"expected a symmetric {what}")
    try:
        return array, np.linalg.cholesky(array)
    except np.linalg.LinAlgError:
        raise ValueError(f"expected a positive definite {what}") from None


def as_generator(rng: Any, name: str = "rng") -> np.random.Generator:
    """``np.random.default_rng(rng)`` for what SPEC 7 allows, with an error naming ``name`` otherwise.

    Allowed: None (fresh entropy), a whole-number seed of 0 or more or a non-empty sequence of
    them, a ``np.random.SeedSequence``, a ``BitGenerator``, or a ``Generator`` (returned as it is,
    so that the caller draws from the same stream). A bool, a float, a string or a negative seed
    raises, where NumPy would take ``True`` for the seed 1 or say only "expected non-negative
    integer".

    Example:
        >>> as_generator(0).integers(10) == as_generator(0).integers(10)
        np.True_
    """
    if rng is None or isinstance(rng, (np.random.Generator, np.random.BitGenerator, np.random.SeedSequence)):
        return np.random.default_rng(rng)
    if isinstance(rng, (list, tuple, np.ndarray)):
        seeds = list(rng) if np.ndim(rng) == 1 else []  # NumPy takes a flat sequence only
    else:
        seeds = [rng]
    if seeds and all(is_whole(seed) for seed in seeds):
        if all(seed >= 0 for seed in seeds):
            return np.random.default_rng(rng)
        raise ValueError(f"expected {name} as a seed of 0 or more, got {rng!r}")
    raise TypeError(
        f"expected {name} as None, a whole-number seed (or a list of them), a np.random.SeedSequence or a "
        f"np.random.Generator, got {rng!r}"
    )
