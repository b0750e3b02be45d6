"""``agvpm launch``: bring up the agvpm suite, each node a separate OS process.

Usage: ``agvpm launch [--params FILE] [--only NAMES] [--maneuver paper1|paper2|NAME]
[--rate HZ] [--no-record] [--runs-dir runs] [--exit-after-maneuver] [--domain-id N]
[--respawn NAMES]``.

The processes are those of the suite table: ``controller``, ``agv1``, ``agv2``, ``agv3``,
``observer``, ``maneuver`` (with ``--maneuver``) and ``recorder`` (unless ``--no-record``;
the bag goes to ``<runs-dir>/<UTC timestamp>/bag``). Each is given the parameter file and
the launcher's environment, and each line it prints is shown prefixed with ``[name]``
(coloured on a terminal). Ctrl-C or SIGTERM stops them all: its stop signal to each (SIGTERM
for the suite's own processes, which they handle as SIGINT; SIGINT for those of a
``--table``), then SIGTERM, then SIGKILL after timeouts. When one of them exits, the
launcher reports which and with what code and stops the others (``--respawn NAMES``
restarts those instead, with a growing back-off; a maneuver publisher that ends with code 0
has simply finished). ``--only agv2,agv3`` starts a subset, e.g. the drivers on another
machine of the same ROS domain.

A respawned recorder writes a new bag beside the old one: ``<run_dir>/bag`` first, then
``<run_dir>/bag.1``, ``bag.2``, ... (the first free name), because the bag writer refuses a
directory that holds a bag already, and the bag of a recorder that was killed is left as it
is, to be repaired with ``agvpm bag recover <run_dir>/bag``. (In a ``--table`` file, the
entry key ``"output_dir"`` names the word of ``cmd`` that is replaced so on a restart.)

DDS transport (``--dds-transport``, default ``$AGVPM_DDS_TRANSPORT`` or ``udp``): with
``udp``, when the processes would run with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and no
static peer but this machine (env.sh's default), they get the shipped Fast DDS profile
``share/agvpm_bringup/config/fastdds_udp_loopback.xml``: UDP on the loopback interface only,
no shared memory, no data sharing. (A SIGKILLed process sometimes stalls its peers on Fast
DDS's shared-memory transport for seconds, long enough for the drivers' setpoint watchdog to
stop the AGVs; see :func:`dds_environment`.) ``shm`` keeps Fast DDS's defaults. An
environment that already chooses the transport (``FASTRTPS_DEFAULT_PROFILES_FILE``,
``FASTDDS_DEFAULT_PROFILES_FILE``, ``FASTDDS_BUILTIN_TRANSPORTS``), another discovery range
or static peers on other machines, or another RMW is left as it is.

The launcher is plain process management: it does not import rclpy. Children run in their
own process groups (a signal reaches a child's own subprocesses too) and, on Linux, receive
SIGTERM if the launcher itself dies.

Exit status: 0 after a requested stop (Ctrl-C, SIGTERM) or, with ``--exit-after-maneuver``,
when the maneuver publisher ended with code 0; 1 when a process died or the maneuver
publisher failed; 2 for usage errors.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import importlib.util
import json
import os
import pathlib
import shlex
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import IO, Any

from agvpm_bringup.tools.cli import MANEUVERS
from agvpm_bringup.tools.rosutil import CONTROLLER_NODE, RECORDER_NAME

PACKAGE = 'agvpm_bringup'
RECORDER_MODULE = 'agvpm_bringup.tools.record'
MANEUVER = 'maneuver'
RECORDER = 'recorder'
RECORDER_NODE = '/' + RECORDER_NAME
RECORDER_WAIT_TOPICS = (*(f'/agv{i}/setpoint' for i in (1, 2, 3)),
                        *(f'/agv{i}/torque' for i in (1, 2, 3)))
# Back-off of --respawn: first delay, growth factor, cap [s]; a process that ran at least
# RESPAWN_STABLE s counts as healthy again and restarts after the first delay.
RESPAWN_DELAY = 1.0
RESPAWN_FACTOR = 2.0
RESPAWN_MAX_DELAY = 30.0
RESPAWN_STABLE = 30.0
_COLOURS = ('36', '33', '32', '35', '34', '31', '96', '93', '92', '95', '94', '91')


@dataclasses.dataclass(frozen=True)
class ProcessSpec:
    """One process of the launch table.

    Parameters
    ----------
    name : str
        Short name, shown as the ``[name]`` prefix and used by ``--only``/``--respawn``.
    argv : tuple of str
        Command line (``argv[0]`` looked up in ``PATH``).
    module : str or None
        Python module the command runs (``python -m module``), checked for existence
        before anything is started; None for other commands.
    may_finish : bool
        True when ending with code 0 is this process finishing its job (the maneuver
        publisher), not a failure.
    stop_last : bool
        Stopped after all the others (the recorder, so it records the shutdown).
    env : mapping of str to str
        Extra environment variables for this process.
    output_dir : str or None
        A word of ``argv`` that is a directory the process creates and will not reuse (the
        recorder's bag, ``-o DIR``): the n-th restart gets ``DIR.n`` instead, or the next
        free ``DIR.<k>`` (see :meth:`restart_argv`).
    stop_signal : str
        The first signal of a stop (then SIGTERM, then SIGKILL, after timeouts). SIGINT by
        default; the suite's own processes get SIGTERM, which they handle as SIGINT once
        running and which, unlike SIGINT, ends a Python process still importing its
        modules without a KeyboardInterrupt traceback (a launch stopped in its first
        second).
    """

    name: str
    argv: tuple[str, ...]
    module: str | None = None
    may_finish: bool = False
    stop_last: bool = False
    env: Mapping[str, str] = dataclasses.field(default_factory=dict)
    output_dir: str | None = None
    stop_signal: str = 'SIGINT'

    def restart_argv(self, restart: int) -> tuple[str, ...]:
        """The command line of the ``restart``-th restart (0: the first start).

        With :attr:`output_dir`, that word becomes ``<output_dir>.<k>`` with the smallest
        ``k >= restart`` whose directory does not exist yet; otherwise :attr:`argv`.
        """
        if self.output_dir is None or restart == 0:
            return self.argv
        k = restart
        while os.path.exists(f'{self.output_dir}.{k}'):
            k += 1
        new = f'{self.output_dir}.{k}'
        return tuple(new if w == self.output_dir else w for w in self.argv)


def default_params_file() -> pathlib.Path:
    """The installed ``share/agvpm_bringup/config/agvpm.yaml``."""
    from ament_index_python.packages import get_package_share_directory

    return pathlib.Path(get_package_share_directory(PACKAGE)) / 'config' / 'agvpm.yaml'


#: the Fast DDS profile of the suite on one machine, in ``share/agvpm_bringup/config``
FASTDDS_PROFILE = 'fastdds_udp_loopback.xml'
#: environment variable with the default of ``--dds-transport`` (``udp`` or ``shm``)
DDS_TRANSPORT_ENV = 'AGVPM_DDS_TRANSPORT'
DDS_TRANSPORTS = ('udp', 'shm')
_PROFILE_VARS = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')
_LOOPBACK_PEERS = ('127.0.0.1', 'localhost')


def fastdds_profile_file() -> pathlib.Path:
    """The installed ``share/agvpm_bringup/config/fastdds_udp_loopback.xml``."""
    return default_params_file().with_name(FASTDDS_PROFILE)


def _peers(env: Mapping[str, str]) -> list[str]:
    return [p.strip() for p in env.get('ROS_STATIC_PEERS', '').split(';') if p.strip()]


def dds_environment(env: Mapping[str, str], transport: str | None = None,
                    profile: str | os.PathLike[str] | None = None) -> tuple[dict[str, str], str]:
    """The environment of the suite's processes for a DDS transport, and what was chosen.

    ``transport`` ``udp`` (default: ``env[AGVPM_DDS_TRANSPORT]``, else ``udp``): for
    rmw_fastrtps_cpp with ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, no static peer but
    this machine and no transport chosen in the environment, the Fast DDS profile
    ``profile`` (default :func:`fastdds_profile_file`): UDPv4 on 127.0.0.1 only, without
    shared memory or data sharing. rmw_fastrtps_cpp replaces a profile's transports by its
    own (UDP and shared memory) for the LOCALHOST range, so the range becomes ``SUBNET``
    with ``ROS_STATIC_PEERS=127.0.0.1``; the profile's interface whitelist keeps discovery
    and data on the loopback interface, as LOCALHOST did. ``shm``: Fast DDS's defaults.

    Anything else is left alone: another RMW, another range, static peers on other
    machines (a multi-machine setup, docs/multihost.md), ``FASTDDS_BUILTIN_TRANSPORTS`` or a
    profile file of the user's. An environment made by this function (an agvpm process
    started from another, or from the system tests) is recognised: kept when nothing else
    changed, otherwise re-derived as if it still had ``LOCALHOST`` (it is marked by
    ``AGVPM_DDS_PROFILE``, the profile it set).

    Parameters
    ----------
    env : mapping
        The environment the processes would get.
    transport : str or None
        ``udp`` or ``shm``; None: ``env[AGVPM_DDS_TRANSPORT]`` or ``udp``.
    profile : path or None
        The profile of ``udp``.

    Returns
    -------
    env : dict
        The environment to start the processes with.
    description : str
        One line for the launcher's log.
    """
    out = dict(env)
    transport = (transport or out.get(DDS_TRANSPORT_ENV) or 'udp').strip().lower()
    if transport not in DDS_TRANSPORTS:
        raise ValueError(f'the DDS transport must be one of {", ".join(DDS_TRANSPORTS)}, '
                         f'not {transport!r}')
    own = os.fspath(profile) if profile is not None else None
    inherited = out.get(_PROFILE_VARS[0])
    if inherited is not None and pathlib.Path(inherited).name == FASTDDS_PROFILE \
            and out.get('AGVPM_DDS_PROFILE') == inherited:
        # made by this function before: undone, then derived again from what else is set
        consistent = (out.get('ROS_AUTOMATIC_DISCOVERY_RANGE') == 'SUBNET'
                      and _peers(out) == ['127.0.0.1'] and transport == 'udp'
                      and 'FASTDDS_BUILTIN_TRANSPORTS' not in out
                      and (own is None or own == inherited))
        if consistent:
            return out, f'UDP on the loopback interface only (Fast DDS profile {inherited})'
        for key in (_PROFILE_VARS[0], 'AGVPM_DDS_PROFILE'):
            out.pop(key, None)
        if out.get('ROS_AUTOMATIC_DISCOVERY_RANGE') == 'SUBNET' and _peers(out) == ['127.0.0.1']:
            out['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
            out.pop('ROS_STATIC_PEERS')
    defaults = 'Fast DDS defaults (shared memory between the processes of this machine)'
    if transport == 'shm':
        return out, defaults
    rmw = out.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    if rmw != 'rmw_fastrtps_cpp':
        return out, f'{rmw}: its own transport defaults'
    chosen = [k for k in (*_PROFILE_VARS, 'FASTDDS_BUILTIN_TRANSPORTS') if out.get(k)]
    if chosen:
        return out, f'as the environment chooses ({", ".join(chosen)})'
    if out.get('ROS_AUTOMATIC_DISCOVERY_RANGE', '').upper() != 'LOCALHOST' or \
            any(p not in _LOOPBACK_PEERS for p in _peers(out)):
        return out, defaults + ', for discovery beyond this machine'
    path = own if own is not None else os.fspath(fastdds_profile_file())
    out.update({_PROFILE_VARS[0]: path, 'AGVPM_DDS_PROFILE': path,
                'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET', 'ROS_STATIC_PEERS': '127.0.0.1'})
    return out, f'UDP on the loopback interface only (Fast DDS profile {path})'


def dds_shell_exports(env: Mapping[str, str] | None = None) -> str:
    """The shell lines (``export``/``unset``) that turn ``env`` (default: this process's
    environment) into :func:`dds_environment`'s: what ``env.sh`` evaluates, so that the
    tools a user starts (play, record, pub, monitor, ...) get the same DDS setting as the
    launcher's processes, by the same rule."""
    env = os.environ if env is None else env
    try:
        out, _ = dds_environment(env)
    except (OSError, ValueError, LookupError):
        return ''  # (the launcher reports a bad AGVPM_DDS_TRANSPORT itself)
    lines = [f'unset {k}' for k in env if k not in out]
    lines += [f'export {k}={shlex.quote(v)}' for k, v in out.items() if env.get(k) != v]
    return '\n'.join(lines)


