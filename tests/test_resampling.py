"""Resamplers: the floor/ceil property, unbiasedness, filterpy's schemes as an oracle, seeding, errors."""

import numpy as np
import pytest
from filterpy.monte_carlo import multinomial_resample, residual_resample, stratified_resample, systematic_resample

from trackers.resampling import RESAMPLERS, effective_sample_size, normalise_log_weights, residual, systematic

SCHEMES = sorted(RESAMPLERS)
FILTERPY = {"systematic": systematic_resample, "stratified": stratified_resample, "multinomial": multinomial_resample}
# a few particles worth several children each, so that residual resampling has deterministic copies
WEIGHTS = np.array([0.3, 0.17, 0.11, 0.09, 0.07, 0.06, 0.05, 0.045, 0.04, 0.035, 0.02, 0.0])
WEIGHTS[-1] = 1.0 - WEIGHTS[:-1].sum()
DRAWS = 4000


def child_counts(draw, n_draws: int = DRAWS, n_particles: int = len(WEIGHTS)) -> np.ndarray:
    """(n_draws, N) number of children of each particle, one row per call of ``draw()``."""
    return np.array([np.bincount(draw(), minlength=n_particles) for _ in range(n_draws)])


def max_z_score(counts: np.ndarray, expected: np.ndarray) -> float:
    """Largest |mean count - expected| in Monte-Carlo standard errors (floored at one child in all draws)."""
    standard_error = np.maximum(counts.std(axis=0, ddof=1), 1.0 / len(counts)) / np.sqrt(len(counts))
    return float(np.max(np.abs(counts.mean(axis=0) - expected) / standard_error))


def random_weights(rng: np.random.Generator) -> np.ndarray:
    n_particles = int(rng.integers(1, 200))
    return rng.dirichlet(np.full(n_particles, rng.choice([0.05, 1.0, 20.0])))


def test_systematic_gives_each_particle_floor_or_ceil_of_n_w_children():
    rng = np.random.default_rng(0)
    for _ in range(500):
        weights = random_weights(rng)
        n = int(rng.integers(1, 400)) if rng.random() < 0.5 else len(weights)
        counts = np.bincount(systematic(weights, rng, n), minlength=len(weights))
        assert counts.sum() == n
        assert np.all((counts == np.floor(n * weights)) | (counts == np.ceil(n * weights)))


def test_residual_gives_each_particle_at_least_floor_of_n_w_children():
    rng = np.random.default_rng(1)
    for _ in range(500):
        weights = random_weights(rng)
        n = int(rng.integers(1, 400)) if rng.random() < 0.5 else len(weights)
        counts = np.bincount(residual(weights, rng, n), minlength=len(weights))
        deterministic = np.floor(n * weights)
        assert counts.sum() == n
        assert np.all(counts >= deterministic)
        assert np.all(counts - deterministic <= n - deterministic.sum())


@pytest.mark.parametrize("n", [None, 29], ids=["n=N", "n=29"])
@pytest.mark.parametrize("scheme", SCHEMES)
def test_each_scheme_is_unbiased(scheme, n):
    rng = np.random.default_rng(2)
    counts = child_counts(lambda: RESAMPLERS[scheme](WEIGHTS, rng, n))
    assert max_z_score(counts, (n or len(WEIGHTS)) * WEIGHTS) < 5.0


@pytest.mark.parametrize("scheme", sorted(FILTERPY))
def test_child_count_statistics_match_filterpy(scheme):
    rng = np.random.default_rng(3)
    np.random.seed(3)  # noqa: NPY002 (filterpy draws from NumPy's global stream; seeded here, in the test only)
    ours = child_counts(lambda: RESAMPLERS[scheme](WEIGHTS, rng))
    theirs = child_counts(lambda: FILTERPY[scheme](WEIGHTS))
    expected = len(WEIGHTS) * WEIGHTS
    assert max_z_score(ours, expected) < 5.0
    assert max_z_score(theirs, expected) < 5.0
    two_sample_error = np.sqrt((ours.var(axis=0) + theirs.var(axis=0)) / DRAWS) + 1.0 / DRAWS
    assert np.all(np.abs(ours.mean(axis=0) - theirs.mean(axis=0)) < 5.0 * two_sample_error)
    spread = ours.var(axis=0) > 0.05
    assert np.all(np.abs(np.log(ours.var(axis=0)[spread] / theirs.var(axis=0)[spread])) < 0.2)
    if scheme == "systematic":
        for counts in (ours, theirs):
            assert np.all((counts == np.floor(expected)) | (counts == np.ceil(expected)))


