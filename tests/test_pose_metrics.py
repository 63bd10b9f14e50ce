import mujoco
import numpy as np
import pytest
from conftest import DAZ_WALK, MB_JUMPS, needs_mocap

from sma_env import metrics
from sma_env.body import BVH_TO_WORLD, build_body, skeleton_qpos
from sma_env.builtin import builtin_clip
from sma_env.bvh import load_bvh
from sma_env.pose import PoseCodec


def _clips():
    clips = [builtin_clip("dance")]
    if DAZ_WALK.exists():
        clips += [
            load_bvh(DAZ_WALK, frame_rate=30, drop_reference_frame=True),
            load_bvh(MB_JUMPS, frame_rate=30, drop_reference_frame=True).slice(0, 120),
        ]
    return clips


@pytest.mark.parametrize("clip", _clips(), ids=lambda c: c.name)
def test_numpy_kinematics_match_mujoco(clip):
    """The vectorised forward kinematics put every joint where MuJoCo's body tree does."""
    body = build_body(clip.skeleton)
    data = mujoco.MjData(body.model)
    local = clip.skeleton.local_matrices(clip.rotations)
    root = clip.root_positions @ BVH_TO_WORLD.T * body.scale
    positions, _ = clip.skeleton.forward_kinematics(
        root, local_matrices=local, root_matrix=BVH_TO_WORLD, scale=body.scale
    )
    qpos = skeleton_qpos(body, root, local)
    bodies = [body.model.body(name).id for name in clip.skeleton.names]
    for t in range(0, clip.n_frames, 17):
        data.qpos[body.qpos_index()] = qpos[t]
        mujoco.mj_kinematics(body.model, data)
        np.testing.assert_allclose(data.xpos[bodies], positions[t], atol=1e-9)


@pytest.mark.parametrize("clip", _clips(), ids=lambda c: c.name)
def test_pose_vectors_round_trip(clip):
    codec = PoseCodec(clip.skeleton)
    bearing = np.linspace(-3, 3, clip.n_frames)
    poses = codec.encode(clip.rotations, bearing)
    assert poses.shape == (clip.n_frames, 2 + 3 * clip.skeleton.n_joints)
    assert np.all(np.abs(poses[:, 2:]) <= np.pi)
    np.testing.assert_allclose(np.hypot(poses[:, 0], poses[:, 1]), 1.0)
    np.testing.assert_allclose(codec.decode(poses, bearing), clip.skeleton.local_matrices(clip.rotations), atol=1e-9)


def test_heading_is_relative_to_the_camera():
    clip = builtin_clip("walk")
    codec = PoseCodec(clip.skeleton)
    a = codec.encode(clip.rotations, np.zeros(clip.n_frames))
    b = codec.encode(clip.rotations, np.full(clip.n_frames, 0.5))
    heading = np.arctan2(a[:, 1], a[:, 0]) - np.arctan2(b[:, 1], b[:, 0])
    np.testing.assert_allclose(np.mod(heading + np.pi, 2 * np.pi) - np.pi, 0.5, atol=1e-9)
    np.testing.assert_array_equal(a[:, 2:], b[:, 2:])  # the rest does not depend on the camera


def test_layout_names_and_scored_entries():
    clip = builtin_clip("walk")
    codec = PoseCodec(clip.skeleton)
    assert codec.names[:3] == ("heading.cos", "heading.sin", "pelvis.rz")
    assert len(codec.names) == codec.dim == 2 + 3 * 18
    assert codec.scored_angles.sum() == 1 + 3 * 18  # every default joint is a major one


@needs_mocap
def test_the_cmu_layout_scores_the_major_joints_only():
    daz = PoseCodec(load_bvh(DAZ_WALK).skeleton)
    scored = {name.split(".")[0] for name, s in zip(daz.names[2:], daz.scored_angles[1:]) if s}
    assert "lShin" in scored and "rIndex1" not in scored and "leftEye" not in scored
    assert len(scored) == 21