def utc_run_dir(runs_dir: str | os.PathLike[str], now: datetime.datetime | None = None
                ) -> pathlib.Path:
    """``<runs_dir>/<UTC timestamp>`` (ISO 8601 basic, e.g. ``20250101T120000Z``), with a
    ``-2``, ``-3``... suffix when that directory exists already."""
    now = now or datetime.datetime.now(datetime.UTC)
    base = pathlib.Path(runs_dir) / now.strftime('%Y%m%dT%H%M%SZ')
    path, n = base, 1
    while path.exists():
        n += 1
        path = base.with_name(f'{base.name}-{n}')
    return path


def module_exists(module: str) -> bool:
    """True when ``python -m module`` would find ``module`` (without importing it)."""
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        return False


def build_table(params_file: str | os.PathLike[str], *, maneuver: str | None = None,
                rate_hz: float | None = None, record: bool = True,
                run_dir: str | os.PathLike[str] | None = None,
                python: str = sys.executable,
                recorder_module: str = RECORDER_MODULE,
                warn: Callable[[str], None] | None = None) -> list[ProcessSpec]:
    """The suite's process table (see the suite contract), in start order.

    Parameters
    ----------
    params_file : path
        ROS parameter file given to every node (``--params-file``).
    maneuver : str or None
        Maneuver for the maneuver publisher (``paper1``, ``paper2``, ...); None: no
        maneuver publisher.
    rate_hz : float or None
        Publishing rate of the maneuver publisher [Hz]; None: its parameter file / default.
    record : bool
        Include the recorder (skipped with a warning when ``recorder_module`` is missing).
    run_dir : path or None
        Directory of this run; the recorder writes the bag ``<run_dir>/bag``. Required
        when ``record``.
    python : str
        Interpreter of the Python processes.
    recorder_module : str
        Module of the recorder.
    warn : callable or None
        Called with a message when the recorder is skipped.
    """
    p = os.fspath(params_file)
    ros = ('--ros-args', '--params-file', p)
    table = []
    if record:
        if module_exists(recorder_module):
            if run_dir is None:
                raise ValueError('record needs a run_dir')
            bag = os.fspath(pathlib.Path(run_dir) / 'bag')
            table.append(ProcessSpec(RECORDER, (python, '-m', recorder_module, '-o', bag),
                                     module=recorder_module, stop_last=True, output_dir=bag,
                                     stop_signal='SIGTERM'))
        elif warn is not None:
            warn(f'recorder module {recorder_module} is not installed: not recording')
    table.append(ProcessSpec('controller', (python, '-m', 'agvpm_bringup.nodes.controller',
                                            *ros), module='agvpm_bringup.nodes.controller',
                             stop_signal='SIGTERM'))
    for i in (1, 2, 3):
        table.append(ProcessSpec(f'agv{i}', (python, '-m', 'agvpm_agv.nodes.agv_driver', *ros,
                                             '-r', f'__ns:=/agv{i}', '-p', f'agv:={i}'),
                                 module='agvpm_agv.nodes.agv_driver', stop_signal='SIGTERM'))
    table.append(ProcessSpec('observer', (python, '-m', 'agvpm_bringup.nodes.observer', *ros),
                             module='agvpm_bringup.nodes.observer', stop_signal='SIGTERM'))
    if maneuver is not None:
        argv = [python, '-m', 'agvpm_bringup.nodes.maneuver', *ros, '-p',
                f'maneuver:={maneuver}']
        if rate_hz is not None:
            argv += ['-p', f'rate_hz:={float(rate_hz)!r}']
        if any(spec.name == RECORDER for spec in table):
            # The recorder (as rosbag2) subscribes a topic once it sees a publisher of it:
            # /platform/command only after the maneuver's has appeared, the controller's
            # outputs whenever discovery shows them (seconds after the drivers at times). The
            # maneuver waits for both, so that the bag has every command and every setpoint:
            # for the recorder on /platform/command, and for a subscriber of the torques (the
            # recorder's in this suite; it subscribes all the controller's topics at once).
            argv += ['-p', f'wait_for_nodes:=[{CONTROLLER_NODE}, {RECORDER_NODE}]',
                     '-p', 'wait_for_topics:=[' + ', '.join(RECORDER_WAIT_TOPICS) + ']']
        table.append(ProcessSpec(MANEUVER, tuple(argv), module='agvpm_bringup.nodes.maneuver',
                                 may_finish=True, stop_signal='SIGTERM'))
    return table


