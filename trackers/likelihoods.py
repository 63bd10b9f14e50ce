"""Observation likelihoods p(z | x) for the particle filter, as small plug-ins.

Each is told the frame once (``observe(observation, features)``, False when it cannot use the
frame) and then scores any number of particle states (``log_likelihood(states) -> (n,)``):

- ``FeatureLikelihood``: a Gaussian in feature space through the SMA's feedback function,
  log p = -(z - zeta(x))^T Sigma_zeta^-1 (z - zeta(x)) / 2T + const.
- ``SilhouetteLikelihood``: renders every particle (one batched call) and scores its overlap with
  the observed silhouette, log p = -(1 - IoU) / T, after shifting the rendering vertically so its
  centroid row meets the observation's (the renderer stands the pose at its rest height; the
  camera follows the body across the floor, so only the root's height differs).
- ``RegressorLikelihood``: Agarwal and Triggs' discriminative Gaussian (their sec. 5.2), centred
  on a regressor's output for the frame, log p = log N(x; r(z), S) / T + const, S learned on
  training data.

T is a temperature (1 leaves the Gaussian as it is): a 100-D Gaussian whose errors are not
really independent is far too sure of itself, and a particle filter needs weights that do not
all collapse onto one particle. Each log-likelihood leaves out its constant (the Gaussians'
-log |2 pi S| / 2): the weights and the re-seeding test do not depend on it, and
``Estimate.log_likelihood`` is log (1/N) sum_i p(z | x_i) up to it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np

from sma_env.checks import covariance_and_cholesky, is_finite_number
from trackers.states import state_to_pose, wrap_angle


class Likelihood(Protocol):
    """What the particle filter needs of a likelihood (the three below are the package's own)."""

    def observe(self, observation: np.ndarray, features: np.ndarray | None) -> bool:
        """Take the frame: its (H, W) silhouette and the SMA's features of it (None where the front
        end could not describe it); False when this likelihood cannot score it."""
        ...

    def log_likelihood(self, states: np.ndarray) -> np.ndarray:
        """(n,) log p(z | x) of (n, D - 1) particle states for the frame observed, up to a constant."""
        ...


def _check_temperature(temperature: float) -> float:
    if not is_finite_number(temperature) or temperature <= 0:
        raise ValueError(f"expected a positive finite temperature, got {temperature!r}")
    return float(temperature)


class FeatureLikelihood:
    """N(z; zeta(x), Sigma_zeta)^(1/T) through a ``SMAFrontEnd``'s feedback function."""

    def __init__(self, front_end, temperature: float = 1.0) -> None:
        self.front_end = front_end
        self.temperature = _check_temperature(temperature)
        self._features: np.ndarray | None = None

    def observe(self, observation: np.ndarray, features: np.ndarray | None) -> bool:
        self._features = features
        return features is not None

    def log_likelihood(self, states: np.ndarray) -> np.ndarray:
        return -0.5 * self.front_end.feedback_costs(self._features, state_to_pose(states)) / self.temperature


class SilhouetteLikelihood:
    """exp(-(1 - IoU) / T) between the observed silhouette and each particle's rendering.

    Args:
        render: (n, D) poses -> (n, H, W) uint8 silhouettes, such as ``SilhouettePoseEnv.render_poses``
            (batched and fast with ``renderer="fast"``).
        temperature: T.
    """

    def __init__(self, render: Callable[[np.ndarray], np.ndarray], temperature: float = 0.05) -> None:
        self.render = render
        self.temperature = _check_temperature(temperature)
        self._mask: np.ndarray | None = None

    def observe(self, observation: np.ndarray, features: np.ndarray | None) -> bool:
        mask = observation > 0
        if not mask.any():
            self._mask = None
            return False
        self._mask = np.packbits(mask, axis=1)  # (H, W / 8) bytes
        self._shape = mask.shape
        self._row = float(np.mean(np.nonzero(mask)[0]))
        self._area = int(np.count_nonzero(mask))
        return True

    def log_likelihood(self, states: np.ndarray) -> np.ndarray:
        renders = np.asarray(self.render(state_to_pose(states)))
        if renders.ndim != 3 or len(renders) != len(states):
            raise ValueError(
                f"the renderer gave an array of shape {renders.shape} for {len(states)} poses; "
                "expected (n, H, W) silhouettes, one per pose"
            )
        if renders.dtype.kind == "f" and not np.isfinite(renders).all():
            raise ValueError("the renderer gave NaN or infinite pixels")
        return -(1.0 - self.overlap(renders > 0)) / self.temperature

    def overlap(self, renders: np.ndarray) -> np.ndarray:
        """(n,) IoU of (n, H, W) boolean renderings with the observed mask, each shifted vertically
        by a whole number of rows so that its centroid row meets the observation's."""
        if renders.shape[1:] != self._shape:
            raise ValueError(
                f"the observed silhouette is {self._shape[0]} x {self._shape[1]} pixels and the renderer draws "
                f"{renders.shape[1]} x {renders.shape[2]}: observe frames of the size the tracker renders"
            )
        n, height, _ = renders.shape
        packed = np.packbits(renders, axis=2)  # (n, H, W / 8): popcounts on bytes are 8 times cheaper
        row_mass = np.bitwise_count(packed).sum(axis=2, dtype=np.int64)  # (n, H)
        area = row_mass.sum(axis=1)
        rows = np.arange(height)
        centroid = np.divide(row_mass @ rows, area, out=np.full(n, self._row), where=area > 0)
        shift = np.rint(self._row - centroid).astype(np.int64)  # rows to move each rendering down
        intersection = np.zeros(n, dtype=np.int64)
        kept = np.zeros(n, dtype=np.int64)  # the rendering's area still inside the frame once shifted
        for amount in np.unique(shift):  # a handful of distinct shifts: move the mask up instead
            group = shift == amount
            source = rows + amount  # the mask row that each rendered row lands on
            inside = (source >= 0) & (source < height)
            moved = np.zeros_like(self._mask)
            moved[inside] = self._mask[source[inside]]
            intersection[group] = np.bitwise_count(packed[group] & moved).sum(axis=(1, 2), dtype=np.int64)
            kept[group] = row_mass[group][:, inside].sum(axis=1)
        union = kept + self._area - intersection
        return intersection / np.maximum(union, 1)


class RegressorLikelihood:
    """N(x; r(z), S)^(1/T), up to a constant: a Gaussian centred on a regressor's estimate for the frame.

    Args:
        regress: (F,) features -> (d,) state, e.g. ``RidgePoseRegressor.predict_state``.
        covariance: (d, d) S, the regressor's error covariance on (held-out) training data.
        temperature: T.
    """

    def __init__(self, regress: Callable[[np.ndarray], np.ndarray], covariance: np.ndarray, temperature: float = 1.0):
        self.regress = regress
        self.temperature = _check_temperature(temperature)
        _, cholesky = covariance_and_cholesky(covariance, "covariance")
        self._whitener = np.linalg.inv(cholesky)
        self._centre: np.ndarray | None = None

    def observe(self, observation: np.ndarray, features: np.ndarray | None) -> bool:
        self._centre = None
        if features is None:
            return False
        centre = np.asarray(self.regress(features), dtype=np.float64)
        dim = len(self._whitener)
        if centre.shape != (dim,) or not np.all(np.isfinite(centre)):
            raise ValueError(
                f"expected the regressor to give a finite ({dim},) state, the covariance's size, "
                f"got shape {centre.shape}" + ("" if centre.shape != (dim,) else " with NaN or infinite entries")
            )
        self._centre = centre
        return True

    def log_likelihood(self, states: np.ndarray) -> np.ndarray:
        whitened = wrap_angle(states - self._centre[None, :]) @ self._whitener.T
        return -0.5 * np.sum(whitened**2, axis=1) / self.temperature
