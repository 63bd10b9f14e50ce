"""Shared fixtures: the CMU clips in ../shared/mocap beside the repository."""

import os

# Small linear algebra on two shared cores: OpenBLAS' threads make SVDs and eigendecompositions
# 10-100 times slower here (set before numpy is first imported by a test module).
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")  # the same for torch's small CPU models
# What sma_env defaults, for the test modules that import mujoco before sma_env (run alone).
os.environ.setdefault("MUJOCO_GL", "egl")

from pathlib import Path  # noqa: E402

import pytest  # noqa: E402

import sma_env  # noqa: E402, F401  (before any test module imports NumPy: sma_env limits its SIMD loops)

MOCAP = Path(__file__).resolve().parents[1].parent / "shared" / "mocap"
MOCAP_FILES = sorted(MOCAP.glob("*.bvh"))
DAZ_WALK = MOCAP / "cmu_07_01_walk.bvh"
MB_JUMPS = MOCAP / "cmu_01_01_forward_jumps_turn_around.bvh"

needs_mocap = pytest.mark.skipif(not MOCAP_FILES, reason=f"no CMU clips at {MOCAP}")


def two_joint_skeleton(**change):
    """A root and a knee one unit below it, ZXY orders: the smallest skeleton, with fields to change."""
    from sma_env import Skeleton

    fields = dict(
        names=("root", "knee"),
        parents=[-1, 0],
        offsets=[[0, 0, 0], [0, -1, 0]],
        rotation_orders=("ZXY", "ZXY"),
        end_offsets=[[0, -1, 0]],
        end_parents=[1],
    )
    fields.update(change)
    return Skeleton(**fields)


@pytest.fixture
def other_skeleton_bvh(tmp_path):
    """A BVH file of another skeleton than the built-in clips' (the built-in walk with its chest
    named otherwise), for the errors that mixing skeletons gives, without the CMU clips."""
    from sma_env.builtin import make_clip
    from sma_env.bvh import save_bvh

    path = tmp_path / "renamed_walk.bvh"
    save_bvh(make_clip("walk", duration=1.0, rng=0), path)
    path.write_text(path.read_text().replace("JOINT chest", "JOINT upper_chest"))
    return path


def imported_modules(name: str, packages: tuple[str, ...], found: set[str] | None = None) -> set[str]:
    """Module ``name`` and every module of ``packages`` that it imports, directly or not, read off
    their source: ``import a.b``, ``from a.b import c`` (``a.b``, and ``a.b.c`` where that is a
    module), relative imports, imports inside functions, and a name a package re-exports followed to
    the module that defines it (``from sma_model import RidgeRegressor`` counts ``sma_model.ridge``).
    A package's top level itself is not followed (it imports everything it offers)."""
    import ast
    import importlib
    import importlib.util

    def is_module(module: str) -> bool:
        try:
            return importlib.util.find_spec(module) is not None
        except ModuleNotFoundError:  # a name inside a module: from sma_env.checks import is_whole
            return False

    found = set() if found is None else found
    found.add(name)
    spec = importlib.util.find_spec(name)
    package = name if spec.submodule_search_locations is not None else name.rpartition(".")[0]
    for node in ast.walk(ast.parse(Path(spec.origin).read_text())):
        if isinstance(node, ast.ImportFrom):
            base = importlib.util.resolve_name("." * node.level + (node.module or ""), package)
            names = [base]
            for alias in node.names:
                if is_module(f"{base}.{alias.name}"):
                    names.append(f"{base}.{alias.name}")
                elif base.split(".")[0] in packages:  # a name: where it is defined
                    names.append(getattr(getattr(importlib.import_module(base), alias.name, None), "__module__", ""))
        elif isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        else:
            continue
        for module in names:
            followed = "." in module and module.split(".")[0] in packages and module not in found
            if followed and is_module(module):
                imported_modules(module, packages, found)
    return found
