"""The trackers SMA-seeded Condensation must beat.

- ``PerFrameSMA``: the SMA on each frame alone, by mean output (thesis eq. 4.3) or multiple
  sampling (the best-scoring of ``n_samples`` draws).
- ``TemporalCulling``: mean output with the thesis' culling (sec. 4.2.3): a change of map is
  taken only once the new map has won ``window`` frames in a row. (The thesis waits two or three
  future frames before deciding; an online tracker cannot look ahead, so it delays the switch.)
- ``KalmanTracker``: ``filterpy.kalman.KalmanFilter`` with the AR(2) dynamics over the stacked
  state (x_t, x_{t-1}), measuring the SMA's mean output with the error covariance it is given
  (``trackers.registry``: the training error covariance times ``MEAN_OUTPUT_ERROR_SCALE``).
- ``RegressiveTracker``: Agarwal and Triggs' eq. 8, x_t = C xp_t + D z_t + e: a ridge regression
  on the dynamical prediction and the frame's features (``train_regressive`` fits it).
- ``DynamicsOnly``: the dynamics' mean, never looking at an observation, to show drift. It starts
  from ``info["pose"]`` when ``reset`` is given the env's info (the truth), else from the SMA.

Frames too small to describe (dropped frames) make every tracker predict without measuring.
"""

from __future__ import annotations

import numpy as np
from filterpy.kalman import KalmanFilter

from sma_env.checks import covariance_and_cholesky, is_whole, real_array
from sma_model.ridge import groups_or_blocks
from trackers.base import Estimate, TrackerBase
from trackers.regression import RidgePoseRegressor
from trackers.states import pose_to_state, state_to_pose, wrap_angle


def _estimate(state: np.ndarray, observed: bool = True, covariance: np.ndarray | None = None) -> Estimate:
    state = wrap_angle(np.asarray(state, dtype=np.float64))
    return Estimate(pose=state_to_pose(state[None])[0], state=state, covariance=covariance, observed=observed)


def _mean_output_state(front_end, features: np.ndarray) -> np.ndarray:
    """(d,) the state of the SMA's mean output for (F,) features."""
    return pose_to_state(front_end.mean_output(features)[0][None])[0]


def _start_state(front_end, observation: np.ndarray) -> tuple[np.ndarray, bool]:
    """Where a track starts, and whether the first frame was observed: the mean output of that
    frame, or of the training features' mean when it is empty."""
    features = front_end.features(observation)
    observed = features is not None
    return _mean_output_state(front_end, features if observed else front_end.mean_features_), observed


class PerFrameSMA(TrackerBase):
    """The SMA frame by frame: ``method="mo"`` (mean output) or ``"ms"`` (multiple sampling)."""

    def __init__(self, front_end, method: str = "mo", n_samples: int = 100, rng=None) -> None:
        super().__init__(rng)
        if method not in ("mo", "ms"):
            raise ValueError(f"expected method 'mo' or 'ms', got {method!r}")
        if not is_whole(n_samples, 1):
            raise ValueError(f"expected n_samples as a whole number of at least 1, got {n_samples!r}")
        self.front_end, self.method, self.n_samples = front_end, method, n_samples
        self.name = f"sma_{method}"

    def _reset(self, observation, info):
        return self._step(observation, first=True)

    def _step(self, observation, first: bool = False):
        features = self.front_end.features(observation)
        if features is None:
            if first:
                return _estimate(_mean_output_state(self.front_end, self.front_end.mean_features_), False)
            return _estimate(self.last.state, observed=False)
        if self.method == "mo":
            pose = self.front_end.mean_output(features)[0]
        else:
            model, feedback = self.front_end.model, self.front_end.feedback
            pose = model.predict(features[None], feedback, method="ms", n_samples=self.n_samples, rng=self.rng)[0]
        return _estimate(pose_to_state(pose[None])[0])


class TemporalCulling(TrackerBase):
    """Mean output that switches map only after the new map has won ``window`` frames in a row."""

    name = "sma_mo_culled"

    def __init__(self, front_end, window: int = 2, rng=None) -> None:
        super().__init__(rng)
        if not is_whole(window, 1):
            raise ValueError(f"expected window to be a whole number >= 1, got {window!r}")
        self.front_end, self.window = front_end, int(window)

    def _reset(self, observation, info):
        features = self.front_end.features(observation)
        observed = features is not None
        pose, self.current = self.front_end.mean_output(features if observed else self.front_end.mean_features_)
        self.candidate, self.streak = self.current, 0
        return _estimate(pose_to_state(pose[None])[0], observed)

    def _step(self, observation):
        features = self.front_end.features(observation)
        if features is None:
            return _estimate(self.last.state, observed=False)
        hypotheses = self.front_end.hypotheses(features)
        _, winner = self.front_end.mean_output(features, hypotheses)
        if winner == self.current:
            self.streak = 0
        else:
            self.streak = self.streak + 1 if winner == self.candidate else 1
            self.candidate = winner
            if self.streak >= self.window:
                self.current, self.streak = winner, 0
        return _estimate(pose_to_state(hypotheses[self.current][None])[0])


