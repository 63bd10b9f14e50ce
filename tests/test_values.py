"""Validation of the value types and configuration: every error names what was expected."""

import numpy as np
import pytest
from conftest import two_joint_skeleton

from sma_env import CameraConfig, Clip, SilhouettePoseEnv, builtin_clip, ring_viewpoints
from sma_env.camera import CameraPose, Viewpoint, look_at, sphere_viewpoints
from sma_env.specs import resolve_clips, resolve_viewpoints


@pytest.mark.parametrize(
    "change, match",
    [
        (dict(names=("a", "a")), "names must be unique"),
        (dict(parents=[-1, 1]), "ordered parents first"),
        (dict(parents=[0, 0]), "ordered parents first"),
        (dict(offsets=[[0, 0, 0]]), r"offsets \(J, 3\)"),
        (dict(rotation_orders=("ZXY", "ZZY")), "permutation of 'XYZ'"),
        (dict(offsets=[[0, 0, 0], [0, np.nan, 0]]), "offsets must be finite"),
        (dict(end_parents=[5]), "end_parents must name one joint"),
        (dict(end_parents=[-1]), "end_parents must name one joint"),  # it hung from the last joint
    ],
)
def test_bad_skeletons(change, match):
    with pytest.raises(ValueError, match=match):
        two_joint_skeleton(**change)


def test_skeleton_lookups():
    skeleton = two_joint_skeleton()
    assert skeleton.index("knee") == 1 and skeleton.children(0) == [1]
    with pytest.raises(ValueError, match="has no joint 'ankle'"):
        skeleton.index("ankle")
    with pytest.raises(ValueError, match="cannot find the joints"):
        skeleton.landmarks()
    with pytest.raises(ValueError, match=r"rotations of shape \(\.\.\., 2, 3\)"):
        skeleton.local_matrices(np.zeros((4, 3, 3)))


def test_euler_matrices_follow_the_intrinsic_convention():
    from scipy.spatial.transform import Rotation

    skeleton = two_joint_skeleton(rotation_orders=("ZXY", "YXZ"))
    angles = np.random.default_rng(0).uniform(-180, 180, (50, 2, 3))
    mats = skeleton.local_matrices(angles)
    np.testing.assert_allclose(
        mats[:, 0], Rotation.from_euler("ZXY", angles[:, 0], degrees=True).as_matrix(), atol=1e-12
    )
    np.testing.assert_allclose(
        mats[:, 1], Rotation.from_euler("YXZ", angles[:, 1], degrees=True).as_matrix(), atol=1e-12
    )
    np.testing.assert_allclose(skeleton.local_matrices(skeleton.euler_from_matrices(mats)), mats, atol=1e-9)


def test_bad_clips():
    skeleton = two_joint_skeleton()
    with pytest.raises(ValueError, match=r"root_positions must be \(T, 3\)"):
        Clip("c", skeleton, np.zeros((0, 3)), np.zeros((0, 2, 3)), 30)
    with pytest.raises(ValueError, match=r"rotations must be \(T, J, 3\) = \(2, 2, 3\)"):
        Clip("c", skeleton, np.zeros((2, 3)), np.zeros((2, 3, 3)), 30)
    with pytest.raises(ValueError, match="must be finite"):
        Clip("c", skeleton, np.full((2, 3), np.inf), np.zeros((2, 2, 3)), 30)
    for rate in (0, True, "30", 1e6):  # True passed for 1 fps; 1e6 turned 2 frames into 33,334 on resampling
        with pytest.raises(ValueError, match="expected frame_rate as a number of frames per second from 1 to 2000"):
            Clip("c", skeleton, np.zeros((2, 3)), np.zeros((2, 2, 3)), rate)
    with pytest.raises(ValueError, match="expected a sma_env.Skeleton, got NoneType"):
        Clip("c", None, np.zeros((2, 3)), np.zeros((2, 2, 3)), 30)
    # booleans became 0 and 1 degrees, text was parsed, and a name that is no string failed in the cache key
    rotations = np.zeros((2, 2, 3))
    for values, kind in ((rotations != 0, "booleans"), (rotations.astype(str), "text"), (rotations + 1j, "complex")):
        with pytest.raises(ValueError, match=f"expected Clip 'c''s rotations as real numbers, got {kind}"):
            Clip("c", skeleton, np.zeros((2, 3)), values, 30)
    for name in (None, 7):
        with pytest.raises(ValueError, match="expected a Clip's name and source as strings"):
            Clip(name, skeleton, np.zeros((2, 3)), rotations, 30)
    clip = Clip("c", skeleton, np.zeros((2, 3)), np.zeros((2, 2, 3)), 30)
    with pytest.raises(ValueError, match="select nothing"):
        clip.slice(5)
    with pytest.raises(ValueError, match=r"expected whole-number frame indices, got \[0.5:None\]"):
        clip.slice(0.5)
    for rate in (-1, 1e6):
        with pytest.raises(ValueError, match="frame_rate must be a number of frames per second from 1 to 2000"):
            clip.resampled(rate)
    for at in (2, 1.5):
        with pytest.raises(ValueError, match=f"a split inside its 2 frames, got {at}"):
            clip.split(at)


