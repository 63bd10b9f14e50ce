"""The SMA's EM on small synthetic problems (the thesis-scale checks are benchmarks)."""

import dataclasses
import warnings

import numpy as np
import pytest

from sma_model.first_system import FirstSystem
from sma_model.mappings import ConvergenceWarning, SpecializedMappings
from sma_model.maps import closed_form_m_step, output_rank


def _two_lines(n, rng):
    """One input, two outputs per input: y = 2x + 1 or y = -x (a one-to-many map)."""
    x = rng.uniform(-1, 1, n)
    branch = rng.integers(2, size=n)
    return x, np.where(branch == 0, 2 * x + 1, -x)


def test_recovers_two_known_linear_maps():
    x, y = _two_lines(400, np.random.default_rng(0))
    # One restart from this seed ends with each map on pieces of both lines (training
    # log-likelihood -0.67); three restarts kept by training log-likelihood find the lines (4.8).
    model = SpecializedMappings(2, 4, m_step_iters=20, init="joint", n_init=3, selection="training", rng=0)
    model.fit(x, y)
    grid = np.linspace(-0.9, 0.9, 7)
    hypotheses = model.hypotheses(grid)[..., 0]  # (7, 2)
    truth = np.stack([2 * grid + 1, -grid], axis=1)
    # At every point each true line has a hypothesis on it, to within a few hundredths (a map may
    # hand over from one line to the other where they cross: the set of hypotheses is what counts).
    nearest = np.abs(hypotheses[:, None, :] - truth[:, :, None]).min(axis=2)  # (7 points, 2 lines)
    assert nearest.max() < 0.05
    np.testing.assert_allclose(model.priors_.sum(), 1.0)
    assert model.log_likelihood(x, y) > 0.5  # far above a single Gaussian on y (about -1.4)


def test_same_seed_same_model():
    x, y = _two_lines(200, np.random.default_rng(1))
    a = SpecializedMappings(2, 3, m_step_iters=5, max_iter=15, rng=7)
    b = SpecializedMappings(2, 3, m_step_iters=5, max_iter=15, rng=7)
    with pytest.warns(UserWarning, match="max_iter"):
        a.fit(x, y)
    with pytest.warns(UserWarning, match="max_iter"):
        b.fit(x, y)
    np.testing.assert_array_equal(a.hypotheses(x), b.hypotheses(x))
    np.testing.assert_array_equal(a.covariances_, b.covariances_)
    assert a.log_likelihood_history_ == b.log_likelihood_history_


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda m: m.hypotheses(np.zeros((3, 1))), "not fitted yet"),
        (lambda m: m.fit(np.zeros((10, 1)), np.zeros((9, 1))), "as many inputs as outputs"),
        (lambda m: m.fit(np.zeros((3, 1)), np.zeros((3, 1))), "at least 4 points"),
        (lambda m: m.fit(np.full((10, 1), np.nan), np.zeros((10, 1))), "finite inputs"),
    ],
    ids=["unfitted", "lengths", "too-few", "nan"],
)
def test_bad_input(call, match):
    with pytest.raises((ValueError, RuntimeError), match=match):
        call(SpecializedMappings(2, 3))


def test_bad_hyperparameters():
    with pytest.raises(ValueError, match="n_maps must be a positive whole number"):
        SpecializedMappings(0).fit(np.zeros((10, 1)), np.zeros((10, 1)))
    with pytest.raises(ValueError, match="init must be"):
        SpecializedMappings(2, init="kmeans").fit(np.zeros((10, 1)), np.zeros((10, 1)))
    with pytest.raises(ValueError, match="selection must be 'validation' or 'training'"):
        SpecializedMappings(2, selection="test").fit(np.zeros((10, 1)), np.zeros((10, 1)))
    for scale in (0, np.inf):
        with pytest.raises(ValueError, match="init_scale must be finite and positive"):
            SpecializedMappings(2, init_scale=scale).fit(np.zeros((10, 1)), np.zeros((10, 1)))
    with pytest.raises(ValueError, match="n_maps must be a positive whole number"):
        SpecializedMappings(True).fit(np.zeros((10, 1)), np.zeros((10, 1)))
    with pytest.raises(ValueError, match="temperature must be a number"):
        SpecializedMappings(2, temperature="10").fit(np.zeros((10, 1)), np.zeros((10, 1)))
    for name in ("weight_decay", "min_covar"):  # True passed for 1, a string failed inside NumPy
        for value in (True, "0.1"):
            with pytest.raises(ValueError, match=f"{name} must be a number"):
                SpecializedMappings(2, **{name: value}).fit(np.zeros((10, 1)), np.zeros((10, 1)))
    with pytest.raises(ValueError, match="output_components must be a positive whole number or None, got True"):
        SpecializedMappings(2, output_components=True).fit(np.zeros((10, 1)), np.zeros((10, 3)))
    with pytest.raises(ValueError, match="keep_outputs must be output indices"):
        SpecializedMappings(2, output_components=1, keep_outputs=(0.5,)).fit(np.zeros((10, 1)), np.zeros((10, 3)))
    with pytest.raises(ValueError, match="validation must be a pair"):
        SpecializedMappings(2).fit(np.zeros((10, 1)), np.zeros((10, 1)), validation=(np.zeros((4, 1)),))
    with pytest.raises(ValueError, match=r"validation_fraction=0.9 leaves 1 of the 10 points to train on"):
        SpecializedMappings(2, validation_fraction=0.9).fit(np.zeros((10, 1)), np.zeros((10, 1)))
    for decay in (-1, np.inf):
        with pytest.raises(ValueError, match="weight_decay must be a finite number, zero or positive"):
            SpecializedMappings(2, weight_decay=decay).fit(np.zeros((10, 1)), np.zeros((10, 1)))
    for floor in (float("nan"), 0.0):  # zero: EM's first covariances would be singular
        with pytest.raises(ValueError, match="min_covar must be finite and above 0"):
            SpecializedMappings(2, min_covar=floor).fit(np.zeros((10, 1)), np.zeros((10, 1)))
    with pytest.raises(ValueError, match=r"the first system fits MLP maps \(case 2\), got case=1"):
        FirstSystem(2, case=1).fit(np.zeros((10, 1)), np.zeros((10, 1)))
    with pytest.raises(ValueError, match="tol must be finite"):
        SpecializedMappings(2, tol=float("nan")).fit(np.zeros((10, 1)), np.zeros((10, 1)))
    with pytest.raises(ValueError, match="keep_outputs must name each output once"):
        SpecializedMappings(2, output_components=1, keep_outputs=(0, 0)).fit(np.zeros((10, 1)), np.zeros((10, 3)))
    for kept in (0, ((0, 1),)):  # saved, then refused by load_model; the nested one gave a wrong k
        with pytest.raises(ValueError, match="keep_outputs must be a flat sequence of output indices"):
            SpecializedMappings(2, output_components=1, keep_outputs=kept).fit(np.zeros((10, 1)), np.zeros((10, 3)))
    with pytest.raises(ValueError, match="temperature_decay=1 never cools temperature=10"):
        SpecializedMappings(2, temperature=10.0, temperature_decay=1.0).fit(np.zeros((10, 1)), np.zeros((10, 1)))
    with pytest.raises(ValueError, match=r"keep_outputs=\(7,\) keeps outputs beside output_components, which is None"):
        SpecializedMappings(2, keep_outputs=(7,)).fit(np.zeros((10, 1)), np.zeros((10, 3)))
    for rate in (0.0, -0.1, float("nan")):
        with pytest.raises(ValueError, match="learning_rate must be a finite number above 0"):
            SpecializedMappings(2, optimizer="adam", learning_rate=rate).fit(np.zeros((10, 1)), np.zeros((10, 1)))
    for settings in ({"init": "joint"}, {"optimizer": "adam"}):
        with pytest.raises(ValueError, match="the first system clusters the outputs"):
            FirstSystem(2, **settings).fit(np.zeros((10, 1)), np.zeros((10, 1)))


