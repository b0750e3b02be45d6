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


_spinning = False
_interrupted = False


def _on_sigint(signum: int, frame: Any) -> None:
    """Python's SIGINT handler (rclpy's own, in C, calls it after its own work). While the
    node spins it only ends the spin loop (after the callback running now): raising
    KeyboardInterrupt, as Python's default handler does, lands in whichever callback runs
    then, and the EventsExecutor logs that as a FATAL error with a traceback (seen at the
    end of normal runs, two processes in four). Before the spin loop it raises as the
    default handler does."""
    global _interrupted
    if not _spinning:
        raise KeyboardInterrupt
    _interrupted = True


def run_node(factory: Callable[[], Node], name: str, args: list[str] | None = None) -> int:
    """Run a node the Jazzy way: init, spin until Ctrl-C or shutdown, destroy, try_shutdown.

    The node spins in :func:`make_executor`'s executor. A ``ValueError`` from the node's
    constructor (bad parameters) is printed as one line and gives exit status 2, not a
    traceback. A shutdown that arrives while the node is still being built (SIGINT/SIGTERM
    during start-up) ends quietly with status 0.
    """
    global _spinning, _interrupted
    signal.signal(signal.SIGINT, _on_sigint)    # before rclpy.init: rclpy's calls it
    _interrupted = False
    rclpy.init(args=args)
    node = None
    try:
        executor = make_executor()
        node = factory()
        executor.add_node(node)
        # spin_once in a Python loop, not spin(): the EventsExecutor's spin() runs in C++
        # and does not return when the signal handler shuts the context down
        _spinning = True
        while rclpy.ok() and not _interrupted:
            executor.spin_once(timeout_sec=0.2)
    except ValueError as exc:
        print(f'{name}: {exc}', file=sys.stderr)
        return 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (RCLError, RuntimeError):
        # a callback that was running when Ctrl-C shut the context down fails on its next
        # rcl call; that is the shutdown, not an error
        if rclpy.ok():
            raise
    finally:
        _spinning = False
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
