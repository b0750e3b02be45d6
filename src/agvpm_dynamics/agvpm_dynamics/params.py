"""Inertial parameters of the platform and limits of the dynamic analysis.

Both are frozen dataclasses, validated on construction, loaded once from the ROS parameters
(or a YAML file offline) and passed down. The defaults are the simulated platform of the paper
(section 4): a solid cylinder of radius 0.06 m, thickness 0.01 m and mass 0.8 kg.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from agvpm_dynamics.paramfile import check_keys, load_yaml, section

#: Paper section 4: platform radius [m], thickness [m] and mass [kg].
PAPER_PLATFORM_RADIUS = 0.06
PAPER_PLATFORM_THICKNESS = 0.01
PAPER_PLATFORM_MASS = 0.8
#: Standard gravity [m/s^2].
STANDARD_GRAVITY = 9.81


def solid_cylinder_inertia(mass: float, radius: float, thickness: float) -> NDArray[np.float64]:
    """Inertia of a uniform solid cylinder about its mass centre, axis along k3.

    Parameters
    ----------
    mass : float
        Mass [kg].
    radius : float
        Radius [m].
    thickness : float
        Length along the axis [m].

    Returns
    -------
    ndarray, shape (3, 3)
        ``diag(m (3 a^2 + h^2) / 12, same, m a^2 / 2)``, platform frame [kg m^2].
    """
    diametral = mass * (3.0 * radius**2 + thickness**2) / 12.0
    axial = mass * radius**2 / 2.0
    return np.diag([diametral, diametral, axial])


def _default_inertia() -> NDArray[np.float64]:
    return solid_cylinder_inertia(
        PAPER_PLATFORM_MASS, PAPER_PLATFORM_RADIUS, PAPER_PLATFORM_THICKNESS
    )


def _default_gravity() -> NDArray[np.float64]:
    return np.array([0.0, 0.0, -STANDARD_GRAVITY])


def _frozen(array: ArrayLike, shape: tuple[int, ...], name: str) -> NDArray[np.float64]:
    out = np.array(array, dtype=np.float64)
    if out.shape != shape:
        raise ValueError(f'{name} must have shape {shape}, got {out.shape}')
    if not np.all(np.isfinite(out)):
        raise ValueError(f'{name} must be finite, got {out}')
    out.setflags(write=False)
    return out


def _inertia_matrix(value: ArrayLike) -> NDArray[np.float64]:
    """Accept a (3, 3) matrix, 9 numbers (row-major) or 3 principal moments."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape == (3,):
        return np.diag(arr)
    if arr.shape == (9,):
        return arr.reshape(3, 3)
    return arr