def test_settings_past_a_float_a_boolean_case_and_inputs_that_are_not_numbers_are_refused():
    """An int too large for a float failed inside NumPy (isfinite), case=True ran case 1, and
    booleans, text and complex numbers were taken as numbers (the last without its imaginary part)."""
    x, y = np.zeros((10, 1)), np.zeros((10, 1))
    names = ("learning_rate", "final_temperature", "temperature", "temperature_decay", "validation_fraction")
    for name in (*names, "weight_decay", "init_scale", "min_covar", "tol"):
        with pytest.raises(ValueError, match=f"^{name} must be"):
            SpecializedMappings(2, **{name: 10**400}).fit(x, y)
    for case in (True, 2.0):
        with pytest.raises(ValueError, match="case must be 1 .* or 2"):
            SpecializedMappings(2, case=case).fit(x, y)
    for values, kind in ((x > 0, "booleans"), (x.astype(str), "text"), (x + 1j, "complex numbers")):
        with pytest.raises(ValueError, match=f"expected inputs as real numbers, got {kind}"):
            SpecializedMappings(2).fit(values, y)
    with pytest.raises(ValueError, match=r"expected outputs as an \(n, d\) array with n, d >= 1, got shape \(10, 0\)"):
        SpecializedMappings(2).fit(x, np.zeros((10, 0)))


def test_a_refit_that_raises_leaves_the_fitted_model_as_it_was():
    """The scalers and the output basis were replaced before the checks that refuse a refit, so a
    refused refit left the old maps behind the new data's scalers: other answers, and no error."""
    rng = np.random.default_rng(0)
    x = rng.normal(size=(100, 3))
    y = np.column_stack([np.sin(x[:, 0]), x[:, 1], x[:, 2] * x[:, 0], x[:, 1] ** 2])
    model = SpecializedMappings(2, 3, max_iter=5, output_components=2, rng=0)
    with pytest.warns(UserWarning, match="max_iter"):
        model.fit(x, y)
    before, attributes = model.hypotheses(x[:3]), sorted(vars(model))
    model.validation_fraction = 0.9
    with pytest.raises(ValueError, match="validation_fraction=0.9 leaves 3 of the 30 points"):
        model.fit(100 + 10 * rng.normal(size=(30, 3)), rng.normal(size=(30, 4)))
    model.validation_fraction, model.output_components = 0.1, 3
    with pytest.raises(ValueError, match="output_components=3"):
        model.fit(x, np.column_stack([x[:, 0], x[:, 0], x[:, 1], x[:, 1]]))  # two directions
    np.testing.assert_array_equal(model.hypotheses(x[:3]), before)
    assert sorted(vars(model)) == attributes


def test_output_components_the_outputs_cannot_give_raise():
    """Outputs that span 2 directions (besides the kept one) give at most 2 components, not noise."""
    rng = np.random.default_rng(0)
    x = rng.normal(size=(40, 2))
    y = np.column_stack([x[:, 0], x, x @ [[1.0, 2.0], [3.0, -1.0]]])  # output 0 kept; the rest span 2
    assert output_rank(y, keep_outputs=(0,)) == 2
    with pytest.raises(ValueError, match="output_components=3 exceeds the 2 independent directions"):
        SpecializedMappings(2, 3, output_components=3, keep_outputs=(0,), rng=0).fit(x, y)
    with pytest.raises(ValueError, match="output_components=3 exceeds the 2 independent directions"):
        SpecializedMappings(1, 3, output_components=3, rng=0).fit(x[:3], y[:3] + rng.normal(size=(3, 5)))


def test_the_first_system_chooses_its_restart_on_held_out_points():
    """Restarts whose held-out and training scores rank them in opposite orders: the default keeps
    the best held-out one, selection="training" the best on the training points (on plain data the
    two rules pick the same restart, so this is what tells them apart)."""
    rng = np.random.default_rng(0)
    x = rng.uniform(-1, 1, (200, 1))
    y = np.where(rng.integers(2, size=(200, 1)) == 0, x, -x)
    held = (x[150:], y[150:])
    model = FirstSystem(2, 3, max_iter=20, n_init=2, rng=0).fit(x[:150], y[:150], validation=held)
    assert len(model.validation_history_) == 1  # the held-out points score the restart kept
    assert model.validation_history_[0] == pytest.approx(model.log_likelihood(*held))

    def opposed(cls):
        class Opposed(cls):  # restart i: held-out score -i, training score +i
            def _opposed(self, run):
                self.runs = [*getattr(self, "runs", []), run]
                return dataclasses.replace(run, score=-len(self.runs), training_score=len(self.runs))

            def _fit_once(self, *args):  # case 2
                return self._opposed(super()._fit_once(*args))

            def _fit_joint(self, *args):  # case 1
                return self._opposed(super()._fit_joint(*args))

        return Opposed

    for cls, settings in ((FirstSystem, {"n_hidden": 3, "max_iter": 20}), (SpecializedMappings, {"case": 1})):
        for selection, kept in (("validation", 0), ("training", -1)):
            fitted = opposed(cls)(2, n_init=3, selection=selection, rng=0, **settings)
            fitted.fit(x[:150], y[:150], validation=held)
            np.testing.assert_array_equal(
                fitted.priors_, fitted.runs[kept].priors, err_msg=f"{cls.__name__} {selection}"
            )
            assert not np.array_equal(fitted.runs[0].priors, fitted.runs[-1].priors)  # the restarts differ


