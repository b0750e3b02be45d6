"""Serialized (CDR) messages packed and read without rclpy, for the high-rate topics.

rclpy turns a Python message into its C struct and serializes it on ``publish``, and does
the reverse for every message a subscription takes: on this project's machine ~13 us of
the ~16 us of a ``publish`` (no reader) and ~34 us per received ``AgvSetpoint`` (80 us per
``nav_msgs/Odometry``, whose two covariance matrices become Python arrays). The suite's
per-command topics and its odometry carry only numbers and constant strings (frame ids),
so its nodes publish bytes (``Publisher.publish`` takes them as they are) and subscribe
with ``raw=True``, packing and reading the fields with :mod:`struct`: ~3 us and ~2 us.
``sensor_msgs/JointState`` (sequences) has a packer and a reader of its own
(:class:`JointStatePacker`, :func:`read_joint_state`).

The byte layout is derived from the message class itself (``get_fields_and_field_types``,
nested types resolved recursively), with the rules of plain CDR as rmw_fastrtps writes it:
a 4-byte encapsulation header (``00 01 00 00``: little endian), then the fields in
definition order, each primitive aligned to its size (at most 8) counted from the end of
the header, a string as a ``uint32`` length including the terminating NUL, its bytes and the
NUL; a fixed-size array of primitives as its elements (``covariance[0]``, ...); a sequence as
a ``uint32`` element count, then the elements. :class:`Packer` and :class:`Unpacker` refuse
sequences. The tests check the result against rclpy's own serialization, field by field,
for every type the suite sends or reads this way.
"""

from __future__ import annotations

import importlib
import re
import struct
from collections.abc import Mapping, Sequence
from typing import Any

__all__ = ['JointStatePacker', 'ODOMETRY_READ', 'Packer', 'Unpacker', 'flat_fields',
           'odometry_packer', 'odometry_unpacker', 'read_joint_state']

#: encapsulation header of little-endian plain CDR
ENCAPSULATION_LE = bytes((0, 1, 0, 0))

# IDL primitive -> struct code
_CODES = {'boolean': '?', 'octet': 'B', 'char': 'B', 'uint8': 'B', 'int8': 'b',
          'uint16': 'H', 'int16': 'h', 'uint32': 'I', 'int32': 'i', 'float': 'f',
          'uint64': 'Q', 'int64': 'q', 'double': 'd'}


def _message_class(type_name: str) -> Any:
    package, _, name = type_name.partition('/')
    return getattr(importlib.import_module(f'{package}.msg'), name)


#: a fixed-size array of a primitive type, e.g. ``double[36]``
_ARRAY = re.compile(r'(\w+)\[(\d+)\]')


def flat_fields(msg_class: Any, prefix: str = '') -> list[tuple[str, str]]:
    """Dotted path and IDL type of every leaf field of a message class, in wire order; the
    elements of a fixed-size array of primitives are leaves of their own (``name[k]``)."""
    out: list[tuple[str, str]] = []
    for name, kind in msg_class.get_fields_and_field_types().items():
        array = _ARRAY.fullmatch(kind)
        if kind in _CODES or kind == 'string':
            out.append((prefix + name, kind))
        elif array is not None and array.group(1) in _CODES:
            out += [(f'{prefix}{name}[{k}]', array.group(1)) for k in range(int(array.group(2)))]
        elif '/' in kind and not any(c in kind for c in '[]<>'):
            out += flat_fields(_message_class(kind), prefix + name + '.')
        else:
            raise ValueError(f'{msg_class.__name__}.{name}: {kind} is not supported '
                             '(sequences, arrays of messages, bounded or wide strings)')
    return out


def _align(pos: int, size: int) -> int:
    """``pos`` (counted from the end of the encapsulation header) rounded up to ``size``."""
    return (pos + size - 1) // size * size


def _layout(fields: Sequence[tuple[str, str]], lengths: Sequence[int]
            ) -> tuple[dict[str, int], int]:
    """Offset of every field counted from the start of the data (header included; a
    string's entry is its length word) and the total size, for the given string lengths
    (bytes, without the NUL, in field order)."""
    offsets: dict[str, int] = {}
    pos = 0
    strings = iter(lengths)
    for path, kind in fields:
        size = 4 if kind == 'string' else struct.calcsize(_CODES[kind])
        pos = _align(pos, size)
        offsets[path] = 4 + pos
        pos += 4 + next(strings) + 1 if kind == 'string' else size
    return offsets, 4 + pos


