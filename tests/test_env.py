import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from conftest import DAZ_WALK, MB_JUMPS, MOCAP_FILES, needs_mocap
from gymnasium.utils.env_checker import check_env

import sma_env
from sma_env import BUILTIN_NAMES, SilhouettePoseEnv, builtin_clip
from sma_env.body import skeleton_qpos
from sma_env.metrics import SCORES
from sma_env.render import BodyRenderer
from sma_env.scene import Scene


@pytest.fixture(scope="module")
def walk_env():
    env = SilhouettePoseEnv(clips=["walk", "run"], viewpoints=8, render_mode="rgb_array")
    yield env
    env.close()


def test_registered_and_made_by_id():
    env = gym.make(sma_env.ENV_ID, clips=["walk"], viewpoints=4)
    silhouette, info = env.reset(seed=1)
    assert silhouette.shape == (128, 64) and silhouette.dtype == np.uint8
    assert set(np.unique(silhouette)) <= {0, 255} and silhouette.any()
    assert env.unwrapped.pose_layout[:2] == ("heading.cos", "heading.sin")
    assert env.action_space.shape == (len(env.unwrapped.pose_layout),)
    env.close()


def test_check_env_passes():
    env = SilhouettePoseEnv(clips=["walk"], viewpoints=4, render_mode="rgb_array")
    check_env(env, skip_render_check=False)
    env.close()


@pytest.mark.parametrize("clip", ["walk", "run"])
def test_returning_the_last_truth_scores_exactly_zero(walk_env, clip):
    _, info = walk_env.reset(seed=3, options={"clip": clip})
    done = False
    while not done:
        previous = info
        _, reward, done, truncated, info = walk_env.step(previous["pose"])
        assert reward == 0.0
        for key in SCORES:
            assert info[key] == 0.0, key
        assert info["frame"] == previous["frame"] + 1


def test_a_wrong_estimate_scores_badly(walk_env):
    _, info = walk_env.reset(seed=3)
    wrong = info["pose"].copy()
    wrong[:2] = -wrong[:2]  # facing the other way
    _, reward, *_, scored = walk_env.step(wrong)
    assert reward == -scored["angle_error_deg"] and scored["angle_error_deg"] > 3
    assert scored["mpjpe_mm"] > 50 and scored["marker_error_pct_height"] > 1
    assert scored["heading_error_deg"] == pytest.approx(180.0)
    assert tuple(walk_env.unwrapped.score(wrong, 0)) == SCORES  # the scores metrics.SCORES names, in order


def test_the_heading_error_is_wrapped_and_unsigned(walk_env):
    _, info = walk_env.reset(seed=3)
    heading = np.arctan2(info["pose"][1], info["pose"][0])
    for turn_deg in (-170.0, -25.0, 25.0, 190.0):
        turned = info["pose"].copy()
        turned[:2] = np.cos(heading + np.radians(turn_deg)), np.sin(heading + np.radians(turn_deg))
        scored = walk_env.unwrapped.score(turned)
        assert scored["heading_error_deg"] == pytest.approx(abs((turn_deg + 180.0) % 360.0 - 180.0))


def test_info_holds_the_truth_of_the_frame_returned(walk_env):
    silhouette, info = walk_env.reset(seed=5, options={"clip": "walk", "view": 2})
    assert info["clip"] == "walk" and info["frame"] == 0 and info["camera"]["view"] == 2
    assert info["camera"]["azimuth_deg"] == 90.0
    assert info["joints_3d"].shape == (15, 3) and info["joints_2d"].shape == (15, 2)
    np.testing.assert_allclose(info["joints_3d"][0], 0.0)  # root-relative; the pelvis is the root
    # The projected joints fall on the silhouette.
    columns, rows = np.round(info["joints_2d"]).astype(int).T
    inside = (rows >= 0) & (rows < 128) & (columns >= 0) & (columns < 64)
    assert inside.all()
    assert (silhouette[rows, columns] > 0).mean() >= 0.9


