"""Silhouettes of a ``Body`` for whole batches of poses, in NumPy, without OpenGL.

A pixel is body when the ray through its centre passes within a capsule's radius of the
capsule's segment: the true capsules that ``mujoco.Renderer`` draws as 16-sided meshes, with the
same pinhole camera and pixel convention, so the two agree to a few boundary pixels. The work is
per image row, not per pixel. A capsule is the convex hull of its two end spheres, so its image
is the convex hull of the spheres' outlines (two ellipses), whose edges between them are the
images of the two lines along which the camera sees the capsule's side. On one row each
ellipse covers the interval between the roots of a quadratic, each edge crosses at one point
at most, and the capsule covers the span of them all. Each capsule is evaluated only on the
rows of its projected bounding box, for all poses at once (capsules of similar height padded
into one array), and each interval becomes a bit mask of its row (64 columns to a word) or-ed
into the image. Kinematics are ``Skeleton.forward_kinematics``, which agrees with
``mj_kinematics``; the capsules' sizes and placement are read from the compiled model.
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

from sma_env.body import BVH_TO_WORLD, Body
from sma_env.camera import CameraPose

_ALL_BITS = np.uint64(0xFFFF_FFFF_FFFF_FFFF)
# Capsules whose row spans differ by less than this factor share one padded array.
_GROUP_WASTE = 1.5
_CAPSULE, _SPHERE = int(mujoco.mjtGeom.mjGEOM_CAPSULE), int(mujoco.mjtGeom.mjGEOM_SPHERE)


class FastSilhouetteRenderer:
    """Renders (n, H, W) silhouettes of one ``Body`` from batches of poses.

    Args:
        body: the model to draw: the capsules and spheres of its body geom group.
        height, width: silhouette size in pixels.
        chunk_size: poses rasterised at a time; memory grows with it, not with the batch.

    Attributes:
        joints: (K,) int64, the joint whose frame carries each capsule.
        ends: (K, 2, 3) float64, each capsule's segment ends in that joint's frame, metres.
        radii: (K,) float64, capsule radii, metres.

    Example:
        >>> from sma_env.builtin import default_skeleton
        >>> from sma_env.body import build_body
        >>> from sma_env.camera import CameraPose, look_at
        >>> body = build_body(default_skeleton())
        >>> renderer = FastSilhouetteRenderer(body, 128, 64)
        >>> eye = np.array([0.0, -4.3, 0.9])
        >>> camera = CameraPose(eye, look_at(eye, [0.0, 0.0, 0.9]), 30.0, 128, 64)
        >>> rest = np.tile(np.eye(3), (2, body.skeleton.n_joints, 1, 1))
        >>> silhouettes = renderer.silhouettes(np.array([[0.0, 0.0, 0.95]] * 2), rest, camera)
        >>> silhouettes.shape, silhouettes.dtype.name, sorted(np.unique(silhouettes).tolist())
        ((2, 128, 64), 'uint8', [0, 255])
    """

    def __init__(self, body: Body, height: int, width: int, chunk_size: int = 256) -> None:
        if int(height) < 1 or int(width) < 1:
            raise ValueError(f"expected a silhouette size of at least 1 x 1 pixels, got {height} x {width}")
        if int(chunk_size) < 1:
            raise ValueError(f"expected chunk_size to be a positive number of poses, got {chunk_size}")
        self.body = body
        self.height, self.width, self.chunk_size = int(height), int(width), int(chunk_size)
        self.joints, self.ends, self.radii = _read_capsules(body)

    def capsules(self, root_positions: np.ndarray, local_matrices: np.ndarray) -> np.ndarray:
        """World segment ends (n, K, 2, 3), metres, of every capsule of every pose.

        Args:
            root_positions: (n, 3) world root positions, metres.
            local_matrices: (n, J, 3, 3) local rotations (the root's in BVH's frame, as
                ``PoseCodec.decode`` gives them).
        """
        root_positions, local_matrices = self._check_poses(root_positions, local_matrices)
        return self._world_ends(root_positions, local_matrices)

    def silhouettes(
        self,
        root_positions: np.ndarray,
        local_matrices: np.ndarray,
        cameras: CameraPose | Sequence[CameraPose],
        depth_mirror: bool = False,
    ) -> np.ndarray:
        """Silhouettes (n, H, W) uint8, 255 on the body and 0 elsewhere.

        Args:
            root_positions: (n, 3) world root positions, metres.
            local_matrices: (n, J, 3, 3) local rotations, as in ``capsules``.
            cameras: one ``CameraPose`` for every pose, or a sequence of n, one per pose.
            depth_mirror: draw each body reflected in depth through its root (the plane through
                the root normal to the camera's viewing axis): the body seen from its other side,
                ``sma_env.metrics.depth_mirror`` of its joints with the camera's backward axis
                (the env's score uses that mirror only while the camera follows the root).

        Raises:
            ValueError: mismatched shapes, NaN or infinity, a camera of another image size, or a
                capsule that is not wholly in front of its camera.
        """
        root_positions, local_matrices = self._check_poses(root_positions, local_matrices)
        n = len(root_positions)
        positions, rotations, focal = self._camera_arrays(cameras, n)
        out = np.empty((n, self.height, self.width), dtype=np.uint8)
        for start in range(0, n, self.chunk_size):
            chunk = slice(start, start + self.chunk_size)
            world = self._world_ends(root_positions[chunk], local_matrices[chunk])
            rotation = rotations if len(rotations) == 1 else rotations[chunk]
            # Camera frame (right, up, backward): the rows of the camera rotation's transpose.
            offset = world - positions[chunk, None, None, :]
            local = sum(offset[..., j, None] * rotation[:, None, None, j, :] for j in range(3))
            if depth_mirror:  # z' = 2 z_root - z in each camera's frame
                root_depth = np.sum((root_positions[chunk] - positions[chunk]) * rotation[:, :, 2], axis=-1)
                local[..., 2] = 2.0 * root_depth[:, None, None] - local[..., 2]
            out[chunk] = rasterise_capsules(local, self.radii, self.height, self.width, focal)
        return out

    def _world_ends(self, root_positions: np.ndarray, local_matrices: np.ndarray) -> np.ndarray:
        positions, rotations = self.body.skeleton.forward_kinematics(
            root_positions, local_matrices=local_matrices, root_matrix=BVH_TO_WORLD, scale=self.body.scale
        )
        frames = rotations[:, self.joints, None]  # (n, K, 1, 3, 3)
        # R e, written out: NumPy's matmul is slow on stacks of 3 x 3 matrices.
        turned = sum(frames[..., j] * self.ends[..., j, None] for j in range(3))
        return positions[:, self.joints, None, :] + turned

    def _check_poses(self, root_positions, local_matrices) -> tuple[np.ndarray, np.ndarray]:
        root_positions = np.asarray(root_positions, dtype=np.float64)
        local_matrices = np.asarray(local_matrices, dtype=np.float64)
        n_joints = self.body.skeleton.n_joints
        if root_positions.ndim != 2 or root_positions.shape[1] != 3:
            raise ValueError(f"expected root positions of shape (n, 3), got {root_positions.shape}")
        if local_matrices.shape != (len(root_positions), n_joints, 3, 3):
            raise ValueError(
                f"expected local rotations of shape ({len(root_positions)}, {n_joints}, 3, 3) for "
                f"{len(root_positions)} root positions and {n_joints} joints, got {local_matrices.shape}"
            )
        if not (np.isfinite(root_positions).all() and np.isfinite(local_matrices).all()):
            raise ValueError("expected finite root positions and local rotations, got NaN or infinity")
        return root_positions, local_matrices

    def _camera_arrays(self, cameras, n: int) -> tuple[np.ndarray, np.ndarray, float]:
        single = isinstance(cameras, CameraPose)
        cameras = [cameras] if single else list(cameras)
        if not single and len(cameras) != n:
            raise ValueError(f"expected one CameraPose or one per pose ({n}), got {len(cameras)} cameras")
        if not cameras:
            return np.zeros((0, 3)), np.zeros((1, 3, 3)), 1.0
        for camera in cameras:
            if (camera.height, camera.width) != (self.height, self.width) or camera.fovy != cameras[0].fovy:
                raise ValueError(
                    f"expected cameras of {self.height} x {self.width} pixels sharing one fovy (this renderer's "
                    f"size), got {camera.height} x {camera.width} at fovy {camera.fovy} (first {cameras[0].fovy})"
                )
        positions = np.stack([c.position for c in cameras]).astype(np.float64)
        rotations = np.stack([c.rotation for c in cameras]).astype(np.float64)
        return np.broadcast_to(positions, (n, 3)), rotations, cameras[0].focal


def _read_capsules(body: Body) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Joint index (K,), segment ends in the joint's frame (K, 2, 3) and radii (K,) of the body's geoms."""
    model = body.model
    joints, ends, radii = [], [], []
    for geom in body.body_geoms:
        kind = int(model.geom_type[geom])
        if kind not in (_CAPSULE, _SPHERE):
            raise ValueError(
                f"the fast renderer draws capsules and spheres; body geom {geom} ({model.geom(geom).name!r}) is a "
                f"{mujoco.mjtGeom(kind).name}: render this body with renderer='mujoco'"
            )
        joints.append(body.skeleton.index(model.body(model.geom_bodyid[geom]).name))
        frame = np.empty(9)
        mujoco.mju_quat2Mat(frame, model.geom_quat[geom])
        # A capsule's segment runs along its frame's z axis, half-length size[1]; a sphere's has none.
        half = model.geom_size[geom, 1] if kind == _CAPSULE else 0.0
        axis = frame.reshape(3, 3)[:, 2] * half
        ends.append([model.geom_pos[geom] - axis, model.geom_pos[geom] + axis])
        radii.append(model.geom_size[geom, 0])
    return np.array(joints, dtype=np.int64), np.array(ends, dtype=np.float64).reshape(-1, 2, 3), np.array(radii)


def rasterise_capsules(ends: np.ndarray, radii: np.ndarray, height: int, width: int, focal: float) -> np.ndarray:
    """Silhouettes of capsules given in camera frames, with MuJoCo's pixel convention.

    Pixel (row, column) is body when the ray through ``(column + 0.5 - W / 2, H / 2 - row - 0.5)``
    / ``focal`` on the image plane passes within ``radius`` of a capsule's segment.

    Args:
        ends: (n, K, 2, 3) segment ends in each image's camera frame (x right, y up, z backward,
            so depth is -z), metres. A zero-length segment is a sphere.
        radii: (K,) or (n, K) capsule radii, metres.
        height, width: image size in pixels.
        focal: focal length in pixels (``CameraPose.focal``).

    Returns:
        (n, H, W) uint8, 0 or 255.

    Raises:
        ValueError: wrongly shaped or non-finite input, or a capsule not wholly in front of the
            camera (an end's depth within its radius, or behind).
    """
    ends = np.asarray(ends, dtype=np.float64)
    if ends.ndim != 4 or ends.shape[2:] != (2, 3):
        raise ValueError(f"expected capsule ends of shape (n, K, 2, 3), got {ends.shape}")
    n, n_capsules = ends.shape[:2]
    try:
        radii = np.broadcast_to(np.asarray(radii, dtype=np.float64), (n, n_capsules))
    except ValueError:
        raise ValueError(
            f"expected radii of shape (K,) or (n, K) for ends {ends.shape}, got {np.shape(radii)}"
        ) from None
    if not (np.isfinite(ends).all() and np.isfinite(radii).all()):
        raise ValueError("expected finite capsule ends and radii, got NaN or infinity")
    # x, y and depth (3, 2, n, K) of both ends of every capsule, each a contiguous array: the ray
    # of pixel (u, v) on the image plane is (u, v, 1).
    points = np.ascontiguousarray(ends.transpose(3, 2, 0, 1)) * np.array([1.0, 1.0, -1.0])[:, None, None, None]
    clearance = points[2] - radii
    if n and n_capsules and clearance.min() <= 0:
        raise ValueError(
            f"the fast renderer draws capsules wholly in front of the camera, but {int((clearance <= 0).sum())} "
            f"capsule end(s) come within their radius of the camera plane (depth {points[2].min():.3f} m): "
            "move the camera back (CameraConfig.distance) or use renderer='mujoco'"
        )
    words = -(-width // 64)
    top, spans = _row_spans(points, radii, height, focal)
    coefficients = _row_coefficients(points[:, 0], points[:, 1], radii, focal, width)  # (20, n, K)
    groups = _group_by_span(spans.max(axis=0, initial=0))
    padding = max((span for _, span in groups), default=0)
    bits = np.zeros((n, height + padding, words), dtype="<u8")
    flat_bits = bits.reshape(-1)
    # Row r's rays have v = (H / 2 - 0.5 - r) / focal; a capsule's rows run down from its top row.
    v_top = ((height / 2 - 0.5 - top) / focal).astype(np.float32)
    row_step = np.float32(1 / focal)
    first_word = (np.arange(n)[:, None] * (height + padding) + top) * words
    for members, span in groups:
        steps = np.arange(span)
        v = v_top[:, members, None] - steps.astype(np.float32) * row_step  # (n, G, span)
        low, high = _row_intervals(coefficients[:, :, members, None], v)  # rows past a capsule come out empty
        first, last = np.ceil(low), np.floor(high)  # NaN where the row misses the capsule
        index = (first_word[:, members, None] + steps * words).reshape(-1)
        for word in range(words):
            # Columns first..last of this word's 64; shifts of 64 give 0, and fmin/fmax turn NaN into empty.
            low_bit = np.fmax(np.fmin(first - 64 * word, 64), 0).astype(np.uint64)
            high_shift = (63 - np.fmin(np.fmax(last - 64 * word, -1), 63)).astype(np.uint64)
            masks = (_ALL_BITS >> high_shift) & (_ALL_BITS << low_bit)
            np.bitwise_or.at(flat_bits, index + word, masks.reshape(-1))
    image = np.unpackbits(bits[:, :height].view(np.uint8), axis=-1, bitorder="little")[..., :width]
    return image * np.uint8(255)


def _row_spans(points: np.ndarray, radii: np.ndarray, height: int, focal: float) -> tuple[np.ndarray, np.ndarray]:
    """First image row (n, K) of each capsule's projection and its number of rows (n, K), clipped to the image.

    ``points``: (3, 2, n, K) x, y and depth of both segment ends; ``radii``: (n, K).
    """
    # A sphere (c, r) meets the plane of rays (u, v, 1) at fixed v when (cy - v cz)^2 <= r^2 (1 + v^2).
    y, depth, rr = points[1], points[2], radii * radii
    root = radii * np.sqrt(y * y + depth * depth - rr)
    denominator = depth * depth - rr
    low, high = (y * depth - root) / denominator, (y * depth + root) / denominator
    v_low, v_high = np.minimum(low[0], low[1]), np.maximum(high[0], high[1])
    top = np.clip(np.ceil(height / 2 - 0.5 - v_high * focal), 0, height).astype(np.int64)
    bottom = np.clip(np.floor(height / 2 - 0.5 - v_low * focal), -1, height - 1).astype(np.int64)
    return top, np.maximum(bottom - top + 1, 0)


def _group_by_span(spans: np.ndarray) -> list[tuple[np.ndarray, int]]:
    """Capsules (indices) grouped so that each group pads to its longest span at little cost."""
    order = np.argsort(-spans, kind="stable")
    groups, start = [], 0
    while start < len(order) and spans[order[start]] > 0:
        span, stop = int(spans[order[start]]), start + 1
        while stop < len(order) and 0 < spans[order[stop]] and spans[order[stop]] * _GROUP_WASTE >= span:
            stop += 1
        groups.append((order[start:stop], span))
        start = stop
    return groups


def _row_coefficients(a: np.ndarray, b: np.ndarray, radii: np.ndarray, focal: float, width: int) -> np.ndarray:
    """Per-capsule coefficients (20, n, K) float32 of a capsule's outline, row by row.

    ``a``, ``b``: (3, n, K) x, y and depth of the segment ends; ``radii``: (n, K). Rows are given
    by v, columns are pixel columns (``focal u + W / 2 - 0.5``). The outline is the convex hull
    of the end spheres' outlines: on the row of rays d = (u, v, 1), a sphere c covers
    u = c_x k / alpha +- sqrt(m (k^2 - alpha (1 + v^2))) / alpha, with k = c_y v + c_z,
    m = |c|^2 - r^2 and alpha = c_y^2 + c_z^2 - r^2; between the spheres the hull's edges are
    the images of the side lines the camera sees the capsule's cylinder by, a + r n to b + r n
    for the unit n normal to the axis with n . a = -r (the plane through the camera touching the
    cylinder along that line). None exist when the camera is inside the cylinder's extension,
    and then one end sphere's outline holds the other's.
    """
    rr = radii * radii
    column_offset = width / 2 - 0.5
    out = []
    with np.errstate(divide="ignore", invalid="ignore"):  # a sphere or a capsule seen end on has no side
        for end in (a, b):
            cx, cy, cz = end
            alpha = cy * cy + cz * cz - rr
            # k^2 - alpha (1 + v^2) as a polynomial in v; its square root's factor; the centre.
            out += [rr - cz * cz, 2 * cy * cz, rr - cy * cy, focal * np.sqrt(cx * cx + alpha) / alpha]
            out += [focal * cx * cy / alpha, focal * cx * cz / alpha + column_offset]
        axis = b - a
        axis = axis / np.sqrt((axis * axis).sum(0))
        nearest = a - (a * axis).sum(0) * axis  # the axis point nearest the camera
        distance = np.sqrt((nearest * nearest).sum(0))
        towards = nearest / distance
        across = np.cross(axis, towards, axis=0)
        along = -radii / distance  # n = along towards +- sqrt(1 - along^2) across
        side = np.sqrt(1 - along * along)
        for sign in (1.0, -1.0):
            normal = along * towards + sign * side * across
            (u0, v0), (u1, v1) = ((end[:2] + radii * normal[:2]) / (end[2] + radii * normal[2]) for end in (a, b))
            out += [v0, v1, focal * u0 + column_offset, focal * (u1 - u0) / (v1 - v0)]
    return np.array(out, dtype=np.float32)


def _row_intervals(coefficients: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The columns [low, high] (fractional) that capsules cover on rows v; NaN where none.

    ``coefficients``: (20, ...) from ``_row_coefficients``, broadcasting against ``v``.
    """
    vv = v * v
    with np.errstate(invalid="ignore"):  # NaN: the row misses a sphere, or there is no side
        spans = []
        for a2, a1, a0, scale, centre1, centre0 in (coefficients[:6], coefficients[6:12]):
            half = np.sqrt(a2 * vv + a1 * v + a0) * scale
            centre = centre1 * v + centre0
            spans.append((centre - half, centre + half))
        (low, high), (other_low, other_high) = spans
        low, high = np.fmin(low, other_low), np.fmax(high, other_high)
        for v0, v1, column0, slope in (coefficients[12:16], coefficients[16:20]):
            rise = v - v0
            column = np.where(rise * (v - v1) <= 0, column0 + rise * slope, np.nan)
            low, high = np.fmin(low, column), np.fmax(high, column)
    return low, high
