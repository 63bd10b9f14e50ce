"""The trackers by name, built from a trained ``TrackerKit``.

``make_tracker(name, kit, render=None, n_particles=500, rng=None, mirror=None, error_scale=1.0)``; ``TRACKER_NAMES``
lists the trackers a comparison runs by default, in the order its CSV and JSON list them
(``results.md`` sorts each clip's rows by angle error), and ``OPTIONAL_TRACKER_NAMES`` the ones it
runs when named. ``render`` ((n, D) poses -> (n, H, W)
silhouettes, such as a ``SilhouettePoseEnv(renderer="fast").render_poses``) is needed only by the
silhouette likelihood.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from trackers.base import Tracker
from trackers.baselines import DynamicsOnly, KalmanTracker, PerFrameSMA, RegressiveTracker, TemporalCulling
from trackers.condensation import ParticleFilter
from trackers.likelihoods import FeatureLikelihood, RegressorLikelihood, SilhouetteLikelihood
from trackers.rbpf import SwitchingKalmanFilter, check_error_scale

# Likelihood temperatures and the process-noise scale: chosen on the built-in protocol (its held-out
# walk), never on the CMU test clips (docs/trackers.md); no sweep of them is on record.
FEATURE_TEMPERATURE = 1.0
SILHOUETTE_TEMPERATURE = 0.05
REGRESSOR_TEMPERATURE = 1.0
PROCESS_NOISE_SCALE = 4.0

TRACKER_NAMES = (
    "sma_condensation",
    "sma_condensation_silhouette",
    "sma_condensation_fused",
    "sma_icondensation",
    "condensation",
    "condensation_discriminative",
    "kalman_ar2",
    "regressive",
    "sma_mo",
    "sma_mo_culled",
    "sma_ms",
    "dynamics_only",
)

# The trackers whose Kalman filters weigh the SMA's outputs by an error covariance, which
# make_tracker's error_scale multiplies.
KALMAN_TRACKER_NAMES = ("sma_condensation", "sma_condensation_silhouette", "sma_condensation_mirrors", "kalman_ar2")
# Those covariances are fitted on the training pairs; on clips the SMA has not trained on its mean
# squared errors are about these many times larger (python -m trackers.held_out, three folds of
# whole training clips: docs/trackers.md, "How far the filters trust the SMA"), so S and R are
# scaled by them.
HYPOTHESIS_ERROR_SCALE = 4.0  # S: the hypothesis nearest the truth
MEAN_OUTPUT_ERROR_SCALE = 3.0  # R: the mean output

# The trackers that carry particles, whose number make_tracker's n_particles sets.
PARTICLE_TRACKER_NAMES = (
    "sma_condensation",
    "sma_condensation_silhouette",
    "sma_condensation_mirrors",
    "sma_condensation_fused",
    "sma_icondensation",
    "condensation",
    "condensation_discriminative",
)

# Built and measured, but not run by default: on both held-out CMU clips it tracked worse than
# sma_condensation_silhouette (2026-12-15, before S and R were scaled; docs/trackers.md, "Variants
# measured and not adopted"). Name it in --trackers to run it.
OPTIONAL_TRACKER_NAMES = ("sma_condensation_mirrors",)
# What a tracker that renders its particles needs: the episode's own viewpoint (render_poses draws
# view 0 unless told), as trackers.compare passes it.
RENDER_HINT = "lambda poses: env.unwrapped.render_poses(poses, view), with view = info['camera']['view']"
MIRROR_HINT = (
    "lambda poses: env.unwrapped.codec.depth_mirror(poses, elevation), with elevation = "
    "info['camera']['elevation_deg'] (a camera that follows the root; a fixed one is seen from "
    "another elevation each frame, info['camera']['sight_elevation_deg'], which the function must read)"
)

DESCRIPTIONS = {
    "sma_condensation": "Rao-Blackwellised Condensation: particles choose among the SMA's hypotheses, each carries a "
    "Kalman filter with the AR(2) dynamics (trackers.rbpf)",
    "sma_condensation_silhouette": "the same, each particle also weighed by its rendered silhouette's overlap",
    "sma_condensation_mirrors": "sma_condensation_silhouette whose hypotheses include each SMA output's depth mirror "
    "(front for back, left for right), left to the dynamics and the silhouette overlap to tell apart",
    "sma_condensation_fused": "Condensation over poses: each particle drawn from its AR(2) prediction fused with the "
    "SMA's posterior (the locally optimal proposal), weighed by silhouette overlap, re-seeded when lost",
    "sma_icondensation": "ICondensation: a fraction alpha = 0.1 of particles from the SMA's posterior, the rest from "
    "the dynamics, feature-space likelihood through the feedback function, re-seeding",
    "condensation": "plain Condensation: AR(2) dynamics only, feature likelihood (the SMA starts it, nothing more)",
    "condensation_discriminative": "plain Condensation weighted by a Gaussian at the ridge regressor's output "
    "(Agarwal and Triggs sec. 5.2)",
    "kalman_ar2": "Kalman filter (filterpy) with the AR(2) dynamics over SMA mean-output measurements",
    "regressive": "Agarwal and Triggs' regressive tracker, eq. 8 (ridge on the dynamical prediction and features)",
    "sma_mo": "SMA mean output, frame by frame",
    "sma_mo_culled": "SMA mean output with the thesis' temporal culling",
    "sma_ms": "SMA multiple sampling, frame by frame",
    "dynamics_only": "the AR(2) dynamics alone from the true first pose, no observations (drift)",
}


def make_tracker(
    name: str,
    kit,
    render: Callable[[np.ndarray], np.ndarray] | None = None,
    n_particles: int = 500,
    rng: None | int | np.random.Generator = None,
    mirror: Callable[[np.ndarray], np.ndarray] | None = None,
    error_scale: float = 1.0,
) -> Tracker:
    """A fresh tracker ``name`` from ``kit``.

    Args:
        name: one of ``TRACKER_NAMES`` or ``OPTIONAL_TRACKER_NAMES``.
        kit: a ``trackers.training.TrackerKit`` (``load_or_train_kit``'s first value).
        render: (n, D) poses -> (n, H, W) silhouettes from the episode's viewpoint, for the
            trackers that render their particles (``RENDER_HINT`` says how to make it).
        n_particles: particles of the particle filters; the others do not use it.
        rng: the tracker's generator (``reset(..., seed=...)`` re-seeds it).
        mirror: (n, D) poses -> their depth mirrors from the episode's viewpoint (``MIRROR_HINT``
            says how to make it), needed only by ``sma_condensation_mirrors``.
        error_scale: multiplies the SMA's error covariance in the trackers that carry Kalman
            filters (``KALMAN_TRACKER_NAMES``: S of the ``sma_condensation`` family, R of
            ``kalman_ar2``), on top of ``HYPOTHESIS_ERROR_SCALE`` and ``MEAN_OUTPUT_ERROR_SCALE``.

    Returns:
        The tracker, not yet reset.

    Raises:
        ValueError: an unknown name, a missing ``render`` or ``mirror``, or a bad ``error_scale``.
    """
    check_error_scale(error_scale)
    front_end, dynamics = kit.front_end, kit.dynamics

    def particle_filter(likelihood, **options):
        return ParticleFilter(front_end, dynamics, likelihood, n_particles=n_particles, name=name, rng=rng, **options)

    if name in ("sma_condensation", "sma_condensation_silhouette", "sma_condensation_mirrors"):
        likelihood = None  # sma_condensation weighs by the SMA's posterior alone
        if name != "sma_condensation":
            if render is None:
                raise ValueError(f"{name} renders particles: pass render={RENDER_HINT}")
            likelihood = SilhouetteLikelihood(render, SILHOUETTE_TEMPERATURE)
        if name == "sma_condensation_mirrors" and mirror is None:
            raise ValueError(f"sma_condensation_mirrors mirrors the SMA's hypotheses: pass mirror={MIRROR_HINT}")
        return SwitchingKalmanFilter(
            front_end,
            dynamics,
            likelihood,
            n_particles=n_particles,
            name=name,
            mirror=mirror if name == "sma_condensation_mirrors" else None,
            error_scale=HYPOTHESIS_ERROR_SCALE * error_scale,
            rng=rng,
        )
    if name == "sma_condensation_fused":
        if render is None:
            raise ValueError(f"sma_condensation_fused renders particles: pass render={RENDER_HINT}")
        likelihood = SilhouetteLikelihood(render, SILHOUETTE_TEMPERATURE)
        return particle_filter(likelihood, proposal="fused", process_noise_scale=PROCESS_NOISE_SCALE)
    if name == "sma_icondensation":
        return particle_filter(FeatureLikelihood(front_end, FEATURE_TEMPERATURE), alpha=0.1)
    if name == "condensation":
        return particle_filter(FeatureLikelihood(front_end, FEATURE_TEMPERATURE), alpha=0.0, reseed_margin=None)
    if name == "condensation_discriminative":
        likelihood = RegressorLikelihood(
            kit.regressor.predict_state, kit.regressor.error_covariance_, REGRESSOR_TEMPERATURE
        )
        return particle_filter(likelihood, alpha=0.0, reseed_margin=None)
    if name == "kalman_ar2":
        covariance = MEAN_OUTPUT_ERROR_SCALE * error_scale * kit.mean_output_covariance
        return KalmanTracker(front_end, dynamics, covariance, rng=rng)
    if name == "regressive":
        return RegressiveTracker(front_end, dynamics, kit.regressive, rng=rng)
    if name == "sma_mo":
        return PerFrameSMA(front_end, "mo", rng=rng)
    if name == "sma_ms":
        return PerFrameSMA(front_end, "ms", rng=rng)
    if name == "sma_mo_culled":
        return TemporalCulling(front_end, rng=rng)
    if name == "dynamics_only":
        return DynamicsOnly(front_end, dynamics, rng=rng)
    raise ValueError(f"expected a tracker name among {TRACKER_NAMES + OPTIONAL_TRACKER_NAMES}, got {name!r}")