def test_re_rendering_the_true_pose_reproduces_the_silhouette(walk_env):
    silhouette, info = walk_env.reset(seed=0, options={"clip": 1, "view": 5})
    env = walk_env
    renderer = BodyRenderer(env.body, *env.image_size)
    episode = env._episode
    local = env.codec.decode(info["pose"], episode["bearing"][:1])
    qpos = np.zeros(env.body.model.nq)
    qpos[env.body.qpos_index()] = skeleton_qpos(env.body, episode["root"][:1], local)[0]
    renderer.set_pose(qpos, episode["cameras"][0])
    again = renderer.silhouette()
    renderer.close()
    iou = np.logical_and(again, silhouette).sum() / np.logical_or(again, silhouette).sum()
    assert iou > 0.99


def test_the_camera_follows_the_root(walk_env):
    walk_env.reset(seed=0, options={"clip": "walk", "view": 2})
    centres = []
    done = False
    info = None
    while not done:
        silhouette, _, done, _, info = walk_env.step(walk_env._episode["poses"][walk_env._episode["frame"]])
        centres.append(np.nonzero(silhouette)[1].mean())
    assert np.ptp(centres) < 16  # a side view of a walk across several metres stays in frame
    assert info["frame"] == walk_env.clips[0].n_frames - 1


def test_rgb_array_draws_the_ghost(walk_env):
    """The same frame drawn after two different estimates differs: the ghost is the estimate."""
    drawn = []
    for turned in (False, True):
        _, info = walk_env.reset(seed=0, options={"clip": "walk", "view": 0})
        estimate = info["pose"].copy()
        if turned:
            estimate[:2] = [0.0, 1.0]  # a quarter turn
        walk_env.step(estimate)
        drawn.append(walk_env.render().astype(int))
    assert drawn[0].shape == (384, 192, 3)
    assert np.abs(drawn[1] - drawn[0]).sum() > 0
    # The ghost is drawn on the frame its estimate was scored against, not on the next one.
    env = walk_env.unwrapped
    np.testing.assert_array_equal(drawn[1], env.scene.shaded(env._episode, 0, estimate))
    assert np.abs(env.scene.shaded(env._episode, 1, estimate) - drawn[1]).sum() > 0


@pytest.mark.parametrize(
    "action, match",
    [
        (np.full(56, np.nan), "expected a finite action"),
        (np.full(56, np.inf), "expected a finite action"),
        (np.zeros(55), r"expected the action to have shape \(56,\)"),
        (np.zeros((2, 56)), r"shape \(56,\)"),
        ("walk", r"expected the action as numbers of shape \(56,\).*got str 'walk'"),
        ([[0.0] * 56, [0.0]], r"expected the action as numbers of shape \(56,\)"),
        (np.ones(56, dtype=bool), r"expected the action as numbers.*booleans are not angles"),
        (["0.5"] * 56, r"expected the action as numbers.*text and other objects are not angles"),
        ([None] * 56, r"expected the action as numbers.*text and other objects are not angles"),
    ],
    ids=["nan", "inf", "short", "batched", "text", "ragged", "bool", "numeric text", "none"],
)
def test_bad_actions_raise(walk_env, action, match):
    walk_env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        walk_env.step(action)


def test_same_seed_same_bytes():
    def run(seed):
        env = SilhouettePoseEnv(clips=["walk", "jump"], viewpoints=32, corruption="moderate")
        frames = []
        observation, info = env.reset(seed=seed)
        frames.append(observation.tobytes())
        for _ in range(8):
            observation, *_, info = env.step(info["pose"])
            frames.append(observation.tobytes())
        env.close()
        return frames, info["clip"], info["camera"]["view"]

    assert run(11) == run(11)
    assert run(11) != run(12)


def test_a_seed_is_a_whole_number():
    """Gymnasium took True for the seed 1 and refused NumPy's ints with its own error type."""
    env = SilhouettePoseEnv(clips=["walk"], viewpoints=8, corruption="moderate")
    first = env.reset(seed=3)[0]
    np.testing.assert_array_equal(env.reset(seed=np.int64(3))[0], first)
    for seed in (True, False, -1, 1.5, "3"):
        with pytest.raises(ValueError, match=f"expected seed as a whole number of 0 or more, or None, got {seed!r}"):
            env.reset(seed=seed)
    env.close()


def _make_walk():
    return gym.make(sma_env.ENV_ID, clips=["walk"], viewpoints=8)


