"""Mechanism geometry: the one source of truth for leg lengths, attachments and leg planes.

Angle and frame conventions
---------------------------

=====================  ==========================  =========================================
quantity               frame                       convention
=====================  ==========================  =========================================
attachment azimuth     platform (k)                ``phi_i`` from ``k1`` toward ``k2`` (CCW
``phi_i``                                          about ``k3``); default 90, 210, 330 deg
leg plane angle        world (ball_top) /          ``alpha_i`` from ``n2`` toward ``n1``
``alpha_i``            platform (ball_bottom)      (clockwise seen from above, paper 2.1),
                                                   resp. ``alpha_i^p`` from ``k2`` toward
                                                   ``k1`` (paper 2.2, Fig. 4)
default ``alpha_i``    as above                    radial, leaning outward:
                                                   ``atan2(-cos(phi_i), -sin(phi_i))``
leg plane direction    as above                    ``d_i = (sin a, cos a, 0)``: horizontal
``d_i``                                            direction from the AGV toward the
                                                   platform (paper eq. 2)
revolute joint axis    as above                    ``x_i = (cos a, -sin a, 0)``; ``(x_i, d_i,
``x_i``                                            u)`` is right-handed, ``u = (0, 0, 1)``
leg angle ``gamma_i``  leg plane                   rotation of the leg about ``+x_i`` from
                                                   ``d_i``: ``r_i = l_i (cos g d_i + sin g u)``;
                                                   ``beta_i`` (ball_top, eq. 4) or ``zeta_i``
                                                   (ball_bottom)
=====================  ==========================  =========================================

``ball_top`` (paper 2.1): ball joints at the platform, revolute joints on the AGVs, so the leg
planes keep a fixed orientation in the world frame. ``ball_bottom`` (paper 2.2): ball joints on
the AGVs, revolute joints at the platform, so the leg planes are fixed in the platform frame and
``d_i``, ``x_i`` and ``u`` are rotated by ``R`` (``u`` becomes ``k3``).

The paper prints ``x_leg = (cos a, sin a, 0)`` (eq. 7), which is not perpendicular to its own
leg plane of eq. 2; ``(cos a, -sin a, 0)`` is used here.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ['Mechanism', 'LAYOUTS', 'radial_leg_plane_angle']

LAYOUTS = ('ball_top', 'ball_bottom')

_DEFAULT_LEG_LENGTH = 0.2
_DEFAULT_ATTACH_RADIUS = 0.06
_DEFAULT_ATTACH_AZIMUTH_DEG = (90.0, 210.0, 330.0)
_DEFAULT_ATTACH_HEIGHT = 0.0

_DICT_KEYS = frozenset({
    'layout', 'leg_length', 'attach_radius', 'attach_azimuth_deg', 'attach_height',
    'leg_plane_angle_deg', 'attach_platform',
})


def radial_leg_plane_angle(attach_azimuth: ArrayLike) -> NDArray[np.float64]:
    """Leg plane angle that makes each leg plane radial, leaning outward.

    Parameters
    ----------
    attach_azimuth : array_like, shape (...)
        Attachment azimuth ``phi_i`` in the platform frame, from ``k1`` toward ``k2`` [rad].

    Returns
    -------
    ndarray, shape (...)
        ``alpha_i = atan2(-cos(phi_i), -sin(phi_i))`` [rad], measured from ``n2`` (``k2``)
        toward ``n1`` (``k1``), so that ``d_i = (sin a, cos a, 0)`` points from the AGV toward
        the platform centre and the AGV sits outside the attachment circle.
    """
    phi = np.asarray(attach_azimuth, dtype=np.float64)
    return np.arctan2(-np.cos(phi), -np.sin(phi))


def _per_leg(value: Any, name: str) -> NDArray[np.float64]:
    """Scalar or length-3 sequence -> float array of shape (3,)."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f'{name}: expected a number or a list of 3 numbers, got {value!r}') \
            from exc
    if arr.ndim == 0:
        arr = np.full(3, float(arr))
    if arr.shape != (3,):
        raise ValueError(f'{name}: expected a number or a list of 3 numbers, got shape '
                         f'{arr.shape}')
    return arr


