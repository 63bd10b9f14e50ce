"""The depth mirror: the body a silhouette can hardly tell from the true one, and the scores up to it."""

import json

import numpy as np
import pytest
from conftest import DAZ_WALK, needs_mocap

from sma_env import metrics
from sma_env.ambiguity import main, mirror_distances, mirror_silhouettes
from sma_env.env import SilhouettePoseEnv
from sma_env.skeleton import LANDMARKS, mirror_partners


def test_mirror_partners_pair_every_sided_landmark():
    partners = mirror_partners(LANDMARKS)
    np.testing.assert_array_equal(partners[partners], np.arange(len(LANDMARKS)))  # an involution
    for name, partner in zip(LANDMARKS, partners):
        other = LANDMARKS[partner]
        if name.startswith("left_"):
            assert other == "right_" + name[5:]
        elif not name.startswith("right_"):
            assert other == name  # pelvis, neck, head


@needs_mocap
def test_mirror_partners_on_cmu_names():
    from sma_env import load_bvh

    names = load_bvh(DAZ_WALK).skeleton.names
    partners = mirror_partners(names)
    pairs = {names[i]: names[p] for i, p in enumerate(partners) if p != i}
    assert pairs["lThigh"] == "rThigh" and pairs["rShldr"] == "lShldr" and pairs["leftEye"] == "rightEye"
    assert pairs["lPinky2"] == "rPinky2" and "hip" not in pairs and "chest" not in pairs


def test_depth_mirror_is_an_involution_that_keeps_the_image_plane():
    rng = np.random.default_rng(0)
    joints = rng.normal(size=(4, 15, 3))
    axis = rng.normal(size=(4, 3))
    partners = mirror_partners(LANDMARKS)
    mirrored = metrics.depth_mirror(joints, axis, partners)
    np.testing.assert_allclose(metrics.depth_mirror(mirrored, axis, partners), joints, atol=1e-12)
    unit = axis / np.linalg.norm(axis, axis=1, keepdims=True)
    depth = np.einsum("nkj,nj->nk", joints, unit)
    np.testing.assert_allclose(np.einsum("nkj,nj->nk", mirrored, unit), -depth[:, partners], atol=1e-12)
    # Across the viewing axis (the image plane) nothing moves but the names.
    flat = joints - depth[..., None] * unit[:, None]
    flat_mirrored = mirrored + depth[:, partners, None] * unit[:, None]
    np.testing.assert_allclose(flat_mirrored, flat[:, partners], atol=1e-12)


@pytest.mark.parametrize("axis", [np.zeros(3), np.array([np.nan, 0, 1]), np.ones(2)])
def test_depth_mirror_rejects_a_bad_axis(axis):
    with pytest.raises(ValueError, match="direction to the camera"):
        metrics.depth_mirror(np.zeros((15, 3)), axis, mirror_partners(LANDMARKS))


def test_depth_mirror_rejects_joints_not_finite_and_partners_not_an_ordering():
    joints, axis, partners = np.zeros((15, 3)), np.array([0.0, 1.0, 0.0]), mirror_partners(LANDMARKS)
    joints[3, 1] = np.nan
    with pytest.raises(ValueError, match="finite joint positions"):
        metrics.depth_mirror(joints, axis, partners)
    for bad in (np.zeros(15, dtype=int), partners + 0.5, np.roll(partners, 1) + 1):
        with pytest.raises(ValueError, match="an ordering of the 15 joints"):
            metrics.depth_mirror(np.zeros((15, 3)), axis, bad)


def test_the_mirror_draws_the_same_silhouette_through_a_distant_camera():
    """Orthographic in the limit: a camera 100 m away (with the field of view narrowed to keep
    the body's size) sees the mirror's silhouette as the truth's; the env's own 4.3 m camera
    sees it about as close as the next frame's."""
    far = SilhouettePoseEnv(clips=["walk"], viewpoints=8, renderer="fast", camera={"distance": 100.0, "fovy": 1.32})
    near = SilhouettePoseEnv(clips=["walk"], viewpoints=8, renderer="fast")
    for view in (1, 2, 5):
        distant = mirror_silhouettes(far, 0, view)
        assert metrics.silhouette_iou(distant["true"], distant["mirrored"]).mean() > 0.985
        close = mirror_silhouettes(near, 0, view)
        np.testing.assert_array_equal(close["true"], near.render_frames(0, view)["silhouettes"])
        overlap = metrics.silhouette_iou(close["true"], close["mirrored"])
        assert 0.75 < overlap.mean() < 0.98
        next_frame = metrics.silhouette_iou(close["true"][:-1], close["true"][1:])  # 0.85-0.89 here
        assert abs(overlap.mean() - next_frame.mean()) < 0.06, view  # the mirror's 0.88-0.90
        assert close["mirror_mpjpe_mm"].mean() > 100  # near the truth only where the limbs line up