def _run_vector(vector):
    observations, infos = vector.reset(seed=[0, 1])
    assert observations.shape == (2, 128, 64)
    for _ in range(3):
        observations, rewards, terminated, truncated, infos = vector.step(infos["pose"].astype(np.float32))
        assert np.all(rewards <= 0) and np.all(rewards > -1e-3)  # float32 rounding of a perfect estimate
    vector.close()


def test_sync_and_spawned_async_vector_envs():
    _run_vector(gym.vector.SyncVectorEnv([_make_walk, _make_walk]))
    _run_vector(gym.vector.AsyncVectorEnv([_make_walk, _make_walk], context="spawn"))


def test_forked_async_vector_env_in_a_fresh_process():
    """The default (fork) context works when the parent has not rendered: contexts are lazy."""
    script = (
        "import gymnasium as gym, numpy as np, sma_env\n"
        "make = lambda: gym.make(sma_env.ENV_ID, clips=['walk'], viewpoints=8)\n"
        "vector = gym.vector.AsyncVectorEnv([make, make], context='fork')\n"
        "observations, infos = vector.reset(seed=[0, 1])\n"
        "observations, rewards, *_ = vector.step(infos['pose'].astype(np.float32))\n"
        "print(observations.shape, float(np.abs(rewards).max()))\n"
        "vector.close()\n"
    )
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("(2, 128, 64)")


def test_fork_after_a_gl_context_is_an_error_not_a_hang(walk_env):
    walk_env.reset(seed=0)  # this process now has a GL context
    with pytest.raises(RuntimeError, match="context='spawn'"):
        gym.vector.AsyncVectorEnv([_make_walk, _make_walk], context="fork").reset(seed=0)


def test_bad_configuration_raises():
    with pytest.raises(ValueError, match="built-in clip name"):
        SilhouettePoseEnv(clips=["moonwalk"])
    with pytest.raises(ValueError, match="render_mode None or 'rgb_array'"):
        SilhouettePoseEnv(clips=["walk"], render_mode="human")
    with pytest.raises(ValueError, match="expected reset options"):
        SilhouettePoseEnv(clips=["walk"], viewpoints=2).reset(options={"speed": 2})
    for options in ("x", [("view", 1)]):
        with pytest.raises(ValueError, match="expected reset options as a dict"):
            SilhouettePoseEnv(clips=["walk"], viewpoints=2).reset(options=options)
    for view in (7, True, 1.0):  # out of range; a bool or a float is not an index
        with pytest.raises(ValueError, match=r"options\['view'\]"):
            SilhouettePoseEnv(clips=["walk"], viewpoints=2).reset(options={"view": view})
    with pytest.raises(ValueError, match="clip name among"):
        SilhouettePoseEnv(clips=["walk"], viewpoints=2).reset(options={"clip": "run"})
    with pytest.raises(ValueError, match=r"expected view to be an index in \[0, 2\), got -1$"):  # no options here
        SilhouettePoseEnv(clips=["walk"], viewpoints=2).render_poses(np.eye(1, 56), -1)
    with pytest.raises(ValueError, match="at least 2 frames"):
        SilhouettePoseEnv(clips=[builtin_clip("walk").slice(0, 1)], viewpoints=1)
    with pytest.raises(ValueError, match="finite viewpoint azimuth"):
        SilhouettePoseEnv(clips=["walk"], viewpoints=[float("nan")])
    with pytest.raises(ValueError, match=r"elevation in \[-90, 90\]"):
        SilhouettePoseEnv(clips=["walk"], viewpoints=[(0.0, 200.0)])
    for stature in (float("inf"), 0.0, -1.7):
        with pytest.raises(ValueError, match="finite, positive stature"):
            SilhouettePoseEnv(clips=["walk"], stature=stature)
    with pytest.raises(TypeError, match="stature as a number of metres"):
        SilhouettePoseEnv(clips=["walk"], stature="1.7")
    for rate in (True, "30", 0.5, 1e6, float("nan")):  # built-in clips are checked as files are
        with pytest.raises(ValueError, match="expected frame_rate as a number of frames per second from 1 to 2000"):
            SilhouettePoseEnv(clips=["walk"], frame_rate=rate)
    with pytest.raises(ValueError, match="expected drop_reference_frame as True or False, got 'no'"):
        SilhouettePoseEnv(clips=["walk"], drop_reference_frame="no")
    for views in ([True], ["90"], [(0.0, "30")]):
        with pytest.raises(ValueError, match="expected a viewpoint as an azimuth or"):
            SilhouettePoseEnv(clips=["walk"], viewpoints=views)
    with pytest.raises(ValueError, match="expected viewpoints as a list, got a dict"):
        SilhouettePoseEnv(clips=["walk"], viewpoints={0: 1})


