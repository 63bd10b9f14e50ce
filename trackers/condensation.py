"""Condensation over second-order states, with the SMA as importance function.

One loop, any dynamics and any likelihood. Each particle carries (x_t, x_{t-1}) because the
dynamics are second order. Per frame: propose, weigh (in logs), estimate (the weighted circular
mean, its covariance, the best particle), and resample (``resampler``) when the effective sample
size falls below ``resample_threshold`` N. Two proposals:

- ``"mixture"`` (ICondensation, Isard and Blake 1998): each particle moves by the dynamics or,
  with probability ``alpha``, is replaced by a draw from the SMA's posterior q(x | z_t)
  (``SMAFrontEnd.posterior``), and w_t = w_{t-1} p(z_t | x) p(x | x_{t-1}, x_{t-2}) / q_mix(x),
  q_mix = alpha q + (1 - alpha) p(x | x_{t-1}, x_{t-2}), the density it was drawn from. With
  ``alpha = 0`` and no re-seeding this is plain Condensation (the SMA only starts it).
- ``"fused"``: the SMA's posterior is a Gaussian mixture and the dynamics are Gaussian, so their
  product can be sampled exactly: each particle is drawn from the locally optimal proposal
  p(x | x_{t-1}, x_{t-2}) q(x | z_t) / normaliser and weighed by that normaliser (the predictive
  likelihood), times the filter's own likelihood if it has one (e.g. silhouette overlap). In a
  130-angle state, where almost no draw from the dynamics lands where the SMA points, this is
  what lets the SMA steer every particle.

Re-seeding: when the best particle the dynamics carried explains the frame worse, by more than
``reseed_margin`` nats, than the SMA's best hypothesis (``"mixture"``), or the best particle's
predictive likelihood is that far below a typical draw from the SMA's posterior (``"fused"``, whose
weight is a density over the whole state), or the effective sample size has collapsed to
``reseed_ess``, every particle is re-drawn from the SMA's posterior. A frame whose silhouette is
empty or tiny (a dropped frame) is not observed: the particles move by the dynamics and keep their
weights. So is a frame on which the likelihood (a plug-in's) rejects every particle, and every SMA
hypothesis, with log-likelihood -inf: it cannot tell them apart. Weights stay finite whatever
comes in.
"""

from __future__ import annotations

import numpy as np

from sma_env.checks import is_finite_number, is_number, is_whole
from trackers.base import Estimate, TrackerBase
from trackers.resampling import RESAMPLERS, effective_sample_size, normalise_log_weights
from trackers.states import state_to_pose, wrap_angle


def check_process_noise_scale(scale: float) -> float:
    """``scale`` as a float, or a ValueError unless it is a finite number of at least 1. (``ScaledNoise``'s
    log_density maps a residual r to r / sqrt(scale) and wraps it; below 1 that can pass pi and wrap
    round, giving a far state the density of a near one.)"""
    if not is_finite_number(scale) or scale < 1:
        raise ValueError(f"expected a finite process noise scale of at least 1 (a widening), got {scale!r}")
    return float(scale)


def check_particle_settings(n_particles: int, resample_threshold: float, resampler: str) -> None:
    """The settings every particle filter shares, checked once at construction."""
    if not is_whole(n_particles, 2):
        raise ValueError(f"expected n_particles to be a whole number >= 2, got {n_particles!r}")
    if not (is_number(resample_threshold) and 0.0 <= resample_threshold <= 1.0):
        raise ValueError(f"expected resample_threshold in [0, 1], got {resample_threshold!r}")
    if resampler not in RESAMPLERS:
        raise ValueError(f"expected resampler in {sorted(RESAMPLERS)}, got {resampler!r}")


