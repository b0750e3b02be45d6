"""The nodes' executor (``AGVPM_EXECUTOR``): both choices run the node's timers and end it
cleanly on SIGINT and SIGTERM; a wrong value is a one-line error.

rclpy's EventsExecutor (the default) runs its ``spin()`` in C++, which does not return when
the signal handler shuts the context down: a node spun that way hangs on Ctrl-C. The nodes
spin it with ``spin_once`` in a Python loop instead; this test would hang (and fail on its
deadline) if that regressed.
"""

from __future__ import annotations

import os
import signal
import time

import pytest

from agvpm_testing import Procs, RosProbe

pytestmark = pytest.mark.system


def _wait_log(procs: Procs, proc, text: str, timeout: float) -> bool:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        if text in procs.log(proc):
            return True
        time.sleep(0.05)
    return False


@pytest.mark.parametrize('kind', ['events', 'single'])
@pytest.mark.parametrize('sig', [signal.SIGINT, signal.SIGTERM])
def test_node_runs_and_stops_on_a_signal(procs: Procs, kind: str, sig: int) -> None:
    from diagnostic_msgs.msg import DiagnosticArray
    env = dict(os.environ, AGVPM_EXECUTOR=kind)
    probe = RosProbe({'/diagnostics': DiagnosticArray}, name=f'executor_probe_{kind}')
    try:
        proc = procs.python('agvpm_bringup.nodes.controller', env=env)
        assert _wait_log(procs, proc, 'waiting for /platform/command', 60.0), procs.log(proc)
        # its 1 Hz diagnostics timer runs in this executor
        assert probe.wait_for(lambda: any(
            s.name == 'agvpm: motion_base_controller'
            for m in probe.get('/diagnostics') for s in m.status), 10.0), procs.log(proc)
    finally:
        probe.close()
    t0 = time.monotonic()
    proc.send_signal(sig)
    try:
        code = proc.wait(timeout=10.0)
    except Exception:  # noqa: BLE001
        pytest.fail(f'{kind}: the node did not end within 10 s of signal {sig}')
    print(f'\n{kind}, signal {sig}: ended in {time.monotonic() - t0:.2f} s')
    assert code == 0, procs.log(proc)
    assert 'Traceback' not in procs.log(proc), procs.log(proc)


def test_unknown_executor_is_a_one_line_error(procs: Procs) -> None:
    proc = procs.python('agvpm_agv.nodes.agv_driver', env=dict(os.environ, AGVPM_EXECUTOR='x'))
    assert proc.wait(timeout=60.0) == 2
    log = procs.log(proc)
    assert 'AGVPM_EXECUTOR must be "events" or "single"' in log and 'Traceback' not in log, log