def test_a_built_in_name_is_the_built_in_clip_even_beside_a_folder_of_that_name(tmp_path, monkeypatch):
    from sma_env.bvh import save_bvh

    (tmp_path / "run").mkdir()
    save_bvh(builtin_clip("walk"), tmp_path / "run" / "walk.bvh")
    monkeypatch.chdir(tmp_path)
    with pytest.warns(
        UserWarning, match="'run' names the built-in clip; to read the file or folder 'run' here, write ./run"
    ):
        env = SilhouettePoseEnv(clips=["run"], viewpoints=1)
    assert env.clips[0].source == "builtin:run"
    assert SilhouettePoseEnv(clips=["./run"], viewpoints=1).clips[0].name == "walk"  # the folder's file
    with pytest.raises(ValueError, match="target_height must be a finite"):
        SilhouettePoseEnv(clips=["walk"], camera={"target_height": float("nan")})
    with pytest.raises(ValueError, match="expected viewpoints as a whole number"):
        SilhouettePoseEnv(clips=["walk"], viewpoints=4.0)


def test_a_failed_reset_leaves_the_episode_as_it_was(walk_env):
    _, info = walk_env.reset(seed=0, options={"clip": "walk", "view": 1})
    _, _, _, _, info = walk_env.step(info["pose"])
    last = walk_env.unwrapped.clips[0].n_frames - 1
    with pytest.raises(ValueError, match=rf"frame index in \[0, {last}\]"):
        walk_env.reset(options={"clip": "walk", "view": 2, "frame": last + 1})
    _, _, _, _, after = walk_env.step(info["pose"])  # the old episode goes on, from view 1
    assert after["frame"] == info["frame"] + 1 and after["camera"]["view"] == 1 and after["angle_error_deg"] == 0.0
    with pytest.raises(ValueError, match="frame index"):
        walk_env.unwrapped.score(info["pose"], walk_env.unwrapped.clips[0].n_frames)
    with pytest.raises(ValueError, match="integer frame indices"):
        walk_env.unwrapped.render_frames(0, 0, np.arange(10) > 5)
    assert walk_env.unwrapped.render_frames(0, 0, [])["silhouettes"].shape == (0, *walk_env.observation_space.shape)
    # From the frame before the last, an episode steps once, to the clip's end; the last frame
    # can be shown, not stepped from.
    _, info = walk_env.reset(options={"clip": "walk", "view": 2, "frame": last - 1})
    *_, terminated, truncated, _ = walk_env.step(info["pose"])
    assert terminated and not truncated
    _, info = walk_env.reset(options={"clip": "walk", "view": 2, "frame": last})
    with pytest.raises(RuntimeError, match="the episode has terminated"):
        walk_env.step(info["pose"])


def test_a_failed_reset_leaves_the_corruption_stream_as_it_was():
    """The episode in progress draws the same noise after a reset that raised, whether that reset
    brought a seed of its own or drew a clip before its frame was refused."""

    def run(failed_resets):
        env = SilhouettePoseEnv(clips=["walk", "run"], viewpoints=2, renderer="fast", corruption="moderate")
        _, info = env.reset(seed=0, options={"clip": 0, "view": 1})
        observation, *_, info = env.step(info["pose"])
        for options in failed_resets:
            with pytest.raises(ValueError, match="frame index"):
                env.reset(**options)
        frames = [env.step(info["pose"])[0] for _ in range(3)]
        env.close()
        return frames

    untouched = run([])
    failed = run([{"seed": 7, "options": {"frame": -1}}, {"options": {"view": 0, "frame": 10**6}}])
    for before, after in zip(untouched, failed):
        np.testing.assert_array_equal(after, before)


def test_the_image_does_not_turn_over_the_pole():
    """Near straight down the camera's right comes from the azimuth, as it does lower down."""
    env = SilhouettePoseEnv(clips=["walk"], viewpoints=[(135.0, 80.0), (135.0, 89.0), (135.0, 90.0)])
    scene = env.unwrapped.scene
    rights = [scene.cameras(view, np.zeros((1, 3)))[0].rotation[:, 0] for view in env.unwrapped.viewpoints]
    for right in rights[1:]:
        np.testing.assert_allclose(right, rights[0], atol=1e-9)


