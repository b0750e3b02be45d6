"""The full inverse chain: platform motion -> AGV motion, leg forces, friction, motor torques.

One chain serves the controller node (one sample at a time, :class:`ChainStepper`) and the
offline analysis (a whole trajectory at once, :func:`solve_trajectory`); both give the same
numbers for the same samples. Per sample:

1. platform inverse kinematics at position, velocity, acceleration (and jerk when given)
   level (``agvpm_kinematics.platform_ik``, paper 2.1-2.2): AGV points ``b_i`` and rates;
2. platform inverse dynamics (:func:`agvpm_dynamics.platform.platform_inverse_dynamics`,
   paper 3.1 corrected): leg forces, required friction;
3. AGV inverse kinematics along the trajectory (``agvpm_agv.agv_ik`` or the streaming
   ``SteerTracker``, paper 2.3): steer angle, drive rate and their derivatives;
4. AGV inverse dynamics (``agvpm_agv.agv_inverse_dynamics``, paper 3.2): drive and steer
   torques, loaded by the force of each leg on its AGV;
5. workspace and limit flags (:class:`ChainFlags`).

All parameters come from one :class:`ChainConfig`, loaded once from one ROS parameters file.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, ClassVar, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from agvpm_agv import (
    AgvLimits,
    AgvMotion,
    AgvParams,
    AgvTorques,
    SteerState,
    SteerTracker,
    agv_ik,
    agv_inverse_dynamics,
)
from agvpm_agv.dynamics import _coefficients as _agv_coefficients
from agvpm_agv.dynamics import _torques_floats as _agv_torques_floats
from agvpm_agv.kinematics import _check_dt as _agv_check_dt
from agvpm_agv.kinematics import _constants as _agv_constants
from agvpm_agv.kinematics import _initial_state as _agv_initial_state
from agvpm_agv.kinematics import _State as _AgvState
from agvpm_dynamics.paramfile import check_keys, load_yaml, parameters, section
from agvpm_dynamics.params import DynamicsLimits, PlatformParams
from agvpm_dynamics.platform import LegForces, platform_inverse_dynamics
from agvpm_dynamics.platform import _constants as _forces_constants
from agvpm_dynamics.platform import _pack_forces
from agvpm_dynamics.platform import _single as _forces_single
from agvpm_kinematics import Mechanism, PlatformIK, platform_ik
from agvpm_kinematics import compiled as _compiled
from agvpm_kinematics.ik import _AT as _IK_FIELDS
from agvpm_kinematics.ik import SINGULAR_TOL
from agvpm_kinematics.ik import _pack_arrays as _ik_pack_arrays
from agvpm_kinematics.ik import _pack_single as _ik_pack_single
from agvpm_kinematics.ik import _single_legs as _ik_single_legs

_P, _R, _X, _Y = (_IK_FIELDS[name] for name in ('p', 'r', 'x', 'y'))

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

_IK_TOL2 = float(SINGULAR_TOL) ** 2  # platform_ik's default singular_tol, squared
_ZERO3 = (0.0, 0.0, 0.0)


def _floats3(name: str, value: ArrayLike | None) -> list[float]:
    """One 3-vector as Python floats (None: zeros, as ``platform_ik`` takes a missing rate)."""
    if value is None:
        return list(_ZERO3)
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != (3,):
        raise ValueError(f'{name}: expected shape (3,), got {arr.shape}')
    return arr.tolist()


#: Sections of a chain parameters file, and the class each one configures.
SECTIONS = ('mechanism', 'platform', 'agv', 'agv_limits', 'limits')


def _default_mechanism() -> Mechanism:
    return Mechanism.default()


@dataclass(frozen=True, eq=False)
class ChainConfig:
    """Everything the chain needs, loaded once and passed down.

    Parameters
    ----------
    mechanism : agvpm_kinematics.Mechanism
        Geometry and joint layout (default: the paper's, ``ball_bottom``).
    platform : PlatformParams
        Platform mass, inertia and gravity.
    agv : agvpm_agv.AgvParams
        AGV wheel and body parameters.
    agv_limits : agvpm_agv.AgvLimits
        AGV actuator limits (speed, acceleration, steer rate and acceleration, torques).
    limits : DynamicsLimits
        Friction and conditioning limits of the leg-force analysis.
    """

    mechanism: Mechanism = field(default_factory=_default_mechanism)
    platform: PlatformParams = field(default_factory=PlatformParams)
    agv: AgvParams = field(default_factory=AgvParams)
    agv_limits: AgvLimits = field(default_factory=AgvLimits)
    limits: DynamicsLimits = field(default_factory=DynamicsLimits)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], *, strict: bool = False) -> ChainConfig:
        """Build from a plain or ROS 2 parameter mapping with one section per part.

        Parameters
        ----------
        data : Mapping
            ``{'mechanism': {...}, 'platform': {...}, 'agv': {...}, 'agv_limits': {...},
            'limits': {...}}``, optionally wrapped as a ROS 2 parameter file
            ``{'/**': {'ros__parameters': {...}}}``; dotted names (``'agv.wheel_radius'``)
            are accepted. The keys of each section are those of ``Mechanism.from_dict``,
            :meth:`PlatformParams.from_dict`, ``AgvParams.from_dict``,
            ``AgvLimits.from_dict`` and :meth:`DynamicsLimits.from_dict`; a missing section
            or key takes its default. Unknown keys inside a section raise ``ValueError``.
        strict : bool
            Also reject top-level sections (nested mappings) other than :data:`SECTIONS`,
            catching a misspelt section name. Off by default so that a node's own parameters
            may share the file.
        """
        params = parameters(data)
        if strict:
            nested = {k: None for k, v in params.items() if isinstance(v, Mapping)}
            check_keys(nested, set(SECTIONS), 'chain section')
        return cls(
            mechanism=Mechanism.from_dict(section(params, 'mechanism')),
            platform=PlatformParams.from_dict(params),
            agv=AgvParams.from_dict(section(params, AgvParams.yaml_key)),
            agv_limits=AgvLimits.from_dict(section(params, AgvLimits.yaml_key)),
            limits=DynamicsLimits.from_dict(params),
        )

    @classmethod
    def from_yaml(cls, path: str | Path, *, strict: bool = False) -> ChainConfig:
        """Load from one YAML file (plain or ROS 2 parameters), see :meth:`from_dict`."""
        return cls.from_dict(load_yaml(path), strict=strict)

    def to_dict(self) -> dict[str, Any]:
        """Plain nested mapping that :meth:`from_dict` reads back to an equal config."""
        return {
            'mechanism': self.mechanism.to_dict(),
            'platform': self.platform.to_dict(),
            'agv': _dataclass_dict(self.agv),
            'agv_limits': _dataclass_dict(self.agv_limits),
            'limits': self.limits.to_dict(),
        }


def _dataclass_dict(obj: Any) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for f in fields(obj):
        value = getattr(obj, f.name)
        if isinstance(value, np.ndarray):
            value = [float(v) for v in value.ravel()]
        out[f.name] = value
    return out


@dataclass(frozen=True, eq=False)
class ChainFlags:
    """Where a sample leaves the workspace or exceeds a limit, batch shape S.

    Per-leg flags have shape S + (3,), per-sample flags shape S. ``True`` means violated.

    Attributes
    ----------
    unreachable : (S..., 3)
        The platform IK cannot place the leg (``PlatformIK.reachable`` False); its values
        are NaN.
    ill_conditioned : (S...)
        Leg-force matrix near singular (``condition > limits.max_condition``).
    lift_off : (S..., 3)
        Normal force of the leg on its AGV <= 0.
    friction_exceeded : (S..., 3)
        Required friction ``mu > limits.max_mu`` (includes lift-off).
    speed_exceeded : (S..., 3)
        AGV speed ``|b_dot| > agv_limits.max_speed``.
    acceleration_exceeded : (S..., 3)
        Rolling acceleration ``|theta_ddot| r > agv_limits.max_acceleration``.
    steer_rate_exceeded, steer_acceleration_exceeded : (S..., 3)
        ``|steer_rate| > max_steer_rate``, ``|steer_acceleration| > max_steer_acceleration``.
    drive_torque_exceeded, steer_torque_exceeded : (S..., 3)
        ``|tau_theta| > max_drive_torque``, ``|tau_psi| > max_steer_torque``.
    ok : (S...)
        No flag set for any leg, and every output finite.
    """

    unreachable: BoolArray
    ill_conditioned: BoolArray
    lift_off: BoolArray
    friction_exceeded: BoolArray
    speed_exceeded: BoolArray
    acceleration_exceeded: BoolArray
    steer_rate_exceeded: BoolArray
    steer_acceleration_exceeded: BoolArray
    drive_torque_exceeded: BoolArray
    steer_torque_exceeded: BoolArray
    ok: BoolArray

    NAMES: ClassVar[tuple[str, ...]] = (
        'unreachable', 'ill_conditioned', 'lift_off', 'friction_exceeded', 'speed_exceeded',
        'acceleration_exceeded', 'steer_rate_exceeded', 'steer_acceleration_exceeded',
        'drive_torque_exceeded', 'steer_torque_exceeded',
    )

    def violated(self) -> list[str]:
        """Names of the flags set anywhere in the batch, in the order of :attr:`NAMES`."""
        return [name for name in self.NAMES if bool(np.any(getattr(self, name)))]

    def counts(self) -> dict[str, int]:
        """Number of samples (not legs) at which each flag is set."""
        out = {}
        for name in self.NAMES:
            value = np.asarray(getattr(self, name))
            if value.ndim and value.shape[-1] == 3 and value.ndim == np.ndim(self.ok) + 1:
                value = np.any(value, axis=-1)
            out[name] = int(np.count_nonzero(value))
        return out


@dataclass(frozen=True, eq=False)
class ChainResult:
    """Output of the chain for batch shape S (``(N,)`` for a trajectory, ``()`` for a step).

    Attributes
    ----------
    t : ndarray, shape S
        Sample times [s].
    ik : agvpm_kinematics.PlatformIK
        Platform IK: ``b``, ``b_dot``, ``b_ddot`` (and ``b_dddot``) (S..., 3, 3) world, leg
        angles and frames.
    forces : LegForces
        Leg forces on AGVs and platform, revolute moments, normal force, required friction
        ``mu``, condition number.
    motion : agvpm_agv.AgvMotion
        Wheel steer angle (REP 103), steer rate and acceleration, drive rate and
        acceleration, shape S + (3,).
    torques : agvpm_agv.AgvTorques
        ``drive_torque`` (tau_theta) and ``steer_torque`` (tau_psi) [N m], S + (3,).
    flags : ChainFlags
        Workspace and limit flags.
    """

    t: FloatArray
    ik: PlatformIK
    forces: LegForces
    motion: AgvMotion
    torques: AgvTorques
    flags: ChainFlags

    @property
    def b(self) -> FloatArray:
        """AGV reference points, world, (S..., 3, 3) [m]."""
        return self.ik.b

    @property
    def mu(self) -> FloatArray:
        """Required friction per AGV, (S..., 3) [-]."""
        return self.forces.mu

    @property
    def ok(self) -> BoolArray:
        """No workspace or limit flag set, shape S."""
        return self.flags.ok


class TrajectoryLike(Protocol):
    """What the chain reads of ``agvpm_kinematics.Trajectory`` (world frame, SI)."""

    @property
    def t(self) -> FloatArray: ...  # (N,) [s]

    @property
    def q(self) -> FloatArray: ...  # (N, 3)

    @property
    def R(self) -> FloatArray: ...  # noqa: N802 -- (N, 3, 3), the paper's symbol

    @property
    def q_dot(self) -> FloatArray: ...

    @property
    def omega(self) -> FloatArray: ...

    @property
    def q_ddot(self) -> FloatArray: ...

    @property
    def omega_dot(self) -> FloatArray: ...

    @property
    def q_dddot(self) -> FloatArray | None: ...

    @property
    def omega_ddot(self) -> FloatArray | None: ...


def _flags(config: ChainConfig, ik: PlatformIK, forces: LegForces, motion: AgvMotion,
           torques: AgvTorques) -> ChainFlags:
    lim = config.agv_limits
    r = config.agv.wheel_radius
    b_dot = ik.b_dot
    assert b_dot is not None
    if np.ndim(forces.condition) == 0:
        return _flags_single(config, ik, forces, motion, torques)
    speed2 = b_dot[..., 0] * b_dot[..., 0] + b_dot[..., 1] * b_dot[..., 1]
    per_leg = {
        'unreachable': ~np.asarray(ik.reachable),
        'lift_off': forces.lift_off,
        'friction_exceeded': forces.friction_exceeded,
        'speed_exceeded': speed2 > lim.max_speed * lim.max_speed,
        'acceleration_exceeded': np.abs(motion.drive_acceleration) > lim.max_acceleration / r,
        'steer_rate_exceeded': np.abs(motion.steer_rate) > lim.max_steer_rate,
        'steer_acceleration_exceeded':
            np.abs(motion.steer_acceleration) > lim.max_steer_acceleration,
        'drive_torque_exceeded': np.abs(torques.drive_torque) > lim.max_drive_torque,
        'steer_torque_exceeded': np.abs(torques.steer_torque) > lim.max_steer_torque,
    }
    bad = ~(np.isfinite(torques.drive_torque) & np.isfinite(torques.steer_torque)
            & np.isfinite(motion.steer_angle))
    for value in per_leg.values():
        bad |= value
    ok = ~np.any(bad, axis=-1) & ~forces.ill_conditioned & forces.valid
    return ChainFlags(ill_conditioned=forces.ill_conditioned, ok=ok, **per_leg)


def _flags_single(config: ChainConfig, ik: PlatformIK, forces: LegForces, motion: AgvMotion,
                  torques: AgvTorques) -> ChainFlags:
    """:func:`_flags` for one sample, on Python floats (numpy's per-call cost dominates)."""
    lim = config.agv_limits
    assert ik.b_dot is not None
    max_speed2 = lim.max_speed * lim.max_speed
    max_acc = lim.max_acceleration / config.agv.wheel_radius
    max_rate, max_steer_acc = lim.max_steer_rate, lim.max_steer_acceleration
    max_drive, max_steer = lim.max_drive_torque, lim.max_steer_torque
    drive, steer = torques.drive_torque.tolist(), torques.steer_torque.tolist()
    heading = motion.steer_angle.tolist()
    # per-leg flags in the order of ChainFlags.NAMES without ill_conditioned, then ok
    values = [not v for v in ik.reachable.tolist()]
    values += forces.lift_off.tolist()
    values += forces.friction_exceeded.tolist()
    values += [v[0] * v[0] + v[1] * v[1] > max_speed2 for v in ik.b_dot.tolist()]
    values += [abs(v) > max_acc for v in motion.drive_acceleration.tolist()]
    values += [abs(v) > max_rate for v in motion.steer_rate.tolist()]
    values += [abs(v) > max_steer_acc for v in motion.steer_acceleration.tolist()]
    values += [abs(v) > max_drive for v in drive]
    values += [abs(v) > max_steer for v in steer]
    finite = all(map(math.isfinite, drive + steer + heading))
    ok = (finite and not any(values) and not bool(forces.ill_conditioned)
          and bool(forces.valid))
    values.append(ok)
    out = np.array(values, dtype=bool)
    return ChainFlags(unreachable=out[0:3], ill_conditioned=forces.ill_conditioned,
                      lift_off=out[3:6], friction_exceeded=out[6:9], speed_exceeded=out[9:12],
                      acceleration_exceeded=out[12:15], steer_rate_exceeded=out[15:18],
                      steer_acceleration_exceeded=out[18:21],
                      drive_torque_exceeded=out[21:24], steer_torque_exceeded=out[24:27],
                      ok=out[27, ...])


def _rates(traj: TrajectoryLike) -> tuple[FloatArray | None, FloatArray | None]:
    q_dddot = getattr(traj, 'q_dddot', None)
    omega_ddot = getattr(traj, 'omega_ddot', None)
    if q_dddot is None and omega_ddot is None:
        return None, None
    q = np.asarray(traj.q)
    return (np.zeros_like(q) if q_dddot is None else np.asarray(q_dddot),
            np.zeros_like(q) if omega_ddot is None else np.asarray(omega_ddot))


def solve_trajectory(
    config: ChainConfig,
    traj: TrajectoryLike,
    initial_heading: ArrayLike | None = None,
) -> ChainResult:
    """Run the chain along a whole trajectory at once (vectorised, no loop over samples).

    Parameters
    ----------
    config : ChainConfig
        Mechanism, platform, AGV parameters and limits.
    traj : agvpm_kinematics.Trajectory
        ``t`` (N,) [s]; ``q``, ``q_dot``, ``q_ddot`` (N, 3) world [m, m/s, m/s^2]; ``R``
        (N, 3, 3) platform_to_world; ``omega``, ``omega_dot`` (N, 3) world [rad/s, rad/s^2];
        optionally ``q_dddot``, ``omega_ddot`` (N, 3) [m/s^3, rad/s^3]. With the jerks the
        steer acceleration is exact; without them it is the backward difference of paper
        eq 24 with the sample interval of ``t`` (which must then be uniform).
    initial_heading : array_like, shape (3,) or scalar, optional
        Wheel headings before the first sample (REP 103) [rad]; default: the heading of each
        AGV's first motion (``agvpm_agv.agv_ik`` looks ahead).

    Returns
    -------
    ChainResult
        Batch shape (N,).
    """
    mech = config.mechanism
    t = np.asarray(traj.t, dtype=np.float64)
    q_dddot, omega_ddot = _rates(traj)
    ik = platform_ik(mech, traj.q, traj.R, traj.q_dot, traj.omega, traj.q_ddot, traj.omega_dot,
                     q_dddot, omega_ddot)
    forces = platform_inverse_dynamics(mech, config.platform, ik, traj.R, traj.omega,
                                       traj.omega_dot, traj.q_ddot, config.limits)
    dt = None
    if ik.b_dddot is None and t.size > 1:
        steps = np.diff(t)
        dt = float(steps[0])
        if not np.allclose(steps, dt, rtol=1e-9, atol=0.0):
            raise ValueError('eq 24 needs uniformly sampled t when the trajectory has no jerk')
    assert ik.b_dot is not None and ik.b_ddot is not None
    motion = agv_ik(config.agv, ik.b_dot, ik.b_ddot, ik.b_dddot, dt=dt,
                    initial_heading=initial_heading, time_axis=True)
    torques = agv_inverse_dynamics(config.agv, motion, ik.b_ddot, forces.force_on_agv)
    return ChainResult(t=t, ik=ik, forces=forces, motion=motion, torques=torques,
                       flags=_flags(config, ik, forces, motion, torques))


@dataclass(frozen=True, eq=False)
class ChainState:
    """Snapshot of the streaming state of a :class:`ChainStepper` (:meth:`ChainStepper.state`).

    Immutable: it shares no mutable data with the stepper and stays valid while the stepper
    goes on; it may be restored any number of times.

    Attributes
    ----------
    t_prev : float or None
        Time of the last step [s]; None before the first step (or after a reset).
    steer : agvpm_agv.SteerState
        The AGV steer state (held headings, branches, previous steer rates).
    """

    t_prev: float | None
    steer: SteerState


class ChainStepper:
    """Streaming chain for the controller: one sample per :meth:`step`.

    Keeps the AGV steer state (held heading, its branch, the previous steer rate for eq 24)
    and the time of the last step between calls. Fed the samples of a trajectory one by one
    it returns what :func:`solve_trajectory` returns for them, given the same
    ``initial_heading`` (``solve_trajectory`` without one looks ahead to each AGV's first
    motion, which a stepper cannot; seed it with ``agvpm_agv.first_motion_heading`` to
    compare).

    To try a sample and take it back (e.g. when a check of the result refuses it), take a
    snapshot with :meth:`state` before :meth:`step` and :meth:`restore` it afterwards; both
    cost well under a microsecond (nothing is copied)::

        saved = stepper.state()
        result = stepper.step(t, q, R, q_dot, omega, q_ddot, omega_dot)
        if not acceptable(result):
            stepper.restore(saved)  # as if the step had never been made

    Parameters
    ----------
    config : ChainConfig
        Mechanism, platform, AGV parameters and limits.
    initial_heading : array_like, shape (3,) or scalar, optional
        Current wheel headings (REP 103) [rad], e.g. read from the AGVs. Omitted: unknown
        until each AGV first moves.
    compiled : bool
        Run each step as three calls of compiled code (numba, ``_chain_compiled``) instead
        of the component code on Python floats: the same components compiled, the same
        results bit for bit (a NaN may differ in sign), about twice as fast: median
        ~45-68 us per step against ~95-157 us (``bench/bench_chain.py``). Costs the
        import of numba (~0.5 s, ~110 MiB of memory) and, in a fresh or edited checkout,
        the first compile (~20-40 s; cached afterwards, see
        :func:`agvpm_kinematics.compiled.cache_dir`), both in this constructor; so a
        process that must answer at once after start-up either warms the cache beforehand
        (``make setup`` does) or stays on the float path. ValueError if numba is not
        available (see :func:`agvpm_kinematics.compiled.available`).
    """

    def __init__(self, config: ChainConfig, initial_heading: ArrayLike | None = None,
                 compiled: bool = False) -> None:
        self.config = config
        self._tracker = SteerTracker(config.agv, initial_heading)
        self._t_prev: float | None = None
        self._kernels: Any = None
        if compiled:
            if not _compiled.available():
                raise ValueError('compiled=True needs numba (and AGVPM_JIT != 0)')
            from agvpm_dynamics import _chain_compiled
            self._kernels = _chain_compiled
            self._compiled_constants = _compiled_constants(config)
            if not _chain_compiled.warm:
                self._warm_up()
                _chain_compiled.warm = True

    @property
    def compiled(self) -> bool:
        """Whether steps run compiled."""
        return self._kernels is not None

    def copy(self) -> ChainStepper:
        """An independent stepper in this one's state, sharing its config and path: what
        ``ChainStepper(config, compiled=...)`` plus :meth:`restore` of :meth:`state` gives,
        without the constructor's checks (a few microseconds)."""
        other = object.__new__(ChainStepper)
        other.__dict__.update(self.__dict__)
        other._tracker = SteerTracker(self.config.agv)
        other.restore(self.state())
        return other

    def _warm_up(self) -> None:
        """Compile (or load from the cache) every signature a step can use (with and
        without jerk, with and without an interval; once per process), then return to the
        state before."""
        saved = self.state()
        zero = np.zeros(3)
        for jerk in (False, True):
            self.reset()
            extra = (zero, zero) if jerk else ()
            self.step(0.0, [0.0, 0.0, 0.1], np.eye(3), zero, zero, zero, zero, *extra)
            self.step(0.01, [0.0, 0.0, 0.1], np.eye(3), zero, zero, zero, zero, *extra)
        self.restore(saved)

    def reset(self, initial_heading: ArrayLike | None = None) -> None:
        """Forget the steer history; optionally set the current wheel headings [rad]."""
        self._tracker.reset(initial_heading)
        self._t_prev = None

    @property
    def heading(self) -> FloatArray | None:
        """Current wheel headings (REP 103), shape (3,) [rad]; None before any heading."""
        return self._tracker.heading

    def state(self) -> ChainState:
        """Snapshot of the streaming state (steer history and last step time).

        Returns
        -------
        ChainState
            Immutable; :meth:`restore` puts this stepper (or another one with the same
            config) back into exactly this state.
        """
        return ChainState(self._t_prev, self._tracker.state())

    def restore(self, state: ChainState) -> None:
        """Return to a state taken by :meth:`state`: the next :meth:`step` gives what it
        would have given right after the snapshot.

        Parameters
        ----------
        state : ChainState
            A snapshot of this stepper, or of one with the same config.
        """
        if not isinstance(state, ChainState):
            raise TypeError(f'expected a ChainState, got {type(state).__name__}')
        self._tracker.restore(state.steer)
        self._t_prev = state.t_prev

    def step(
        self,
        t: float,
        q: ArrayLike,
        R: ArrayLike,
        q_dot: ArrayLike,
        omega: ArrayLike,
        q_ddot: ArrayLike,
        omega_dot: ArrayLike,
        q_dddot: ArrayLike | None = None,
        omega_ddot: ArrayLike | None = None,
    ) -> ChainResult:
        """Run the chain for one sample.

        Parameters
        ----------
        t : float
            Sample time [s]; the interval to the previous step feeds eq 24 when no jerk is
            given.
        q, q_dot, q_ddot : array_like, shape (3,)
            Platform mass centre position, velocity, acceleration, world [m, m/s, m/s^2].
        R : array_like, shape (3, 3)
            ``platform_to_world`` rotation.
        omega, omega_dot : array_like, shape (3,)
            Platform angular velocity and acceleration, world [rad/s, rad/s^2].
        q_dddot, omega_ddot : array_like, shape (3,), optional
            Jerks, world [m/s^3, rad/s^3]; given, the steer acceleration is exact (a missing
            partner of a given one is taken as zero).

        Returns
        -------
        ChainResult
            Batch shape ().

        Notes
        -----
        Runs the single-sample code of ``platform_ik`` and
        :func:`~agvpm_dynamics.platform.platform_inverse_dynamics` on Python floats and
        hands the leg geometry from one to the other without going through arrays; the
        results are those of the two public functions.
        """
        t = float(t)
        dt = None if self._t_prev is None else t - self._t_prev
        if dt is not None and not dt > 0.0:
            raise ValueError(f'step times must increase, got {self._t_prev} then {t}')
        config = self.config
        mech = config.mechanism
        ball_top = mech.layout == 'ball_top'
        rates = [_floats3(name, value) for name, value in
                 (('q_dot', q_dot), ('omega', omega), ('q_ddot', q_ddot),
                  ('omega_dot', omega_dot))]
        jerk = q_dddot is not None or omega_ddot is not None
        if jerk:
            rates += (_floats3('q_dddot', q_dddot), _floats3('omega_ddot', omega_ddot))
        R_arr = np.asarray(R, dtype=np.float64)
        if R_arr.shape != (3, 3):
            raise ValueError(f'R: expected shape (3, 3), got {R_arr.shape}')
        R_f = R_arr.ravel().tolist()
        if self._kernels is not None:
            return self._step_compiled(t, dt, _floats3('q', q), R_f, rates, jerk)
        # platform_ik and platform_inverse_dynamics of one sample, sharing their floats
        legs = _ik_single_legs(mech, ball_top, _floats3('q', q), R_f, rates, _IK_TOL2)
        ik = _ik_pack_single(legs, ball_top, (), 3 if jerk else 2)
        forces = _forces_single(ball_top, _forces_constants(mech, config.platform),
                                config.limits, [res[_P] for res in legs],
                                [res[_R] for res in legs], [res[_X] for res in legs],
                                [res[_Y] for res in legs], R_f, rates[1], rates[3], rates[2])
        assert ik.b_dot is not None and ik.b_ddot is not None
        motion = self._tracker.update(ik.b_dot, ik.b_ddot, ik.b_dddot, dt=dt)
        self._t_prev = t
        # agv_inverse_dynamics of one sample, without re-checking what the chain made
        torques = _agv_torques_floats(motion.steer_angle, motion.drive_acceleration,
                                      motion.steer_acceleration, ik.b_ddot,
                                      forces.force_on_agv, *_agv_coefficients(config.agv))
        return ChainResult(t=np.array(t), ik=ik, forces=forces, motion=motion,
                           torques=torques,
                           flags=_flags_single(config, ik, forces, motion, torques))

    def _step_compiled(self, t: float, dt: float | None, q: list[float], R: list[float],
                       rates: list[list[float]], jerk: bool) -> ChainResult:
        """:meth:`step` in three compiled calls; numpy takes the angles in between, on
        arrays laid out as on the float path (same numpy loops, same results)."""
        kern = self._kernels
        (ball_top, has_height, legs, l2, mass, gravity, inertia, max_mu, max_condition,
         k, agv_c, lims) = self._compiled_constants
        rates6 = tuple(tuple(v) for v in rates) + (() if jerk else (_ZERO3, _ZERO3))
        vec, sca, reach, out, pflags = kern.platform_step(
            ball_top, has_height, legs, tuple(q), tuple(R), rates6, _IK_TOL2, l2, mass,
            gravity, inertia, max_mu, max_condition)
        ik = _ik_pack_arrays(vec.reshape(10, 3, 3), sca.reshape(6, 3), reach, ball_top,
                             3 if jerk else 2)
        forces = _pack_forces(out, pflags, ball_top)
        tracker = self._tracker
        state = tracker._state
        if state is None:
            state = _agv_initial_state(tracker._initial, (3,))
        _agv_check_dt(jerk, dt, 1, state.prev_rate)
        b_dot = ik.b_dot
        assert b_dot is not None
        raw = np.arctan2(b_dot[:, 1], b_dot[:, 0])
        mf, mb, ref, branch = kern.agv_steer(
            vec, jerk, dt is not None, 0.0 if dt is None else dt, raw, tuple(state.ref),
            tuple(state.branch), tuple(state.prev_rate), k.period, k.lo2, k.hi2, k.hold)
        angle = mf[0]
        tau, fl = kern.agv_finish(vec, out, pflags, reach, mf, mb, np.cos(angle),
                                  np.sin(angle), branch, k.radius, k.reverse, *agv_c, *lims)
        motion = AgvMotion(steer_angle=mf[0], steer_rate=mf[1], steer_acceleration=mf[2],
                           drive_rate=mf[3], drive_acceleration=mf[4], held=mb[0],
                           reversed=mb[1])
        tracker._state = _AgvState(shape=(3,), ref=ref.tolist(), branch=branch.tolist(),
                                   prev_rate=mf[1].tolist())
        self._t_prev = t
        flags = ChainFlags(unreachable=fl[0:3], ill_conditioned=forces.ill_conditioned,
                           lift_off=fl[3:6], friction_exceeded=fl[6:9],
                           speed_exceeded=fl[9:12], acceleration_exceeded=fl[12:15],
                           steer_rate_exceeded=fl[15:18],
                           steer_acceleration_exceeded=fl[18:21],
                           drive_torque_exceeded=fl[21:24], steer_torque_exceeded=fl[24:27],
                           ok=fl[27, ...])
        return ChainResult(t=np.array(t), ik=ik, forces=forces, motion=motion,
                           torques=AgvTorques(drive_torque=tau[0], steer_torque=tau[1]),
                           flags=flags)


_LAST_COMPILED_CONSTANTS: tuple[ChainConfig | None, tuple[Any, ...]] = (None, ())


def _compiled_constants(config: ChainConfig) -> tuple[Any, ...]:
    """What the compiled step reads of the configuration, as plain values; the last
    configuration is remembered (configurations are frozen)."""
    global _LAST_COMPILED_CONSTANTS
    if _LAST_COMPILED_CONSTANTS[0] is config:
        return _LAST_COMPILED_CONSTANTS[1]
    mech = config.mechanism
    l2, mass, gravity, inertia = _forces_constants(mech, config.platform)
    legs = tuple(tuple(0.0 if v is None else float(v) for v in leg)
                 for leg in mech._leg_floats)
    lim = config.agv_limits
    lims = (lim.max_speed * lim.max_speed, lim.max_acceleration / config.agv.wheel_radius,
            lim.max_steer_rate, lim.max_steer_acceleration, lim.max_drive_torque,
            lim.max_steer_torque)
    out = (mech.layout == 'ball_top', bool(mech._has_height), legs, l2, mass, gravity,
           inertia, float(config.limits.max_mu), float(config.limits.max_condition),
           _agv_constants(config.agv), _agv_coefficients(config.agv), lims)
    _LAST_COMPILED_CONSTANTS = (config, out)
    return out
