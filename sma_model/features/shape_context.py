"""Histograms of shape contexts (Agarwal and Triggs, TPAMI 2006, sec. 2.1.2).

Points sampled evenly along the silhouette's outer contours (``sample_edge_points``), a 60-D
log-polar shape context at each (12 angles x 5 log radii, radius scaled by the points' mean
pairwise distance, not rotated to a dominant orientation: ``shape_contexts``), then in
``ShapeContextHistogram`` a k-means codebook of contexts learned by ``fit`` (``sma_model.kmeans``,
shared with the maps' initial clusters) and ``transform`` into a histogram over the codebook by
soft Gaussian voting into the nearest few centres. Histograms are invariant to translation and
nearly so to scale; the vertical is assumed preserved.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterator
from typing import Any

import cv2
import numpy as np

from sma_env.checks import as_generator, is_finite_number, is_whole
from sma_model.features.silhouettes import UndescribableSilhouette, as_silhouette_batch, check_foreground
from sma_model.kmeans import MAX_ITER as KMEANS_MAX_ITER
from sma_model.kmeans import kmeans, squared_distances

MIN_EDGE_POINTS = 4
"""Fewest contour points (cv2.findContours, CHAIN_APPROX_NONE) a silhouette needs for shape contexts."""

RADIUS_RANGE = (1e-6, 1e6)
"""The shape context's radii, r_inner and r_outer, lie in this range (fractions of the mean distance)."""


def _check_int(name: str, value: Any, minimum: int) -> int:
    if not is_whole(value, minimum):
        raise ValueError(f"expected {name} to be an integer >= {minimum}, got {value!r}")
    return int(value)


def _check_radii(r_inner: Any, r_outer: Any) -> tuple[float, float]:
    radii = []
    for name, value in (("r_inner", r_inner), ("r_outer", r_outer)):
        if not is_finite_number(value):
            raise ValueError(f"expected {name} to be a finite positive number, got {value!r}")
        radii.append(float(value))
    if not 0 < radii[0] < radii[1]:
        raise ValueError(f"expected 0 < r_inner < r_outer, got r_inner={r_inner!r}, r_outer={r_outer!r}")
    low, high = RADIUS_RANGE
    if not low <= radii[0] < radii[1] <= high:  # their squares and ratio, in floats, must not overflow
        raise ValueError(
            f"expected radii between {low:g} and {high:g} times the mean distance between edge points, "
            f"got r_inner={r_inner!r}, r_outer={r_outer!r}"
        )
    return radii[0], radii[1]


def sample_edge_points(silhouette: np.ndarray, n_points: int = 400) -> np.ndarray:
    """Points spaced evenly along a silhouette's outer contours.

    The outer contours of every connected blob (``cv2.findContours``, ``RETR_EXTERNAL``,
    ``CHAIN_APPROX_NONE``; holes are not used) are taken as closed polylines through the boundary
    pixels, in the order cv2 returns them; point k lies at arc length (k + 1/2) L / n_points along
    their concatenation (L their total length). Deterministic, and a shifted silhouette gives
    shifted points.

    Args:
        silhouette: (H, W) uint8, values 0 or 255.
        n_points: how many points to return, >= 2.

    Returns:
        (n_points, 2) float64 (column, row) pixel coordinates.

    Raises:
        ValueError: invalid silhouette, too few foreground pixels, or fewer than ``MIN_EDGE_POINTS``
            contour points.
    """
    n_points = _check_int("n_points", n_points, 2)
    batch = as_silhouette_batch(silhouette)
    if len(batch) != 1:
        raise ValueError(f"expected one silhouette (H, W), got a batch of shape {np.shape(silhouette)}")
    check_foreground(batch)
    return _sample_edge_points(batch[0], n_points, 0)


