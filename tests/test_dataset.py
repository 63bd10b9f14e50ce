import dataclasses
import functools

import numpy as np
import pytest
from conftest import DAZ_WALK, imported_modules, needs_mocap

from sma_env.dataset import _ARRAYS, PoseDataset, build_dataset, dataset_key
from sma_env.dataset import main as dataset_main


def test_builds_frames_times_views(tmp_path):
    data = build_dataset(["walk", "squat"], 4, max_frames_per_clip=6, cache_dir=tmp_path, progress=False)
    assert len(data) == 2 * 6 * 4
    assert data.silhouettes.shape == (48, 128, 64) and data.silhouettes.dtype == np.uint8
    assert data.poses.shape == (48, 56) and data.joints_3d.shape == (48, 15, 3)
    assert data.clip_names == ("walk", "squat") and data.pose_layout[0] == "heading.cos"
    np.testing.assert_array_equal(np.bincount(data.views), [12, 12, 12, 12])
    assert (data.silhouettes > 0).sum(axis=(1, 2)).min() > 150
    # One frame seen from two azimuths: the same joint angles, headings a quarter turn apart.
    a, b = (np.flatnonzero((data.clips == 0) & (data.frames == 0) & (data.views == v))[0] for v in (0, 1))
    np.testing.assert_allclose(data.poses[a, 2:], data.poses[b, 2:])
    heading = np.arctan2(data.poses[[a, b], 1], data.poses[[a, b], 0])
    assert np.degrees(np.mod(heading[0] - heading[1], 2 * np.pi)) == pytest.approx(90.0)


def test_a_subset_keeps_each_chosen_pair_whole(tmp_path):
    data = build_dataset(["walk", "squat"], 2, max_frames_per_clip=3, cache_dir=tmp_path, progress=False)
    rows = np.array([5, 0, 9])
    part = data.subset(rows)
    assert len(part) == 3 and part.clip_names == data.clip_names and part.pose_layout == data.pose_layout
    np.testing.assert_array_equal(part.viewpoints, data.viewpoints)
    per_pair = [name for name in _ARRAYS if name != "viewpoints"]  # every field of a pair, in order
    assert {"silhouettes", "poses", "joints_3d", "joints_2d", "frames"} <= set(per_pair)
    for name in per_pair:
        np.testing.assert_array_equal(getattr(part, name), getattr(data, name)[rows], err_msg=name)
    assert len(data.subset(data.clips == 1)) == 6
    with pytest.raises(ValueError, match="boolean mask of 12 entries"):
        data.subset(np.ones(5, dtype=bool))
    with pytest.raises(ValueError, match="row indices"):
        data.subset(np.array([0.5]))
    assert len(data.subset([])) == 0  # np.asarray([]) is float64
    for rows in (3, np.array([[0, 1]])):  # one pair's arrays, or a set of sets, had passed for a set
        with pytest.raises(ValueError, match="expected a 1-D array of row indices or a boolean mask"):
            data.subset(rows)
    with pytest.raises(ValueError, match="expected one length for every per-pair array"):
        dataclasses.replace(data, poses=data.poses[:2])


def test_cache_is_keyed_by_inputs(tmp_path):
    first = build_dataset(["walk"], 2, max_frames_per_clip=3, cache_dir=tmp_path, progress=False)
    files = list(tmp_path.glob("dataset-*.npz"))
    assert len(files) == 1
    written = files[0].stat().st_mtime_ns
    again = build_dataset(["walk"], 2, max_frames_per_clip=3, cache_dir=tmp_path, progress=False)
    for name in _ARRAYS:  # every array read back as it was built
        np.testing.assert_array_equal(getattr(again, name), getattr(first, name), err_msg=name)
    assert (again.clip_names, again.pose_layout) == (first.clip_names, first.pose_layout)
    assert list(tmp_path.glob("dataset-*.npz")) == files and files[0].stat().st_mtime_ns == written  # read, not rebuilt
    assert files[0].name == f"dataset-{dataset_key(['walk'], 2, max_frames_per_clip=3)}.npz"  # named without rendering
    build_dataset(["walk"], 3, max_frames_per_clip=3, cache_dir=tmp_path, progress=False)
    build_dataset(["walk"], 2, max_frames_per_clip=3, cache_dir=tmp_path, progress=False, corruption="mild")
    assert len(list(tmp_path.glob("dataset-*.npz"))) == 3