def test_a_diverged_restart_never_wins_and_all_diverged_is_an_error():
    """A restart whose score is NaN (diverged) must not block the later ones, as NaN > x never is;
    when every restart diverges, fit says so instead of returning NaN parameters."""
    x, y = _two_lines(200, np.random.default_rng(8))

    class Diverges(SpecializedMappings):
        def __init__(self, *args, diverged=(0,), **kwargs):
            super().__init__(*args, **kwargs)
            self.diverged, self.runs = diverged, []

        def _fit_once(self, *args):
            run = super()._fit_once(*args)
            self.runs.append(run)
            return dataclasses.replace(run, score=np.nan) if len(self.runs) - 1 in self.diverged else run

    settings = {"m_step_iters": 5, "max_iter": 30, "n_init": 3, "rng": 0}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)  # short fits: only the choice among them matters
        model = Diverges(2, 3, **settings).fit(x, y)
    best = max(model.runs[1:], key=lambda run: run.score)  # the first diverged
    np.testing.assert_array_equal(model.priors_, best.priors)
    assert not np.array_equal(model.priors_, model.runs[0].priors)
    with pytest.raises(FloatingPointError, match="EM diverged in every one of the 3 restart"):
        Diverges(2, 3, diverged=(0, 1, 2), **settings).fit(x, y)


def test_a_refit_without_components_forgets_the_explained_variance():
    x, y = _two_lines(200, np.random.default_rng(5))
    outputs = np.column_stack([y, 2 * y - 1])
    model = SpecializedMappings(2, 3, m_step_iters=5, max_iter=25, output_components=1, rng=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)  # short fits: only the attributes matter
        model.fit(x, outputs)
        assert model.explained_variance_ratio_.shape == (1,)
        model.output_components = None
        model.fit(x, outputs)
    assert model.output_basis_ is None and not hasattr(model, "explained_variance_ratio_")


def test_constant_outputs_cannot_seed_the_maps():
    with pytest.raises(ValueError, match="outputs have only 1 distinct values; expected at least n_centres=2"):
        SpecializedMappings(2, init="outputs").fit(np.arange(10.0), np.zeros(10))


def test_held_out_set_given_apart():
    x, y = _two_lines(200, np.random.default_rng(8))
    x_held, y_held = _two_lines(100, np.random.default_rng(9))
    model = SpecializedMappings(2, 3, m_step_iters=5, max_iter=40, rng=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)  # stopping or not, the history is kept
        model.fit(x, y, validation=(x_held, y_held))
    assert len(model.validation_history_) == model.n_iter_
    # The last held-out figure is the held-out log-likelihood of the parameters at that iteration;
    # the kept parameters are the best held-out ones, so none of the history beats them by much.
    assert model.log_likelihood(x_held, y_held) >= max(model.validation_history_[model.best_iteration_ :]) - 1e-9
    with pytest.raises(ValueError, match="expected validation data shaped like the training data"):
        model.fit(x, y, validation=(np.zeros((5, 2)), np.zeros(5)))
    with pytest.raises(ValueError, match="as many validation inputs as outputs, got 5 and 4"):
        model.fit(x, y, validation=(np.zeros(5), np.zeros(4)))


def test_the_best_held_out_parameters_are_kept_not_the_last():
    """Few points and many hidden units: the held-out likelihood peaks after annealing and then
    falls; EM stops on it and keeps the parameters of the peak."""
    x, y = _two_lines(30, np.random.default_rng(8))
    x_held, y_held = _two_lines(100, np.random.default_rng(9))
    model = SpecializedMappings(2, 30, m_step_iters=5, max_iter=60, rng=0).fit(x, y, validation=(x_held, y_held))
    history = np.array(model.validation_history_)
    temperatures = np.maximum(model.final_temperature, model.temperature * model.temperature_decay ** np.arange(60))
    annealed = int(np.argmax(temperatures == model.final_temperature))  # the first iteration at T_final
    assert model.converged_ and model.best_iteration_ < model.n_iter_ - 1
    assert history[-1] < history[model.best_iteration_] - 10  # it fell far after the peak
    assert model.best_iteration_ == annealed + np.argmax(history[annealed:])
    assert model.log_likelihood(x_held, y_held) == pytest.approx(history[model.best_iteration_], abs=1e-9)


def test_weight_decay_shrinks_the_weights():
    x, y = _two_lines(200, np.random.default_rng(10))
    norms = []
    for decay in (0.0, 0.1):
        model = SpecializedMappings(2, 4, m_step_iters=10, max_iter=30, weight_decay=decay, rng=0)
        with pytest.warns(UserWarning, match="max_iter"):
            model.fit(x, y)
        norms.append(float((model._maps.w_in.detach() ** 2).sum() + (model._maps.w_out.detach() ** 2).sum()))
    assert norms[1] < 0.5 * norms[0]


def test_each_maps_weight_penalty_is_weighted_by_its_prior():
    """The partial M-step weighs map k's share of the loss by its responsibilities, about lambda_k
    of the points, and its weight decay by lambda_k too."""
    import torch

    from sma_model.maps import BatchedMaps

    maps = BatchedMaps(3, 2, 4, 1, torch.Generator().manual_seed(0), 1.0)
    per_map = [float((maps.w_in[k].detach() ** 2).sum() + (maps.w_out[k].detach() ** 2).sum()) for k in range(3)]
    priors = torch.tensor([0.6, 0.3, 0.1], dtype=torch.float64)
    assert float(maps.weight_penalty().detach()) == pytest.approx(sum(per_map), rel=1e-12)
    expected = float(np.dot(priors.numpy(), per_map))
    assert float(maps.weight_penalty(priors).detach()) == pytest.approx(expected, rel=1e-12)
    # the gradient on map k's weights is 2 lambda_k W_k
    maps.weight_penalty(priors).backward()
    np.testing.assert_allclose(maps.w_in.grad.numpy(), 2 * priors.numpy()[:, None, None] * maps.w_in.detach().numpy())


def test_em_weighs_each_maps_decay_by_its_prior(monkeypatch):
    """Every partial M-step passes the maps' current priors (M,), which sum to 1, to the penalty."""
    from sma_model.maps import BatchedMaps

    seen, penalty = [], BatchedMaps.weight_penalty

    def recorded(self, map_weights=None):
        seen.append(None if map_weights is None else map_weights.detach().numpy().copy())
        return penalty(self, map_weights)

    monkeypatch.setattr(BatchedMaps, "weight_penalty", recorded)
    x, y = _two_lines(200, np.random.default_rng(10))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        SpecializedMappings(2, 4, max_iter=5, weight_decay=0.01, rng=0).fit(x, y)
    assert seen and all(w is not None and w.shape == (2,) and abs(w.sum() - 1) < 1e-9 for w in seen)
    assert not np.allclose(seen[-1], 0.5)  # the priors EM found, not equal shares


