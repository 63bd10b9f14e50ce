"""``check_tracker``: the conformance checker every tracker passes, in the spirit of ``check_env``."""

from __future__ import annotations

import numpy as np

from trackers.base import Estimate


def _check_estimate(estimate, env, where: str) -> None:
    if not isinstance(estimate, Estimate):
        raise AssertionError(f"{where}: expected an Estimate, got {type(estimate).__name__}")
    dim = len(env.unwrapped.pose_layout)
    pose = np.asarray(estimate.pose)
    if pose.shape != (dim,) or not np.all(np.isfinite(pose)):
        raise AssertionError(f"{where}: expected a finite pose of shape ({dim},), got shape {pose.shape}: {pose}")
    if np.hypot(pose[0], pose[1]) < 1e-6:
        raise AssertionError(f"{where}: the pose's heading pair (cos h, sin h) is zero")
    if not np.all(np.isfinite(estimate.state)) or estimate.state.shape != (dim - 1,):
        raise AssertionError(f"{where}: expected a finite state of shape ({dim - 1},), got {np.shape(estimate.state)}")
    if estimate.covariance is not None:
        covariance = np.asarray(estimate.covariance)
        if covariance.shape != (dim - 1, dim - 1) or not np.all(np.isfinite(covariance)):
            raise AssertionError(
                f"{where}: expected a finite ({dim - 1}, {dim - 1}) covariance, got shape {covariance.shape}"
            )
    if estimate.best_pose is not None:
        best = np.asarray(estimate.best_pose)
        if best.shape != (dim,) or not np.all(np.isfinite(best)):
            raise AssertionError(f"{where}: expected a finite best_pose of shape ({dim},), got shape {best.shape}")
    if estimate.log_likelihood is not None and not np.isfinite(estimate.log_likelihood):
        raise AssertionError(f"{where}: log_likelihood {estimate.log_likelihood!r} is not finite (None if unknown)")
    if estimate.particles is not None:
        particles, weights = np.asarray(estimate.particles), np.asarray(estimate.weights)
        if particles.ndim != 2 or particles.shape[1] != dim - 1 or not np.all(np.isfinite(particles)):
            raise AssertionError(f"{where}: expected finite (N, {dim - 1}) particles, got shape {particles.shape}")
        if weights.shape != (len(particles),) or not np.all(np.isfinite(weights)) or np.any(weights < 0):
            raise AssertionError(f"{where}: expected {len(particles)} finite non-negative weights")
        if abs(weights.sum() - 1.0) > 1e-9:
            raise AssertionError(f"{where}: the weights sum to {weights.sum()!r}, not 1")
        ess = estimate.effective_sample_size
        if ess is None or not 1.0 - 1e-9 <= ess <= len(weights) + 1e-9:
            raise AssertionError(f"{where}: effective sample size {ess!r} is outside [1, N]")
        if not np.isclose(ess, 1.0 / np.sum(weights**2), rtol=1e-9):
            raise AssertionError(f"{where}: effective sample size {ess!r} is not 1 / sum(w^2) of its weights")


def _check_unobserved(estimate, where: str) -> None:
    """A frame with nothing to observe is marked so, and claims no likelihood for it."""
    if estimate.observed:
        raise AssertionError(f"{where}: the estimate says observed=True of a frame with no silhouette")
    if estimate.log_likelihood is not None:
        raise AssertionError(
            f"{where}: log_likelihood {estimate.log_likelihood!r} of an unobserved frame; expected None"
        )


def _run(tracker, env, seed: int, n_steps: int, blank_at: int | None = None) -> list[np.ndarray]:
    observation, info = env.reset(seed=seed, options={"frame": 0})
    poses = [np.asarray(tracker.reset(observation, seed=seed).pose).copy()]
    _check_estimate(tracker.last, env, "reset")
    for t in range(n_steps):
        observation, _, terminated, _, _ = env.step(poses[-1].astype(np.float32))
        if terminated:
            break
        blank = blank_at is not None and t == blank_at
        if blank:
            observation = np.zeros_like(observation)
        action = tracker.act(observation)
        _check_estimate(tracker.last, env, f"step {t + 1}")
        if blank:
            _check_unobserved(tracker.last, f"step {t + 1}, an empty silhouette")
        if action.dtype != np.float32 or not env.action_space.shape == action.shape:
            raise AssertionError(
                f"act: expected a float32 action of shape {env.action_space.shape}, got {action.dtype} {action.shape}"
            )
        poses.append(action.astype(np.float64))
    return poses


def check_tracker(tracker, env, n_steps: int = 6, seed: int = 0) -> None:
    """Check that ``tracker`` keeps the tracker contract on ``env`` (raises AssertionError if not).

    Checks: ``reset`` and ``step`` return ``Estimate``s with finite poses in the env's layout, and
    finite extras where they have them (a (d, d) covariance, the best pose, the log-likelihood; for
    particle filters finite particles, weights summing to one and an effective sample size in
    [1, N] that is 1 / sum(w^2) of them); ``act``
    returns a float32 action the env accepts; an empty silhouette (first or later) leaves
    everything finite, the estimate marked unobserved and without a log-likelihood; the same seed
    gives the same estimates; and ``reset`` really resets (a second run after it repeats the first).
    """
    for attribute in ("reset", "step", "act", "name"):
        if not hasattr(tracker, attribute):
            raise AssertionError(f"a tracker needs {attribute!r}; {type(tracker).__name__} has none")
    first = _run(tracker, env, seed, n_steps)
    second = _run(tracker, env, seed, n_steps)
    for t, (a, b) in enumerate(zip(first, second)):
        if not np.array_equal(a, b):
            raise AssertionError(f"the same seed gave different estimates at frame {t}: reset does not fully reset")
    _run(tracker, env, seed + 1, n_steps, blank_at=1)
    # a blank first frame
    observation, _ = env.reset(seed=seed, options={"frame": 0})
    estimate = tracker.reset(np.zeros_like(observation), seed=seed)
    _check_estimate(estimate, env, "reset on an empty silhouette")
    _check_unobserved(estimate, "reset on an empty silhouette")
