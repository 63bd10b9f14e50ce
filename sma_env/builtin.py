"""Built-in motions: procedural, seeded clips played on the default 18-joint humanoid.

The humanoid (``default_skeleton()``, ``JOINT_LIMITS``, the anatomical sign table) lives in
``sma_env.humanoid``; ``default_skeleton`` and ``JOINT_LIMITS`` are importable from here too.
``make_clip(kind, ...)`` (or ``builtin_clip``) builds one of ``BUILTIN_NAMES`` as a ``Clip``: each
motion is a function of its cycle phase written in anatomical terms (hip flexion, knee flexion,
shoulder abduction), mapped onto Euler angles by the humanoid's sign table and clipped into
``JOINT_LIMITS``. The root is then placed so the lowest foot point touches the floor and the
supporting foot does not slide; flight phases (run, jump) follow a ballistic arc.
``builtin_clips()`` gives one clip of each.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicSpline, PchipInterpolator
from scipy.spatial.transform import Rotation
from scipy.special import ndtr

from sma_env.checks import as_generator, is_finite_number
from sma_env.clip import MAX_FRAME_RATE, MIN_FRAME_RATE, Clip
from sma_env.humanoid import (
    ANATOMICAL_AXES,
    ARM_JOINTS,
    END_SITES,
    EULER_ORDER,
    JOINT_LIMITS,
    SIDES,
    SLOT_X,
    clip_to_limits,
    default_skeleton,
)
from sma_env.skeleton import Skeleton

__all__ = ["BUILTIN_NAMES", "JOINT_LIMITS", "builtin_clip", "builtin_clips", "default_skeleton", "make_clip"]

_GRAVITY = 9.81  # m/s^2
MAX_DURATION = 3600.0  # seconds a built-in clip may last: an hour is 108,000 frames at 30 fps
MAX_SPEED = 100.0  # a hundred times the natural tempo; beyond, a cycle is shorter than a frame at any rate


# ---------------------------------------------------------------------------------------------
# Motions: each maps its cycle phase (T,) (1 per cycle) to anatomical channels in degrees at
# amplitude 1. Feet are kept flat on the floor unless a motion sets "side_ankle.flex" itself;
# "side_foot.pitch" tilts that foot toes-down (heel raised) relative to the floor.


def _cos(phase: np.ndarray, peak: float) -> np.ndarray:
    """A unit cosine over the cycle with its maximum at phase ``peak``."""
    return np.cos(2 * np.pi * (phase - peak))


def _pulse(phase: np.ndarray, centre: float, width: float) -> np.ndarray:
    """A periodic bump of height 1 at ``centre`` with standard deviation ``width`` (cycles)."""
    distance = (phase - centre + 0.5) % 1.0 - 0.5
    return np.exp(-0.5 * (distance / width) ** 2)


@dataclass(frozen=True)
class _Keyframes:
    """Channels interpolated (shape-preserving, periodic) through keyframes at ``keys["phase"]``.

    A limb channel named without a side ("hip.flex") applies to both sides.
    """

    keys: dict[str, tuple[float, ...]]

    def __call__(self, phase: np.ndarray, _turn: float) -> dict[str, np.ndarray]:
        at = np.asarray(self.keys["phase"])
        knots = np.concatenate([at - 1, at, at + 1])
        channels = {}
        for channel, values in self.keys.items():
            if channel == "phase":
                continue
            curve = PchipInterpolator(knots, np.tile(np.asarray(values, dtype=float), 3))(phase % 1.0)
            joint = channel.split(".")[0]
            sided = joint.startswith(SIDES) or joint in ("pelvis", "chest", "neck", "head")
            for name in [channel] if sided else [f"{side}_{channel}" for side in SIDES]:
                channels[name] = curve
        return channels


@dataclass(frozen=True)
class _Gait:
    """Walking or running: one leg's curves in degrees, phase 0 at its foot strike; the other leg
    runs half a cycle behind and each arm swings with the opposite leg."""

    hip_mean: float  # mean hip flexion
    hip_swing: float  # amplitude of hip flexion about the mean
    hip_peak: float  # phase of the most flexed hip (late swing)
    knee_base: float  # knee flexion never below this
    knee_load: float  # extra knee flexion as the foot takes the weight...
    knee_load_at: float  # ...at this phase
    knee_swing: float  # extra knee flexion in swing, to clear the floor...
    knee_swing_at: float  # ...peaking at this phase
    push_off: float  # heel raise (toes-down foot pitch) at toe-off...
    push_off_at: float  # ...at this phase
    arm_swing: float  # shoulder flexion amplitude
    arm_abduct: float  # arms held slightly out from the body
    elbow: float  # elbow flexion with the arm back; it bends further as the arm comes forward
    pelvis_twist: float  # the pelvis turns with the forward leg...
    chest_twist: float  # ...and the chest counters it, with the arms
    pelvis_bend: float  # forward lean
    chest_bend: float

    def __call__(self, phase: np.ndarray, _turn: float) -> dict[str, np.ndarray]:
        hip_forward = _cos(phase, self.hip_peak)  # +1 with the left hip most flexed
        channels = {
            "pelvis.bend": np.full(phase.shape, self.pelvis_bend),
            "chest.bend": np.full(phase.shape, self.chest_bend),
            "pelvis.twist": -self.pelvis_twist * hip_forward,  # left hip forward: facing right
            "chest.twist": self.chest_twist * hip_forward,
        }
        for side, shift in (("left", 0.0), ("right", 0.5)):
            leg = phase + shift
            arm_forward = -_cos(leg, self.hip_peak)
            channels |= {
                f"{side}_hip.flex": self.hip_mean + self.hip_swing * _cos(leg, self.hip_peak),
                f"{side}_knee.flex": self.knee_base
                + self.knee_load * _pulse(leg, self.knee_load_at, 0.07)
                + self.knee_swing * _pulse(leg, self.knee_swing_at, 0.11),
                f"{side}_foot.pitch": self.push_off * _pulse(leg, self.push_off_at, 0.06),
                f"{side}_shoulder.flex": self.arm_swing * arm_forward,
                f"{side}_shoulder.abduct": np.full(phase.shape, self.arm_abduct),
                f"{side}_elbow.flex": self.elbow + 0.5 * self.arm_swing * (1 + arm_forward),
            }
        return channels


# Walking: stance from strike to toe-off at about 0.6, then swing.
_WALK = _Gait(
    hip_mean=10.0, hip_swing=24.0, hip_peak=0.92,
    knee_base=5.0, knee_load=12.0, knee_load_at=0.12, knee_swing=55.0, knee_swing_at=0.72,
    push_off=20.0, push_off_at=0.60,
    arm_swing=15.0, arm_abduct=8.0, elbow=15.0,
    pelvis_twist=4.0, chest_twist=6.0, pelvis_bend=3.0, chest_bend=3.0,
)  # fmt: skip
# Running: stance to toe-off at 0.35, flight until the other foot strikes at 0.5.
_RUN = _Gait(
    hip_mean=22.0, hip_swing=35.0, hip_peak=0.85,
    knee_base=15.0, knee_load=30.0, knee_load_at=0.15, knee_swing=95.0, knee_swing_at=0.62,
    push_off=25.0, push_off_at=0.38,
    arm_swing=35.0, arm_abduct=10.0, elbow=85.0,
    pelvis_twist=6.0, chest_twist=10.0, pelvis_bend=8.0, chest_bend=3.0,
)  # fmt: skip
_RUN_FLIGHT = ((0.35, 0.50), (0.85, 1.00))

_TURN_STEP_WIDTH = 0.1  # how long a foot is lifted when stepping round (a deviation, in cycles)


def _turn(phase: np.ndarray, turn: float) -> dict[str, np.ndarray]:
    """Stepping in place, each foot lifted in turn while the heading changes by ``turn`` a cycle.

    The standing hip twists against the turn so its foot keeps its place and direction on the
    floor; the lifted leg twists ahead, ready for the next step.
    """
    channels = {}
    for side, lift_at, sign in (("left", 0.75, 1.0), ("right", 0.25, -1.0)):
        step = _pulse(phase, lift_at, _TURN_STEP_WIDTH)
        since_lift = (phase - lift_at + 0.5) % 1.0 - 0.5
        # Falls by one over the stance, rises by one over the step: zero mean, unit range.
        sawtooth = ndtr(since_lift / _TURN_STEP_WIDTH) - (since_lift + 0.5)
        channels[f"{side}_hip.flex"] = 5.0 + 30.0 * step
        channels[f"{side}_hip.twist"] = sign * turn * sawtooth
        channels[f"{side}_knee.flex"] = 5.0 + 55.0 * step
        channels[f"{side}_foot.pitch"] = 10.0 * step
        channels[f"{side}_shoulder.abduct"] = np.full(phase.shape, 8.0)
        channels[f"{side}_shoulder.flex"] = 8.0 * (_pulse(phase, 1.0 - lift_at, 0.15) - step)
        channels[f"{side}_elbow.flex"] = np.full(phase.shape, 20.0)
    return channels


# Jump in place: stand, crouch with arms back, take off with arms up, fly, land and absorb.
_JUMP_FLIGHT = (0.45, 0.70)
_JUMP = _Keyframes(
    {
        "phase": (0.00, 0.15, 0.32, 0.45, 0.57, 0.70, 0.80, 0.92),
        "pelvis.bend": (0, 5, 30, 0, 5, 10, 20, 3),
        "chest.bend": (0, 5, 15, 0, 0, 5, 10, 0),
        "neck.bend": (0, -5, -20, 0, 0, -5, -15, 0),
        "hip.flex": (3, 15, 85, 0, 30, 20, 60, 5),
        "knee.flex": (3, 20, 85, 5, 40, 25, 65, 5),
        "foot.pitch": (0, 0, 0, 35, 25, 10, 0, 0),
        "shoulder.flex": (5, -20, -45, 150, 110, 40, 20, 5),
        # Abduction turns the arm about the forward axis: with the arm overhead, negative spreads it.
        "shoulder.abduct": (8, 10, 12, -8, -5, 10, 10, 8),
        "elbow.flex": (15, 20, 20, 15, 25, 30, 30, 15),
    }
)

# Squat: down with arms forward for balance, hold, up, stand.
_SQUAT = _Keyframes(
    {
        "phase": (0.00, 0.10, 0.45, 0.60, 0.95),
        "pelvis.bend": (0, 0, 30, 30, 0),
        "chest.bend": (0, 0, 15, 15, 0),
        "neck.bend": (0, 0, -25, -25, 0),
        "hip.flex": (0, 0, 100, 100, 0),
        "knee.flex": (0, 0, 100, 100, 0),
        "shoulder.flex": (5, 5, 80, 80, 5),
        "shoulder.abduct": (8, 8, 10, 10, 8),
        "elbow.flex": (10, 10, 10, 10, 10),
    }
)

# Front snap kick with the right leg: lift the knee, snap the shin out with the toes pointed,
# pull it back, set it down; arms out for balance. On the floor the kicking leg takes the
# standing leg's pose (thigh 3 degrees forward of vertical, knee bent 8), so the feet keep
# their places.
_KICK = _Keyframes(
    {
        "phase": (0.00, 0.20, 0.26, 0.34, 0.45, 0.52, 0.60, 0.72, 0.85),
        "pelvis.bend": (0, 0, 0, 0, 0, -10, -5, 0, 0),
        "chest.bend": (0, 0, 0, 5, 5, -5, 0, 0, 0),
        "right_hip.flex": (3, 3, 25, 60, 70, 85, 65, 20, 3),
        "right_knee.flex": (8, 8, 45, 95, 100, 5, 90, 35, 8),
        "right_ankle.flex": (5, 5, 15, -10, -20, -30, -15, 10, 5),
        "left_hip.flex": (3, 3, 3, 3, 3, -7, -2, 3, 3),  # the thigh stays put as the pelvis leans
        "left_knee.flex": (8, 8, 8, 8, 8, 8, 8, 8, 8),
        "left_shoulder.flex": (0, 0, 0, 20, 20, 40, 20, 0, 0),
        "right_shoulder.flex": (0, 0, 0, -10, -10, -30, -10, 0, 0),
        "shoulder.abduct": (8, 10, 15, 30, 35, 40, 35, 15, 8),
        "elbow.flex": (15, 20, 25, 30, 30, 30, 30, 20, 15),
    }
)


def _wave(phase: np.ndarray, _turn: float) -> dict[str, np.ndarray]:
    """Standing, the right arm raised overhead and its forearm swinging side to side."""
    sweep = np.sin(2 * np.pi * phase)
    full = np.ones(phase.shape)
    return {
        "right_collar.elevate": 15.0 * full,
        "right_shoulder.abduct": 140.0 + 10.0 * sweep,
        "right_shoulder.twist": 90.0 * full,  # turns the elbow's hinge to face forward
        "right_elbow.flex": 45.0 + 30.0 * sweep,
        "right_wrist.flex": 15.0 * sweep,
        "left_shoulder.abduct": 8.0 * full,
        "left_elbow.flex": 10.0 * full,
        "chest.lean": 4.0 * full,  # away from the raised arm
        "head.twist": -10.0 * full,
        **{f"{side}_hip.flex": 3.0 * full for side in SIDES},
        **{f"{side}_knee.flex": 3.0 * full for side in SIDES},
    }


def _dance(phase: np.ndarray, _turn: float) -> dict[str, np.ndarray]:
    """Twist and bounce: hips and chest counter-rotate, knees bounce on every beat (two per
    cycle), each foot taps out in turn, arms pump up and down in opposition."""
    beat = 0.5 * (1 - np.cos(4 * np.pi * phase))  # 0 on the beat, 1 between beats
    swing = np.sin(2 * np.pi * phase)
    channels = {
        "pelvis.twist": 15.0 * swing,
        "chest.twist": -30.0 * swing,
        "chest.lean": 8.0 * swing,
        "neck.bend": 10.0 * beat - 5.0,
        "neck.twist": 15.0 * swing,
    }
    for side, tap_at, sign in (("left", 0.25, 1.0), ("right", 0.75, -1.0)):
        tap = _pulse(phase, tap_at, 0.08)
        channels[f"{side}_hip.flex"] = 12.0 + 8.0 * beat + 25.0 * tap
        channels[f"{side}_hip.abduct"] = 15.0 * tap
        channels[f"{side}_knee.flex"] = 18.0 + 12.0 * beat + 45.0 * tap
        channels[f"{side}_foot.pitch"] = 20.0 * tap
        channels[f"{side}_shoulder.abduct"] = 80.0 + 55.0 * sign * swing
        channels[f"{side}_shoulder.flex"] = 25.0 - 25.0 * sign * swing
        channels[f"{side}_elbow.flex"] = 90.0 - 40.0 * beat
    return channels


@dataclass(frozen=True)
class _Style:
    """How a built-in motion is played: its pose curves and its timing at speed 1."""

    pose: Callable[[np.ndarray, float], dict[str, np.ndarray]]  # (phase, turn a cycle)
    cycle_hz: float  # motion cycles per second (a gait cycle is two steps)
    duration: float  # default clip length, seconds
    turn_rate: float = 0.0  # default heading change, degrees per second, to the left
    flight: tuple[tuple[float, float], ...] = ()  # airborne phase windows within a cycle
    spiral: float = 0.0  # relative growth of the turning radius over the clip


_STYLES: dict[str, _Style] = {
    "walk": _Style(_WALK, cycle_hz=0.9, duration=4.0),
    # The test sequence of Agarwal & Triggs: an outward spiral, radius growing by half.
    "walk_circle": _Style(_WALK, cycle_hz=0.9, duration=6.0, turn_rate=50.0, spiral=0.5),
    "run": _Style(_RUN, cycle_hz=1.4, duration=3.0, flight=_RUN_FLIGHT),
    "jump": _Style(_JUMP, cycle_hz=1 / 1.6, duration=4.8, flight=(_JUMP_FLIGHT,)),
    "wave": _Style(_wave, cycle_hz=1.5, duration=4.0),
    "kick": _Style(_KICK, cycle_hz=0.5, duration=4.0),
    "squat": _Style(_SQUAT, cycle_hz=0.4, duration=5.0),
    "turn": _Style(_turn, cycle_hz=0.9, duration=4.0, turn_rate=60.0),
    "dance": _Style(_dance, cycle_hz=1.0, duration=4.0),
}
BUILTIN_NAMES: tuple[str, ...] = tuple(_STYLES)


# ---------------------------------------------------------------------------------------------
# Playing a motion: noise, Euler angles, heading, flight, and placing the root on the floor.


def _cycle_noise(cycles: np.ndarray, noise: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Phase (T,) and amplitude gain (T,), each varied smoothly by one random draw per cycle."""
    if noise == 0:
        return cycles, np.ones_like(cycles)
    knots = np.arange(-1.0, np.ceil(cycles[-1]) + 2.0)
    shift = CubicSpline(knots, rng.normal(0.0, noise, knots.size))(cycles)
    gain = CubicSpline(knots, rng.normal(0.0, noise, knots.size))(cycles)
    return cycles + shift, 1.0 + gain


