"""trackers: SMA-seeded Condensation with second-order dynamics, its baselines and the comparison tool.

How the pieces connect (../shared/DESIGN.md, sections 3 and 4):

- ``states``: the trackers' angle state (heading angle, then joint angles). ``dynamics``: the
  paper's AR(2) model x_t = (I + A)(2 x_{t-1} - x_{t-2}) + B x_{t-1} + noise, fitted by cross-validated ridge;
  a constant-velocity model beside it. ``resampling``: vectorised resamplers of normalised
  weights, and the log-weight helpers.
- ``sma``: ``SMAFrontEnd`` turns a silhouette into features, SMA hypotheses and a Gaussian-mixture
  posterior over states that proposals can sample from and evaluate.
- ``likelihoods``: p(z | x) plug-ins (feature space through the feedback function, silhouette
  overlap by rendering, a Gaussian at a regressor's output). ``regression``: ridge to poses.
- ``condensation.ParticleFilter``: one filter loop for any dynamics and likelihood; the SMA as
  importance function (ICondensation, or fused with the dynamics) and for re-seeding.
  ``rbpf.SwitchingKalmanFilter`` (the flagship ``sma_condensation``): particles over which SMA
  hypothesis to trust, each with an exact Kalman filter of the dynamics (optionally with each
  hypothesis' depth mirror as well). ``baselines``: per-frame
  SMA, temporal culling, a Kalman filter, the regressive tracker, dynamics alone.
- ``base``: the ``Estimate`` and the tracker interface (``reset``, ``step``, ``act``);
  ``check.check_tracker`` checks any tracker against it. ``registry`` builds trackers by name from a
  ``training.TrackerKit`` (everything learned from training clips, cached); ``compare`` is the
  command that runs them all on the same episodes and writes the report; ``across_kits`` pools
  such reports whose kits differ only in their training seed; ``mirror`` measures whether a
  silhouette's overlap tells the SMA's estimates from their depth mirrors; ``bench`` measures the
  trackers' speed.
"""

from trackers.base import Estimate, Tracker, TrackerBase
from trackers.check import check_tracker
from trackers.condensation import ParticleFilter
from trackers.dynamics import ConstantVelocityDynamics, Dynamics, SecondOrderDynamics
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
