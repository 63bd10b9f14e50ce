"""Everything the trackers learn from training clips, in one ``TrackerKit``, cached on disk.

``train_kit(clips, settings)`` renders (pose, silhouette) pairs of the training clips at
``settings.views`` viewpoints (``sma_env.dataset``), fits the shape-context codebook, the SMA and
its learned feedback (``sma_model``), the SMA's posterior over states (``SMAFrontEnd.fit_posterior``), the
AR(2) dynamics on the clips' poses at the env's frame rate, the mean
output's error covariance (the Kalman filter's R), a ridge regressor from features to pose (the
paper's linear regressor, the centre of the discriminative likelihood) and the regressive
tracker's eq. 8. ``load_or_train_kit`` keeps the result in the cache folder under a name that
hashes every input (the clips' contents, the settings, and the code that renders the pairs and
trains the kit), so a second run only reads it.
"""

from __future__ import annotations

import hashlib
import json
import os
import time
import warnings
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from threadpoolctl import threadpool_info

from sma_env.clip import Clip
from sma_env.dataset import (
    RENDERING_MODULES,
    build_dataset,
    dataset_key,
    default_cache_dir,
    update_digest_with_clip,
    update_digest_with_sources,
)
from sma_env.pose import PoseCodec
from sma_env.specs import resolve_clips
from sma_model.feedback import LearnedFeedback
from sma_model.mappings import ConvergenceWarning, SpecializedMappings
from sma_model.maps import output_rank
from sma_model.persistence import load_model, save_model
from sma_model.provenance import package_versions
from sma_model.ridge import groups_or_blocks
from sma_model.threads import training_threads
from sma_model.train import check_clustering, cluster_arguments, fit_features
from trackers.baselines import train_regressive
from trackers.dynamics import SecondOrderDynamics
from trackers.regression import RidgePoseRegressor
from trackers.sma import SMAFrontEnd
from trackers.states import pose_to_state, wrap_angle

KIT_FORMAT = 1  # bump when what a kit file holds changes (load_kit refuses other formats)
KIT_FRAME_RATE = 30.0  # the env's default, at which the pairs are drawn and the dynamics learned
# The modules whose code decides what a kit learns from its training pairs. Their source, and that
# of sma_env.dataset.RENDERING_MODULES (which make the pairs), goes into the cache key, so that a
# change to how a kit is trained cannot leave an old kit in the cache under the new code's name
# (KIT_FORMAT alone relied on remembering to bump it, and once it was not).
TRAINING_MODULES = (
    "sma_env.checks",  # as_generator turns every estimator's seed into its stream
    "sma_model.features",
    "sma_model.features.silhouettes",
    "sma_model.features.moments",
    "sma_model.features.shape_context",
    "sma_model.kmeans",
    "sma_model.maps",
    "sma_model.mappings",
    "sma_model.feedback",
    "sma_model.persistence",
    "sma_model.ridge",
    "sma_model.threads",
    "sma_model.train",
    "trackers.training",
    "trackers.sma",
    "trackers.dynamics",
    "trackers.regression",
    "trackers.baselines",
    "trackers.states",
)


@dataclass
class KitSettings:
    """How the kit is trained (all of it goes into the cache key)."""

    views: int = 16
    max_frames_per_clip: int | None = None
    maps: int = 15
    hidden: int = 15
    components: int = 20
    max_iter: int = 100
    seed: int = 0
    cluster_on: str = "outputs"  # what the SMA's EM starts from: clusters of the poses, or "markers" (image_markers)


@dataclass
class TrackerKit:
    """What the trackers learn from the training clips (``train_kit``), cached as one folder.

    Attributes:
        front_end: the SMA, its feedback and codebook, and its posterior over states.
        dynamics: the AR(2) dynamics, fitted on the training clips' pose sequences.
        regressor: ridge from features to pose, the discriminative likelihood's centre.
        regressive: ridge from the dynamical prediction and the features to pose (eq. 8).
        mean_output_covariance: (D - 1, D - 1) covariance of the SMA mean output's state errors
            on training pairs, the Kalman tracker's R before its scale.
        pose_layout: the names of the pose vector's entries.
        summary: figures of the training (pairs, seconds, EM iterations, ...), as strict JSON.
    """

    front_end: SMAFrontEnd
    dynamics: SecondOrderDynamics
    regressor: RidgePoseRegressor
    regressive: RidgePoseRegressor
    mean_output_covariance: np.ndarray
    pose_layout: tuple[str, ...]
    summary: dict