def _euler_angles(
    skeleton: Skeleton, channels: dict[str, np.ndarray], gain: np.ndarray, arm_swing: float, stride: float = 1.0
) -> np.ndarray:
    """(T, J, 3) ZXY angles from anatomical channels; the pelvis holds its body-frame tilt."""
    channels = {key: gain * values for key, values in channels.items()}
    for key in channels:  # the legs' swing, before the feet are kept flat from it
        if key.split(".")[0].removeprefix("left_").removeprefix("right_") in ("hip", "knee") and key.endswith(".flex"):
            channels[key] = stride * channels[key]
    for side in SIDES:  # flat feet: the foot's pitch is the sum of the pitches above it
        if f"{side}_ankle.flex" not in channels:
            zero = np.zeros_like(gain)
            channels[f"{side}_ankle.flex"] = (
                channels.get("pelvis.bend", zero)
                - channels.get(f"{side}_hip.flex", zero)
                + channels.get(f"{side}_knee.flex", zero)
                - channels.get(f"{side}_foot.pitch", zero)
            )
        channels.pop(f"{side}_foot.pitch", None)
    angles = np.zeros((gain.size, skeleton.n_joints, 3))
    for key, values in channels.items():
        joint, motion = key.split(".")
        base = joint.removeprefix("left_").removeprefix("right_")
        slot, sign = ANATOMICAL_AXES[base, motion]
        if joint.startswith("right_") and slot != SLOT_X:
            sign = -sign
        if base in ARM_JOINTS:
            values = arm_swing * values
        angles[:, skeleton.index(joint), slot] += sign * values
    return angles


