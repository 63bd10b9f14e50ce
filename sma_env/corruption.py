"""Seeded corruption of binary silhouettes, to test how pose estimators cope with bad segmentation.

Background subtraction is never clean. Rosales' SMA thesis and Agarwal & Triggs (2006) both ask
how an estimator degrades when its silhouettes are speckled, holed, bloated, smeared by shadows,
cut by occluders or missing. A :class:`Corruption` is a frozen value that describes such damage,
with every field 0 (off) by default. :meth:`Corruption.level` returns the named presets ``"none"``,
``"mild"``, ``"moderate"`` and ``"severe"``, or a float in [0, 1] between them.
:meth:`Corruption.from_spec` turns the env's ``corruption=`` keyword into a value.
:meth:`Corruption.apply` damages one (H, W) uint8 0/255 silhouette using a caller's
``np.random.Generator``: the same Generator state always gives the same bytes.
"""

from __future__ import annotations

import functools
import itertools
import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from types import MappingProxyType

import cv2
import numpy as np

_MAX_COUNT = 64  # holes or blobs per frame; more than this is no longer a silhouette
_MAX_RADIUS = 16  # |morphology| in pixels; enough to close or erase a 128 x 64 silhouette

# Sizes of holes and blobs: semi-axes drawn uniformly in [low, high] times the geometric mean
# sqrt(h * w) of the silhouette's bounding box (about 57 px for a 110 x 30 px walker).
_HOLE_AXES = (0.03, 0.10)
_BLOB_AXES = (0.04, 0.12)
_FEET_BAND = 0.15  # blobs at the feet are anchored in the bottom 15% of the bounding box
_FEET_CHANCE = 0.5  # chance that a blob is a shadow at the feet, not a spill on the sides

# Uniform numbers each part of ``apply`` draws. They are fixed so that the stream does not
# depend on the image.
_DRAWS_PER_HOLE = 4  # anchor, two semi-axes, angle
_DRAWS_PER_BLOB = 5  # feet-or-sides, anchor, two semi-axes, angle


