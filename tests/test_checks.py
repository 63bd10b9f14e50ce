import numpy as np
import pytest

from sma_env import builtin_clips
from sma_env.checks import as_generator, is_finite_number
from sma_model.mappings import SpecializedMappings
from trackers.base import TrackerBase


@pytest.mark.parametrize(
    "rng", [0, 12, np.int64(3), [1, 2], np.array([4, 5]), np.random.SeedSequence(6), np.random.PCG64(7)]
)
def test_a_seed_gives_numpys_own_stream(rng):
    again = np.random.default_rng(rng if not isinstance(rng, np.random.PCG64) else np.random.PCG64(7))
    assert as_generator(rng).integers(1 << 30, size=5).tolist() == again.integers(1 << 30, size=5).tolist()


def test_a_generator_is_used_as_it_is():
    generator = np.random.default_rng(0)
    assert as_generator(generator) is generator
    assert isinstance(as_generator(None), np.random.Generator)


@pytest.mark.parametrize("rng", ["seven", 1.5, True, [], [1.0, 2.0], np.array(3), np.random.RandomState(0)], ids=repr)
def test_what_is_not_a_seed_is_refused_by_name(rng):
    with pytest.raises(TypeError, match="expected seed as None, a whole-number seed .* got"):
        as_generator(rng, "seed")


@pytest.mark.parametrize("rng", [-1, [3, -2]])
def test_a_negative_seed_is_refused(rng):
    with pytest.raises(ValueError, match=r"expected rng as a seed of 0 or more, got"):
        as_generator(rng)


def test_estimators_commands_and_trackers_check_their_rng():
    x, y = np.random.default_rng(0).normal(size=(2, 40, 2))
    with pytest.raises(TypeError, match="expected rng as None"):
        SpecializedMappings(n_maps=2, n_hidden=3, rng="0").fit(x, y)
    with pytest.raises(ValueError, match="expected rng as a seed of 0 or more, got -3"):
        builtin_clips(rng=-3)
    with pytest.raises(TypeError, match="expected rng as None"):
        TrackerBase(rng=0.5)
    with pytest.raises(TypeError, match="expected seed as None"):
        TrackerBase(rng=0).reset(np.zeros((8, 8), dtype=np.uint8), seed="1")


def test_a_finite_number_is_one_a_float_holds():
    assert all(is_finite_number(v) for v in (0, -3, 2.5, np.float32(1e30), np.int64(2**62), 10**300))
    assert not any(is_finite_number(v) for v in (float("nan"), -np.inf, 10**400, -(10**400), True, "1", None))
