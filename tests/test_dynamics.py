"""Dynamics: recovery of a known AR(2), cross-validation, stability on real clips, angle wrapping,
Euler flips, seeding, densities against scipy, the linear form in filterpy's Kalman filter, errors."""

import numpy as np
import pytest
from conftest import DAZ_WALK, MOCAP, needs_mocap
from filterpy.kalman import KalmanFilter
from scipy.spatial.transform import Rotation
from scipy.stats import multivariate_normal

import sma_env
from sma_env.builtin import make_clip
from trackers.dynamics import (
    ConstantVelocityDynamics,
    Dynamics,
    SecondOrderDynamics,
    UnstableDynamicsWarning,
    pose_to_state,
    state_to_pose,
    wrap_angle,
)

CODEC = sma_env.PoseCodec(sma_env.default_skeleton())
DYNAMICS = {"second_order": SecondOrderDynamics, "constant_velocity": ConstantVelocityDynamics}
# On the nine built-in clips, folds that hold whole clips out make the second-order model constant
# velocity (alpha inf); ten folds, more than the clips, fall back to blocks within each clip, which
# keep its A and B in play (alpha 3e-5, measured).
KIT_SETTINGS = {SecondOrderDynamics: {"n_folds": 10}, ConstantVelocityDynamics: {}}


def clip_poses(clip: sma_env.Clip) -> np.ndarray:
    """(T, D) pose vectors of a clip seen with the camera bearing 0."""
    return sma_env.PoseCodec(clip.skeleton).encode(clip.rotations, np.zeros(clip.n_frames))


def one_step_errors(dynamics, poses: np.ndarray) -> np.ndarray:
    """(T - 2, d) absolute wrapped one-step prediction errors, degrees."""
    states = pose_to_state(poses)
    return np.degrees(np.abs(wrap_angle(states[2:] - dynamics.predict(states[1:-1], states[:-2]))))


@pytest.fixture(scope="module")
def training_poses() -> list[np.ndarray]:
    return [clip_poses(clip) for clip in sma_env.builtin_clips(rng=0)]


@pytest.fixture(scope="module")
def fitted(training_poses) -> SecondOrderDynamics:
    dynamics = SecondOrderDynamics(**KIT_SETTINGS[SecondOrderDynamics]).fit(training_poses)
    assert np.any(dynamics.A_) and np.isfinite(dynamics.alpha_)
    return dynamics


@pytest.fixture(scope="module")
def walk_states() -> np.ndarray:
    return pose_to_state(clip_poses(sma_env.builtin_clip("walk")))


# --- a known second-order model: heading (velocity only), three joint angles as damped, coupled springs

TRUE_A = np.diag([-0.05, -0.1, -0.08, -0.12])
TRUE_A[1, 2], TRUE_A[3, 0] = 0.03, 0.05
POSITION_GAIN = np.diag([0.0, -0.01, -0.02, -0.015])
POSITION_GAIN[2, 1], POSITION_GAIN[0, 1] = 0.005, 0.01
TRUE_B = POSITION_GAIN - TRUE_A
TRUE_B[:, 0] = -TRUE_A[:, 0]  # the absolute heading is no regressor
TRUE_BIAS = np.array([0.0, 0.001, -0.002, 0.0005])
NOISE = 0.01


def simulate(n_frames: int, rng: np.random.Generator) -> np.ndarray:
    """(n_frames, 5) poses of the known model, x_t = (I + A)(2 x_{t-1} - x_{t-2}) + B x_{t-1} + bias + noise."""
    identity = np.eye(4)
    states = np.zeros((n_frames, 4))
    noise = NOISE * rng.standard_normal((n_frames, 4))
    for t in range(2, n_frames):
        states[t] = (identity + TRUE_A) @ (2 * states[t - 1] - states[t - 2]) + TRUE_B @ states[t - 1] + TRUE_BIAS
        states[t] += noise[t]
    return state_to_pose(wrap_angle(states))


# --- the interface, checked on both implementations


