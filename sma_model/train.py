"""Train an SMA from clips over viewpoints, and report how it does on held-out data.

    python -m sma_model.train                                   # built-in clips, 32 views
    python -m sma_model.train ../shared/mocap/cmu_02_04_jump_balance.bvh ... \\
        --test-clips ../shared/mocap/cmu_07_01_walk.bvh --test-views 8 --out sma.npz

Builds (pose, silhouette) pairs with ``sma_env.dataset`` (cached), computes features (histograms
of shape contexts, or Hu and Alt moments), fits ``SpecializedMappings`` and a ``LearnedFeedback``,
saves both with the codebook and the pose layout in one file, and scores the mean-output estimate
on the held-out set: test clips at test viewpoints, or else a tenth of the training frames. The
last line printed is a JSON summary.
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from pathlib import Path

import numpy as np

from sma_env import SilhouettePoseEnv, metrics
from sma_env.cli import (
    distinct_clips,
    folder,
    held_out_clips,
    non_negative_float,
    non_negative_int,
    output_file,
    positive_int,
    usage_errors,
)
from sma_env.dataset import PoseDataset, build_dataset
from sma_env.specs import clips_pose_layout
from sma_model.features import ShapeContextHistogram, moment_features
from sma_model.feedback import LearnedFeedback
from sma_model.mappings import ConvergenceWarning, SpecializedMappings
from sma_model.maps import output_rank
from sma_model.persistence import save_model
from sma_model.threads import training_threads

FEATURE_KINDS = ("shape_context", "moments")
CLUSTERINGS = ("outputs", "markers")  # what EM's initial clustering groups: the poses, or image_markers


def pose_components(requested: int, poses: np.ndarray) -> int:
    """``--components``, capped at the directions the training ``poses`` span besides the heading
    pair (which the maps keep whole), and saying so when it is capped; a ValueError if they span
    none (poses that differ by their heading alone, such as one frame seen from several views)."""
    components = min(requested, output_rank(poses, keep_outputs=(0, 1)))
    if components < 1:
        raise ValueError(
            f"the {len(poses)} training poses differ by their heading alone, so there is nothing for the maps' "
            "pose components to span: train on more frames (--frames-per-clip) or more clips"
        )
    if components < requested:
        print(f"--components {requested}: the training poses span {components} directions; using {components}")
    return components


def fit_features(
    kind: str, silhouettes: np.ndarray, rng: np.random.Generator, fit_size: int = 2000, bandwidth_scale: float = 1.0
):
    """A fitted feature extractor: (transform function, codebook or None). ``bandwidth_scale`` is the
    shape-context codebook's (``ShapeContextHistogram``)."""
    if kind == "moments":
        return moment_features, None
    if kind == "shape_context":
        chosen = rng.choice(len(silhouettes), size=min(fit_size, len(silhouettes)), replace=False)
        codebook = ShapeContextHistogram(bandwidth_scale=bandwidth_scale, rng=rng).fit(silhouettes[np.sort(chosen)])
        return codebook.transform, codebook
    raise ValueError(f"expected features in {FEATURE_KINDS}, got {kind!r}")


def image_markers(data: PoseDataset) -> np.ndarray:
    """(N, 2 K) the K landmarks' image positions relative to the pelvis', over the body's height in
    the image: what the thesis' first system clusters (sec. 4.2.2), for ``SpecializedMappings.fit``'s
    ``cluster_on``. A body facing the camera and one facing away put their left and right joints on
    opposite sides of the image, so these clusters part them; joint angles do not."""
    joints = data.joints_2d  # (N, K, 2) pixels, the pelvis first (sma_env.skeleton.LANDMARKS)
    return ((joints - joints[:, :1]) / data.body_height_px[:, None, None]).reshape(len(joints), -1)


def check_clustering(clustering: str) -> None:
    """A ValueError unless ``clustering`` is one of ``CLUSTERINGS``."""
    if clustering not in CLUSTERINGS:
        raise ValueError(f"expected cluster_on {' or '.join(map(repr, CLUSTERINGS))}, got {clustering!r}")


