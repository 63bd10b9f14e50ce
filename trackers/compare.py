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
import csv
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
from sma_env.metrics import SCORES
from sma_env.specs import clips_pose_layout, resolve_clips, split_clips
from sma_model.provenance import describe, environment
from sma_model.train import CLUSTERINGS
from trackers.registry import (
    DESCRIPTIONS,
    KALMAN_TRACKER_NAMES,
    OPTIONAL_TRACKER_NAMES,
    PARTICLE_TRACKER_NAMES,
    TRACKER_NAMES,
    make_tracker,
)
from trackers.training import KitSettings, load_kit, load_or_train_kit

LOST_ANGLE_DEG, LOST_MPJPE_MM = 30.0, 150.0
METRICS = SCORES  # every score the env gives, per frame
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
SEES_TRUTH = {"dynamics_only"}  # starts from the true first pose: a reference line, not a contestant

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


def lost_runs(angle: np.ndarray, mpjpe: np.ndarray) -> tuple[np.ndarray, list[int], int]:
    """Frames lost (error above 30 degrees or 150 mm), the lengths of the lost stretches that end
    before the episode does (the frames it took to recover), and the length of the stretch still
    lost at the last frame (0 when the episode ends tracking)."""
    lost = (angle > LOST_ANGLE_DEG) | (mpjpe > LOST_MPJPE_MM)
    runs, length = [], 0
    for flag in lost:
        if flag:
            length += 1
        elif length:
            runs.append(length)
            length = 0
    return lost, runs, length


def summarise(episodes: list[dict], names: list[str]) -> list[dict]:
    """Rows per (tracker, clip): each metric's mean +- std over seeds, lost frames, recovery, cost."""
    rows = []
    clips = sorted({e["clip"] for e in episodes})
    for clip in clips:
        mine = [e for e in episodes if e["clip"] == clip]
        seeds = sorted({e["seed"] for e in mine})
        for name in names:
            row = {"tracker": name, "clip": clip, "episodes": len(mine), "frames": 0}
            per_seed = {m: [] for m in METRICS}
            lost_total, recover, ends_lost, ms, reseeded = 0, [], 0, [], 0
            for seed in seeds:
                runs = [e["trackers"][name] for e in mine if e["seed"] == seed]
                for metric in METRICS:
                    per_seed[metric].append(np.mean(np.concatenate([r[metric] for r in runs])))
                for r in runs:
                    lost, stretches, still_lost = lost_runs(r["angle_error_deg"], r["mpjpe_mm"])
                    lost_total += int(lost.sum())
                    row["frames"] += len(lost)
                    recover.extend(stretches)
                    ends_lost += still_lost > 0
                    ms.append(r["ms"][1:])
                    reseeded += r["reseeded"]
            for metric in METRICS:
                row[metric] = float(np.mean(per_seed[metric]))
                # one seed has no spread: None (empty in the CSV), not a spread of 0
                row[f"{metric}_std"] = float(np.std(per_seed[metric])) if len(seeds) > 1 else None
            row["lost_pct"] = 100.0 * lost_total / row["frames"]
            row["frames_to_recover"] = float(np.mean(recover)) if recover else None
            row["episodes_ending_lost"] = ends_lost  # stretches the recovery figure cannot count
            row["ms_per_frame"] = float(np.mean(np.concatenate(ms)))
            row["reseeded_frames"] = reseeded
            rows.append(row)
    return rows


def features_ms_per_frame(episodes: list[dict]) -> float:
    """The features' mean time per frame over every frame of ``episodes`` (each episode's mean
    weighted by its frames: a walk of 79 frames counts for more than a run of 47)."""
    frames = np.array([e["frames"] for e in episodes], dtype=float)
    return float(np.dot([e["features_ms"] for e in episodes], frames) / frames.sum())