@dataclass(frozen=True, eq=False)
class PlatformParams:
    """Rigid-body parameters of the moving platform (frame k, origin at its mass centre).

    Parameters
    ----------
    mass : float
        Platform mass m [kg], > 0.
    inertia : ndarray, shape (3, 3)
        Inertia I about the mass centre, platform frame [kg m^2]; symmetric positive definite
        and physically realisable (principal moments obey the triangle inequality). Default:
        solid cylinder r = 0.06 m, thickness 0.01 m, m = 0.8 kg (paper section 4).
    gravity : ndarray, shape (3,)
        Gravitational acceleration g, world frame [m/s^2]; default (0, 0, -9.81). The paper's
        eq 27 omits gravity; it is included here.

    Notes
    -----
    Arrays are stored read-only. Equality is identity (arrays do not compare as scalars).
    """

    mass: float = PAPER_PLATFORM_MASS
    inertia: NDArray[np.float64] = field(default_factory=_default_inertia)
    gravity: NDArray[np.float64] = field(default_factory=_default_gravity)

    #: Name of the section in a parameter file.
    yaml_key: ClassVar[str] = 'platform'

    def __post_init__(self) -> None:
        mass = float(self.mass)
        if not (math.isfinite(mass) and mass > 0.0):
            raise ValueError(f'platform mass must be finite and > 0 kg, got {self.mass!r}')
        inertia = _frozen(_inertia_matrix(self.inertia), (3, 3), 'platform inertia')
        scale = float(np.max(np.abs(inertia)))
        if scale == 0.0 or not np.allclose(inertia, inertia.T, rtol=0.0, atol=1e-12 * scale):
            raise ValueError(f'platform inertia must be symmetric and non-zero, got {inertia}')
        principal = np.linalg.eigvalsh(inertia)
        if principal[0] <= 0.0:
            raise ValueError(f'platform inertia must be positive definite, got {principal}')
        # A real body has I_a + I_b >= I_c for its principal moments.
        if principal[0] + principal[1] < principal[2] * (1.0 - 1e-9):
            raise ValueError(
                f'platform inertia {principal} violates the triangle inequality (not a body)'
            )
        gravity = _frozen(self.gravity, (3,), 'gravity')
        object.__setattr__(self, 'mass', mass)
        object.__setattr__(self, 'inertia', inertia)
        object.__setattr__(self, 'gravity', gravity)

    @classmethod
    def solid_cylinder(
        cls,
        mass: float = PAPER_PLATFORM_MASS,
        radius: float = PAPER_PLATFORM_RADIUS,
        thickness: float = PAPER_PLATFORM_THICKNESS,
        gravity: ArrayLike = (0.0, 0.0, -STANDARD_GRAVITY),
    ) -> PlatformParams:
        """Platform that is a uniform cylinder about k3 (mass [kg], radius, thickness [m])."""
        return cls(
            mass=mass,
            inertia=solid_cylinder_inertia(mass, radius, thickness),
            gravity=np.asarray(gravity, dtype=np.float64),
        )

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> PlatformParams:
        """Build from the ``platform`` section of a plain or ROS 2 parameter mapping.

        Parameters
        ----------
        data : Mapping
            ``{'platform': {'mass': ..., 'inertia': ..., 'gravity': ...}}``, optionally
            wrapped as a ROS 2 parameter file ``{'/**': {'ros__parameters': {...}}}``; dotted
            names (``'platform.mass'``) are accepted. Missing keys take their defaults;
            ``inertia`` is 9 numbers (row-major, platform frame [kg m^2]), a 3x3 nested list
            or 3 principal moments; ``gravity`` 3 numbers, world [m/s^2]. Unknown keys raise
            ``ValueError``.
        """
        values = section(data, cls.yaml_key)
        check_keys(values, {'mass', 'inertia', 'gravity'}, 'platform')
        kwargs: dict[str, Any] = {}
        if 'mass' in values:
            kwargs['mass'] = float(values['mass'])
        if 'inertia' in values:
            kwargs['inertia'] = _inertia_matrix(values['inertia'])
        if 'gravity' in values:
            kwargs['gravity'] = np.asarray(values['gravity'], dtype=np.float64)
        return cls(**kwargs)

    @classmethod
    def from_yaml(cls, path: str | Path) -> PlatformParams:
        """Build from a YAML file, see :meth:`from_dict`."""
        return cls.from_dict(load_yaml(path))

    def to_dict(self) -> dict[str, Any]:
        """Return the ``platform`` section as ROS-parameter-friendly plain values."""
        return {
            'mass': self.mass,
            'inertia': [float(v) for v in self.inertia.ravel()],
            'gravity': [float(v) for v in self.gravity],
        }


@dataclass(frozen=True)
class DynamicsLimits:
    """Thresholds at which the platform dynamics flags a sample.

    The AGV actuator limits (speed, torques) are ``agvpm_agv.AgvLimits``; these are the limits
    of the leg-force analysis only.

    Parameters
    ----------
    max_mu : float
        Largest friction coefficient the AGV wheels can be relied on to provide [-]; the paper
        (4.1) takes 1.0 as the largest reasonable value.
    max_condition : float
        Largest acceptable condition number of the dimensionless leg-force matrix (see
        :func:`agvpm_dynamics.platform.platform_inverse_dynamics`) [-]; above it the leg
        forces are flagged ill-conditioned (near a force singularity).
    """

    max_mu: float = 1.0
    max_condition: float = 1.0e3

    #: Name of the section in a parameter file.
    yaml_key: ClassVar[str] = 'limits'

    def __post_init__(self) -> None:
        for name in ('max_mu', 'max_condition'):
            value = float(getattr(self, name))
            if math.isnan(value) or value <= 0.0:
                raise ValueError(f'limit {name} must be > 0, got {getattr(self, name)!r}')
            object.__setattr__(self, name, value)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> DynamicsLimits:
        """Build from the ``limits`` section of a plain or ROS 2 parameter mapping.

        ``{'limits': {'max_mu': 1.0, 'max_condition': 1000.0}}``, optionally wrapped as a ROS
        2 parameter file; dotted names (``'limits.max_mu'``) are accepted. Missing keys take
        their defaults; ``.inf`` (or ``null``) disables a limit. Unknown keys raise
        ``ValueError``.
        """
        values = section(data, cls.yaml_key)
        check_keys(values, {'max_mu', 'max_condition'}, 'limits')
        return cls(**{k: (math.inf if v is None else float(v)) for k, v in values.items()})

    @classmethod
    def from_yaml(cls, path: str | Path) -> DynamicsLimits:
        """Build from a YAML file, see :meth:`from_dict`."""
        return cls.from_dict(load_yaml(path))

    def to_dict(self) -> dict[str, Any]:
        """Return the ``limits`` section as plain values."""
        return {'max_mu': self.max_mu, 'max_condition': self.max_condition}
