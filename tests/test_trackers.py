"""The trackers on real renders of the built-in clips, with a small kit trained once per session."""

import copy
import dataclasses
import json
import os
import re
import warnings
from concurrent.futures.process import BrokenProcessPool

import numpy as np
import pytest
from conftest import DAZ_WALK, imported_modules
from filterpy.kalman import KalmanFilter

from sma_env import SilhouettePoseEnv
from trackers import check_tracker
from trackers.base import Estimate
from trackers.baselines import PerFrameSMA
from trackers.condensation import ParticleFilter, circular_mean
from trackers.likelihoods import FeatureLikelihood, SilhouetteLikelihood
from trackers.registry import OPTIONAL_TRACKER_NAMES, PARTICLE_TRACKER_NAMES, TRACKER_NAMES, make_tracker
from trackers.states import pose_to_state, state_to_pose, wrap_angle
from trackers.training import KitSettings, load_kit, load_or_train_kit, save_kit

SMALL = KitSettings(views=4, maps=4, hidden=8, components=10, max_iter=15)


@pytest.fixture(scope="session")
def kit_and_folder(tmp_path_factory):
    cache = tmp_path_factory.mktemp("cache")
    return load_or_train_kit(["walk", "run"], SMALL, cache_dir=cache, progress=False)


@pytest.fixture(scope="session")
def kit(kit_and_folder):
    return kit_and_folder[0]


@pytest.fixture(scope="session")
def env():
    environment = SilhouettePoseEnv(clips=["walk"], viewpoints=4)
    yield environment
    environment.close()


def _tracker(name, kit, env, n_particles=60, rng=0):
    def render(poses):
        return env.render_poses(poses, 0)

    return make_tracker(
        name, kit, render=render, n_particles=n_particles, rng=rng, mirror=env.unwrapped.codec.depth_mirror
    )


@pytest.mark.parametrize("name", TRACKER_NAMES + OPTIONAL_TRACKER_NAMES, ids=TRACKER_NAMES + OPTIONAL_TRACKER_NAMES)
def test_check_tracker_passes_for_every_tracker(name, kit, env):
    check_tracker(_tracker(name, kit, env), env, n_steps=4)


def test_the_particle_trackers_are_the_ones_with_particles(kit, env):
    """compare refuses --particles without one of PARTICLE_TRACKER_NAMES, so the list must be right."""
    observation, info = env.reset(seed=0)
    for name in TRACKER_NAMES + OPTIONAL_TRACKER_NAMES:
        particles = _tracker(name, kit, env, n_particles=7).reset(observation, info, seed=0).particles
        assert (name in PARTICLE_TRACKER_NAMES) == (particles is not None), name
        assert particles is None or len(particles) == 7, name


def test_check_tracker_catches_a_tracker_that_ignores_its_seed(kit, env):
    class Unseeded(ParticleFilter):
        def reset(self, observation, info=None, *, seed=None):
            return super().reset(observation, info)  # drops the seed: two runs differ

    tracker = Unseeded(kit.front_end, kit.dynamics, FeatureLikelihood(kit.front_end), n_particles=30, rng=None)
    with pytest.raises(AssertionError, match="same seed gave different estimates"):
        check_tracker(tracker, env, n_steps=3)


def test_check_tracker_catches_a_tracker_that_claims_to_observe_an_empty_frame(kit, env):
    class Claims(ParticleFilter):
        def _reset(self, observation, info):
            return dataclasses.replace(super()._reset(observation, info), observed=True)

    tracker = Claims(kit.front_end, kit.dynamics, FeatureLikelihood(kit.front_end), n_particles=30, rng=0)
    with pytest.raises(AssertionError, match="reset on an empty silhouette: the estimate says observed=True"):
        check_tracker(tracker, env, n_steps=3)


def test_check_tracker_catches_an_action_outside_the_action_space(kit, env):
    class Unwrapped(ParticleFilter):  # an angle a full turn on: the same pose, not an action the env takes
        def _step(self, observation):
            estimate = super()._step(observation)
            pose = estimate.pose.copy()
            pose[2] += 2 * np.pi if pose[2] < 0 else -2 * np.pi
            return dataclasses.replace(estimate, pose=pose)

    class UnwrappedAtReset(ParticleFilter):  # the first pose, which callers send as the first action
        def _reset(self, observation, info):
            estimate = super()._reset(observation, info)
            pose = estimate.pose.copy()
            pose[2] += 2 * np.pi if pose[2] < 0 else -2 * np.pi
            return dataclasses.replace(estimate, pose=pose)

    outside = r"the pose lies outside the env's action space at entries \[2\]"
    for cls, where in ((Unwrapped, "step 1"), (UnwrappedAtReset, "reset")):
        tracker = cls(kit.front_end, kit.dynamics, FeatureLikelihood(kit.front_end), n_particles=30, rng=0)
        with pytest.raises(AssertionError, match=f"{where}: {outside}"):
            check_tracker(tracker, env, n_steps=3)


def test_check_tracker_compares_the_estimates_themselves_and_what_step_returns(kit, env):
    """Differences below float32 (which act's actions hid) fail the same-seed check, a step that
    returns something other than what it keeps fails, and so does too short a check."""

    class Jittery(ParticleFilter):  # weights that differ run to run, far below float32's resolution
        runs = 0

        def _reset(self, observation, info):
            Jittery.runs += 1
            estimate = super()._reset(observation, info)
            return dataclasses.replace(estimate, pose=estimate.pose + 1e-12 * Jittery.runs)

    class Forgetful(ParticleFilter):
        def step(self, observation):
            return dataclasses.replace(super().step(observation))  # a copy, not tracker.last

    make = lambda cls: cls(kit.front_end, kit.dynamics, FeatureLikelihood(kit.front_end), n_particles=30, rng=0)  # noqa: E731
    with pytest.raises(AssertionError, match="the same seed gave different estimates at frame 0"):
        check_tracker(make(Jittery), env, n_steps=2)
    with pytest.raises(AssertionError, match="step 1: tracker.last is not the Estimate step returned"):
        check_tracker(make(Forgetful), env, n_steps=2)
    with pytest.raises(ValueError, match="n_steps must be a whole number of at least 2"):
        check_tracker(make(ParticleFilter), env, n_steps=1)


def test_check_tracker_catches_a_tracker_that_does_not_recover_from_dropped_frames(kit, env):
    """One empty frame was all it checked: a NaN after two in a row, or a tracker that stops
    observing after one, passed."""

    class NaNOnSecondBlank(PerFrameSMA):
        def _reset(self, observation, info):
            self.blanks = 0
            return super()._reset(observation, info)

        def _step(self, observation, **kwargs):
            estimate = super()._step(observation, **kwargs)
            self.blanks = 0 if estimate.observed else self.blanks + 1
            if self.blanks < 2:
                return estimate
            return dataclasses.replace(estimate, pose=np.full_like(estimate.pose, np.nan))

    class StaysBlind(PerFrameSMA):  # observed=False from the first empty frame on
        def _step(self, observation, **kwargs):
            estimate = super()._step(observation, **kwargs)
            blind = self.last is not None and not self.last.observed
            return dataclasses.replace(estimate, observed=False) if blind else estimate

    with pytest.raises(AssertionError, match="step 3: expected a finite pose"):
        check_tracker(NaNOnSecondBlank(kit.front_end, "mo"), env)
    with pytest.raises(AssertionError, match="step 5: the tracker did not observe the silhouette 1 step"):
        check_tracker(StaysBlind(kit.front_end, "mo"), env)


def test_check_tracker_passes_a_still_subject_and_the_envs_own_dropped_frames(kit):
    """A pose repeated after the empty frames (a subject standing still) is no fault, nor is a
    frame the env's corruption drops after them (severe drops 5 %: at step 5 of seed 22's episode)."""
    from sma_env import builtin_clip
    from sma_env.clip import Clip

    walk = builtin_clip("walk")
    still = Clip("still", walk.skeleton, walk.root_positions[[0] * 30], walk.rotations[[0] * 30], 30.0)
    with SilhouettePoseEnv(clips=[still], viewpoints=4) as env:
        for name in ("sma_mo", "kalman_ar2"):
            check_tracker(_tracker(name, kit, env), env)
    with SilhouettePoseEnv(clips=["walk"], viewpoints=4, corruption="severe") as env:
        check_tracker(_tracker("sma_mo", kit, env), env, seed=22)


@pytest.mark.parametrize(
    "damage, message",
    [
        (lambda e, run: {"weights": np.array([np.nan])}, "weights or an effective sample size without particles"),
        (lambda e, run: {"state": np.zeros_like(e.state)}, "the state is not the pose's"),
        (lambda e, run: {"covariance": (1 + 1e-12 * run) * np.eye(len(e.state))}, r"frame 0 \(covariance\)"),
    ],
    ids=["weights-without-particles", "state", "covariance-differs"],
)
def test_check_tracker_checks_every_number_of_an_estimate(kit, env, damage, message):
    """Weights without particles, a state that is not the pose's, and a covariance that differs
    under the same seed all passed: only the pose, particles and weights were compared."""

    class Damaged(PerFrameSMA):
        runs = 0

        def _reset(self, observation, info):
            Damaged.runs += 1
            return super()._reset(observation, info)

        def _step(self, observation, **kwargs):
            estimate = super()._step(observation, **kwargs)
            return dataclasses.replace(estimate, **damage(estimate, Damaged.runs))

    with pytest.raises(AssertionError, match=message):
        check_tracker(Damaged(kit.front_end, "mo"), env, n_steps=2)


def test_an_estimate_is_read_only_and_the_trackers_memory_is_its_own(kit, env):
    """A caller that edited a returned estimate in place edited what the per-frame baselines go
    on from at the next dropped frame."""
    observation, _ = env.reset(seed=0)
    tracker = _tracker("sma_mo", kit, env)
    tracker.reset(observation, seed=0)
    estimate = tracker.step(observation)
    with pytest.raises(ValueError, match="read-only"):
        estimate.state[:] = 3.0
    source = np.ones(3)
    copied = Estimate(pose=source, state=source[1:])
    source[:] = 0.0
    assert copied.pose.tolist() == [1.0, 1.0, 1.0] and not copied.pose.flags.writeable
    import pickle

    for kept in (pickle.loads(pickle.dumps(estimate)), copy.deepcopy(estimate)):  # as a worker's come back
        assert not kept.state.flags.writeable and np.array_equal(kept.state, estimate.state)


def test_check_tracker_asks_for_last_of_a_tracker_without_it(env):
    class Bare:
        name = "bare"

        def reset(self, observation, info=None, *, seed=None): ...
        def step(self, observation): ...
        def act(self, observation): ...

    with pytest.raises(AssertionError, match="a tracker needs 'last'; Bare has none"):
        check_tracker(Bare(), env)


@pytest.mark.parametrize(
    "damage, message",
    [
        (lambda e: {"best_pose": np.full_like(e.best_pose, np.nan)}, "expected a finite best_pose"),
        (lambda e: {"log_likelihood": float("nan")}, "log_likelihood nan is not finite"),
        (lambda e: {"covariance": np.eye(3)}, r"covariance, got shape \(3, 3\)"),
        (
            lambda e: {"particles": np.where(np.arange(len(e.particles))[:, None] == 0, np.nan, e.particles)},
            r"expected finite \(N, \d+\) particles",
        ),
        (lambda e: {"effective_sample_size": 1.0 + 0.5 * (e.effective_sample_size - 1.0)}, "is not 1 / sum"),
    ],
    ids=["best_pose", "log_likelihood", "covariance", "particles", "ess"],
)
def test_check_tracker_catches_an_estimate_with_a_bad_extra(kit, env, damage, message):
    class Damaged(ParticleFilter):
        def _step(self, observation):
            estimate = super()._step(observation)
            return dataclasses.replace(estimate, **damage(estimate))

    tracker = Damaged(kit.front_end, kit.dynamics, FeatureLikelihood(kit.front_end), n_particles=30, rng=0)
    with pytest.raises(AssertionError, match=message):
        check_tracker(tracker, env, n_steps=2)


def test_dynamics_only_checks_the_truth_it_starts_from(kit, env):
    observation, info = env.reset(seed=0)
    tracker = _tracker("dynamics_only", kit, env)
    assert np.allclose(tracker.reset(observation, info).pose, info["pose"])
    for pose in (np.ones(10), np.full_like(info["pose"], np.nan)):
        with pytest.raises(ValueError, match=r"expected info\['pose'\] to be a finite pose vector"):
            tracker.reset(observation, {"pose": pose})
    # text failed inside NumPy, booleans passed for numbers, and an info that is no dict failed in Python
    for pose, kind in (("abc", "text"), ([True] * len(info["pose"]), "booleans")):
        with pytest.raises(ValueError, match=rf"expected info\['pose'\] as real numbers, got {kind}"):
            tracker.reset(observation, {"pose": pose})
    for odd in ("pose", 5):
        expected = f"expected info as the env's info dict or None, got a {type(odd).__name__}"
        with pytest.raises(ValueError, match=expected):
            tracker.reset(observation, odd)


def test_step_before_reset_raises(kit, env):
    tracker = _tracker("sma_mo", kit, env)
    with pytest.raises(RuntimeError, match="before reset"):
        tracker.step(np.zeros((128, 64), np.uint8))


def test_a_failed_reset_leaves_no_track_to_step_on(kit, env):
    """A reset whose first frame is refused must not leave the previous episode's track running."""
    tracker = _tracker("sma_mo", kit, env)
    observation, info = env.reset(seed=0)
    tracker.reset(observation, info)
    tracker.step(observation)
    with pytest.raises(ValueError, match=r"expected pixel values 0 \(background\) or 255"):
        tracker.reset(np.ones((96, 48), np.uint8))  # 0/1 pixels, which the features refuse
    with pytest.raises(RuntimeError, match="before reset"):
        tracker.step(np.zeros((96, 48), np.uint8))