@pytest.mark.parametrize("kind", DYNAMICS.values(), ids=DYNAMICS.keys())
def test_dynamics_conform_to_the_interface(kind, training_poses, walk_states):
    dynamics = kind(**KIT_SETTINGS[kind])
    assert isinstance(dynamics, Dynamics)
    assert dynamics.fit(training_poses) is dynamics
    d = CODEC.dim - 1
    prev, prev2 = walk_states[1:9], walk_states[:8]
    assert dynamics.predict(prev, prev2).shape == (8, d)
    draws = dynamics.sample(prev, prev2, np.random.default_rng(0))
    assert draws.shape == (8, d) and np.all(np.abs(draws) <= np.pi)
    densities = dynamics.log_density(draws, prev, prev2)
    assert densities.shape == (8,) and np.all(np.isfinite(densities))
    linear = dynamics.to_linear()
    assert linear.F.shape == linear.Q.shape == (2 * d, 2 * d) and linear.offset.shape == (2 * d,)
    assert dynamics.spectral_radius_ <= 1.0 + 1e-6
    assert np.all(np.linalg.eigvalsh(dynamics.noise_covariance_) >= dynamics.min_variance * (1 - 1e-9))


# --- angles and states


def test_wrap_angle_maps_onto_minus_pi_exclusive_to_pi():
    angles = np.array([np.pi, -np.pi, 3 * np.pi, -1e-20, 2 * np.pi - 1e-15, 7.0])
    wrapped = wrap_angle(angles)
    assert np.all((wrapped > -np.pi) & (wrapped <= np.pi))
    np.testing.assert_allclose(wrapped[:4], [np.pi, np.pi, np.pi, 0.0], atol=1e-15)
    np.testing.assert_allclose(np.cos(wrapped), np.cos(angles), atol=1e-12)


def test_wrap_angle_agrees_with_the_exact_remainder_over_many_turns():
    """wrap_angle subtracts whole turns and sends what that leaves on or past +-pi the exact way;
    both must give pi - mod(pi - x, 2 pi), up to rounding, for angles of up to a thousand turns."""
    rng = np.random.default_rng(0)
    turns = np.arange(-1000, 1001)
    angles = np.concatenate(
        [
            rng.uniform(-2e3 * np.pi, 2e3 * np.pi, 20_000),
            rng.uniform(-3 * np.pi, 3 * np.pi, 20_000),
            np.pi * (2 * turns + 1),  # odd multiples of pi (in floating point a hair to either side)
            np.nextafter(np.pi * (2 * turns + 1), np.inf),
            np.nextafter(np.pi * (2 * turns + 1), -np.inf),
        ]
    )
    wrapped = wrap_angle(angles)
    exact = np.pi - np.mod(np.pi - angles, 2 * np.pi)
    assert np.all((wrapped > -np.pi) & (wrapped <= np.pi))
    np.testing.assert_allclose(np.angle(np.exp(1j * (wrapped - exact))), 0.0, atol=2e-12)
    assert wrap_angle(3 * np.pi).shape == () and float(wrap_angle(-np.pi)) == np.pi
    with np.errstate(invalid="ignore"):
        with_nan = wrap_angle(np.array([np.nan, 3 * np.pi, -np.pi, 7.0]))
    assert np.isnan(with_nan[0]) and np.all((with_nan[1:] > -np.pi) & (with_nan[1:] <= np.pi))


def test_pose_and_state_round_trip(walk_states):
    poses = clip_poses(sma_env.builtin_clip("walk"))
    assert walk_states.shape == (len(poses), CODEC.dim - 1)
    np.testing.assert_allclose(walk_states[:, 0], np.arctan2(poses[:, 1], poses[:, 0]))
    back = state_to_pose(walk_states)
    np.testing.assert_allclose(back[:, :2], poses[:, :2], atol=1e-12)
    np.testing.assert_allclose(wrap_angle(back[:, 2:] - poses[:, 2:]), 0.0, atol=1e-12)
    assert pose_to_state(poses[0]).shape == (CODEC.dim - 1,)
    assert state_to_pose(walk_states[0]).shape == (CODEC.dim,)


@pytest.mark.parametrize(
    ("function", "value", "message"),
    [
        (pose_to_state, np.zeros((2, 3, 4)), r"shape \(n, D\) or \(D,\)"),
        (pose_to_state, np.zeros((4, 1)), r"D >= 2"),
        (pose_to_state, np.array([1.0, 0.0, np.nan]), "finite"),
        (pose_to_state, np.array([0.0, 0.0, 0.1]), r"non-zero vector"),
        (state_to_pose, np.zeros((2, 3, 4)), r"shape \(n, d\) or \(d,\)"),
        (state_to_pose, np.array([0.0, np.inf]), "finite"),
    ],
    ids=["pose 3-D", "pose D=1", "pose NaN", "heading (0, 0)", "state 3-D", "state inf"],
)
def test_bad_poses_and_states_raise(function, value, message):
    with pytest.raises(ValueError, match=message):
        function(value)


