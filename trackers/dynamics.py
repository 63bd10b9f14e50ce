"""Second-order dynamics of pose states: the prior that moves Condensation's particles.

A state is a pose vector with its heading pair turned into one angle: ``[h, joint angles]``, d =
D - 1 entries, all radians in (-pi, pi] (``pose_to_state``, ``state_to_pose``). Agarwal and Triggs'
eq. 7, ``x_t = (I + A)(2 x_{t-1} - x_{t-2}) + B x_{t-1} + noise``, is written about the
constant-velocity prediction ``p = x_{t-1} + wrap(x_{t-1} - x_{t-2})``, so that every difference
of angles is wrapped and a motion across +-pi is as smooth as any other:

    wrap(x_t - p) = A (p - mu) + B (x_{t-1} - mu) + c + noise,    p - mu = wrap(x_{t-1} - mu) + v

``mu`` is the circular mean of the training states, ``v = wrap(x_{t-1} - x_{t-2})``.
``SecondOrderDynamics`` fits A, B and c by ridge regression with the regulariser chosen by
cross-validation (large values damp towards constant velocity); ``ConstantVelocityDynamics`` is
A = B = 0. Both predict, sample and evaluate densities for batches of particles, and give the
stacked linear model of ``[x_t, x_{t-1}]`` for a Kalman filter. ``Dynamics`` names the interface.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol, Self, runtime_checkable

import numpy as np
from scipy.linalg import solve_triangular

from sma_env.checks import is_finite_number, is_number, is_whole, real_array
from trackers.states import pose_to_state, state_to_pose, wrap_angle  # noqa: F401 (re-exported)

DEFAULT_ALPHAS = (*np.logspace(-6, 4, 21).tolist(), np.inf)
"""Ridge regularisers searched by default: 1e-6 to 1e4, two per decade, and inf (constant velocity)."""

DEFAULT_MIN_VARIANCE = 1e-6
"""Floor on the process-noise variance in every direction, rad^2 (a standard deviation of 0.057 degrees)."""

DEFAULT_OUTLIER_THRESHOLD = float(np.radians(45.0))
"""Constant-velocity residual (radians, any angle) above which a training transition is an Euler flip."""


@runtime_checkable
class Dynamics(Protocol):
    """What a tracker needs from a dynamical prior over states (n particles, d = state dimension)."""

    def fit(self, sequences: Sequence[np.ndarray]) -> Self:
        """Learn from a list of (T_i, D) pose sequences; returns self."""

    def predict(self, prev: np.ndarray, prev2: np.ndarray) -> np.ndarray:
        """(n, d) mean of x_t given x_{t-1} = ``prev`` (n, d) and x_{t-2} = ``prev2`` (n, d)."""

    def sample(self, prev: np.ndarray, prev2: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """(n, d) draws of x_t given x_{t-1} and x_{t-2}."""

    def log_density(self, states: np.ndarray, prev: np.ndarray, prev2: np.ndarray) -> np.ndarray:
        """(n,) log p(x_t = ``states`` | x_{t-1}, x_{t-2})."""


@dataclass(frozen=True)
class LinearTransition:
    """The dynamics as a linear Gaussian model of the stacked state s_t = [x_t, x_{t-1}] (2d,).

    ``s_t = F s_{t-1} + offset + w``, ``w ~ N(0, Q)``: filterpy's ``KalmanFilter`` runs it with
    ``kf.F = F``, ``kf.Q = Q``, ``kf.B = offset[:, None]`` and ``kf.predict(u=1)``. It agrees with
    ``predict`` while every angle of x_{t-1} is within pi of the mean pose (``predict`` wraps
    x_{t-1} - mu, this form cannot; a Kalman filter does not wrap).

    Attributes:
        F: (2d, 2d) the companion matrix [[2(I + A) + B, -(I + A)], [I, 0]].
        offset: (2d,) [bias, 0].
        Q: (2d, 2d) [[noise covariance, 0], [0, 0]].
    """

    F: np.ndarray
    offset: np.ndarray
    Q: np.ndarray


class UnstableDynamicsWarning(UserWarning):
    """The fitted dynamics grow without bound (spectral radius above 1) even at the largest alpha."""


class _LinearDynamics:
    """Prediction, sampling, densities and the linear form, shared by both dynamics.

    Subclasses' ``fit`` sets ``A_``, ``B_`` (d, d), ``intercept_`` (d,) and ``center_`` (d,) (the
    regression's c and mu) and ``state_dim_``, then calls ``_finish_fit``. Everything used after
    fitting is a learned attribute (a name ending in ``_``) or derived from them.
    """

    def predict(self, prev: np.ndarray, prev2: np.ndarray) -> np.ndarray:
        """Mean of the next state of each particle.

        Args:
            prev: (n, d) x_{t-1}, states in radians.
            prev2: (n, d) x_{t-2}.

        Returns:
            (n, d) float64 means of x_t, wrapped to (-pi, pi].

        Raises:
            RuntimeError: not fitted. ValueError: a shape other than (n, d), or a non-finite entry.
        """
        prev, prev2 = self._checked_states(prev=prev, prev2=prev2)
        return self._mean(prev, prev2)

    def sample(self, prev: np.ndarray, prev2: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """One draw of the next state of each particle: the mean plus N(0, noise_covariance_).

        Args:
            prev: (n, d) x_{t-1}.
            prev2: (n, d) x_{t-2}.
            rng: the random stream (n d standard normal draws).

        Returns:
            (n, d) float64 states, wrapped to (-pi, pi].

        Raises:
            TypeError: ``rng`` is not a ``np.random.Generator``; otherwise as ``predict``.
        """
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"expected rng to be a np.random.Generator, got {type(rng).__name__}")
        prev, prev2 = self._checked_states(prev=prev, prev2=prev2)
        mean = self._mean(prev, prev2)
        cholesky, _ = self._noise_factor()
        # x_t = mean + L z, L L^T = noise covariance, z ~ N(0, I)
        return wrap_angle(mean + rng.standard_normal(mean.shape) @ cholesky.T)

    def log_density(self, states: np.ndarray, prev: np.ndarray, prev2: np.ndarray) -> np.ndarray:
        """Log transition density of each particle, ``log N(wrap(states - predict), noise_covariance_)``.

        Args:
            states: (n, d) x_t.
            prev: (n, d) x_{t-1}.
            prev2: (n, d) x_{t-2}.

        Returns:
            (n,) float64 log densities (natural log, with respect to Lebesgue measure in radians).

        Raises:
            As ``predict``.
        """
        states, prev, prev2 = self._checked_states(states=states, prev=prev, prev2=prev2)
        residuals = wrap_angle(states - self._mean(prev, prev2))
        cholesky, half_log_det = self._noise_factor()
        # log N(r; 0, S) = -1/2 |L^-1 r|^2 - sum log diag L - d/2 log 2 pi
        whitened = solve_triangular(cholesky, residuals.T, lower=True)
        return -0.5 * np.sum(whitened**2, axis=0) - half_log_det - 0.5 * self.state_dim_ * np.log(2 * np.pi)

    def to_linear(self) -> LinearTransition:
        """The stacked linear Gaussian model of [x_t, x_{t-1}] (see ``LinearTransition``).

        Raises:
            RuntimeError: not fitted.
        """
        self._check_fitted()
        d = self.state_dim_
        Q = np.zeros((2 * d, 2 * d))
        Q[:d, :d] = self.noise_covariance_
        return LinearTransition(F=_companion(self.A_, self.B_), offset=np.concatenate([self.bias_, np.zeros(d)]), Q=Q)

    def _mean(self, prev: np.ndarray, prev2: np.ndarray) -> np.ndarray:
        velocity = wrap_angle(prev - prev2)
        position = wrap_angle(prev - self.center_)
        # x_t = p + A v + (A + B) wrap(x_{t-1} - mu) + c, p = x_{t-1} + v (the heading column of A + B is 0)
        return wrap_angle(prev + velocity + velocity @ self.A_.T + position @ self._position_gain().T + self.intercept_)

    def _position_gain(self) -> np.ndarray:
        """(d, d) A + B, with the heading column exactly 0."""
        gain = self.A_ + self.B_
        gain[:, 0] = 0.0
        return gain

    def _noise_factor(self) -> tuple[np.ndarray, float]:
        """Cholesky factor L of ``noise_covariance_`` and sum(log diag L), cached while that array is the same.

        Derived from the learned attributes alone, so a model rebuilt from them (``setattr`` of
        every attribute ending in ``_``, as a saved kit is loaded) works.
        """
        cached = getattr(self, "_noise_cache", None)
        if cached is None or cached[0] is not self.noise_covariance_:
            cholesky = np.linalg.cholesky(self.noise_covariance_)
            cached = (self.noise_covariance_, cholesky, float(np.sum(np.log(np.diag(cholesky)))))
            self._noise_cache = cached
        return cached[1], cached[2]

    def _finish_fit(self, covariance: np.ndarray, min_variance: float) -> None:
        """Floor the residual covariance; set the noise and eq. 7's offset."""
        values, vectors = np.linalg.eigh(0.5 * (covariance + covariance.T))
        # every direction keeps at least min_variance: S = V max(lambda, floor) V^T
        self.noise_covariance_ = (vectors * np.maximum(values, min_variance)) @ vectors.T
        # eq. 7's offset: c - (A + B) mu, from A (p - mu) + B (x_{t-1} - mu) + c
        self.bias_ = self.intercept_ - self._position_gain() @ self.center_

    def _check_fitted(self) -> None:
        if not hasattr(self, "noise_covariance_"):
            raise RuntimeError(f"this {type(self).__name__} is not fitted yet; call fit(sequences) first")

    def _checked_states(self, **arrays: np.ndarray) -> list[np.ndarray]:
        """Validate same-shaped (n, d) state batches given by name; returns them as float64."""
        self._check_fitted()
        checked: list[np.ndarray] = []
        for name, value in arrays.items():
            array = np.asarray(value, dtype=np.float64)
            n = len(checked[0]) if checked else "n"
            if array.ndim != 2 or array.shape[1] != self.state_dim_ or (checked and len(array) != n):
                raise ValueError(
                    f"expected {name} of shape ({n}, {self.state_dim_}) (particles x state dimension, "
                    f"states from pose_to_state), got shape {array.shape}"
                )
            if not np.all(np.isfinite(array)):
                raise ValueError(f"expected finite {name}, got NaN or infinity")
            checked.append(array)
        return checked


