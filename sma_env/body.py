"""The MuJoCo body: capsules along a skeleton's bones, built with ``mujoco.MjSpec``.

Any skeleton plays without retargeting: one MuJoCo body per joint, a free joint at the root and
a ball joint everywhere else, and a capsule along each bone whose radius depends on what the bone
is (thigh, forearm, ...), recognised from the joint names of every skeleton we know. Radii are
fractions of the stature, and the whole body is scaled so that it stands ``stature`` metres tall,
so millimetres mean the same for every clip. BVH's Y-up frame sits under the root as a fixed
rotation into MuJoCo's Z-up world; every other joint keeps its BVH frame.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from sma_env.skeleton import Skeleton

# BVH (Y up, facing +Z) to MuJoCo world (Z up): a +90 degree turn about X. The body then faces -Y.
BVH_TO_WORLD = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])

# The head joint of a standing person sits at about 0.87 of the stature (base of the skull);
# the head capsule fills the rest. Used to scale skeletons whose units we don't know.
HEAD_JOINT_HEIGHT = 0.87
_HEAD_FROM, _HEAD_TO, _HEAD_RADIUS = 0.035, 0.08, 0.05

# Bone classes by the name of the joint a bone ends at (first match wins), with capsule radii as
# fractions of the stature. Bones ending at eyes are inside the head and get no capsule.
_BONE_CLASSES: tuple[tuple[str, str, float], ...] = (
    ("eye", r"eye", 0.0),
    ("neck", r"head", 0.034),
    ("phalanx", r"(thumb|index|mid|ring|pinky|finger).*2$", 0.010),
    ("hand", r"(thumb|index|mid|ring|pinky|finger)", 0.018),
    ("forearm", r"(hand$|wrist)", 0.028),
    ("upper_arm", r"(forearm|elbow)", 0.034),
    ("shoulder", r"(shldr|(?<!fore)arm$|_shoulder$)", 0.045),
    ("collar", r"(collar|shoulder$)", 0.058),
    ("foot", r"toe", 0.026),
    ("shin", r"(foot$|ankle)", 0.038),
    ("thigh", r"(shin|knee|(?<!up)leg$)", 0.052),
    ("pelvis", r"(buttock|hipjoint|upleg|thigh|(^|_)hip$)", 0.064),
    ("torso", r"(abdomen|chest|spine|lowerback|neck)", 0.074),
)
_END_SITE_CLASSES: tuple[tuple[str, float], ...] = (
    (r"(foot|ankle|toe)", 0.026),
    (r"(hand|wrist|finger)", 0.018),
    (r"(thumb|index|mid|ring|pinky)", 0.010),
)
_DEFAULT_RADIUS = 0.03
_MIN_BONE = 1e-6

BODY_GROUP, GHOST_GROUP, FLOOR_GROUP = 2, 3, 0
BODY_RGBA = (0.62, 0.66, 0.74, 1.0)
SHADED_SCALE = 3  # the shaded (rgb_array) view is this many times the silhouette's size
GHOST_RGBA = (0.95, 0.45, 0.15, 0.55)


def bone_radius(child: str, parent: str) -> float:
    """Capsule radius, as a fraction of stature, of the bone from ``parent`` to ``child``."""
    for bone_class, pattern, radius in _BONE_CLASSES:
        if re.search(pattern, child, flags=re.IGNORECASE):
            # A neck joint under a neck joint (MotionBuilder's Neck -> Neck1) is neck, not torso.
            if bone_class == "torso" and re.search("neck", child, re.I) and re.search("neck", parent, re.I):
                return 0.034
            return radius
    return _DEFAULT_RADIUS


def end_site_radius(parent: str) -> float:
    """Capsule radius (fraction of stature) of the bone from joint ``parent`` to its end site."""
    for pattern, radius in _END_SITE_CLASSES:
        if re.search(pattern, parent, flags=re.IGNORECASE):
            return radius
    return 0.0  # head tops, eye tips: covered by the head capsule


def skeleton_scale(skeleton: Skeleton, stature: float) -> float:
    """Metres per skeleton unit that make the skeleton ``stature`` metres tall.

    The rest pose's head joint is placed at ``HEAD_JOINT_HEIGHT * stature`` above its lowest point
    (the soles); without a recognisable head, the rest pose's vertical extent is the stature.
    """
    points = skeleton.rest_points()
    sole = points[:, 1].min()
    try:
        head = skeleton.landmarks()["head"]
        span = (points[head, 1] - sole) / HEAD_JOINT_HEIGHT
    except ValueError:
        span = points[:, 1].max() - sole
    if not span > 0:
        raise ValueError(f"cannot scale a skeleton with no height (rest extent {span})")
    return stature / span


@dataclass(frozen=True, eq=False)
class Body:
    """A compiled MuJoCo model of a skeleton, plus what is needed to pose it.

    Attributes:
        model: the compiled ``mujoco.MjModel``.
        skeleton: the skeleton it was built from.
        scale: metres per skeleton unit.
        stature: standing height in metres.
        qpos_addresses: (J,) first qpos index of each joint's free or ball joint.
        ghost_qpos_addresses: the same for the ghost copy, or None when there is none.
        body_geoms: (G,) geom ids of the true body's capsules.
    """

    model: mujoco.MjModel
    skeleton: Skeleton
    scale: float
    stature: float
    qpos_addresses: np.ndarray
    ghost_qpos_addresses: np.ndarray | None
    body_geoms: np.ndarray

    def qpos_index(self, ghost: bool = False) -> np.ndarray:
        """(7 + 4 (J - 1),) where the entries of ``skeleton_qpos`` go in the model's qpos."""
        addresses = self.ghost_qpos_addresses if ghost else self.qpos_addresses
        if addresses is None:
            raise ValueError("this body was built without a ghost (build_body(..., ghost=True))")
        return np.concatenate([addresses[0] + np.arange(7)] + [a + np.arange(4) for a in addresses[1:]])