# --- fitting


def test_fit_recovers_a_known_second_order_model():
    poses = simulate(20000, np.random.default_rng(0))
    heading = pose_to_state(poses)[:, 0]
    assert heading.min() < -3.0 and heading.max() > 3.0  # the heading goes round, through +-pi
    dynamics = SecondOrderDynamics(alphas=[1e-6]).fit([poses])
    # B's largest entry is 0.02, so a tolerance of 0.02 would pass a fit with no position term
    np.testing.assert_allclose(dynamics.A_, TRUE_A, rtol=0, atol=0.01)
    np.testing.assert_allclose(dynamics.B_, TRUE_B, rtol=0, atol=0.01)
    np.testing.assert_allclose(dynamics.A_ + dynamics.B_, TRUE_A + TRUE_B, rtol=0, atol=3e-3)
    np.testing.assert_allclose(dynamics.bias_, TRUE_BIAS, atol=1e-3)
    np.testing.assert_allclose(dynamics.noise_covariance_, NOISE**2 * np.eye(4), atol=0.05 * NOISE**2)
    assert dynamics.n_outliers_ == 0 and dynamics.stabilisation_ == "none" and dynamics.spectral_radius_ <= 1.0


def test_cross_validation_picks_a_larger_alpha_on_shorter_data():
    for seed in range(3):
        poses = simulate(3000, np.random.default_rng(seed))
        long, short = SecondOrderDynamics().fit([poses]), SecondOrderDynamics().fit([poses[:60]])
        assert short.alpha_cv_ > long.alpha_cv_
        for dynamics in (long, short):
            assert dynamics.cv_scores_.shape == dynamics.alphas_.shape and np.all(np.isfinite(dynamics.cv_scores_))
            assert dynamics.alpha_cv_ == dynamics.alphas_[np.argmin(dynamics.cv_scores_)]


def test_second_order_predicts_a_held_out_walk_better_than_constant_velocity():
    walks = [clip_poses(make_clip("walk", rng=seed)) for seed in range(2, 7)]
    fitted = SecondOrderDynamics().fit(walks)  # five sequences: each fold holds one walk out
    held_out = clip_poses(make_clip("walk", rng=1))
    second_order_error = one_step_errors(fitted, held_out).mean()
    constant_velocity_error = one_step_errors(ConstantVelocityDynamics().fit(walks), held_out).mean()
    # measured: 0.048 degrees against 0.162 (mean absolute error per angle and frame), at alpha
    # 1e-6; a fit that fell back to alpha = inf would be constant velocity exactly
    assert second_order_error < 0.5 * constant_velocity_error


def test_cross_validation_holds_whole_sequences_out_where_there_are_enough(training_poses):
    """Nine built-in motions: held out whole, one motion's dynamics do not carry to another, and
    alpha goes up (measured: 1e3, then inf for stability); cut into blocks of each (ten folds, more
    than the sequences) the folds share their motions and a near-free fit looks best (3e-5)."""
    whole = SecondOrderDynamics().fit(training_poses)
    blocks = SecondOrderDynamics(n_folds=10).fit(training_poses)
    assert whole.alpha_cv_ >= 100 * blocks.alpha_cv_
    assert whole.alpha_ == np.inf and np.all(whole.A_ == 0)


def test_builtin_walk_dynamics_are_stable(walk_states):
    dynamics = SecondOrderDynamics().fit([state_to_pose(walk_states)])
    assert dynamics.stabilisation_ == "none" and dynamics.alpha_ == dynamics.alpha_cv_
    assert dynamics.spectral_radius_ <= 1.0 + 1e-6


@needs_mocap
def test_cmu_walk_dynamics_are_stable():
    poses = clip_poses(sma_env.load_bvh(DAZ_WALK))
    dynamics = SecondOrderDynamics().fit([poses])
    assert dynamics.spectral_radius_ <= 1.0 + 1e-6
    # measured: every finite alpha is unstable on this clip (1.0017 at 1e4), so alpha rises to inf
    assert dynamics.stabilisation_ in ("none", "alpha") and dynamics.alpha_ >= dynamics.alpha_cv_