def _heading(times: np.ndarray, turn_rate: float, spiral: float) -> np.ndarray:
    """(T,) heading in degrees; on a spiral the rate falls as the radius r(t) = r0 (1 + s t/D)."""
    if spiral == 0 or times[-1] == 0:
        return turn_rate * times
    growth = spiral / times[-1]
    return turn_rate * np.log1p(growth * times) / growth


def _flight_lift(phase: np.ndarray, windows: tuple[tuple[float, float], ...], cycle_hz: float) -> np.ndarray:
    """(T,) height in metres of a ballistic arc over each airborne window, 0 on the ground."""
    lift = np.zeros_like(phase)
    for start, end in windows:
        airtime = (end - start) / cycle_hz
        since = ((phase - start) % 1.0) / cycle_hz
        airborne = since < airtime
        lift[airborne] = 0.5 * _GRAVITY * since[airborne] * (airtime - since[airborne])
    return lift


def _grounded_root(skeleton: Skeleton, rotations: np.ndarray, lift: np.ndarray, heading_deg: np.ndarray) -> np.ndarray:
    """(T, 3) root positions: lowest foot point on y = 0 (plus ``lift``), the contact not sliding.

    On the ground the root moves so the lowest foot point keeps its floor position from frame to
    frame; in flight it keeps the average forward speed it had on the ground.
    """
    n = rotations.shape[0]
    points, _ = skeleton.forward_kinematics(np.zeros((n, 3)), rotations, with_end_sites=True)
    n_joints = skeleton.n_joints
    toes = [n_joints + i for i, (joint, _) in enumerate(END_SITES) if joint.endswith("ankle")]
    feet = np.array([skeleton.index("left_ankle"), skeleton.index("right_ankle"), *toes])
    heights = points[:, feet, 1]
    root = np.zeros((n, 3))
    root[:, 1] = lift - heights.min(axis=1)
    contact = feet[heights.argmin(axis=1)][:-1]
    frames = np.arange(n - 1)
    steps = -(points[frames + 1, contact] - points[frames, contact])[:, [0, 2]]
    airborne = (lift[1:] > 0) | (lift[:-1] > 0)
    if airborne.any():
        heading = np.radians(heading_deg[:-1])
        forward = np.stack([np.sin(heading), np.cos(heading)], axis=1)
        ground = ~airborne
        speed = np.mean(np.sum(steps[ground] * forward[ground], axis=1)) if ground.any() else 0.0
        steps[airborne] = speed * forward[airborne]
    root[1:, [0, 2]] = np.cumsum(steps, axis=0)
    return root