@dataclass(frozen=True)
class Corruption:
    """Damage to apply to a binary silhouette, with every field 0 (off) by default.

    Attributes:
        pixel_noise: salt-and-pepper noise, the chance that any one pixel is flipped
            (0 <-> 255), in [0, 1].
        holes: number of filled elliptical holes, in [0, 64], cut out of the foreground (set to
            0). Each hole is centred on a random foreground pixel. Its semi-axes are
            3-10% of sqrt(h * w) of the silhouette's bounding box, and its angle is random.
        morphology: radius in pixels, in [-16, 16], of an elliptical structuring element of
            size (2|r| + 1) x (2|r| + 1). Values > 0 dilate (bloated segmentation), < 0
            erode (thinned limbs, lost parts).
        blobs: number of filled elliptical blobs, in [0, 64], attached to the silhouette
            (shadows or segmentation spill). Each blob is centred on an edge pixel of the
            foreground (one with a background neighbour), so it always touches the person.
            On average half of them sit in the bottom 15% of the bounding box (shadows at the
            feet). The rest sit anywhere on the edge (sides, arms, head). The semi-axes are
            4-12% of sqrt(h * w) of the bounding box.
        occluder: width of a vertical occluding bar as a fraction of the image width, in
            [0, 1] (0 = none). The bar is full height, like a pole or door frame between the
            camera and the person. It has the background colour, so it hides the person (the
            foreground under it becomes 0) and never adds foreground. Its centre column is
            uniform over the silhouette's bounding box, so the bar always crosses the person.
            The bar is at least 1 pixel wide.
        drop_rate: chance that a frame is dropped, in [0, 1]. A dropped frame is all zeros,
            with no noise, as when segmentation fails entirely.

    Example:
        >>> import numpy as np
        >>> silhouette = np.zeros((128, 64), np.uint8)
        >>> silhouette[20:110, 24:40] = 255
        >>> damaged = Corruption.level("moderate").apply(silhouette, np.random.default_rng(0))
        >>> damaged.shape, damaged.dtype, set(np.unique(damaged)) <= {0, 255}
        ((128, 64), dtype('uint8'), True)
        >>> Corruption.from_spec(None).is_identity
        True
    """

    pixel_noise: float = 0.0
    holes: int = 0
    morphology: int = 0
    blobs: int = 0
    occluder: float = 0.0
    drop_rate: float = 0.0

    def __post_init__(self) -> None:
        for name in ("pixel_noise", "occluder", "drop_rate"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real):
                raise TypeError(f"Corruption.{name} must be a real number in [0, 1]; got {value!r}")
            if not 0.0 <= value <= 1.0:  # also rejects NaN
                raise ValueError(f"Corruption.{name} must be in [0, 1]; got {value!r}")
            object.__setattr__(self, name, float(value))
        for name, low, high in (
            ("holes", 0, _MAX_COUNT),
            ("morphology", -_MAX_RADIUS, _MAX_RADIUS),
            ("blobs", 0, _MAX_COUNT),
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Integral):
                raise TypeError(f"Corruption.{name} must be a whole number in [{low}, {high}]; got {value!r}")
            if not low <= value <= high:
                raise ValueError(f"Corruption.{name} must be in [{low}, {high}]; got {value!r}")
            object.__setattr__(self, name, int(value))

    @property
    def is_identity(self) -> bool:
        """True when every field is 0, so :meth:`apply` only copies its input."""
        return all(getattr(self, field.name) == 0 for field in fields(self))

    @classmethod
    def level(cls, name_or_value: str | float) -> Corruption:
        """Returns a preset by name, or a level in [0, 1] between no corruption and ``"severe"``.

        The presets sit at these levels: ``"none"`` 0, ``"mild"`` 0.25, ``"moderate"`` 0.5
        and ``"severe"`` 1. A float between two of them blends linearly, field by field, and
        rounds the whole-number fields half away from zero. Each field grows with the level,
        so the damage does too. The values of the presets, and the damage each one does, are
        given beside ``PRESETS`` at the end of this module.

        Args:
            name_or_value: a preset name (case-insensitive), or a float in [0, 1].

        Returns:
            The corruption at that level.

        Raises:
            ValueError: for an unknown name or a number outside [0, 1].
            TypeError: for anything that is neither a string nor a real number.

        Example:
            >>> Corruption.level(0.25) == Corruption.level("mild")
            True
        """
        if isinstance(name_or_value, str):
            key = name_or_value.strip().lower()
            if key not in PRESETS:
                raise ValueError(
                    f"unknown corruption level {name_or_value!r}; expected one of {sorted(PRESETS)}"
                    " or a float in [0, 1]"
                )
            return PRESETS[key]
        if isinstance(name_or_value, bool) or not isinstance(name_or_value, numbers.Real):
            raise TypeError(
                f"a corruption level is a preset name {sorted(PRESETS)} or a float in [0, 1];"
                f" got {type(name_or_value).__name__} {name_or_value!r}"
            )
        try:
            value = float(name_or_value)  # any numbers.Real: a Fraction too
        except OverflowError:  # 10**400
            value = math.nan
        if not 0.0 <= value <= 1.0:
            raise ValueError(f"a corruption level must be in [0, 1]; got {name_or_value!r}")
        for (low_name, low), (high_name, high) in itertools.pairwise(_LEVELS):
            if value <= high:
                return _blend(PRESETS[low_name], PRESETS[high_name], (value - low) / (high - low))
        raise AssertionError("unreachable: the levels cover [0, 1]")

    @classmethod
    def from_spec(cls, spec: Corruption | str | float | Mapping[str, object] | None) -> Corruption:
        """Turns the env's ``corruption=`` keyword into a :class:`Corruption`.

        Args:
            spec: one of the following.

                * ``None``: no corruption.
                * A :class:`Corruption`: returned unchanged.
                * A preset name or a float in [0, 1]: see :meth:`level`.
                * A mapping of field values, such as ``{"holes": 2, "pixel_noise": 0.01}``. It
                  may hold a ``"level"`` key, and its other keys then override that preset.

        Returns:
            The corruption the spec describes.

        Raises:
            TypeError: for a spec of any other type.
            ValueError: for an unknown key, a bad level or a field out of range.

        Example:
            >>> Corruption.from_spec({"level": "mild", "drop_rate": 0.1}).drop_rate
            0.1
        """
        if spec is None:
            return cls()
        if isinstance(spec, Corruption):
            return spec
        if isinstance(spec, str) or (isinstance(spec, numbers.Real) and not isinstance(spec, bool)):
            return cls.level(spec)
        if isinstance(spec, Mapping):
            names = {field.name for field in fields(cls)}
            unknown = sorted(str(key) for key in spec if key not in names and key != "level")
            if unknown:
                raise ValueError(
                    f"unknown corruption field(s) {unknown}; expected keys from {sorted(names)} or 'level'"
                )
            overrides = {key: value for key, value in spec.items() if key != "level"}
            base = cls.level(spec["level"]) if "level" in spec else cls()
            return replace(base, **overrides)
        raise TypeError(
            "corruption must be None, a Corruption, a preset name "
            f"{sorted(PRESETS)}, a float in [0, 1] or a dict of fields; got {type(spec).__name__} {spec!r}"
        )

    def apply(self, silhouette: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """Returns a damaged copy of a silhouette.

        The steps run in this order, each one on the result of the one before:

        1. drop
        2. morphology
        3. blobs
        4. holes, which can also cut into blobs
        5. occluder
        6. pixel noise, which can also fall on the bar

        Before doing any work, the method draws every random number it needs. One
        ``rng.random`` call gives the float64 uniforms in step order: 1 if ``drop_rate > 0``,
        5 per blob, 4 per hole, and 1 if ``occluder > 0``. A second call gives (H, W) float32
        uniforms if ``pixel_noise > 0``. That count depends only
        on the fields and the image shape, never on the pixels or on whether the frame was
        dropped, so a frame's damage never shifts the stream for the frames after it. When
        there is no foreground (an empty or fully eroded silhouette), holes, blobs and the
        occluder do nothing, but pixel noise still applies.

        Args:
            silhouette: (H, W) uint8 with values 0 (background) and 255 (person). It is not
                changed.
            rng: the Generator to draw from. It advances as described above.

        Returns:
            (H, W) uint8, a new array with values 0 and 255 only.

        Raises:
            ValueError: if the silhouette is not a non-empty 2-D uint8 array of 0s and 255s.
            TypeError: if ``rng`` is not a ``np.random.Generator``.

        Example:
            >>> import numpy as np
            >>> silhouette = np.full((4, 4), 255, np.uint8)
            >>> Corruption(drop_rate=1.0).apply(silhouette, np.random.default_rng(0)).max()
            np.uint8(0)
        """
        mask = _checked_silhouette(silhouette)
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng must be a np.random.Generator (for example np.random.default_rng(seed)); got {rng!r}")
        n_drop, n_bar = int(self.drop_rate > 0), int(self.occluder > 0)
        n_holes, n_blobs = _DRAWS_PER_HOLE * self.holes, _DRAWS_PER_BLOB * self.blobs
        uniforms = rng.random(n_drop + n_holes + n_blobs + n_bar)
        dropped = bool(n_drop) and uniforms[0] < self.drop_rate
        blob_draws = uniforms[n_drop : n_drop + n_blobs].reshape(self.blobs, _DRAWS_PER_BLOB)
        hole_draws = uniforms[n_drop + n_blobs : n_drop + n_blobs + n_holes]
        hole_draws = hole_draws.reshape(self.holes, _DRAWS_PER_HOLE)
        flips = None
        if self.pixel_noise > 0:
            flips = rng.random(mask.shape, dtype=np.float32) < np.float32(self.pixel_noise)
        if dropped:
            return np.zeros_like(mask)

        if self.morphology:
            operation = cv2.dilate if self.morphology > 0 else cv2.erode
            mask = operation(mask, _ellipse_kernel(abs(self.morphology)))
        if self.blobs:
            _add_blobs(mask, blob_draws.tolist())
        if self.holes:
            _cut_holes(mask, hole_draws.tolist())
        if self.occluder > 0:
            _occlude(mask, self.occluder, float(uniforms[-1]))
        if flips is not None:
            mask ^= flips.view(np.uint8) * np.uint8(255)
        return mask


def _blend(low: Corruption, high: Corruption, fraction: float) -> Corruption:
    """Returns the corruption ``fraction`` (in [0, 1]) of the way from ``low`` to ``high``."""
    values = {}
    for field in fields(Corruption):
        a, b = getattr(low, field.name), getattr(high, field.name)
        mixed = a * (1.0 - fraction) + b * fraction  # exact at both ends
        if isinstance(a, int):
            values[field.name] = int(math.copysign(math.floor(abs(mixed) + 0.5), mixed))
        else:
            values[field.name] = min(max(round(mixed, 12), 0.0), 1.0)  # no 0.006500000000000001
    return Corruption(**values)


def _checked_silhouette(silhouette: np.ndarray) -> np.ndarray:
    """Checks a silhouette and returns it as a new C-contiguous (H, W) uint8 array."""
    array = np.asarray(silhouette)
    if array.ndim != 2 or array.dtype != np.uint8 or array.size == 0:
        raise ValueError(
            "silhouette must be a non-empty 2-D uint8 array (H, W) of 0s and 255s; got "
            f"shape {array.shape}, dtype {array.dtype}. Convert a boolean mask with "
            "mask.astype(np.uint8) * 255"
        )
    bad = (array != 0) & (array != 255)
    if bad.any():
        raise ValueError(
            "silhouette values must be only 0 (background) and 255 (person); found "
            f"{np.unique(array[bad])[:5].tolist()} at {int(bad.sum())} pixel(s). "
            "Threshold it first, e.g. np.where(s > 127, 255, 0).astype(np.uint8)"
        )
    return np.array(array, order="C", copy=True)


@functools.lru_cache(maxsize=2 * _MAX_RADIUS)
def _ellipse_kernel(radius: int) -> np.ndarray:
    """(2r + 1, 2r + 1) uint8 elliptical structuring element."""
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))