class SecondOrderDynamics(_LinearDynamics):
    """Agarwal and Triggs' second-order autoregressive dynamics (eq. 7), fitted by ridge regression.

    Regression (one row per transition and angle): target ``wrap(x_t - p)``, regressors ``p - mu``
    (for A), ``x_{t-1} - mu`` (for B) and an intercept k about the features' mean (a mean
    acceleration: noise on a finite clip); penalty ``alpha (|A|^2 + |B|^2 + |k|^2)``, so a large
    alpha damps towards constant velocity and ``alpha = inf`` is exactly constant velocity. The
    heading relative to the camera is arbitrary (a body walking in a circle goes all the way
    round), so its absolute value is no regressor: B's heading column is tied to -A's, leaving
    ``A[:, 0] v_h``, its velocity; the heading's own row regresses on everything else.

    Alpha is chosen by K-fold cross-validation on whole sequences where there are at least
    ``n_folds`` of them (fold k holds the k-th of ``n_folds`` runs of consecutive sequences, so the
    score is of motions the fit never saw, as a tracker's test clip is), otherwise on contiguous
    blocks (fold k holds the k-th of ``n_folds`` consecutive blocks of every sequence, so one clip
    can be cross-validated); the score is the held-out mean squared residual per angle. If that
    model is unstable (spectral radius of the companion matrix above ``1 + stability_tolerance``),
    alpha rises to the smallest larger grid value that is stable. Near constant velocity the
    eigenvalues cluster at 1, and a small non-normal coupling of the joints (a slowly growing
    oscillation fitted to a gait cycle) keeps a model unstable at every finite alpha (the excess
    falls only like alpha^-1/2): real 120 fps clips usually end at the default grid's last value,
    ``inf``, and since the folds hold whole clips out so do the built-in training clips
    (cross-validation picks 1e3, which stability raises to inf). A grid without a stable
    value warns (``UnstableDynamicsWarning``). The heading always gives an eigenvalue 1.

    Euler flips (a triple jumping by ~160 degrees for nearly the same rotation, near gimbal lock)
    would be huge residuals: transitions whose constant-velocity residual exceeds
    ``outlier_threshold`` in any angle, and the transition after each (its velocity spans the
    jump), are left out of the fit (``n_outliers_``).

    Args:
        alphas: ridge regularisers to search, each >= 0; ``inf`` is the constant-velocity limit.
        n_folds: cross-validation folds, >= 2.
        min_variance: floor on the process-noise variance in every direction, rad^2, > 0.
        outlier_threshold: radians; None keeps every transition.
        stability_tolerance: how far above 1 the spectral radius may be.

    Attributes:
        A_: (d, d) float64.
        B_: (d, d) float64.
        bias_: (d,) eq. 7's offset, ``x_t = (I + A)(2 x_{t-1} - x_{t-2}) + B x_{t-1} + bias_``.
        intercept_: (d,) c, the regression's intercept about ``center_``.
        center_: (d,) mu, the circular mean of the training states (0 for the heading).
        noise_covariance_: (d, d) residual covariance of the training transitions, floored.
        alpha_: the regulariser used.
        alpha_cv_: the cross-validation's choice, ``alphas_[argmin(cv_scores_)]``.
        alphas_: (n_alphas,) the grid, ascending.
        cv_scores_: (n_alphas,) held-out mean squared residual, rad^2, per grid value.
        stabilisation_: ``"none"`` (alpha_cv_ was stable), ``"alpha"`` (alpha raised to
            ``alpha_``) or ``"failed"`` (unstable even at the largest alpha; it warned).
        spectral_radius_: of ``to_linear().F``.
        state_dim_: d.
        n_transitions_: training transitions used; ``n_outliers_``: those left out.

    Example:
        >>> import sma_env
        >>> codec = sma_env.PoseCodec(sma_env.default_skeleton())
        >>> walk = sma_env.builtin_clip("walk")
        >>> poses = codec.encode(walk.rotations, np.zeros(walk.n_frames))
        >>> dynamics = SecondOrderDynamics().fit([poses])
        >>> states = pose_to_state(poses)
        >>> dynamics.predict(states[1:2], states[0:1]).shape
        (1, 55)
    """

    def __init__(
        self,
        alphas: Sequence[float] = DEFAULT_ALPHAS,
        n_folds: int = 5,
        min_variance: float = DEFAULT_MIN_VARIANCE,
        outlier_threshold: float | None = DEFAULT_OUTLIER_THRESHOLD,
        stability_tolerance: float = 1e-6,
    ) -> None:
        self.alphas = alphas
        self.n_folds = n_folds
        self.min_variance = min_variance
        self.outlier_threshold = outlier_threshold
        self.stability_tolerance = stability_tolerance

    def fit(self, sequences: Sequence[np.ndarray]) -> Self:
        """Fit A, B, the intercept, alpha and the noise; returns self.

        Args:
            sequences: list of (T_i, D) pose arrays, T_i >= 3, one D throughout.

        Raises:
            ValueError: bad hyperparameters, sequences of the wrong shape or too short, or usable
                transitions in fewer than two folds.
        """
        alphas = _checked_alphas(self.alphas)
        if not is_whole(self.n_folds, 2):
            raise ValueError(f"expected n_folds to be an integer >= 2, got {self.n_folds!r}")
        if not (is_finite_number(self.stability_tolerance) and self.stability_tolerance >= 0):
            raise ValueError(f"expected a finite stability_tolerance >= 0, got {self.stability_tolerance!r}")
        min_variance = _checked_min_variance(self.min_variance)
        transitions = _Transitions.from_sequences(sequences, self.outlier_threshold, self.n_folds)
        filled = np.unique(transitions.folds)
        if len(filled) < 2:
            raise ValueError(
                f"expected usable transitions in at least 2 of the {self.n_folds} folds, got {len(filled)} "
                f"({transitions.n} transitions, {transitions.n_outliers} left out as Euler flips); "
                "give longer sequences"
            )
        d = transitions.dim
        center = transitions.circular_mean()
        features, targets = transitions.regression(center)

        squared_errors = np.zeros(len(alphas))
        for fold in filled:
            held_out = transitions.folds == fold
            for i, (weights, intercept) in enumerate(_ridge_path(features[~held_out], targets[~held_out], alphas)):
                errors = targets[held_out] - features[held_out] @ weights.T - intercept
                squared_errors[i] += np.sum(errors**2)
        self.alphas_ = alphas
        self.cv_scores_ = squared_errors / (transitions.n * d)
        best = int(np.argmin(self.cv_scores_))
        self.alpha_cv_ = float(alphas[best])

        self.center_, self.state_dim_ = center, d
        self._stabilise(list(_ridge_path(features, targets, alphas[best:])), alphas[best:])

        residuals = wrap_angle(transitions.current - self._mean(transitions.prev, transitions.prev2))
        self.n_transitions_, self.n_outliers_ = transitions.n, transitions.n_outliers
        self._finish_fit(residuals.T @ residuals / transitions.n, min_variance)
        return self

    def _stabilise(self, path: list[tuple[np.ndarray, np.ndarray]], alphas: np.ndarray) -> None:
        """Keep the first stable fit along ``path`` (alphas from alpha_cv up), or warn."""
        limit = 1.0 + self.stability_tolerance
        for alpha, (weights, intercept) in zip(alphas, path):
            self._set_coefficients(weights, intercept)
            self.alpha_ = float(alpha)
            self.spectral_radius_ = _spectral_radius(self.A_, self.B_)
            if self.spectral_radius_ <= limit:
                self.stabilisation_ = "none" if alpha == alphas[0] else "alpha"
                return
        self.stabilisation_ = "failed"
        warnings.warn(
            f"the fitted dynamics are unstable at every alpha >= {self.alpha_cv_:g} (spectral radius "
            f"{self.spectral_radius_:.6f} at alpha={self.alpha_:g}); add np.inf (constant velocity) to the alphas",
            UnstableDynamicsWarning,
            stacklevel=3,
        )

    def _set_coefficients(self, weights: np.ndarray, intercept: np.ndarray) -> None:
        """A, B and c from the ridge weights (d, 2d - 1) over the features [p - mu, (x_{t-1} - mu) of the joints]."""
        d = self.state_dim_
        self.A_ = weights[:, :d].copy()
        # B's heading column is -A's, so the absolute heading never enters (A + B)
        self.B_ = np.concatenate([-self.A_[:, :1], weights[:, d:]], axis=1)
        self.intercept_ = intercept


