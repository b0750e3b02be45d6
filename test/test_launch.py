"""System tests of ``agvpm launch`` with stand-in processes (``python -c`` sleepers,
crashers, a process that ignores signals, one with a child of its own): start, prefixed
output, stop on SIGINT/SIGTERM, teardown when one dies, ``--only``, ``--respawn``,
``--exit-after-maneuver`` and no orphan process left behind (checked with psutil)."""

from __future__ import annotations

import json
import os
import pathlib
import pty
import re
import select
import shlex
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator

import psutil
import pytest

from agvpm_testing import ROOT, Procs

pytestmark = pytest.mark.system

# One stand-in for every behaviour: python -c STANDIN <mode> <name> [arg].
STANDIN = r'''
import os, signal, subprocess, sys, time
mode, name = sys.argv[1], sys.argv[2]
arg = float(sys.argv[3]) if len(sys.argv) > 3 else 0.0
if mode == 'stubborn':
    signal.signal(signal.SIGINT, lambda *a: print('ignoring SIGINT', flush=True))
    signal.signal(signal.SIGTERM, lambda *a: print('ignoring SIGTERM', flush=True))
if mode == 'parent':
    child = subprocess.Popen(['sleep', '300'])
    print(f'grandchild {child.pid}', flush=True)
try:  # from before 'ready': a SIGINT after it is always caught
    print(f'ready {name}', flush=True)
    print(f'to stderr {name}', file=sys.stderr, flush=True)
    if mode in ('crash', 'finish'):
        time.sleep(arg)
        print(f'exiting {name}', flush=True)
        sys.exit(int(sys.argv[4]) if len(sys.argv) > 4 else (3 if mode == 'crash' else 0))
    if mode == 'env':
        for key in ('ROS_DOMAIN_ID', 'PYTHONUNBUFFERED', 'AGVPM_LAUNCH_TEST', 'EXTRA'):
            print(f'env {key}={os.environ.get(key)}', flush=True)
    if mode == 'segv':
        time.sleep(arg)
        os.kill(os.getpid(), signal.SIGSEGV)
    while True:
        time.sleep(0.05)
except KeyboardInterrupt:
    print(f'got SIGINT {name}', flush=True)
    sys.exit(0)
'''


def standin(name: str, mode: str = 'sleep', *extra: object, **flags: bool) -> dict:
    return {'name': name, 'cmd': ['{python}', '-c', STANDIN, mode, name,
                                  *[str(e) for e in extra]], **flags}


class Launch:
    """A running ``agvpm launch`` with its output collected line by line."""

    def __init__(self, procs: Procs, tmp: pathlib.Path, table: list[dict], *args: str,
                 **kw: object) -> None:
        table_file = tmp / 'table.json'
        table_file.write_text(json.dumps(table))
        params = tmp / 'params.yaml'
        params.write_text('/**:\n  ros__parameters: {}\n')
        kw.setdefault('stdout', subprocess.PIPE)
        self.proc = procs.python('agvpm_bringup.tools.launch', '--table', str(table_file),
                                 '--params', str(params), *args, **kw)
        self.lines: list[str] = []
        self._cv = threading.Condition()
        if self.proc.stdout is not None:
            threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            with self._cv:
                self.lines.append(line.rstrip('\n'))
                self._cv.notify_all()

    def wait_for(self, pattern: str, count: int = 1, timeout: float = 20.0) -> list[str]:
        """Wait until ``count`` lines match the regular expression ``pattern``."""
        rx = re.compile(pattern)
        with self._cv:
            ok = self._cv.wait_for(
                lambda: len([x for x in self.lines if rx.search(x)]) >= count, timeout)
            assert ok, f'no {count} x {pattern!r} within {timeout} s in:\n' + self.text()
            return [x for x in self.lines if rx.search(x)]

    def text(self) -> str:
        return '\n'.join(self.lines)

    def finish(self, timeout: float = 30.0) -> int:
        code = self.proc.wait(timeout=timeout)
        time.sleep(0.1)  # let the reader thread take the last lines
        return code


def descendants(pid: int) -> list[psutil.Process]:
    return psutil.Process(pid).children(recursive=True)


