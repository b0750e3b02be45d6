"""The controller's topics as a bag: :class:`ControllerBagWriter` turns the windows of
:func:`agvpm_bringup.offline.analysis.analyze` into the messages the live motion-base
controller publishes, written with :class:`agvpm_bringup.offline.bagfast.BlockBagWriter`.

Per command, in the controller's publishing order: ``/agv<i>/torque``
(``agvpm_msgs/AgvTorque``) and ``/agv<i>/leg_load`` (``LegLoad``) for i = 1..3, then
``/agv<i>/setpoint`` (``AgvSetpoint``, mode TRACK) -- only for commands the controller
executes -- then ``/platform/status`` (``MotionBaseStatus``) for every command. Every header
stamp is the command's stamp (the live status carries its publication time instead), the
frame ``world``; log time is the command's receive time in the input bag, publish time the
stamp. The input commands are copied to ``/platform/command`` (re-serialized from their
decoded fields: same values, zeroed padding) unless ``copy_input`` is off.
"""

from __future__ import annotations

import os
import queue
import threading
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agvpm_bringup.offline.analysis import Analysis, Window
from agvpm_bringup.offline.bagfast import BlockBagWriter
from agvpm_bringup.offline.cdr import MessageLayout
from agvpm_bringup.tools.bagio import msgdef
from agvpm_bringup.tools.bagio import qos as bagqos
from agvpm_bringup.tools.bagio.metadata import TopicMeta

COMMAND_TYPE = 'agvpm_msgs/msg/PlatformCommand'
POSE_TYPE = 'geometry_msgs/msg/PoseStamped'
SETPOINT_TYPE = 'agvpm_msgs/msg/AgvSetpoint'
TORQUE_TYPE = 'agvpm_msgs/msg/AgvTorque'
LOAD_TYPE = 'agvpm_msgs/msg/LegLoad'
STATUS_TYPE = 'agvpm_msgs/msg/MotionBaseStatus'
MODE_TRACK = 0
#: QoS the controller offers on its topics (reliable, volatile, keep last 100)
CONTROLLER_QOS = bagqos.profile(history='keep_last', depth=100)


def layout(type_name: str) -> MessageLayout:
    """CDR layout of an installed message type."""
    return MessageLayout.from_layout(type_name, msgdef.installed_layout(type_name))


def topic_meta(name: str, type_name: str) -> TopicMeta:
    """Bag metadata of a topic of an installed type, as the suite's recorder writes it."""
    return TopicMeta(name, type_name, msgdef.full_definition(type_name), [CONTROLLER_QOS],
                     msgdef.type_hash(type_name))


def _vector(values: dict[str, Any], prefix: str, array: NDArray[Any]) -> None:
    for k, c in enumerate('xyz'):
        values[f'{prefix}.{c}'] = array[..., k]