def load_table(path: str | os.PathLike[str], substitutions: Mapping[str, str]
               ) -> list[ProcessSpec]:
    """Read a process table from a JSON file (replacing the built-in one).

    The file holds a list of objects ``{"name": ..., "cmd": [...] or "shell words",
    "may_finish": false, "stop_last": false, "env": {}, "output_dir": null}``. In every
    command word (and ``output_dir``) the tokens ``{python}``, ``{params}`` and
    ``{run_dir}`` are replaced by ``substitutions`` (plain replacement, so other braces,
    e.g. in ``python -c`` code, are left alone). ``output_dir``: see
    :attr:`ProcessSpec.output_dir`.
    """
    data = json.loads(pathlib.Path(path).read_text())
    if not isinstance(data, list):
        raise ValueError(f'{path}: a process table is a JSON list of objects')
    table = []
    for entry in data:
        if not isinstance(entry, dict) or 'name' not in entry or 'cmd' not in entry:
            raise ValueError(f'{path}: each entry needs "name" and "cmd": {entry!r}')
        cmd = entry['cmd']
        words = shlex.split(cmd) if isinstance(cmd, str) else [str(w) for w in cmd]
        output_dir = entry.get('output_dir')
        output_dir = None if output_dir is None else str(output_dir)
        for key, value in substitutions.items():
            words = [w.replace('{' + key + '}', value) for w in words]
            if output_dir is not None:
                output_dir = output_dir.replace('{' + key + '}', value)
        if output_dir is not None and output_dir not in words:
            raise ValueError(f'{path}: "output_dir" {output_dir!r} is not a word of the '
                             f'command of {entry["name"]!r}')
        table.append(ProcessSpec(str(entry['name']), tuple(words),
                                 may_finish=bool(entry.get('may_finish', False)),
                                 stop_last=bool(entry.get('stop_last', False)),
                                 env={str(k): str(v) for k, v in entry.get('env', {}).items()},
                                 output_dir=output_dir))
    return table


