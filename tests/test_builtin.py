"""Built-in motions: the default humanoid, plausibility of every clip, seeding and bad input."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sma_env.builtin import (
    BUILTIN_NAMES,
    JOINT_LIMITS,
    builtin_clip,
    builtin_clips,
    default_skeleton,
    make_clip,
)
from sma_env.clip import Clip

SKELETON = default_skeleton()
NAMES = (
    "pelvis", "chest", "neck", "head",
    "left_collar", "left_shoulder", "left_elbow", "left_wrist",
    "right_collar", "right_shoulder", "right_elbow", "right_wrist",
    "left_hip", "left_knee", "left_ankle", "right_hip", "right_knee", "right_ankle",
)  # fmt: skip
ANKLES = [SKELETON.index("left_ankle"), SKELETON.index("right_ankle")]
TOES = [SKELETON.n_joints + e for e, parent in enumerate(SKELETON.end_parents) if parent in ANKLES]
FEET = ANKLES + TOES
AIRBORNE_KINDS = ("run", "jump")  # the only kinds with flight phases


@pytest.fixture(scope="module")
def clips() -> dict[str, Clip]:
    return {clip.name: clip for clip in builtin_clips()}


def _points(clip: Clip) -> np.ndarray:
    """(T, J + E, 3) joint and end-site positions in metres."""
    points, _ = clip.skeleton.forward_kinematics(clip.root_positions, clip.rotations, with_end_sites=True)
    return points


def _lowest_foot(clip: Clip) -> np.ndarray:
    return _points(clip)[:, FEET, 1].min(axis=1)


def _heading_deg(clip: Clip) -> np.ndarray:
    """(T,) unwrapped heading of the root's forward (+Z) axis, degrees, positive to the left."""
    forward = Rotation.from_euler("ZXY", clip.rotations[:, 0], degrees=True).apply([0.0, 0.0, 1.0])
    return np.degrees(np.unwrap(np.arctan2(forward[:, 0], forward[:, 2])))


def _rest_pose(**angles: tuple[float, float, float]) -> np.ndarray:
    """(1, J + E, 3) positions with the root at the origin and the given joints' (Z, X, Y) angles."""
    rotations = np.zeros((1, SKELETON.n_joints, 3))
    for joint, zxy in angles.items():
        rotations[0, SKELETON.index(joint)] = zxy
    points, _ = SKELETON.forward_kinematics(np.zeros((1, 3)), rotations, with_end_sites=True)
    return points[0]


# --- the default skeleton ---------------------------------------------------------------------


def test_default_skeleton_is_the_18_joint_tree():
    assert SKELETON.names == NAMES
    parent = {name: (SKELETON.names[p] if p >= 0 else None) for name, p in zip(NAMES, SKELETON.parents, strict=True)}
    assert parent["pelvis"] is None
    assert [n for n, p in parent.items() if p == "pelvis"] == ["chest", "left_hip", "right_hip"]
    assert [n for n, p in parent.items() if p == "chest"] == ["neck", "left_collar", "right_collar"]
    for side in ("left", "right"):
        assert parent[f"{side}_wrist"] == f"{side}_elbow" and parent[f"{side}_elbow"] == f"{side}_shoulder"
        assert parent[f"{side}_ankle"] == f"{side}_knee" and parent[f"{side}_knee"] == f"{side}_hip"
    assert set(SKELETON.rotation_orders) == {"ZXY"}
    assert [SKELETON.names[p] for p in SKELETON.end_parents] == [
        "head", "left_wrist", "right_wrist", "left_ankle", "right_ankle",
    ]  # fmt: skip
    assert SKELETON.landmarks()  # every HumanEva landmark is found by name


def test_default_skeleton_stands_1_70_m_with_arms_down():
    rest = SKELETON.rest_points()
    sole = rest[TOES, 1].min()
    head_top = rest[SKELETON.n_joints, 1]
    assert head_top - sole == pytest.approx(1.70, abs=0.02)
    assert rest[:, 1].min() == pytest.approx(sole)  # nothing below the soles
    assert -sole == pytest.approx(0.95, abs=0.03)  # pelvis height above the floor
    left_hand, right_hand = rest[SKELETON.n_joints + 1], rest[SKELETON.n_joints + 2]
    assert left_hand[1] < rest[SKELETON.index("left_elbow"), 1] < rest[SKELETON.index("left_shoulder"), 1]
    assert left_hand[0] > 0 > right_hand[0]  # the body's left is +X
    assert np.all(rest[TOES, 2] > rest[ANKLES, 2] + 0.1)  # toes point forward, +Z


# --- joint limits and sign conventions --------------------------------------------------------


