"""The built-in humanoid: its 18 joints, their anatomical ranges, and the words motions are written in.

``default_skeleton()`` is a 1.70 m person standing with arms hanging, palms in, every joint in
"ZXY" Euler order (the conventions of ``sma_env.skeleton``). ``JOINT_LIMITS`` bounds each
joint's angles; ``ANATOMICAL_AXES`` says which Euler slot, with which sign, carries each
anatomical motion ("knee flex", "shoulder abduct"), worked out once with forward kinematics. The
procedural motions in ``sma_env.builtin`` are written in those words.
"""

from __future__ import annotations

import functools

import numpy as np

from sma_env.skeleton import Skeleton

EULER_ORDER = "ZXY"
SLOT_Z, SLOT_X, SLOT_Y = 0, 1, 2  # slot of each axis in a "ZXY" Euler triple

# name, parent, rest offset from the parent in metres. Sole to pelvis 0.97 m (ankle 0.07, shin
# 0.41, thigh 0.42, hip 0.07 below the pelvis), pelvis to head top 0.73 m: 1.70 m in all.
BONES: tuple[tuple[str, str | None, tuple[float, float, float]], ...] = (
    ("pelvis", None, (0.0, 0.0, 0.0)),
    ("chest", "pelvis", (0.0, 0.26, 0.0)),
    ("neck", "chest", (0.0, 0.20, 0.0)),  # base of the neck
    ("head", "neck", (0.0, 0.10, 0.0)),  # top of the neck
    ("left_collar", "chest", (0.03, 0.20, 0.0)),
    ("left_shoulder", "left_collar", (0.14, -0.03, 0.0)),
    ("left_elbow", "left_shoulder", (0.0, -0.29, 0.0)),
    ("left_wrist", "left_elbow", (0.0, -0.26, 0.0)),
    ("right_collar", "chest", (-0.03, 0.20, 0.0)),
    ("right_shoulder", "right_collar", (-0.14, -0.03, 0.0)),
    ("right_elbow", "right_shoulder", (0.0, -0.29, 0.0)),
    ("right_wrist", "right_elbow", (0.0, -0.26, 0.0)),
    ("left_hip", "pelvis", (0.09, -0.07, 0.0)),
    ("left_knee", "left_hip", (0.0, -0.42, 0.0)),
    ("left_ankle", "left_knee", (0.0, -0.41, 0.0)),
    ("right_hip", "pelvis", (-0.09, -0.07, 0.0)),
    ("right_knee", "right_hip", (0.0, -0.42, 0.0)),
    ("right_ankle", "right_knee", (0.0, -0.41, 0.0)),
)
# End sites: head top, hand tips, toes (forward and down to the sole).
END_SITES = (
    ("head", (0.0, 0.17, 0.0)),
    ("left_wrist", (0.0, -0.18, 0.0)),
    ("right_wrist", (0.0, -0.18, 0.0)),
    ("left_ankle", (0.0, -0.07, 0.15)),
    ("right_ankle", (0.0, -0.07, 0.15)),
)

