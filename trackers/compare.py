"""Run every tracker on the same env episodes and report which tracks best, and at what cost.

    python -m trackers.compare                        # the built-in default (a few minutes)
    python -m trackers.compare --train-clips ../shared/mocap/cmu_02_04_jump_balance.bvh ... \\
        --clips ../shared/mocap/cmu_07_01_walk.bvh ../shared/mocap/cmu_16_36_run_jog.bvh \\
        --views 8 --seeds 5 --out report/

Trains (or loads from the cache) what the trackers need on the training clips
(``trackers.training``), then plays every test clip from every viewpoint once per seed: the
episode's silhouettes (with its own corruption, ``corruption_seed``) are rendered once and fed to
every tracker, so all of them see the same frames. ``--seen-fraction F`` adds the first F of each
test clip to the training clips and plays only the rest, so that training has seen other cycles of
the test motions (as in the papers). Episodes run in parallel worker processes. Writes
``results.md`` (the table, and which tracker won), ``results.csv``, ``results.json``,
``episodes.npz`` (every episode's per-frame figures, from which the tables can be recomputed) and
PNG plots to ``--out``; the last line printed is the JSON summary.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import time
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from sma_env import BUILTIN_NAMES
from sma_env.ambiguity import mirror_distances
from sma_env.cli import (
    corruption_spec,
    distinct_clips,
    folder,
    held_out_clips,
    non_negative_int,
    positive_float,
    positive_int,
    repeated,
    usage_errors,
)
from sma_env.clip import Clip
from sma_env.corruption import Corruption
from sma_env.env import SilhouettePoseEnv
from sma_env.specs import clips_pose_layout, resolve_clips, split_clips
from sma_model.provenance import environment
from sma_model.train import CLUSTERINGS
from trackers.registry import (
    KALMAN_TRACKER_NAMES,
    OPTIONAL_TRACKER_NAMES,
    PARTICLE_TRACKER_NAMES,
    TRACKER_NAMES,
    make_tracker,
)
from trackers.report import METRICS, summarise, write_report
from trackers.training import KitSettings, load_kit, load_or_train_kit

# The report's depth-mirror floors: a score, and the sma_env.ambiguity distance that sets it.
FLOORS = {
    "angle_error_deg": "mirror_angle_deg",
    "heading_error_deg": "mirror_heading_deg",
    "mpjpe_mm": "mirror_mpjpe_mm",
}
DEFAULT_TRAIN = [name for name in BUILTIN_NAMES if name != "walk"]
DEFAULT_TEST = ["walk"]
RENDERED = {"sma_condensation_silhouette", "sma_condensation_mirrors", "sma_condensation_fused"}
# What each row of the JSON line the command ends with holds
SUMMARY_KEYS = ("tracker", "clip", "angle_error_deg", "heading_error_deg", "mpjpe_mm", "mpjpe_mirror_mm", "lost_pct",
                "ms_per_frame")  # fmt: skip

# -- one episode, in a worker --------------------------------------------------------------------

_worker: dict = {}


def _start_worker(
    kit_folder: str, env_options: dict, tracker_names: list[str], n_particles: int, error_scale: float = 1.0
) -> None:
    import torch

    torch.set_num_threads(1)
    _worker["kit"] = load_kit(Path(kit_folder))
    _worker["env"] = SilhouettePoseEnv(**env_options)
    _worker["names"], _worker["n_particles"], _worker["error_scale"] = tracker_names, n_particles, error_scale
    if RENDERED & set(tracker_names):
        _worker["render_env"] = SilhouettePoseEnv(**{**env_options, "corruption": None, "renderer": "fast"})


def corruption_seed(seed: int, clip: int, view: int) -> int:
    """The env's seed for episode (``clip``, ``view``, ``seed``), which only its corruption draws
    from: a stream of its own for every episode, apart from the trackers', which start from ``seed``
    (before 2026-12-24 the env took ``seed`` too, so the damage drew the trackers' numbers and was
    the same at every clip and view of a seed)."""
    return int(np.random.SeedSequence([seed, clip, view]).generate_state(1)[0])


def run_episode(job: tuple[int, int, int], max_frames: int | None = None) -> dict:
    """Every tracker on one (clip, view, seed) episode: per-frame scores, times and sample sizes."""
    clip, view, seed = job
    env, kit = _worker["env"], _worker["kit"]
    options = {"clip": clip, "view": view, "frame": 0}
    observation, info = env.reset(seed=corruption_seed(seed, clip, view), options=options)
    observations, infos = [observation], [info]
    terminated = False
    while not terminated and (max_frames is None or len(observations) < max_frames):
        observation, _, terminated, _, info = env.step(info["pose"].astype(np.float32))
        observations.append(observation)
        infos.append(info)
    # Every frame described afresh, so that this is the features' time (another seed's episode of
    # this clip and view may have left the same frames in the cache); every tracker then reads them.
    kit.front_end.clear_cache()
    features_start = time.perf_counter()
    for observation in observations:
        kit.front_end.features(observation)
    features_ms = 1000 * (time.perf_counter() - features_start) / len(observations)

    results = {"clip": env.clips[clip].name, "view": view, "seed": seed, "trackers": {}}
    results |= {"features_ms": features_ms, "frames": len(observations)}
    for name in _worker["names"]:
        render, mirror = None, None
        if name in RENDERED:
            render_env = _worker["render_env"]

            def render(poses, render_env=render_env):
                return render_env.render_poses(poses, view)

            def mirror(poses, render_env=render_env):
                # the viewpoint's elevation is the line of sight's: compare's camera follows the root
                return render_env.codec.depth_mirror(poses, render_env.viewpoints[view].elevation)

        tracker = make_tracker(
            name,
            kit,
            render=render,
            n_particles=_worker["n_particles"],
            rng=seed,
            mirror=mirror,
            error_scale=_worker["error_scale"],
        )
        estimates, seconds = [], []
        for t, observation in enumerate(observations):
            kit.front_end.features(observation)  # cached above (again only if the cache forgot it)
            start = time.perf_counter()
            estimate = tracker.reset(observation, infos[0], seed=seed) if t == 0 else tracker.step(observation)
            seconds.append(time.perf_counter() - start)
            estimates.append(estimate)
        scores = {m: [] for m in METRICS}
        for t, estimate in enumerate(estimates):
            try:
                scored = env.score(estimate.pose, t)
            except ValueError as error:  # a NaN pose, say: name the tracker and the episode
                where = f"{name} on {results['clip']!r}, view {view}, seed {seed}, frame {t}"
                raise ValueError(f"{where}: {error}") from error
            for metric, value in scored.items():
                scores[metric].append(value)
        results["trackers"][name] = {
            **{m: np.asarray(v) for m, v in scores.items()},
            "ms": 1000 * np.asarray(seconds),
            "ess": np.array(
                [np.nan if e.effective_sample_size is None else e.effective_sample_size for e in estimates]
            ),
            "reseeded": int(sum(e.reseeded for e in estimates[1:])),
            "poses": np.stack([e.pose for e in estimates]),
        }
    results["truth"] = np.stack([i["pose"] for i in infos])
    return results


# -- summaries -----------------------------------------------------------------------------------


def mirror_floors(env: SilhouettePoseEnv, max_frames: int | None = None) -> dict[str, dict[str, float]]:
    """Per test clip, over the frames its episodes score from every viewpoint, half the mean
    distance of the truth from its depth mirror (``sma_env.ambiguity``): a tracker that cannot
    tell the two apart has at least this angle error, heading error and MPJPE on average over the
    clip and its mirrored twin, which draws nearly the same silhouettes."""
    floors = {}
    for c, clip in enumerate(env.clips):
        pooled = [mirror_distances(env, c, view) for view in range(len(env.viewpoints))]
        floors[clip.name] = {
            metric: float(np.mean(np.concatenate([d[key][:max_frames] for d in pooled])) / 2)
            for metric, key in FLOORS.items()
        }
    return floors


def features_ms_per_frame(episodes: list[dict]) -> float:
    """The features' mean time per frame over every frame of ``episodes`` (each episode's mean
    weighted by its frames: a walk of 79 frames counts for more than a run of 47)."""
    frames = np.array([e["frames"] for e in episodes], dtype=float)
    return float(np.dot([e["features_ms"] for e in episodes], frames) / frames.sum())


def _clip_label(spec) -> str:
    """A clip spec as the report names it: a path or name as given, a Clip object by its name."""
    return spec.name if isinstance(spec, Clip) else str(spec)


# -- the command ---------------------------------------------------------------------------------


def run_episodes(jobs: list[tuple[int, int, int]], worker_setup: tuple, workers: int, max_frames: int | None) -> list:
    """``run_episode`` of every (clip, view, seed) job in ``workers`` spawned processes, each set up
    by ``_start_worker(*worker_setup)``; the episodes in the jobs' order. When an episode fails the
    episodes still queued are cancelled and the error raised at once, with a note of the episode
    and how many were cancelled (or, when a worker could not start or was killed, of that); on
    Ctrl-C they are cancelled too, and the interrupt raised without a note."""
    # Each worker does small linear algebra on one core: threaded BLAS or OpenMP in every worker
    # would oversubscribe the cores (the workers read these when they import numpy and torch).
    # One of each, whatever the caller's environment says; the caller's is restored afterwards.
    threads = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
    before = {variable: os.environ.get(variable) for variable in threads}
    os.environ.update(dict.fromkeys(threads, "1"))
    context = multiprocessing.get_context("spawn")  # GL contexts do not survive fork
    try:
        with ProcessPoolExecutor(workers, mp_context=context, initializer=_start_worker, initargs=worker_setup) as pool:
            futures = [pool.submit(run_episode, job, max_frames) for job in jobs]
            episodes = []
            try:
                for future in tqdm(futures, desc="episodes", unit="episode"):
                    episodes.append(future.result())
            except BaseException as error:  # a failed episode, or Ctrl-C: say so now, not after every queued one
                cancelled = sum(f.cancel() for f in futures)
                pool.shutdown(wait=False, cancel_futures=True)
                if isinstance(error, BrokenProcessPool):  # no episode's fault: say what stopped
                    error.add_note("a worker process failed to start (loading the kit, say) or was killed")
                elif isinstance(error, Exception):
                    clip, view, seed = jobs[len(episodes)]
                    where = f"in the episode of clip {clip}, view {view}, seed {seed}"
                    error.add_note(f"{where}; {cancelled} queued episodes cancelled")
                raise
            return episodes
    finally:
        for variable, value in before.items():
            if value is None:
                os.environ.pop(variable, None)
            else:
                os.environ[variable] = value


def build_parser() -> argparse.ArgumentParser:
    """The command line of ``python -m trackers.compare``; ``main`` checks what it parses."""
    parser = argparse.ArgumentParser(prog="python -m trackers.compare", description=__doc__.split("\n")[0])
    parser.add_argument("--train-clips", nargs="+", default=DEFAULT_TRAIN, help="built-in names, .bvh files, folders")
    parser.add_argument("--clips", nargs="+", default=DEFAULT_TEST, help="test clips (default: the built-in walk)")
    parser.add_argument("--views", type=positive_int, default=4, help="test viewpoints, a ring (default 4)")
    parser.add_argument("--train-views", type=positive_int, default=16, help="training viewpoints, a ring (default 16)")
    parser.add_argument(
        "--trackers",
        nargs="+",
        default=list(TRACKER_NAMES),
        help=f"which (default: all but the optional {', '.join(OPTIONAL_TRACKER_NAMES)})",
    )
    defaults = KitSettings()
    parser.add_argument("--maps", type=positive_int, default=defaults.maps, help=f"SMA maps (default {defaults.maps})")
    parser.add_argument(
        "--hidden", type=positive_int, default=defaults.hidden, help=f"hidden units ({defaults.hidden})"
    )
    parser.add_argument(
        "--components",
        type=positive_int,
        default=defaults.components,
        help=f"pose PCA components ({defaults.components})",
    )
    parser.add_argument(
        "--max-iter", type=positive_int, default=defaults.max_iter, help=f"EM iterations ({defaults.max_iter})"
    )
    parser.add_argument("--seeds", type=positive_int, default=2, help="seeds per episode (default 2)")
    parser.add_argument(
        "--kit-seed",
        type=non_negative_int,
        default=defaults.seed,
        help=f"seed of the kit's training: another seed trains another kit on the same pairs (default {defaults.seed})",
    )
    parser.add_argument(
        "--cluster-on",
        choices=CLUSTERINGS,
        default=defaults.cluster_on,
        help="what the SMA's EM starts from: clusters of the poses (default) or of the joints' image positions",
    )
    parser.add_argument(
        "--seen-fraction",
        type=float,
        default=0.0,
        help="train also on this first fraction of each test clip and test on the rest (default 0: off)",
    )
    parser.add_argument(
        "--corruption", type=corruption_spec, default=None, help="mild, moderate, severe or a level in [0, 1]"
    )
    parser.add_argument("--particles", type=int, default=None, help="particles per filter (default 500)")
    parser.add_argument("--max-frames", type=int, default=None, help="at most this many frames per episode")
    parser.add_argument(
        "--error-scale",
        type=positive_float,
        default=None,
        help="multiplies the SMA's error covariance in the trackers with Kalman filters "
        f"({', '.join(KALMAN_TRACKER_NAMES)}) beyond the default, which is the training pairs' "
        "errors scaled by the SMA's held-out errors (S x 4, R x 3: trackers.registry); default 1",
    )
    parser.add_argument("--workers", type=positive_int, default=min(2, os.cpu_count() or 1), help="worker processes")
    parser.add_argument("--cache-dir", type=folder, default=None, help="cache folder (default: sma_env's)")
    parser.add_argument("--out", type=folder, default="report", help="report folder (default report/)")
    return parser


def _check_arguments(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """What the parser alone cannot refuse; fills in the defaults of --particles and --error-scale,
    and warns of more --workers than cores."""
    known = TRACKER_NAMES + OPTIONAL_TRACKER_NAMES
    unknown = sorted(set(args.trackers) - set(known))
    if unknown:
        parser.error(f"unknown trackers {unknown}; expected names among {list(known)}")
    for option, names in (("--trackers", args.trackers), ("--clips", args.clips)):
        twice = repeated(names)
        if twice:
            parser.error(f"{option} names {twice} more than once")
    if args.particles is not None and args.particles < 2:
        parser.error(f"expected --particles of at least 2, got {args.particles}")
    # Settings no tracker named would use, given even at their defaults: the report would record
    # them as if they had mattered
    if args.error_scale is not None and not set(args.trackers) & set(KALMAN_TRACKER_NAMES):
        parser.error(f"--error-scale scales the trackers {list(KALMAN_TRACKER_NAMES)}, and --trackers names none")
    if args.particles is not None and not set(args.trackers) & set(PARTICLE_TRACKER_NAMES):
        parser.error(f"--particles sets the trackers {list(PARTICLE_TRACKER_NAMES)}, and --trackers names none")
    args.particles = 500 if args.particles is None else args.particles
    args.error_scale = 1.0 if args.error_scale is None else args.error_scale
    if args.workers > (os.cpu_count() or 1):
        print(f"--workers {args.workers} is more than the {os.cpu_count()} cores: ms/frame will count waiting")
    if args.max_frames is not None and args.max_frames < 2:
        parser.error(f"expected --max-frames of at least 2 (the first frame starts a track), got {args.max_frames}")


def main(argv: list[str] | None = None) -> dict:
    """Run the comparison (the module docstring says what it does); returns the JSON summary it prints last."""
    parser = build_parser()
    args = parser.parse_args(argv)
    _check_arguments(parser, args)
    train_clips, test_clips = list(args.train_clips), list(args.clips)
    # Before the kit's training: a mistyped clip, corruption or folder should not cost minutes first.
    with usage_errors(parser, "--train-clips"):
        training = distinct_clips(train_clips, "the training clips")
        train_layout = clips_pose_layout(training, "the training clips")
    with usage_errors(parser, "--clips"):  # with --seen-fraction too: training then sees all of such a clip
        held_out_clips(test_clips, training)
    if args.seen_fraction:
        with usage_errors(parser, "--clips"):
            test_clips = list(resolve_clips(test_clips, 30.0))  # the env's frame rate, at which they split
        with usage_errors(parser, "--seen-fraction"):  # not a fraction, or a clip too short to split
            seen, test_clips = split_clips(test_clips, args.seen_fraction)
        train_clips += seen
    corruption = args.corruption
    if corruption is not None:
        with usage_errors(parser, "--corruption"):
            if Corruption.from_spec(corruption).is_identity:  # "none" or 0: recorded as no corruption
                corruption = None
    start = time.perf_counter()
    env_options = {"clips": test_clips, "viewpoints": args.views, "corruption": corruption}
    out = Path(args.out)
    with usage_errors(parser, "--clips"):
        env = SilhouettePoseEnv(**env_options)
    with usage_errors(parser, "--out"):
        out.mkdir(parents=True, exist_ok=True)
    if tuple(env.pose_layout) != train_layout:
        parser.error(
            f"the test clips' skeleton ({len(env.pose_layout)} pose entries) differs from the training clips' "
            f"({len(train_layout)}{', named otherwise' if len(train_layout) == len(env.pose_layout) else ''}); "
            "use clips of one skeleton"
        )
    settings = KitSettings(
        views=args.train_views,
        maps=args.maps,
        hidden=args.hidden,
        components=args.components,
        max_iter=args.max_iter,
        seed=args.kit_seed,
        cluster_on=args.cluster_on,
    )
    kit, kit_folder = load_or_train_kit(train_clips, settings, cache_dir=args.cache_dir)
    print(f"trackers' training: {kit.summary} (cached in {kit_folder})")
    jobs = [(c, v, s) for c in range(len(env.clips)) for v in range(args.views) for s in range(args.seeds)]
    floors = mirror_floors(env, args.max_frames)
    env.close()
    names = list(args.trackers)
    worker_setup = (str(kit_folder), env_options, names, args.particles, args.error_scale)
    episodes = run_episodes(jobs, worker_setup, args.workers, args.max_frames)
    rows = summarise(episodes, names)
    meta = {
        "train_clips": [_clip_label(c) for c in train_clips],
        "train_views": args.train_views,
        "clips": [_clip_label(c) for c in test_clips],
        "seen_fraction": args.seen_fraction,
        "views": args.views,
        "seeds": args.seeds,
        "max_frames": args.max_frames,
        "corruption": corruption,
        "particles": args.particles,
        "error_scale": args.error_scale,
        "trackers": names,
        "kit": kit.summary,
        "settings": asdict(settings),
        "features_ms": features_ms_per_frame(episodes),
        "mirror_floors": floors,
        "environment": environment(),
    }
    print(write_report(out, rows, meta, episodes, env_options))
    print(f"report in {out}/results.md (plots beside it), {time.perf_counter() - start:.0f} s")
    summary = {
        "out": str(out),
        "seconds": round(time.perf_counter() - start, 1),
        "rows": [{key: row[key] for key in SUMMARY_KEYS} for row in rows],
    }
    print(json.dumps(summary))
    return summary


if __name__ == "__main__":
    main()