def test_bad_observation_raises(kit, env):
    tracker = _tracker("sma_mo", kit, env)
    with pytest.raises(ValueError, match=r"silhouette of shape \(H, W\)"):
        tracker.reset(np.zeros((2, 128, 64), np.uint8))
    with pytest.raises(ValueError, match="finite silhouette"):
        tracker.reset(np.full((128, 64), np.nan))
    negative = -np.full((128, 64), 255, np.int64)  # would have read as an empty, dropped frame
    with pytest.raises(ValueError, match="no negative values"):
        tracker.reset(negative)
    tracker.reset(np.zeros((128, 64), np.uint8))
    with pytest.raises(ValueError, match=r"expected a silhouette of shape \(128, 64\), the size of this episode"):
        tracker.step(np.zeros((64, 128), np.uint8))
    # A reset refused for its observation leaves no track and its seed unused: the generator runs on
    state = copy.deepcopy(tracker.rng.bit_generator.state)
    with pytest.raises(ValueError, match=r"silhouette of shape \(H, W\)"):
        tracker.reset(np.zeros((8, 8, 3), np.uint8), seed=5)
    assert tracker.last is None and tracker.rng.bit_generator.state == state
    with pytest.raises(RuntimeError, match="before reset"):
        tracker.step(np.zeros((128, 64), np.uint8))
    renderer = _tracker("sma_condensation_silhouette", kit, env)
    state = copy.deepcopy(renderer.rng.bit_generator.state)
    with pytest.raises(ValueError, match="the observed silhouette is 100 x 64 pixels and the renderer draws 128 x 64"):
        renderer.reset(np.full((100, 64), 255, np.uint8), seed=5)  # refused after the first draws
    assert renderer.last is None and renderer.rng.bit_generator.state == state
    ones = np.zeros((128, 64), np.uint8)
    for count in (3, 3000):  # a uint8 0/1 mask is refused, not taken for a dropped frame when it is small
        ones.flat[:count] = 1
        for name in ("sma_mo", "kalman_ar2", "sma_condensation"):
            with pytest.raises(ValueError, match=r"expected pixel values 0 \(background\) or 255"):
                _tracker(name, kit, env).reset(ones)


def test_speckle_and_a_0_1_mask_are_frames_like_any_other(kit, env):
    """Isolated pixels have no edge to describe: the frame counts as dropped. A float 0/1 mask is
    a silhouette like the env's 0/255 one."""
    observations, _ = _episode(env, frames=3)
    speckle = np.zeros((128, 64), np.uint8)
    speckle[10:120:6, 5:60:6] = 255
    for name in ("sma_condensation", "sma_icondensation", "kalman_ar2", "sma_mo"):
        tracker = _tracker(name, kit, env)
        first = tracker.reset(observations[0], seed=0)
        estimate = tracker.step(speckle)
        assert np.all(np.isfinite(estimate.pose)) and not estimate.observed, name
        again = _tracker(name, kit, env)
        np.testing.assert_array_equal(again.reset(observations[0] / 255.0, seed=0).pose, first.pose)


def test_bad_tracker_arguments_raise(kit, tmp_path):
    for keyword, bad, message in [
        ("alpha", 1.5, "alpha as a number in"),
        ("alpha", True, "alpha as a number in"),
        ("resample_threshold", True, "resample_threshold in"),
        ("n_particles", 500.0, "n_particles to be a whole number"),
    ]:
        with pytest.raises(ValueError, match=message):
            ParticleFilter(kit.front_end, kit.dynamics, FeatureLikelihood(kit.front_end), **{keyword: bad})
    with pytest.raises(ValueError, match="resampler in"):
        ParticleFilter(kit.front_end, kit.dynamics, FeatureLikelihood(kit.front_end), resampler="best")
    from trackers.baselines import PerFrameSMA, train_regressive

    for bad in (0, 2.5, True):
        with pytest.raises(ValueError, match="n_samples as a whole number"):
            PerFrameSMA(kit.front_end, "ms", n_samples=bad)
    poses, features = np.zeros((5, len(kit.pose_layout))), np.zeros((5, 3))
    with pytest.raises(ValueError, match="copies as a whole number"):
        train_regressive(kit.dynamics, [(poses, features)], np.random.default_rng(0), copies=0)
    with pytest.raises(
        ValueError, match="sequence 0: expected T >= 3 poses and a feature row per pose, got 5 poses and 4"
    ):
        train_regressive(kit.dynamics, [(poses, features[:4])], np.random.default_rng(0))
    with pytest.raises(ValueError, match="expected groups with frames"):
        train_regressive(kit.dynamics, [(poses, features)], np.random.default_rng(0), frames=[np.arange(5)])
    with pytest.raises(ValueError, match="expected a frame array per sequence, 1, got 2"):
        train_regressive(kit.dynamics, [(poses, features)], np.random.default_rng(0), groups=[0], frames=[[0], [1]])
    with pytest.raises(ValueError, match=r"sequence 0: expected 5 frame indices, got shape \(4,\)"):
        train_regressive(kit.dynamics, [(poses, features)], np.random.default_rng(0), groups=[0], frames=[np.arange(4)])
    with pytest.raises(ValueError, match="tracker name among"):
        make_tracker("oracle", kit)
    for name in ("sma_condensation_silhouette", "sma_condensation_fused"):
        with pytest.raises(
            ValueError, match=r"renders particles: pass render=lambda poses: .*render_poses\(poses, view\)"
        ):
            make_tracker(name, kit)
    with pytest.raises(ValueError, match="positive finite temperature"):
        FeatureLikelihood(kit.front_end, temperature=0.0)
    for bad in (True, "1"):  # True was taken for 1, "1" failed inside NumPy
        with pytest.raises(ValueError, match="positive finite temperature"):
            FeatureLikelihood(kit.front_end, temperature=bad)
    with pytest.raises(ValueError, match="expected proposal 'mixture' or 'fused', got 'optimal'"):
        ParticleFilter(kit.front_end, kit.dynamics, FeatureLikelihood(kit.front_end), proposal="optimal")
    with pytest.raises(ValueError, match="a 'mixture' proposal needs a likelihood"):
        ParticleFilter(kit.front_end, kit.dynamics, None)
    with pytest.raises(ValueError, match="process noise scale of at least 1"):
        ParticleFilter(kit.front_end, kit.dynamics, None, proposal="fused", process_noise_scale=True)
    from sma_model.persistence import load_model, save_model
    from trackers.baselines import TemporalCulling
    from trackers.sma import SMAFrontEnd

    save_model(tmp_path / "no_feedback.npz", kit.front_end.model, features=kit.front_end.codebook)
    with pytest.raises(ValueError, match="the saved SMA has no feedback function"):
        SMAFrontEnd.from_saved(load_model(tmp_path / "no_feedback.npz"))
    with pytest.raises(ValueError, match="expected method 'mo' or 'ms', got 'mean'"):
        PerFrameSMA(kit.front_end, "mean")
    for bad in (0, 2.0, True):
        with pytest.raises(ValueError, match="expected window to be a whole number >= 1"):
            TemporalCulling(kit.front_end, window=bad)
    for bad in (0.0, -2.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="error_scale to be a finite number above 0"):
            make_tracker("sma_condensation", kit, error_scale=bad)
    for bad in ("2", True, None):
        with pytest.raises(ValueError, match="error_scale to be a number above 0"):
            make_tracker("kalman_ar2", kit, error_scale=bad)
    for keyword, bad in [("reseed_margin", float("nan")), ("reseed_margin", -1.0), ("reseed_ess", float("nan"))]:
        with pytest.raises(ValueError, match=f"expected {keyword} to be"):
            ParticleFilter(kit.front_end, kit.dynamics, FeatureLikelihood(kit.front_end), **{keyword: bad})
    from trackers.baselines import KalmanTracker

    d = len(kit.dynamics.to_linear().F) // 2
    for bad, message in [
        (np.eye(3), rf"finite \({d}, {d}\) measurement covariance, got shape \(3, 3\)"),
        (-np.eye(d), "positive definite"),
        (np.eye(d) + np.triu(np.full((d, d), 0.1), 1), "symmetric"),
    ]:
        with pytest.raises(ValueError, match=message):
            KalmanTracker(kit.front_end, kit.dynamics, bad)


def test_error_scale_multiplies_the_kalman_filters_measurement_covariance(kit):
    """kalman_ar2's R is the kit's mean-output error covariance times MEAN_OUTPUT_ERROR_SCALE times
    error_scale."""
    from trackers.registry import MEAN_OUTPUT_ERROR_SCALE

    for error_scale in (1.0, 2.5):
        scaled = make_tracker("kalman_ar2", kit, error_scale=error_scale).measurement_covariance
        np.testing.assert_allclose(scaled, MEAN_OUTPUT_ERROR_SCALE * error_scale * kit.mean_output_covariance)


def _episode(env, seed=0, frames=40):
    observation, info = env.reset(seed=seed, options={"clip": 0, "view": 1, "frame": 0})
    observations, truths = [observation], [info["pose"]]
    for _ in range(frames - 1):
        observation, _, terminated, _, info = env.step(info["pose"].astype(np.float32))
        observations.append(observation)
        truths.append(info["pose"])
        if terminated:
            break
    return observations, truths


def _angle_errors(env, poses, truths):
    estimates, truth = env.unwrapped.codec.angles(np.array(poses)), env.unwrapped.codec.angles(np.array(truths))
    difference = np.abs((np.degrees(estimates - truth) + 180) % 360 - 180)
    return difference[:, env.unwrapped.codec.scored_angles].mean(axis=1)


def test_dropped_frames_stay_finite_and_tracking_recovers(kit, env):
    observations, truths = _episode(env)
    blank = np.zeros_like(observations[0])
    damaged = [blank if 10 <= t < 16 else o for t, o in enumerate(observations)]
    tracker = _tracker("sma_condensation", kit, env, n_particles=200)
    estimates = [tracker.reset(damaged[0], seed=0)] + [tracker.step(o) for o in damaged[1:]]
    assert all(np.all(np.isfinite(e.pose)) and np.all(np.isfinite(e.weights)) for e in estimates)
    assert not any(e.observed for e in estimates[10:16]) and all(e.observed for e in estimates[16:])
    errors = _angle_errors(env, [e.pose for e in estimates], truths)
    tracker = _tracker("sma_condensation", kit, env, n_particles=200)
    clean = [tracker.reset(observations[0], seed=0)] + [tracker.step(o) for o in observations[1:]]
    clean_errors = _angle_errors(env, [e.pose for e in clean], truths)
    # After the gap the track comes back to the one that never lost its frames: 0.01 degrees apart
    # on the last ten frames, where a track frozen at the gap is 0.35 off (2026-12-22).
    assert abs(errors[-10:].mean() - clean_errors[-10:].mean()) < 0.15, (errors, clean_errors)


def test_noise_and_an_empty_first_frame_give_finite_estimates(kit, env):
    rng = np.random.default_rng(0)
    noise = np.where(rng.random((128, 64)) < 0.5, 255, 0).astype(np.uint8)
    for name in ("sma_condensation", "sma_condensation_silhouette", "sma_condensation_fused", "sma_icondensation"):
        tracker = _tracker(name, kit, env)
        estimates = [tracker.reset(np.zeros((128, 64), np.uint8), seed=1), tracker.step(noise), tracker.step(noise)]
        assert all(np.all(np.isfinite(e.pose)) for e in estimates), name


def test_sma_condensation_tracks_better_than_dynamics_alone(kit, env):
    observations, truths = _episode(env, frames=60)
    results = {}
    for name in ("sma_condensation", "dynamics_only"):
        tracker = _tracker(name, kit, env, n_particles=200)
        poses = [tracker.reset(observations[0], {"pose": truths[0]}, seed=0).pose]
        poses += [tracker.step(o).pose for o in observations[1:]]
        results[name] = _angle_errors(env, poses, truths).mean()
    assert results["sma_condensation"] < results["dynamics_only"], results


def test_silhouette_overlap_is_one_for_the_observed_pose_and_shift_invariant(env):
    observation, info = env.reset(seed=0, options={"clip": 0, "view": 0, "frame": 5})
    likelihood = SilhouetteLikelihood(lambda poses: env.render_poses(poses, 0))
    rendered = env.render_poses(info["pose"][None], 0)
    assert likelihood.observe(rendered[0], None)
    shifted = np.roll(rendered, 7, axis=1) > 0
    assert likelihood.overlap(rendered > 0)[0] == pytest.approx(1.0)
    assert likelihood.overlap(shifted)[0] == pytest.approx(1.0)
    assert likelihood.overlap(np.zeros_like(shifted))[0] == 0.0
    assert not likelihood.observe(np.zeros_like(observation), None)
    states = pose_to_state(info["pose"][None].repeat(2, axis=0))
    for render, match in (
        (lambda poses: np.full((len(poses), 128, 64), np.nan), "NaN or infinite pixels"),  # not an empty frame
        (lambda poses: env.render_poses(poses[:1], 0), r"shape \(1, 128, 64\) for 2 poses"),
    ):
        broken = SilhouetteLikelihood(render)
        broken.observe(rendered[0], None)
        with pytest.raises(ValueError, match=match):
            broken.log_likelihood(states)


class _LinearDynamics:
    """x_t = a x_{t-1} + N(0, q), one dimension."""

    def __init__(self, a, q):
        self.a, self.q = a, q
        self.noise_covariance_ = np.array([[q]])

    def predict(self, prev, prev2):
        return self.a * prev

    def sample(self, prev, prev2, rng):
        return self.a * prev + np.sqrt(self.q) * rng.standard_normal(prev.shape)

    def log_density(self, states, prev, prev2):
        return -0.5 * np.sum((states - self.a * prev) ** 2, axis=1) / self.q - 0.5 * np.log(2 * np.pi * self.q)


class _GaussianLikelihood:
    """N(z; x, r), z read off the frame's first pixel (``_linear_gaussian_run``'s encoding)."""

    def __init__(self, r):
        self.r, self.z = r, None

    def observe(self, observation, features):
        self.z = observation[0, 0] / 25.0 - 5.0
        return True

    def log_likelihood(self, states):
        return -0.5 * (states[:, 0] - self.z) ** 2 / self.r


def _gaussian(means, sds, weights=None):
    """A one-dimensional ``GaussianMixture``."""
    from trackers.sma import GaussianMixture

    means, sds = np.asarray(means, float), np.asarray(sds, float)
    weights = np.full(len(means), 1 / len(means)) if weights is None else np.asarray(weights, float)
    cholesky = sds[:, None, None]
    return GaussianMixture(means[:, None], np.log(weights), cholesky, 1 / cholesky, np.log(sds))


