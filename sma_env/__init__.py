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
- Tools: ``preview``, ``bench``, ``ambiguity`` (the depth mirror), ``framing`` (silhouettes the
  image's edge cuts) and ``dataset`` are command lines, ``cli`` their argument types, ``checks``
  the argument checks every package shares.

``import sma_env`` defaults ``MUJOCO_GL`` to ``egl`` (offscreen) and the variables of
``CPU_LIMITS``, and registers the env.
"""

import os
import platform
import sys
import warnings
from types import MappingProxyType

os.environ.setdefault("MUJOCO_GL", "egl")

# Same seed, same output on every x86 machine with AVX2 (Linux, for torch). NumPy and torch pick
# their SIMD code by the CPU they find, and on an AVX-512 machine it rounds otherwise in the last
# bits: NumPy's AVX-512 loops of exp, log, log1p, expm1 and arctan (the built-in clips and
# training's float64 arithmetic), and torch's kernels on the CMU kit's larger matrices. EM carries
# such a difference into another kit and every figure after it. Kept to their AVX2 code, an
# AVX-512 machine computes an AVX2 machine's figures (docs/trackers.md, "NumPy's SIMD loops").
# Each takes effect only before its library is first imported, so none is set for a library
# already imported (a warning says so where the CPU has AVX-512), and none the user has set.
CPU_LIMITS = MappingProxyType(
    {
        "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",  # NumPy 2.4's targets above AVX2
        "ATEN_CPU_CAPABILITY": "avx2",  # torch's own kernels
        "MKL_ENABLE_INSTRUCTIONS": "AVX2",  # the MKL and oneDNN that torch's CPU build calls
        "ONEDNN_MAX_CPU_ISA": "AVX2",
    }
)
_LIBRARIES = {  # the library each variable limits, which reads it when first imported
    "NPY_DISABLE_CPU_FEATURES": "numpy",
    "ATEN_CPU_CAPABILITY": "torch",
    "MKL_ENABLE_INSTRUCTIONS": "torch",
    "ONEDNN_MAX_CPU_ISA": "torch",
}


def _has_avx512() -> bool:
    """Whether Linux lists AVX-512 among the CPU's flags (False where it cannot say)."""
    try:
        with open("/proc/cpuinfo") as cpuinfo:
            return any(line.startswith("flags") and "avx512f" in line.split() for line in cpuinfo)
    except OSError:
        return False


def _limit_cpu_code() -> None:
    """Set ``CPU_LIMITS``' variables where they apply: NumPy's on x86 unless the user enables
    features (NumPy refuses both variables at once); ``ATEN_CPU_CAPABILITY`` only where the CPU has
    AVX-512 (torch does not check that the CPU has what it names); MKL's and oneDNN's, caps, on x86."""
    if platform.machine().lower() not in ("x86_64", "amd64"):
        return
    avx512 = _has_avx512()
    for name, value in CPU_LIMITS.items():
        library = _LIBRARIES[name]
        if name in os.environ or (name == "ATEN_CPU_CAPABILITY" and not avx512):
            continue
        if name == "NPY_DISABLE_CPU_FEATURES" and "NPY_ENABLE_CPU_FEATURES" in os.environ:
            continue
        if library in sys.modules:
            if avx512:
                warnings.warn(
                    f"{library} was imported before sma_env, so it keeps its AVX-512 code and figures may differ "
                    f"from an AVX2 machine's in the last bits: import sma_env first, or set {name}",
                    stacklevel=3,
                )
            continue
        os.environ[name] = value


_limit_cpu_code()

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
