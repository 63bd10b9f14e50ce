"""Pose from silhouettes: the SMA against its baselines on held-out clips (issue 3's benchmark).

    python -m sma_model.benchmark --protocol cmu        # CMU Daz clips, held-out 07_01 and 16_36
    python -m sma_model.benchmark --protocol builtin    # built-in library, held-out walk variant

``cmu``: train on the 43-joint Daz-friendly files in ../shared/mocap except cmu_07_01_walk and
cmu_16_36_run_jog at 32 viewpoints; test on those two at 8. ``builtin``: train on the built-in
library without its walk, test on a walk with other parameters (faster, longer strides, more arm
swing, another seed) at 8 viewpoints. For each feature type it fits the SMA (mean output with the
learned feedback, and with the rendered one; the M outputs weighted by their feedback posterior;
multiple sampling: the best-scoring sample and the weighted mean of the ten best), the thesis'
first system, a single MLP (M = 1), nearest neighbour and ridge regression (``sma_model.ridge``,
alpha chosen on held-out whole training clips), and prints mean angle
error (eq. 6, degrees), MPJPE (mm), MPJPE up to the depth mirror (against the nearer of the truth
and its front-for-back mirror, see ``sma_env.ambiguity``), the 2D marker error (% of body
height) and the mean absolute error of the heading relative to the camera (degrees) of each,
with training times. The MLPs (SMA, first system, single MLP) share one weight
decay. Last come diagnoses, not methods: with ``--deep``, a larger MLP (``sma_model.deep``; by
default two layers of 512 rectified units, ``--deep-layers``, ``--deep-hidden`` and
``--deep-activation`` set it), what a network of far more capacity than the maps makes of the
same features; "SMA best of M (oracle)", the map output nearest the truth at each input, what a
perfect choice among the hypotheses would score; "SMA-MO with the true heading", the mean output
with the true heading pair put in, what the heading costs; "truth through the output
components", the true pose projected onto the pose components the maps learn (20 by
default, plus the heading pair) and back, what a perfect map would score; and, once per
protocol, what training poses can score at best with no features at all (each test pose's
nearest training pose in joint angles, and the training mean pose, both given the true heading),
and the depth-mirror floor: half of every score of the test poses' mirrors, what an estimator
that cannot tell a body from its mirror scores at best on average.
``--seen-fraction F`` moves the first F of each test clip into the training set and tests on the
rest, so that training has seen other cycles of the test motions, as in the papers, whose
training motions resemble their test ones.
The last column scores the same estimators on 2,000 training pairs (nearest neighbour leaving
each pair out of its own search): a method as far off there as on the test clips underfits, one
much better there does not generalise to the test motions. ``--em-max-iter``, ``--em-tol``,
``--temperature`` and ``--final-temperature`` set the EM of the SMA and the single MLP
(``--final-temperature 0.1`` anneals on past EM's own responsibilities towards binary ownership,
as the thesis' schedule does); ``--cluster-on markers`` starts the
SMA's EM and the first system from clusters of the joints' image positions, as the thesis does,
instead of clusters of the poses. ``--feedback-hidden`` sizes the learned feedback (25, the
thesis' choice). ``--sc-bandwidth-scale`` sets the shape-context codebook's voting bandwidth
(``ShapeContextHistogram``'s ``bandwidth_scale``; 1 by default).
``--seeds N`` repeats everything with N seeds and reports each figure's mean ± std over them (the
population std, ddof 0). Each seed and feature type draws from a stream of its own, made from the
seed alone, and the rendered feedback and ``--deep`` from streams spawned from it, so neither
option moves the figures of the others: ``--features moments`` gives the moments' figures of the
default run, and ``--no-rendered-feedback`` every figure of it but the rendered feedback's. The
other fits draw in turn from the feature type's stream, so an option that changes how much one of
them draws (``--samples``, or an EM option, which changes how many mini-batches the SMA's EM
draws) also moves the draws of those fitted after it: the first system, the single MLP and the
2,000 training pairs each method is scored on.
The last line is a JSON object with every figure.
"""

from __future__ import annotations