def _random_mixture(rng, n_components=3, dim=4):
    """A ``GaussianMixture`` over angle states with random means, weights and full covariances."""
    from trackers.sma import GaussianMixture

    means = wrap_angle(rng.uniform(-np.pi, np.pi, (n_components, dim)))
    factors = rng.standard_normal((n_components, dim, dim)) * 0.1
    covariances = factors @ factors.transpose(0, 2, 1) + 0.01 * np.eye(dim)
    cholesky = np.linalg.cholesky(covariances)
    log_weights = np.log(rng.dirichlet(np.ones(n_components)))
    log_dets = np.sum(np.log(np.diagonal(cholesky, axis1=1, axis2=2)), axis=1)
    return GaussianMixture(means, log_weights, cholesky, np.linalg.inv(cholesky), log_dets), covariances


def test_the_sma_mixture_density_is_scipys_on_wrapped_residuals():
    from scipy.stats import multivariate_normal

    rng = np.random.default_rng(4)
    mixture, covariances = _random_mixture(rng)
    states = wrap_angle(rng.uniform(-np.pi, np.pi, (50, 4)))
    expected = np.stack(
        [
            multivariate_normal(np.zeros(4), covariance).logpdf(wrap_angle(states - mean))
            for mean, covariance in zip(mixture.means, covariances, strict=True)
        ],
        axis=1,
    )
    np.testing.assert_allclose(mixture.component_log_density(states), expected, rtol=1e-10)
    np.testing.assert_allclose(mixture.component_log_density(states + 2 * np.pi), expected, rtol=1e-10)
    total = np.logaddexp.reduce(expected + mixture.log_weights[None, :], axis=1)
    np.testing.assert_allclose(mixture.log_density(states), total, rtol=1e-10)


def test_the_sma_mixture_samples_each_component_with_its_weight_and_covariance():
    """Components far apart on the first angle, so that each draw's component is plain."""
    rng = np.random.default_rng(5)
    mixture, covariances = _random_mixture(rng, n_components=2, dim=3)
    means = mixture.means.copy()
    means[:, 0] = [-1.5, 1.5]
    mixture = dataclasses.replace(mixture, means=means)
    n = 40_000
    draws = mixture.sample(n, np.random.default_rng(6))
    assert draws.tobytes() == mixture.sample(n, np.random.default_rng(6)).tobytes()
    assert np.all((draws > -np.pi) & (draws <= np.pi))
    for k, side in enumerate((draws[:, 0] < 0, draws[:, 0] >= 0)):
        share = np.exp(mixture.log_weights[k])
        assert np.mean(side) == pytest.approx(share, abs=4 * np.sqrt(share * (1 - share) / n))
        residuals = wrap_angle(draws[side] - means[k])
        np.testing.assert_allclose(residuals.mean(axis=0), 0.0, atol=0.01)
        np.testing.assert_allclose(np.cov(residuals.T), covariances[k], atol=0.004)


def _linear_gaussian_run(a, q, r, frames=15, seed=3):
    """A simulated 1-D track: its frames (z encoded in the pixels), the Kalman filter's posterior
    means from x_0 ~ N(0, 1) (filterpy), and its last posterior variance."""
    rng = np.random.default_rng(seed)
    x, zs = rng.standard_normal(), []
    for _ in range(frames):
        x = a * x + np.sqrt(q) * rng.standard_normal()
        zs.append(x + np.sqrt(r) * rng.standard_normal())
    observations, measured = _encoded_frames(zs)
    kf = KalmanFilter(dim_x=1, dim_z=1)
    kf.x, kf.P, kf.F, kf.H = np.zeros(1), np.eye(1), np.array([[a]]), np.eye(1)
    kf.Q, kf.R = np.array([[q]]), np.array([[r]])
    return observations, measured, _kalman_means(kf, measured), kf.P[0, 0]


def _encoded_frames(zs):
    """Frames carrying each measurement z in their pixels (as ``_GaussianLikelihood`` reads them),
    and the quantised measurements they carry."""
    observations = [np.full((2, 2), np.uint8(np.clip(round((z + 5.0) * 25.0), 0, 255))) for z in zs]
    return observations, [o[0, 0] / 25.0 - 5.0 for o in observations]


def _kalman_means(kf, measured):
    """filterpy's posterior means of the first state entry: an update on the first measurement,
    then a predict and an update on each next one."""
    kf.update(np.array([measured[0]]))
    means = [kf.x[0]]
    for z in measured[1:]:
        kf.predict()
        kf.update(np.array([z]))
        means.append(kf.x[0])
    return np.array(means)


class _FrontEnd:
    """Starts from ``start`` (the prior N(0, 1)); after that its posterior is ``posterior(z)`` of the frame's z."""

    mean_features_ = None

    def __init__(self, posterior=None, start=(0.0, 1.0)):
        self.started, self.posterior_of, self.start = False, posterior, _gaussian([start[0]], [start[1]])

    def features(self, observation):
        return np.array([observation[0, 0] / 25.0 - 5.0])

    def posterior(self, features):
        if not self.started:
            self.started = True
            return self.start
        return self.posterior_of(features[0])


