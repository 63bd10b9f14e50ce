"""``SilhouettePose-v0``: estimate the pose of a body from the silhouette a camera sees.

Each episode plays one clip from one viewpoint. ``reset`` returns the silhouette of frame 0; each
``step(action)`` scores ``action`` as an estimate of the frame last returned, then returns the
next frame. The episode terminates when the clip's last frame is returned. ``info`` always holds
the truth of the frame just returned, and a step's ``info`` the scores of its action, so an agent
that returns the previous ``info["pose"]`` scores exactly zero. ``info["pose"]`` is float64, the
precision it is scored in; ``step`` takes float64 as well as the ``action_space``'s float32 (cast to
float32, the truth scores within about 1e-6 degrees of zero).
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from sma_env import metrics
from sma_env.body import BVH_TO_WORLD
from sma_env.camera import CameraConfig
from sma_env.checks import is_number, is_whole, real_array
from sma_env.corruption import Corruption
from sma_env.scene import Scene, check_renderer
from sma_env.specs import ClipSpec, check_distinct_names, resolve_clips, resolve_viewpoints, shared_skeleton

MAX_IMAGE_SIDE = 2048  # pixels: the offscreen framebuffer, 3 times larger for the shaded view, must fit GL's limits


def _elevation_deg(sight: np.ndarray) -> np.ndarray:
    """(T,) degrees above the horizon of (T, 3) directions, world axes (Z up)."""
    return np.degrees(np.arctan2(sight[:, 2], np.hypot(sight[:, 0], sight[:, 1])))


def _is_index(value: Any, count: int) -> bool:
    """Whether ``value`` is a whole number (not a bool) in [0, count)."""
    return is_whole(value, 0) and value < count


class SilhouettePoseEnv(gym.Env):
    """Silhouettes of motion-capture clips in, pose estimates out.

    Args:
        clips: Clip objects, BVH paths, folders of BVH files or built-in names (one or a list);
            by default the built-in library. All must share one skeleton.
        viewpoints: see ``specs.resolve_viewpoints``; by default 32 azimuths on the equator.
        image_size: (height, width) of the silhouette, pixels.
        frame_rate: frames per second; clips are resampled to it.
        camera: a ``CameraConfig`` or a dict of its fields.
        corruption: a ``Corruption``, a preset name (``"mild"``, ``"moderate"``, ``"severe"``),
            a level in [0, 1], or a dict of its fields.
        stature: body height in metres.
        render_mode: None or ``"rgb_array"``: a shaded view of the frame the latest estimate was
            scored against (the observation before the latest), that estimate drawn on it as a
            ghost; before the first step, the episode's first frame alone.
        drop_reference_frame: drop the leading frames of BVH files that no performer makes (CMU's
            T-pose reference frame and the converter's blend from it; see ``load_bvh``).
        renderer: what draws the silhouettes: ``"mujoco"`` (``mujoco.Renderer``, the reference)
            or ``"fast"`` (``FastSilhouetteRenderer``: the same capsules in NumPy, batched, with
            no GL context). The shaded ``rgb_array`` view is always MuJoCo's.

    Example:
        >>> import gymnasium as gym, sma_env
        >>> env = gym.make("sma_env/SilhouettePose-v0", clips=["walk"], viewpoints=8)
        >>> silhouette, info = env.reset(seed=0)
        >>> silhouette.shape, silhouette.dtype.name
        ((128, 64), 'uint8')
        >>> _, reward, terminated, truncated, info = env.step(info["pose"].astype("float32"))
        >>> bool(info["angle_error_deg"] < 1e-3)
        True
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(
        self,
        clips: ClipSpec | Sequence[ClipSpec] | None = None,
        viewpoints: Any = None,
        image_size: tuple[int, int] = (128, 64),
        frame_rate: float = 30.0,
        camera: CameraConfig | dict | None = None,
        corruption: Any = None,
        stature: float = 1.7,
        render_mode: str | None = None,
        drop_reference_frame: bool = True,
        renderer: str = "mujoco",
    ) -> None:
        check_renderer(renderer)  # before the clips are read, which can take a while
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"expected render_mode None or 'rgb_array', got {render_mode!r}")
        if (
            not isinstance(image_size, (tuple, list, np.ndarray))
            or len(image_size) != 2
            or not all(is_whole(n, 8) and n <= MAX_IMAGE_SIDE for n in image_size)
        ):
            raise ValueError(
                f"expected image_size as (height, width), whole numbers of pixels from 8 to {MAX_IMAGE_SIDE}, "
                f"got {image_size!r}"
            )
        if not is_number(stature):
            raise TypeError(f"expected stature as a number of metres, got {stature!r}")
        if not (np.isfinite(stature) and stature > 0):
            raise ValueError(f"expected a finite, positive stature in metres, got {stature}")
        self.render_mode = render_mode
        self.renderer = renderer
        self.metadata = {**self.metadata, "render_fps": frame_rate}
        self.clips = resolve_clips(clips, frame_rate, drop_reference_frame)
        check_distinct_names(self.clips)
        skeleton = shared_skeleton(self.clips)
        short = [clip.name for clip in self.clips if clip.n_frames < 2]
        if short:
            raise ValueError(
                f"expected clips of at least 2 frames at {frame_rate} frames per second (a step scores one "
                f"frame and shows the next), got {short} with 1"
            )
        self.skeleton = skeleton
        self.viewpoints = resolve_viewpoints(viewpoints)
        if camera is not None and not isinstance(camera, (CameraConfig, Mapping)):
            raise ValueError(f"expected camera as a CameraConfig or a dict of its fields, got {camera!r}")
        self.camera_config = camera if isinstance(camera, CameraConfig) else CameraConfig(**(camera or {}))
        self.corruption = Corruption.from_spec(corruption)
        self.image_size = (int(image_size[0]), int(image_size[1]))
        self.frame_rate = float(frame_rate)
        self.scene = Scene(
            clips=self.clips,
            skeleton=skeleton,
            viewpoints=self.viewpoints,
            camera_config=self.camera_config,
            corruption=self.corruption,
            image_size=self.image_size,
            stature=stature,
            renderer=renderer,
            ghost=render_mode == "rgb_array",
        )
        self.body, self.codec = self.scene.body, self.scene.codec
        self.pose_layout: tuple[str, ...] = self.codec.names
        self.marker_names: tuple[str, ...] = self.scene.marker_names
        self.marker_partners = self.scene.marker_partners  # each scored joint's other-side twin

        self.observation_space = spaces.Box(0, 255, self.image_size, dtype=np.uint8)
        low = np.full(self.codec.dim, -np.pi, dtype=np.float32)
        low[:2] = -1.0
        self.action_space = spaces.Box(low, -low, dtype=np.float32)
        self._episode: dict[str, Any] | None = None
        self._ghost_pose: np.ndarray | None = None
        self._ghost_frame: int | None = None  # the frame the ghost's estimate was scored against

    def _start_episode(self, clip_index: int, view_index: int) -> None:
        self._episode = {**self.scene.geometry(clip_index, view_index), "frame": 0}

    # -- the Gymnasium interface --------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        # A reset that raises leaves the episode as it was, its generator included: a new seed, or
        # a clip or view drawn before the frame is checked, would otherwise change the corruption
        # the episode still in progress draws from then on.
        generator, generator_seed = self._np_random, self._np_random_seed
        state = None if generator is None else generator.bit_generator.state
        episode = self._episode, self._ghost_pose, self._ghost_frame  # _reset makes a new episode dict
        try:
            return self._reset(seed, options)
        except BaseException:  # a warning turned into an error, too, once the new episode is made
            self._np_random, self._np_random_seed = generator, generator_seed
            if generator is not None:
                generator.bit_generator.state = state
            self._episode, self._ghost_pose, self._ghost_frame = episode
            raise

    def _reset(self, seed: int | None, options: dict | None):
        if seed is not None:  # Gymnasium takes True for the seed 1 and refuses NumPy's ints
            if not is_whole(seed, 0):
                raise ValueError(f"expected seed as a whole number of 0 or more, or None, got {seed!r}")
            seed = int(seed)
        super().reset(seed=seed)
        if options is not None and not isinstance(options, Mapping):
            raise ValueError(f"expected reset options as a dict ('clip', 'view', 'frame') or None, got {options!r}")
        options = dict(options or {})
        unknown = set(options) - {"clip", "view", "frame"}
        if unknown:
            raise ValueError(f"expected reset options 'clip', 'view' and 'frame' only, got {sorted(unknown)}")
        clip_index = self._choose("clip", options.get("clip"), [c.name for c in self.clips], option=True)
        view_index = self._choose("view", options.get("view"), None, option=True)
        start = options.get("frame", 0)
        # The last frame can be shown (``sma_env.preview`` does) but not stepped from: step raises.
        last = self.clips[clip_index].n_frames - 1
        if not _is_index(start, last + 1):
            raise ValueError(f"expected options['frame'] to be a frame index in [0, {last}], got {start!r}")
        self._start_episode(clip_index, view_index)  # only once the options are known to be good
        self._episode["frame"] = int(start)
        self._ghost_pose = self._ghost_frame = None
        return self._observe(first=True), self._truth_info()

    def step(self, action):
        if self._episode is None:
            raise RuntimeError("call reset() before step()")
        episode = self._episode
        t = episode["frame"]
        if t >= len(episode["poses"]) - 1:  # the last frame was returned with terminated=True
            raise RuntimeError("the episode has terminated (the clip ended); call reset()")
        scores = self.score(action, t)
        self._ghost_pose, self._ghost_frame = np.array(action, dtype=np.float64), t
        episode["frame"] = t + 1
        observation = self._observe()
        info = {**self._truth_info(), **scores}
        terminated = episode["frame"] == len(episode["poses"]) - 1
        return observation, -scores["angle_error_deg"], terminated, False, info

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self._episode is None:
            raise RuntimeError("call reset() before render()")
        # The frame the latest estimate was scored against, so the ghost and the body are one frame.
        frame = self._episode["frame"] if self._ghost_frame is None else self._ghost_frame
        return self.scene.shaded(self._episode, frame, self._ghost_pose)

    def close(self):
        self.scene.close()

    # -- scoring ---------------------------------------------------------------------------------

    def score(self, action: np.ndarray, frame: int | None = None) -> dict[str, float]:
        """Scores of a pose estimate against a frame of the current episode (default: the frame
        last returned). Raises ValueError for a wrongly shaped or non-finite action."""
        episode = self._episode
        if episode is None:
            raise RuntimeError("call reset() before score()")
        n_frames = len(episode["poses"])
        if frame is not None and not _is_index(frame, n_frames):
            raise ValueError(f"expected frame to be a frame index in [0, {n_frames - 1}], got {frame!r}")
        t = episode["frame"] if frame is None else int(frame)
        estimate = self.codec.validate(action, "action", single=True)
        truth = episode["poses"][t : t + 1]
        # Estimate and truth go through one computation, as the two rows of one batch, so that
        # returning info["pose"] scores exactly zero rather than a rounding error away from it.
        poses = np.concatenate([estimate, truth])
        local = self.codec.decode(poses, np.repeat(episode["bearing"][t], 2), checked=True)
        positions, _ = self.skeleton.forward_kinematics(
            np.repeat(episode["root"][t : t + 1], 2, axis=0),
            local_matrices=local,
            root_matrix=BVH_TO_WORLD,
            scale=self.body.scale,
        )
        markers = positions[:, self.scene.markers]
        pixels = episode["cameras"][t].project(markers)
        angles = self.codec.angles(poses)
        mask = self.codec.scored_angles
        joints = markers - episode["root"][t]
        sight = self._sight(episode["cameras"][t : t + 1], episode["root"][t : t + 1])[0]
        mirrored = metrics.depth_mirror(joints[1], sight, self.marker_partners)
        mpjpe = float(metrics.mpjpe_mm(joints[0], joints[1]))
        return {
            "angle_error_deg": float(metrics.angle_error_deg(angles[0], angles[1], mask)),
            "angle_rms_deg": float(metrics.angle_rms_deg(angles[0], angles[1], mask)),
            "heading_error_deg": float(metrics.heading_error_deg(angles[0], angles[1])),
            "mpjpe_mm": mpjpe,
            "mpjpe_mirror_mm": min(mpjpe, float(metrics.mpjpe_mm(joints[0], mirrored))),
            "marker_error_pct_height": float(
                metrics.marker_error_pct_height(pixels[0], pixels[1], episode["height_px"][t])
            ),
        }

    def render_frames(
        self, clip: int | str, view: int, frames: np.ndarray | None = None, rng: np.random.Generator | None = None
    ) -> dict[str, np.ndarray]:
        """Silhouettes and truth of chosen frames of one clip from one viewpoint, without stepping.

        This is what ``sma_env.dataset`` builds training sets from. Corruption, if the env has
        any, draws from ``rng`` (required then). It ends any episode in progress.

        Returns:
            ``silhouettes`` (n, H, W) uint8, ``poses`` (n, D), ``joints_3d`` (n, K, 3),
            ``joints_2d`` (n, K, 2), ``body_height_px`` (n,) and ``frames`` (n,) int64.
        """
        clip_index = self._choose("clip", clip, [c.name for c in self.clips])
        view_index = self._choose("view", view, None)
        if not self.corruption.is_identity and rng is None:
            raise ValueError("this env corrupts its silhouettes: pass rng=np.random.Generator to render_frames")
        n_frames = self.clips[clip_index].n_frames
        if frames is None:
            frames = np.arange(n_frames)
        else:
            frames = np.asarray(frames)
            if frames.shape == (0,):  # an empty list is no frames, whatever NumPy makes its dtype
                frames = frames.astype(np.int64)
            if frames.dtype == bool or not np.issubdtype(frames.dtype, np.integer):
                raise ValueError(
                    f"expected integer frame indices, got dtype {frames.dtype} (for a boolean mask m, "
                    "pass np.flatnonzero(m))"
                )
            if frames.ndim != 1 or np.any(frames < 0) or np.any(frames >= n_frames):
                raise ValueError(f"expected a list of frame indices in [0, {n_frames}), got {frames}")
            frames = frames.astype(np.int64)
        rendered = self.scene.render_frames(clip_index, view_index, frames, rng)
        self._episode = None  # rendering ends any episode in progress (not a call refused before it renders)
        return rendered

    def frame_geometry(self, clip: int | str, view: int) -> dict[str, Any]:
        """What the renderers draw for every frame of one clip from one viewpoint: ``root`` (T, 3)
        world root positions (metres), ``local`` (T, J, 3, 3) local rotations, ``cameras`` (T
        ``CameraPose``), and the truth's ``joints_3d`` (T, K, 3) and ``poses`` (T, D). It ends
        any episode in progress. The line the score's depth mirror faces comes with them:
        ``sight`` (T, 3) unit vectors from the body to the camera (``metrics.depth_mirror``'s
        ``backward``) and ``sight_elevation_deg`` (T,), the camera's elevation seen from the body
        (``codec.depth_mirror``'s; ``info["camera"]["sight_elevation_deg"]``)."""
        geometry = self.scene.geometry(
            self._choose("clip", clip, [c.name for c in self.clips]), self._choose("view", view, None)
        )
        self._episode = None
        sight = self._sight(geometry["cameras"], geometry["root"])
        return {
            **{key: geometry[key] for key in ("root", "local", "cameras", "joints_3d", "poses")},
            "sight": sight / np.linalg.norm(sight, axis=1, keepdims=True),
            "sight_elevation_deg": _elevation_deg(sight),
        }

    def _sight(self, cameras: list, root: np.ndarray) -> np.ndarray:
        """(T, 3) the lines of sight that the depth mirror's plane faces, for T cameras and (T, 3)
        world roots: from the body (its root across the floor, at the height the camera aims at)
        to each camera. That is the optical axis while the camera follows the root; a fixed camera
        sees the body walk off its axis, and a plane facing the axis would mirror it askew (not to
        the silhouette's twin)."""
        points = np.array(root, dtype=np.float64)
        points[:, 2] = self.camera_config.target_height * self.body.stature
        return np.stack([camera.position for camera in cameras]) - points

    def pose_joints(self, poses: np.ndarray, bearing_deg: np.ndarray | float) -> np.ndarray:
        """Root-relative positions (n, K, 3), metres, world axes, of the scored joints
        (``marker_names``) of pose vectors whose camera bearing is ``bearing_deg`` (the
        viewpoint's azimuth when the camera follows the root): what ``joints_3d`` holds."""
        poses = self.codec.validate(poses)
        bearing = real_array(bearing_deg, "bearing_deg")
        if bearing.shape not in ((), (len(poses),)):
            raise ValueError(
                f"expected bearing_deg as one finite number or one per pose ({len(poses)}), got shape {bearing.shape}"
            )
        if not np.isfinite(bearing).all():
            raise ValueError("expected bearing_deg as one finite number or one per pose, got NaN or infinity")
        return self.scene.pose_joints(poses, np.radians(np.broadcast_to(bearing, (len(poses),))))

    def render_poses(self, poses: np.ndarray, view: int = 0) -> np.ndarray:
        """Silhouettes (n, H, W) uint8 of pose vectors, each standing at the origin with its root
        at its rest height, seen from viewpoint ``view``; no corruption. This is the rendered
        feedback function's renderer (pose -> silhouette). It does not disturb an episode. With
        ``renderer="fast"`` the whole batch is drawn in one call."""
        poses = self.codec.validate(poses)
        return self.scene.render_poses(poses, self._choose("view", view, None))

    # -- internals -------------------------------------------------------------------------------

    def _choose(self, what: str, requested: Any, names: list[str] | None, option: bool = False) -> int:
        """The index of clip or view ``requested``: an index or a clip's name, or, in ``reset``'s
        options (``option``, which the error then names), None for one drawn from the episode's
        generator. Elsewhere None is refused: a draw there would shift the next reset's choices."""
        count = len(self.clips) if what == "clip" else len(self.viewpoints)
        if requested is None and option:
            return int(self.np_random.integers(count))
        if names is not None and isinstance(requested, str):
            if requested not in names:
                raise ValueError(f"expected a clip name among {names}, got {requested!r}")
            return names.index(requested)
        if _is_index(requested, count):
            return int(requested)
        label = f"options[{what!r}]" if option else what
        or_name = " or a name" if names is not None else ""
        raise ValueError(f"expected {label} to be an index in [0, {count}){or_name}, got {requested!r}")

    def _observe(self, first: bool = False) -> np.ndarray:
        """The silhouette of the episode's current frame, corrupted; ``first`` (at ``reset``) warns
        when the camera sees none of the body, which only a misplaced camera or body does."""
        episode = self._episode
        silhouette = self.scene.silhouette(episode, episode["frame"])
        if first and not silhouette.any():
            warnings.warn(
                f"the camera sees none of the body on the episode's first frame ({self.clips[episode['clip']].name!r}, "
                f"view {episode['view']}): check the camera's distance and target_height, and the stature",
                stacklevel=3,
            )
        if not self.corruption.is_identity:  # np_random is made on first use: not when nothing is drawn
            silhouette = self.scene.corrupt(silhouette, self.np_random)
        return silhouette

    def _truth_info(self) -> dict[str, Any]:
        episode, t = self._episode, self._episode["frame"]
        camera, view = episode["cameras"][t], self.viewpoints[episode["view"]]
        return {
            "pose": episode["poses"][t].copy(),
            "joints_3d": episode["joints_3d"][t].copy(),
            "joints_2d": episode["joints_2d"][t].copy(),
            "camera": {
                "view": episode["view"],
                "azimuth_deg": view.azimuth,
                "elevation_deg": view.elevation,
                "bearing_deg": float(np.degrees(episode["bearing"][t])),
                "sight_elevation_deg": float(_elevation_deg(self._sight([camera], episode["root"][t : t + 1]))[0]),
                "position": camera.position.copy(),
                "rotation": camera.rotation.copy(),
                "fovy_deg": camera.fovy,
                "focal_px": camera.focal,
            },
            "clip": self.clips[episode["clip"]].name,
            "frame": t,
            "body_height_px": float(episode["height_px"][t]),
        }
