"""The sample motions of ``bags/``: the paper's two maneuvers and flight-simulator motions.

Every motion is an ``agvpm_kinematics.Trajectory`` with analytic rates up to the jerk,
built from smooth scalar profiles (value and three derivatives, :class:`Profile`): the
library's cycloidal segment, velocity ramps (integrals of it), circular arcs and seeded
band-limited noise (sums of sines under a cycloidal envelope). Translations add in the world
frame; rotations are about axes fixed in the frame of the motion they are composed into
(``agvpm_kinematics.compose``), so that ``yaw`` then ``roll`` is a bank about the
platform's forward axis. The flight-sim motions stand higher than the paper's start
(legs at 60 deg instead of 48.6 deg): the friction a leg needs at rest is about
``cot(elevation)``, and the margin to the limit of 1 is what the accelerations use.
Frames: world x (n1) forward, y (n2) left, z (n3) up; platform k1 forward.

Pure numpy (and ``agvpm_kinematics``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from agvpm_kinematics import (Mechanism, Trajectory, compose, cycloidal_profile,
                              height_for_leg_angle, hold, paper_maneuver_1, paper_maneuver_2,
                              rotvec_to_matrix, sample_times)

FloatArray = NDArray[np.float64]

#: Leg elevation of the flight-sim motions at rest [rad].
FLIGHT_BETA = math.radians(60.0)


@dataclasses.dataclass(frozen=True)
class Profile:
    """A scalar function of time sampled at N times, with three analytic derivatives.

    Attributes
    ----------
    x, x1, x2, x3 : ndarray, shape (N,)
        Value and first three time derivatives (unit of the quantity per s^k).
    """

    x: FloatArray
    x1: FloatArray
    x2: FloatArray
    x3: FloatArray

    def __add__(self, other: Profile) -> Profile:
        return Profile(self.x + other.x, self.x1 + other.x1, self.x2 + other.x2,
                       self.x3 + other.x3)

    def __sub__(self, other: Profile) -> Profile:
        return self + other.scale(-1.0)

    def scale(self, k: float) -> Profile:
        """``k`` times the profile."""
        return Profile(k * self.x, k * self.x1, k * self.x2, k * self.x3)

    def __mul__(self, other: Profile) -> Profile:
        """Product, derivatives by the Leibniz rule."""
        a, b = self, other
        return Profile(a.x * b.x, a.x1 * b.x + a.x * b.x1,
                       a.x2 * b.x + 2.0 * a.x1 * b.x1 + a.x * b.x2,
                       a.x3 * b.x + 3.0 * a.x2 * b.x1 + 3.0 * a.x1 * b.x2 + a.x * b.x3)


def step(t: ArrayLike, t0: float, t1: float, amplitude: float = 1.0) -> Profile:
    """Cycloidal move from 0 to ``amplitude`` between ``t0`` and ``t1`` (sinusoidal
    acceleration, ``agvpm_kinematics.cycloidal_profile``)."""
    s, s1, s2, s3 = cycloidal_profile(t, t0, t1)
    return Profile(s, s1, s2, s3).scale(amplitude)


def ramp(t: ArrayLike, t0: float, t1: float, speed: float) -> Profile:
    """A velocity that rises from 0 to ``speed`` along the cycloid between ``t0`` and ``t1``
    (and stays); the value is its integral from ``t0`` [unit s]."""
    t_arr = np.asarray(t, dtype=np.float64)
    duration = t1 - t0
    s, s1, s2, _ = cycloidal_profile(t_arr, t0, t1)
    tau = np.clip((t_arr - t0) / duration, 0.0, 1.0)
    inside = duration * (0.5 * tau ** 2 + (np.cos(2.0 * math.pi * tau) - 1.0)
                         / (4.0 * math.pi ** 2))
    value = np.where(t_arr > t1, 0.5 * duration + (t_arr - t1), inside)
    return Profile(value, s, s1, s2).scale(speed)


def noise(t: ArrayLike, rng: np.random.Generator, band_hz: tuple[float, float],
          rms_acceleration: float, components: int = 12) -> Profile:
    """Band-limited noise: a sum of sines at random frequencies in ``band_hz`` with random
    phases, amplitudes falling as 1 / f^2 (a flat acceleration spectrum), scaled so that the
    acceleration has the given RMS (unit of the quantity per s^2)."""
    t_arr = np.asarray(t, dtype=np.float64)
    freq = rng.uniform(band_hz[0], band_hz[1], size=components)
    phase = rng.uniform(0.0, 2.0 * math.pi, size=components)
    w = 2.0 * math.pi * freq
    amp = 1.0 / w ** 2
    # RMS of sum_k A_k w_k^2 sin(...) = sqrt(sum (A_k w_k^2)^2 / 2)
    amp *= rms_acceleration / math.sqrt(float(np.sum((amp * w ** 2) ** 2)) / 2.0)
    arg = t_arr[:, None] * w + phase
    sin, cos = np.sin(arg), np.cos(arg)
    return Profile(sin @ amp, cos @ (amp * w), -(sin @ (amp * w ** 2)),
                   -(cos @ (amp * w ** 3)))


def translation(t: ArrayLike, x: Profile, y: Profile | None = None,
                z: Profile | None = None) -> Trajectory:
    """Pure translation by profiles along world x, y, z [m]."""
    t_arr = np.asarray(t, dtype=np.float64)
    zero = Profile(*(np.zeros_like(t_arr) for _ in range(4)))
    px, py, pz = x, y or zero, z or zero
    n = t_arr.shape[0]

    def stack(k: str) -> FloatArray:
        return np.stack([getattr(px, k), getattr(py, k), getattr(pz, k)], axis=-1)
    none = np.zeros((n, 3))
    return Trajectory(t=t_arr, q=stack('x'), q_dot=stack('x1'), q_ddot=stack('x2'),
                      q_dddot=stack('x3'), R=np.tile(np.eye(3), (n, 1, 1)), omega=none,
                      omega_dot=none.copy(), omega_ddot=none.copy())


def rotation(t: ArrayLike, angle: Profile, axis: ArrayLike) -> Trajectory:
    """Rotation by ``angle`` [rad] about a fixed unit ``axis`` (R = exp(angle [axis]x))."""
    t_arr = np.asarray(t, dtype=np.float64)
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    n = t_arr.shape[0]
    zero = np.zeros((n, 3))
    return Trajectory(t=t_arr, q=zero, q_dot=zero.copy(), q_ddot=zero.copy(),
                      q_dddot=zero.copy(), R=rotvec_to_matrix(angle.x[:, None] * a),
                      omega=angle.x1[:, None] * a, omega_dot=angle.x2[:, None] * a,
                      omega_ddot=angle.x3[:, None] * a)


def arc(t: ArrayLike, radius: float, angle: Profile) -> Trajectory:
    """Translation along a left-turning circle through the origin, tangent to +x there:
    ``q = radius (sin a, 1 - cos a, 0)`` for the path angle ``a(t)`` [rad]."""
    t_arr = np.asarray(t, dtype=np.float64)
    a, a1, a2, a3 = angle.x, angle.x1, angle.x2, angle.x3
    s, c = np.sin(a), np.cos(a)
    tangent = np.stack([c, s, np.zeros_like(a)], axis=-1)
    normal = np.stack([-s, c, np.zeros_like(a)], axis=-1)  # toward the centre
    q = radius * np.stack([s, 1.0 - c, np.zeros_like(a)], axis=-1)
    q1 = radius * a1[:, None] * tangent
    q2 = radius * (a2[:, None] * tangent + (a1 ** 2)[:, None] * normal)
    q3 = radius * ((a3 - a1 ** 3)[:, None] * tangent + (3.0 * a1 * a2)[:, None] * normal)
    n = t_arr.shape[0]
    zero = np.zeros((n, 3))
    return Trajectory(t=t_arr, q=q, q_dot=q1, q_ddot=q2, q_dddot=q3,
                      R=np.tile(np.eye(3), (n, 1, 1)), omega=zero, omega_dot=zero.copy(),
                      omega_ddot=zero.copy())


def _chain(*parts: Trajectory) -> Trajectory:
    """``compose`` left to right: each later part acts in the frame of the earlier ones."""
    out = parts[0]
    for part in parts[1:]:
        out = compose(out, part)
    return out


def _base(mech: Mechanism, t: FloatArray, beta: float = FLIGHT_BETA) -> Trajectory:
    return hold(t, (0.0, 0.0, height_for_leg_angle(mech, beta)), np.eye(3))


def takeoff_roll(mech: Mechanism, rate_hz: float = 100.0) -> Trajectory:
    """Take-off roll with rotation: 12 s.

    The platform surges 3 m forward (+x) between 1 s and 6 s (peak 1.2 m/s, 0.75 m/s^2:
    the thrust cue), pitches 8 deg nose up between 2.5 s and 4.5 s while rising 10 mm
    (rotation and lift-off, done while the base still rolls fast, so that the AGVs' wheels
    keep pointing forward), holds the attitude and returns level between 7 s and 9.5 s at
    rest (the washout).
    """
    t = sample_times(rate_hz, 12.0)
    pitch = step(t, 2.5, 4.5, math.radians(8.0)) - step(t, 7.0, 9.5, math.radians(8.0))
    return _chain(_base(mech, t), translation(t, step(t, 1.0, 6.0, 3.0),
                                              z=step(t, 2.5, 4.5, 0.01)),
                  rotation(t, pitch, (0.0, -1.0, 0.0)))


def coordinated_turn(mech: Mechanism, rate_hz: float = 100.0) -> Trajectory:
    """Coordinated left turn: 12 s.

    The base drives a quarter circle of 1.2 m radius (path angle along a cycloid from 1 s
    to 11 s, peak 0.3 m/s) with the platform's heading along the path (yaw 90 deg), banked
    10 deg into the turn (roll in 2 s to 4 s, out 8 s to 10 s), so that the rider feels the
    roll and the yaw of a turn and the real centripetal acceleration of the circle.
    """
    t = sample_times(rate_hz, 12.0)
    heading = step(t, 1.0, 11.0, math.pi / 2.0)
    bank = step(t, 2.0, 4.0, math.radians(10.0)) - step(t, 8.0, 10.0, math.radians(10.0))
    return _chain(_base(mech, t), arc(t, 1.2, heading), rotation(t, heading, (0.0, 0.0, 1.0)),
                  rotation(t, bank, (-1.0, 0.0, 0.0)))


def approach_turbulence(mech: Mechanism, rate_hz: float = 100.0, seed: int = 7
                        ) -> Trajectory:
    """Final approach through turbulence: 16 s.

    The base rolls forward at 0.5 m/s (ramped up over 0 s to 2 s and down over 14 s to
    16 s) and descends 10 mm; from 3 s to 13 s seeded band-limited noise (1 to 4 Hz)
    shakes it in heave (0.3 m/s^2 RMS), sway (0.2 m/s^2 RMS), roll and pitch (0.4 rad/s^2
    RMS), under a one-second cycloidal envelope at each end. The forward drift keeps the
    AGVs moving, so that the shaking does not swing their wheels around at low speed.
    """
    t = sample_times(rate_hz, 16.0)
    rng = np.random.default_rng(seed)
    band = (1.0, 4.0)
    envelope = step(t, 3.0, 4.0) - step(t, 12.0, 13.0)
    heave = noise(t, rng, band, 0.3) * envelope
    sway = noise(t, rng, band, 0.2) * envelope
    roll = noise(t, rng, band, 0.4) * envelope
    pitch = noise(t, rng, band, 0.4) * envelope
    surge = ramp(t, 0.0, 2.0, 0.5) - ramp(t, 14.0, 16.0, 0.5)
    return _chain(_base(mech, t),
                  translation(t, surge, sway, heave - step(t, 2.0, 14.0, 0.01)),
                  rotation(t, roll, (1.0, 0.0, 0.0)), rotation(t, pitch, (0.0, 1.0, 0.0)))


@dataclasses.dataclass(frozen=True)
class SampleMotion:
    """One sample bag: name (the directory in ``bags/``), builder and description."""

    name: str
    build: Callable[[Mechanism, float], Trajectory]
    description: str


SAMPLES = (
    SampleMotion('paper_maneuver_1', lambda m, r: paper_maneuver_1(m, rate_hz=r),
                 "the paper's maneuver 1 (section 4.1): translation by (1, 1, 0.04) m, 1-3 s"),
    SampleMotion('paper_maneuver_2', lambda m, r: paper_maneuver_2(m, rate_hz=r),
                 "the paper's maneuver 2 (section 4.2): rotation by 22.9 deg about n3, 1-3 s"),
    SampleMotion('takeoff_roll', takeoff_roll,
                 'take-off roll: 3 m surge (1.2 m/s peak), 8 deg pitch-up and 10 mm lift while '
                 'rolling, level again at rest; 12 s'),
    SampleMotion('coordinated_turn', coordinated_turn,
                 'coordinated left turn: quarter circle of 1.2 m radius, heading along the path '
                 '(90 deg yaw), 10 deg bank; 12 s'),
    SampleMotion('approach_turbulence', approach_turbulence,
                 'approach in turbulence: 0.5 m/s drift, 10 mm descent, seeded 1-4 Hz noise in '
                 'heave, sway, roll and pitch; 16 s'),
)