def test_a_tracker_runs_on_one_blas_thread_and_gives_the_callers_count_back():
    from threadpoolctl import threadpool_info, threadpool_limits

    def blas_threads():
        return [lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"]

    seen = []

    class Recording(_GaussianLikelihood):
        def log_likelihood(self, states):
            seen.append(blas_threads())
            return super().log_likelihood(states)

    observations, *_ = _linear_gaussian_run(0.9, 0.2, 0.5, frames=3)
    pf = ParticleFilter(
        _FrontEnd(), _LinearDynamics(0.9, 0.2), Recording(0.5), n_particles=50, alpha=0.0, reseed_margin=None, rng=0
    )
    with threadpool_limits(limits=2, user_api="blas"):
        outer = blas_threads()
        pf.reset(observations[0])
        pf.step(observations[1])
        assert blas_threads() == outer
    assert len(seen) == 2 and all(threads == [1] * len(outer) for threads in seen), (seen, outer)


def test_particle_filter_matches_a_kalman_filter_on_a_linear_gaussian_model():
    """A bootstrap filter with linear-Gaussian dynamics and a Gaussian likelihood estimates the
    same posterior mean as the Kalman filter, within a few Monte-Carlo standard errors."""
    a, q, r = 0.9, 0.2, 0.5
    observations, _, kalman, variance = _linear_gaussian_run(a, q, r)
    n = 4000
    pf = ParticleFilter(
        _FrontEnd(), _LinearDynamics(a, q), _GaussianLikelihood(r), n_particles=n, alpha=0.0, reseed_margin=None, rng=0
    )
    means = [pf.reset(observations[0]).state[0]] + [pf.step(o).state[0] for o in observations[1:]]
    # the circular mean equals the ordinary mean to O(var^2) at these small angles; five Monte-Carlo
    # standard errors of an ideal sampler (a filter with R 1.5 times too large is 0.117 off)
    standard_error = np.sqrt(variance / n)
    assert np.max(np.abs(np.array(means) - kalman)) < 5 * standard_error + 0.01, (means, kalman)


def test_the_importance_correction_undoes_a_biased_sma_proposal():
    """ICondensation with a third of the particles drawn from an SMA posterior that points 0.6 away
    from each measurement: weighed by p(x | x_{t-1}) / q_mix(x) they still estimate the Kalman
    filter's posterior mean. (Without the correction, or with alpha and 1 - alpha swapped, they
    do not: each fails this test, checked by editing the filter on 2026-12-22.)"""
    a, q, r = 0.9, 0.2, 0.5
    observations, _, kalman, variance = _linear_gaussian_run(a, q, r)
    n = 8000
    front_end = _FrontEnd(lambda z: _gaussian([z + 0.6], [0.4]))
    pf = ParticleFilter(
        front_end, _LinearDynamics(a, q), _GaussianLikelihood(r), n_particles=n, alpha=0.3, reseed_margin=None, rng=0
    )
    means = [pf.reset(observations[0]).state[0]] + [pf.step(o).state[0] for o in observations[1:]]
    standard_error = np.sqrt(variance / n) * 3  # three times the ideal: the proposal wastes particles
    assert np.max(np.abs(np.array(means) - kalman)) < 5 * standard_error + 0.01, (means, kalman)


class _SecondOrderLinear:
    """x_t = x_{t-1} + c (x_{t-1} - x_{t-2}) + N(0, q), one dimension: it reads x_{t-2}."""

    def __init__(self, c, q):
        self.c, self.q = c, q
        self.noise_covariance_ = np.array([[q]])

    def predict(self, prev, prev2):
        return prev + self.c * (prev - prev2)

    def sample(self, prev, prev2, rng):
        return self.predict(prev, prev2) + np.sqrt(self.q) * rng.standard_normal(prev.shape)

    def log_density(self, states, prev, prev2):
        residuals = states - self.predict(prev, prev2)
        return -0.5 * np.sum(residuals**2, axis=1) / self.q - 0.5 * np.log(2 * np.pi * self.q)


def test_the_importance_correction_holds_with_second_order_dynamics():
    """The weight of an SMA draw is that of the pair (x_t, its parent's x_t); the draw used to go on
    with its parent's velocity instead, which the first-order test above cannot see. With half the
    particles from a biased SMA, the filter's means are the exact (stacked-state) Kalman filter's to
    within 0.012 over 15 frames; with the old x_{t-1} they were 0.064 to 0.079 off (seeds 0-2)."""
    c, q, r = 0.8, 0.05, 0.3
    rng = np.random.default_rng(3)
    prev = x = rng.standard_normal()
    measured = []
    for _ in range(15):
        prev, x = x, x + c * (x - prev) + np.sqrt(q) * rng.standard_normal()
        measured.append(x + np.sqrt(r) * rng.standard_normal())
    observations, measured = _encoded_frames(measured)
    kf = KalmanFilter(dim_x=2, dim_z=1)  # the state (x_t, x_{t-1}); the filter starts at rest: x_{-1} = x_0
    kf.x, kf.P = np.zeros(2), np.ones((2, 2))
    kf.F, kf.H = np.array([[1 + c, -c], [1.0, 0.0]]), np.array([[1.0, 0.0]])
    kf.Q, kf.R = np.diag([q, 0.0]), np.array([[r]])
    kalman = _kalman_means(kf, measured)
    front_end = _FrontEnd(lambda z: _gaussian([z + 0.6], [0.4]))
    pf = ParticleFilter(front_end, _SecondOrderLinear(c, q), _GaussianLikelihood(r), n_particles=20_000, alpha=0.5,
                        reseed_margin=None, rng=0)  # fmt: skip
    means = [pf.reset(observations[0]).state[0]] + [pf.step(o).state[0] for o in observations[1:]]
    # the ideal sampler's standard error is 0.0028 (posterior sd 0.40 over sqrt(20,000))
    assert np.max(np.abs(np.array(means) - kalman)) < 0.03, (means, kalman)


def test_the_fused_proposal_draws_from_the_exact_product_of_dynamics_and_sma():
    """From one state, the fused proposal's particles follow N(x; m, Q) sum_k pi_k N(x; mu_k, S_k)
    normalised: component k with probability ∝ pi_k N(mu_k; m, Q + S_k), then the Kalman update of
    m towards mu_k. The components' covariances differ, so their determinants matter."""
    from scipy.stats import norm

    a, q = 0.9, 0.04
    mus, sds, pis = np.array([0.1, 0.4]), np.array([0.05, 0.3]), np.array([0.5, 0.5])
    front_end = _FrontEnd(lambda z: _gaussian(mus, sds, pis), start=(0.2, 1e-6))  # starts at 0.2
    pf = ParticleFilter(
        front_end, _LinearDynamics(a, q), None, n_particles=20_000, proposal="fused", reseed_margin=None, rng=0
    )
    frame = np.zeros((2, 2), np.uint8)
    pf.reset(frame)
    estimate = pf.step(frame)
    m = a * 0.2
    weights = pis * norm.pdf(mus, m, np.sqrt(q + sds**2))
    weights /= weights.sum()
    gains = q / (q + sds**2)
    component_means = m + gains * (mus - m)
    exact_mean = weights @ component_means
    exact_sd = np.sqrt(weights @ (gains * sds**2 + component_means**2) - exact_mean**2)  # (1 - K) Q = K S
    particles = estimate.particles[:, 0]
    np.testing.assert_allclose(estimate.weights, 1 / len(particles), rtol=1e-4)  # all from one state
    assert np.mean(particles) == pytest.approx(exact_mean, abs=4 * exact_sd / np.sqrt(len(particles)))
    assert np.std(particles) == pytest.approx(exact_sd, rel=0.03)


def test_both_proposals_reseed_when_the_effective_sample_size_collapses():
    """``reseed_ess`` re-draws every particle from the SMA, whichever the proposal; at N + 1 the
    effective sample size (at most N) is always collapsed, at 0 never."""
    frame = np.zeros((2, 2), np.uint8)
    for proposal, likelihood in (("mixture", _GaussianLikelihood(0.5)), ("fused", None)):
        for reseed_ess, reseeded in ((21.0, True), (0.0, False)):
            front_end = _FrontEnd(lambda z: _gaussian([z], [0.3]))
            pf = ParticleFilter(
                front_end,
                _LinearDynamics(0.9, 0.2),
                likelihood,
                n_particles=20,
                proposal=proposal,
                reseed_margin=None,
                reseed_ess=reseed_ess,
                rng=0,
            )
            pf.reset(frame)
            assert [pf.step(frame).reseeded for _ in range(3)] == [reseeded] * 3, (proposal, reseed_ess)
            assert pf.frames_reseeded == 3 * reseeded


def test_a_nan_likelihood_neither_hides_a_lost_track_nor_makes_the_frame_total_nan():
    """A plug-in likelihood that gives one particle NaN: that particle counts as impossible, and
    the filter still sees that its particles, far from the frame, lost the track."""

    class OneNaN(_GaussianLikelihood):
        def log_likelihood(self, states):
            values = super().log_likelihood(states)
            if len(states) > 1:  # a particle's, not the SMA's one hypothesis
                values[np.argmin(states[:, 0])] = np.nan
            return values

    frame = np.full((2, 2), 138, np.uint8)  # z = 0.52
    for likelihood in (_GaussianLikelihood(0.01), OneNaN(0.01)):
        pf = ParticleFilter(
            _FrontEnd(lambda z: _gaussian([z], [0.05])),
            _LinearDynamics(1.0, 0.01),
            likelihood,
            n_particles=50,
            alpha=0.1,
            reseed_margin=10.0,
            rng=0,
        )
        pf.reset(frame)
        pf.states = np.full((50, 1), -2.0)  # the track is far from the frame
        pf.previous = pf.states.copy()
        estimate = pf.step(frame)
        assert estimate.reseeded, type(likelihood).__name__
        assert np.isfinite(estimate.log_likelihood) and abs(estimate.state[0] - 0.52) < 0.1


class _RejectsOnOdd(_GaussianLikelihood):
    """N(z; x, r), except that a frame of odd first pixel is one it rejects outright (-inf everywhere)."""

    def observe(self, observation, features):
        self.odd = bool(observation[0, 0] % 2)
        return super().observe(observation, features)

    def log_likelihood(self, states):
        return np.full(len(states), -np.inf) if self.odd else super().log_likelihood(states)


def test_the_fused_proposal_weighs_a_frame_its_plug_in_rejects_by_the_sma_alone():
    """The fused filter draws its particles with the SMA's mixture as a likelihood; when its plug-in
    rejects every particle, their weights must still carry that term. Parents split evenly at -1
    and +1, dynamics x_t = x_{t-1} + N(0, 0.5), the SMA saying N(1, 0.3^2): the +1 lineage's share
    is 1 / (1 + exp(-2 / 0.59)), 0.967 (it stayed 0.5 when the old weights were kept)."""

    class RejectsTheSecond(_GaussianLikelihood):
        def observe(self, observation, features):
            self.frames = getattr(self, "frames", 0) + 1
            return True

        def log_likelihood(self, states):
            return np.full(len(states), -np.inf if self.frames == 2 else 0.0)

    front_end = _FrontEnd(lambda z: _gaussian([z], [0.3]))
    pf = ParticleFilter(front_end, _LinearDynamics(1.0, 0.5), RejectsTheSecond(1.0), n_particles=4000,
                        proposal="fused", reseed_margin=None, resample_threshold=0.0, rng=1)  # fmt: skip
    pf.reset(np.full((2, 2), 125, np.uint8))
    pf.states[:2000], pf.states[2000:] = -1.0, 1.0
    pf.previous = pf.states.copy()
    estimate = pf.step(np.full((2, 2), 150, np.uint8))  # z = 1
    assert estimate.observed and not estimate.reseeded
    assert estimate.weights[2000:].sum() == pytest.approx(1 / (1 + np.exp(-2 / 0.59)), abs=0.01)


def test_a_frame_the_likelihood_rejects_outright_keeps_the_weights_and_is_not_observed():
    """When every particle's (and every SMA hypothesis') log-likelihood is -inf the frame cannot
    tell the particles apart: the weights the track had are kept (not made uniform) and the frame
    is marked unobserved, with no log-likelihood. With alpha 0 the dynamics' draws carry their
    weights unchanged; the switching filter predicts only. (The fused proposal weighs such a frame
    by the SMA alone: the next test.)"""
    from trackers.dynamics import LinearTransition
    from trackers.rbpf import SwitchingKalmanFilter

    good, rejected = np.full((2, 2), 138, np.uint8), np.full((2, 2), 139, np.uint8)
    front_end = _FrontEnd(lambda z: _gaussian([z, z + 0.5], [0.3, 0.3]))
    front_end.state_cholesky_ = np.full((2, 1, 1), 0.3)
    front_end.mean_features_ = np.zeros(1)

    class Dynamics(_LinearDynamics):
        noise_covariance_ = np.full((1, 1), 0.2)

        def to_linear(self):
            F = np.array([[self.a, 0.0], [1.0, 0.0]])
            return LinearTransition(F=F, offset=np.zeros(2), Q=np.diag([self.q, 0.0]))

    trackers = {
        "mixture, alpha 0": ParticleFilter(front_end, Dynamics(0.9, 0.2), _RejectsOnOdd(0.5), n_particles=40,
                                           alpha=0.0, reseed_margin=None, resample_threshold=0.0, rng=0),
        "mixture, alpha 0.1": ParticleFilter(front_end, Dynamics(0.9, 0.2), _RejectsOnOdd(0.5), n_particles=40,
                                             alpha=0.1, resample_threshold=0.0, rng=0),
        "switching": SwitchingKalmanFilter(front_end, Dynamics(0.9, 0.2), _RejectsOnOdd(0.5), n_particles=40,
                                           resample_threshold=0.0, rng=0),
    }  # fmt: skip
    for name, tracker in trackers.items():
        front_end.started = False
        tracker.reset(good)
        before = tracker.step(good).weights
        assert np.ptp(before) > 0, name  # weights that a uniform reset would visibly lose
        estimate = tracker.step(rejected)
        assert not estimate.observed and estimate.log_likelihood is None and not estimate.reseeded, name
        assert np.all(np.isfinite(estimate.state)) and np.all(np.isfinite(estimate.weights)), name
        if name != "mixture, alpha 0.1":  # its SMA draws are re-weighted by the importance correction
            np.testing.assert_allclose(estimate.weights, before, rtol=1e-12, err_msg=name)
        assert tracker.step(good).observed, name
    # a first frame rejected outright: uniform weights, unobserved
    front_end.started = False
    estimate = trackers["mixture, alpha 0.1"].reset(rejected)
    assert not estimate.observed and estimate.log_likelihood is None
    np.testing.assert_allclose(estimate.weights, 1 / 40)


def test_every_particle_from_the_sma_steps_without_a_warning():
    """alpha = 1 leaves the dynamics out of the mixture proposal: log(1 - alpha) is -inf, not a
    divide-by-zero warning on every frame, and the weights are the likelihood times prior over q."""
    frame = np.full((2, 2), 138, np.uint8)
    pf = ParticleFilter(_FrontEnd(lambda z: _gaussian([z], [0.3])), _LinearDynamics(0.9, 0.2), _GaussianLikelihood(0.5),
                        n_particles=20, alpha=1.0, rng=0)  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        pf.reset(frame)
        estimates = [pf.step(frame) for _ in range(3)]
    assert all(np.all(np.isfinite(e.weights)) and e.observed for e in estimates)


def test_a_process_noise_scale_below_one_is_refused():
    with pytest.raises(ValueError, match="process noise scale of at least 1"):
        ParticleFilter(_FrontEnd(), _LinearDynamics(0.9, 0.2), _GaussianLikelihood(0.5), process_noise_scale=0.5)


def test_the_filter_resamples_when_its_effective_sample_size_falls_below_half_the_particles():
    pf = ParticleFilter(_FrontEnd(), _LinearDynamics(0.9, 0.2), _GaussianLikelihood(0.5), n_particles=4, rng=0)
    for weights, resampled in [
        ([0.5, 0.45, 0.05, 0.0], False),  # effective sample size 2.20 of 4
        ([0.51, 0.49, 0.0, 0.0], True),  # 1.9992
    ]:
        pf.states = pf.previous = np.arange(4.0)[:, None] / 10
        with np.errstate(divide="ignore"):
            pf.log_weights = np.log(weights)
        estimate = pf._finish(None, observed=True, reseeded=False)
        np.testing.assert_allclose(estimate.weights, weights, atol=1e-12)
        if resampled:
            np.testing.assert_allclose(np.exp(pf.log_weights), 0.25)
            assert set(pf.states[:, 0]) <= {0.0, 0.1}
        else:
            np.testing.assert_allclose(np.exp(pf.log_weights), weights, atol=1e-12)
            np.testing.assert_allclose(pf.states[:, 0], [0.0, 0.1, 0.2, 0.3])


def test_the_kalman_tracker_follows_its_measurements_across_the_wrap():
    """Headings rising through pi: the tracker's estimates are a Kalman filter's on the unwrapped
    headings, wrapped. Without the wrapped innovation it would swing back through zero."""
    from trackers.baselines import KalmanTracker
    from trackers.dynamics import LinearTransition

    headings = 2.9 + 0.1 * np.arange(8)  # 2.9 ... 3.6, past pi at the fourth frame
    F, Q, R = np.array([[2.0, -1.0], [1.0, 0.0]]), np.diag([1e-3, 0.0]), np.array([[4e-3]])

    class Dynamics:
        def to_linear(self):
            return LinearTransition(F=F, offset=np.zeros(2), Q=Q)

    class FrontEnd:
        mean_features_ = None

        def features(self, observation):
            return np.array([float(observation[0, 0])])

        def mean_output(self, features):
            h = headings[int(features[0])]
            return np.array([np.cos(h), np.sin(h)]), 0

    tracker = KalmanTracker(FrontEnd(), Dynamics(), R)
    frames = [np.full((2, 2), t, np.uint8) for t in range(len(headings))]
    estimates = [tracker.reset(frames[0])] + [tracker.step(frame) for frame in frames[1:]]

    kf = KalmanFilter(dim_x=2, dim_z=1, dim_u=1)
    kf.F, kf.B, kf.Q, kf.H, kf.R = F, np.zeros((2, 1)), Q, np.array([[1.0, 0.0]]), R
    kf.x, kf.P = np.full(2, headings[0]), np.full((2, 2), R[0, 0]) + 1e-6 * np.eye(2)
    expected = [headings[0]]
    for h in headings[1:]:
        kf.predict(u=np.ones(1))
        kf.update(np.array([h]))
        expected.append(kf.x[0])
    np.testing.assert_allclose([e.state[0] for e in estimates], wrap_angle(np.array(expected)), atol=1e-9)
    assert estimates[-1].state[0] < 0  # it went round, past pi


def test_circular_mean_across_the_wrap():
    states = np.array([[np.pi - 0.1], [-np.pi + 0.1]])
    assert abs(abs(circular_mean(states, np.array([0.5, 0.5]))[0]) - np.pi) < 1e-9


def test_kit_round_trips_through_its_files(kit, tmp_path, env):
    save_kit(kit, tmp_path / "kit")
    loaded = load_kit(tmp_path / "kit")
    observations, _ = _episode(env, frames=6)

    def run(name, which):
        tracker = make_tracker(name, which, n_particles=40, rng=0)
        return [tracker.reset(observations[0], seed=0)] + [tracker.step(o) for o in observations[1:]]

    # a few frames, not only the reset: the dynamics and the regressors act from the second frame
    for name in ("sma_condensation", "kalman_ar2", "regressive", "condensation_discriminative"):
        for a, b in zip(run(name, kit), run(name, loaded), strict=True):
            assert isinstance(b, Estimate)
            np.testing.assert_array_equal(a.pose, b.pose)
    (tmp_path / "kit" / "kit.npz").write_bytes(b"not a zip file")
    with pytest.raises(ValueError, match="not a readable tracker kit"):
        load_kit(tmp_path / "kit")


@pytest.mark.parametrize("error_scale", [1.0, 6.0])
def test_switching_kalman_filter_with_one_hypothesis_is_the_kalman_filter(error_scale):
    """With a single SMA hypothesis every particle makes the same choice, so the Rao-Blackwellised
    filter's mean must be filterpy's Kalman filter's, exactly (up to rounding); with ``error_scale``
    c, filterpy's with measurement noise c S."""
    from trackers.dynamics import LinearTransition
    from trackers.rbpf import SwitchingKalmanFilter
    from trackers.sma import GaussianMixture

    d, rng = 3, np.random.default_rng(5)
    a = np.eye(d) * 0.3
    F = np.block([[np.eye(d) * 2 + a, -np.eye(d) - a], [np.eye(d), np.zeros((d, d))]])
    offset = np.concatenate([rng.normal(0, 0.01, d), np.zeros(d)])
    Q = np.zeros((2 * d, 2 * d))
    Q[:d, :d] = np.diag([1e-3, 2e-3, 5e-4])
    S = np.diag([4e-3, 1e-3, 2e-3])
    measurements = np.cumsum(rng.normal(0, 0.05, (12, d)), axis=0)

    class Dynamics:
        def to_linear(self):
            return LinearTransition(F=F, offset=offset, Q=Q)

    class OneHypothesis:
        state_cholesky_ = np.linalg.cholesky(S)[None]
        mean_features_ = np.zeros(1)

        def features(self, observation):
            return np.array([float(observation[0, 0])])

        def posterior(self, features):
            chol = self.state_cholesky_
            return GaussianMixture(
                measurements[int(features[0])][None], np.zeros(1), chol, np.linalg.inv(chol), np.zeros(1)
            )

    frames = [np.full((2, 2), t, np.uint8) for t in range(len(measurements))]
    tracker = SwitchingKalmanFilter(OneHypothesis(), Dynamics(), n_particles=7, error_scale=error_scale, rng=0)
    means = [tracker.reset(frames[0]).state] + [tracker.step(f).state for f in frames[1:]]

    R = error_scale * S
    kf = KalmanFilter(dim_x=2 * d, dim_z=d, dim_u=1)
    kf.F, kf.B, kf.Q, kf.R = F, offset[:, None], Q, R
    kf.H = np.hstack([np.eye(d), np.zeros((d, d))])
    kf.x = np.concatenate([measurements[0], measurements[0]])
    kf.P = np.block([[R, R], [R, R]]) + 1e-9 * np.eye(2 * d)
    expected = [kf.x[:d].copy()]
    for z in measurements[1:]:
        kf.predict(u=np.ones(1))
        kf.update(z)
        expected.append(kf.x[:d].copy())
    np.testing.assert_allclose(np.array(means), np.array(expected), atol=1e-9)


def _strict_json(text):
    """Parse JSON as other tools will: NaN and Infinity are not JSON."""

    def refuse(token):
        raise ValueError(f"{token} is not JSON")

    return json.loads(text, parse_constant=refuse)


def test_the_kit_summary_writes_constant_velocity_dynamics_as_strict_json():
    from trackers.dynamics import SecondOrderDynamics
    from trackers.training import dynamics_summary

    t = np.linspace(0, 4, 60)[:, None]
    sequence = np.hstack([np.sin(t), np.cos(2 * t), 0.1 * t])
    dynamics = SecondOrderDynamics(alphas=(np.inf,)).fit([sequence])
    summary = dynamics_summary(dynamics)
    assert summary["dynamics_alpha"] is None
    assert _strict_json(json.dumps(summary)) == summary


def test_compare_writes_a_report_that_names_a_winner(kit_and_folder, tmp_path, capsys):
    """The main job end to end, on the session's small kit (found in its cache, not retrained), on a
    clip it was not trained on."""
    from trackers.compare import main

    _, folder = kit_and_folder
    names = ["sma_condensation", "kalman_ar2", "sma_mo", "dynamics_only"]
    small = ["--train-views", "4", "--maps", "4", "--hidden", "8", "--components", "10", "--max-iter", "15"]
    summary = main(
        ["--train-clips", "walk", "run", *small, "--clips", "walk_circle", "--views", "2", "--seeds", "1"]
        + ["--trackers", *names, "--particles", "20", "--max-frames", "10", "--workers", "1"]
        + ["--error-scale", "3", "--corruption", "none", "--cache-dir", str(folder.parent)]
        + ["--out", str(tmp_path / "report")]
    )
    printed = capsys.readouterr().out.strip().splitlines()
    assert f"cached in {folder}" in printed[0]  # the kit was loaded, not trained again
    assert _strict_json(printed[-1]) == summary
    meta = _strict_json((tmp_path / "report" / "results.json").read_text())["meta"]
    assert meta["corruption"] is None  # "none" is recorded as no corruption, as the default is
    ran_on = meta["environment"]
    assert ran_on["packages"]["numpy"] == np.__version__ and ran_on["cores"] == os.cpu_count()
    assert [row["tracker"] for row in summary["rows"]] == names
    for row in summary["rows"]:
        assert row["mpjpe_mirror_mm"] <= row["mpjpe_mm"] and 0 <= row["lost_pct"] <= 100
    report = (tmp_path / "report" / "results.md").read_text()
    assert "| `dynamics_only` (sees the truth) |" in report and "tracks best" in report
    assert f"- ran on: {ran_on['cpu']} ({ran_on['cores']} cores" in report
    assert "at most the first 10 frames of each episode" in report  # --max-frames 10
    assert "; the SMA's error covariances x 3 beyond the default" in report  # --error-scale 3
    assert "corruption: none;" in report and "one seed, so no spread over seeds" in report
    assert "±" not in report  # one seed: no standard deviation to show
    winner = report.split("## Winner")[1].splitlines()[2]
    assert "dynamics_only" not in winner
    first, second = sorted(
        (r for r in summary["rows"] if r["tracker"] != "dynamics_only"), key=lambda r: r["angle_error_deg"]
    )[:2]
    margin = round(second["angle_error_deg"], 2) - round(first["angle_error_deg"], 2)  # as the table shows them
    assert f"`{first['tracker']}` tracks best" in winner and f"next `{second['tracker']}`" in winner
    assert f"{margin:.2f} behind" in winner
    for plot in ("error_by_frame.png", "error_by_view.png", "ess_by_frame.png", "strip.png"):
        assert (tmp_path / "report" / plot).stat().st_size > 1000
    with open(tmp_path / "report" / "results.csv") as handle:
        assert len(handle.readlines()) == 1 + len(names)
    # The table again, from the per-frame figures beside it (one seed, two views: 2 episodes)
    with np.load(tmp_path / "report" / "episodes.npz") as stored:
        assert sorted(int(stored[f"{i}/view"]) for i in range(2)) == [0, 1] and "2/view" not in stored
        for row in summary["rows"]:
            angle = np.concatenate([stored[f"{i}/{row['tracker']}/angle_error_deg"] for i in range(2)])
            mpjpe = np.concatenate([stored[f"{i}/{row['tracker']}/mpjpe_mm"] for i in range(2)])
            assert row["angle_error_deg"] == pytest.approx(angle.mean())
            assert row["lost_pct"] == pytest.approx(100 * np.mean((angle > 30) | (mpjpe > 150)))
    # The depth-mirror floor: half what the env scores the mirrors of the frames the episodes played.
    floor = _strict_json((tmp_path / "report" / "results.json").read_text())["meta"]["mirror_floors"]["walk_circle"]
    assert f"Depth-mirror floor: {floor['angle_error_deg']:.2f} degrees" in report
    env = SilhouettePoseEnv(clips=["walk_circle"], viewpoints=2, renderer="fast")
    scores = []
    for view in range(2):
        mirrored = env.codec.depth_mirror(env.frame_geometry(0, view)["poses"][:10])
        env.reset(seed=0, options={"clip": 0, "view": view})
        scores += [env.score(pose, t) for t, pose in enumerate(mirrored)]
    for metric in ("angle_error_deg", "heading_error_deg", "mpjpe_mm"):
        assert floor[metric] == pytest.approx(np.mean([s[metric] for s in scores]) / 2)


def test_compare_rejects_bad_clips_before_it_trains(tmp_path, capsys, other_skeleton_bvh):
    from trackers.compare import main

    (tmp_path / "elsewhere").mkdir()
    twin = tmp_path / "elsewhere" / other_skeleton_bvh.name  # another file of the same name
    twin.write_text(other_skeleton_bvh.read_text())
    (tmp_path / "third").mkdir()
    third = tmp_path / "third" / other_skeleton_bvh.name  # a third file of the same name, to train on
    third.write_text(other_skeleton_bvh.read_text())

    for argv, message in [
        (["--clips", str(tmp_path / "absent.bvh")], f"--clips: no such file: {tmp_path / 'absent.bvh'}"),
        (["--clips", str(tmp_path / "absent")], f"--clips: no such file or folder: {tmp_path / 'absent'}"),
        (["--train-clips", "walk", "moonwalk"], "--train-clips: expected a Clip, a .bvh path"),
        (["--train-clips", "walk", "run", "walk"], "training clips name ['builtin:walk'] more than once"),
        (["--seen-fraction", "0.5", "--clips", "moonwalk"], "--clips: expected a Clip, a .bvh path"),
        (["--seen-fraction", "0.5", "--clips", str(tmp_path / "absent.bvh")], "--clips: no such file"),
        (["--corruption", "bogus"], "--corruption: unknown corruption level"),
        (["--max-frames", "1"], "--max-frames of at least 2"),
        (["--clips", str(other_skeleton_bvh)], "the test clips' skeleton (56 pose entries) differs"),
        (["--train-clips", "walk", str(other_skeleton_bvh)], "the training clips must share a skeleton"),
        (["--clips", "walk", "walk"], "--clips names ['walk'] more than once"),
        (
            ["--clips", str(other_skeleton_bvh), str(twin), "--train-clips", str(third)],
            "test clips of distinct names, got ['renamed_walk']",
        ),
        (["--clips", "run"], "--clips: the test clips ['builtin:run'] are training clips too"),  # run trains the kit
        (["--train-clips", "walk", "run", "--clips", "walk", "--seen-fraction", "0.5"], "are training clips too"),
        (["--clips", str(twin), "--train-clips", str(twin)], f"the test clips [{str(twin)!r}] are training clips"),
        (["--trackers", "sma_mo", "kalman_ar2", "sma_mo"], "--trackers names ['sma_mo'] more than once"),
        (["--error-scale", "0"], "expected a finite number above 0, got 0"),
        (["--error-scale", "nan"], "expected a finite number above 0, got nan"),
        (["--error-scale", "-1"], "expected a finite number above 0, got -1"),
        (["--trackers", "sma_mo", "--error-scale", "2"], "--error-scale scales the trackers"),  # recorded, unused
        (["--trackers", "kalman_ar2", "--particles", "100"], "--particles sets the trackers"),
        (["--trackers", "sma_mo", "--error-scale", "1"], "--error-scale scales the trackers"),  # the default, given
        (["--trackers", "kalman_ar2", "--particles", "500"], "--particles sets the trackers"),
    ]:
        with pytest.raises(SystemExit):
            main([*argv, "--cache-dir", str(tmp_path), "--out", str(tmp_path / "report")])
        assert message in capsys.readouterr().err
    (tmp_path / "a file").write_text("")
    for out in (tmp_path / "a file", tmp_path / "a file" / "report"):  # fails before the episodes, not after
        with pytest.raises(SystemExit):
            main(["--cache-dir", str(tmp_path), "--out", str(out)])
        assert f"argument --out: {out}" in capsys.readouterr().err
    assert not list(tmp_path.glob("trackers-*"))  # no kit was trained


def test_compare_can_train_on_the_first_part_of_the_test_clips(tmp_path, capsys):
    """--seen-fraction: the kit is trained with the test clip's first half, episodes play the rest."""
    from sma_env import builtin_clip
    from trackers.compare import main
    from trackers.training import kit_key

    small = ["--train-views", "2", "--maps", "2", "--hidden", "4", "--components", "6", "--max-iter", "5"]
    summary = main(
        ["--train-clips", "run", *small, "--clips", "walk", "--seen-fraction", "0.5", "--views", "1"]
        + ["--seeds", "1", "--trackers", "sma_mo", "--max-frames", "4", "--workers", "1", "--kit-seed", "3"]
        + ["--cache-dir", str(tmp_path), "--out", str(tmp_path / "report")]
    )
    half = round(0.5 * builtin_clip("walk").n_frames)
    assert [row["clip"] for row in summary["rows"]] == [f"walk[{half}:]"]
    meta = json.loads((tmp_path / "report" / "results.json").read_text())["meta"]
    assert meta["train_clips"] == ["run", f"walk[:{half}]"] and meta["seen_fraction"] == 0.5
    assert meta["settings"]["seed"] == 3
    report = (tmp_path / "report" / "results.md").read_text()
    assert f"walk[{half}:]" in report and "kit seed 3" in report
    for fraction, message in (
        ("0.01", "fewer than 3 frames before it"),  # too short a first part
        ("1.0", "--seen-fraction: expected a fraction strictly between 0 and 1, got 1.0"),
    ):
        with pytest.raises(SystemExit):
            main(["--clips", "walk", "--seen-fraction", fraction, "--cache-dir", str(tmp_path)])
        assert message in capsys.readouterr().err, fraction
    # Clip objects enter the kit's cache key by content, not by name
    walk = builtin_clip("walk")
    first, _ = walk.split(10)
    other, _ = walk.slice(1).split(10)
    assert first.name == other.name and kit_key([first], SMALL) != kit_key([other], SMALL)


def test_the_kit_key_follows_the_training_code(tmp_path, monkeypatch):
    """Editing a module that trains the kit gives a new key, so no stale kit is read back."""
    import trackers.training as training

    (tmp_path / "kit_step.py").write_text("SCALE = 1.0\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(training, "TRAINING_MODULES", (*training.TRAINING_MODULES, "kit_step"))
    before = training.kit_key(["walk"], SMALL)
    assert training.kit_key(["walk"], SMALL) == before  # stable while nothing changes
    (tmp_path / "kit_step.py").write_text("SCALE = 2.0\n")
    assert training.kit_key(["walk"], SMALL) != before
    # and the code that renders its training pairs
    (tmp_path / "pair_step.py").write_text("WIDTH = 1\n")
    monkeypatch.setattr(training, "RENDERING_MODULES", (*training.RENDERING_MODULES, "pair_step"))
    before = training.kit_key(["walk"], SMALL)
    (tmp_path / "pair_step.py").write_text("WIDTH = 2\n")
    assert training.kit_key(["walk"], SMALL) != before


def test_every_module_that_trains_a_kit_is_in_its_key():
    """Each sma_model and trackers module that trackers.training imports, directly or not, is in
    TRAINING_MODULES (so that moving code into a new module cannot leave it out of the key), but
    for the kit header's provenance and the trackers' interface, which learn nothing."""
    import trackers.training as training

    training_code = imported_modules("trackers.training", ("sma_model", "trackers"))
    unkeyed = training_code - set(training.TRAINING_MODULES) - {"sma_model.provenance", "trackers.base"}
    assert not unkeyed, sorted(unkeyed)
    assert "sma_model.features.shape_context" in training_code  # it follows the features' package


def test_the_kit_key_follows_torchs_kernels(monkeypatch):
    """On the CMU kit torch's AVX-512 kernels train another kit than its AVX2 ones (which
    sma_env.CPU_LIMITS keeps an AVX-512 machine to), so a kit of other kernels is not this one."""
    import torch

    from trackers.training import kit_key

    before = kit_key(["walk"], SMALL)
    monkeypatch.setattr(torch.backends.cpu, "get_cpu_capability", lambda: "AVX512-other")
    assert kit_key(["walk"], SMALL) != before


def test_the_kit_key_is_the_same_whatever_the_callers_thread_counts(monkeypatch):
    """The kit trains on sma_model.threads' counts, not the caller's (a program run with
    OMP_NUM_THREADS=1 found another key and trained another kit, 4.33 against 6.58 degrees for
    sma_mo on one episode), and its key holds the counts it trains on."""
    import functools

    import torch
    from threadpoolctl import threadpool_limits

    import trackers.training as training
    from sma_model.threads import training_threads

    before = training.kit_key(["walk"], SMALL)  # the tests' caller runs one thread of each (conftest)
    callers = torch.get_num_threads()
    torch.set_num_threads(3)
    try:
        with threadpool_limits(limits=3, user_api="blas"):
            assert training.kit_key(["walk"], SMALL) == before
        assert torch.get_num_threads() == 3  # the caller's count given back
    finally:
        torch.set_num_threads(callers)
    monkeypatch.setattr(training, "training_threads", functools.partial(training_threads, 1))
    assert training.kit_key(["walk"], SMALL) != before


def test_a_kit_trains_on_the_training_threads_and_gives_the_callers_back(tmp_path, monkeypatch):
    """train_kit runs on the counts its key holds, whatever the caller's (here one of each)."""
    import torch
    from threadpoolctl import threadpool_info

    import trackers.training as training
    from sma_model.threads import TRAINING_THREADS

    def counts():
        return torch.get_num_threads(), {lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"}

    seen = []

    def fit_features(*args, **kwargs):  # the first step after the rendering: note the counts, stop
        seen.append(counts())
        raise RuntimeError("stopped after the rendering")

    callers = counts()
    monkeypatch.setattr(training, "fit_features", fit_features)
    with pytest.raises(RuntimeError, match="stopped"):
        training.train_kit(["walk"], KitSettings(views=1), cache_dir=tmp_path, progress=False)
    assert seen == [(TRAINING_THREADS, {TRAINING_THREADS})] and counts() == callers


def test_eq8s_ridge_with_too_few_clips_holds_out_frames_from_every_view(kit, monkeypatch):
    """Its sequences are one clip from one view each, so contiguous blocks of them would hold out
    views of frames whose other views stay in training. Two clips alone are too few groups, and
    are refused as the ridge refuses them; with the frames, runs of frames hold out every view."""
    from sma_model.ridge import folds
    from trackers import baselines

    seen = []
    real_fit = baselines.RidgePoseRegressor.fit

    def fit(self, inputs, targets, groups=None):  # the real fit, with the folds it was given noted
        seen.append(groups)
        return real_fit(self, inputs, targets, groups=groups)

    monkeypatch.setattr(baselines.RidgePoseRegressor, "fit", fit)
    rng = np.random.default_rng(0)
    sequences = [(rng.normal(0, 0.1, (12, len(kit.pose_layout))), rng.normal(size=(12, 3))) for _ in range(6)]
    clips, frames = [0, 0, 0, 1, 1, 1], [np.arange(12)] * 6
    with pytest.raises(ValueError, match="at least n_folds=5 groups to cross-validate over, got 2"):
        baselines.train_regressive(kit.dynamics, sequences, np.random.default_rng(1), copies=1, groups=clips)
    baselines.train_regressive(kit.dynamics, sequences, np.random.default_rng(1), copies=1, groups=clips, frames=frames)
    pair_clip, pair_frame = np.repeat(clips, 10), np.tile(np.arange(2, 12), 6)
    for fold in folds(60, 5, seen[-1]):
        training = np.setdiff1d(np.arange(60), fold)
        held = set(zip(pair_clip[fold], pair_frame[fold]))
        assert held and not held & set(zip(pair_clip[training], pair_frame[training]))


def test_the_kit_key_follows_openblas_kernels(monkeypatch):
    """OpenBLAS's kernels (for the CPU, or OPENBLAS_CORETYPE's) move what a kit learns, and a BVH
    clip's bytes do not show them, so kernels of another name are another kit."""
    from trackers import training

    before = training.kit_key(["walk"], SMALL)
    real = training.threadpool_info

    def other_kernels():
        return [{**lib, "architecture": "Prescott"} if lib["user_api"] == "blas" else lib for lib in real()]

    monkeypatch.setattr(training, "threadpool_info", other_kernels)
    assert training.kit_key(["walk"], SMALL) != before


def test_the_kit_key_follows_the_envs_defaults(monkeypatch):
    """The env's defaults (sma_env.env, not among the rendering modules) decide the training pairs'
    pixels, so a changed default is another kit (it was the same key over other pairs)."""
    from sma_env import SilhouettePoseEnv
    from trackers.training import kit_key

    before = kit_key(["walk"], SMALL)
    defaults = list(SilhouettePoseEnv.__init__.__defaults__)
    assert defaults[2] == (128, 64)  # image_size, as if sma_env/env.py had been edited
    defaults[2] = (96, 48)
    monkeypatch.setattr(SilhouettePoseEnv.__init__, "__defaults__", tuple(defaults))
    assert kit_key(["walk"], SMALL) != before


def test_the_front_end_describes_each_frame_of_an_episode_once(kit, env):
    """compare fills the cache with every frame, then runs the trackers one after another over
    them: with a one-frame cache each tracker described every frame again."""
    front_end = copy.deepcopy(kit.front_end)
    front_end.clear_cache()  # the kit's front end may have described these frames in other tests
    described = []

    def counting(batch):
        described.append(batch[0].tobytes())
        return kit.front_end.extract(batch)

    front_end.extract = counting
    observation, info = env.reset(seed=0)
    frames = [observation] + [env.step(info["pose"])[0] for _ in range(5)]
    first = [front_end.features(frame) for frame in frames]
    again = [front_end.features(frame) for frame in frames]
    assert len(described) == 6 and all(a is b for a, b in zip(first, again))
    front_end.FEATURE_CACHE_FRAMES = 3  # the oldest is forgotten first
    front_end.clear_cache()
    for frame in frames + frames[-3:]:
        front_end.features(frame)
    assert len(described) == 12  # the last three were still remembered


def test_mirrored_hypotheses_hold_both_sides(kit, env):
    """sma_condensation_mirrors chooses among the SMA's outputs and their depth mirrors."""
    tracker = _tracker("sma_condensation_mirrors", kit, env)
    observation, _ = env.reset(seed=0, options={"view": 1})
    features = kit.front_end.features(observation)
    means, log_weights = tracker._hypotheses(features)
    posterior = kit.front_end.posterior(features)
    k = len(posterior.means)
    assert means.shape == (2 * k, posterior.means.shape[1])
    np.testing.assert_allclose(np.exp(log_weights).sum(), 1.0)
    mirrored = env.unwrapped.codec.depth_mirror(state_to_pose(posterior.means))
    np.testing.assert_allclose(wrap_angle(state_to_pose(means[k:]) - mirrored), 0.0, atol=1e-9)
    with pytest.raises(ValueError, match=r"mirror=lambda poses: env.unwrapped.codec.depth_mirror\(poses, elevation\)"):
        make_tracker("sma_condensation_mirrors", kit, render=lambda poses: env.render_poses(poses, 0))


def test_mirror_command_figures(kit):
    from trackers.mirror import measure_clip

    row = measure_clip(kit, "walk", 2)
    assert row["frames"] > 100 and row["truth_beats_mirror_pct"] > 90  # the perspective cue is there
    # the mean output's depth mirror is often the nearer of the two, the ambiguity the command
    # measures. How often moves with the kit, which moves with the CPU training it: this test's
    # small kit gave nearer 92 against 177 mm on a machine whose torch ran AVX2 kernels, 147 against
    # 166 (the mirror nearer on 29 % of frames) on one with AVX512 kernels
    assert row["mirror_nearer_pct"] > 15 and row["nearer_mm"] < 0.95 * row["mean_output_mm"]
    assert all(np.isfinite(v) for k, v in row.items() if k.endswith("_mm"))


def test_the_mirror_command_measures_every_clip_of_a_folder(kit, tmp_path, monkeypatch):
    """A folder given to --clips was measured by its first file alone, the others dropped unsaid."""
    from sma_env import builtin_clip
    from sma_env.bvh import save_bvh
    from trackers import mirror

    (tmp_path / "clips").mkdir()
    for name in ("walk", "kick"):
        save_bvh(builtin_clip(name, frame_rate=30.0).slice(0, 6), tmp_path / "clips" / f"{name}_start.bvh")
    monkeypatch.setattr(mirror, "load_or_train_kit", lambda *args, **kwargs: (kit, None))  # the kit is not tested here
    summary = mirror.main(["--clips", str(tmp_path / "clips"), "--views", "1", "--cache-dir", str(tmp_path)])
    assert [row["clip"] for row in summary["rows"]] == ["kick_start", "walk_start"]
    assert all(row["frames"] == 6 for row in summary["rows"])


def test_bench_times_every_filter(kit):
    from argparse import Namespace

    from trackers.bench import FILTERS, _measure

    cmu_clip = str(DAZ_WALK) if DAZ_WALK.is_file() else None
    figures = _measure(kit, Namespace(clip="walk", frames=4, particles=20, threads=1, cmu_clip=cmu_clip))
    assert figures["frames"] == 4 and figures["threads"] == 1
    for name in FILTERS:
        assert figures[name]["frames_per_second"] > 0
    assert figures["silhouette_likelihood_walk"]["ms"] > 0
    assert ("silhouette_likelihood_cmu_07_01_walk" in figures) == (cmu_clip is not None)
    assert _measure(kit, Namespace(clip="walk", frames=2, particles=20, threads=1, cmu_clip=None)).keys() == {
        *figures.keys()
    } - {"silhouette_likelihood_cmu_07_01_walk"}


def test_the_kit_key_follows_the_motion_of_a_built_in_clip(monkeypatch):
    """A built-in clip enters the key by its motion, so a change to the procedural motions (or to
    the BVH reader, or to resampling) is a new key, not the old kit under the same name."""
    import sma_env.specs as specs_module
    import trackers.training as training
    from sma_env.clip import Clip

    before = training.kit_key(["walk"], SMALL)
    library = dict(specs_module._builtin_library(30.0))
    walk = library["walk"]
    library["walk"] = Clip(walk.name, walk.skeleton, walk.root_positions, walk.rotations * 1.01, walk.frame_rate)
    monkeypatch.setattr(specs_module, "_builtin_library", lambda frame_rate: library)
    assert training.kit_key(["walk"], SMALL) != before


def test_lost_stretches_still_open_at_the_end_are_counted_apart():
    from trackers.report import METRICS, lost_runs, summarise

    angle = np.array([0.0, 40.0, 0.0, 40.0, 40.0])
    lost, ended, open_at_end = lost_runs(angle, np.zeros(5))
    assert lost.tolist() == [False, True, False, True, True] and ended == [1] and open_at_end == 2

    def episode(seed, angles):
        angles = np.asarray(angles, dtype=float)
        run = {metric: angles if metric == "angle_error_deg" else np.zeros_like(angles) for metric in METRICS}
        return {"clip": "walk", "seed": seed, "trackers": {"t": {**run, "ms": np.ones(len(angles)), "reseeded": 0}}}

    rows = summarise([episode(0, angle), episode(1, [40.0] * 5)], ["t"])
    assert rows[0]["frames_to_recover"] == 1.0  # the one stretch that ended
    assert rows[0]["episodes_ending_lost"] == 2 and rows[0]["lost_pct"] == 80.0


def test_the_summary_thresholds_its_std_and_the_episodes_ending_lost():
    """30 degrees and 150 mm are not lost, 30.5 and 151 are; ± is the ddof-0 std of per-seed means."""
    from trackers.report import METRICS, summarise

    def episode(seed, angles, mpjpe):
        angles, mpjpe = np.asarray(angles, dtype=float), np.asarray(mpjpe, dtype=float)
        run = {metric: np.zeros_like(angles) for metric in METRICS}
        run["angle_error_deg"], run["mpjpe_mm"] = angles, mpjpe
        return {"clip": "walk", "seed": seed, "trackers": {"t": {**run, "ms": np.ones(len(angles)), "reseeded": 0}}}

    first = episode(0, [30.0, 30.5, 0.0, 0.0, 0.0], [150.0, 0.0, 0.0, 151.0, 0.0])  # lost at frames 1 and 3
    second = episode(1, [0.0, 0.0, 0.0, 4.0], [0.0, 0.0, 0.0, 0.0])  # never lost
    row = summarise([first, second], ["t"])[0]
    assert row["lost_pct"] == pytest.approx(100.0 * 2 / 9)
    assert row["episodes_ending_lost"] == 0 and row["frames_to_recover"] == 1.0
    assert row["angle_error_deg_std"] == pytest.approx((12.1 - 1.0) / 2)  # per-seed means 12.1 and 1.0


def test_switching_kalman_filter_weighs_its_hypotheses_as_the_exact_mixture():
    """Two hypotheses on the first step, one on the second: the exact posterior is a mixture of two
    Kalman filters (filterpy's), weighted by pi_k N(mu_k; H m, H P H^T + S) and then by how well each
    predicts the next measurement. The particles' choice fractions and mean must match it."""
    from scipy.stats import norm

    from trackers.dynamics import LinearTransition
    from trackers.rbpf import SwitchingKalmanFilter
    from trackers.sma import GaussianMixture

    F = np.array([[1.5, -0.5], [1.0, 0.0]])  # x_t = 1.5 x_{t-1} - 0.5 x_{t-2}
    Q, S = np.diag([1e-2, 0.0]), 4e-3
    # Frame t's hypotheses (means, weights): one to start; two equidistant from the prediction
    # (0.1), so that only their weights 0.9 and 0.1 tell them apart; one near the second's path.
    table = [([0.1], [1.0]), ([-0.05, 0.25], [0.9, 0.1]), ([0.35], [1.0])]

    class Dynamics:
        def to_linear(self):
            return LinearTransition(F=F, offset=np.zeros(2), Q=Q)

    class FrontEnd:
        state_cholesky_ = np.sqrt(S) * np.ones((1, 1, 1))
        mean_features_ = np.zeros(1)

        def features(self, observation):
            return np.array([float(observation[0, 0])])

        def posterior(self, features):
            means, weights = table[int(features[0])]
            k = len(means)
            chol = np.repeat(self.state_cholesky_, k, axis=0)
            return GaussianMixture(np.array(means)[:, None], np.log(weights), chol, 1 / chol, np.zeros(k))

    frames = [np.full((2, 2), t, np.uint8) for t in range(3)]
    tracker = SwitchingKalmanFilter(FrontEnd(), Dynamics(), n_particles=20_000, rng=0)
    tracker.reset(frames[0])
    first, second = tracker.step(frames[1]), tracker.step(frames[2])

    start = KalmanFilter(dim_x=2, dim_z=1)
    start.F, start.Q, start.R, start.H = F, Q, np.array([[S]]), np.array([[1.0, 0.0]])
    start.x, start.P = np.array([0.1, 0.1]), np.full((2, 2), S) + 1e-9 * np.eye(2)
    start.predict()
    predicted_sd = np.sqrt(start.P[0, 0] + S)
    weights, filters = [], []
    for mean, prior in zip(*table[1]):
        kf = copy.deepcopy(start)
        kf.update(np.array([mean]))
        weights.append(prior * norm.pdf(mean, start.x[0], predicted_sd))
        filters.append(kf)
    weights = np.array(weights) / np.sum(weights)
    upper = first.particles[:, 0] > 0.1  # the particles that chose the second hypothesis
    assert np.sum(first.weights[upper]) == pytest.approx(weights[1], abs=0.01)  # 0.1; 4.5 Monte-Carlo sd
    for k, kf in enumerate(filters):
        kf.predict()
        kf.update(np.array(table[2][0]))
        weights[k] *= np.exp(kf.log_likelihood)
    weights /= weights.sum()
    exact_mean = sum(w * kf.x[0] for w, kf in zip(weights, filters))
    upper = second.particles[:, 0] > np.mean([kf.x[0] for kf in filters])
    assert weights[1] > 0.3  # the second measurement moved most of the weight: its update matters
    assert np.sum(second.weights[upper]) == pytest.approx(weights[1], abs=0.02)
    assert np.sum(second.weights * second.particles[:, 0]) == pytest.approx(exact_mean, abs=2e-3)


def test_mirror_and_bench_refuse_clips_of_another_skeleton_before_the_kit(tmp_path, capsys, other_skeleton_bvh):
    from trackers import bench, mirror

    with pytest.raises(SystemExit):
        mirror.main(["--clips", str(other_skeleton_bvh), "--cache-dir", str(tmp_path)])
    assert "differs from the training clips'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        bench.main(["--clip", str(other_skeleton_bvh), "--cache-dir", str(tmp_path)])
    assert "trained on the built-in clips" in capsys.readouterr().err
    from sma_env import builtin_clip
    from sma_env.bvh import save_bvh

    (tmp_path / "two").mkdir()
    for name in ("walk", "run"):
        save_bvh(builtin_clip(name), tmp_path / "two" / f"{name}.bvh")
    with pytest.raises(SystemExit):  # it timed the folder's first file under the folder's name
        bench.main(["--clip", str(tmp_path / "two"), "--cache-dir", str(tmp_path)])
    assert "--clip: expected one clip, got a folder of 2" in capsys.readouterr().err
    assert not list(tmp_path.glob("trackers-*"))


def test_a_damaged_cached_kit_is_trained_again_and_components_fit_the_poses(tmp_path, capsys):
    """One view of one clip spans fewer pose directions than the 20 components asked: the kit uses
    what there is. A truncated kit.npz in the cache is trained again, not an error on every run."""
    settings = KitSettings(views=1, maps=2, hidden=3, components=20, max_iter=3)
    kit, folder = load_or_train_kit(["walk"], settings, cache_dir=tmp_path, progress=False)
    assert kit.summary["pose_components"] < 20
    assert kit.front_end.model.output_components == kit.summary["pose_components"]
    assert "the training poses span" in capsys.readouterr().out
    whole = (folder / "kit.npz").read_bytes()
    (folder / "kit.npz").write_bytes(whole[: len(whole) // 2])
    with pytest.raises(ValueError, match="not a readable tracker kit"):
        load_kit(folder)
    again, _ = load_or_train_kit(["walk"], settings, cache_dir=tmp_path, progress=False)
    assert "cannot be read" in capsys.readouterr().out
    np.testing.assert_array_equal(again.mean_output_covariance, kit.mean_output_covariance)
    assert not (folder / "kit.partial.npz").exists()
    with np.load(folder / "kit.npz") as stored:  # a whole file without one of its entries: a KeyError before
        entries = {key: stored[key] for key in stored.files if key != "mean_output_covariance"}
    np.savez(folder / "kit.npz", **entries)
    with pytest.raises(ValueError, match="not a readable tracker kit \\(no entry 'mean_output_covariance'\\)"):
        load_kit(folder)
    (folder / "sma.npz").unlink()  # kit.npz without the SMA beside it: trained again too
    load_or_train_kit(["walk"], settings, cache_dir=tmp_path, progress=False)
    assert "cannot be read (no model file at" in capsys.readouterr().out and (folder / "sma.npz").exists()


@pytest.fixture
def worker_here():
    """For tests that set up compare's worker in this process: ``_start_worker`` gives torch one
    thread, as a spawned worker has, and torch's thread count is in the kit's cache key."""
    import torch

    threads = torch.get_num_threads()
    yield
    torch.set_num_threads(threads)


def test_an_episode_scores_each_estimate_against_its_own_frame_and_replays_its_seed(worker_here, kit_and_folder):
    """run_episode (what every report row is made of): frame t's estimate is scored against frame
    t's truth (recomputed here from the poses it returns), and a seed gives one corruption."""
    from sma_env import metrics
    from trackers import compare

    _, folder = kit_and_folder
    options = {"clips": ["walk"], "viewpoints": 2, "corruption": "moderate"}
    compare._start_worker(str(folder), options, ["sma_mo", "kalman_ar2"], 20)
    try:
        first, again, other = (compare.run_episode((0, 1, seed), 6) for seed in (3, 3, 4))
        codec = compare._worker["env"].codec
    finally:
        compare._worker.clear()
    for name in ("sma_mo", "kalman_ar2"):
        run = first["trackers"][name]
        angles = codec.angles(np.concatenate([run["poses"], first["truth"]]))
        expected = metrics.angle_error_deg(angles[:6], angles[6:], codec.scored_angles)
        np.testing.assert_allclose(run["angle_error_deg"], expected, atol=1e-9)
        np.testing.assert_array_equal(run["angle_error_deg"], again["trackers"][name]["angle_error_deg"])
    assert not np.array_equal(first["trackers"]["sma_mo"]["poses"], other["trackers"]["sma_mo"]["poses"])


def test_the_winner_sentence_says_ties_and_margins_within_the_spread():
    from trackers.report import winner_sentence

    def row(name, angle, std=0.1, mpjpe=100.0):
        return {"tracker": name, "angle_error_deg": angle, "angle_error_deg_std": std, "mpjpe_mm": mpjpe}

    # Level to two decimals: a tie, whichever is named first (it went to the first named), with
    # each one's MPJPE (it gave the first's alone)
    a, b = row("a", 5.001), row("b", 5.004, mpjpe=120.0)
    for order in ([a, b, row("c", 6.0)], [b, a]):
        assert winner_sentence(order, True).startswith(
            "`a` and `b` tie for best (5.00 degrees mean angle error, 100 and 120 mm MPJPE"
        )
    assert "(6.00 degrees mean angle error, 100 mm MPJPE;" in winner_sentence([row("a", 6.0), row("b", 7.0)], True)
    assert "next `c` at 6.00, 1.00 behind;" in winner_sentence([row("a", 5.001), row("b", 5.004), row("c", 6.0)], True)
    # The margin from the printed figures (5.01 - 5.00, where the unrounded one printed 0.00)
    close = [row("a", 5.004, std=2.0), row("b", 5.006)]
    assert "next `b` at 5.01, 0.01 behind, within the spread over seeds;" in winner_sentence(close, True)
    assert "within the spread" not in winner_sentence(close, False)  # one seed: no spread to compare with
    assert "within the spread" not in winner_sentence([row("a", 5.0), row("b", 6.0)], True)
    # Within the spread by the unrounded margin, though the printed one (0.01) is above it
    near = [row("a", 3.00376, std=0.005), row("b", 3.01039, std=0.00956)]
    assert "next `b` at 3.01, 0.01 behind, within the spread over seeds;" in winner_sentence(near, True)
    assert winner_sentence([row("dynamics_only", 1.0)], True).startswith("no tracker competes")


def test_each_episode_corrupts_from_a_stream_of_its_own():
    """The env's seed (which only the corruption draws from) differs per clip and view, and its
    stream is not the trackers' (they start from the seed itself)."""
    from trackers.compare import corruption_seed

    seeds = {corruption_seed(seed, clip, view) for seed in range(3) for clip in range(2) for view in range(8)}
    assert len(seeds) == 48 and corruption_seed(3, 1, 5) == corruption_seed(3, 1, 5)
    trackers = np.random.default_rng(3).random(4)
    assert not np.allclose(np.random.default_rng(corruption_seed(3, 0, 0)).random(4), trackers)


def test_each_episode_times_the_features_of_every_frame(worker_here, kit_and_folder):
    """The front end remembers frames across episodes, and two seeds' clean episodes of one clip and
    view are the same frames: each episode must still describe all of them for its features time."""
    from trackers import compare

    _, folder = kit_and_folder
    compare._start_worker(str(folder), {"clips": ["walk"], "viewpoints": 2}, ["sma_mo"], 20)
    front_end = compare._worker["kit"].front_end
    extract, described = front_end.extract, []

    def counting(batch):
        described.append(len(batch))
        return extract(batch)

    front_end.extract = counting
    try:
        for seed in (3, 4):
            compare.run_episode((0, 1, seed), 5)
    finally:
        compare._worker.clear()
    assert len(described) == 10  # 5 frames each; the second episode read them all from the cache before


def test_the_features_time_is_a_mean_over_frames_not_over_episodes(worker_here, kit_and_folder):
    """Episodes of different lengths: the report's features ms/frame weights each by its frames."""
    from trackers import compare

    _, folder = kit_and_folder
    compare._start_worker(str(folder), {"clips": ["walk"], "viewpoints": 2}, ["sma_mo"], 20)
    try:
        episodes = [compare.run_episode((0, 0, 0), 2), compare.run_episode((0, 1, 0), 6)]
    finally:
        compare._worker.clear()
    assert [e["frames"] for e in episodes] == [2, 6]
    ms = [e["features_ms"] for e in episodes]
    assert compare.features_ms_per_frame(episodes) == pytest.approx((2 * ms[0] + 6 * ms[1]) / 8)
    assert compare.features_ms_per_frame([{"features_ms": 1.0, "frames": 3}, {"features_ms": 5.0, "frames": 1}]) == 2.0


def test_an_episode_names_the_tracker_whose_pose_cannot_be_scored(worker_here, kit_and_folder, monkeypatch):
    """A tracker that answers NaN stops the comparison with an error that says which tracker and
    episode (it was the env's message alone, from inside a worker)."""
    from trackers import compare
    from trackers.baselines import PerFrameSMA

    class Diverging(PerFrameSMA):
        def _step(self, observation, first=False):
            estimate = super()._step(observation, first)
            return estimate if first else dataclasses.replace(estimate, pose=np.full_like(estimate.pose, np.nan))

    _, folder = kit_and_folder
    compare._start_worker(str(folder), {"clips": ["walk"], "viewpoints": 2}, ["sma_mo"], 20)
    monkeypatch.setattr(compare, "make_tracker", lambda name, kit, **_: Diverging(kit.front_end, "mo", rng=0))
    try:
        with pytest.raises(ValueError, match=r"^sma_mo on 'walk', view 1, seed 3, frame 1: expected"):
            compare.run_episode((0, 1, 3), 4)
    finally:
        compare._worker.clear()


def test_a_failed_episode_stops_the_comparison_and_cancels_the_queued_ones(kit_and_folder):
    """run_episodes in a spawned worker: the first job's clip does not exist, and its error comes
    back at once, naming the episode, with the episodes queued behind it cancelled, not run."""
    from trackers import compare

    _, folder = kit_and_folder
    setup = (str(folder), {"clips": ["walk"], "viewpoints": 2}, ["sma_mo"], 20)
    jobs = [(5, 0, 0)] + [(0, view, seed) for seed in range(6) for view in range(2)]
    with pytest.raises(ValueError, match=r"options\['clip'\] to be an index in \[0, 1\)") as failure:
        compare.run_episodes(jobs, setup, workers=1, max_frames=40)
    (note,) = failure.value.__notes__
    cancelled = int(re.fullmatch(r"in the episode of clip 5, view 0, seed 0; (\d+) queued episodes cancelled", note)[1])
    # All but the failed one and the few already handed to the worker (CPython's pool: one running,
    # workers + 1 in its call queue)
    assert cancelled >= len(jobs) - 6
    setup = (str(folder / "absent"), *setup[1:])  # no kit there: the worker cannot start
    with pytest.raises(BrokenProcessPool) as failure:
        compare.run_episodes(jobs[1:3], setup, workers=1, max_frames=40)
    assert failure.value.__notes__ == ["a worker process failed to start (loading the kit, say) or was killed"]


def test_fitting_the_posterior_again_forgets_the_last_frames_mixture(kit, env):
    observation, info = env.reset(seed=0)
    features, poses = [], []
    for _ in range(30):
        features.append(kit.front_end.features(observation))
        poses.append(info["pose"])
        observation, _, _, _, info = env.step(info["pose"])
    features, poses = np.array(features), np.array(poses)
    front_end, fresh = copy.deepcopy(kit.front_end), copy.deepcopy(kit.front_end)
    front_end.fit_posterior(features, poses, rng=0)
    before = front_end.posterior(features[0])
    front_end.fit_posterior(features, poses, min_variance=1.0, rng=0)
    fresh.fit_posterior(features, poses, min_variance=1.0, rng=0)
    after = front_end.posterior(features[0])
    assert not np.allclose(after.cholesky, before.cholesky)
    np.testing.assert_array_equal(after.cholesky, fresh.posterior(features[0]).cholesky)


def test_the_posterior_fit_refuses_settings_that_would_break_it(kit):
    features, poses = np.zeros((4, kit.front_end.model.n_inputs_)), np.zeros((4, kit.front_end.model.n_outputs_))
    front_end = copy.deepcopy(kit.front_end)
    for settings, message in [
        ({"shrinkage": 0.0}, "shrinkage to be a finite number above 0, got 0.0"),
        ({"min_variance": float("nan")}, "min_variance to be a finite number above 0"),
        ({"max_points": 1}, "max_points to be a whole number of at least 2, got 1"),
        ({"max_points": 2.5}, "max_points to be a whole number"),
    ]:
        with pytest.raises(ValueError, match=message):
            front_end.fit_posterior(features, poses, **settings)


def test_the_posterior_mixture_density_is_scipys():
    from scipy.stats import multivariate_normal

    from trackers.sma import GaussianMixture

    rng = np.random.default_rng(1)
    means = rng.normal(0, 0.3, (3, 2))
    factors = np.tril(rng.normal(0, 0.1, (3, 2, 2))) + 0.2 * np.eye(2)
    weights = np.array([0.5, 0.3, 0.2])
    log_dets = np.log(np.abs(np.diagonal(factors, axis1=1, axis2=2))).sum(axis=1)
    mixture = GaussianMixture(means, np.log(weights), factors, np.linalg.inv(factors), log_dets)
    states = rng.normal(0, 0.3, (10, 2))  # near the means: wrapping does not enter
    expected = np.log(sum(w * multivariate_normal(m, f @ f.T).pdf(states) for w, m, f in zip(weights, means, factors)))
    np.testing.assert_allclose(mixture.log_density(states), expected, rtol=1e-10)


def test_temporal_culling_switches_map_on_the_windowth_win_in_a_row():
    from trackers.baselines import TemporalCulling

    winners = [0, 1, 0, 1, 1, 2, 2, 2]  # the mean output's map, frame by frame

    class FrontEnd:
        mean_features_ = np.zeros(1)

        def features(self, observation):
            return np.array([float(observation[0, 0])])

        def hypotheses(self, features):
            return np.array([[1.0, 0.0, 0.1 * k] for k in range(3)])  # heading 0, one angle 0.1 k

        def mean_output(self, features, hypotheses=None):
            k = winners[int(features[0])]
            return self.hypotheses(features)[k], k

    tracker = TemporalCulling(FrontEnd(), window=2)
    frames = [np.full((2, 2), t, np.uint8) for t in range(len(winners))]
    states = [tracker.reset(frames[0]).state] + [tracker.step(frame).state for frame in frames[1:]]
    # Map 1 wins on frames 1, 3 and 4, but twice in a row only at 4; map 2 at 5 and 6.
    np.testing.assert_allclose([s[1] for s in states], [0.0, 0.0, 0.0, 0.0, 0.1, 0.1, 0.2, 0.2], atol=1e-12)


def _report(folder, seed, errors, heading=True, **meta_change):
    """A trackers.compare results.json with the given angle errors per tracker, on one clip (its
    rows without the heading column, as before 2026-12-21, unless ``heading``)."""
    meta = {
        "train_clips": ["run"],
        "train_views": 4,
        "clips": ["walk"],
        "seen_fraction": 0.0,
        "views": 2,
        "seeds": 1,
        "corruption": None,
        "particles": 20,
        "trackers": list(errors),
        "settings": {"views": 4, "maps": 4, "seed": seed},
        "environment": {"code": "c0dec0dec0de"},
    }
    meta.update(meta_change)
    rows = [
        {"tracker": name, "clip": "walk", "angle_error_deg": e, "mpjpe_mm": 10 * e, "mpjpe_mirror_mm": 9 * e}
        | {"lost_pct": 0.0}
        | ({"heading_error_deg": 4 * e} if heading else {})
        for name, e in errors.items()
    ]
    folder.mkdir()
    (folder / "results.json").write_text(json.dumps({"meta": meta, "rows": rows}))
    return folder


def test_across_kits_pools_reports_and_names_who_was_first_on_each_kit(tmp_path, capsys):
    from trackers.across_kits import main

    a = _report(tmp_path / "k0", 0, {"sma_condensation": 5.0, "kalman_ar2": 6.0, "dynamics_only": 1.0})
    b = _report(tmp_path / "k1", 1, {"sma_condensation": 6.5, "kalman_ar2": 6.0, "dynamics_only": 1.0})
    pooled = main([str(a), str(b / "results.json"), "--out", str(tmp_path / "pooled.md")])
    rows = {r["tracker"]: r for r in pooled["rows"]}
    assert rows["sma_condensation"]["angle_error_deg"] == 5.75
    assert rows["sma_condensation"]["angle_error_deg_std_over_kits"] == 0.75  # ddof 0 over the two kits
    assert rows["sma_condensation"]["mpjpe_mm"] == 57.5 and rows["sma_condensation"]["heading_error_deg"] == 23.0
    assert pooled["left_out"] == []
    assert rows["sma_condensation"]["ranks"] == [1, 2] and rows["kalman_ar2"]["ranks"] == [2, 1]
    assert rows["dynamics_only"]["ranks"] == [None, None]  # it sees the truth: not ranked
    assert pooled["winners"]["walk"] == {
        "best_mean": "sma_condensation",
        "first_on_every_kit": None,
        "first_per_kit": ["sma_condensation", "kalman_ar2"],
    }
    printed = capsys.readouterr().out.strip().splitlines()
    assert "no tracker is first on every kit" in printed[0] and _strict_json(printed[-1]) == pooled
    table = (tmp_path / "pooled.md").read_text()
    assert "| `sma_condensation` | 5.75 ± 0.75 | 5.00 - 6.50 | 23.0 ± 3.0 |" in table and "kit seeds 0, 1" in table
    c = _report(tmp_path / "k2", 2, {"kalman_ar2": 6.0, "sma_condensation": 5.5, "dynamics_only": 1.0})
    assert main([str(a), str(c)])["winners"]["walk"]["first_on_every_kit"] == "sma_condensation"  # in any order
    # A report from before the heading column: the heading is left out, the rest pooled.
    errors = {"sma_condensation": 5.5, "kalman_ar2": 6.0, "dynamics_only": 1.0}
    old = _report(tmp_path / "old", 3, errors, heading=False)
    pooled = main([str(a), str(old), "--out", str(tmp_path / "old.md")])
    rows = {r["tracker"]: r for r in pooled["rows"]}
    assert "heading_error_deg" not in rows["sma_condensation"] and rows["sma_condensation"]["mpjpe_mm"] == 52.5
    assert pooled["left_out"] == ["heading_error_deg"]
    table = (tmp_path / "old.md").read_text()
    assert "| `sma_condensation` | 5.25 ± 0.25 | 5.00 - 5.50 | - |" in table
    assert "heading_error_deg left out: some reports predate it (written before 2026-12-21)" in table


def test_across_kits_pools_the_reports_of_other_code_only_when_told(tmp_path, capsys):
    from trackers.across_kits import main

    errors = {"sma_condensation": 5.0, "kalman_ar2": 6.0}
    a = _report(tmp_path / "a", 0, errors, environment={"code": "0123456789ab"})
    b = _report(tmp_path / "b", 1, errors, environment={"code": "ba9876543210"})
    old = _report(tmp_path / "old", 2, errors, environment=None)  # written before the code was recorded
    with pytest.raises(SystemExit):
        main([str(a), str(b)])
    assert "the reports were written by different code (0123456789ab, ba9876543210;" in capsys.readouterr().err
    # Unrecorded code is not known to be one code, beside a recorded one or beside another unrecorded
    older = _report(tmp_path / "older", 3, errors, environment=None)
    for other, named in [(a, "unrecorded, 0123456789ab"), (older, "unrecorded, unrecorded")]:
        with pytest.raises(SystemExit):
            main([str(old), str(other)])
        assert f"the code that wrote the reports is unrecorded in some of them ({named})" in capsys.readouterr().err
    assert main([str(old), str(older), "--any-code", "--out", str(tmp_path / "old.md")])["codes"] == [None, None]
    assert "- project code: unrecorded (every report), pooled with --any-code" in (tmp_path / "old.md").read_text()
    pooled = main([str(a), str(b), str(old), "--any-code", "--out", str(tmp_path / "mixed.md")])
    assert pooled["codes"] == ["0123456789ab", "ba9876543210", None]
    line = "- project code: differs between the reports (0123456789ab, ba9876543210, unrecorded), pooled with"
    assert f"{line} --any-code" in (tmp_path / "mixed.md").read_text()
    same = _report(tmp_path / "same", 1, errors, environment={"code": "0123456789ab"})
    main([str(a), str(same), "--out", str(tmp_path / "same.md")])
    assert "- project code: 0123456789ab (every report)" in (tmp_path / "same.md").read_text()


def test_across_kits_refuses_reports_that_are_not_the_same_episodes(tmp_path, capsys):
    from trackers.across_kits import main

    errors = {"sma_condensation": 5.0, "kalman_ar2": 6.0}
    a = _report(tmp_path / "a", 0, errors)
    for argv, message in [
        ([a], "expected at least two reports"),
        ([a, _report(tmp_path / "same", 0, errors)], "kit seeds [0, 0] repeat"),
        ([a, _report(tmp_path / "views", 1, errors, views=4)], "the reports differ in 'views'"),
        ([a, _report(tmp_path / "short", 1, errors, max_frames=30)], "the reports differ in 'max_frames'"),
        ([a, _report(tmp_path / "maps", 1, errors, settings={"views": 4, "maps": 8, "seed": 1})], "more than the seed"),
        ([a, _report(tmp_path / "other", 1, {"sma_condensation": 5.0})], "the reports ran other trackers"),
        (
            [
                _report(tmp_path / "x1", 1, errors, error_scale=1.0),
                _report(tmp_path / "x2", 2, errors, error_scale=2.0),
            ],
            "the reports differ in 'error_scale': 1.0 against 2.0",
        ),
        ([a, _report(tmp_path / "noseed", 1, errors, settings={"views": 4, "maps": 4, "seed": "x"})], "got 'x'"),
        ([a, tmp_path / "absent"], "cannot read the report"),
        ([a, a, "--out", tmp_path / "table.txt"], "expected --out to name a .md file"),
        ([a, a, "--out", a / "results.json" / "table.md"], "results.json is a file, not a folder"),
        (  # an IndexError before
            [_report(tmp_path / f"truth{k}", k, {"dynamics_only": 9.0}) for k in range(2)],
            "the reports' trackers ['dynamics_only'] all see the truth, so none competes",
        ),
    ]:
        with pytest.raises(SystemExit):
            main([str(x) for x in argv])
        assert message in capsys.readouterr().err
    lacking = _report(tmp_path / "lacking", 1, errors)
    report = json.loads((lacking / "results.json").read_text())
    del report["rows"][0]["mpjpe_mm"]
    (lacking / "results.json").write_text(json.dumps(report))
    with pytest.raises(SystemExit):
        main([str(a), str(lacking)])
    message = "the report of kit seed 1: its row for tracker 'sma_condensation' on clip 'walk' lacks 'mpjpe_mm'"
    assert message in capsys.readouterr().err
    rowless = [_report(tmp_path / f"rowless{k}", k, errors) for k in range(2)]
    for folder in rowless:  # a row of a tracker the header names taken out of both reports
        report = json.loads((folder / "results.json").read_text())
        del report["rows"][1]
        (folder / "results.json").write_text(json.dumps(report))
    with pytest.raises(SystemExit):
        main([str(folder) for folder in rowless])
    message = "the report of kit seed 0 has no row for tracker 'kalman_ar2' on clip 'walk', which its header says"
    assert message in capsys.readouterr().err
    untold = _report(tmp_path / "untold", 1, errors)
    report = json.loads((untold / "results.json").read_text())
    del report["meta"]["trackers"]
    (untold / "results.json").write_text(json.dumps(report))
    with pytest.raises(SystemExit):
        main([str(a), str(untold)])
    assert "its 'meta' lacks ['trackers']; expected the report trackers.compare writes" in capsys.readouterr().err
    empty = _report(tmp_path / "empty", 1, errors)
    report = json.loads((empty / "results.json").read_text())
    report["rows"][1]["angle_error_deg"] = None
    (empty / "results.json").write_text(json.dumps(report))
    with pytest.raises(SystemExit):
        main([str(a), str(empty)])
    message = "its row for tracker 'kalman_ar2' on clip 'walk' has angle_error_deg = None; expected a finite number"
    assert message in capsys.readouterr().err
    fewer = _report(tmp_path / "fewer", 1, errors)
    report = json.loads((fewer / "results.json").read_text())
    report["rows"][0]["frames"] = 30  # the other report's rows have no count: None
    (fewer / "results.json").write_text(json.dumps(report))
    with pytest.raises(SystemExit):
        main([str(a), str(fewer)])
    assert "scored tracker 'sma_condensation' on clip 'walk' over [None, 30] frames" in capsys.readouterr().err
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(SystemExit):
        main([str(a), str(tmp_path / "bad.json")])
    assert "is not a report's JSON" in capsys.readouterr().err


def test_the_discriminative_likelihood_refuses_a_covariance_it_cannot_invert():
    from trackers.likelihoods import RegressorLikelihood

    with pytest.raises(ValueError, match="expected a finite covariance"):
        RegressorLikelihood(lambda features: features, np.full((2, 2), np.nan))
    with pytest.raises(ValueError, match=r"square \(d, d\) covariance"):
        RegressorLikelihood(lambda features: features, np.eye(2)[:1])
    with pytest.raises(ValueError, match="expected a symmetric covariance"):
        RegressorLikelihood(lambda features: features, np.array([[1.0, 0.9], [0.0, 1.0]]))


def test_the_kit_refuses_an_unknown_clustering():
    from trackers.training import KitSettings, train_kit

    with pytest.raises(ValueError, match="expected cluster_on 'outputs' or 'markers', got 'poses'"):
        train_kit(["walk"], KitSettings(cluster_on="poses"), progress=False)


def test_a_regressor_or_plug_in_that_fails_is_named_not_taken_for_a_dropped_frame():
    """A NaN or misshapen regressor output, or a likelihood that gives NaN for every particle or the
    wrong shape, is a ValueError; before, the first made every frame 'unobserved' without a word."""
    from trackers.condensation import log_likelihood_of
    from trackers.likelihoods import RegressorLikelihood

    frame = np.full((2, 2), 138, np.uint8)
    for output, message in [([np.nan, 0.0], "with NaN or infinite"), ([0.0], r"got shape \(1,\)")]:
        likelihood = RegressorLikelihood(lambda features, output=output: np.array(output), np.eye(2))
        with pytest.raises(ValueError, match=r"regressor to give a finite \(2,\) state.*" + message):
            likelihood.observe(frame, np.zeros(3))
    assert RegressorLikelihood(lambda features: features[:2], np.eye(2)).observe(frame, np.zeros(3))
    assert not RegressorLikelihood(lambda features: features[:2], np.eye(2)).observe(frame, None)

    class Broken(_GaussianLikelihood):
        def __init__(self, values):
            super().__init__(1.0)
            self.values = values

        def log_likelihood(self, states):
            return self.values(len(states))

    states = np.zeros((4, 1))
    with pytest.raises(ValueError, match=r"Broken.log_likelihood gave NaN for every one of 4 states"):
        log_likelihood_of(Broken(lambda n: np.full(n, np.nan)), states)
    with pytest.raises(ValueError, match=r"Broken.log_likelihood to give \(4,\) values for 4 states, got \(4, 1\)"):
        log_likelihood_of(Broken(lambda n: np.zeros((n, 1))), states)
    one_nan = log_likelihood_of(Broken(lambda n: np.r_[np.nan, np.zeros(n - 1)]), states)
    np.testing.assert_array_equal(one_nan, [-np.inf, 0, 0, 0])  # one failed particle is made impossible


def test_a_feedback_that_explains_every_hypothesis_exactly_cannot_calibrate_the_posterior(kit):
    """Costs of median 0 made the temperature grid all zeros and every weight 0 / 0 (NaN)."""
    from trackers.sma import SMAFrontEnd

    class Echo:  # zeta(h) = the frame's own features, whatever h: every cost is 0
        def __init__(self, features, n_maps):
            self.features, self.n_maps = features, n_maps
            self.noise_covariance_ = np.eye(features.shape[1])

        def transform(self, poses):
            return np.repeat(self.features, self.n_maps, axis=0)[: len(poses)]

    model = kit.front_end.model
    features = kit.front_end.mean_features_ + np.zeros((6, 1))
    poses = model.predict(features, method="mo", feedback=kit.front_end.feedback)
    front_end = SMAFrontEnd(model, Echo(features, model.n_maps), kit.front_end.extract)
    with pytest.raises(ValueError, match="costs on the training pairs have median 0"):
        front_end.fit_posterior(features, poses)