def test_joint_limits_cover_every_joint_and_mirror_left_and_right():
    assert set(JOINT_LIMITS) == set(NAMES)
    for limits in JOINT_LIMITS.values():
        assert all(low <= high for low, high in limits)
    for name in NAMES:
        if name.startswith("left_"):
            (z, x, y), (rz, rx, ry) = JOINT_LIMITS[name], JOINT_LIMITS[name.replace("left_", "right_")]
            assert rx == x and rz == (-z[1], -z[0]) and ry == (-y[1], -y[0])


def test_knee_flexion_within_limits_moves_the_ankle_back():
    knee, ankle = SKELETON.index("left_knee"), SKELETON.index("left_ankle")
    low, high = JOINT_LIMITS["left_knee"][1]
    assert low == 0 and high > 90  # the knee bends one way only
    bent = _rest_pose(left_knee=(0.0, 45.0, 0.0))
    assert bent[ankle, 2] < bent[knee, 2] - 0.2  # behind the knee, -Z, with the thigh vertical


def test_hip_flexion_within_limits_moves_the_knee_forward():
    knee = SKELETON.index("right_knee")
    low, high = JOINT_LIMITS["right_hip"][1]
    assert low <= -90 and high <= 30  # flexion is -X and reaches further than extension
    flexed = _rest_pose(right_hip=(0.0, -45.0, 0.0))
    assert flexed[knee, 2] > 0.25


def test_elbow_flexion_within_limits_moves_the_wrist_forward_and_up():
    elbow, wrist = SKELETON.index("right_elbow"), SKELETON.index("right_wrist")
    low, high = JOINT_LIMITS["right_elbow"][1]
    assert high == 0 and low <= -120  # the elbow bends one way only
    rest, bent = _rest_pose(), _rest_pose(right_elbow=(0.0, -100.0, 0.0))
    assert bent[wrist, 2] > bent[elbow, 2] + 0.2
    assert bent[wrist, 1] > rest[wrist, 1] + 0.2


def test_left_abduction_is_plus_z_and_right_abduction_minus_z():
    left, right = SKELETON.index("left_elbow"), SKELETON.index("right_elbow")
    raised = _rest_pose(left_shoulder=(JOINT_LIMITS["left_shoulder"][0][1], 0, 0),
                        right_shoulder=(JOINT_LIMITS["right_shoulder"][0][0], 0, 0))  # fmt: skip
    head_top = raised[SKELETON.n_joints, 1]
    assert raised[left, 1] > head_top - 0.2 and raised[right, 1] > head_top - 0.2


def test_walking_knee_flexion_lifts_the_foot_behind_the_knee(clips):
    clip = clips["walk"]
    knee, ankle = SKELETON.index("left_knee"), SKELETON.index("left_ankle")
    t = int(np.argmax(clip.rotations[:, knee, 1]))
    assert clip.rotations[t, knee, 1] > 40
    points = _points(clip)[t]
    assert points[ankle, 2] < points[knee, 2] - 0.1  # walking along +Z
    assert _points(clip)[t, [ankle, TOES[0]], 1].min() > 0.03  # the swinging foot is off the floor


# --- every built-in kind ----------------------------------------------------------------------


@pytest.mark.parametrize("name", BUILTIN_NAMES)
def test_every_kind_builds_finite_arrays_of_the_right_shapes(clips, name):
    clip = clips[name]
    assert clip.name == name and clip.source == f"builtin:{name}"
    assert clip.skeleton.same_as(SKELETON)
    assert 3.0 <= clip.duration <= 6.0 and clip.frame_rate == 30.0
    assert clip.rotations.shape == (clip.n_frames, 18, 3)
    assert clip.root_positions.shape == (clip.n_frames, 3)
    assert np.all(np.isfinite(clip.rotations)) and np.all(np.isfinite(clip.root_positions))


@pytest.mark.parametrize("name", BUILTIN_NAMES)
def test_feet_stay_on_the_ground(clips, name):
    lowest = _lowest_foot(clips[name])
    assert lowest.min() >= -0.01
    assert abs(lowest.min()) <= 0.02
    if name not in AIRBORNE_KINDS:
        assert np.abs(lowest).max() <= 0.02  # some foot supports the body in every frame


@pytest.mark.parametrize("name", BUILTIN_NAMES)
def test_standing_foot_does_not_slide(clips, name):
    """While the same foot point is lowest in two frames running, it stays put on the floor."""
    clip = clips[name]
    points = _points(clip)
    contact = np.array(FEET)[points[:, FEET, 1].argmin(axis=1)]
    grounded = _lowest_foot(clip) < 1e-6
    frames = np.flatnonzero((contact[1:] == contact[:-1]) & grounded[1:] & grounded[:-1])
    slide = points[frames + 1, contact[frames]] - points[frames, contact[frames]]
    assert len(frames) > clip.n_frames // 3
    assert np.abs(slide[:, [0, 2]]).max() < 1e-6


