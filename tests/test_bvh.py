import dataclasses

import numpy as np
import pytest
from conftest import DAZ_WALK, MB_JUMPS, MOCAP_FILES, needs_mocap, two_joint_skeleton
from scipy.spatial.transform import Rotation

from sma_env.builtin import builtin_clip, make_clip
from sma_env.bvh import frame_rate_from_frame_time, load_bvh, save_bvh
from sma_env.clip import Clip
from sma_env.skeleton import Skeleton


@needs_mocap
@pytest.mark.parametrize("path", MOCAP_FILES, ids=[p.stem for p in MOCAP_FILES])
def test_every_cmu_file_loads(path):
    clip = load_bvh(path)
    assert clip.skeleton.n_joints in (31, 43)
    assert clip.frame_rate == 120.0  # written 0.00833333 (or .0083333): 120 fps, not 120.0000048
    assert clip.rotations.shape == (clip.n_frames, clip.skeleton.n_joints, 3)
    assert set(clip.skeleton.landmarks()) == {
        "pelvis",
        "left_hip",
        "right_hip",
        "left_knee",
        "right_knee",
        "left_ankle",
        "right_ankle",
        "left_shoulder",
        "right_shoulder",
        "left_elbow",
        "right_elbow",
        "left_wrist",
        "right_wrist",
        "neck",
        "head",
    }


@needs_mocap
def test_the_two_cmu_conventions():
    daz, mb = load_bvh(DAZ_WALK), load_bvh(MB_JUMPS)
    assert daz.skeleton.n_joints == 43 and daz.skeleton.names[0] == "hip"
    assert daz.skeleton.rotation_orders[0] == "ZYX" and daz.skeleton.rotation_orders[1] == "ZXY"
    assert mb.skeleton.n_joints == 31 and mb.skeleton.names[0] == "Hips"
    assert set(mb.skeleton.rotation_orders) == {"ZYX"}
    # Daz's units are about a centimetre, MotionBuilder's about five times larger.
    assert daz.root_positions[:, 1].mean() / mb.root_positions[:, 1].mean() > 3


@needs_mocap
def test_arrays_are_read_only():
    clip = load_bvh(DAZ_WALK)
    with pytest.raises(ValueError, match="read-only"):
        clip.rotations[0, 0, 0] = 1.0
    with pytest.raises(ValueError, match="read-only"):
        clip.skeleton.offsets[0, 0] = 1.0


@needs_mocap
def test_reference_frame_and_blend_in_are_dropped():
    daz, mb = load_bvh(DAZ_WALK), load_bvh(MB_JUMPS)
    daz_trimmed = load_bvh(DAZ_WALK, drop_reference_frame=True)
    mb_trimmed = load_bvh(MB_JUMPS, drop_reference_frame=True)
    # Daz-friendly files blend from the T-pose over frames 1-3; MotionBuilder's have frame 0 only.
    assert daz.n_frames - daz_trimmed.n_frames == 4
    assert mb.n_frames - mb_trimmed.n_frames == 1
    np.testing.assert_array_equal(daz_trimmed.rotations[0], daz.rotations[4])


@needs_mocap
def test_resampling_to_30_fps_takes_every_fourth_frame():
    clip = load_bvh(DAZ_WALK)
    resampled = load_bvh(DAZ_WALK, frame_rate=30)
    assert resampled.frame_rate == 30
    # 120 fps to 30: frame k is source frame 4k exactly, up to and including the last source frame
    # when it falls on the grid (it did not while 0.00833333 was read as 120.0000048 fps).
    assert resampled.n_frames == (clip.n_frames - 1) // 4 + 1
    np.testing.assert_array_equal(resampled.rotations, clip.rotations[::4])
    np.testing.assert_array_equal(resampled.root_positions, clip.root_positions[::4])


