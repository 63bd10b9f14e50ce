"""The fast renderer: a per-pixel ray-capsule oracle, ``mujoco.Renderer`` as the reference, and the
env, the dataset builder and the bench wired to it."""

import sma_env  # noqa: F401  (first: it defaults MUJOCO_GL to egl, which mujoco reads on import)

# isort: split
import dataclasses
import json

import mujoco
import numpy as np
import pytest
from conftest import DAZ_WALK, MB_JUMPS, needs_mocap
from gymnasium.utils.env_checker import check_env

from sma_env import SilhouettePoseEnv, bench
from sma_env.body import build_body, skeleton_qpos
from sma_env.builtin import default_skeleton
from sma_env.camera import CameraPose, look_at
from sma_env.fast_render import FastSilhouetteRenderer, rasterise_capsules


def _iou(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    a, b = a > 0, b > 0
    return (a & b).sum(axis=(-2, -1)) / (a | b).sum(axis=(-2, -1))


def _ray_segment_distance(ends: np.ndarray, height: int, width: int, focal: float) -> np.ndarray:
    """(K, H, W): distance from each pixel centre's ray to each segment (camera frame), by brute force."""
    u = (np.arange(width) + 0.5 - width / 2) / focal
    v = (height / 2 - np.arange(height) - 0.5) / focal
    rays = np.stack(np.broadcast_arrays(u[None, :], v[:, None], -1.0), axis=-1)
    rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
    a, e = ends[:, None, None, 0], ends[:, None, None, 1] - ends[:, None, None, 0]
    # Nearest point a + t e to the line through the camera along the ray, t clamped to the segment.
    ae, ad, ed, ee = (a * e).sum(-1), (a * rays).sum(-1), (e * rays).sum(-1), (e * e).sum(-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.clip(np.nan_to_num((ad * ed - ae) / (ee - ed * ed)), 0.0, 1.0)
    nearest = a + t[..., None] * e
    along = (nearest * rays).sum(-1)
    return np.sqrt(np.maximum((nearest * nearest).sum(-1) - along * along, 0.0))


def _random_capsules(rng: np.random.Generator, count: int) -> tuple[np.ndarray, np.ndarray]:
    centres = np.column_stack([rng.uniform(-0.6, 0.6, count), rng.uniform(-1.1, 1.1, count), -rng.uniform(3, 5, count)])
    directions = rng.normal(size=(count, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    half = rng.uniform(0.0, 0.3, count)
    ends = np.stack([centres - half[:, None] * directions, centres + half[:, None] * directions], axis=1)
    radii = rng.uniform(0.01, 0.15, count)
    # A sphere, a capsule pointing at the camera (seen end on), one level with a row, one off the image.
    ends[0, 1] = ends[0, 0]
    ends[1] = [[0.1, 0.2, -3.0], [0.12, 0.24, -3.6]]  # its axis runs through the camera
    ends[2] = [[-0.4, 0.3, -4.0], [0.4, 0.3, -4.0]]
    ends[3] = [[0.7, 0.0, -3.5], [1.5, 0.4, -3.5]]
    return ends, radii


@pytest.mark.parametrize("width", [64, 100], ids=["one-word", "two-words"])
def test_every_pixel_is_the_exact_ray_capsule_test(width):
    """The row intervals draw exactly the pixels whose ray passes within the radius of the segment."""
    height, focal = 128, 0.5 * 128 / np.tan(np.radians(15.0))
    ends, radii = _random_capsules(np.random.default_rng(7), 40)
    drawn = rasterise_capsules(ends[:, None], radii[:, None], height, width, focal) > 0
    distance = _ray_segment_distance(ends, height, width, focal)
    inside = distance <= radii[:, None, None]
    assert inside.sum() > 5000
    wrong = drawn != inside
    # Float32 rows may round a pixel whose ray grazes the surface either way, and nothing else.
    assert wrong.sum() <= 3
    assert np.all(np.abs(distance[wrong] - radii[np.nonzero(wrong)[0]]) < 1e-4)


def test_capsules_sit_where_mj_kinematics_puts_them():
    env = SilhouettePoseEnv(clips=["dance"], viewpoints=2)
    renderer = FastSilhouetteRenderer(env.body, *env.image_size)
    env.reset(seed=0, options={"frame": 40})
    episode = env._episode
    world = renderer.capsules(episode["root"][40:41], episode["local"][40:41])[0]
    model, data = env.body.model, mujoco.MjData(env.body.model)
    data.qpos[env.body.qpos_index()] = skeleton_qpos(env.body, episode["root"][40:41], episode["local"][40:41])[0]
    mujoco.mj_kinematics(model, data)
    geoms = env.body.body_geoms
    axis = data.geom_xmat[geoms].reshape(-1, 3, 3)[:, :, 2] * model.geom_size[geoms, 1:2]
    expected = np.stack([data.geom_xpos[geoms] - axis, data.geom_xpos[geoms] + axis], axis=1)
    np.testing.assert_allclose(world, expected, atol=1e-9)
    np.testing.assert_array_equal(renderer.radii, model.geom_size[geoms, 0])


def _agreement(clip, frames_wanted: int = 6):
    reference = SilhouettePoseEnv(clips=[clip], viewpoints=8)
    fast = SilhouettePoseEnv(clips=[clip], viewpoints=8, renderer="fast")
    frames = np.linspace(0, reference.clips[0].n_frames - 1, frames_wanted).astype(int)
    ious = [
        _iou(reference.render_frames(0, v, frames)["silhouettes"], fast.render_frames(0, v, frames)["silhouettes"])
        for v in range(8)
    ]
    reference.close()
    return np.concatenate(ious)


@pytest.mark.parametrize("clip", ["walk", "dance"])
def test_agrees_with_mujoco_on_builtin_clips(clip):
    ious = _agreement(clip)
    assert ious.mean() >= 0.98 and ious.min() >= 0.95


@needs_mocap
@pytest.mark.parametrize("clip", [DAZ_WALK, MB_JUMPS], ids=["daz-43-joints", "motionbuilder-31-joints"])
def test_agrees_with_mujoco_on_cmu_clips(clip):
    ious = _agreement(str(clip))
    assert ious.mean() >= 0.98 and ious.min() >= 0.95


def test_fast_env_passes_check_env_and_draws_without_gl():
    env = SilhouettePoseEnv(clips=["walk"], viewpoints=4, renderer="fast")
    check_env(env)
    observation, info = env.reset(seed=2)
    for _ in range(3):
        observation, reward, *_, info = env.step(info["pose"])
        assert reward == 0.0
    assert observation.dtype == np.uint8 and observation.shape == (128, 64)
    assert set(np.unique(observation)) == {0, 255}
    assert env.scene.body_renderer._silhouette_renderer is None  # no GL context made
    reference = SilhouettePoseEnv(clips=["walk"], viewpoints=4)
    again, _ = reference.reset(seed=2, options={"clip": 0, "view": info["camera"]["view"], "frame": 3})
    assert _iou(observation, again) > 0.97
    reference.close()


@pytest.fixture(scope="module")
def fast_env():
    return SilhouettePoseEnv(clips=["walk", "kick"], viewpoints=8, renderer="fast")


def test_a_batch_is_its_poses_one_by_one(fast_env):
    poses = fast_env.render_frames("kick", 3, np.arange(0, 120, 6))["poses"]
    batch = fast_env.render_poses(poses, view=5)
    one_by_one = np.stack([fast_env.render_poses(pose[None], view=5)[0] for pose in poses])
    np.testing.assert_array_equal(batch, one_by_one)
    assert fast_env.render_poses(poses[:0], view=5).shape == (0, 128, 64)
    # Stepping draws each frame alone; render_frames draws them all in one batch.
    batched = fast_env.render_frames("kick", 3, np.arange(5))["silhouettes"]
    observation, info = fast_env.reset(options={"clip": "kick", "view": 3})
    stepped = [observation]
    for _ in range(4):
        observation, *_, info = fast_env.step(info["pose"])
        stepped.append(observation)
    np.testing.assert_array_equal(batched, np.stack(stepped))


def test_chunks_change_nothing(fast_env):
    fast_env.reset(seed=0, options={"clip": "walk", "view": 2})
    episode = fast_env._episode
    frames = np.arange(0, 100, 9)
    cameras = [episode["cameras"][t] for t in frames]
    whole = FastSilhouetteRenderer(fast_env.body, 128, 64)
    chunked = FastSilhouetteRenderer(fast_env.body, 128, 64, chunk_size=3)
    args = (episode["root"][frames], episode["local"][frames], cameras)
    np.testing.assert_array_equal(whole.silhouettes(*args), chunked.silhouettes(*args))
    assert whole.silhouettes(*(a[:0] for a in args[:2]), []).shape == (0, 128, 64)


def test_corruption_draws_the_same_stream(fast_env):
    """The fast path corrupts as MuJoCo's does: the same draws from the generator, frame by frame
    (how many a frame takes does not depend on its content), and the same seed the same frames."""
    env = SilhouettePoseEnv(clips=["walk"], viewpoints=2, corruption="moderate", renderer="fast")
    generator = np.random.default_rng(4)
    first = env.render_frames(0, 1, np.arange(10), rng=generator)["silhouettes"]
    again = env.render_frames(0, 1, np.arange(10), rng=np.random.default_rng(4))["silhouettes"]
    np.testing.assert_array_equal(first, again)
    clean = fast_env.render_frames("walk", 1, np.arange(10))["silhouettes"]
    assert not np.array_equal(first, clean)
    reference = np.random.default_rng(4)
    mujoco = SilhouettePoseEnv(clips=["walk"], viewpoints=2, corruption="moderate")
    mujoco.render_frames(0, 1, np.arange(10), rng=reference)
    assert generator.bit_generator.state == reference.bit_generator.state


@pytest.fixture(scope="module")
def renderer():
    return FastSilhouetteRenderer(build_body(default_skeleton()), 128, 64)


def _camera(height=128, width=64, distance=4.3):
    eye = np.array([0.0, -distance, 0.9])
    return CameraPose(eye, look_at(eye, [0.0, 0.0, 0.9]), 30.0, height, width)


def test_bad_input_raises(renderer, fast_env):
    root, rest = np.array([[0.0, 0.0, 0.95]] * 2), np.tile(np.eye(3), (2, 18, 1, 1))
    with pytest.raises(ValueError, match="expected renderer 'mujoco' or 'fast', got 'opengl'"):
        SilhouettePoseEnv(clips=["walk"], renderer="opengl")
    with pytest.raises(ValueError, match=r"expected the pose to have shape \(56,\)"):
        fast_env.render_poses(np.zeros((2, 5)))
    with pytest.raises(ValueError, match=r"expected root positions of shape \(n, 3\)"):
        renderer.silhouettes(root[:, :2], rest, _camera())
    with pytest.raises(ValueError, match=r"expected local rotations of shape \(2, 18, 3, 3\)"):
        renderer.silhouettes(root, rest[:, :5], _camera())
    with pytest.raises(ValueError, match="expected cameras of 128 x 64 pixels"):
        renderer.silhouettes(root, rest, _camera(64, 64))
    with pytest.raises(ValueError, match=r"one per pose \(2\), got 3 cameras"):
        renderer.silhouettes(root, rest, [_camera()] * 3)
    with pytest.raises(ValueError, match="wholly in front of the camera"):
        renderer.silhouettes(root, rest, _camera(distance=0.1))
    # each gave an IndexError from a cast
    for bad_root, bad_rest in ((root + [np.nan, 0, 0], rest), (root, np.full_like(rest, np.inf))):
        with pytest.raises(ValueError, match="expected finite root positions and local rotations"):
            renderer.silhouettes(bad_root, bad_rest, _camera())
    with pytest.raises(ValueError, match="expected finite capsule ends and radii"):
        rasterise_capsules(np.full((1, 1, 2, 3), np.nan), [0.1], 128, 64, 200.0)
    with pytest.raises(ValueError, match=r"expected capsule ends of shape \(n, K, 2, 3\), got \(2, 3\)"):
        rasterise_capsules(np.zeros((2, 3)), [0.1], 128, 64, 200.0)
    with pytest.raises(ValueError, match=r"expected radii of shape \(K,\) or \(n, K\)"):
        rasterise_capsules(np.zeros((2, 4, 2, 3)), [0.1, 0.2], 128, 64, 200.0)
    with pytest.raises(ValueError, match="at least 1 x 1 pixels"):
        FastSilhouetteRenderer(renderer.body, 0, 64)
    with pytest.raises(ValueError, match="chunk_size to be a positive"):
        FastSilhouetteRenderer(renderer.body, 128, 64, chunk_size=0)
    model = renderer.body.model.__copy__()
    model.geom_type[renderer.body.body_geoms[0]] = mujoco.mjtGeom.mjGEOM_BOX
    with pytest.raises(ValueError, match="draws capsules and spheres.*mjGEOM_BOX.*renderer='mujoco'"):
        FastSilhouetteRenderer(dataclasses.replace(renderer.body, model=model), 128, 64)


def test_bench_renderers_ends_with_its_json_figures(capsys):
    figures = bench.main(
        ["--renderers", "--batch-sizes", "1", "4", "--rounds", "1", "--clips", "walk", "--frame-step", "40"]
    )
    last = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert last == figures
    assert set(last["fast_per_s"]) == {"1", "4"} and last["mujoco_per_s"]["4"] > 0
    assert last["agreement"]["frames"] == 8 * 4 and last["agreement"]["mean_iou"] >= 0.98
