"""The pose benchmark's random streams: an option moves its own figures and no others.

The benchmark's figures themselves are measurements (``python -m sma_model.benchmark``); these
tests run its per-feature fit on a few built-in pairs only.
"""

import numpy as np
import pytest

from sma_env import SilhouettePoseEnv
from sma_env.dataset import build_dataset
from sma_model import benchmark


@pytest.fixture(scope="module")
def small_split():
    train = build_dataset(["run", "kick"], 4, max_frames_per_clip=12)
    test = build_dataset(["walk"], 2, max_frames_per_clip=8)
    return train, test, SilhouettePoseEnv(clips=["walk"], viewpoints=1)


def _figures(small_split, *options):
    train, test, env = small_split
    parser = benchmark.build_parser()
    small = ["--maps", "2", "--hidden", "3", "--components", "4", "--samples", "5", "--em-max-iter", "3"]
    args = parser.parse_args(["--features", "moments", *small, *options])
    benchmark._settle_dependent_options(parser, args)
    return benchmark.run_features("moments", train, test, env, np.random.default_rng(0), args, lambda: env)


def test_the_rendered_feedback_moves_no_other_figure(small_split):
    """It draws its fitting pairs from a stream of its own, so that leaving it out leaves the
    sampling, the first system and the single MLP, fitted after it, as they were; and the same
    seed gives the same figures."""
    both = _figures(small_split)
    learned_only = _figures(small_split, "--no-rendered-feedback")
    rendered = both["results"].pop("SMA-MO rendered feedback")
    assert "SMA-MO rendered feedback" not in learned_only["results"]
    assert both["results"] == learned_only["results"]
    assert both["training"] == learned_only["training"]
    assert _figures(small_split)["results"] == both["results"] | {"SMA-MO rendered feedback": rendered}