import argparse
import json
import time
import warnings
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from sma_env import SilhouettePoseEnv, metrics
from sma_env.builtin import BUILTIN_NAMES, make_clip
from sma_env.camera import CameraPose, Viewpoint, look_at
from sma_env.cli import (
    at_least_one,
    distinct_clips,
    held_out_clips,
    non_negative_float,
    non_negative_int,
    positive_float,
    positive_int,
    unit_interval,
    usage_errors,
)
from sma_env.dataset import PoseDataset, build_dataset
from sma_env.specs import clips_pose_layout, split_clips
from sma_model.deep import ACTIVATIONS, DeepRegressor
from sma_model.feedback import LearnedFeedback, RenderedFeedback
from sma_model.first_system import FirstSystem
from sma_model.mappings import ConvergenceWarning, SpecializedMappings
from sma_model.provenance import describe, environment
from sma_model.ridge import RidgeRegressor, groups_or_blocks
from sma_model.threads import training_threads
from sma_model.train import CLUSTERINGS, FEATURE_KINDS, cluster_arguments, fit_features, pose_components

MOCAP = Path(__file__).resolve().parents[1].parent / "shared" / "mocap"
CMU_TEST = ("cmu_07_01_walk.bvh", "cmu_16_36_run_jog.bvh")


def _with_spread(figures: dict, table: str, method: str) -> str:
    """A method's mean angle error from ``table``, with its std over seeds when there is one."""
    text = f"{figures[table][method]['angle_error_deg']:.2f}"
    spread = figures.get(table + "_std")
    return text if spread is None else text + f" ± {spread[method]['angle_error_deg']:.2f}"


def protocol_clips(protocol: str, mocap: Path = MOCAP) -> tuple[list, list]:
    """(training clips, test clips) of a protocol."""
    if protocol == "cmu":
        files = sorted(mocap.glob("*.bvh"))
        if not files:
            raise SystemExit(
                f"no CMU clips in {mocap}; the cmu protocol needs the CMU .bvh files: pass --mocap DIR "
                "(by default ../shared/mocap beside the repository)"
            )
        daz = [f for f in files if "cmu_01_01" not in f.name]  # 01_01 is the 31-joint skeleton
        return [str(f) for f in daz if f.name not in CMU_TEST], [str(mocap / name) for name in CMU_TEST]
    if protocol == "builtin":
        held_out = make_clip("walk", speed=1.2, stride=1.3, arm_swing=1.5, phase_noise=0.1, rng=123)
        return [name for name in BUILTIN_NAMES if name != "walk"], [held_out]
    raise SystemExit(f"unknown protocol {protocol!r}: expected 'cmu' or 'builtin'")


def marker_errors(env: SilhouettePoseEnv, estimates: np.ndarray, data: PoseDataset) -> np.ndarray:
    """Rosales' 2D marker error (% of body height) of estimated poses, each placed at the true
    root (recovered from the true root's pixel and the body's height in the image)."""
    height, width = env.image_size
    errors = np.empty(len(estimates))
    joints = env.pose_joints(estimates, data.viewpoints[data.views, 0])
    for v in np.unique(data.views):
        rows = np.flatnonzero(data.views == v)
        direction = Viewpoint(*data.viewpoints[v]).direction()
        # A camera of this view whose frame puts each sample's root at the origin of the world.
        camera = CameraPose(np.zeros(3), look_at(direction, np.zeros(3)), env.camera_config.fovy, height, width)
        depth = camera.focal * env.body.stature / data.body_height_px[rows]
        offset = (data.joints_2d[rows, 0] - [width / 2, height / 2]) * depth[:, None] / camera.focal
        root_in_camera = np.column_stack([offset[:, 0], -offset[:, 1], -depth])  # right, up, backward
        for row, root, points in zip(rows, root_in_camera, joints[rows]):
            placed = CameraPose(-camera.rotation @ root, camera.rotation, camera.fovy, height, width)
            errors[row] = metrics.marker_error_pct_height(
                placed.project(points), data.joints_2d[row], data.body_height_px[row]
            )
    return errors


def evaluate(env: SilhouettePoseEnv, estimates: np.ndarray, data: PoseDataset) -> dict[str, float]:
    """``scores``, rounded as the tables print them."""
    digits = {"heading_error_deg": 1, "mpjpe_mm": 1, "mpjpe_mirror_mm": 1}
    return {metric: round(value, digits.get(metric, 3)) for metric, value in scores(env, estimates, data).items()}


