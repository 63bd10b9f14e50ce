"""Skeletons: joint tree, rest offsets, rotation orders, and vectorised forward kinematics.

Conventions follow BVH, because every clip comes from one or is built like one: each joint has a
rest offset from its parent in the parent's frame, a local rotation given as Euler angles in the
joint's own order (intrinsic, so ``"ZXY"`` means ``R = Rz @ Rx @ Ry``), Y is up and the body
faces +Z at rest with its left side towards +X. Lengths are in the skeleton's own units; the body
builder scales them to a stature in metres.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

# The 15 joints HumanEva scores, with the names they carry in the skeletons we know: the
# default humanoid, CMU's Daz-friendly and MotionBuilder-friendly conversions (and its
# 3ds Max-friendly sibling, which shares the MotionBuilder names).
LANDMARK_ALIASES: dict[str, tuple[str, ...]] = {
    "pelvis": ("pelvis", "hip", "Hips", "hips"),
    "left_hip": ("left_hip", "lThigh", "LeftUpLeg", "LeftHip"),
    "right_hip": ("right_hip", "rThigh", "RightUpLeg", "RightHip"),
    "left_knee": ("left_knee", "lShin", "LeftLeg", "LeftKnee"),
    "right_knee": ("right_knee", "rShin", "RightLeg", "RightKnee"),
    "left_ankle": ("left_ankle", "lFoot", "LeftFoot", "LeftAnkle"),
    "right_ankle": ("right_ankle", "rFoot", "RightFoot", "RightAnkle"),
    "left_shoulder": ("left_shoulder", "lShldr", "LeftArm"),
    "right_shoulder": ("right_shoulder", "rShldr", "RightArm"),
    "left_elbow": ("left_elbow", "lForeArm", "LeftForeArm"),
    "right_elbow": ("right_elbow", "rForeArm", "RightForeArm"),
    "left_wrist": ("left_wrist", "lHand", "LeftHand"),
    "right_wrist": ("right_wrist", "rHand", "RightHand"),
    "neck": ("neck", "Neck"),
    "head": ("head", "Head"),
}
LANDMARKS: tuple[str, ...] = tuple(LANDMARK_ALIASES)

# A joint's name with its side swapped: "left_hip" <-> "right_hip", "LeftUpLeg" <-> "RightUpLeg",
# "lThigh" <-> "rThigh" (a lone l or r before a capital letter, as CMU's Daz-friendly names),
# "LHipJoint" <-> "RHipJoint" (a lone L or R before a capitalised word, as CMU's other files;
# not the L of "LowerBack").
_SIDE = re.compile(r"^(left|right|Left|Right|LEFT|RIGHT|l(?=[A-Z])|r(?=[A-Z])|L(?=[A-Z][a-z])|R(?=[A-Z][a-z]))")
_OTHER_SIDE = {"left": "right", "Left": "Right", "LEFT": "RIGHT", "l": "r", "L": "R"}
_OTHER_SIDE.update({v: k for k, v in _OTHER_SIDE.items()})


def mirror_partners(names: tuple[str, ...] | list[str]) -> np.ndarray:
    """(K,) int64: the index of each name's other-side twin, or its own index when it has none.

    Example:
        >>> mirror_partners(["pelvis", "left_hip", "right_hip", "lShin", "rShin"]).tolist()
        [0, 2, 1, 4, 3]
        >>> mirror_partners(["LowerBack", "LHipJoint", "RHipJoint", "LThumb", "RThumb"]).tolist()
        [0, 2, 1, 4, 3]
    """
    names = list(names)
    partners = np.arange(len(names))
    for i, name in enumerate(names):
        side = _SIDE.match(name)
        if side is not None:
            twin = _OTHER_SIDE[side.group(1)] + name[side.end() :]
            if twin in names:
                partners[i] = names.index(twin)
    return partners


def other_writing(angles_deg: np.ndarray) -> np.ndarray:
    """(..., 3) the other Euler triples of the same rotations, in degrees wrapped to [-180, 180).

    Every rotation order here has three distinct axes, and for those (a, b, c) and
    (a + 180, 180 - b, c + 180) are one rotation. Converting from matrices (scipy, and by the look
    of its files the converter that wrote CMU's BVH) picks the triple whose middle angle lies in
    [-90, 90], so a knee that bends on past 90 degrees about its middle axis goes from (0, 89, 0)
    to (180, 89, 180), which is (0, 91, 0) written otherwise.

    Example:
        >>> other_writing(np.array([-165.0, 85.0, 165.0])).tolist()
        [15.0, 95.0, -15.0]
    """
    other = np.array(angles_deg, dtype=np.float64) + [180.0, 0.0, 180.0]
    other[..., 1] = 180.0 - other[..., 1]
    return _wrap_degrees(other)


def nearest_writing(angles_deg: np.ndarray, reference_deg: np.ndarray) -> np.ndarray:
    """(..., 3) each Euler triple of ``angles_deg`` as whichever of its two writings
    (``other_writing``) is nearer the triple of ``reference_deg`` in the same place, by the sum of
    wrapped absolute differences; a triple kept is kept exactly."""
    angles = np.array(angles_deg, dtype=np.float64)
    other = other_writing(angles)
    swap = _writing_distance(other, reference_deg) < _writing_distance(angles, reference_deg)
    angles[swap] = other[swap]
    return angles


def _wrap_degrees(angles: np.ndarray) -> np.ndarray:
    return np.mod(angles + 180.0, 360.0) - 180.0


def _writing_distance(angles: np.ndarray, reference: np.ndarray) -> np.ndarray:
    return np.abs(_wrap_degrees(angles - reference)).sum(axis=-1)


# Joints whose rotations no silhouette can show and no score counts: fingers, eyes, toes.
_MINOR_JOINT = re.compile(r"(thumb|index|mid|ring|pinky|finger|eye|toe|hand_end|site)", flags=re.IGNORECASE)


@dataclass(frozen=True, eq=False)
class Skeleton:
    """A joint tree in rest pose.

    Attributes:
        names: (J,) joint names; joint 0 is the root and parents come before children.
        parents: (J,) int64, the parent index of each joint, -1 for the root.
        offsets: (J, 3) float64, rest offset of each joint from its parent, in the parent's frame.
        rotation_orders: (J,) intrinsic Euler orders such as ``"ZXY"``, one per joint.
        end_offsets: (E, 3) float64, offsets of the end sites (bone tips with no joint).
        end_parents: (E,) int64, the joint each end site hangs from.
    """

    names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    rotation_orders: tuple[str, ...]
    end_offsets: np.ndarray
    end_parents: np.ndarray

    def __post_init__(self) -> None:
        names = tuple(str(n) for n in self.names)
        parents = _frozen(np.asarray(self.parents, dtype=np.int64))
        offsets = _frozen(np.asarray(self.offsets, dtype=np.float64))
        orders = tuple(str(o).upper() for o in self.rotation_orders)
        end_offsets = _frozen(np.asarray(self.end_offsets, dtype=np.float64).reshape(-1, 3))
        end_parents = _frozen(np.asarray(self.end_parents, dtype=np.int64).reshape(-1))
        n = len(names)
        if n == 0:
            raise ValueError("Skeleton needs at least one joint, got none")
        if len(set(names)) != n:
            raise ValueError(f"Skeleton joint names must be unique, got {names}")
        if parents.shape != (n,) or offsets.shape != (n, 3) or len(orders) != n:
            raise ValueError(
                f"Skeleton with {n} joints expects parents (J,), offsets (J, 3) and J rotation "
                f"orders; got {parents.shape}, {offsets.shape} and {len(orders)}"
            )
        if parents[0] != -1 or np.any(parents[1:] < 0) or np.any(parents[1:] >= np.arange(1, n)):
            raise ValueError(
                "Skeleton joints must be ordered parents first, with joint 0 the only root "
                f"(parent -1); got parents {parents.tolist()}"
            )
        for order in orders:
            if sorted(order) != ["X", "Y", "Z"]:
                raise ValueError(f"rotation order must be a permutation of 'XYZ', got {order!r}")
        if end_parents.shape != (len(end_offsets),) or np.any(end_parents >= n) or np.any(end_parents < 0):
            raise ValueError("Skeleton end_parents must name one joint per end site")
        if not np.all(np.isfinite(offsets)) or not np.all(np.isfinite(end_offsets)):
            raise ValueError("Skeleton offsets must be finite")
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "parents", parents)
        object.__setattr__(self, "offsets", offsets)
        object.__setattr__(self, "rotation_orders", orders)
        object.__setattr__(self, "end_offsets", end_offsets)
        object.__setattr__(self, "end_parents", end_parents)
        # Derived, for speed: joints grouped by the axis of each Euler slot, and by tree depth.
        axes_by_slot = tuple(
            tuple(
                (axis, np.array([j for j, o in enumerate(orders) if "XYZ".index(o[slot]) == axis]))
                for axis in range(3)
                if any("XYZ".index(o[slot]) == axis for o in orders)
            )
            for slot in range(3)
        )
        depth = np.zeros(n, dtype=np.int64)
        for j in range(1, n):
            depth[j] = depth[parents[j]] + 1
        levels = tuple(np.flatnonzero(depth == d) for d in range(1, int(depth.max()) + 1))
        object.__setattr__(self, "_axes_by_slot", axes_by_slot)
        object.__setattr__(self, "_levels", levels)

    @property
    def n_joints(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        """The index of the joint called ``name``."""
        try:
            return self.names.index(name)
        except ValueError:
            raise ValueError(f"skeleton has no joint {name!r}; its joints are {self.names}") from None

    def children(self, joint: int) -> list[int]:
        return [j for j in range(self.n_joints) if self.parents[j] == joint]

    @property
    def major_joints(self) -> np.ndarray:
        """(J,) bool: joints whose angles are scored (not fingers, eyes or toes)."""
        return np.array([_MINOR_JOINT.search(n) is None for n in self.names])

    def landmarks(self) -> dict[str, int]:
        """The joint index of each of the 15 HumanEva landmarks (``LANDMARKS``).

        Raises:
            ValueError: if the skeleton's joint names match none of a landmark's known aliases.
        """
        found, missing = {}, []
        for landmark, aliases in LANDMARK_ALIASES.items():
            hit = next((self.names.index(a) for a in aliases if a in self.names), None)
            if hit is None:
                missing.append(landmark)
            else:
                found[landmark] = hit
        if missing:
            raise ValueError(
                f"cannot find the joints {missing} in a skeleton with joints {self.names}; "
                "known names are listed in sma_env.skeleton.LANDMARK_ALIASES"
            )
        return found

    def same_as(self, other: Skeleton) -> bool:
        """True when both skeletons have the same joints, tree, orders and offsets."""
        return (
            self.names == other.names
            and self.rotation_orders == other.rotation_orders
            and np.array_equal(self.parents, other.parents)
            and np.allclose(self.offsets, other.offsets)
            and np.array_equal(self.end_parents, other.end_parents)
            and np.allclose(self.end_offsets, other.end_offsets)
        )

    def rest_points(self) -> np.ndarray:
        """(J + E, 3) positions of the joints and end sites at rest, root at the origin."""
        positions, _ = self.forward_kinematics(np.zeros((1, 3)), np.zeros((1, self.n_joints, 3)), with_end_sites=True)
        return positions[0]

    def local_matrices(self, rotations_deg: np.ndarray) -> np.ndarray:
        """Local rotation matrices from Euler angles.

        Args:
            rotations_deg: (..., J, 3) float, Euler angles in degrees in each joint's order.

        Returns:
            (..., J, 3, 3) float64 rotation matrices, ``R = R_a1 @ R_a2 @ R_a3`` for order a1 a2 a3.
        """
        rotations_deg = np.asarray(rotations_deg, dtype=np.float64)
        if rotations_deg.shape[-2:] != (self.n_joints, 3):
            raise ValueError(f"expected rotations of shape (..., {self.n_joints}, 3), got {rotations_deg.shape}")
        radians = np.radians(rotations_deg)
        cos, sin = np.cos(radians), np.sin(radians)
        out = None
        for slot in range(3):
            elementary = np.zeros((*radians.shape[:-1], 3, 3))
            c, s_ = cos[..., slot], sin[..., slot]
            # Each joint turns about its own axis in this slot: fill the 2 x 2 block of that axis.
            for axis, joints in self._axes_by_slot[slot]:
                i, k = (axis + 1) % 3, (axis + 2) % 3
                elementary[..., joints, axis, axis] = 1.0
                elementary[..., joints, i, i] = c[..., joints]
                elementary[..., joints, k, k] = c[..., joints]
                elementary[..., joints, i, k] = -s_[..., joints]
                elementary[..., joints, k, i] = s_[..., joints]
            out = elementary if out is None else out @ elementary
        return out

    def euler_from_matrices(self, matrices: np.ndarray) -> np.ndarray:
        """Inverse of ``local_matrices``: (..., J, 3, 3) -> (..., J, 3) degrees."""
        matrices = np.asarray(matrices, dtype=np.float64)
        lead = matrices.shape[:-3]
        flat = matrices.reshape(-1, self.n_joints, 3, 3)
        out = np.empty((flat.shape[0], self.n_joints, 3))
        for order in set(self.rotation_orders):
            joints = [j for j, o in enumerate(self.rotation_orders) if o == order]
            mats = flat[:, joints].reshape(-1, 3, 3)
            angles = Rotation.from_matrix(mats).as_euler(order, degrees=True)
            out[:, joints] = angles.reshape(flat.shape[0], len(joints), 3)
        return out.reshape(*lead, self.n_joints, 3)

    def forward_kinematics(
        self,
        root_positions: np.ndarray,
        rotations_deg: np.ndarray | None = None,
        *,
        local_matrices: np.ndarray | None = None,
        root_matrix: np.ndarray | None = None,
        scale: float = 1.0,
        with_end_sites: bool = False,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Global joint positions and orientations for a batch of poses.

        Args:
            root_positions: (T, 3) root positions, already in output units.
            rotations_deg: (T, J, 3) Euler angles in degrees (or give ``local_matrices``).
            local_matrices: (T, J, 3, 3) local rotations, instead of ``rotations_deg``.
            root_matrix: optional (3, 3) rotation applied above the root, for example the
                change from BVH's Y-up frame to a Z-up world.
            scale: multiplies every offset (skeleton units to output units).
            with_end_sites: append the E end sites after the J joints.

        Returns:
            positions (T, J [+ E], 3) and global rotations (T, J, 3, 3), float64.
        """
        if local_matrices is None:
            local_matrices = self.local_matrices(rotations_deg)
        root_positions = np.asarray(root_positions, dtype=np.float64)
        n = root_positions.shape[0]
        globals_ = np.empty((n, self.n_joints, 3, 3))
        positions = np.empty((n, self.n_joints, 3))
        top = np.eye(3) if root_matrix is None else np.asarray(root_matrix, dtype=np.float64)
        globals_[:, 0] = top @ local_matrices[:, 0]
        positions[:, 0] = root_positions
        offsets = self.offsets * scale
        for level in self._levels:  # all joints of one depth at once
            parent = self.parents[level]
            positions[:, level] = positions[:, parent] + (globals_[:, parent] @ offsets[level][:, :, None])[..., 0]
            globals_[:, level] = globals_[:, parent] @ local_matrices[:, level]
        if with_end_sites and len(self.end_parents):
            ends = positions[:, self.end_parents] + np.einsum(
                "teij,ej->tei", globals_[:, self.end_parents], self.end_offsets * scale
            )
            positions = np.concatenate([positions, ends], axis=1)
        return positions, globals_


def _frozen(array: np.ndarray) -> np.ndarray:
    array = np.array(array, copy=True)
    array.setflags(write=False)
    return array
