"""What every tracker is: ``reset`` on a first silhouette, ``step`` on each next one, an ``Estimate`` out.

Trackers take filterpy's shape where it fits: an estimate object out per frame. Where filterpy
splits a frame into ``predict()`` and ``update(observation)``, ``step(observation)`` does both in
one call (the interface issue 4 asks for), because the SMA-seeded filters draw part of their
prediction from the current frame's posterior, so they have no prediction without it. And
``act(observation)`` returns the pose as an action, so that a tracker drops straight into an
``env.step`` loop:

    silhouette, info = env.reset(seed=0)
    tracker.reset(silhouette, seed=0)
    action = tracker.last.pose
    while True:
        silhouette, reward, terminated, truncated, info = env.step(action)
        if terminated:
            break
        action = tracker.act(silhouette)

Every ``reset`` and ``step`` runs with NumPy's BLAS on one thread (``one_blas_thread``) and gives
the caller's setting back after, so that a tracker inside another program runs as fast as in
``trackers.compare`` without the program having to limit its threads.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from threadpoolctl import ThreadpoolController

from sma_env.checks import as_generator

_THREADPOOLS: ThreadpoolController | None = None


def one_blas_thread():
    """A context in which NumPy's BLAS runs on one thread, the caller's count restored after.

    A tracker's matrices are small (260 x 260 at most, the Kalman filters' stacked states on the
    43-joint body): on a 2-core machine a second BLAS thread made ``sma_icondensation`` 2.5 times
    slower, and 5 times beside torch's second thread (docs/trackers.md, "Speed"; the log has the
    runs). The BLAS libraries are found once, on first use (about 20 microseconds a call after).
    """
    global _THREADPOOLS
    if _THREADPOOLS is None:
        _THREADPOOLS = ThreadpoolController()
    return _THREADPOOLS.limit(limits=1, user_api="blas")


@dataclass(frozen=True)
class Estimate:
    """One frame's estimate, frozen: its arrays are read-only copies.

    Attributes:
        pose: (D,) float64, the pose vector in the env's layout (the tracker's answer).
        state: (d,) float64, the same pose in the trackers' angle state (heading angle, then
            joint angles; ``trackers.states.pose_to_state``).
        covariance: (d, d) posterior covariance of the state, where the tracker has one.
        particles: (N, d) particle states and ``weights`` (N,) summing to one, for particle filters.
        best_pose: (D,) the pose of the highest-weighted particle (or best hypothesis).
        effective_sample_size: 1 / sum(w^2) before resampling, for particle filters.
        log_likelihood: how well the particles explain the frame: log (1/N) sum_i p(z | x_i), each
            particle counted once (not weighted by its previous weight), where the tracker has it.
        observed: False when the tracker only predicted: the silhouette was empty, or too small or
            speckled to describe (a dropped frame either way), or the tracker never reads one
            (``dynamics_only`` after its first frame).
        reseeded: True when a particle filter re-drew its particles from the SMA this frame.
    """

    pose: np.ndarray
    state: np.ndarray
    covariance: np.ndarray | None = None
    particles: np.ndarray | None = None
    weights: np.ndarray | None = None
    best_pose: np.ndarray | None = None
    effective_sample_size: float | None = None
    log_likelihood: float | None = None
    observed: bool = True
    reseeded: bool = False

    def __post_init__(self) -> None:
        # Read-only copies: a caller that edits an estimate in place would otherwise edit the
        # tracker's memory of it (``last``, which the per-frame baselines go on from).
        for name in ("pose", "state", "covariance", "particles", "weights", "best_pose"):
            value = getattr(self, name)
            if value is not None:
                value = np.array(value, copy=True)
                value.setflags(write=False)
                object.__setattr__(self, name, value)

    def __setstate__(self, state: dict) -> None:
        # pickle and copy.deepcopy (a worker's estimates come back pickled) skip __post_init__
        for name, value in state.items():
            object.__setattr__(self, name, value)
        self.__post_init__()


@runtime_checkable
class Tracker(Protocol):
    """The interface ``trackers.check_tracker`` checks."""

    name: str
    last: Estimate | None  # the latest Estimate (None before the first reset); act returns its pose

    def reset(self, observation: np.ndarray, info: dict | None = None, *, seed: int | None = None) -> Estimate: ...

    def step(self, observation: np.ndarray) -> Estimate: ...

    def act(self, observation: np.ndarray) -> np.ndarray: ...


class TrackerBase:
    """Shared plumbing: the generator, the last estimate, input checks and ``act``.

    Subclasses implement ``_reset(observation, info)`` and ``_step(observation)``, each returning
    an ``Estimate``; ``observation`` arrives checked, as a (H, W) uint8 array.
    """

    name = "tracker"

    def __init__(self, rng=None) -> None:
        self.rng = as_generator(rng)
        self.last: Estimate | None = None
        self._shape: tuple[int, int] | None = None  # the episode's image size, from its first frame

    def reset(self, observation: np.ndarray, info: dict | None = None, *, seed: int | None = None) -> Estimate:
        """Start a track on its first silhouette. ``seed`` re-seeds the tracker's generator
        (the same seed gives the same estimates; without one the generator runs on, as an env's
        does); ``info`` is the env's first ``info``, which only trackers that say so use (none looks
        at the truth unless documented)."""
        # A reset that fails leaves no track, not the previous episode's (which step would go on
        # with), and the generator as it was: neither re-seeded nor drawn from.
        self.last, self._shape = None, None
        observation = _check_observation(observation)
        if info is not None and not isinstance(info, Mapping):
            raise ValueError(f"expected info as the env's info dict or None, got a {type(info).__name__}")
        generator, state = self.rng, copy.deepcopy(self.rng.bit_generator.state)
        try:
            if seed is not None:
                self.rng = as_generator(seed, "seed")
            with one_blas_thread():
                estimate = self._reset(observation, info)
        except BaseException:
            self.rng = generator
            generator.bit_generator.state = state
            raise
        self.last, self._shape = estimate, observation.shape
        return self.last

    def step(self, observation: np.ndarray) -> Estimate:
        """The estimate for the next silhouette."""
        if self.last is None:
            raise RuntimeError(f"{type(self).__name__}.step called before reset: call reset(first_observation) first")
        observation = _check_observation(observation)
        if observation.shape != self._shape:
            raise ValueError(
                f"expected a silhouette of shape {self._shape}, the size of this episode's first frame, "
                f"got {observation.shape}"
            )
        with one_blas_thread():
            self.last = self._step(observation)
        return self.last

    def act(self, observation: np.ndarray) -> np.ndarray:
        """``step`` (or ``reset`` on the first call) and return the pose as an env action (float32)."""
        estimate = self.reset(observation) if self.last is None else self.step(observation)
        return estimate.pose.astype(np.float32)

    def _reset(self, observation: np.ndarray, info: dict | None) -> Estimate:
        raise NotImplementedError

    def _step(self, observation: np.ndarray) -> Estimate:
        raise NotImplementedError


def _check_observation(observation: np.ndarray) -> np.ndarray:
    observation = np.asarray(observation)
    if observation.ndim != 2 or min(observation.shape) < 1:
        raise ValueError(f"expected a silhouette of shape (H, W), got an array of shape {observation.shape}")
    if not np.issubdtype(observation.dtype, np.number) and observation.dtype != bool:
        raise ValueError(f"expected a numeric silhouette (uint8 0/255 or bool), got dtype {observation.dtype}")
    if observation.dtype.kind == "f" and not np.all(np.isfinite(observation)):
        raise ValueError("expected a finite silhouette, got NaN or infinite pixels")
    if observation.dtype.kind == "c":
        raise ValueError(f"expected a real-valued silhouette, got dtype {observation.dtype}")
    if observation.dtype == np.uint8:
        return observation  # the env's 0/255 (the features say so if the values are others)
    if observation.dtype != bool and np.any(observation < 0):
        raise ValueError(
            f"expected a silhouette mask with no negative values (0 background, above 0 foreground), "
            f"got a minimum of {observation.min()}"
        )
    return np.where(observation > 0, 255, 0).astype(np.uint8)  # a bool, float or other integer mask