def test_split_clips_gives_the_first_part_and_the_rest():
    from sma_env.specs import split_clips

    seen, unseen = split_clips(["walk", "run"], 0.25)
    whole = sma_env.builtin_clip("walk")
    assert [c.name for c in seen] == [f"walk[:{seen[0].n_frames}]", f"run[:{seen[1].n_frames}]"]
    assert seen[0].n_frames == round(0.25 * whole.n_frames) and seen[0].n_frames + unseen[0].n_frames == whole.n_frames
    np.testing.assert_array_equal(unseen[0].rotations, whole.rotations[seen[0].n_frames :])
    env = SilhouettePoseEnv(clips=unseen, viewpoints=1)  # the rest plays as clips of their own
    assert env.reset(seed=0)[1]["clip"] in {c.name for c in unseen}
    for fraction in (0.0, 1.0, -0.5):
        with pytest.raises(ValueError, match="strictly between 0 and 1"):
            split_clips(["walk"], fraction)
    with pytest.raises(ValueError, match="fewer than 3 frames before it"):
        split_clips(["walk"], 0.001)


def test_mixing_skeletons_is_an_error(other_skeleton_bvh):
    with pytest.raises(ValueError, match="share a skeleton.*joint names, offsets or orders differ"):
        SilhouettePoseEnv(clips=["walk", str(other_skeleton_bvh)])


@needs_mocap
def test_mixing_the_cmu_skeletons_is_an_error():
    with pytest.raises(ValueError, match="share a skeleton"):
        SilhouettePoseEnv(clips=["walk", str(DAZ_WALK)])
    with pytest.raises(ValueError, match="share a skeleton"):
        SilhouettePoseEnv(clips=[str(DAZ_WALK), str(MB_JUMPS)])


def _every_clip():
    return [(name,) for name in BUILTIN_NAMES] + [(str(path),) for path in MOCAP_FILES]


@pytest.mark.parametrize("clip", [c[0] for c in _every_clip()], ids=lambda c: c.rsplit("/", 1)[-1])
def test_every_clip_plays_to_the_end_and_is_seen_from_every_view(clip):
    env = SilhouettePoseEnv(clips=[clip], viewpoints=32)
    n_frames = env.clips[0].n_frames
    for view in range(32):
        frames = np.linspace(0, n_frames - 1, 5).astype(int)
        rendered = env.render_frames(0, view, frames)
        areas = (rendered["silhouettes"] > 0).sum(axis=(1, 2))
        assert areas.min() > 150, f"view {view}: a near-empty silhouette"
    _, info = env.reset(seed=0, options={"view": 3})
    steps, done = 0, False
    while not done:
        _, reward, done, truncated, info = env.step(info["pose"])
        assert reward == 0.0 and not truncated
        steps += 1
    assert steps == n_frames - 1
    env.close()


def test_render_poses_draws_a_pose_where_the_env_would(walk_env):
    """A pose rendered standing at the origin has the silhouette of the frame it came from,
    up to where it stands in the image (the env's camera follows the root; this one is fixed)."""
    silhouette, info = walk_env.reset(seed=0, options={"clip": "walk", "view": 3})
    again = walk_env.render_poses(info["pose"][None], view=3)[0]
    assert again.dtype == np.uint8 and again.shape == silhouette.shape
    area, area_again = (silhouette > 0).sum(), (again > 0).sum()
    assert abs(area - area_again) / area < 0.08

    # Aligned on their centroids, the two silhouettes overlap almost entirely.
    def centred(mask):
        rows, columns = np.nonzero(mask)
        return np.roll(mask > 0, (64 - int(rows.mean()), 32 - int(columns.mean())), axis=(0, 1))

    a, b = centred(silhouette), centred(again)
    assert (a & b).sum() / (a | b).sum() > 0.8
    # It does not disturb the episode: the next step is scored as before.
    _, reward, *_ = walk_env.step(info["pose"])
    assert reward == 0.0
    with pytest.raises(ValueError, match="to have shape"):
        walk_env.render_poses(np.zeros((2, 5)))
    assert walk_env.render_poses(np.zeros((0, len(info["pose"]))), view=3).shape == (0, 128, 64)