def test_residual_is_unbiased_where_filterpys_is_not():
    """filterpy issue 290: its residual_resample renormalises w - floor(N w) instead of N w - floor(N w)."""
    rng = np.random.default_rng(4)
    np.random.seed(4)  # noqa: NPY002 (filterpy draws from NumPy's global stream; seeded here, in the test only)
    expected = len(WEIGHTS) * WEIGHTS
    ours = child_counts(lambda: residual(WEIGHTS, rng), n_draws=2000)
    theirs = child_counts(lambda: residual_resample(WEIGHTS), n_draws=2000)
    assert max_z_score(ours, expected) < 5.0
    assert max_z_score(theirs, expected) > 20.0
    assert np.max(np.abs(theirs.mean(axis=0) - expected)) > 0.5  # children, not a Monte-Carlo wobble


@pytest.mark.parametrize("scheme", SCHEMES)
def test_same_seed_gives_the_same_indices(scheme):
    first = RESAMPLERS[scheme](WEIGHTS, np.random.default_rng(5))
    again = RESAMPLERS[scheme](WEIGHTS, np.random.default_rng(5))
    assert first.dtype == np.int64 and first.shape == (len(WEIGHTS),)
    assert first.tobytes() == again.tobytes()


@pytest.mark.parametrize("scheme", SCHEMES)
def test_zero_weight_particles_get_no_children(scheme):
    weights = np.array([0.0, 0.5, 0.0, 0.5, 0.0])
    rng = np.random.default_rng(6)
    for _ in range(200):
        assert set(RESAMPLERS[scheme](weights, rng, 7).tolist()) <= {1, 3}


BAD_ARGUMENTS = {
    "2-D weights": (np.full((2, 2), 0.25), {}, ValueError, r"shape \(N,\)"),
    "no weights": (np.array([]), {}, ValueError, r"N >= 1"),
    "NaN weight": (np.array([0.5, np.nan, 0.5]), {}, ValueError, "finite"),
    "negative weight": (np.array([0.6, -0.1, 0.5]), {}, ValueError, "non-negative"),
    "unnormalised": (np.array([0.5, 0.4]), {}, ValueError, "summing to 1"),
    "n = 0": (np.array([0.5, 0.5]), {"n": 0}, ValueError, "positive integer"),
    "n not an integer": (np.array([0.5, 0.5]), {"n": 2.5}, ValueError, "positive integer"),
    "seed for rng": (np.array([0.5, 0.5]), {"rng": 0}, TypeError, "np.random.Generator"),
}


@pytest.mark.parametrize("case", BAD_ARGUMENTS.values(), ids=BAD_ARGUMENTS.keys())
@pytest.mark.parametrize("scheme", SCHEMES)
def test_bad_arguments_raise(scheme, case):
    weights, overrides, error, message = case
    arguments = {"rng": np.random.default_rng(0), **overrides}
    with pytest.raises(error, match=message):
        RESAMPLERS[scheme](weights, **arguments)


def test_normalise_log_weights_is_a_stable_log_sum_exp():
    log_weights = np.array([[-1000.0, -1001.0, -np.inf], [3.0, 3.0, 3.0]])
    normalised = normalise_log_weights(log_weights)
    assert not np.any(np.isnan(normalised))
    np.testing.assert_allclose(np.exp(normalised).sum(axis=1), 1.0)
    np.testing.assert_allclose(np.exp(normalised[0]), [1 / (1 + np.exp(-1)), np.exp(-1) / (1 + np.exp(-1)), 0.0])
    np.testing.assert_allclose(normalised, normalise_log_weights(log_weights + 500.0))


def test_effective_sample_size():
    assert effective_sample_size(np.zeros(10)) == pytest.approx(10.0)
    assert effective_sample_size(np.array([0.0, -np.inf, -np.inf])) == pytest.approx(1.0)
    assert effective_sample_size(np.log([0.5, 0.25, 0.25]) - 7.0) == pytest.approx(1 / 0.375)
    np.testing.assert_allclose(effective_sample_size(np.zeros((3, 4))), [4.0, 4.0, 4.0])


BAD_LOG_WEIGHTS = {
    "all -inf": (np.array([[0.0, -1.0], [-np.inf, -np.inf]]), "all -inf"),
    "NaN": (np.array([0.0, np.nan]), "NaN"),
    "+inf": (np.array([0.0, np.inf]), r"\+inf"),
    "empty": (np.array([]), r"N >= 1"),
    "scalar": (np.float64(0.0), r"N >= 1"),
}


@pytest.mark.parametrize("case", BAD_LOG_WEIGHTS.values(), ids=BAD_LOG_WEIGHTS.keys())
@pytest.mark.parametrize("helper", [normalise_log_weights, effective_sample_size], ids=lambda f: f.__name__)
def test_bad_log_weights_raise(helper, case):
    log_weights, message = case
    with pytest.raises(ValueError, match=message):
        helper(log_weights)