def test_cache_key_follows_the_rendering_code(tmp_path, monkeypatch):
    """Editing a module that makes the pairs gives a new name, so no stale set is read back; editing
    only its comments or docstrings does not."""
    import sma_env.dataset as dataset

    code = tmp_path / "code"
    code.mkdir()
    (code / "render_step.py").write_text("WIDTH = 1\n")
    monkeypatch.syspath_prepend(str(code))
    monkeypatch.setattr(dataset, "RENDERING_MODULES", (*dataset.RENDERING_MODULES, "render_step"))
    build_dataset(["walk"], 1, max_frames_per_clip=3, cache_dir=tmp_path, progress=False)
    build_dataset(["walk"], 1, max_frames_per_clip=3, cache_dir=tmp_path, progress=False)
    assert len(list(tmp_path.glob("dataset-*.npz"))) == 1
    (code / "render_step.py").write_text('"""The step."""\n\nWIDTH = 1  # pixels\n')
    build_dataset(["walk"], 1, max_frames_per_clip=3, cache_dir=tmp_path, progress=False)
    assert len(list(tmp_path.glob("dataset-*.npz"))) == 1
    (code / "render_step.py").write_text("WIDTH = 2\n")
    build_dataset(["walk"], 1, max_frames_per_clip=3, cache_dir=tmp_path, progress=False)
    assert len(list(tmp_path.glob("dataset-*.npz"))) == 2


@pytest.mark.parametrize("library", ["cv2", "scipy", "mujoco"])
def test_cache_key_follows_the_libraries_that_make_the_pairs(tmp_path, monkeypatch, library):
    """OpenCV corrupts the silhouettes and SciPy makes the rotations: another version of either
    could draw other pairs, as another MuJoCo could."""
    import importlib

    build_dataset(["walk"], 1, max_frames_per_clip=3, cache_dir=tmp_path, progress=False)
    monkeypatch.setattr(importlib.import_module(library), "__version__", "0.0.0-other")
    build_dataset(["walk"], 1, max_frames_per_clip=3, cache_dir=tmp_path, progress=False)
    assert len(list(tmp_path.glob("dataset-*.npz"))) == 2


def test_cache_key_follows_numpy_simd_loops(monkeypatch):
    """NumPy's AVX-512 loops of exp and log round otherwise than its AVX2 ones, which moves the
    built-in clips and the pairs' last bits: a set made with other loops is not this one."""
    from sma_env import dataset

    key = dataset_key(["walk"], 1, max_frames_per_clip=3)
    monkeypatch.setattr(dataset, "numpy_simd", lambda: "X86_V3 X86_V4 AVX512_ICL-other")
    assert dataset_key(["walk"], 1, max_frames_per_clip=3) != key


@functools.cache  # two tests ask for the same process; each start imports torch afresh
def _in_a_fresh_process(numpy_first: bool, **environment) -> dict:
    """In a new interpreter that imports sma_env before NumPy (or after), with
    ``sma_env.CPU_LIMITS``' variables unset but as given: NumPy's SIMD loops (``numpy_simd``),
    torch's kernels, the variables as the process ends up with them, and its stderr."""
    import json
    import os
    import subprocess
    import sys

    import sma_env

    env = {k: v for k, v in os.environ.items() if k not in sma_env.CPU_LIMITS and k != "NPY_ENABLE_CPU_FEATURES"}
    first = "import numpy, sma_env" if numpy_first else "import sma_env, numpy"
    script = (
        f"{first}\nimport json, os, torch\nfrom sma_env.dataset import numpy_simd\n"
        "print(json.dumps({'loops': numpy_simd().split(), 'kernels': torch.backends.cpu.get_cpu_capability(), "
        "'set': {name: os.environ.get(name) for name in sma_env.CPU_LIMITS}}))"
    )
    result = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, env=env | environment, timeout=120
    )
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout) | {"stderr": result.stderr}


