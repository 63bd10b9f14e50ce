"""How far apart are two bodies a silhouette cannot tell apart? The depth-mirror floor.

    python -m sma_env.ambiguity                                   # the built-in walk, 8 views
    python -m sma_env.ambiguity ../shared/mocap/cmu_07_01_walk.bvh ../shared/mocap/cmu_16_36_run_jog.bvh

Reflect the body in depth, through the plane through its root normal to the line from the body
to the camera (the camera's viewing axis while it follows the root, the default), and swap left
for right: this is the body seen from the other side (a walker seen from the
front, or from behind stepping with the other leg). Through an orthographic camera its
silhouette is the true one exactly; through this env's perspective camera nearly so. For every
frame of every clip from every viewpoint this measures:

- ``iou``: the overlap of the mirrored body's silhouette with the true one (both drawn by the
  fast renderer); beside it, as a yardstick, ``next_frame_iou``, the overlap of the true
  silhouette with the next frame's (the same viewpoint, one frame of motion later);
- ``mirror_mpjpe_mm``: the MPJPE between the true joints and the mirror's
  (``sma_env.metrics.depth_mirror``);
- ``mirror_angle_deg``: the angle error (eq. 6, the env's scored angles) between the true pose
  and the mirror's (``PoseCodec.depth_mirror``);
- ``mirror_heading_deg``: the absolute difference between the true heading and the mirror's: a
  body facing the camera mirrors to one facing away (180 degrees), one seen in profile to
  itself (0).

An estimator that cannot tell the two bodies apart is, by the triangle inequality, at least half
that distance from one of them: if the data hold each body's mirror as often as the body
itself (a mirrored walk is a walk, and the viewpoints ring the body), its expected MPJPE is at
least half the mean ``mirror_mpjpe_mm`` (``mpjpe_floor_mm``). ``mirror_lost_pct`` counts the
frames whose mirror is more than 150 mm (the trackers' lost threshold) from the truth: an
estimate that takes the mirror there is lost, however well it fits the silhouette.
The angles have floors of the same kind, since the triangle inequality holds for wrapped angle
differences too: ``angle_floor_deg`` and ``heading_floor_deg``, half the mean
``mirror_angle_deg`` and ``mirror_heading_deg``. For the heading, of two headings equally likely
no estimate is nearer than half their difference on average (any point on the shorter arc
between them is exactly that far). Seen from the horizon (elevation 0) by a camera that follows
the root (the env's default), the mirror of heading h faces 180 - h, and over a ring of 4, 8,
32 or any multiple of four viewpoints the difference averages exactly 90 degrees whatever the
motion (a view and the one a quarter turn on sum to 180), so the floor is 45. Other rings give
other floors (87.4 degrees with 1 or 2 views of the built-in walk, 49.1 with 3 or 6), and so do
elevated ones. These floors bind an estimator that cannot tell a body from its mirror, on
average over a clip and its mirrored twin; the twin's silhouettes are nearly, not exactly, the
clip's (the IoU above), so an estimator can do better where it reads the difference.
The last line printed is the JSON summary.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from sma_env import metrics
from sma_env.cli import frames_per_second, positive_int, usage_errors
from sma_env.env import SilhouettePoseEnv
from sma_env.fast_render import FastSilhouetteRenderer
from sma_env.specs import resolve_clips

LOST_MPJPE_MM = 150.0
DISTANCES = ("mirror_mpjpe_mm", "mirror_angle_deg", "mirror_heading_deg")  # what mirror_distances gives


def mirror_distances(env: SilhouettePoseEnv, clip: int | str, view: int) -> dict[str, np.ndarray]:
    """How far every frame of one clip from one viewpoint is from its depth mirror, without drawing:
    (T,) each, ``mirror_mpjpe_mm``, ``mirror_angle_deg`` and ``mirror_heading_deg``. Half their
    means are the floors of an estimator that cannot tell the two apart. Joints and pose are
    mirrored along the line from the body to the camera, as the env's score does."""
    return _distances(env, env.frame_geometry(clip, view))


def mirror_silhouettes(env: SilhouettePoseEnv, clip: int | str, view: int) -> dict[str, np.ndarray]:
    """Every frame of one clip from one viewpoint, drawn as it is and mirrored in depth (the
    renderer mirrors along each camera's axis: for a fixed camera, not quite the line of sight
    that ``mirror_distances`` mirrors along).

    Returns:
        ``true`` and ``mirrored`` (T, H, W) uint8 silhouettes, and ``mirror_distances``' three.
    """
    renderer = FastSilhouetteRenderer(env.body, *env.image_size)
    geometry = env.frame_geometry(clip, view)
    poses = geometry["root"], geometry["local"], geometry["cameras"]
    return {
        "true": renderer.silhouettes(*poses),
        "mirrored": renderer.silhouettes(*poses, depth_mirror=True),
        **_distances(env, geometry),
    }


