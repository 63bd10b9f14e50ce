"""The command-line tools run end to end (their figures are benchmarks, not asserted here)."""

import json
from pathlib import Path

import cv2
import pytest
from conftest import DAZ_WALK, needs_mocap

from sma_env import bench, preview


def test_preview_writes_a_contact_sheet(tmp_path, capsys):
    out = tmp_path / "sheet.png"
    summary = preview.main(["walk", "--out", str(out), "--views", "2", "--frames", "3"])
    image = cv2.imread(str(out))
    assert image is not None and image.shape[:2] == tuple(summary["size"])
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["clip"] == "walk"
    # Three rows (two viewpoints and the shaded row), each with some white silhouette or body.
    assert (image > 200).any(axis=2).sum() > 1000


@needs_mocap
def test_preview_of_a_cmu_file(tmp_path):
    summary = preview.main([str(DAZ_WALK), "--out", str(tmp_path / "cmu.png"), "--views", "1", "--frames", "2"])
    assert summary["clip"] == "cmu_07_01_walk"


def test_bench_ends_with_its_json_figures(capsys):
    figures = bench.main(["--steps", "5", "--rounds", "1"])
    last = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert last == figures
    for key in ("env_steps_per_s", "kinematics_ms", "render_ms", "rest_ms", "bare_renderer_ms", "env_over_bare"):
        assert last[key] > 0


def test_preview_usage_errors_and_a_numeric_corruption(tmp_path, capsys):
    for argv, message in [
        (["--out", str(tmp_path / "sheet")], "expected a .png or .jpg file name"),
        (["moonwalk", "--out", str(tmp_path / "sheet.png")], "built-in clip name"),
        (["--corruption", "bogus", "--out", str(tmp_path / "sheet.png")], "unknown corruption level"),
    ]:
        with pytest.raises(SystemExit):
            preview.main(argv)
        assert message in capsys.readouterr().err
    summary = preview.main(["--corruption", "0.5", "--views", "1", "--frames", "2", "--out", str(tmp_path / "c.png")])
    assert (tmp_path / "c.png").stat().st_size > 0 and summary["clip"] == "walk"


@pytest.mark.parametrize("command", ["sma_model.train", "trackers.compare", "trackers.mirror", "trackers.bench"])
def test_a_cache_folder_that_is_a_file_is_a_usage_error(command, tmp_path, capsys):
    import importlib

    (tmp_path / "a file").write_text("")
    with pytest.raises(SystemExit) as exit_status:
        importlib.import_module(command).main(["--cache-dir", str(tmp_path / "a file")])
    assert exit_status.value.code == 2
    assert "argument --cache-dir: " + str(tmp_path / "a file") + " is a file, not a folder" in capsys.readouterr().err


@pytest.mark.parametrize(
    "command, argv, message",
    [
        ("sma_env.ambiguity", ["moonwalk"], "error: clips: expected a Clip, a .bvh path"),
        ("sma_env.ambiguity", ["--frame-rate", "0"], "argument --frame-rate: expected a finite number above 0, got 0"),
        ("sma_env.bench", ["--clip", "no/such.bvh"], "error: --clip: no such file: no/such.bvh"),
        ("sma_env.bench", ["--renderers", "--seconds", "nan"], "--seconds: expected a finite number of at least 0"),
        ("sma_env.bench", ["--renderers", "--clips", "walk", "moonwalk"], "error: --clips: expected a Clip"),
        ("sma_env.bench", ["--batch-sizes", "8"], "error: --batch-sizes applies only with --renderers"),
        ("sma_env.bench", ["--frame-rate", "60"], "error: --frame-rate applies only with --renderers"),
        ("sma_env.bench", ["--renderers", "--steps", "10"], "error: --steps applies only without --renderers"),
        ("sma_env.dataset", ["no/such/folder"], "error: clips: no such file or folder: no/such/folder"),
        ("sma_env.framing", ["moonwalk"], "error: clips: expected a Clip, a .bvh path"),
        ("sma_env.dataset", ["walk", "--corruption", "bogus"], "error: --corruption: unknown corruption level"),
        ("sma_env.preview", ["--corruption", "bogus"], "error: --corruption: unknown corruption level"),
        ("trackers.bench", ["--frames", "1"], "expected --frames of at least 2, got 1"),
        ("trackers.bench", ["--mocap", "no/such"], "--mocap: expected a folder holding cmu_07_01_walk.bvh"),
        ("sma_model.benchmark", ["--seen-fraction", "1.5"], "error: --seen-fraction: expected a fraction strictly"),
        ("sma_model.train", ["moonwalk"], "error: clips: expected a Clip, a .bvh path"),
        ("sma_model.train", ["walk", "--test-clips", "no/such.bvh"], "error: --test-clips: no such file: no/such.bvh"),
    ],
)
def test_bad_input_to_a_command_is_a_usage_error_that_names_the_option(command, argv, message, capsys):
    import importlib

    with pytest.raises(SystemExit) as exit_status:
        importlib.import_module(command).main(argv)
    assert exit_status.value.code == 2 and message in capsys.readouterr().err


