"""The ridge regressor: alpha by cross-validation, over contiguous blocks or whole groups
(``sma_model.ridge``), and the trackers' pose regressor built on it (``trackers.regression``)."""

import numpy as np
import pytest

from sma_model.ridge import RidgeRegressor, folds, groups_or_blocks, solve_ridge
from trackers.regression import RidgePoseRegressor
from trackers.states import pose_to_state, wrap_angle


def test_the_ridge_regressor_cross_validates_its_alpha():
    """A noiseless linear map wants the least shrinkage, and pure noise the most; the fit then
    returns the map itself."""
    rng = np.random.default_rng(0)
    inputs = rng.normal(size=(200, 5))
    targets = inputs @ rng.normal(0, 0.2, (5, 3)) + 0.1
    alphas = (1e-6, 1e-2, 1e2, 1e6)
    fitted = RidgeRegressor(alphas=alphas).fit(inputs, targets)
    assert fitted.alpha_ == 1e-6 and np.argmin(fitted.cv_errors_) == 0
    np.testing.assert_allclose(fitted.predict(inputs[:5]), targets[:5], atol=1e-5)
    assert RidgeRegressor(alphas=alphas).fit(inputs, rng.normal(0, 0.1, (200, 3))).alpha_ == 1e6
    corrupt = inputs.copy()
    corrupt[3, 1] = np.nan
    for settings, data, match in (
        ({}, (corrupt, targets), "expected finite inputs"),  # not blamed on the targets
        ({}, (inputs, np.full_like(targets, np.inf)), "expected finite targets"),
        ({}, (inputs, targets[:199]), r"with one n, D >= 1, got \(200, 5\) and \(199, 3\)"),
        ({}, (inputs[:9], targets[:9]), "at least 10 training pairs, got 9"),
        ({"n_folds": 1}, (inputs, targets), "n_folds must be a whole number of at least 2"),
        ({"n_folds": 2.5}, (inputs, targets), "n_folds must be a whole number of at least 2"),
        ({"alphas": ()}, (inputs, targets), "one or more positive finite alphas"),
        ({"alphas": (1.0, -1.0)}, (inputs, targets), "one or more positive finite alphas"),
    ):
        with pytest.raises(ValueError, match=match):
            RidgeRegressor(**settings).fit(*data)
    with pytest.raises(ValueError, match="expected finite inputs"):
        fitted.predict(corrupt[:5])
    with pytest.raises(ValueError, match=r"expected inputs of shape \(n, 5\), got \(5, 4\)"):
        fitted.predict(inputs[:5, :4])
    with pytest.raises(RuntimeError, match="this RidgePoseRegressor is not fitted yet"):
        RidgePoseRegressor().predict(inputs)


def test_grouped_folds_hold_out_whole_groups_and_see_through_near_copies():
    """Ten groups of near-copies interleaved: contiguous folds see each group's copies in training
    and choose the least shrinkage; folds of whole groups find that nothing carries over to a new
    group and choose the most."""
    rng = np.random.default_rng(0)
    groups = np.arange(200) % 10
    inputs = rng.normal(size=(10, 5))[groups] + 0.01 * rng.normal(size=(200, 5))
    targets = rng.normal(0, 0.5, (10, 3))[groups]
    alphas = (1e-6, 1e-2, 1.0, 1e2, 1e4)
    assert RidgeRegressor(alphas=alphas).fit(inputs, targets).alpha_ == 1e-6
    assert RidgeRegressor(alphas=alphas).fit(inputs, targets, groups=groups).alpha_ == 1e4
    held_out = folds(200, 5, groups)
    assert [sorted(set(groups[fold])) for fold in held_out] == [[0, 1], [2, 3], [4, 5], [6, 7], [8, 9]]
    assert sorted(np.concatenate(held_out)) == list(range(200))
    assert groups_or_blocks(groups) is groups and groups_or_blocks(groups % 4) is None  # too few to hold out
    with pytest.raises(ValueError, match="at least n_folds=5 groups to cross-validate over, got 4"):
        RidgeRegressor().fit(inputs, targets, groups=groups % 4)
    with pytest.raises(ValueError, match=r"a group label per pair, shape \(200,\), got \(199,\)"):
        RidgeRegressor().fit(inputs, targets, groups=groups[:199])