def test_a_rounded_frame_time_reads_as_the_whole_rate_it_rounds():
    assert frame_rate_from_frame_time("0.00833333") == 120.0
    assert frame_rate_from_frame_time("8.33333e-03") == 120.0
    assert frame_rate_from_frame_time("0.033333") == 30.0
    assert frame_rate_from_frame_time("0.04") == 25.0
    # Not a rounding of a whole rate's frame time: read as written.
    assert frame_rate_from_frame_time("0.0333667") == pytest.approx(29.97, abs=1e-4)
    assert frame_rate_from_frame_time("0.0083333300") == pytest.approx(120.0000048)  # more digits than 1/120 has
    # Too few digits to tell a rounding from an exact value: 0.03 is 33.3 fps, not 33.
    assert frame_rate_from_frame_time("0.03") == pytest.approx(100 / 3)


def test_a_rate_that_is_not_whole_reads_back_exactly(tmp_path):
    clip = make_clip("walk", duration=0.5, frame_rate=29.97, rng=0)
    save_bvh(clip, tmp_path / "ntsc.bvh")
    assert load_bvh(tmp_path / "ntsc.bvh").frame_rate == 29.97  # was 29.969999999999995


@needs_mocap
def test_save_and_load_round_trip(tmp_path):
    clip = load_bvh(MB_JUMPS).slice(0, 50)
    save_bvh(clip, tmp_path / "copy.bvh")
    copy = load_bvh(tmp_path / "copy.bvh")
    assert copy.skeleton.same_as(clip.skeleton)
    np.testing.assert_allclose(copy.rotations, clip.rotations)
    np.testing.assert_allclose(copy.root_positions, clip.root_positions)
    assert copy.frame_rate == pytest.approx(clip.frame_rate)


def test_save_refuses_what_load_would_read_back_otherwise(tmp_path):
    """A skeleton in breadth-first order is legal, but the file is written depth-first, so it read
    back as another layout; a name with a space wrote a file that could not be read."""
    walk = builtin_clip("walk")
    skeleton = walk.skeleton
    wide = Skeleton(
        names=("root", "A", "B", "A1", "B1"),
        parents=np.array([-1, 0, 0, 1, 2]),
        offsets=np.ones((5, 3)),
        rotation_orders=("ZXY",) * 5,
        end_offsets=np.ones((2, 3)),
        end_parents=np.array([3, 4]),
    )
    clip = Clip("wide", wide, np.zeros((3, 3)), np.zeros((3, 5, 3)), 30.0)
    with pytest.raises(ValueError, match=r"writes joints depth-first.*\[0, 1, 3, 2, 4\]"):
        save_bvh(clip, tmp_path / "wide.bvh")
    ends = dataclasses.replace(
        wide,
        names=("root", "A", "B"),
        parents=np.array([-1, 0, 0]),
        offsets=np.ones((3, 3)),
        rotation_orders=("ZXY",) * 3,
        end_parents=np.array([2, 1]),
    )
    with pytest.raises(ValueError, match=r"end sites are in another order \(as written: \[1, 0\]\)"):
        save_bvh(Clip("ends", ends, np.zeros((3, 3)), np.zeros((3, 3, 3)), 30.0), tmp_path / "ends.bvh")
    # a joint with a child and an end site of its own: the child's end sites are written first
    tips = np.array([[1.0, 0, 0], [0, 2.0, 0]])
    for end_parents, refused in (([0, 1], True), ([1, 0], False)):
        chain = Skeleton(("root", "A"), np.array([-1, 0]), np.ones((2, 3)), ("ZXY",) * 2, tips, np.array(end_parents))
        clip = Clip("chain", chain, np.zeros((3, 3)), np.zeros((3, 2, 3)), 30.0)
        if refused:
            with pytest.raises(ValueError, match=r"as written: \[1, 0\]"):
                save_bvh(clip, tmp_path / "chain.bvh")
        else:
            save_bvh(clip, tmp_path / "chain.bvh")
            copy = load_bvh(tmp_path / "chain.bvh")
            np.testing.assert_array_equal(copy.skeleton.end_parents, end_parents)
            np.testing.assert_allclose(copy.skeleton.end_offsets, tips)
    spaced = dataclasses.replace(skeleton, names=("Hips root",) + skeleton.names[1:])
    with pytest.raises(ValueError, match=r"joint names without whitespace, got \['Hips root'\]"):
        save_bvh(dataclasses.replace(walk, skeleton=spaced), tmp_path / "spaced.bvh")
    assert not (tmp_path / "wide.bvh").exists() and not (tmp_path / "spaced.bvh").exists()


