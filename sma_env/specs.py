"""From what a user names to what the env plays: clips (Clip objects, BVH paths, folders of BVH
files, built-in names) at one frame rate, the first and last parts of clips for protocols that
train on a clip's start, the one skeleton (and so the pose layout) they share, and viewpoints
(a count, a named set or a list of directions).
"""

from __future__ import annotations

import functools
import os
import warnings
from collections.abc import Iterable, Mapping, Sequence, Set
from pathlib import Path
from typing import Any

import numpy as np

from sma_env.builtin import BUILTIN_NAMES, builtin_clips
from sma_env.bvh import load_bvh
from sma_env.camera import Viewpoint, ring_and_elevation_viewpoints, ring_viewpoints, sphere_viewpoints
from sma_env.checks import is_number, is_whole
from sma_env.clip import MAX_FRAME_RATE, MIN_FRAME_RATE, Clip, is_frame_rate
from sma_env.pose import PoseCodec
from sma_env.skeleton import Skeleton

ClipSpec = Clip | str | os.PathLike

MAX_RING = 100_000  # viewpoints a count may ask for (a ring every 0.0036 degrees)


def resolve_clips(
    clips: ClipSpec | Sequence[ClipSpec] | None, frame_rate: float, drop_reference_frame: bool = True
) -> tuple[Clip, ...]:
    """Clips from Clip objects, BVH paths, folders of BVH files or built-in names, at ``frame_rate``.

    BVH files are read with their reference frame dropped (CMU's conversions start with one)
    unless ``drop_reference_frame`` is False. A built-in name is the built-in clip even where a
    file or folder of that name is in the current folder (a warning says so; ``./run`` names it).
    """
    if not is_frame_rate(frame_rate):
        raise ValueError(
            f"expected frame_rate as a number of frames per second from {MIN_FRAME_RATE:g} to {MAX_FRAME_RATE:g}, "
            f"got {frame_rate!r}"
        )
    if not isinstance(drop_reference_frame, (bool, np.bool_)):
        raise ValueError(f"expected drop_reference_frame as True or False, got {drop_reference_frame!r}")
    if clips is None:
        return tuple(builtin_clips(frame_rate=frame_rate))
    if isinstance(clips, (Clip, str, os.PathLike)):
        clips = [clips]
    if isinstance(clips, (set, frozenset)):  # its order changes from process to process
        raise ValueError(f"expected clips in an order (a list or tuple), got a set: {sorted(map(str, clips))}")
    if not isinstance(clips, Iterable):
        raise ValueError(
            f"expected clips as a Clip, a BVH path, a folder, a built-in name or a list of them, got {clips!r}"
        )
    resolved: list[Clip] = []
    for spec in clips:
        if isinstance(spec, Clip):
            resolved.append(spec.resampled(frame_rate))
        elif isinstance(spec, str) and spec in BUILTIN_NAMES:
            if Path(spec).exists():
                warnings.warn(
                    f"{spec!r} names the built-in clip; to read the file or folder {spec!r} here, write ./{spec}",
                    UserWarning,
                    stacklevel=2,
                )
            # By name, the library's own clip: the same seed, so the same motion in every env.
            resolved.append(_builtin_library(float(frame_rate))[spec])
        elif isinstance(spec, (str, os.PathLike)) and Path(spec).is_dir():
            files = sorted(f for f in Path(spec).iterdir() if f.suffix.lower() == ".bvh" and f.is_file())
            if not files:
                raise ValueError(f"folder {spec} holds no .bvh files")
            resolved.extend(
                load_bvh(f, frame_rate=frame_rate, drop_reference_frame=drop_reference_frame) for f in files
            )
        elif isinstance(spec, (str, os.PathLike)) and (str(spec).lower().endswith(".bvh") or Path(spec).is_file()):
            resolved.append(load_bvh(spec, frame_rate=frame_rate, drop_reference_frame=drop_reference_frame))
        elif isinstance(spec, os.PathLike) or (isinstance(spec, str) and ("/" in spec or os.sep in spec)):
            raise FileNotFoundError(
                f"no such file or folder: {spec} (expected a .bvh file, a folder of them or a built-in clip name: "
                f"{', '.join(BUILTIN_NAMES)})"
            )
        else:
            raise ValueError(
                f"expected a Clip, a .bvh path, a folder of .bvh files or a built-in clip name "
                f"({', '.join(BUILTIN_NAMES)}); got {spec!r}"
            )
    if not resolved:
        raise ValueError("expected at least one clip, got an empty list")
    return tuple(resolved)


def check_distinct_names(clips: Sequence[Clip], what: str = "clips") -> None:
    """A ValueError unless the ``clips``' names differ: an env chooses, reports and groups a clip
    by its name, so of two of one name it would only ever pick the first."""
    names = [clip.name for clip in clips]
    repeated = sorted({name for name in names if names.count(name) > 1})
    if repeated:
        raise ValueError(
            f"expected {what} of distinct names, got {repeated} more than once: name them apart "
            "(sma_env.load_bvh(path, name=...), or dataclasses.replace(clip, name=...))"
        )


