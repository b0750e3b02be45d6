"""SIGKILL of the recorder mid-run: the file on disk is readable up to its last complete chunk,
what is lost is bounded by the chunk interval, and ``agvpm bag recover`` makes a bag that
``rosbags`` reads. The truncated file is read with the ``mcap`` library's own stream reader."""

from __future__ import annotations

import json
import os
import pathlib
import signal
import subprocess
import sys
import time

import pytest
from mcap.records import Message
from mcap.stream_reader import StreamReader
from rosbags.highlevel import AnyReader
from test_bag_support import INDEXED_PUBLISHER, run_tool, typestore

from agvpm_testing import Procs

pytestmark = pytest.mark.system

RATE = 200.0  # Hz
COUNT = 1400  # 7 s of messages
CHUNK_INTERVAL = 0.5  # s, the recorder's default
WAIT = 0.1  # s, the recorder's longest wait between chunk checks


def _mcap_prefix(path: pathlib.Path) -> tuple[list[Message], str]:
    """Messages the mcap stream reader yields before the truncated end, and how it ended."""
    messages: list[Message] = []
    with open(path, 'rb') as f:
        try:
            for record in StreamReader(f).records:
                if isinstance(record, Message):
                    messages.append(record)
        except Exception as exc:  # noqa: BLE001  (the reader fails at the cut, as it should)
            return messages, type(exc).__name__
    return messages, 'complete'


def test_sigkill_loses_at_most_the_open_chunk_and_recover_repairs(
        procs: Procs, tmp_path: pathlib.Path) -> None:
    bag = tmp_path / 'killed'
    log = open(tmp_path / 'recorder.log', 'w')  # noqa: SIM115
    rec = procs.start([sys.executable, '-m', 'agvpm_bringup.tools.record', '-o', str(bag),
                       '/platform/command'], stdout=log, stderr=subprocess.STDOUT)
    pub = procs.start([sys.executable, '-c', INDEXED_PUBLISHER, '/platform/command', str(RATE),
                       str(COUNT)], stdout=subprocess.PIPE)
    path = bag / 'killed_0.mcap'
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and (not path.exists() or path.stat().st_size < 2_000):
        time.sleep(0.05)
    time.sleep(2.3)  # some chunks later, somewhere inside one
    t_kill = time.monotonic_ns()
    os.killpg(rec.pid, signal.SIGKILL)
    rec.wait(timeout=10)
    out, _ = pub.communicate(timeout=60)
    sent = {int(i): t for i, t in json.loads(out).items()}
    before_kill = sorted(i for i, t in sent.items() if t < t_kill)
    assert len(before_kill) > 2 * RATE
    assert not (bag / 'metadata.yaml').exists()

    messages, ending = _mcap_prefix(path)
    assert ending != 'complete'
    store = typestore()
    xs = [store.deserialize_cdr(bytes(m.data), 'agvpm_msgs/msg/PlatformCommand')
          .pose.position.x for m in messages]
    assert xs == [float(i) for i in range(len(xs))]  # a gap-free prefix of what was sent
    lost = len(before_kill) - len(xs)
    bound = int(RATE * (CHUNK_INTERVAL + WAIT + 0.2))
    print(f'\nSIGKILL: {len(before_kill)} published before the kill, {len(xs)} readable, '
          f'{lost} lost (bound {bound} = {RATE:.0f} Hz x {CHUNK_INTERVAL + WAIT + 0.2:.1f} s)')
    assert 0 <= lost <= bound

    for tool_args in (('agvpm_bringup.tools.play', str(bag), '--wait-subscribers', '0'),
                      ('agvpm_bringup.tools.bag', 'info', str(bag))):
        res = run_tool(*tool_args)
        assert res.returncode == 1
        assert 'Traceback' not in res.stderr
        (line,) = res.stderr.strip().splitlines()
        assert 'truncated' in line and 'agvpm bag recover' in line

    res = run_tool('agvpm_bringup.tools.bag', 'recover', str(bag))
    assert res.returncode == 0, res.stderr
    assert (bag / 'metadata.yaml').exists() and (bag / 'killed_0.mcap.truncated').exists()
    with AnyReader([bag], default_typestore=store) as reader:
        got = [reader.deserialize(raw, c.msgtype).pose.position.x
               for c, _t, raw in reader.messages()]
    assert got == xs
    assert run_tool('agvpm_bringup.tools.bag', 'info', str(bag)).returncode == 0