class Packer:
    """Little-endian CDR of one message type whose strings are constants.

    Parameters
    ----------
    msg_class : type
        A generated message class (e.g. ``agvpm_msgs.msg.AgvSetpoint``).
    strings : mapping of str to str
        Value of every string field, by dotted path (e.g. ``{'header.frame_id': 'world'}``).
    constants : mapping of str to number, optional
        Numeric fields with a fixed value, written once (e.g. the covariances of an
        odometry); every other numeric field is 0 unless given to :meth:`pack`.
    fields : sequence of str, optional
        The numeric fields :meth:`pack` takes, in wire order; default: every numeric field
        that is not a constant. The others are 0.

    Attributes
    ----------
    fields : tuple of str
        Dotted paths of the numeric fields, in the order :meth:`pack` takes their values.
    """

    def __init__(self, msg_class: Any, strings: Mapping[str, str],
                 constants: Mapping[str, float | int] | None = None,
                 fields: Sequence[str] | None = None) -> None:
        flat = flat_fields(msg_class)
        string_paths = [p for p, k in flat if k == 'string']
        if set(strings) != set(string_paths):
            raise ValueError(f'{msg_class.__name__}: values for the string fields '
                             f'{string_paths} needed, got {sorted(strings)}')
        constants = dict(constants or {})
        numeric = [p for p, k in flat if k != 'string']
        taken = ([p for p in numeric if p not in constants] if fields is None
                 else list(fields))
        unknown = (set(constants) | set(taken)) - set(numeric)
        if unknown:
            raise ValueError(f'{msg_class.__name__}: no numeric fields {sorted(unknown)}')
        if set(constants) & set(taken):
            raise ValueError(f'{msg_class.__name__}: fields both constant and packed: '
                             f'{sorted(set(constants) & set(taken))}')
        if [numeric.index(p) for p in taken] != sorted(numeric.index(p) for p in taken):
            raise ValueError(f'{msg_class.__name__}: fields must be given in wire order')
        wanted = set(taken)
        encoded = {p: strings[p].encode() for p in string_paths}
        offsets, size = _layout(flat, [len(encoded[p]) for p in string_paths])
        template = bytearray(size)
        template[:4] = ENCAPSULATION_LE
        runs: list[tuple[struct.Struct, int, int]] = []   # (struct, byte offset, n values)
        packed: list[str] = []
        fmt, start, end, n = '', 0, 0, 0
        for path, kind in flat:
            at = offsets[path]
            if kind == 'string' or path not in wanted:
                if kind == 'string':
                    data = encoded[path]
                    struct.pack_into(f'<I{len(data)}s', template, at, len(data) + 1, data)
                elif path in constants:
                    struct.pack_into('<' + _CODES[kind], template, at, constants[path])
                if n:
                    runs.append((struct.Struct('<' + fmt), start, n))
                fmt, n = '', 0
                continue
            code = _CODES[kind]
            if not n:
                start = end = at
            fmt += 'x' * (at - end) + code
            end = at + struct.calcsize(code)
            n += 1
            packed.append(path)
        if n:
            runs.append((struct.Struct('<' + fmt), start, n))
        self.type_name = msg_class.__name__
        self.fields = tuple(packed)
        self._template = bytes(template)
        self._runs = tuple(runs)

    def pack(self, values: Sequence[float | int]) -> bytes:
        """Serialized message (header included) from the values of :attr:`fields`."""
        if len(values) != len(self.fields):
            raise ValueError(f'{self.type_name}: {len(self.fields)} values expected, '
                             f'got {len(values)}')
        buf = bytearray(self._template)
        i = 0
        for packer, offset, n in self._runs:
            packer.pack_into(buf, offset, *values[i:i + n])
            i += n
        return bytes(buf)