def split_clips(
    clips: ClipSpec | Sequence[ClipSpec], fraction: float, frame_rate: float = 30.0
) -> tuple[list[Clip], list[Clip]]:
    """The first ``fraction`` of each clip's frames, and the rest, at ``frame_rate``.

    For protocols in which training has seen the test motion: train on the first parts (with
    whatever else), test on the rest. Each first part keeps at least 3 frames (a second-order
    transition) and each rest at least 2 (one scored step).
    """
    if not 0.0 < fraction < 1.0:
        raise ValueError(f"expected a fraction strictly between 0 and 1, got {fraction!r}")
    seen, unseen = [], []
    for clip in resolve_clips(clips, frame_rate):
        at = int(round(fraction * clip.n_frames))
        if at < 3 or clip.n_frames - at < 2:
            raise ValueError(
                f"clip {clip.name!r} has {clip.n_frames} frames at {frame_rate:g} fps: a {fraction:g} split "
                "leaves fewer than 3 frames before it or 2 after it"
            )
        head, tail = clip.split(at)
        seen.append(head)
        unseen.append(tail)
    return seen, unseen


@functools.lru_cache(maxsize=4)
def _builtin_library(frame_rate: float) -> dict[str, Clip]:
    return {clip.name: clip for clip in builtin_clips(frame_rate=frame_rate)}


def shared_skeleton(clips: Sequence[Clip], what: str = "clips in one env") -> Skeleton:
    """The one skeleton of resolved ``clips``; a ValueError if they do not share one."""
    skeleton = clips[0].skeleton
    for clip in clips[1:]:
        if not clip.skeleton.same_as(skeleton):
            raise ValueError(
                f"{what} must share a skeleton (so the pose layout is fixed): "
                f"{clip.name!r} has {clip.skeleton.n_joints} joints, {clips[0].name!r} has "
                f"{skeleton.n_joints} (or their joint names, offsets or orders differ); use clips of one skeleton"
            )
    return skeleton


def clips_pose_layout(clips: ClipSpec | Sequence[ClipSpec] | None, what: str = "clips") -> tuple[str, ...]:
    """The pose layout (``PoseCodec.names``) that ``clips`` (as the env takes them) are scored in,
    checking that they resolve and share one skeleton; for commands to check clips before they
    spend minutes training on them."""
    return PoseCodec(shared_skeleton(resolve_clips(clips, 30.0), what)).names


def resolve_viewpoints(viewpoints: Any) -> tuple[Viewpoint, ...]:
    """Viewpoints from None (the thesis' 32 azimuths), a count (a ring of that many), ``"sphere"``
    (64 directions over the view sphere), ``"elevations"`` (rings of 32 at 0, 15 and 30 degrees),
    or a sequence of Viewpoints, azimuths (degrees) or (azimuth, elevation) pairs."""
    if viewpoints is None:
        return ring_viewpoints(32)
    if isinstance(viewpoints, str):
        if viewpoints == "sphere":
            return sphere_viewpoints()
        if viewpoints == "elevations":
            return ring_and_elevation_viewpoints()
        raise ValueError(f"expected viewpoints 'sphere', 'elevations', a count or a list, got {viewpoints!r}")
    if is_whole(viewpoints):
        if viewpoints > MAX_RING:  # a tuple of a billion views is minutes of work and gigabytes
            raise ValueError(f"expected a ring of at most {MAX_RING:,} viewpoints, got {viewpoints:,}")
        return ring_viewpoints(int(viewpoints))
    if isinstance(viewpoints, (bool, float, np.floating)) or (
        isinstance(viewpoints, np.ndarray) and viewpoints.ndim == 0
    ):
        raise ValueError(
            f"expected viewpoints as a whole number (a ring), 'sphere', 'elevations' or a list, got {viewpoints!r}"
        )
    if isinstance(viewpoints, (Mapping, Set)):  # no order to take the views in, or only keys
        raise ValueError(f"expected viewpoints as a list, got a {type(viewpoints).__name__}: {viewpoints!r}")
    resolved = []
    for view in viewpoints:
        if isinstance(view, Viewpoint):
            resolved.append(view)
        elif is_number(view):
            resolved.append(Viewpoint(float(view)))
        elif not isinstance(view, str) and np.shape(view) == (2,) and all(is_number(v) for v in view):
            resolved.append(Viewpoint(float(view[0]), float(view[1])))
        else:
            raise ValueError(f"expected a viewpoint as an azimuth or (azimuth, elevation) in degrees, got {view!r}")
    if not resolved:
        raise ValueError("expected at least one viewpoint, got an empty list")
    return tuple(resolved)