def assert_gone(processes: list[psutil.Process], timeout: float = 2.0) -> None:
    _, alive = psutil.wait_procs(processes, timeout=timeout)
    alive = [p for p in alive if p.is_running() and p.status() != psutil.STATUS_ZOMBIE]
    assert not alive, f'left behind: {[(p.pid, p.name()) for p in alive]}'


@pytest.fixture
def reaper() -> Iterator[Callable[[list[psutil.Process]], None]]:
    """Remember processes; SIGKILL any still alive at teardown (so a failing test leaves
    nothing behind either)."""
    watched: list[psutil.Process] = []
    yield watched.extend
    for p in watched:
        try:
            p.kill()
        except psutil.NoSuchProcess:
            pass


@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_starts_prefixes_and_stops_on_signal(procs: Procs, tmp_path: pathlib.Path,
                                             reaper: Callable, sig: signal.Signals) -> None:
    names = ['controller', 'agv1', 'observer']
    launch = Launch(procs, tmp_path, [standin(n) for n in names])
    for n in names:
        launch.wait_for(rf'^\[{n}\] +ready {n}$')
        launch.wait_for(rf'^\[{n}\] +to stderr {n}$')  # stderr goes through the prefix too
    children = descendants(launch.proc.pid)
    reaper(children)
    assert len(children) == 3
    assert '\x1b[' not in launch.text()  # not a terminal: no colour
    # all prefixes padded to one width, so the output columns line up
    widths = {len(re.match(r'^\[\w+\] +', x).group(0)) for x in launch.lines  # type: ignore
              if re.match(r'^\[\w+\] +', x)}
    assert len(widths) == 1, widths
    t0 = time.monotonic()
    os.kill(launch.proc.pid, sig)  # the launcher alone, as Ctrl-C in its terminal would
    assert launch.finish() == 0, launch.text()
    assert time.monotonic() - t0 < 5.0
    for n in names:  # each child got SIGINT from the launcher and stopped cleanly
        launch.wait_for(rf'^\[{n}\] +got SIGINT {n}$')
        launch.wait_for(rf'^\[launch\] +{n} stopped \(code 0\)$')
    assert_gone(children)


@pytest.mark.parametrize('mode, extra, report', [
    ('crash', (1.5, 3), 'crasher died (code 3)'),
    ('segv', (1.5,), 'crasher died (signal SIGSEGV)'),
])
def test_teardown_when_one_dies(procs: Procs, tmp_path: pathlib.Path, reaper: Callable,
                                mode: str, extra: tuple, report: str) -> None:
    launch = Launch(procs, tmp_path, [standin('a'), standin('parent', 'parent'),
                                      standin('crasher', mode, *extra)])
    launch.wait_for(r'^\[parent\] +ready parent$')
    grandchild = int(launch.wait_for(r'grandchild \d+')[0].split()[-1])
    children = descendants(launch.proc.pid)
    reaper(children)
    assert grandchild in [p.pid for p in children]
    assert len(children) == 4
    assert launch.finish() == 1, launch.text()
    assert f'[launch] {report}: stopping everything' in re.sub(r' +', ' ', launch.text())
    launch.wait_for(r'^\[a\] +got SIGINT a$')
    assert_gone(children)  # including the grandchild in the process group of 'parent'


def test_escalates_to_sigterm_then_sigkill(procs: Procs, tmp_path: pathlib.Path,
                                           reaper: Callable) -> None:
    launch = Launch(procs, tmp_path, [standin('stubborn', 'stubborn'), standin('b')],
                    '--sigint-timeout', '0.5', '--sigterm-timeout', '0.5')
    launch.wait_for(r'ready stubborn')
    launch.wait_for(r'ready b')
    children = descendants(launch.proc.pid)
    reaper(children)
    t0 = time.monotonic()
    os.kill(launch.proc.pid, signal.SIGINT)
    assert launch.finish() == 0
    elapsed = time.monotonic() - t0
    text = re.sub(r' +', ' ', launch.text())
    assert '[stubborn] ignoring SIGINT' in text
    assert '[stubborn] ignoring SIGTERM' in text
    assert 'stubborn still running after 0.5 s since SIGINT: sending SIGTERM' in text
    assert 'stubborn still running after 0.5 s since SIGTERM: sending SIGKILL' in text
    assert '[launch] stubborn stopped (signal SIGKILL)' in text
    assert '[launch] b stopped (code 0)' in text
    assert 0.9 < elapsed < 4.0, elapsed
    assert_gone(children)


