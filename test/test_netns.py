"""Several hosts: the suite split over Linux network namespaces, talking DDS over a bridge.

The test builds its own network and removes it afterwards, even on failure: a "switch"
namespace holding a bridge, and one namespace per host -- ``ctl`` (controller and maneuver
publisher), ``agv1``..``agv3`` (one driver each) and ``ops`` (the recorder) -- each
joined to the bridge by a veth pair and given a private address 10.213.0.<k>/24. Nothing is
added to the namespace the test runs in, so no traffic leaves the namespaces made here.

Every host runs what a real machine would (``agvpm launch --only ...``), with UDP as the only
Fast DDS transport (``FASTDDS_BUILTIN_TRANSPORTS=UDPv4``; the namespaces share /dev/shm, so
shared memory could otherwise carry data past the network). Discovery is tested three ways:
``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`` with multicast; ``SUBNET`` with ``ROS_STATIC_PEERS``
and multicast switched off on every interface; ``LOCALHOST`` with ``ROS_STATIC_PEERS`` (the
narrow setting of docs/multihost.md: only the named machines are contacted, no multicast).
The paper's maneuver 1 is played from ``ctl``; the bag recorded in ``ops`` must hold the
commands and, for each AGV, a setpoint stamped like each command the controller executed
(up to LOSS_TOLERANCE of them missing, printed: a recorder starved for more than a second
loses messages, which is not about the network), and odometry from each driver ending where
the inverse kinematics puts the AGVs; the interface counters show the traffic crossed the
bridge.

Skipped, with the reason, when network namespaces cannot be made (not root, no ``ip`` from
iproute2, no bridge support).
"""

from __future__ import annotations

import math
import os
import pathlib
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Iterator

import numpy as np
import pytest

from agvpm_testing import Procs

pytestmark = [pytest.mark.system, pytest.mark.slow]

AGVS = (1, 2, 3)
HOSTS = ('ctl', 'agv1', 'agv2', 'agv3', 'ops')
SUBNET = '10.213.0'  # private addresses, only on the test's own bridge
N_COMMANDS = 401  # paper maneuver 1 at 100 Hz
# Discovery across hosts: a participant that missed another's first announcements finds it at
# the next periodic one (Fast DDS: every 3 s); endpoints match after that. Waited before the
# maneuver, which itself only waits for the nodes in the graph, not for the matches [s].
MATCH_SETTLE = 3.5
# Writers keep the last 100 messages (1 s at 100 Hz): a subscriber that stalls longer loses
# what it had not acknowledged, silently. On the loaded two-core test machine the recorder does
# now and then (1 of 381 setpoints once); such losses are printed and tolerated up to this
# fraction. They are not about the network; the load benchmark counts them.
LOSS_TOLERANCE = 0.02
# The drivers correct the cross-track error only while moving: at rest after the maneuver the
# AGVs stay off by what they carried out of the last move (0.1-3 mm measured here) [m].
FINAL_TOLERANCE = 5e-3


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    return subprocess.run(['ip', *args], capture_output=True, text=True, check=check,
                          timeout=30)