def test_with_too_few_clips_the_folds_hold_out_frames_from_every_view():
    """Rows run clip by clip, then view by view, so contiguous blocks of two clips' pairs held out
    views of frames whose other views stayed in training; runs of frames hold out every view."""
    clips, views, frames = np.repeat([0, 1], 30), np.tile(np.repeat(np.arange(3), 10), 2), np.tile(np.arange(10), 6)
    poses = set(zip(clips, frames))

    def leaked(held_out):
        training = np.setdiff1d(np.arange(60), held_out)
        return set(zip(clips[held_out], frames[held_out])) & set(zip(clips[training], frames[training]))

    assert all(leaked(fold) for fold in folds(60, 5, None))  # the blocks: every fold leaks
    groups = groups_or_blocks(clips, frames=frames)
    held_out = folds(60, 5, groups)
    assert not any(leaked(fold) for fold in held_out)
    assert sorted(np.concatenate(held_out)) == list(range(60))
    assert all(set(views[fold]) == {0, 1, 2} for fold in held_out)
    assert set().union(*(set(zip(clips[fold], frames[fold])) for fold in held_out)) == poses
    assert groups_or_blocks(clips, frames=np.zeros(60)) is None  # one frame a clip: too few runs
    with pytest.raises(ValueError, match=r"a frame per label, shape \(60,\), got \(59,\)"):
        groups_or_blocks(clips, frames=frames[:59])


def test_the_pose_regressors_error_covariance_is_that_of_its_held_out_errors():
    """The discriminative likelihood's covariance: the chosen alpha's held-out residuals in the
    angle state (the heading pair as one angle, wrapped), not the errors on pairs the fit saw.
    Each fold is standardised by its own training rows, so a held-out group whose inputs spread
    five times wider than the rest's changes nothing its fold is fitted with."""
    rng = np.random.default_rng(1)
    inputs = rng.normal(size=(120, 4))
    inputs[:24] *= 5.0  # the first fold's two groups
    heading = rng.uniform(-np.pi, np.pi, 120)
    angles = inputs @ rng.normal(0, 0.3, (4, 2)) + rng.normal(0, 0.2, (120, 2))
    poses = np.column_stack([np.cos(heading), np.sin(heading), angles])
    groups = np.arange(120) // 12
    alphas = (1e-2, 1.0, 1e2)
    fitted = RidgePoseRegressor(alphas=alphas).fit(inputs, poses, groups=groups)
    predictions = np.empty((len(alphas), *poses.shape))
    for fold in folds(120, 5, groups):
        train = np.setdiff1d(np.arange(120), fold)
        mean, scale = inputs[train].mean(axis=0), inputs[train].std(axis=0)
        for i, alpha in enumerate(alphas):
            weights, intercept = solve_ridge((inputs[train] - mean) / scale, poses[train], alpha)
            predictions[i, fold] = (inputs[fold] - mean) / scale @ weights + intercept
    np.testing.assert_allclose(fitted.cv_errors_, ((predictions - poses) ** 2).mean(axis=(1, 2)))
    chosen = predictions[alphas.index(fitted.alpha_)]
    residuals = wrap_angle(pose_to_state(poses) - pose_to_state(chosen))
    np.testing.assert_allclose(fitted.error_covariance_, residuals.T @ residuals / 120 + 1e-6 * np.eye(3))
    np.testing.assert_allclose(fitted.input_mean_, inputs.mean(axis=0))  # the final fit: every pair
    assert fitted.predict_state(inputs[0]).shape == (3,)