@needs_mocap
def test_a_grid_without_a_stable_alpha_warns():
    poses = clip_poses(sma_env.load_bvh(DAZ_WALK))
    with pytest.warns(UnstableDynamicsWarning, match="unstable at every alpha"):
        dynamics = SecondOrderDynamics(alphas=[1.0, 1e4]).fit([poses])
    assert dynamics.stabilisation_ == "failed" and dynamics.spectral_radius_ > 1.0


# --- angles across +-pi, and Euler flips


def test_angles_crossing_pi_give_small_residuals(walk_states):
    states = walk_states.copy()
    frames = np.arange(len(states))
    states[:, 0] = wrap_angle(np.pi - 0.305 + 0.01 * frames)  # the heading turns through +-pi after frame 30
    states[:, 7] = wrap_angle(np.pi + 0.3 * np.sin(2 * np.pi * frames / 40))  # a joint swinging about +-pi
    poses = state_to_pose(states)
    for kind in DYNAMICS.values():
        dynamics = kind().fit([poses])
        assert dynamics.n_outliers_ == 0
        assert np.sqrt(dynamics.noise_covariance_[0, 0]) < 2e-3  # radians; the floor alone is 1e-3
        assert one_step_errors(dynamics, poses)[:, 0].max() < 0.1  # degrees
    assert np.degrees(np.sqrt(SecondOrderDynamics().fit([poses]).noise_covariance_[7, 7])) < 0.5
    constant_velocity = ConstantVelocityDynamics().fit([poses])
    heading = constant_velocity.predict(states[30:31], states[29:30])[0, 0]
    np.testing.assert_allclose(heading, states[31, 0])
    assert heading < 0  # across the wrap


def test_euler_flips_are_left_out_of_the_fit(walk_states):
    joint = CODEC.skeleton.names.index("left_shoulder")
    order = CODEC.skeleton.rotation_orders[joint]
    angles = slice(1 + 3 * joint, 4 + 3 * joint)
    flipped = walk_states.copy()
    # (a, b, c) and (a + pi, pi - b, c + pi) are the same rotation in any three-axis order
    flipped[60:64, angles] = wrap_angle(flipped[60:64, angles] * np.array([1, -1, 1]) + np.pi)
    same = Rotation.from_euler(order, walk_states[60:64, angles]).inv() * Rotation.from_euler(
        order, flipped[60:64, angles]
    )
    assert np.all(same.magnitude() < 1e-9)
    poses = state_to_pose(flipped)
    for kind in DYNAMICS.values():
        dynamics = kind().fit([poses])
        kept_everything = kind(outlier_threshold=None).fit([poses])
        assert dynamics.n_outliers_ == 6  # into and out of the flip: 2 transitions each, and the one after each
        assert np.degrees(np.sqrt(np.diag(dynamics.noise_covariance_)[angles])).max() < 1.0
        assert np.degrees(np.sqrt(np.diag(kept_everything.noise_covariance_)[angles])).min() > 20.0


@needs_mocap
def test_cmu_run_flips_do_not_inflate_the_noise():
    poses = clip_poses(sma_env.load_bvh(MOCAP / "cmu_16_36_run_jog.bvh"))
    dynamics = ConstantVelocityDynamics().fit([poses])
    kept_everything = ConstantVelocityDynamics(outlier_threshold=None).fit([poses])
    # measured: 7 transitions left out; largest noise deviation 3.6 degrees, against 17.3 with them
    assert dynamics.n_outliers_ > 0
    assert np.degrees(np.sqrt(np.diag(dynamics.noise_covariance_)).max()) < 5.0
    assert np.degrees(np.sqrt(np.diag(kept_everything.noise_covariance_)).max()) > 10.0


# --- sampling, densities, the linear form


def test_sample_with_the_same_seed_gives_the_same_bytes(fitted, walk_states):
    prev, prev2 = walk_states[1:6], walk_states[:5]
    first = fitted.sample(prev, prev2, np.random.default_rng(7))
    assert first.tobytes() == fitted.sample(prev, prev2, np.random.default_rng(7)).tobytes()
    assert first.tobytes() != fitted.sample(prev, prev2, np.random.default_rng(8)).tobytes()