def _sample_edge_points(silhouette: np.ndarray, n_points: int, index: int) -> np.ndarray:
    contours, _ = cv2.findContours(silhouette, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    n_contour_points = sum(len(contour) for contour in contours)
    if n_contour_points < MIN_EDGE_POINTS:
        raise UndescribableSilhouette(
            f"silhouette {index} of the batch has an edge of {n_contour_points} contour point(s); expected an edge "
            f"of at least {MIN_EDGE_POINTS} points (a blob of at least 2 x 2 pixels, or a line of 3)"
        )
    polylines = [contour.reshape(-1, 2).astype(np.float64) for contour in contours]
    starts = np.concatenate(polylines)
    ends = np.concatenate([np.roll(polyline, -1, axis=0) for polyline in polylines])
    lengths = np.hypot(*(ends - starts).T)
    cumulative = np.cumsum(lengths)
    if cumulative[-1] == 0:
        raise UndescribableSilhouette(
            f"silhouette {index} of the batch is {len(contours)} isolated pixel(s), an edge of no length; "
            "expected a blob of at least 2 x 2 pixels"
        )
    targets = (np.arange(n_points) + 0.5) * (cumulative[-1] / n_points)
    # first segment whose end lies beyond the target: it has positive length
    segment = np.minimum(np.searchsorted(cumulative, targets, side="right"), len(lengths) - 1)
    fraction = (targets - (cumulative[segment] - lengths[segment])) / lengths[segment]
    return starts[segment] + fraction[:, None] * (ends[segment] - starts[segment])


def _contexts_of_points(
    points: np.ndarray, n_angular: int, n_radial: int, r_inner: float, r_outer: float, index: int
) -> np.ndarray:
    """(n, 2) points of silhouette ``index`` -> (n, n_radial * n_angular) float32 shape contexts."""
    n = len(points)
    xy = points.astype(np.float32)
    dx = xy[None, :, 0] - xy[:, None, 0]  # row i: from point i to every point j
    dy = xy[None, :, 1] - xy[:, None, 1]
    squared = dx * dx + dy * dy
    scale = np.sqrt(squared).sum(dtype=np.float64) / (n * (n - 1))  # mean distance over pairs i != j
    if scale == 0:
        raise UndescribableSilhouette(
            f"silhouette {index} of the batch gave {n} coinciding edge points; expected distinct points: "
            "use a larger n_points or a silhouette at least 2 pixels wide"
        )
    # radial bin k holds r / scale in [e_k, e_k+1), e_k = r_inner (r_outer / r_inner)^(k / n_radial);
    # bin 0 reaches down to 0, r >= r_outer * scale is not counted
    log_inner = np.float32(np.log((r_inner * scale) ** 2))
    per_log = np.float32(n_radial / np.log((r_outer / r_inner) ** 2))
    radial = (np.log(np.maximum(squared, np.float32(1e-30))) - log_inner) * per_log
    radial = np.floor(np.maximum(radial, 0), out=radial).astype(np.int32)
    # angle measured from +column towards +row (clockwise on screen), bin 0 starting at -pi
    angular = ((np.arctan2(dy, dx) + np.float32(np.pi)) * np.float32(n_angular / (2 * np.pi))).astype(np.int32)
    angular[angular >= n_angular] = 0  # angle +pi is angle -pi
    n_bins = n_radial * n_angular
    bins = radial * n_angular + angular
    bins[radial >= n_radial] = n_bins  # an overflow bin, dropped below
    np.fill_diagonal(bins, n_bins)
    bins += np.arange(n, dtype=np.int32)[:, None] * (n_bins + 1)
    counts = np.bincount(bins.ravel(), minlength=n * (n_bins + 1)).reshape(n, n_bins + 1)
    return (counts[:, :n_bins] / np.float32(n - 1)).astype(np.float32)


def shape_contexts(
    silhouettes: np.ndarray,
    n_points: int = 400,
    n_angular: int = 12,
    n_radial: int = 5,
    r_inner: float = 0.05,
    r_outer: float = 0.75,
) -> np.ndarray:
    """Log-polar shape contexts at points sampled along each silhouette's edge.

    Points come from ``sample_edge_points``. With s the mean distance between the sampled points
    (over all pairs), the context at point i counts the other points j by the angle of p_j - p_i
    (``n_angular`` equal sectors, no rotation to a dominant orientation) and by r = |p_j - p_i| in
    ``n_radial`` bins with log-spaced edges from ``r_inner * s`` to ``r_outer * s`` (the innermost
    bin reaching down to r = 0, points beyond ``r_outer * s`` not counted), divided by
    n_points - 1. Bin ``k * n_angular + a`` holds radial bin k, sector a. The defaults give an outer
    radius of about 0.28 of the body height on an upright human silhouette (s is about a third of
    it), so a context spans about a leg's length ("quasilocally, over regions of diameter similar
    to the length of a limb", Agarwal and Triggs), with r_outer / r_inner = 15.

    Args:
        silhouettes: (H, W) or (N, H, W) uint8, values 0 or 255; one silhouette counts as N = 1.
        n_points: edge points per silhouette, >= 2.
        n_angular: angular sectors, >= 1.
        n_radial: radial bins, >= 1.
        r_inner: where the log spacing starts, as a fraction of s, > 0 (bin 0 still covers [0, e_1)).
        r_outer: outer radius as a fraction of s, > r_inner (both within ``RADIUS_RANGE``).

    Returns:
        (N, n_points, n_radial * n_angular) float32, each entry in [0, 1], rows summing to at most 1.

    Raises:
        ValueError: invalid silhouettes or parameters, or a silhouette too small (its index named).
    """
    batch, each = _each_silhouettes_contexts(silhouettes, n_points, n_angular, n_radial, r_inner, r_outer)
    contexts = np.empty((len(batch), n_points, n_radial * n_angular), dtype=np.float32)
    for index, silhouette_contexts in enumerate(each):
        contexts[index] = silhouette_contexts
    return contexts


def _each_silhouettes_contexts(
    silhouettes: np.ndarray, n_points: int, n_angular: int, n_radial: int, r_inner: float, r_outer: float
) -> tuple[np.ndarray, Iterator[np.ndarray]]:
    """The checked batch, and ``shape_contexts`` of its silhouettes one at a time: a batch's
    contexts take 12 times its pixels (96 kB a silhouette at the defaults), too many to hold for a
    training set."""
    n_points = _check_int("n_points", n_points, 2)
    n_angular = _check_int("n_angular", n_angular, 1)
    n_radial = _check_int("n_radial", n_radial, 1)
    r_inner, r_outer = _check_radii(r_inner, r_outer)
    batch = as_silhouette_batch(silhouettes)
    check_foreground(batch)

    def each() -> Iterator[np.ndarray]:
        for index, silhouette in enumerate(batch):
            points = _sample_edge_points(silhouette, n_points, index)
            yield _contexts_of_points(points, n_angular, n_radial, r_inner, r_outer, index)

    return batch, each()


class ShapeContextHistogram:
    """Histograms of shape contexts over a learned codebook (Agarwal and Triggs 2006, sec. 2.1.2).

    ``fit`` computes ``shape_contexts`` of the training silhouettes, draws at most
    ``max_fit_contexts`` of them at random and learns ``n_centres`` centres by k-means (k-means++
    seeding, Lloyd iterations). ``transform`` scores each context of a silhouette against its
    ``n_neighbours`` nearest centres with a Gaussian posterior of equal priors and common variance
    ``bandwidth_**2`` (w_k proportional to exp(-|c - m_k|^2 / (2 bandwidth_^2)), normalised over
    those neighbours) and sums the votes into a histogram that is normalised to sum to 1.
    ``bandwidth_`` is ``bandwidth_scale`` times the mean distance from each centre to its nearest
    other centre. At the default scale of 1 the Gaussian is nearly flat over the 5 nearest centres
    of the paper's setting, so the cut at ``n_neighbours`` shapes the vote more than the Gaussian
    does; a smaller scale sharpens it.

    Args:
        n_points: edge points per silhouette (about 400-500 in the paper, for 64 x 128 pixels).
        n_angular: angular sectors per context.
        n_radial: radial bins per context.
        n_centres: codebook size, the length of the histogram, >= 2.
        n_neighbours: centres each context votes into, 1..n_centres.
        max_fit_contexts: most contexts k-means is run on.
        r_inner: radial bin range start, as a fraction of the mean pairwise point distance.
        r_outer: context radius, as a fraction of the mean pairwise point distance (both radii
            within ``RADIUS_RANGE``).
        bandwidth_scale: the voting Gaussian's standard deviation, in units of the mean distance
            between neighbouring centres; a positive finite number.
        rng: None, an int seed or a np.random.Generator; converted by ``np.random.default_rng`` in
            ``fit`` (so an int seed gives the same codebook every fit, a Generator advances).

    Attributes:
        codebook_: (n_centres, n_radial * n_angular) float64 k-means centres.
        bandwidth_: float, the Gaussians' standard deviation in context space.
        n_iter_: int, Lloyd iterations run (0 for a model from ``from_state``).

    Example:
        >>> import cv2, numpy as np
        >>> frames = np.zeros((6, 128, 64), np.uint8)
        >>> for i, frame in enumerate(frames):
        ...     _ = cv2.ellipse(frame, (32, 64), (8 + 4 * i, 40), 10 * i, 0, 360, 255, -1)
        >>> model = ShapeContextHistogram(n_points=100, n_centres=8, n_neighbours=3, rng=0).fit(frames)
        >>> histograms = model.transform(frames)
        >>> histograms.shape, bool(np.allclose(histograms.sum(axis=1), 1))
        ((6, 8), True)
    """

    _STATE_VERSION = 2  # 2 added bandwidth_scale; a version-1 state was fitted at scale 1
    _INTEGER_HYPERPARAMETERS = ("n_points", "n_angular", "n_radial", "n_centres", "n_neighbours", "max_fit_contexts")
    _REAL_HYPERPARAMETERS = ("r_inner", "r_outer", "bandwidth_scale")

    def __init__(
        self,
        n_points: int = 400,
        n_angular: int = 12,
        n_radial: int = 5,
        n_centres: int = 100,
        n_neighbours: int = 5,
        max_fit_contexts: int = 50_000,
        r_inner: float = 0.05,
        r_outer: float = 0.75,
        bandwidth_scale: float = 1.0,
        rng: None | int | np.random.Generator = None,
    ) -> None:
        self.n_points = n_points
        self.n_angular = n_angular
        self.n_radial = n_radial
        self.n_centres = n_centres
        self.n_neighbours = n_neighbours
        self.max_fit_contexts = max_fit_contexts
        self.r_inner = r_inner
        self.r_outer = r_outer
        self.bandwidth_scale = bandwidth_scale
        self.rng = rng

    def _validate_hyperparameters(self) -> None:
        _check_int("n_points", self.n_points, 2)
        _check_int("n_angular", self.n_angular, 1)
        _check_int("n_radial", self.n_radial, 1)
        n_centres = _check_int("n_centres", self.n_centres, 2)
        n_neighbours = _check_int("n_neighbours", self.n_neighbours, 1)
        if n_neighbours > n_centres:
            raise ValueError(f"expected n_neighbours <= n_centres={n_centres}, got n_neighbours={n_neighbours}")
        _check_int("max_fit_contexts", self.max_fit_contexts, n_centres)
        _check_radii(self.r_inner, self.r_outer)
        scale = self.bandwidth_scale
        if not is_finite_number(scale) or not scale > 0:
            raise ValueError(f"expected bandwidth_scale to be a finite positive number, got {scale!r}")

    def _contexts(self, silhouettes: np.ndarray) -> np.ndarray:
        return shape_contexts(
            silhouettes, self.n_points, self.n_angular, self.n_radial, float(self.r_inner), float(self.r_outer)
        )

    def fit(self, silhouettes: np.ndarray) -> ShapeContextHistogram:
        """Learn the codebook from training silhouettes.

        Args:
            silhouettes: (N, H, W) or (H, W) uint8, values 0 or 255.

        Returns:
            self, with ``codebook_``, ``bandwidth_`` and ``n_iter_`` set.

        Raises:
            ValueError: invalid hyperparameters or silhouettes, a silhouette too small (its index
                named), fewer training contexts than ``n_centres`` or too few distinct ones.
        """
        self._validate_hyperparameters()
        rng = as_generator(self.rng)
        contexts = self._contexts(silhouettes)
        contexts = contexts.reshape(-1, contexts.shape[-1])
        if len(contexts) < self.n_centres:
            raise ValueError(
                f"expected at least n_centres={self.n_centres} training shape contexts, got {len(contexts)} "
                f"({len(contexts) // self.n_points} silhouettes x n_points={self.n_points}); fit on more silhouettes"
            )
        if len(contexts) > self.max_fit_contexts:
            contexts = contexts[np.sort(rng.choice(len(contexts), size=self.max_fit_contexts, replace=False))]
        codebook, _, n_iter, converged = kmeans(
            contexts.astype(np.float64), self.n_centres, rng, what="training shape contexts"
        )
        if not converged:
            warnings.warn(
                f"k-means did not converge in {KMEANS_MAX_ITER} iterations; the codebook may be suboptimal",
                RuntimeWarning,
                stacklevel=2,
            )
        between = squared_distances(codebook, codebook, (codebook * codebook).sum(axis=1))
        np.fill_diagonal(between, np.inf)
        self.codebook_ = codebook
        spacing = float(np.sqrt(between.min(axis=1)).mean())  # > 0: the centres are distinct
        self.bandwidth_ = float(self.bandwidth_scale) * spacing
        self.n_iter_ = n_iter
        self._fitted_settings = self._settings()
        return self

    def _settings(self) -> dict[str, Any]:
        return {name: getattr(self, name) for name in (*self._INTEGER_HYPERPARAMETERS, *self._REAL_HYPERPARAMETERS)}

    def _check_fitted(self) -> None:
        """A RuntimeError before ``fit``, and a ValueError for a setting changed since: the codebook
        and the bandwidth were learned with the settings of the fit, which ``get_state`` writes."""
        if not hasattr(self, "codebook_"):
            raise RuntimeError(
                "this ShapeContextHistogram is not fitted yet: call fit(silhouettes) first, "
                "or load a fitted one with ShapeContextHistogram.from_state(state)"
            )
        for name, fitted in self._fitted_settings.items():
            if getattr(self, name) != fitted:
                raise ValueError(
                    f"this ShapeContextHistogram's {name} is {getattr(self, name)!r}, but its codebook was fitted "
                    f"with {name}={fitted!r}: set it back, or fit again"
                )

    def transform(self, silhouettes: np.ndarray) -> np.ndarray:
        """Histograms of the silhouettes' shape contexts over the codebook.

        Args:
            silhouettes: (N, H, W) or (H, W) uint8, values 0 or 255; one silhouette counts as N = 1.

        Returns:
            (N, n_centres) float64, non-negative, each row summing to 1.

        Raises:
            RuntimeError: called before ``fit`` (or ``from_state``).
            ValueError: invalid silhouettes, or a silhouette too small (its index named).
        """
        self._check_fitted()
        self._validate_hyperparameters()
        batch, contexts = _each_silhouettes_contexts(
            silhouettes, self.n_points, self.n_angular, self.n_radial, float(self.r_inner), float(self.r_outer)
        )
        centres = self.codebook_.astype(np.float32)
        centre_norms = (centres * centres).sum(axis=1)
        try:  # ** as before (pow is an ulp off x * x for some x, and the figures must not move)
            variance = self.bandwidth_**2
        except OverflowError:
            variance = math.inf
        inverse_variance = 1.0 / (2.0 * variance) if variance > 0 else math.inf  # 0 where it underflows
        n_centres, n_neighbours = len(centres), int(self.n_neighbours)
        histograms = np.empty((len(batch), n_centres), dtype=np.float64)
        for index, silhouette_contexts in enumerate(contexts):
            squared = (silhouette_contexts * silhouette_contexts).sum(axis=1)[:, None]
            squared = np.maximum(squared - 2 * (silhouette_contexts @ centres.T) + centre_norms, 0)
            if n_neighbours < n_centres:
                nearest = np.argpartition(squared, n_neighbours - 1, axis=1)[:, :n_neighbours]
            else:
                nearest = np.broadcast_to(np.arange(n_centres), squared.shape)
            nearest_squared = np.take_along_axis(squared, nearest, axis=1).astype(np.float64)
            # posterior over the nearest centres, equal priors: softmax of -d^2 / (2 bandwidth^2)
            beyond = nearest_squared - nearest_squared.min(axis=1, keepdims=True)
            # the nearest centre's vote is exp(0) = 1 even where the variance is 0 (0 x inf would be NaN)
            scaled = np.multiply(beyond, inverse_variance, out=np.zeros_like(beyond), where=beyond > 0)
            votes = np.exp(-scaled)
            votes /= votes.sum(axis=1, keepdims=True)
            histogram = np.bincount(nearest.ravel(), weights=votes.ravel(), minlength=n_centres)
            histograms[index] = histogram / histogram.sum()
        return histograms

    def fit_transform(self, silhouettes: np.ndarray) -> np.ndarray:
        """``fit(silhouettes)`` then ``transform(silhouettes)``: (N, n_centres) float64."""
        return self.fit(silhouettes).transform(silhouettes)

    def get_state(self) -> dict[str, np.ndarray | int | float]:
        """The fitted model as arrays and numbers only (storable without pickle).

        Returns:
            The hyperparameters (ints and floats; ``rng`` is not kept), ``codebook`` (n_centres,
            n_radial * n_angular) float64, ``bandwidth`` float and ``state_version`` int.

        Raises:
            RuntimeError: called before ``fit``.
        """
        self._check_fitted()
        return {
            "state_version": self._STATE_VERSION,
            **{name: int(getattr(self, name)) for name in self._INTEGER_HYPERPARAMETERS},
            **{name: float(getattr(self, name)) for name in self._REAL_HYPERPARAMETERS},
            "codebook": self.codebook_.copy(),
            "bandwidth": float(self.bandwidth_),
        }

    @classmethod
    def from_state(cls, state: dict[str, Any]) -> ShapeContextHistogram:
        """A fitted model from ``get_state()``'s dict (numbers may come back as 0-d arrays).

        A version-1 state (before ``bandwidth_scale``) loads with ``bandwidth_scale`` 1, the scale it
        was fitted at.

        Raises:
            ValueError: a missing key, an unknown state version, or values of the wrong shape or range.
        """

        def integer(key: str) -> int:
            value = np.asarray(state[key])
            if value.shape != () or not np.issubdtype(value.dtype, np.integer):
                raise ValueError(f"expected state[{key!r}] to be an integer, got {state[key]!r}")
            return int(value)

        def real(key: str) -> float:
            value = np.asarray(state[key])
            if value.shape != () or not np.issubdtype(value.dtype, np.number):
                raise ValueError(f"expected state[{key!r}] to be a number, got {state[key]!r}")
            return float(value)

        if "state_version" not in state:
            raise ValueError("expected a ShapeContextHistogram state with a 'state_version' key")
        version = integer("state_version")
        if version not in (1, cls._STATE_VERSION):
            raise ValueError(
                f"expected state_version 1 or {cls._STATE_VERSION}, got {version}: "
                "the state was written by another version of sma_model"
            )
        if version == 1:
            state = {**state, "bandwidth_scale": 1.0}
        expected = ("state_version", *cls._INTEGER_HYPERPARAMETERS, *cls._REAL_HYPERPARAMETERS, "codebook", "bandwidth")
        missing = [key for key in expected if key not in state]
        if missing:
            raise ValueError(f"expected a ShapeContextHistogram state with keys {list(expected)}, missing {missing}")
        model = cls(
            **{name: integer(name) for name in cls._INTEGER_HYPERPARAMETERS},
            **{name: real(name) for name in cls._REAL_HYPERPARAMETERS},
        )
        model._validate_hyperparameters()
        codebook = np.array(state["codebook"], dtype=np.float64)
        shape = (model.n_centres, model.n_radial * model.n_angular)
        if codebook.shape != shape or not np.isfinite(codebook).all():
            raise ValueError(
                f"expected state['codebook'] of shape {shape} with finite values, got shape {codebook.shape}"
            )
        bandwidth = real("bandwidth")
        if not (np.isfinite(bandwidth) and bandwidth > 0):
            raise ValueError(f"expected state['bandwidth'] to be a positive finite number, got {bandwidth}")
        model.codebook_ = codebook
        model.bandwidth_ = bandwidth
        model.n_iter_ = 0
        model._fitted_settings = model._settings()
        return model