class ControllerBagWriter:
    """Sink for :func:`analyze` writing the controller's topics (module docstring).

    Parameters
    ----------
    directory : path
        Output bag directory (must not exist or be empty).
    copy_input : bool
        Also write the commands to ``/platform/command``.
    include_refused : bool
        Also write setpoints, torques and leg loads for commands the controller would refuse
        when their values are finite (their status stays REJECTED), to show by how much a
        motion exceeds a limit.
    chunk_bytes : int
        Uncompressed MCAP chunk size [B].
    background : bool
        Encode and write in a worker thread while the analysis computes the next window
        (numpy releases the GIL in its loops, so the two overlap on a multi-core machine).
    """

    def __init__(self, directory: str | os.PathLike[str], *, copy_input: bool = True,
                 include_refused: bool = False, chunk_bytes: int = 4 << 20,
                 background: bool = True) -> None:
        self.copy_input = copy_input
        self.include_refused = include_refused
        names: list[tuple[str, str]] = []
        if copy_input:
            names.append(('/platform/command', COMMAND_TYPE))
        for i in (1, 2, 3):
            names += [(f'/agv{i}/torque', TORQUE_TYPE), (f'/agv{i}/leg_load', LOAD_TYPE)]
        names += [(f'/agv{i}/setpoint', SETPOINT_TYPE) for i in (1, 2, 3)]
        names.append(('/platform/status', STATUS_TYPE))
        self.topic_ids = {name: k for k, (name, _) in enumerate(names)}
        self.writer = BlockBagWriter(directory, [topic_meta(n, t) for n, t in names],
                                     chunk_bytes=chunk_bytes)
        self.layouts = {t: layout(t) for t in {t for _, t in names}}
        world = {'header.frame_id': b'world'}
        self.world_dtypes = {t: self.layouts[t].string_dtype(world)[0]
                             for t in (SETPOINT_TYPE, TORQUE_TYPE, LOAD_TYPE)}
        self._status_dtypes: dict[int, tuple[np.dtype[Any], dict[str, bytes]]] = {}
        self._error: BaseException | None = None
        self._queue: queue.Queue[tuple[Window, Analysis] | None] | None = None
        if background:
            self._queue = queue.Queue(maxsize=2)
            self._thread = threading.Thread(target=self._run, name='bag-writer', daemon=True)
            self._thread.start()

    def _run(self) -> None:
        assert self._queue is not None
        while True:
            item = self._queue.get()
            if item is None:
                return
            if self._error is None:
                try:
                    self._write_window(*item)
                except BaseException as exc:  # noqa: BLE001 -- handed to the caller
                    self._error = exc

    @property
    def path(self) -> Any:
        return self.writer.directory

    def __call__(self, window: Window, analysis: Analysis) -> None:
        """Write one window (the ``sink`` of :func:`analyze`)."""
        if self._error is not None:
            raise self._error
        if self._queue is None:
            self._write_window(window, analysis)
        else:
            self._queue.put((window, analysis))

    def _write_window(self, window: Window, analysis: Analysis) -> None:
        n = len(window)
        outputs = window.executed.copy()
        if self.include_refused:
            outputs |= window.solved & np.isfinite(window.drive_torque).all(axis=-1) \
                & np.isfinite(window.steer_angle).all(axis=-1)
        frames, frame_index = np.unique(window.commands.frame_id, return_inverse=True)
        key = (window.code.astype(np.int64) * (len(frames) + 1) + frame_index) * 2 + outputs
        cuts = np.flatnonzero(np.diff(key)) + 1
        for a, b in zip(np.concatenate([[0], cuts]).tolist(),
                        np.concatenate([cuts, [n]]).tolist(), strict=True):
            self._write_run(window, analysis, a, b, bool(outputs[a]),
                            bytes(frames[frame_index[a]]))

    def _status_dtype(self, analysis: Analysis, code: int) -> tuple[np.dtype[Any],
                                                                     dict[str, bytes]]:
        if code not in self._status_dtypes:
            text_code, reason = analysis.status_table[code]
            self._status_dtypes[code] = self.layouts[STATUS_TYPE].string_dtype(
                {'reason': reason, 'code': text_code})
        return self._status_dtypes[code]

    def _write_run(self, w: Window, analysis: Analysis, a: int, b: int, outputs: bool,
                   frame_id: bytes) -> None:
        run = slice(a, b)
        stamp = w.commands.stamp_ns[run]
        header = {'header.stamp.sec': stamp // 1_000_000_000,
                  'header.stamp.nanosec': stamp % 1_000_000_000}
        entries: list[tuple[int, np.dtype[Any], str, dict[str, Any], dict[str, bytes]]] = []
        if self.copy_input:
            values = w.commands.fields(run)
            dt, raw = self.layouts[COMMAND_TYPE].string_dtype({'header.frame_id': frame_id})
            entries.append((self.topic_ids['/platform/command'], dt, COMMAND_TYPE, values, raw))
        world = {'header.frame_id': b'world'}
        if outputs:
            for i in range(3):
                torque = dict(header, agv=i + 1, drive_torque=w.drive_torque[run, i],
                              steer_torque=w.steer_torque[run, i])
                load = dict(header, agv=i + 1, normal_force=w.normal_force[run, i],
                            friction_required=w.mu[run, i], leg_angle=w.leg_angle[run, i],
                            leg_elevation=w.elevation[run, i])
                _vector(load, 'force', w.force[run, i])
                _vector(load, 'moment', w.moment[run, i])
                entries.append((self.topic_ids[f'/agv{i + 1}/torque'],
                                self.world_dtypes[TORQUE_TYPE], TORQUE_TYPE, torque, world))
                entries.append((self.topic_ids[f'/agv{i + 1}/leg_load'],
                                self.world_dtypes[LOAD_TYPE], LOAD_TYPE, load, world))
            for i in range(3):
                sp = dict(header, agv=i + 1, mode=MODE_TRACK,
                          steer_angle=w.steer_angle[run, i], steer_rate=w.steer_rate[run, i],
                          steer_acceleration=w.steer_acceleration[run, i],
                          drive_rate=w.drive_rate[run, i],
                          drive_acceleration=w.drive_acceleration[run, i])
                _vector(sp, 'position', w.b[run, i])
                _vector(sp, 'velocity', w.b_dot[run, i])
                _vector(sp, 'acceleration', w.b_ddot[run, i])
                entries.append((self.topic_ids[f'/agv{i + 1}/setpoint'],
                                self.world_dtypes[SETPOINT_TYPE], SETPOINT_TYPE, sp, world))
        last = w.last_command_stamp_ns[run]
        status = dict(header, state=w.state[run],
                      **{'last_command_stamp.sec': last // 1_000_000_000,
                         'last_command_stamp.nanosec': last % 1_000_000_000},
                      commands_received=w.commands_received[run],
                      commands_rejected=w.commands_rejected[run],
                      max_friction_required=w.max_friction_required[run],
                      min_leg_elevation=w.min_leg_elevation[run])
        dt, raw = self._status_dtype(analysis, int(w.code[a]))
        entries.append((self.topic_ids['/platform/status'], dt, STATUS_TYPE, status, raw))
        block = self.writer.block(w.commands.log_time_ns[run],
                                  [(topic, dt) for topic, dt, _, _, _ in entries],
                                  publish_time=stamp)
        for j, (_topic, _dt, type_name, values, strings) in enumerate(entries):
            self.layouts[type_name].fill(block[f'm{j}'], values, strings)
        self.writer.write(block)

    def close(self) -> None:
        """Write what is queued, finish the bag; raise what the writer thread raised."""
        if self._queue is not None and self._thread.is_alive():
            self._queue.put(None)
            self._thread.join()
        self.writer.close()
        if self._error is not None:
            raise self._error

    @property
    def message_count(self) -> int:
        return self.writer.file.count