@pytest.mark.parametrize(
    "pose, match",
    [(np.zeros(5), r"shape \(56,\)"), (np.full(56, np.nan), "finite"), (np.zeros(56), r"non-zero vector")],
    ids=["shape", "nan", "zero-heading"],
)
def test_bad_poses_are_rejected(pose, match):
    codec = PoseCodec(builtin_clip("walk").skeleton)
    with pytest.raises(ValueError, match=match):
        codec.validate(pose)


def test_encode_mirror_and_joints_refuse_what_they_cannot_use():
    from sma_env import SilhouettePoseEnv

    clip = builtin_clip("walk")
    codec = PoseCodec(clip.skeleton)
    rotations = clip.rotations[:2]
    assert codec.encode(rotations, np.zeros(2)).shape == (2, codec.dim)
    nan = rotations.copy()
    nan[0, 3, 1] = np.nan
    for bad_rotations, bearing, match in (
        (rotations[:, 1:], np.zeros(2), r"expected \(T, 18, 3\) rotations and \(T,\) bearings"),  # a joint short
        (rotations, np.zeros(3), r"\(T,\) bearings"),
        (nan, np.zeros(2), "expected finite rotations and bearings"),
    ):
        with pytest.raises(ValueError, match=match):
            codec.encode(bad_rotations, bearing)
    pose = codec.encode(rotations, np.zeros(2))
    for elevation in (np.nan, 500.0, "10", True, [10.0, 20.0, 30.0], [10.0, np.nan], [[10.0, 20.0]]):
        with pytest.raises(ValueError, match=r"elevation_deg as one number of degrees in \[-90, 90\] or one per pose"):
            codec.depth_mirror(pose, elevation)
    each = codec.depth_mirror(pose, [0.0, 40.0])  # one elevation per pose is each pose's own
    np.testing.assert_array_equal(each[0], codec.depth_mirror(pose[0], 0.0)[0])
    np.testing.assert_array_equal(each[1], codec.depth_mirror(pose[1], 40.0)[0])
    assert not np.allclose(each[1], codec.depth_mirror(pose[1], 0.0)[0])  # and the elevation is used
    env = SilhouettePoseEnv(clips=[clip])
    assert np.isfinite(env.pose_joints(pose, [0.0, 45.0])).all()
    for bearing in (np.nan, [0.0, 1.0, 2.0]):
        with pytest.raises(ValueError, match="expected bearing_deg as one finite number or one per pose"):
            env.pose_joints(pose, bearing)
    env.close()


def test_angle_error_is_eq6_with_wrap_around():
    estimate, truth = np.radians([[179.0, 10.0, -90.0]]), np.radians([[-179.0, 0.0, 90.0]])
    np.testing.assert_allclose(metrics.angle_error_deg(estimate, truth), [(2 + 10 + 180) / 3])
    np.testing.assert_allclose(metrics.angle_rms_deg(estimate, truth), [np.sqrt((4 + 100 + 180**2) / 3)])
    np.testing.assert_allclose(metrics.angle_error_deg(estimate, truth, mask=[True, True, False]), [6.0])
    with pytest.raises(ValueError, match=r"mask of shape \(3,\)"):
        metrics.angle_error_deg(estimate, truth, mask=[True])
    with pytest.raises(TypeError, match="expected a boolean mask"):
        metrics.angle_error_deg(estimate, truth, mask=[0, 1, 2])  # indices, not a mask
    with pytest.raises(ValueError, match="selects no angles"):
        metrics.angle_rms_deg(estimate, truth, mask=[False, False, False])
    np.testing.assert_allclose(metrics.angle_error_deg(estimate, truth, mask=[1, 1, 0]), [6.0])
    with pytest.raises(ValueError, match="K >= 1"):
        metrics.mpjpe_mm(np.zeros((0, 3)), np.zeros((0, 3)))
    for score in (metrics.angle_error_deg, metrics.angle_rms_deg, metrics.heading_error_deg):  # NaN, IndexError
        with pytest.raises(ValueError, match="A >= 1"):
            score(np.zeros((2, 0)), np.zeros((2, 0)))


