"""SMA inference with feedback: mean output, multiple sampling, the weighted sample set."""

import numpy as np
import pytest

from sma_model.feedback import LearnedFeedback, RenderedFeedback, feedback_costs, residual_covariance
from sma_model.mappings import SpecializedMappings


class CubeFeedback:
    """An exact feedback for outputs y = cbrt(x) branches: zeta(y) = y**3 (a known function)."""

    def __init__(self, variance=1e-3):
        self.noise_covariance_ = np.array([[variance]])

    def transform(self, poses):
        return np.asarray(poses)[:, :1] ** 3


@pytest.fixture(scope="module")
def two_branch_model():
    # Inputs x in [0.1, 1]; outputs y = x**(1/3) or y = -x**(1/3) + 3: zeta(y) = y**3 tells them apart.
    rng = np.random.default_rng(0)
    x = rng.uniform(0.1, 1.0, 500)
    y = np.where(rng.integers(2, size=500) == 0, np.cbrt(x), 3 - np.cbrt(x))
    return SpecializedMappings(2, 4, m_step_iters=20, init="joint", rng=0).fit(x, y), x, y


def test_mean_output_picks_the_hypothesis_feedback_explains(two_branch_model):
    model, _, _ = two_branch_model
    x = np.linspace(0.15, 0.95, 9)
    feedback = CubeFeedback()
    chosen = model.predict(x, feedback, method="mo")[:, 0]
    hypotheses = model.hypotheses(x)[..., 0]
    costs = feedback_costs(feedback, x[:, None], hypotheses[..., None])
    np.testing.assert_array_equal(chosen, hypotheses[np.arange(9), np.argmin(costs, axis=1)])
    # The true branch whose cube is x is y = cbrt(x): feedback picks it every time.
    np.testing.assert_allclose(chosen, np.cbrt(x), atol=0.05)
    # Without feedback the choice is one map for every input (eq. 3.46), right for at most some.
    prior = model.predict(x, method="prior")
    np.testing.assert_array_equal(prior, model.hypotheses(x)[:, model.input_independent_choice()])
    assert np.any(np.abs(prior[:, 0] - chosen) > 0.5)  # it takes the other branch where feedback does not


def test_without_feedback_the_sharpest_most_probable_map_is_chosen(two_branch_model):
    """Eq. 3.45: argmax log lambda_k - log|Sigma_k| / 2, whatever the sign of log|Sigma_k|."""
    model, _, _ = two_branch_model
    saved = model.priors_, model.covariances_
    try:
        for scale in (0.1, 10.0):  # log|Sigma| negative, then positive
            model.covariances_ = np.full((2, 1, 1), scale)
            model.priors_ = np.array([0.2, 0.8])
            assert model.input_independent_choice() == 1  # the more probable of two alike
            model.priors_ = np.array([0.5, 0.5])
            model.covariances_ = np.array([[[scale]], [[scale / 4]]])
            assert model.input_independent_choice() == 1  # the sharper of two as probable
    finally:
        model.priors_, model.covariances_ = saved


def test_a_feedback_that_gives_nan_is_an_error_not_a_choice(two_branch_model):
    model, x, _ = two_branch_model

    class Broken(CubeFeedback):
        def transform(self, poses):
            out = super().transform(poses)
            out[1] = np.nan
            return out

    with pytest.raises(ValueError, match="NaN or infinite features"):
        model.predict(x[:3], Broken(), method="mo")
    with pytest.raises(ValueError, match="at least 2 residual rows"):
        residual_covariance(np.zeros((1, 3)))
    with pytest.raises(ValueError, match="sample needs a feedback function"):
        model.sample(x[:3], None, 5)
    with pytest.raises(ValueError, match="n_samples must be a positive whole number, got True"):
        model.predict(x[:3], CubeFeedback(), method="ms", n_samples=True)


def test_weighted_output_is_the_feedback_posterior_mean(two_branch_model):
    model, _, _ = two_branch_model
    x = np.linspace(0.15, 0.95, 9)
    hypotheses = model.hypotheses(x)  # (9, 2, 1)
    for variance in (1e-3, 1e3):
        feedback = CubeFeedback(variance)
        costs = feedback_costs(feedback, x[:, None], hypotheses)
        log_weights = np.log(model.priors_) - 0.5 * costs
        weights = np.exp(log_weights - log_weights.max(axis=1, keepdims=True))
        expected = np.einsum("nm,nmd->nd", weights / weights.sum(axis=1, keepdims=True), hypotheses)
        np.testing.assert_allclose(model.predict(x, feedback, method="weighted"), expected)
    # A sharp feedback puts its weight on the mean output; a vague one falls back on the priors.
    np.testing.assert_allclose(
        model.predict(x, CubeFeedback(1e-4), method="weighted"), model.predict(x, CubeFeedback(1e-4)), atol=1e-3
    )
    np.testing.assert_allclose(
        model.predict(x, CubeFeedback(1e9), method="weighted"), np.einsum("m,nmd->nd", model.priors_, hypotheses)
    )