def particle_estimate(
    states: np.ndarray,
    log_weights: np.ndarray,
    log_likelihood: np.ndarray | None,
    observed: bool,
    reseeded: bool = False,
    extra_covariance: np.ndarray | None = None,
) -> Estimate:
    """The ``Estimate`` of (N, d) particle states with normalised (N,) log-weights: the weighted
    circular mean, the weighted spread about it (plus ``extra_covariance``, e.g. each particle's own
    Kalman covariance), the best particle, the effective sample size, and log (1/N) sum_i
    p(z | x_i) from the (N,) ``log_likelihood`` (None when the frame was not observed)."""
    weights = np.exp(log_weights)
    mean = circular_mean(states, weights)
    residuals = wrap_angle(states - mean)
    covariance = (residuals * weights[:, None]).T @ residuals
    if extra_covariance is not None:
        covariance = extra_covariance + covariance
    total = None
    if log_likelihood is not None:
        total = float(np.logaddexp.reduce(log_likelihood) - np.log(len(log_likelihood)))
    return Estimate(
        pose=state_to_pose(mean[None])[0],
        state=mean,
        covariance=covariance,
        particles=states.copy(),
        weights=weights,
        best_pose=state_to_pose(states[int(np.argmax(log_weights))][None])[0],
        effective_sample_size=effective_sample_size(log_weights),
        log_likelihood=total,
        observed=observed,
        reseeded=reseeded,
    )