def select(table: Sequence[ProcessSpec], only: Iterable[str] | None) -> list[ProcessSpec]:
    """The processes of ``table`` named in ``only`` (all when None); unknown names raise."""
    if only is None:
        return list(table)
    wanted = list(dict.fromkeys(only))
    names = [spec.name for spec in table]
    unknown = [n for n in wanted if n not in names]
    if unknown:
        raise ValueError(f'unknown process name(s) {", ".join(unknown)}; '
                         f'this launch has: {", ".join(names)}')
    return [spec for spec in table if spec.name in wanted]


def describe_exit(code: int) -> str:
    """``'code 3'`` or ``'signal SIGSEGV'`` for a ``Popen.returncode``."""
    if code < 0:
        try:
            return f'signal {signal.Signals(-code).name}'
        except ValueError:
            return f'signal {-code}'
    return f'code {code}'


def _split_names(values: Sequence[str] | None) -> list[str] | None:
    if values is None:
        return None
    return [n.strip() for v in values for n in v.split(',') if n.strip()]


def _group_alive(pgid: int) -> bool:
    """True while a non-zombie process of process group ``pgid`` exists."""
    proc = pathlib.Path('/proc')
    if not proc.is_dir():
        try:
            os.killpg(pgid, 0)
            return True
        except (ProcessLookupError, PermissionError):
            return False
    for entry in proc.iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / 'stat').read_text()
        except OSError:
            continue
        fields = stat[stat.rfind(')') + 2:].split()
        if len(fields) > 2 and fields[0] != 'Z' and int(fields[2]) == pgid:
            return True
    return False