def test_the_mfa_command_runs_a_cell(tmp_path, capsys):
    import json

    from sma_model import mfa

    figures = mfa.main(["--maps", "2", "--hidden", "3", "--n-init", "1", "--max-iter", "5", "--out", str(tmp_path)])
    last = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert last["cells_compared"] == 1 and last["cells"][0]["thesis_rmse"] == 0.10420
    cell = last["cells"][0]
    assert set(cell["schemes"]) == {"annealed", "steep"} and cell["scheme"] in cell["schemes"]
    # The restart kept is the one with the best held-out score, never chosen by the test points.
    assert cell["held_out_rmse"] == min(scheme["held_out_rmse"] for scheme in cell["schemes"].values())
    assert cell["test_rmse"] == cell["schemes"][cell["scheme"]]["test_rmse"]
    # Two maps for three functions: no fit beats the bound (on 750 test points, up to sampling).
    assert cell["test_rmse"] > 0.9 * cell["lower_bound_rmse"] > 0.1
    assert figures["best_test_rmse"] == last["best_test_rmse"] > 0
    assert (tmp_path / "mfa_maps.png").exists() and (tmp_path / "mfa_log_likelihood.png").exists()


def test_the_mfa_command_checks_its_numbers_and_folder_before_fitting(tmp_path, capsys):
    from sma_model import mfa

    (tmp_path / "a file").write_text("")
    for argv, message in [
        (["--n-init", "0"], "argument --n-init: expected a whole number of at least 1, got 0"),
        (["--maps", "0"], "argument --maps: expected a whole number of at least 1, got 0"),
        (["--seed", "-1"], "argument --seed: expected a whole number of at least 0, got -1"),
        (["--out", str(tmp_path / "a file")], f"argument --out: {tmp_path / 'a file'} is a file, not a folder"),
    ]:
        with pytest.raises(SystemExit):
            mfa.main(["--maps", "2", "--hidden", "3", *argv])
        assert message in capsys.readouterr().err


def test_the_commands_numbers_are_usage_errors(capsys):
    from sma_env import bench
    from sma_model import benchmark
    from trackers import bench as tracker_bench
    from trackers import compare, mirror

    for main, argv, message in [
        (benchmark.main, ["--maps", "0"], "argument --maps: expected a whole number of at least 1"),
        (benchmark.main, ["--seed", "-1"], "argument --seed: expected a whole number of at least 0"),
        (benchmark.main, ["--weight-decay", "inf"], "argument --weight-decay: expected a finite number"),
        (benchmark.main, ["--em-tol", "-0.1"], "argument --em-tol: expected a finite number of at least 0"),
        (benchmark.main, ["--em-max-iter", "0"], "argument --em-max-iter: expected a whole number of at least 1"),
        (benchmark.main, ["--temperature", "0.5"], "argument --temperature: expected a finite number of at least 1"),
        (benchmark.main, ["--final-temperature", "0"], "argument --final-temperature: expected a number in"),
        (benchmark.main, ["--feedback-hidden", "0"], "argument --feedback-hidden: expected a whole number of at least"),
        (benchmark.main, ["--deep-hidden", "64"], "--deep-hidden shapes the larger MLP: add --deep"),  # was ignored
        (benchmark.main, ["--features", "moments", "--sc-bandwidth-scale", "0.5"], "it needs --features shape_context"),
        (bench.main, ["--steps", "0"], "argument --steps: expected a whole number of at least 1"),
        (bench.main, ["--renderers", "--batch-sizes", "0"], "argument --batch-sizes: expected a whole number"),
        (compare.main, ["--views", "0"], "argument --views: expected a whole number of at least 1"),
        (compare.main, ["--components", "0"], "argument --components: expected a whole number of at least 1"),
        (compare.main, ["--kit-seed", "-1"], "argument --kit-seed: expected a whole number of at least 0"),
        (mirror.main, ["--train-views", "0"], "argument --train-views: expected a whole number of at least 1"),
        (tracker_bench.main, ["--threads", "0"], "argument --threads: expected a whole number of at least 1"),
    ]:
        with pytest.raises(SystemExit):
            main(argv)
        assert message in capsys.readouterr().err


def test_mfa_lower_bound():
    from sma_model.mfa import function_values, lower_bound_rmse

    assert lower_bound_rmse(3) == lower_bound_rmse(7) == 0.0
    # Brute force at a few inputs: the best pair of values for the three function values.
    x = np.linspace(0, 1, 41)
    values = np.stack([function_values(x, np.full(41, k)) for k in range(3)], axis=1)  # (41, 3)
    candidates = np.linspace(-1, 1, 401)
    cost = (values[:, :, None] - candidates) ** 2  # (41, 3, C)
    best = np.min(np.minimum(cost[:, :, :, None], cost[:, :, None, :]).mean(axis=1), axis=(1, 2))
    np.testing.assert_allclose(np.sqrt(best.mean()), lower_bound_rmse(2, grid_size=41), rtol=0.02)


def test_mfa_data_follow_the_thesis_f1():
    from sma_model.mfa import function_values, make_data

    x = np.linspace(0, 1, 5)
    np.testing.assert_allclose(function_values(x, np.zeros(5, int)), 0.2397 * (np.cos(20 * x) - np.cos(5 * x)) + 0.4377)
    inputs, outputs = make_data(750, np.random.default_rng(0))
    assert inputs.shape == outputs.shape == (750,) and 0 <= inputs.min() and inputs.max() <= 1


def test_case_1_exact_em_never_lowers_the_likelihood():
    """Without annealing, EM for the joint Gaussian mixture is exact: the likelihood never falls."""
    x, y = _two_lines(400, np.random.default_rng(2))
    model = SpecializedMappings(3, case=1, temperature=1.0, init="random", tol=1e-9, max_iter=60, rng=0)
    with pytest.warns(UserWarning, match="max_iter"):
        model.fit(x, y)
    history = np.array(model.log_likelihood_history_)
    assert np.all(np.diff(history) >= -1e-9)
    assert history[-1] > history[0] + 0.1


def test_case_1_stops_on_the_iterations_since_annealing_ended():
    """As in case (2), the training rule averages only the iterations at the final temperature, so
    the annealing's own changes neither trigger nor hold back the stop: it comes at least
    ``patience`` + 1 iterations after annealing ends."""
    x, y = _two_lines(400, np.random.default_rng(2))
    model = SpecializedMappings(3, case=1, temperature=4.0, temperature_decay=0.8, tol=0.05, rng=0).fit(x, y)
    annealed = int(np.ceil(np.log(1 / 4.0) / np.log(0.8)))  # the first iteration at T = 1
    assert model.converged_ and annealed + model.patience + 1 <= model.n_iter_ <= annealed + model.patience + 2


