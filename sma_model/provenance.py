"""What a measurement ran on: the project's code, the packages that compute the figures, the CPU
and the thread counts.

``trackers.compare`` puts this in its report and ``sma_model.benchmark`` in its JSON line, so
that a figure can be traced to the machine and the library versions that gave it. On one machine
with one set of packages every figure reproduces to the last digit, but arithmetic is not the
same on every CPU. NumPy picks its SIMD loops by the CPU it finds, and its AVX-512 loops of exp,
log and the like round differently from its AVX2 ones, and torch's AVX-512 kernels from its AVX2
ones: that made an AVX-512 machine train other kits than an AVX2 machine from the same code and
seed, until ``import sma_env`` kept both to their AVX2 code (``sma_env.CPU_LIMITS``), with which
the AVX-512 machine computes the AVX2 machine's figures to every digit reported. NumPy's
OpenBLAS picks its kernels by the CPU too: on a SkylakeX machine forcing its Haswell kernels
(``OPENBLAS_CORETYPE=Haswell``) moves the hypotheses of a small SMA fitted with the same seed by
up to 2e-4 (their mean size is 0.65). EM carries such differences on to another model
(docs/trackers.md, "Kits: what the trackers learn, cached"), so the header names both. The
project's own code is named by a digest of its syntax (``code_digest``), so that two reports can
be told apart when the code that wrote them differs, whatever the git history says.
"""

from __future__ import annotations

import hashlib
import os
import platform
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import torch
from threadpoolctl import threadpool_info

from sma_env.dataset import code_of, numpy_simd

# The distributions whose code computes the figures (rendering, features, learning, filtering).
PACKAGES = ("numpy", "scipy", "torch", "mujoco", "opencv-python-headless", "gymnasium", "filterpy")
PROJECT_PACKAGES = ("sma_env", "sma_model", "trackers")  # this distribution's, digested by code_digest
ROOT = Path(__file__).resolve().parent.parent


def code_digest(root: Path = ROOT) -> str:
    """Twelve hex digits of a SHA-256 over every module of ``PROJECT_PACKAGES`` below ``root``: its
    path and its syntax tree without docstrings (``sma_env.dataset.code_of``), so that a change to
    what any module computes changes it and a change to a comment, a docstring or the layout does
    not. About a second on this project's machine.

    Example:
        >>> code_digest() == code_digest()
        True
    """
    digest = hashlib.sha256()
    for package in PROJECT_PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            digest.update(path.relative_to(root).as_posix().encode())
            digest.update(code_of(path.read_text(encoding="utf-8")))
    return digest.hexdigest()[:12]


def cpu_model() -> str:
    """The CPU's model name as the system reports it (``/proc/cpuinfo`` on Linux), or
    ``platform.processor()`` where there is none."""
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.is_file():
        for line in cpuinfo.read_text(errors="replace").splitlines():
            if line.startswith("model name") and ":" in line:
                return line.split(":", 1)[1].strip()
    return platform.processor() or platform.machine()


def package_versions() -> dict[str, str | None]:
    """Each of ``PACKAGES``' installed version, None where it is missing."""
    versions = {}
    for name in PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return versions


def environment() -> dict[str, Any]:
    """The project's ``code_digest``, the Python, each of ``PACKAGES``' installed version (None
    if missing), the CPU, its cores, torch's CPU capability (the widest instruction set its
    kernels use) and thread count, NumPy's SIMD loops (``sma_env.dataset.numpy_simd``) and its
    BLAS with the CPU kernels it chose.

    Example:
        >>> import numpy as np
        >>> environment()["packages"]["numpy"] == np.__version__
        True
    """
    versions = package_versions()
    # NumPy's own BLAS: below numpy/ or beside it in numpy.libs/, hence a prefix of the path. Both
    # paths resolved, since the library's is real and NumPy's may run through a linked venv.
    numpy_dir = str(Path(np.__file__).resolve().parent)
    blas = [
        f"{lib['internal_api']} {lib['version']}, {lib.get('architecture') or 'unreported'} kernels"
        for lib in threadpool_info()
        if lib["user_api"] == "blas" and str(Path(lib["filepath"]).resolve()).startswith(numpy_dir)
    ]
    return {
        "code": code_digest(),
        "python": platform.python_version(),
        "packages": versions,
        "cpu": cpu_model(),
        "cores": os.cpu_count(),
        "torch_cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "torch_threads": torch.get_num_threads(),
        "numpy_simd": numpy_simd(),
        "numpy_blas": blas[0] if blas else "not found",
    }


def describe(env: dict[str, Any]) -> str:
    """One line of ``environment()`` for a report's header."""
    packages = env["packages"]
    return (
        f"{env['cpu']} ({env['cores']} cores; torch kernels {env['torch_cpu_capability']}), Python {env['python']}, "
        f"torch {packages['torch']}, NumPy {packages['numpy']} (SIMD {env.get('numpy_simd', 'unrecorded')}; "
        f"{env['numpy_blas']}), MuJoCo {packages['mujoco']}, "
        f"OpenCV {packages['opencv-python-headless']}; project code {env.get('code', 'unrecorded')}"
    )