def _frozen(arr: NDArray[np.float64]) -> NDArray[np.float64]:
    arr = np.array(arr, dtype=np.float64, copy=True)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class Mechanism:
    """Geometry of the three-legged platform (paper section 2, Figs. 2-4).

    See the module docstring for the table of angle and frame conventions.

    Parameters
    ----------
    layout : {'ball_top', 'ball_bottom'}
        ``'ball_top'``: ball joints at the platform, revolute joints at the AGVs (paper 2.1).
        ``'ball_bottom'``: ball joints on the AGVs, revolute joints at the platform (2.2).
    leg_length : array_like, shape (3,)
        Leg lengths ``l_i`` between the joint centres [m]; strictly positive.
    attach_platform : array_like, shape (3, 3)
        Upper joint centres ``p^i`` (rows), platform frame k, relative to the platform mass
        centre [m].
    leg_plane_angle : array_like, shape (3,)
        ``alpha_i`` (ball_top: world frame, from ``n2`` toward ``n1``) or ``alpha_i^p``
        (ball_bottom: platform frame, from ``k2`` toward ``k1``) [rad].

    Notes
    -----
    Arrays are stored as read-only float64 copies. Instances compare equal when the layout
    and all arrays are exactly equal.
    """

    layout: str
    leg_length: NDArray[np.float64]
    attach_platform: NDArray[np.float64]
    leg_plane_angle: NDArray[np.float64]
    # Derived per-leg constants, cached for the IK (not part of equality or the repr).
    _sin_alpha: NDArray[np.float64] = field(init=False, repr=False)
    _cos_alpha: NDArray[np.float64] = field(init=False, repr=False)
    # Per leg (l, 1/l, p_x, p_y, p_z, sin a, cos a) for the IK: as a (3, 7) table and as
    # Python floats with p_z None when all heights are zero (the IK then skips those terms).
    _leg_table: NDArray[np.float64] = field(init=False, repr=False)
    _leg_floats: tuple[tuple[float | None, ...], ...] = field(init=False, repr=False)
    _has_height: bool = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if self.layout not in LAYOUTS:
            raise ValueError(f'layout must be one of {LAYOUTS}, got {self.layout!r}')
        leg_length = _per_leg(self.leg_length, 'leg_length')
        if not np.all(np.isfinite(leg_length)) or np.any(leg_length <= 0.0):
            raise ValueError(f'leg_length must be finite and > 0 [m], got {leg_length}')
        try:
            attach = np.asarray(self.attach_platform, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise ValueError('attach_platform: expected 3 points of 3 coordinates [m]') from exc
        if attach.shape == (9,):
            attach = attach.reshape(3, 3)
        if attach.shape != (3, 3):
            raise ValueError('attach_platform: expected 3 points of 3 coordinates (shape (3, 3) '
                             f'or 9 numbers) [m], got shape {attach.shape}')
        if not np.all(np.isfinite(attach)):
            raise ValueError('attach_platform must be finite')
        if np.linalg.matrix_rank(attach[:, :2] - attach[:, :2].mean(axis=0), tol=1e-9) < 2:
            raise ValueError('attach_platform: the three attachment points are collinear in '
                             'the platform k1-k2 plane (the platform would not be supported)')
        alpha = _per_leg(self.leg_plane_angle, 'leg_plane_angle')
        if not np.all(np.isfinite(alpha)):
            raise ValueError('leg_plane_angle must be finite')
        object.__setattr__(self, 'leg_length', _frozen(leg_length))
        object.__setattr__(self, 'attach_platform', _frozen(attach))
        object.__setattr__(self, 'leg_plane_angle', _frozen(alpha))
        object.__setattr__(self, '_sin_alpha', _frozen(np.sin(alpha)))
        object.__setattr__(self, '_cos_alpha', _frozen(np.cos(alpha)))
        table = np.column_stack([leg_length, 1.0 / leg_length, attach, np.sin(alpha),
                                 np.cos(alpha)])  # (3, 7)
        has_height = bool(np.any(attach[:, 2] != 0.0))
        object.__setattr__(self, '_leg_table', _frozen(table))
        object.__setattr__(self, '_leg_floats', tuple(
            tuple(None if (j == 4 and not has_height) else float(v) for j, v in enumerate(row))
            for row in table))
        object.__setattr__(self, '_has_height', has_height)

    # ------------------------------------------------------------------ constructors
    @classmethod
    def default(cls, layout: str = 'ball_bottom') -> Mechanism:
        """The paper's simulated mechanism (section 4).

        Parameters
        ----------
        layout : {'ball_top', 'ball_bottom'}
            Joint layout; the paper recommends ``'ball_bottom'``.

        Returns
        -------
        Mechanism
            Legs 0.2 m, attachments on a 0.06 m circle at azimuths 90, 210, 330 deg, height 0,
            radial leg planes leaning outward.
        """
        return cls.from_dict({'layout': layout})

    @classmethod
    def from_dict(cls, params: Mapping[str, Any], *, strict: bool = True) -> Mechanism:
        """Build a mechanism from a flat parameter mapping (e.g. ROS parameters).

        Parameters
        ----------
        params : mapping
            Keys (all optional except where noted; defaults are the paper's):

            ``layout``
                ``'ball_top'`` or ``'ball_bottom'`` (default ``'ball_bottom'``).
            ``leg_length``
                Number or 3 numbers [m] (default 0.2).
            ``attach_radius``, ``attach_azimuth_deg``, ``attach_height``
                Attachment points on a circle: radius [m] (number or 3), azimuth from ``k1``
                toward ``k2`` [deg] (3 numbers), height along ``k3`` [m] (number or 3).
                Defaults 0.06, (90, 210, 330), 0.
            ``attach_platform``
                Explicit attachment points, platform frame [m]: 3 points of 3 numbers, or
                9 numbers (ROS parameters cannot be nested). Excludes the three keys above.
            ``leg_plane_angle_deg``
                ``alpha_i`` [deg] (3 numbers); default radial leaning outward, computed from
                the azimuth of each attachment point.
        strict : bool
            Reject unknown keys (catches misspelt parameters). Pass ``False`` when ``params``
            also holds other parameters of a node.

        Returns
        -------
        Mechanism

        Raises
        ------
        ValueError
            On unknown keys (``strict``), conflicting keys or invalid values.
        """
        if not isinstance(params, Mapping):
            raise ValueError(f'mechanism parameters must be a mapping, got {type(params)}')
        unknown = set(params) - _DICT_KEYS
        if strict and unknown:
            raise ValueError(f'unknown mechanism parameter(s) {sorted(unknown)}; expected a '
                             f'subset of {sorted(_DICT_KEYS)}')
        layout = params.get('layout', 'ball_bottom')
        leg_length = _per_leg(params.get('leg_length', _DEFAULT_LEG_LENGTH), 'leg_length')
        circle_keys = {'attach_radius', 'attach_azimuth_deg', 'attach_height'} & set(params)
        if 'attach_platform' in params:
            if circle_keys:
                raise ValueError('give either attach_platform or attach_radius/attach_azimuth_deg/'
                                 f'attach_height, not both ({sorted(circle_keys)})')
            attach = np.asarray(params['attach_platform'], dtype=np.float64)
            if attach.shape == (9,):
                attach = attach.reshape(3, 3)
            if attach.shape != (3, 3):
                raise ValueError('attach_platform: expected 3 points of 3 coordinates or 9 '
                                 f'numbers [m], got shape {attach.shape}')
        else:
            radius = _per_leg(params.get('attach_radius', _DEFAULT_ATTACH_RADIUS),
                              'attach_radius')
            if np.any(radius <= 0.0):
                raise ValueError(f'attach_radius must be > 0 [m], got {radius}')
            azimuth_deg = np.asarray(
                params.get('attach_azimuth_deg', _DEFAULT_ATTACH_AZIMUTH_DEG), dtype=np.float64)
            if azimuth_deg.shape != (3,):
                raise ValueError('attach_azimuth_deg: expected 3 angles [deg], got shape '
                                 f'{azimuth_deg.shape}')
            height = _per_leg(params.get('attach_height', _DEFAULT_ATTACH_HEIGHT),
                              'attach_height')
            phi = np.deg2rad(azimuth_deg)
            attach = np.stack([radius * np.cos(phi), radius * np.sin(phi), height], axis=-1)
        if 'leg_plane_angle_deg' in params:
            alpha_deg = np.asarray(params['leg_plane_angle_deg'], dtype=np.float64)
            if alpha_deg.shape != (3,):
                raise ValueError('leg_plane_angle_deg: expected 3 angles [deg], got shape '
                                 f'{alpha_deg.shape}')
            alpha = np.deg2rad(alpha_deg)
        else:
            alpha = radial_leg_plane_angle(np.arctan2(attach[:, 1], attach[:, 0]))
            if np.any(np.hypot(attach[:, 0], attach[:, 1]) < 1e-9):
                raise ValueError('an attachment point lies on the k3 axis: its radial leg plane '
                                 'is undefined; give leg_plane_angle_deg')
        return cls(layout=layout, leg_length=leg_length, attach_platform=attach,
                   leg_plane_angle=alpha)

    @classmethod
    def from_yaml(cls, path: str | Path, *, node: str | None = None,
                  strict: bool = True) -> Mechanism:
        """Load a mechanism from a YAML file.

        Parameters
        ----------
        path : str or Path
            Either a plain mapping of the keys of :meth:`from_dict`, or a ROS 2 parameter
            file ``{<node or '/**'>: {'ros__parameters': {...}}}``.
        node : str, optional
            Which top-level entry of a ROS parameter file to read. Default: the only entry,
            or ``'/**'`` when there are several.
        strict : bool
            Passed to :meth:`from_dict`.

        Returns
        -------
        Mechanism
        """
        import yaml  # lazily: only the loader needs PyYAML

        with open(path, encoding='utf-8') as stream:
            data = yaml.safe_load(stream)
        if not isinstance(data, Mapping):
            raise ValueError(f'{path}: expected a YAML mapping at the top level')
        ros_entries = {key: value for key, value in data.items()
                       if isinstance(value, Mapping) and 'ros__parameters' in value}
        if ros_entries:
            if node is None:
                if len(ros_entries) == 1:
                    node = next(iter(ros_entries))
                elif '/**' in ros_entries:
                    node = '/**'
                else:
                    raise ValueError(f'{path}: several ROS parameter sections '
                                     f'{sorted(ros_entries)}; choose one with node=')
            if node not in ros_entries:
                raise ValueError(f'{path}: no ROS parameter section {node!r}; found '
                                 f'{sorted(ros_entries)}')
            data = ros_entries[node]['ros__parameters']
            if not isinstance(data, Mapping):
                raise ValueError(f'{path}: ros__parameters of {node!r} is not a mapping')
        elif node is not None:
            raise ValueError(f'{path}: node={node!r} given but the file is not a ROS '
                             'parameter file')
        return cls.from_dict(data, strict=strict)

    def to_dict(self) -> dict[str, Any]:
        """Explicit parameter mapping; ``Mechanism.from_dict(m.to_dict())`` reproduces ``m``
        (leg plane angles up to the rounding of the degree conversion).

        Returns
        -------
        dict
            ``layout``, ``leg_length`` (3 numbers [m]), ``attach_platform`` (9 numbers,
            platform frame [m], row-major by leg) and ``leg_plane_angle_deg`` (3 numbers
            [deg]); plain Python types, suitable for YAML or ROS parameters.
        """
        return {
            'layout': self.layout,
            'leg_length': [float(v) for v in self.leg_length],
            'attach_platform': [float(v) for v in self.attach_platform.ravel()],
            'leg_plane_angle_deg': [math.degrees(float(v)) for v in self.leg_plane_angle],
        }

    # ------------------------------------------------------------------ derived geometry
    @property
    def leg_plane_direction(self) -> NDArray[np.float64]:
        """``d_i = (sin a, cos a, 0)``, shape (3, 3), rows per leg; world frame (ball_top) or
        platform frame (ball_bottom); unit vectors from the AGV toward the platform."""
        return np.stack([self._sin_alpha, self._cos_alpha, np.zeros(3)], axis=-1)

    @property
    def joint_axis(self) -> NDArray[np.float64]:
        """Revolute axis ``x_i = (cos a, -sin a, 0)``, shape (3, 3), rows per leg; world frame
        (ball_top) or platform frame (ball_bottom)."""
        return np.stack([self._cos_alpha, -self._sin_alpha, np.zeros(3)], axis=-1)

    @property
    def leg_plane_is_world_fixed(self) -> bool:
        """True for ``ball_top`` (leg planes fixed in world), False for ``ball_bottom``."""
        return self.layout == 'ball_top'

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Mechanism):
            return NotImplemented
        return (self.layout == other.layout
                and np.array_equal(self.leg_length, other.leg_length)
                and np.array_equal(self.attach_platform, other.attach_platform)
                and np.array_equal(self.leg_plane_angle, other.leg_plane_angle))

    def __hash__(self) -> int:
        return hash((self.layout, self.leg_length.tobytes(), self.attach_platform.tobytes(),
                     self.leg_plane_angle.tobytes()))
