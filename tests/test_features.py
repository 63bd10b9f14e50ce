"""Silhouette features: invariances, oracles, determinism, errors, and the stored codebook."""

import warnings

import cv2
import numpy as np
import pytest

import sma_env
from sma_model.features import (
    ALT_MOMENT_ORDERS,
    HU_LOG_FLOOR,
    ShapeContextHistogram,
    UndescribableSilhouette,
    alt_moments,
    hu_moments,
    sample_edge_points,
    shape_contexts,
)


def stick_person(shape=(128, 64), origin=(32, 20), arm_raise=0):
    """An asymmetric stick figure (head, trunk, legs apart, arms at different heights)."""
    silhouette = np.zeros(shape, np.uint8)
    x, y = origin
    cv2.circle(silhouette, (x, y + 8), 7, 255, -1)
    cv2.line(silhouette, (x, y + 15), (x, y + 55), 255, 7)
    cv2.line(silhouette, (x, y + 55), (x - 10, y + 95), 255, 5)
    cv2.line(silhouette, (x, y + 55), (x + 8, y + 95), 255, 5)
    cv2.line(silhouette, (x, y + 22), (x - 14, y + 45 - arm_raise), 255, 5)
    cv2.line(silhouette, (x, y + 22), (x + 16, y + 35 - arm_raise), 255, 5)
    return silhouette


def place(silhouette, shape, row, col):
    """The silhouette pasted into an empty frame of ``shape`` at (row, col)."""
    frame = np.zeros(shape, np.uint8)
    frame[row : row + silhouette.shape[0], col : col + silhouette.shape[1]] = silhouette
    return frame


def upscale_2x(silhouette):
    """Nearest-neighbour 2x: every pixel becomes a 2 x 2 block, an exactly similar shape."""
    return silhouette.repeat(2, axis=0).repeat(2, axis=1)


@pytest.fixture(scope="module")
def walk():
    """Real silhouettes: the built-in walk, frames 0, 10, 20 from view 0, and a training set."""
    env = sma_env.SilhouettePoseEnv(clips=["walk"], viewpoints=8)
    poses = env.render_frames(0, 0, [0, 10, 20])["silhouettes"]
    training = np.concatenate([env.render_frames(0, view, np.arange(0, 60, 5))["silhouettes"] for view in (0, 2, 5)])
    env.close()
    return poses, training


@pytest.fixture(scope="module")
def codebook(walk):
    _, training = walk
    return ShapeContextHistogram(max_fit_contexts=8_000, rng=0).fit(training)


def small_model(rng):
    return ShapeContextHistogram(n_points=100, n_centres=10, n_neighbours=3, max_fit_contexts=500, rng=rng)


# -- Hu moments -------------------------------------------------------------------------------------


def test_hu_matches_its_definition():
    silhouette = stick_person()
    rows, cols = np.nonzero(silhouette)
    mu20, mu02 = np.var(cols) * len(cols), np.var(rows) * len(rows)
    hu1 = (mu20 + mu02) / len(cols) ** 2  # eta20 + eta02, eta_pq = mu_pq / m00^(1 + (p + q) / 2)
    features = hu_moments(silhouette)
    assert features.shape == (1, 7) and features.dtype == np.float64
    np.testing.assert_allclose(features[0, 0], -np.log10(hu1), rtol=1e-12)


def test_hu_log_scale_keeps_sign_and_maps_zero_to_the_floor():
    # a centred axis-aligned rectangle: odd central moments vanish, so h_3..h_7 are (nearly) 0
    rectangle = cv2.rectangle(np.zeros((128, 64), np.uint8), (12, 20), (51, 107), 255, -1)
    features = hu_moments(rectangle)[0]
    assert np.isfinite(features).all()
    assert np.all(np.abs(features) <= -np.log10(HU_LOG_FLOOR))
    # the stick person's h_7 is negative here; mirroring flips its sign and keeps its size
    person = hu_moments(stick_person())[0]
    mirrored = hu_moments(stick_person()[:, ::-1])[0]
    assert person[6] < 0 < mirrored[6]
    np.testing.assert_allclose(mirrored[:6], person[:6], atol=1e-9)
    np.testing.assert_allclose(mirrored[6], -person[6], atol=1e-9)