def test_pose_joints_are_the_info_joints(walk_env):
    _, info = walk_env.reset(seed=0, options={"clip": "run", "view": 5})
    joints = walk_env.pose_joints(info["pose"][None], info["camera"]["bearing_deg"])[0]
    np.testing.assert_allclose(joints, info["joints_3d"], atol=1e-9)
    for bearing, kind in ((True, "booleans"), ("30", "text or objects")):
        with pytest.raises(ValueError, match=f"bearing_deg as real numbers, got {kind}"):
            walk_env.pose_joints(info["pose"][None], bearing)


def test_only_reset_draws_a_clip_or_view_for_none(walk_env):
    """None asks reset for a random clip or view; elsewhere it was drawn too, from the episode's
    generator, which shifted the next reset's choices."""
    _, info = walk_env.reset(seed=1)
    for call, what in (
        (lambda: walk_env.render_poses(info["pose"][None], view=None), "view"),
        (lambda: walk_env.frame_geometry(None, 0), "clip"),
        (lambda: walk_env.render_frames(0, None, [0]), "view"),
    ):
        with pytest.raises(ValueError, match=f"expected {what} to be an index in .*got None"):
            call()


@pytest.mark.parametrize("clip", ["walk", "run", pytest.param(DAZ_WALK, marks=needs_mocap, id="cmu_07_01")])
def test_the_marker_errors_body_height_is_the_silhouettes(clip):
    """The marker error divides by ``body_height_px`` (stature at the root's depth): on every frame
    it is the rendered silhouette's height in rows to within 10 %, and on average to within 5 %."""
    env = SilhouettePoseEnv(clips=[clip], viewpoints=2)
    ratios = []
    for view in range(2):
        observation, info = env.reset(seed=0, options={"clip": 0, "view": view, "frame": 0})
        while True:
            rows = np.flatnonzero(observation.any(axis=1))
            ratios.append((rows[-1] - rows[0] + 1) / info["body_height_px"])
            observation, _, terminated, truncated, info = env.step(info["pose"])
            if terminated or truncated:
                break
    env.close()
    assert 0.9 < min(ratios) and max(ratios) < 1.1, (min(ratios), max(ratios))
    assert np.mean(ratios) == pytest.approx(1.0, abs=0.05)


def test_a_camera_that_sees_none_of_the_body_is_warned_of():
    env = SilhouettePoseEnv(clips=["walk"], viewpoints=2, camera={"target_height": 100.0})  # 170 m up
    with pytest.warns(UserWarning, match="the camera sees none of the body on the episode's first frame"):
        observation, _ = env.reset(seed=0)
    assert not observation.any()
    env.close()


def test_a_camera_inside_the_body_is_refused():
    with pytest.raises(ValueError, match=r"behind the camera plane on frame \d+.*CameraConfig.distance, now 0.15 m"):
        SilhouettePoseEnv(clips=["walk"], viewpoints=2, camera={"distance": 0.15})  # joints at 1e8 pixels, 62,545 %


def test_a_fixed_camera_that_a_clip_runs_past_is_refused_when_the_env_is_made():
    """The run leaves the camera's start behind from 12 of the 32 views: refused at once, not at
    whichever later reset draws one of them (a vector env's autoreset, say)."""
    message = r"clip .run. from view \d+: a scored joint is .* \(joints are behind the camera from 12 of 32 viewpoints"
    with pytest.raises(ValueError, match=message + ".*or play clips that stay near where they start"):
        SilhouettePoseEnv(clips=["walk", "run"], camera={"follow": False})
    SilhouettePoseEnv(clips=["walk"], camera={"follow": False}).close()  # the walk stays in front