class Unpacker:
    """Numeric fields of a serialized message of one type, for any string contents.

    The layout depends on the string lengths, which are read from the data; a
    :class:`struct.Struct` is built once per set of lengths (at most 64 kept).

    Parameters
    ----------
    msg_class : type
        A generated message class.
    fields : sequence of str, optional
        Dotted paths of the numeric fields wanted, in wire order; default: all.
    """

    def __init__(self, msg_class: Any, fields: Sequence[str] | None = None) -> None:
        self._flat = flat_fields(msg_class)
        numeric = [p for p, k in self._flat if k != 'string']
        self.type_name = msg_class.__name__
        self.fields = tuple(numeric if fields is None else fields)
        unknown = set(self.fields) - set(numeric)
        if unknown:
            raise ValueError(f'{self.type_name}: no numeric fields {sorted(unknown)}')
        where = [numeric.index(f) for f in self.fields]
        if where != sorted(where):
            raise ValueError(f'{self.type_name}: fields must be given in wire order')
        kinds = dict(self._flat)
        self._codes = [_CODES[kinds[p]] for p in self.fields]
        self._strings = [p for p, k in self._flat if k == 'string']
        # the first string lies where no length matters
        self._first = (_layout(self._flat, [0] * len(self._strings))[0][self._strings[0]]
                       if self._strings else 0)
        self._structs: dict[tuple[int, ...], tuple[struct.Struct, int]] = {}
        # offset of string k by the lengths of strings 0..k-1
        self._string_at: dict[tuple[int, ...], int] = {}

    def _struct(self, lengths: tuple[int, ...]) -> tuple[struct.Struct, int]:
        offsets, size = _layout(self._flat, lengths)
        pos, fmt = 0, '<'
        for path, code in zip(self.fields, self._codes, strict=True):
            fmt += 'x' * (offsets[path] - pos) + code
            pos = offsets[path] + struct.calcsize(code)
        return struct.Struct(fmt), size

    @staticmethod
    def _length(data: bytes, at: int) -> int | None:
        """Length of the string whose length word is at byte ``at``; None if it does not
        fit in ``data``."""
        if at + 4 > len(data):
            return None
        n = int.from_bytes(data[at:at + 4], 'little')
        return n - 1 if n >= 1 and at + 4 + n <= len(data) else None

    def unpack(self, data: bytes) -> tuple[Any, ...] | None:
        """The values of :attr:`fields`, or None when ``data`` is not a little-endian CDR
        message of this type (too short, another header, string lengths that do not fit)."""
        if len(data) < 4 or data[:2] != ENCAPSULATION_LE[:2]:
            return None
        lengths: tuple[int, ...] = ()
        for k, path in enumerate(self._strings):
            # where string k lies depends on the lengths of the strings before it only
            at = self._first if k == 0 else self._string_at.get(lengths)
            if at is None:
                if len(self._string_at) >= 64:   # bounded: the lengths come from the wire
                    self._string_at.clear()
                at = self._string_at[lengths] = _layout(
                    self._flat, lengths + (0,) * (len(self._strings) - k))[0][path]
            n = self._length(data, at)
            if n is None:
                return None
            lengths += (n,)
        cached = self._structs.get(lengths)
        if cached is None:
            if len(self._structs) >= 64:   # bounded: the lengths come from the wire
                self._structs.clear()
            cached = self._structs[lengths] = self._struct(lengths)
        unpacker, size = cached
        if len(data) < size:
            return None
        return unpacker.unpack_from(data)


class JointStatePacker:
    """Little-endian CDR of ``sensor_msgs/JointState`` for fixed joint names and frame id.

    Every message has one position, velocity and effort per joint; :meth:`pack` takes the
    stamp and the three sequences. The layout does not depend on the values, so it is
    computed once.
    """

    def __init__(self, names: Sequence[str], frame_id: str = '') -> None:
        self.n = len(names)
        head = bytearray(ENCAPSULATION_LE + bytes(8))
        pos = 8

        def put_string(text: str) -> None:
            nonlocal pos
            data = text.encode()
            pad = _align(pos, 4) - pos
            head.extend(bytes(pad) + struct.pack('<I', len(data) + 1) + data + b'\0')
            pos += pad + 4 + len(data) + 1

        put_string(frame_id)
        pad = _align(pos, 4) - pos
        head.extend(bytes(pad) + struct.pack('<I', self.n))
        pos += pad + 4
        for name in names:
            put_string(name)
        self._head = bytes(head)
        # three sequences of doubles: count (aligned 4), the doubles (aligned 8; an empty
        # sequence is its count alone)
        fmt, at = '<', pos
        for _ in range(3):
            count_at = _align(at, 4)
            values_at = _align(count_at + 4, 8) if self.n else count_at + 4
            fmt += 'x' * (count_at - at) + 'I' + 'x' * (values_at - count_at - 4) + 'd' * self.n
            at = values_at + 8 * self.n
        self._tail = struct.Struct(fmt)

    def pack(self, sec: int, nanosec: int, position: Sequence[float],
             velocity: Sequence[float], effort: Sequence[float]) -> bytes:
        """Serialized message; each sequence of :attr:`n` values."""
        if not len(position) == len(velocity) == len(effort) == self.n:
            raise ValueError(f'JointState: {self.n} positions, velocities and efforts expected')
        n = self.n
        return (self._head[:4] + struct.pack('<iI', sec, nanosec) + self._head[12:]
                + self._tail.pack(n, *position, n, *velocity, n, *effort))