def test_score_up_to_the_mirror_is_the_nearer_of_truth_and_mirror():
    env = SilhouettePoseEnv(clips=["walk"], viewpoints=8, renderer="fast")
    rng = np.random.default_rng(1)
    for view in range(0, 8, 3):
        _, info = env.reset(seed=view, options={"view": view})
        truth = info["pose"]
        for estimate in (truth, -truth * [1, 1, *np.ones(len(truth) - 2)], truth + rng.normal(0, 0.3, truth.shape)):
            estimate = estimate.copy()
            estimate[:2] = estimate[:2] / np.linalg.norm(estimate[:2])
            scores = env.score(estimate, 0)
            joints = env.pose_joints(estimate[None], info["camera"]["bearing_deg"])[0]
            mirrored = metrics.depth_mirror(info["joints_3d"], info["camera"]["rotation"][:, 2], env.marker_partners)
            expected = min(metrics.mpjpe_mm(joints, info["joints_3d"]), metrics.mpjpe_mm(joints, mirrored))
            assert scores["mpjpe_mirror_mm"] == pytest.approx(expected, abs=1e-9)
            assert scores["mpjpe_mirror_mm"] <= scores["mpjpe_mm"]
        assert env.score(truth, 0)["mpjpe_mirror_mm"] == 0.0


def test_ambiguity_command_ends_with_its_json_figures(capsys):
    result = main(["walk", "--views", "4"])
    last = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert last["all"]["frames"] == result["all"]["frames"] > 0
    assert last["all"]["mpjpe_floor_mm"] == pytest.approx(last["all"]["mean_mirror_mpjpe_mm"] / 2)
    assert 0 < last["all"]["mean_iou"] < 1
    # A view and the one a quarter turn on: the mirror turns the heading by 180 degrees between them.
    assert last["all"]["mean_mirror_heading_deg"] == pytest.approx(90.0, abs=1e-9)
    assert last["all"]["heading_floor_deg"] == pytest.approx(45.0, abs=1e-9)
    assert last["all"]["angle_floor_deg"] == pytest.approx(last["all"]["mean_mirror_angle_deg"] / 2)


def test_the_mirror_turns_a_frontal_heading_round_and_keeps_a_profile_one():
    env = SilhouettePoseEnv(clips=["walk"], viewpoints=[0.0, 90.0], renderer="fast")
    front, side = (mirror_silhouettes(env, 0, view)["mirror_heading_deg"] for view in (0, 1))
    truth = env.frame_geometry(0, 0)["poses"]
    heading = np.degrees(np.arctan2(truth[:, 1], truth[:, 0]))  # the walk faces the first camera
    np.testing.assert_allclose(front, 180.0 - 2.0 * np.abs(heading), atol=1e-6)
    np.testing.assert_allclose(front + side, 180.0, atol=1e-6)
    # What the command reports of the mirror is what the env scores the mirror pose at.
    side_frames = mirror_silhouettes(env, 0, 1)
    mirrored = env.codec.depth_mirror(env.frame_geometry(0, 1)["poses"])
    env.reset(seed=0, options={"clip": 0, "view": 1})
    for t in (0, 17, 40):
        scores = env.score(mirrored[t], t)
        assert scores["angle_error_deg"] == pytest.approx(side_frames["mirror_angle_deg"][t], abs=1e-9)
        assert scores["heading_error_deg"] == pytest.approx(side_frames["mirror_heading_deg"][t], abs=1e-9)
    env.close()


@pytest.mark.parametrize("elevation", [0.0, 30.0])
def test_pose_mirror_moves_the_joints_as_the_depth_mirror_does(elevation):
    """PoseCodec.depth_mirror, in joint angles, puts every joint where metrics.depth_mirror (in
    positions) does: exactly on the built-in body, whose sides match."""
    env = SilhouettePoseEnv(clips=["walk", "kick"], viewpoints=[(a, elevation) for a in (0.0, 100.0, 225.0)])
    for clip in (0, 1):
        for view, viewpoint in enumerate(env.viewpoints):
            geometry = env.frame_geometry(clip, view)
            mirrored = env.codec.depth_mirror(geometry["poses"], elevation)
            expected = metrics.depth_mirror(geometry["joints_3d"], viewpoint.direction(), env.marker_partners)
            np.testing.assert_allclose(env.pose_joints(mirrored, viewpoint.azimuth), expected, atol=1e-9)
            twice = env.codec.depth_mirror(mirrored, elevation)
            np.testing.assert_allclose(env.pose_joints(twice, viewpoint.azimuth), geometry["joints_3d"], atol=1e-9)
    env.close()