@pytest.mark.parametrize("feature", [hu_moments, alt_moments], ids=["hu", "alt"])
def test_moments_are_translation_invariant(feature, walk):
    # pixel shifts move every foreground pixel by whole pixels: equal up to rounding
    for silhouette in [stick_person(), walk[0][0]]:
        here = feature(place(silhouette, (160, 96), 0, 0))
        there = feature(place(silhouette, (160, 96), 27, 31))
        np.testing.assert_allclose(there, here, atol=1e-9)


@pytest.mark.parametrize("feature", [hu_moments, alt_moments], ids=["hu", "alt"])
def test_moments_are_nearly_scale_invariant(feature, walk):
    # A 2x2 block adds variance 1/4 pixel^2 per axis to each pixel's 2x spread (4 sigma^2), with
    # sigma >= 10 pixels on these shapes: a relative change below 1e-3 in the second moments; the
    # log scale and standardised moments keep the change below 0.01 absolute.
    for silhouette in [stick_person(), walk[0][0]]:
        small = feature(place(silhouette, (256, 128), 0, 0))
        large = feature(upscale_2x(silhouette))
        np.testing.assert_allclose(large, small, atol=0.01)
    # anisotropic stretching changes Hu moments but not Alt moments (each axis is standardised)
    silhouette = stick_person()
    stretched = silhouette.repeat(2, axis=1)
    if feature is alt_moments:
        np.testing.assert_allclose(feature(stretched), feature(silhouette), atol=0.01)
    else:
        assert np.abs(feature(stretched) - feature(silhouette)).max() > 0.1


def test_hu_is_rotation_invariant(walk):
    # np.rot90 maps pixels onto pixels, so the invariants agree to rounding error
    for silhouette in [stick_person(), *walk[0]]:
        for turns in (1, 2, 3):
            np.testing.assert_allclose(hu_moments(np.rot90(silhouette, turns)), hu_moments(silhouette), atol=1e-8)


# -- Alt moments ------------------------------------------------------------------------------------


def test_alt_moments_of_a_rectangle():
    rectangle = cv2.rectangle(np.zeros((128, 64), np.uint8), (10, 20), (40, 100), 255, -1)
    features = dict(zip(ALT_MOMENT_ORDERS, alt_moments(rectangle)[0]))
    assert list(features) == [(1, 1), (0, 3), (1, 2), (2, 1), (3, 0), (0, 4), (1, 3), (2, 2), (3, 1), (4, 0)]
    for order in [(1, 1), (0, 3), (1, 2), (2, 1), (3, 0), (1, 3), (3, 1)]:
        assert abs(features[order]) < 1e-12
    np.testing.assert_allclose(features[(2, 2)], 1.0, rtol=1e-12)  # independent axes: mu22 = mu20 mu02
    # kurtosis of a discrete uniform on n values: 3 (3 n^2 - 7) / (5 (n^2 - 1)); 81 rows, 31 columns
    np.testing.assert_allclose(features[(4, 0)], 3 * (3 * 81**2 - 7) / (5 * (81**2 - 1)), rtol=1e-12)
    np.testing.assert_allclose(features[(0, 4)], 3 * (3 * 31**2 - 7) / (5 * (31**2 - 1)), rtol=1e-12)


def test_alt_rows_are_p_and_columns_are_q(walk):
    # rot90 sends (row, column) to (W - 1 - column, row): u' -> -v', v' -> u', so mu_pq -> (-1)^p mu_qp
    silhouette = walk[0][1]
    before = dict(zip(ALT_MOMENT_ORDERS, alt_moments(silhouette)[0]))
    after = dict(zip(ALT_MOMENT_ORDERS, alt_moments(np.rot90(silhouette))[0]))
    for p, q in ALT_MOMENT_ORDERS:
        np.testing.assert_allclose(after[(p, q)], (-1) ** p * before[(q, p)], atol=1e-9)


