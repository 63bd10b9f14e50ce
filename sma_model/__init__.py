"""sma_model: the Specialized Mappings Architecture (Rosales, 2002), from silhouette features to pose.

How the pieces connect (thesis ch. 3; ../shared/DESIGN.md, section 2):

- ``features``: silhouettes to feature vectors (Hu and Alt moments; histograms of shape contexts
  over a ``kmeans`` codebook, ``fit`` / ``transform``).
- ``mappings.SpecializedMappings``: M one-hidden-layer perceptrons as one batched torch module
  (``maps``), learned by annealed EM with partial M-steps; the thesis' first system
  (``first_system``) is a baseline. Inference: ``hypotheses``, ``predict`` and ``sample`` (eq. 3.48).
- ``feedback``: zeta, pose back to features, learned or rendered through the env, with its noise
  covariance; ``feedback_costs`` scores candidate poses here and in the trackers.
- ``persistence``: a fitted model, codebook and pose layout in one ``.npz``, loaded without
  executing anything from it.
- ``ridge.RidgeRegressor``: the paper's linear regressor, alpha cross-validated; the benchmark's
  baseline and what the trackers' regressors build on.
- Command lines: ``train``, ``mfa``, ``benchmark``, ``speed``; ``deep`` is the benchmark's
  capacity diagnosis, ``provenance`` what a measurement ran on.
"""

import sma_env  # noqa: F401  (first: it limits NumPy's SIMD loops before NumPy is imported)
from sma_model.features import ShapeContextHistogram, alt_moments, hu_moments, moment_features
from sma_model.feedback import LearnedFeedback, RenderedFeedback, feedback_costs
from sma_model.first_system import FirstSystem
from sma_model.mappings import SpecializedMappings
from sma_model.persistence import SavedModel, load_model, save_model
from sma_model.ridge import RidgeRegressor

__all__ = [
    "FirstSystem",
    "LearnedFeedback",
    "RenderedFeedback",
    "RidgeRegressor",
    "SavedModel",
    "ShapeContextHistogram",
    "SpecializedMappings",
    "alt_moments",
    "feedback_costs",
    "hu_moments",
    "load_model",
    "moment_features",
    "save_model",
]