@needs_mocap
def test_pose_mirror_on_a_cmu_skeleton_is_within_its_asymmetry():
    env = SilhouettePoseEnv(clips=[str(DAZ_WALK)], viewpoints=4)
    geometry = env.frame_geometry(0, 1)
    mirrored = env.codec.depth_mirror(geometry["poses"])
    expected = metrics.depth_mirror(geometry["joints_3d"], env.viewpoints[1].direction(), env.marker_partners)
    error = metrics.mpjpe_mm(env.pose_joints(mirrored, env.viewpoints[1].azimuth), expected)
    assert error.max() < 2.0  # the subject's left and right bones differ by millimetres
    env.close()


def test_the_mirror_pose_scores_zero_up_to_the_mirror_only():
    env = SilhouettePoseEnv(clips=["walk"], viewpoints=8, renderer="fast")
    _, info = env.reset(seed=0, options={"view": 1, "frame": 20})
    scores = env.score(env.codec.depth_mirror(info["pose"])[0], 20)
    assert scores["mpjpe_mirror_mm"] < 1e-6 and scores["mpjpe_mm"] > 100
    env.close()


@pytest.mark.parametrize("elevation", [0.0, 30.0])
def test_a_fixed_camera_mirrors_the_body_along_its_line_of_sight(elevation):
    """With the camera fixed the walker leaves its axis (by more than 15 degrees here), and above
    the horizon the camera's elevation seen from the body moves with it; the mirror the score uses
    still faces the camera along the line to the body, as the pose's mirror at that frame's
    ``sight_elevation_deg`` (which keeps the silhouette) does, so that pose scores zero up to the
    mirror on every frame, and ``mirror_distances`` measures that mirror."""
    env = SilhouettePoseEnv(clips=["walk"], viewpoints=[(90.0, elevation)], renderer="fast", camera={"follow": False})
    geometry = env.frame_geometry(0, 0)
    distances = mirror_distances(env, 0, 0)
    _, info = env.reset(seed=0, options={"frame": 0})
    off_axis = []
    for frame, (camera, root) in enumerate(zip(geometry["cameras"][:-1], geometry["root"])):
        sight = camera.position - root
        sight[2] = 0.0
        off_axis.append(np.degrees(np.arccos(sight @ camera.rotation[:, 2] / np.linalg.norm(sight))))
        sight_elevation = geometry["sight_elevation_deg"][frame]
        if frame == 0:
            assert info["camera"]["sight_elevation_deg"] == pytest.approx(sight_elevation, abs=1e-12)
        mirrored = env.codec.depth_mirror(geometry["poses"][frame : frame + 1], sight_elevation)[0]
        scores = env.score(mirrored, frame)
        assert scores["mpjpe_mirror_mm"] < 1e-6 and scores["mpjpe_mm"] > 50, frame
        assert distances["mirror_mpjpe_mm"][frame] == pytest.approx(scores["mpjpe_mm"], abs=1e-6), frame
    assert max(off_axis) > 15
    spread = np.ptp(geometry["sight_elevation_deg"])
    assert spread > 5 if elevation else spread < 1e-9
    env.close()


def test_the_mirror_writes_each_joint_as_its_twins_angles_mirror():
    """A knee bent past 90 degrees mirrors to the other knee bent alike, written as its twin is
    (the angles about Y and Z negated), not as matrices convert it, (180, 180 - bend, 180)."""
    env = SilhouettePoseEnv(clips=["walk"], viewpoints=1, renderer="fast")
    codec = env.codec
    pose = env.frame_geometry(0, 0)["poses"][0].copy()
    left, right = codec.skeleton.index("left_knee"), codec.skeleton.index("right_knee")
    order = codec.skeleton.rotation_orders[left]
    bent = {"X": 100.0, "Y": 4.0, "Z": -6.0}  # degrees about each axis
    pose[2 + 3 * left : 5 + 3 * left] = np.radians([bent[axis] for axis in order])
    mirrored = codec.depth_mirror(pose)[0]
    expected = [bent[axis] * (1 if axis == "X" else -1) for axis in codec.skeleton.rotation_orders[right]]
    np.testing.assert_allclose(np.degrees(mirrored[2 + 3 * right : 5 + 3 * right]), expected, atol=1e-9)
    env.close()
