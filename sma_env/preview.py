"""Contact sheet of a clip: silhouettes from several viewpoints, and shaded frames.

    python -m sma_env.preview walk --out sheet.png
    python -m sma_env.preview ../shared/mocap/cmu_07_01_walk.bvh --out walk.png --views 8 --frames 10

Rows are viewpoints, columns are frames evenly spaced through the clip; the last row is the
shaded view from the first viewpoint. Tiles are drawn at twice the silhouette's size. Prints a JSON line at the end.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np

from sma_env.camera import ring_viewpoints
from sma_env.cli import corruption_spec, output_file, positive_int, usage_errors
from sma_env.corruption import Corruption
from sma_env.env import SilhouettePoseEnv

_BORDER = 2
_LABEL = 14


def contact_sheet(env: SilhouettePoseEnv, clip: int, frames: np.ndarray) -> np.ndarray:
    """(rows, cols, 3) uint8 BGR image: silhouettes per viewpoint, then a shaded row."""
    height, width = env.image_size
    rows = []
    for view, viewpoint in enumerate(env.viewpoints):
        silhouettes = env.render_frames(clip, view, frames, rng=np.random.default_rng(view))["silhouettes"]
        tiles = [
            cv2.resize(cv2.cvtColor(s, cv2.COLOR_GRAY2BGR), (2 * width, 2 * height), interpolation=cv2.INTER_NEAREST)
            for s in silhouettes
        ]
        rows.append(_row(tiles, f"azimuth {viewpoint.azimuth:g}, elevation {viewpoint.elevation:g}"))
    shaded = []
    for t in frames:
        env.reset(seed=0, options={"clip": clip, "view": 0, "frame": int(t)})
        shaded.append(cv2.resize(cv2.cvtColor(env.render(), cv2.COLOR_RGB2BGR), (2 * width, 2 * height)))
    rows.append(_row(shaded, "shaded, first viewpoint"))
    sheet_width = max(r.shape[1] for r in rows)
    rows = [np.pad(r, ((0, 0), (0, sheet_width - r.shape[1]), (0, 0))) for r in rows]
    return np.vstack(rows)


def _row(tiles: list[np.ndarray], label: str) -> np.ndarray:
    padded = [np.pad(t, ((_BORDER, _BORDER), (_BORDER, _BORDER), (0, 0)), constant_values=60) for t in tiles]
    row = np.hstack(padded)
    header = np.zeros((_LABEL, row.shape[1], 3), dtype=np.uint8)
    cv2.putText(header, label, (4, _LABEL - 4), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (200, 200, 200), 1, cv2.LINE_AA)
    return np.vstack([header, row])


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(prog="python -m sma_env.preview", description=__doc__.split("\n")[0])
    parser.add_argument("clip", nargs="?", default="walk", help="a built-in clip name or a .bvh file (default walk)")
    parser.add_argument("--out", type=output_file, default="sheet.png", help="PNG file to write (default sheet.png)")
    parser.add_argument("--views", type=positive_int, default=8, help="viewpoints (a ring of this many azimuths)")
    parser.add_argument("--frames", type=positive_int, default=8, help="frames per row, evenly spaced")
    parser.add_argument(
        "--corruption", type=corruption_spec, default=None, help="mild, moderate, severe or a level in [0, 1]"
    )
    args = parser.parse_args(argv)
    out = Path(args.out)
    if out.suffix.lower() not in (".png", ".jpg", ".jpeg"):
        parser.error(f"--out: expected a .png or .jpg file name, got {args.out!r}")
    with usage_errors(parser, "--corruption"):
        Corruption.from_spec(args.corruption)
    with usage_errors(parser, "--out"):
        out.parent.mkdir(parents=True, exist_ok=True)
    with usage_errors(parser, "clip"):  # one the env cannot play: not there, unreadable, too short
        env = SilhouettePoseEnv(
            clips=[args.clip],
            viewpoints=ring_viewpoints(args.views),
            corruption=args.corruption,
            render_mode="rgb_array",
        )
    clip = env.clips[0]
    frames = np.unique(np.round(np.linspace(0, clip.n_frames - 1, args.frames)).astype(int))
    sheet = contact_sheet(env, 0, frames)
    env.close()
    if not cv2.imwrite(str(out), sheet):
        raise SystemExit(f"could not write {out}")
    summary = {
        "out": str(out),
        "clip": clip.name,
        "frames": clip.n_frames,
        "views": args.views,
        "size": list(sheet.shape[:2]),
    }
    print(json.dumps(summary))
    return summary


if __name__ == "__main__":
    main()