def test_a_column_constant_in_training_is_left_unscaled_and_ignored():
    """A feature that never varies in training gets scale 1 (not 1e-12, which magnified a test
    value's difference from it a trillion times) and no weight."""
    rng = np.random.default_rng(0)
    inputs = rng.normal(size=(200, 5))
    inputs[:, 2] = 0.3
    targets = inputs[:, :2] @ rng.normal(size=(2, 3)) + 0.1 * rng.normal(size=(200, 3))
    ridge = RidgeRegressor().fit(inputs, targets)
    assert ridge.input_scale_[2] == 1.0 and np.abs(ridge.weights_[2]).max() < 1e-12
    moved = inputs[:3].copy()
    moved[:, 2] = 0.8
    np.testing.assert_allclose(ridge.predict(moved), ridge.predict(inputs[:3]), rtol=0, atol=1e-12)


def test_bad_labels_inputs_and_alphas_are_refused():
    """NaN labels matched no fold (np.isin never finds NaN), so their rows were never held out and
    their held-out predictions were uninitialised memory: the same fit gave other covariances."""
    rng = np.random.default_rng(0)
    x = rng.normal(size=(200, 3))
    y = x @ rng.normal(size=(3, 2))
    labels = np.r_[np.repeat(np.arange(5.0), 30), np.full(50, np.nan)]
    with pytest.raises(ValueError, match="got NaN among the labels"):
        folds(200, 5, labels)
    assert [len(fold) for fold in folds(6, 3, np.array([0, 0, 1, 1, np.inf, np.inf]))] == [2, 2, 2]  # inf is one
    with pytest.raises(ValueError, match="got NaN among the labels"):
        RidgePoseRegressor().fit(x, np.column_stack([np.ones(200), np.zeros(200), y]), groups=labels)
    for values, kind in ((x > 0, "booleans"), (x.astype(str), "text"), (x + 1j, "complex numbers")):
        with pytest.raises(ValueError, match=f"expected inputs as real numbers, got {kind}"):
            RidgeRegressor().fit(values, y)
    model = RidgeRegressor().fit(x, y)
    with pytest.raises(ValueError, match="expected inputs as real numbers, got booleans"):
        model.predict(x > 0)
    with pytest.raises(ValueError, match="targets with one n, D >= 1"):
        RidgeRegressor().fit(x, np.zeros((200, 0)))
    with pytest.raises(ValueError, match="whose mean or spread overflows; rescale it"):
        RidgeRegressor().fit(x * 1e160, y)  # its scale was inf: every input silently ignored
    for alphas in ((1.0, "a"), (10**400,), (True,), (0.0,), ()):
        with pytest.raises(ValueError, match="expected one or more positive finite alphas"):
            RidgeRegressor(alphas=alphas).fit(x, y)
    for alphas in (1.0, "1"):
        with pytest.raises(ValueError, match="expected alphas as a sequence of one or more positive finite numbers"):
            RidgeRegressor(alphas=alphas).fit(x, y)


def test_a_refit_that_raises_leaves_the_regressor_as_it_was():
    """alpha_ and cv_errors_ were set before the held-out hook (the pose regressor's covariance),
    so a refit that failed there left them beside the old weights."""

    class FailingHook(RidgeRegressor):
        fail = False

        def _held_out_fitted(self, targets, predictions):
            if self.fail:
                raise ValueError("refused in the hook")
            self.held_out_ = predictions

    rng = np.random.default_rng(0)
    x = rng.normal(size=(100, 3))
    model = FailingHook().fit(x, x @ [[1.0], [2.0], [3.0]])
    before = {name: np.copy(value) for name, value in vars(model).items() if name.endswith("_")}
    model.fail = True
    with pytest.raises(ValueError, match="refused in the hook"):
        model.fit(x, rng.normal(size=(100, 1)))
    assert sorted(before) == sorted(name for name in vars(model) if name.endswith("_"))
    for name, value in before.items():
        np.testing.assert_array_equal(getattr(model, name), value, err_msg=name)
