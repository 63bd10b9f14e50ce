"""A fitted model saves to one file and loads back; bad files are clear errors, never code."""

import json
import warnings

import numpy as np
import pytest

import sma_env
from sma_model.features import ShapeContextHistogram
from sma_model.feedback import LearnedFeedback
from sma_model.mappings import ConvergenceWarning, SpecializedMappings
from sma_model.persistence import load_model, save_model


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    rng = np.random.default_rng(0)
    x = rng.uniform(-1, 1, (120, 2))
    y = np.column_stack([x[:, 0] ** 2, np.where(x[:, 1] > 0, 1.0, -1.0) * x[:, 0]])
    model = SpecializedMappings(2, 3, m_step_iters=5, max_iter=30, output_components=1, rng=0)
    with pytest.warns(UserWarning):
        model.fit(x, y)
    env = sma_env.SilhouettePoseEnv(clips=["walk"], viewpoints=4)
    silhouettes = env.render_frames(0, 0, np.arange(0, 120, 10))["silhouettes"]
    features = ShapeContextHistogram(n_centres=2, n_neighbours=2, rng=0).fit(silhouettes)  # 2 features, as x
    feedback = LearnedFeedback(n_hidden=4, rng=0).fit(y, x)
    path = tmp_path_factory.mktemp("model") / "sma.npz"
    save_model(path, model, features=features, feedback=feedback, pose_layout=("a", "b"), settings={"views": 4})
    return path, model, features, x, silhouettes, feedback


def test_round_trip(saved):
    path, model, features, x, silhouettes, feedback = saved
    loaded = load_model(path)
    np.testing.assert_array_equal(loaded.feedback.transform(x[:, ::-1]), feedback.transform(x[:, ::-1]))
    np.testing.assert_array_equal(loaded.feedback.noise_covariance_, feedback.noise_covariance_)
    np.testing.assert_array_equal(loaded.model.predict(x, loaded.feedback), model.predict(x, feedback))
    np.testing.assert_array_equal(loaded.model.hypotheses(x), model.hypotheses(x))
    np.testing.assert_array_equal(loaded.model.covariances_, model.covariances_)
    np.testing.assert_array_equal(loaded.features.transform(silhouettes), features.transform(silhouettes))
    assert loaded.pose_layout == ("a", "b") and loaded.settings == {"views": 4}
    assert loaded.model.log_likelihood_history_ == model.log_likelihood_history_
    np.testing.assert_array_equal(loaded.model.explained_variance_ratio_, model.explained_variance_ratio_)


def _rewrite(path, target, drop=(), change=None, header=None):
    with np.load(path, allow_pickle=False) as stored:
        contents = {k: stored[k] for k in stored.files if k not in drop}
    if change:
        contents.update(change)
    if header is not None:
        contents["header"] = np.array(json.dumps(header))
    np.savez(target, **contents)
    return target


