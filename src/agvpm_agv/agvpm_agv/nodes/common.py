"""Helpers shared by the agvpm nodes: dataclass parameters and the node main loop.

A frozen parameter dataclass stays the single source of truth for its parameters: its
defaults become the parameters' defaults and the ``Parameters`` section of its numpydoc
docstring their descriptions. Arrays are declared flat (ROS parameters cannot nest lists);
the dataclass reshapes and validates them. Parameters are declared with dynamic typing, so
that ``1`` in a YAML file for a float field is not a type error: the dataclass checks types
and ranges itself.
"""

from __future__ import annotations

import dataclasses
import faulthandler
import os
import re
import signal
import sys
from collections.abc import Callable
from typing import Any

import numpy as np
import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy._rclpy_pybind11 import RCLError
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions


def field_descriptions(cls: type) -> dict[str, str]:
    """Field name -> first sentence of its entry in the numpydoc ``Parameters`` section."""
    doc = cls.__doc__ or ''
    out: dict[str, str] = {}
    lines = doc.splitlines()
    for i, line in enumerate(lines):
        m = re.match(r'^\s*([a-z_][a-z0-9_, ]*) : (.*)$', line)
        if not m:
            continue
        text = []
        for nxt in lines[i + 1:]:
            if not nxt.strip() or re.match(r'^\s*[a-z_][a-z0-9_, ]* : ', nxt):
                break
            text.append(nxt.strip())
        desc = ' '.join(text)
        for name in m.group(1).split(','):
            out[name.strip()] = desc
    return out


def to_ros(value: Any) -> Any:
    """A dataclass field value as a ROS parameter value (flat lists, plain scalars)."""
    if value is None:
        return None
    if isinstance(value, np.ndarray):
        return [float(v) for v in value.ravel()]
    if isinstance(value, (tuple, list)):
        return [float(v) for v in np.asarray(value, dtype=float).ravel()]
    if isinstance(value, np.generic):
        return value.item()
    return value


def declare_dataclass(node: Node, prefix: str, cls: type, default: Any = None) -> dict[str, Any]:
    """Declare ``<prefix>.<field>`` for every field of ``cls``; return their current values.

    Parameters
    ----------
    node : rclpy.node.Node
        Node to declare the parameters on.
    prefix : str
        Parameter namespace, e.g. ``'agv'``.
    cls : type
        Frozen dataclass whose no-argument instance gives the defaults.
    default : object, optional
        Instance to take the defaults from instead of ``cls()``.

    Returns
    -------
    dict
        Field name -> parameter value (None for unset optional fields), ready for
        ``cls.from_dict``.
    """
    default = cls() if default is None else default
    descriptions = field_descriptions(cls)
    values: dict[str, Any] = {}
    for field in dataclasses.fields(cls):
        name = f'{prefix}.{field.name}'
        descriptor = ParameterDescriptor(
            description=descriptions.get(field.name, field.name), dynamic_typing=True)
        param = node.declare_parameter(name, to_ros(getattr(default, field.name)), descriptor)
        values[field.name] = param.value
    return values


#: environment variable choosing the executor of :func:`run_node`: ``events`` (default) or
#: ``single`` (rclpy's SingleThreadedExecutor)
EXECUTOR_ENV = 'AGVPM_EXECUTOR'


def make_executor(kind: str | None = None) -> Executor:
    """The executor the agvpm nodes spin in.

    ``events`` (default): rclpy's EventsExecutor (``rclpy.experimental``, C++, event queue
    and timer manager, shipped with Jazzy's rclpy 7.1). It costs about 40 us of CPU per
    received message where the SingleThreadedExecutor costs about 230 us on this hardware
    (a wait set rebuilt in Python for every callback), which decides whether a driver keeps
    up with 1000 Hz setpoints on a small computer. Callbacks run one at a time in the
    spinning thread, as with the SingleThreadedExecutor. ``single``: rclpy's
    SingleThreadedExecutor, the conservative choice if the experimental executor misbehaves
    on a platform. Chosen by ``kind`` or else the ``AGVPM_EXECUTOR`` environment variable.
    """
    kind = (kind or os.environ.get(EXECUTOR_ENV) or 'events').strip().lower()
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor()
    if kind == 'single':
        return SingleThreadedExecutor()
    raise ValueError(f'{EXECUTOR_ENV} must be "events" or "single", not {kind!r}')


#: seconds the node's destruction at shutdown may take before the process ends regardless
CLEANUP_TIMEOUT = 5.0
#: s after start-up when a node checks that no other node of its name is on the graph
DUPLICATE_CHECK_AFTER = 3.0


#: where run_node is: 'start' (building the node), 'spin', 'stop' (destroying it)
_phase = 'start'
_stop_requested = False


