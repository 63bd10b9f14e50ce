"""Viewpoints and the perspective camera that looks at the body.

A viewpoint is a direction on the sphere around the body: azimuth 0 puts the camera in front of
a body with heading 0 (which faces world -Y), azimuth grows anticlockwise seen from above, and
elevation raises the camera. The camera sits ``distance`` metres from its target, a point at
``target_height`` above the ground that follows the root across the floor (or stays where the
clip starts, for a fixed camera), and projects with a pinhole of vertical field of view ``fovy``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sma_env.checks import is_finite_number, is_number


@dataclass(frozen=True)
class Viewpoint:
    """A camera direction around the body, in degrees."""

    azimuth: float
    elevation: float = 0.0

    def __post_init__(self) -> None:
        for name in ("azimuth", "elevation"):
            if not is_number(getattr(self, name)):
                raise ValueError(f"expected a viewpoint {name} as a number of degrees, got {getattr(self, name)!r}")
        if not is_finite_number(self.azimuth):  # 10**400 too, which np.isfinite cannot take
            raise ValueError(f"expected a finite viewpoint azimuth in degrees, got {self.azimuth!r}")
        if not -90.0 <= self.elevation <= 90.0:
            raise ValueError(f"expected a viewpoint elevation in [-90, 90] degrees, got {self.elevation!r}")

    def right(self) -> np.ndarray:
        """(3,) the horizontal direction the image's right points along from this viewpoint."""
        az = np.radians(self.azimuth)
        return np.array([np.cos(az), np.sin(az), 0.0])

    def direction(self) -> np.ndarray:
        """(3,) unit vector from the target towards the camera, world frame (Z up)."""
        az, el = np.radians(self.azimuth), np.radians(self.elevation)
        return np.array([np.cos(el) * np.sin(az), -np.cos(el) * np.cos(az), np.sin(el)])


def ring_viewpoints(n: int = 32, elevation: float = 0.0) -> tuple[Viewpoint, ...]:
    """``n`` azimuths equally spaced around the body (the thesis uses 32 on the equator)."""
    if n < 1:
        raise ValueError(f"need at least one viewpoint, got n={n}")
    return tuple(Viewpoint(360.0 * k / n, elevation) for k in range(n))


def ring_and_elevation_viewpoints(n: int = 32, elevations: tuple[float, ...] = (0.0, 15.0, 30.0)):
    """Rings of ``n`` azimuths at each of several elevations."""
    return tuple(v for e in elevations for v in ring_viewpoints(n, e))


def sphere_viewpoints(n: int = 64, min_elevation: float = -30.0, max_elevation: float = 75.0):
    """``n`` viewpoints spread evenly (a Fibonacci lattice) over a band of the view sphere."""
    if n < 1:
        raise ValueError(f"need at least one viewpoint, got n={n}")
    if not -90.0 <= min_elevation < max_elevation <= 90.0:
        raise ValueError(f"need -90 <= min_elevation < max_elevation <= 90, got {min_elevation}, {max_elevation}")
    lo, hi = np.sin(np.radians([min_elevation, max_elevation]))
    k = np.arange(n) + 0.5
    heights = lo + (hi - lo) * k / n  # uniform in sin(elevation): equal areas
    golden = np.pi * (3.0 - np.sqrt(5.0))
    azimuths = np.degrees(np.mod(k * golden, 2 * np.pi))
    return tuple(Viewpoint(float(a), float(np.degrees(np.arcsin(h)))) for a, h in zip(azimuths, heights))


@dataclass(frozen=True)
class CameraConfig:
    """How the camera is placed and projects.

    Attributes:
        distance: metres from the camera to its target.
        fovy: vertical field of view, degrees.
        target_height: height of the target above the ground, as a fraction of the stature.
        follow: the target follows the root across the floor (True) or stays at the root's
            position on the first frame (False).
    """

    distance: float = 4.3
    fovy: float = 30.0
    target_height: float = 0.55
    follow: bool = True

    def __post_init__(self) -> None:
        for name in ("distance", "fovy", "target_height"):
            value = getattr(self, name)
            if not is_number(value):
                raise ValueError(f"camera {name} must be a number, got {value!r}")
        if not (is_finite_number(self.distance) and self.distance > 0):
            raise ValueError(f"camera distance must be positive metres, got {self.distance}")
        if not 0 < self.fovy < 180:
            raise ValueError(f"camera fovy must be in (0, 180) degrees, got {self.fovy}")
        if not is_finite_number(self.target_height):
            raise ValueError(f"camera target_height must be a finite fraction of the stature, got {self.target_height}")
        if not isinstance(self.follow, (bool, np.bool_)):
            raise ValueError(f"camera follow must be True or False, got {self.follow!r}")


@dataclass(frozen=True, eq=False)
class CameraPose:
    """Where a camera is and how it projects, for one frame.

    Attributes:
        position: (3,) world position.
        rotation: (3, 3) columns are the camera's right, up and backward axes in the world
            (MuJoCo's camera frame: it looks along its -Z).
        fovy: vertical field of view, degrees.
        height, width: image size in pixels.
    """

    position: np.ndarray
    rotation: np.ndarray
    fovy: float
    height: int
    width: int

    @property
    def focal(self) -> float:
        """Focal length in pixels."""
        return 0.5 * self.height / np.tan(np.radians(self.fovy) / 2)

    def project(self, points: np.ndarray) -> np.ndarray:
        """Pixel coordinates (column, row) of world points: (..., 3) -> (..., 2).

        Row 0 is the top of the image, as in the rendered arrays.
        """
        local = (np.asarray(points) - self.position) @ self.rotation
        depth = np.maximum(-local[..., 2], 1e-6)
        column = 0.5 * self.width + self.focal * local[..., 0] / depth
        row = 0.5 * self.height - self.focal * local[..., 1] / depth
        return np.stack([column, row], axis=-1)

    def bearing(self, point: np.ndarray) -> float:
        """Azimuth (radians) of the camera as seen from ``point``, in the viewpoint convention.

        From straight above or below ``point`` the direction has no azimuth (its horizontal part
        is rounding noise); there it is read from the image's right axis, as the viewpoint's
        azimuth turned the image."""
        d = self.position - np.asarray(point, dtype=np.float64)
        if np.hypot(d[0], d[1]) <= 1e-9 * np.linalg.norm(d):
            right = self.rotation[:, 0]
            return float(np.arctan2(right[1], right[0]))
        return float(np.arctan2(d[0], -d[1]))


def look_at(position: np.ndarray, target: np.ndarray, right_hint: np.ndarray | None = None) -> np.ndarray:
    """(3, 3) camera rotation (columns right, up, backward) looking from position to target.

    The image's right is horizontal, forward x Z. Looking (nearly) straight up or down that is
    undefined; there ``right_hint`` (a viewpoint's ``right()``) keeps the image turned as it is at
    lower elevations of the same azimuth, and without a hint the right is taken from forward x Y.
    """
    forward = np.asarray(target, dtype=np.float64) - np.asarray(position, dtype=np.float64)
    forward /= np.linalg.norm(forward)
    if abs(forward[2]) < 0.999:
        right = np.cross(forward, np.array([0.0, 0.0, 1.0]))
    elif right_hint is not None:
        right = np.asarray(right_hint, dtype=np.float64)
        right = right - (right @ forward) * forward
    else:
        right = np.cross(forward, np.array([0.0, 1.0, 0.0]))
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    return np.stack([right, up, -forward], axis=1)