def test_case_1_recovers_a_piecewise_linear_map():
    """y = 2x + 1 left of 0 and 1 - x right of it: each mixture component takes one piece."""
    x = np.random.default_rng(3).uniform(-1, 1, 600)
    y = np.where(x < 0, 2 * x + 1, 1 - x)
    model = SpecializedMappings(2, case=1, init="joint", rng=0).fit(x, y)
    left, right = np.linspace(-0.9, -0.2, 5), np.linspace(0.2, 0.9, 5)
    for grid, truth in ((left, 2 * left + 1), (right, 1 - right)):
        hypotheses = model.hypotheses(grid)[..., 0]  # (5, 2)
        assert np.abs(hypotheses - truth[:, None]).max(axis=0).min() < 0.02


def test_mlp_em_likelihood_rises_overall():
    x, y = _two_lines(400, np.random.default_rng(4))
    model = SpecializedMappings(2, 4, m_step_iters=10, temperature=1.0, init="random", rng=0).fit(x, y)
    history = model.log_likelihood_history_
    assert history[-1] > history[0] + 0.5


def test_outputs_reduced_by_pca():
    """Three outputs on a line in output space: one principal component carries them all."""
    x, y = _two_lines(300, np.random.default_rng(5))
    outputs = np.column_stack([y, 2 * y - 1, -y])
    model = SpecializedMappings(2, 4, m_step_iters=20, init="joint", output_components=1, rng=0).fit(x, outputs)
    assert model.covariances_.shape == (2, 1, 1) and model.explained_variance_ratio_[0] > 0.999
    hypotheses = model.hypotheses(np.array([0.5]))[0]  # (2, 3)
    np.testing.assert_allclose(hypotheses[:, 1], 2 * hypotheses[:, 0] - 1, atol=1e-9)
    with pytest.raises(ValueError, match="exceeds the 3 outputs"):
        SpecializedMappings(2, output_components=4).fit(x, outputs)


def test_first_system_is_a_baseline_em_improves_on():
    from sma_model.first_system import FirstSystem

    x, y = _two_lines(400, np.random.default_rng(6))
    first = FirstSystem(2, 4, max_iter=200, rng=0).fit(x, y)
    assert first.n_iter_ == 1 and first.hypotheses(x).shape == (400, 2, 1)
    em = SpecializedMappings(2, 4, m_step_iters=20, init="outputs", rng=0).fit(x, y)
    assert em.log_likelihood(x, y) > first.log_likelihood(x, y)
    decayed = FirstSystem(2, 4, max_iter=200, weight_decay=0.1, rng=0).fit(x, y)
    assert decayed._maps.weight_penalty() < 0.5 * first._maps.weight_penalty()  # the setting is applied


def test_train_command_end_to_end(tmp_path, capsys, monkeypatch):
    import json

    from sma_model import train
    from sma_model.persistence import load_model

    fitted_on = []  # the silhouettes the features (a codebook, for shape contexts) are fitted on

    def fit_features(kind, silhouettes, rng):
        fitted_on.append(len(silhouettes))
        return features_of(kind, silhouettes, rng)

    features_of = train.fit_features
    monkeypatch.setattr(train, "fit_features", fit_features)
    out = tmp_path / "models" / "sma.npz"  # a folder --out makes
    argv = ["walk", "squat", "--views", "4", "--frames-per-clip", "20", "--features", "moments", "--maps", "3"]
    argv += ["--cluster-on", "markers"]  # EM starts from clusters of the joints' image positions
    summary = train.main([*argv, "--hidden", "5", "--max-iter", "20", "--cache-dir", str(tmp_path), "--out", str(out)])
    last = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert last == summary and summary["pairs"] + summary["test_pairs"] == 2 * 20 * 4
    assert summary["feature_seconds"] <= summary["dataset_seconds"]  # the rendering is timed apart: 160 frames
    assert fitted_on == [summary["pairs"]]  # not the held-out frames
    assert 0 < summary["mo"]["angle_error_deg"] < 90 and summary["mo"]["mpjpe_mm"] > 0
    saved = load_model(out)
    assert saved.pose_layout[0] == "heading.cos" and saved.settings == {"features": "moments", "cluster_on": "markers"}
    assert saved.feedback is not None and saved.features is None  # moments need no codebook


def test_train_holds_out_whole_frames_with_all_their_views():
    """Without --test-clips a tenth of the frames is held out, each with every view it was rendered
    from, so that no held-out pose is seen in training from another side."""
    from sma_model.train import held_out_rows

    class Pairs:  # what held_out_rows reads of a dataset: 2 clips of 40 frames, each from 3 views
        clips, frames = np.repeat([0, 1], 40 * 3), np.tile(np.repeat(np.arange(40), 3), 2)

        def __len__(self):
            return len(self.clips)

    pairs = Pairs()
    clips, frames = pairs.clips, pairs.frames
    train_rows, test_rows, test = held_out_rows(pairs, None, np.random.default_rng(0))
    assert test is pairs and len(test_rows) == 8 * 3 and len(train_rows) + len(test_rows) == len(clips)
    held = set(zip(clips[test_rows], frames[test_rows]))
    assert len(held) == 8 and not held & set(zip(clips[train_rows], frames[train_rows]))
    again = held_out_rows(pairs, None, np.random.default_rng(0))[1]
    np.testing.assert_array_equal(again, test_rows)  # the seed decides
    other = held_out_rows(pairs, None, np.random.default_rng(1))[1]
    assert len(other) == len(test_rows) and not np.array_equal(other, test_rows)
    given = held_out_rows(pairs, pairs, np.random.default_rng(0))
    assert len(given[0]) == len(given[1]) == len(clips)  # test clips given: every pair of each set


def test_train_command_usage_errors(tmp_path, capsys, other_skeleton_bvh):
    from sma_model import train

    for argv, message in [
        (["walk", "--views", "0"], "argument --views: expected a whole number of at least 1, got 0"),
        ([str(tmp_path / "absent.bvh")], "clips: no such file"),
        (["walk", "--weight-decay", "nan"], "argument --weight-decay: expected a finite number"),
        (["walk", "--out", str(tmp_path)], f"argument --out: {tmp_path} is a folder; expected a file name"),
        (["walk", "--test-clips", str(other_skeleton_bvh)], "--test-clips: their skeleton differs"),
        (["walk", str(other_skeleton_bvh)], "must share a skeleton"),
        (["walk", "--views", "1", "--frames-per-clip", "1"], "no training pairs are left"),
        (["walk", "--test-views", "4"], "--test-views sets the viewpoints of --test-clips: give those too"),
    ]:
        with pytest.raises(SystemExit) as exit_info:
            train.main([*argv, "--cache-dir", str(tmp_path)])
        assert exit_info.value.code == 2 and message in capsys.readouterr().err