def dynamics_summary(dynamics: SecondOrderDynamics) -> dict:
    """The fitted dynamics' regulariser and spectral radius, as strict JSON: JSON has no infinity,
    so the constant-velocity fallback (``alpha_ = inf``) is written as null."""
    alpha = float(dynamics.alpha_)
    return {
        "dynamics_alpha": alpha if np.isfinite(alpha) else None,
        "dynamics_spectral_radius": float(dynamics.spectral_radius_),
    }


def _clip_sequences(clips: tuple[Clip, ...]) -> list[np.ndarray]:
    """(T, D) pose sequences of each clip, heading relative to a fixed camera bearing."""
    codec = PoseCodec(clips[0].skeleton)
    return [codec.encode(clip.rotations, np.zeros(clip.n_frames)) for clip in clips]


def kit_model(settings: KitSettings, poses: np.ndarray, rng) -> SpecializedMappings:
    """The kit's SMA, unfitted, for the training ``poses``: ``settings``' maps, hidden units and EM
    iterations, up to ``settings.components`` pose components (fewer where the poses span fewer),
    the heading pair kept whole. ``train_kit`` fits it; ``trackers.held_out`` refits it on folds."""
    return SpecializedMappings(
        settings.maps,
        settings.hidden,
        max_iter=settings.max_iter,
        output_components=min(settings.components, output_rank(poses, keep_outputs=(0, 1))),
        keep_outputs=(0, 1),
        rng=rng,
    )


