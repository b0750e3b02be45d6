"""Serialized (CDR) messages packed and read without rclpy, for the high-rate topics.

rclpy turns a Python message into its C struct and serializes it on ``publish``, and does
the reverse for every message a subscription takes: on this project's machine ~13 us of
the ~16 us of a ``publish`` (no reader) and ~34 us per received ``AgvSetpoint``. The suite's
per-command topics carry only numbers and one constant string (``header.frame_id``), so
its nodes publish bytes (``Publisher.publish`` takes them as they are) and subscribe with
``raw=True``, packing and reading the fields with :mod:`struct`: ~3 us and ~2 us.

The byte layout is derived from the message class itself (``get_fields_and_field_types``,
nested types resolved recursively), with the rules of plain CDR as rmw_fastrtps writes it:
a 4-byte encapsulation header (``00 01 00 00``: little endian), then the fields in
definition order, each primitive aligned to its size (at most 8) counted from the end of
the header, a string as a ``uint32`` length including the terminating NUL, its bytes and the
NUL. Sequences and arrays are refused. The tests check the result against rclpy's own
serialization, field by field, for every type the suite sends this way.
"""

from __future__ import annotations

import importlib
import struct
from collections.abc import Mapping, Sequence
from typing import Any

__all__ = ['Packer', 'Unpacker', 'flat_fields']

#: encapsulation header of little-endian plain CDR
ENCAPSULATION_LE = bytes((0, 1, 0, 0))

# IDL primitive -> struct code
_CODES = {'boolean': '?', 'octet': 'B', 'char': 'B', 'uint8': 'B', 'int8': 'b',
          'uint16': 'H', 'int16': 'h', 'uint32': 'I', 'int32': 'i', 'float': 'f',
          'uint64': 'Q', 'int64': 'q', 'double': 'd'}


def _message_class(type_name: str) -> Any:
    package, _, name = type_name.partition('/')
    return getattr(importlib.import_module(f'{package}.msg'), name)


def flat_fields(msg_class: Any, prefix: str = '') -> list[tuple[str, str]]:
    """Dotted path and IDL type of every leaf field of a message class, in wire order."""
    out: list[tuple[str, str]] = []
    for name, kind in msg_class.get_fields_and_field_types().items():
        if kind in _CODES or kind == 'string':
            out.append((prefix + name, kind))
        elif '/' in kind and not any(c in kind for c in '[]<>'):
            out += flat_fields(_message_class(kind), prefix + name + '.')
        else:
            raise ValueError(f'{msg_class.__name__}.{name}: {kind} is not supported '
                             '(sequences, arrays, bounded or wide strings)')
    return out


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
        pos = (pos + size - 1) // size * size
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

    Attributes
    ----------
    fields : tuple of str
        Dotted paths of the numeric fields, in the order :meth:`pack` takes their values.
    """

    def __init__(self, msg_class: Any, strings: Mapping[str, str]) -> None:
        flat = flat_fields(msg_class)
        string_paths = [p for p, k in flat if k == 'string']
        if set(strings) != set(string_paths):
            raise ValueError(f'{msg_class.__name__}: values for the string fields '
                             f'{string_paths} needed, got {sorted(strings)}')
        encoded = {p: strings[p].encode() for p in string_paths}
        offsets, size = _layout(flat, [len(encoded[p]) for p in string_paths])
        template = bytearray(size)
        template[:4] = ENCAPSULATION_LE
        runs: list[tuple[struct.Struct, int, int]] = []   # (struct, byte offset, n values)
        fields: list[str] = []
        fmt, start, end, n = '', 0, 0, 0
        for path, kind in flat:
            at = offsets[path]
            if kind == 'string':
                data = encoded[path]
                struct.pack_into(f'<I{len(data)}s', template, at, len(data) + 1, data)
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
            fields.append(path)
        if n:
            runs.append((struct.Struct('<' + fmt), start, n))
        self.type_name = msg_class.__name__
        self.fields = tuple(fields)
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
            at = self._first if k == 0 else _layout(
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
