"""Shared helpers of the recorder, player and bag tests (no tests here).

The independent side of every check lives here: bags written by ``rosbags``' own writer, a
``rosbags`` type store that knows the agvpm_msgs types from their ``.msg`` files, and a raw
receiver process that prints what arrives with its monotonic receive time.
"""

from __future__ import annotations

import json
import os
import pathlib
import signal
import subprocess
import sys
from typing import Any

from agvpm_testing import ROOT, Procs

MSG_DIR = ROOT / 'src' / 'agvpm_msgs' / 'msg'

# Prints one JSON line per message: monotonic receive time [ns], the DDS source timestamp
# (when the publisher published it, system clock [ns]) and the raw CDR bytes (hex).
RECEIVER = r'''
import json, sys, time
import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from agvpm_bringup.tools.rosutil import message_class
topic, type_name, count, timeout = sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4])
rclpy.init()
node = Node('agvpm_test_receiver')
got = []
def on_msg(data, info):
    got.append((time.monotonic_ns(), info['source_timestamp'], data))
node.create_subscription(message_class(type_name), topic, on_msg,
                         QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE), raw=True)
print('ready', flush=True)
end = time.monotonic() + timeout
try:
    while rclpy.ok() and len(got) < count and time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
except KeyboardInterrupt:
    pass
for t, src, data in got:
    print(json.dumps({'t': t, 'src': src, 'hex': data.hex()}))
node.destroy_node()
rclpy.try_shutdown()
'''

# Publishes PlatformCommand with pose.position.x = index at a fixed rate; at the end prints one
# JSON line {index: monotonic send time [ns]}.
INDEXED_PUBLISHER = r'''
import json, signal, sys, time
import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from agvpm_msgs.msg import PlatformCommand
topic, rate, count = sys.argv[1], float(sys.argv[2]), int(sys.argv[3])
rclpy.init()
node = Node('agvpm_test_indexed_publisher')
pub = node.create_publisher(PlatformCommand, topic,
                            QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
deadline = time.monotonic() + 30
while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
    time.sleep(0.02)
time.sleep(0.5)
sent = {}
t0 = time.monotonic()
msg = PlatformCommand()
for i in range(count):
    delay = t0 + i / rate - time.monotonic()
    if delay > 0:
        time.sleep(delay)
    msg.header.stamp = node.get_clock().now().to_msg()
    msg.pose.position.x = float(i)
    pub.publish(msg)
    sent[i] = time.monotonic_ns()
time.sleep(0.5)
print(json.dumps(sent), flush=True)
node.destroy_node()
rclpy.try_shutdown()
'''


def typestore() -> Any:
    """``rosbags`` type store of ROS 2 Jazzy plus the agvpm_msgs types (from their .msg)."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    types: dict[str, Any] = {}
    for path in sorted(MSG_DIR.glob('*.msg')):
        types.update(get_types_from_msg(path.read_text(), f'agvpm_msgs/msg/{path.stem}'))
    store.register(types)
    return store


def write_rosbags_bag(path: pathlib.Path, messages: list[tuple[str, str, int, Any]],
                      store: Any | None = None, msgdefs: dict[str, str] | None = None) -> None:
    """Write ``(topic, type, log_time_ns, message)`` with ``rosbags.rosbag2.Writer`` (mcap).

    ``msgdefs`` overrides the definition stored for a type (to fake a changed message).
    """
    from rosbags.rosbag2 import StoragePlugin, Writer

    store = store or typestore()
    conns: dict[str, Any] = {}
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        for topic, type_name, t_ns, msg in messages:
            if topic not in conns:
                if msgdefs and type_name in msgdefs:
                    conns[topic] = writer.add_connection(
                        topic, type_name, msgdef=msgdefs[type_name],
                        rihs01=store.hash_rihs01(type_name))
                else:
                    conns[topic] = writer.add_connection(topic, type_name, typestore=store)
            writer.write(conns[topic], t_ns, store.serialize_cdr(msg, type_name))


def platform_command(store: Any, x: float, stamp_ns: int = 0) -> Any:
    """A rosbags PlatformCommand with pose.position.x = x."""
    t = store.types
    vec = t['geometry_msgs/msg/Vector3']
    return t['agvpm_msgs/msg/PlatformCommand'](
        header=t['std_msgs/msg/Header'](
            stamp=t['builtin_interfaces/msg/Time'](sec=stamp_ns // 10**9,
                                                   nanosec=stamp_ns % 10**9),
            frame_id='world'),
        pose=t['geometry_msgs/msg/Pose'](
            position=t['geometry_msgs/msg/Point'](x=x, y=0.0, z=0.15),
            orientation=t['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0, w=1.0)),
        twist=t['geometry_msgs/msg/Twist'](linear=vec(x=0.0, y=0.0, z=0.0),
                                           angular=vec(x=0.0, y=0.0, z=0.0)),
        accel=t['geometry_msgs/msg/Accel'](linear=vec(x=0.0, y=0.0, z=0.0),
                                           angular=vec(x=0.0, y=0.0, z=0.0)),
        has_jerk=False, jerk=vec(x=0.0, y=0.0, z=0.0), angular_jerk=vec(x=0.0, y=0.0, z=0.0))


def start_receiver(procs: Procs, topic: str, type_name: str, count: int,
                   timeout: float = 60.0) -> subprocess.Popen[str]:
    """Start :data:`RECEIVER` and wait until it has created its subscription."""
    proc = procs.start([sys.executable, '-c', RECEIVER, topic, type_name, str(count),
                        str(timeout)], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout is not None
    line = proc.stdout.readline()
    assert line.strip() == 'ready', proc.stderr.read() if proc.stderr else line
    return proc


def receiver_rows(proc: subprocess.Popen[str], timeout: float = 90.0
                  ) -> list[dict[str, Any]]:
    """Every message the receiver got: ``t`` monotonic receive time [ns], ``src`` DDS source
    timestamp [ns since epoch], ``data`` raw bytes."""
    out, err = proc.communicate(timeout=timeout)
    assert proc.returncode == 0, err
    rows = [json.loads(line) for line in out.splitlines() if line.startswith('{')]
    for r in rows:
        r['data'] = bytes.fromhex(r.pop('hex'))
    return rows


def receiver_output(proc: subprocess.Popen[str], timeout: float = 90.0
                    ) -> list[tuple[int, bytes]]:
    """``(monotonic receive time [ns], raw bytes)`` of every message the receiver got."""
    return [(r['t'], r['data']) for r in receiver_rows(proc, timeout)]


def stop(proc: subprocess.Popen[str], sig: int = signal.SIGINT, timeout: float = 20.0) -> int:
    """Send ``sig`` to the process group of ``proc`` and wait for it; returns the exit code."""
    os.killpg(proc.pid, sig)
    return proc.wait(timeout=timeout)


def run_tool(module: str, *args: str, timeout: float = 120.0) -> subprocess.CompletedProcess[str]:
    """Run ``python -m <module> args`` to completion, output captured."""
    return subprocess.run([sys.executable, '-m', module, *args], capture_output=True,
                          text=True, timeout=timeout)
