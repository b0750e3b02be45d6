"""The watchdogs of the driver (setpoint timeout) and of the controller (driver links) do not
judge on a tick that comes half a timeout late because their own process was not running:
what arrived meanwhile may still be queued behind that tick. They judge just after.

In-process, on the real node classes (no other process, no executor): the times that tell
a late tick are set by hand."""

from __future__ import annotations

import math
import time
from collections.abc import Iterator

import pytest


@pytest.fixture
def ros() -> Iterator[None]:
    import rclpy
    rclpy.init()
    try:
        yield
    finally:
        rclpy.try_shutdown()


def test_driver_watchdog_waits_for_a_punctual_tick(ros: None) -> None:
    from rclpy.serialization import serialize_message

    from agvpm_agv.nodes.agv_driver import AgvDriver
    from agvpm_msgs.msg import AgvSetpoint

    driver = AgvDriver()
    sp = serialize_message(AgvSetpoint(agv=1))   # the driver subscribes raw

    def starve(seconds: float) -> None:
        """As if the process had not run (and no setpoint had come) for ``seconds``."""
        driver.last_update = time.monotonic() - seconds
        driver.last_setpoint_time = driver._now() - seconds

    try:
        driver.on_setpoint(sp)
        driver.on_control()
        starve(1.0)
        driver.on_control()  # late: no judgement
        assert not driver.timed_out
        driver.on_control()  # punctual, and still no setpoint: stop
        assert driver.timed_out
        driver.on_setpoint(sp)  # resumes
        assert not driver.timed_out
        starve(1.0)
        driver.on_control()  # late tick
        driver.on_setpoint(sp)  # the setpoint that was queued behind it
        driver.on_control()
        assert not driver.timed_out
        # a punctual tick after a real setpoint gap stops at once
        driver.last_setpoint_time = driver._now() - 1.0
        driver.on_control()
        assert driver.timed_out
        # a driver whose every tick is late defers once only, then judges
        driver.on_setpoint(sp)
        starve(1.0)
        driver.on_control()
        assert not driver.timed_out
        starve(1.0)
        driver.on_control()
        assert driver.timed_out
    finally:
        driver.destroy_node()


def test_controller_judges_driver_links_on_a_punctual_tick(ros: None) -> None:
    from agvpm_bringup.nodes.controller import Controller

    ctl = Controller()
    try:
        now = time.monotonic()
        ctl.driver_seen = [now, now, now]
        ctl.on_tick()
        # the process did not run for 1 s; agv2's odometry is queued behind the timers
        ctl.last_tick -= 1.0
        ctl.driver_seen = [now - 1.0] * 3
        ctl.on_markers()  # late: the judgement is skipped
        assert ctl.driver_fault_reported == [False] * 3
        ctl._driver_alive(1)  # agv2's queued odometry
        ctl.on_tick()
        ctl.on_markers()  # the next judgement: agv1 and agv3 silent for more than 1 s
        assert ctl.driver_fault_reported == [True, False, True]
        assert not math.isinf(ctl.driver_seen[1])

        # a controller starved at every tick skips one judgement, never two in a row
        ctl._driver_alive(0)
        ctl._driver_alive(2)
        ctl.driver_seen = [time.monotonic() - 1.0] * 3
        ctl.last_tick -= 1.0
        ctl.on_markers()
        assert ctl.driver_fault_reported == [False] * 3
        ctl.last_tick -= 1.0
        ctl.on_markers()
        assert ctl.driver_fault_reported == [True] * 3
    finally:
        ctl.destroy_node()
