"""Ridge regression with the regulariser chosen by cross-validation: Agarwal and Triggs' linear
regressor x = A f(z) + e with f(z) = z, the static baseline the SMA is measured against.

Inputs are standardised (each cross-validation fold by its own training rows), the intercept is
not penalised, and alpha is picked by K-fold cross-validation over contiguous blocks
(neighbouring frames are nearly copies of each other, so shuffled folds would choose too little
regularisation), or over whole groups when ``fit`` is given them (a pair's clip, so that
held-out pairs are new motions, as test clips are; with too few clips, runs of each clip's
frames seen from every view: ``groups_or_blocks``). The trackers build on it
(``trackers.regression``).
"""

from __future__ import annotations

from typing import Self

import numpy as np

from sma_env.checks import is_finite_number, is_whole, real_array
from sma_model.maps import Standardiser, unchanged_on_failure

# Wide enough that the choice is inside it: on the trackers' built-in kit (standardised shape
# contexts, 16,832 pairs) the held-out error is least at 1e5, past an older grid's top of 1e4.
DEFAULT_ALPHAS = tuple(10.0 ** np.arange(-3, 8))
N_FOLDS = 5


def ridge_path(inputs: np.ndarray, targets: np.ndarray, alphas) -> list[tuple[np.ndarray, np.ndarray]]:
    """For each alpha, weights (F, D) and intercept (D,) minimising ||X W + b - Y||^2 + alpha ||W||^2
    (the Gram matrix computed once for all of them)."""
    mean_x, mean_y = inputs.mean(axis=0), targets.mean(axis=0)
    x, y = inputs - mean_x, targets - mean_y
    gram, moment = x.T @ x, x.T @ y
    solutions = []
    for alpha in alphas:
        weights = np.linalg.solve(gram + alpha * np.eye(x.shape[1]), moment)
        solutions.append((weights, mean_y - mean_x @ weights))
    return solutions


def solve_ridge(inputs: np.ndarray, targets: np.ndarray, alpha: float) -> tuple[np.ndarray, np.ndarray]:
    """Weights (F, D) and intercept (D,) minimising ||X W + b - Y||^2 + alpha ||W||^2."""
    return ridge_path(inputs, targets, (alpha,))[0]


def groups_or_blocks(labels: np.ndarray, n_folds: int = N_FOLDS, frames: np.ndarray | None = None) -> np.ndarray | None:
    """``labels`` (a pair's clip, say) as ``fit``'s groups where there are at least ``n_folds`` of
    them. Where there are fewer, and each pair's ``frames`` (its frame within its clip) are given:
    each clip's frames cut into ``n_folds`` runs of consecutive frames, every view of a frame in
    the run's group, so that no held-out pose is seen in training from another viewpoint (a
    training set's rows run clip by clip, then view by view, so contiguous blocks of them hold
    out a few views of every frame, whose other views stay in training). Otherwise None
    (contiguous blocks: for rows without frames, such as whole sequences)."""
    labels = np.asarray(labels)
    if len(np.unique(labels)) >= n_folds:
        return labels
    if frames is None:
        return None
    frames = np.asarray(frames)
    if frames.shape != labels.shape:
        raise ValueError(f"expected a frame per label, shape {labels.shape}, got {frames.shape}")
    groups = np.zeros(len(labels), dtype=np.int64)
    for index, label in enumerate(np.unique(labels)):
        rows = labels == label
        distinct, position = np.unique(frames[rows], return_inverse=True)
        groups[rows] = index * n_folds + position * n_folds // len(distinct)
    return groups if len(np.unique(groups)) >= n_folds else None


def folds(n: int, n_folds: int, groups: np.ndarray | None) -> list[np.ndarray]:
    """The row indices of each cross-validation fold: contiguous blocks, or runs of whole groups."""
    if groups is None:
        return np.array_split(np.arange(n), n_folds)
    groups = np.asarray(groups)
    if groups.shape != (n,):
        raise ValueError(f"expected a group label per pair, shape ({n},), got {groups.shape}")
    if groups.dtype.kind in "fc" and np.isnan(groups).any():  # NaN is no label: isin never matches it
        raise ValueError("expected a group label per pair, got NaN among the labels")
    _, first = np.unique(groups, return_index=True)
    if len(first) < n_folds:
        raise ValueError(f"expected at least n_folds={n_folds} groups to cross-validate over, got {len(first)}")
    in_order = groups[np.sort(first)]  # the groups as they first appear
    parts = [np.flatnonzero(np.isin(groups, part)) for part in np.array_split(in_order, n_folds)]
    if sum(len(part) for part in parts) != n:
        raise ValueError(f"expected group labels that np.unique and np.isin agree on, got {groups.dtype} labels")
    return parts


