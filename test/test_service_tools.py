"""``agvpm stop`` and ``agvpm resume`` against the running controller: the soft stop is
requested and reported on ``/platform/status``, resume clears it; without a controller the
tools say so and exit 2."""

from __future__ import annotations

import subprocess

import pytest

from agvpm_testing import Procs, RosProbe

pytestmark = pytest.mark.system


def _tool(procs: Procs, name: str, *args: str) -> tuple[int, str, str]:
    proc = procs.python('agvpm_bringup.tools.service', name, *args, stdout=subprocess.PIPE,
                        stderr=subprocess.PIPE)
    out, err = proc.communicate(timeout=60)
    return proc.returncode, out, err


def test_stop_and_resume_through_the_tools(procs: Procs) -> None:
    from agvpm_msgs.msg import MotionBaseStatus
    code, _out, err = _tool(procs, 'stop', '--timeout', '1')
    assert code == 2 and 'no /platform/stop service' in err, err

    launch = procs.python('agvpm_bringup.tools.launch', '--no-record', '--color', 'never',
                          '--only', 'controller')
    probe = RosProbe({'/platform/status': MotionBaseStatus})
    try:
        assert probe.wait_for(lambda: 'waiting for /platform/command' in procs.log(launch),
                              60.0), procs.log(launch)
        code, out, err = _tool(procs, 'stop', '--timeout', '20')
        assert code == 0, (out, err)
        assert out.strip() == 'agvpm stop: ok: soft stop'
        assert probe.wait_for(lambda: any(m.code == 'stop_requested' and m.state == 3
                                          for m in probe.get('/platform/status')), 10.0)
        code, out, err = _tool(procs, 'resume', '--timeout', '20')
        assert code == 0, (out, err)
        assert 'agvpm resume: ok: resumed' in out
        assert probe.wait_for(lambda: probe.get('/platform/status')[-1].code
                              == 'resume_requested', 10.0), [
            m.code for m in probe.get('/platform/status')]
    finally:
        probe.close()