def build_body(
    skeleton: Skeleton,
    *,
    stature: float = 1.7,
    ghost: bool = False,
    image_size: tuple[int, int] = (128, 64),
    fovy: float = 30.0,
) -> Body:
    """Build the MuJoCo model of ``skeleton``.

    Args:
        skeleton: the joint tree; one MuJoCo body per joint.
        stature: standing height in metres.
        ghost: add a second, translucent copy (prefix ``ghost/``) for drawing an estimate.
        image_size: (height, width) of the largest image that will be rendered offscreen.
        fovy: vertical field of view of the model's camera, degrees.

    Example:
        >>> from sma_env.builtin import default_skeleton
        >>> body = build_body(default_skeleton())
        >>> body.model.nq  # free joint (7) + 17 ball joints (4 each)
        75
    """
    if not stature > 0:
        raise ValueError(f"stature must be a positive height in metres, got {stature}")
    scale = skeleton_scale(skeleton, stature)
    spec = mujoco.MjSpec()
    spec.modelname = "silhouette_body"
    # Nothing is simulated, but MuJoCo wants every moving body to have some mass and inertia.
    spec.compiler.boundmass = 1e-6
    spec.compiler.boundinertia = 1e-9
    # The offscreen framebuffer holds the largest view drawn: the shaded one (render.BodyRenderer).
    spec.visual.global_.offheight = max(480, SHADED_SCALE * int(image_size[0]))
    spec.visual.global_.offwidth = max(640, SHADED_SCALE * int(image_size[1]))
    world = spec.worldbody
    _add_floor(spec, world)
    spec.visual.headlight.diffuse = [0.45, 0.45, 0.45]
    spec.visual.headlight.ambient = [0.25, 0.25, 0.25]
    world.add_light(
        name="sun",
        pos=[0, 0, 6],
        dir=[0.3, 0.4, -1],
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
        diffuse=[0.5, 0.5, 0.5],
        castshadow=False,
    )
    world.add_camera(name="view", pos=[0, -4, 0.85], fovy=fovy)
    _add_skeleton(world, skeleton, scale, stature, prefix="", group=BODY_GROUP, rgba=BODY_RGBA)
    if ghost:
        _add_skeleton(world, skeleton, scale, stature, prefix="ghost/", group=GHOST_GROUP, rgba=GHOST_RGBA)
    model = spec.compile()
    addresses = np.array([model.joint(name).qposadr[0] for name in skeleton.names])
    ghost_addresses = np.array([model.joint("ghost/" + name).qposadr[0] for name in skeleton.names]) if ghost else None
    body_geoms = np.flatnonzero(model.geom_group == BODY_GROUP)
    return Body(model, skeleton, scale, stature, addresses, ghost_addresses, body_geoms)


