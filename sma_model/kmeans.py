"""k-means (Lloyd's, from a k-means++ start), shared by the shape-context codebook
(``features.ShapeContextHistogram``) and the SMA's initial responsibilities (``mappings``)."""

from __future__ import annotations

import numpy as np

MAX_ITER = 300
"""Lloyd iterations at most."""

TOL = 1e-6
"""Stop when the centres' squared shift is below this fraction of the points' mean per-dimension variance."""


def squared_distances(points: np.ndarray, centres: np.ndarray, point_norms: np.ndarray) -> np.ndarray:
    """(n, k) squared distances of points (n, D) to centres (k, D), given the points' squared norms (n,)."""
    squared = point_norms[:, None] - 2 * (points @ centres.T) + (centres * centres).sum(axis=1)[None, :]
    return np.maximum(squared, 0, out=squared)


def _kmeans_plus_plus(points: np.ndarray, n_centres: int, rng: np.random.Generator, what: str) -> np.ndarray:
    """k-means++ seeding (Arthur and Vassilvitskii, 2007): indices of the initial centres."""
    chosen = np.empty(n_centres, dtype=np.intp)
    chosen[0] = rng.integers(len(points))
    closest = ((points - points[chosen[0]]) ** 2).sum(axis=1)
    for c in range(1, n_centres):
        cumulative = np.cumsum(closest)
        if cumulative[-1] <= 0:
            raise ValueError(
                f"the {what} have only {c} distinct values; expected at least n_centres={n_centres}: "
                "use more (or more varied) data, or fewer centres"
            )
        # P(choose j) is proportional to the squared distance from j to its closest chosen centre
        chosen[c] = min(np.searchsorted(cumulative, rng.random() * cumulative[-1], side="right"), len(points) - 1)
        closest = np.minimum(closest, ((points - points[chosen[c]]) ** 2).sum(axis=1))
    return chosen


def kmeans(
    points: np.ndarray, n_centres: int, rng: np.random.Generator, *, what: str = "points"
) -> tuple[np.ndarray, np.ndarray, int, bool]:
    """Lloyd's k-means from a k-means++ start, in O(n k) memory (no (n, k, D) intermediate).

    Shared by the shape-context codebook and the SMA's initial responsibilities.

    Args:
        points: (n, D) float64.
        n_centres: k, at most the number of distinct points.
        rng: the generator for the seeding.
        what: how error messages name the points.

    Returns:
        centres (k, D) float64, labels (n,) int (each point's nearest centre), iterations run, and
        whether the centres settled (squared shift below 1e-6 of the points' mean variance).

    Raises:
        ValueError: NaN or infinite points (they ran 300 iterations to NaN centres), or fewer
            distinct points than ``n_centres``.
    """
    if not np.isfinite(points).all():
        raise ValueError(f"expected finite {what}, got NaN or infinity")
    centres = points[_kmeans_plus_plus(points, n_centres, rng, what)].copy()
    point_norms = (points * points).sum(axis=1)
    tolerance = TOL * points.var(axis=0).mean()
    converged = False
    for iteration in range(1, MAX_ITER + 1):  # noqa: B007 (the count is returned)
        squared = squared_distances(points, centres, point_norms)
        labels = squared.argmin(axis=1)
        counts = np.bincount(labels, minlength=n_centres)
        sums = np.zeros_like(centres)
        np.add.at(sums, labels, points)
        updated = sums / np.maximum(counts, 1)[:, None]
        empty = np.flatnonzero(counts == 0)
        if empty.size:
            # an empty cluster restarts at the points worst served by their centres
            worst = np.argsort(-squared[np.arange(len(points)), labels], kind="stable")[: empty.size]
            updated[empty] = points[worst]
        shift = ((updated - centres) ** 2).sum()
        centres = updated
        if shift <= tolerance:
            converged = True
            break
    labels = squared_distances(points, centres, point_norms).argmin(axis=1)
    return centres, labels, iteration, converged
