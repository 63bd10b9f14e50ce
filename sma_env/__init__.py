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

``import sma_env`` defaults ``MUJOCO_GL`` to ``egl`` (offscreen) and the variables of
``CPU_LIMITS``, and registers the env.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

# Same seed, same output on every machine with AVX2. NumPy and torch pick their SIMD code by the
# CPU they find, and on an AVX-512 machine it rounds otherwise in the last bits: NumPy's AVX-512
# loops of exp, log, log1p, expm1 and arctan (the built-in clips and training's float64
# arithmetic), and torch's kernels on the CMU kit's larger matrices. EM carries such a difference
# into another kit and every figure after it. Kept to their AVX2 code, an AVX-512 machine computes
# an AVX2 machine's figures (docs/trackers.md, "NumPy's SIMD loops"). Each takes effect only
# before its library is first imported; set a variable yourself to choose otherwise ("" for
# NPY_DISABLE_CPU_FEATURES gives back every loop the CPU has). The reports name what is in use.
CPU_LIMITS = {
    "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",  # NumPy's dispatch targets above AVX2
    "ATEN_CPU_CAPABILITY": "avx2",  # torch's own kernels
    "MKL_ENABLE_INSTRUCTIONS": "AVX2",  # the MKL and oneDNN that torch's CPU build calls
    "ONEDNN_MAX_CPU_ISA": "AVX2",
}


def _has_avx512() -> bool:
    """Whether Linux lists AVX-512 among the CPU's flags (False where it cannot say)."""
    try:
        with open("/proc/cpuinfo") as cpuinfo:
            return any(line.startswith("flags") and "avx512f" in line.split() for line in cpuinfo)
    except OSError:
        return False


# NumPy ignores targets the CPU lacks; torch's are asked for only where they are a limit, not a
# request for instructions the CPU may not have.
_avx512 = _has_avx512()
for _name, _value in CPU_LIMITS.items():
    if _name == "NPY_DISABLE_CPU_FEATURES" or _avx512:
        os.environ.setdefault(_name, _value)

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
    "CPU_LIMITS",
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