def _add_floor(spec: mujoco.MjSpec, world) -> None:
    spec.add_texture(
        name="grid",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        rgb1=[0.30, 0.33, 0.36],
        rgb2=[0.22, 0.24, 0.27],
        width=256,
        height=256,
    )
    material = spec.add_material(name="floor", texrepeat=[8, 8])
    material.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "grid"
    world.add_geom(
        name="floor",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[50, 50, 0.1],
        material="floor",
        group=FLOOR_GROUP,
        contype=0,
        conaffinity=0,
    )


def _add_skeleton(world, skeleton: Skeleton, scale: float, stature: float, prefix: str, group: int, rgba) -> None:
    names = skeleton.names
    offsets = skeleton.offsets * scale
    bodies = []
    for j, name in enumerate(names):
        parent = skeleton.parents[j]
        if parent < 0:
            body = world.add_body(name=prefix + name, quat=matrix_to_quat(BVH_TO_WORLD))
            body.add_freejoint(name=prefix + name)
        else:
            body = bodies[parent].add_body(name=prefix + name, pos=offsets[j])
            body.add_joint(name=prefix + name, type=mujoco.mjtJoint.mjJNT_BALL)
        bodies.append(body)
    capsule = dict(type=mujoco.mjtGeom.mjGEOM_CAPSULE, group=group, rgba=rgba, contype=0, conaffinity=0)
    head = _head_index(skeleton)
    # Bones from the head (to eyes, to the top of the skull) are inside the head capsule.
    bones = [
        (int(skeleton.parents[j]), offsets[j], bone_radius(names[j], names[skeleton.parents[j]]))
        for j in range(1, len(names))
    ]
    bones += [
        (int(p), tip, end_site_radius(names[p])) for tip, p in zip(skeleton.end_offsets * scale, skeleton.end_parents)
    ]
    for parent, tip, radius in bones:
        if radius > 0 and np.linalg.norm(tip) > _MIN_BONE and parent != head:
            bodies[parent].add_geom(fromto=[0, 0, 0, *tip], size=[radius * stature, 0, 0], **capsule)
    if head is not None:
        up = offsets[head] / max(np.linalg.norm(offsets[head]), _MIN_BONE)
        start, end = up * _HEAD_FROM * stature, up * _HEAD_TO * stature
        bodies[head].add_geom(fromto=[*start, *end], size=[_HEAD_RADIUS * stature, 0, 0], **capsule)


def _head_index(skeleton: Skeleton) -> int | None:
    try:
        return skeleton.landmarks()["head"]
    except ValueError:
        return None


def matrix_to_quat(matrix: np.ndarray) -> np.ndarray:
    """(4,) MuJoCo quaternion (w, x, y, z) of a (3, 3) rotation matrix."""
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(matrix, dtype=np.float64).reshape(9))
    return quat


def skeleton_qpos(body: Body, root_positions: np.ndarray, local_matrices: np.ndarray) -> np.ndarray:
    """qpos entries of one skeleton copy: (T, 7 + 4 (J - 1)) from world root positions (T, 3)
    and local rotations (T, J, 3, 3) (the root's in BVH's frame, as ``PoseCodec.decode`` gives).
    Lay them at ``Body.qpos_addresses`` (or the ghost's) in the model's qpos."""
    n = len(root_positions)
    mats = np.array(local_matrices, dtype=np.float64)
    mats[:, 0] = BVH_TO_WORLD @ mats[:, 0]
    quats = Rotation.from_matrix(mats.reshape(-1, 3, 3)).as_quat(scalar_first=True).reshape(n, -1)
    return np.concatenate([root_positions, quats], axis=1)