@pytest.mark.parametrize("name", BUILTIN_NAMES)
def test_every_angle_is_within_the_joint_limits(name):
    clip = make_clip(name, amplitude=2.0, arm_swing=2.0, phase_noise=0.2, rng=3)  # pushed to extremes
    limits = np.array([JOINT_LIMITS[joint] for joint in SKELETON.names])
    assert np.all(clip.rotations >= limits[:, :, 0] - 1e-9)
    assert np.all(clip.rotations <= limits[:, :, 1] + 1e-9)
    assert np.all(_lowest_foot(clip) >= -0.01)


def test_same_seed_gives_identical_arrays_and_another_seed_differs():
    a, b, c = (make_clip("walk", rng=seed) for seed in (7, 7, 8))
    np.testing.assert_array_equal(a.rotations, b.rotations)
    np.testing.assert_array_equal(a.root_positions, b.root_positions)
    assert not np.allclose(a.rotations, c.rotations)
    smooth = [make_clip("walk", phase_noise=0.0, rng=seed).rotations for seed in (1, 2)]
    np.testing.assert_array_equal(*smooth)
    generator = make_clip("walk", rng=np.random.default_rng(7))
    np.testing.assert_array_equal(generator.rotations, a.rotations)


def test_builtin_clips_are_seeded_one_stream_per_clip():
    first, again, other = builtin_clips(rng=5), builtin_clips(rng=5), builtin_clips(rng=6)
    assert [clip.name for clip in first] == list(BUILTIN_NAMES)
    for x, y, z in zip(first, again, other, strict=True):
        np.testing.assert_array_equal(x.rotations, y.rotations)
        assert not np.array_equal(x.rotations, z.rotations)
    np.testing.assert_array_equal(builtin_clip("run", rng=5).rotations, first[BUILTIN_NAMES.index("run")].rotations)
    assert builtin_clips(frame_rate=60.0)[0].frame_rate == 60.0


def test_frames_follow_duration_and_frame_rate():
    clip = make_clip("squat", duration=2.0, frame_rate=50.0)
    assert clip.n_frames == 101 and clip.duration == pytest.approx(2.0)


def test_zero_amplitude_stands_still_in_the_rest_pose():
    clip = make_clip("dance", amplitude=0.0, phase_noise=0.0)
    np.testing.assert_allclose(clip.rotations, 0.0, atol=1e-9)
    np.testing.assert_allclose(np.ptp(clip.root_positions, axis=0), 0.0, atol=1e-9)


# --- what each motion does --------------------------------------------------------------------


def test_walk_moves_the_root_forward_where_the_body_faces(clips):
    clip = clips["walk"]
    heading = np.radians(_heading_deg(clip))
    travel = clip.root_positions[-1] - clip.root_positions[0]
    facing = np.array([np.sin(heading[0]), 0.0, np.cos(heading[0])])
    assert travel @ facing > 0.7 * clip.duration  # at least 0.7 m/s along +Z
    assert abs(travel[0]) < 0.2
    assert np.ptp(heading) < np.radians(15)
    faster = make_clip("walk", speed=1.5, rng=0)
    assert faster.root_positions[-1, 2] > 1.3 * travel[2]
    longer = make_clip("walk", stride=1.5, rng=0)  # the same cadence, longer steps
    assert longer.root_positions[-1, 2] > 1.2 * travel[2]


def test_walk_circle_turns_more_than_half_a_turn_along_its_path(clips):
    clip = clips["walk_circle"]
    heading = _heading_deg(clip)
    assert heading[-1] - heading[0] > 180
    window = int(clip.frame_rate)  # about one gait cycle, so the sway averages out
    for start in range(0, clip.n_frames - window, window):
        chord = clip.root_positions[start + window] - clip.root_positions[start]
        path_heading = np.degrees(np.arctan2(chord[0], chord[2]))
        mean_heading = np.mean(heading[start : start + window + 1])
        assert abs((path_heading - mean_heading + 180) % 360 - 180) < 20  # facing along the path


def test_turn_keeps_the_root_in_place_while_the_heading_changes(clips):
    clip = clips["turn"]
    heading = _heading_deg(clip)
    assert heading[-1] - heading[0] > 180
    drift = clip.root_positions[:, [0, 2]] - clip.root_positions[0, [0, 2]]
    assert np.linalg.norm(drift, axis=1).max() < 0.35
    opposite = _heading_deg(make_clip("turn", turn_rate=-60.0, rng=0))
    assert opposite[-1] - opposite[0] < -180


