"""The trackers' state: a pose vector with its heading pair turned into one angle.

A pose (``sma_env.PoseCodec``) is ``[cos h, sin h, joint angles]``, D entries; a state is
``[h, joint angles]``, d = D - 1 angles in radians, all wrapped to (-pi, pi]. Dynamics, particles
and covariances live in states, where every entry is an angle and differences are wrapped.
"""

from __future__ import annotations

import numpy as np


def wrap_angle(angle: np.ndarray) -> np.ndarray:
    """Angles (radians) wrapped to (-pi, pi]: -pi becomes pi, where ``sma_env.pose.wrap_angle`` (the
    env's, to [-pi, pi)) does the other; the two differ only at the boundary.

    Example:
        >>> wrap_angle(np.array([np.pi, -np.pi, 3 * np.pi / 2])).round(4).tolist()
        [3.1416, 3.1416, -1.5708]
    """
    angle = np.asarray(angle, dtype=np.float64)
    # Subtracting the nearest whole number of turns is several times faster than np.mod; whatever
    # it leaves outside (-pi, pi] (pi plus a hair, -pi itself) goes the exact way instead.
    wrapped = np.multiply(angle, 0.5 / np.pi, out=np.empty_like(angle))
    np.rint(wrapped, out=wrapped)
    np.multiply(wrapped, -2 * np.pi, out=wrapped)
    np.add(wrapped, angle, out=wrapped)
    # fmax and fmin pass over NaN (which stays NaN), so a NaN cannot hide another angle's overflow
    if wrapped.size and (np.fmax.reduce(wrapped, axis=None) > np.pi or np.fmin.reduce(wrapped, axis=None) <= -np.pi):
        outside = (wrapped > np.pi) | (wrapped <= -np.pi)
        exact = np.pi - np.mod(np.pi - angle[outside], 2 * np.pi)
        wrapped[outside] = np.where(exact <= -np.pi, exact + 2 * np.pi, exact)  # mod can round up to 2 pi
    return wrapped


def pose_to_state(poses: np.ndarray) -> np.ndarray:
    """States from pose vectors: the heading pair becomes one angle.

    Args:
        poses: (n, D) or (D,) pose vectors ``[cos h, sin h, joint angles]`` (``sma_env.PoseCodec``).

    Returns:
        (n, D - 1) or (D - 1,) float64 states ``[h, joint angles]``, h = atan2(sin h, cos h), every
        entry wrapped to (-pi, pi].

    Raises:
        ValueError: not 1-D or 2-D, D < 2, a non-finite entry, or a heading pair (0, 0).
    """
    array = np.asarray(poses, dtype=np.float64)
    if array.ndim not in (1, 2) or array.shape[-1] < 2:
        raise ValueError(
            f"expected poses of shape (n, D) or (D,) with D >= 2 ([cos h, sin h, joint angles]), got {array.shape}"
        )
    if not np.all(np.isfinite(array)):
        raise ValueError("expected finite poses, got NaN or infinity")
    if np.any(np.hypot(array[..., 0], array[..., 1]) < 1e-9):
        raise ValueError("expected each pose's heading pair (cos h, sin h) to be a non-zero vector, got (0, 0)")
    heading = np.arctan2(array[..., 1], array[..., 0])
    return wrap_angle(np.concatenate([heading[..., None], array[..., 2:]], axis=-1))


def state_to_pose(states: np.ndarray) -> np.ndarray:
    """Pose vectors from states (the inverse of ``pose_to_state``).

    Args:
        states: (n, d) or (d,) states ``[h, joint angles]``, radians.

    Returns:
        (n, d + 1) or (d + 1,) float64 poses ``[cos h, sin h, joint angles]``, angles in (-pi, pi].

    Raises:
        ValueError: not 1-D or 2-D, d < 1, or a non-finite entry.
    """
    array = np.asarray(states, dtype=np.float64)
    if array.ndim not in (1, 2) or array.shape[-1] < 1:
        raise ValueError(f"expected states of shape (n, d) or (d,) with d >= 1 ([h, joint angles]), got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError("expected finite states, got NaN or infinity")
    heading = array[..., 0]
    return np.concatenate([np.cos(heading)[..., None], np.sin(heading)[..., None], wrap_angle(array[..., 1:])], axis=-1)
