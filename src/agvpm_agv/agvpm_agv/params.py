"""Parameters of the synchro-drive AGV: geometry, inertia and actuator limits.

Two frozen dataclasses are the single source of truth for every AGV fact used by the
kinematics, dynamics, simulator and driver node:

* :class:`AgvParams` -- wheel and body geometry and inertia, the hold speed and the
  drive-reversal policy of the inverse kinematics (paper section 2.3 and 3.2);
* :class:`AgvLimits` -- speed, acceleration and torque limits of the two motors.

Configuration files
-------------------
:meth:`AgvParams.from_yaml` and :meth:`AgvLimits.from_yaml` read either a plain mapping or
a ROS 2 parameters file (``{'/**': {'ros__parameters': {...}}}`` or one node name in place
of ``/**``). The canonical layout nests the AGV parameters under a mapping ``agv:`` and the
limits under ``agv_limits:``, which ROS 2 declares as the parameters ``agv.wheel_radius``,
``agv_limits.max_speed`` and so on::

    /**:
      ros__parameters:
        agv:
          wheel_radius: 0.02
          wheel_positions: [0.0, 0.03, -0.026, -0.015, 0.026, -0.015]
        agv_limits:
          max_speed: 1.5

The flat dotted keys that ``ros2 param dump`` writes (``agv.wheel_radius: 0.02``) name the
same ROS parameters and are accepted too. Keys that are not fields raise ``ValueError``
(typos must not silently fall back to defaults). Because ROS parameters cannot hold nested
lists, ``wheel_positions`` may be given flat (6 values, x0 y0 x1 y1 x2 y2).

The AGV body frame
------------------
The AGV body keeps a fixed orientation (paper section 2.1); its frame is taken parallel to
``world`` with its origin at the AGV reference point b_i (the centre of the lower joint),
so body-frame offsets are world-frame offsets.

PyYAML is imported lazily inside the loaders only.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from os import PathLike
from typing import Any, TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ['AgvLimits', 'AgvParams', 'default_wheel_positions', 'load_ros_parameters']

_T = TypeVar('_T', bound='_ParamsBase')


def default_wheel_positions(radius: float = 0.03) -> NDArray[np.float64]:
    """Three wheels on a circle, at azimuths 90, 210 and 330 deg from the body x axis.

    Parameters
    ----------
    radius : float
        Radius of the circle through the three steering axes [m].

    Returns
    -------
    ndarray, shape (3, 2)
        Wheel steering-axis positions (x, y) in the AGV body frame [m].
    """
    azimuth = np.deg2rad([90.0, 210.0, 330.0])
    return radius * np.stack([np.cos(azimuth), np.sin(azimuth)], axis=-1)


def _positive(name: str, value: Any) -> float:
    try:
        out = float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f'{name} must be a number, got {value!r}') from exc
    if not math.isfinite(out) or out <= 0.0:
        raise ValueError(f'{name} must be finite and > 0, got {value!r}')
    return out


class _ParamsBase:
    """Shared loaders for the frozen parameter dataclasses."""

    #: mapping key of this dataclass in a parameters file (``agv`` or ``agv_limits``)
    yaml_key = ''

    @classmethod
    def from_dict(cls: type[_T], values: Mapping[str, Any]) -> _T:
        """Build from a mapping of field names to values; omitted fields take defaults.

        Parameters
        ----------
        values : Mapping[str, Any]
            Field name -> value. Unknown keys raise ``ValueError``.

        Returns
        -------
        Instance of the class, validated.
        """
        fields = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
        unknown = sorted(set(values) - fields)
        if unknown:
            raise ValueError(
                f'unknown {cls.__name__} parameter(s) {unknown}; known: {sorted(fields)}'
            )
        return cls(**dict(values))

    @classmethod
    def from_yaml(cls: type[_T], path: str | PathLike[str]) -> _T:
        """Load from a YAML file: plain mapping or ROS 2 parameters file.

        Parameters
        ----------
        path : str or PathLike
            YAML file. The values are read from the nested mapping ``<yaml_key>:`` (``agv``
            for :class:`AgvParams`, ``agv_limits`` for :class:`AgvLimits`) or from the flat
            keys ``<yaml_key>.<field>``; a file with neither yields the defaults. Inside a
            ROS 2 parameters file the mapping under ``ros__parameters`` is used.

        Returns
        -------
        Instance of the class, validated.
        """
        return cls.from_dict(_select(load_ros_parameters(path), cls.yaml_key))


def load_ros_parameters(path: str | PathLike[str]) -> dict[str, Any]:
    """Read a YAML file and unwrap a ROS 2 parameters file if it is one.

    Parameters
    ----------
    path : str or PathLike
        YAML file holding a mapping, or ``{node: {'ros__parameters': {...}}}`` with exactly
        one node entry (``/**`` or a node name).

    Returns
    -------
    dict
        The parameter mapping (the ``ros__parameters`` content for a ROS file).
    """
    import yaml  # lazy: only the loaders need PyYAML

    with open(path, encoding='utf-8') as stream:
        data = yaml.safe_load(stream)
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ValueError(f'{path}: expected a mapping at the top level, got {type(data)}')
    ros_nodes = [v for v in data.values() if isinstance(v, dict) and 'ros__parameters' in v]
    if ros_nodes:
        if len(ros_nodes) != 1 or len(data) != 1:
            raise ValueError(
                f'{path}: a ROS parameters file must hold exactly one node entry '
                f'(e.g. /**), found {sorted(data)}'
            )
        params = ros_nodes[0]['ros__parameters']
        return dict(params) if params else {}
    return data


def _select(params: Mapping[str, Any], key: str) -> dict[str, Any]:
    nested = params.get(key)
    if nested is not None and not isinstance(nested, dict):
        raise ValueError(f"'{key}' must be a mapping of parameters, got {nested!r}")
    out: dict[str, Any] = dict(nested or {})
    prefix = key + '.'
    for name, value in params.items():
        if isinstance(name, str) and name.startswith(prefix):
            field = name[len(prefix):]
            if field in out:
                raise ValueError(f"parameter '{name}' given both nested and flat")
            out[field] = value
    return out


@dataclasses.dataclass(frozen=True, eq=False)
class AgvParams(_ParamsBase):
    """Geometry and inertia of one synchro-drive AGV (paper sections 2.3 and 3.2).

    Three identical wheels are driven by one drive motor (angle theta) and steered together
    by one steer motor (steer angle, REP 103) about vertical axes through the wheel centres;
    the body keeps a fixed orientation. All AGVs of the mechanism share one instance.

    Parameters
    ----------
    wheel_radius : float
        r_wheel, wheel radius [m]. Default 0.02.
    wheel_mass : float
        Mass of one wheel (with whatever steers with it) [kg]. Default 0.05.
    wheel_inertia_axial : float or None
        Moment of inertia of one wheel about its spin axle [kg m^2]. ``None`` (default):
        thin uniform disc, ``wheel_mass * wheel_radius**2 / 2``.
    wheel_inertia_diametral : float or None
        Moment of inertia of one wheel about a diameter, here its vertical steering axis
        through the wheel centre [kg m^2]. ``None`` (default): thin uniform disc,
        ``wheel_mass * wheel_radius**2 / 4``.
    body_mass : float
        Mass of the AGV body (everything that translates but does not spin or steer,
        including the lower leg joint) [kg]. Default 1.0.
    wheel_positions : array_like, shape (3, 2) or (6,), or None
        Steering-axis positions (x, y) of the three wheels in the AGV body frame (parallel
        to world, origin at b_i) [m]. ``None`` (default): on a circle of radius
        ``footprint_radius - wheel_radius`` at 90, 210 and 330 deg
        (:func:`default_wheel_positions`). Each wheel, steered, sweeps a disc of radius
        ``wheel_radius`` about its position, which must lie inside the footprint. With a
        fixed body orientation the positions do not enter the kinematics or dynamics;
        they describe the support polygon.
    footprint_radius : float
        Radius of the circle about b_i enclosing the AGV body and its steered wheels, for
        clearance checks [m]. Default 0.05.
    hold_speed : float
        Below this speed |b_dot| the inverse kinematics holds the wheel heading instead of
        following the (ill-defined) direction of motion [m/s]. Default 1e-3.
    reverse_drive : bool
        True (default): when the motion direction turns by more than 90 deg (for instance
        after a stop) reverse the drive instead of steering the wheels round; the wheel
        heading is then continuous modulo pi and ``drive_rate`` is signed. False: the
        paper's convention, wheels point along the motion, ``drive_rate`` >= 0.

    Notes
    -----
    Instances are immutable. Fields keep what was given (``None`` where a value is derived),
    so that a parameter set round-trips through ROS parameters and a changed
    ``wheel_mass`` still changes the derived inertias; the values in use are the
    properties ``axial_inertia``, ``diametral_inertia``, ``wheel_xy`` and ``total_mass``.
    Equality compares the fields.
    """

    yaml_key = 'agv'

    wheel_radius: float = 0.02
    wheel_mass: float = 0.05
    wheel_inertia_axial: float | None = None
    wheel_inertia_diametral: float | None = None
    body_mass: float = 1.0
    wheel_positions: ArrayLike | None = None
    footprint_radius: float = 0.05
    hold_speed: float = 1e-3
    reverse_drive: bool = True

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        radius = _positive('wheel_radius', self.wheel_radius)
        set_(self, 'wheel_radius', radius)
        set_(self, 'wheel_mass', _positive('wheel_mass', self.wheel_mass))
        for name in ('wheel_inertia_axial', 'wheel_inertia_diametral'):
            value = getattr(self, name)
            set_(self, name, None if value is None else _positive(name, value))
        set_(self, 'body_mass', _positive('body_mass', self.body_mass))
        footprint = _positive('footprint_radius', self.footprint_radius)
        set_(self, 'footprint_radius', footprint)
        set_(self, 'hold_speed', _positive('hold_speed', self.hold_speed))
        if not isinstance(self.reverse_drive, (bool, np.bool_)):
            raise ValueError(f'reverse_drive must be a bool, got {self.reverse_drive!r}')
        set_(self, 'reverse_drive', bool(self.reverse_drive))

        if self.wheel_positions is None:
            if footprint <= radius:
                raise ValueError(
                    f'footprint_radius {footprint:.4g} m must exceed wheel_radius '
                    f'{radius:.4g} m'
                )
            positions = default_wheel_positions(footprint - radius)
        else:
            positions = np.array(self.wheel_positions, dtype=np.float64)
            if positions.shape == (6,):
                positions = positions.reshape(3, 2)
            if positions.shape != (3, 2):
                raise ValueError(
                    f'wheel_positions must have shape (3, 2) or (6,), got {positions.shape}'
                )
            if not np.all(np.isfinite(positions)):
                raise ValueError('wheel_positions must be finite')
            set_(self, 'wheel_positions', positions)
        reach = np.hypot(positions[:, 0], positions[:, 1]) + radius
        if np.any(reach > footprint * (1.0 + 1e-12)):
            raise ValueError(
                f'steered wheels reach {reach.max():.4g} m from b_i (wheel_positions plus '
                f'wheel_radius), outside footprint_radius {footprint:.4g} m'
            )
        positions.setflags(write=False)
        set_(self, '_wheel_xy', positions)

    @property
    def axial_inertia(self) -> float:
        """I_a, one wheel about its axle [kg m^2]: as given, or m r^2 / 2 (thin disc)."""
        if self.wheel_inertia_axial is not None:
            return float(self.wheel_inertia_axial)
        return 0.5 * float(self.wheel_mass) * float(self.wheel_radius) ** 2

    @property
    def diametral_inertia(self) -> float:
        """I_d, one wheel about its steering axis [kg m^2]: as given, or m r^2 / 4."""
        if self.wheel_inertia_diametral is not None:
            return float(self.wheel_inertia_diametral)
        return 0.25 * float(self.wheel_mass) * float(self.wheel_radius) ** 2

    @property
    def wheel_xy(self) -> NDArray[np.float64]:
        """Wheel steering-axis positions, AGV body frame, shape (3, 2) [m] (read-only):
        ``wheel_positions`` as given, or the default layout."""
        xy: NDArray[np.float64] = self.__dict__['_wheel_xy']
        return xy

    @property
    def total_mass(self) -> float:
        """Body plus three wheels [kg]."""
        return float(self.body_mass) + 3.0 * float(self.wheel_mass)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, AgvParams):
            return NotImplemented
        return all(
            np.array_equal(getattr(self, f.name), getattr(other, f.name))
            for f in dataclasses.fields(self)
        )

    __hash__ = None  # type: ignore[assignment]


@dataclasses.dataclass(frozen=True)
class AgvLimits(_ParamsBase):
    """Actuator limits of one synchro-drive AGV, sized for the 0.02 m wheel base.

    Parameters
    ----------
    max_speed : float
        Largest AGV speed |b_dot| [m/s]; drive rate limit ``max_speed / wheel_radius``.
        Default 1.5 (75 rad/s at the wheel).
    max_acceleration : float
        Largest rolling acceleration along the wheel heading [m/s^2]; drive acceleration
        limit ``max_acceleration / wheel_radius``. Default 5.0.
    max_steer_rate : float
        Largest steer rate |d steer_angle / dt| [rad/s]. Default 10.0.
    max_steer_acceleration : float
        Largest steer acceleration [rad/s^2]. Default 100.0.
    max_drive_torque : float
        Largest drive torque tau_theta, referred to the wheel axle (motor torque times gear
        ratio) [N m]. Default 0.5: accelerating the default AGV at 5 m/s^2 takes about
        0.12 N m and holding it against a 2.5 N horizontal leg force 0.05 N m.
    max_steer_torque : float
        Largest steer torque tau_psi, referred to the steering axes [N m]. Default 0.05
        (the inertial steer torque at 100 rad/s^2 is 1.5e-3 N m; the margin is for the
        tyre scrub torque, which the model leaves out).
    """

    yaml_key = 'agv_limits'

    max_speed: float = 1.5
    max_acceleration: float = 5.0
    max_steer_rate: float = 10.0
    max_steer_acceleration: float = 100.0
    max_drive_torque: float = 0.5
    max_steer_torque: float = 0.05

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            object.__setattr__(
                self, field.name, _positive(field.name, getattr(self, field.name))
            )
