"""Benchmark: env steps per second, and the cost of a bare ``mujoco.Renderer`` on the same body;
with ``--renderers``, the fast renderer against ``mujoco.Renderer``.

    python -m sma_env.bench                      # the built-in walk, 128 x 64
    python -m sma_env.bench --clip ../shared/mocap/cmu_07_01_walk.bvh --steps 600
    python -m sma_env.bench --renderers          # silhouettes per second and agreement

The env's step is split into kinematics (``mj_kinematics`` and camera placement), rendering
(scene update and segmentation render) and the rest (scoring the action, info, bookkeeping).
The bare loop replays the very frames the env rendered (qpos and camera) on the same model and
renders them by segmentation with the same scene options: the floor of what any env built on
``mujoco.Renderer`` can cost.
Both are timed in the same process, interleaved in rounds so that a busy machine slows both.
The last line printed is a JSON object with the figures.

``--renderers`` times ``env.render_poses`` (what trackers and ``RenderedFeedback`` call) with
``renderer="mujoco"`` and ``renderer="fast"`` on the same poses, batch by batch, interleaved in
rounds, and a silhouette-overlap likelihood of the largest batch; then compares the two
renderers' silhouettes (intersection over union) on every frame of every clip, built-in and in
``../shared/mocap``, from 8 viewpoints, one pair of envs per skeleton.
"""

from __future__ import annotations

import argparse
import json
import time
import tracemalloc
from pathlib import Path

import mujoco
import numpy as np

from sma_env import metrics
from sma_env.body import matrix_to_quat
from sma_env.builtin import BUILTIN_NAMES
from sma_env.cli import frames_per_second, non_negative_float, positive_int, usage_errors
from sma_env.clip import Clip
from sma_env.env import SilhouettePoseEnv
from sma_env.specs import resolve_clips

MOCAP = Path(__file__).resolve().parents[2] / "shared" / "mocap"
PEAK_BATCH = 5000  # poses in the batch whose peak memory the renderers benchmark reports
RENDERER_TARGETS = {"fast_per_s": 10_000, "ratio": 30.0, "mean_iou": 0.98, "min_iou": 0.95, "likelihood_fps": 20.0}


class _Timer:
    """Wraps a method, adds its wall time to a running total and keeps its arguments."""

    def __init__(self, function, keep: bool = False):
        self.function, self.seconds, self.calls = function, 0.0, [] if keep else None

    def __call__(self, *args, **kwargs):
        start = time.perf_counter()
        try:
            return self.function(*args, **kwargs)
        finally:
            self.seconds += time.perf_counter() - start
            if self.calls is not None:
                self.calls.append(tuple(np.array(a, copy=True) if isinstance(a, np.ndarray) else a for a in args))


def time_env(env: SilhouettePoseEnv, steps: int, seed: int) -> tuple[dict[str, float], list]:
    """Mean milliseconds per step of an ``env.step`` loop whose agent returns the last truth,
    and the (qpos, camera) of every frame it rendered."""
    renderer = env.scene.body_renderer
    kinematics, render = _Timer(renderer.set_pose, keep=True), _Timer(renderer.silhouette)
    renderer.set_pose, renderer.silhouette = kinematics, render
    try:
        _, info = env.reset(seed=seed)
        done, total, count = False, 0.0, 0
        in_steps = {"kinematics": 0.0, "render": 0.0}  # the timers' seconds inside env.step only
        while count < steps:
            if done:
                _, info = env.reset()  # its frame is not in the step total, so not in the split
            action = info["pose"].astype(np.float32)
            before = kinematics.seconds, render.seconds
            start = time.perf_counter()
            _, _, done, _, info = env.step(action)
            total += time.perf_counter() - start
            in_steps["kinematics"] += kinematics.seconds - before[0]
            in_steps["render"] += render.seconds - before[1]
            count += 1
    finally:
        del renderer.set_pose, renderer.silhouette
    per_step = 1000 * total / count
    return {
        "step_ms": per_step,
        "kinematics_ms": 1000 * in_steps["kinematics"] / count,
        "render_ms": 1000 * in_steps["render"] / count,
        "rest_ms": per_step - 1000 * (in_steps["kinematics"] + in_steps["render"]) / count,
    }, kinematics.calls