def test_output_paths_below_a_file_are_usage_errors(tmp_path, capsys):
    import importlib

    (tmp_path / "a file").write_text("")
    below = str(tmp_path / "a file" / "out")
    for command, argv in [
        ("sma_env.preview", ["--out", below + ".png"]),
        ("sma_model.mfa", ["--out", below]),
        ("sma_model.train", ["--out", below + ".npz"]),
        ("trackers.across_kits", ["a", "b", "--out", below + ".md"]),
    ]:
        with pytest.raises(SystemExit) as exit_status:
            importlib.import_module(command).main(argv)
        assert exit_status.value.code == 2
        assert f"{tmp_path / 'a file'} is a file, not a folder" in capsys.readouterr().err, command


def test_training_clips_that_name_one_clip_twice_are_a_usage_error(tmp_path, capsys):
    import importlib

    from sma_env.builtin import builtin_clip
    from sma_env.bvh import save_bvh

    (tmp_path / "clips").mkdir()
    save_bvh(builtin_clip("walk"), tmp_path / "clips" / "walk.bvh")
    save_bvh(builtin_clip("run"), tmp_path / "clips" / "run.bvh")
    twice = str((tmp_path / "clips" / "walk.bvh").resolve())
    by_folder = [str(tmp_path / "clips"), str(tmp_path / "clips" / ".." / "clips" / "walk.bvh")]
    training = "--train-clips: the training clips"
    for command, argv, named, where in [
        ("trackers.compare", ["--train-clips", "walk", "run", "walk"], "builtin:walk", training),
        ("trackers.compare", ["--train-clips", *by_folder], twice, training),  # a folder and a file in it
        ("trackers.held_out", ["--train-clips", *by_folder], twice, training),
        ("trackers.mirror", ["--train-clips", "run", "run", "--clips", "walk"], "builtin:run", training),
        ("sma_model.train", by_folder, twice, "clips: the training clips"),
        ("sma_model.train", ["run", "--test-clips", "walk", "walk"], "builtin:walk", "--test-clips: the test clips"),
        ("sma_env.dataset", by_folder, twice, "clips: the clips"),
    ]:
        with pytest.raises(SystemExit) as exit_status:
            importlib.import_module(command).main(argv)
        message = f"error: {where} name [{named!r}] more than once"
        assert exit_status.value.code == 2 and message in capsys.readouterr().err, command


def test_test_clips_that_are_training_clips_are_a_usage_error(tmp_path, capsys):
    """A score on clips the training has seen whole would read as one on new motion."""
    import importlib

    from sma_env.builtin import builtin_clip
    from sma_env.bvh import save_bvh

    save_bvh(builtin_clip("walk"), tmp_path / "walk.bvh")
    same_file = [str(tmp_path / "walk.bvh"), f"{tmp_path}/./walk.bvh"]  # one file by two paths
    resolved = str((tmp_path / "walk.bvh").resolve())
    for command, argv, named, where in [
        ("trackers.compare", ["--train-clips", "walk", "run", "--clips", "run"], "builtin:run", "--clips"),
        ("trackers.mirror", ["--train-clips", same_file[0], "run", "--clips", same_file[1]], resolved, "--clips"),
        ("sma_model.train", ["walk", "run", "--test-clips", "walk"], "builtin:walk", "--test-clips"),
    ]:
        with pytest.raises(SystemExit) as exit_status:
            importlib.import_module(command).main(argv)
        message = f"error: {where}: the test clips [{named!r}] are training clips too"
        assert exit_status.value.code == 2 and message in capsys.readouterr().err, command


def test_a_copy_of_a_clip_is_refused_beside_it(tmp_path, capsys):
    """A copy of a training clip under another name is the training motion: as a test clip it would
    score seen motion as new, and twice among the training clips it would be weighed twice."""
    import importlib
    import shutil

    from sma_env.builtin import builtin_clip
    from sma_env.bvh import save_bvh

    save_bvh(builtin_clip("walk"), tmp_path / "walk.bvh")
    shutil.copy(tmp_path / "walk.bvh", tmp_path / "copy.bvh")
    walk, copy = (str((tmp_path / name).resolve()) for name in ("walk.bvh", "copy.bvh"))
    for command, argv, message in [
        ("trackers.compare", ["--train-clips", walk, "run", "--clips", copy], "the test clips hold the training"),
        ("trackers.mirror", ["--train-clips", "run", walk, "--clips", copy], "the test clips hold the training"),
        ("sma_model.train", [walk, "run", "--test-clips", copy], "the test clips hold the training"),
        ("trackers.compare", ["--train-clips", walk, copy], "the training clips hold one motion twice"),
        ("sma_env.dataset", [str(tmp_path)], "the clips hold one motion twice"),
    ]:
        with pytest.raises(SystemExit) as exit_status:
            importlib.import_module(command).main(argv)
        err = capsys.readouterr().err
        assert exit_status.value.code == 2 and message in err and repr(copy) in err, (command, err)


