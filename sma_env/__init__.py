"""sma_env: a Gymnasium environment of silhouettes of motion-capture clips, and its scores.

How the pieces connect:

- ``skeleton`` and ``clip`` hold motion as values: a ``Skeleton`` (joint tree, rest offsets,
  Euler orders, vectorised forward kinematics) and an immutable ``Clip`` of per-frame root
  positions and joint rotations. ``bvh.load_bvh`` reads files into clips; ``builtin`` makes
  seeded procedural clips (walk, run, jump, ...) on the 18-joint default humanoid of ``humanoid``.
- ``body`` builds a MuJoCo model of any skeleton with ``mujoco.MjSpec`` (capsules on the bones,
  a free root, ball joints), scaled to a stature; ``camera`` places a pinhole camera around it;
  ``render`` draws silhouettes by segmentation rendering and shaded views with a ghost;
  ``fast_render`` draws batches of silhouettes of the same capsules without GL (``renderer="fast"``).
- ``pose`` defines the pose vector (heading relative to the camera as cos/sin, then Euler
  angles) that the agent estimates; ``metrics`` scores estimates; ``corruption`` damages
  silhouettes as bad segmentation would.
- ``specs`` turns what a user names (clips, folders, built-in names, viewpoints) into clips and
  viewpoints; ``scene.Scene`` holds the body, cameras and renderers and draws what a camera
  sees of a clip; ``env.SilhouettePoseEnv`` plays episodes on it and scores them, as
  ``sma_env/SilhouettePose-v0``;
  ``dataset`` builds (pose, silhouette, viewpoint) training sets with an on-disk cache;
  ``preview``, ``bench`` and ``ambiguity`` (how close the front-for-back mirror of each frame
  comes to it) are the command-line tools, and ``cli`` holds the argument types they share;
  ``checks`` holds the type predicates every package's argument checks use, and the check of
  an ``rng`` argument.

``import sma_env`` defaults ``MUJOCO_GL`` to ``egl`` (offscreen) and registers the env.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from gymnasium.envs.registration import register  # noqa: E402

from sma_env.builtin import BUILTIN_NAMES, builtin_clip, builtin_clips, default_skeleton  # noqa: E402
from sma_env.bvh import load_bvh, save_bvh  # noqa: E402
from sma_env.camera import CameraConfig, Viewpoint, ring_viewpoints, sphere_viewpoints  # noqa: E402
from sma_env.clip import Clip  # noqa: E402
from sma_env.corruption import Corruption  # noqa: E402
from sma_env.env import SilhouettePoseEnv  # noqa: E402
from sma_env.pose import PoseCodec  # noqa: E402
from sma_env.skeleton import LANDMARKS, Skeleton  # noqa: E402

ENV_ID = "sma_env/SilhouettePose-v0"

register(id=ENV_ID, entry_point="sma_env.env:SilhouettePoseEnv")

__all__ = [
    "BUILTIN_NAMES",
    "CameraConfig",
    "Clip",
    "Corruption",
    "ENV_ID",
    "LANDMARKS",
    "PoseCodec",
    "SilhouettePoseEnv",
    "Skeleton",
    "Viewpoint",
    "builtin_clip",
    "builtin_clips",
    "default_skeleton",
    "load_bvh",
    "save_bvh",
    "ring_viewpoints",
    "sphere_viewpoints",
]