def test_multiple_sampling_and_the_weighted_set(two_branch_model):
    model, _, _ = two_branch_model
    x = np.array([0.2, 0.5, 0.8])
    feedback = CubeFeedback()
    samples, log_weights = model.sample(x, feedback, 200, rng=1)
    assert samples.shape == (3, 200, 1) and log_weights.shape == (3, 200)
    np.testing.assert_allclose(np.exp(log_weights).sum(axis=1), 1.0)
    again, again_weights = model.sample(x, feedback, 200, rng=1)
    np.testing.assert_array_equal(again, samples)
    np.testing.assert_array_equal(again_weights, log_weights)
    # The weighted mean sits on the branch the feedback supports.
    weighted_mean = np.sum(np.exp(log_weights) * samples[..., 0], axis=1)
    np.testing.assert_allclose(weighted_mean, np.cbrt(x), atol=0.05)
    best = model.predict(x, feedback, method="ms", n_samples=200, rng=1)[:, 0]
    np.testing.assert_allclose(best, np.cbrt(x), atol=0.05)


def test_learned_feedback_fits_and_estimates_its_noise():
    rng = np.random.default_rng(0)
    poses = rng.uniform(-1, 1, (400, 2))
    features = np.column_stack([np.sin(2 * poses[:, 0]), poses[:, 0] * poses[:, 1]]) + rng.normal(0, 0.01, (400, 2))
    feedback = LearnedFeedback(n_hidden=12, rng=0).fit(poses, features)
    residual = features - feedback.transform(poses)
    assert np.sqrt(np.mean(residual**2)) < 0.03
    assert np.all(np.linalg.eigvalsh(feedback.noise_covariance_) > 0)
    np.testing.assert_allclose(np.diag(feedback.noise_covariance_), residual.var(axis=0), rtol=0.1)
    same = LearnedFeedback(n_hidden=12, rng=0).fit(poses, features)
    np.testing.assert_array_equal(same.transform(poses), feedback.transform(poses))


def test_rendered_feedback_composes_render_and_features():
    feedback = RenderedFeedback(
        render=lambda poses: poses[:, :, None] * np.ones((1, 1, 3)), features=lambda s: s.sum(-1)
    )
    poses = np.arange(6.0).reshape(3, 2)
    np.testing.assert_allclose(feedback.transform(poses), 3 * poses)
    feedback.fit(poses, 3 * poses + np.array([[0.1, 0], [-0.1, 0.1], [0, -0.1]]))
    assert feedback.noise_covariance_.shape == (2, 2)


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda m: m.predict([[0.5]], method="mo"), "needs a feedback function"),
        (lambda m: m.predict([[0.5]], CubeFeedback(), method="best"), "method must be"),
        (lambda m: m.sample([[0.5]], CubeFeedback(), 0), "n_samples must be a positive"),
        (lambda m: m.predict([[0.5, 0.1]], CubeFeedback()), "expected inputs with 1 features"),
    ],
    ids=["no-feedback", "method", "samples", "features"],
)
def test_bad_inference_calls(two_branch_model, call, match):
    with pytest.raises(ValueError, match=match):
        call(two_branch_model[0])


def test_feedback_errors():
    with pytest.raises(RuntimeError, match="not fitted yet"):
        LearnedFeedback().transform(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="as many poses as feature rows"):
        LearnedFeedback().fit(np.zeros((4, 3)), np.zeros((3, 2)))
    for settings, match in (
        ({"max_iter": 0}, "max_iter must be a positive whole number"),
        ({"max_iter": 2.5}, "max_iter must be a positive whole number"),
        ({"weight_decay": float("nan")}, "weight_decay must be a finite number"),
        ({"weight_decay": -1.0}, "weight_decay must be a finite number"),
        ({"weight_decay": True}, "weight_decay must be a finite number"),
        ({"weight_decay": "0.1"}, "weight_decay must be a finite number"),
    ):
        with pytest.raises(ValueError, match=match):
            LearnedFeedback(2, **settings).fit(np.zeros((4, 3)), np.zeros((4, 2)))
    assert residual_covariance(np.zeros((5, 2)))[0, 0] > 0  # a floor keeps it invertible
    with pytest.raises(ValueError, match="expected finite residuals"):
        residual_covariance(np.array([[0.0, 1.0], [np.nan, 0.0], [1.0, 1.0]]))


def test_a_refit_of_the_feedback_that_raises_leaves_it_as_it_was():
    """The network and the scalers were replaced before Sigma_zeta's check refused a single pair,
    so the feedback gave other features beside the old Sigma_zeta, with no error."""
    rng = np.random.default_rng(0)
    poses = rng.normal(size=(100, 3))
    features = np.column_stack([np.sin(poses[:, 0]), poses[:, 1] * poses[:, 2]])
    feedback = LearnedFeedback(n_hidden=4, max_iter=20, rng=0).fit(poses, features)
    before, attributes = feedback.transform(poses[:3]), sorted(vars(feedback))
    with pytest.raises(ValueError, match="at least 2 residual rows"):
        feedback.fit(10 * poses[:1] + 5, features[:1])
    np.testing.assert_array_equal(feedback.transform(poses[:3]), before)
    assert sorted(vars(feedback)) == attributes