def cluster_arguments(clustering: str, data: PoseDataset) -> dict:
    """``SpecializedMappings.fit``'s keywords for a clustering of ``CLUSTERINGS``, over all of ``data``'s pairs."""
    check_clustering(clustering)
    return {"cluster_on": image_markers(data)} if clustering == "markers" else {}


def score(env: SilhouettePoseEnv, estimates: np.ndarray, data: PoseDataset, rows: np.ndarray) -> dict[str, float]:
    """Mean angle error (eq. 6), its RMS, and MPJPE of estimates for dataset rows."""
    truth = data.poses[rows]
    bearing = data.viewpoints[data.views[rows], 0]
    angles_est, angles_true = env.codec.angles(estimates), env.codec.angles(truth)
    mask = env.codec.scored_angles
    joints = env.pose_joints(estimates, bearing)
    return {
        "angle_error_deg": float(np.mean(metrics.angle_error_deg(angles_est, angles_true, mask))),
        "angle_rms_deg": float(np.mean(metrics.angle_rms_deg(angles_est, angles_true, mask))),
        "mpjpe_mm": float(np.mean(metrics.mpjpe_mm(joints, data.joints_3d[rows]))),
    }


def build_parser() -> argparse.ArgumentParser:
    """The command's options."""
    parser = argparse.ArgumentParser(prog="python -m sma_model.train", description=__doc__.split("\n")[0])
    parser.add_argument("clips", nargs="*", help="training clips: built-in names, .bvh files or folders")
    parser.add_argument("--views", type=positive_int, default=32, help="training viewpoints, a ring (default 32)")
    parser.add_argument(
        "--frames-per-clip",
        type=positive_int,
        default=None,
        help="at most this many frames of each training clip (--test-clips are used whole)",
    )
    parser.add_argument("--test-clips", nargs="+", default=None, help="held-out clips (default: a tenth of frames)")
    parser.add_argument(
        "--test-views", type=positive_int, default=None, help="viewpoints for --test-clips (default 8); needs them"
    )
    parser.add_argument("--features", choices=FEATURE_KINDS, default="shape_context")
    parser.add_argument(
        "--maps", type=positive_int, default=15, help="specialized maps M (default 15, the thesis' body)"
    )
    parser.add_argument("--hidden", type=positive_int, default=15, help="hidden units per map (default 15)")
    parser.add_argument("--components", type=positive_int, default=20, help="PCA components of the pose (default 20)")
    parser.add_argument("--max-iter", type=positive_int, default=200, help="EM iterations at most (default 200)")
    parser.add_argument(
        "--m-step-iters", type=positive_int, default=10, help="L-BFGS iterations per M-step (default 10)"
    )
    parser.add_argument("--batch-size", type=positive_int, default=4096, help="points per M-step (default 4096)")
    parser.add_argument(
        "--weight-decay",
        type=non_negative_float,
        default=3e-3,
        help="L2 penalty on the maps' weights (default 3e-3, as the benchmark)",
    )
    parser.add_argument(
        "--cluster-on",
        choices=CLUSTERINGS,
        default="outputs",
        help="what EM's initial clustering groups: the poses (default) or, as the thesis, the joints' image positions",
    )
    parser.add_argument("--seed", type=non_negative_int, default=0)
    parser.add_argument("--cache-dir", type=folder, default=None, help="dataset cache folder (default: sma_env's)")
    parser.add_argument(
        "--out", type=output_file, default="sma.npz", help="model file to write; its folder is made (default sma.npz)"
    )
    return parser


