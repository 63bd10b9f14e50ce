"""Silhouettes as the features take them: the batch check and the error for a silhouette too small.

Every feature takes a binary silhouette (uint8 (H, W), 0 or 255) or a batch (N, H, W);
``as_silhouette_batch`` checks it once and returns the batch. A valid silhouette that a feature
cannot describe raises ``UndescribableSilhouette``, a ValueError that the trackers read as a
dropped frame.
"""

from __future__ import annotations

from typing import Any

import numpy as np

MIN_FOREGROUND_PIXELS = 2
"""Fewest foreground pixels a silhouette may have for any feature here."""


class UndescribableSilhouette(ValueError):
    """A valid silhouette that a feature cannot describe: too few foreground pixels, foreground in
    one row or column, or an edge with no length (isolated pixels). Callers that stream frames (the
    trackers) treat such a frame as dropped; everything else is an ordinary ``ValueError``."""


def as_silhouette_batch(silhouettes: Any) -> np.ndarray:
    """Validate silhouettes and return them as a C-contiguous (N, H, W) uint8 batch.

    Raises:
        ValueError: not uint8, not (H, W) or (N, H, W), empty, or a pixel other than 0 or 255.
    """
    array = np.asarray(silhouettes)
    if array.dtype != np.uint8:
        raise ValueError(
            f"expected silhouettes of dtype uint8 with values 0 or 255, got dtype {array.dtype}; "
            "convert a boolean mask with mask.astype(np.uint8) * 255"
        )
    if array.ndim == 2:
        array = array[None]
    elif array.ndim != 3:
        raise ValueError(f"expected one silhouette (H, W) or a batch (N, H, W), got an array of shape {array.shape}")
    elif array.shape[-1] in (1, 3, 4):  # no silhouette is 1, 3 or 4 pixels wide; an image's channels are
        raise ValueError(
            f"expected one silhouette (H, W) or a batch (N, H, W), got shape {array.shape}, which reads as "
            "an image with channels (H, W, C); pass one channel without its axis (image[..., 0]), or a mask"
        )
    if 0 in array.shape:
        raise ValueError(f"expected at least one silhouette with H, W >= 1, got an array of shape {array.shape}")
    invalid = (array != 0) & (array != 255)
    if invalid.any():
        index, row, col = np.argwhere(invalid)[0]
        raise ValueError(
            f"expected pixel values 0 (background) or 255 (foreground), got {array[index, row, col]} "
            f"in silhouette {index} of the batch at (row {row}, column {col})"
        )
    return np.ascontiguousarray(array)


def check_foreground(batch: np.ndarray) -> None:
    counts = np.count_nonzero(batch.reshape(len(batch), -1), axis=1)
    small = np.flatnonzero(counts < MIN_FOREGROUND_PIXELS)
    if small.size:
        index = small[0]
        raise UndescribableSilhouette(
            f"silhouette {index} of the batch has {counts[index]} foreground pixel(s); expected a silhouette "
            f"with at least {MIN_FOREGROUND_PIXELS} foreground pixels (value 255)"
        )