def test_only_starts_the_named_subset(procs: Procs, tmp_path: pathlib.Path,
                                      reaper: Callable) -> None:
    table = [standin(n) for n in ('controller', 'agv1', 'agv2', 'agv3', 'observer')]
    launch = Launch(procs, tmp_path, table, '--only', 'agv2,agv3')
    launch.wait_for(r'ready agv2')
    launch.wait_for(r'ready agv3')
    time.sleep(0.5)
    children = descendants(launch.proc.pid)
    reaper(children)
    assert len(children) == 2
    assert not [x for x in launch.lines if re.search(r'ready (controller|agv1|observer)', x)]
    os.kill(launch.proc.pid, signal.SIGINT)
    assert launch.finish() == 0
    assert_gone(children)

    bad = Launch(procs, tmp_path, table, '--only', 'agv4', stderr=subprocess.PIPE)
    assert bad.finish() == 2
    assert bad.proc.stderr is not None
    assert 'unknown process name(s) agv4' in bad.proc.stderr.read()


def test_respawn_restarts_with_growing_back_off(procs: Procs, tmp_path: pathlib.Path,
                                                reaper: Callable) -> None:
    launch = Launch(procs, tmp_path, [standin('a'), standin('flaky', 'crash', 0.1, 4)],
                    '--respawn', 'flaky', '--respawn-delay', '0.2')
    launch.wait_for(r'^\[flaky\] +ready flaky$', count=3, timeout=30.0)
    text = re.sub(r' +', ' ', launch.text())
    assert 'flaky exited (code 4)' in text
    delays = [float(d) for d in re.findall(r'flaky exited .* restarting in ([\d.]+) s', text)]
    assert delays[:2] == [0.2, 0.4], delays
    assert launch.proc.poll() is None  # the launch goes on
    reaper(descendants(launch.proc.pid))
    os.kill(launch.proc.pid, signal.SIGINT)
    assert launch.finish() == 0
    launch.wait_for(r'^\[a\] +got SIGINT a$')


@pytest.mark.parametrize('code, status', [(0, 0), (2, 1)])
def test_exit_after_maneuver(procs: Procs, tmp_path: pathlib.Path, reaper: Callable,
                             code: int, status: int) -> None:
    table = [standin('controller'), standin('maneuver', 'finish', 1.0, code, may_finish=True),
             standin('recorder', stop_last=True)]
    launch = Launch(procs, tmp_path, table, '--exit-after-maneuver')
    launch.wait_for(r'ready maneuver')
    children = descendants(launch.proc.pid)
    reaper(children)
    assert launch.finish() == status, launch.text()
    text = re.sub(r' +', ' ', launch.text())
    assert ('maneuver finished: ending the launch' if code == 0 else
            'maneuver failed (code 2): ending the launch') in text
    # the recorder is stopped after the others
    lines = [x for x in launch.lines if 'stopped (code 0)' in x]
    assert [x.split()[1] for x in lines] == ['controller', 'recorder'], lines
    assert_gone(children)


def test_a_finished_maneuver_does_not_end_the_launch(procs: Procs, tmp_path: pathlib.Path,
                                                     reaper: Callable) -> None:
    table = [standin('controller'), standin('maneuver', 'finish', 0.5, 0, may_finish=True)]
    launch = Launch(procs, tmp_path, table)
    launch.wait_for(r'^\[launch\] +maneuver finished$')
    time.sleep(0.5)
    assert launch.proc.poll() is None
    reaper(descendants(launch.proc.pid))
    os.kill(launch.proc.pid, signal.SIGINT)
    assert launch.finish() == 0


