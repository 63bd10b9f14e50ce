"""Moment features: the seven Hu invariants and the thesis' ten Alt moments (eq. 4.6).

``hu_moments`` gives the 7 Hu invariants of the foreground (invariant to translation, scale and
rotation), on a sign-preserving log10 scale. ``alt_moments`` gives the 10 Alt moments of Rosales'
thesis (2002, eq. 4.6): moments of the foreground pixel coordinates after standardising rows and
columns separately, so invariant to translation and to (anisotropic) scale but not to rotation.
``moment_features`` is the two side by side, the ``"moments"`` feature type.
"""

from __future__ import annotations

import cv2
import numpy as np

from sma_model.features.silhouettes import UndescribableSilhouette, as_silhouette_batch, check_foreground

HU_LOG_FLOOR = 1e-30
"""|h| below this is raised to it before the log, so h == 0 maps to -log10(HU_LOG_FLOOR) = 30."""

ALT_MOMENT_ORDERS = ((1, 1), (0, 3), (1, 2), (2, 1), (3, 0), (0, 4), (1, 3), (2, 2), (3, 1), (4, 0))
"""(p, q) of the Alt moments mu_pq in output order: p is the power of the row, q of the column."""


def hu_moments(silhouettes: np.ndarray) -> np.ndarray:
    """The seven Hu moment invariants of each silhouette, on a sign-preserving log scale.

    h_1..h_7 are Hu's invariants of the normalised central moments of the foreground (pixels at
    integer (column, row) coordinates, each of weight 1: ``cv2.moments(binaryImage=True)`` then
    ``cv2.HuMoments``). Each is returned as f_i = -s_i * log10(max(|h_i|, HU_LOG_FLOOR)) with
    s_i = +1 where h_i >= 0 and -1 where h_i < 0; so h_i == 0 gives 30, never inf or NaN.
    Invariant to translation, scale and rotation up to pixel discretisation; h_7 changes sign
    under mirroring. The log scale magnifies rounding near h_i = 0: an invariant that is zero by
    symmetry (h_5..h_7 of an ellipse; h_7 of any left-right symmetric silhouette, a body seen
    from the front, say) comes out as floating-point noise of either sign, so its f_i lands
    anywhere in about +-(15 to 30) and does not keep these invariances. More generally f_i jumps
    from about -|f_i| to +|f_i| wherever h_i changes sign, and h_5..h_7 of the env's silhouettes
    do change sign from frame to frame (at |f_i| of about 4 to 9). The sign is kept only where
    |h_i| < 1: past 1 the logarithm changes sign, so h_i = 10 and h_i = -0.1 both give -1. Only a
    long thin blob has an h_i above 1 (a 120 x 4 bar's h_1 is 2.5, h_2 6.2); a body's h_1 is 0.3
    to 0.5.

    Args:
        silhouettes: (H, W) or (N, H, W) uint8, values 0 or 255; one silhouette counts as N = 1.

    Returns:
        (N, 7) float64.

    Raises:
        ValueError: wrong dtype, shape or values, or a silhouette with fewer than
            ``MIN_FOREGROUND_PIXELS`` foreground pixels (the message names its index).

    Example:
        >>> import cv2, numpy as np
        >>> silhouette = cv2.ellipse(np.zeros((128, 64), np.uint8), (32, 64), (15, 40), 0, 0, 360, 255, -1)
        >>> features = hu_moments(silhouette)
        >>> features.shape, features.dtype.name
        ((1, 7), 'float64')
        >>> bool(np.isfinite(features).all())
        True
    """
    batch = as_silhouette_batch(silhouettes)
    check_foreground(batch)
    hu = np.array([cv2.HuMoments(cv2.moments(s, binaryImage=True)).ravel() for s in batch], dtype=np.float64)
    sign = np.where(hu < 0, -1.0, 1.0)
    return -sign * np.log10(np.maximum(np.abs(hu), HU_LOG_FLOOR))


def alt_moments(silhouettes: np.ndarray) -> np.ndarray:
    """The ten Alt moments of each silhouette (Rosales 2002, eq. 4.6).

    With (u_i, v_i) the (row, column) of the n foreground pixels, u'_i = (u_i - mean(u)) / std(u)
    and v'_i = (v_i - mean(v)) / std(v) (the population std, 1/n, where eq. 4.6 writes 1/(n - 1):
    the choice that makes the thesis' own mu_20 = mu_02 = 1 exact; the two differ by about 1/n),
    the moment mu_pq = (1/n) sum_i u'_i^p v'_i^q, for (p, q) in ``ALT_MOMENT_ORDERS``: mu11, mu03,
    mu12, mu21, mu30, mu04, mu13, mu22, mu31, mu40. Invariant to translation and to scaling each
    axis separately (up to pixel discretisation); not to rotation.

    Args:
        silhouettes: (H, W) or (N, H, W) uint8, values 0 or 255; one silhouette counts as N = 1.

    Returns:
        (N, 10) float64.

    Raises:
        ValueError: wrong dtype, shape or values; a silhouette with fewer than
            ``MIN_FOREGROUND_PIXELS`` foreground pixels, or all in one row or one column (its
            standard deviation there is zero); the message names its index.

    Example:
        >>> import cv2, numpy as np
        >>> silhouette = cv2.rectangle(np.zeros((128, 64), np.uint8), (10, 20), (40, 100), 255, -1)
        >>> np.round(alt_moments(silhouette)[0, [0, 5]], 2)  # mu11 = 0; mu04 of a uniform bar is 1.8
        array([0. , 1.8])
    """
    batch = as_silhouette_batch(silhouettes)
    check_foreground(batch)
    features = np.empty((len(batch), len(ALT_MOMENT_ORDERS)), dtype=np.float64)
    for index, silhouette in enumerate(batch):
        rows, cols = np.nonzero(silhouette)
        standardised = []
        for axis, coordinates in (("row", rows), ("column", cols)):
            coordinates = coordinates.astype(np.float64)
            centred = coordinates - coordinates.mean()
            std = np.sqrt(np.mean(centred**2))
            if std == 0:
                raise UndescribableSilhouette(
                    f"silhouette {index} of the batch has all its foreground in one {axis} "
                    f"({int(coordinates[0])}); expected foreground spanning at least 2 rows and 2 columns"
                )
            standardised.append(centred / std)
        u, v = standardised
        u_powers = [np.ones_like(u), u, u * u, u * u * u, (u * u) ** 2]
        v_powers = [np.ones_like(v), v, v * v, v * v * v, (v * v) ** 2]
        features[index] = [np.mean(u_powers[p] * v_powers[q]) for p, q in ALT_MOMENT_ORDERS]
    return features


def moment_features(silhouettes: np.ndarray) -> np.ndarray:
    """The ``"moments"`` feature type: (N, 17) float64, the 7 Hu moments then the 10 Alt moments."""
    return np.hstack([hu_moments(silhouettes), alt_moments(silhouettes)])
