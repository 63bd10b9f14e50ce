"""How much of the body does the image hold? Silhouettes cut by the image's edge.

    python -m sma_env.framing                                     # the built-in library, 32 views
    python -m sma_env.framing ../shared/mocap/cmu_07_01_walk.bvh ../shared/mocap/cmu_16_36_run_jog.bvh --views 8

The env's camera frames the body tightly (by default 128 x 64 pixels from 4.3 m, following the
root), so arms raised above the head reach the top of the image and arms or legs thrown wide
reach its sides: there the silhouette is cut off, and its features describe less than the whole
body. For the training pairs ``sma_env.dataset.build_dataset`` gives (read from its cache when
they are there), this counts, per clip, the pairs whose silhouette touches the top row, the
bottom row or a side column, and those with a scored joint projected outside the image
altogether. The last line printed is the JSON summary.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from sma_env.cli import distinct_clips, folder, positive_int, usage_errors
from sma_env.dataset import build_dataset, default_cache_dir
from sma_env.env import SilhouettePoseEnv

COUNTS = ("top", "bottom", "sides", "any_edge", "joint_outside")


def edge_contacts(silhouettes: np.ndarray, joints_2d: np.ndarray) -> dict[str, np.ndarray]:
    """Which pairs the image's edge cuts.

    Args:
        silhouettes: (N, H, W), the body non-zero.
        joints_2d: (N, K, 2) scored joints in (column, row) pixels, as ``build_dataset`` gives.

    Returns:
        Per name of ``COUNTS``, booleans (N,): the silhouette touches the ``top`` row, the
        ``bottom`` row, a side column (``sides``) or any of them (``any_edge``); a joint lies
        outside the image (``joint_outside``).

    Example:
        >>> silhouettes = np.zeros((2, 4, 4), np.uint8)
        >>> silhouettes[0, 0, 1] = silhouettes[1, 1:3, 1:3] = 255
        >>> contacts = edge_contacts(silhouettes, np.full((2, 1, 2), 1.5))
        >>> contacts["top"].tolist(), contacts["any_edge"].tolist(), contacts["joint_outside"].tolist()
        ([True, False], [True, False], [False, False])
    """
    silhouettes, joints_2d = np.asarray(silhouettes), np.asarray(joints_2d, dtype=np.float64)
    if silhouettes.ndim != 3:
        raise ValueError(f"expected silhouettes shaped (N, H, W), got {silhouettes.shape}")
    if joints_2d.ndim != 3 or joints_2d.shape[0] != len(silhouettes) or joints_2d.shape[2] != 2:
        raise ValueError(f"expected joints shaped ({len(silhouettes)}, K, 2), got {joints_2d.shape}")
    if not np.isfinite(joints_2d).all():
        raise ValueError("expected finite joint positions, got NaN or infinity")
    body = silhouettes > 0
    height, width = body.shape[1:]
    column, row = joints_2d[..., 0], joints_2d[..., 1]
    contacts = {
        "top": body[:, 0].any(axis=1),
        "bottom": body[:, -1].any(axis=1),
        "sides": body[:, :, 0].any(axis=1) | body[:, :, -1].any(axis=1),
        "joint_outside": ((column < 0) | (column >= width) | (row < 0) | (row >= height)).any(axis=1),
    }
    contacts["any_edge"] = contacts["top"] | contacts["bottom"] | contacts["sides"]
    return contacts


def measure(clips, views: int, frames_per_clip: int | None = None, cache_dir=None) -> dict:
    """How many of the training pairs of ``clips`` at ``views`` viewpoints (``build_dataset``'s,
    read from ``cache_dir`` or cached there) the image's edge cuts.

    Returns:
        {"views": views, "clips": [one row per clip], "all": a row of every pair}, each row
        {"pairs": n, and per name of ``COUNTS``, how many of the n (``edge_contacts``)}, the
        clip's rows also {"clip": its name}.
    """
    clips = distinct_clips(clips, "the clips")
    data = build_dataset(clips, views, max_frames_per_clip=frames_per_clip, cache_dir=cache_dir)
    contacts = edge_contacts(data.silhouettes, data.joints_2d)
    names = [clip.name for clip in clips]

    def row(rows: np.ndarray) -> dict:
        return {"pairs": int(rows.sum()), **{name: int(contacts[name][rows].sum()) for name in COUNTS}}

    per_clip = [{"clip": name, **row(data.clips == index)} for index, name in enumerate(names)]
    return {"views": views, "clips": per_clip, "all": row(np.ones(len(data), dtype=bool))}


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(prog="python -m sma_env.framing", description=__doc__.split("\n")[0])
    parser.add_argument("clips", nargs="*", help="built-in names, .bvh files or folders (the built-in library)")
    parser.add_argument("--views", type=positive_int, default=32, help="viewpoints on the ring (default 32)")
    parser.add_argument("--frames-per-clip", type=positive_int, default=None, help="at most this many frames a clip")
    parser.add_argument("--cache-dir", type=folder, default=None, help=f"cache folder (default {default_cache_dir()})")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    with usage_errors(parser, "clips"):  # before the rendering, which takes a while on many clips
        clips = distinct_clips(args.clips or None, "the clips")
        SilhouettePoseEnv(clips=clips, renderer="fast").close()
    result = measure(clips, args.views, args.frames_per_clip, args.cache_dir)
    result["seconds"] = round(time.perf_counter() - start, 1)
    print("clip | pairs | touch the top | the bottom | a side | any edge | a scored joint outside")
    for entry in [*result["clips"], {"clip": "all", **result["all"]}]:
        shares = " | ".join(f"{entry[name]} ({100 * entry[name] / entry['pairs']:.1f} %)" for name in COUNTS)
        print(f"{entry['clip']} | {entry['pairs']} | {shares}")
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
