"""Reading BVH motion files into ``Clip`` values.

One reader serves every CMU conversion (the 43-joint Daz-friendly skeleton with ``Z X Y`` joint
channels, the 31-joint MotionBuilder-friendly one with ``Z Y X``) and other standard BVH: the
rotation order of each joint is read from its channel list, and missing rotation axes read as
zero. Only the root may carry position channels. Every problem in a file is a ``ValueError``
that names the file, the line and what the reader expected there.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from decimal import Decimal
from pathlib import Path

import numpy as np

from sma_env.clip import MAX_FRAME_RATE, MIN_FRAME_RATE, Clip, is_frame_rate
from sma_env.skeleton import Skeleton

_ROTATIONS = {"Xrotation": "X", "Yrotation": "Y", "Zrotation": "Z"}
_POSITIONS = {"Xposition": 0, "Yposition": 1, "Zposition": 2}
# Faster than any joint of a real performer (a fast kick reaches about 1000 degrees per second).
BLEND_SPEED = 1200.0
_MAX_BLEND_SECONDS = 0.1


class _Tokens:
    """Whitespace-separated tokens of the HIERARCHY part, each with its line number."""

    def __init__(self, path: str, lines: list[str]) -> None:
        self.path = path
        self.lines = lines
        self._iter: Iterator[tuple[str, int]] = (
            (token, number) for number, line in enumerate(lines, start=1) for token in line.split()
        )
        self.line = 0
        self._peeked: tuple[str, int] | None = None

    def error(self, expected: str, got: str | None = None, line: int | None = None) -> ValueError:
        where = f"{self.path}, line {line or self.line}"
        found = "the end of the file" if got is None else repr(got)
        return ValueError(f"{where}: expected {expected}, found {found}")

    def peek(self) -> str | None:
        if self._peeked is None:
            self._peeked = next(self._iter, None)
        return None if self._peeked is None else self._peeked[0]

    def next(self, expected: str) -> str:
        token = self.peek()
        if token is None:
            raise self.error(expected)
        self.line = self._peeked[1]
        self._peeked = None
        return token

    def expect(self, word: str) -> None:
        token = self.next(repr(word))
        if token != word:
            raise self.error(repr(word), token)

    def number(self, expected: str) -> float:
        token = self.next(expected)
        try:
            value = float(token)
        except ValueError:
            raise self.error(expected, token) from None
        if not np.isfinite(value):
            raise self.error(f"a finite number for {expected}", token)
        return value


class _Hierarchy:
    def __init__(self) -> None:
        self.names: list[str] = []
        self.parents: list[int] = []
        self.offsets: list[list[float]] = []
        self.orders: list[str] = []
        self.end_offsets: list[list[float]] = []
        self.end_parents: list[int] = []
        # Per channel in file order: (joint, kind, axis) with kind "rot" or "pos".
        self.channels: list[tuple[int, str, int]] = []


def load_bvh(
    path: str | os.PathLike,
    *,
    frame_rate: float | None = None,
    drop_reference_frame: bool = False,
    name: str | None = None,
) -> Clip:
    """Read a BVH file.

    Args:
        path: the ``.bvh`` file.
        frame_rate: resample to this many frames per second (slerp on rotations); ``None``
            keeps the file's rate.
        drop_reference_frame: drop the leading frames that no performer makes, those whose
            fastest joint turns faster than ``BLEND_SPEED`` degrees per second on to the next:
            CMU's conversions start with a reference (T-pose) frame 0 and the frames they blend
            from it into the performance (three more in the Daz-friendly files at 120 fps). A
            file whose first frame is already the performance keeps it.
        name: the clip's name; defaults to the file's stem.

    Returns:
        The clip, with the file's lengths (skeleton units) and Euler angles in degrees.

    Raises:
        ValueError: the file is malformed, or the path is a folder; the message names the file,
            line and expectation.
        FileNotFoundError: there is no such file.

    Example:
        >>> import tempfile, pathlib
        >>> from sma_env.builtin import builtin_clip
        >>> path = pathlib.Path(tempfile.mkdtemp()) / "walk.bvh"
        >>> save_bvh(builtin_clip("walk"), path)
        >>> clip = load_bvh(path, frame_rate=15)
        >>> clip.skeleton.n_joints, clip.frame_rate, clip.n_frames
        (18, 15.0, 61)
    """
    path = Path(path)
    where = str(path)
    if not isinstance(drop_reference_frame, bool | np.bool_):  # "no" would count as True
        raise ValueError(f"expected drop_reference_frame as True or False, got {drop_reference_frame!r}")
    if frame_rate is not None and not is_frame_rate(frame_rate):
        raise ValueError(
            f"expected frame_rate as a number of frames per second from {MIN_FRAME_RATE:g} to {MAX_FRAME_RATE:g}, "
            f"or None, got {frame_rate!r}"
        )
    if name is not None and not (isinstance(name, str) and name):
        raise ValueError(f"expected name as a non-empty string or None (the file's stem), got {name!r}")
    if not path.exists():
        raise FileNotFoundError(f"no such file: {where}")
    if not path.is_file():
        raise ValueError(f"{where} is a folder (or not a file): expected a .bvh file (the env's clips take folders)")
    try:
        text = path.read_bytes().decode("utf-8-sig")  # a byte-order mark, as some Windows editors write, is dropped
    except UnicodeDecodeError as error:
        raise ValueError(
            f"{where}: expected a BVH text file in UTF-8 (or ASCII); byte {error.start} is not UTF-8"
        ) from None
    lines = text.splitlines()
    motion_line = next((i for i, line in enumerate(lines) if line.strip().startswith("MOTION")), None)
    if motion_line is None:
        if not any(line.strip() for line in lines):
            raise ValueError(f"{where}, line 1: expected 'HIERARCHY', found an empty file")
        hierarchy_lines = lines
    else:
        hierarchy_lines = lines[:motion_line]
        if not any(line.strip() for line in hierarchy_lines):
            raise ValueError(f"{where}, line {motion_line + 1}: expected 'HIERARCHY' first, found 'MOTION'")
    hierarchy = _parse_hierarchy(_Tokens(where, hierarchy_lines))
    if motion_line is None:
        raise ValueError(
            f"{where}, line {len(lines)}: expected 'MOTION' after the hierarchy, found the end of the file"
        )
    root, rotations, file_rate = _parse_motion(where, lines, motion_line, hierarchy)
    skeleton = Skeleton(
        names=tuple(hierarchy.names),
        parents=np.array(hierarchy.parents),
        offsets=np.array(hierarchy.offsets),
        rotation_orders=tuple(hierarchy.orders),
        end_offsets=np.array(hierarchy.end_offsets).reshape(-1, 3),
        end_parents=np.array(hierarchy.end_parents, dtype=np.int64),
    )
    if drop_reference_frame:
        if len(root) < 2:
            raise ValueError(f"{where}: cannot drop the reference frame of a one-frame clip")
        start = _blend_in_frames(rotations, file_rate)
        root, rotations = root[start:], rotations[start:]
    clip = Clip(path.stem if name is None else name, skeleton, root, rotations, file_rate, source=str(path))
    return clip if frame_rate is None else clip.resampled(frame_rate)


def _parse_hierarchy(tokens: _Tokens) -> _Hierarchy:
    hierarchy = _Hierarchy()
    tokens.expect("HIERARCHY")
    tokens.expect("ROOT")
    _parse_joint(tokens, hierarchy, parent=-1)
    extra = tokens.peek()
    if extra is not None:
        tokens.next("")
        raise tokens.error("'MOTION' after the root joint's closing '}' (one ROOT per file)", extra)
    return hierarchy


def _parse_joint(tokens: _Tokens, hierarchy: _Hierarchy, parent: int) -> None:
    name = tokens.next("a joint name")
    if name == "{":
        raise tokens.error("a joint name before '{'", name)
    if name in hierarchy.names:
        raise tokens.error(f"a new joint name ('{name}' is used twice)", name)
    joint = len(hierarchy.names)
    hierarchy.names.append(name)
    hierarchy.parents.append(parent)
    tokens.expect("{")
    tokens.expect("OFFSET")
    hierarchy.offsets.append([tokens.number("an OFFSET coordinate (a number)") for _ in range(3)])
    tokens.expect("CHANNELS")
    count_token = tokens.next("a channel count")
    if not count_token.isdecimal():  # isdigit takes superscripts, which int() refuses
        raise tokens.error("a channel count (a whole number)", count_token)
    order = ""
    for _ in range(int(count_token)):
        channel = tokens.next(f"{count_token} channel names")
        if channel in _ROTATIONS:
            axis = _ROTATIONS[channel]
            if axis in order:
                raise tokens.error(f"each rotation channel once on joint '{name}'", channel)
            hierarchy.channels.append((joint, "rot", "XYZ".index(axis)))
            order += axis
        elif channel in _POSITIONS:
            if parent != -1:
                raise tokens.error(
                    f"rotation channels only on non-root joint '{name}' (position channels are "
                    "supported on the root only)",
                    channel,
                )
            if any(j == joint and kind == "pos" and a == _POSITIONS[channel] for j, kind, a in hierarchy.channels):
                raise tokens.error(f"each position channel once on joint '{name}'", channel)
            hierarchy.channels.append((joint, "pos", _POSITIONS[channel]))
        else:
            raise tokens.error(
                f"one of {sorted(_ROTATIONS) + sorted(_POSITIONS)} ({count_token} channels "
                f"declared for joint '{name}')",
                channel,
            )
    hierarchy.orders.append(order + "".join(a for a in "XYZ" if a not in order))
    while True:
        token = tokens.next(f"'JOINT', 'End Site' or '}}' closing joint '{name}'")
        if token == "}":
            return
        if token == "JOINT":
            _parse_joint(tokens, hierarchy, parent=joint)
        elif token == "End":
            tokens.expect("Site")
            tokens.expect("{")
            tokens.expect("OFFSET")
            hierarchy.end_offsets.append([tokens.number("an OFFSET coordinate (a number)") for _ in range(3)])
            hierarchy.end_parents.append(joint)
            tokens.expect("}")
        else:
            raise tokens.error(f"'JOINT', 'End Site' or '}}' inside joint '{name}'", token)


def _header_value(where: str, lines: list[str], index: int, label: str) -> tuple[float, str]:
    """The number after ``label`` on line ``index``, and its text as written."""
    if index >= len(lines):
        raise ValueError(f"{where}, line {index + 1}: expected '{label}', found the end of the file")
    line = lines[index].strip()
    if not line.startswith(label):
        raise ValueError(f"{where}, line {index + 1}: expected '{label} <number>', found {line!r}")
    value = line[len(label) :].strip()
    try:
        return float(value), value
    except ValueError:
        raise ValueError(f"{where}, line {index + 1}: expected a number after '{label}', found {value!r}") from None


def frame_rate_from_frame_time(text: str) -> float:
    """Frames per second from a BVH ``Frame Time`` as written.

    Files round the frame time: CMU's 120 fps is written 0.00833333, which read literally is
    120.0000048 fps, and resampling that to 30 fps blends every frame with the next and loses the
    last one. Where the written value is rounded to within a 1e-4 part of itself (five
    significant digits, or four from a leading 5 up) and a whole number of frames per second has
    a frame time that rounds to it, that whole rate is the file's. Otherwise the rate is the
    shortest decimal (up to 12 digits) whose reciprocal is the frame time, so that ``save_bvh``'s
    ``1 / 29.97`` reads back as 29.97; failing that, 1 / frame time.

    Example:
        >>> frame_rate_from_frame_time("0.00833333"), round(frame_rate_from_frame_time("0.0333667"), 4)
        (120.0, 29.97)
    """
    frame_time = float(text)
    half_unit = 0.5 * 10.0 ** Decimal(text.strip()).as_tuple().exponent  # half the last written digit
    rate = round(1.0 / frame_time)
    if rate >= 1 and half_unit <= 1e-4 * frame_time and abs(1.0 / rate - frame_time) <= half_unit * (1 + 1e-9):
        return float(rate)
    short = float(f"{1.0 / frame_time:.12g}")
    return short if 1.0 / short == frame_time else 1.0 / frame_time


def _parse_motion(
    where: str, lines: list[str], motion_line: int, hierarchy: _Hierarchy
) -> tuple[np.ndarray, np.ndarray, float]:
    n_frames, _ = _header_value(where, lines, motion_line + 1, "Frames:")
    if not np.isfinite(n_frames) or n_frames != int(n_frames) or n_frames < 1:
        raise ValueError(
            f"{where}, line {motion_line + 2}: expected a positive whole number of frames, got {n_frames:g}"
        )
    n_frames = int(n_frames)
    frame_time, frame_time_text = _header_value(where, lines, motion_line + 2, "Frame Time:")
    if not (np.isfinite(frame_time) and frame_time > 0 and np.isfinite(1.0 / frame_time)):
        raise ValueError(f"{where}, line {motion_line + 3}: expected a positive Frame Time, got {frame_time:g}")
    if not MIN_FRAME_RATE <= 1.0 / frame_time <= MAX_FRAME_RATE:
        raise ValueError(
            f"{where}, line {motion_line + 3}: expected a Frame Time in seconds per frame, from 1/{MAX_FRAME_RATE:g} "
            f"to 1/{MIN_FRAME_RATE:g} ({MIN_FRAME_RATE:g} to {MAX_FRAME_RATE:g} frames per second), "
            f"got {frame_time_text.strip()} ({1.0 / frame_time:.4g} frames per second; milliseconds?)"
        )
    first = motion_line + 3
    rows = [line for line in lines[first:]]
    while rows and not rows[-1].strip():
        rows.pop()
    n_channels = len(hierarchy.channels)
    if len(rows) < n_frames:
        raise ValueError(
            f"{where}, line {first + len(rows)}: expected {n_frames} frames as the header says, "
            f"the file ends after {len(rows)} (truncated?)"
        )
    values = np.empty((n_frames, n_channels))
    for i, row in enumerate(rows[:n_frames]):  # each row's values first: a blank or wrapped row is named where it is
        fields = row.split()
        if len(fields) != n_channels:
            raise ValueError(
                f"{where}, line {first + i + 1}: expected {n_channels} values (one per channel), found {len(fields)}"
            )
        try:
            values[i] = [float(f) for f in fields]
        except ValueError:
            bad = next(f for f in fields if not _is_number(f))
            raise ValueError(f"{where}, line {first + i + 1}: expected numbers, found {bad!r}") from None
    if len(rows) > n_frames:
        raise ValueError(
            f"{where}, line {first + n_frames + 1}: expected the end of the file after "
            f"{n_frames} frames, found more rows"
        )
    if not np.all(np.isfinite(values)):
        i = int(np.argwhere(~np.isfinite(values))[0, 0])
        raise ValueError(f"{where}, line {first + i + 1}: expected finite numbers, found nan or inf")

    n_joints = len(hierarchy.names)
    root = np.tile(np.array(hierarchy.offsets[0]), (n_frames, 1))
    rotations = np.zeros((n_frames, n_joints, 3))
    for column, (joint, kind, axis) in enumerate(hierarchy.channels):
        if kind == "pos":
            root[:, axis] += values[:, column]
        else:
            # Store angles in the joint's order: slot = position of this axis in the order.
            slot = hierarchy.orders[joint].index("XYZ"[axis])
            rotations[:, joint, slot] = values[:, column]
    return root, rotations, frame_rate_from_frame_time(frame_time_text)


def _blend_in_frames(rotations: np.ndarray, frame_rate: float) -> int:
    """How many leading frames move faster than ``BLEND_SPEED`` (the converter's blend-in)."""
    step = np.diff(rotations, axis=0)
    speed = np.abs(np.mod(step + 180.0, 360.0) - 180.0).max(axis=(1, 2)) * frame_rate
    limit = min(len(speed), int(_MAX_BLEND_SECONDS * frame_rate))
    count = 0
    while count < limit and speed[count] > BLEND_SPEED:
        count += 1
    return count


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def save_bvh(clip: Clip, path: str | os.PathLike) -> None:
    """Write ``clip`` as a BVH file: root with six channels, every other joint with three,
    rotation channels in each joint's order. ``load_bvh`` reads it back to the same clip, but for
    two roundings: the file holds the frame time, 1 / rate, so the rate comes back within a few
    parts in 1e16 (30000/1001 as 29.970029970029966); and the root's positions are written less
    its OFFSET, so where that is not zero they come back within an ulp.

    Raises:
        TypeError: ``clip`` is not a Clip.
        ValueError: a joint name that is empty, holds whitespace or is a brace (the file could not
            be read back), or joints or end sites in another order than the file's depth-first one, which
            ``load_bvh`` would read back as another pose layout (a clip ``load_bvh`` read is in
            that order already).
    """
    if not isinstance(clip, Clip):
        raise TypeError(f"save_bvh writes a sma_env.Clip, got {type(clip).__name__} {clip!r:.40}")
    skeleton = clip.skeleton
    bad_names = [name for name in skeleton.names if not name or len(name.split()) != 1 or name in ("{", "}")]
    if bad_names:
        raise ValueError(f"save_bvh needs joint names without whitespace, got {bad_names[:5]} (nor a brace for a name)")
    order = _depth_first(skeleton)
    if order != list(range(len(order))):
        raise ValueError(
            f"save_bvh writes joints depth-first, and this skeleton's are in another order (depth-first is {order}): "
            "load_bvh would read them back as another pose layout; reorder the joints first"
        )
    end_order = _end_sites_as_written(skeleton, 0)
    if end_order != list(range(len(end_order))):
        raise ValueError(
            "save_bvh writes each joint's end sites after its children, and this skeleton's end sites are in "
            f"another order (as written: {end_order}); load_bvh would read them back reordered"
        )
    lines = ["HIERARCHY"]
    ends: dict[int, list[np.ndarray]] = {}
    for tip, parent in zip(skeleton.end_offsets, skeleton.end_parents):
        ends.setdefault(int(parent), []).append(tip)

    def write(joint: int, depth: int) -> None:
        pad = "  " * depth
        keyword = "ROOT" if joint == 0 else "JOINT"
        offset = skeleton.offsets[joint]
        rotations = " ".join(f"{axis}rotation" for axis in skeleton.rotation_orders[joint])
        channels = f"6 Xposition Yposition Zposition {rotations}" if joint == 0 else f"3 {rotations}"
        lines.extend(
            [
                f"{pad}{keyword} {skeleton.names[joint]}",
                f"{pad}{{",
                f"{pad}  OFFSET {_numbers(offset)}",
                f"{pad}  CHANNELS {channels}",
            ]
        )
        for child in skeleton.children(joint):
            write(child, depth + 1)
        for tip in ends.get(joint, []):
            lines.extend([f"{pad}  End Site", f"{pad}  {{", f"{pad}    OFFSET {_numbers(tip)}", f"{pad}  }}"])
        lines.append(f"{pad}}}")

    write(0, 0)
    lines.extend(["MOTION", f"Frames:\t{clip.n_frames}", f"Frame Time:\t{1.0 / clip.frame_rate!r}"])
    root = clip.root_positions - skeleton.offsets[0]
    values = np.concatenate([root, clip.rotations.reshape(clip.n_frames, -1)], axis=1)
    lines.extend(_numbers(row) for row in values)
    Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")


def _end_sites_as_written(skeleton: Skeleton, joint: int) -> list[int]:
    """The end sites of ``joint``'s subtree in the order ``save_bvh`` writes them: each joint's
    children's first, then its own."""
    below = [end for child in skeleton.children(joint) for end in _end_sites_as_written(skeleton, child)]
    return below + [int(end) for end in np.flatnonzero(skeleton.end_parents == joint)]


def _depth_first(skeleton: Skeleton) -> list[int]:
    order: list[int] = []

    def visit(joint: int) -> None:
        order.append(joint)
        for child in skeleton.children(joint):
            visit(child)

    visit(0)
    return order


def _numbers(values: np.ndarray) -> str:
    return " ".join(repr(float(v)) for v in values)