def test_a_clip_too_short_for_the_env_is_a_usage_error(tmp_path, capsys):
    import importlib

    from sma_env.builtin import builtin_clip
    from sma_env.bvh import save_bvh

    short = tmp_path / "short.bvh"
    save_bvh(builtin_clip("walk").resampled(120).split(3)[0], short)  # one frame at 30 fps: not one step
    for command, argv in [
        ("sma_env.preview", [str(short), "--out", str(tmp_path / "s.png")]),
        ("sma_env.dataset", [str(short), "--cache-dir", str(tmp_path)]),
        ("sma_env.bench", ["--clip", str(short)]),
        ("sma_env.bench", ["--renderers", "--clips", str(short)]),
        ("sma_env.ambiguity", [str(short)]),
    ]:
        with pytest.raises(SystemExit) as exit_status:
            importlib.import_module(command).main(argv)
        assert exit_status.value.code == 2 and "at least 2 frames" in capsys.readouterr().err, command


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="needs /proc, where no folder can be made")
def test_a_cache_or_report_folder_that_cannot_be_made_is_a_usage_error(capsys):
    """It was a traceback from mkdir, for dataset and framing after the rendering."""
    import importlib

    for command, argv in [
        ("trackers.compare", ["--cache-dir", "/proc/sma_no_folder"]),
        ("trackers.compare", ["--out", "/proc/sma_no_folder"]),
        ("trackers.bench", ["--cache-dir", "/proc/sma_no_folder"]),
        ("sma_env.dataset", ["walk", "--cache-dir", "/proc/sma_no_folder"]),
        ("sma_env.framing", ["walk", "--cache-dir", "/proc/sma_no_folder"]),
    ]:
        with pytest.raises(SystemExit) as exit_status:
            importlib.import_module(command).main(argv)
        err = capsys.readouterr().err
        assert exit_status.value.code == 2 and "/proc/sma_no_folder: the folder cannot be made" in err, (command, err)


def test_the_renderers_benchmark_refuses_a_frame_rate_before_timing(capsys):
    with pytest.raises(SystemExit) as exit_status:
        bench.main(["--renderers", "--frame-rate", "5000"])
    message = "--frame-rate: expected frames per second from 1 to 2000"
    assert exit_status.value.code == 2 and message in capsys.readouterr().err


def test_the_benchmarks_cmu_protocol_reads_the_folder_it_is_given(tmp_path):
    """An installed copy has no ../shared beside it: --mocap names the CMU files' folder."""
    from sma_model import benchmark

    with pytest.raises(SystemExit, match=r"no CMU clips in .*empty; .*pass --mocap DIR"):
        benchmark.main(["--mocap", str(tmp_path / "empty")])


@needs_mocap
def test_a_mocap_folder_the_benchmark_cannot_use_is_a_usage_error_before_rendering(tmp_path, capsys, monkeypatch):
    """It rendered the training pairs (minutes, with the real folder) and then raised a traceback."""
    import shutil

    from sma_model import benchmark

    partial, mixed = tmp_path / "partial", tmp_path / "mixed"
    for folder, names in [
        (partial, ["cmu_02_04_jump_balance.bvh"]),  # no test files
        (mixed, ["cmu_02_04_jump_balance.bvh", "cmu_07_01_walk.bvh", "cmu_16_36_run_jog.bvh"]),
    ]:
        folder.mkdir()
        for name in names:
            shutil.copy(DAZ_WALK.parent / name, folder / name)
    shutil.copy(DAZ_WALK.parent / "cmu_01_01_forward_jumps_turn_around.bvh", mixed / "other_31_joints.bvh")
    monkeypatch.setenv("SMA_ENV_CACHE", str(tmp_path / "cache"))
    for folder, message in [
        (partial, "--mocap: no such file: "),
        (mixed, "--mocap: the training clips must share a skeleton"),
    ]:
        with pytest.raises(SystemExit) as exit_status:
            benchmark.main(["--mocap", str(folder)])
        err = capsys.readouterr().err
        assert exit_status.value.code == 2 and message in err, err
    assert not (tmp_path / "cache").exists()  # nothing rendered


def test_train_refuses_an_empty_test_clips_and_poses_that_differ_by_heading_alone(tmp_path, capsys):
    from sma_model import train

    for argv, message in [
        (["walk", "--test-clips"], "--test-clips: expected at least one argument"),
        (["walk", "--views", "2", "--frames-per-clip", "2"], "--frames-per-clip: the 2 training poses differ by"),
    ]:
        with pytest.raises(SystemExit) as exit_status:
            train.main([*argv, "--cache-dir", str(tmp_path), "--out", str(tmp_path / "m.npz")])
        err = capsys.readouterr().err
        assert exit_status.value.code == 2 and message in err, err


@needs_mocap
def test_the_benchmarks_cmu_protocol_holds_out_the_walk_and_the_run():
    from sma_model import benchmark

    train, test = benchmark.protocol_clips("cmu", DAZ_WALK.parent)
    assert [clip.rsplit("/", 1)[-1] for clip in test] == list(benchmark.CMU_TEST)
    assert len(train) == 6 and not set(train) & set(test) and "cmu_01_01" not in " ".join(train)
