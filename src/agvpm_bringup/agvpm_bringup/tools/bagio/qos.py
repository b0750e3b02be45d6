"""QoS profiles as rosbag2 stores them (``offered_qos_profiles``, metadata version 9).

A profile is a plain dict with the keys rosbag2's ``YAML::convert<Rosbag2QoS>`` writes, in its
order: ``history``, ``depth``, ``reliability``, ``durability``, ``deadline``, ``lifespan``,
``liveliness``, ``liveliness_lease_duration`` (each duration ``{sec, nsec}``) and
``avoid_ros_namespace_conventions``. Version 9 spells the policies as the rmw strings
(``keep_last``, ``reliable``, ``volatile``, ``automatic``, ... and ``unknown``); version 8 and
older used the integers of the rmw enums, which :func:`parse_profiles` also accepts.

In ``metadata.yaml`` (v9) the list is a YAML sequence; in the MCAP channel metadata it is the
same sequence dumped to a YAML string (``rosbag2_storage::serialize_rclcpp_qos_vector``).
"""

from __future__ import annotations

from typing import Any

import yaml

# RMW_DURATION_INFINITE as rmw_time_t {sec, nsec}.
INFINITE = {'sec': 9223372036, 'nsec': 854775807}

_INT_NAMES = {
    'history': {0: 'system_default', 1: 'keep_last', 2: 'keep_all', 3: 'unknown'},
    'reliability': {0: 'system_default', 1: 'reliable', 2: 'best_effort', 3: 'unknown',
                    4: 'best_available'},
    'durability': {0: 'system_default', 1: 'transient_local', 2: 'volatile', 3: 'unknown',
                   4: 'best_available'},
    'liveliness': {0: 'system_default', 1: 'automatic', 3: 'manual_by_topic', 4: 'unknown',
                   5: 'best_available'},
}


def duration(ns: int) -> dict[str, int]:
    """rmw_time_t of a duration in nanoseconds (``INFINITE`` for the rmw infinite value)."""
    if ns >= 9223372036854775807 or ns < 0:
        return dict(INFINITE)
    return {'sec': ns // 1_000_000_000, 'nsec': ns % 1_000_000_000}


def profile(history: str = 'unknown', depth: int = 0, reliability: str = 'reliable',
            durability: str = 'volatile', deadline_ns: int = -1, lifespan_ns: int = -1,
            liveliness: str = 'automatic', liveliness_lease_duration_ns: int = -1,
            avoid_ros_namespace_conventions: bool = False) -> dict[str, Any]:
    """One profile dict in rosbag2's key order; durations in ns, negative = infinite.

    The defaults are what Fast DDS reports for a publisher discovered in the graph (history
    and depth are not propagated by discovery, hence ``unknown`` and 0).
    """
    return {
        'history': history, 'depth': int(depth), 'reliability': reliability,
        'durability': durability, 'deadline': duration(deadline_ns),
        'lifespan': duration(lifespan_ns), 'liveliness': liveliness,
        'liveliness_lease_duration': duration(liveliness_lease_duration_ns),
        'avoid_ros_namespace_conventions': bool(avoid_ros_namespace_conventions),
    }


def dump_profiles(profiles: list[dict[str, Any]]) -> str:
    """The YAML string rosbag2 stores in the MCAP channel metadata (no trailing newline)."""
    if not profiles:
        return ''
    return yaml.safe_dump(profiles, sort_keys=False, default_flow_style=False).rstrip('\n')


def _policy(item: dict[str, Any], key: str) -> str:
    value = item.get(key, 'unknown')
    if isinstance(value, int) and not isinstance(value, bool):
        return _INT_NAMES[key].get(value, 'unknown')
    return str(value).lower()


def parse_profiles(value: str | list[Any] | None) -> list[dict[str, Any]]:
    """Profiles from a YAML string (channel metadata, metadata v4-8) or a list (metadata v9).

    Raises
    ------
    ValueError
        When the value is not a YAML sequence of mappings.
    """
    if value is None or value == '':
        return []
    items = yaml.safe_load(value) if isinstance(value, str) else value
    if items is None:
        return []
    if not isinstance(items, list) or not all(isinstance(x, dict) for x in items):
        raise ValueError('offered_qos_profiles is not a list of QoS profiles')
    out = []
    for item in items:
        out.append({
            'history': _policy(item, 'history'), 'depth': int(item.get('depth', 0)),
            'reliability': _policy(item, 'reliability'),
            'durability': _policy(item, 'durability'),
            'deadline': dict(item.get('deadline', INFINITE)),
            'lifespan': dict(item.get('lifespan', INFINITE)),
            'liveliness': _policy(item, 'liveliness'),
            'liveliness_lease_duration': dict(item.get('liveliness_lease_duration', INFINITE)),
            'avoid_ros_namespace_conventions': bool(
                item.get('avoid_ros_namespace_conventions', False)),
        })
    return out