def _on_stop_signal(signum: int, frame: Any) -> None:
    """SIGINT and SIGTERM of a node process (rclpy installs no handler of its own here).

    While the node spins, the signal only ends the spin loop after the callback running now;
    the node is destroyed and the context shut down after that, so no callback runs into an
    invalid context. (With rclpy's handlers the context went down under a running callback,
    whose next publish failed, and Python's KeyboardInterrupt landed in whichever callback
    ran next: the EventsExecutor logged either as FATAL with a traceback, at the end of
    normal runs.) While the node is being built the signal ends it as Ctrl-C does; while it
    is destroyed, the signal is ignored (the cleanup watchdog bounds that phase).
    """
    global _stop_requested
    if _phase == 'start':
        raise KeyboardInterrupt
    _stop_requested = True


def help_requested(args: list[str] | None, prog: str, doc: str | None) -> bool:
    """Print a node's usage and return True when ``args`` (``sys.argv`` if None) ask for
    ``-h``/``--help`` before any ``--ros-args``: a node started to read its help must not
    start driving anything."""
    argv = list(sys.argv if args is None else args)[1:]
    if '--ros-args' in argv:
        argv = argv[:argv.index('--ros-args')]
    if not {'-h', '--help'} & set(argv):
        return False
    print(f'usage: agvpm {prog} [--ros-args [-p NAME:=VALUE ...] [--params-file FILE] '
          '[-r __ns:=/NS] ...]\n')
    print((doc or '').strip())
    print('\nParameters, topics, frames and units: README.md (Parameters); the suite\'s '
          'parameter file: share/agvpm_bringup/config/agvpm.yaml.')
    return True


def warn_if_not_alone(node: Node, after: float = DUPLICATE_CHECK_AFTER) -> None:
    """``after`` s from now (discovery has settled by then), log an error if the graph holds
    another node of this node's name and namespace: two controllers (or two drivers of one
    AGV) on one ROS domain would drive the same AGVs. Only logged, never refused: a process
    killed a moment ago stays on the graph until its DDS lease (20 s) runs out, and its
    restart must run."""
    def check() -> None:
        timer.cancel()
        me = (node.get_name(), node.get_namespace())
        same = sum(1 for entry in node.get_node_names_and_namespaces() if entry == me)
        if same > 1:
            full = f'{me[1].rstrip("/")}/{me[0]}'
            domain = os.environ.get('ROS_DOMAIN_ID', '0')
            node.get_logger().error(
                f'{same - 1} other {full} on ROS domain {domain} (or one that ended less than '
                f'20 s ago): two would drive the same AGVs; stop the other suite or give '
                f'each its own ROS_DOMAIN_ID')
    timer = node.create_timer(after, check)


def run_node(factory: Callable[[], Node], name: str, args: list[str] | None = None,
             prog: str | None = None) -> int:
    """Run a node the Jazzy way: init, spin until Ctrl-C or shutdown, destroy, try_shutdown.

    The node spins in :func:`make_executor`'s executor. A ``ValueError`` from the node's
    constructor (bad parameters) is printed as one line and gives exit status 2, not a
    traceback. A shutdown that arrives while the node is still being built (SIGINT/SIGTERM
    during start-up) ends quietly with status 0. SIGINT and SIGTERM are handled here
    (:func:`_on_stop_signal`), not by rclpy.
    """
    global _phase, _stop_requested
    if help_requested(args, prog or name, sys.modules[factory.__module__].__doc__):
        return 0
    _phase, _stop_requested = 'start', False
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, _on_stop_signal)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    try:
        executor = make_executor()
        node = factory()
        executor.add_node(node)
        # spin_once in a Python loop, not spin(): the EventsExecutor's spin() runs in C++
        # and returns only at shutdown; a stop signal is seen within the timeout
        _phase = 'spin'
        while rclpy.ok() and not _stop_requested:
            executor.spin_once(timeout_sec=0.2)
    except ValueError as exc:
        print(f'{name}: {exc}', file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (RCLError, RuntimeError):
        # the context shut down from elsewhere under a running callback; that is the
        # shutdown, not an error
        if rclpy.ok():
            raise
    finally:
        _phase = 'stop'
        # (no executor.shutdown(): the EventsExecutor's blocks once the context is down)
        # Destroying the node, or the executor as the interpreter ends, can hang spinning a
        # core (seen: drivers left behind at 60-75 % of a core for an hour after their
        # launcher went, in rclpy's EventHandler.__exit__). Past CLEANUP_TIMEOUT the process
        # ends anyway (faulthandler's watchdog is a C thread: it needs no GIL), with the
        # stacks on stderr and status 1. Left armed: the process is ending.
        faulthandler.dump_traceback_later(CLEANUP_TIMEOUT, exit=True)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