# Per-joint (Z, X, Y) Euler ranges in degrees, in each joint's "ZXY" slot order. Signs, checked
# with forward kinematics (Y up, body facing +Z, left towards +X):
#   X: +X pitches the joint's frame "top forward": it swings a hanging bone backwards and tips an
#      upright one forwards. So hip, shoulder and elbow flexion are -X, knee flexion and ankle
#      plantarflexion (toes down) are +X, and trunk, neck and head bend forward with +X.
#   Z: +Z swings a hanging bone towards +X: abduction of the left hip and shoulder and elevation
#      of the left collar; the right side mirrors (-Z). The trunk leans to its right with +Z.
#      With the palms in, wrist flexion (fingers towards the palm) is -Z on the left.
#   Y: +Y turns the joint's forward axis towards +X: the trunk turns to its left; left limbs
#      rotate outwards (external rotation); the right side mirrors.
JOINT_LIMITS: dict[str, tuple[tuple[float, float], tuple[float, float], tuple[float, float]]] = {
    "pelvis": ((-180.0, 180.0), (-90.0, 90.0), (-180.0, 180.0)),  # global orientation
    "chest": ((-35.0, 35.0), (-30.0, 80.0), (-45.0, 45.0)),
    "neck": ((-35.0, 35.0), (-45.0, 60.0), (-70.0, 70.0)),
    "head": ((-25.0, 25.0), (-30.0, 35.0), (-30.0, 30.0)),
    "left_collar": ((-10.0, 30.0), (-15.0, 15.0), (-25.0, 15.0)),
    "left_shoulder": ((-30.0, 180.0), (-180.0, 60.0), (-90.0, 90.0)),
    "left_elbow": ((0.0, 0.0), (-150.0, 0.0), (-90.0, 90.0)),  # a hinge; Y is forearm roll
    "left_wrist": ((-80.0, 70.0), (-20.0, 35.0), (0.0, 0.0)),
    "right_collar": ((-30.0, 10.0), (-15.0, 15.0), (-15.0, 25.0)),
    "right_shoulder": ((-180.0, 30.0), (-180.0, 60.0), (-90.0, 90.0)),
    "right_elbow": ((0.0, 0.0), (-150.0, 0.0), (-90.0, 90.0)),
    "right_wrist": ((-70.0, 80.0), (-20.0, 35.0), (0.0, 0.0)),
    "left_hip": ((-25.0, 45.0), (-120.0, 30.0), (-35.0, 45.0)),
    "left_knee": ((0.0, 0.0), (0.0, 150.0), (0.0, 0.0)),  # a hinge that only flexes
    "left_ankle": ((-20.0, 20.0), (-30.0, 50.0), (-15.0, 15.0)),
    "right_hip": ((-45.0, 25.0), (-120.0, 30.0), (-45.0, 35.0)),
    "right_knee": ((0.0, 0.0), (0.0, 150.0), (0.0, 0.0)),
    "right_ankle": ((-20.0, 20.0), (-30.0, 50.0), (-15.0, 15.0)),
}

# Anatomical channel -> (Euler slot, sign on the left side and trunk); the right side flips Z and
# Y. Motions are written in these words: "left_knee.flex" is knee flexion in degrees.
ANATOMICAL_AXES: dict[tuple[str, str], tuple[int, int]] = {
    **{(trunk, "bend"): (SLOT_X, 1) for trunk in ("pelvis", "chest", "neck", "head")},  # forward
    **{(trunk, "lean"): (SLOT_Z, -1) for trunk in ("pelvis", "chest", "neck", "head")},  # to its left
    **{(trunk, "twist"): (SLOT_Y, 1) for trunk in ("pelvis", "chest", "neck", "head")},  # to its left
    ("collar", "elevate"): (SLOT_Z, 1),
    ("shoulder", "flex"): (SLOT_X, -1),
    ("shoulder", "abduct"): (SLOT_Z, 1),
    ("shoulder", "twist"): (SLOT_Y, 1),  # external rotation
    ("elbow", "flex"): (SLOT_X, -1),
    ("wrist", "flex"): (SLOT_Z, -1),  # towards the palm
    ("hip", "flex"): (SLOT_X, -1),
    ("hip", "abduct"): (SLOT_Z, 1),
    ("hip", "twist"): (SLOT_Y, 1),  # external rotation
    ("knee", "flex"): (SLOT_X, 1),
    ("ankle", "flex"): (SLOT_X, -1),  # dorsiflexion, toes up
}
ARM_JOINTS = ("collar", "shoulder", "elbow", "wrist")
SIDES = ("left", "right")


@functools.cache
def default_skeleton() -> Skeleton:
    """The built-in 18-joint humanoid, 1.70 m tall, arms hanging, every joint in "ZXY" order.

    Returns:
        A ``Skeleton`` in metres with 5 end sites: head top, both hand tips, both toes.
    """
    names = tuple(name for name, _, _ in BONES)
    parents = [-1 if parent is None else names.index(parent) for _, parent, _ in BONES]
    return Skeleton(
        names=names,
        parents=np.array(parents),
        offsets=np.array([offset for _, _, offset in BONES]),
        rotation_orders=(EULER_ORDER,) * len(names),
        end_offsets=np.array([offset for _, offset in END_SITES]),
        end_parents=np.array([names.index(joint) for joint, _ in END_SITES]),
    )


def clip_to_limits(skeleton: Skeleton, angles: np.ndarray) -> np.ndarray:
    """(T, J, 3) angles in degrees clipped into ``JOINT_LIMITS`` (``skeleton`` names its joints)."""
    limits = np.array([JOINT_LIMITS[name] for name in skeleton.names])  # (J, 3, 2)
    return np.clip(angles, limits[:, :, 0], limits[:, :, 1])