def scores(env: SilhouettePoseEnv, estimates: np.ndarray, data: PoseDataset) -> dict[str, float]:
    """The mean of each score of ``estimates`` of ``data``'s poses: angle error, heading error,
    MPJPE, MPJPE up to the depth mirror, marker error."""
    mask = env.codec.scored_angles
    angles = metrics.angle_error_deg(env.codec.angles(estimates), env.codec.angles(data.poses), mask)
    joints = env.pose_joints(estimates, data.viewpoints[data.views, 0])
    # The camera looks along its view's direction (it follows the root), so that is the axis
    # the truth's depth mirror is reflected along.
    backward = np.stack([Viewpoint(*view).direction() for view in data.viewpoints])[data.views]
    mirrored = metrics.depth_mirror(data.joints_3d, backward, env.marker_partners)
    mpjpe = metrics.mpjpe_mm(joints, data.joints_3d)
    heading = metrics.heading_error_deg(env.codec.angles(estimates), env.codec.angles(data.poses))
    return {
        "angle_error_deg": float(np.mean(angles)),
        "heading_error_deg": float(np.mean(heading)),
        "mpjpe_mm": float(np.mean(mpjpe)),
        "mpjpe_mirror_mm": float(np.mean(np.minimum(mpjpe, metrics.mpjpe_mm(joints, mirrored)))),
        "marker_error_pct_height": float(np.mean(marker_errors(env, estimates, data))),
    }


TRAINING_CHECK = 2000  # training pairs each method is also scored on, to tell underfitting from not generalising
DEEP = "larger MLP (--deep)"
ORACLE = "SMA best of M (oracle)"
TRUE_HEADING = "SMA-MO with the true heading"
THROUGH_COMPONENTS = "truth through the output components"
ROWS = (  # the order of the tables
    "SMA-MO",
    "SMA weighted",
    "SMA-MO rendered feedback",
    "SMA-MS best",
    "SMA-MS top-10",
    "first system",
    "single MLP (M=1)",
    "nearest neighbour",
    "ridge",
    DEEP,
    ORACLE,
    TRUE_HEADING,
    THROUGH_COMPONENTS,
)


def em_options(args: argparse.Namespace) -> dict:
    """The EM settings the command sets; an unset one is left out, so SpecializedMappings' default holds."""
    em = {
        "max_iter": args.em_max_iter,
        "tol": args.em_tol,
        "temperature": args.temperature,
        "final_temperature": args.final_temperature,
    }
    return {name: value for name, value in em.items() if value is not None}


def multiple_sampling(sma: SpecializedMappings, x: np.ndarray, feedback, n_samples: int, rng) -> dict:
    """Multiple sampling (thesis sec. 3.9.1) of each (n, D) input: the best-scoring of ``n_samples``
    draws, and the weighted mean of the ten best, as (n, d) rows "SMA-MS best" and "SMA-MS top-10"."""
    samples, log_weights = sma.sample(x, feedback, n_samples, rng=rng)
    best = np.argsort(-log_weights, axis=1)
    top = np.take_along_axis(samples, best[:, :10, None], axis=1)
    top_weights = np.exp(np.take_along_axis(log_weights, best[:, :10], axis=1))
    return {
        "SMA-MS best": samples[np.arange(len(x)), best[:, 0]],
        "SMA-MS top-10": np.einsum("ns,nsd->nd", top_weights / top_weights.sum(1, keepdims=True), top),
    }