_CROSS = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))


def _bounding_box(mask: np.ndarray) -> tuple[int, int, int, int] | None:
    """(top, bottom, left, right) inclusive rows and columns of the foreground, or None if empty."""
    rows = np.flatnonzero(mask.any(axis=1))
    if rows.size == 0:
        return None
    cols = np.flatnonzero(mask.any(axis=0))
    return int(rows[0]), int(rows[-1]), int(cols[0]), int(cols[-1])


def _box_scale(box: tuple[int, int, int, int]) -> float:
    """Geometric mean side sqrt(h * w) of a bounding box, in pixels."""
    top, bottom, left, right = box
    return math.sqrt((bottom - top + 1) * (right - left + 1))


def _pick(candidates: np.ndarray, u: float) -> int:
    """The candidate at uniform position ``u`` in [0, 1)."""
    return int(candidates[min(int(u * candidates.size), candidates.size - 1)])


def _fill_ellipse(
    mask: np.ndarray,
    anchor: int,
    draws: tuple[float, float, float],
    scale: float,
    axes: tuple[float, float],
    colour: int,
) -> None:
    """Fills an ellipse centred on flat pixel index ``anchor``, in place.

    Its semi-axes are ``scale`` times numbers in the range ``axes``, chosen by the first two draws. Its
    angle is 180 degrees times the third draw.
    """
    row, col = divmod(anchor, mask.shape[1])
    low, high = axes
    semi_axes = tuple(max(1, round(scale * (low + (high - low) * u))) for u in draws[:2])
    cv2.ellipse(mask, (col, row), semi_axes, 180.0 * draws[2], 0.0, 360.0, colour, thickness=-1)