class RidgeRegressor:
    """Inputs (n, F) -> targets (n, D), by ridge regression with alpha chosen on held-out folds.

    Args:
        alphas: the regularisers tried; n_folds: cross-validation folds.

    Attributes (after ``fit``):
        alpha_, cv_errors_ (held-out mean squared error per alpha), weights_, intercept_,
        input_mean_, input_scale_ (the standardisation).

    Example:
        >>> rng = np.random.default_rng(0)
        >>> x = rng.normal(size=(100, 3))
        >>> y = x @ np.array([[1.0], [-2.0], [0.5]]) + 0.01 * rng.normal(size=(100, 1))
        >>> model = RidgeRegressor().fit(x, y)
        >>> model.alpha_, bool(np.abs(model.predict(x) - y).max() < 0.05)
        (0.001, True)
    """

    def __init__(self, alphas: tuple[float, ...] = DEFAULT_ALPHAS, n_folds: int = N_FOLDS) -> None:
        self.alphas = alphas
        self.n_folds = n_folds

    def fit(self, inputs: np.ndarray, targets: np.ndarray, groups: np.ndarray | None = None) -> Self:
        """Choose alpha by cross-validation, then fit on every pair; returns self.

        Args:
            inputs: (n, F); targets: (n, D).
            groups: (n,) labels (a pair's clip, say): each fold then holds whole groups, the groups
                in the order they first appear split into ``n_folds`` runs, so that no pair is
                predicted by a fit that saw its near-copies. None: contiguous blocks of pairs.

        A fit that raises leaves the regressor as it was.
        """
        with unchanged_on_failure(self):
            return self._fit(inputs, targets, groups)

    def _fit(self, inputs: np.ndarray, targets: np.ndarray, groups: np.ndarray | None) -> Self:
        inputs, targets = real_array(inputs, "inputs"), real_array(targets, "targets")
        if inputs.ndim != 2 or targets.ndim != 2 or len(inputs) != len(targets) or not targets.shape[1]:
            raise ValueError(
                f"expected (n, F) inputs and (n, D) targets with one n, D >= 1, got {inputs.shape} and {targets.shape}"
            )
        for name, values in (("inputs", inputs), ("targets", targets)):
            if not np.isfinite(values).all():
                raise ValueError(f"expected finite {name}, got NaN or infinity")
        n_folds = self.n_folds
        if not is_whole(n_folds, 2):
            raise ValueError(f"n_folds must be a whole number of at least 2, got {n_folds!r}")
        if len(inputs) < 2 * n_folds:
            raise ValueError(f"expected at least {2 * n_folds} training pairs, got {len(inputs)}")
        alphas = self.alphas
        if isinstance(alphas, str) or not hasattr(alphas, "__len__"):
            raise ValueError(f"expected alphas as a sequence of one or more positive finite numbers, got {alphas!r}")
        if not len(alphas) or not all(is_finite_number(a) and a > 0 for a in alphas):
            raise ValueError(f"expected one or more positive finite alphas, got {alphas}")
        # Each fold is standardised by its own training rows' statistics, so that the held-out
        # rows' inputs shape nothing the fold is scored with. Each fold's solutions are kept
        # (alphas x F x D), not its predictions (alphas x n x D, hundreds of MB at the benchmark's
        # 54k pairs): the chosen alpha's are recomputed.
        squared = np.zeros(len(self.alphas))
        solved = []
        for fold in folds(len(inputs), n_folds, groups):
            train = np.setdiff1d(np.arange(len(inputs)), fold)
            standardise = Standardiser.fit(inputs[train]).forward
            x_fold = standardise(inputs[fold])
            path = ridge_path(standardise(inputs[train]), targets[train], self.alphas)
            for i, (weights, intercept) in enumerate(path):
                squared[i] += np.sum((x_fold @ weights + intercept - targets[fold]) ** 2)
            solved.append((fold, x_fold, path))
        errors = squared / targets.size
        best = int(np.argmin(errors))
        self.alpha_, self.cv_errors_ = float(self.alphas[best]), errors
        held_out = np.empty_like(targets)
        for fold, x_fold, path in solved:
            weights, intercept = path[best]
            held_out[fold] = x_fold @ weights + intercept
        self._held_out_fitted(targets, held_out)
        standardiser = Standardiser.fit(inputs)  # a constant column's scale is 1
        self.input_mean_, self.input_scale_ = standardiser.mean, standardiser.scale
        x = (inputs - self.input_mean_) / self.input_scale_
        self.weights_, self.intercept_ = solve_ridge(x, targets, self.alpha_)
        return self

    def _held_out_fitted(self, targets: np.ndarray, predictions: np.ndarray) -> None:
        """A hook for what a subclass learns from the chosen alpha's held-out predictions."""

    def predict(self, inputs: np.ndarray) -> np.ndarray:
        """(n, D) targets of (n, F) inputs."""
        if not hasattr(self, "weights_"):
            raise RuntimeError(f"this {type(self).__name__} is not fitted yet: call fit(inputs, targets) first")
        inputs = real_array(inputs, "inputs")
        if inputs.ndim != 2 or inputs.shape[1] != len(self.input_mean_):
            raise ValueError(f"expected inputs of shape (n, {len(self.input_mean_)}), got {inputs.shape}")
        if not np.isfinite(inputs).all():
            raise ValueError("expected finite inputs, got NaN or infinity")
        return (inputs - self.input_mean_) / self.input_scale_ @ self.weights_ + self.intercept_
