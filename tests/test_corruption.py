"""Tests for sma_env.corruption: each kind of damage does what it says, seeded and validated."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from sma_env.corruption import PRESETS, Corruption

HEIGHT, WIDTH = 128, 64


def _person() -> np.ndarray:
    """(128, 64) uint8 0/255 stick walker (head, neck, torso, arms, legs) in one connected piece."""
    silhouette = np.zeros((HEIGHT, WIDTH), np.uint8)
    cv2.circle(silhouette, (32, 16), 7, 255, -1)
    cv2.line(silhouette, (32, 20), (32, 30), 255, 4)
    cv2.ellipse(silhouette, (32, 46), (8, 20), 0, 0, 360, 255, -1)
    cv2.line(silhouette, (27, 32), (18, 58), 255, 4)
    cv2.line(silhouette, (37, 32), (44, 57), 255, 4)
    cv2.line(silhouette, (29, 62), (23, 118), 255, 6)
    cv2.line(silhouette, (35, 62), (40, 118), 255, 6)
    return silhouette


PERSON = _person()
PERSON.setflags(write=False)
AREA = int(np.count_nonzero(PERSON))


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    union = np.count_nonzero((a > 0) | (b > 0))
    return 1.0 if union == 0 else np.count_nonzero((a > 0) & (b > 0)) / union


def _mean_iou(corruption: Corruption, n_frames: int = 200, seed: int = 0) -> float:
    rng = np.random.default_rng(seed)
    return float(np.mean([_iou(PERSON, corruption.apply(PERSON, rng)) for _ in range(n_frames)]))


SINGLE_FIELDS = {
    "pixel_noise": Corruption(pixel_noise=0.05),
    "holes": Corruption(holes=3),
    "dilate": Corruption(morphology=2),
    "erode": Corruption(morphology=-1),
    "blobs": Corruption(blobs=3),
    "occluder": Corruption(occluder=0.1),
    "drop_rate": Corruption(drop_rate=0.5),
}
ALL = {**SINGLE_FIELDS, **{f"preset-{name}": preset for name, preset in PRESETS.items()}}


def test_synthetic_person_is_one_piece() -> None:
    n_labels, _ = cv2.connectedComponents(PERSON, connectivity=8)
    assert n_labels == 2  # background + one person: the blob test relies on it


# --- output contract ----------------------------------------------------------------------------------


@pytest.mark.parametrize("corruption", ALL.values(), ids=ALL.keys())
def test_output_is_new_uint8_binary_image_of_same_shape(corruption: Corruption) -> None:
    before = PERSON.copy()
    rng = np.random.default_rng(1)
    for _ in range(20):
        damaged = corruption.apply(PERSON, rng)
        assert damaged.shape == (HEIGHT, WIDTH)
        assert damaged.dtype == np.uint8
        assert set(np.unique(damaged).tolist()) <= {0, 255}
        assert not np.shares_memory(damaged, PERSON)
    np.testing.assert_array_equal(PERSON, before)


@pytest.mark.parametrize("corruption", ALL.values(), ids=ALL.keys())
def test_same_seed_gives_identical_bytes(corruption: Corruption) -> None:
    first = [corruption.apply(PERSON, np.random.default_rng(7)).tobytes() for _ in range(2)]
    assert first[0] == first[1]
    stream_a, stream_b = np.random.default_rng(3), np.random.default_rng(3)
    for _ in range(10):
        assert corruption.apply(PERSON, stream_a).tobytes() == corruption.apply(PERSON, stream_b).tobytes()


@pytest.mark.parametrize(
    "corruption",
    [preset for name, preset in PRESETS.items() if name != "none"],
    ids=[name for name in PRESETS if name != "none"],
)
def test_different_seeds_differ(corruption: Corruption) -> None:
    outputs = {corruption.apply(PERSON, np.random.default_rng(seed)).tobytes() for seed in range(10)}
    assert len(outputs) > 1


@pytest.mark.parametrize("corruption", ALL.values(), ids=ALL.keys())
def test_number_of_draws_does_not_depend_on_content(corruption: Corruption) -> None:
    images = [PERSON, np.zeros_like(PERSON), np.full_like(PERSON, 255)]
    states = []
    for image in images:
        rng = np.random.default_rng(11)
        corruption.apply(image, rng)
        states.append(rng.bit_generator.state)
    assert states[0] == states[1] == states[2]


def test_identity_copies_and_draws_nothing() -> None:
    identity = Corruption()
    assert identity.is_identity
    rng = np.random.default_rng(0)
    state = rng.bit_generator.state
    damaged = identity.apply(PERSON, rng)
    np.testing.assert_array_equal(damaged, PERSON)
    assert damaged is not PERSON
    assert damaged.flags.writeable
    assert rng.bit_generator.state == state


@pytest.mark.parametrize("corruption", SINGLE_FIELDS.values(), ids=SINGLE_FIELDS.keys())
def test_any_nonzero_field_is_not_identity(corruption: Corruption) -> None:
    assert not corruption.is_identity


def test_accepts_non_contiguous_input() -> None:
    wide = np.zeros((HEIGHT, 2 * WIDTH), np.uint8)
    wide[:, ::2] = PERSON
    view = wide[:, ::2]
    rng_a, rng_b = np.random.default_rng(5), np.random.default_rng(5)
    preset = PRESETS["severe"]
    np.testing.assert_array_equal(preset.apply(view, rng_a), preset.apply(PERSON, rng_b))


# --- each kind of damage ------------------------------------------------------------------------------


def test_dilation_grows_and_keeps_the_silhouette() -> None:
    damaged = Corruption(morphology=2).apply(PERSON, np.random.default_rng(0))
    assert np.all(damaged[PERSON > 0] == 255)
    assert np.count_nonzero(damaged) > AREA
    np.testing.assert_array_equal(damaged, cv2.dilate(PERSON, np.ones((3, 3), np.uint8), iterations=2) & damaged)


def test_erosion_shrinks_within_the_silhouette() -> None:
    damaged = Corruption(morphology=-1).apply(PERSON, np.random.default_rng(0))
    assert np.all(PERSON[damaged > 0] == 255)
    assert 0 < np.count_nonzero(damaged) < AREA
    # by one pixel, no more: what a 3 x 3 square (wider than the radius-1 ellipse) keeps is kept
    assert np.all(damaged[cv2.erode(PERSON, np.ones((3, 3), np.uint8)) > 0] == 255)


def test_larger_radius_does_more() -> None:
    areas = [np.count_nonzero(Corruption(morphology=r).apply(PERSON, np.random.default_rng(0))) for r in range(-2, 3)]
    assert areas == sorted(areas)
    assert len(set(areas)) == 5


def test_holes_remove_only_foreground() -> None:
    rng = np.random.default_rng(2)
    for _ in range(50):
        damaged = Corruption(holes=2).apply(PERSON, rng)
        assert np.all(PERSON[damaged > 0] == 255)  # nothing added
        assert np.count_nonzero(damaged) < AREA  # a hole always takes at least its centre


def test_blobs_add_pixels_attached_to_the_silhouette() -> None:
    rng = np.random.default_rng(3)
    bottom = np.flatnonzero(PERSON.any(axis=1))[-1]
    reached_feet = False
    for _ in range(50):
        damaged = Corruption(blobs=2).apply(PERSON, rng)
        assert np.all(damaged[PERSON > 0] == 255)  # nothing removed
        added = (damaged > 0) & (PERSON == 0)
        assert added.any()
        n_labels, _ = cv2.connectedComponents(damaged, connectivity=8)
        assert n_labels == 2  # still one piece: every blob touches the person
        reached_feet |= bool(added[bottom - 10 :].any())
    assert reached_feet  # some blobs are shadows at the feet


def test_occluder_erases_one_vertical_bar() -> None:
    fraction = 0.1
    bar = round(fraction * WIDTH)
    rng = np.random.default_rng(4)
    person = np.flatnonzero(PERSON.any(axis=0))  # one run of columns: the walker is one piece
    inside = 0
    for _ in range(30):
        damaged = Corruption(occluder=fraction).apply(PERSON, rng)
        assert np.all(PERSON[damaged > 0] == 255)  # the occluder only hides
        removed_columns = np.flatnonzero(((PERSON > 0) & (damaged == 0)).any(axis=0))
        assert removed_columns.size > 0  # the bar always crosses the person
        first, last = removed_columns[0], removed_columns[-1]
        assert last - first + 1 <= bar
        if person[0] < first and last < person[-1]:  # the whole bar on the person: its full width
            assert last - first + 1 == bar
            inside += 1
        assert not damaged[:, first : last + 1].any()  # the bar is full height
        outside = np.ones(WIDTH, bool)
        outside[first : last + 1] = False
        np.testing.assert_array_equal(damaged[:, outside], PERSON[:, outside])
    assert inside >= 10


def test_full_width_occluder_hides_everything() -> None:
    assert not Corruption(occluder=1.0).apply(PERSON, np.random.default_rng(0)).any()


def test_drop_rate_one_always_drops_even_with_noise() -> None:
    corruption = Corruption(drop_rate=1.0, pixel_noise=0.5, blobs=3)
    rng = np.random.default_rng(5)
    for _ in range(20):
        assert not corruption.apply(PERSON, rng).any()


def test_drop_rate_zero_never_drops() -> None:
    rng = np.random.default_rng(6)
    corruption = Corruption(holes=1, drop_rate=0.0)
    assert all(corruption.apply(PERSON, rng).any() for _ in range(200))


def test_drop_rate_half_drops_about_half() -> None:
    rng = np.random.default_rng(7)
    corruption = Corruption(drop_rate=0.5)
    dropped = sum(not corruption.apply(PERSON, rng).any() for _ in range(400))
    assert 160 < dropped < 240  # 400 * 0.5 +- 4 sigma (sigma = 10)


@pytest.mark.parametrize("probability", [0.01, 0.1, 0.3])
def test_pixel_noise_flips_about_p_of_the_pixels(probability: float) -> None:
    rng = np.random.default_rng(8)
    n_pixels = HEIGHT * WIDTH
    sigma = np.sqrt(n_pixels * probability * (1 - probability))
    for _ in range(5):
        flipped = np.count_nonzero(Corruption(pixel_noise=probability).apply(PERSON, rng) != PERSON)
        assert abs(flipped - probability * n_pixels) < 5 * sigma


def test_pixel_noise_one_inverts() -> None:
    np.testing.assert_array_equal(Corruption(pixel_noise=1.0).apply(PERSON, np.random.default_rng(0)), 255 - PERSON)


# --- degenerate silhouettes ---------------------------------------------------------------------------


@pytest.mark.parametrize("corruption", ALL.values(), ids=ALL.keys())
@pytest.mark.parametrize("fill", [0, 255], ids=["empty", "full"])
def test_empty_and_full_silhouettes_do_not_crash(corruption: Corruption, fill: int) -> None:
    image = np.full((HEIGHT, WIDTH), fill, np.uint8)
    damaged = corruption.apply(image, np.random.default_rng(9))
    assert damaged.shape == image.shape
    assert set(np.unique(damaged).tolist()) <= {0, 255}


def test_empty_silhouette_still_gets_noise_and_nothing_else() -> None:
    empty = np.zeros((HEIGHT, WIDTH), np.uint8)
    rng = np.random.default_rng(10)
    assert not Corruption(holes=3, blobs=3, occluder=0.2, morphology=3).apply(empty, rng).any()
    assert Corruption(holes=3, blobs=3, pixel_noise=0.05).apply(empty, rng).any()


def test_tiny_image() -> None:
    dot = np.array([[255]], np.uint8)
    damaged = PRESETS["severe"].apply(dot, np.random.default_rng(0))
    assert damaged.shape == (1, 1)


# --- levels and specs ---------------------------------------------------------------------------------


def test_presets_are_monotone_in_damage_and_moderate_stays_recognisable() -> None:
    ious = {name: _mean_iou(Corruption.level(name)) for name in ("none", "mild", "moderate", "severe")}
    assert ious["none"] == 1.0
    assert ious["none"] > ious["mild"] > ious["moderate"] > ious["severe"]
    assert 0.65 <= ious["moderate"] <= 0.85  # the range documented beside PRESETS
    assert ious["severe"] > 0.3  # severe is hard, not blank


def test_float_levels_hit_the_presets_and_grow_field_by_field() -> None:
    assert Corruption.level(0) == PRESETS["none"]
    assert Corruption.level(0.25) == PRESETS["mild"]
    assert Corruption.level(0.5) == PRESETS["moderate"]
    assert Corruption.level(1.0) == PRESETS["severe"]
    grid = [Corruption.level(float(t)) for t in np.linspace(0.0, 1.0, 41)]
    for field in dataclasses.fields(Corruption):
        values = [abs(getattr(corruption, field.name)) for corruption in grid]
        assert values == sorted(values), field.name


def test_float_levels_damage_grows() -> None:
    ious = [_mean_iou(Corruption.level(t), n_frames=100) for t in (0.0, 0.3, 0.6, 0.9)]
    assert ious == sorted(ious, reverse=True)


def test_level_names_are_case_insensitive() -> None:
    assert Corruption.level(" Moderate ") == PRESETS["moderate"]


def test_from_spec_accepts_each_form() -> None:
    custom = Corruption(holes=2)
    assert Corruption.from_spec(None) == Corruption()
    assert Corruption.from_spec(None).is_identity
    assert Corruption.from_spec(custom) is custom
    assert Corruption.from_spec("severe") == PRESETS["severe"]
    assert Corruption.from_spec(0.5) == PRESETS["moderate"]
    assert Corruption.from_spec(1) == PRESETS["severe"]
    assert Corruption.from_spec({"holes": 2, "pixel_noise": 0.01}) == Corruption(holes=2, pixel_noise=0.01)
    assert Corruption.from_spec({"level": "mild", "drop_rate": 0.1}) == dataclasses.replace(
        PRESETS["mild"], drop_rate=0.1
    )


def test_fields_are_normalised_and_frozen() -> None:
    corruption = Corruption(pixel_noise=np.float32(0.5), holes=np.int64(3), morphology=np.int8(-2), occluder=1)
    assert type(corruption.pixel_noise) is float
    assert type(corruption.occluder) is float
    assert type(corruption.holes) is int
    assert corruption.morphology == -2
    with pytest.raises(dataclasses.FrozenInstanceError):
        corruption.holes = 4  # type: ignore[misc]


# --- errors -------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("pixel_noise", -0.1, r"Corruption\.pixel_noise must be in \[0, 1\]; got -0\.1"),
        ("pixel_noise", 1.5, r"Corruption\.pixel_noise must be in \[0, 1\]; got 1\.5"),
        ("pixel_noise", float("nan"), r"Corruption\.pixel_noise must be in \[0, 1\]; got nan"),
        ("occluder", 2.0, r"Corruption\.occluder must be in \[0, 1\]; got 2\.0"),
        ("drop_rate", -1, r"Corruption\.drop_rate must be in \[0, 1\]; got -1"),
        ("holes", -1, r"Corruption\.holes must be in \[0, 64\]; got -1"),
        ("holes", 65, r"Corruption\.holes must be in \[0, 64\]; got 65"),
        ("blobs", -2, r"Corruption\.blobs must be in \[0, 64\]; got -2"),
        ("morphology", 17, r"Corruption\.morphology must be in \[-16, 16\]; got 17"),
        ("morphology", -17, r"Corruption\.morphology must be in \[-16, 16\]; got -17"),
    ],
)
def test_field_out_of_range(field: str, value: float, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        Corruption(**{field: value})


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("holes", 2.0, r"Corruption\.holes must be a whole number in \[0, 64\]; got 2\.0"),
        ("morphology", True, r"Corruption\.morphology must be a whole number in \[-16, 16\]; got True"),
        ("blobs", "3", r"Corruption\.blobs must be a whole number in \[0, 64\]; got '3'"),
        ("pixel_noise", "0.1", r"Corruption\.pixel_noise must be a real number in \[0, 1\]; got '0\.1'"),
        ("drop_rate", False, r"Corruption\.drop_rate must be a real number in \[0, 1\]; got False"),
    ],
)
def test_field_of_wrong_type(field: str, value: object, message: str) -> None:
    with pytest.raises(TypeError, match=message):
        Corruption(**{field: value})


@pytest.mark.parametrize(
    ("silhouette", "message"),
    [
        (np.zeros((4, 4, 3), np.uint8), r"2-D uint8 array \(H, W\) of 0s and 255s; got shape \(4, 4, 3\)"),
        (np.zeros(16, np.uint8), r"2-D uint8 array .*got shape \(16,\)"),
        (np.zeros((4, 4), bool), r"2-D uint8 array .*dtype bool.*mask\.astype\(np\.uint8\) \* 255"),
        (np.zeros((4, 4), np.float32), r"2-D uint8 array .*dtype float32"),
        (np.zeros((0, 4), np.uint8), r"non-empty 2-D uint8 array .*got shape \(0, 4\)"),
        (
            np.array([[0, 1], [255, 128]], np.uint8),
            r"only 0 \(background\) and 255 \(person\); found \[1, 128\]",
        ),
    ],
    ids=["3-d", "1-d", "bool", "float", "zero-size", "grey-values"],
)
def test_bad_silhouette(silhouette: np.ndarray, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        PRESETS["mild"].apply(silhouette, np.random.default_rng(0))


@pytest.mark.parametrize("rng", [0, None, np.random.PCG64(0)], ids=["int", "None", "bit-generator"])
def test_rng_must_be_a_generator(rng: object) -> None:
    with pytest.raises(TypeError, match=r"rng must be a np\.random\.Generator .*default_rng\(seed\)"):
        PRESETS["mild"].apply(PERSON, rng)  # type: ignore[arg-type]


def test_unknown_level_name_lists_the_names() -> None:
    with pytest.raises(
        ValueError,
        match=r"unknown corruption level 'extreme'; expected one of \['mild', 'moderate', 'none', 'severe'\]",
    ):
        Corruption.level("extreme")


@pytest.mark.parametrize("value", [-0.01, 1.01, float("nan"), float("inf")])
def test_level_out_of_range(value: float) -> None:
    with pytest.raises(ValueError, match=r"a corruption level must be in \[0, 1\]; got"):
        Corruption.level(value)


@pytest.mark.parametrize("value", [True, [0.5], None], ids=["bool", "list", "None"])
def test_level_of_wrong_type(value: object) -> None:
    with pytest.raises(TypeError, match=r"a corruption level is a preset name .* or a float in \[0, 1\]; got"):
        Corruption.level(value)  # type: ignore[arg-type]


@pytest.mark.parametrize("spec", [[0.5], (1, 2), True, b"mild"], ids=["list", "tuple", "bool", "bytes"])
def test_from_spec_of_wrong_type(spec: object) -> None:
    with pytest.raises(TypeError, match=r"corruption must be None, a Corruption, a preset name .* dict of fields"):
        Corruption.from_spec(spec)  # type: ignore[arg-type]


def test_from_spec_unknown_key() -> None:
    with pytest.raises(ValueError, match=r"unknown corruption field\(s\) \['hole', 'noise'\]; expected keys from"):
        Corruption.from_spec({"hole": 1, "noise": 0.1})


def test_from_spec_bad_values_come_through() -> None:
    with pytest.raises(ValueError, match=r"unknown corruption level 'wild'"):
        Corruption.from_spec("wild")
    with pytest.raises(ValueError, match=r"Corruption\.holes must be in \[0, 64\]; got -3"):
        Corruption.from_spec({"level": "mild", "holes": -3})
