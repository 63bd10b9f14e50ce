"""Feedback functions zeta: pose -> features, and their noise, for scoring SMA hypotheses.

The SMA's maps give M candidate poses per input; the feedback function maps each candidate back
to feature space, where p(x | h) = N(x; zeta(h), Sigma_zeta) says how well it explains the
observed features (thesis secs. 3.7-3.9). ``LearnedFeedback`` is a one-hidden-layer perceptron
fit on (pose, feature) pairs (the thesis used 25 hidden units); ``RenderedFeedback`` renders the
pose with the env's body and camera and computes the features of the silhouette (zeta*). Both
estimate Sigma_zeta from the residuals on their training pairs.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np
import torch

from sma_env.checks import as_generator, covariance_and_cholesky, is_finite_number
from sma_model.maps import BatchedMaps, Standardiser, as_2d, check_whole_settings, unchanged_on_failure


def _training_pairs(poses: np.ndarray, features: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    poses, features = as_2d("poses", poses), as_2d("features", features)
    if len(poses) != len(features):
        raise ValueError(f"expected as many poses as feature rows, got {len(poses)} and {len(features)}")
    return poses, features


class Feedback(Protocol):
    """What inference needs of a feedback function."""

    noise_covariance_: np.ndarray  # (F, F)

    def transform(self, poses: np.ndarray) -> np.ndarray:
        """(n, D) poses -> (n, F) predicted features."""


def residual_covariance(residuals: np.ndarray, min_variance: float = 1e-8) -> np.ndarray:
    """(F, F) Sigma_zeta from (n, F) residuals x - zeta(h): their mean outer product, with a floor
    on the diagonal so it inverts.

    The noise model is N(x; zeta(h), Sigma_zeta), zero-mean, so this is the second moment about
    zero, not a covariance about the residuals' mean: a steady offset between zeta's features and
    the observed ones (a rendering that differs from the observations by a dilation, say) is error
    the model must allow for, not something to subtract.
    """
    residuals = np.asarray(residuals, dtype=np.float64)
    if residuals.ndim != 2 or len(residuals) < 2:
        raise ValueError(f"expected at least 2 residual rows to estimate a covariance, got shape {residuals.shape}")
    if not np.all(np.isfinite(residuals)):
        raise ValueError(
            "expected finite residuals (the feedback's features less the observed ones), got NaN or infinity"
        )
    covariance = residuals.T @ residuals / len(residuals)
    floor = max(min_variance, 1e-6 * float(np.mean(np.diag(covariance))))
    return covariance + floor * np.eye(len(covariance))


def noise_whitener(feedback: Feedback) -> np.ndarray:
    """(F, F) W = L^-1 for Sigma_zeta = L L^T, so that a residual r costs |W r|^2."""
    if not hasattr(feedback, "noise_covariance_"):
        raise RuntimeError(f"this {type(feedback).__name__} is not fitted yet: call fit(poses, features) first")
    _, cholesky = covariance_and_cholesky(feedback.noise_covariance_, "feedback noise covariance")
    return np.linalg.inv(cholesky)


def feedback_costs(
    feedback: Feedback, inputs: np.ndarray, candidates: np.ndarray, whitener: np.ndarray | None = None
) -> np.ndarray:
    """(n, C) costs (x - zeta(h))^T Sigma_zeta^-1 (x - zeta(h)) of (n, C, D) candidates for (n, F) inputs.

    ``whitener`` is ``noise_whitener(feedback)``, for callers that score many frames and keep it.
    """
    inputs = as_2d("inputs", inputs)
    candidates = np.asarray(candidates, dtype=np.float64)
    if candidates.ndim != 3 or len(candidates) != len(inputs) or not candidates.shape[1]:
        raise ValueError(
            f"expected (n, C, D) candidates, C >= 1, for the {len(inputs)} inputs, got shape {candidates.shape}"
        )
    if not np.all(np.isfinite(candidates)):
        raise ValueError("expected finite candidate poses, got NaN or infinity")
    n, count, dim = candidates.shape
    predicted = np.asarray(feedback.transform(candidates.reshape(n * count, dim)), dtype=np.float64)
    if predicted.shape != (n * count, inputs.shape[1]):
        raise ValueError(
            f"expected the feedback function to give ({n * count}, {inputs.shape[1]}) features for {n * count} "
            f"candidate poses (the inputs have {inputs.shape[1]}), got shape {predicted.shape}"
        )
    if not np.all(np.isfinite(predicted)):
        raise ValueError("the feedback function gave NaN or infinite features for some candidate poses")
    if whitener is None:
        whitener = noise_whitener(feedback)
    residuals = np.repeat(inputs, count, axis=0) - predicted  # (n * C, F), candidates of one input together
    with np.errstate(over="ignore"):  # refused below, not warned of
        costs = np.sum((residuals @ whitener.T) ** 2, axis=1).reshape(n, count)
    if not np.all(np.isfinite(costs)):  # squares past about 1e154 overflow
        raise ValueError(
            "the feedback costs overflow float64: the inputs (largest magnitude "
            f"{np.abs(inputs).max():.3g}) lie far outside the features the feedback was fitted to"
        )
    return costs


class LearnedFeedback:
    """A learned zeta: a one-hidden-layer sigmoid perceptron from pose to features.

    Args:
        n_hidden: hidden units (the thesis: 25).
        max_iter: L-BFGS iterations.
        weight_decay: L2 penalty on the weights (standardised units).
        rng: seed or generator for the initial weights.

    Attributes (after ``fit``): ``noise_covariance_`` (F, F) Sigma_zeta in feature units, from
    the residuals on the pairs the network was fitted to (so somewhat smaller than its error on
    pairs it has not seen: the mean output's choice does not depend on Sigma_zeta's scale, the
    sample set's weights do), ``n_features_``, ``n_poses_``.

    Example:
        >>> rng = np.random.default_rng(0)
        >>> poses = rng.normal(size=(200, 3))
        >>> features = np.column_stack([np.sin(poses[:, 0]), poses[:, 1] * poses[:, 2]])
        >>> feedback = LearnedFeedback(n_hidden=10, rng=0).fit(poses, features)
        >>> feedback.transform(poses[:5]).shape
        (5, 2)
    """

    def __init__(self, n_hidden: int = 25, *, max_iter: int = 500, weight_decay: float = 1e-4, rng=None) -> None:
        self.n_hidden = n_hidden
        self.max_iter = max_iter
        self.weight_decay = weight_decay
        self.rng = rng

    def fit(self, poses: np.ndarray, features: np.ndarray) -> LearnedFeedback:
        """Learn zeta from (n, D) poses to (n, F) features, then Sigma_zeta from its residuals; returns self.

        Raises:
            ValueError: misshapen, non-finite or too few pairs, or bad settings. A fit that raises
                leaves the feedback as it was.
        """
        with unchanged_on_failure(self):
            return self._fit(poses, features)

    def _fit(self, poses: np.ndarray, features: np.ndarray) -> LearnedFeedback:
        poses, features = _training_pairs(poses, features)
        check_whole_settings(self, ("n_hidden", "max_iter"))
        if not (is_finite_number(self.weight_decay) and self.weight_decay >= 0):
            raise ValueError(f"weight_decay must be a finite number, zero or positive, got {self.weight_decay!r}")
        rng = as_generator(self.rng)
        self.pose_scaler_ = Standardiser.fit(poses)
        self.feature_scaler_ = Standardiser.fit(features)
        generator = torch.Generator().manual_seed(int(rng.integers(2**62)))
        self.network_ = BatchedMaps(1, poses.shape[1], self.n_hidden, features.shape[1], generator)
        x = torch.from_numpy(self.pose_scaler_.forward(poses))
        y = torch.from_numpy(self.feature_scaler_.forward(features))
        optimiser = torch.optim.LBFGS(
            self.network_.parameters(), lr=1.0, max_iter=self.max_iter, line_search_fn="strong_wolfe"
        )

        def closure():
            optimiser.zero_grad()
            loss = ((self.network_(x)[0] - y) ** 2).mean()
            loss = loss + self.weight_decay * self.network_.weight_penalty()
            loss.backward()
            return loss

        optimiser.step(closure)
        self.n_poses_, self.n_features_ = poses.shape[1], features.shape[1]
        self.noise_covariance_ = residual_covariance(features - self.transform(poses))
        return self

    def transform(self, poses: np.ndarray) -> np.ndarray:
        """zeta(poses): (n, D) -> (n, F) features.

        Raises:
            RuntimeError: before ``fit``.
            ValueError: poses of another width than the fit's.
        """
        if not hasattr(self, "network_"):
            raise RuntimeError("this LearnedFeedback is not fitted yet: call fit(poses, features) first")
        poses = as_2d("poses", poses)
        if poses.shape[1] != self.n_poses_:
            raise ValueError(f"expected poses with {self.n_poses_} entries, got {poses.shape[1]}")
        with torch.no_grad():
            scaled = self.network_(torch.from_numpy(self.pose_scaler_.forward(poses)))[0].numpy()
        return self.feature_scaler_.inverse(scaled)


class RenderedFeedback:
    """The rendered zeta*: pose -> the env's renderer -> silhouette -> features.

    Args:
        render: a function from (n, D) poses to (n, H, W) silhouettes, such as
            ``SilhouettePoseEnv.render_poses``.
        features: a function from (n, H, W) silhouettes to (n, F) features, such as a fitted
            ``ShapeContextHistogram().transform``.

    ``fit(poses, features)`` estimates Sigma_zeta from the residuals between the features of the
    re-rendered poses and the observed ones (which differ by rendering noise and corruption).
    """

    def __init__(self, render: Callable[[np.ndarray], np.ndarray], features: Callable[[np.ndarray], np.ndarray]):
        self.render = render
        self.features = features

    def fit(self, poses: np.ndarray, features: np.ndarray) -> RenderedFeedback:
        poses, features = _training_pairs(poses, features)
        rendered = self.transform(poses)
        if rendered.shape != features.shape:
            raise ValueError(
                f"expected the rendered poses' features to be shaped like the observed ones, {features.shape}, "
                f"got {rendered.shape}"
            )
        self.noise_covariance_ = residual_covariance(features - rendered)
        return self

    def transform(self, poses: np.ndarray) -> np.ndarray:
        poses = as_2d("poses", poses)
        return np.asarray(self.features(self.render(poses)), dtype=np.float64)