_U32 = struct.Struct('<I')
_STAMP = struct.Struct('<iI')


def read_joint_state(data: bytes) -> tuple[int, int, list[str], list[float], list[float],
                                           list[float]] | None:
    """``(sec, nanosec, name, position, velocity, effort)`` of a serialized
    ``sensor_msgs/JointState`` (little-endian CDR, the frame id skipped); None when
    ``data`` is not one (too short, another header, counts or lengths beyond its end)."""
    size = len(data)
    if size < 16 or data[:2] != ENCAPSULATION_LE[:2]:
        return None
    sec, nanosec = _STAMP.unpack_from(data, 4)
    # offsets below are into data; CDR aligns counted from its byte 4 (after the header)
    length = _U32.unpack_from(data, 12)[0]
    at = 16 + length
    if length < 1 or at > size:
        return None
    at = 4 + _align(at - 4, 4)
    if at + 4 > size:
        return None
    count = _U32.unpack_from(data, at)[0]
    at += 4
    if count > size:   # each name takes at least 5 bytes
        return None
    names = []
    for _ in range(count):
        at = 4 + _align(at - 4, 4)
        if at + 4 > size:
            return None
        length = _U32.unpack_from(data, at)[0]
        if length < 1 or at + 4 + length > size:
            return None
        try:
            names.append(data[at + 4:at + 3 + length].decode())
        except UnicodeDecodeError:
            return None
        at += 4 + length
    sequences: list[list[float]] = []
    for _ in range(3):
        at = 4 + _align(at - 4, 4)
        if at + 4 > size:
            return None
        count = _U32.unpack_from(data, at)[0]
        at += 4
        if count:
            at = 4 + _align(at - 4, 8)
        if at + 8 * count > size:
            return None
        sequences.append(list(struct.unpack_from(f'<{count}d', data, at)))
        at += 8 * count
    return sec, nanosec, names, sequences[0], sequences[1], sequences[2]


# -- the suite's odometry ------------------------------------------------------------------

#: what the controller and the observer read of an ``/agv<i>/odom``: stamp, position and
#: linear velocity (world [m], [m/s]; the twist's child frame is parallel to world)
ODOMETRY_READ = ('header.stamp.sec', 'header.stamp.nanosec', 'pose.pose.position.x',
                 'pose.pose.position.y', 'pose.pose.position.z', 'twist.twist.linear.x',
                 'twist.twist.linear.y', 'twist.twist.linear.z')


def odometry_packer(child_frame_id: str) -> Packer:
    """Packer of an AGV driver's ``nav_msgs/Odometry`` (frame ``world``): :meth:`Packer.pack`
    takes stamp (sec, nanosec), position x, y [m] and velocity x, y [m/s]; z, the angular
    velocity and the covariances are 0, the orientation is the identity (a synchro-drive
    body keeps its orientation)."""
    from nav_msgs.msg import Odometry
    return Packer(Odometry, {'header.frame_id': 'world', 'child_frame_id': child_frame_id},
                  constants={'pose.pose.orientation.w': 1.0},
                  fields=('header.stamp.sec', 'header.stamp.nanosec', 'pose.pose.position.x',
                          'pose.pose.position.y', 'twist.twist.linear.x',
                          'twist.twist.linear.y'))


def odometry_unpacker() -> Unpacker:
    """Unpacker of :data:`ODOMETRY_READ` from a ``nav_msgs/Odometry``."""
    from nav_msgs.msg import Odometry
    return Unpacker(Odometry, ODOMETRY_READ)