def test_an_env_pickles_and_copies_after_rendering_and_the_copy_goes_on_as_it_would_have():
    """A GL renderer cannot be copied: the copy makes its own, so an agent can branch an episode."""
    import copy
    import pickle

    env = SilhouettePoseEnv(clips=["walk"], viewpoints=4, render_mode="rgb_array")
    _, info = env.reset(seed=3)
    env.render()
    for _ in range(3):
        env.step(info["pose"])
    copies = [copy.deepcopy(env), pickle.loads(pickle.dumps(env))]
    frames = []
    for each in (env, *copies):
        steps = [each.step(info["pose"]) for _ in range(3)]
        frames.append((np.stack([step[0] for step in steps]), [step[1] for step in steps], each.render()))
        each.close()
    for observations, rewards, shaded in frames[1:]:
        np.testing.assert_array_equal(observations, frames[0][0])
        assert rewards == frames[0][1]
        np.testing.assert_array_equal(shaded, frames[0][2])


def test_a_scene_without_a_ghost_has_no_shaded_view():
    env = SilhouettePoseEnv(clips=["walk"], viewpoints=2)
    geometry = env.scene.geometry(0, 1)
    with pytest.raises(RuntimeError, match="built without a ghost body: build it with ghost=True"):
        env.scene.shaded(geometry, 0, None)
    env.close()


def test_a_scene_checks_its_renderer_and_its_corruptions_stream():
    env = SilhouettePoseEnv(clips=["walk"], viewpoints=2, corruption="moderate")
    scene = env.scene
    settings = dict(
        clips=scene.clips,
        skeleton=scene.skeleton,
        viewpoints=scene.viewpoints,
        camera_config=scene.camera_config,
        corruption=scene.corruption,
        image_size=scene.image_size,
        stature=1.7,
        ghost=False,
    )
    with pytest.raises(ValueError, match="expected renderer 'mujoco' or 'fast', got 'opengl'"):
        Scene(**settings, renderer="opengl")
    with pytest.raises(ValueError, match="this scene corrupts its silhouettes: pass rng as a np.random.Generator"):
        scene.render_frames(0, 1, np.arange(3), None)
    env.close()


def test_calls_that_raise_leave_the_episode_in_progress():
    """render_frames refused for its rng had already ended the episode, and a reset that raised
    once its new episode was made (a warning turned into an error, say) left the new one."""
    env = SilhouettePoseEnv(clips=["walk", "run"], viewpoints=2, renderer="fast", corruption="mild")
    twin = SilhouettePoseEnv(clips=["walk", "run"], viewpoints=2, renderer="fast", corruption="mild")
    _, info = env.reset(seed=0, options={"clip": 0, "view": 0, "frame": 5})
    _, twin_info = twin.reset(seed=0, options={"clip": 0, "view": 0, "frame": 5})
    with pytest.raises(ValueError, match="pass rng as a np.random.Generator"):
        env.render_frames(0, 0, [0], rng=5)
    silhouette = env.scene.silhouette

    def fails(*args):
        raise RuntimeError("refused while observing")

    env.unwrapped.scene.silhouette = fails
    with pytest.raises(RuntimeError, match="refused while observing"):
        env.reset(options={"clip": 1, "view": 1, "frame": 0})
    env.unwrapped.scene.silhouette = silhouette
    for _ in range(3):  # the episode goes on as the twin's, which nothing interrupted
        observation, _, _, _, info = env.step(info["pose"])
        expected, _, _, _, twin_info = twin.step(twin_info["pose"])
        np.testing.assert_array_equal(observation, expected)
    assert info["clip"] == "walk" and info["frame"] == 8 and info["camera"]["view"] == 0


def test_clips_in_a_set_and_poses_too_large_to_turn_are_refused():
    """A set's order changes from process to process (so did the clip a seed drew), and an angle
    of 1e308 passed as finite, then turned into NaN joints."""
    with pytest.raises(ValueError, match=r"expected clips in an order \(a list or tuple\), got a set"):
        SilhouettePoseEnv(clips={"walk", "run"})
    with pytest.raises(ValueError, match="expected a ring of at most 100,000 viewpoints, got 1,000,000,000"):
        SilhouettePoseEnv(clips=["walk"], viewpoints=10**9)  # minutes of work and gigabytes before
    env = SilhouettePoseEnv(clips=["walk"], viewpoints=2, renderer="fast")
    _, info = env.reset(seed=0)
    pose = info["pose"].copy()
    pose[5] = 1e308
    with pytest.raises(ValueError, match=r"expected the action's entries within \+-1e\+06 \(radians\)"):
        env.step(pose)
    with pytest.raises(ValueError, match=r"entries within \+-1e\+06"):
        env.unwrapped.pose_joints(pose[None], 0.0)