def test_children_die_with_a_killed_launcher(procs: Procs, tmp_path: pathlib.Path,
                                             reaper: Callable) -> None:
    launch = Launch(procs, tmp_path, [standin('a'), standin('b')])
    launch.wait_for(r'ready a')
    launch.wait_for(r'ready b')
    children = descendants(launch.proc.pid)
    reaper(children)
    launch.proc.kill()  # SIGKILL: no chance to clean up; the children get SIGTERM
    launch.finish()
    assert_gone(children, timeout=5.0)


def test_colour_prefixes_on_a_terminal(procs: Procs, tmp_path: pathlib.Path,
                                       reaper: Callable) -> None:
    master, slave = pty.openpty()
    try:
        launch = Launch(procs, tmp_path, [standin('a'), standin('b')], stdout=slave,
                        stderr=slave)
        os.close(slave)
        buf = b''
        deadline = time.monotonic() + 20.0
        while b'ready b' not in buf or b'ready a' not in buf:
            assert time.monotonic() < deadline, buf
            if select.select([master], [], [], 0.2)[0]:
                buf += os.read(master, 65536)
        reaper(descendants(launch.proc.pid))
        os.kill(launch.proc.pid, signal.SIGINT)
        assert launch.finish() == 0
    finally:
        os.close(master)
    text = buf.decode()
    assert re.search(r'\x1b\[[\d;]+m\[a\] *\x1b\[0m ready a', text), text
    assert re.search(r'\x1b\[[\d;]+m\[b\] *\x1b\[0m ready b', text), text
    colour_a = re.search(r'\x1b\[([\d;]+)m\[a\]', text).group(1)  # type: ignore[union-attr]
    colour_b = re.search(r'\x1b\[([\d;]+)m\[b\]', text).group(1)  # type: ignore[union-attr]
    assert colour_a != colour_b


def test_children_get_the_environment(procs: Procs, tmp_path: pathlib.Path,
                                      reaper: Callable) -> None:
    env = {**os.environ, 'AGVPM_LAUNCH_TEST': 'inherited'}
    launch = Launch(procs, tmp_path, [standin('e', 'env'), {**standin('f', 'env'),
                                                           'env': {'EXTRA': 'x1'}}],
                    '--domain-id', '57', env=env)
    launch.wait_for(r'^\[f\] +env EXTRA=x1$')
    launch.wait_for(r'^\[e\] +env EXTRA=None$')
    for name in ('e', 'f'):
        launch.wait_for(rf'^\[{name}\] +env ROS_DOMAIN_ID=57$')
        launch.wait_for(rf'^\[{name}\] +env PYTHONUNBUFFERED=1$')
        launch.wait_for(rf'^\[{name}\] +env AGVPM_LAUNCH_TEST=inherited$')
    reaper(descendants(launch.proc.pid))
    os.kill(launch.proc.pid, signal.SIGINT)
    assert launch.finish() == 0


def test_a_program_that_is_not_there_is_one_line_and_stops_the_rest(
        procs: Procs, tmp_path: pathlib.Path, reaper: Callable) -> None:
    """The programs start through a small exec shim (the death signal): a missing one is
    still found before anything of it starts, named in one line, and ends the launch."""
    table = [standin('a'), {'name': 'ghost', 'cmd': [str(tmp_path / 'no_such_program')]}]
    launch = Launch(procs, tmp_path, table)
    assert launch.finish() == 1
    launch.wait_for(r'^\[launch\] +error: cannot start ghost: .*no_such_program not found')
    launch.wait_for(r'^\[launch\] +a stopped')
    assert 'Traceback' not in launch.text()


def test_a_child_runs_as_itself_through_the_shim(procs: Procs, tmp_path: pathlib.Path,
                                                reaper: Callable) -> None:
    """The shim execs the program in its place: the child the launcher reports is the
    program, with the table's command line (test_children_die_with_a_killed_launcher
    checks the death signal it set)."""
    launch = Launch(procs, tmp_path, [standin('a')])
    launch.wait_for(r'ready a')
    (child,) = descendants(launch.proc.pid)
    reaper([child])
    assert child.cmdline()[1:3] == ['-c', STANDIN], child.cmdline()
    started = launch.wait_for(r'started a \(pid \d+\)')[0]
    assert f'(pid {child.pid})' in started, started
    os.kill(launch.proc.pid, signal.SIGINT)
    assert launch.finish() == 0


