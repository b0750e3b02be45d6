"""The library chain over a whole command stream: what the controller would publish, and whether
the motion runs on this base.

:func:`analyze` takes a platform command stream as arrays (:class:`Commands`, world frame, SI)
and replays what the motion-base controller (``agvpm_bringup.nodes.controller``) does with
each command, in windows of samples instead of one callback per command:

1. validation as ``agvpm_bringup.governor.validate_command`` (finite values, unit quaternion
   within ``controller.quaternion_tolerance``, stamps increasing over the accepted
   commands), then the quaternion normalised and turned into ``R`` as
   ``agvpm_bringup.conversions.command_motion`` does, ``t = stamp_ns * 1e-9``;
2. the full chain, :func:`agvpm_dynamics.chain.solve_trajectory`, over the accepted commands,
   the steer state carried from window to window. The wheel headings start at
   ``initial_heading`` -- the controller's ``initial_heading_deg`` (0) unless told
   otherwise -- or, with ``initial_heading=None``, at each AGV's first direction of motion
   (``solve_trajectory``'s look-ahead). Commands without jerk get the steer acceleration of
   paper eq 24 with the actual interval between their stamps, exactly as
   :class:`agvpm_dynamics.chain.ChainStepper` computes it in the controller (``solve_trajectory``
   itself needs uniform sampling there, so the eq 24 term and the torques it feeds are
   recomputed from the chain's steer rates);
3. ``agvpm_kinematics.workspace_check`` and the controller's decision per command, as
   ``agvpm_bringup.safety.Supervisor`` makes it in TRACK mode, vectorised: a stamp more
   than ``command_timeout`` after the previous one (``governor.gap_problem``), then
   ``safety.assess`` (reach, workspace, the chain's flags, a non-finite result), then the
   final setpoint limiter (``safety.SetpointLimiter.problem``: each AGV setpoint reachable
   from the last within the steer and drive limits; the first one at rest); the first
   reason refuses the command. A friction or leg-angle margin below 10 % / 2 deg marks it
   LIMITED (``ChainOutputs.warning``);
4. the feasibility report: for every limit the worst value against the limit, where (AGV,
   time) and the time spans of every violation.

The numbers equal the live controller's for every command it executes. After a refused
command the live controller brakes and blends back into the stream (``governor``), which
this analysis does not replay: it reports what each command itself needs, the limiter
comparing it with the command before. A stream that does not start at rest is blended into
from rest by the controller; the analysis marks its first command LIMITED (``blending``) and
does not replay the blend either. Pure numpy (and the library packages).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Iterator, Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from agvpm_agv import agv_inverse_dynamics, first_motion_heading
from agvpm_bringup.config import SuiteConfig
from agvpm_bringup.pose_filter import PoseDifferentiator
from agvpm_bringup.safety import SetpointLimiter, SetpointLimits, reach_bound
from agvpm_dynamics.chain import ChainFlags, ChainResult, _flags, solve_trajectory
from agvpm_kinematics import matrix_to_quat, normalize_quat, platform_ik, quat_to_matrix
from agvpm_kinematics import workspace_check
from agvpm_kinematics.workspace import WorkspaceCheck

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

#: ``agvpm_msgs/MotionBaseStatus`` states
OK, LIMITED, REJECTED = 0, 1, 2
#: validation codes of ``governor.validate_command``, by number (0: valid)
INVALID_CODES = ('', 'non_finite', 'bad_quaternion', 'stamp_not_increasing')
#: chain flag -> status code of the controller (``safety._FLAG_REASONS``)
FLAG_CODES = {'unreachable': 'unreachable', 'ill_conditioned': 'ill_conditioned',
              'lift_off': 'lift_off', 'friction_exceeded': 'friction_limit',
              'speed_exceeded': 'agv_speed_limit',
              'acceleration_exceeded': 'agv_acceleration_limit',
              'steer_rate_exceeded': 'steer_rate_limit',
              'steer_acceleration_exceeded': 'steer_acceleration_limit',
              'drive_torque_exceeded': 'drive_torque_limit',
              'steer_torque_exceeded': 'steer_torque_limit'}
#: the controller's refusals of a valid command, in its order of precedence
#: (``safety.Supervisor``): a stamp gap (``governor.gap_problem``), then ``safety.assess``
#: -- reach, the workspace, the chain's flags, a non-finite result -- then the final
#: setpoint limiter (``SetpointLimiter.problem``)
REFUSAL_CODES = ('stamp_gap', 'unreachable', 'leg_angle_limit', 'agv_clearance',
                 *(FLAG_CODES[name] for name in ChainFlags.NAMES if name != 'unreachable'),
                 'non_finite_result', 'setpoint_jump')
WARNING_CODES = ('friction_margin', 'leg_angle_margin', 'blending')
WINDOW = 65536


# ---------------------------------------------------------------------------------- commands

@dataclasses.dataclass(frozen=True, eq=False)
class Commands:
    """A platform command stream as arrays, in receive order (``agvpm_msgs/PlatformCommand``).

    Attributes
    ----------
    stamp_ns : ndarray of int64, shape (N,)
        ``header.stamp`` [ns].
    log_time_ns : ndarray of int64, shape (N,)
        Receive time in the bag [ns since epoch].
    q : ndarray, shape (N, 3)
        Platform mass centre, world [m].
    quat : ndarray, shape (N, 4)
        Orientation, platform_to_world, (x, y, z, w) as given (not normalised).
    q_dot, omega : ndarray, shape (N, 3)
        Velocity [m/s] and angular velocity [rad/s], world.
    q_ddot, omega_dot : ndarray, shape (N, 3)
        Acceleration [m/s^2] and angular acceleration [rad/s^2], world.
    q_dddot, omega_ddot : ndarray, shape (N, 3)
        Jerk [m/s^3] and angular jerk [rad/s^3], world; used where ``has_jerk``.
    has_jerk : ndarray of bool, shape (N,)
    frame_id : ndarray of bytes, shape (N,)
        ``header.frame_id``.
    """

    stamp_ns: NDArray[np.int64]
    log_time_ns: NDArray[np.int64]
    q: FloatArray
    quat: FloatArray
    q_dot: FloatArray
    omega: FloatArray
    q_ddot: FloatArray
    omega_dot: FloatArray
    q_dddot: FloatArray
    omega_ddot: FloatArray
    has_jerk: BoolArray
    frame_id: NDArray[np.bytes_]

    def __len__(self) -> int:
        return int(self.stamp_ns.shape[0])

    VECTORS = (('q', 'pose.position'), ('q_dot', 'twist.linear'), ('omega', 'twist.angular'),
               ('q_ddot', 'accel.linear'), ('omega_dot', 'accel.angular'),
               ('q_dddot', 'jerk'), ('omega_ddot', 'angular_jerk'))

    @classmethod
    def from_fields(cls, fields: Mapping[str, NDArray[Any]], log_time_ns: ArrayLike
                    ) -> Commands:
        """From decoded ``PlatformCommand`` fields (:meth:`MessageLayout.decode` paths)."""
        def vec(prefix: str) -> FloatArray:
            return np.stack([np.asarray(fields[f'{prefix}.{c}'], dtype=np.float64)
                             for c in 'xyz'], axis=-1)
        stamp = (np.asarray(fields['header.stamp.sec'], dtype=np.int64) * 1_000_000_000
                 + np.asarray(fields['header.stamp.nanosec'], dtype=np.int64))
        quat = np.stack([np.asarray(fields[f'pose.orientation.{c}'], dtype=np.float64)
                         for c in 'xyzw'], axis=-1)
        return cls(stamp_ns=stamp, log_time_ns=np.asarray(log_time_ns, dtype=np.int64),
                   quat=quat, has_jerk=np.asarray(fields['has_jerk'], dtype=bool),
                   frame_id=np.asarray(fields['header.frame_id']),
                   **{name: vec(prefix) for name, prefix in cls.VECTORS})

    @classmethod
    def from_trajectory(cls, traj: Any, start_ns: int, frame_id: str = 'world') -> Commands:
        """Commands of an ``agvpm_kinematics.Trajectory`` stamped ``start_ns + t`` (rounded to
        ns), received at their stamps, with jerk (as ``nodes.maneuver`` publishes them)."""
        t = np.asarray(traj.t, dtype=np.float64)
        stamp = int(start_ns) + np.round(t * 1e9).astype(np.int64)
        n = t.shape[0]
        return cls(stamp_ns=stamp, log_time_ns=stamp.copy(),
                   quat=matrix_to_quat(np.asarray(traj.R, dtype=np.float64)),
                   has_jerk=np.ones(n, dtype=bool),
                   frame_id=np.full(n, frame_id.encode('utf-8')),
                   **{name: np.asarray(getattr(traj, name), dtype=np.float64)
                      for name, _ in cls.VECTORS})

    def fields(self, index: Any = slice(None)) -> dict[str, NDArray[Any]]:
        """``PlatformCommand`` field values (paths of :mod:`.cdr`) of the commands ``index``
        (strings excluded)."""
        stamp = self.stamp_ns[index]
        out: dict[str, NDArray[Any]] = {'header.stamp.sec': stamp // 1_000_000_000,
                                        'header.stamp.nanosec': stamp % 1_000_000_000,
                                        'has_jerk': self.has_jerk[index]}
        for name, prefix in self.VECTORS:
            value = getattr(self, name)[index]
            for k, c in enumerate('xyz'):
                out[f'{prefix}.{c}'] = value[..., k]
        for k, c in enumerate('xyzw'):
            out[f'pose.orientation.{c}'] = self.quat[index, k]
        return out

    def select(self, index: Any) -> Commands:
        """The commands ``index`` (a slice or an index array)."""
        return Commands(**{f.name: getattr(self, f.name)[index]
                           for f in dataclasses.fields(self)})


def commands_from_poses(stamp_ns: ArrayLike, log_time_ns: ArrayLike, q: ArrayLike,
                        quat: ArrayLike, frame_id: ArrayLike, quaternion_tolerance: float
                        ) -> Commands:
    """Commands of a ``geometry_msgs/PoseStamped`` stream, as the controller makes them.

    The controller estimates twist and acceleration of pose-only sources with
    :class:`agvpm_bringup.pose_filter.PoseDifferentiator`, fed with the poses that pass
    validation (normalised quaternion, ``t = stamp_ns * 1e-9``). The filter is a streaming
    object; it is replayed here pose by pose (exact, about 50 us per pose) -- the only loop
    over samples of the analysis. Invalid poses are kept (with zero rates) so that the
    validation of :func:`analyze` refuses them as the controller does.

    Parameters
    ----------
    stamp_ns, log_time_ns : array_like of int, shape (N,)
        ``header.stamp`` and receive time [ns].
    q : array_like, shape (N, 3)
        Position, world [m].
    quat : array_like, shape (N, 4)
        Orientation (x, y, z, w).
    frame_id : array_like of bytes, shape (N,)
    quaternion_tolerance : float
        ``controller.quaternion_tolerance``.

    Returns
    -------
    Commands
        Without jerk.
    """
    stamp = np.asarray(stamp_ns, dtype=np.int64)
    q_arr = np.asarray(q, dtype=np.float64)
    quat_arr = np.asarray(quat, dtype=np.float64)
    n = stamp.shape[0]
    zero = np.zeros((n, 3))
    valid = validate(stamp, q_arr, quat_arr, zero[:, None, :], quaternion_tolerance) == 0
    rates = np.zeros((4, n, 3))
    filt = PoseDifferentiator(quaternion_tolerance)
    for k in np.flatnonzero(valid).tolist():
        m = filt.update(int(stamp[k]) * 1e-9, q_arr[k], normalize_quat(quat_arr[k]))
        rates[:, k] = m.v, m.w, m.a, m.alpha
    return Commands(stamp_ns=stamp, log_time_ns=np.asarray(log_time_ns, dtype=np.int64),
                    q=q_arr, quat=quat_arr, q_dot=rates[0], omega=rates[1], q_ddot=rates[2],
                    omega_dot=rates[3], q_dddot=zero, omega_ddot=zero.copy(),
                    has_jerk=np.zeros(n, dtype=bool), frame_id=np.asarray(frame_id))


def validate(stamp_ns: NDArray[np.int64], q: FloatArray, quat: FloatArray,
             vectors: FloatArray, quaternion_tolerance: float) -> NDArray[np.int8]:
    """``governor.validate_command`` over a stream: the code number of each command.

    Parameters
    ----------
    stamp_ns : ndarray of int64, shape (N,)
    q : ndarray, shape (N, 3)
    quat : ndarray, shape (N, 4)
    vectors : ndarray, shape (N, k, 3)
        Every other vector of the command.
    quaternion_tolerance : float

    Returns
    -------
    ndarray of int8, shape (N,)
        Index into :data:`INVALID_CODES` (0: valid). A stamp must exceed the stamps of every
        earlier valid command; a command refused for its stamp does not move that bar. (The
        controller leaves out the stamps of commands it refuses for a limit too; after such
        a refusal the analysis no longer replays the controller anyway, see the module
        notes.)
    """
    finite = (np.isfinite(q).all(axis=-1) & np.isfinite(quat).all(axis=-1)
              & np.isfinite(vectors).all(axis=(-2, -1)))
    with np.errstate(invalid='ignore'):
        norm = np.linalg.norm(np.where(np.isfinite(quat), quat, 0.0), axis=-1)
    unit = np.abs(norm - 1.0) <= quaternion_tolerance
    content_ok = finite & unit
    # The last accepted stamp before k is the running maximum of the stamps of the earlier
    # commands with valid content (a stamp at or below it is refused and leaves it as it is).
    floor = np.iinfo(np.int64).min
    bar = np.maximum.accumulate(np.where(content_ok, stamp_ns, floor))
    previous = np.concatenate([[floor], bar[:-1]]) if stamp_ns.size else bar
    increasing = (stamp_ns > previous) | (previous == floor)
    code = np.zeros(stamp_ns.shape, dtype=np.int8)
    code[~increasing] = 3
    code[~unit] = 2
    code[~finite] = 1
    return code


# --------------------------------------------------------------------------------- the chain

@dataclasses.dataclass(frozen=True, eq=False)
class _Motion:
    """The fields ``solve_trajectory`` reads (``TrajectoryLike``)."""

    t: FloatArray
    q: FloatArray
    R: FloatArray
    q_dot: FloatArray
    omega: FloatArray
    q_ddot: FloatArray
    omega_dot: FloatArray
    q_dddot: FloatArray | None
    omega_ddot: FloatArray | None


class _ChainRunner:
    """``solve_trajectory`` over consecutive runs of accepted commands, steer state carried."""

    def __init__(self, config: SuiteConfig, commands: Commands,
                 initial_heading: FloatArray | None) -> None:
        self.config = config
        self.commands = commands
        self.initial = initial_heading
        self.headings: list[FloatArray] = []  # steer angles of the last two solved samples
        self.previous: int | None = None  # index of the last solved command

    def solve(self, index: NDArray[np.intp], jerk: bool) -> ChainResult:
        """The chain for the accepted commands ``index`` (consecutive among the accepted)."""
        overlap = 0
        heading = self.initial
        if not jerk and self.previous is not None:
            # eq 24 needs the previous sample's steer rate: solve it again, from the heading
            # held before it
            index = np.concatenate([[self.previous], index])
            overlap = 1
            if len(self.headings) == 2:
                heading = self.headings[0]
        elif self.headings:
            heading = self.headings[-1]
        res = self._solve(index, jerk, heading)
        steer = res.motion.steer_angle
        self.headings = (self.headings + [steer[-2], steer[-1]] if steer.shape[0] > 1
                         else self.headings + [steer[-1]])[-2:]
        self.previous = int(index[-1])
        return _cut(res, overlap)

    def _solve(self, index: NDArray[np.intp], jerk: bool, heading: FloatArray | None
               ) -> ChainResult:
        c = self.commands
        config = self.config.chain
        t = c.stamp_ns[index].astype(np.float64) * 1e-9
        R = quat_to_matrix(normalize_quat(c.quat[index]))
        motion = _Motion(t=t if jerk else np.arange(t.shape[0], dtype=np.float64),
                         q=c.q[index], R=R, q_dot=c.q_dot[index], omega=c.omega[index],
                         q_ddot=c.q_ddot[index], omega_dot=c.omega_dot[index],
                         q_dddot=c.q_dddot[index] if jerk else None,
                         omega_ddot=c.omega_ddot[index] if jerk else None)
        res = solve_trajectory(config, motion, initial_heading=heading)
        if jerk:
            return res
        # Eq 24 with the actual stamps, as ChainStepper.step: (rate - previous rate) / dt, 0
        # while held and at the first sample ever.
        rate = res.motion.steer_rate
        acc = np.zeros_like(rate)
        if t.shape[0] > 1:
            dt = (t[1:] - t[:-1])[:, None]
            with np.errstate(divide='ignore', invalid='ignore'):
                step = (rate[1:] - rate[:-1]) / dt
            acc[1:] = np.where(~res.motion.held[1:] & np.isfinite(rate[:-1]), step, 0.0)
        agv_motion = dataclasses.replace(res.motion, steer_acceleration=acc)
        assert res.ik.b_ddot is not None
        torques = agv_inverse_dynamics(config.agv, agv_motion, res.ik.b_ddot,
                                       res.forces.force_on_agv)
        flags = _flags(config, res.ik, res.forces, agv_motion, torques)
        return ChainResult(t=t, ik=res.ik, forces=res.forces, motion=agv_motion,
                           torques=torques, flags=flags)


def _cut(res: ChainResult, start: int) -> ChainResult:
    """Samples ``start:`` of a trajectory result."""
    if start == 0:
        return res

    def part(obj: Any) -> Any:
        return dataclasses.replace(obj, **{
            f.name: getattr(obj, f.name)[start:] for f in dataclasses.fields(obj)
            if isinstance(getattr(obj, f.name), np.ndarray)
            and np.ndim(getattr(obj, f.name)) > 0})
    return ChainResult(t=res.t[start:], ik=part(res.ik), forces=part(res.forces),
                       motion=part(res.motion), torques=part(res.torques),
                       flags=part(res.flags))


def look_ahead_heading(config: SuiteConfig, commands: Commands, accepted: NDArray[np.intp]
                       ) -> FloatArray:
    """Each AGV's first direction of motion over the accepted commands (REP 103) [rad].

    What ``solve_trajectory`` starts from without an initial heading; NaN for an AGV that
    never moves. Velocity-level IK only, in windows, until every AGV has moved.
    """
    out = np.full(3, np.nan)
    mech = config.chain.mechanism
    for start in range(0, accepted.size, WINDOW):
        index = accepted[start:start + WINDOW]
        R = quat_to_matrix(normalize_quat(commands.quat[index]))
        ik = platform_ik(mech, commands.q[index], R, commands.q_dot[index],
                         commands.omega[index])
        assert ik.b_dot is not None
        head = first_motion_heading(config.chain.agv, ik.b_dot, time_axis=True)
        out = np.where(np.isnan(out), head, out)
        if not np.isnan(out).any():
            break
    return out


# ----------------------------------------------------------------------------- the decision

def _legs_text(mask: int) -> str:
    return ', '.join(str(i + 1) for i in range(3) if mask >> i & 1)


def status_reason(code: str, legs: int, config: SuiteConfig) -> str:
    """The ``MotionBaseStatus.reason`` of the analysis for a code and the AGVs (bit mask)
    involved: the controller's sentences, without the per-sample numbers (they are in
    ``max_friction_required``, ``min_leg_elevation`` and the leg loads)."""
    legs_text = _legs_text(legs)
    max_mu = config.chain.limits.max_mu
    texts = {
        '': '',
        'non_finite': 'command holds a NaN or infinite value',
        'bad_quaternion': 'orientation quaternion is not of unit norm',
        'stamp_not_increasing': 'command stamp does not increase',
        'friction_limit': f'AGV(s) {legs_text} need friction above the limit {max_mu:g}',
        'leg_angle_limit': f'leg(s) {legs_text} would be below the minimum elevation',
        'agv_clearance': 'two AGVs would come closer than the minimum distance',
        'non_finite_result': 'the chain gave a non-finite value for this command',
        'friction_margin': f'required friction near the limit {max_mu:g}',
        'leg_angle_margin': 'leg elevation near the minimum',
        'stamp_gap': 'command stamp more than command_timeout after the last executed one',
        'setpoint_jump': f'AGV(s) {legs_text}: the setpoint cannot follow the last one within '
                         'the AGV limits',
        'unreachable': f'the platform pose is out of reach of leg(s) {legs_text}',
        'ill_conditioned': 'the leg forces are ill-conditioned (singular pose)',
        'lift_off': f'leg(s) {legs_text} would lift off their AGVs',
        'blending': 'the stream does not start at rest: the controller blends into it',
    }
    if code in texts:
        return texts[code]
    if code.endswith('_limit'):
        what = code[:-len('_limit')].replace('agv_', '').replace('_', ' ')
        return f'AGV(s) {legs_text} would exceed the {what} limit'
    raise KeyError(code)


def _mask(flags: BoolArray) -> NDArray[np.uint8]:
    """(n, 3) bool -> (n,) bit mask of the legs."""
    out = (flags[:, 0].astype(np.uint8) | flags[:, 1].astype(np.uint8) << 1
           | flags[:, 2].astype(np.uint8) << 2)
    return out.astype(np.uint8)


def decide(config: SuiteConfig, res: ChainResult, ws: WorkspaceCheck, gap: FloatArray,
           jumps: BoolArray) -> tuple[NDArray[np.int16], NDArray[np.uint8], NDArray[np.int16]]:
    """The controller's decision for a batch of consecutive valid commands.

    Parameters
    ----------
    config : SuiteConfig
    res : ChainResult
        The chain for the commands, batch (n,).
    ws : WorkspaceCheck
        Its workspace check.
    gap : ndarray, shape (n,)
        Time since the previous executed command [s] (NaN for the first).
    jumps : ndarray of bool, shape (n, 3)
        The final limiter finds the AGV's setpoint unreachable from the last one
        (:func:`setpoint_jumps`).

    Returns
    -------
    refusal : ndarray of int16, shape (n,)
        Index into :data:`REFUSAL_CODES` of the first reason to refuse, -1 when executed.
    legs : ndarray of uint8, shape (n,)
        AGVs (bit mask) of that reason.
    warning : ndarray of int16, shape (n,)
        Index into :data:`WARNING_CODES` of an executed sample's small margin
        (``ChainOutputs.warning``), -1 when none.
    """
    n = res.t.shape[0]
    refusal = np.full(n, -1, dtype=np.int16)
    legs = np.zeros(n, dtype=np.uint8)
    code_of = {c: k for k, c in enumerate(REFUSAL_CODES)}

    def apply(code: str, per_leg: Any, per_sample: Any) -> None:
        hit = (refusal < 0) & per_sample
        refusal[hit] = code_of[code]
        if per_leg is not None:
            legs[hit] = _mask(per_leg)[hit]

    flags = res.flags
    with np.errstate(invalid='ignore'):
        apply('stamp_gap', None, gap > config.governor.command_timeout)
    unreachable = np.asarray(flags.unreachable)
    apply('unreachable', unreachable, unreachable.any(axis=-1))
    ws_unreachable: BoolArray = np.asarray(ws.unreachable, dtype=bool)
    low = np.asarray(ws.leg_angle_low) & ~ws_unreachable
    apply('leg_angle_limit', low, low.any(axis=-1))
    any_unreachable: BoolArray = np.asarray(ws_unreachable.any(axis=-1), dtype=bool)
    close = np.asarray(ws.agv_distance_low) & ~any_unreachable[:, None]
    apply('agv_clearance', None, close.any(axis=-1))
    for name in ChainFlags.NAMES:
        if name == 'unreachable':
            continue
        value = np.asarray(getattr(flags, name))
        if value.ndim == 2:
            apply(FLAG_CODES[name], value, value.any(axis=-1))
        else:
            apply(FLAG_CODES[name], None, value)
    apply('non_finite_result', None, ~np.asarray(flags.ok) | ~_finite(res))
    apply('setpoint_jump', jumps, jumps.any(axis=-1))
    warning = np.full(n, -1, dtype=np.int16)
    with np.errstate(invalid='ignore'):
        mu_warn = np.max(res.forces.mu, axis=-1) > 0.9 * config.chain.limits.max_mu
        leg_warn = (np.min(res.ik.elevation, axis=-1)
                    < config.workspace.min_leg_angle + math.radians(2.0))
    warning[leg_warn & (refusal < 0)] = 1
    warning[mu_warn & (refusal < 0)] = 0
    return refusal, legs, warning


@dataclasses.dataclass(frozen=True)
class WheelStates:
    """Published wheel states of a batch of samples (what ``safety.WheelState`` holds for one).

    Attributes
    ----------
    t : ndarray, shape (n,)
        Command time [s].
    steer_angle, steer_rate, drive_rate, drive_acceleration : ndarray, shape (n, 3)
        [rad, rad/s, rad/s, rad/s^2].
    b, b_dot : ndarray, shape (n, 3, 3)
        AGV point and velocity, world [m, m/s].
    """

    t: FloatArray
    steer_angle: FloatArray
    steer_rate: FloatArray
    drive_rate: FloatArray
    drive_acceleration: FloatArray
    b: FloatArray
    b_dot: FloatArray

    @classmethod
    def of(cls, res: ChainResult, t: FloatArray) -> WheelStates:
        mo = res.motion
        assert res.ik.b_dot is not None
        return cls(t, mo.steer_angle, mo.steer_rate, mo.drive_rate, mo.drive_acceleration,
                   res.ik.b, res.ik.b_dot)

    def shifted(self, before: WheelStates | None) -> tuple[WheelStates, BoolArray]:
        """The state before each sample: ``before`` (one sample), then samples 0..n-2; and
        which samples have one (False: the first setpoint ever)."""
        n = self.t.shape[0]
        has = np.ones(n, dtype=bool)
        if before is None:
            before = WheelStates(*(np.full_like(getattr(self, f.name)[:1], np.nan)
                                   for f in dataclasses.fields(self)))
            has[0] = False
        return WheelStates(*(np.concatenate([getattr(before, f.name)[-1:],
                                             getattr(self, f.name)[:-1]])
                             for f in dataclasses.fields(self))), has


def setpoint_jumps(limits: SetpointLimits, cur: WheelStates, prev: WheelStates,
                   has_prev: BoolArray) -> BoolArray:
    """``SetpointLimiter.problem`` (TRACK mode, with its start-from-rest exception) for a
    batch: per sample and AGV, True where the controller's final limiter refuses ``cur``
    after ``prev``.

    Parameters
    ----------
    limits : agvpm_bringup.safety.SetpointLimits
    cur, prev : WheelStates
        The samples and the published sample before each.
    has_prev : ndarray of bool, shape (n,)
        False for the first setpoint ever (which must be at rest).

    Returns
    -------
    ndarray of bool, shape (n, 3)
    """
    lim = limits
    eps = SetpointLimiter.SLACK
    r = lim.wheel_radius
    with np.errstate(invalid='ignore'):
        dt = (cur.t - prev.t)[:, None]
        a_s, j_d = lim.max_steer_acceleration, lim.max_drive_jerk
        d_rate = cur.steer_rate - prev.steer_rate
        d_acc = cur.drive_acceleration - prev.drive_acceleration
        heading_off = cur.steer_angle - prev.steer_angle - 0.5 * dt * (cur.steer_rate
                                                                       + prev.steer_rate)
        drive_off = cur.drive_rate - prev.drive_rate - 0.5 * dt * (cur.drive_acceleration
                                                                   + prev.drive_acceleration)
        b_off = cur.b - prev.b - 0.5 * dt[..., None] * (cur.b_dot + prev.b_dot)
        # (reach_bound is written for one sample; it is elementwise, dt may be an array)
        dt_any: Any = dt
        heading_bad = np.abs(heading_off) > reach_bound(a_s, dt_any, d_rate) + eps * (
            1 + np.abs(cur.steer_angle))
        drive_bad = np.abs(drive_off) > reach_bound(j_d, dt_any, d_acc) + eps * (
            1 + np.abs(cur.drive_rate))
        presteering = (np.abs(prev.drive_rate) * r < lim.rest_speed) & (prev.steer_rate == 0.0)
        heading_bad &= ~presteering
        starting = np.abs(cur.drive_rate) * r <= (lim.rest_speed + lim.max_acceleration * dt) * (
            1 + eps)
        drive_bad &= ~(presteering & starting)
        bad = ((np.abs(cur.steer_rate) > lim.max_steer_rate * (1 + eps) + eps)
               | (np.abs(d_rate) > a_s * dt * (1 + eps) + eps) | heading_bad
               | (np.abs(cur.drive_rate) > lim.max_drive_rate * (1 + eps) + eps)
               | (np.abs(cur.drive_acceleration) > lim.max_drive_acceleration * (1 + eps) + eps)
               | (np.abs(d_acc) > j_d * dt * (1 + eps) + eps) | drive_bad
               | (np.sqrt(np.sum(b_off[..., :2] ** 2, axis=-1))
                  > 0.25 * lim.max_acceleration * dt * dt + eps)
               | ~(dt > 0.0))
        first = ((np.abs(cur.drive_rate) * r > lim.rest_speed)
                 | (np.abs(cur.steer_rate) > eps))
    return np.where(has_prev[:, None], bad, first)


def _finite(res: ChainResult) -> BoolArray:
    """Every published number of the sample finite (``ChainOutputs.all_finite``)."""
    ik, f, mo, tq = res.ik, res.forces, res.motion, res.torques
    assert ik.b_dot is not None and ik.b_ddot is not None
    ok = np.ones(res.t.shape[0], dtype=bool)
    for value in (ik.top, ik.b, ik.b_dot, ik.b_ddot, f.force_on_agv, f.moment_on_agv):
        ok &= np.isfinite(value).all(axis=(-2, -1))
    for value in (mo.steer_angle, mo.steer_rate, mo.steer_acceleration, mo.drive_rate,
                  mo.drive_acceleration, tq.drive_torque, tq.steer_torque, f.normal_force,
                  f.mu, ik.gamma, ik.elevation):
        ok &= np.isfinite(value).all(axis=-1)
    return ok


# ---------------------------------------------------------------------------------- checks

@dataclasses.dataclass(frozen=True)
class Check:
    """One feasibility check of the report.

    Attributes
    ----------
    name : str
    description : str
    unit : str
    sense : str
        ``'max'`` (the value must stay at or below the limit), ``'min'`` (at or above), or
        ``''`` (no value, only violations).
    per : str
        ``'agv'``, ``'pair'`` (of AGVs, ``agvpm_kinematics.AGV_PAIRS``) or ``'sample'``.
    """

    name: str
    description: str
    unit: str
    sense: str
    per: str


CHECKS = (
    Check('command', 'command valid (finite, unit quaternion, increasing stamp)', '', '',
          'sample'),
    Check('stamp_gap', 'time since the previous executed command', 's', 'max', 'sample'),
    Check('reach', 'platform pose within reach of the legs', '', '', 'agv'),
    Check('leg_angle', 'leg elevation above the floor', 'deg', 'min', 'agv'),
    Check('agv_distance', 'distance between two AGVs', 'm', 'min', 'pair'),
    Check('conditioning', 'condition number of the leg-force matrix', '-', 'max', 'sample'),
    Check('lift_off', 'normal force of a leg on its AGV', 'N', 'min', 'agv'),
    Check('friction', 'required friction coefficient', '-', 'max', 'agv'),
    Check('agv_speed', 'AGV speed', 'm/s', 'max', 'agv'),
    Check('agv_acceleration', 'AGV rolling acceleration', 'm/s^2', 'max', 'agv'),
    Check('steer_rate', 'wheel steer rate', 'rad/s', 'max', 'agv'),
    Check('steer_acceleration', 'wheel steer acceleration', 'rad/s^2', 'max', 'agv'),
    Check('drive_torque', 'drive torque tau_theta', 'N m', 'max', 'agv'),
    Check('steer_torque', 'steer torque tau_psi', 'N m', 'max', 'agv'),
    Check('finite', 'every chain output finite', '', '', 'agv'),
    Check('setpoint_continuity', 'each AGV setpoint reachable from the last within the steer '
          'and drive rate, acceleration and jerk limits (the final limiter)', '', '', 'agv'),
)
CHECK_INDEX = {c.name: i for i, c in enumerate(CHECKS)}


def check_limits(config: SuiteConfig) -> dict[str, float]:
    """The limit of every check with a value, in the unit of the check."""
    lim = config.chain.agv_limits
    return {'stamp_gap': config.governor.command_timeout,
            'leg_angle': math.degrees(config.workspace.min_leg_angle),
            'agv_distance': config.workspace.min_agv_distance,
            'conditioning': config.chain.limits.max_condition, 'lift_off': 0.0,
            'friction': config.chain.limits.max_mu, 'agv_speed': lim.max_speed,
            'agv_acceleration': lim.max_acceleration, 'steer_rate': lim.max_steer_rate,
            'steer_acceleration': lim.max_steer_acceleration,
            'drive_torque': lim.max_drive_torque, 'steer_torque': lim.max_steer_torque}


def check_values(config: SuiteConfig, res: ChainResult, ws: WorkspaceCheck, gap: FloatArray,
                 jumps: BoolArray) -> dict[str, tuple[FloatArray | None, BoolArray]]:
    """Per check: the value per AGV (or pair, or sample) in the check's unit, and where it
    is violated -- the chain's, the workspace check's and the limiter's own flags, so that
    the report decides exactly as the controller does (``gap``, ``jumps``: see
    :func:`decide`)."""
    f, mo, tq, fl = res.forces, res.motion, res.torques, res.flags
    assert res.ik.b_dot is not None
    b_dot = res.ik.b_dot
    r = config.chain.agv.wheel_radius
    with np.errstate(invalid='ignore'):
        gap_bad = gap > config.governor.command_timeout
    return {
        'stamp_gap': (gap, gap_bad),
        'setpoint_continuity': (None, jumps),
        'reach': (None, np.asarray(fl.unreachable)),
        'leg_angle': (np.degrees(res.ik.elevation), np.asarray(ws.leg_angle_low)),
        'agv_distance': (np.asarray(ws.agv_distance), np.asarray(ws.agv_distance_low)),
        'conditioning': (np.asarray(f.condition), np.asarray(fl.ill_conditioned)),
        'lift_off': (np.asarray(f.normal_force), np.asarray(fl.lift_off)),
        'friction': (np.asarray(f.mu), np.asarray(fl.friction_exceeded)),
        'agv_speed': (np.hypot(b_dot[..., 0], b_dot[..., 1]), np.asarray(fl.speed_exceeded)),
        'agv_acceleration': (np.abs(mo.drive_acceleration) * r,
                             np.asarray(fl.acceleration_exceeded)),
        'steer_rate': (np.abs(mo.steer_rate), np.asarray(fl.steer_rate_exceeded)),
        'steer_acceleration': (np.abs(mo.steer_acceleration),
                               np.asarray(fl.steer_acceleration_exceeded)),
        'drive_torque': (np.abs(tq.drive_torque), np.asarray(fl.drive_torque_exceeded)),
        'steer_torque': (np.abs(tq.steer_torque), np.asarray(fl.steer_torque_exceeded)),
        'finite': (None, ~(np.isfinite(tq.drive_torque) & np.isfinite(tq.steer_torque)
                           & np.isfinite(mo.steer_angle)) | ~np.asarray(f.valid)[:, None]),
    }


@dataclasses.dataclass
class _Worst:
    value: float = math.nan
    position: int = -1
    member: int = -1


# ---------------------------------------------------------------------------------- windows

@dataclasses.dataclass(frozen=True, eq=False)
class Window:
    """What the controller publishes for the commands ``start:start + n`` of the stream.

    Per-AGV arrays are NaN where the command was not solved (invalid). ``executed`` marks the
    commands the controller executes (published setpoints, torques, leg loads).

    Attributes
    ----------
    start : int
    commands : Commands
        The window's commands.
    solved, executed : ndarray of bool, shape (n,)
    b, b_dot, b_ddot, force, moment : ndarray, shape (n, 3, 3)
        AGV points and rates, leg force and moment on the AGV, world [m, m/s, m/s^2, N, N m].
    steer_angle, steer_rate, steer_acceleration, drive_rate, drive_acceleration,
    drive_torque, steer_torque, normal_force, mu, leg_angle, elevation : ndarray, shape (n, 3)
        As published in ``AgvSetpoint``, ``AgvTorque``, ``LegLoad`` (SI).
    state : ndarray of uint8, shape (n,)
        ``MotionBaseStatus.state`` (OK, LIMITED, REJECTED).
    code : ndarray of int16, shape (n,)
        Index into :attr:`Analysis.status_table`.
    last_command_stamp_ns, commands_received, commands_rejected : ndarray, shape (n,)
    max_friction_required, min_leg_elevation : ndarray, shape (n,)
        Of the last executed command (0 before the first), as the controller reports them.
    """

    start: int
    commands: Commands
    solved: BoolArray
    executed: BoolArray
    b: FloatArray
    b_dot: FloatArray
    b_ddot: FloatArray
    force: FloatArray
    moment: FloatArray
    steer_angle: FloatArray
    steer_rate: FloatArray
    steer_acceleration: FloatArray
    drive_rate: FloatArray
    drive_acceleration: FloatArray
    drive_torque: FloatArray
    steer_torque: FloatArray
    normal_force: FloatArray
    mu: FloatArray
    leg_angle: FloatArray
    elevation: FloatArray
    state: NDArray[np.uint8]
    code: NDArray[np.int16]
    last_command_stamp_ns: NDArray[np.int64]
    commands_received: NDArray[np.int64]
    commands_rejected: NDArray[np.int64]
    max_friction_required: FloatArray
    min_leg_elevation: FloatArray

    PER_AGV_VECTORS = ('b', 'b_dot', 'b_ddot', 'force', 'moment')
    PER_AGV = ('steer_angle', 'steer_rate', 'steer_acceleration', 'drive_rate',
               'drive_acceleration', 'drive_torque', 'steer_torque', 'normal_force', 'mu',
               'leg_angle', 'elevation')

    def __len__(self) -> int:
        return int(self.solved.shape[0])


@dataclasses.dataclass
class Analysis:
    """Result of :func:`analyze`.

    Attributes
    ----------
    report : dict
        The feasibility report (see :func:`analyze`); JSON-serialisable.
    feasible : bool
        Every command valid and within every limit: the live controller executes them all.
    status_table : list of (str, str)
        ``(code, reason)`` of the status codes used by the windows.
    """

    report: dict[str, Any]
    feasible: bool
    status_table: list[tuple[str, str]]


def _accumulate(worst: _Worst, value: FloatArray | None, sense: str,
                positions: NDArray[np.intp]) -> None:
    """Keep the worst entry of ``value`` (rows: commands ``positions``, columns: members)."""
    if value is None or value.size == 0:
        return
    flat = value.reshape(value.shape[0], -1)
    if sense == 'max':
        score = np.where(np.isnan(flat), -np.inf, flat)
        k = int(np.argmax(score))
        better = math.isnan(worst.value) or score.flat[k] > worst.value
    else:
        score = np.where(np.isnan(flat), np.inf, flat)
        k = int(np.argmin(score))
        better = math.isnan(worst.value) or score.flat[k] < worst.value
    if np.isnan(flat).all():
        return
    if better:
        worst.value = float(score.flat[k])
        worst.position = int(positions[k // flat.shape[1]])
        worst.member = k % flat.shape[1] if flat.shape[1] > 1 else -1


def analyze(commands: Commands, config: SuiteConfig,
            initial_heading: ArrayLike | None = (0.0, 0.0, 0.0), *,
            sink: Callable[[Window, Analysis], None] | None = None, window: int = WINDOW,
            max_spans: int = 50) -> Analysis:
    """Run the chain over a command stream as the controller would (module docstring).

    Parameters
    ----------
    commands : Commands
        The stream, in receive order.
    config : SuiteConfig
        The suite's parameters (chain, workspace, controller).
    initial_heading : array_like, shape (3,) or scalar, or None
        Wheel headings (REP 103) before the first command [rad]; the controller's default is
        0 (``initial_heading_deg``). None: each AGV's first direction of motion.
    sink : callable, optional
        Called with every :class:`Window` in order (and the analysis so far, for its status
        table), e.g. to write the output bag.
    window : int
        Commands per window.
    max_spans : int
        Violation spans listed per check in the report (the total is always given).

    Returns
    -------
    Analysis
    """
    n = len(commands)
    if n == 0:
        raise ValueError('no commands')
    vectors = np.stack([commands.q_dot, commands.omega, commands.q_ddot, commands.omega_dot,
                        commands.q_dddot, commands.omega_ddot], axis=1)
    invalid = validate(commands.stamp_ns, commands.q, commands.quat, vectors,
                       config.governor.quaternion_tolerance)
    accepted = np.flatnonzero(invalid == 0)
    if initial_heading is None:
        heading: FloatArray | None = look_ahead_heading(config, commands, accepted)
        heading_text: Any = 'first direction of motion (look-ahead)'
    else:
        heading = np.array(np.broadcast_to(np.asarray(initial_heading, dtype=np.float64), (3,)))
        heading_text = [round(math.degrees(h), 6) for h in heading]
    runner = _ChainRunner(config, commands, heading)
    analysis = Analysis(report={}, feasible=False, status_table=[('', '')])
    status_ids: dict[tuple[str, str], int] = {('', ''): 0}

    def status_id(code: str, legs: int) -> int:
        key = (code, status_reason(code, legs, config))
        if key not in status_ids:
            status_ids[key] = len(analysis.status_table)
            analysis.status_table.append(key)
        return status_ids[key]

    violated = np.zeros((n, len(CHECKS)), dtype=bool)
    members = np.zeros((n, len(CHECKS)), dtype=np.uint8)
    worst = {c.name: _Worst() for c in CHECKS}
    refusals: dict[str, int] = {}
    warnings: dict[str, int] = {}
    first_refusal: dict[str, Any] | None = None
    first_motion: FloatArray = np.full(3, -1.0)  # heading step at each AGV's first motion
    carry_rejected, carry_stamp, carry_mu, carry_elevation = 0, 0, 0.0, 0.0
    carry_steer: FloatArray | None = heading
    limits = SetpointLimits.from_config(config)
    last_state: WheelStates | None = None  # the last solved sample
    t0 = int(commands.stamp_ns[0])
    violated[:, 0] = invalid != 0
    for start in range(0, n, window):
        stop = min(n, start + window)
        m = stop - start
        inv = invalid[start:stop]
        solved = inv == 0
        arrays = {name: np.full((m, 3, 3), np.nan) for name in Window.PER_AGV_VECTORS}
        arrays.update({name: np.full((m, 3), np.nan) for name in Window.PER_AGV})
        refusal = np.full(m, -1, dtype=np.int16)
        legs = np.zeros(m, dtype=np.uint8)
        warning = np.full(m, -1, dtype=np.int16)
        local = np.flatnonzero(solved)
        if local.size:
            jerk = commands.has_jerk[start + local]
            cuts = np.flatnonzero(np.diff(jerk.astype(np.int8))) + 1
            for part in np.split(np.arange(local.size), cuts):
                index = local[part]
                res = runner.solve(start + index, bool(jerk[part[0]]))
                ws = workspace_check(config.chain.mechanism, res.ik, config.workspace)
                _store(arrays, index, res)
                cur = WheelStates.of(res, np.asarray(commands.stamp_ns[start + index] * 1e-9,
                                                     dtype=np.float64))
                prev, has_prev = cur.shifted(last_state)
                jumps = setpoint_jumps(limits, cur, prev, has_prev)
                gap = cur.t - prev.t
                blend = last_state is None and not _settled(config, commands,
                                                            start + int(index[0]))
                if blend:
                    # the governor blends from rest into a stream that is already moving
                    jumps[0] = False
                last_state = WheelStates(*(getattr(cur, f.name)[-1:]
                                           for f in dataclasses.fields(cur)))
                r, lg, w = decide(config, res, ws, gap, jumps)
                if blend and r[0] < 0:
                    w[0] = WARNING_CODES.index('blending')
                refusal[index], legs[index], warning[index] = r, lg, w
                for name, (value, bad) in check_values(config, res, ws, gap, jumps).items():
                    j = CHECK_INDEX[name]
                    _accumulate(worst[name], value, CHECKS[j].sense, start + index)
                    bad2 = bad if bad.ndim == 2 else bad[:, None]
                    violated[start + index, j] = bad2.any(axis=-1)
                    if bad.ndim == 2:
                        members[start + index, j] = _mask(bad)
                moved = ~res.motion.held
                for i in range(3):
                    if first_motion[i] < 0 and moved[:, i].any():
                        k = int(np.argmax(moved[:, i]))
                        before = (res.motion.steer_angle[k - 1, i] if k > 0
                                  else carry_steer[i] if carry_steer is not None
                                  else math.nan)
                        first_motion[i] = abs(math.degrees(res.motion.steer_angle[k, i]
                                                           - before))
                carry_steer = res.motion.steer_angle[-1]
        executed = solved & (refusal < 0)
        # status fields, as the controller fills them
        state = np.where(executed, np.where(warning >= 0, LIMITED, OK), REJECTED)
        state = state.astype(np.uint8)
        code = np.zeros(m, dtype=np.int16)
        for value in np.unique(inv[~solved]):
            hit = inv == value
            code[hit] = status_id(INVALID_CODES[value], 0)
            _count(refusals, INVALID_CODES[value], hit)
        pairs = np.stack([refusal, legs.astype(np.int16)], axis=1)[refusal >= 0]
        for r_code, r_legs in np.unique(pairs, axis=0).tolist():
            hit = (refusal == r_code) & (legs == r_legs)
            code[hit] = status_id(REFUSAL_CODES[r_code], r_legs)
            _count(refusals, REFUSAL_CODES[r_code], hit)
        for k, name in enumerate(WARNING_CODES):
            hit = executed & (warning == k)
            code[hit] = status_id(name, 0)
            _count(warnings, name, hit)
        if first_refusal is None and not executed.all():
            k = int(np.argmax(~executed))
            first_refusal = {'t': (int(commands.stamp_ns[start + k]) - t0) * 1e-9,
                             'stamp_ns': int(commands.stamp_ns[start + k]),
                             'code': analysis.status_table[code[k]][0],
                             'reason': analysis.status_table[code[k]][1]}
        rejected = carry_rejected + np.cumsum(~executed)
        stamps = commands.stamp_ns[start:stop]
        last = _forward_fill(np.where(solved, stamps, -1), carry_stamp)
        with np.errstate(invalid='ignore'):
            mu_max = np.max(arrays['mu'], axis=-1)
            elev_min = np.min(arrays['elevation'], axis=-1)
        mu_last = _forward_fill_float(mu_max, executed, carry_mu)
        elev_last = _forward_fill_float(elev_min, executed, carry_elevation)
        carry_rejected, carry_stamp = int(rejected[-1]), int(last[-1])
        carry_mu, carry_elevation = float(mu_last[-1]), float(elev_last[-1])
        if sink is not None:
            sink(Window(start=start, commands=commands.select(slice(start, stop)),
                        solved=solved, executed=executed, state=state, code=code,
                        last_command_stamp_ns=last,
                        commands_received=np.arange(start + 1, stop + 1, dtype=np.int64),
                        commands_rejected=rejected.astype(np.int64),
                        max_friction_required=mu_last, min_leg_elevation=elev_last,
                        leg_angle=arrays.pop('leg_angle'), **arrays), analysis)
    analysis.report = _report(config, commands, violated, members, worst, refusals, warnings,
                              first_refusal, heading_text, first_motion, max_spans)
    analysis.feasible = bool(analysis.report['feasible'])
    return analysis


def _settled(config: SuiteConfig, commands: Commands, k: int) -> bool:
    """The governor's test of the first command: at rest (else it blends into the stream)."""
    p = config.governor

    def norm(x: FloatArray) -> float:
        return math.sqrt(float(x @ x))
    return (norm(commands.q_dot[k]) <= p.blend_velocity_tolerance
            and norm(commands.omega[k]) <= p.blend_velocity_tolerance
            and norm(commands.q_ddot[k]) <= p.blend_acceleration_tolerance
            and norm(commands.omega_dot[k]) <= p.blend_acceleration_tolerance)