def test_jump_and_run_leave_the_ground(clips):
    jump = _lowest_foot(clips["jump"])
    assert jump.max() > 0.05
    assert np.mean(jump > 0.05) > 0.1  # a real flight phase in each jump, not a blip
    assert _lowest_foot(clips["run"]).max() > 0.005
    assert _lowest_foot(make_clip("jump", amplitude=0.5, rng=0)).max() < jump.max()


def test_squat_lowers_the_pelvis_and_comes_back_up(clips):
    height = clips["squat"].root_positions[:, 1]
    assert height.min() < 0.75 and height[0] > 0.95
    assert height[np.argmin(height) :].max() > 0.95  # and up again after its lowest point


def test_wave_holds_one_hand_over_the_head(clips):
    points = _points(clips["wave"])
    head_top, left_hand, right_hand = (points[:, SKELETON.n_joints + e] for e in range(3))
    assert np.all(right_hand[:, 1] > head_top[:, 1])
    assert np.all(left_hand[:, 1] < 1.0)
    assert np.ptp(right_hand[:, 0]) > 0.1  # waving side to side


def test_kick_raises_one_foot_forward_while_the_other_stands(clips):
    points = _points(clips["kick"])
    right_toe, left_foot = points[:, TOES[1]], points[:, [ANKLES[0], TOES[0]], 1].min(axis=1)
    assert right_toe[:, 1].max() > 0.6
    assert right_toe[np.argmax(right_toe[:, 1]), 2] > points[np.argmax(right_toe[:, 1]), 0, 2] + 0.4
    assert np.abs(left_foot).max() < 1e-6


def test_dance_twists_the_torso_and_raises_the_arms(clips):
    clip = clips["dance"]
    chest, shoulder = SKELETON.index("chest"), SKELETON.index("left_shoulder")
    assert np.ptp(clip.rotations[:, chest, 2]) > 40  # chest twist, degrees
    assert clip.rotations[:, shoulder, 0].max() > 90  # left arm abducted above the shoulder
    knees = clip.rotations[:, [SKELETON.index("left_knee"), SKELETON.index("right_knee")], 1]
    assert knees.min() > 10  # bouncing on bent knees


# --- bad input --------------------------------------------------------------------------------


def test_unknown_names_are_rejected_with_the_known_ones():
    with pytest.raises(ValueError, match=r"unknown built-in motion 'moonwalk'.*'walk'.*'dance'"):
        builtin_clip("moonwalk")
    with pytest.raises(ValueError, match=r"unknown built-in motion 'Walk'"):
        make_clip("Walk")


@pytest.mark.parametrize(
    "params, match",
    [
        ({"duration": -1.0}, r"duration must be a positive number of seconds up to 3600, got -1"),
        ({"frame_rate": 0.0}, r"frame_rate must be a number of frames per second from 1 to 2000"),
        ({"frame_rate": True}, r"frame_rate must be a number of frames per second from 1 to 2000, got True"),
        ({"duration": "2"}, r"duration must be a positive number of seconds up to 3600, got '2'"),
        ({"duration": 10**400}, r"duration must be a positive number of seconds up to 3600, got 1000"),  # past a float
        ({"speed": -0.5}, r"speed must be a positive multiple of the natural tempo"),
        ({"amplitude": 3.0}, r"amplitude must be between 0 and 2"),
        ({"arm_swing": -0.1}, r"arm_swing must be between 0 and 2"),
        ({"stride": 2.5}, r"stride must be between 0 and 2"),
        ({"turn_rate": float("inf")}, r"turn_rate must be finite"),
        ({"phase_noise": 0.5}, r"phase_noise must be between 0 and 0.2"),
        ({"duration": float("nan")}, r"duration must be a positive number of seconds up to 3600, got nan"),
        ({"speed": "fast"}, r"speed must be a positive multiple of the natural tempo .*got 'fast'"),
        ({"speed": 1e7}, r"speed must be .* natural tempo \(1 = natural\), at most 100, got 1"),  # 3 GB before
        ({"duration": 1e9}, r"duration must be a positive number of seconds up to 3600, got 1"),
    ],
    ids=[
        "duration",
        "frame-rate",
        "frame-rate-bool",
        "duration-text",
        "duration-past-a-float",
        "speed",
        "amplitude",
        "arm-swing",
        "stride",
        "turn-rate",
        "phase-noise",
        "nan",
        "text",
        "speed-past-a-cycle-a-frame",
        "duration-past-an-hour",
    ],
)
def test_bad_parameters_are_rejected(params, match):
    with pytest.raises(ValueError, match=match):
        make_clip("walk", **params)
    with pytest.raises(ValueError, match=match):
        builtin_clip("walk", **params)