def test_samples_have_the_noise_covariance():
    dynamics = SecondOrderDynamics(alphas=[1e-6]).fit([simulate(3000, np.random.default_rng(1))])
    prev, prev2 = np.tile([[0.5, 0.1, -0.2, 0.3]], (20000, 1)), np.tile([[0.45, 0.12, -0.25, 0.3]], (20000, 1))
    residuals = wrap_angle(dynamics.sample(prev, prev2, np.random.default_rng(2)) - dynamics.predict(prev, prev2))
    np.testing.assert_allclose(residuals.mean(axis=0), 0.0, atol=5 * NOISE / np.sqrt(20000))
    np.testing.assert_allclose(np.cov(residuals.T), dynamics.noise_covariance_, atol=0.05 * NOISE**2)


def test_log_density_agrees_with_scipy(fitted, walk_states):
    prev, prev2 = walk_states[1:21], walk_states[:20]
    states = fitted.sample(prev, prev2, np.random.default_rng(9))
    residuals = wrap_angle(states - fitted.predict(prev, prev2))
    expected = multivariate_normal(mean=np.zeros(fitted.state_dim_), cov=fitted.noise_covariance_).logpdf(residuals)
    np.testing.assert_allclose(fitted.log_density(states, prev, prev2), expected, rtol=1e-9)
    np.testing.assert_allclose(fitted.log_density(states + 2 * np.pi, prev, prev2), expected, rtol=1e-9)


def test_linear_form_runs_in_filterpy_kalman_filter(fitted, walk_states):
    linear = fitted.to_linear()
    d = fitted.state_dim_
    kalman = KalmanFilter(dim_x=2 * d, dim_z=1, dim_u=1)
    kalman.F, kalman.Q, kalman.B = linear.F, linear.Q, linear.offset[:, None]
    kalman.x = np.concatenate([walk_states[40], walk_states[39]])[:, None]
    kalman.P = np.eye(2 * d) * 1e-4
    kalman.predict(u=np.array([[1.0]]))
    assert np.all(np.abs(walk_states[39:41]) < 3.0)  # away from the wrap, where the linear form holds
    np.testing.assert_allclose(kalman.x[:d, 0], fitted.predict(walk_states[40:41], walk_states[39:40])[0], atol=1e-9)
    np.testing.assert_allclose(kalman.x[d:, 0], walk_states[40])
    np.testing.assert_allclose(kalman.P, linear.F @ (np.eye(2 * d) * 1e-4) @ linear.F.T + linear.Q, atol=1e-12)


@pytest.mark.parametrize("kind", DYNAMICS.values(), ids=DYNAMICS.keys())
def test_a_model_rebuilt_from_its_learned_attributes_behaves_alike(kind, training_poses, walk_states):
    fitted = kind(**KIT_SETTINGS[kind]).fit(training_poses)
    assert kind is ConstantVelocityDynamics or np.any(fitted.A_)
    rebuilt = kind()
    for name, value in vars(fitted).items():
        if name.endswith("_") and not name.startswith("_"):
            array = np.asarray(value)  # as a saved kit stores them
            setattr(rebuilt, name, array.item() if array.ndim == 0 else array)
    prev, prev2 = walk_states[1:6], walk_states[:5]
    states = fitted.sample(prev, prev2, np.random.default_rng(0))
    assert rebuilt.predict(prev, prev2).tobytes() == fitted.predict(prev, prev2).tobytes()
    assert rebuilt.sample(prev, prev2, np.random.default_rng(0)).tobytes() == states.tobytes()
    np.testing.assert_array_equal(rebuilt.log_density(states, prev, prev2), fitted.log_density(states, prev, prev2))


def test_constant_velocity_is_x_plus_velocity(training_poses, walk_states):
    dynamics = ConstantVelocityDynamics().fit(training_poses)
    prev, prev2 = walk_states[1:11], walk_states[:10]
    np.testing.assert_allclose(dynamics.predict(prev, prev2), wrap_angle(2 * prev - prev2), atol=1e-12)
    assert not np.any(dynamics.A_) and not np.any(dynamics.B_) and not np.any(dynamics.bias_)


# --- errors