def test_inputs_whose_feedback_costs_overflow_are_refused(two_branch_model):
    """Finite inputs near 1e160 gave infinite costs: NaN weights for the sample set and the
    weighted output, and the mean output the first map whatever it was."""
    model = two_branch_model[0]
    huge = np.full((2, 1), 1e160)
    for call in (
        lambda: model.sample(huge, CubeFeedback(), 3, rng=0),
        lambda: model.predict(huge, CubeFeedback(), method="weighted"),
        lambda: model.predict(huge, CubeFeedback(), method="mo"),
    ):
        with pytest.raises(ValueError, match="the feedback costs overflow float64"):
            call()


def test_a_rendered_feedback_that_misbehaves_is_refused_not_scored():
    """NaN features gave a NaN Sigma_zeta (every cost NaN, the mean output always map 0), a
    feature count or row count that broadcast gave wrong costs without an error."""
    poses = np.arange(8.0).reshape(4, 2)

    def rendered(features):
        return RenderedFeedback(render=lambda poses: poses, features=features)

    with pytest.raises(ValueError, match="expected finite residuals"):
        rendered(lambda s: np.where(s > 5, np.nan, s)).fit(poses, poses)
    with pytest.raises(ValueError, match=r"shaped like the observed ones, \(4, 2\), got \(4, 1\)"):
        rendered(lambda s: s[:, :1]).fit(poses, poses)
    with pytest.raises(RuntimeError, match="this RenderedFeedback is not fitted yet"):
        feedback_costs(rendered(lambda s: s), poses, poses[:, None, :])
    one_row = rendered(lambda s: s).fit(poses, poses + 0.1 * np.arange(8.0).reshape(4, 2) % 3)
    one_row.features = lambda s: s[:1]  # one row for the whole batch
    with pytest.raises(ValueError, match=r"give \(8, 2\) features for 8 candidate poses.*got shape \(1, 2\)"):
        feedback_costs(one_row, poses, np.stack([poses, poses], axis=1))


def test_the_feedback_noise_keeps_a_steady_offset():
    """Sigma_zeta is the residuals' second moment about zero: the model N(x; zeta(h), Sigma_zeta)
    has no offset term, so residuals 0.5 off with spread 0.05 must cost about one unit each, not
    a hundred."""
    rng = np.random.default_rng(0)
    residuals = 0.5 + 0.05 * rng.standard_normal((4000, 2))
    covariance = residual_covariance(residuals)
    np.testing.assert_allclose(np.diag(covariance), 0.25 + 0.0025, rtol=0.01)
    costs = np.einsum("ni,ij,nj->n", residuals, np.linalg.inv(covariance), residuals)
    assert costs.mean() == pytest.approx(2.0, rel=0.02)  # chi-squared, 2 degrees of freedom


def test_rendered_feedback_through_the_env():
    """zeta*(true pose) reproduces the observed Hu moments: the rendered feedback's residuals are
    small next to the spread of the features over a clip (under 0.006 against spreads of 0.04 and
    0.15; the frames' poses in reverse order are 0.06 off)."""
    import sma_env
    from sma_model.features import hu_moments

    env = sma_env.SilhouettePoseEnv(clips=["walk"], viewpoints=8)
    data = env.render_frames(0, 2, np.arange(0, 120, 12))
    feedback = RenderedFeedback(render=lambda poses: env.render_poses(poses, view=2), features=hu_moments)
    observed = hu_moments(data["silhouettes"])
    feedback.fit(data["poses"], observed)
    residual = observed - feedback.transform(data["poses"])
    assert np.all(np.abs(residual[:, :2]).max(axis=0) < 0.006)
    env.close()


def test_feedback_costs_pair_each_input_with_its_own_candidates():
    """Against a loop of explicit Mahalanobis distances: candidates[i] are scored against inputs[i] only."""

    class Identity:
        noise_covariance_ = np.diag([1.0, 4.0])

        def transform(self, poses):
            return np.asarray(poses)

    rng = np.random.default_rng(0)
    inputs, candidates = rng.normal(size=(3, 2)), rng.normal(size=(3, 4, 2))
    covariance = Identity.noise_covariance_
    expected = [[(x - c) @ np.linalg.solve(covariance, x - c) for c in row] for x, row in zip(inputs, candidates)]
    np.testing.assert_allclose(feedback_costs(Identity(), inputs, candidates), expected)
    for bad_inputs, bad_candidates, match in (
        (inputs, candidates[:, 0], r"expected \(n, C, D\) candidates"),  # one candidate per input, not (n, 1, D)
        (inputs[:2], candidates, r"for the 2 inputs"),
        (inputs, candidates[:, :0], r"C >= 1"),
        (np.full_like(inputs, np.nan), candidates, "expected finite inputs"),
        (inputs, np.full_like(candidates, np.inf), "expected finite candidate poses"),
    ):
        with pytest.raises(ValueError, match=match):
            feedback_costs(Identity(), bad_inputs, bad_candidates)
