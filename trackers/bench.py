"""Frames per second of the particle filters at 500 particles (issue 4's speed figures).

    python -m trackers.bench                  # the built-in default kit, the built-in walk
    python -m trackers.bench --particles 500 --frames 90

Each filter tracks the same frames of one episode; a frame's time is the whole of it: the
silhouette's shape-context features (computed afresh for every filter: the front end's cache is
emptied) plus the filter's step. The silhouette-overlap filters render every particle with the
env's batched renderer (``renderer="fast"``). Then the silhouette likelihood alone (render 500
poses, score their overlap) on the built-in body and, when ../shared/mocap (or ``--mocap DIR``) holds
cmu_07_01_walk.bvh, the 43-joint CMU body. The last line is a JSON object with every figure.

It runs on ``--threads`` BLAS, OpenMP and torch threads (default 1). The filters' matrices are
small (260 x 260 at most), and on a 2-core machine threads cost more than they save:
``--threads 2`` made ``sma_icondensation`` about 8 times slower in the runs that
docs/log/trackers.md keeps (7.3 frames a second against 54.6-59.5), until every tracker's
``reset`` and ``step`` ran with one BLAS thread (``trackers.base.one_blas_thread``): with it
``--threads 2`` gives 50.3. Trackers inside a program of your own need no thread settings;
``trackers.compare`` still starts its workers with one thread of each kind.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch
from threadpoolctl import threadpool_limits

from sma_env.cli import folder, positive_int, usage_errors
from sma_env.env import SilhouettePoseEnv
from sma_env.specs import clips_pose_layout, resolve_clips
from trackers.compare import DEFAULT_TRAIN
from trackers.likelihoods import SilhouetteLikelihood
from trackers.registry import make_tracker
from trackers.states import pose_to_state
from trackers.training import KitSettings, load_or_train_kit

MOCAP = Path(__file__).resolve().parents[2] / "shared" / "mocap"
CMU_CLIP = "cmu_07_01_walk.bvh"  # the CMU body's likelihood is timed on it
FILTERS = (
    "sma_condensation",
    "sma_icondensation",
    "condensation",
    "sma_condensation_silhouette",
    "sma_condensation_fused",
)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(prog="python -m trackers.bench", description=__doc__.split("\n")[0])
    parser.add_argument("--particles", type=int, default=500)
    parser.add_argument("--frames", type=int, default=90, help="frames tracked per filter (default 90)")
    parser.add_argument("--clip", default="walk", help="test clip of the built-in skeleton (default the walk)")
    parser.add_argument("--cache-dir", type=folder, default=None)
    parser.add_argument("--threads", type=positive_int, default=1, help="BLAS, OpenMP and torch threads (default 1)")
    parser.add_argument(
        "--mocap",
        type=Path,
        default=None,
        help=f"the folder holding {CMU_CLIP}, to time the likelihood on the CMU body too "
        "(default ../shared/mocap beside the repository, skipped when it is not there)",
    )
    args = parser.parse_args(argv)
    if args.mocap is not None and not (args.mocap / CMU_CLIP).is_file():
        parser.error(f"--mocap: expected a folder holding {CMU_CLIP}, got {str(args.mocap)!r}")
    cmu_clip = (args.mocap or MOCAP) / CMU_CLIP
    args.cmu_clip = str(cmu_clip) if cmu_clip.is_file() else None
    for option, value in (("--particles", args.particles), ("--frames", args.frames)):
        if value < 2:
            parser.error(f"expected {option} of at least 2, got {value}")
    with usage_errors(parser, "--clip"):
        clips = resolve_clips([args.clip], 30.0)  # read once: the layout check takes the clips read
        layout = clips_pose_layout(clips)
    if len(clips) != 1:  # a folder: only its first file would be timed, under the folder's name
        parser.error(f"--clip: expected one clip, got a folder of {len(clips)}; name one of its files")
    if layout != clips_pose_layout(DEFAULT_TRAIN):
        parser.error("--clip: the benchmark's kit is trained on the built-in clips; give a clip of their skeleton")
    kit, _ = load_or_train_kit(DEFAULT_TRAIN, KitSettings(), cache_dir=args.cache_dir)
    torch_threads = torch.get_num_threads()
    torch.set_num_threads(args.threads)
    try:
        with threadpool_limits(limits=args.threads):
            figures = _measure(kit, args)
    finally:
        torch.set_num_threads(torch_threads)
    print(json.dumps(figures))
    return figures


def _measure(kit, args) -> dict:
    env = SilhouettePoseEnv(clips=[args.clip], viewpoints=8)
    render_env = SilhouettePoseEnv(clips=[args.clip], viewpoints=8, renderer="fast")
    observation, info = env.reset(seed=0, options={"clip": 0, "view": 1})
    observations = [observation]
    for _ in range(args.frames - 1):
        observation, _, terminated, _, info = env.step(info["pose"].astype(np.float32))
        observations.append(observation)
        if terminated:
            break
    figures = {"particles": args.particles, "frames": len(observations), "threads": args.threads}
    for name in FILTERS:
        tracker = make_tracker(
            name, kit, render=lambda poses: render_env.render_poses(poses, 1), n_particles=args.particles, rng=0
        )
        kit.front_end.clear_cache()
        tracker.reset(observations[0], seed=0)
        start = time.perf_counter()
        for observation in observations[1:]:
            kit.front_end.clear_cache()  # every frame pays for its features
            tracker.step(observation)
        seconds = (time.perf_counter() - start) / (len(observations) - 1)
        figures[name] = {"ms_per_frame": round(1000 * seconds, 2), "frames_per_second": round(1 / seconds, 1)}
        print(
            f"{name:30s} {1000 * seconds:7.2f} ms a frame = {1 / seconds:6.1f} frames/s at {args.particles} particles"
        )
    for clip in (args.clip, *([args.cmu_clip] if args.cmu_clip else [])):
        seconds = likelihood_seconds(clip, args.particles)
        name = Path(clip).stem
        figures[f"silhouette_likelihood_{name}"] = {"ms": round(1000 * seconds, 2), "per_second": round(1 / seconds, 1)}
        print(f"silhouette likelihood alone, {name}: {1000 * seconds:.2f} ms for {args.particles} particles")
    return figures


def likelihood_seconds(clip, n_particles: int, repeats: int = 10) -> float:
    """Seconds for one ``SilhouetteLikelihood`` evaluation of ``n_particles`` poses near the truth
    (rendering with the fast renderer, then the overlap), the best of ``repeats``."""
    env = SilhouettePoseEnv(clips=[clip], viewpoints=8, renderer="fast")
    observation, info = env.reset(seed=0, options={"clip": 0, "view": 1, "frame": 5})
    rng = np.random.default_rng(0)
    states = np.repeat(pose_to_state(info["pose"])[None], n_particles, axis=0)
    states[:, 1:] += 0.05 * rng.standard_normal(states[:, 1:].shape)
    likelihood = SilhouetteLikelihood(lambda poses: env.render_poses(poses, 1))
    likelihood.observe(observation, None)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        likelihood.log_likelihood(states)
        times.append(time.perf_counter() - start)
    return min(times)


if __name__ == "__main__":
    main()
