"""Silhouettes and shaded views of a ``Body``, through ``mujoco.Renderer``.

Silhouettes come from segmentation rendering with only the body's geom group visible, so the
floor and the ghost never reach them. The GL context is made on the first render, in the process
that renders: an env built in a parent process and stepped in a forked or spawned worker
(``AsyncVectorEnv``) makes its context in the worker.
"""

from __future__ import annotations

import os

import mujoco
import numpy as np

from sma_env.body import BODY_GROUP, FLOOR_GROUP, GHOST_GROUP, SHADED_SCALE, Body, matrix_to_quat
from sma_env.camera import CameraPose

# Slices around each capsule. At 128 x 64 pixels 16 draws the same silhouette as MuJoCo's default
# 28 to within a few boundary pixels, in about 55 % of the time; the shaded view keeps 28.
SILHOUETTE_SLICES, SHADED_SLICES = 16, 28

# The process that made this process's first GL context. A forked child inherits the value, and
# a GL context made in a child forked after its parent made one hangs inside EGL; refuse instead.
_GL_PROCESS: int | None = None


def _claim_gl() -> None:
    global _GL_PROCESS
    if _GL_PROCESS is not None and _GL_PROCESS != os.getpid():
        raise RuntimeError(
            f"process {os.getpid()} was forked from process {_GL_PROCESS} after that process had "
            "made a GL context, and EGL would hang here. Create vector envs before rendering in the "
            "parent, or start the workers fresh: gymnasium.vector.AsyncVectorEnv(..., context='spawn')"
        )
    _GL_PROCESS = os.getpid()


class BodyRenderer:
    """Renders one ``Body`` from a ``CameraPose``.

    Args:
        body: the model to draw.
        height, width: silhouette size in pixels.
        shaded_scale: the shaded view is this many times the silhouette's size.
    """

    def __init__(self, body: Body, height: int, width: int, shaded_scale: int = SHADED_SCALE) -> None:
        self.body = body
        self.height, self.width = int(height), int(width)
        self.shaded_scale = int(shaded_scale)
        self.data = mujoco.MjData(body.model)
        self._camera = body.model.camera("view").id
        self._start_drawing()

    def _start_drawing(self) -> None:
        """No GL renderers yet (the first render makes them), and the scene options that show the
        silhouette's geom group alone, or the floor, the body and the ghost."""
        self._silhouette_renderer: mujoco.Renderer | None = None
        self._shaded_renderer: mujoco.Renderer | None = None
        self._silhouette_option = mujoco.MjvOption()
        self._silhouette_option.geomgroup[:] = 0
        self._silhouette_option.geomgroup[BODY_GROUP] = 1
        self._shaded_option = mujoco.MjvOption()
        self._shaded_option.geomgroup[:] = 0
        for group in (FLOOR_GROUP, BODY_GROUP, GHOST_GROUP):
            self._shaded_option.geomgroup[group] = 1

    def __getstate__(self) -> dict:
        """The body, its pose and the sizes, not the GL renderers (a GL context cannot be copied,
        nor sent to another process) or the scene options (which MuJoCo cannot pickle): a copy, or
        an env unpickled elsewhere, makes its own on its first render."""
        drawing = ("_silhouette_renderer", "_shaded_renderer", "_silhouette_option", "_shaded_option")
        return {name: value for name, value in self.__dict__.items() if name not in drawing}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._start_drawing()

    def set_pose(self, qpos: np.ndarray, camera: CameraPose) -> None:
        """Pose the body and the camera, and run kinematics (no simulation)."""
        self.data.qpos[:] = qpos
        model = self.body.model
        model.cam_pos[self._camera] = camera.position
        model.cam_quat[self._camera] = matrix_to_quat(camera.rotation)
        model.cam_fovy[self._camera] = camera.fovy
        mujoco.mj_kinematics(model, self.data)
        mujoco.mj_camlight(model, self.data)

    def silhouette(self) -> np.ndarray:
        """(H, W) uint8, 255 where the body is, 0 elsewhere, for the pose last set."""
        if self._silhouette_renderer is None:
            self._silhouette_renderer = self._make_renderer(self.height, self.width, SILHOUETTE_SLICES)
            self._silhouette_renderer.enable_segmentation_rendering()
        renderer = self._silhouette_renderer
        renderer.update_scene(self.data, camera=self._camera, scene_option=self._silhouette_option)
        segmentation = renderer.render()
        return np.where(segmentation[..., 0] >= 0, np.uint8(255), np.uint8(0))

    def shaded(self) -> np.ndarray:
        """(s H, s W, 3) uint8 shaded view with floor and ghost, for the pose last set."""
        if self._shaded_renderer is None:
            s = self.shaded_scale
            self._shaded_renderer = self._make_renderer(s * self.height, s * self.width, SHADED_SLICES)
        renderer = self._shaded_renderer
        renderer.update_scene(self.data, camera=self._camera, scene_option=self._shaded_option)
        return renderer.render()

    def _make_renderer(self, height: int, width: int, slices: int) -> mujoco.Renderer:
        # Capsule meshes are tessellated when the GL context is made, from the model's quality.
        _claim_gl()
        quality = self.body.model.vis.quality
        quality.numslices, quality.numstacks = slices, slices // 2
        try:
            return mujoco.Renderer(self.body.model, height, width)
        except mujoco.FatalError as error:
            raise RuntimeError(
                f"MuJoCo could not make an offscreen GL context ({error}). With no display, set "
                "MUJOCO_GL=egl before mujoco is first imported: import sma_env before mujoco, or "
                f"export MUJOCO_GL=egl (now MUJOCO_GL={os.environ.get('MUJOCO_GL')!r})"
            ) from error

    def close(self) -> None:
        for renderer in (self._silhouette_renderer, self._shaded_renderer):
            if renderer is not None:
                renderer.close()
        self._silhouette_renderer = self._shaded_renderer = None
