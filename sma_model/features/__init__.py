"""Silhouette features: Hu moments, Alt moments and histograms of shape contexts.

Every feature maps a binary silhouette (uint8 (H, W), 0 or 255) or a batch (N, H, W) to one float64
row per silhouette; a silhouette too small for a feature raises ValueError naming its index in
the batch (``UndescribableSilhouette`` where the silhouette itself is valid).

- ``silhouettes``: ``as_silhouette_batch``, the one check of the input every feature makes, and
  ``UndescribableSilhouette``.
- ``moments``: ``hu_moments`` (7 invariants, sign-preserving log10 scale; invariant to
  translation, scale and rotation), ``alt_moments`` (the thesis' 10, eq. 4.6; invariant to
  translation and to scaling each axis, not to rotation) and ``moment_features``, the two side by
  side (the ``"moments"`` feature type).
- ``shape_context``: the paper's histograms (Agarwal and Triggs, TPAMI 2006, sec. 2.1.2):
  ``sample_edge_points`` along the outer contours, ``shape_contexts`` (12 x 5 log-polar bins at
  each point), and ``ShapeContextHistogram``, a k-means codebook learned by ``fit`` and soft
  voting into it by ``transform`` (the ``"shape_context"`` feature type).
"""

from sma_model.features.moments import ALT_MOMENT_ORDERS, HU_LOG_FLOOR, alt_moments, hu_moments, moment_features
from sma_model.features.shape_context import (
    MIN_EDGE_POINTS,
    ShapeContextHistogram,
    sample_edge_points,
    shape_contexts,
)
from sma_model.features.silhouettes import MIN_FOREGROUND_PIXELS, UndescribableSilhouette, as_silhouette_batch

__all__ = [
    "ALT_MOMENT_ORDERS",
    "HU_LOG_FLOOR",
    "MIN_EDGE_POINTS",
    "MIN_FOREGROUND_PIXELS",
    "ShapeContextHistogram",
    "UndescribableSilhouette",
    "alt_moments",
    "as_silhouette_batch",
    "hu_moments",
    "moment_features",
    "sample_edge_points",
    "shape_contexts",
]
