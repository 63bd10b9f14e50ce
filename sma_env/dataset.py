"""Training sets of (pose, silhouette, viewpoint) triples, rendered from clips x viewpoints.

As in the thesis: every chosen frame of every clip is rendered from every viewpoint (1,000
frames x 32 views = 32,000 pairs). A built set is cached on disk as a plain ``.npz`` (read
without pickle) under a name that hashes every input (the clips' contents, the settings, the
versions of MuJoCo, NumPy, OpenCV and SciPy and the code of ``RENDERING_MODULES``, docstrings
and comments left out), so asking again costs a file read. ``dataset_key`` gives that name
without rendering.
"""

from __future__ import annotations

import ast
import functools
import hashlib
import importlib
import json
import os
import zipfile
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import cv2
import mujoco
import numpy as np
import scipy
from tqdm.auto import tqdm

from sma_env.checks import is_whole
from sma_env.cli import corruption_spec, distinct_clips, folder, positive_int, usage_errors
from sma_env.clip import Clip
from sma_env.corruption import Corruption
from sma_env.env import SilhouettePoseEnv
from sma_env.scene import Scene
from sma_env.specs import ClipSpec

_FORMAT = 2  # bump when what is stored changes
# The modules whose code decides the pairs a set holds (clips enter the key by their contents).
# Their code goes into the key, so that changed rendering code renders a new set. The env
# (sma_env.env) is not among them: what it streams is drawn by sma_env.scene, and a change to
# how it scores or what its info holds leaves the sets as they were.
RENDERING_MODULES = (
    "sma_env.dataset",
    "sma_env.scene",
    "sma_env.body",
    "sma_env.render",
    "sma_env.fast_render",
    "sma_env.camera",
    "sma_env.pose",
    "sma_env.skeleton",
    "sma_env.corruption",
    "sma_env.specs",
)


@functools.cache
def numpy_simd() -> str:
    """The SIMD loops NumPy runs on this machine beyond the baseline it was built for: the dispatch
    targets the CPU has and ``NPY_DISABLE_CPU_FEATURES`` leaves (``"X86_V3"``, the AVX2 loops,
    under ``sma_env.CPU_LIMITS``; ``"X86_V3 X86_V4 AVX512_ICL"`` on an AVX-512 machine without
    it), ``"baseline"`` where it runs none, ``"unknown"`` where NumPy does not say. They decide the
    last bits of NumPy's exp, log and the like, and so what a training set and a kit hold: both
    cache keys hold them."""
    found = np.show_config(mode="dicts").get("SIMD Extensions", {}).get("found")
    if found is None:
        return "unknown"
    return " ".join(found) or "baseline"


def default_cache_dir() -> Path:
    """``$SMA_ENV_CACHE``, else ``~/.cache/sma_env``."""
    return Path(os.environ.get("SMA_ENV_CACHE", Path.home() / ".cache" / "sma_env"))