def held_out_rows(train, test, rng: np.random.Generator):
    """The training rows, the test rows and the set they index: all of ``test`` when there is one,
    else a tenth of the training frames drawn with ``rng``, held out with all their views, so that
    no test pose is seen from another side."""
    if test is not None:
        return np.arange(len(train)), np.arange(len(test)), test
    frames = np.unique(train.clips * 100_000 + train.frames)
    held = set(rng.choice(frames, size=max(1, len(frames) // 10), replace=False).tolist())
    is_test = np.array([c * 100_000 + f in held for c, f in zip(train.clips, train.frames)])
    return np.flatnonzero(~is_test), np.flatnonzero(is_test), train


@training_threads()
def main(argv: list[str] | None = None) -> dict:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.test_views is not None and not args.test_clips:
        parser.error("--test-views sets the viewpoints of --test-clips: give those too (without them the held-out "
                     "frames are seen from the training views)")  # fmt: skip
    with usage_errors(parser, "clips"):  # before rendering: clips that cannot be read, or one clip twice
        training = distinct_clips(args.clips or None, "the training clips")
        train_layout = clips_pose_layout(training, "the training clips")
    with usage_errors(parser, "--test-clips"):  # the same, or a training clip among them
        test_layout = (
            clips_pose_layout(held_out_clips(args.test_clips, training), "the test clips")
            if args.test_clips
            else train_layout
        )
    if test_layout != train_layout:
        parser.error("--test-clips: their skeleton differs from the training clips'; use clips of one skeleton")
    with usage_errors(parser, "--out"):  # before the long work: a folder that cannot be made
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(args.seed)
    start = time.perf_counter()
    with usage_errors(parser):  # what only the rendering finds, such as a clip too short for one step
        train = build_dataset(
            args.clips or None, args.views, max_frames_per_clip=args.frames_per_clip, cache_dir=args.cache_dir
        )
        test_views = 8 if args.test_views is None else args.test_views
        test = build_dataset(args.test_clips, test_views, cache_dir=args.cache_dir) if args.test_clips else None
    dataset_seconds = time.perf_counter() - start
    train_rows, test_rows, test = held_out_rows(train, test, rng)
    if not len(train_rows):
        parser.error(f"no training pairs are left once the held-out frames (a tenth, at least one) are set aside "
                     f"from the {len(train)} pairs; give more frames per clip or --test-clips")  # fmt: skip
    # the codebook sees only training silhouettes, so the held-out summary is of unseen ones
    start = time.perf_counter()
    extract, codebook = fit_features(args.features, train.silhouettes[train_rows], rng)
    train_features = extract(train.silhouettes)
    test_features = train_features if test is train else extract(test.silhouettes)
    features_seconds = time.perf_counter() - start

    fit_start = time.perf_counter()
    with usage_errors(parser, "--frames-per-clip"):
        components = pose_components(args.components, train.poses[train_rows])
    model = SpecializedMappings(
        args.maps, args.hidden, max_iter=args.max_iter, m_step_iters=args.m_step_iters, batch_size=args.batch_size,
        output_components=components, keep_outputs=(0, 1),
        weight_decay=args.weight_decay, rng=rng,
    )  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        try:
            clusters = {name: rows[train_rows] for name, rows in cluster_arguments(args.cluster_on, train).items()}
            model.fit(train_features[train_rows], train.poses[train_rows], **clusters)
        except ValueError as error:  # settings the data cannot support, such as more components than pairs
            parser.error(f"cannot fit the SMA to {len(train_rows)} training pairs: {error}")
    feedback = LearnedFeedback(rng=rng).fit(train.poses[train_rows], train_features[train_rows])
    fit_seconds = time.perf_counter() - fit_start

    env = SilhouettePoseEnv(clips=args.test_clips or args.clips or None, viewpoints=1)
    estimates = model.predict(test_features[test_rows], feedback, method="mo")
    summary = {
        "pairs": len(train_rows),
        "test_pairs": len(test_rows),
        "features": args.features,
        "maps": args.maps,
        "hidden": args.hidden,
        "em_iterations": model.n_iter_,
        "dataset_seconds": round(dataset_seconds, 1),
        "feature_seconds": round(features_seconds, 1),
        "fit_seconds": round(fit_seconds, 1),
        "mo": score(env, estimates, test, test_rows),
        "out": str(Path(args.out)),
    }
    save_model(
        args.out, model, features=codebook, feedback=feedback, pose_layout=train.pose_layout,
        settings={"features": args.features, "cluster_on": args.cluster_on},
    )  # fmt: skip
    print(
        f"trained on {summary['pairs']} pairs in {fit_seconds:.1f} s; held-out {summary['test_pairs']} pairs: "
        f"{summary['mo']['angle_error_deg']:.2f} deg mean angle error, {summary['mo']['mpjpe_mm']:.0f} mm MPJPE "
        f"(SMA mean output); model in {args.out}"
    )
    print(json.dumps(summary))
    return summary


if __name__ == "__main__":
    main()