class KalmanTracker(TrackerBase):
    """A Kalman filter (filterpy) with AR(2) dynamics, measuring the SMA's mean output.

    Args:
        front_end: the SMA (measurements are its mean outputs, as states).
        dynamics: a fitted ``SecondOrderDynamics`` (its ``to_linear()`` gives F, the offset and Q).
        measurement_covariance: (d, d) R, the mean output's error covariance (``make_tracker``
            gives the one on the training pairs times ``MEAN_OUTPUT_ERROR_SCALE``).
        rng: accepted as every tracker does; the filter draws no random numbers.
    """

    name = "kalman_ar2"

    def __init__(self, front_end, dynamics, measurement_covariance: np.ndarray, rng=None) -> None:
        super().__init__(rng)
        self.front_end, self.dynamics = front_end, dynamics
        d = len(dynamics.to_linear().F) // 2  # the state's size, to check R against
        self.measurement_covariance, _ = covariance_and_cholesky(measurement_covariance, "measurement covariance", d)

    def _reset(self, observation, info):
        linear = self.dynamics.to_linear()
        d = len(self.measurement_covariance)
        kf = KalmanFilter(dim_x=2 * d, dim_z=d, dim_u=1)
        kf.F, kf.B, kf.Q = linear.F, linear.offset[:, None], linear.Q
        kf.H = np.hstack([np.eye(d), np.zeros((d, d))])
        kf.R = self.measurement_covariance
        self.kf, self.d = kf, d
        start, observed = _start_state(self.front_end, observation)
        kf.x = np.concatenate([start, start])
        kf.P = np.block([[self.measurement_covariance, self.measurement_covariance]] * 2) + 1e-6 * np.eye(2 * d)
        return _estimate(start, observed, covariance=kf.P[:d, :d].copy())

    def _step(self, observation):
        kf, d = self.kf, self.d
        kf.predict(u=np.ones(1))
        self._wrap()
        features = self.front_end.features(observation)
        if features is not None:
            measured = _mean_output_state(self.front_end, features)
            kf.update(kf.x[:d] + wrap_angle(measured - kf.x[:d]))  # the innovation, wrapped
            self._wrap()
        return _estimate(kf.x[:d], observed=features is not None, covariance=kf.P[:d, :d].copy())

    def _wrap(self) -> None:
        """Keep x_t in (-pi, pi] and x_{t-1} beside it (their difference is the velocity)."""
        current, previous = self.kf.x[: self.d], self.kf.x[self.d :]
        wrapped = wrap_angle(current)
        self.kf.x = np.concatenate([wrapped, wrapped - wrap_angle(current - previous)])


class RegressiveTracker(TrackerBase):
    """Agarwal and Triggs' eq. 8: x_t = C xp_t + D z_t, xp_t the dynamics' prediction."""

    name = "regressive"

    def __init__(self, front_end, dynamics, regressor: RidgePoseRegressor, rng=None) -> None:
        super().__init__(rng)
        self.front_end, self.dynamics, self.regressor = front_end, dynamics, regressor

    def _reset(self, observation, info):
        self.current, observed = _start_state(self.front_end, observation)
        self.previous = self.current.copy()
        return _estimate(self.current, observed)

    def _step(self, observation):
        predicted = self.dynamics.predict(self.current[None], self.previous[None])[0]
        features = self.front_end.features(observation)
        if features is None:
            state = predicted
        else:
            inputs = np.concatenate([state_to_pose(predicted[None])[0], features])
            state = self.regressor.predict_state(inputs)
        self.previous, self.current = self.current, wrap_angle(state)
        return _estimate(self.current, observed=features is not None)