@dataclass(frozen=True, eq=False)
class PoseDataset:
    """Rendered training pairs, N = frames x viewpoints.

    Attributes:
        silhouettes: (N, H, W) uint8, 0 or 255.
        poses: (N, D) float64 pose vectors (layout ``pose_layout``).
        views: (N,) int64 viewpoint index; ``viewpoints`` (V, 2) holds (azimuth, elevation).
        clips: (N,) int64 clip index into ``clip_names``.
        frames: (N,) int64 frame within its clip.
        joints_3d: (N, K, 3) root-relative joints, metres; joints_2d: (N, K, 2) pixels.
        body_height_px: (N,) the body's height in the image, for marker errors.
    """

    silhouettes: np.ndarray
    poses: np.ndarray
    views: np.ndarray
    clips: np.ndarray
    frames: np.ndarray
    joints_3d: np.ndarray
    joints_2d: np.ndarray
    body_height_px: np.ndarray
    viewpoints: np.ndarray
    clip_names: tuple[str, ...]
    pose_layout: tuple[str, ...]

    def __post_init__(self) -> None:
        lengths = {name: len(getattr(self, name)) for name in _ARRAYS if name != "viewpoints"}
        if len(set(lengths.values())) != 1:
            raise ValueError(f"expected one length for every per-pair array of a PoseDataset, got {lengths}")
        if np.ndim(self.poses) != 2 or not np.all(np.isfinite(self.poses)):
            raise ValueError(f"expected finite (N, D) poses in a PoseDataset, got shape {np.shape(self.poses)}")

    def __len__(self) -> int:
        return len(self.poses)

    def subset(self, rows: np.ndarray) -> PoseDataset:
        """The pairs at ``rows`` (indices or a boolean mask), with the same viewpoints and names."""
        rows = np.asarray(rows)
        if rows.shape == (0,):  # np.asarray([]) is float64
            rows = rows.astype(np.int64)
        if rows.ndim != 1:  # a single index would give one pair's arrays as if they were a set
            raise ValueError(f"expected a 1-D array of row indices or a boolean mask, got shape {rows.shape}")
        if rows.dtype == bool and rows.shape != (len(self),):
            raise ValueError(f"expected a boolean mask of {len(self)} entries, got shape {rows.shape}")
        if rows.dtype != bool and not np.issubdtype(rows.dtype, np.integer):
            raise ValueError(f"expected row indices (whole numbers) or a boolean mask, got dtype {rows.dtype}")
        per_pair = {name: getattr(self, name)[rows] for name in _ARRAYS if name != "viewpoints"}
        return replace(self, **per_pair)

    def save(self, path: str | os.PathLike) -> None:
        """Write a ``.npz``; silhouettes are stored as packed bits (one eighth of the bytes)."""
        arrays = {k: getattr(self, k) for k in _ARRAYS if k != "silhouettes"}
        arrays["silhouette_bits"] = np.packbits(self.silhouettes > 0, axis=-1)
        meta = {"clip_names": self.clip_names, "pose_layout": self.pose_layout, "format": _FORMAT}
        meta["image"] = list(self.silhouettes.shape[1:])
        np.savez(path, meta=np.array(json.dumps(meta)), **arrays)

    @classmethod
    def load(cls, path: str | os.PathLike) -> PoseDataset:
        try:
            with np.load(path, allow_pickle=False) as stored:
                meta = json.loads(str(stored["meta"]))
                arrays = {k: stored[k] for k in _ARRAYS if k != "silhouettes"}
                width = meta["image"][1]
                bits = np.unpackbits(stored["silhouette_bits"], axis=-1, count=width)
                arrays["silhouettes"] = bits * np.uint8(255)
        except (OSError, KeyError, ValueError, TypeError, EOFError, zipfile.BadZipFile) as error:
            # truncated (EOFError, BadZipFile), a flipped byte (BadZipFile's CRC), a garbled meta (TypeError)
            raise ValueError(f"{path}: not a readable PoseDataset file ({error})") from error
        if meta.get("format") != _FORMAT:
            raise ValueError(f"{path}: dataset format {meta.get('format')}, expected {_FORMAT}")
        try:
            return cls(**arrays, clip_names=tuple(meta["clip_names"]), pose_layout=tuple(meta["pose_layout"]))
        except ValueError as error:
            raise ValueError(f"{path}: not a readable PoseDataset file ({error})") from error


_ARRAYS = ("silhouettes", "poses", "views", "clips", "frames", "joints_3d", "joints_2d", "body_height_px", "viewpoints")


def build_dataset(
    clips: ClipSpec | list[ClipSpec] | None = None,
    viewpoints: Any = None,
    *,
    frame_step: int = 1,
    max_frames_per_clip: int | None = None,
    cache_dir: str | os.PathLike | None = None,
    progress: bool = True,
    rng: int | None = 0,
    renderer: str = "mujoco",
    **env_kwargs: Any,
) -> PoseDataset:
    """Render every chosen frame of every clip from every viewpoint.

    Args:
        clips: as the env's ``clips`` (Clip objects, BVH paths, folders, built-in names).
        viewpoints: as the env's ``viewpoints``; by default the thesis' 32 azimuths.
        frame_step: keep every ``frame_step``-th frame of each clip.
        max_frames_per_clip: then keep at most this many, evenly spaced.
        cache_dir: where to cache (default ``default_cache_dir()``); ``False``-y ``""`` disables.
        progress: show a progress bar.
        rng: a whole-number seed for the corruption, if ``env_kwargs`` asks for one; part of the
            cache key. ``None`` draws fresh entropy, so a corrupted set is then never cached.
        renderer: ``"mujoco"`` (the reference) or ``"fast"`` (``FastSilhouetteRenderer``, each
            clip and viewpoint drawn in one batch); part of the cache key.
        **env_kwargs: passed to ``SilhouettePoseEnv`` (image_size, frame_rate, camera,
            corruption, stature, drop_reference_frame).

    Example:
        >>> data = build_dataset(["walk"], viewpoints=4, max_frames_per_clip=10, cache_dir="", progress=False)
        >>> data.silhouettes.shape, data.poses.shape[0]
        ((40, 128, 64), 40)
    """
    env, selections, rng, key = _prepare(clips, viewpoints, frame_step, max_frames_per_clip, rng, renderer, env_kwargs)
    scene = env.scene  # what draws the pairs; the set, and its key, are read from it, not from the env
    cache = default_cache_dir() if cache_dir is None else (Path(cache_dir) if cache_dir else None)
    if rng is None and not scene.corruption.is_identity:
        cache = None  # unseeded corruption: each call draws anew, and the cache must not freeze one draw
    path = None
    if cache is not None:
        if cache.exists() and not cache.is_dir():  # before rendering, not after
            env.close()
            raise ValueError(f"expected cache_dir to be a folder, got the file {str(cache)!r}")
        path = cache / f"dataset-{key}.npz"
        if path.exists():
            env.close()
            return PoseDataset.load(path)
    generator = np.random.default_rng(rng)
    parts: dict[str, list[np.ndarray]] = {
        k: [] for k in ("silhouettes", "poses", "joints_3d", "joints_2d", "body_height_px", "frames", "views", "clips")
    }
    pairs = [(c, v) for c in range(len(scene.clips)) for v in range(len(scene.viewpoints))]
    for c, v in tqdm(pairs, desc="rendering", unit="clip-view", disable=not progress):
        rendered = scene.render_frames(c, v, selections[c], generator)
        for key, value in rendered.items():
            parts[key].append(value)
        parts["views"].append(np.full(len(selections[c]), v, dtype=np.int64))
        parts["clips"].append(np.full(len(selections[c]), c, dtype=np.int64))
    env.close()
    dataset = PoseDataset(
        **{k: np.concatenate(v) for k, v in parts.items()},
        viewpoints=np.array([[vp.azimuth, vp.elevation] for vp in scene.viewpoints]),
        clip_names=tuple(c.name for c in scene.clips),
        pose_layout=scene.codec.names,
    )
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        partial = path.with_suffix(".partial.npz")
        dataset.save(partial)
        partial.replace(path)
    return dataset


