"""argparse types shared by the project's commands: numbers and paths checked where they are
parsed, so a bad value is a usage error before any rendering or training, not a traceback after
it; ``usage_errors``, which does the same for what only a library call can check (clips);
``distinct_clips``, which refuses clips that name one file twice or hold one motion twice; and
``held_out_clips``, which refuses test clips that are training clips too.
"""

from __future__ import annotations

import argparse
import contextlib
from collections.abc import Iterator, Sequence
from pathlib import Path

import numpy as np

from sma_env.clip import MAX_FRAME_RATE, MIN_FRAME_RATE, Clip, is_frame_rate
from sma_env.specs import ClipSpec, check_distinct_names, resolve_clips

MOTION_ATOL = 1e-6
"""Degrees: two clips whose every angle agrees within this are one motion (``same_motion``). A BVH
file holds its angles to a few decimals, so distinct takes of a motion differ by far more."""


def positive_int(text: str) -> int:
    """A whole number of at least 1."""
    value = _whole(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number of at least 1, got {value}")
    return value


def non_negative_int(text: str) -> int:
    """A whole number of at least 0 (a seed)."""
    value = _whole(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a whole number of at least 0, got {value}")
    return value


def non_negative_float(text: str) -> float:
    """A finite number of at least 0."""
    return _finite_at_least(text, 0)


def positive_float(text: str) -> float:
    """A finite number above 0 (a scale)."""
    value = _number(text)
    if not (np.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a finite number above 0, got {text}")
    return value


def frames_per_second(text: str) -> float:
    """Frames per second that a clip may be played at (``sma_env.clip.is_frame_rate``)."""
    value = positive_float(text)
    if not is_frame_rate(value):
        raise argparse.ArgumentTypeError(
            f"expected frames per second from {MIN_FRAME_RATE:g} to {MAX_FRAME_RATE:g}, got {text}"
        )
    return value


def at_least_one(text: str) -> float:
    """A finite number of at least 1 (an annealing temperature)."""
    return _finite_at_least(text, 1)


def unit_interval(text: str) -> float:
    """A number in (0, 1] (where annealing ends)."""
    value = _number(text)
    if not 0 < value <= 1:
        raise argparse.ArgumentTypeError(f"expected a number in (0, 1], got {text}")
    return value


def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None


def _finite_at_least(text: str, minimum: float) -> float:
    value = _number(text)
    if not (np.isfinite(value) and value >= minimum):
        raise argparse.ArgumentTypeError(f"expected a finite number of at least {minimum:g}, got {text}")
    return value


def folder(text: str) -> str:
    """A folder's path (a cache or report folder): one that exists as a folder, or one that is made
    here, so that a folder that cannot be made (no permission, a read-only place) is a usage error
    before the long work, not a traceback after it."""
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a file, not a folder")
    _check_parents(text)
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise argparse.ArgumentTypeError(f"{text}: the folder cannot be made ({error.strerror or error})") from None
    return text


def output_file(text: str) -> str:
    """A file to write: not a folder, and not below a file (its folder may be made)."""
    if Path(text).is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a folder; expected a file name")
    _check_parents(text)
    return text


def _check_parents(text: str) -> None:
    """That the nearest of ``text``'s parents that exists is a folder, so that the rest can be made."""
    for parent in Path(text).parents:
        if parent.exists():
            if not parent.is_dir():
                raise argparse.ArgumentTypeError(f"{text}: {parent} is a file, not a folder")
            return


@contextlib.contextmanager
def usage_errors(parser: argparse.ArgumentParser, what: str | None = None) -> Iterator[None]:
    """Within it, a ValueError or OSError (a clip that is not there or cannot be read, a folder that
    cannot be made) ends the command as a usage error, its message prefixed by ``what`` (the
    option at fault, ``"--clips"`` say): for the checks a command makes before its long work, as
    ``with usage_errors(parser, "--clips"): clips = resolve_clips(args.clips, 30.0)``.
    """
    try:
        yield
    except (ValueError, OSError) as error:
        message = str(error)
        if isinstance(error, OSError) and error.filename is not None and error.strerror:
            message = f"{error.filename}: {error.strerror}"  # not "[Errno 2] No such file ...: 'x'"
        parser.error(f"{what}: {message}" if what else message)


def corruption_spec(text: str) -> str | float:
    """A corruption preset name, or a level in [0, 1] given as a number (checked by the env)."""
    try:
        return float(text)
    except ValueError:
        return text


def _whole(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None


def repeated(names: Sequence[str]) -> list[str]:
    """The names that occur more than once, sorted (for "named more than once" checks)."""
    return sorted({name for name in names if names.count(name) > 1})


def distinct_clips(specs: ClipSpec | Sequence[ClipSpec] | None, what: str) -> tuple[Clip, ...]:
    """``specs`` resolved as the env takes them (at 30 fps), with a ValueError if two of them are
    one file or one built-in clip (a folder given beside a file in it, say, or one file by two
    paths), which training would weigh twice, or if two of them share a name (two files of one
    stem), which the env refuses. Clips made in memory, without a source, are compared by name only.

    Example:
        >>> [clip.name for clip in distinct_clips(["walk", "run"], "the training clips")]
        ['walk', 'run']
        >>> distinct_clips(["walk", "run", "walk"], "the training clips")
        Traceback (most recent call last):
        ...
        ValueError: the training clips name ['builtin:walk'] more than once
    """
    clips = resolve_clips(specs, 30.0)
    twice = repeated([_source(clip) for clip in clips if clip.source])
    if twice:
        raise ValueError(f"{what} name {twice} more than once")
    check_distinct_names(clips, what.removeprefix("the "))  # two files of one name, which the env refuses
    copies = [(_label(a), _label(b)) for i, a in enumerate(clips) for b in clips[i + 1 :] if same_motion(a, b)]
    if copies:
        raise ValueError(f"{what} hold one motion twice: {copies} (copies of one file?)")
    return clips


def held_out_clips(specs: ClipSpec | Sequence[ClipSpec] | None, training: Sequence[Clip]) -> tuple[Clip, ...]:
    """The test clips ``specs``, resolved and checked as ``distinct_clips`` does, with a ValueError
    if one of them is also one of the ``training`` clips: a score on motion the training has seen
    all of would read as one on new motion.

    Example:
        >>> held_out_clips(["run"], distinct_clips(["walk", "run"], "the training clips"))
        Traceback (most recent call last):
        ...
        ValueError: the test clips ['builtin:run'] are training clips too; test on clips held out of training
    """
    clips = distinct_clips(specs, "the test clips")
    seen = {_source(clip) for clip in training if clip.source}
    both = [_source(clip) for clip in clips if clip.source and _source(clip) in seen]
    if both:
        raise ValueError(f"the test clips {both} are training clips too; test on clips held out of training")
    copies = [(_label(clip), _label(seen)) for clip in clips for seen in training if same_motion(clip, seen)]
    if copies:
        raise ValueError(
            f"the test clips hold the training clips' motion: {copies} (copies of one file?); "
            "test on clips held out of training"
        )
    return clips


def same_motion(a: Clip, b: Clip, atol: float = MOTION_ATOL) -> bool:
    """Whether ``a`` and ``b`` hold one motion: as many frames of as many joints, every angle within
    ``atol`` degrees. The angles alone are compared, as they are what a model learns to give: a
    copy of a BVH file under another path or name is one motion, as is a clip ``save_bvh`` wrote
    and ``load_bvh`` read back, and so is the clip on another skeleton's proportions or along
    another root path (the same angles, other offsets or positions). A part of a clip is not
    compared, and passes as another motion.

    Example:
        >>> import dataclasses
        >>> from sma_env.builtin import builtin_clip
        >>> walk = builtin_clip("walk")
        >>> same_motion(walk, dataclasses.replace(walk, name="copy")), same_motion(walk, builtin_clip("run"))
        (True, False)
    """
    return a.rotations.shape == b.rotations.shape and bool(np.allclose(a.rotations, b.rotations, rtol=0.0, atol=atol))


def _label(clip: Clip) -> str:
    """A clip as an error names it: where it came from, or its name if it was made in memory."""
    return _source(clip) if clip.source else clip.name


def _source(clip: Clip) -> str:
    """Where a clip came from, one string per file (its resolved path) or built-in clip."""
    return clip.source if clip.source.startswith("builtin:") else str(Path(clip.source).resolve())
