"""sma_env: a Gymnasium environment of silhouettes of motion-capture clips, and its scores.

How the pieces connect:

- Motion as values: ``skeleton`` (joint tree, vectorised forward kinematics) and ``clip``;
  ``bvh.load_bvh`` reads files, ``builtin`` makes seeded clips on the humanoid of ``humanoid``.
- Drawing: ``body`` builds a MuJoCo body of any skeleton with ``mujoco.MjSpec``, ``camera``
  places a pinhole camera, ``render`` draws silhouettes by segmentation rendering (``fast_render``
  the same capsules without GL), and ``scene.Scene`` holds them all for a set of clips.
- Scoring: ``pose`` defines the pose vector the agent estimates (heading relative to the camera
  as cos/sin, then Euler angles), ``metrics`` scores it, ``corruption`` damages silhouettes.
- ``env.SilhouettePoseEnv`` (``sma_env/SilhouettePose-v0``) plays episodes and scores them;
  ``specs`` resolves the clips and viewpoints a user names; ``dataset`` builds cached training sets.
- Tools: ``preview``, ``bench``, ``ambiguity`` (the depth mirror) and ``dataset`` are command lines, ``cli``
  their argument types, ``checks`` the argument checks every package shares.

``import sma_env`` defaults ``MUJOCO_GL`` to ``egl`` (offscreen) and ``NPY_DISABLE_CPU_FEATURES``
to ``NUMPY_SIMD_LIMIT``, and registers the env.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

# NumPy picks its SIMD loops by the CPU it finds, and its AVX-512 loops of exp, log, log1p, expm1
# and arctan round differently from its AVX2 ones in the last bits: the built-in clips, the
# features and EM differ, and EM carries the difference into another kit and other figures. Kept to
# its AVX2 loops, every machine with AVX2 computes the same figures (a machine without AVX-512
# runs those loops anyway). It takes effect only before NumPy is first imported; set
# NPY_DISABLE_CPU_FEATURES yourself (to "" for every loop the CPU has) to choose otherwise.
# ``sma_env.dataset.numpy_simd`` says which loops are in use, and the reports print it.
NUMPY_SIMD_LIMIT = "X86_V4 AVX512_ICL AVX512_SPR"  # NumPy's dispatch targets above AVX2 (X86_V3)
os.environ.setdefault("NPY_DISABLE_CPU_FEATURES", NUMPY_SIMD_LIMIT)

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
    "NUMPY_SIMD_LIMIT",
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