def _add_blobs(mask: np.ndarray, draws: list[list[float]]) -> None:
    """Adds elliptical blobs centred on edge pixels of the foreground, in place."""
    box = _bounding_box(mask)
    if box is None:
        return
    scale = _box_scale(box)
    # The edge is found once, before any blob is drawn, so blobs never anchor on other blobs.
    edge = np.flatnonzero(mask & ~cv2.erode(mask, _CROSS))
    if edge.size == 0:  # the foreground fills the image: there is no background to spill into
        return
    top, bottom = box[0], box[1]
    feet = edge[edge // mask.shape[1] >= bottom - _FEET_BAND * (bottom - top + 1)]
    for u_feet, u_anchor, *shape in draws:
        anchors = feet if u_feet < _FEET_CHANCE and feet.size else edge
        _fill_ellipse(mask, _pick(anchors, u_anchor), tuple(shape), scale, _BLOB_AXES, 255)


def _cut_holes(mask: np.ndarray, draws: list[list[float]]) -> None:
    """Cuts elliptical holes centred on foreground pixels, in place."""
    box = _bounding_box(mask)
    if box is None:
        return
    scale = _box_scale(box)
    # Anchors come from the foreground before any hole is cut, so holes may overlap.
    foreground = np.flatnonzero(mask)
    for u_anchor, *shape in draws:
        _fill_ellipse(mask, _pick(foreground, u_anchor), tuple(shape), scale, _HOLE_AXES, 0)


def _occlude(mask: np.ndarray, fraction: float, u: float) -> None:
    """Erases the foreground under a full-height vertical bar ``fraction`` of the width wide, in place."""
    box = _bounding_box(mask)
    if box is None:
        return
    left, right = box[2], box[3]
    centre = left + min(int(u * (right - left + 1)), right - left)
    bar = max(1, round(fraction * mask.shape[1]))
    start = max(0, centre - bar // 2)
    mask[:, start : centre - bar // 2 + bar] = 0


# Levels of the presets on the scale ``Corruption.level`` takes as a float.
_LEVELS: tuple[tuple[str, float], ...] = (("none", 0.0), ("mild", 0.25), ("moderate", 0.5), ("severe", 1.0))

# The named presets. Each field grows from one preset to the next. On a 128 x 64 synthetic walker
# of about 1,700 foreground pixels, the mean IoU with the clean silhouette is about 0.88 for mild,
# 0.75 for moderate (the tests hold it to [0.65, 0.85]: still clearly a person) and 0.49 for
# severe. The moderate preset leaves out morphology on purpose: a 1-pixel dilation alone costs
# about 0.18 IoU on 4-6 pixel limbs.
PRESETS: Mapping[str, Corruption] = MappingProxyType(
    {
        "none": Corruption(),
        "mild": Corruption(pixel_noise=0.003, holes=1, morphology=0, blobs=1, occluder=0.03, drop_rate=0.01),
        "moderate": Corruption(pixel_noise=0.01, holes=2, morphology=0, blobs=2, occluder=0.06, drop_rate=0.02),
        "severe": Corruption(pixel_noise=0.03, holes=4, morphology=1, blobs=4, occluder=0.12, drop_rate=0.05),
    }
)
