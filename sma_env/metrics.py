"""Scores of a pose estimate against the truth, as plain functions on arrays.

- ``angle_error_deg``: Agarwal and Triggs' eq. 6, the mean absolute wrapped angle difference.
- ``angle_rms_deg``: the root mean square of the same differences (figures some papers report).
- ``heading_error_deg``: the absolute wrapped difference of the headings alone.
- ``mpjpe_mm``: mean per-joint position error of root-relative 3D joints, millimetres.
- ``marker_error_pct_height``: Rosales' 2D marker error, the mean image distance between
  estimated and true projected joints as a percentage of the body's height in the image.
- ``silhouette_iou``: intersection over union of two stacks of silhouettes.
- ``depth_mirror``: the body a silhouette cannot tell from the true one, the truth reflected
  in depth (front for back) with left and right exchanged; ``mpjpe_mm`` against the nearer of
  the two is the MPJPE up to that ambiguity.

Every function takes batches: leading dimensions are kept, the last (or last two) reduced.
``SCORES`` names the scores a step's ``info`` carries, in order.
"""

from __future__ import annotations

import numpy as np

from sma_env.checks import real_array

# The scores a step's info carries (``SilhouettePoseEnv.score``), in the order it gives them.
SCORES = (
    "angle_error_deg",
    "angle_rms_deg",
    "heading_error_deg",
    "mpjpe_mm",
    "mpjpe_mirror_mm",
    "marker_error_pct_height",
)


def _finite_pair(estimate, truth, what: str) -> tuple[np.ndarray, np.ndarray]:
    """The estimate and the truth as float64 arrays of one shape, every entry finite."""
    estimate, truth = real_array(estimate, f"the {what} estimate"), real_array(truth, f"the {what} truth")
    if estimate.shape != truth.shape:
        raise ValueError(f"expected two {what} arrays of one shape, got {estimate.shape} and {truth.shape}")
    for name, values in (("estimate", estimate), ("truth", truth)):
        if not np.isfinite(values).all():
            raise ValueError(f"expected finite {what} values, got NaN or inf in the {name}")
    return estimate, truth


def _wrapped_deg(difference: np.ndarray) -> np.ndarray:
    return np.mod(np.degrees(difference) + 180.0, 360.0) - 180.0


def _angle_differences(estimate, truth) -> np.ndarray:
    """The differences of two (..., A) angle arrays (radians, A >= 1: the mean of none is NaN) in
    degrees, wrapped to [-180, 180)."""
    estimate, truth = _finite_pair(estimate, truth, "(..., A) angle")
    if estimate.ndim < 1 or not estimate.shape[-1]:
        raise ValueError(f"expected two (..., A) angle arrays of one shape, A >= 1, got shape {estimate.shape}")
    return _wrapped_deg(estimate - truth)


def _masked(difference: np.ndarray, mask: np.ndarray | None) -> np.ndarray:
    if mask is None:
        return difference
    given = np.asarray(mask)
    if given.dtype != bool and not (given.dtype.kind in "iuf" and np.isin(given, (0, 1)).all()):
        # An index array such as [0, 1, 2] would read as [False, True, True].
        raise TypeError(f"expected a boolean mask (or one of 0s and 1s), got values {given.ravel()[:6].tolist()}")
    if given.shape != difference.shape[-1:]:
        raise ValueError(f"expected a mask of shape {difference.shape[-1:]}, got {given.shape}")
    if not given.any():
        raise ValueError("the mask selects no angles: there is nothing to average")
    return difference[..., given.astype(bool)]


