"""What a camera sees of clips played on the body: each frame's geometry, and its silhouette.

``Scene`` holds the physical side of ``SilhouettePoseEnv`` (dm_control's split of physics from
task): the MuJoCo body built for the clips' skeleton, the pose codec, the scored joints, the
renderers, and for a clip seen from a viewpoint the world root, the cameras, the truth's pose
vectors and joints, and the silhouettes. The env decides episodes, scores estimates and fills
``info``; everything that decides the pixels and the truth it streams is here. So
``sma_env.dataset`` keys its cached sets on this module's source (with the renderers' and the
body's), not on the env's: a change to how the env scores or what its ``info`` holds leaves the
cached sets valid.

A clip's geometry from one viewpoint is a dict (``Scene.geometry``): ``root`` (T, 3) world root
positions, metres; ``cameras`` (T ``CameraPose``); ``bearing`` (T,) the camera's bearing of the
root, radians; ``poses`` (T, D) the truth's pose vectors; ``qpos`` (T, nq_body); ``local`` (T, J,
3, 3) local rotations; ``joints_3d`` (T, K, 3) root-relative scored joints, metres; ``joints_2d``
(T, K, 2) pixels; ``height_px`` (T,) the body's height in the image; ``clip`` and ``view``.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np

from sma_env.body import BVH_TO_WORLD, build_body, skeleton_qpos
from sma_env.camera import CameraConfig, CameraPose, Viewpoint, look_at
from sma_env.clip import Clip
from sma_env.corruption import Corruption
from sma_env.fast_render import FastSilhouetteRenderer
from sma_env.pose import PoseCodec
from sma_env.render import BodyRenderer
from sma_env.skeleton import LANDMARKS, Skeleton, mirror_partners

RENDERERS = ("mujoco", "fast")
VIEW_CHUNK = 256  # viewpoints whose cameras are checked in one product (a ring may have 100,000)


def check_renderer(renderer: str) -> None:
    """Raise ValueError unless ``renderer`` is one of ``RENDERERS``."""
    if renderer not in RENDERERS:
        raise ValueError(f"expected renderer 'mujoco' or 'fast', got {renderer!r}")


class Scene:
    """The body, its cameras and its renderers, for clips that share one skeleton.

    Args:
        clips: the clips (all of ``skeleton``), already at the env's frame rate.
        skeleton: their shared skeleton.
        viewpoints: the ``Viewpoint`` ring the cameras sit on.
        camera_config: distance, target height, field of view, whether the camera follows the root.
        corruption: what is done to each drawn silhouette (``Corruption.is_identity``: nothing).
        image_size: (height, width), pixels.
        stature: body height, metres.
        renderer: ``"mujoco"`` (``BodyRenderer``) or ``"fast"`` (``FastSilhouetteRenderer`` draws
            the silhouettes; the shaded view stays MuJoCo's).
        ghost: whether the body has a second, ghost copy, for a shaded view of an estimate.
    """

    def __init__(
        self,
        *,
        clips: list[Clip],
        skeleton: Skeleton,
        viewpoints: list[Viewpoint],
        camera_config: CameraConfig,
        corruption: Corruption,
        image_size: tuple[int, int],
        stature: float,
        renderer: str,
        ghost: bool,
    ) -> None:
        check_renderer(renderer)
        self.clips, self.skeleton, self.viewpoints = clips, skeleton, viewpoints
        self.camera_config, self.corruption, self.image_size = camera_config, corruption, image_size
        self.body = build_body(skeleton, stature=stature, ghost=ghost, image_size=image_size, fovy=camera_config.fovy)
        self.codec = PoseCodec(skeleton)
        try:
            landmarks = skeleton.landmarks()
            self.marker_names: tuple[str, ...] = LANDMARKS
            self.markers = np.array([landmarks[name] for name in LANDMARKS])
        except ValueError as error:  # an unknown skeleton: score every joint, and say so
            self.marker_names = skeleton.names
            self.markers = np.arange(skeleton.n_joints)
            warnings.warn(
                f"the MPJPE and the marker error score all {skeleton.n_joints} joints of this skeleton "
                f"(env.unwrapped.marker_names), not the 15 HumanEva landmarks: {error}",
                stacklevel=3,
            )
        self.marker_partners = mirror_partners(self.marker_names)  # each scored joint's other-side twin
        self.body_renderer = BodyRenderer(self.body, *image_size)
        self.fast_renderer = FastSilhouetteRenderer(self.body, *image_size) if renderer == "fast" else None
        self._truth_qpos_index = self.body.qpos_index()
        self._ghost_qpos_index = self.body.qpos_index(ghost=True) if ghost else None
        self._ground = []
        directions = np.array([view.direction() for view in viewpoints])  # (V, 3), target to camera
        for index, clip in enumerate(clips):
            root, positions = self._world_root_and_joints(clip)
            self._ground.append(float(positions[..., 2].min()))
            root[:, 2] -= self._ground[-1]
            positions[..., 2] -= self._ground[-1]
            self._check_in_front(index, root, positions[:, self.markers], directions)

    def close(self) -> None:
        """Free the GL renderers (the scene draws again on demand)."""
        self.body_renderer.close()

    # -- geometry ------------------------------------------------------------------------------

    def _world_kinematics(self, local_matrices: np.ndarray, root: np.ndarray) -> np.ndarray:
        """World positions (T, J + E, 3) of the joints and end sites, the root at ``root``."""
        positions, _ = self.skeleton.forward_kinematics(
            root, local_matrices=local_matrices, root_matrix=BVH_TO_WORLD, scale=self.body.scale, with_end_sites=True
        )
        return positions

    def _world_root_and_joints(self, clip: Clip) -> tuple[np.ndarray, np.ndarray]:
        """The clip's world root (T, 3) and joints and end sites (T, J + E, 3), before the floor is
        put under its lowest point."""
        root = clip.root_positions @ BVH_TO_WORLD.T * self.body.scale
        return root, self._world_kinematics(self.skeleton.local_matrices(clip.rotations), root)

    def _targets(self, root: np.ndarray) -> np.ndarray:
        """Where the camera aims on each frame: above the root, or above its first frame's if the
        camera stays put."""
        height = self.camera_config.target_height * self.body.stature
        target = np.column_stack([root[:, :2], np.full(len(root), height)])
        if not self.camera_config.follow:
            target[:] = target[0]
        return target

    def _check_in_front(self, clip_index: int, root: np.ndarray, joints: np.ndarray, directions: np.ndarray) -> None:
        """A ValueError unless every scored joint (T, K, 3) of the clip is in front of the camera of
        every viewpoint (``directions`` (V, 3), from the target to each camera) on every frame:
        behind it, a joint's projection, and so the marker error, would mean nothing. Checked for
        all viewpoints when the scene is made, so that a fixed camera that a clip walks past is
        refused here, not at a reset that draws that view."""
        # A viewpoint's camera sits at target + distance * direction, looking along -direction,
        # so a joint's depth is (target - joint) . direction + distance.
        relative = self._targets(root)[:, None] - joints
        flat, distance = relative.reshape(-1, 3), self.camera_config.distance
        starts = range(0, len(directions), VIEW_CHUNK)
        nearest = np.concatenate([(flat @ directions[i : i + VIEW_CHUNK].T).min(axis=0) for i in starts])
        behind = np.flatnonzero(nearest + distance <= 0)
        if len(behind):
            depth = relative @ directions[behind[0]] + distance  # (T, K), from the first such view
            raise ValueError(
                f"clip {self.clips[clip_index].name!r} from view {behind[0]}: a scored joint is {-depth.min():.3f} m "
                f"behind the camera plane on frame {int(np.argmin(depth.min(axis=1)))} (joints are behind the camera "
                f"from {len(behind)} of {len(self.viewpoints)} viewpoints); expected the whole body in front of the "
                f"camera: move the camera back (CameraConfig.distance, now {distance:g} m)"
                + ("" if self.camera_config.follow else ", or play clips that stay near where they start")
            )

    def cameras(self, view: Viewpoint, targets: np.ndarray) -> list[CameraPose]:
        """The camera of ``view`` looking at each of the (T, 3) targets."""
        # Target and camera move together (or not at all), so the camera's orientation is fixed.
        offset = self.camera_config.distance * view.direction()
        rotation = look_at(offset, np.zeros(3), view.right())
        return [CameraPose(t + offset, rotation, self.camera_config.fovy, *self.image_size) for t in targets]

    def geometry(self, clip_index: int, view_index: int) -> dict[str, Any]:
        """Every frame of clip ``clip_index`` seen from viewpoint ``view_index`` (the module
        docstring lists the keys)."""
        clip, view = self.clips[clip_index], self.viewpoints[view_index]
        scale, stature = self.body.scale, self.body.stature
        root = clip.root_positions @ BVH_TO_WORLD.T * scale
        root[:, 2] -= self._ground[clip_index]
        cameras = self.cameras(view, self._targets(root))
        bearing = np.array([camera.bearing(r) for camera, r in zip(cameras, root)])
        local = self.skeleton.local_matrices(clip.rotations)
        positions = self._world_kinematics(local, root)[:, self.markers]  # in front of the camera (__init__)
        depth = np.array([-(r - c.position) @ c.rotation[:, 2] for c, r in zip(cameras, root)])
        return {
            "clip": clip_index,
            "view": view_index,
            "root": root,
            "cameras": cameras,
            "bearing": bearing,
            "poses": self.codec.encode(clip.rotations, bearing),
            "qpos": skeleton_qpos(self.body, root, local),
            "local": local,
            "joints_3d": positions - root[:, None],
            "joints_2d": np.stack([c.project(p) for c, p in zip(cameras, positions)]),
            "height_px": cameras[0].focal * stature / depth,
        }

    def pose_joints(self, poses: np.ndarray, bearing: np.ndarray) -> np.ndarray:
        """Root-relative positions (n, K, 3), metres, world axes, of the scored joints of checked
        pose vectors (n, D) whose camera bearing is ``bearing`` (n,) radians."""
        local = self.codec.decode(poses, bearing, checked=True)
        positions, _ = self.skeleton.forward_kinematics(
            np.zeros((len(poses), 3)), local_matrices=local, root_matrix=BVH_TO_WORLD, scale=self.body.scale
        )
        return positions[:, self.markers] - positions[:, :1]

    # -- drawing ---------------------------------------------------------------------------------

    def silhouette(self, geometry: dict[str, Any], t: int) -> np.ndarray:
        """The uncorrupted silhouette (H, W) uint8 of frame ``t`` of ``geometry``."""
        if self.fast_renderer is not None:
            frame = slice(t, t + 1)
            return self.fast_renderer.silhouettes(
                geometry["root"][frame], geometry["local"][frame], geometry["cameras"][t]
            )[0]
        qpos = np.zeros(self.body.model.nq)
        qpos[self._truth_qpos_index] = geometry["qpos"][t]
        if self._ghost_qpos_index is not None:
            qpos[self._ghost_qpos_index] = geometry["qpos"][t]
        self.body_renderer.set_pose(qpos, geometry["cameras"][t])
        return self.body_renderer.silhouette()

    def corrupt(self, silhouette: np.ndarray, rng: np.random.Generator | None) -> np.ndarray:
        """``silhouette`` after the scene's corruption, drawing from ``rng``; without corruption,
        ``silhouette`` itself, and ``rng`` may be None."""
        if self.corruption.is_identity:
            return silhouette
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f"this scene corrupts its silhouettes: pass rng as a np.random.Generator, got {rng!r}")
        return self.corruption.apply(silhouette, rng)

    def render_frames(
        self, clip_index: int, view_index: int, frames: np.ndarray, rng: np.random.Generator | None
    ) -> dict[str, np.ndarray]:
        """Silhouettes and truth of frames (n,) int64 of one clip from one viewpoint: what
        ``SilhouettePoseEnv.render_frames`` returns (``rng`` may be None only without corruption)."""
        frames = np.asarray(frames, dtype=np.int64)
        geometry = self.geometry(clip_index, view_index)
        if self.fast_renderer is None:
            silhouettes = np.empty((len(frames), *self.image_size), dtype=np.uint8)
            for i, t in enumerate(frames):
                silhouettes[i] = self.corrupt(self.silhouette(geometry, int(t)), rng)
        else:  # one batch, then the corruption frame by frame, drawing from rng as above
            cameras = [geometry["cameras"][t] for t in frames]
            silhouettes = self.fast_renderer.silhouettes(geometry["root"][frames], geometry["local"][frames], cameras)
            for i in range(len(frames)):
                silhouettes[i] = self.corrupt(silhouettes[i], rng)
        return {
            "silhouettes": silhouettes,
            "poses": geometry["poses"][frames],
            "joints_3d": geometry["joints_3d"][frames],
            "joints_2d": geometry["joints_2d"][frames],
            "body_height_px": geometry["height_px"][frames],
            "frames": frames,
        }

    def render_poses(self, poses: np.ndarray, view_index: int) -> np.ndarray:
        """Silhouettes (n, H, W) uint8 of checked pose vectors (n, D), each standing at the origin
        with its root at its rest height, seen from viewpoint ``view_index``; no corruption."""
        if not len(poses):
            return np.empty((0, *self.image_size), dtype=np.uint8)
        target = np.array([[0.0, 0.0, self.camera_config.target_height * self.body.stature]])
        camera = self.cameras(self.viewpoints[view_index], target)[0]
        rest = self.skeleton.rest_points()
        root = np.tile([0.0, 0.0, (rest[0, 1] - rest[:, 1].min()) * self.body.scale], (len(poses), 1))
        local = self.codec.decode(poses, np.full(len(poses), camera.bearing(root[0])), checked=True)
        if self.fast_renderer is not None:
            return self.fast_renderer.silhouettes(root, local, camera)
        qpos_rows = skeleton_qpos(self.body, root, local)
        qpos = np.zeros(self.body.model.nq)
        silhouettes = np.empty((len(poses), *self.image_size), dtype=np.uint8)
        for i, row in enumerate(qpos_rows):
            qpos[self._truth_qpos_index] = row
            self.body_renderer.set_pose(qpos, camera)
            silhouettes[i] = self.body_renderer.silhouette()
        return silhouettes

    def shaded(self, geometry: dict[str, Any], t: int, estimate: np.ndarray | None) -> np.ndarray:
        """MuJoCo's shaded view (3H, 3W, 3) uint8 of frame ``t``, with pose vector ``estimate``
        (D,) as a ghost over the body, at its root (out of sight under the floor when None). Needs
        ``ghost=True``."""
        if self._ghost_qpos_index is None:
            raise RuntimeError("this scene was built without a ghost body: build it with ghost=True")
        qpos = np.zeros(self.body.model.nq)
        qpos[self._truth_qpos_index] = geometry["qpos"][t]
        ghost_root = geometry["root"][t : t + 1].copy()
        if estimate is None:
            ghost_root[:, 2] -= 100.0  # no estimate yet: keep the ghost out of sight, under the floor
            local = self.skeleton.local_matrices(self.clips[geometry["clip"]].rotations[t : t + 1])
        else:
            local = self.codec.decode(estimate[None], geometry["bearing"][t : t + 1])
        qpos[self._ghost_qpos_index] = skeleton_qpos(self.body, ghost_root, local)[0]
        self.body_renderer.set_pose(qpos, geometry["cameras"][t])
        return self.body_renderer.shaded()