def time_bare_renderer(env: SilhouettePoseEnv, frames: list) -> float:
    """Mean milliseconds per frame of setting qpos and camera, ``mj_kinematics`` and a
    segmentation render, replaying the (qpos, camera) frames that ``time_env`` rendered."""
    model = env.body.model
    data = mujoco.MjData(model)
    quality = model.vis.quality
    quality.numslices, quality.numstacks = 16, 8  # as the env's silhouette renderer
    renderer = mujoco.Renderer(model, *env.image_size)
    renderer.enable_segmentation_rendering()
    option = mujoco.MjvOption()
    option.geomgroup[:] = 0
    option.geomgroup[2] = 1
    qpos = [q for q, _ in frames]
    positions = [c.position for _, c in frames]
    quats = [matrix_to_quat(c.rotation) for _, c in frames]
    camera = model.camera("view").id
    start = time.perf_counter()
    for q, position, quat in zip(qpos, positions, quats):
        data.qpos[:] = q
        model.cam_pos[camera], model.cam_quat[camera] = position, quat
        mujoco.mj_kinematics(model, data)
        mujoco.mj_camlight(model, data)
        renderer.update_scene(data, camera=camera, scene_option=option)
        renderer.render()
    seconds = time.perf_counter() - start
    renderer.close()
    return 1000 * seconds / len(frames)


def _mean_seconds(function, min_seconds: float) -> float:
    """Mean wall time of ``function()`` over as many calls as fill ``min_seconds`` (one at least)."""
    calls, start = 0, time.perf_counter()
    while True:
        function()
        calls += 1
        elapsed = time.perf_counter() - start
        if elapsed >= min_seconds:
            return elapsed / calls


def time_renderers(clip: str, batch_sizes: list[int], rounds: int, min_seconds: float) -> dict:
    """Silhouettes per second of ``render_poses`` for both renderers, and a likelihood's frame rate."""
    envs = {name: SilhouettePoseEnv(clips=[clip], viewpoints=8, renderer=name) for name in ("mujoco", "fast")}
    pool = np.concatenate([envs["fast"].render_frames(0, v)["poses"] for v in range(8)])
    pool = pool[np.random.default_rng(0).permutation(len(pool))]
    batches = {n: pool[np.arange(n) % len(pool)] for n in batch_sizes}
    observed = envs["mujoco"].render_poses(pool[:1], view=0)[0] > 0
    for env in envs.values():
        env.render_poses(pool[:1], view=0)  # warm up (the GL context)

    def likelihood(poses):
        # Silhouette overlap (intersection over union) of every particle with the observation.
        drawn = envs["fast"].render_poses(poses, view=0) > 0
        return (drawn & observed).sum(axis=(1, 2)) / (drawn | observed).sum(axis=(1, 2))

    best = {name: {n: np.inf for n in batch_sizes} for name in envs}
    largest, likelihood_seconds = batches[max(batch_sizes)], np.inf
    for _ in range(rounds):  # interleaved, so that a busy machine slows both
        for n, poses in batches.items():
            for name, env in envs.items():
                seconds = _mean_seconds(lambda env=env, poses=poses: env.render_poses(poses, view=0), min_seconds)
                best[name][n] = min(best[name][n], seconds)
        likelihood_seconds = min(likelihood_seconds, _mean_seconds(lambda: likelihood(largest), min_seconds))
    envs["mujoco"].close()
    # The fast renderer draws in chunks, so its working memory should not grow with the batch:
    # the peak of a batch of 5,000 is the (5000, H, W) output and one chunk's arrays.
    tracemalloc.start()
    envs["fast"].render_poses(pool[np.arange(PEAK_BATCH) % len(pool)], view=0)
    peak_mib = tracemalloc.get_traced_memory()[1] / 2**20
    tracemalloc.stop()
    per_s = {name: {str(n): round(n / best[name][n], 1) for n in batch_sizes} for name in envs}
    return {
        "clip": envs["fast"].clips[0].name,
        "image": list(envs["fast"].image_size),
        "geoms": int(len(envs["fast"].body.body_geoms)),
        "mujoco_per_s": per_s["mujoco"],
        "fast_per_s": per_s["fast"],
        "ratio": {str(n): round(best["mujoco"][n] / best["fast"][n], 2) for n in batch_sizes},
        "likelihood": {"particles": max(batch_sizes), "fps": round(1 / likelihood_seconds, 1)},
        "fast_peak_mib": {"batch": PEAK_BATCH, "peak": round(peak_mib, 1)},
    }


