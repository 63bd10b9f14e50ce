"""Ridge regression to poses, with the regulariser chosen by cross-validation.

Agarwal and Triggs' linear regressor x = A f(z) + e with f(z) = z (their static baseline, and the
centre of their discriminative likelihood), and the input of their regressive tracker (eq. 8),
x_t = C xp_t + D z_t: the same ridge on the dynamical prediction and the features together.
Inputs are standardised, the intercept is not penalised, and lambda is picked by K-fold
cross-validation over contiguous blocks (neighbouring frames are nearly copies of each other, so
shuffled folds would choose too little regularisation), or over whole groups when ``fit`` is
given them (the trackers' kit holds out whole clips, as the test clips are held out).
"""

from __future__ import annotations

import numpy as np

from sma_env.checks import is_whole
from trackers.states import pose_to_state, wrap_angle

# Wide enough that the kit's choice is inside it: on the built-in kit's shape contexts the held-out
# error is least at 1e5 (standardised inputs, 16,832 pairs), past the old grid's top of 1e4.
DEFAULT_ALPHAS = tuple(10.0 ** np.arange(-3, 8))


def _solve_ridge(inputs: np.ndarray, targets: np.ndarray, alpha: float) -> tuple[np.ndarray, np.ndarray]:
    """Weights (F, D) and intercept (D,) minimising ||X W + b - Y||^2 + alpha ||W||^2."""
    mean_x, mean_y = inputs.mean(axis=0), targets.mean(axis=0)
    x, y = inputs - mean_x, targets - mean_y
    weights = np.linalg.solve(x.T @ x + alpha * np.eye(x.shape[1]), x.T @ y)
    return weights, mean_y - mean_x @ weights


def _folds(n: int, n_folds: int, groups: np.ndarray | None) -> list[np.ndarray]:
    """The row indices of each cross-validation fold: contiguous blocks, or runs of whole groups."""
    if groups is None:
        return np.array_split(np.arange(n), n_folds)
    groups = np.asarray(groups)
    if groups.shape != (n,):
        raise ValueError(f"expected a group label per pair, shape ({n},), got {groups.shape}")
    _, first = np.unique(groups, return_index=True)
    if len(first) < n_folds:
        raise ValueError(f"expected at least n_folds={n_folds} groups to cross-validate over, got {len(first)}")
    in_order = groups[np.sort(first)]  # the groups as they first appear
    return [np.flatnonzero(np.isin(groups, part)) for part in np.array_split(in_order, n_folds)]


class RidgePoseRegressor:
    """Features (or any inputs) -> pose vectors, by ridge regression.

    Args:
        alphas: the regularisers tried; n_folds: contiguous cross-validation folds.

    Attributes (after ``fit``):
        alpha_, cv_errors_ (mean squared error per alpha), weights_, intercept_, error_covariance_
        ((d, d), the cross-validated errors' covariance in the angle state, for ``RegressorLikelihood``).
    """

    def __init__(self, alphas: tuple[float, ...] = DEFAULT_ALPHAS, n_folds: int = 5) -> None:
        self.alphas = alphas
        self.n_folds = n_folds

    def fit(self, inputs: np.ndarray, poses: np.ndarray, groups: np.ndarray | None = None) -> RidgePoseRegressor:
        """Choose alpha by cross-validation, then fit on every pair; returns self.

        Args:
            inputs: (n, F); poses: (n, D).
            groups: (n,) labels (a pair's clip, say): each fold then holds whole groups, the groups
                in the order they first appear split into ``n_folds`` runs, so that no pair is
                predicted by a fit that saw its near-copies. None: contiguous blocks of pairs.
        """
        inputs, poses = np.asarray(inputs, dtype=np.float64), np.asarray(poses, dtype=np.float64)
        if inputs.ndim != 2 or poses.ndim != 2 or len(inputs) != len(poses):
            raise ValueError(
                f"expected (n, F) inputs and (n, D) poses with one n, got {inputs.shape} and {poses.shape}"
            )
        for name, values in (("inputs", inputs), ("poses", poses)):
            if not np.isfinite(values).all():
                raise ValueError(f"expected finite {name}, got NaN or infinity")
        n_folds = self.n_folds
        if not is_whole(n_folds, 2):
            raise ValueError(f"n_folds must be a whole number of at least 2, got {n_folds!r}")
        if len(inputs) < 2 * n_folds:
            raise ValueError(f"expected at least {2 * n_folds} training pairs, got {len(inputs)}")
        if not len(self.alphas) or not all(np.isfinite(a) and a > 0 for a in self.alphas):
            raise ValueError(f"expected one or more positive finite alphas, got {self.alphas}")
        self.input_mean_, self.input_scale_ = inputs.mean(axis=0), inputs.std(axis=0) + 1e-12
        x = (inputs - self.input_mean_) / self.input_scale_
        folds = _folds(len(x), n_folds, groups)
        errors = np.zeros(len(self.alphas))
        held_out = np.empty((len(self.alphas), *poses.shape))
        for fold in folds:
            train = np.setdiff1d(np.arange(len(x)), fold)
            for i, alpha in enumerate(self.alphas):
                weights, intercept = _solve_ridge(x[train], poses[train], alpha)
                held_out[i, fold] = x[fold] @ weights + intercept
        errors = np.mean((held_out - poses[None]) ** 2, axis=(1, 2))
        best = int(np.argmin(errors))
        self.alpha_, self.cv_errors_ = float(self.alphas[best]), errors
        residuals = wrap_angle(pose_to_state(poses) - pose_to_state(held_out[best]))
        self.error_covariance_ = residuals.T @ residuals / len(residuals) + 1e-6 * np.eye(residuals.shape[1])
        self.weights_, self.intercept_ = _solve_ridge(x, poses, self.alpha_)
        return self

    def predict(self, inputs: np.ndarray) -> np.ndarray:
        """(n, D) poses of (n, F) inputs (the heading pair is not renormalised)."""
        if not hasattr(self, "weights_"):
            raise RuntimeError("this RidgePoseRegressor is not fitted yet: call fit(inputs, poses) first")
        inputs = np.asarray(inputs, dtype=np.float64)
        if inputs.ndim != 2 or inputs.shape[1] != len(self.input_mean_):
            raise ValueError(f"expected inputs of shape (n, {len(self.input_mean_)}), got {inputs.shape}")
        if not np.isfinite(inputs).all():
            raise ValueError("expected finite inputs, got NaN or infinity")
        return (inputs - self.input_mean_) / self.input_scale_ @ self.weights_ + self.intercept_

    def predict_state(self, inputs: np.ndarray) -> np.ndarray:
        """(d,) angle state of one (F,) input."""
        return pose_to_state(self.predict(np.asarray(inputs)[None]))[0]