def test_benchmark_scores_the_truth_as_zero(tmp_path):
    from sma_env import SilhouettePoseEnv
    from sma_env.dataset import build_dataset
    from sma_model.benchmark import evaluate

    data = build_dataset(["walk", "kick"], 4, max_frames_per_clip=5, cache_dir=tmp_path, progress=False)
    env = SilhouettePoseEnv(clips=["walk"], viewpoints=1)
    scores = evaluate(env, data.poses, data)
    assert scores == {
        "angle_error_deg": 0.0,
        "heading_error_deg": 0.0,
        "mpjpe_mm": 0.0,
        "mpjpe_mirror_mm": 0.0,
        "marker_error_pct_height": 0.0,
    }
    wrong = data.poses.copy()
    wrong[:, 2:] += 0.1
    turned = np.arctan2(data.poses[:, 1], data.poses[:, 0]) - np.radians(170.0)  # across +-180 for some
    wrong[:, 0], wrong[:, 1] = np.cos(turned), np.sin(turned)
    scores = evaluate(env, wrong, data)
    assert all(value > 0 for value in scores.values()) and scores["heading_error_deg"] == 170.0


def test_pose_space_floors_are_zero_when_the_test_poses_were_trained_on(tmp_path):
    from sma_env import SilhouettePoseEnv
    from sma_env.dataset import build_dataset
    from sma_model.benchmark import pose_space_floors

    data = build_dataset(["walk", "kick"], 4, max_frames_per_clip=8, cache_dir=tmp_path, progress=False)
    env = SilhouettePoseEnv(clips=["walk"], viewpoints=1)
    floors = pose_space_floors(env, data, data)
    assert floors["nearest training pose, true heading"]["angle_error_deg"] == 0.0
    assert floors["training mean pose, true heading"]["angle_error_deg"] > 1.0


def test_the_mirror_floor_is_half_the_mirrors_distance(tmp_path):
    from sma_env import SilhouettePoseEnv
    from sma_env.ambiguity import mirror_distances
    from sma_env.dataset import build_dataset
    from sma_model.benchmark import mirror_floor

    data = build_dataset(["walk"], 4, max_frames_per_clip=None, cache_dir=tmp_path, progress=False)
    env = SilhouettePoseEnv(clips=["walk"], viewpoints=4)
    floor = mirror_floor(env, data)
    distances = [mirror_distances(env, 0, view) for view in range(4)]  # the same frames, drawn another way
    expected = np.mean(np.concatenate([d["mirror_angle_deg"] for d in distances])) / 2
    assert floor["angle_error_deg"] == pytest.approx(expected, abs=1e-3)
    assert floor["heading_error_deg"] == pytest.approx(45.0, abs=1e-9)  # four views a quarter turn apart
    assert "mpjpe_mirror_mm" not in floor  # the mirror is at no distance from itself: no floor


def test_the_oracle_picks_the_hypothesis_nearest_the_truth():
    from sma_env import SilhouettePoseEnv
    from sma_model.benchmark import nearest_hypotheses

    env = SilhouettePoseEnv(clips=["walk"], viewpoints=1)
    truth = env.codec.encode(np.zeros((3, env.codec.skeleton.n_joints, 3)), np.zeros(3))
    hypotheses = np.repeat(truth[:, None], 3, axis=1)
    hypotheses[:, :, 2:] += np.array([0.3, 0.05, 0.2])[None, :, None]  # map 1 is nearest everywhere
    hypotheses[2, 0, 2:] = truth[2, 2:]  # but on the third input map 0 is the truth itself
    chosen = nearest_hypotheses(env, hypotheses, truth)
    np.testing.assert_array_equal(chosen, hypotheses[[0, 1, 2], [1, 1, 0]])


def test_benchmark_figures_over_seeds():
    from sma_model.benchmark import over_seeds

    def run(angle, seconds):
        return {
            "results": {"SMA-MO": {"angle_error_deg": angle, "mpjpe_mm": 10 * angle}},
            "training": {"SMA-MO": {"angle_error_deg": angle - 2}},
            "fit_seconds": {"sma": seconds},
            "em_iterations": {"sma": int(seconds)},
            "ridge_alpha": 10.0**seconds,
            "feature_seconds": 1.0,
        }

    assert over_seeds([run(9.0, 3.0)]) == run(9.0, 3.0)
    summary = over_seeds([run(9.0, 3.0), run(10.0, 5.0)])
    assert summary["results"]["SMA-MO"] == {"angle_error_deg": 9.5, "mpjpe_mm": 95.0}
    assert summary["results_std"]["SMA-MO"]["angle_error_deg"] == 0.5
    assert summary["training"]["SMA-MO"] == {"angle_error_deg": 7.5}
    assert summary["training_std"]["SMA-MO"] == {"angle_error_deg": 0.5}
    assert summary["fit_seconds"] == {"sma": 4.0} and len(summary["per_seed"]) == 2
    assert summary["em_iterations"] == {"sma": [3, 5]} and summary["ridge_alpha"] == [1e3, 1e5]


def test_kept_outputs_stay_whole_beside_the_components():
    """A low-variance output that PCA would drop (like a pose's heading pair among a hundred
    angles) is kept exactly when named in keep_outputs."""
    rng = np.random.default_rng(7)
    x = rng.uniform(-1, 1, (300, 1))
    outputs = np.column_stack([0.01 * np.sign(x[:, 0]), x[:, 0], 2 * x[:, 0], -x[:, 0]])
    model = SpecializedMappings(2, 4, m_step_iters=20, output_components=1, keep_outputs=(0,), rng=0).fit(x, outputs)
    assert model.output_basis_.shape == (2, 4) and model.output_basis_[0, 0] == 1.0
    estimate = model.hypotheses(np.array([[0.5], [-0.5]]))  # (2, M, 4)
    assert np.abs(estimate[:, :, 0] - np.array([[0.01], [-0.01]])).min(axis=1).max() < 0.005


def test_the_m_step_priors_are_the_mean_responsibilities():
    responsibilities = np.array([[1.0, 0.0], [1.0, 0.0], [0.8, 0.2], [0.0, 1.0]])  # eq. 3.15
    outputs = np.arange(4.0)[:, None]
    priors, _ = closed_form_m_step(responsibilities, outputs, np.zeros((2, 4, 1)), 1e-6)
    np.testing.assert_allclose(priors, [0.7, 0.3], atol=1e-9)