@training_threads()
def train_kit(clips, settings: KitSettings, cache_dir=None, progress: bool = True) -> TrackerKit:
    """Train everything the trackers need from the training ``clips``, on
    ``sma_model.threads.TRAINING_THREADS`` torch and BLAS threads whatever the caller's.

    Args:
        clips: what the env takes: built-in names, BVH files or folders, ``Clip`` objects.
        settings: the views, SMA sizes, clustering and seed.
        cache_dir: where the training pairs are cached (``sma_env.dataset``'s default if None).
        progress: show the rendering's progress bar.

    Returns:
        The kit, not saved (``load_or_train_kit`` caches it).

    Raises:
        ValueError: a bad clustering, clips that cannot be read, or pairs with no run of three
            consecutive frames for the regressive tracker (any ``max_frames_per_clip`` below a
            clip's length spaces its frames apart: use None).
    """
    check_clustering(settings.cluster_on)  # before minutes of rendering
    clips = resolve_clips(clips, KIT_FRAME_RATE)  # read once: the pairs and the dynamics see one copy
    rng = np.random.default_rng(settings.seed)
    start = time.perf_counter()
    data = build_dataset(
        clips, settings.views, max_frames_per_clip=settings.max_frames_per_clip, cache_dir=cache_dir, progress=progress
    )
    extract, codebook = fit_features("shape_context", data.silhouettes, rng)
    features = extract(data.silhouettes)
    render_seconds = time.perf_counter() - start

    model = kit_model(settings, data.poses, rng)
    components = model.output_components
    if components < settings.components:
        print(f"components={settings.components}: the training poses span {components} directions; using {components}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        model.fit(features, data.poses, **cluster_arguments(settings.cluster_on, data))
    feedback = LearnedFeedback(rng=rng).fit(data.poses, features)
    front_end = SMAFrontEnd(model, feedback, codebook.transform, codebook).fit_posterior(features, data.poses, rng=rng)

    sequences = _clip_sequences(clips)
    dynamics = SecondOrderDynamics().fit(sequences)

    subset = rng.choice(len(features), size=min(4000, len(features)), replace=False)
    mean_output = model.predict(features[subset], feedback, method="mo")
    errors = wrap_angle(pose_to_state(data.poses[subset]) - pose_to_state(mean_output))
    mean_output_covariance = errors.T @ errors / len(errors) + 1e-6 * np.eye(errors.shape[1])
    # Both ridges choose their alpha on held-out clips, as the test clips are held out; with fewer
    # clips than folds, on runs of each clip's frames held out from every view.
    groups = groups_or_blocks(data.clips, frames=data.frames)
    regressor = RidgePoseRegressor().fit(features, data.poses, groups=groups)

    runs, run_clips, run_frames = [], [], []  # consecutive frames of one clip from one view, for eq. 8
    for clip in np.unique(data.clips):
        for view in np.unique(data.views):
            rows = np.flatnonzero((data.clips == clip) & (data.views == view))
            rows = rows[np.argsort(data.frames[rows])]
            if len(rows) >= 3 and np.all(np.diff(data.frames[rows]) == 1):
                runs.append((data.poses[rows], features[rows]))
                run_clips.append(clip)
                run_frames.append(data.frames[rows])
    if not runs:
        raise ValueError("the regressive tracker needs consecutive training frames: use max_frames_per_clip=None")
    regressive = train_regressive(dynamics, runs, rng, groups=run_clips, frames=run_frames)
    summary = {
        "pairs": len(data),
        "render_and_feature_seconds": round(render_seconds, 1),
        "train_seconds": round(time.perf_counter() - start - render_seconds, 1),
        "em_iterations": int(model.n_iter_),
        "pose_components": components,
        **dynamics_summary(dynamics),
        "posterior_temperature": front_end.temperature_,
    }
    return TrackerKit(
        front_end,
        dynamics,
        regressor,
        regressive,
        mean_output_covariance,
        data.pose_layout,
        summary,
    )


# -- the cache -----------------------------------------------------------------------------------


def kit_key(clips, settings: KitSettings) -> str:
    """A hash of the training clips' contents (as the kit trains on them, at 30 frames per second: so a
    change to a built-in motion, to the BVH reader or to resampling gives a new key), the
    training pairs' own cache key (``sma_env.dataset.dataset_key``, which holds NumPy's SIMD
    loops, ``sma_env.dataset.numpy_simd``), the settings, the format, torch's kernels and its
    thread count, the BLAS libraries' kernels and thread counts (those ``train_kit`` runs on:
    ``sma_model.threads``, the same for every caller), the versions of ``sma_model.provenance.PACKAGES`` and
    the code of ``RENDERING_MODULES`` and ``TRAINING_MODULES`` (``sma_env.dataset.code_of``)."""
    # torch's reductions and NumPy's BLAS split their sums by thread, so the kit's last bits
    # (1e-11 here) depend on the counts; OpenBLAS's kernels, chosen for the CPU or by
    # OPENBLAS_CORETYPE, change them too (a BVH clip's bytes, read from a file, do not show them).
    with training_threads():  # the counts train_kit runs on, whatever the caller's
        torch_threads = torch.get_num_threads()
        blas = sorted(
            (lib["internal_api"], str(lib.get("architecture")), lib["num_threads"])
            for lib in threadpool_info()
            if lib["user_api"] == "blas"
        )
    resolved = resolve_clips(clips, KIT_FRAME_RATE)  # read once: the pairs' key takes them as they are
    keyed = {
        "format": KIT_FORMAT,
        "settings": settings.__dict__,
        "torch_threads": torch_threads,
        # torch's kernels (sma_env.CPU_LIMITS keeps an AVX-512 machine's to AVX2, MKL's and
        # oneDNN's with them): on the CMU kit its AVX-512 ones train another kit
        "torch_kernels": torch.backends.cpu.get_cpu_capability(),
        "blas_threads": blas,
        "packages": package_versions(),
        # the pairs' own key: the env's defaults (image size, stature, ...) that draw them are in it
        "pairs": dataset_key(resolved, settings.views, max_frames_per_clip=settings.max_frames_per_clip),
    }
    digest = hashlib.sha256(json.dumps(keyed, sort_keys=True).encode())
    update_digest_with_sources(digest, (*RENDERING_MODULES, *TRAINING_MODULES))
    for clip in resolved:
        update_digest_with_clip(digest, clip)
    return digest.hexdigest()[:20]


_ESTIMATORS = ("dynamics", "regressor", "regressive")
_FRONT_END = ("state_cholesky_", "state_whiteners_", "state_log_dets_", "temperature_", "mean_features_")


def _learned(obj) -> dict[str, np.ndarray]:
    """An estimator's learned attributes (names ending in '_') as arrays."""
    return {k: np.asarray(v) for k, v in vars(obj).items() if k.endswith("_") and not k.startswith("_")}


def save_kit(kit: TrackerKit, folder: Path) -> None:
    """Write ``kit`` into ``folder`` (made if need be): the SMA as ``sma.npz`` (``save_model``), the
    rest as ``kit.npz``, written last and whole, so that a ``kit.npz`` means a complete kit. No pickle."""
    folder.mkdir(parents=True, exist_ok=True)
    save_model(
        folder / "sma.npz",
        kit.front_end.model,
        features=kit.front_end.codebook,
        feedback=kit.front_end.feedback,
        pose_layout=kit.pose_layout,
    )
    arrays = {"mean_output_covariance": kit.mean_output_covariance}
    for name in _ESTIMATORS:
        estimator = getattr(kit, name)
        arrays.update({f"{name}/{k}": v for k, v in _learned(estimator).items()})
    arrays.update({f"front_end/{k}": np.asarray(getattr(kit.front_end, k)) for k in _FRONT_END})
    header = {
        "format": KIT_FORMAT,
        "summary": kit.summary,
        "hyperparameters": {name: _hyperparameters(getattr(kit, name)) for name in _ESTIMATORS},
    }
    # Written last, and whole or not at all: a kit.npz in the folder means the kit is complete.
    partial = folder / "kit.partial.npz"
    with open(partial, "wb") as handle:
        np.savez(handle, header=np.array(json.dumps(header)), **arrays)
    os.replace(partial, folder / "kit.npz")


def _hyperparameters(obj) -> dict:
    return {k: v for k, v in vars(obj).items() if not k.endswith("_") and not k.startswith("_")}


def load_kit(folder: Path) -> TrackerKit:
    """The kit ``save_kit`` wrote into ``folder``.

    Raises:
        FileNotFoundError: no ``sma.npz`` in ``folder`` (``load_model``'s error).
        ValueError: a file that is truncated, of another format or lacks an entry (the message
            names it), as ``load_model`` raises for a damaged ``sma.npz``.
    """
    saved = load_model(folder / "sma.npz")
    front_end = SMAFrontEnd.from_saved(saved)
    path = folder / "kit.npz"
    try:
        with np.load(path, allow_pickle=False) as stored:
            header = json.loads(str(stored["header"]))
            arrays = {k: stored[k] for k in stored.files if k != "header"}
    except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile) as error:
        raise ValueError(f"{path}: not a readable tracker kit ({error})") from error
    if header.get("format") != KIT_FORMAT:
        raise ValueError(f"{path}: kit format {header.get('format')}, expected {KIT_FORMAT}")
    try:
        return _kit_from(saved, front_end, header, arrays)
    except KeyError as error:  # a file of the right format that lacks an entry
        raise ValueError(f"{path}: not a readable tracker kit (no entry {error})") from None


