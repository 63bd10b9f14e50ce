"""trackers: SMA-seeded Condensation with second-order dynamics, its baselines and the comparison tool.

How the pieces connect (../shared/DESIGN.md, sections 3 and 4):

- ``states``: the angle state (heading, then joints). ``dynamics``: the paper's AR(2) model,
  fitted by cross-validated ridge, and constant velocity. ``resampling``: resamplers, log-weights.
- ``sma.SMAFrontEnd``: silhouette to features, SMA hypotheses and a Gaussian-mixture posterior
  over states. ``likelihoods``: p(z | x) in feature space, by silhouette overlap, or at a
  regressor's output (``regression``).
- ``condensation.ParticleFilter``: one loop for any dynamics and likelihood, the SMA as importance
  function and for re-seeding. ``rbpf.SwitchingKalmanFilter`` (the flagship ``sma_condensation``):
  particles over which SMA hypothesis to trust, each with a Kalman filter of the dynamics.
  ``baselines``: per-frame SMA, temporal culling, a Kalman filter, the regressive tracker, dynamics.
- ``base``: ``Estimate`` and the interface (``reset``, ``step``, ``act``), which ``check.check_tracker``
  checks. ``registry`` builds trackers by name from a ``training.TrackerKit`` (cached).
- Command lines: ``compare`` runs them all on the same episodes and writes the report (``report``),
  ``across_kits`` pools reports, ``mirror`` measures the depth mirror, ``bench`` the speed,
  ``held_out`` how much more the SMA errs on clips it has not trained on.
"""

import sma_env  # noqa: F401  (first: it limits NumPy's SIMD loops before NumPy is imported)
from trackers.base import Estimate, Tracker, TrackerBase
from trackers.check import check_tracker
from trackers.condensation import ParticleFilter
from trackers.dynamics import ConstantVelocityDynamics, Dynamics, SecondOrderDynamics
from trackers.likelihoods import Likelihood
from trackers.rbpf import SwitchingKalmanFilter
from trackers.registry import OPTIONAL_TRACKER_NAMES, TRACKER_NAMES, make_tracker
from trackers.resampling import RESAMPLERS, effective_sample_size, normalise_log_weights
from trackers.states import pose_to_state, state_to_pose, wrap_angle

__all__ = [
    "OPTIONAL_TRACKER_NAMES",
    "RESAMPLERS",
    "TRACKER_NAMES",
    "ConstantVelocityDynamics",
    "Dynamics",
    "Estimate",
    "Likelihood",
    "ParticleFilter",
    "SecondOrderDynamics",
    "SwitchingKalmanFilter",
    "Tracker",
    "TrackerBase",
    "check_tracker",
    "effective_sample_size",
    "make_tracker",
    "normalise_log_weights",
    "pose_to_state",
    "state_to_pose",
    "wrap_angle",
]