def test_import_sma_env_keeps_numpy_and_torch_to_their_avx2_code():
    """Imported before NumPy, sma_env sets NumPy's limit (and torch's, on an AVX-512 machine), so
    NumPy runs only the AVX2 loops every machine with AVX2 runs and torch no kernels wider."""
    import sma_env

    limited = _in_a_fresh_process(numpy_first=False)
    limit = sma_env.CPU_LIMITS["NPY_DISABLE_CPU_FEATURES"]
    assert limited["set"]["NPY_DISABLE_CPU_FEATURES"] == limit
    assert not set(limited["loops"]) & set(limit.split()), limited["loops"]
    assert not limited["kernels"].startswith("AVX512"), limited["kernels"]
    if sma_env._has_avx512():
        assert limited["set"]["ATEN_CPU_CAPABILITY"] == "avx2"


def test_the_cpu_limits_leave_what_the_user_set():
    """A variable the user set is kept ("" gives every loop the CPU has, as importing NumPy first
    does); with NPY_ENABLE_CPU_FEATURES set the disable variable is not (NumPy refuses both); and a
    NumPy imported before sma_env is left as it is, with a warning where the CPU has AVX-512."""
    import sma_env

    limited = _in_a_fresh_process(numpy_first=False)
    kept = _in_a_fresh_process(numpy_first=False, NPY_DISABLE_CPU_FEATURES="X86_V4")
    assert kept["set"]["NPY_DISABLE_CPU_FEATURES"] == "X86_V4"
    every = _in_a_fresh_process(numpy_first=False, NPY_DISABLE_CPU_FEATURES="")
    first = _in_a_fresh_process(numpy_first=True)
    assert first["set"]["NPY_DISABLE_CPU_FEATURES"] is None
    assert set(every["loops"]) == set(first["loops"]) >= set(limited["loops"])
    assert ("numpy was imported before sma_env" in first["stderr"]) == sma_env._has_avx512()
    enabled = _in_a_fresh_process(numpy_first=False, NPY_ENABLE_CPU_FEATURES="X86_V3")
    assert enabled["set"]["NPY_DISABLE_CPU_FEATURES"] is None


def test_the_packages_import_sma_env_first():
    """sma_model and trackers import sma_env before anything else, so that its CPU limits come
    before NumPy and torch are imported (``python -m trackers.compare`` runs this first)."""
    import ast
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    for package in ("sma_model", "trackers"):
        tree = ast.parse((root / package / "__init__.py").read_text())
        first = next(node for node in tree.body if isinstance(node, ast.Import | ast.ImportFrom))
        assert isinstance(first, ast.Import) and first.names[0].name == "sma_env", package


def test_every_module_the_scene_draws_with_is_in_the_cache_key():
    """A cached set is keyed on the source of what draws it: each sma_env module that
    sma_env.scene imports, directly or not, is in RENDERING_MODULES, but for the value checks and
    the Clip type (a clip's contents enter the key). The env, which plays and scores, is not."""
    import sma_env.dataset as dataset

    drawing = imported_modules("sma_env.scene", ("sma_env",)) - {"sma_env.checks", "sma_env.clip"}
    assert drawing <= set(dataset.RENDERING_MODULES), sorted(drawing - set(dataset.RENDERING_MODULES))
    assert "sma_env.env" not in dataset.RENDERING_MODULES


