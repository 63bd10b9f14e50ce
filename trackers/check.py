"""``check_tracker``: the conformance checker every tracker passes, in the spirit of ``check_env``."""

from __future__ import annotations

import numpy as np

from sma_env.checks import is_whole
from trackers.base import Estimate
from trackers.states import pose_to_state, wrap_angle

BLANK_RUN = 3  # empty frames in a row (steps 2 to 4) in the episode that checks dropped frames
AFTER_BLANKS = 2  # steps after them, which must take the silhouettes up again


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
    if np.abs(wrap_angle(pose_to_state(pose) - estimate.state)).max() > 1e-6:
        raise AssertionError(f"{where}: the state is not the pose's (trackers.states.pose_to_state of it)")
    action = pose.astype(np.float32)
    if not env.action_space.contains(action):
        outside = np.flatnonzero((action < env.action_space.low) | (action > env.action_space.high))
        raise AssertionError(
            f"{where}: the pose lies outside the env's action space at entries {outside.tolist()} (the heading "
            "pair within [-1, 1], each angle within [-pi, pi]), so it cannot be the env's action"
        )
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
    if estimate.particles is None:
        if estimate.weights is not None or estimate.effective_sample_size is not None:
            raise AssertionError(f"{where}: weights or an effective sample size without particles; expected None")
    else:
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


RECORDED = (
    "pose",
    "state",
    "covariance",
    "particles",
    "weights",
    "best_pose",
    "effective_sample_size",
    "log_likelihood",
)


def _record(estimate) -> tuple[np.ndarray | None, ...]:
    """What the same seed must repeat exactly: every number of the estimate, as float64 copies."""
    values = (getattr(estimate, name) for name in RECORDED)
    return tuple(None if value is None else np.array(value, dtype=np.float64, copy=True) for value in values)


def _equal(x: np.ndarray | None, y: np.ndarray | None) -> bool:
    """Two recorded values alike: both None, or equal arrays."""
    return (x is None) == (y is None) and (x is None or np.array_equal(x, y))


def _same(a: tuple, b: tuple) -> bool:
    return len(a) == len(b) and all(map(_equal, a, b))


def _run(
    tracker, env, seed: int, n_steps: int, blanks: range = range(0), observed_unblanked: list[bool] | None = None
) -> tuple[list[tuple[np.ndarray | None, ...]], list[bool]]:
    """One episode: ``step`` on even frames (its return value checked) and ``act`` on odd ones.
    The steps ``blanks`` (0 the first after reset) get empty silhouettes, and each frame after
    them that the tracker observed in the same episode without them (``observed_unblanked``, from
    the reset on) it must observe again. Returns each estimate's record, and whether it observed."""
    observation, info = env.reset(seed=seed, options={"frame": 0})
    estimate = tracker.reset(observation, seed=seed)
    _check_estimate(estimate, env, "reset")
    if tracker.last is not estimate:
        raise AssertionError("reset: tracker.last is not the Estimate reset returned")
    records, observed = [_record(estimate)], [bool(estimate.observed)]
    for t in range(n_steps):
        observation, _, terminated, _, _ = env.step(np.asarray(estimate.pose, dtype=np.float32))
        if terminated:
            if blanks and t <= blanks[-1] + AFTER_BLANKS:
                raise AssertionError(
                    f"the env's clip ended at step {t + 1}, before the steps after the empty frames "
                    f"(steps {blanks[0] + 1} to {blanks[-1] + 1}): check with a longer clip"
                )
            break
        blank = t in blanks
        if blank:
            observation = np.zeros_like(observation)
        where = f"step {t + 1}"
        if t % 2 == 0:
            estimate = tracker.step(observation)
            _check_estimate(estimate, env, where)
            if tracker.last is not estimate:
                raise AssertionError(f"{where}: tracker.last is not the Estimate step returned")
        else:
            action = tracker.act(observation)
            estimate = tracker.last
            _check_estimate(estimate, env, f"{where} (act)")
            if action.dtype != np.float32 or not env.action_space.shape == action.shape:
                raise AssertionError(
                    f"act: expected a float32 action of shape {env.action_space.shape}, "
                    f"got {action.dtype} {action.shape}"
                )
            if not np.array_equal(action, np.asarray(estimate.pose).astype(np.float32)):
                raise AssertionError(f"{where}: act's action is not tracker.last's pose as float32")
        if blank:
            _check_unobserved(estimate, f"{where}, an empty silhouette")
        elif blanks and t > blanks[-1] and observed_unblanked[t + 1] and not estimate.observed:
            raise AssertionError(
                f"{where}: the tracker did not observe the silhouette {t - blanks[-1]} step(s) after {len(blanks)} "
                "empty frames, which it observed in the same episode without them: it does not recover"
            )
        records.append(_record(estimate))
        observed.append(bool(estimate.observed))
    return records, observed


def check_tracker(tracker, env, n_steps: int = 6, seed: int = 0) -> None:
    """Check that ``tracker`` keeps the tracker contract on ``env`` (raises AssertionError if not).

    Checks: ``reset`` and ``step`` return ``Estimate``s (kept as ``tracker.last``) with finite
    poses in the env's layout, and finite extras where they have them (a (d, d) covariance, the
    best pose, the log-likelihood; for particle filters finite particles, weights summing to one
    and an effective sample size in [1, N] that is 1 / sum(w^2) of them); ``act`` returns
    ``tracker.last``'s pose as a float32 action; every pose lies inside the env's action space and
    its state is ``pose_to_state`` of it; weights and an effective sample size come only with
    particles; an empty silhouette (the first frame, and a run of ``BLANK_RUN`` from the second
    step) leaves everything finite, the estimate marked unobserved and without a log-likelihood,
    and the frames after the run that the tracker observed in the same episode without it it
    observes again (it recovers; the env's own dropped frames stay dropped); the same seed gives the same
    estimates (every number of them, to the bit); and ``reset`` really resets (a second run after
    it repeats the first). ``n_steps`` (at least 2) steps are run per episode, and at least
    ``1 + BLANK_RUN + AFTER_BLANKS`` in the one with the empty frames.
    """
    if not is_whole(n_steps, 2):
        raise ValueError(f"n_steps must be a whole number of at least 2, got {n_steps!r}")
    for attribute in ("reset", "step", "act", "name", "last"):
        if not hasattr(tracker, attribute):
            raise AssertionError(f"a tracker needs {attribute!r}; {type(tracker).__name__} has none")
    first, observed = _run(tracker, env, seed, n_steps)
    second, _ = _run(tracker, env, seed, n_steps)
    if len(first) != len(second):
        raise AssertionError(f"the same seed gave {len(first)} and {len(second)} estimates")
    for t, (a, b) in enumerate(zip(first, second)):
        if not _same(a, b):
            differ = [name for name, x, y in zip(RECORDED, a, b) if not _equal(x, y)]
            raise AssertionError(
                f"the same seed gave different estimates at frame {t} ({', '.join(differ)}): reset does not fully reset"
            )
    # the same episode with a run of empty frames: the frames after it are observed as they were
    length = max(n_steps, 1 + BLANK_RUN + AFTER_BLANKS)
    if length > n_steps:
        _, observed = _run(tracker, env, seed, length)
    _run(tracker, env, seed, length, blanks=range(1, 1 + BLANK_RUN), observed_unblanked=observed)
    # a blank first frame
    observation, _ = env.reset(seed=seed, options={"frame": 0})
    estimate = tracker.reset(np.zeros_like(observation), seed=seed)
    _check_estimate(estimate, env, "reset on an empty silhouette")
    _check_unobserved(estimate, "reset on an empty silhouette")