# -- batches and errors -----------------------------------------------------------------------------


@pytest.mark.parametrize("feature", [hu_moments, alt_moments], ids=["hu", "alt"])
def test_moments_batch_equals_single(feature, walk):
    poses, _ = walk
    batch = feature(poses)
    assert batch.shape == (3, 7 if feature is hu_moments else 10) and np.isfinite(batch).all()
    for index, silhouette in enumerate(poses):
        np.testing.assert_array_equal(feature(silhouette), batch[index : index + 1])


@pytest.mark.parametrize(
    "feature",
    [hu_moments, alt_moments, shape_contexts, lambda s: small_model(0).fit(s)],
    ids=["hu", "alt", "contexts", "fit"],
)
def test_empty_and_one_pixel_silhouettes_raise(feature):
    good = stick_person()
    empty = np.zeros_like(good)
    one_pixel = empty.copy()
    one_pixel[40, 30] = 255
    for bad, count in [(empty, 0), (one_pixel, 1)]:
        with pytest.raises(ValueError, match=f"silhouette 2 of the batch has {count} foreground pixel"):
            feature(np.stack([good, good, bad]))
    with pytest.raises(ValueError, match="expected a silhouette with at least 2 foreground pixels"):
        feature(empty)


def test_alt_moments_of_a_line_raise():
    line = np.zeros((128, 64), np.uint8)
    line[50, 10:40] = 255
    with pytest.raises(ValueError, match="silhouette 1 of the batch has all its foreground in one row"):
        alt_moments(np.stack([stick_person(), line]))
    with pytest.raises(ValueError, match="one column"):
        alt_moments(np.ascontiguousarray(line.T))


def test_a_two_pixel_edge_raises():
    pair = np.zeros((128, 64), np.uint8)
    pair[40, 30:32] = 255
    with pytest.raises(ValueError, match="silhouette 1 of the batch has an edge of 2 contour point.*at least 4 points"):
        shape_contexts(np.stack([stick_person(), pair]))


def test_isolated_pixels_have_no_edge_to_sample():
    """Speckle: every contour is one pixel, so the edge has no length (was 0 / 0, then NaN points)."""
    speckle = np.zeros((128, 64), np.uint8)
    speckle[10:120:6, 5:60:6] = 255
    with pytest.raises(UndescribableSilhouette, match="silhouette 0 of the batch is .* isolated pixel"):
        shape_contexts(speckle)
    assert issubclass(UndescribableSilhouette, ValueError)