class ConstantVelocityDynamics(_LinearDynamics):
    """Constant-velocity dynamics, ``x_t = x_{t-1} + wrap(x_{t-1} - x_{t-2}) + noise`` (A = B = 0, bias 0).

    The noise covariance is the second moment of the training residuals ``wrap(x_t - p)`` (about
    0, the model's own mean), floored like ``SecondOrderDynamics``'s, with the same Euler-flip
    exclusion.

    Args:
        min_variance: floor on the process-noise variance in every direction, rad^2, > 0.
        outlier_threshold: radians; None keeps every transition.

    Attributes:
        A_, B_: (d, d) zeros. bias_, intercept_, center_: (d,) zeros.
        noise_covariance_: (d, d). spectral_radius_: 1. state_dim_: d.
        n_transitions_, n_outliers_: as ``SecondOrderDynamics``.
    """

    def __init__(
        self, min_variance: float = DEFAULT_MIN_VARIANCE, outlier_threshold: float | None = DEFAULT_OUTLIER_THRESHOLD
    ) -> None:
        self.min_variance = min_variance
        self.outlier_threshold = outlier_threshold

    def fit(self, sequences: Sequence[np.ndarray]) -> Self:
        """Fit the noise covariance; returns self.

        Args:
            sequences: list of (T_i, D) pose arrays, T_i >= 3, one D throughout.

        Raises:
            ValueError: bad hyperparameters, sequences of the wrong shape or too short, or no usable transition.
        """
        min_variance = _checked_min_variance(self.min_variance)
        transitions = _Transitions.from_sequences(sequences, self.outlier_threshold, n_folds=1)
        if transitions.n == 0:
            raise ValueError(f"expected at least one usable transition, got none ({transitions.n_outliers} left out)")
        d = transitions.dim
        self.state_dim_ = d
        self.A_, self.B_ = np.zeros((d, d)), np.zeros((d, d))
        self.intercept_, self.center_ = np.zeros(d), np.zeros(d)
        residuals = transitions.residuals
        self.n_transitions_, self.n_outliers_ = transitions.n, transitions.n_outliers
        self._finish_fit(residuals.T @ residuals / transitions.n, min_variance)
        self.spectral_radius_ = 1.0
        return self


