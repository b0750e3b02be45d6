"""What the command-line tools share that has nothing to do with ROS."""

from __future__ import annotations

import functools
import os
import sys
from collections.abc import Callable
from typing import TypeVar

F = TypeVar('F', bound=Callable[..., int])

#: the maneuver publisher's maneuvers (here, not in its rclpy module: the launcher and the
#: demo check a name before anything starts, without importing rclpy)
MANEUVERS = ('paper1', 'paper2', 'segment')


def closed_stdout_is_fine(main: F) -> F:
    """``main`` ends with status 0 when its reader goes away (``agvpm bag info B | head``)
    instead of a BrokenPipeError traceback (the recipe of Python's signal documentation:
    stdout is pointed at /dev/null so that the interpreter's final flush fails no more)."""
    @functools.wraps(main)
    def wrapper(*args: object, **kwargs: object) -> int:
        try:
            return main(*args, **kwargs)
        except BrokenPipeError:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
            return 0
    return wrapper  # type: ignore[return-value]