def _check(name: str, value: float, low: float, high: float, expected: str) -> float:
    """``value`` as a float, or a ValueError saying what ``name`` should have been."""
    number = float(value) if is_finite_number(value) else float("nan")  # not True for 1, the text "1", nor 10**400
    if not (np.isfinite(number) and low <= number <= high):
        raise ValueError(f"{name} must be {expected}, got {value!r}")
    return number


def make_clip(
    kind: str,
    *,
    duration: float | None = None,
    frame_rate: float = 30.0,
    speed: float = 1.0,
    amplitude: float = 1.0,
    arm_swing: float = 1.0,
    stride: float = 1.0,
    turn_rate: float | None = None,
    phase_noise: float = 0.05,
    rng: None | int | np.random.Generator = None,
) -> Clip:
    """One built-in motion on ``default_skeleton()``.

    Args:
        kind: one of ``BUILTIN_NAMES``.
        duration: clip length in seconds (default: the motion's own, 3 to 6 s), at most ``MAX_DURATION``.
        frame_rate: frames per second.
        speed: tempo relative to the motion's natural pace (steps, jumps or waves per second
            scale with it; so does the ground a walk or run covers), at most ``MAX_SPEED``.
        amplitude: scales every joint excursion from the rest pose and a jump's height; in [0, 2].
        arm_swing: scales the arms' excursions on top of ``amplitude``; in [0, 2].
        stride: scales hip and knee flexion on top of ``amplitude`` (longer or shorter steps,
            deeper or shallower squats and kicks); in [0, 2].
        turn_rate: heading change in degrees per second, positive to the left (default: the
            motion's own, nonzero only for ``walk_circle`` and ``turn``). Walking with a turn
            rate follows a circle (``walk_circle``: an outward spiral).
        phase_noise: standard deviation of the random per-cycle phase shift (in cycles) and
            relative amplitude change, in [0, 0.2]; 0 gives a smooth deterministic motion.
        rng: seed or ``np.random.Generator`` for the phase noise, drawn from it directly. (So
            ``make_clip("walk", rng=0)`` is not ``builtin_clip("walk", rng=0)``, which draws from the
            stream that seed spawns for the walk, the one ``builtin_clips(rng=0)`` uses.)

    Returns:
        A ``Clip`` named ``kind`` with ``round(duration * frame_rate) + 1`` frames, root
        positions (T, 3) in metres and rotations (T, 18, 3) in degrees, source ``"builtin:kind"``.

    Raises:
        ValueError: for an unknown kind or a parameter out of its range.

    Example:
        >>> clip = make_clip("walk", duration=2.0, rng=0)
        >>> clip.rotations.shape
        (61, 18, 3)
    """
    if kind not in _STYLES:
        raise ValueError(f"unknown built-in motion {kind!r}; the built-in motions are {BUILTIN_NAMES}")
    style = _STYLES[kind]
    inf = float("inf")
    duration = style.duration if duration is None else duration
    duration = _check("duration", duration, 1e-9, MAX_DURATION, f"a positive number of seconds up to {MAX_DURATION:g}")
    frame_rate = _check(
        "frame_rate",
        frame_rate,
        MIN_FRAME_RATE,
        MAX_FRAME_RATE,
        f"a number of frames per second from {MIN_FRAME_RATE:g} to {MAX_FRAME_RATE:g}",
    )
    tempo = f"a positive multiple of the natural tempo (1 = natural), at most {MAX_SPEED:g}"
    speed = _check("speed", speed, 1e-9, MAX_SPEED, tempo)
    amplitude = _check("amplitude", amplitude, 0, 2, "between 0 and 2 (1 = natural)")
    arm_swing = _check("arm_swing", arm_swing, 0, 2, "between 0 and 2 (1 = natural)")
    stride = _check("stride", stride, 0, 2, "between 0 and 2 (1 = natural)")
    turn_rate = style.turn_rate if turn_rate is None else turn_rate
    turn_rate = _check("turn_rate", turn_rate, -inf, inf, "finite")
    phase_noise = _check("phase_noise", phase_noise, 0, 0.2, "between 0 and 0.2 cycles")
    rng = as_generator(rng)

    skeleton = default_skeleton()
    times = np.arange(int(round(duration * frame_rate)) + 1) / frame_rate
    cycle_hz = style.cycle_hz * speed
    phase, gain = _cycle_noise(cycle_hz * times, phase_noise, rng)
    gain = amplitude * gain
    angles = _euler_angles(skeleton, style.pose(phase, turn_rate / cycle_hz), gain, arm_swing, stride)
    heading = _heading(times, turn_rate, style.spiral)
    # The root turns by the heading about the vertical, above its own bend, lean and twist.
    body = Rotation.from_euler(EULER_ORDER, angles[:, 0], degrees=True)
    angles[:, 0] = (Rotation.from_euler("Y", heading[:, None], degrees=True) * body).as_euler(EULER_ORDER, degrees=True)
    angles = clip_to_limits(skeleton, angles)
    lift = gain * _flight_lift(phase, style.flight, cycle_hz)
    root = _grounded_root(skeleton, angles, lift, heading)
    return Clip(kind, skeleton, root, angles, frame_rate, source=f"builtin:{kind}")