def dataset_key(
    clips: ClipSpec | list[ClipSpec] | None = None,
    viewpoints: Any = None,
    *,
    frame_step: int = 1,
    max_frames_per_clip: int | None = None,
    rng: int | None = 0,
    renderer: str = "mujoco",
    **env_kwargs: Any,
) -> str:
    """The name (20 hex digits) ``build_dataset`` with these arguments caches its set under,
    without rendering: the env's defaults are in it, so a key made from it (a tracker kit's) changes
    when they do."""
    env, *_, key = _prepare(clips, viewpoints, frame_step, max_frames_per_clip, rng, renderer, env_kwargs)
    env.close()
    return key


def _prepare(
    clips, viewpoints, frame_step, max_frames_per_clip, rng, renderer, env_kwargs
) -> tuple[SilhouettePoseEnv, list[np.ndarray], int | None, str]:
    """``build_dataset``'s checked arguments: the env, each clip's frames, the seed and the cache key."""
    if not is_whole(frame_step, 1):
        raise ValueError(f"frame_step must be a positive whole number, got {frame_step!r}")
    if max_frames_per_clip is not None and not is_whole(max_frames_per_clip, 1):
        raise ValueError(f"max_frames_per_clip must be a positive whole number or None, got {max_frames_per_clip!r}")
    if rng is not None and not is_whole(rng, 0):
        # A Generator's state is not in its repr, so it could not key the cache.
        raise TypeError(f"rng must be a non-negative whole-number seed or None, got {rng!r}")
    rng = None if rng is None else int(rng)  # np.int64(3) and 3 are one seed, with one key
    env = SilhouettePoseEnv(clips=clips, viewpoints=viewpoints, renderer=renderer, **env_kwargs)
    selections = [_select_frames(clip.n_frames, frame_step, max_frames_per_clip) for clip in env.scene.clips]
    return env, selections, rng, _cache_key(env.scene, selections, rng, env_kwargs)


def _select_frames(n_frames: int, step: int, limit: int | None) -> np.ndarray:
    frames = np.arange(0, n_frames, step)
    if limit is not None and len(frames) > limit:
        frames = frames[np.round(np.linspace(0, len(frames) - 1, limit)).astype(int)]
    return frames


def update_digest_with_clip(digest, clip: Clip) -> None:
    """Feed a clip's name, skeleton, frame rate and motion into a ``hashlib`` digest (for cache keys)."""
    skeleton = clip.skeleton
    digest.update(clip.name.encode())
    digest.update(repr((skeleton.names, skeleton.rotation_orders, clip.frame_rate)).encode())
    for array in (skeleton.parents, skeleton.offsets, skeleton.end_offsets, clip.root_positions, clip.rotations):
        digest.update(np.ascontiguousarray(array).tobytes())


