"""The suite's parameters: one file, one frozen config, loaded once and passed down.

:class:`SuiteConfig` is the library chain's :class:`agvpm_dynamics.chain.ChainConfig`
(sections ``mechanism``, ``platform``, ``agv``, ``agv_limits``, ``limits``) plus the two
sections only the nodes need: ``workspace`` (:class:`agvpm_kinematics.WorkspaceLimits`) and
``controller`` (:class:`agvpm_bringup.governor.GovernorParams`). The canonical file is
``config/agvpm.yaml`` of this package, a ROS 2 parameters file (``/**: ros__parameters:``)
that every node of the suite and every offline tool reads. Pure Python (no ROS).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from agvpm_bringup.governor import GovernorParams
from agvpm_dynamics.paramfile import load_yaml, parameters, section
from agvpm_dynamics.chain import SECTIONS as CHAIN_SECTIONS
from agvpm_dynamics.chain import ChainConfig, ChainStepper
from agvpm_kinematics import WorkspaceLimits

#: every section of the suite's parameter file
SECTIONS = (*CHAIN_SECTIONS, 'workspace', 'controller')


@dataclasses.dataclass(frozen=True, eq=False)
class SuiteConfig:
    """Parameters of the whole suite.

    Parameters
    ----------
    chain : ChainConfig
        Mechanism, platform, AGV parameters, AGV limits, dynamics limits.
    workspace : WorkspaceLimits
        Smallest leg elevation and AGV-AGV distance.
    governor : GovernorParams
        Command timeout, quaternion tolerance, soft stop and blend (section ``controller``).
    compiled_chain : bool
        Whether :meth:`chain_stepper` makes compiled steppers (``ChainStepper(compiled=
        True)``: the same results, about twice as fast). Not read from the file: the
        controller sets it from its node parameter ``compiled_chain``.
    """

    chain: ChainConfig = dataclasses.field(default_factory=ChainConfig)
    workspace: WorkspaceLimits = dataclasses.field(default_factory=WorkspaceLimits)
    governor: GovernorParams = dataclasses.field(default_factory=GovernorParams)
    compiled_chain: bool = False

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> SuiteConfig:
        """Build from a nested (or dotted, or ROS 2 parameter file) mapping.

        Unknown sections and unknown keys inside a section raise ``ValueError`` naming
        them, so a misspelt parameter never silently falls back to its default.
        """
        params = parameters(data)
        unknown = sorted(k for k, v in params.items()
                         if isinstance(v, Mapping) and k not in SECTIONS)
        if unknown:
            raise ValueError(f'unknown parameter section(s) {unknown}; known: {list(SECTIONS)}')
        try:
            return cls(chain=ChainConfig.from_dict(params),
                       workspace=WorkspaceLimits.from_dict(section(params, 'workspace')),
                       governor=GovernorParams.from_dict(section(params, 'controller')))
        except TypeError as exc:  # a value of the wrong type deep inside a dataclass
            raise ValueError(f'invalid parameter: {exc}') from None

    @classmethod
    def from_yaml(cls, path: str | Path) -> SuiteConfig:
        """Load the suite's parameter file (plain mapping or ROS 2 parameters file)."""
        try:
            data = load_yaml(path)
        except OSError as exc:
            raise ValueError(f'cannot read parameter file {path}: {exc.strerror}') from None
        return cls.from_dict(data)

    def to_dict(self) -> dict[str, Any]:
        """Nested plain mapping that :meth:`from_dict` reads back to an equal config."""
        out = self.chain.to_dict()
        out['workspace'] = {'min_leg_angle_deg': float(
            self.workspace.min_leg_angle * 180.0 / 3.141592653589793),
            'min_agv_distance': self.workspace.min_agv_distance}
        out['controller'] = dataclasses.asdict(self.governor)
        return out

    def chain_stepper(self, initial_heading: Any = None) -> ChainStepper:
        """A fresh streaming chain for this configuration."""
        return ChainStepper(self.chain, initial_heading, compiled=self.compiled_chain)


def flatten(nested: Mapping[str, Any], prefix: str = '') -> dict[str, Any]:
    """``{'a': {'b': 1}}`` -> ``{'a.b': 1}`` (ROS parameter names)."""
    out: dict[str, Any] = {}
    for key, value in nested.items():
        name = f'{prefix}{key}'
        if isinstance(value, Mapping):
            out.update(flatten(value, name + '.'))
        else:
            out[name] = value
    return out


def default_params_file() -> Path:
    """The installed ``share/agvpm_bringup/config/agvpm.yaml`` (or the source copy)."""
    try:
        from ament_index_python.packages import get_package_share_directory
        return Path(get_package_share_directory('agvpm_bringup')) / 'config' / 'agvpm.yaml'
    except Exception:  # noqa: BLE001 -- not installed: use the source tree
        return Path(__file__).resolve().parents[1] / 'config' / 'agvpm.yaml'