def write_episodes(path: Path, episodes: list[dict], names: list[str]) -> None:
    """Every episode's per-frame figures, from which the tables can be recomputed: for episode i,
    ``i/clip``, ``i/view`` and ``i/seed``, and for each tracker ``i/<tracker>/<figure>``: the
    per-frame ``METRICS``, ``ms`` (the tracker's time per frame), ``ess`` (NaN for trackers
    without particles) and ``reseeded`` (how many frames after the first re-seeded it)."""
    arrays = {}
    for i, episode in enumerate(episodes):
        arrays |= {f"{i}/clip": np.array(episode["clip"]), f"{i}/view": np.array(episode["view"])}
        arrays[f"{i}/seed"] = np.array(episode["seed"])
        for name in names:
            run = episode["trackers"][name]
            for figure in (*METRICS, "ms", "ess", "reseeded"):
                arrays[f"{i}/{name}/{figure}"] = np.asarray(run[figure])
    np.savez_compressed(path, **arrays)


def winner_sentence(rows: list[dict], spread: bool) -> str:
    """Which of one clip's ``rows`` tracks best by mean angle error, and by how much, from the
    figures as the table prints them (two decimals): trackers level to two decimals tie, and a
    margin smaller than either one's spread over seeds (where ``spread``) is said to be."""
    contestants = sorted((r for r in rows if r["tracker"] not in SEES_TRUTH), key=lambda r: r["angle_error_deg"])
    if not contestants:
        return "no tracker competes (every one ran is marked 'sees the truth')"
    shown = [round(r["angle_error_deg"], 2) for r in contestants]
    level = [r for r, angle in zip(contestants, shown) if angle == shown[0]]
    best = contestants[0]
    names = " and ".join(f"`{r['tracker']}`" for r in level)
    verb = "tie for best" if len(level) > 1 else "tracks best"
    sentence = f"{names} {verb} ({shown[0]:.2f} degrees mean angle error, {best['mpjpe_mm']:.0f} mm MPJPE"
    if len(contestants) > len(level):
        second, margin = contestants[len(level)], shown[len(level)] - shown[0]
        sentence += f"; next `{second['tracker']}` at {shown[len(level)]:.2f}, {margin:.2f} behind"
        if spread and margin < max(best["angle_error_deg_std"], second["angle_error_deg_std"]):
            sentence += ", within the spread over seeds"
    return sentence + "; trackers marked 'sees the truth' do not compete)"


def _cell(row: dict, metric: str, digits: int, spread: bool = True) -> str:
    """A figure, with its standard deviation over seeds where there are several seeds to spread."""
    mean = f"{row[metric]:.{digits}f}"
    return f"{mean} ± {row[metric + '_std']:.{digits}f}" if spread else mean


def _averaging(spread: bool, corruption) -> str:
    """How the report's figures are averaged, and what their ± is."""
    if not spread:
        return "each figure is averaged over the frames of the episodes; one seed, so no spread over seeds"
    text = (
        "each figure shown with ± is averaged over the frames of a seed's episodes, and ± "
        "is the standard deviation of those per-seed means over seeds (ddof 0)"
    )
    if not corruption:
        text += (
            "; without corruption every seed sees the same frames, so the seeds vary "
            "only the trackers' own random draws, and a tracker that draws none shows ± 0"
        )
    return text


def _clip_label(spec) -> str:
    """A clip spec as the report names it: a path or name as given, a Clip object by its name."""
    return spec.name if isinstance(spec, Clip) else str(spec)


def tracker_label(name: str) -> str:
    """A tracker's name as the report tables write it, marked when it does not compete."""
    return f"`{name}`" + (" (sees the truth)" if name in SEES_TRUTH else "")