def test_corrupted_cache_file_is_a_clear_error(tmp_path):
    path = tmp_path / "broken.npz"
    path.write_bytes(b"not a zip file")
    with pytest.raises(ValueError, match="broken.npz: not a readable PoseDataset"):
        PoseDataset.load(path)
    # a truncated file, an empty one (BadZipFile and EOFError before) and one whose arrays disagree
    settings = {"clips": ["walk"], "viewpoints": 2, "max_frames_per_clip": 3, "progress": False, "cache_dir": tmp_path}
    data = build_dataset(**settings)
    (cached,) = tmp_path.glob("dataset-*.npz")
    whole = cached.read_bytes()
    for damaged in (whole[: len(whole) // 2], b""):
        cached.write_bytes(damaged)
        with pytest.raises(ValueError, match=f"{cached.name}: not a readable PoseDataset file"):
            build_dataset(**settings)
    cached.write_bytes(whole)
    with np.load(cached) as stored:
        arrays = dict(stored)
    arrays["poses"] = arrays["poses"][:2]
    np.savez(cached, **arrays)
    with pytest.raises(ValueError, match="not a readable PoseDataset file .*one length for every per-pair array"):
        build_dataset(**settings)
    assert len(data) == 6
    (tmp_path / "a file").write_text("")
    with pytest.raises(ValueError, match="expected cache_dir to be a folder, got the file"):
        build_dataset(**{**settings, "cache_dir": tmp_path / "a file"})


def test_bad_selection_raises():
    with pytest.raises(ValueError, match="frame_step must be a positive"):
        build_dataset(["walk"], 2, frame_step=0, cache_dir="", progress=False)
    with pytest.raises(ValueError, match="max_frames_per_clip must be a positive whole number or None"):
        build_dataset(["walk"], 2, max_frames_per_clip=0, cache_dir="", progress=False)
    for step in (1.5, float("nan")):
        with pytest.raises(ValueError, match="frame_step must be a positive whole number"):
            build_dataset(["walk"], 2, frame_step=step, cache_dir="", progress=False)
    with pytest.raises(ValueError, match="max_frames_per_clip must be a positive whole number"):
        build_dataset(["walk"], 2, max_frames_per_clip=2.5, cache_dir="", progress=False)
    with pytest.raises(TypeError, match="whole-number seed or None"):
        build_dataset(["walk"], 2, rng=np.random.default_rng(1), cache_dir="", progress=False)


def test_unseeded_corruption_is_never_cached(tmp_path):
    options = {"max_frames_per_clip": 3, "cache_dir": tmp_path, "progress": False, "corruption": "moderate"}
    first = build_dataset(["walk"], 1, rng=None, **options)
    second = build_dataset(["walk"], 1, rng=None, **options)
    assert not list(tmp_path.glob("dataset-*.npz"))
    assert not np.array_equal(first.silhouettes, second.silhouettes)
    seeded = build_dataset(["walk"], 1, rng=np.int64(4), **options)
    np.testing.assert_array_equal(build_dataset(["walk"], 1, rng=4, **options).silhouettes, seeded.silhouettes)
    assert len(list(tmp_path.glob("dataset-*.npz"))) == 1  # np.int64(4) and 4: one seed, one file


@needs_mocap
def test_from_a_cmu_file(tmp_path):
    data = build_dataset([str(DAZ_WALK)], 2, frame_step=20, cache_dir="", progress=False)
    assert data.poses.shape[1] == 2 + 3 * 43 and len(data) == 2 * 4


def test_the_fast_renderer_builds_its_own_cached_set(tmp_path):
    reference = build_dataset(["walk"], 2, max_frames_per_clip=4, cache_dir=tmp_path, progress=False)
    fast = build_dataset(["walk"], 2, max_frames_per_clip=4, cache_dir=tmp_path, progress=False, renderer="fast")
    assert len(list(tmp_path.glob("dataset-*.npz"))) == 2  # the renderer is part of the key
    np.testing.assert_array_equal(fast.poses, reference.poses)
    a, b = fast.silhouettes > 0, reference.silhouettes > 0
    assert ((a & b).sum(axis=(1, 2)) / (a | b).sum(axis=(1, 2))).min() > 0.97


def test_the_command_line_takes_a_renderer(tmp_path, capsys):
    summary = dataset_main(
        ["walk", "--views", "2", "--frames-per-clip", "3", "--renderer", "fast"] + ["--cache-dir", str(tmp_path)]
    )
    assert summary["pairs"] == 6 and summary["renderer"] == "fast"
    with pytest.raises(SystemExit):
        dataset_main(["walk", "--renderer", "opengl"])
    assert "invalid choice: 'opengl'" in capsys.readouterr().err
    (tmp_path / "a file").write_text("")
    for argv, message in [
        (["--cache-dir", str(tmp_path / "a file")], "is a file, not a folder"),
        (["--views", "0"], "argument --views: expected a whole number of at least 1"),
    ]:
        with pytest.raises(SystemExit):
            dataset_main(["walk", *argv])
        assert message in capsys.readouterr().err
    moderate = dataset_main(["walk", "--views", "1", "--frames-per-clip", "2", "--corruption", "0.5"]
                            + ["--cache-dir", str(tmp_path)])  # fmt: skip
    assert moderate["pairs"] == 2