def angle_error_deg(estimate: np.ndarray, truth: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """Mean absolute wrapped angle error (eq. 6), degrees.

    Args:
        estimate, truth: (..., A) angles in radians.
        mask: optional (A,) bool, the angles to average over.

    Returns:
        (...,) float64.

    Example:
        >>> float(angle_error_deg(np.radians([179.0, 10.0]), np.radians([-179.0, 0.0])))
        6.0
    """
    return np.mean(np.abs(_masked(_angle_differences(estimate, truth), mask)), axis=-1)


def angle_rms_deg(estimate: np.ndarray, truth: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """Root mean square wrapped angle error, degrees; arguments as ``angle_error_deg``."""
    return np.sqrt(np.mean(_masked(_angle_differences(estimate, truth), mask) ** 2, axis=-1))


def heading_error_deg(estimate: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Absolute wrapped difference of the headings, degrees in [0, 180]: the first of the last
    axis of two (..., A) angle arrays in radians, as ``PoseCodec.angles`` gives them.

    Example:
        >>> float(heading_error_deg(np.radians([[170.0, 1.0]]), np.radians([[-170.0, 0.0]]))[0])
        20.0
    """
    return np.abs(_angle_differences(estimate, truth)[..., 0])


def mpjpe_mm(estimate: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """Mean per-joint position error in millimetres.

    Args:
        estimate, truth: (..., K, 3) root-relative joint positions in metres.

    Returns:
        (...,) float64.
    """
    estimate, truth = _finite_pair(estimate, truth, "(..., K, 3) joint")
    if estimate.ndim < 2 or estimate.shape[-1:] != (3,) or not estimate.shape[-2]:
        raise ValueError(
            f"expected two (..., K, 3) arrays of one shape, K >= 1, got {estimate.shape} and {truth.shape}"
        )
    return 1000.0 * np.mean(np.linalg.norm(estimate - truth, axis=-1), axis=-1)


def marker_error_pct_height(estimate: np.ndarray, truth: np.ndarray, height_px: np.ndarray | float) -> np.ndarray:
    """Mean 2D marker displacement as a percentage of body height.

    Args:
        estimate, truth: (..., K, 2) projected joints in pixels.
        height_px: (...,) or scalar, the body's height in the image, pixels.

    Returns:
        (...,) float64.
    """
    estimate, truth = _finite_pair(estimate, truth, "(..., K, 2) marker")
    if estimate.ndim < 2 or estimate.shape[-1:] != (2,) or not estimate.shape[-2]:
        raise ValueError(
            f"expected two (..., K, 2) arrays of one shape, K >= 1, got {estimate.shape} and {truth.shape}"
        )
    height = real_array(height_px, "height_px")
    lead = estimate.shape[:-2]
    try:
        fits = height.ndim <= len(lead) and np.broadcast_shapes(height.shape, lead) == lead
    except ValueError:  # shapes that do not broadcast at all
        fits = False
    if not fits:
        raise ValueError(
            f"expected the body height as a scalar or of shape {lead} (one per estimate), got {height.shape}"
        )
    if not np.all(np.isfinite(height) & (height > 0)):
        raise ValueError(f"expected a finite, positive body height in pixels, got {height_px}")
    return 100.0 * np.mean(np.linalg.norm(estimate - truth, axis=-1), axis=-1) / height


def silhouette_iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(...,) intersection over union of two (..., H, W) stacks of masks (nonzero is the body; 1
    where both are empty).

    Example:
        >>> float(silhouette_iou(np.array([[1, 1, 0]]), np.array([[0, 1, 1]])))
        0.3333333333333333
    """
    a, b = np.asarray(a) > 0, np.asarray(b) > 0
    if a.shape != b.shape or a.ndim < 2:
        raise ValueError(f"expected two (..., H, W) mask stacks of one shape, got {a.shape} and {b.shape}")
    union = (a | b).sum(axis=(-2, -1))
    return np.where(union > 0, (a & b).sum(axis=(-2, -1)) / np.maximum(union, 1), 1.0)


def depth_mirror(joints: np.ndarray, backward: np.ndarray, partners: np.ndarray) -> np.ndarray:
    """Root-relative joints reflected through the plane through the root normal to the camera's
    line of sight, each joint taking its other-side twin's place.

    Seen by an orthographic camera the reflected body has exactly the true body's silhouette
    (and, through a perspective one, nearly), and it is a body: a reflection turns a left limb
    into a right one, so the twins swap names. This is the front-for-back ambiguity of
    silhouettes (a walker seen from the front, or from behind stepping with the other leg).

    Args:
        joints: (..., K, 3) root-relative joint positions, world axes.
        backward: (..., 3) or (3,) the direction from the body to the camera in the world; for a
            camera that follows the root, its backward axis (``CameraPose.rotation[:, 2]``); any
            length, normalised here.
        partners: (K,) each joint's other-side twin (``sma_env.skeleton.mirror_partners``).

    Returns:
        (..., K, 3) float64.

    Example:
        >>> joints = np.array([[0.0, 0.0, 0.0], [0.1, 0.2, 0.0], [-0.1, -0.2, 0.0]])
        >>> depth_mirror(joints, np.array([0.0, 1.0, 0.0]), np.array([0, 2, 1])).tolist()
        [[0.0, 0.0, 0.0], [-0.1, 0.2, 0.0], [0.1, -0.2, 0.0]]
    """
    joints = np.asarray(joints, dtype=np.float64)
    axis = np.asarray(backward, dtype=np.float64)
    norm = np.linalg.norm(axis, axis=-1, keepdims=True)
    if axis.shape[-1:] != (3,) or not np.all(np.isfinite(norm) & (norm > 0)):
        raise ValueError(f"expected a non-zero, finite (..., 3) direction to the camera, got shape {axis.shape}")
    axis = (axis / norm)[..., None, :]
    partners = np.asarray(partners)
    if joints.shape[-1:] != (3,) or partners.shape != joints.shape[-2:-1]:
        raise ValueError(f"expected (..., K, 3) joints and (K,) partners, got {joints.shape} and {partners.shape}")
    if not np.all(np.isfinite(joints)):
        raise ValueError("expected finite joint positions, got NaN or infinity")
    if partners.dtype.kind not in "iu" or not np.array_equal(np.sort(partners), np.arange(len(partners))):
        raise ValueError(f"expected partners to be an ordering of the {len(partners)} joints, got {partners.tolist()}")
    reflected = joints - 2.0 * np.sum(joints * axis, axis=-1, keepdims=True) * axis
    return reflected[..., partners, :]