@pytest.mark.parametrize(
    "feature",
    [hu_moments, alt_moments, shape_contexts, ShapeContextHistogram().fit],
    ids=["hu", "alt", "contexts", "fit"],
)
def test_malformed_input_raises(feature):
    silhouette = stick_person()
    with pytest.raises(ValueError, match="expected silhouettes of dtype uint8.*got dtype bool"):
        feature(silhouette > 0)
    with pytest.raises(ValueError, match="expected silhouettes of dtype uint8.*got dtype float64"):
        feature(silhouette.astype(np.float64))
    with pytest.raises(ValueError, match=r"expected one silhouette \(H, W\) or a batch \(N, H, W\).*\(64,\)"):
        feature(silhouette[0])
    with pytest.raises(ValueError, match="expected at least one silhouette"):
        feature(np.zeros((0, 128, 64), np.uint8))
    with pytest.raises(ValueError, match=r"expected pixel values 0 \(background\) or 255.*got 1 in silhouette 0"):
        feature(silhouette // 255)


# -- shape contexts ---------------------------------------------------------------------------------


def test_edge_points_are_even_and_shift_with_the_silhouette():
    ellipse = cv2.ellipse(np.zeros((128, 64), np.uint8), (32, 64), (20, 50), 0, 0, 360, 255, -1)
    points = sample_edge_points(ellipse, 400)
    assert points.shape == (400, 2)
    steps = np.hypot(*np.diff(points, axis=0).T)
    perimeter = np.pi * (3 * 70 - np.sqrt((3 * 20 + 50) * (20 + 3 * 50)))  # Ramanujan, semi-axes 20, 50
    assert np.all(steps <= perimeter / 400 * 1.5)
    shifted = sample_edge_points(np.roll(ellipse, (5, -3), axis=(0, 1)), 400)
    np.testing.assert_allclose(shifted, points + [-3, 5], atol=1e-9)


def test_coinciding_edge_points_raise():
    # a 3-pixel line's contour runs there and back: 2 points at arc lengths 1 and 3 are one pixel
    line = np.zeros((32, 32), np.uint8)
    line[10, 10:13] = 255
    assert shape_contexts(line, n_points=3).shape == (1, 3, 60)
    with pytest.raises(ValueError, match="silhouette 0 of the batch gave 2 coinciding edge points"):
        shape_contexts(line, n_points=2)


def test_shape_contexts_shape_and_range(walk):
    contexts = shape_contexts(walk[0], n_points=200)
    assert contexts.shape == (3, 200, 60) and contexts.dtype == np.float32
    assert contexts.min() >= 0 and np.all(contexts.sum(axis=2) <= 1 + 1e-6)
    # every point's nearest neighbours along the contour land in the innermost radial bin
    assert np.all(contexts[:, :, :12].sum(axis=2) > 0)


def test_histograms_are_distributions_that_tell_poses_apart(walk, codebook):
    poses, _ = walk
    assert codebook.codebook_.shape == (100, 60) and codebook.bandwidth_ > 0
    histograms = codebook.transform(poses)
    assert histograms.shape == (3, 100) and histograms.dtype == np.float64
    assert histograms.min() >= 0
    np.testing.assert_allclose(histograms.sum(axis=1), 1, rtol=1e-12)
    distances = [np.linalg.norm(histograms[i] - histograms[j]) for i, j in [(0, 1), (0, 2), (1, 2)]]
    assert min(distances) > 0.01


def test_histograms_are_translation_and_nearly_scale_invariant(walk, codebook):
    poses, _ = walk
    here = codebook.transform(place(poses[0], (160, 96), 0, 0))
    there = codebook.transform(place(poses[0], (160, 96), 29, 30))
    # sampled points shift exactly; float32 rounding may move a few of 160,000 pairs across a bin edge
    np.testing.assert_allclose(there, here, atol=1e-4)
    # 2x nearest-neighbour: the contour is the same shape up to its pixel staircase, so the
    # histogram moves much less than between poses half a second apart
    small = codebook.transform(place(poses[0], (256, 128), 0, 0))
    large = codebook.transform(upscale_2x(poses[0]))
    others = codebook.transform(poses[1:])
    scale_change = np.linalg.norm(large - small)
    assert scale_change < 0.6 * np.linalg.norm(others - small, axis=1).min()


def test_histogram_batch_equals_single(walk, codebook):
    poses, _ = walk
    batch = codebook.transform(poses)
    for index, silhouette in enumerate(poses):
        np.testing.assert_array_equal(codebook.transform(silhouette), batch[index : index + 1])


def test_fit_is_deterministic_given_rng(walk):
    training = walk[1][::4]
    first, again, other = small_model(7).fit(training), small_model(7).fit(training), small_model(8).fit(training)
    np.testing.assert_array_equal(again.codebook_, first.codebook_)
    assert again.bandwidth_ == first.bandwidth_
    assert not np.array_equal(other.codebook_, first.codebook_)
    generator = small_model(np.random.default_rng(7)).fit(training)
    np.testing.assert_array_equal(generator.codebook_, first.codebook_)
    np.testing.assert_array_equal(small_model(7).fit_transform(training), first.transform(training))


def test_state_round_trip(walk, codebook):
    poses, _ = walk
    state = codebook.get_state()
    assert all(isinstance(value, np.ndarray | int | float) for value in state.values())
    # as a model file without pickle would give it back: every value a (possibly 0-d) array
    restored = ShapeContextHistogram.from_state({key: np.asarray(value) for key, value in state.items()})
    np.testing.assert_array_equal(restored.transform(poses), codebook.transform(poses))
    assert restored.bandwidth_ == codebook.bandwidth_ and restored.n_neighbours == codebook.n_neighbours


def test_version_1_state_loads_at_bandwidth_scale_1(walk, codebook):
    """A state written before bandwidth_scale existed was fitted at scale 1 and transforms as it did."""
    old = {key: value for key, value in codebook.get_state().items() if key != "bandwidth_scale"}
    restored = ShapeContextHistogram.from_state({**old, "state_version": 1})
    assert restored.bandwidth_scale == 1.0 and restored.bandwidth_ == codebook.bandwidth_
    np.testing.assert_array_equal(restored.transform(walk[0]), codebook.transform(walk[0]))


def test_bandwidth_scale_sharpens_the_votes(walk):
    """The scale multiplies the fitted bandwidth (the codebook is the same draw); a smaller one puts
    more of each context's vote on its nearest centre, so the histograms are more peaked."""
    training = walk[1][::4]
    wide, sharp = small_model(7).fit(training), small_model(7)
    sharp.bandwidth_scale = 0.25
    sharp.fit(training)
    np.testing.assert_array_equal(sharp.codebook_, wide.codebook_)
    assert sharp.bandwidth_ == pytest.approx(0.25 * wide.bandwidth_, rel=1e-12)
    # the sum of squares of a histogram is 1 over its effective number of bins
    assert np.all(np.square(sharp.transform(walk[0])).sum(axis=1) > np.square(wide.transform(walk[0])).sum(axis=1))


@pytest.mark.parametrize("scale", [0, -0.5, float("nan"), float("inf"), "1", True, pytest.param(10**400, id="10**400")])
def test_bad_bandwidth_scale_raises(walk, scale):
    with pytest.raises(ValueError, match="expected bandwidth_scale to be a finite positive number"):
        ShapeContextHistogram(bandwidth_scale=scale).fit(walk[1][::4])


@pytest.mark.parametrize("scale", [1e-155, 1e-170, 1e300])
def test_extreme_bandwidths_vote_into_finite_histograms(walk, scale):
    """A variance of 0 made 0 x inf a NaN vote (1e-155: all-NaN histograms, 1e-170: a
    ZeroDivisionError), and one past a float an OverflowError (1e300). The nearest centre takes
    the whole vote at the one extreme, the nearest few share it evenly at the other."""
    model = ShapeContextHistogram(bandwidth_scale=scale, rng=0).fit(walk[1][::4])
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        histograms = model.transform(walk[1][:3])
    assert np.isfinite(histograms).all()
    np.testing.assert_allclose(histograms.sum(axis=1), 1.0)
    votes = histograms * model.n_points  # each point's vote sums to 1
    if scale < 1:
        np.testing.assert_allclose(votes, np.round(votes), atol=1e-9)  # whole votes: hard assignment


def test_bad_state_raises(codebook):
    state = codebook.get_state()
    with pytest.raises(ValueError, match=r"missing \['bandwidth'\]"):
        ShapeContextHistogram.from_state({key: value for key, value in state.items() if key != "bandwidth"})
    with pytest.raises(ValueError, match="expected state_version 1 or 2, got 3"):
        ShapeContextHistogram.from_state({**state, "state_version": 3})
    with pytest.raises(ValueError, match=r"missing \['bandwidth_scale'\]"):
        ShapeContextHistogram.from_state({key: value for key, value in state.items() if key != "bandwidth_scale"})
    with pytest.raises(ValueError, match="expected bandwidth_scale to be a finite positive number, got -1.0"):
        ShapeContextHistogram.from_state({**state, "bandwidth_scale": -1.0})
    with pytest.raises(ValueError, match=r"expected state\['codebook'\] of shape \(100, 60\).*\(100, 59\)"):
        ShapeContextHistogram.from_state({**state, "codebook": state["codebook"][:, 1:]})
    with pytest.raises(ValueError, match=r"expected state\['n_points'\] to be an integer"):
        ShapeContextHistogram.from_state({**state, "n_points": 400.5})
    with pytest.raises(ValueError, match=r"expected state\['r_outer'\] to be a number"):
        ShapeContextHistogram.from_state({**state, "r_outer": "wide"})
    with pytest.raises(ValueError, match=r"expected state\['bandwidth'\] to be a positive"):
        ShapeContextHistogram.from_state({**state, "bandwidth": 0.0})


@pytest.mark.parametrize(
    "name, value", [("r_outer", 1.5), ("n_centres", 12), ("bandwidth_scale", 0.1), ("n_angular", 8)]
)
def test_a_setting_changed_after_fit_is_refused(walk, name, value):
    """The codebook and bandwidth hold the fit's settings: transform gave other features with no
    error (or failed inside NumPy), and get_state wrote the new values beside the old codebook."""
    model = small_model(3).fit(walk[1][::4])
    features = model.transform(walk[0])
    fitted = getattr(model, name)
    setattr(model, name, value)
    for call in (lambda: model.transform(walk[0]), model.get_state):
        with pytest.raises(
            ValueError, match=f"ShapeContextHistogram.s {name} is {value!r}, but its codebook was fitted with {name}="
        ):
            call()
    setattr(model, name, fitted)
    np.testing.assert_array_equal(model.transform(walk[0]), features)
    restored = ShapeContextHistogram.from_state(model.get_state())
    setattr(restored, name, value)
    with pytest.raises(ValueError, match=f"ShapeContextHistogram.s {name} is {value!r}"):
        restored.transform(walk[0])


def test_unfitted_model_raises():
    with pytest.raises(RuntimeError, match="not fitted yet: call fit"):
        ShapeContextHistogram().transform(stick_person())
    with pytest.raises(RuntimeError, match="not fitted yet"):
        ShapeContextHistogram().get_state()


@pytest.mark.parametrize(
    ("hyperparameters", "message"),
    [
        ({"n_points": 1}, "n_points to be an integer >= 2, got 1"),
        ({"n_angular": 0}, "n_angular to be an integer >= 1"),
        ({"n_centres": 1, "n_neighbours": 1}, "n_centres to be an integer >= 2"),
        ({"n_radial": 2.0}, "n_radial to be an integer >= 1, got 2.0"),
        ({"n_centres": 5, "n_neighbours": 6}, "n_neighbours <= n_centres=5, got n_neighbours=6"),
        ({"n_centres": 10, "max_fit_contexts": 9}, "max_fit_contexts to be an integer >= 10"),
        ({"r_inner": 0.8, "r_outer": 0.5}, "0 < r_inner < r_outer"),
        ({"r_outer": float("nan")}, "r_outer to be a finite positive number"),
        ({"r_inner": 1e-200}, "radii between 1e-06 and 1e\\+06 times the mean distance .* r_inner=1e-200"),
        ({"r_outer": 1e300}, "radii between 1e-06 and 1e\\+06 times the mean distance .* r_outer=1e\\+300"),
    ],
    ids=[
        "n_points",
        "n_angular",
        "n_centres",
        "n_radial",
        "n_neighbours",
        "max_fit_contexts",
        "radii",
        "nan",
        "tiny-radius",
        "huge-radius",
    ],
)
def test_bad_hyperparameters_raise_in_fit(hyperparameters, message):
    model = ShapeContextHistogram(**hyperparameters)  # __init__ only stores
    with pytest.raises(ValueError, match=message):
        model.fit(stick_person())


def test_too_few_contexts_raise():
    with pytest.raises(ValueError, match="expected at least n_centres=100 training shape contexts, got 50"):
        ShapeContextHistogram(n_points=50).fit(stick_person())
    square = cv2.rectangle(np.zeros((64, 64), np.uint8), (20, 20), (23, 23), 255, -1)
    with pytest.raises(ValueError, match="distinct values; expected at least n_centres=100"):
        ShapeContextHistogram(n_points=4, max_fit_contexts=400).fit(np.stack([square] * 30))


def test_one_kmeans_serves_the_codebook_and_the_maps():
    from sma_model import mappings
    from sma_model.features import shape_context
    from sma_model.kmeans import kmeans

    assert mappings.kmeans is kmeans and shape_context.kmeans is kmeans
    rng = np.random.default_rng(0)
    points = np.concatenate([rng.normal(centre, 0.1, size=(50, 2)) for centre in ((0, 0), (3, 0), (0, 3))])
    centres, labels, n_iter, converged = kmeans(points, 3, np.random.default_rng(1))
    assert converged and 1 <= n_iter and centres.shape == (3, 2) and labels.shape == (150,)
    nearest = np.argmin(((points[:, None] - centres[None]) ** 2).sum(-1), axis=1)
    np.testing.assert_array_equal(labels, nearest)
    assert sorted(np.bincount(labels).tolist()) == [50, 50, 50]
    with pytest.raises(ValueError, match="the rows have only 1 distinct values; expected at least n_centres=2"):
        kmeans(np.zeros((5, 2)), 2, rng, what="rows")
    with pytest.raises(ValueError, match="expected finite rows, got NaN or infinity"):
        kmeans(np.where(np.arange(10)[:, None] == 3, np.nan, points[:10]), 2, rng, what="rows")


def test_shape_context_bins_against_a_brute_force_count():
    """Log-polar bins counted one pair at a time: 5 radial bins from r_inner s to r_outer s, spaced
    evenly in log r (s the mean pairwise distance), 12 sectors of the angle, 1 / (n - 1) a point."""
    from sma_model.features.shape_context import _contexts_of_points

    rng = np.random.default_rng(0)
    points = rng.uniform(0, 40, (30, 2))
    contexts = _contexts_of_points(points, 12, 5, 0.05, 0.75, 0)
    offsets = points[None] - points[:, None]
    distances = np.hypot(offsets[..., 0], offsets[..., 1])
    scale = distances.sum() / (30 * 29)
    upper_edges = 0.05 * scale * (0.75 / 0.05) ** (np.arange(1, 6) / 5)
    expected = np.zeros((30, 60))
    for i in range(30):
        for j in range(30):
            if i == j or distances[i, j] >= upper_edges[-1]:
                continue
            ring = int(np.searchsorted(upper_edges, distances[i, j], side="right"))
            sector = int((np.arctan2(offsets[i, j, 1], offsets[i, j, 0]) + np.pi) // (2 * np.pi / 12)) % 12
            expected[i, ring * 12 + sector] += 1 / 29
    np.testing.assert_allclose(contexts, expected, atol=1e-6)


def test_a_colour_image_is_not_read_as_a_batch_of_narrow_silhouettes():
    from sma_model.features import moment_features

    mask = np.zeros((99, 41), np.uint8)
    mask[20:80, 10:30] = 255
    colour = np.repeat(mask[:, :, None], 3, axis=2)  # (H, W, 3): would read as 99 silhouettes 41 x 3
    with pytest.raises(ValueError, match=r"shape \(99, 41, 3\), which reads as an image with channels"):
        moment_features(colour)
    with pytest.raises(ValueError, match=r"shape \(99, 41, 1\), which reads as an image with channels"):
        moment_features(mask[:, :, None])  # it read as 99 silhouettes one pixel wide
    assert moment_features(mask).shape == (1, 17)