def write_markdown(path: Path, rows: list[dict], meta: dict) -> str:
    spread = meta["seeds"] > 1
    lines = ["# Tracker comparison", ""]
    lines += [
        f"- training clips: {', '.join(meta['train_clips'])} "
        f"({meta['kit']['pairs']} pairs at {meta['train_views']} views; kit seed {meta['settings']['seed']})",
        f"- test clips: {', '.join(meta['clips'])}; {meta['views']} viewpoints x {meta['seeds']} seeds; "
        f"corruption: {meta['corruption'] or 'none'}"
        + (f"; {meta['particles']} particles" if set(meta["trackers"]) & set(PARTICLE_TRACKER_NAMES) else "")
        + (
            ""
            if meta["error_scale"] == 1.0
            else f"; the SMA's error covariances x {meta['error_scale']:g} beyond the default"
        )
        + (
            "" if meta.get("max_frames") is None else f"; at most the first {meta['max_frames']} frames of each episode"
        ),
        f"- ran on: {describe(meta['environment'])}",
        f"- features (shared by all trackers that use them): {meta['features_ms']:.1f} ms per frame, "
        "not in ms/frame below",
        f"- lost: angle error above {LOST_ANGLE_DEG:.0f} degrees or MPJPE above {LOST_MPJPE_MM:.0f} mm; "
        "recover: mean length of the lost stretches that end before the episode does; "
        "ends lost: the episodes still lost at their last frame, whose last stretch that mean leaves out",
        "- angle error: each frame's mean over the scored angles (the env's eq. 6); RMS: each frame's "
        f"root mean square over them; {_averaging(spread, meta['corruption'])}",
        "- ms/frame and re-seeds leave out each episode's first frame; re-seeds is the total over all "
        "episodes; `episodes.npz` beside this file holds every episode's per-frame figures",
        "- MPJPE up to the mirror: against the nearer of the truth and its depth mirror (front for back, "
        "left for right), which a silhouette can hardly tell apart (`python -m sma_env.ambiguity`)",
        "- heading: the absolute error of the heading relative to the camera, one of the angles the angle "
        "error averages; a body facing away drawn as facing the camera is 180 degrees off and turns every joint",
        "",
    ]
    winners = []
    for clip in sorted({r["clip"] for r in rows}):
        mine = sorted((r for r in rows if r["clip"] == clip), key=lambda r: r["angle_error_deg"])
        winners.append(f"**{clip}**: {winner_sentence(mine, spread)}")
        lines += [
            f"## {clip}",
            "",
            "| tracker | angle (deg) | RMS (deg) | heading (deg) | MPJPE (mm) | MPJPE up to the mirror (mm) | "
            "marker (% height) | lost (%) | recover (frames) | ends lost | ms/frame | re-seeds |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        for r in mine:
            recover = "-" if r["frames_to_recover"] is None else f"{r['frames_to_recover']:.1f}"
            lines.append(
                f"| {tracker_label(r['tracker'])} | {_cell(r, 'angle_error_deg', 2, spread)} | "
                f"{_cell(r, 'angle_rms_deg', 2, spread)} | {_cell(r, 'heading_error_deg', 1, spread)} | "
                f"{_cell(r, 'mpjpe_mm', 0, spread)} | {_cell(r, 'mpjpe_mirror_mm', 0, spread)} | "
                f"{_cell(r, 'marker_error_pct_height', 2, spread)} | {r['lost_pct']:.1f} | "
                f"{recover} | {r['episodes_ending_lost']} / {r['episodes']} | {r['ms_per_frame']:.1f} | "
                f"{r['reseeded_frames']} |"
            )
        floor = meta.get("mirror_floors", {}).get(clip)
        if floor is not None:
            lines += [
                "",
                f"Depth-mirror floor: {floor['angle_error_deg']:.2f} degrees, heading "
                f"{floor['heading_error_deg']:.1f}, {floor['mpjpe_mm']:.0f} mm: half the mean distance of these "
                "frames from their depth mirrors. A tracker that cannot tell a body from its mirror is at least "
                "this far off, on average over this clip and its mirrored twin (`python -m sma_env.ambiguity`)",
            ]
        lines.append("")
    lines += ["## Winner", "", *[f"- {w}" for w in winners], "", "## The trackers", ""]
    lines += [f"- `{name}`: {DESCRIPTIONS[name]}" for name in meta["trackers"]]
    lines += ["", "Plots: `error_by_frame.png`, `error_by_view.png`, `ess_by_frame.png`, `strip.png`.", ""]
    text = "\n".join(lines)
    path.write_text(text)
    return "\n".join(winners)


def write_plots(out: Path, episodes: list[dict], names: list[str], env_options: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    colours = dict(zip(names, plt.get_cmap("tab20")(np.arange(len(names)) % 20)))
    clips = sorted({e["clip"] for e in episodes})
    figure, axes = plt.subplots(len(clips), 1, figsize=(9, 3.2 * len(clips)), squeeze=False)
    for axis, clip in zip(axes[:, 0], clips):
        for name in names:
            curves = [e["trackers"][name]["angle_error_deg"] for e in episodes if e["clip"] == clip]
            length = min(len(c) for c in curves)
            axis.plot(np.mean([c[:length] for c in curves], axis=0), label=name, lw=1.2, color=colours[name])
        axis.set(title=clip, xlabel="frame", ylabel="mean angle error (deg)")
    axes[0, 0].legend(fontsize=7, ncol=2)
    figure.tight_layout()
    figure.savefig(out / "error_by_frame.png", dpi=110)
    plt.close(figure)

    views = sorted({e["view"] for e in episodes})
    azimuths = np.radians(np.linspace(0, 360, len(views), endpoint=False))
    figure = plt.figure(figsize=(6, 6))
    axis = figure.add_subplot(projection="polar")
    for name in names:
        errors = [
            np.mean([np.mean(e["trackers"][name]["angle_error_deg"]) for e in episodes if e["view"] == v])
            for v in views
        ]
        axis.plot(
            np.append(azimuths, azimuths[0]), np.append(errors, errors[0]), label=name, lw=1.2, color=colours[name]
        )
    axis.set_title("mean angle error (deg) by camera azimuth", fontsize=9)
    axis.legend(fontsize=6, loc="lower left", bbox_to_anchor=(-0.15, -0.15), ncol=2)
    figure.savefig(out / "error_by_view.png", dpi=110)
    plt.close(figure)

    figure, axis = plt.subplots(figsize=(9, 3.5))
    for name in names:
        curves = [e["trackers"][name]["ess"] for e in episodes]
        if np.all(np.isnan(curves[0])):
            continue
        length = min(len(c) for c in curves)
        axis.plot(np.mean([c[:length] for c in curves], axis=0), label=name, lw=1.2, color=colours[name])
    axis.set(xlabel="frame", ylabel="effective sample size (before resampling)", yscale="log")
    if axis.lines:
        axis.legend(fontsize=7)
    else:  # no particle filter among the trackers
        axis.text(0.5, 0.5, "no tracker here has particles", ha="center", va="center", transform=axis.transAxes)
    figure.tight_layout()
    figure.savefig(out / "ess_by_frame.png", dpi=110)
    plt.close(figure)

    episode = episodes[0]
    env = SilhouettePoseEnv(**{**env_options, "corruption": None})
    frames = np.linspace(0, len(episode["truth"]) - 1, 6).astype(int)
    shown = ["truth", *names]
    figure, axes = plt.subplots(
        len(shown), len(frames), figsize=(0.9 * len(frames) + 1.6, 1.5 * len(shown)), squeeze=False
    )
    for i, name in enumerate(shown):
        poses = episode["truth"][frames] if name == "truth" else episode["trackers"][name]["poses"][frames]
        images = env.render_poses(poses, episode["view"])
        for j, image in enumerate(images):
            axes[i, j].imshow(image, cmap="gray")
            axes[i, j].set_xticks([])
            axes[i, j].set_yticks([])
            if i == 0:
                axes[i, j].set_title(f"frame {frames[j]}", fontsize=7)
        axes[i, 0].set_ylabel(name, fontsize=6, rotation=0, ha="right")
    figure.suptitle(f"{episode['clip']}, view {episode['view']}: truth and estimates", fontsize=8)
    figure.tight_layout(rect=(0, 0, 1, 0.98))
    figure.savefig(out / "strip.png", dpi=110)
    plt.close(figure)
    env.close()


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


def write_report(out: Path, rows: list[dict], meta: dict, episodes: list, env_options: dict) -> str:
    """``results.md``, ``.csv`` and ``.json``, ``episodes.npz`` and the plots in ``out``; returns the
    winners' lines ``results.md`` ends with."""
    winners = write_markdown(out / "results.md", rows, meta)
    with open(out / "results.csv", "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    (out / "results.json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    write_episodes(out / "episodes.npz", episodes, meta["trackers"])
    write_plots(out, episodes, meta["trackers"], env_options)
    return winners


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