class Network:
    """Namespaces ``<prefix><host>`` and a switch ``<prefix>sw``; :meth:`remove` undoes it.

    Parameters
    ----------
    prefix : str
        Start of every namespace name (unique per test run).
    multicast : bool
        Leave multicast on (route 224.0.0.0/4 on each host's interface); False switches it
        off on every interface, so discovery can only use unicast peers.
    """

    def __init__(self, prefix: str, multicast: bool) -> None:
        self.prefix = prefix
        self.made: list[str] = []
        self.switch = f'{prefix}sw'
        self.address = {host: f'{SUBNET}.{k + 1}' for k, host in enumerate(HOSTS)}
        try:
            self._add(self.switch)
            _ip('-n', self.switch, 'link', 'add', 'br0', 'type', 'bridge')
            # the bridge forwards multicast to every port (no IGMP snooping needed)
            _ip('-n', self.switch, 'link', 'set', 'br0', 'type', 'bridge', 'mcast_snooping',
                '0')
            _ip('-n', self.switch, 'link', 'set', 'br0', 'up')
            for k, host in enumerate(HOSTS):
                ns = self.ns(host)
                self._add(ns)
                # the pair is created in the switch with its peer directly in the host
                _ip('-n', self.switch, 'link', 'add', f'p{k}', 'type', 'veth', 'peer', 'name',
                    'eth0', 'netns', ns)
                _ip('-n', self.switch, 'link', 'set', f'p{k}', 'master', 'br0')
                _ip('-n', self.switch, 'link', 'set', f'p{k}', 'up')
                _ip('-n', ns, 'link', 'set', 'lo', 'up')
                _ip('-n', ns, 'addr', 'add', f'{self.address[host]}/24', 'dev', 'eth0')
                if multicast:
                    _ip('-n', ns, 'link', 'set', 'eth0', 'up')
                    _ip('-n', ns, 'route', 'add', '224.0.0.0/4', 'dev', 'eth0')
                else:
                    _ip('-n', ns, 'link', 'set', 'eth0', 'multicast', 'off')
                    _ip('-n', ns, 'link', 'set', 'eth0', 'up')
        except BaseException:
            self.remove()
            raise

    def ns(self, host: str) -> str:
        return f'{self.prefix}{host}'

    def _add(self, ns: str) -> None:
        _ip('netns', 'add', ns)
        self.made.append(ns)

    def counters(self, host: str) -> tuple[int, int]:
        """(received, sent) bytes of the host's interface."""
        base = ['ip', 'netns', 'exec', self.ns(host), 'cat']
        rx, tx = (int(subprocess.run([*base, f'/sys/class/net/eth0/statistics/{d}_bytes'],
                                     capture_output=True, text=True, check=True).stdout)
                  for d in ('rx', 'tx'))
        return rx, tx

    def remove(self) -> None:
        """Delete every namespace made (their veth pairs and the bridge go with them)."""
        for ns in reversed(self.made):
            _ip('netns', 'del', ns, check=False)
        self.made.clear()


def _skip_reason() -> str | None:
    if sys.platform != 'linux':
        return 'network namespaces need Linux'
    if shutil.which('ip') is None:
        return "no 'ip' command: install the Debian package iproute2"
    if os.geteuid() != 0:
        return 'creating network namespaces needs root (CAP_SYS_ADMIN and CAP_NET_ADMIN)'
    probe = f'agvpmprobe{os.getpid() % 100000}'
    res = _ip('netns', 'add', probe, check=False)
    if res.returncode != 0:
        return f'cannot create a network namespace: {res.stderr.strip()}'
    try:
        res = _ip('-n', probe, 'link', 'add', 'br0', 'type', 'bridge', check=False)
        if res.returncode != 0:
            return f'cannot create a bridge: {res.stderr.strip()}'
        res = _ip('-n', probe, 'link', 'add', 'v0', 'type', 'veth', 'peer', 'name', 'v1',
                  check=False)
        if res.returncode != 0:
            return f'cannot create a veth pair: {res.stderr.strip()}'
    finally:
        _ip('netns', 'del', probe, check=False)
    return None


@pytest.fixture(params=['multicast', 'static_peers', 'localhost_peers'])
def network(request: pytest.FixtureRequest) -> Iterator[tuple[Network, str]]:
    reason = _skip_reason()
    if reason is not None:
        pytest.skip(reason)
    net = Network(f'agvpm{os.getpid() % 10000}', multicast=request.param != 'static_peers')
    try:
        yield net, request.param
    finally:
        net.remove()


def _ranges(indexes: list[int]) -> str:
    """'3-7, 12' for [3, 4, 5, 6, 7, 12]."""
    out: list[str] = []
    for k in indexes:
        if out and int(out[-1].split('-')[-1]) == k - 1:
            out[-1] = f'{out[-1].split("-")[0]}-{k}'
        else:
            out.append(str(k))
    return ', '.join(out)


def _env(net: Network, discovery: str) -> dict[str, str]:
    env = dict(os.environ)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST' if discovery == 'localhost_peers' \
        else 'SUBNET'
    env['FASTDDS_BUILTIN_TRANSPORTS'] = 'UDPv4'
    if discovery != 'multicast':
        env['ROS_STATIC_PEERS'] = ';'.join(net.address[h] for h in HOSTS)
    else:
        env.pop('ROS_STATIC_PEERS', None)
    return env