def circular_mean(states: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """(d,) the weighted circular mean of (n, d) angle states."""
    return np.arctan2(weights @ np.sin(states), weights @ np.cos(states))


class ParticleFilter(TrackerBase):
    """Condensation with an SMA proposal.

    Args:
        front_end: a ``SMAFrontEnd`` with a fitted posterior (seeds the particles).
        dynamics: a fitted ``Dynamics`` (``predict``, ``sample``, ``log_density``).
        likelihood: a ``Likelihood`` (``observe``, ``log_likelihood``).
        n_particles: N.
        alpha: fraction of particles drawn from the SMA each frame (0: plain Condensation).
        proposal: ``"mixture"`` (ICondensation: a fraction ``alpha`` of the particles from the
            SMA's posterior) or ``"fused"`` (every particle from the product of the dynamics and
            the SMA's mixture; see the module docstring).
        resample_threshold: resample when the effective sample size < this fraction of N.
        resampler: "systematic", "stratified", "multinomial" or "residual".
        reseed_margin: re-seed when the best dynamics-carried particle's log-likelihood is this far
            below the best SMA hypothesis' (None: never, for plain Condensation).
        reseed_ess: re-seed when the effective sample size is at most this (0: never).
        process_noise_scale: multiplies the dynamics' process noise covariance (``ScaledNoise``; >= 1).
        name: what reports call it.
        rng: seed or generator.

    Example:
        See ``trackers.compare`` for a trained one; ``check_tracker(tracker, env)`` checks any.
    """

    def __init__(
        self,
        front_end,
        dynamics,
        likelihood,
        n_particles: int = 500,
        alpha: float = 0.1,
        resample_threshold: float = 0.5,
        resampler: str = "systematic",
        reseed_margin: float | None = 10.0,
        reseed_ess: float = 0.0,
        process_noise_scale: float = 1.0,
        proposal: str = "mixture",
        name: str = "sma_icondensation",
        rng=None,
    ) -> None:
        super().__init__(rng)
        check_particle_settings(n_particles, resample_threshold, resampler)
        if not (is_number(alpha) and 0.0 <= alpha <= 1.0):
            raise ValueError(f"expected alpha as a number in [0, 1], got {alpha!r}")
        if proposal not in ("mixture", "fused"):
            raise ValueError(f"expected proposal 'mixture' or 'fused', got {proposal!r}")
        if reseed_margin is not None and not (is_number(reseed_margin) and 0 <= reseed_margin < np.inf):
            raise ValueError(f"expected reseed_margin to be None or a finite number >= 0, got {reseed_margin!r}")
        if not (is_number(reseed_ess) and 0 <= reseed_ess < np.inf):
            raise ValueError(f"expected reseed_ess to be a finite number >= 0, got {reseed_ess!r}")
        if likelihood is None and proposal != "fused":
            raise ValueError("a 'mixture' proposal needs a likelihood; only proposal='fused' can do without one")
        if check_process_noise_scale(process_noise_scale) != 1.0:
            dynamics = ScaledNoise(dynamics, process_noise_scale)
        self.front_end, self.dynamics, self.likelihood = front_end, dynamics, likelihood
        self.n_particles, self.alpha = int(n_particles), float(alpha)
        self.resample_threshold, self.resampler = float(resample_threshold), resampler
        self.reseed_margin, self.reseed_ess = reseed_margin, float(reseed_ess)
        self.proposal, self.name = proposal, name
        self._fused: dict | None = None

    # -- the loop --------------------------------------------------------------------------------

    def _reset(self, observation: np.ndarray, info: dict | None) -> Estimate:
        self.frames_reseeded = 0
        self._fused = None  # the dynamics may have been refitted since the last episode
        features = self.front_end.features(observation)
        observed = self._observe(observation, features)
        posterior = self.front_end.posterior(features if features is not None else self.front_end.mean_features_)
        self.states = posterior.sample(self.n_particles, self.rng)
        self.previous = self.states.copy()  # start at rest (docs/trackers.md, "Starting at rest")
        log_likelihood = np.zeros(self.n_particles)
        if observed and self.likelihood is not None:
            log_likelihood = log_likelihood_of(self.likelihood, self.states)
            observed = not rejects_all(log_likelihood)
        self.log_weights = finite_log_weights(log_likelihood)  # uniform when it rejects them all
        return self._finish(log_likelihood if observed else None, observed, reseeded=True)

    def _observe(self, observation: np.ndarray, features: np.ndarray | None) -> bool:
        if features is None:
            return False
        return self.likelihood is None or self.likelihood.observe(observation, features)

    def _step(self, observation: np.ndarray) -> Estimate:
        if self.proposal == "fused":
            return self._step_fused(observation)
        features = self.front_end.features(observation)
        observed = self._observe(observation, features)
        n = self.n_particles
        # x_t ~ p(x | x_{t-1}, x_{t-2}) for every particle; the SMA replaces a fraction alpha of them
        proposed = self.dynamics.sample(self.states, self.previous, self.rng)
        log_weights = self.log_weights.copy()
        # the SMA's posterior is needed only to propose from it or to tell whether the track is lost
        needs_posterior = observed and (self.alpha > 0 or self.reseed_margin is not None or self.reseed_ess > 0)
        posterior = self.front_end.posterior(features) if needs_posterior else None
        from_sma = np.zeros(n, dtype=bool)
        if observed and self.alpha > 0:
            from_sma = self.rng.random(n) < self.alpha
            if from_sma.any():
                proposed[from_sma] = posterior.sample(int(from_sma.sum()), self.rng)
            log_prior = self.dynamics.log_density(proposed, self.states, self.previous)
            log_sma = posterior.log_density(proposed)
            # w *= p(x | x_{t-1}, x_{t-2}) / (alpha q(x | z) + (1 - alpha) p(x | x_{t-1}, x_{t-2}))
            with np.errstate(divide="ignore"):  # alpha = 1: no dynamics term, log(0) = -inf
                log_mix = np.logaddexp(np.log(self.alpha) + log_sma, np.log1p(-self.alpha) + log_prior)
            log_weights += log_prior - log_mix
        # Every particle, an SMA draw too, carries on as the pair (x_t, its parent's x_t): the pair
        # its weight is of. A draw far from its parent gets that jump as a velocity, and the
        # weight's p(x | x_{t-1}, x_{t-2}) has already paid for it. (Until 2026-12-24 an SMA draw
        # kept its parent's velocity instead, an approximation that biased every later frame: on
        # the tests' second-order linear-Gaussian model at alpha 0.5, 0.074 off the exact
        # posterior mean, about 0.2 of its standard deviation, against 0.012 now.)
        self.previous, self.states = self.states, proposed
        if not observed:
            self.log_weights = normalise_log_weights(finite_log_weights(log_weights))
            return self._finish(None, observed=False, reseeded=False)
        log_likelihood = log_likelihood_of(self.likelihood, proposed)
        combined = log_weights + log_likelihood
        self.log_weights = finite_log_weights(combined)
        if self._lost(posterior, log_likelihood, from_sma):
            return self._reseed(posterior)
        if rejects_all(combined):  # and every SMA hypothesis: the frame tells nothing
            self.log_weights = normalise_log_weights(finite_log_weights(log_weights))
            return self._finish(None, observed=False, reseeded=False)
        return self._finish(log_likelihood, observed=True, reseeded=False)

    def _step_fused(self, observation: np.ndarray) -> Estimate:
        """One frame with the locally optimal proposal against the SMA's posterior.

        With Gaussian dynamics p(x | x_{t-1}, x_{t-2}) = N(x; m, Q) and the SMA's mixture
        q(x | z) = sum_k pi_k N(x; mu_k, S_k) as a discriminative likelihood, the product is again
        a mixture, so each particle can be drawn from it exactly: component k with probability
        ∝ pi_k N(mu_k; m, Q + S_k), then x ~ N(m + K_k (mu_k - m), (I - K_k) Q), K_k = Q (Q + S_k)^-1.
        The weight gains the predictive likelihood sum_k pi_k N(mu_k; m, Q + S_k), and the filter's
        own likelihood (if any, e.g. silhouette overlap) at the new particle.
        """
        features = self.front_end.features(observation)
        observed = self._observe(observation, features)
        mean = self.dynamics.predict(self.states, self.previous)
        if not observed:
            self.previous, self.states = self.states, self.dynamics.sample(self.states, self.previous, self.rng)
            return self._finish(None, observed=False, reseeded=False)
        posterior = self.front_end.posterior(features)
        parts = self._fused_parts(posterior)
        residuals = wrap_angle(posterior.means[:, None, :] - mean[None, :, :])  # (K, n, d) mu_k - m_j
        whitened = residuals @ parts["whiteners"].transpose(0, 2, 1)
        log_joint = (
            posterior.log_weights[:, None]
            - 0.5 * np.sum(whitened**2, axis=2)
            - parts["log_dets"][:, None]
            - 0.5 * mean.shape[1] * np.log(2 * np.pi)
        )
        log_predictive = np.logaddexp.reduce(log_joint, axis=0)  # (n,)
        probabilities = np.exp(log_joint - log_predictive[None, :])
        cumulative = np.cumsum(probabilities, axis=0)
        component = np.minimum((cumulative < self.rng.random(len(mean))[None, :]).sum(axis=0), len(cumulative) - 1)
        proposed = np.empty_like(mean)
        noise = self.rng.standard_normal(mean.shape)
        for k in np.unique(component):
            rows = component == k
            shift = residuals[k, rows] @ parts["gains"][k].T
            proposed[rows] = mean[rows] + shift + noise[rows] @ parts["cholesky"][k].T
        self.previous, self.states = self.states, wrap_angle(proposed)
        log_likelihood = log_predictive.copy()
        if self.likelihood is not None:
            log_likelihood += log_likelihood_of(self.likelihood, self.states)
            if rejects_all(self.log_weights + log_likelihood):
                # The plug-in rejects every particle, so it tells nothing; the particles were drawn
                # with the SMA's mixture as a likelihood, so they are weighed by it alone, as
                # without a plug-in (keeping the old weights left that term out of them).
                log_likelihood = log_predictive.copy()
        combined = self.log_weights + log_likelihood
        if rejects_all(combined):  # the SMA's predictive too: nothing to weigh by
            return self._finish(None, observed=False, reseeded=False)
        self.log_weights = finite_log_weights(combined)
        if self._collapsed() or self._fused_lost(posterior, log_predictive):
            return self._reseed(posterior)
        return self._finish(log_likelihood, observed=True, reseeded=False)

    def _reseed(self, posterior) -> Estimate:
        """An observed frame on which the track is lost: every particle re-drawn from the SMA's
        posterior, at rest, and weighed by the filter's likelihood (if it has one).

        As on the first frame, the draws are weighed by p(z | x) alone, not importance-corrected:
        the SMA's posterior serves as the prior on these frames. That is a sharper set than thesis
        eq. 3.48's, which draws from the maps' priors: the posterior's weights already hold the
        feedback's cost (``SMAFrontEnd.posterior``), so with the feature likelihood it counts twice.
        Weighing to eq. 3.48's set instead was measured and not adopted (docs/trackers.md,
        "Variants measured and not adopted")."""
        self.frames_reseeded += 1
        self.states = posterior.sample(self.n_particles, self.rng)
        self.previous = self.states.copy()
        log_likelihood = np.zeros(self.n_particles)
        if self.likelihood is not None:
            log_likelihood = log_likelihood_of(self.likelihood, self.states)
        observed = not rejects_all(log_likelihood)
        self.log_weights = finite_log_weights(log_likelihood)  # uniform when it rejects them all
        return self._finish(log_likelihood if observed else None, observed=observed, reseeded=True)

    def _fused_lost(self, posterior, log_predictive: np.ndarray) -> bool:
        """The fused track is lost when its best particle's predictive likelihood is below, by
        ``reseed_margin`` nats, the SMA posterior's density at a typical draw from it."""
        if self.reseed_margin is None:
            return False
        typical = float(np.median(posterior.log_density(posterior.sample(16, self.rng))))
        return float(np.max(log_predictive)) < typical - self.reseed_margin

    def _fused_parts(self, posterior) -> dict:
        """Per SMA component: (Q + S_k)'s whitener and half log-determinant, the gain K_k and the
        Cholesky factor of (I - K_k) Q. Q and S_k do not change between frames, so this is computed once."""
        if self._fused is not None and self._fused["key"] is posterior.cholesky:
            return self._fused
        process = self.dynamics.noise_covariance_
        sma = posterior.cholesky @ posterior.cholesky.transpose(0, 2, 1)
        total = process[None] + sma
        cholesky_total = np.linalg.cholesky(total)
        gains = np.linalg.solve(total, np.broadcast_to(process, total.shape)).transpose(0, 2, 1)  # Q (Q + S)^-1
        fused = process[None] - gains @ process[None]
        fused = 0.5 * (fused + fused.transpose(0, 2, 1)) + 1e-12 * np.eye(len(process))
        self._fused = {
            "key": posterior.cholesky,
            "whiteners": np.linalg.inv(cholesky_total),
            "log_dets": np.sum(np.log(np.diagonal(cholesky_total, axis1=1, axis2=2)), axis=1),
            "gains": gains,
            "cholesky": np.linalg.cholesky(fused),
        }
        return self._fused

    def _lost(self, posterior, log_likelihood: np.ndarray, from_sma: np.ndarray) -> bool:
        """The track is lost when the weights have collapsed, or when the best particle the dynamics
        carried explains the frame worse, by ``reseed_margin`` nats, than the SMA's best hypothesis."""
        if self._collapsed():
            return True
        if self.reseed_margin is None or from_sma.all():
            return False
        best_hypothesis = float(np.max(log_likelihood_of(self.likelihood, posterior.means)))
        return float(np.max(log_likelihood[~from_sma])) < best_hypothesis - self.reseed_margin

    def _collapsed(self) -> bool:
        """The weights have collapsed: the effective sample size is down to ``reseed_ess``."""
        return self.reseed_ess > 0 and effective_sample_size(self.log_weights) <= self.reseed_ess

    def _finish(self, log_likelihood: np.ndarray | None, observed: bool, reseeded: bool) -> Estimate:
        """Normalise, estimate, and resample when the effective sample size is low."""
        self.log_weights = normalise_log_weights(self.log_weights)
        estimate = particle_estimate(self.states, self.log_weights, log_likelihood, observed, reseeded)
        if estimate.effective_sample_size < self.resample_threshold * self.n_particles:
            chosen = RESAMPLERS[self.resampler](estimate.weights, self.rng)
            self.states, self.previous = self.states[chosen], self.previous[chosen]
            self.log_weights = np.full(self.n_particles, -np.log(self.n_particles))
        return estimate


class ScaledNoise:
    """Dynamics with their process noise covariance multiplied by ``scale`` (the mean unchanged).

    A model fitted to motion capture predicts the next true pose to within its one-step residual;
    a tracker's particles are estimates, whose errors from frame to frame are larger, so filters
    usually widen the process noise.
    """

    def __init__(self, dynamics, scale: float) -> None:
        self.dynamics, self.scale = dynamics, check_process_noise_scale(scale)

    @property
    def noise_covariance_(self) -> np.ndarray:
        return self.scale * self.dynamics.noise_covariance_

    def predict(self, prev: np.ndarray, prev2: np.ndarray) -> np.ndarray:
        return self.dynamics.predict(prev, prev2)

    def sample(self, prev: np.ndarray, prev2: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        mean = self.dynamics.predict(prev, prev2)
        return wrap_angle(mean + np.sqrt(self.scale) * wrap_angle(self.dynamics.sample(prev, prev2, rng) - mean))

    def log_density(self, states: np.ndarray, prev: np.ndarray, prev2: np.ndarray) -> np.ndarray:
        # N(x; m, sS) at x is N(m + (x - m)/sqrt(s); m, S) / s^(d/2)
        mean = self.dynamics.predict(prev, prev2)
        unscaled = wrap_angle(mean + wrap_angle(states - mean) / np.sqrt(self.scale))
        return self.dynamics.log_density(unscaled, prev, prev2) - 0.5 * states.shape[1] * np.log(self.scale)


def rejects_all(log_weights: np.ndarray) -> bool:
    """Whether no particle keeps a finite log-weight: the likelihood (a plug-in's) rejects every
    one, so the frame cannot tell them apart and is treated as unobserved, the weights kept."""
    return not np.isfinite(log_weights).any()


def finite_log_weights(log_weights: np.ndarray) -> np.ndarray:
    """Log-weights with NaN and +inf made impossible (-inf) and an all-impossible set made uniform."""
    log_weights = _invalid_as_impossible(log_weights)
    if not np.isfinite(log_weights).any():
        return np.zeros_like(log_weights)
    return log_weights


def log_likelihood_of(likelihood, states: np.ndarray) -> np.ndarray:
    """``likelihood.log_likelihood(states)`` with NaN and +inf, which no density gives (a plug-in's
    failure), made impossible (-inf): one bad value then neither turns the frame's total into NaN
    nor hides a lost track from the re-seeding test, whose maximum it would poison. A result of
    the wrong shape, or NaN for every state (a likelihood that failed, not one that judged), is a
    ValueError naming the likelihood."""
    values = np.asarray(likelihood.log_likelihood(states), dtype=float)
    name = f"{type(likelihood).__name__}.log_likelihood"
    if values.shape != (len(states),):
        raise ValueError(
            f"expected {name} to give ({len(states)},) values for {len(states)} states, got {values.shape}"
        )
    if len(values) and np.isnan(values).all():
        raise ValueError(f"{name} gave NaN for every one of {len(states)} states")
    return _invalid_as_impossible(values)


def _invalid_as_impossible(values: np.ndarray) -> np.ndarray:
    return np.where(np.isnan(values) | (values == np.inf), -np.inf, values)