#: Run by a fresh interpreter between the fork and the real program: the death signal, then
#: exec. (Not a ``preexec_fn``: Python code run in the forked copy of a process with threads
#: -- the launcher's output readers -- can deadlock before the exec, and the launcher then
#: waits in ``Popen`` for good; Python's documentation warns of exactly that.)
_DEATH_SIGNAL_SHIM = (
    'import ctypes, os, sys\n'
    'ctypes.CDLL(None, use_errno=True).prctl(1, int(sys.argv[1]))  # PR_SET_PDEATHSIG\n'
    'if os.getppid() != int(sys.argv[2]):\n'
    '    sys.exit(0)  # the launcher died before the death signal was set\n'
    'try:\n'
    '    os.execvp(sys.argv[3], sys.argv[3:])\n'
    'except OSError as exc:\n'
    '    print(f"cannot start {sys.argv[3]}: {exc}", file=sys.stderr)\n'
    '    sys.exit(127)\n')


def _with_death_signal(argv: Sequence[str]) -> list[str]:
    """``argv`` run so that it gets SIGTERM when the launcher dies (Linux; elsewhere as it
    is): through :data:`_DEATH_SIGNAL_SHIM` in an isolated interpreter, which execs
    the program in its place (same pid, same environment)."""
    if not sys.platform.startswith('linux'):
        return list(argv)
    return [sys.executable, '-I', '-S', '-c', _DEATH_SIGNAL_SHIM, str(int(signal.SIGTERM)),
            str(os.getpid()), *argv]


class _Child:
    def __init__(self, spec: ProcessSpec, proc: subprocess.Popen[bytes],
                 reader: threading.Thread) -> None:
        self.spec = spec
        self.proc = proc
        self.reader = reader
        self.started = time.monotonic()