def test_stops_a_real_ros_node(procs: Procs, tmp_path: pathlib.Path,
                               reaper: Callable) -> None:
    table = [{'name': 'echo', 'cmd': ['{python}', '-m', 'agvpm_bringup.tools.echo', '/x',
                                      '--type', 'std_msgs/msg/String']}]
    launch = Launch(procs, tmp_path, table)
    launch.wait_for(r'started echo')
    children = descendants(launch.proc.pid)
    reaper(children)
    time.sleep(3.0)  # let rclpy come up (and install its signal handlers)
    t0 = time.monotonic()
    os.kill(launch.proc.pid, signal.SIGINT)
    assert launch.finish() == 0
    assert time.monotonic() - t0 < 3.0
    launch.wait_for(r'^\[launch\] +echo stopped \(code 0\)$')
    assert_gone(children)


# The built-in table (no processes started) -----------------------------------------------

def test_builtin_table_follows_the_suite_contract(tmp_path: pathlib.Path) -> None:
    from agvpm_bringup.tools import launch

    warnings: list[str] = []
    p = str(tmp_path / 'p.yaml')
    table = launch.build_table(p, maneuver='paper2', rate_hz=250, record=True,
                               run_dir=tmp_path / 'runs' / 'x', python='PY',
                               recorder_module='agvpm_bringup.tools.no_such_module',
                               warn=warnings.append)
    assert len(warnings) == 1 and 'not recording' in warnings[0]
    ros = ['--ros-args', '--params-file', p]
    assert {s.name: list(s.argv) for s in table} == {
        'controller': ['PY', '-m', 'agvpm_bringup.nodes.controller', *ros],
        'agv1': ['PY', '-m', 'agvpm_agv.nodes.agv_driver', *ros, '-r', '__ns:=/agv1',
                 '-p', 'agv:=1'],
        'agv2': ['PY', '-m', 'agvpm_agv.nodes.agv_driver', *ros, '-r', '__ns:=/agv2',
                 '-p', 'agv:=2'],
        'agv3': ['PY', '-m', 'agvpm_agv.nodes.agv_driver', *ros, '-r', '__ns:=/agv3',
                 '-p', 'agv:=3'],
        'observer': ['PY', '-m', 'agvpm_bringup.nodes.observer', *ros],
        'maneuver': ['PY', '-m', 'agvpm_bringup.nodes.maneuver', *ros,
                     '-p', 'maneuver:=paper2', '-p', 'rate_hz:=250.0'],
    }
    assert [s.name for s in table if s.may_finish] == ['maneuver']
    # an installed recorder module is used, first in start order, stopped last
    table = launch.build_table(p, record=True, run_dir=tmp_path / 'r', python='PY',
                               recorder_module='agvpm_bringup.tools.echo')
    assert table[0].name == 'recorder' and table[0].stop_last
    assert list(table[0].argv) == ['PY', '-m', 'agvpm_bringup.tools.echo', '-o',
                                   str(tmp_path / 'r' / 'bag')]
    assert [s.name for s in table] == ['recorder', 'controller', 'agv1', 'agv2', 'agv3',
                                       'observer']
    assert [s.name for s in launch.select(table, ['agv3', 'agv1'])] == ['agv1', 'agv3']
    # with the recorder, the maneuver also waits for it to subscribe /platform/command and
    # the controller's outputs (it subscribes a topic once a publisher has appeared)
    table = launch.build_table(p, maneuver='paper1', record=True, run_dir=tmp_path / 'r2',
                               python='PY', recorder_module='agvpm_bringup.tools.echo')
    maneuver = next(s for s in table if s.name == 'maneuver')
    assert list(maneuver.argv[-4:]) == [
        '-p', 'wait_for_nodes:=[/motion_base_controller, /agvpm_recorder]',
        '-p', 'wait_for_topics:=[/agv1/setpoint, /agv2/setpoint, /agv3/setpoint, '
              '/agv1/torque, /agv2/torque, /agv3/torque]']