@needs_mocap
def test_two_rotation_orders_of_one_clip_decode_alike(tmp_path):
    """The same motion written with XYZ channels instead of ZXY gives the same joint positions."""
    clip = load_bvh(DAZ_WALK).slice(10, 30)
    skeleton = clip.skeleton
    reordered = Skeleton(
        skeleton.names,
        skeleton.parents,
        skeleton.offsets,
        ("XYZ",) * skeleton.n_joints,
        skeleton.end_offsets,
        skeleton.end_parents,
    )
    rotations = reordered.euler_from_matrices(skeleton.local_matrices(clip.rotations))
    save_bvh(Clip("xyz", reordered, clip.root_positions, rotations, clip.frame_rate), tmp_path / "xyz.bvh")
    other = load_bvh(tmp_path / "xyz.bvh")
    assert other.skeleton.rotation_orders[5] == "XYZ"
    expected, _ = skeleton.forward_kinematics(clip.root_positions, clip.rotations, with_end_sites=True)
    got, _ = other.skeleton.forward_kinematics(other.root_positions, other.rotations, with_end_sites=True)
    np.testing.assert_allclose(got, expected, atol=1e-9)


def _write(tmp_path, text):
    path = tmp_path / "bad.bvh"
    path.write_text(text)
    return path


GOOD = """HIERARCHY
ROOT hip
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
  JOINT knee
  {
    OFFSET 0 -40 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 -40 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.033333
0 80 0 0 0 0 10 20 30
0 80 1 0 5 0 15 20 30
"""


def test_a_small_file_reads(tmp_path):
    clip = load_bvh(_write(tmp_path, GOOD))
    assert clip.skeleton.names == ("hip", "knee")
    assert clip.skeleton.rotation_orders == ("ZYX", "ZXY")
    np.testing.assert_allclose(clip.rotations[1, 1], [15, 20, 30])
    np.testing.assert_allclose(clip.root_positions[1], [0, 80, 1])