def test_annealing_raises_the_posterior_to_one_over_the_decaying_temperature():
    """Eq. 3.17: r_ik^(1/T) renormalised over k, with T = max(1, T_0 decay^t) by default."""
    rng = np.random.default_rng(0)
    log_joint = rng.normal(0, 3, (6, 4))
    posterior = np.exp(log_joint) / np.exp(log_joint).sum(axis=1, keepdims=True)
    model = SpecializedMappings(4, temperature=8.0, temperature_decay=0.5)
    for iteration, temperature in [(0, 8.0), (1, 4.0), (2, 2.0), (3, 1.0), (7, 1.0)]:
        annealed = posterior ** (1 / temperature)
        responsibilities, used = model._anneal(log_joint, iteration)
        assert used == temperature
        np.testing.assert_allclose(responsibilities, annealed / annealed.sum(axis=1, keepdims=True), rtol=1e-12)


def test_annealing_below_one_goes_on_towards_binary_ownership():
    """With final_temperature < 1, T decays past 1 to it (the thesis' low temperatures), the
    responsibilities sharpen beyond EM's own, and the stopping rules wait for T to reach it."""
    rng = np.random.default_rng(0)
    log_joint = rng.normal(0, 3, (6, 4))
    model = SpecializedMappings(4, temperature=8.0, temperature_decay=0.5, final_temperature=0.25)
    assert [model._anneal(log_joint, t)[1] for t in (0, 3, 4, 5, 9)] == [8.0, 1.0, 0.5, 0.25, 0.25]
    own, sharper = model._anneal(log_joint, 3)[0], model._anneal(log_joint, 9)[0]
    assert (sharper.max(axis=1) > own.max(axis=1)).all() and (sharper.argmax(1) == own.argmax(1)).all()

    x, y = _two_lines(400, np.random.default_rng(0))
    for final, reached in ((1.0, 4), (0.1, 11)):  # 4 * 0.7^t falls to 1 at t = 4, to 0.1 at t = 11
        fitted = SpecializedMappings(
            2, 4, m_step_iters=20, init="joint", temperature=4.0, temperature_decay=0.7, final_temperature=final, rng=1
        ).fit(x, y)
        assert fitted.best_iteration_ >= reached and fitted.n_iter_ >= reached + fitted.patience
        grid = np.linspace(-0.9, 0.9, 7)
        nearest = np.abs(fitted.hypotheses(grid)[:, None, :, 0] - np.stack([2 * grid + 1, -grid], 1)[:, :, None])
        assert nearest.min(axis=2).max() < 0.05  # both lines found


def test_the_final_temperature_is_checked():
    for final in (0, 1.5, float("nan"), "0.1"):
        with pytest.raises(ValueError, match="final_temperature must be"):
            SpecializedMappings(2, final_temperature=final).fit(np.zeros((10, 1)), np.zeros((10, 1)))
    with pytest.raises(ValueError, match="temperature must be a finite number of at least 1, got 0.5"):
        SpecializedMappings(2, temperature=0.5).fit(np.zeros((10, 1)), np.zeros((10, 1)))


def test_reconstruct_is_the_projection_onto_the_kept_components():
    """Outputs through the maps' output space and back: the standardised outputs' orthogonal
    projection onto their leading principal directions (computed here by SVD), and the outputs
    themselves when every component is kept."""
    rng = np.random.default_rng(11)
    x = rng.normal(size=(200, 2))
    outputs = rng.normal(size=(200, 4)) @ np.diag([3.0, 2.0, 0.5, 0.1]) + [1.0, -2.0, 0.0, 5.0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)  # two iterations: the maps do not matter here
        full = SpecializedMappings(1, 2, max_iter=2, rng=0).fit(x, outputs)
        reduced = SpecializedMappings(1, 2, max_iter=2, output_components=2, rng=0).fit(x, outputs)
    np.testing.assert_allclose(full.reconstruct(outputs), outputs, atol=1e-12)
    mean, std = outputs.mean(0), outputs.std(0)
    scaled = (outputs - mean) / std
    directions = np.linalg.svd(scaled - scaled.mean(0), full_matrices=False)[2][:2]
    expected = (scaled @ directions.T @ directions) * std + mean
    np.testing.assert_allclose(reduced.reconstruct(outputs), expected, atol=1e-9)
    assert np.abs(reduced.reconstruct(outputs) - outputs).max() > 0.1  # two components drop something
    with pytest.raises(ValueError, match="expected outputs with 4 entries, got 3"):
        reduced.reconstruct(outputs[:, :3])
    with pytest.raises(RuntimeError, match="not fitted"):
        SpecializedMappings(1, 2).reconstruct(outputs)


def test_the_first_system_weighs_each_maps_decay_by_its_clusters_share():
    """Two clusters of one function, a tenth of the points in one: with each map's decay weighted
    by its share, as in EM's M-step, each map is held back against its own points alike and both
    fit about as well (unweighted, the small cluster's map was shrunk nine times as hard: 0.42
    against 0.14 RMSE)."""
    rng = np.random.default_rng(0)
    x = rng.uniform(-1, 1, (400, 2))
    y = np.column_stack([np.sin(2 * x[:, 0]) + x[:, 1], x[:, 0] * x[:, 1]])
    group = np.zeros((400, 1))
    group[:40] = 10.0
    model = FirstSystem(2, 5, max_iter=200, weight_decay=0.01, rng=0).fit(x, y, cluster_on=group)
    small = int(np.argmin(model.priors_))
    hypotheses = model.hypotheses(x)
    rmse_small = np.sqrt(np.mean((hypotheses[:40, small] - y[:40]) ** 2))
    rmse_large = np.sqrt(np.mean((hypotheses[40:, 1 - small] - y[40:]) ** 2))
    assert np.allclose(np.sort(model.priors_), [0.1, 0.9], atol=0.02) and rmse_small < 1.5 * rmse_large


def test_cluster_on_sets_the_groups_the_first_system_and_em_start_from():
    """The thesis clusters the joints' image positions, not the poses; ``cluster_on`` says what to
    cluster. Groups of 30 % and 70 % that the outputs do not show come back as the priors."""
    rng = np.random.default_rng(0)
    x, y = rng.uniform(-1, 1, (200, 2)), rng.uniform(-1, 1, (200, 1))
    group = (np.arange(200) < 60).astype(float)[:, None]
    first = FirstSystem(2, 3, max_iter=5, rng=0).fit(x, y, validation=(x, y), cluster_on=group)
    np.testing.assert_allclose(np.sort(first.priors_), [0.3, 0.7])
    by_outputs = FirstSystem(2, 3, max_iter=5, rng=0).fit(x, y, validation=(x, y))
    assert abs(np.sort(by_outputs.priors_)[0] - 0.3) > 0.05
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        em = SpecializedMappings(2, 3, max_iter=1, temperature=1.0, rng=0)
        em.fit(x, y, validation=(x, y), cluster_on=group)
    np.testing.assert_allclose(np.sort(em.priors_), [0.3, 0.7], atol=0.05)  # one EM step from those groups


