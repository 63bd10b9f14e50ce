"""Resampling for particle filters, and the log-weight helpers around it.

Every resampler has the signature ``name(weights, rng, n=None) -> indices``: ``weights`` (N,)
normalised particle weights, ``rng`` a ``np.random.Generator``, ``n`` the number of children
(default N), ``indices`` (n,) int64 parents, one per child. All four are unbiased: particle i's
expected number of children is exactly ``n * weights[i]``. They differ in variance, typically
systematic (one uniform draw) < stratified (one per stratum) < residual < multinomial (n
independent draws); only stratified <= multinomial and residual <= multinomial hold always.
``RESAMPLERS`` looks them up by name. Weights are kept as log-weights elsewhere;
``normalise_log_weights`` and ``effective_sample_size`` work on those without leaving the log
domain until the end.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from sma_env.checks import is_whole

WEIGHT_SUM_TOLERANCE = 1e-6
"""How far ``sum(weights)`` may be from 1 before a resampler refuses the weights."""

_BELOW_ONE = np.nextafter(1.0, 0.0)

Resampler = Callable[..., np.ndarray]
"""``(weights (N,), rng, n=None) -> (n,) int64``."""


def systematic(weights: np.ndarray, rng: np.random.Generator, n: int | None = None) -> np.ndarray:
    """Systematic resampling: one uniform offset, n evenly spaced positions.

    Particle i gets ``floor(n w_i)`` or ``ceil(n w_i)`` children, the least variance of the four.

    Args:
        weights: (N,) non-negative weights summing to 1.
        rng: the random stream (one uniform draw).
        n: number of children (default N).

    Returns:
        (n,) int64 parent indices, in increasing order.

    Example:
        >>> systematic(np.array([0.5, 0.25, 0.25]), np.random.default_rng(0), n=4).tolist()
        [0, 0, 1, 2]
    """
    weights, n = _checked(weights, rng, n)
    # u_k = (U + k) / n, k = 0..n-1, U ~ U[0, 1)
    positions = (rng.random() + np.arange(n)) / n
    return _parents(_cumulative(weights), positions)


def stratified(weights: np.ndarray, rng: np.random.Generator, n: int | None = None) -> np.ndarray:
    """Stratified resampling: one uniform position in each of n equal strata of [0, 1).

    Args:
        weights: (N,) non-negative weights summing to 1.
        rng: the random stream (n uniform draws).
        n: number of children (default N).

    Returns:
        (n,) int64 parent indices, in increasing order.
    """
    weights, n = _checked(weights, rng, n)
    # u_k = (U_k + k) / n, U_k ~ U[0, 1) independent
    positions = (rng.random(n) + np.arange(n)) / n
    return _parents(_cumulative(weights), positions)


def multinomial(weights: np.ndarray, rng: np.random.Generator, n: int | None = None) -> np.ndarray:
    """Multinomial resampling: n independent draws from the weights.

    Args:
        weights: (N,) non-negative weights summing to 1.
        rng: the random stream (n uniform draws).
        n: number of children (default N).

    Returns:
        (n,) int64 parent indices, in the order drawn.
    """
    weights, n = _checked(weights, rng, n)
    return _parents(_cumulative(weights), rng.random(n))


def residual(weights: np.ndarray, rng: np.random.Generator, n: int | None = None) -> np.ndarray:
    """Residual resampling (Liu and Chen, 1998): deterministic copies, then multinomial on the rest.

    Particle i first gets ``floor(n w_i)`` children; the remaining ``R = n - sum_i floor(n w_i)``
    are drawn by multinomial resampling from the residual weights ``(n w_i - floor(n w_i)) / R``,
    so the expected count is ``floor(n w_i) + R (n w_i - floor(n w_i)) / R = n w_i`` exactly.
    (filterpy's ``residual_resample`` uses ``w_i - floor(n w_i)`` as the residual, which is biased:
    filterpy issue 290.)

    Args:
        weights: (N,) non-negative weights summing to 1.
        rng: the random stream (R uniform draws).
        n: number of children (default N).

    Returns:
        (n,) int64 parent indices: the deterministic copies in increasing order, then the R draws.
    """
    weights, n = _checked(weights, rng, n)
    # n w_i, with w normalised exactly so that the floors can never add up to more than n
    expected = n * (weights / weights.sum())
    copies = np.floor(expected).astype(np.int64)
    deterministic = np.repeat(np.arange(len(copies), dtype=np.int64), copies)
    remaining = n - len(deterministic)
    if remaining == 0:
        return deterministic
    # residual weights (n w_i - floor(n w_i)) / R, normalised by their own sum against round-off
    drawn = _parents(_cumulative(expected - copies), rng.random(remaining))
    return np.concatenate([deterministic, drawn])


RESAMPLERS: dict[str, Resampler] = {
    "systematic": systematic,
    "stratified": stratified,
    "multinomial": multinomial,
    "residual": residual,
}
"""The resamplers by name."""


def normalise_log_weights(log_weights: np.ndarray) -> np.ndarray:
    """Log-weights shifted so that their exponentials sum to 1 (log-sum-exp), along the last axis.

    Args:
        log_weights: (..., N) unnormalised log-weights; ``-inf`` marks a particle of zero weight.

    Returns:
        (..., N) float64 normalised log-weights (``-inf`` stays ``-inf``; never NaN).

    Raises:
        ValueError: an empty axis, a NaN or ``+inf``, or a row whose every entry is ``-inf`` (every
            particle has zero weight, so there is nothing to normalise).

    Example:
        >>> np.exp(normalise_log_weights(np.array([-1000.0, -1000.0, -np.inf]))).tolist()
        [0.5, 0.5, 0.0]
    """
    log_weights = _checked_log_weights(log_weights)
    peak = log_weights.max(axis=-1, keepdims=True)
    # log w_i - log sum_j exp(log w_j), with the peak taken out so that exp never overflows
    shifted = log_weights - peak
    return shifted - np.log(np.exp(shifted).sum(axis=-1, keepdims=True))


def effective_sample_size(log_weights: np.ndarray) -> np.ndarray | float:
    """Kish's effective sample size ``1 / sum_i w_i^2`` of (unnormalised) log-weights.

    Args:
        log_weights: (..., N) unnormalised log-weights, along the last axis.

    Returns:
        (...) float64 in [1, N] (a float for one row): N for equal weights, 1 for a single particle.

    Raises:
        ValueError: as ``normalise_log_weights``.

    Example:
        >>> effective_sample_size(np.array([0.0, 0.0, -np.inf]))
        2.0
    """
    normalised = normalise_log_weights(log_weights)
    # ESS = 1 / sum_i w_i^2 = 1 / sum_i exp(2 log w_i)
    ess = 1.0 / np.exp(2.0 * normalised).sum(axis=-1)
    return float(ess) if ess.ndim == 0 else ess


def _checked(weights: np.ndarray, rng: np.random.Generator, n: int | None) -> tuple[np.ndarray, int]:
    """Validate a resampler's arguments; returns the (N,) float64 weights and n."""
    if not isinstance(rng, np.random.Generator):
        raise TypeError(
            f"expected rng to be a np.random.Generator, got {type(rng).__name__}; "
            "pass np.random.default_rng(seed) (resamplers never create their own stream)"
        )
    array = np.asarray(weights, dtype=np.float64)
    if array.ndim != 1 or array.size == 0:
        raise ValueError(f"expected weights of shape (N,) with N >= 1, got shape {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"expected finite weights, got {np.count_nonzero(~np.isfinite(array))} NaN or infinite")
    if np.any(array < 0):
        raise ValueError(f"expected non-negative weights, got a minimum of {array.min():.6g}")
    total = array.sum()
    if abs(total - 1.0) > WEIGHT_SUM_TOLERANCE:
        raise ValueError(
            f"expected weights summing to 1 (within {WEIGHT_SUM_TOLERANCE:g}), got a sum of {total:.9g}; "
            "normalise them first, e.g. np.exp(normalise_log_weights(log_weights))"
        )
    n = len(array) if n is None else n
    if not is_whole(n, 1):
        raise ValueError(f"expected n to be a positive integer (the number of children), got {n!r}")
    return array, int(n)


def _cumulative(weights: np.ndarray) -> np.ndarray:
    """(N,) cumulative sums of non-negative weights, divided by the last so that it is exactly 1.

    The division keeps the sums non-decreasing (it is monotone), so ``searchsorted`` stays valid.
    """
    cumulative = np.cumsum(weights)
    return cumulative / cumulative[-1]


def _parents(cumulative: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """The particle whose cumulative-weight interval [c_{i-1}, c_i) holds each position in [0, 1).

    ``side="right"`` never picks a zero-weight particle (its interval is empty); positions that
    round up to 1 are moved just below it, inside the last particle of positive weight.
    """
    positions = np.minimum(positions, _BELOW_ONE)
    return np.searchsorted(cumulative, positions, side="right").astype(np.int64)


def _checked_log_weights(log_weights: np.ndarray) -> np.ndarray:
    """Validate log-weights (..., N) for the log-sum-exp helpers; returns them as float64."""
    array = np.asarray(log_weights, dtype=np.float64)
    if array.ndim == 0 or array.shape[-1] == 0:
        raise ValueError(f"expected log-weights of shape (..., N) with N >= 1, got shape {array.shape}")
    if np.any(np.isnan(array)) or np.any(array == np.inf):
        raise ValueError(
            f"expected log-weights that are finite or -inf, got {np.count_nonzero(np.isnan(array))} NaN and "
            f"{np.count_nonzero(array == np.inf)} +inf; a NaN usually comes from inf - inf in a likelihood"
        )
    dead = np.all(array == -np.inf, axis=-1)
    if np.any(dead):
        raise ValueError(
            f"expected at least one particle of positive weight, got {np.count_nonzero(dead)} row(s) of log-weights "
            "that are all -inf; the likelihood rejected every particle (widen it or re-seed the particles)"
        )
    return array