def code_of(source: str) -> bytes:
    """What of a module's source decides what it computes: its syntax tree without docstrings,
    so that comments, docstrings and layout can change without invalidating a cache.

    Example:
        >>> documented = "def f(x):\\n    'Twice x.'\\n    return 2 * x  # doubled"
        >>> code_of(documented) == code_of("def f(x): return 2*x")
        True
        >>> code_of("def f(x): return 2 * x") == code_of("def f(x): return 3 * x")
        False
    """
    tree = ast.parse(source)
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and node.body:
            first = node.body[0]
            docstring = isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant)
            if docstring and isinstance(first.value.value, str):
                node.body = node.body[1:] or [ast.Pass()]
    return ast.dump(tree).encode()


def update_digest_with_sources(digest, modules: tuple[str, ...]) -> None:
    """Feed the code of the named modules (``code_of`` their source) into a ``hashlib`` digest,
    for cache keys that must change when the code that computes the cached values does."""
    for name in modules:
        digest.update(code_of(Path(importlib.import_module(name).__file__).read_text(encoding="utf-8")))


def _cache_key(scene: Scene, selections: list[np.ndarray], rng: int | None, env_kwargs: dict) -> str:
    digest = hashlib.sha256()
    digest.update(f"format={_FORMAT}".encode())
    # MuJoCo draws the silhouettes and NumPy the fast renderer's; OpenCV corrupts them; SciPy turns
    # the clips' Euler angles into the rotations the poses are made of
    versions = [("mujoco", mujoco), ("numpy", np), ("opencv", cv2), ("scipy", scipy)]
    digest.update(" ".join(f"{name}={module.__version__}" for name, module in versions).encode())
    digest.update(f"numpy_simd={numpy_simd()}".encode())
    update_digest_with_sources(digest, RENDERING_MODULES)
    for clip, frames in zip(scene.clips, selections):
        update_digest_with_clip(digest, clip)
        digest.update(np.ascontiguousarray(frames).tobytes())
    digest.update(repr([(v.azimuth, v.elevation) for v in scene.viewpoints]).encode())
    digest.update(repr((scene.image_size, scene.camera_config, scene.body.stature, scene.corruption, rng)).encode())
    digest.update(repr(scene.codec.names).encode())
    if scene.fast_renderer is not None:  # none for MuJoCo, as before there was a choice of renderer
        digest.update(b"renderer=fast")
    digest.update(
        repr(sorted((k, repr(v)) for k, v in env_kwargs.items() if k not in ("corruption", "camera"))).encode()
    )
    return digest.hexdigest()[:20]


def main(argv: list[str] | None = None) -> dict:
    """``python -m sma_env.dataset``: build (or load from the cache) a training set and report it."""
    import argparse
    import time

    parser = argparse.ArgumentParser(prog="python -m sma_env.dataset", description=main.__doc__)
    parser.add_argument(
        "clips", nargs="*", help="built-in names, .bvh files or folders (default: the built-in library)"
    )
    parser.add_argument(
        "--views", type=positive_int, default=32, help="viewpoints, a ring of this many azimuths (default 32)"
    )
    parser.add_argument(
        "--frames-per-clip", type=positive_int, default=None, help="at most this many frames of each clip"
    )
    parser.add_argument("--frame-step", type=positive_int, default=1, help="keep every n-th frame")
    parser.add_argument(
        "--corruption", type=corruption_spec, default=None, help="mild, moderate, severe or a level in [0, 1]"
    )
    parser.add_argument("--cache-dir", type=folder, default=None, help=f"cache folder (default {default_cache_dir()})")
    parser.add_argument(
        "--renderer", choices=("mujoco", "fast"), default="mujoco", help="what draws the silhouettes (default mujoco)"
    )
    args = parser.parse_args(argv)
    with usage_errors(parser, "--corruption"):
        Corruption.from_spec(args.corruption)
    with usage_errors(parser, "clips"):  # before the rendering: clips the env cannot play, or one clip twice
        SilhouettePoseEnv(clips=distinct_clips(args.clips or None, "the clips"), renderer="fast").close()
    start = time.perf_counter()
    data = build_dataset(
        args.clips or None,
        args.views,
        frame_step=args.frame_step,
        max_frames_per_clip=args.frames_per_clip,
        cache_dir=args.cache_dir,
        corruption=args.corruption,
        renderer=args.renderer,
    )
    summary = {
        "pairs": len(data),
        "clips": len(data.clip_names),
        "views": len(data.viewpoints),
        "pose_dim": data.poses.shape[1],
        "image": list(data.silhouettes.shape[1:]),
        "renderer": args.renderer,
        "seconds": round(time.perf_counter() - start, 2),
    }
    print(json.dumps(summary))
    return summary


if __name__ == "__main__":
    main()