def test_position_errors():
    truth = np.zeros((2, 15, 3))
    estimate = truth.copy()
    estimate[1, :, 0] = 0.01
    np.testing.assert_allclose(metrics.mpjpe_mm(estimate, truth), [0.0, 10.0])
    np.testing.assert_allclose(metrics.marker_error_pct_height(estimate[..., :2] * 100, truth[..., :2], 50.0), [0, 2])
    with pytest.raises(ValueError, match=r"\(\.\.\., K, 3\)"):
        metrics.mpjpe_mm(estimate[..., :2], truth[..., :2])
    with pytest.raises(ValueError, match="positive body height"):
        metrics.marker_error_pct_height(truth[..., :2], truth[..., :2], 0.0)
    with pytest.raises(ValueError, match="positive body height"):
        metrics.marker_error_pct_height(truth[..., :2], truth[..., :2], np.inf)
    np.testing.assert_allclose(metrics.marker_error_pct_height(estimate[..., :2], truth[..., :2], [1.0, 2.0]), [0, 0.5])
    for height in (np.ones((2, 1)), np.ones(3)):  # the first broadcast to a (2, 2) score
        with pytest.raises(ValueError, match=r"body height as a scalar or of shape \(2,\)"):
            metrics.marker_error_pct_height(estimate[..., :2], truth[..., :2], height)
    with pytest.raises(ValueError, match="K >= 1"):
        metrics.marker_error_pct_height(np.zeros((2, 0, 2)), np.zeros((2, 0, 2)), 50.0)
    for height, kind in ((True, "booleans"), ("30", "text or objects")):  # were read as 1.0 and 30.0
        with pytest.raises(ValueError, match=f"height_px as real numbers, got {kind}"):
            metrics.marker_error_pct_height(truth[..., :2], truth[..., :2], height)


@pytest.mark.parametrize(
    "score, shape",
    [
        (metrics.angle_error_deg, (2, 5)),
        (metrics.angle_rms_deg, (2, 5)),
        (metrics.mpjpe_mm, (2, 5, 3)),
        (lambda e, t: metrics.marker_error_pct_height(e, t, 50.0), (2, 5, 2)),
    ],
)
def test_scores_refuse_non_finite_values_and_unequal_shapes(score, shape):
    good = np.zeros(shape)
    assert np.isfinite(score(good, good)).all()
    for name, position in (("estimate", 0), ("truth", 1)):
        bad = good.copy()
        bad[(1,) * len(shape)] = np.nan if position else np.inf
        pair = [good, good]
        pair[position] = bad
        with pytest.raises(ValueError, match=f"NaN or inf in the {name}"):
            score(*pair)
    with pytest.raises(ValueError, match="arrays of one shape"):
        score(good, good[:1])  # would broadcast
    # float64 would read True as 1 and "1" as 1.0
    for bad, kind in ((good.astype(bool), "booleans"), (good.astype(str), "text or objects")):
        with pytest.raises(ValueError, match=f"estimate as real numbers, got {kind}"):
            score(bad, good)


def test_mpjpe_is_the_mean_of_the_joints_distances():
    truth = np.zeros((3, 3))
    estimate = truth.copy()
    estimate[0] = [0.03, 0.04, 0.0]  # one joint 50 mm off, two exact: the mean, not the RMS (28.9)
    assert metrics.mpjpe_mm(estimate, truth) == pytest.approx(50.0 / 3)


def test_the_angle_rms_leaves_out_the_masked_angles():
    estimate, truth = np.radians([[179.0, 10.0, -90.0]]), np.radians([[-179.0, 0.0, 90.0]])
    # Wrapped errors 2 and 10 degrees; the third (180) is masked out.
    np.testing.assert_allclose(metrics.angle_rms_deg(estimate, truth, mask=[True, True, False]), [np.sqrt(52.0)])


@needs_mocap
def test_bodies_are_scaled_to_the_stature():
    for path in (DAZ_WALK, MB_JUMPS):
        skeleton = load_bvh(path).skeleton
        body = build_body(skeleton, stature=1.8)
        rest = skeleton.rest_points() * body.scale
        head = skeleton.landmarks()["head"]
        assert (rest[head, 1] - rest[:, 1].min()) == pytest.approx(0.87 * 1.8)
    with pytest.raises(ValueError, match="stature must be a positive"):
        build_body(skeleton, stature=0)