def test_a_split_clip_is_its_two_parts_renamed():
    skeleton = two_joint_skeleton()
    rotations = np.arange(5 * 2 * 3, dtype=float).reshape(5, 2, 3)
    clip = Clip("c", skeleton, np.arange(15.0).reshape(5, 3), rotations, 30, source="x.bvh")
    head, tail = clip.split(3)
    assert (head.name, tail.name, head.n_frames, tail.n_frames) == ("c[:3]", "c[3:]", 3, 2)
    np.testing.assert_array_equal(np.concatenate([head.rotations, tail.rotations]), rotations)
    assert head.source == tail.source == "x.bvh" and tail.frame_rate == 30


def test_resampling_interpolates_rotations():
    skeleton = two_joint_skeleton()
    rotations = np.zeros((3, 2, 3))
    rotations[:, 1, 1] = [0.0, 40.0, 80.0]  # the knee's X angle
    clip = Clip("c", skeleton, np.zeros((3, 3)), rotations, 10).resampled(20)
    assert clip.n_frames == 5
    np.testing.assert_allclose(clip.rotations[:, 1, 1], [0, 20, 40, 60, 80], atol=1e-9)


def test_viewpoints_and_camera():
    ring = ring_viewpoints(4)
    assert [v.azimuth for v in ring] == [0, 90, 180, 270]
    np.testing.assert_allclose(Viewpoint(0).direction(), [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(Viewpoint(90).direction(), [1, 0, 0], atol=1e-12)
    assert len(resolve_viewpoints("elevations")) == 96 and resolve_viewpoints("elevations")[-1].elevation == 30
    sphere = sphere_viewpoints(100)
    elevations = np.array([v.elevation for v in sphere])
    assert elevations.min() >= -30 and elevations.max() <= 75 and len(set(np.round(elevations))) > 20
    position = np.array([0.0, -4.0, 1.0])
    camera = CameraPose(position, look_at(position, [0, 0, 1]), 30.0, 128, 64)
    np.testing.assert_allclose(camera.project(np.array([0, 0, 1.0])), [32, 64])
    column, row = camera.project(np.array([0.1, 0, 1.2]))
    assert column > 32 and row < 64  # right is +X seen from the front, up is the image's top
    assert camera.bearing(np.zeros(3)) == pytest.approx(0.0)


@pytest.mark.parametrize("azimuth, elevation", [(30.0, 90.0), (200.0, -90.0), (30.0, 89.9)])
def test_the_heading_is_the_viewpoints_from_straight_above_or_below(azimuth, elevation):
    """From straight overhead the camera-to-root direction has no azimuth: its horizontal part is
    rounding noise, which gave truth headings up to 30 degrees off the image's turn."""
    env = SilhouettePoseEnv(clips=["walk_circle"], viewpoints=[(azimuth, elevation)], renderer="fast")
    bearing = np.degrees(env.scene.geometry(0, 0)["bearing"])
    np.testing.assert_allclose((bearing - azimuth + 180.0) % 360.0 - 180.0, 0.0, atol=1e-9)


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: ring_viewpoints(0), "at least one viewpoint"),
        (lambda: Viewpoint(True), "viewpoint azimuth as a number of degrees, got True"),
        (lambda: Viewpoint(30.0, "10"), "viewpoint elevation as a number of degrees, got '10'"),
        (lambda: sphere_viewpoints(10, 20, 10), "min_elevation < max_elevation"),
        (lambda: CameraConfig(distance=0), "distance must be positive"),
        (lambda: CameraConfig(fovy=200), r"fovy must be in \(0, 180\)"),
        (lambda: resolve_viewpoints("cube"), "expected viewpoints 'sphere'"),
        (lambda: resolve_viewpoints([(1, 2, 3)]), "azimuth or"),
        (lambda: resolve_viewpoints([]), "at least one viewpoint"),
        (lambda: resolve_clips([], 30), "at least one clip"),
        (lambda: resolve_clips(["no/such/file.bvh"], 30), "^no such file: no/such/file.bvh$"),
        (lambda: SilhouettePoseEnv(clips=["walk"], image_size=(4, 4)), "whole numbers of pixels from 8 to 2048"),
        (lambda: SilhouettePoseEnv(clips=["walk"], image_size=64), r"expected image_size as \(height, width\)"),
        (lambda: SilhouettePoseEnv(clips=["walk"], image_size=(64.7, 32.2)), "whole numbers of pixels"),
        (lambda: SilhouettePoseEnv(clips=["walk"], image_size=(10**5, 8)), "from 8 to 2048"),
        (lambda: SilhouettePoseEnv(clips=42), "expected clips as a Clip, a BVH path"),
        (lambda: SilhouettePoseEnv(clips=["walk"], camera="far"), "expected camera as a CameraConfig or a dict"),
        (lambda: SilhouettePoseEnv(clips=["walk"], camera={"distance": "4"}), "camera distance must be a number"),
        (  # options={"clip": "walk"} chose the first, info["clip"] could not tell them apart
            lambda: SilhouettePoseEnv(clips=["walk", builtin_clip("run"), builtin_clip("walk").resampled(15)]),
            r"expected clips of distinct names, got \['walk'\] more than once",
        ),
    ],
)
def test_bad_configuration(call, match):
    with pytest.raises((ValueError, FileNotFoundError), match=match):
        call()


