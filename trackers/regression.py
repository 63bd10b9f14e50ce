"""Ridge regression to poses: the SMA benchmark's linear baseline (``sma_model.ridge``) with what
the trackers need of it.

Agarwal and Triggs' linear regressor x = A f(z) + e with f(z) = z is the centre of their
discriminative likelihood (``RegressorLikelihood``), and the same ridge on the dynamical
prediction and the features together, x_t = C xp_t + D z_t, is their regressive tracker (eq. 8).
The trackers' kit cross-validates both over whole training clips, as the test clips are held out
(with fewer than five clips, over runs of each clip's frames held out from every view).
"""

from __future__ import annotations

import numpy as np

from sma_model.ridge import RidgeRegressor
from trackers.states import pose_to_state, wrap_angle


class RidgePoseRegressor(RidgeRegressor):
    """Features (or any inputs) -> pose vectors, by ridge regression (``sma_model.ridge.RidgeRegressor``).

    Attributes (after ``fit``), beside the ridge's own:
        error_covariance_ ((d, d), the cross-validated errors' covariance in the angle state, for
        ``RegressorLikelihood``).

    ``predict`` gives (n, D) poses (the heading pair is not renormalised).
    """

    def _held_out_fitted(self, targets: np.ndarray, predictions: np.ndarray) -> None:
        """The covariance of the chosen alpha's held-out errors, in the angle state (wrapped)."""
        residuals = wrap_angle(pose_to_state(targets) - pose_to_state(predictions))
        self.error_covariance_ = residuals.T @ residuals / len(residuals) + 1e-6 * np.eye(residuals.shape[1])

    def predict_state(self, inputs: np.ndarray) -> np.ndarray:
        """(d,) angle state of one (F,) input."""
        return pose_to_state(self.predict(np.asarray(inputs)[None]))[0]