class Launcher:
    """Start, watch and stop the processes of a launch table.

    Parameters
    ----------
    table : sequence of ProcessSpec
        What to run, in start order.
    out : text stream
        Where the prefixed output lines go.
    colour : bool
        Colour the ``[name]`` prefixes (ANSI).
    env : mapping
        Environment of the children (``ProcessSpec.env`` is added).
    respawn : iterable of str
        Names of processes to restart when they exit.
    exit_after : str or None
        Name of the process whose exit ends the launch (status 0 if it ended with code 0).
    sigint_timeout, sigterm_timeout : float
        How long to wait after the stop signal before SIGTERM, and after SIGTERM before
        SIGKILL [s].
    respawn_delay : float
        First back-off delay of a restart [s].
    """

    def __init__(self, table: Sequence[ProcessSpec], *, out: IO[str], colour: bool,
                 env: Mapping[str, str], respawn: Iterable[str] = (),
                 exit_after: str | None = None, sigint_timeout: float = 10.0,
                 sigterm_timeout: float = 5.0, respawn_delay: float = RESPAWN_DELAY) -> None:
        self.table = list(table)
        self.out = out
        self.colour = colour
        self.env = dict(env)
        self.respawn = set(respawn)
        self.exit_after = exit_after
        self.sigint_timeout = sigint_timeout
        self.sigterm_timeout = sigterm_timeout
        self.respawn_delay = respawn_delay
        self.children: dict[str, _Child] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._hurry = threading.Event()
        self._stop_signal: str | None = None
        self._failures: dict[str, int] = {}
        self._pending: dict[str, float] = {}  # name -> monotonic time of the restart
        self._starts: dict[str, int] = {}  # name -> how often it was started
        width = max([len(s.name) for s in self.table] + [len('launch')]) + 2
        self._prefix = {}
        for k, spec in enumerate([ProcessSpec('launch', ()), *self.table]):
            text = f'[{spec.name}]'.ljust(width)
            if colour:
                code = '1' if spec.name == 'launch' else _COLOURS[(k - 1) % len(_COLOURS)]
                text = f'\x1b[{code}m{text}\x1b[0m'
            self._prefix[spec.name] = text

    # output ------------------------------------------------------------------------------
    def emit(self, name: str, line: str) -> None:
        """Write one line with the ``[name]`` prefix (thread-safe, never raises)."""
        with self._lock:
            try:
                self.out.write(f'{self._prefix.get(name, "[" + name + "]")} {line}\n')
                self.out.flush()
            except (BrokenPipeError, ValueError, OSError):
                pass

    def log(self, line: str) -> None:
        self.emit('launch', line)

    def _pump(self, name: str, stream: IO[bytes]) -> None:
        for raw in iter(stream.readline, b''):
            self.emit(name, raw.decode('utf-8', errors='replace').rstrip('\r\n'))
        stream.close()

    # processes ---------------------------------------------------------------------------
    def start(self, spec: ProcessSpec) -> None:
        env = {**self.env, **spec.env}
        restart = self._starts.get(spec.name, 0)
        argv = spec.restart_argv(restart)
        if shutil.which(argv[0], path=env.get('PATH')) is None:
            raise RuntimeError(f'cannot start {spec.name}: {argv[0]} not found or not '
                               'executable')
        try:
            proc = subprocess.Popen(_with_death_signal(argv), stdin=subprocess.DEVNULL,
                                    stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                    env=env, start_new_session=True)
        except OSError as exc:
            raise RuntimeError(f'cannot start {spec.name} ({spec.argv[0]}): {exc}') from exc
        assert proc.stdout is not None
        reader = threading.Thread(target=self._pump, args=(spec.name, proc.stdout),
                                  name=f'launch-{spec.name}', daemon=True)
        reader.start()
        self.children[spec.name] = _Child(spec, proc, reader)
        self._starts[spec.name] = restart + 1
        self.log(f'started {spec.name} (pid {proc.pid}): {_command_line(argv)}')

    def request_stop(self, signum: int, frame: Any = None) -> None:
        """Signal handler: the first signal stops the launch, later ones hurry the stop."""
        if self._stop.is_set():
            self._hurry.set()
        else:
            self._stop_signal = signal.Signals(signum).name
            self._stop.set()

    def _alive(self, child: _Child) -> bool:
        return child.proc.poll() is None or _group_alive(child.proc.pid)

    def _stop_group(self, children: list[_Child]) -> None:
        # stage 0 sends each process its own stop signal (SIGINT unless its spec says)
        stages = ((None, self.sigint_timeout), (signal.SIGTERM, self.sigterm_timeout),
                  (signal.SIGKILL, 5.0))
        alive = [c for c in children if self._alive(c)]
        for stage, timeout in stages:
            if not alive:
                return
            for c in alive:
                sig = signal.Signals[c.spec.stop_signal] if stage is None else stage
                try:
                    os.killpg(c.proc.pid, sig)
                except (ProcessLookupError, PermissionError):
                    pass
            self._hurry.clear()
            deadline = time.monotonic() + timeout
            while alive and time.monotonic() < deadline and not self._hurry.is_set():
                time.sleep(0.02)
                alive = [c for c in alive if self._alive(c)]
            if alive and stage != signal.SIGKILL:
                nxt = 'SIGTERM' if stage is None else 'SIGKILL'
                why = 'on request' if self._hurry.is_set() else f'after {timeout:g} s'
                since = ('/'.join(sorted({c.spec.stop_signal for c in alive}))
                         if stage is None else signal.Signals(stage).name)
                again = ' again' if since == nxt else ''  # (a second one hurries a stop)
                self.log(f'{", ".join(c.spec.name for c in alive)} still running {why} '
                         f'since {since}: sending {nxt}{again}')
        for c in alive:
            self.log(f'{c.spec.name} (pid {c.proc.pid}) did not stop, even on SIGKILL')

    def shutdown(self) -> None:
        """Stop every running child (the ``stop_last`` ones after the others)."""
        self._pending.clear()
        running = list(self.children.values())
        first = [c for c in running if not c.spec.stop_last]
        last = [c for c in running if c.spec.stop_last]
        for group in (first, last):
            if group:
                self._stop_group(group)
        for c in first + last:
            if c.proc.poll() is None:
                c.proc.wait()
            c.reader.join(timeout=2.0)
            if c.proc.returncode is not None:
                self.log(f'{c.spec.name} stopped ({describe_exit(c.proc.returncode)})')
        self.children.clear()

    def _on_exit(self, child: _Child) -> int | None:
        """Handle the exit of ``child``; return the launch status when the launch ends."""
        child.reader.join(timeout=2.0)
        name, code = child.spec.name, child.proc.returncode
        assert code is not None
        del self.children[name]
        if name == self.exit_after:
            if code == 0:
                self.log(f'{name} finished: ending the launch')
                return 0
            self.log(f'{name} failed ({describe_exit(code)}): ending the launch')
            return 1
        if name in self.respawn:
            ran = time.monotonic() - child.started
            n = 0 if ran >= RESPAWN_STABLE else self._failures.get(name, 0)
            delay = min(self.respawn_delay * RESPAWN_FACTOR ** n, RESPAWN_MAX_DELAY)
            self._failures[name] = n + 1
            self._pending[name] = time.monotonic() + delay
            self.log(f'{name} exited ({describe_exit(code)}) after {ran:.1f} s: '
                     f'restarting in {delay:g} s')
            return None
        if child.spec.may_finish and code == 0:
            self.log(f'{name} finished')
            return None
        self.log(f'{name} died ({describe_exit(code)}): stopping everything')
        return 1

    def run(self) -> int:
        """Start everything, supervise until a stop, then stop everything; the status."""
        status: int | None = None
        try:
            for spec in self.table:
                if self._stop.is_set():
                    break
                self.start(spec)
            while status is None and not self._stop.is_set():
                self._stop.wait(0.05)
                for child in list(self.children.values()):
                    if child.proc.poll() is not None:
                        status = self._on_exit(child)
                        if status is not None:
                            break
                now = time.monotonic()
                for name, due in list(self._pending.items()):
                    if status is None and not self._stop.is_set() and now >= due:
                        del self._pending[name]
                        self.start(next(s for s in self.table if s.name == name))
                if status is None and not self.children and not self._pending:
                    self.log('every process has finished')
                    status = 0
            if status is None:
                self.log(f'{self._stop_signal or "stop"} received: stopping everything')
                status = 0
        except RuntimeError as exc:
            self.log(f'error: {exc}')
            status = 1
        finally:
            self.shutdown()
        return status