@dataclass(frozen=True)
class _Transitions:
    """Training triples (x_{t-2}, x_{t-1}, x_t) of states, pooled over sequences.

    Attributes:
        prev2, prev, current: (n, d) the triples' states.
        folds: (n,) int cross-validation fold of each: its sequence's run of sequences where there
            are at least ``n_folds`` sequences, otherwise its contiguous block within its sequence.
        n_outliers: transitions left out as Euler flips.
    """

    prev2: np.ndarray
    prev: np.ndarray
    current: np.ndarray
    folds: np.ndarray
    n_outliers: int

    @property
    def n(self) -> int:
        return len(self.current)

    @property
    def dim(self) -> int:
        return self.current.shape[1]

    @property
    def velocity(self) -> np.ndarray:
        return wrap_angle(self.prev - self.prev2)

    @property
    def residuals(self) -> np.ndarray:
        """(n, d) constant-velocity residuals wrap(x_t - x_{t-1} - v)."""
        return wrap_angle(self.current - self.prev - self.velocity)

    @classmethod
    def from_sequences(cls, sequences: Sequence[np.ndarray], outlier_threshold: float | None, n_folds: int):
        """Validate pose sequences and cut them into triples, leaving Euler flips out."""
        if isinstance(sequences, np.ndarray) and sequences.ndim == 2:
            raise ValueError(
                f"expected a list of (T_i, D) pose sequences, got one array of shape {sequences.shape}; "
                "wrap it in a list"
            )
        if outlier_threshold is not None and not (is_number(outlier_threshold) and outlier_threshold > 0):
            raise ValueError(f"expected outlier_threshold as a number > 0 (radians) or None, got {outlier_threshold!r}")
        sequences = list(sequences)
        if not sequences:
            raise ValueError("expected at least one pose sequence, got none")
        parts: list[tuple[np.ndarray, ...]] = []
        n_outliers = 0
        dim = None
        whole = len(sequences) >= n_folds  # enough sequences to hold whole ones out
        for i, poses in enumerate(sequences):
            array = np.asarray(poses, dtype=np.float64)
            if array.ndim != 2 or array.shape[0] < 3 or array.shape[1] < 2 or (dim and array.shape[1] != dim):
                wanted = f"(T, {dim})" if dim else "(T, D)"
                raise ValueError(
                    f"expected sequence {i} to be a pose array of shape {wanted} with T >= 3 frames "
                    f"(second-order dynamics need three), got shape {array.shape}"
                )
            dim = array.shape[1]
            try:
                states = pose_to_state(array)
            except ValueError as error:
                raise ValueError(f"sequence {i}: {error}") from error
            prev2, prev, current = states[:-2], states[1:-1], states[2:]
            if whole:  # the sequences in n_folds runs, in order: a fold is motions the fit never saw
                folds = np.full(len(current), i * n_folds // len(sequences))
            else:  # too few: the k-th of n_folds consecutive blocks of every sequence
                folds = np.arange(len(current)) * n_folds // len(current)
            keep = np.ones(len(current), dtype=bool)
            if outlier_threshold is not None:
                jump = np.any(np.abs(wrap_angle(current - 2 * prev + prev2)) > outlier_threshold, axis=1)
                # the transition after a jump has the jump in its velocity
                keep = ~(jump | np.concatenate([[False], jump[:-1]]))
            n_outliers += int(np.count_nonzero(~keep))
            parts.append((prev2[keep], prev[keep], current[keep], folds[keep]))
        prev2, prev, current, folds = (np.concatenate(column) for column in zip(*parts))
        return cls(prev2=prev2, prev=prev, current=current, folds=folds, n_outliers=n_outliers)

    def circular_mean(self) -> np.ndarray:
        """(d,) circular mean of x_{t-1} per angle, 0 for the heading."""
        center = np.arctan2(np.sin(self.prev).mean(axis=0), np.cos(self.prev).mean(axis=0))
        center[0] = 0.0
        return center

    def regression(self, center: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Features (n, 2d - 1) [p - mu, joints' x_{t-1} - mu] and targets (n, d) wrap(x_t - p)."""
        velocity = self.velocity
        position = wrap_angle(self.prev - center)
        position[:, 0] = 0.0
        # p - mu = wrap(x_{t-1} - mu) + v (the heading keeps v alone)
        features = np.concatenate([position + velocity, position[:, 1:]], axis=1)
        return features, self.residuals


def _ridge_path(features: np.ndarray, targets: np.ndarray, alphas: np.ndarray):
    """Ridge fits for each alpha, from one SVD: yields (weights (d, f), intercept (d,)).

    Minimises ``sum_t |y_t - W (z_t - zbar) - k|^2 + alpha (|W|^2 + |k|^2)``: the intercept k about
    the features' mean is penalised like the weights, and centring decouples it, so
    ``W^T = V diag(s / (s^2 + alpha)) U^T Y_c`` and ``k = ybar n / (n + alpha)``; alpha = inf gives
    W = 0, k = 0 (constant velocity). Yields c = k - W zbar, the intercept of ``y = W z + c``.
    """
    n = len(features)
    feature_mean, target_mean = features.mean(axis=0), targets.mean(axis=0)
    # constant features (joints that never move, such as fingers) get weight 0; leaving them out is faster
    varying = features.std(axis=0) > 1e-12
    u, s, vt = np.linalg.svd(features[:, varying] - feature_mean[varying], full_matrices=False)
    projected = u.T @ (targets - target_mean)
    significant = s > s[0] * 1e-12 if len(s) and s[0] > 0 else np.zeros_like(s, dtype=bool)
    for alpha in alphas:
        shrink = np.where(significant, s / np.where(significant, s**2 + alpha, 1.0), 0.0)
        weights = np.zeros((targets.shape[1], features.shape[1]))
        weights[:, varying] = (vt.T @ (shrink[:, None] * projected)).T
        shrunk_mean = target_mean * (n / (n + alpha))
        yield weights, shrunk_mean - weights @ feature_mean


def _companion(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """(2d, 2d) companion matrix of eq. 7 for (d, d) A and B."""
    d = len(A)
    identity = np.eye(d)
    # [x_t; x_{t-1}] = [[2(I + A) + B, -(I + A)], [I, 0]] [x_{t-1}; x_{t-2}] + [bias; 0] + [w; 0]
    return np.block([[2 * (identity + A) + B, -(identity + A)], [identity, np.zeros((d, d))]])


def _spectral_radius(A: np.ndarray, B: np.ndarray) -> float:
    """Spectral radius of ``_companion(A, B)``.

    An angle whose rows and columns of A and B are all zero (a joint that never moved) is its own
    block [[2, -1], [1, 0]], eigenvalue 1 twice; the rest is solved without those (faster).
    """
    coupled = np.any(A != 0, axis=0) | np.any(A != 0, axis=1) | np.any(B != 0, axis=0) | np.any(B != 0, axis=1)
    radius = 1.0 if not np.all(coupled) else 0.0
    if np.any(coupled):
        live = np.ix_(coupled, coupled)
        radius = max(radius, float(np.max(np.abs(np.linalg.eigvals(_companion(A[live], B[live]))))))
    return radius


def _checked_alphas(alphas: Sequence[float]) -> np.ndarray:
    array = real_array(alphas, "alphas")
    if array.ndim != 1 or array.size == 0 or np.any(np.isnan(array)) or np.any(array < 0):
        raise ValueError(f"expected alphas to be a non-empty 1-D grid of values >= 0 (inf allowed), got {alphas!r}")
    return np.sort(array)


def _checked_min_variance(min_variance: float) -> float:
    if not is_finite_number(min_variance) or min_variance <= 0:
        raise ValueError(f"expected min_variance > 0 (rad^2), got {min_variance!r}")
    return float(min_variance)