def _count(counts: dict[str, int], name: str, hit: BoolArray) -> None:
    value = int(np.count_nonzero(hit))
    if value:
        counts[name] = counts.get(name, 0) + value


def _store(arrays: dict[str, FloatArray], index: NDArray[np.intp], res: ChainResult) -> None:
    ik, f, mo, tq = res.ik, res.forces, res.motion, res.torques
    values = {'b': ik.b, 'b_dot': ik.b_dot, 'b_ddot': ik.b_ddot, 'force': f.force_on_agv,
              'moment': f.moment_on_agv, 'steer_angle': mo.steer_angle,
              'steer_rate': mo.steer_rate, 'steer_acceleration': mo.steer_acceleration,
              'drive_rate': mo.drive_rate, 'drive_acceleration': mo.drive_acceleration,
              'drive_torque': tq.drive_torque, 'steer_torque': tq.steer_torque,
              'normal_force': f.normal_force, 'mu': f.mu, 'leg_angle': ik.gamma,
              'elevation': ik.elevation}
    for name, value in values.items():
        arrays[name][index] = value


def _forward_fill(values: NDArray[np.int64], before: int) -> NDArray[np.int64]:
    """Replace -1 entries by the last entry >= 0 before them (``before`` at the start)."""
    pos = np.maximum.accumulate(np.where(values >= 0, np.arange(values.size), -1))
    return np.where(pos >= 0, values[np.maximum(pos, 0)], before).astype(np.int64)