def run_features(
    kind: str, train: PoseDataset, test: PoseDataset, env: SilhouettePoseEnv, rng, args, test_env=None
) -> dict:
    start = time.perf_counter()
    extract, _ = fit_features(kind, train.silhouettes, rng, bandwidth_scale=args.sc_bandwidth_scale)
    x_train, x_test = extract(train.silhouettes), extract(test.silhouettes)
    feature_seconds = time.perf_counter() - start
    y = train.poses
    components = pose_components(args.components, y)
    rows, seconds = {}, {}

    def timed(name, fit):
        begin = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            result = fit()
        seconds[name] = round(time.perf_counter() - begin, 1)
        return result

    feedback = timed("feedback", lambda: LearnedFeedback(args.feedback_hidden, rng=rng).fit(y, x_train))
    reduced = dict(  # the heading pair is kept whole beside the pose components
        output_components=components, keep_outputs=(0, 1), weight_decay=args.weight_decay, rng=rng
    )
    em = em_options(args)
    clusters = cluster_arguments(args.cluster_on, train)
    sma = timed("sma", lambda: SpecializedMappings(args.maps, args.hidden, **reduced, **em).fit(x_train, y, **clusters))
    # --deep and the rendered feedback draw from streams of their own, spawned whether or not they
    # are used and without drawing from rng, so that neither moves any other figure.
    deep_stream, rendered_stream = rng.spawn(2)
    if args.rendered_feedback:
        renderer = test_env() if test_env is not None else env
        rendered = timed(
            "rendered feedback", lambda: _rendered_feedback(renderer, extract, y, x_train, rendered_stream)
        )
        rows["SMA-MO rendered feedback"] = sma.predict(x_test, rendered, method="mo")
    rows.update(multiple_sampling(sma, x_test, feedback, args.samples, rng))
    first = timed("first system", lambda: FirstSystem(args.maps, args.hidden, **reduced).fit(x_train, y, **clusters))
    single = timed("single MLP", lambda: SpecializedMappings(1, args.hidden, **reduced, **em).fit(x_train, y))
    tree = timed("nearest neighbour", lambda: cKDTree(x_train))
    rows["nearest neighbour"] = y[tree.query(x_test)[1]]
    # alpha on held-out whole training clips (new motions) where there are enough of them
    groups = groups_or_blocks(train.clips, frames=train.frames)
    ridge = timed("ridge", lambda: RidgeRegressor().fit(x_train, y, groups=groups))
    shape = dict(n_hidden=args.deep_hidden, n_layers=args.deep_layers, activation=args.deep_activation)
    deep = timed("deep MLP", lambda: DeepRegressor(**shape, rng=deep_stream).fit(x_train, y)) if args.deep else None

    def estimates(x: np.ndarray, truth: np.ndarray) -> dict:
        """The estimates scored on the test clips and on training pairs alike (none draws random
        numbers), with diagnoses, not methods: with --deep the larger network's output, what
        capacity buys; the hypothesis nearest the truth at each input, what a perfect choice among
        the M maps would score (the feedback's choice is "SMA-MO"); the mean output with its
        heading pair replaced by the truth's, what the heading costs; and the truth itself through
        the maps' output components, what a perfect map would score."""
        mean_output = sma.predict(x, feedback, method="mo")
        deeper = {} if deep is None else {DEEP: deep.predict(x)}
        return deeper | {
            "SMA-MO": mean_output,
            "SMA weighted": sma.predict(x, feedback, method="weighted"),
            "first system": first.predict(x, feedback, method="mo"),
            "single MLP (M=1)": single.hypotheses(x)[:, 0],
            "ridge": ridge.predict(x),
            ORACLE: nearest_hypotheses(env, sma.hypotheses(x), truth),
            TRUE_HEADING: np.hstack([truth[:, :2], mean_output[:, 2:]]),
            THROUGH_COMPONENTS: sma.reconstruct(truth),
        }

    rows.update(estimates(x_test, test.poses))
    results = {name: evaluate(env, rows[name], test) for name in ROWS if name in rows}

    # The same estimators on training pairs: a method as far off here as on the test clips
    # underfits; one far better here does not generalise to the test motions.
    chosen = np.sort(rng.choice(len(train), size=min(TRAINING_CHECK, len(train)), replace=False))
    seen, x_seen = train.subset(chosen), x_train[chosen]
    seen_rows = estimates(x_seen, seen.poses)
    neighbours = tree.query(x_seen, k=2)[1]
    itself = neighbours[:, 0] == chosen  # leave each pair out of its own search
    seen_rows["nearest neighbour"] = y[np.where(itself, neighbours[:, 1], neighbours[:, 0])]
    return {
        "results": results,
        "training": {name: evaluate(env, seen_rows[name], seen) for name in ROWS if name in seen_rows},
        "fit_seconds": seconds,
        "em_iterations": {"sma": int(sma.n_iter_), "single MLP": int(single.n_iter_)},
        "ridge_alpha": ridge.alpha_,
        "feature_seconds": round(feature_seconds, 1),
    }


