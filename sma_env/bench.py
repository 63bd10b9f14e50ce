"""Benchmark: env steps per second, and the cost of a bare ``mujoco.Renderer`` on the same body.

    python -m sma_env.bench                      # the built-in walk, 128 x 64
    python -m sma_env.bench --clip ../shared/mocap/cmu_07_01_walk.bvh --steps 600

The env's step is split into kinematics (``mj_kinematics`` and camera placement), rendering
(scene update and segmentation render) and the rest (scoring the action, info, bookkeeping).
The bare loop replays the very frames the env rendered (qpos and camera) on the same model and
renders them by segmentation with the same scene options: the floor of what any env built on
``mujoco.Renderer`` can cost.
Both are timed in the same process, interleaved in rounds so that a busy machine slows both.
The last line printed is a JSON object with the figures.
"""

from __future__ import annotations

import argparse
import json
import time

import mujoco
import numpy as np

from sma_env.body import matrix_to_quat
from sma_env.env import SilhouettePoseEnv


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
    renderer = env._renderer
    kinematics, render = _Timer(renderer.set_pose, keep=True), _Timer(renderer.silhouette)
    renderer.set_pose, renderer.silhouette = kinematics, render
    try:
        _, info = env.reset(seed=seed)
        done, total, count = False, 0.0, 0
        while count < steps:
            if done:
                _, info = env.reset()
            action = info["pose"].astype(np.float32)
            start = time.perf_counter()
            _, _, done, _, info = env.step(action)
            total += time.perf_counter() - start
            count += 1
    finally:
        del renderer.set_pose, renderer.silhouette
    per_step = 1000 * total / count
    # Frames rendered by reset are not in the step total: leave them out of the split too.
    per_frame = count / len(kinematics.calls)
    return {
        "step_ms": per_step,
        "kinematics_ms": 1000 * kinematics.seconds * per_frame / count,
        "render_ms": 1000 * render.seconds * per_frame / count,
        "rest_ms": per_step - 1000 * (kinematics.seconds + render.seconds) * per_frame / count,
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


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(prog="python -m sma_env.bench", description=__doc__.split("\n")[0])
    parser.add_argument("--clip", default="walk", help="a built-in clip name or a .bvh file (default walk)")
    parser.add_argument("--steps", type=int, default=300, help="steps per round (default 300)")
    parser.add_argument("--rounds", type=int, default=5, help="interleaved rounds; the best is reported (default 5)")
    args = parser.parse_args(argv)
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