def test_bad_files(saved, tmp_path):
    path = saved[0]
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"definitely not a zip archive")
    with pytest.raises(ValueError, match="garbage.npz: not a readable SMA model file"):
        load_model(garbage)
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(path.read_bytes()[: len(path.read_bytes()) // 2])
    with pytest.raises(ValueError, match="truncated.npz: not a readable SMA model file"):
        load_model(truncated)
    with pytest.raises(ValueError, match="the field 'priors' is missing"):
        load_model(_rewrite(path, tmp_path / "missing.npz", drop=("priors",)))
    with pytest.raises(ValueError, match=r"the field 'covariances' has shape \(3, 3\), expected \(2, 1, 1\)"):
        load_model(_rewrite(path, tmp_path / "shape.npz", change={"covariances": np.eye(3)}))
    with pytest.raises(ValueError, match="expected format 'sma-model' version 1"):
        load_model(_rewrite(path, tmp_path / "format.npz", header={"format": "other", "version": 9}))
    with pytest.raises(FileNotFoundError, match="no model file"):
        load_model(tmp_path / "absent.npz")


def test_files_that_are_not_models(saved, tmp_path):
    path = saved[0]
    single = tmp_path / "single.npy"
    np.save(single, np.zeros(3))
    with pytest.raises(ValueError, match="single.npy: not a readable SMA model file.*not an archive"):
        load_model(single)
    with pytest.raises(ValueError, match="JSON but not an object"):
        load_model(_rewrite(path, tmp_path / "list.npz", header=[1, 2]))
    with np.load(path, allow_pickle=False) as stored:
        header = json.loads(str(stored["header"]))
    header["hyperparameters"]["keep_outputs"] = 1
    with pytest.raises(ValueError, match="keep.npz: the header lacks or garbles"):
        load_model(_rewrite(path, tmp_path / "keep.npz", header=header))
    with pytest.raises(ValueError, match="the priors are not a distribution"):
        load_model(_rewrite(path, tmp_path / "priors.npz", change={"priors": np.array([0.9, 0.9])}))
    with np.load(path, allow_pickle=False) as stored:
        nearly = stored["priors"] * (1 + 5e-7)  # within 1e-6 of one, which sampling would refuse
    with pytest.raises(ValueError, match="the priors are not a distribution \\(they sum to 1.0000005\\)"):
        load_model(_rewrite(path, tmp_path / "nearly.npz", change={"priors": nearly}))
    with pytest.raises(ValueError, match="'priors' does not hold numbers"):
        load_model(_rewrite(path, tmp_path / "text.npz", change={"priors": np.array(["a", "b"])}))
    bad = np.array([[[1.0]], [[-1.0]]])
    with pytest.raises(ValueError, match="matrix 1 of the field 'covariances': expected a positive definite"):
        load_model(_rewrite(path, tmp_path / "covariances.npz", change={"covariances": bad}))
    skew = {"feedback/noise_covariance": np.array([[1.0, 5.0], [-5.0, 1.0]])}  # its symmetric part is the identity
    with pytest.raises(ValueError, match="the field 'feedback/noise_covariance': expected a symmetric covariance"):
        load_model(_rewrite(path, tmp_path / "skew.npz", change=skew))
    with pytest.raises(ValueError, match="'priors' does not hold numbers \\(complex numbers\\)"):
        load_model(_rewrite(path, tmp_path / "complex.npz", change={"priors": np.array([0.5 + 1j, 0.5])}))
    for count in (2.7, "2", True):
        with np.load(path, allow_pickle=False) as stored:
            header = json.loads(str(stored["header"]))
        header["n_inputs"] = count
        with pytest.raises(ValueError, match=f"n_inputs = {count!r}: expected a whole number of at least 1"):
            load_model(_rewrite(path, tmp_path / "count.npz", header=header))


def test_a_failed_save_leaves_the_old_file(saved, tmp_path):
    path, model, *_ = saved
    target = tmp_path / "kept.npz"
    target.write_bytes(path.read_bytes())
    with pytest.raises(TypeError, match="cannot be saved"):
        save_model(target, model, settings={"views": {0}})  # a set: no JSON for it
    assert target.read_bytes() == path.read_bytes() and not (tmp_path / "kept.npz.partial").exists()
    model.n_maps = np.int64(model.n_maps)  # NumPy integers are saved as plain ones
    try:
        save_model(target, model)
    finally:
        model.n_maps = int(model.n_maps)
    assert load_model(target).model.n_maps == 2


def test_parts_that_do_not_fit_the_model_are_not_saved(saved, tmp_path):
    path, model, features, x, _, feedback = saved
    wide = LearnedFeedback(n_hidden=2, rng=0).fit(np.hstack([x, x]), x)  # poses of 4 entries, not 2
    for parts, match in (
        ({"feedback": wide}, "the feedback takes poses of 4 entries, the model outputs 2"),
        ({"feedback": LearnedFeedback()}, "the feedback is not fitted"),
        ({"features": ShapeContextHistogram(n_centres=3, rng=0)}, "the feature codebook is not fitted"),
        ({"pose_layout": ("a", "b", "c")}, "the pose layout names 3 entries, the model outputs 2"),
        (
            {"feedback": LearnedFeedback(n_hidden=2, rng=0).fit(x, np.hstack([x, x]))},
            "gives 4 features, the model takes 2",
        ),
    ):
        with pytest.raises(ValueError, match=match):
            save_model(tmp_path / "unfit.npz", model, **parts)
    assert not (tmp_path / "unfit.npz").exists()


def test_scales_and_noise_that_cannot_be_used_are_refused(saved, tmp_path):
    path, model, *_ = saved
    for name, value, match in (
        ("input_scale", np.zeros(model.n_inputs_), "'input_scale' holds a scale that is not positive"),
        ("feedback/feature_scale", -np.ones(2), "'feedback/feature_scale' holds a scale that is not positive"),
        ("feedback/noise_covariance", -np.eye(2), "'feedback/noise_covariance': expected a positive definite"),
    ):
        with pytest.raises(ValueError, match=match):
            load_model(_rewrite(path, tmp_path / "bad.npz", change={name: value}))
    with np.load(path, allow_pickle=False) as stored:
        header = json.loads(str(stored["header"]))
    for hidden in (-1, "x"):
        header["feedback_hidden"] = hidden
        with pytest.raises(ValueError, match="bad.npz: the header's feedback_hidden is"):
            load_model(_rewrite(path, tmp_path / "bad.npz", header=header))


def test_parts_that_do_not_fit_the_model_are_not_loaded(saved, tmp_path):
    path, *_ = saved
    with np.load(path, allow_pickle=False) as stored:
        header = json.loads(str(stored["header"]))
        codebook = stored["features/codebook"]
    wider = {"features/codebook": np.vstack([codebook, codebook[:1]]), "features/n_centres": np.array(3)}
    with pytest.raises(ValueError, match="codebook.npz: the feature codebook gives 3 features, the model takes 2"):
        load_model(_rewrite(path, tmp_path / "codebook.npz", change=wider))
    with pytest.raises(ValueError, match="feedback.npz: the feedback gives 3 features, the model takes 2"):
        load_model(_rewrite(path, tmp_path / "feedback.npz", change={"feedback/feature_mean": np.zeros(3)}))
    for name, value, match in (
        ("settings", [1, 2], "the header's settings are a list, expected a JSON object"),
        ("version", True, "expected format 'sma-model' version 1, got 'sma-model' version True"),
    ):
        with pytest.raises(ValueError, match=match):
            load_model(_rewrite(path, tmp_path / "header.npz", header={**header, name: value}))


def test_loading_never_unpickles(saved, tmp_path):
    """An object array (which would need pickle, and could run code) is refused."""
    path = _rewrite(saved[0], tmp_path / "pickled.npz", change={"priors": np.array([object()], dtype=object)})
    with pytest.raises(ValueError, match="pickled.npz: not a readable SMA model file"):
        load_model(path)


def test_case_1_round_trip(tmp_path):
    x = np.random.default_rng(1).uniform(-1, 1, (200, 1))
    model = SpecializedMappings(2, case=1, rng=0).fit(x, np.abs(x))
    save_model(tmp_path / "linear.npz", model)
    loaded = load_model(tmp_path / "linear.npz")
    np.testing.assert_array_equal(loaded.model.hypotheses(x), model.hypotheses(x))
    assert loaded.features is None and loaded.pose_layout is None and loaded.feedback is None


def test_describe_gives_the_inputs_the_model_was_trained_on(saved, tmp_path):
    from sma_model.features import alt_moments, hu_moments

    path, model, features, x, silhouettes, feedback = saved
    loaded = load_model(path)
    np.testing.assert_array_equal(loaded.describe(silhouettes), features.transform(silhouettes))
    assert loaded.describe(silhouettes[0]).shape == (1, 2)  # one silhouette is a batch of one

    moments = np.hstack([hu_moments(silhouettes), alt_moments(silhouettes)])
    by_moments = SpecializedMappings(1, 2, max_iter=3, rng=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        by_moments.fit(moments, x[: len(moments)])
    save_model(tmp_path / "moments.npz", by_moments, settings={"features": "moments"})
    np.testing.assert_array_equal(load_model(tmp_path / "moments.npz").describe(silhouettes), moments)

    save_model(tmp_path / "bare.npz", by_moments)
    with pytest.raises(ValueError, match="holds no shape-context codebook and its settings do not say"):
        load_model(tmp_path / "bare.npz").describe(silhouettes)


def test_a_setting_changed_after_fit_is_refused_at_save(saved, tmp_path):
    """The file records the settings, and loading rebuilds the model from them: one changed after
    fit wrote a file load_model refused (n_hidden, output_components) or read otherwise."""
    path, model, features, x, silhouettes, feedback = saved
    for name, value in (("n_hidden", 8), ("output_components", 2), ("keep_outputs", (1,)), ("n_maps", 3)):
        fitted = getattr(model, name)
        setattr(model, name, value)
        try:
            with pytest.raises(
                ValueError, match=f"the model's {name} is .* but it was fitted with .*: a setting changed"
            ):
                save_model(tmp_path / "changed.npz", model)
        finally:
            setattr(model, name, fitted)
    feedback.n_hidden = 9
    try:
        with pytest.raises(ValueError, match="the feedback's n_hidden is 9, its network has 4 hidden units"):
            save_model(tmp_path / "changed.npz", model, feedback=feedback)
    finally:
        feedback.n_hidden = 4
    # a setting load_model refuses, changed after fit (the file was written, then refused)
    max_iter, model.max_iter = model.max_iter, 0
    try:
        with pytest.raises(ValueError, match="max_iter must be a positive whole number, got 0"):
            save_model(tmp_path / "changed.npz", model)
    finally:
        model.max_iter = max_iter
    for settings in (["moments"], "moments"):
        with pytest.raises(ValueError, match="expected settings as a dict"):
            save_model(tmp_path / "changed.npz", model, settings=settings)
    with pytest.raises(ValueError, match="expected pose_layout as a sequence of entry names, got the string"):
        save_model(tmp_path / "changed.npz", model, pose_layout="ab")
    with pytest.raises(TypeError, match="expected a fitted SpecializedMappings to save, got a object"):
        save_model(tmp_path / "changed.npz", object())
    from sma_model.feedback import RenderedFeedback

    rendered = RenderedFeedback(lambda poses: poses, lambda s: s)
    with pytest.raises(ValueError, match="only a LearnedFeedback can be saved, got a RenderedFeedback"):
        save_model(tmp_path / "rendered.npz", model, feedback=rendered)
    assert not (tmp_path / "changed.npz").exists() and not (tmp_path / "rendered.npz").exists()


def test_a_file_whose_parts_disagree_is_refused(saved, tmp_path):
    """Contents that loaded before and gave another model, or a garbled record of the fit."""
    path = saved[0]
    with np.load(path, allow_pickle=False) as stored:
        header, basis = json.loads(str(stored["header"])), stored["output_basis"]
    for change, match in (
        ({"output_basis": 3 * basis}, "'output_basis' is not 1 orthonormal rows of 2 outputs"),
        ({"explained_variance_ratio": np.array([1.5])}, "'explained_variance_ratio' is not a set of shares"),
        ({"explained_variance_ratio": np.array([0.5, 0.2])}, r"has shape \(2,\), expected \(1,\)"),
    ):
        with pytest.raises(ValueError, match=match):
            load_model(_rewrite(path, tmp_path / "bad.npz", change=change))
    linear = {**header, "hyperparameters": {**header["hyperparameters"], "case": 1}}
    with pytest.raises(ValueError, match="map_kind is 'mlp', which case=1 does not fit"):
        load_model(_rewrite(path, tmp_path / "bad.npz", header=linear))
    for name, value, match in (
        ("n_iter", "many", "n_iter and best_iteration are 'many'"),
        ("best_iteration", -5, "n_iter and best_iteration are .* and -5"),
        ("converged", "maybe", "converged is 'maybe', expected true or false"),
        ("log_likelihood_history", "x", "log_likelihood_history is 'x', expected a list of numbers"),
    ):
        with pytest.raises(ValueError, match=match):
            load_model(_rewrite(path, tmp_path / "bad.npz", header={**header, name: value}))


def test_sizes_edited_in_the_header_are_refused_before_a_network_of_them_is_built(saved, tmp_path):
    """A header of 10**9 hidden units asked torch for 408 GB (a RuntimeError, or minutes of
    swapping at 2 million) before any stored weight's shape was compared with it."""
    path = saved[0]
    with np.load(path, allow_pickle=False) as stored:
        header = json.loads(str(stored["header"]))
    for edit, message in [
        (
            lambda h: h["hyperparameters"].update(n_hidden=10**9),
            r"'w_in' has shape \(2, 2, 3\), expected \(2, 2, 1000000000\)",
        ),
        (
            lambda h: h["hyperparameters"].update(n_maps=10**9),
            r"'w_in' has shape \(2, 2, 3\), expected \(1000000000, 2, 3\)",
        ),
        (
            lambda h: h.update(feedback_hidden=10**9),
            r"'feedback/w_in' has shape \(1, 2, 4\), expected \(1, 2, 1000000000\)",
        ),
    ]:
        edited = json.loads(json.dumps(header))
        edit(edited)
        with pytest.raises(ValueError, match=message):
            load_model(_rewrite(path, tmp_path / "sizes.npz", header=edited))
