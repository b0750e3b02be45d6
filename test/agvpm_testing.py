"""Helpers for the agvpm system tests: an isolated ROS domain per test run and managed
subprocesses that are always cleaned up."""

from __future__ import annotations

import os
import pathlib
import signal
import subprocess
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]

# One ROS domain per pytest run (two runs on one machine never hear each other), and only
# loopback discovery.
os.environ.setdefault('ROS_DOMAIN_ID', str(1 + (os.getpid() % 200)))
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'


class Procs:
    """Start processes in their own process group; kill every one at teardown."""

    def __init__(self) -> None:
        self.procs: list[subprocess.Popen[str]] = []

    def start(self, args: list[str], **kw: object) -> subprocess.Popen[str]:
        kw.setdefault('stdout', subprocess.PIPE)
        kw.setdefault('stderr', subprocess.STDOUT)
        proc = subprocess.Popen(args, text=True, start_new_session=True, **kw)  # type: ignore[call-overload]
        self.procs.append(proc)
        return proc

    def python(self, module: str, *args: str, **kw: object) -> subprocess.Popen[str]:
        return self.start([sys.executable, '-m', module, *args], **kw)

    def stop_all(self) -> None:
        for proc in self.procs:
            if proc.poll() is None:
                try:
                    os.killpg(proc.pid, signal.SIGINT)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + 5.0
        for proc in self.procs:
            try:
                proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(proc.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                proc.wait()
