"""Motion clips: an immutable skeleton plus per-frame root positions and joint rotations."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial.transform import Rotation

from sma_env.checks import is_number, is_whole, real_array
from sma_env.skeleton import Skeleton, _frozen, nearest_writing

MIN_FRAME_RATE, MAX_FRAME_RATE = 1.0, 2000.0  # frames per second a clip may have (motion capture: 30 to 480)


def is_frame_rate(value) -> bool:
    """Whether ``value`` is a number (not a bool) of frames per second a clip may have."""
    return is_number(value) and MIN_FRAME_RATE <= value <= MAX_FRAME_RATE


@dataclass(frozen=True, eq=False)
class Clip:
    """A motion clip: what a BVH file holds, as read-only arrays.

    Attributes:
        name: short name, such as ``"walk"`` or the file's stem.
        skeleton: the joint tree the rotations drive.
        root_positions: (T, 3) float64, root position per frame in skeleton units (Y up).
        rotations: (T, J, 3) float64, local Euler angles in degrees, each joint in its
            ``skeleton.rotation_orders`` order; joint 0 is the root's orientation.
        frame_rate: frames per second.
        source: where the clip came from (a file path, or ``"builtin:..."``).
    """

    name: str
    skeleton: Skeleton
    root_positions: np.ndarray
    rotations: np.ndarray
    frame_rate: float
    source: str = ""

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not isinstance(self.source, str):
            raise ValueError(
                f"expected a Clip's name and source as strings, got {type(self.name).__name__} {self.name!r} "
                f"and {type(self.source).__name__}"
            )
        if not isinstance(self.skeleton, Skeleton):
            raise ValueError(f"Clip {self.name!r}: expected a sma_env.Skeleton, got {type(self.skeleton).__name__}")
        if not is_frame_rate(self.frame_rate):
            raise ValueError(
                f"Clip {self.name!r}: expected frame_rate as a number of frames per second from {MIN_FRAME_RATE:g} "
                f"to {MAX_FRAME_RATE:g}, got {self.frame_rate!r}"
            )
        root = _frozen(real_array(self.root_positions, f"Clip {self.name!r}'s root_positions"))
        rotations = _frozen(real_array(self.rotations, f"Clip {self.name!r}'s rotations"))
        n_joints = self.skeleton.n_joints
        if root.ndim != 2 or root.shape[1] != 3 or root.shape[0] < 1:
            raise ValueError(f"Clip {self.name!r}: root_positions must be (T, 3), T >= 1; got {root.shape}")
        if rotations.shape != (root.shape[0], n_joints, 3):
            raise ValueError(
                f"Clip {self.name!r}: rotations must be (T, J, 3) = ({root.shape[0]}, {n_joints}, 3), "
                f"got {rotations.shape}"
            )
        if not (np.all(np.isfinite(root)) and np.all(np.isfinite(rotations))):
            raise ValueError(f"Clip {self.name!r}: positions and rotations must be finite")
        object.__setattr__(self, "root_positions", root)
        object.__setattr__(self, "rotations", rotations)
        object.__setattr__(self, "frame_rate", float(self.frame_rate))

    @property
    def n_frames(self) -> int:
        return self.root_positions.shape[0]

    @property
    def duration(self) -> float:
        """Seconds from the first frame to the last."""
        return (self.n_frames - 1) / self.frame_rate

    def __repr__(self) -> str:
        return (
            f"Clip({self.name!r}, {self.n_frames} frames at {self.frame_rate:g} fps, "
            f"{self.skeleton.n_joints} joints, source={self.source!r})"
        )

    def slice(self, start: int = 0, stop: int | None = None) -> Clip:
        """Frames ``start:stop`` as a new clip."""
        if not (is_whole(start) and (stop is None or is_whole(stop))):
            raise ValueError(f"Clip {self.name!r}: expected whole-number frame indices, got [{start!r}:{stop!r}]")
        root = self.root_positions[start:stop]
        if len(root) == 0:
            raise ValueError(f"Clip {self.name!r}: frames [{start}:{stop}] select nothing")
        return Clip(self.name, self.skeleton, root, self.rotations[start:stop], self.frame_rate, self.source)

    def split(self, at: int) -> tuple[Clip, Clip]:
        """Frames ``[:at]`` and ``[at:]`` as two clips named ``name[:at]`` and ``name[at:]``."""
        if not (is_whole(at) and 0 < at < self.n_frames):
            raise ValueError(f"Clip {self.name!r}: expected a split inside its {self.n_frames} frames, got {at}")
        return (
            replace(self.slice(0, at), name=f"{self.name}[:{at}]"),
            replace(self.slice(at), name=f"{self.name}[{at}:]"),
        )

    def resampled(self, frame_rate: float) -> Clip:
        """The clip at another frame rate: positions interpolated linearly, rotations by slerp.

        The last output frame is the last time on the new grid that does not pass the clip's end.
        """
        if not is_frame_rate(frame_rate):
            raise ValueError(
                f"frame_rate must be a number of frames per second from {MIN_FRAME_RATE:g} to {MAX_FRAME_RATE:g}, "
                f"got {frame_rate!r}"
            )
        if frame_rate == self.frame_rate:
            return self
        n_out = int(np.floor(self.duration * frame_rate + 1e-9)) + 1
        source_time = np.arange(n_out) * (self.frame_rate / frame_rate)
        lower = np.minimum(np.floor(source_time).astype(int), self.n_frames - 1)
        upper = np.minimum(lower + 1, self.n_frames - 1)
        alpha = (source_time - lower)[:, None]
        root = (1 - alpha) * self.root_positions[lower] + alpha * self.root_positions[upper]
        rotations = _slerp_euler(self.skeleton, self.rotations, lower, upper, alpha[:, 0])
        return Clip(self.name, self.skeleton, root, rotations, frame_rate, self.source)


def _slerp_euler(
    skeleton: Skeleton, rotations: np.ndarray, lower: np.ndarray, upper: np.ndarray, alpha: np.ndarray
) -> np.ndarray:
    """Spherical interpolation of per-joint Euler rotations between frame pairs."""
    mats = skeleton.local_matrices(rotations)
    n_joints = skeleton.n_joints
    q0 = Rotation.from_matrix(mats[lower].reshape(-1, 3, 3)).as_quat()
    q1 = Rotation.from_matrix(mats[upper].reshape(-1, 3, 3)).as_quat()
    # Take the short way round: q and -q are the same rotation.
    dot = np.sum(q0 * q1, axis=1)
    q1[dot < 0] *= -1
    dot = np.abs(dot).clip(max=1.0)
    t = np.repeat(alpha, n_joints)
    theta = np.arccos(dot)
    small = theta < 1e-6
    sin_theta = np.where(small, 1.0, np.sin(theta))
    w0 = np.where(small, 1 - t, np.sin((1 - t) * theta) / sin_theta)
    w1 = np.where(small, t, np.sin(t * theta) / sin_theta)
    q = w0[:, None] * q0 + w1[:, None] * q1
    out = Rotation.from_quat(q).as_matrix().reshape(len(lower), n_joints, 3, 3)
    # Each frame written as its source frame is (matrices give the writing whose middle angle lies
    # in [-90, 90], a knee bent past 90 degrees the other), so a continuous motion stays so.
    euler = nearest_writing(skeleton.euler_from_matrices(out), rotations[lower])
    # Where no interpolation happened, keep the source angles exactly (no round trip).
    exact = alpha == 0
    euler[exact] = rotations[lower[exact]]
    return euler
