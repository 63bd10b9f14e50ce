"""The SMA as the trackers use it: features of a silhouette, hypotheses, and a posterior over states.

``SMAFrontEnd`` wraps a fitted ``SpecializedMappings``, its feedback function and its feature
extractor. Per frame it turns a silhouette into features (or None when the silhouette is too
small to describe: a dropped frame), the M map outputs, the feedback costs of any poses, and the
mean-output estimate (thesis eq. 4.3). ``posterior(features)`` is the SMA's density over the
trackers' angle state q(x | z) = sum_k pi_k(z) N(x; phi_k(z), S_k): a mixture with one Gaussian
at each map's output. Its weights are the maps' priors times the feedback likelihood of their
outputs, pi_k ∝ lambda_k exp(-c_k / 2 tau); ``fit_posterior`` learns the per-map covariances S_k
(residuals of the map that best explains each training pose, in state space, where the thesis'
Sigma_k live in the maps' reduced output space) and the temperature tau (the one that gives the
true training states the highest mean log density). The trackers sample their particles from it
and weigh by its density, which they can only do because it is a density they can evaluate.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from sma_env.checks import as_generator, is_number, is_whole
from sma_model.features import UndescribableSilhouette, as_silhouette_batch
from sma_model.feedback import feedback_costs, noise_whitener
from trackers.states import pose_to_state, wrap_angle

MIN_FOREGROUND_PIXELS = 50  # smaller silhouettes are treated as dropped frames (a body covers ~1,500 pixels)


@dataclass(frozen=True)
class GaussianMixture:
    """A mixture of Gaussians over angle states, residuals wrapped to (-pi, pi].

    Attributes:
        means: (K, d). log_weights: (K,) normalised. cholesky: (K, d, d) lower factors of the
        covariances; whiteners: (K, d, d) their inverses; log_dets: (K,) half the log-determinants.
    """

    means: np.ndarray
    log_weights: np.ndarray
    cholesky: np.ndarray
    whiteners: np.ndarray
    log_dets: np.ndarray

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """(n, d) states drawn from the mixture."""
        components = rng.choice(len(self.means), size=n, p=np.exp(self.log_weights))
        noise = rng.standard_normal((n, self.means.shape[1]))
        for k in np.unique(components):  # one matrix product per component drawn
            rows = components == k
            noise[rows] = noise[rows] @ self.cholesky[k].T
        return wrap_angle(self.means[components] + noise)

    def component_log_density(self, states: np.ndarray) -> np.ndarray:
        """(n, K) log N(x; mean_k, S_k) of (n, d) states."""
        residuals = wrap_angle(states[None, :, :] - self.means[:, None, :])  # (K, n, d)
        whitened = residuals @ self.whiteners.transpose(0, 2, 1)  # a batched product: BLAS, not einsum's loops
        dim = self.means.shape[1]
        return (-0.5 * np.sum(whitened**2, axis=2) - self.log_dets[:, None]).T - 0.5 * dim * np.log(2 * np.pi)

    def log_density(self, states: np.ndarray) -> np.ndarray:
        """(n,) log q(x) of (n, d) states."""
        return np.logaddexp.reduce(self.log_weights[None, :] + self.component_log_density(states), axis=1)


class SMAFrontEnd:
    """A fitted SMA, its feedback and its features, frame by frame.

    Args:
        model: a fitted ``sma_model.SpecializedMappings``.
        feedback: its fitted feedback function (``transform`` and ``noise_covariance_``).
        extract: (n, H, W) uint8 silhouettes -> (n, F) features (the codebook's ``transform``).
        codebook: the fitted ``ShapeContextHistogram`` behind ``extract``, if any (kept for saving).

    ``features`` remembers the last ``FEATURE_CACHE_FRAMES`` silhouettes it described (the
    oldest forgotten first), so trackers that share a front end on the same episode compute each
    frame's features once.
    """

    FEATURE_CACHE_FRAMES = 512  # a CMU episode at 30 fps is 47-79 frames; each entry about 8 kB

    def __init__(self, model, feedback, extract: Callable[[np.ndarray], np.ndarray], codebook=None) -> None:
        self.model = model
        self.feedback = feedback
        self.extract = extract
        self.codebook = codebook
        self._described: dict[bytes, np.ndarray | None] = {}  # in the order described
        self._last_posterior: tuple[bytes, GaussianMixture] | None = None
        self._feedback_whitener = noise_whitener(feedback)

    @classmethod
    def from_saved(cls, saved) -> SMAFrontEnd:
        """From ``sma_model.persistence.load_model``'s ``SavedModel`` (shape-context or moment features)."""
        if saved.feedback is None:
            raise ValueError("the saved SMA has no feedback function; train it with sma_model.train")
        if saved.features is not None:
            return cls(saved.model, saved.feedback, saved.features.transform, codebook=saved.features)
        from sma_model.features import moment_features

        return cls(saved.model, saved.feedback, moment_features)

    # -- per frame -------------------------------------------------------------------------------

    def features(self, observation: np.ndarray) -> np.ndarray | None:
        """(F,) features of a (H, W) 0/255 silhouette, or None when it is too small to describe
        (fewer than ``MIN_FOREGROUND_PIXELS``, or no edge to sample: isolated pixels only).

        Raises:
            ValueError: a pixel other than 0 or 255 (a uint8 0/1 mask, say), however few there are.
        """
        key = observation.tobytes() + bytes(str(observation.shape), "ascii")
        if key in self._described:
            return self._described[key]
        batch = as_silhouette_batch(observation)  # before the count: a small frame of 1s is not a dropped one
        features = None
        if np.count_nonzero(batch) >= MIN_FOREGROUND_PIXELS:
            try:
                features = np.asarray(self.extract(batch), dtype=np.float64)[0]
            except UndescribableSilhouette:  # speckle: a frame with nothing to measure, as a dropped one
                features = None
        if len(self._described) >= self.FEATURE_CACHE_FRAMES:
            del self._described[next(iter(self._described))]
        self._described[key] = features
        return features

    def clear_cache(self) -> None:
        """Forget the silhouettes' features and the last posterior (benchmarks time them afresh)."""
        self._described.clear()
        self._last_posterior = None

    def hypotheses(self, features: np.ndarray) -> np.ndarray:
        """(M, D) the maps' outputs as pose vectors."""
        return self.model.hypotheses(features[None])[0]

    def feedback_costs(self, features: np.ndarray, poses: np.ndarray) -> np.ndarray:
        """(n,) (z - zeta(h))^T Sigma_zeta^-1 (z - zeta(h)) for (n, D) poses."""
        return feedback_costs(self.feedback, features[None], poses[None], self._feedback_whitener)[0]

    def mean_output(self, features: np.ndarray, hypotheses: np.ndarray | None = None) -> tuple[np.ndarray, int]:
        """The mean-output estimate (eq. 4.3): the (D,) hypothesis whose feedback best explains z, and its map.

        ``hypotheses``: the (M, D) ``hypotheses(features)``, if the caller has them already.
        """
        if hypotheses is None:
            hypotheses = self.hypotheses(features)
        best = int(np.argmin(self.feedback_costs(features, hypotheses)))
        return hypotheses[best], best

    # -- the posterior over states --------------------------------------------------------------

    def fit_posterior(
        self,
        features: np.ndarray,
        poses: np.ndarray,
        shrinkage: float = 50.0,
        min_variance: float = 1e-4,
        max_points: int = 4000,
        rng=None,
    ) -> SMAFrontEnd:
        """Learn the per-map state covariances S_k and the weight temperature tau from training pairs.

        Args:
            features: (n, F) training features; poses: (n, D) their true poses.
            shrinkage: pseudo-count pulling each S_k towards the pooled covariance (maps with few points).
            min_variance: added to each S_k's diagonal (radians squared).
            max_points: at most this many pairs are used (a random subset).
            rng: seed or generator that draws that subset.
        """
        features, poses = np.asarray(features, dtype=np.float64), np.asarray(poses, dtype=np.float64)
        if features.ndim != 2 or poses.ndim != 2 or len(features) != len(poses) or len(poses) < 2:
            raise ValueError(
                f"expected (n, F) features and (n, D) poses with the same n >= 2, "
                f"got {features.shape} and {poses.shape}"
            )
        for name, value in (("shrinkage", shrinkage), ("min_variance", min_variance)):
            # shrinkage 0 would leave a map that owns no training pair with the covariance 0 / 0
            if not (is_number(value) and 0 < value < np.inf):
                raise ValueError(f"expected {name} to be a finite number above 0, got {value!r}")
        if not is_whole(max_points, 2):
            raise ValueError(f"expected max_points to be a whole number of at least 2, got {max_points!r}")
        rng = as_generator(rng)
        if len(poses) > max_points:
            rows = np.sort(rng.choice(len(poses), size=max_points, replace=False))
            features, poses = features[rows], poses[rows]
        self.mean_features_ = features.mean(axis=0)  # what the trackers start from on an empty first frame
        n, n_maps = len(poses), self.model.n_maps
        hypotheses = self.model.hypotheses(features)  # (n, M, D)
        truth = pose_to_state(poses)
        residuals = wrap_angle(
            truth[:, None, :] - pose_to_state(hypotheses.reshape(n * n_maps, -1)).reshape(n, n_maps, -1)
        )
        best = np.argmin(np.sum(residuals**2, axis=2), axis=1)
        chosen = residuals[np.arange(n), best]
        pooled = chosen.T @ chosen / n
        dim = truth.shape[1]
        covariances = np.empty((n_maps, dim, dim))
        for k in range(n_maps):
            own = chosen[best == k]
            covariances[k] = (own.T @ own + shrinkage * pooled) / (len(own) + shrinkage)
        covariances += min_variance * np.eye(dim)
        self.state_cholesky_ = np.linalg.cholesky(covariances)
        self.state_whiteners_ = np.linalg.inv(self.state_cholesky_)
        self.state_log_dets_ = np.sum(np.log(np.diagonal(self.state_cholesky_, axis1=1, axis2=2)), axis=1)

        # tau: the temperature under which the true states are most probable
        costs = feedback_costs(self.feedback, features, hypotheses, self._feedback_whitener)  # (n, M)
        means = pose_to_state(hypotheses.reshape(n * n_maps, -1)).reshape(n, n_maps, -1)
        whitened = np.einsum("kij,nkj->nki", self.state_whiteners_, wrap_angle(truth[:, None, :] - means))
        component = -0.5 * np.sum(whitened**2, axis=2) - self.state_log_dets_ - 0.5 * dim * np.log(2 * np.pi)
        typical = float(np.median(costs))
        if not typical > 0:  # the grid would be all zeros, and each weight 0 / 0
            raise ValueError(
                "the feedback's costs on the training pairs have median 0 (it reproduces their features "
                "exactly): no temperature can be calibrated against them"
            )
        grid = typical * np.geomspace(1e-3, 10.0, 17)
        scores = []
        for temperature in grid:
            log_weights = self._log_weights(costs, temperature)
            scores.append(float(np.mean(np.logaddexp.reduce(log_weights + component, axis=1))))
        self.temperature_ = float(grid[int(np.argmax(scores))])
        self.temperature_scores_ = np.asarray(scores)
        self._last_posterior = None  # a mixture of the old fit is stale
        return self

    def _log_weights(self, costs: np.ndarray, temperature: float) -> np.ndarray:
        """log pi_k ∝ log lambda_k - c_k / 2 tau, normalised over the last axis."""
        log_weights = np.log(self.model.priors_) - 0.5 * (costs - costs.min(axis=-1, keepdims=True)) / temperature
        return log_weights - np.logaddexp.reduce(log_weights, axis=-1, keepdims=True)

    def _mixture(self, means: np.ndarray, costs: np.ndarray, temperature: float) -> GaussianMixture:
        return GaussianMixture(
            means,
            self._log_weights(costs, temperature),
            self.state_cholesky_,
            self.state_whiteners_,
            self.state_log_dets_,
        )

    def posterior(self, features: np.ndarray) -> GaussianMixture:
        """q(x | z): the SMA's mixture over states for one frame's (F,) features."""
        if not hasattr(self, "state_cholesky_"):
            raise RuntimeError("call fit_posterior(features, poses) on training pairs before posterior()")
        key = features.tobytes()
        if self._last_posterior is not None and self._last_posterior[0] == key:
            return self._last_posterior[1]
        hypotheses = self.hypotheses(features)
        mixture = self._mixture(pose_to_state(hypotheses), self.feedback_costs(features, hypotheses), self.temperature_)
        self._last_posterior = (key, mixture)
        return mixture
