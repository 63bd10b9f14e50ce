"""Benchmark: env steps per second, and the cost of a bare ``mujoco.Renderer`` on the same body.

    python -m sma_env.bench                      # the built-in walk, 128 x 64
    python -m sma_env.bench --clip ../shared/mocap/cmu_07_01_walk.bvh --steps 600

The env's step is split into kinematics (``mj_kinematics`` and camera placement), rendering
(scene update and segmentation render) and the rest (scoring the action, info, bookkeeping).
The bare loop poses the same model with the same qpos sequence and renders it by segmentation
with the same scene options: the floor of what any env built on ``mujoco.Renderer`` can cost.
Both are timed in the same process, interleaved in rounds so that a busy machine slows both.
The last line printed is a JSON object with the figures.
"""

from __future__ import annotations

import argparse
import json
import time

import mujoco
import numpy as np

from sma_env.env import SilhouettePoseEnv


class _Timer:
    """Wraps a method and adds its wall time to a running total."""

    def __init__(self, function):
        self.function, self.seconds = function, 0.0

    def __call__(self, *args, **kwargs):
        start = time.perf_counter()
        try:
            return self.function(*args, **kwargs)
        finally:
            self.seconds += time.perf_counter() - start


def time_env(env: SilhouettePoseEnv, steps: int, seed: int) -> dict[str, float]:
    """Mean milliseconds per step of an ``env.step`` loop whose agent returns the last truth."""
    renderer = env._renderer
    kinematics, render = _Timer(renderer.set_pose), _Timer(renderer.silhouette)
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
    return {
        "step_ms": per_step,
        "kinematics_ms": 1000 * kinematics.seconds / count,
        "render_ms": 1000 * render.seconds / count,
        "rest_ms": per_step - 1000 * (kinematics.seconds + render.seconds) / count,
    }


def time_bare_renderer(env: SilhouettePoseEnv, steps: int) -> float:
    """Mean milliseconds per frame of setting qpos and camera, ``mj_kinematics`` and a
    segmentation render, over the frames and cameras of the episode ``reset(seed=0)`` plays."""
    model = env.body.model
    data = mujoco.MjData(model)
    quality = model.vis.quality
    quality.numslices, quality.numstacks = 16, 8  # as the env's silhouette renderer
    renderer = mujoco.Renderer(model, *env.image_size)
    renderer.enable_segmentation_rendering()
    option = mujoco.MjvOption()
    option.geomgroup[:] = 0
    option.geomgroup[2] = 1
    env.reset(seed=0)
    qpos, cameras = env._episode["qpos"], env._episode["cameras"]
    positions = np.array([c.position for c in cameras])
    quats = np.array([_quat(c.rotation) for c in cameras])
    index = env.body.qpos_index()
    camera = model.camera("view").id
    start = time.perf_counter()
    for i in range(steps):
        t = i % len(qpos)
        data.qpos[index] = qpos[t]
        model.cam_pos[camera], model.cam_quat[camera] = positions[t], quats[t]
        mujoco.mj_kinematics(model, data)
        mujoco.mj_camlight(model, data)
        renderer.update_scene(data, camera=camera, scene_option=option)
        renderer.render()
    seconds = time.perf_counter() - start
    renderer.close()
    return 1000 * seconds / steps


def _quat(matrix: np.ndarray) -> np.ndarray:
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(matrix).reshape(9))
    return quat


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(prog="python -m sma_env.bench", description=__doc__.split("\n")[0])
    parser.add_argument("--clip", default="walk", help="a built-in clip name or a .bvh file (default walk)")
    parser.add_argument("--steps", type=int, default=300, help="steps per round (default 300)")
    parser.add_argument("--rounds", type=int, default=3, help="interleaved rounds; the best is reported")
    args = parser.parse_args(argv)
    env = SilhouettePoseEnv(clips=[args.clip])
    env.reset(seed=0)
    env.step(env.reset(seed=0)[1]["pose"].astype(np.float32))  # warm up: make the GL context
    time_bare_renderer(env, 20)
    env_rounds, bare_rounds = [], []
    for _ in range(args.rounds):
        env_rounds.append(time_env(env, args.steps, seed=0))
        bare_rounds.append(time_bare_renderer(env, args.steps))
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
