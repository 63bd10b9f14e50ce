"""Condensation over the SMA's map choices, each particle carrying a Kalman filter (Rao-Blackwellised).

Which of the M specialized maps is right on a frame is a discrete unknown; given the sequence of
choices, the AR(2) dynamics and a Gaussian error around the chosen map's output make the pose a
linear Gaussian model that a Kalman filter solves exactly. So the particles sample only the
choices (Doucet et al. 2000; a switching measurement model), and each carries the Kalman mean of
the stacked state s = [x_t, x_{t-1}]. Every particle shares one covariance, because the Riccati
recursion does not depend on which map was chosen when the maps share one error covariance S.
Per frame, for particle j with predicted mean m_j and shared predicted covariance P:

    choose map k with probability ∝ pi_k N(mu_k; H m_j, H P H^T + S)        (pi_k: the SMA's weights)
    m_j <- m_j + G (mu_k - H m_j),  G = P H^T (H P H^T + S)^-1,  P <- (I - G H) P
    log w_j += log sum_k pi_k N(mu_k; H m_j, H P H^T + S)  (+ the filter's own likelihood at x_t, if any)

This is SMA-seeded Condensation where the dynamics' uncertainty, velocity included, is carried
exactly instead of by a cloud of 500 points in a 260-dimensional state. The estimate is the
weighted circular mean of the particles' x_t. Empty frames only predict, as do frames on which
the extra likelihood rejects every particle (log-likelihood -inf).
"""

from __future__ import annotations

import numpy as np

from sma_env.checks import is_number
from trackers.base import Estimate, TrackerBase
from trackers.condensation import (
    check_particle_settings,
    finite_log_weights,
    log_likelihood_of,
    particle_estimate,
    rejects_all,
)
from trackers.resampling import RESAMPLERS, normalise_log_weights
from trackers.states import pose_to_state, state_to_pose, wrap_angle


def check_error_scale(error_scale) -> None:
    """A ValueError unless ``error_scale`` (a covariance's multiplier) is a finite number above 0."""
    if not is_number(error_scale):
        raise ValueError(f"expected error_scale to be a number above 0, got {error_scale!r}")
    if not (np.isfinite(error_scale) and error_scale > 0):
        raise ValueError(f"expected error_scale to be a finite number above 0, got {error_scale}")