def _forward_fill_float(values: FloatArray, keep: BoolArray, before: float) -> FloatArray:
    pos = np.maximum.accumulate(np.where(keep, np.arange(values.size), -1))
    return np.where(pos >= 0, values[np.maximum(pos, 0)], before)


# ---------------------------------------------------------------------------------- report

def _number(value: float) -> float | str | None:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return None
    if math.isinf(value):
        return 'inf' if value > 0 else '-inf'
    return float(value)


def spans(mask: BoolArray) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """First and last position of every run of True in ``mask`` (N,)."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1


def _report(config: SuiteConfig, commands: Commands, violated: BoolArray,
            members: NDArray[np.uint8], worst: dict[str, _Worst], refusals: dict[str, int],
            warnings: dict[str, int], first_refusal: dict[str, Any] | None, heading: Any,
            first_motion: FloatArray, max_spans: int) -> dict[str, Any]:
    stamps = commands.stamp_ns
    t0 = int(stamps[0])
    rel = (stamps - t0) * 1e-9
    limits = check_limits(config)
    checks = []
    pair_names = ('1-2', '2-3', '3-1')
    for j, check in enumerate(CHECKS):
        mask = violated[:, j]
        first, last = spans(mask)
        listed = []
        for a, b in zip(first[:max_spans].tolist(), last[:max_spans].tolist(), strict=True):
            who = int(np.bitwise_or.reduce(members[a:b + 1, j]))
            entry: dict[str, Any] = {'start_t': float(rel[a]), 'end_t': float(rel[b]),
                                     'start_stamp_ns': int(stamps[a]),
                                     'end_stamp_ns': int(stamps[b]), 'samples': b - a + 1}
            if check.per == 'agv':
                entry['agvs'] = [i + 1 for i in range(3) if who >> i & 1]
            elif check.per == 'pair':
                entry['agv_pairs'] = [pair_names[i] for i in range(3) if who >> i & 1]
            listed.append(entry)
        item: dict[str, Any] = {'name': check.name, 'description': check.description,
                                'ok': not bool(mask.any()),
                                'violations': int(np.count_nonzero(mask)),
                                'spans_total': int(first.size), 'spans': listed}
        if check.sense:
            w = worst[check.name]
            limit = limits[check.name]
            item.update(unit=check.unit, sense=check.sense, limit=limit,
                        worst=_number(w.value))
            if w.position >= 0:
                item['worst_t'] = float(rel[w.position])
                item['worst_stamp_ns'] = int(stamps[w.position])
                if check.per == 'agv' and w.member >= 0:
                    item['worst_agv'] = w.member + 1
                elif check.per == 'pair' and w.member >= 0:
                    item['worst_agv_pair'] = pair_names[w.member]
                if math.isfinite(w.value):
                    margin = limit - w.value if check.sense == 'max' else w.value - limit
                    item['margin'] = float(margin)
                    if limit != 0.0:
                        item['utilisation'] = float(w.value / limit) if check.sense == 'max' \
                            else float(limit / w.value) if w.value != 0.0 else None
        checks.append(item)
    duration = float(rel[-1])
    steps = np.diff(stamps) * 1e-9
    feasible = not bool(violated.any())
    return {
        'feasible': feasible,
        'commands': int(stamps.size),
        'commands_executed': int(stamps.size - sum(refusals.values())),
        'duration_s': duration,
        'rate_hz': float(1.0 / np.median(steps)) if steps.size and np.median(steps) > 0
        else None,
        'start_stamp_ns': t0,
        'layout': config.chain.mechanism.layout,
        'initial_heading_deg': heading,
        'jerk': ('all' if commands.has_jerk.all() else 'none' if not commands.has_jerk.any()
                 else 'some'),
        'checks': checks,
        'refusals': refusals,
        'warnings': warnings,
        'first_refusal': first_refusal,
        'first_motion_steer_step_deg': [None if v < 0 else round(float(v), 3)
                                        for v in first_motion],
    }


def iter_windows(commands: Commands, config: SuiteConfig,
                 initial_heading: ArrayLike | None = (0.0, 0.0, 0.0),
                 window: int = WINDOW) -> Iterator[Window]:
    """The windows of :func:`analyze` as a list-like iterator (collects them in memory)."""
    out: list[Window] = []
    analyze(commands, config, initial_heading, sink=lambda w, _a: out.append(w),
            window=window)
    yield from out
