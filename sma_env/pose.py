"""Pose vectors: what the agent estimates and the env scores.

Layout, for a skeleton of J joints (``PoseCodec.names`` names every entry):

    [cos h, sin h,  root tilt (3),  joint 1 (3), ..., joint J-1 (3)]

``h`` is the body's heading relative to the camera: 0 when the body faces the camera, positive
when it has turned anticlockwise (seen from above). It is a pair, as in Agarwal and Triggs,
because a regressor cannot learn the jump of an angle at +-180 degrees. Each joint then has its
three local Euler angles in radians, in the joint's own BVH order (``lShin.rz, lShin.rx,
lShin.ry`` for a ``ZXY`` joint), wrapped to [-pi, pi). Euler angles are the representation of
the motion-capture data and of the papers, whose error measure (Agarwal and Triggs, eq. 6) is a
mean absolute difference of angles; keeping each joint in its own order keeps the mapping from
file to pose exact and lossless. The root's entry is its orientation with the heading taken out
(its tilt), so the pose does not depend on which way the camera is.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from sma_env.checks import is_number
from sma_env.skeleton import Skeleton, mirror_partners, nearest_writing

MAX_ENTRY = 1e6
"""A pose vector's entries lie within +-MAX_ENTRY (a real pose's angles within +-pi)."""


def wrap_angle(angle: np.ndarray) -> np.ndarray:
    """Angles (radians) wrapped to [-pi, pi): pi itself becomes -pi. (``trackers.wrap_angle``, for
    the trackers' states, keeps pi and wraps -pi to pi, as a state's heading had been written.)"""
    return np.mod(np.asarray(angle) + np.pi, 2 * np.pi) - np.pi


def _all_numbers(values) -> bool:
    """Whether every entry of a nested list or array is a number (not text, None or a list)."""
    return all(is_number(v) for v in np.asarray(values, dtype=object).ravel())


def rotation_about_y(angle: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotations about BVH's vertical axis (Y) by ``angle`` radians."""
    angle = np.asarray(angle, dtype=np.float64)
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros((*angle.shape, 3, 3))
    out[..., 0, 0], out[..., 0, 2], out[..., 1, 1], out[..., 2, 0], out[..., 2, 2] = c, s, 1.0, -s, c
    return out


def heading_of(root_matrices: np.ndarray) -> np.ndarray:
    """Heading (radians about Y) of root rotations (..., 3, 3): where the body's +Z points."""
    forward = root_matrices[..., :, 2]
    return np.arctan2(forward[..., 0], forward[..., 2])


