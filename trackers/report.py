"""The comparison's report: what ``python -m trackers.compare`` writes from its episodes.

``summarise`` turns the episodes' per-frame scores into one row per (tracker, clip): each score's
mean and spread over seeds, the frames lost (``lost_runs``), the frames to recover and the cost.
``write_report`` writes those rows as ``results.md`` (``write_markdown``: the tables, the depth-
mirror floors and, per clip, which tracker won, ``winner_sentence``), ``results.csv`` and
``results.json``, every episode's per-frame figures as ``episodes.npz`` (``write_episodes``) and
the PNG plots (``write_plots``). A tracker in ``SEES_TRUTH`` is a reference line, not a contestant.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from sma_env.env import SilhouettePoseEnv
from sma_env.metrics import SCORES
from sma_model.provenance import describe
from trackers.registry import DESCRIPTIONS, PARTICLE_TRACKER_NAMES

LOST_ANGLE_DEG, LOST_MPJPE_MM = 30.0, 150.0
METRICS = SCORES  # every score the env gives, per frame
SEES_TRUTH = {"dynamics_only"}  # starts from the true first pose: a reference line, not a contestant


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
    margin smaller than either one's spread over seeds (where ``spread``) is said to be, the
    margin taken before rounding (0.0066 apart is within a spread of 0.0096, though both print as
    0.01)."""
    contestants = sorted((r for r in rows if r["tracker"] not in SEES_TRUTH), key=lambda r: r["angle_error_deg"])
    if not contestants:
        return "no tracker competes (every one ran is marked 'sees the truth')"
    shown = [round(r["angle_error_deg"], 2) for r in contestants]
    level = [r for r, angle in zip(contestants, shown) if angle == shown[0]]
    best = contestants[0]
    names = " and ".join(f"`{r['tracker']}`" for r in level)
    verb = "tie for best" if len(level) > 1 else "tracks best"
    mpjpe = " and ".join(f"{r['mpjpe_mm']:.0f}" for r in level)  # each tied tracker's own
    sentence = f"{names} {verb} ({shown[0]:.2f} degrees mean angle error, {mpjpe} mm MPJPE"
    if len(contestants) > len(level):
        second, margin = contestants[len(level)], shown[len(level)] - shown[0]
        sentence += f"; next `{second['tracker']}` at {shown[len(level)]:.2f}, {margin:.2f} behind"
        unrounded = second["angle_error_deg"] - best["angle_error_deg"]
        if spread and unrounded < max(best["angle_error_deg_std"], second["angle_error_deg_std"]):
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


def tracker_label(name: str) -> str:
    """A tracker's name as the report tables write it, marked when it does not compete."""
    return f"`{name}`" + (" (sees the truth)" if name in SEES_TRUTH else "")


def write_markdown(path: Path, rows: list[dict], meta: dict) -> str:
    """``results.md``: the settings, one table per clip with its depth-mirror floor, the winner of
    each clip and what each tracker is; returns the winners' lines."""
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
    """The four PNGs in ``out``: error by frame, error by viewpoint (polar), effective sample size
    by frame, and a strip of the truth beside each tracker's estimates (rendered without corruption)."""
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
            np.append(azimuths, azimuths[0]),
            np.append(errors, errors[0]),
            label=name,
            lw=1.2,
            marker="o",  # one view is one point, which a line alone does not draw
            ms=3,
            color=colours[name],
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
