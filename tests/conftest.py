"""Shared fixtures: the CMU clips in ../shared/mocap beside the repository."""

from pathlib import Path

import pytest

MOCAP = Path(__file__).resolve().parents[1].parent / "shared" / "mocap"
MOCAP_FILES = sorted(MOCAP.glob("*.bvh"))
DAZ_WALK = MOCAP / "cmu_07_01_walk.bvh"
MB_JUMPS = MOCAP / "cmu_01_01_forward_jumps_turn_around.bvh"

needs_mocap = pytest.mark.skipif(not MOCAP_FILES, reason=f"no CMU clips at {MOCAP}")