def nearest_hypotheses(env: SilhouettePoseEnv, hypotheses: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """(n, d) the hypothesis of (n, M, d) nearest the (n, d) truth in mean angle error, per input."""
    mask = env.codec.scored_angles
    true_angles = env.codec.angles(truth)
    errors = np.stack(
        [metrics.angle_error_deg(env.codec.angles(h), true_angles, mask) for h in hypotheses.swapaxes(0, 1)], axis=1
    )  # (n, M)
    return hypotheses[np.arange(len(hypotheses)), errors.argmin(axis=1)]


def over_seeds(runs: list[dict]) -> dict:
    """One feature type's figures over seeds: the run itself for one seed; for several, the mean
    of every figure (``results``, and ``training`` on training pairs), its standard deviation
    (``results_std``, ``training_std``), the mean fit times, each seed's EM iterations and ridge
    alpha, and every seed's results (``per_seed``)."""
    if len(runs) == 1:
        return runs[0]

    def pooled(table: str, statistic) -> dict:
        methods, metric_names = runs[0][table], next(iter(runs[0][table].values()))
        return {
            m: {k: round(float(statistic([run[table][m][k] for run in runs])), 3) for k in metric_names}
            for m in methods
        }

    return {
        "results": pooled("results", np.mean),
        "results_std": pooled("results", np.std),
        "training": pooled("training", np.mean),
        "training_std": pooled("training", np.std),
        "fit_seconds": {
            k: round(float(np.mean([run["fit_seconds"][k] for run in runs])), 1) for k in runs[0]["fit_seconds"]
        },
        "em_iterations": {k: [run["em_iterations"][k] for run in runs] for k in runs[0]["em_iterations"]},
        "ridge_alpha": [run["ridge_alpha"] for run in runs],
        "feature_seconds": round(float(np.mean([run["feature_seconds"] for run in runs])), 1),
        "per_seed": [run["results"] for run in runs],
    }


def pose_space_floors(env: SilhouettePoseEnv, train: PoseDataset, test: PoseDataset) -> dict[str, dict]:
    """What poses from the training set can score at best, whatever the features: each test
    pose's nearest training pose in joint angles (chord distance over the scored angles), and
    the training set's mean pose, both given the true heading. Diagnoses, not methods."""
    mask = env.codec.scored_angles[1:]  # the joints' scored angles; the heading is taken from the truth

    def embedded(poses):
        angles = env.codec.angles(poses)[:, 1:][:, mask]
        return np.hstack([np.cos(angles), np.sin(angles)])

    def with_true_heading(poses):
        poses = np.array(poses, dtype=np.float64)
        poses[:, :2] = test.poses[:, :2]
        return poses

    nearest = train.poses[cKDTree(embedded(train.poses)).query(embedded(test.poses))[1]]
    angles = env.codec.angles(train.poses)[:, 1:]
    mean = np.concatenate([[1.0, 0.0], np.arctan2(np.sin(angles).mean(0), np.cos(angles).mean(0))])
    return {
        "nearest training pose, true heading": evaluate(env, with_true_heading(nearest), test),
        "training mean pose, true heading": evaluate(env, with_true_heading(np.tile(mean, (len(test), 1))), test),
    }


def mirror_floor(env: SilhouettePoseEnv, test: PoseDataset) -> dict[str, float]:
    """Half of every score of the test poses' depth mirrors (``sma_env.ambiguity``): what an
    estimator that cannot tell a body from its mirror scores at best, on average over the test
    clips and their mirrored twins, which draw nearly the same silhouettes. A diagnosis."""
    mirrored = np.empty_like(test.poses)
    for view in np.unique(test.views):
        rows = test.views == view
        mirrored[rows] = env.codec.depth_mirror(test.poses[rows], test.viewpoints[view][1])
    halved = ("angle_error_deg", "heading_error_deg", "mpjpe_mm", "marker_error_pct_height")  # up to the mirror: 0
    return {metric: value / 2 for metric, value in scores(env, mirrored, test).items() if metric in halved}


def _rendered_feedback(env: SilhouettePoseEnv, extract, poses, features, rng, n_fit: int = 2000) -> RenderedFeedback:
    """zeta*: render each pose, compute its features; Sigma_zeta from n_fit training pairs."""
    chosen = np.sort(rng.choice(len(poses), size=min(n_fit, len(poses)), replace=False))
    return RenderedFeedback(env.render_poses, extract).fit(poses[chosen], features[chosen])


def build_parser() -> argparse.ArgumentParser:
    """The command's arguments (``main`` parses them; tests take their defaults from here)."""
    parser = argparse.ArgumentParser(prog="python -m sma_model.benchmark", description=__doc__.split("\n")[0])
    parser.add_argument("--protocol", choices=("cmu", "builtin"), default="cmu")
    parser.add_argument(
        "--mocap", type=Path, default=MOCAP, help="the CMU .bvh folder the cmu protocol reads (../shared/mocap)"
    )
    parser.add_argument("--features", nargs="+", choices=FEATURE_KINDS, default=list(FEATURE_KINDS))
    parser.add_argument(
        "--frames-per-clip", type=positive_int, default=None, help="at most this many training frames per clip"
    )
    parser.add_argument("--maps", type=positive_int, default=15)
    parser.add_argument("--hidden", type=positive_int, default=15)
    parser.add_argument("--components", type=positive_int, default=20)
    parser.add_argument("--samples", type=positive_int, default=100, help="multiple-sampling draws per input")
    parser.add_argument(
        "--weight-decay",
        type=non_negative_float,
        default=3e-3,
        help="L2 penalty on the weights of every MLP fit: the SMA's, the first system's, the single MLP's",
    )
    em = parser.add_argument_group("EM (the SMA and the single MLP; unset: SpecializedMappings' defaults)")
    em.add_argument("--em-max-iter", type=positive_int, default=None, help="at most this many EM iterations (200)")
    em.add_argument(
        "--em-tol", type=non_negative_float, default=None, help="relative likelihood change that stops EM (0.005)"
    )
    em.add_argument("--temperature", type=at_least_one, default=None, help="initial annealing temperature (10)")
    em.add_argument(
        "--final-temperature",
        type=unit_interval,
        default=None,
        help="where annealing ends (1); below 1 drives the SMA's ownership towards binary, as the thesis' schedule",
    )
    em.add_argument(
        "--cluster-on",
        choices=CLUSTERINGS,
        default="outputs",
        help="what the initial clustering of the SMA and the first system groups: the poses (default) or, as "
        "the thesis, the joints' image positions, which part bodies facing the camera from bodies facing away",
    )
    parser.add_argument(
        "--sc-bandwidth-scale",
        type=positive_float,
        default=None,
        help="the shape contexts' voting bandwidth, in mean distances between neighbouring centres (1)",
    )
    parser.add_argument(
        "--feedback-hidden", type=positive_int, default=25, help="hidden units of the learned feedback (the thesis: 25)"
    )
    parser.add_argument(
        "--rendered-feedback",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="also choose the SMA's hypotheses by rendering them (the env's fast renderer when it has one)",
    )
    deep = parser.add_argument_group("the larger MLP (sma_model.deep), a diagnosis of what capacity buys")
    deep.add_argument("--deep", action="store_true", help="also fit it and score it as a row of its own")
    deep.add_argument("--deep-layers", type=positive_int, default=None, help="its hidden layers (2)")
    deep.add_argument("--deep-hidden", type=positive_int, default=None, help="units per hidden layer (512)")
    deep.add_argument("--deep-activation", choices=ACTIVATIONS, default=None, help="its hidden units (relu)")
    parser.add_argument(
        "--seen-fraction",
        type=float,
        default=0.0,
        help="train also on this first fraction of each test clip and test on the rest (0: off)",
    )
    parser.add_argument("--seed", type=non_negative_int, default=0)
    parser.add_argument(
        "--seeds", type=positive_int, default=1, help="repeat with seeds seed, seed + 1, ...: mean ± std"
    )
    return parser


def _settle_dependent_options(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """Refuse an option that nothing it needs is there to use (it would be ignored without a word),
    then put in the defaults the help gives."""
    for option, default in (("deep_layers", 2), ("deep_hidden", 512), ("deep_activation", "relu")):
        if getattr(args, option) is not None and not args.deep:
            parser.error(f"--{option.replace('_', '-')} shapes the larger MLP: add --deep")
        if getattr(args, option) is None:
            setattr(args, option, default)
    if args.sc_bandwidth_scale is not None and "shape_context" not in args.features:
        parser.error("--sc-bandwidth-scale sets the shape contexts' voting: it needs --features shape_context")
    if args.sc_bandwidth_scale is None:
        args.sc_bandwidth_scale = 1.0 if "shape_context" in args.features else None  # None: no shape contexts


@training_threads()
def main(argv: list[str] | None = None) -> dict:
    parser = build_parser()
    args = parser.parse_args(argv)
    args.features = list(dict.fromkeys(args.features))  # each feature type's fits once
    _settle_dependent_options(parser, args)
    train_clips, test_clips = protocol_clips(args.protocol, args.mocap)
    with usage_errors(parser, "--mocap"):  # before minutes of rendering: a test file missing, two skeletons
        training = distinct_clips(train_clips, "the training clips")
        if clips_pose_layout(training, "the training clips") != clips_pose_layout(
            held_out_clips(test_clips, training), "the test clips"
        ):
            raise ValueError("the test clips' skeleton differs from the training clips'; use clips of one skeleton")
    if args.seen_fraction:
        with usage_errors(parser, "--seen-fraction"):  # not a fraction, or a clip too short to split
            seen, test_clips = split_clips(test_clips, args.seen_fraction)
        train_clips = [*train_clips, *seen]
    train = build_dataset(train_clips, 32, max_frames_per_clip=args.frames_per_clip)
    test = build_dataset(test_clips, 8)
    env = SilhouettePoseEnv(clips=test_clips, viewpoints=1)
    rendering_env = {}

    def test_env() -> SilhouettePoseEnv:
        if not rendering_env:
            try:
                rendering_env["env"] = SilhouettePoseEnv(clips=test_clips, viewpoints=1, renderer="fast")
            except ValueError:  # an env without the fast renderer
                rendering_env["env"] = env
        return rendering_env["env"]

    report = {
        "protocol": args.protocol,
        "seen_fraction": args.seen_fraction,
        "cluster_on": args.cluster_on,
        "feedback_hidden": args.feedback_hidden,
        "sc_bandwidth_scale": args.sc_bandwidth_scale,
        "train_pairs": len(train),
        "test_pairs": len(test),
        "features": {},
        "environment": environment(),
    }
    print(f"ran on: {describe(report['environment'])}")
    if args.deep:
        report["deep"] = {"layers": args.deep_layers, "hidden": args.deep_hidden, "activation": args.deep_activation}
        units = "ReLUs" if args.deep_activation == "relu" else "sigmoids"
        print(f"{DEEP}: {args.deep_layers} hidden layer(s) of {args.deep_hidden} {units}")
    label = args.protocol + (f" (first {args.seen_fraction:g} of each test clip seen)" if args.seen_fraction else "")
    runs = []
    for offset in range(args.seeds):
        # Each seed and feature type draws everything (codebook, every fit) from a stream of its
        # own, made from the seed alone, so a type's figures do not depend on which others run.
        runs.append(
            {
                kind: run_features(kind, train, test, env, np.random.default_rng(args.seed + offset), args, test_env)
                for kind in args.features
            }
        )
    for kind in args.features:
        report["features"][kind] = over_seeds([run[kind] for run in runs])
        seeds = f", {args.seeds} seeds: mean ± std" if args.seeds > 1 else ""
        print(f"\n{label}, {kind} features ({len(train)} training pairs, {len(test)} test pairs{seeds}):")
        print(f"{'method':<37}{'angle (deg)':>14}{'heading':>9}{'MPJPE (mm)':>12}{'up to mirror':>14}"
              f"{'marker (%)':>12}{'on training pairs (deg)':>26}")  # fmt: skip
        figures_of = report["features"][kind]
        for name, figures in figures_of["results"].items():
            angle = _with_spread(figures_of, "results", name)
            trained = _with_spread(figures_of, "training", name) if name in figures_of["training"] else "-"
            print(f"{name:<37}{angle:>14}{figures['heading_error_deg']:>9.1f}{figures['mpjpe_mm']:>12.0f}"
                  f"{figures['mpjpe_mirror_mm']:>14.0f}"
                  f"{figures['marker_error_pct_height']:>12.2f}{trained:>26}")  # fmt: skip
        print("fit seconds:", figures_of["fit_seconds"], "EM iterations:", figures_of["em_iterations"], end=" ")
        print("ridge alpha:", figures_of["ridge_alpha"])
    report["floors"] = pose_space_floors(env, train, test)
    print(f"\n{label}, what training poses can score at best (no features):")
    for name, figures in report["floors"].items():
        print(f"{name:<40}{figures['angle_error_deg']:>8.2f} deg{figures['mpjpe_mm']:>8.0f} mm")
    report["mirror_floor"] = floor = mirror_floor(env, test)
    print(
        f"{label}, the depth-mirror floor (half the mirrors' scores): {floor['angle_error_deg']:.2f} deg, "
        f"heading {floor['heading_error_deg']:.1f} deg, {floor['mpjpe_mm']:.0f} mm, "
        f"marker {floor['marker_error_pct_height']:.2f} %"
    )
    print(json.dumps(report))
    return report


if __name__ == "__main__":
    main()