@pytest.mark.parametrize(
    "broken, match",
    [
        (GOOD.replace("0 80 1 0 5 0 15 20 30\n", ""), r"bad.bvh, line \d+: expected 2 frames .* ends after 1"),
        (GOOD[: GOOD.index("MOTION")], r"bad.bvh, line \d+: expected 'MOTION'"),
        (GOOD[: GOOD.index("    End Site")], r"bad.bvh, line \d+: expected 'JOINT', 'End Site' or '}'"),
        (GOOD.replace("0 80 1 0 5 0 15 20 30", "0 80 1 0 5 0 15 20"), r"line 20: expected 9 values .* found 8"),
        (GOOD.replace("0 80 1 0 5 0 15 20 30", "0 80 1 0 5 0 15 abc 30"), r"line 20: expected numbers, found 'abc'"),
        (GOOD.replace("Zrotation Xrotation Yrotation", "Zrotation Xrotation Wrotation"), r"line 9: expected one of"),
        (GOOD.replace("CHANNELS 3", "CHANNELS x"), r"line 9: expected a channel count"),
        (GOOD.replace("OFFSET 0 -40 0\n    CHANNELS", "OFFSET 0 -4o 0\n    CHANNELS"), r"line 8: expected an OFFSET"),
        (GOOD.replace("Frames: 2", "Frames: two"), r"line 17: expected a number after 'Frames:'"),
        (GOOD.replace("Frame Time: 0.033333", "Frame Time: 0"), r"line 18: expected a positive Frame Time"),
        (
            GOOD.replace("CHANNELS 3 Zrotation", "CHANNELS 4 Xposition Zrotation"),
            r"line 9: expected rotation channels only",
        ),
        ("", r"bad.bvh, line 1: expected 'HIERARCHY', found an empty file"),
        (GOOD.replace("0 80 1 0 5 0 15 20 30", "0 80 1 0 5 0 15 20 nan"), r"line 20: expected finite numbers"),
        (GOOD.replace("Frames: 2", "Frames: inf"), r"line 17: expected a positive whole number of frames"),
        (GOOD.replace("Frame Time: 0.033333", "Frame Time: 1e-320"), r"line 18: expected a positive Frame Time"),
        (GOOD.replace("OFFSET 0 -40 0\n    CHANNELS", "OFFSET 0 nan 0\n    CHANNELS"), r"line 8: expected a finite"),
        (
            GOOD.replace("Xposition Yposition Zposition", "Xposition Xposition Zposition"),
            r"line 5: expected each position",
        ),
        (GOOD.replace("10 20 30\n", "10 20 30\n\n"), r"line 20: expected 9 values \(one per channel\), found 0"),
        (GOOD.replace("Frame Time: 0.033333", "Frame Time: 33.333"), r"line 18: .*seconds per frame.*milliseconds\?"),
        (GOOD.replace("Frame Time: 0.033333", "Frame Time: 1e-9"), r"line 18: expected a Frame Time in seconds"),
        ("\n" + GOOD[GOOD.index("MOTION") :], r"line 2: expected 'HIERARCHY' first, found 'MOTION'"),
    ],
    ids=[
        "truncated",
        "no-motion",
        "truncated-hierarchy",
        "channel-count",
        "non-numeric",
        "unknown-channel",
        "bad-count",
        "bad-offset",
        "bad-frames",
        "zero-frame-time",
        "position-on-child",
        "empty",
        "nan",
        "infinite-frames",
        "tiny-frame-time",
        "nan-offset",
        "repeated-position",
        "blank-row",
        "milliseconds",
        "a-billion-fps",
        "no-hierarchy",
    ],
)
def test_malformed_files_name_file_line_and_expectation(tmp_path, broken, match):
    with pytest.raises(ValueError, match=match):
        load_bvh(_write(tmp_path, broken))


def test_text_as_editors_write_it(tmp_path):
    """A byte-order mark is dropped; bytes that are not UTF-8 are an error, not replacement characters."""
    path = tmp_path / "bom.bvh"
    path.write_bytes(b"\xef\xbb\xbf" + GOOD.encode())
    assert load_bvh(path).n_frames == 2
    path.write_bytes(GOOD.replace("knee", "kn\xe9e").encode("latin-1"))
    with pytest.raises(ValueError, match=r"bom.bvh: expected a BVH text file in UTF-8 \(or ASCII\); byte \d+"):
        load_bvh(path)


def test_only_frames_no_performer_makes_are_dropped(tmp_path):
    """A file that starts with its performance keeps frame 0; a first frame the knee leaves at
    2,250 degrees per second (75 degrees in a 30th of a second) is a reference pose."""
    assert load_bvh(_write(tmp_path, GOOD), drop_reference_frame=True).n_frames == 2
    jump = GOOD.replace("0 80 0 0 0 0 10 20 30", "0 80 0 0 0 0 90 20 30")
    trimmed = load_bvh(_write(tmp_path, jump), drop_reference_frame=True)
    assert trimmed.n_frames == 1
    np.testing.assert_allclose(trimmed.rotations[0, 1], [15, 20, 30])