class PoseCodec:
    """Converts between a skeleton's joint rotations and pose vectors.

    Attributes:
        skeleton: the skeleton whose poses this encodes.
        names: (D,) a name per pose entry.
        dim: D = 2 + 3 J.
        scored_angles: (1 + 3 J,) bool over ``angles(pose)``: the heading and the angles of
            the major joints (not fingers, eyes or toes), the entries angle errors average over.
    """

    def __init__(self, skeleton: Skeleton) -> None:
        self.skeleton = skeleton
        joint_entries = tuple(
            f"{name}.r{axis.lower()}" for name, order in zip(skeleton.names, skeleton.rotation_orders) for axis in order
        )
        self.names: tuple[str, ...] = ("heading.cos", "heading.sin", *joint_entries)
        self.dim = len(self.names)
        self.scored_angles = np.concatenate([[True], np.repeat(skeleton.major_joints, 3)])
        self._partners = mirror_partners(skeleton.names)  # for depth_mirror
        # and how mirroring in X turns each joint's Euler angles: those about Y and Z change sign
        self._mirror_signs = np.array(
            [[1.0 if axis == "X" else -1.0 for axis in order] for order in skeleton.rotation_orders]
        )

    def encode(self, rotations_deg: np.ndarray, bearing: np.ndarray) -> np.ndarray:
        """Pose vectors from Euler angles.

        Args:
            rotations_deg: (T, J, 3) local Euler angles in degrees, as in a ``Clip``.
            bearing: (T,) azimuth of the camera seen from the body, radians.

        Returns:
            (T, D) float64 pose vectors.
        """
        rotations_deg = np.asarray(rotations_deg, dtype=np.float64)
        bearing = np.asarray(bearing, dtype=np.float64)
        joints = self.skeleton.n_joints
        shape_ok = rotations_deg.ndim == 3 and rotations_deg.shape[1:] == (joints, 3)
        if not shape_ok or bearing.shape != rotations_deg.shape[:1]:
            raise ValueError(
                f"expected (T, {joints}, 3) rotations and (T,) bearings, got {rotations_deg.shape} and {bearing.shape}"
            )
        if not (np.isfinite(rotations_deg).all() and np.isfinite(bearing).all()):
            raise ValueError("expected finite rotations and bearings, got NaN or infinity")
        root_order = self.skeleton.rotation_orders[0]
        root = Rotation.from_euler(root_order, rotations_deg[:, 0], degrees=True).as_matrix()
        heading = heading_of(root)
        tilt = rotation_about_y(-heading) @ root
        angles = np.radians(rotations_deg)
        angles[:, 0] = Rotation.from_matrix(tilt).as_euler(root_order)
        relative = heading - bearing
        return np.concatenate(
            [np.cos(relative)[:, None], np.sin(relative)[:, None], wrap_angle(angles).reshape(len(angles), -1)], axis=1
        )

    def validate(self, poses: np.ndarray, what: str = "pose", single: bool = False) -> np.ndarray:
        """Check a batch (T, D) or one pose (D,) (only one when ``single``); returns (T, D) float64.

        Raises:
            ValueError: wrong shape, a non-finite entry, or a (cos, sin) heading pair of zero length.
        """
        try:
            raw = np.asarray(poses)  # once: a list is converted here, an array taken as it is
            if np.iscomplexobj(raw):
                raise ValueError("complex numbers have no place in a pose")
            if raw.dtype == bool:
                raise ValueError("booleans are not angles")
            if raw.dtype.kind in "USO" and not _all_numbers(raw):
                raise ValueError("text and other objects are not angles")
            array = np.asarray(raw, dtype=np.float64)
        except (TypeError, ValueError) as error:  # text, None, ragged lists, complex numbers
            raise ValueError(
                f"expected the {what} as numbers of shape ({self.dim},) in the layout env.unwrapped.pose_layout, "
                f"got {type(poses).__name__} {str(poses)[:40]!r} ({error})"
            ) from None
        batch = array if array.ndim == 2 else array[None]
        if batch.ndim != 2 or batch.shape[1] != self.dim or (single and array.ndim != 1):
            raise ValueError(
                f"expected the {what} to have shape ({self.dim},) in the layout env.unwrapped.pose_layout "
                f"(heading cos/sin, then 3 Euler angles per joint), got shape {np.shape(poses)}"
            )
        if not np.all(np.isfinite(batch)):
            bad = [self.names[i] for i in np.flatnonzero(~np.all(np.isfinite(batch), axis=0))]
            raise ValueError(f"expected a finite {what}: NaN or infinity in {bad[:5]}")
        if np.any(np.abs(batch) > MAX_ENTRY):  # past it, degrees and matrices overflow into NaN
            bad = [self.names[i] for i in np.flatnonzero(np.any(np.abs(batch) > MAX_ENTRY, axis=0))]
            raise ValueError(f"expected the {what}'s entries within +-{MAX_ENTRY:g} (radians), got more in {bad[:5]}")
        if np.any(np.hypot(batch[:, 0], batch[:, 1]) < 1e-9):
            raise ValueError(f"expected the {what}'s heading (cos, sin) to be a non-zero vector, got (0, 0)")
        return batch

    def decode(self, poses: np.ndarray, bearing: np.ndarray, *, checked: bool = False) -> np.ndarray:
        """Local rotation matrices from pose vectors (the inverse of ``encode``).

        Args:
            poses: (T, D) pose vectors.
            bearing: (T,) azimuth of the camera seen from the body, radians.
            checked: ``poses`` already passed ``validate`` (skip checking again).

        Returns:
            (T, J, 3, 3) local rotations; the root's includes the heading, in BVH's frame.
        """
        poses = poses if checked else self.validate(poses)
        angles = poses[:, 2:].reshape(len(poses), self.skeleton.n_joints, 3)
        mats = self.skeleton.local_matrices(np.degrees(angles))
        heading = np.arctan2(poses[:, 1], poses[:, 0]) + np.asarray(bearing, dtype=np.float64)
        mats[:, 0] = rotation_about_y(heading) @ mats[:, 0]
        return mats

    def depth_mirror(self, poses: np.ndarray, elevation_deg: np.ndarray | float = 0.0) -> np.ndarray:
        """The pose whose body is ``poses``' body reflected in depth, front for back, as the camera
        sees it (``sma_env.metrics.depth_mirror`` of its joints, for a skeleton whose left and
        right sides match), at a camera ``elevation_deg`` above the body's horizon.

        The reflection through the plane normal to the line of sight, composed with the body's own
        left-right mirror (X in BVH's rest frame), is a rotation of the root; every other joint's
        rotation is mirrored (R -> S R S, S = diag(-1, 1, 1)) and moves to its other-side twin.

        Through an orthographic camera this keeps the silhouette exactly; through the env's
        perspective one nearly, and less nearly from above or below the horizon (on the built-in
        walk's first 61 frames, from 8 views with the fast renderer, IoU 0.90 on the horizon,
        0.84 from 20 degrees below and 0.80 from 25 degrees above). It matches the mirror the
        env's score uses when ``elevation_deg`` is the elevation of the line from the body to the
        camera: the viewpoint's
        elevation while the camera follows the root (the default), and for a fixed camera, which
        sees a body that has walked off its axis from another elevation, that frame's
        ``info["camera"]["sight_elevation_deg"]`` (the pose's heading is already taken against the
        camera's bearing of the body, so the elevation is all the line adds).

        Args:
            poses: (T, D) or (D,) pose vectors.
            elevation_deg: the elevation of the camera above the body's horizon, degrees: one
                number, or one per pose (T,).

        Returns:
            (T, D) float64 pose vectors.
        """
        poses = self.validate(poses)
        elevation = np.asarray(elevation_deg, dtype=object)
        if not (
            elevation.shape in ((), (len(poses),)) and all(is_number(e) and -90 <= e <= 90 for e in elevation.ravel())
        ):
            raise ValueError(
                f"expected elevation_deg as one number of degrees in [-90, 90] or one per pose ({len(poses)}), "
                f"got {elevation_deg!r}"
            )
        local = self.decode(poses, np.zeros(len(poses)), checked=True)  # the camera at bearing 0
        elevation = np.radians(np.broadcast_to(elevation.astype(np.float64), (len(poses),)))
        # towards that camera, BVH's frame (Y up, Z towards the camera at bearing 0)
        axis = np.column_stack([np.zeros(len(poses)), np.sin(elevation), np.cos(elevation)])
        reflection = np.eye(3) - 2.0 * axis[:, :, None] * axis[:, None, :]
        sides = np.diag([-1.0, 1.0, 1.0])
        mirrored = sides @ local[:, self._partners] @ sides
        mirrored[:, 0] = reflection @ local[:, 0] @ sides
        rotations = np.stack(
            [
                Rotation.from_matrix(mirrored[:, j]).as_euler(order, degrees=True)
                for j, order in enumerate(self.skeleton.rotation_orders)
            ],
            axis=1,
        )
        # Each joint written as its twin's angles mirror to (S R S turns the angles about Y and Z
        # to their negatives), not as the matrices happen to convert: a twin's knee bent past 90
        # degrees is the same knee, not one written the other way (``other_writing``).
        twin = np.degrees(poses[:, 2:].reshape(len(poses), self.skeleton.n_joints, 3))[:, self._partners]
        rotations[:, 1:] = nearest_writing(rotations[:, 1:], twin[:, 1:] * self._mirror_signs[1:])
        return self.encode(rotations, np.zeros(len(poses)))

    def angles(self, poses: np.ndarray) -> np.ndarray:
        """(T, 1 + 3 J) angles in radians: the heading, then every joint's three angles."""
        poses = np.asarray(poses, dtype=np.float64)
        return np.concatenate([np.arctan2(poses[..., 1], poses[..., 0])[..., None], poses[..., 2:]], axis=-1)