def _distances(env: SilhouettePoseEnv, geometry: dict) -> dict[str, np.ndarray]:
    truth = geometry["joints_3d"]
    mirror_joints = metrics.depth_mirror(truth, geometry["sight"], env.marker_partners)
    mirror_poses = env.codec.depth_mirror(geometry["poses"], geometry["sight_elevation_deg"])
    angles = env.codec.angles(np.stack([mirror_poses, geometry["poses"]]))
    return {
        "mirror_mpjpe_mm": metrics.mpjpe_mm(mirror_joints, truth),
        "mirror_angle_deg": metrics.angle_error_deg(angles[0], angles[1], env.codec.scored_angles),
        "mirror_heading_deg": metrics.heading_error_deg(angles[0], angles[1]),
    }


def measure(clips: list, views: int, frame_rate: float) -> dict:
    """The figures for each clip (all viewpoints pooled) and for all clips together."""
    rows, pooled = [], {"iou": [], "next": [], **{key: [] for key in DISTANCES}}
    for clip in resolve_clips(clips, frame_rate, True):
        env = SilhouettePoseEnv(clips=[clip], viewpoints=views, frame_rate=frame_rate, renderer="fast")  # no GL
        figures = {key: [] for key in pooled}
        for view in range(views):
            frames = mirror_silhouettes(env, 0, view)
            figures["iou"].append(metrics.silhouette_iou(frames["true"], frames["mirrored"]))
            figures["next"].append(metrics.silhouette_iou(frames["true"][1:], frames["true"][:-1]))
            for key in DISTANCES:
                figures[key].append(frames[key])
        for key, values in figures.items():
            pooled[key].extend(values)
        rows.append({"clip": clip.name, **summarise(figures)})
        env.close()
    total = summarise(pooled)
    return {"clips": rows, "all": total, "views": views, "frame_rate": frame_rate}


def summarise(figures: dict[str, list[np.ndarray]]) -> dict:
    """The summary of ``measure``'s per-view figures, each list of arrays pooled over its views."""
    overlaps, next_overlaps = np.concatenate(figures["iou"]), np.concatenate(figures["next"])
    distances, angles, turns = (np.concatenate(figures[key]) for key in DISTANCES)
    return {
        "frames": int(len(overlaps)),
        "mean_iou": float(overlaps.mean()),
        "min_iou": float(overlaps.min()),
        "mean_next_frame_iou": float(next_overlaps.mean()),
        "mean_mirror_mpjpe_mm": float(distances.mean()),
        "mpjpe_floor_mm": float(distances.mean() / 2),
        "mirror_lost_pct": float(100 * np.mean(distances > LOST_MPJPE_MM)),
        "mean_mirror_angle_deg": float(angles.mean()),
        "angle_floor_deg": float(angles.mean() / 2),
        "mean_mirror_heading_deg": float(turns.mean()),
        "heading_floor_deg": float(turns.mean() / 2),
    }


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(prog="python -m sma_env.ambiguity", description=__doc__.split("\n")[0])
    parser.add_argument("clips", nargs="*", default=["walk"], help="built-in names, .bvh files or folders (walk)")
    parser.add_argument("--views", type=positive_int, default=8, help="viewpoints on the ring (default 8)")
    parser.add_argument("--frame-rate", type=frames_per_second, default=30.0, help="clips' frame rate (default 30)")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    with usage_errors(parser, "clips"):  # before the rendering, which takes a while on many clips
        clips = resolve_clips(args.clips, args.frame_rate, True)
        for clip in clips:  # each one the env can play (at least two frames at the frame rate)
            SilhouettePoseEnv(clips=[clip], viewpoints=1, frame_rate=args.frame_rate, renderer="fast").close()
    result = measure(clips, args.views, args.frame_rate)
    result["seconds"] = round(time.perf_counter() - start, 1)
    print(
        "clip | frames | mirror IoU: mean | min | next frame's IoU | mirror MPJPE (mm) | MPJPE floor | mirror lost | "
        "mirror angle (deg) | angle floor | mirror heading (deg) | heading floor"
    )
    for row in [*result["clips"], {"clip": "all", **result["all"]}]:
        print(
            f"{row['clip']} | {row['frames']} | {row['mean_iou']:.4f} | {row['min_iou']:.4f} | "
            f"{row['mean_next_frame_iou']:.4f} | {row['mean_mirror_mpjpe_mm']:.0f} | {row['mpjpe_floor_mm']:.0f} | "
            f"{row['mirror_lost_pct']:.1f} % | {row['mean_mirror_angle_deg']:.2f} | {row['angle_floor_deg']:.2f} | "
            f"{row['mean_mirror_heading_deg']:.1f} | {row['heading_floor_deg']:.1f}"
        )
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