def builtin_clip(name: str, *, rng: None | int | np.random.Generator = 0, **params) -> Clip:
    """The built-in motion called ``name``, by default the one ``builtin_clips()`` holds.

    Args:
        name: one of ``BUILTIN_NAMES``.
        rng: a seed picks the stream ``builtin_clips(rng=seed)`` gives this motion, so
            ``builtin_clip("walk", rng=3)`` equals ``builtin_clips(rng=3)[0]``; a Generator is
            used as it is.
        **params: the other keyword arguments of ``make_clip``.

    Raises:
        ValueError: if ``name`` is not one of ``BUILTIN_NAMES``, or for a bad parameter.
    """
    if name not in BUILTIN_NAMES:
        raise ValueError(f"unknown built-in motion {name!r}; the built-in motions are {BUILTIN_NAMES}")
    if not isinstance(rng, np.random.Generator):
        rng = _seeded_streams(rng)[BUILTIN_NAMES.index(name)]
    return make_clip(name, rng=rng, **params)


def builtin_clips(frame_rate: float = 30.0, rng: None | int | np.random.Generator = 0) -> list[Clip]:
    """One clip of each of ``BUILTIN_NAMES`` with default parameters.

    Args:
        frame_rate: frames per second of every clip.
        rng: seed or Generator; each clip draws its phase noise from its own stream, spawned from
            it, so the same seed gives the same clips.

    Returns:
        The clips, in the order of ``BUILTIN_NAMES``.

    Example:
        >>> [clip.name for clip in builtin_clips()][:3]
        ['walk', 'walk_circle', 'run']
    """
    streams = _seeded_streams(rng)
    return [make_clip(name, frame_rate=frame_rate, rng=streams[i]) for i, name in enumerate(BUILTIN_NAMES)]


def _seeded_streams(seed: None | int | np.random.Generator) -> list[np.random.Generator]:
    """One independent Generator per built-in motion, spawned from ``seed`` (a Generator itself)."""
    return as_generator(seed).spawn(len(BUILTIN_NAMES))