@pytest.mark.parametrize("kind", DYNAMICS.values(), ids=DYNAMICS.keys())
def test_unfitted_dynamics_raise(kind, walk_states):
    dynamics = kind()
    prev, prev2 = walk_states[1:3], walk_states[:2]
    for call in (
        lambda: dynamics.predict(prev, prev2),
        lambda: dynamics.sample(prev, prev2, np.random.default_rng(0)),
        lambda: dynamics.log_density(prev, prev, prev2),
        dynamics.to_linear,
    ):
        with pytest.raises(RuntimeError, match="not fitted yet"):
            call()


def test_bad_particle_arrays_raise(fitted, walk_states):
    prev, prev2 = walk_states[1:6], walk_states[:5]
    with pytest.raises(ValueError, match=r"expected prev of shape \(n, 55\)"):
        fitted.predict(prev[:, :-1], prev2)
    with pytest.raises(ValueError, match=r"expected prev2 of shape \(5, 55\)"):
        fitted.predict(prev, prev2[:4])
    with pytest.raises(ValueError, match=r"expected states of shape \(n, 55\)"):
        fitted.log_density(prev[0], prev, prev2)
    with pytest.raises(ValueError, match="finite prev2"):
        fitted.predict(prev, np.full_like(prev2, np.nan))
    with pytest.raises(TypeError, match="np.random.Generator"):
        fitted.sample(prev, prev2, 0)


BAD_FITS = {
    "one array": (SecondOrderDynamics(), lambda walk: walk, "wrap it in a list"),
    "no sequences": (SecondOrderDynamics(), lambda walk: [], "at least one pose sequence"),
    "two frames": (SecondOrderDynamics(), lambda walk: [walk[:2]], r"T >= 3"),
    "mixed D": (SecondOrderDynamics(), lambda walk: [walk, walk[:, :-3]], r"sequence 1 .* shape \(T, 56\)"),
    "NaN pose": (
        SecondOrderDynamics(),
        lambda walk: [np.where(walk == walk[5, 5], np.nan, walk)],
        "sequence 0.*finite",
    ),
    "too few transitions": (SecondOrderDynamics(), lambda walk: [walk[:3], walk[3:6]], "usable transitions"),
    "one fold filled": (SecondOrderDynamics(), lambda walk: [walk[i : i + 3] for i in range(3)], "at least 2 of the 5"),
    "negative alpha": (SecondOrderDynamics(alphas=[-1.0]), lambda walk: [walk], "alphas"),
    "one fold": (SecondOrderDynamics(n_folds=1), lambda walk: [walk], "n_folds"),
    "zero variance floor": (SecondOrderDynamics(min_variance=0.0), lambda walk: [walk], "min_variance"),
    "negative tolerance": (SecondOrderDynamics(stability_tolerance=-1.0), lambda walk: [walk], "stability_tolerance"),
    "NaN tolerance": (SecondOrderDynamics(stability_tolerance=np.nan), lambda walk: [walk], "finite stability"),
    "negative threshold": (ConstantVelocityDynamics(outlier_threshold=-1.0), lambda walk: [walk], "outlier_threshold"),
    "bool threshold": (ConstantVelocityDynamics(outlier_threshold=True), lambda walk: [walk], "outlier_threshold as a"),
    "bool tolerance": (SecondOrderDynamics(stability_tolerance=True), lambda walk: [walk], "stability_tolerance"),
    "all flips": (ConstantVelocityDynamics(outlier_threshold=1e-9), lambda walk: [walk[:3]], "usable transition"),
}


@pytest.mark.parametrize("case", BAD_FITS.values(), ids=BAD_FITS.keys())
def test_bad_fits_raise(case, walk_states):
    dynamics, sequences, message = case
    with pytest.raises(ValueError, match=message):
        dynamics.fit(sequences(state_to_pose(walk_states)))


def test_infinite_alpha_is_exactly_constant_velocity():
    """alpha = inf, where the CMU clips' dynamics end up, shrinks the intercept away too."""
    walk = sma_env.builtin_clip("walk")
    poses = sma_env.PoseCodec(walk.skeleton).encode(walk.rotations, np.zeros(walk.n_frames))
    dynamics = SecondOrderDynamics(alphas=[np.inf]).fit([poses])
    states = pose_to_state(poses)
    np.testing.assert_allclose(dynamics.intercept_, 0.0, atol=1e-15)
    expected = wrap_angle(2 * states[1:9] - states[:8])
    np.testing.assert_allclose(dynamics.predict(states[1:9], states[:8]), expected, atol=1e-12)
