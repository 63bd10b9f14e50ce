"""Can the silhouette's overlap tell the SMA's estimates from their depth mirrors?

    python -m trackers.mirror                                   # the built-in default's kit and walk
    python -m trackers.mirror --train-clips ../shared/mocap/cmu_02_04_jump_balance.bvh ... \\
        --clips ../shared/mocap/cmu_07_01_walk.bvh ../shared/mocap/cmu_16_36_run_jog.bvh --views 8

Through the env's perspective camera a body and its depth mirror (``PoseCodec.depth_mirror``:
front for back, left for right) draw slightly different silhouettes, so a silhouette-overlap
likelihood could in principle pick the right side. This measures whether it does, on every frame
of the test clips from every viewpoint, with the kit ``trackers.compare`` trains (or loads):

- ``truth_beats_mirror_pct``: how often the true pose overlaps the observed silhouette better
  than its mirror (the cue is there for a perfect estimate);
- ``mean_output_mm`` against ``chosen_mm``: the SMA's mean output, and whichever of it and its
  mirror overlaps the observation better; ``nearer_mm``: the better of the two by the truth, and
  ``mirror_nearer_pct``: how often that is the mirror (the ambiguity: an estimate that always
  took the right side would score 0 %);
- ``hypotheses_mm`` against ``with_mirrors_mm``: the best-overlapping of the SMA's M hypotheses,
  and of those and their M mirrors.

MPJPE in millimetres, averaged over frames. The last line printed is the JSON summary.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from sma_env import metrics
from sma_env.cli import distinct_clips, folder, held_out_clips, positive_int, usage_errors
from sma_env.env import SilhouettePoseEnv
from sma_env.specs import clips_pose_layout
from trackers.compare import DEFAULT_TEST, DEFAULT_TRAIN
from trackers.likelihoods import SilhouetteLikelihood
from trackers.training import KitSettings, load_or_train_kit


def measure_clip(kit, clip, views: int) -> dict:
    """The figures for one test clip, every frame from every viewpoint pooled."""
    env = SilhouettePoseEnv(clips=[clip], viewpoints=views, renderer="fast")
    front_end, codec = kit.front_end, env.codec
    shares = ("truth_beats_mirror", "mirror_nearer")  # per cent of frames; the rest are errors in mm
    errors = ("mean_output", "chosen", "nearer", "hypotheses", "with_mirrors")
    figures = {k: [] for k in shares + errors}
    for view, viewpoint in enumerate(env.viewpoints):
        truth = env.render_frames(0, view)  # silhouettes with their true poses and joints
        silhouettes = truth["silhouettes"]
        likelihood = SilhouetteLikelihood(lambda poses, view=view: env.render_poses(poses, view))
        for t, silhouette in enumerate(silhouettes):
            features = front_end.features(silhouette)
            if features is None or not likelihood.observe(silhouette, features):
                continue
            hypotheses = front_end.hypotheses(features)
            mean_output, _ = front_end.mean_output(features, hypotheses)
            candidates = np.vstack([mean_output, truth["poses"][t], hypotheses])
            # the viewpoint's elevation is the line of sight's: this env's camera follows the root
            candidates = np.vstack([candidates, codec.depth_mirror(candidates, viewpoint.elevation)])
            overlap = likelihood.overlap(env.render_poses(candidates, view) > 0)
            joints = env.pose_joints(candidates, viewpoint.azimuth)
            error = metrics.mpjpe_mm(joints, np.broadcast_to(truth["joints_3d"][t], joints.shape))
            k, half = len(hypotheses), len(candidates) // 2  # [mo, truth, H] then their mirrors
            figures["truth_beats_mirror"].append(overlap[1] > overlap[half + 1])
            figures["mean_output"].append(error[0])
            figures["chosen"].append(error[0] if overlap[0] >= overlap[half] else error[half])
            figures["nearer"].append(min(error[0], error[half]))
            figures["mirror_nearer"].append(error[half] < error[0])
            sides = np.r_[2 : 2 + k, half + 2 : half + 2 + k]
            figures["hypotheses"].append(error[2 + np.argmax(overlap[2 : 2 + k])])
            figures["with_mirrors"].append(error[sides[np.argmax(overlap[sides])]])
    env.close()
    if not figures["chosen"]:
        raise ValueError(
            f"no frame of clip {env.clips[0].name!r} has a silhouette to describe, from any of {views} views"
        )
    return {
        "clip": env.clips[0].name,
        "frames": len(figures["chosen"]),
        **{f"{key}_pct": 100 * float(np.mean(figures[key])) for key in shares},
        **{f"{key}_mm": float(np.mean(figures[key])) for key in errors},
    }


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(prog="python -m trackers.mirror", description=__doc__.split("\n")[0])
    parser.add_argument("--train-clips", nargs="+", default=DEFAULT_TRAIN, help="the kit's training clips")
    parser.add_argument(
        "--train-views", type=positive_int, default=16, help="the kit's training viewpoints (default 16)"
    )
    parser.add_argument("--clips", nargs="+", default=DEFAULT_TEST, help="test clips (default: the built-in walk)")
    parser.add_argument("--views", type=positive_int, default=8, help="test viewpoints, a ring (default 8)")
    parser.add_argument("--cache-dir", type=folder, default=None, help="cache folder (default: sma_env's)")
    args = parser.parse_args(argv)
    with usage_errors(parser, "--train-clips"):  # before the kit's training
        training = distinct_clips(args.train_clips, "the training clips")
        train_layout = clips_pose_layout(training, "the training clips")
    with usage_errors(parser, "--clips"):  # each clip of a folder, not the folder's first alone
        test_clips = held_out_clips(args.clips, training)
        test_layouts = {clips_pose_layout(clip, "test clips") for clip in test_clips}
    if test_layouts != {train_layout}:
        parser.error("the test clips' skeleton differs from the training clips'; use clips of one skeleton")
    start = time.perf_counter()
    kit, _ = load_or_train_kit(args.train_clips, KitSettings(views=args.train_views), cache_dir=args.cache_dir)
    rows = [measure_clip(kit, clip, args.views) for clip in test_clips]
    print(
        "clip | frames | truth beats its mirror | mean output | chosen by overlap | nearer | hypotheses | with mirrors"
        " | mirror nearer"
    )
    for r in rows:
        print(
            f"{r['clip']} | {r['frames']} | {r['truth_beats_mirror_pct']:.1f} % | {r['mean_output_mm']:.1f} | "
            f"{r['chosen_mm']:.1f} | {r['nearer_mm']:.1f} | {r['hypotheses_mm']:.1f} | {r['with_mirrors_mm']:.1f} | "
            f"{r['mirror_nearer_pct']:.1f} %"
        )
    summary = {"rows": rows, "views": args.views, "seconds": round(time.perf_counter() - start, 1)}
    print(json.dumps(summary))
    return summary


if __name__ == "__main__":
    main()
