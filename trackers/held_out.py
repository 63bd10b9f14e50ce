"""How much larger the SMA's errors are on clips it has not trained on than on those it has.

The Kalman filters of ``sma_condensation`` and ``kalman_ar2`` weigh the SMA's outputs by error
covariances fitted on the training pairs: S from the residuals of the hypothesis nearest the truth,
R from the mean output's. On motion the SMA has not seen its errors are larger, so those
covariances alone make the filters trust it too much. This tool measures by how much, from the
training clips only: it trains the kit's SMA again with a fold of the clips held out (``--folds``
of them, a third of the clips each by default; grouped folds, ``sma_model.ridge.folds``), and
divides each fold model's mean squared error on the held-out clips by that on its own training
pairs, for the nearest hypothesis and for the mean output; the pooled ratio is the mean over
folds. ``trackers.registry`` multiplies S and R by these ratios, rounded
(``HYPOTHESIS_ERROR_SCALE``, ``MEAN_OUTPUT_ERROR_SCALE``). Two parts of the kit are not refitted
per fold, so the held-out clips are not quite new to them: the feedback that chooses the mean
output, fitted on every training pose, and the shape-context codebook the features are drawn
against, fitted on every training silhouette (without their poses). If anything, both make the
held-out errors, and so the ratios, smaller than fully new clips would.

    python -m trackers.held_out [--train-clips ...] [--folds 3]

prints each fold and ends with a JSON line of the pooled ratios.
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from collections.abc import Callable

import numpy as np

from sma_env.checks import as_generator
from sma_env.cli import distinct_clips, folder, usage_errors
from sma_env.dataset import build_dataset
from sma_env.specs import shared_skeleton
from sma_model.mappings import ConvergenceWarning, SpecializedMappings
from sma_model.ridge import folds
from sma_model.threads import training_threads
from trackers.states import pose_to_state, wrap_angle
from trackers.training import KitSettings, kit_model, load_or_train_kit

MAX_POINTS = 4000  # pairs scored per side of each fold (a random subset), as fit_posterior uses


def squared_errors(model, feedback, features: np.ndarray, poses: np.ndarray) -> tuple[float, float]:
    """Mean over pairs of the squared state error (radians squared, summed over the state) of the
    hypothesis nearest the truth and of the mean output."""
    n = len(features)
    truth = pose_to_state(poses)
    hypotheses = pose_to_state(model.hypotheses(features).reshape(n * model.n_maps, -1)).reshape(n, model.n_maps, -1)
    nearest = np.min(np.sum(wrap_angle(truth[:, None, :] - hypotheses) ** 2, axis=2), axis=1)
    mean_output = pose_to_state(model.predict(features, feedback, method="mo"))
    return float(nearest.mean()), float(np.sum(wrap_angle(truth - mean_output) ** 2, axis=1).mean())


def held_out_error_ratios(
    features: np.ndarray,
    poses: np.ndarray,
    groups: np.ndarray,
    make_model: Callable[[np.ndarray, int], SpecializedMappings],
    feedback,
    n_folds: int = 3,
    rng=None,
) -> list[dict]:
    """Per fold: the held-out groups, and the nearest hypothesis' and mean output's mean squared
    errors on the fold model's training pairs and on the held-out ones, with their ratios.

    Args:
        features: (n, F); poses: (n, D) pose vectors; groups: (n,) each pair's clip.
        make_model: (training poses, fold) -> an unfitted ``SpecializedMappings``.
        feedback: a fitted feedback function, for the mean output.
        n_folds: folds of whole groups (at least that many groups are needed).
        rng: seed or generator for the scored subsets.
    """
    rng = as_generator(rng)
    groups = np.asarray(groups)
    results = []
    for fold, held in enumerate(folds(len(features), n_folds, groups)):
        train = np.setdiff1d(np.arange(len(features)), held)
        model = make_model(poses[train], fold)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            model.fit(features[train], poses[train])
        seen = rng.choice(train, size=min(MAX_POINTS, len(train)), replace=False)
        unseen = rng.choice(held, size=min(MAX_POINTS, len(held)), replace=False)
        seen_nearest, seen_mean = squared_errors(model, feedback, features[seen], poses[seen])
        held_nearest, held_mean = squared_errors(model, feedback, features[unseen], poses[unseen])
        results.append(
            {
                "held_out": np.unique(groups[held]).tolist(),
                "nearest_training": seen_nearest,
                "nearest_held_out": held_nearest,
                "mean_output_training": seen_mean,
                "mean_output_held_out": held_mean,
                "nearest_ratio": held_nearest / seen_nearest,
                "mean_output_ratio": held_mean / seen_mean,
            }
        )
    return results


@training_threads()
def main(argv: list[str] | None = None) -> dict:
    from trackers.compare import DEFAULT_TRAIN

    parser = argparse.ArgumentParser(prog="python -m trackers.held_out", description=__doc__.split("\n")[0])
    parser.add_argument("--train-clips", nargs="+", default=DEFAULT_TRAIN, help="built-in names, .bvh files, folders")
    parser.add_argument("--folds", type=int, default=3, help="folds of whole clips, 2 or more (default 3)")
    parser.add_argument("--cache-dir", type=folder, default=None, help="cache folder (default: sma_env's)")
    args = parser.parse_args(argv)
    settings = KitSettings()
    with usage_errors(parser, "--train-clips"):  # before minutes of training
        clips = distinct_clips(args.train_clips, "the training clips")
        shared_skeleton(clips, "the training clips")
    n_clips = len(clips)  # too few to hold out is a usage error too
    if not 2 <= args.folds <= n_clips:
        parser.error(f"expected --folds from 2 to the number of training clips ({n_clips}), got {args.folds}")
    kit, _ = load_or_train_kit(args.train_clips, settings, cache_dir=args.cache_dir)
    data = build_dataset(args.train_clips, settings.views, cache_dir=args.cache_dir, progress=False)
    start = time.perf_counter()
    features = kit.front_end.codebook.transform(data.silhouettes)
    print(f"features of {len(features)} pairs: {time.perf_counter() - start:.0f} s", flush=True)

    def make_model(train_poses, fold):
        return kit_model(settings, train_poses, settings.seed + fold)

    start = time.perf_counter()
    results = held_out_error_ratios(
        features, data.poses, data.clips, make_model, kit.front_end.feedback, args.folds, rng=settings.seed
    )
    for fold, row in enumerate(results):
        row["held_out"] = [data.clip_names[g] for g in row["held_out"]]
        print(
            f"fold {fold}, {', '.join(row['held_out'])} held out: nearest hypothesis {row['nearest_training']:.3f} -> "
            f"{row['nearest_held_out']:.3f} rad^2 (x {row['nearest_ratio']:.2f}), mean output "
            f"{row['mean_output_training']:.3f} -> {row['mean_output_held_out']:.3f} (x {row['mean_output_ratio']:.2f})"
        )
    summary = {
        "train_clips": [str(c) for c in args.train_clips],
        "folds": results,
        "nearest_ratio": float(np.mean([r["nearest_ratio"] for r in results])),
        "mean_output_ratio": float(np.mean([r["mean_output_ratio"] for r in results])),
        "seconds": round(time.perf_counter() - start, 1),
    }
    print(json.dumps(summary))
    return summary


if __name__ == "__main__":
    main()