def _kit_from(saved, front_end: SMAFrontEnd, header: dict, arrays: dict[str, np.ndarray]) -> TrackerKit:
    """The kit from ``kit.npz``'s header and arrays, beside the loaded SMA (a KeyError if one lacks an entry)."""
    for k in _FRONT_END:
        value = arrays[f"front_end/{k}"]
        setattr(front_end, k, float(value) if value.ndim == 0 else value)
    classes = {
        "dynamics": SecondOrderDynamics,
        "regressor": RidgePoseRegressor,
        "regressive": RidgePoseRegressor,
    }
    estimators = {}
    for name, cls in classes.items():
        estimator = cls(**header["hyperparameters"][name])
        for key, value in arrays.items():
            if key.startswith(f"{name}/"):
                setattr(estimator, key.split("/", 1)[1], value.item() if value.ndim == 0 else value)
        estimators[name] = estimator
    return TrackerKit(
        front_end=front_end,
        mean_output_covariance=arrays["mean_output_covariance"],
        pose_layout=saved.pose_layout,
        summary=header["summary"],
        **estimators,
    )


def load_or_train_kit(clips, settings: KitSettings, cache_dir=None, progress: bool = True) -> tuple[TrackerKit, Path]:
    """The kit for these clips and settings: from the cache, or trained and then cached."""
    root = Path(cache_dir) if cache_dir else default_cache_dir()
    clips = resolve_clips(clips, KIT_FRAME_RATE)  # the key and the training read the same copy
    folder = root / f"trackers-{kit_key(clips, settings)}"
    if (folder / "kit.npz").exists():
        try:
            return load_kit(folder), folder
        except (ValueError, FileNotFoundError) as error:  # a damaged entry: train it again, not fail every run
            print(f"the cached kit cannot be read ({error}); training it again")
    kit = train_kit(clips, settings, cache_dir=os.fspath(root), progress=progress)
    save_kit(kit, folder)
    return load_kit(folder), folder