def test_bad_arguments(tmp_path):
    path = _write(tmp_path, GOOD)
    for rate in ("30", True, 1e6):
        with pytest.raises(ValueError, match="expected frame_rate as a number of frames per second from 1 to 2000"):
            load_bvh(path, frame_rate=rate)
    clip = load_bvh(path)
    with pytest.raises(ValueError, match="frame_rate must be a number of frames per second"):
        clip.resampled("30")
    for name in ("", 123):
        with pytest.raises(ValueError, match="expected name as a non-empty string or None"):
            load_bvh(path, name=name)
    for flag in ("no", 1):  # "no" dropped frames: any true value counted
        with pytest.raises(ValueError, match="expected drop_reference_frame as True or False"):
            load_bvh(path, drop_reference_frame=flag)
    with pytest.raises(ValueError, match=r"expected a channel count \(a whole number\)"):
        load_bvh(_write(tmp_path, GOOD.replace("CHANNELS 3", "CHANNELS \u00b3", 1)))  # int() refused it bare
    with pytest.raises(TypeError, match="save_bvh writes a sma_env.Clip, got str"):
        save_bvh("walk", tmp_path / "walk.bvh")
    braced = clip.skeleton.names[:1] + ("{",) + clip.skeleton.names[2:]
    odd = Clip("odd", dataclasses.replace(clip.skeleton, names=braced), clip.root_positions, clip.rotations, 30.0)
    with pytest.raises(ValueError, match=r"without whitespace, got \['\{'\] \(nor a brace"):  # load_bvh refused it
        save_bvh(odd, tmp_path / "odd.bvh")


def test_a_folder_takes_every_bvh_whatever_the_suffix_case(tmp_path):
    from sma_env.specs import resolve_clips

    for stem, suffix in (("a", ".bvh"), ("b", ".BVH"), ("c", ".Bvh")):
        (tmp_path / f"{stem}{suffix}").write_text(GOOD)
    (tmp_path / "notes.txt").write_text("not a clip")
    assert [clip.name for clip in resolve_clips(tmp_path, 30.0)] == ["a", "b", "c"]


def test_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError):
        load_bvh("no/such/file.bvh")
    with pytest.raises(ValueError, match="is a folder .*expected a .bvh file"):  # was IsADirectoryError
        load_bvh(tmp_path)


def test_resampling_takes_the_short_way_round():
    """-89 to -91 degrees about Z: scipy gives the two quaternions opposite signs; halfway is -90."""
    skeleton = two_joint_skeleton()
    rotations = np.zeros((2, 2, 3))
    rotations[:, 1, 0] = [-89.0, -91.0]
    middle = Clip("turn", skeleton, np.zeros((2, 3)), rotations, 10).resampled(20).rotations[1]
    np.testing.assert_allclose(middle[1], [-90.0, 0.0, 0.0], atol=1e-9)


@pytest.mark.parametrize("order", ["XYZ", "XZY", "YXZ", "YZX", "ZXY", "ZYX"])
def test_the_other_writing_of_euler_angles_is_the_same_rotation(order):
    from sma_env.skeleton import other_writing

    angles = np.random.default_rng(0).uniform(-180, 180, (200, 3))
    matrices = Rotation.from_euler(order, angles, degrees=True).as_matrix()
    np.testing.assert_allclose(Rotation.from_euler(order, other_writing(angles), degrees=True).as_matrix(), matrices)
    np.testing.assert_allclose(np.cos(np.radians(other_writing(other_writing(angles)) - angles)), 1.0)
    # and another triple, not the same one: the outer angles half a turn on, the middle one
    # reflected about 90 degrees (past +-90 where the input's lies within), all in [-180, 180)
    other = other_writing(angles)
    np.testing.assert_allclose(np.cos(np.radians(other[:, [0, 2]] - angles[:, [0, 2]])), -1.0)
    np.testing.assert_allclose(np.sin(np.radians(other[:, 1])), np.sin(np.radians(angles[:, 1])), atol=1e-12)
    within = np.abs(angles[:, 1]) < 90
    assert within.any() and np.all(np.abs(other[within, 1]) > 90)
    assert np.all((other >= -180) & (other < 180))


def test_resampling_writes_each_frame_as_its_source_frames_are():
    """Between source frames the angles come from matrices, which write a knee bent past 90
    degrees the other way, (180, 180 - bend, 180); at 25 fps the built-in run's knees (to about
    105 degrees) and the jump's shoulders (to about -150) must not jump between writings."""
    from sma_env.builtin import builtin_clip

    for name in ("run", "jump"):
        clip = builtin_clip(name)
        source_steps = np.abs(np.diff(clip.rotations, axis=0)).max()
        slower = clip.resampled(25.0).rotations
        assert np.abs(np.diff(slower, axis=0)).max() < 1.5 * source_steps, name