def test_run_dir_is_a_utc_timestamp(tmp_path: pathlib.Path) -> None:
    import datetime

    from agvpm_bringup.tools.launch import utc_run_dir

    now = datetime.datetime(2025, 1, 2, 3, 4, 5, tzinfo=datetime.UTC)
    assert utc_run_dir(tmp_path, now) == tmp_path / '20250102T030405Z'
    (tmp_path / '20250102T030405Z').mkdir()
    assert utc_run_dir(tmp_path, now) == tmp_path / '20250102T030405Z-2'


def test_default_params_file_is_the_installed_one() -> None:
    from agvpm_bringup.tools.launch import default_params_file

    assert default_params_file() == (
        ROOT / 'install' / 'agvpm_bringup' / 'share' / 'agvpm_bringup' / 'config' / 'agvpm.yaml')


def test_launcher_does_not_import_rclpy(tmp_path: pathlib.Path) -> None:
    params = tmp_path / 'p.yaml'
    params.write_text('/**:\n  ros__parameters: {}\n')
    code = ('import sys; from agvpm_bringup.tools import launch; '
            f'rc = launch.main(["--params", {str(params)!r}, "--maneuver", "paper1", '
            '"--dry-run", "--domain-id", "7"]); '
            'assert rc == 0, rc; assert "rclpy" not in sys.modules, "rclpy imported"; '
            'print("clean")')
    out = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip().endswith('clean')
    assert 'maneuver: ' in out.stdout and 'maneuver:=paper1' in out.stdout