def _command_line(argv: Sequence[str], limit: int = 160) -> str:
    """One-line, shell-quoted display of a command (``python -c`` code abbreviated)."""
    words = [shlex.quote(w) if '\n' not in w else repr(w) for w in argv]
    text = ' '.join(words)
    return text if len(text) <= limit else text[:limit - 3] + '...'


def _use_colour(choice: str, out: IO[str]) -> bool:
    if choice == 'always':
        return True
    if choice == 'never':
        return False
    return out.isatty() and not os.environ.get('NO_COLOR') and os.environ.get('TERM') != 'dumb'


#: The top-level parameters of the suite's nodes (their sections -- mechanism, platform,
#: agv, agv_limits, limits, workspace, controller -- are checked key by key when the
#: configuration is read; a misspelt top-level name would be ignored without a word).
NODE_PARAMETERS = frozenset({
    'mechanism', 'platform', 'agv', 'agv_limits', 'limits', 'workspace', 'controller',
    # controller
    'controller_rate_hz', 'markers_rate_hz', 'status_rate_hz', 'driver_timeout',
    'initial_heading_deg', 'compiled_chain',
    # agv_driver (``agv`` above: its index, besides the section)
    'control_rate_hz', 'odom_rate_hz', 'setpoint_timeout', 'position_gain',
    'cross_track_gain', 'hardware',
    # observer
    'observer_rate_hz', 'observer_max_odometry_spread_s',
    # maneuver publisher
    'maneuver', 'rate_hz', 'repeat', 'start_delay', 'wait_for_subscribers', 'duration',
    'segment', 'frame_id', 'wait_for_nodes', 'wait_for_topics',
    # every ROS node
    'use_sim_time',
})


def unknown_parameters(path: pathlib.Path) -> list[str]:
    """Warnings for the top-level parameters of ``path`` (a valid parameter file) that no
    node of the suite declares, with the closest known name."""
    import difflib

    import yaml
    with open(path, encoding='utf-8') as stream:
        data = yaml.safe_load(stream)
    out = []

    def visit(section: dict, where: str) -> None:  # type: ignore[type-arg]
        if 'ros__parameters' in section:
            for key in section['ros__parameters']:
                if str(key) not in NODE_PARAMETERS:
                    near = difflib.get_close_matches(str(key), NODE_PARAMETERS, n=1)
                    hint = f' (did you mean {near[0]}?)' if near else ''
                    out.append(f'{path}: {where}: no node of the suite has a parameter '
                               f'{key!r}{hint}; it is ignored')
            return
        for name, value in section.items():
            if isinstance(value, dict):
                visit(value, f'{where}/{name}' if where else str(name))
    visit(data, '')
    return out