def train_regressive(
    dynamics,
    sequences: list[tuple[np.ndarray, np.ndarray]],
    rng: np.random.Generator,
    copies: int = 3,
    groups: list | None = None,
    frames: list[np.ndarray] | None = None,
) -> RidgePoseRegressor:
    """Fit eq. 8's regressor on training sequences of (poses (T, D), features (T, F)).

    The inputs are dynamical predictions from the true previous two frames, perturbed so the
    regressor learns to correct a prediction that is off: Gaussian noise of 3 times the dynamics'
    process noise (its covariance times 9), plus extra spread along the trajectory's tangent (the
    velocity, times a standard normal). The paper (sec. 5.3) trains on the plain predictions
    together with states drawn about the true ones; that recipe was measured and not adopted
    (docs/trackers.md, "Variants measured and not adopted"). ``groups`` labels each sequence
    (its clip, say) for the cross-validation's folds, which then hold whole groups with every
    perturbed copy of their frames. Given also each sequence's ``frames`` (T,) (its frames'
    indices within its clip), fewer groups than folds are cut into runs of frames held out from
    every sequence of the group, or, with too few frames for that, left to contiguous blocks
    (``sma_model.ridge.groups_or_blocks``). No groups: contiguous blocks of the stacked pairs.
    """
    if groups is not None and len(groups) != len(sequences):
        raise ValueError(f"expected a group label per sequence, {len(sequences)}, got {len(groups)}")
    if frames is not None and groups is None:
        raise ValueError("expected groups with frames (the frames are cut into runs within each group), got none")
    if frames is not None and len(frames) != len(sequences):
        raise ValueError(f"expected a frame array per sequence, {len(sequences)}, got {len(frames)}")
    if not is_whole(copies, 1):
        raise ValueError(f"expected copies as a whole number of at least 1, got {copies!r}")
    if not sequences:
        raise ValueError("expected at least one training sequence of (poses, features), got none")
    inputs, targets, sequence_of_pair, frame_of_pair = [], [], [], []
    for index, (poses, features) in enumerate(sequences):
        if len(poses) < 3 or len(features) != len(poses):
            raise ValueError(
                f"sequence {index}: expected T >= 3 poses and a feature row per pose, "
                f"got {len(poses)} poses and {len(features)} feature rows"
            )
        if frames is not None and np.shape(frames[index]) != (len(poses),):
            shape = np.shape(frames[index])
            raise ValueError(f"sequence {index}: expected {len(poses)} frame indices, got shape {shape}")
        states = pose_to_state(poses)
        previous, previous2, current = states[1:-1], states[:-2], states[2:]
        predicted = dynamics.predict(previous, previous2)
        velocity = wrap_angle(previous - previous2)
        cholesky = np.linalg.cholesky(dynamics.noise_covariance_)
        for _ in range(copies):
            noise = 3.0 * rng.standard_normal(predicted.shape) @ cholesky.T
            tangent = rng.standard_normal((len(predicted), 1)) * velocity
            perturbed = wrap_angle(predicted + noise + tangent)
            inputs.append(np.hstack([state_to_pose(perturbed), features[2:]]))
            targets.append(state_to_pose(current))
            sequence_of_pair.append(np.full(len(current), index))
            if frames is not None:
                frame_of_pair.append(np.asarray(frames[index])[2:])
    grouped = None if groups is None else np.asarray(groups)[np.concatenate(sequence_of_pair)]
    if frames is not None:
        grouped = groups_or_blocks(grouped, frames=np.concatenate(frame_of_pair))
    return RidgePoseRegressor().fit(np.vstack(inputs), np.vstack(targets), groups=grouped)


class DynamicsOnly(TrackerBase):
    """The dynamics' mean prediction alone: no observation after the first frame."""

    name = "dynamics_only"

    def __init__(self, front_end, dynamics, rng=None) -> None:
        super().__init__(rng)
        self.front_end, self.dynamics = front_end, dynamics

    def _reset(self, observation, info):
        if info is not None and "pose" in info:
            pose = real_array(info["pose"], "info['pose']")
            size = self.front_end.model.n_outputs_
            if pose.shape != (size,) or not np.isfinite(pose).all() or not np.any(pose[:2]):
                raise ValueError(
                    f"expected info['pose'] to be a finite pose vector of {size} entries with a non-zero heading "
                    f"pair, the env's truth; got shape {pose.shape}"
                )
            start, observed = pose_to_state(pose[None])[0], True  # started from the truth
        else:
            start, observed = _start_state(self.front_end, observation)
        self.current, self.previous = start, start.copy()
        return _estimate(start, observed)

    def _step(self, observation):
        predicted = self.dynamics.predict(self.current[None], self.previous[None])[0]
        self.previous, self.current = self.current, wrap_angle(predicted)
        return _estimate(self.current, observed=False)
