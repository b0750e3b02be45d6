"""``/platform/markers``: the mechanism as RViz / Foxglove markers (world frame).

Platform (a triangle through the attachment points), legs (lines b_i -> attachment), AGVs
(cylinders at b_i), wheel headings (arrows along the steer angle) and leg forces on the
AGVs (arrows, ``force_scale`` metres per newton).
"""

from __future__ import annotations

import math

from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Point
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from agvpm_bringup.config import SuiteConfig
from agvpm_bringup.safety import ChainOutputs

_LIFETIME = Duration(sec=1, nanosec=0)


def _point(a: object) -> Point:
    return Point(x=float(a[0]), y=float(a[1]), z=float(a[2]))  # type: ignore[index]


def _marker(stamp: Time, ns: str, mid: int, kind: int, rgba: tuple[float, ...]) -> Marker:
    m = Marker()
    m.header.stamp = stamp
    m.header.frame_id = 'world'
    m.ns, m.id, m.type, m.action = ns, mid, kind, Marker.ADD
    m.pose.orientation.w = 1.0
    m.color = ColorRGBA(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])
    m.lifetime = _LIFETIME
    return m


def marker_array(stamp: Time, out: ChainOutputs, config: SuiteConfig,
                 force_scale: float = 0.02) -> MarkerArray:
    """Markers of one executed sample."""
    arr = MarkerArray()
    plat = _marker(stamp, 'platform', 0, Marker.TRIANGLE_LIST, (0.2, 0.5, 0.9, 0.8))
    plat.scale.x = plat.scale.y = plat.scale.z = 1.0
    plat.points = [_point(out.top[i]) for i in range(3)]
    arr.markers.append(plat)
    legs = _marker(stamp, 'legs', 0, Marker.LINE_LIST, (0.9, 0.9, 0.9, 1.0))
    legs.scale.x = 0.006
    for i in range(3):
        legs.points += [_point(out.b[i]), _point(out.top[i])]
    arr.markers.append(legs)
    radius = config.chain.agv.footprint_radius if hasattr(config.chain.agv,
                                                          'footprint_radius') else 0.05
    for i in range(3):
        agv = _marker(stamp, 'agvs', i, Marker.CYLINDER, (0.95, 0.6, 0.1, 0.9))
        agv.pose.position = _point(out.b[i])
        agv.pose.position.z = -0.01
        agv.scale.x = agv.scale.y = 2.0 * radius
        agv.scale.z = 0.02
        arr.markers.append(agv)
        head = _marker(stamp, 'wheel_heading', i, Marker.ARROW, (0.1, 0.9, 0.2, 1.0))
        a = float(out.steer_angle[i])
        tip = (out.b[i][0] + radius * math.cos(a), out.b[i][1] + radius * math.sin(a), 0.0)
        head.points = [_point(out.b[i]), _point(tip)]
        head.scale.x, head.scale.y, head.scale.z = 0.005, 0.01, 0.01
        arr.markers.append(head)
        force = _marker(stamp, 'leg_force', i, Marker.ARROW, (0.9, 0.1, 0.1, 1.0))
        end = out.b[i] + force_scale * out.force[i]
        force.points = [_point(out.b[i]), _point(end)]
        force.scale.x, force.scale.y, force.scale.z = 0.004, 0.008, 0.008
        arr.markers.append(force)
    return arr