@pytest.mark.parametrize('text, reason', [
    ('/**:\n  ros__parameters:\n    mechanism: [\n', r'not valid YAML \(.* at line 4, column 1\)'),
    ('hello\n', 'top level of a parameter file must be a mapping'),
    ('/**:\n  foo: 1\n', r'/\*\*/foo must hold a ros__parameters mapping'),
    ('/**:\n  ros__parameters: 3\n', 'ros__parameters must be a mapping'),
])
def test_a_bad_parameter_file_is_one_line_before_anything_starts(
        tmp_path: pathlib.Path, text: str, reason: str) -> None:
    """rcl would end every node with a traceback; the launcher refuses the file first."""
    import re
    path = tmp_path / 'params.yaml'
    path.write_text(text)
    res = subprocess.run([sys.executable, '-m', 'agvpm_bringup.tools.launch', '--params',
                          str(path), '--runs-dir', str(tmp_path / 'runs')],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode != 0
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and re.search(reason, lines[0]), res.stderr
    assert 'started' not in res.stdout + res.stderr and 'Traceback' not in res.stderr


def test_parameter_files_with_namespaces_are_accepted(tmp_path: pathlib.Path) -> None:
    from agvpm_bringup.config import default_params_file
    from agvpm_bringup.tools.launch import params_file_problem
    assert params_file_problem(default_params_file()) is None
    path = tmp_path / 'ns.yaml'
    path.write_text('agv1:\n  agv_driver:\n    ros__parameters:\n      agv: 1\n'
                    '/**:\n  ros__parameters: {}\n')
    assert params_file_problem(path) is None


@pytest.mark.system
@pytest.mark.parametrize('after', [0.0, 0.5, 1.5])
def test_a_launch_stopped_while_its_processes_start_prints_no_traceback(
        tmp_path: pathlib.Path, after: float) -> None:
    """Ctrl-C in the first seconds lands in the children's imports (numpy, rclpy, numba):
    with SIGINT each printed a KeyboardInterrupt traceback; the suite's processes now get
    SIGTERM, which ends a process still importing quietly and a running node cleanly."""
    proc = subprocess.Popen([sys.executable, '-m', 'agvpm_bringup.tools.launch', '--color',
                             'never', '--runs-dir', str(tmp_path / 'runs')],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    assert proc.stdout is not None
    lines: list[str] = []
    try:
        for line in proc.stdout:   # the launcher has started every process
            lines.append(line)
            if 'started observer' in line:
                break
        time.sleep(after)
        proc.send_signal(signal.SIGINT)
        try:
            out, _ = proc.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            tree = subprocess.run(['ps', '-eo', 'pid,ppid,stat,etimes,pcpu,args'],
                                  capture_output=True, text=True).stdout
            raise AssertionError('the launch did not stop within 60 s of SIGINT:\n'
                                 + ''.join(lines) + '\n' + tree) from None
    finally:
        if proc.poll() is None:   # never leave a suite behind on the tests' ROS domain
            import psutil
            for child in psutil.Process(proc.pid).children(recursive=True):
                child.kill()
            proc.kill()
            proc.communicate(timeout=30)
    out = ''.join(lines) + out
    assert proc.returncode == 0, out
    assert 'Traceback' not in out and 'KeyboardInterrupt' not in out, out
    assert 'started controller' in out


def test_a_misspelt_top_level_parameter_is_named_before_the_launch(
        tmp_path: pathlib.Path) -> None:
    """Sections are checked key by key when read, but a misspelt top-level parameter (a
    node's own) was ignored without a word: the launcher names it, with the closest one."""
    from agvpm_bringup.config import default_params_file
    from agvpm_bringup.tools.launch import unknown_parameters
    assert unknown_parameters(default_params_file()) == []
    typo = tmp_path / 'typo.yaml'
    typo.write_text(default_params_file().read_text().replace('controller_rate_hz:',
                                                              'controller_rate:'))
    (warning,) = unknown_parameters(typo)
    assert "'controller_rate' (did you mean controller_rate_hz?)" in warning, warning
    res = subprocess.run([sys.executable, '-m', 'agvpm_bringup.tools.launch', '--params',
                          str(typo), '--dry-run'], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0 and "warning: " in res.stdout and 'controller_rate' in res.stdout


def test_the_list_of_node_parameters_holds_every_declared_one() -> None:
    """NODE_PARAMETERS (the launcher's check) against the nodes' own declarations."""
    from agvpm_bringup.tools.launch import NODE_PARAMETERS
    pattern = re.compile(r"(?:parameter\(\s*self,|declare\(|declare_parameter\()\s*'([a-z_.]+)'")
    found = set()
    for path in [*(ROOT / 'src' / 'agvpm_bringup' / 'agvpm_bringup' / 'nodes').glob('*.py'),
                 *(ROOT / 'src' / 'agvpm_agv' / 'agvpm_agv' / 'nodes').glob('*.py')]:
        found |= {name.split('.')[0] for name in pattern.findall(path.read_text())}
    assert len(found) > 20, found
    assert found <= NODE_PARAMETERS, found - NODE_PARAMETERS


def test_an_unknown_maneuver_is_refused_before_anything_starts() -> None:
    """--maneuver paper3 started the whole suite, whose maneuver publisher then died."""
    res = subprocess.run([sys.executable, '-m', 'agvpm_bringup.tools.launch', '--maneuver',
                          'paper3'], capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and "invalid choice: 'paper3'" in res.stderr, res.stderr
    assert 'started' not in res.stdout


def test_env_sh_gets_the_launchers_dds_setting_by_the_same_rule() -> None:
    """``env.sh`` evaluates dds_shell_exports: the tools a user starts get what the
    launcher's processes get; once applied there is nothing more to change, and shm or an
    environment of the user's is left alone."""
    from agvpm_bringup.tools.launch import dds_environment, dds_shell_exports
    base = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST', 'PATH': '/bin'}
    want, _ = dds_environment(base)
    lines = dds_shell_exports(base).splitlines()
    got = dict(base)
    for line in lines:
        key, _, value = line.removeprefix('export ').partition('=')
        got[key] = shlex.split(value)[0]
    assert got == want and 'ROS_STATIC_PEERS' in got, lines
    assert dds_shell_exports(got) == ''
    assert dds_shell_exports({**base, 'AGVPM_DDS_TRANSPORT': 'shm'}) == ''
    assert dds_shell_exports({**base, 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET'}) == ''
    res = subprocess.run(['bash', '-c', f'source {ROOT}/env.sh && echo $FASTRTPS_DEFAULT_'
                          'PROFILES_FILE'], capture_output=True, text=True, timeout=60,
                         env={k: v for k, v in os.environ.items() if not k.startswith(
                             ('FASTRTPS', 'AGVPM_DDS', 'ROS_STATIC', 'ROS_AUTOMATIC'))})
    assert res.stdout.strip().endswith('fastdds_udp_loopback.xml'), res
