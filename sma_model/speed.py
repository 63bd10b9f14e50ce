"""Speed of the thesis' body configuration: training 15 maps x 15 hidden units, and prediction.

    python -m sma_model.speed

Builds (or loads from the cache) about 32,000 (pose, silhouette) pairs, the built-in library at
32 viewpoints, computes shape-context histograms, then times ``SpecializedMappings(15, 15).fit``
on them and ``predict`` (mean output with a learned feedback) on every training input. Feature
extraction is timed apart. Targets: training under 120 s, prediction at 10,000 inputs per second
or more. The last line is a JSON object with the figures.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from sma_env.cli import non_negative_int, positive_int
from sma_env.dataset import build_dataset
from sma_model.feedback import LearnedFeedback
from sma_model.mappings import SpecializedMappings
from sma_model.train import fit_features


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(prog="python -m sma_model.speed", description=__doc__.split("\n")[0])
    parser.add_argument(
        "--frames-per-clip", type=positive_int, default=112, help="frames per built-in clip (default 112)"
    )
    parser.add_argument("--seed", type=non_negative_int, default=0)
    args = parser.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    data = build_dataset(None, 32, max_frames_per_clip=args.frames_per_clip)
    start = time.perf_counter()
    extract, _ = fit_features("shape_context", data.silhouettes, rng)
    features = extract(data.silhouettes)
    feature_seconds = time.perf_counter() - start

    start = time.perf_counter()
    model = SpecializedMappings(15, 15, output_components=20, keep_outputs=(0, 1), rng=rng).fit(features, data.poses)
    train_seconds = time.perf_counter() - start
    start = time.perf_counter()
    feedback = LearnedFeedback(rng=rng).fit(data.poses, features)
    feedback_seconds = time.perf_counter() - start

    model.predict(features[:100], feedback)  # warm up
    start = time.perf_counter()
    model.predict(features, feedback, method="mo")
    predict_seconds = time.perf_counter() - start
    figures = {
        "pairs": len(data),
        "maps": 15,
        "hidden": 15,
        "em_iterations": model.n_iter_,
        "converged": bool(model.converged_),
        "train_seconds": round(train_seconds, 1),
        "target_train_seconds": 120,
        "feedback_train_seconds": round(feedback_seconds, 1),
        "feature_seconds": round(feature_seconds, 1),
        "predict_per_second": round(len(features) / predict_seconds),
        "target_predict_per_second": 10_000,
    }
    print(
        f"trained 15 x 15 on {len(data)} pairs in {train_seconds:.1f} s ({model.n_iter_} EM iterations); "
        f"predict (mean output, learned feedback): {figures['predict_per_second']} inputs/s"
    )
    print(json.dumps(figures))
    return figures


if __name__ == "__main__":
    main()