def test_env_accepts_clip_objects_and_viewpoint_lists():
    env = SilhouettePoseEnv(clips=builtin_clip("wave").resampled(15), viewpoints=[0, (45, 20)], frame_rate=15)
    _, info = env.reset(seed=0, options={"view": 1})
    assert info["camera"]["elevation_deg"] == 20 and env.clips[0].frame_rate == 15
    with pytest.raises(ValueError, match=r"options\['frame'\]"):
        env.reset(options={"frame": 10_000})
    with pytest.raises(ValueError, match="pass rng="):
        SilhouettePoseEnv(clips=["wave"], corruption="mild").render_frames(0, 0, [0])
    with pytest.raises(ValueError, match="frame indices in"):
        env.render_frames(0, 0, [-1])
    with pytest.raises(RuntimeError, match="call reset"):
        SilhouettePoseEnv(clips=["wave"]).step(np.zeros(56))
    env.close()


def test_a_skeleton_without_the_landmarks_is_scored_on_every_joint_with_a_warning():
    """The scores cover the 15 HumanEva landmarks; a skeleton whose names match none of their
    aliases is scored on all its joints, which was done without a word."""
    skeleton = two_joint_skeleton(offsets=[[0, 0, 0], [0, -10, 0]], end_offsets=[[0, -10, 0]])
    clip = Clip("knee", skeleton, np.zeros((5, 3)), np.zeros((5, 2, 3)), 30)
    with pytest.warns(UserWarning, match=r"score all 2 joints of this skeleton .*cannot find the joints \['pelvis'"):
        env = SilhouettePoseEnv(clips=[clip], renderer="fast")
    assert env.unwrapped.marker_names == ("root", "knee")


def test_numbers_past_a_float_get_the_settings_own_errors():
    """10**400 is a number no float holds: OverflowError and NumPy's TypeError before."""
    from sma_env.camera import CameraConfig, Viewpoint
    from sma_env.corruption import Corruption

    with pytest.raises(ValueError, match="a corruption level must be in"):
        Corruption.level(10**400)
    with pytest.raises(ValueError, match="expected a finite viewpoint azimuth in degrees"):
        Viewpoint(10**400)
    for name, message in (("distance", "camera distance must be positive metres"), ("target_height", "finite")):
        with pytest.raises(ValueError, match=message):
            CameraConfig(**{name: 10**400})