def params_file_problem(path: pathlib.Path) -> str | None:
    """Why ``path`` is not a ROS parameter file every node can start with (rcl would end
    each process with a traceback), or None: YAML whose top level maps node names (or
    ``/**``) to ``{ros__parameters: {...}}``."""
    import yaml   # (not agvpm_dynamics.paramfile.load_yaml: its package pulls in numba)
    try:
        with open(path, encoding='utf-8') as stream:
            data = yaml.safe_load(stream)
    except OSError as exc:
        return str(exc)
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f' at line {mark.line + 1}, column {mark.column + 1}' if mark else ''
        what = getattr(exc, 'problem', None) or str(exc).splitlines()[0]
        return f'parameter file {path}: not valid YAML ({what}{where})'
    if not isinstance(data, dict):
        return f'parameter file {path}: top level of a parameter file must be a mapping'
    def problem(section: object, where: str) -> str | None:
        # a node's section, or a namespace holding node sections
        if not isinstance(section, dict) or not section:
            return f'{where} must hold a ros__parameters mapping'
        if 'ros__parameters' in section:
            return (None if isinstance(section['ros__parameters'], dict)
                    else f'{where}: ros__parameters must be a mapping')
        for key, value in section.items():
            found = problem(value, f'{where}/{key}' if where else str(key))
            if found is not None:
                return found
        return None
    found = problem(data, '')
    return None if found is None else (f'parameter file {path}: {found} (see '
                                       'share/agvpm_bringup/config/agvpm.yaml)')


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='agvpm launch', description=__doc__.splitlines()[0])
    parser.add_argument('--params', metavar='FILE',
                        help='ROS parameter file for every node '
                             '(default: share/agvpm_bringup/config/agvpm.yaml)')
    parser.add_argument('--only', action='append', metavar='NAMES',
                        help='start only these processes (comma list, e.g. agv2,agv3)')
    parser.add_argument('--maneuver', metavar='NAME', choices=MANEUVERS,
                        help='also run the maneuver publisher with this maneuver '
                             f'({", ".join(MANEUVERS)})')
    parser.add_argument('--rate', type=float, metavar='HZ',
                        help='publishing rate of the maneuver publisher [Hz]')
    parser.add_argument('--no-record', action='store_true', help='do not start the recorder')
    parser.add_argument('--runs-dir', default='runs',
                        help='the recorder writes RUNS_DIR/<UTC timestamp>/bag (default runs)')
    parser.add_argument('--exit-after-maneuver', action='store_true',
                        help='end the launch (status 0) when the maneuver publisher exits')
    parser.add_argument('--domain-id', type=int, metavar='N',
                        help='ROS_DOMAIN_ID of the processes (default: inherited)')
    parser.add_argument('--respawn', action='append', metavar='NAMES',
                        help='restart these processes when they exit (comma list)')
    parser.add_argument('--sigint-timeout', type=float, default=10.0, metavar='S',
                        help='wait S s after the stop signal (SIGINT; SIGTERM for the suite\'s '
                        'processes) before SIGTERM (default 10)')
    parser.add_argument('--sigterm-timeout', type=float, default=5.0, metavar='S',
                        help='wait S s after SIGTERM before SIGKILL (default 5)')
    parser.add_argument('--respawn-delay', type=float, default=RESPAWN_DELAY, metavar='S',
                        help=f'first restart delay, doubling up to {RESPAWN_MAX_DELAY:g} s')
    parser.add_argument('--color', '--colour', choices=('auto', 'always', 'never'),
                        default='auto', help='colour the [name] prefixes (auto: on a terminal)')
    parser.add_argument('--table', metavar='JSON',
                        help='process table replacing the built-in one (list of {"name", '
                             '"cmd", "may_finish", "stop_last", "env"}; {python}, {params} '
                             'and {run_dir} are substituted)')
    parser.add_argument('--dds-transport', choices=DDS_TRANSPORTS,
                        default=os.environ.get(DDS_TRANSPORT_ENV) or 'udp',
                        help='udp: on this machine only (LOCALHOST), UDP on the loopback '
                             'interface without shared memory (the shipped Fast DDS profile); '
                             f'shm: Fast DDS defaults (default: ${DDS_TRANSPORT_ENV} or udp)')
    parser.add_argument('--dry-run', action='store_true',
                        help='print the commands and exit')
    args = parser.parse_args(argv)
    out = sys.stdout

    def fail(message: str) -> int:
        print(f'agvpm launch: {message}', file=sys.stderr)
        return 2

    if args.domain_id is not None and not 0 <= args.domain_id <= 232:
        return fail('--domain-id must be in 0..232')
    if args.rate is not None and args.rate <= 0.0:
        return fail('--rate must be positive')
    if args.params:
        params = pathlib.Path(args.params).expanduser().resolve()
    else:
        try:
            params = default_params_file()
        except Exception as exc:  # PackageNotFoundError, a missing index, ...
            return fail(f'cannot find the default parameter file ({exc}); source env.sh '
                        'or give --params')
    if not params.is_file():
        return fail(f'parameter file {params} does not exist')
    problem = params_file_problem(params)
    if problem is not None:
        return fail(problem)
    run_dir = utc_run_dir(args.runs_dir).resolve()
    only = _split_names(args.only)
    warnings: list[str] = [] if args.table else unknown_parameters(params)
    try:
        if args.table:
            table = load_table(args.table, {'python': sys.executable, 'params': str(params),
                                            'run_dir': str(run_dir)})
        else:
            table = build_table(params, maneuver=args.maneuver, rate_hz=args.rate,
                                record=not args.no_record, run_dir=run_dir,
                                warn=warnings.append)
        table = select(table, only)
    except (OSError, ValueError) as exc:
        return fail(str(exc))
    if not table:
        return fail('nothing to launch')
    names = [s.name for s in table]
    respawn = _split_names(args.respawn) or []
    if unknown := [n for n in respawn if n not in names]:
        return fail(f'--respawn: not launched: {", ".join(unknown)}')
    if args.exit_after_maneuver and MANEUVER not in names:
        return fail('--exit-after-maneuver needs the maneuver publisher (give --maneuver)')
    missing = [f'{s.name} ({s.module})' for s in table
               if s.module is not None and not module_exists(s.module)]
    if args.dry_run:
        for w in warnings:
            print(f'warning: {w}', file=out)
        for spec in table:
            print(f'{spec.name}: {shlex.join(spec.argv)}', file=out)
        if missing:
            print(f'missing modules: {", ".join(missing)}', file=out)
        return 0
    if missing:
        return fail(f'module not found for {", ".join(missing)}: is the workspace built '
                    '(make setup) and env.sh sourced?')

    colour = _use_colour(args.color, out)
    try:
        env, dds = dds_environment(os.environ, args.dds_transport)
    except (OSError, ValueError, LookupError) as exc:
        return fail(f'--dds-transport {args.dds_transport}: {exc}')
    env['PYTHONUNBUFFERED'] = '1'
    env.setdefault('RCUTILS_COLORIZED_OUTPUT', '1' if colour else '0')
    if args.domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(args.domain_id)
    launcher = Launcher(table, out=out, colour=colour, env=env, respawn=respawn,
                        exit_after=MANEUVER if args.exit_after_maneuver else None,
                        sigint_timeout=args.sigint_timeout,
                        sigterm_timeout=args.sigterm_timeout,
                        respawn_delay=args.respawn_delay)
    for w in warnings:
        launcher.log(f'warning: {w}')
    launcher.log(f'params {params}; ROS_DOMAIN_ID {env.get("ROS_DOMAIN_ID", "0 (unset)")}'
                 + (f'; recording into {run_dir}' if RECORDER in names else ''))
    launcher.log(f'DDS transport: {dds}')
    for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(signum, launcher.request_stop)
    return launcher.run()


if __name__ == '__main__':
    sys.exit(main())