def _skeleton_groups(clips: list[Clip]) -> list[list[Clip]]:
    groups: list[list[Clip]] = []
    for clip in clips:
        group = next((g for g in groups if g[0].skeleton.same_as(clip.skeleton)), None)
        if group is None:
            groups.append([clip])
        else:
            group.append(clip)
    return groups


def renderer_agreement(clips: list, views: int, frame_step: int, frame_rate: float) -> dict:
    """Intersection over union of the two renderers' silhouettes, every ``frame_step``-th frame of
    every clip from ``views`` viewpoints; an env pair per skeleton (an env holds one)."""
    resolved = [clip for spec in clips for clip in resolve_clips(spec, frame_rate)]
    ious, worst, per_clip = [], (np.inf, None), {}
    for group in _skeleton_groups(resolved):
        reference = SilhouettePoseEnv(clips=group, viewpoints=views, frame_rate=frame_rate)
        fast = SilhouettePoseEnv(clips=group, viewpoints=views, frame_rate=frame_rate, renderer="fast")
        for c, clip in enumerate(group):
            frames = np.arange(0, clip.n_frames, frame_step)
            clip_ious = []
            for v in range(views):
                iou = metrics.silhouette_iou(
                    reference.render_frames(c, v, frames)["silhouettes"],
                    fast.render_frames(c, v, frames)["silhouettes"],
                )
                clip_ious.append(iou)
                if iou.min() < worst[0]:
                    worst = (float(iou.min()), {"clip": clip.name, "view": v, "frame": int(frames[iou.argmin()])})
            clip_ious = np.concatenate(clip_ious)
            per_clip[clip.name] = [round(float(clip_ious.mean()), 4), round(float(clip_ious.min()), 4)]
            mean, low = per_clip[clip.name]
            print(f"  {clip.name}: {len(clip_ious)} silhouettes, IoU mean {mean:.4f} min {low:.4f}")
            ious.append(clip_ious)
        reference.close()
    ious = np.concatenate(ious)
    return {
        "clips": len(resolved),
        "frames": int(len(ious)),
        "views": views,
        "frame_rate": frame_rate,
        "frame_step": frame_step,
        "mean_iou": round(float(ious.mean()), 4),
        "min_iou": round(float(ious.min()), 4),
        "worst": worst[1],
        "per_clip_mean_min": per_clip,
    }


def main_renderers(args: argparse.Namespace) -> dict:
    """``--renderers``: speed side by side, then agreement; the last line is the JSON figures."""
    speed = time_renderers(args.clip, args.batch_sizes, args.rounds, args.seconds)
    for n in args.batch_sizes:
        print(
            f"batch {n}: mujoco.Renderer {speed['mujoco_per_s'][str(n)]} silhouettes/s, "
            f"fast {speed['fast_per_s'][str(n)]} silhouettes/s ({speed['ratio'][str(n)]} x)"
        )
    likelihood, peak = speed["likelihood"], speed["fast_peak_mib"]
    print(f"fast renderer, a batch of {peak['batch']}: memory peaks at {peak['peak']} MiB (tracemalloc)")
    print(f"silhouette-overlap likelihood of {likelihood['particles']} particles: {likelihood['fps']} frames/s")
    clips = args.clips
    if clips is None:
        clips = list(BUILTIN_NAMES) + [str(path) for path in sorted(MOCAP.glob("*.bvh"))]
    print(f"agreement over {len(clips)} clips at {args.views} viewpoints:")
    agreement = renderer_agreement(clips, args.views, args.frame_step, args.frame_rate)
    largest = str(max(args.batch_sizes))
    met = {
        "fast_per_s": speed["fast_per_s"][largest] >= RENDERER_TARGETS["fast_per_s"],
        "ratio": speed["ratio"][largest] >= RENDERER_TARGETS["ratio"],
        "batch_1_not_slower": speed["ratio"].get("1", 1.0) >= 1.0,
        "mean_iou": agreement["mean_iou"] >= RENDERER_TARGETS["mean_iou"],
        "min_iou": agreement["min_iou"] >= RENDERER_TARGETS["min_iou"],
        "likelihood_fps": likelihood["fps"] >= RENDERER_TARGETS["likelihood_fps"],
    }
    figures = {
        "mode": "renderers",
        **speed,
        "agreement": agreement,
        "targets": {**RENDERER_TARGETS, "at_batch": int(largest)},
        "met": met,
    }
    print(json.dumps(figures))
    return figures