def test_cluster_on_is_checked():
    x, y = np.zeros((20, 2)) + np.arange(20)[:, None], np.arange(20.0)
    with pytest.raises(ValueError, match="a cluster_on row per input, got 19 for 20"):
        SpecializedMappings(2, 3, max_iter=2).fit(x, y, cluster_on=np.zeros((19, 1)))
    with pytest.raises(ValueError, match="cluster_on replaces the outputs of init='outputs', got init='random'"):
        SpecializedMappings(2, 3, max_iter=2, init="random").fit(x, y, cluster_on=np.zeros((20, 1)))
    with pytest.raises(ValueError, match="expected finite cluster_on"):
        SpecializedMappings(2, 3, max_iter=2).fit(x, y, cluster_on=np.full((20, 1), np.nan))


def test_the_deep_regressor_fits_what_a_line_cannot_and_repeats_with_its_seed():
    from sma_model.deep import DeepRegressor

    rng = np.random.default_rng(3)
    x = rng.uniform(-1, 1, size=(400, 2))
    y = np.column_stack([np.abs(x[:, 0]) + x[:, 1] ** 2, np.sin(3 * x[:, 0])])
    design = np.hstack([x, np.ones((len(x), 1))])
    linear = design @ np.linalg.lstsq(design, y, rcond=None)[0]
    import torch

    global_state = torch.get_rng_state()
    model = DeepRegressor(32, 2, epochs=100, batch_size=32, learning_rate=1e-2, rng=0).fit(x, y)
    assert torch.equal(torch.get_rng_state(), global_state)  # it draws from its own stream only
    fitted = model.predict(x)
    assert fitted.shape == y.shape and fitted.dtype == np.float64
    assert np.sqrt(np.mean((fitted - y) ** 2)) < 0.1 * np.sqrt(np.mean((linear - y) ** 2))
    assert model.loss_curve_.shape == (100,) and model.loss_curve_[-1] < 0.1 * model.loss_curve_[0]
    again = DeepRegressor(32, 2, epochs=100, batch_size=32, learning_rate=1e-2, rng=0).fit(x, y).predict(x)
    np.testing.assert_array_equal(again, fitted)
    other = DeepRegressor(32, 2, epochs=100, batch_size=32, learning_rate=1e-2, rng=1).fit(x, y).predict(x)
    assert not np.array_equal(other, fitted)
    sigmoids = DeepRegressor(32, 1, epochs=100, batch_size=32, learning_rate=1e-2, activation="sigmoid", rng=0)
    assert isinstance(sigmoids.fit(x, y).network_[1], torch.nn.Sigmoid) and len(sigmoids.network_) == 3
    assert np.sqrt(np.mean((sigmoids.predict(x) - y) ** 2)) < 0.5 * np.sqrt(np.mean((linear - y) ** 2))


def test_the_deep_regressor_refuses_bad_settings_and_inputs():
    from sma_model.deep import DeepRegressor

    x, y = np.zeros((10, 3)), np.zeros((10, 2))
    with pytest.raises(RuntimeError, match="not fitted yet"):
        DeepRegressor().predict(x)
    for settings, message in [
        ({"n_hidden": 0}, "n_hidden must be a positive whole number"),
        ({"n_layers": 1.5}, "n_layers must be a positive whole number"),
        ({"epochs": True}, "epochs must be a positive whole number"),
        ({"learning_rate": -1.0}, "learning_rate must be a finite positive number"),
        ({"learning_rate": float("nan")}, "learning_rate must be a finite positive number"),
        ({"learning_rate": float("inf")}, "learning_rate must be a finite positive number"),
        ({"batch_size": 0}, "batch_size must be a positive whole number"),
        ({"activation": "tanh"}, r"activation must be one of \('relu', 'sigmoid'\), got 'tanh'"),
    ]:
        with pytest.raises(ValueError, match=message):
            DeepRegressor(**settings).fit(x, y)
    with pytest.raises(ValueError, match="as many inputs as outputs, got 10 and 9"):
        DeepRegressor().fit(x, y[:9])
    with pytest.raises(ValueError, match="expected finite inputs"):
        DeepRegressor().fit(np.full((10, 3), np.nan), y)
    with pytest.raises(ValueError, match="expected finite outputs"):
        DeepRegressor().fit(x, np.full((10, 2), np.inf))
    model = DeepRegressor(4, 1, epochs=1, rng=0).fit(x, y)
    with pytest.raises(ValueError, match="expected inputs with 3 columns, as in fit, got 2"):
        model.predict(np.zeros((1, 2)))


def test_the_benchmarks_deep_row_leaves_every_other_figure_as_it_was(tmp_path, monkeypatch):
    from sma_env import SilhouettePoseEnv
    from sma_env.dataset import build_dataset
    from sma_model import benchmark
    from sma_model.benchmark import DEEP, run_features

    monkeypatch.setattr(benchmark, "TRAINING_CHECK", 20)  # fewer than the pairs: chosen by the run's generator

    train = build_dataset(["walk", "kick"], 4, max_frames_per_clip=12, cache_dir=tmp_path, progress=False)
    test = build_dataset(["run"], 2, max_frames_per_clip=6, cache_dir=tmp_path, progress=False)
    env = SilhouettePoseEnv(clips=["run"], viewpoints=1)
    small = ["--components", "4", "--maps", "2", "--hidden", "3", "--em-max-iter", "3", "--samples", "5"]
    small += ["--no-rendered-feedback", "--deep-layers", "1", "--deep-hidden", "8", "--deep-activation", "sigmoid"]

    def run(deep):
        args = benchmark.build_parser().parse_args(small + ["--deep"] * deep)
        return run_features("moments", train, test, env, np.random.default_rng(0), args)

    without, with_deep = run(False), run(True)
    assert DEEP not in without["results"] and DEEP in with_deep["results"] and DEEP in with_deep["training"]
    for table in ("results", "training"):
        assert {k: v for k, v in with_deep[table].items() if k != DEEP} == without[table]


def test_a_deep_refit_that_is_interrupted_leaves_the_regressor_as_it_was(monkeypatch):
    """The scalers were replaced before training, so an interrupted refit left the old network
    behind the new data's scalers."""
    import torch

    from sma_model.deep import DeepRegressor

    rng = np.random.default_rng(0)
    x = rng.normal(size=(64, 3))
    model = DeepRegressor(8, 1, epochs=3, batch_size=32, rng=0).fit(x, x[:, :2] ** 2)
    before, attributes = model.predict(x), sorted(vars(model))

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(torch.optim.Adam, "step", interrupted)
    with pytest.raises(KeyboardInterrupt):
        model.fit(100 + 10 * x, x[:, :2])
    np.testing.assert_array_equal(model.predict(x), before)
    assert sorted(vars(model)) == attributes