def test_maneuver_across_network_namespaces(network: tuple[Network, str], procs: Procs,
                                            tmp_path: pathlib.Path) -> None:
    from agvpm_bringup.config import SuiteConfig, default_params_file
    from agvpm_bringup.conversions import command_motion, quat
    from agvpm_kinematics import platform_ik
    from agvpm_kinematics.rotation import normalize_quat
    from rosbags.highlevel import AnyReader
    from test_bag_support import typestore

    net, discovery = network
    env = _env(net, discovery)
    params = str(default_params_file())
    py = sys.executable

    def run(host: str, *args: str) -> subprocess.Popen[str]:
        return procs.start(['ip', 'netns', 'exec', net.ns(host), py, *args], env=env)

    launch = ['-m', 'agvpm_bringup.tools.launch', '--no-record', '--color', 'never']
    bag = tmp_path / 'bag'
    recorder = run('ops', '-m', 'agvpm_bringup.tools.record', '-o', str(bag))
    # the observer is left out: it plays no part in the transport, and the two loaded cores
    # of the test machine have enough to do (a starved controller drops commands)
    hosts = {'ctl': run('ctl', *launch, '--only', 'controller')}
    for i in AGVS:
        hosts[f'agv{i}'] = run(f'agv{i}', *launch, '--only', f'agv{i}')
    # the recorder has found every host (it subscribes to a topic once its publisher is in
    # the graph); then one Fast DDS announcement period for the endpoints to match
    wanted = [f'recording /agv{i}/{t}' for i in AGVS for t in ('setpoint', 'odom')]
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not all(w in procs.log(recorder) for w in wanted):
        time.sleep(0.1)
    assert all(w in procs.log(recorder) for w in wanted), procs.log(recorder)
    time.sleep(MATCH_SETTLE)
    before = {h: net.counters(h) for h in HOSTS}
    maneuver = run('ctl', '-m', 'agvpm_bringup.nodes.maneuver', '--ros-args', '--params-file',
                   params, '-p', 'maneuver:=paper1', '-p', 'rate_hz:=100.0',
                   '-p', 'wait_for_subscribers:=60.0',
                   '-p', 'wait_for_nodes:=[/motion_base_controller, /agvpm_recorder]',
                   # the recorder subscribes to the commands once their publisher is in the
                   # graph; its reader matches the maneuver's writer some time later
                   '-p', 'start_delay:=3.0')
    try:
        maneuver.wait(timeout=120)
    except subprocess.TimeoutExpired:
        pytest.fail('the maneuver did not end:\n' + procs.log(maneuver))
    log = procs.log(maneuver)
    assert maneuver.returncode == 0, log
    assert 'no subscriber' not in log, log  # the controller and the drivers were found
    time.sleep(2.0)  # the AGVs settle on the last setpoint; odometry reaches the recorder
    for host, proc in hosts.items():
        assert proc.poll() is None, f'{host} died:\n' + procs.log(proc)
    recorder.send_signal(signal.SIGINT)
    assert recorder.wait(timeout=30) == 0, procs.log(recorder)
    after = {h: net.counters(h) for h in HOSTS}

    traffic = {h: (after[h][0] - before[h][0], after[h][1] - before[h][1]) for h in HOSTS}
    print(f'\n{discovery}: bytes received / sent on each host during the maneuver: '
          + ', '.join(f'{h} {rx / 1e3:.0f}/{tx / 1e3:.0f} kB' for h, (rx, tx) in traffic.items()))
    # ctl sends every command to ops and 3 topics x 401 setpoints to each AGV host
    for i in AGVS:
        rx, tx = traffic[f'agv{i}']
        assert rx > 401 * 3 * 100 and tx > 150 * 200, (f'agv{i}', rx, tx)
    assert traffic['ops'][0] > traffic['agv1'][0], traffic

    store = typestore()
    msgs: dict[str, list[object]] = {}
    with AnyReader([bag], default_typestore=store) as reader:
        for conn, _t, raw in reader.messages():
            msgs.setdefault(conn.topic, []).append(reader.deserialize(raw, conn.msgtype))
    print(f'{discovery}: recorded ' + ', '.join(f'{t} {len(m)}' for t, m in sorted(msgs.items())))
    commands = msgs.get('/platform/command', [])
    if len(commands) != N_COMMANDS:
        print(f'{discovery}: {N_COMMANDS - len(commands)} commands not recorded')
    assert len(commands) >= (1 - LOSS_TOLERANCE) * N_COMMANDS
    status = msgs['/platform/status'][-1]
    codes = [s.code for s in msgs['/platform/status']]  # type: ignore[attr-defined]
    changes = [c for j, c in enumerate(codes) if j == 0 or c != codes[j - 1]]
    print(f'{discovery}: the controller received {status.commands_received} commands, '  # type: ignore[attr-defined]
          f'refused {status.commands_rejected}; status codes {changes}')  # type: ignore[attr-defined]

    def stamp_of(t: object) -> int:
        return int(t.sec) * 1_000_000_000 + int(t.nanosec)  # type: ignore[attr-defined]

    def stamp(m: object) -> int:
        return stamp_of(m.header.stamp)  # type: ignore[attr-defined]

    # the maneuver's stamps: t0 + k / 100 Hz (the recorder may have missed some commands)
    c0, step = stamp(commands[0]), 10_000_000
    grid = {c0 + k * step for k in range(len(commands) - N_COMMANDS, N_COMMANDS)}
    assert {stamp(c) for c in commands} <= grid
    # the commands the controller executed: the TRACK setpoints carry their stamps
    executed = {stamp(s) for i in AGVS for s in msgs.get(f'/agv{i}/setpoint', [])
                if s.mode == 0}  # type: ignore[attr-defined]  # MODE_TRACK
    start = min({stamp(c) for c in commands} | executed)
    missing = sorted((t - start) // step for t in
                     {start + k * step for k in range(N_COMMANDS)} - executed)
    if missing:
        print(f'{discovery}: the controller did not execute commands {_ranges(missing)} '
              '(or the recorder missed their setpoints)')
    # a starved controller drops commands from its queue (see the load benchmark); that is
    # not what this test is about (it prints them), but most of the maneuver must run
    assert len(executed) >= 0.5 * N_COMMANDS, f'commands {_ranges(missing)} not executed'
    assert executed <= grid
    for i in AGVS:
        tracking = {stamp(s) for s in msgs.get(f'/agv{i}/setpoint', [])
                    if s.mode == 0}  # type: ignore[attr-defined]  # MODE_TRACK
        # every setpoint the controller published crossed to the recorder
        assert tracking <= grid, f'agv{i}: setpoints stamped off the command grid'
        lost = len(executed - tracking)
        if lost:
            print(f'{discovery}: agv{i}: {lost} of {len(executed)} setpoints not recorded')
        assert lost <= LOSS_TOLERANCE * len(executed), f'agv{i}: {lost} setpoints not recorded'
        assert len(msgs.get(f'/agv{i}/odom', [])) > 100, f'no odometry from agv{i}'
    # the simulated AGVs end where the inverse kinematics puts them for the final pose
    config = SuiteConfig.from_yaml(default_params_file())
    last = commands[-1]
    q_last = quat(last.pose.orientation)  # type: ignore[attr-defined]
    m = command_motion(last, normalize_quat(q_last))  # type: ignore[arg-type]
    b_final = platform_ik(config.chain.mechanism, m.q, m.R).b
    errors = []
    for k, i in enumerate(AGVS):
        p = msgs[f'/agv{i}/odom'][-1].pose.pose.position  # type: ignore[attr-defined]
        errors.append(math.hypot(p.x - b_final[k, 0], p.y - b_final[k, 1]))
    print(f'{discovery}: final AGV position errors [mm]: '
          + ', '.join(f'{e * 1e3:.3f}' for e in errors))
    assert np.max(errors) < FINAL_TOLERANCE


if __name__ == '__main__':
    sys.exit(subprocess.call([sys.executable, '-m', 'pytest', '-s', __file__]))