# The options of the renderer comparison; the env timing has --steps, and both --clip and --rounds.
RENDERER_OPTIONS = ("--batch-sizes", "--seconds", "--clips", "--views", "--frame-step", "--frame-rate")


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(prog="python -m sma_env.bench", description=__doc__.split("\n")[0])
    parser.add_argument("--clip", default="walk", help="a built-in clip name or a .bvh file (default walk)")
    parser.add_argument("--steps", type=positive_int, default=300, help="steps per round (default 300)")
    parser.add_argument(
        "--rounds", type=positive_int, default=None, help="interleaved rounds; the best is reported (5; 3)"
    )
    parser.add_argument("--renderers", action="store_true", help="the fast renderer against mujoco.Renderer")
    parser.add_argument(
        "--batch-sizes", type=positive_int, nargs="+", default=[1, 64, 500], help="--renderers: batches"
    )
    parser.add_argument(
        "--seconds", type=non_negative_float, default=0.3, help="--renderers: least seconds per timing (0: one call)"
    )
    parser.add_argument("--clips", nargs="+", default=None, help="--renderers: agreement clips (default all)")
    parser.add_argument("--views", type=positive_int, default=8, help="--renderers: agreement viewpoints (default 8)")
    parser.add_argument("--frame-step", type=positive_int, default=1, help="--renderers: every n-th frame (default 1)")
    parser.add_argument(
        "--frame-rate", type=frames_per_second, default=30.0, help="--renderers: clips' frame rate (30)"
    )
    args = parser.parse_args(argv)
    other_mode = ("--steps",) if args.renderers else RENDERER_OPTIONS
    for option in other_mode:
        dest = option[2:].replace("-", "_")
        if getattr(args, dest) != parser.get_default(dest):
            parser.error(f"{option} applies only {'without' if args.renderers else 'with'} --renderers")
    if args.renderers:
        with usage_errors(parser, "--clip"):  # before any timing: a clip the env cannot play
            SilhouettePoseEnv(clips=[args.clip], renderer="fast").close()
        if args.clips is not None:
            with usage_errors(parser, "--clips"):  # the env per skeleton that the agreement builds
                args.clips = list(resolve_clips(args.clips, args.frame_rate))
                for group in _skeleton_groups(args.clips):
                    SilhouettePoseEnv(clips=group, frame_rate=args.frame_rate, renderer="fast").close()
        args.rounds = 3 if args.rounds is None else args.rounds
        return main_renderers(args)
    args.rounds = 5 if args.rounds is None else args.rounds
    with usage_errors(parser, "--clip"):
        env = SilhouettePoseEnv(clips=[args.clip])
    env.reset(seed=0)
    env.step(env.reset(seed=0)[1]["pose"].astype(np.float32))  # warm up: make the GL context
    env_rounds, bare_rounds = [], []
    for round_ in range(args.rounds):
        figures, frames = time_env(env, args.steps, seed=round_)
        env_rounds.append(figures)
        bare_rounds.append(time_bare_renderer(env, frames))
    best = min(env_rounds, key=lambda r: r["step_ms"])
    bare = min(bare_rounds)
    figures = {
        "clip": env.clips[0].name,
        "image": list(env.image_size),
        "geoms": int(len(env.body.body_geoms)),
        "env_steps_per_s": round(1000 / best["step_ms"], 1),
        "env_step_ms": round(best["step_ms"], 3),
        "kinematics_ms": round(best["kinematics_ms"], 3),
        "render_ms": round(best["render_ms"], 3),
        "rest_ms": round(best["rest_ms"], 3),
        "bare_renderer_ms": round(bare, 3),
        "bare_renderer_fps": round(1000 / bare, 1),
        "env_over_bare": round(best["step_ms"] / bare, 3),
        "target_env_over_bare": 1.3,
    }
    env.close()
    print(
        f"env: {figures['env_steps_per_s']} steps/s ({best['step_ms']:.2f} ms: kinematics {best['kinematics_ms']:.2f}, "
        f"render {best['render_ms']:.2f}, rest {best['rest_ms']:.2f})"
    )
    print(f"bare mujoco.Renderer segmentation: {figures['bare_renderer_fps']} frames/s ({bare:.2f} ms)")
    print(f"env / bare = {figures['env_over_bare']:.3f} (target <= 1.3)")
    print(json.dumps(figures))
    return figures


if __name__ == "__main__":
    main()