class SwitchingKalmanFilter(TrackerBase):
    """Particles over the SMA's map choices, each with a Kalman mean (shared covariance).

    Args:
        front_end: a ``SMAFrontEnd`` with a fitted posterior (its means and weights are used; the
            maps' error covariance S is the average of its per-map covariances).
        dynamics: a fitted dynamics model with ``to_linear()`` (``SecondOrderDynamics``).
        likelihood: an optional extra ``Likelihood`` (e.g. ``SilhouetteLikelihood``) at x_t.
        n_particles: N. resample_threshold, resampler: as ``ParticleFilter``.
        name: what reports call it.
        mirror: optional (n, D) poses -> their depth mirrors (``PoseCodec.depth_mirror``); when
            given, each hypothesis' mirror joins the choices, the two sharing its weight.
        error_scale: multiplies S (1: as fitted on the training pairs; larger trusts the dynamics
            more against the SMA's outputs).
        rng: seed or generator.

    The dynamics' linear form and S are read once, here: after refitting either, make a new
    filter (``make_tracker`` makes one per episode). The linear form's pull towards the mean pose
    is not wrapped (``LinearTransition``): a joint whose mean angle lies near pi would see its
    prediction jump as it crosses pi. The means of the built-in kit's dynamics and of the CMU
    training clips' are all at least 2.2 rad from pi (measured 2026-12-24).
    """

    def __init__(
        self,
        front_end,
        dynamics,
        likelihood=None,
        n_particles: int = 200,
        resample_threshold: float = 0.5,
        resampler: str = "systematic",
        name: str = "sma_switching_kalman",
        mirror=None,
        error_scale: float = 1.0,
        rng=None,
    ) -> None:
        super().__init__(rng)
        check_particle_settings(n_particles, resample_threshold, resampler)
        check_error_scale(error_scale)
        self.front_end, self.dynamics, self.likelihood = front_end, dynamics, likelihood
        self.n_particles, self.resample_threshold, self.resampler = int(n_particles), resample_threshold, resampler
        self.name, self.mirror = name, mirror
        linear = dynamics.to_linear()
        self._F, self._offset, self._Q = linear.F, linear.offset, linear.Q
        self._d = len(self._F) // 2
        cholesky = front_end.state_cholesky_
        self._S = float(error_scale) * np.mean(cholesky @ cholesky.transpose(0, 2, 1), axis=0)

    def _reset(self, observation, info):
        d, n = self._d, self.n_particles
        features = self.front_end.features(observation)
        observed = features is not None and (self.likelihood is None or self.likelihood.observe(observation, features))
        means, log_weights = self._hypotheses(features if features is not None else self.front_end.mean_features_)
        start = means[self.rng.choice(len(means), size=n, p=np.exp(log_weights))]
        self.means = np.hstack([start, start])  # at rest (docs/trackers.md, "Starting at rest")
        # x_t and x_{t-1} start equal, each uncertain by S
        self.covariance = np.block([[self._S, self._S], [self._S, self._S]]) + 1e-9 * np.eye(2 * d)
        log_likelihood = np.zeros(n)
        if observed and self.likelihood is not None:
            log_likelihood = log_likelihood_of(self.likelihood, self.means[:, :d])
            observed = not rejects_all(log_likelihood)
        self.log_weights = finite_log_weights(log_likelihood)  # uniform when it rejects them all
        return self._finish(log_likelihood if observed else None, observed)

    def _step(self, observation):
        d = self._d
        # s_t = F s_{t-1} + offset, P = F P F^T + Q
        self.means = self._wrapped(self.means @ self._F.T + self._offset)
        self.covariance = self._F @ self.covariance @ self._F.T + self._Q
        features = self.front_end.features(observation)
        observed = features is not None and (self.likelihood is None or self.likelihood.observe(observation, features))
        if not observed:
            return self._finish(None, observed=False)
        means, log_weights = self._hypotheses(features)
        innovation = self.covariance[:d, :d] + self._S  # H P H^T + S
        cholesky = np.linalg.cholesky(innovation)
        whitener = np.linalg.inv(cholesky)
        residuals = wrap_angle(means[None, :, :] - self.means[:, None, :d])  # (n, K, d)
        whitened = residuals @ whitener.T
        log_joint = log_weights[None, :] - 0.5 * np.sum(whitened**2, axis=2)
        log_joint -= np.sum(np.log(np.diag(cholesky))) + 0.5 * d * np.log(2 * np.pi)
        log_predictive = np.logaddexp.reduce(log_joint, axis=1)
        probabilities = np.exp(log_joint - log_predictive[:, None])
        choice = (np.cumsum(probabilities, axis=1) < self.rng.random(len(self.means))[:, None]).sum(axis=1)
        choice = np.minimum(choice, probabilities.shape[1] - 1)
        # G = P H^T (H P H^T + S)^-1; m += G r; P = (I - G H) P
        gain = np.linalg.solve(innovation, self.covariance[:d, :]).T  # (2d, d)
        means = self._wrapped(self.means + residuals[np.arange(len(choice)), choice] @ gain.T)
        log_likelihood = log_predictive
        if self.likelihood is not None:
            log_likelihood = log_likelihood + log_likelihood_of(self.likelihood, means[:, :d])
        combined = self.log_weights + log_likelihood
        if rejects_all(combined):  # the likelihood rejects every particle: predict only
            return self._finish(None, observed=False)
        covariance = self.covariance - gain @ self.covariance[:d, :]
        self.means, self.covariance = means, 0.5 * (covariance + covariance.T)
        self.log_weights = finite_log_weights(combined)
        return self._finish(log_likelihood, observed=True)

    def _hypotheses(self, features: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The SMA posterior's (K, d) means and (K,) log-weights, with their mirrors if asked."""
        posterior = self.front_end.posterior(features)
        if self.mirror is None:
            return posterior.means, posterior.log_weights
        mirrored = pose_to_state(self.mirror(state_to_pose(posterior.means)))
        log_weights = np.concatenate([posterior.log_weights, posterior.log_weights]) - np.log(2.0)
        return np.vstack([posterior.means, mirrored]), log_weights

    def _wrapped(self, means: np.ndarray) -> np.ndarray:
        """x_t wrapped to (-pi, pi] and x_{t-1} moved with it (their difference is the velocity)."""
        d = self._d
        current = wrap_angle(means[:, :d])
        return np.hstack([current, current - wrap_angle(means[:, :d] - means[:, d:])])

    def _finish(self, log_likelihood, observed: bool) -> Estimate:
        d = self._d
        self.log_weights = normalise_log_weights(self.log_weights)
        estimate = particle_estimate(
            self.means[:, :d], self.log_weights, log_likelihood, observed, extra_covariance=self.covariance[:d, :d]
        )
        if estimate.effective_sample_size < self.resample_threshold * self.n_particles:
            self.means = self.means[RESAMPLERS[self.resampler](estimate.weights, self.rng)]
            self.log_weights = np.full(self.n_particles, -np.log(self.n_particles))
        return estimate
