"""trackers.held_out: the SMA's error on held-out clips against its error on its training pairs."""

import numpy as np
import pytest

from sma_model.feedback import LearnedFeedback
from sma_model.mappings import SpecializedMappings
from trackers.held_out import held_out_error_ratios, main


def _pairs(rng, centres, n_per_group=300, curved=False):
    """Features around each group's centre and pose vectors [cos 0, sin 0, angles] of them."""
    features = np.concatenate([rng.normal(c, 0.3, (n_per_group, 2)) for c in centres])
    groups = np.repeat(np.arange(len(centres)), n_per_group)
    angles = features**2 if curved else features @ np.array([[0.4, -0.2], [0.1, 0.3]])
    angles = angles + rng.normal(0, 0.05, angles.shape)
    poses = np.column_stack([np.ones(len(features)), np.zeros(len(features)), angles])
    return features, poses, groups


def _ratios(features, poses, groups):
    feedback = LearnedFeedback(n_hidden=4, max_iter=20, rng=0).fit(poses, features)

    def make_model(train_poses, fold):  # one linear map: least squares
        return SpecializedMappings(1, 3, case=1, max_iter=5, rng=fold)

    return held_out_error_ratios(features, poses, groups, make_model, feedback, n_folds=3, rng=0)


def test_a_linear_map_on_like_groups_errs_alike_on_held_out_and_training_pairs():
    rng = np.random.default_rng(0)
    results = _ratios(*_pairs(rng, [(0, 0), (0.1, 0), (0, 0.1)]))
    assert [r["held_out"] for r in results] == [[0], [1], [2]]
    for row in results:
        # one map: the nearest hypothesis is the mean output
        assert row["nearest_ratio"] == pytest.approx(row["mean_output_ratio"])
        assert 0.75 < row["nearest_ratio"] < 1.33, row


def test_held_out_motion_the_map_cannot_extrapolate_to_errs_more():
    rng = np.random.default_rng(1)
    results = _ratios(*_pairs(rng, [(-1.5, -1.5), (0, 0), (1.5, 1.5)], curved=True))
    # a line through x^2 on two of the groups misses the third by far
    assert min(r["nearest_ratio"] for r in results) > 3, results


def test_too_few_clips_to_hold_out_is_a_usage_error(capsys, tmp_path, other_skeleton_bvh):
    for argv, message in [
        (["--train-clips", "walk", str(other_skeleton_bvh)], "--train-clips: the training clips must share a skeleton"),
        (["--train-clips", "walk", "run"], "expected --folds from 2 to the number of training clips (2), got 3"),
        (["--folds", "1"], "expected --folds from 2"),
        (["--folds", "0"], "expected --folds from 2"),
        (["--train-clips", "moonwalk"], "--train-clips: expected a Clip, a .bvh path"),
    ]:
        with pytest.raises(SystemExit):
            main([*argv, "--cache-dir", str(tmp_path)])
        assert message in capsys.readouterr().err
    assert not list(tmp_path.glob("trackers-*")) + list(tmp_path.glob("dataset-*"))  # nothing was trained
