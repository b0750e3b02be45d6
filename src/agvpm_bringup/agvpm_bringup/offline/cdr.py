"""CDR serialization of flat ROS 2 messages, many at a time, as numpy structured arrays.

ROS 2 (rmw_fastrtps, rmw_cyclonedds) serializes a message as a 4-byte encapsulation header
(``00 01 00 00`` for little-endian plain CDR, ``00 00 00 00`` big-endian) followed by the
fields in definition order, nested messages inlined, each primitive aligned to its own size
(at most 8) counted from the end of the header, a string as a ``uint32`` length (including
the terminating NUL), the bytes and the NUL. For a message without sequences or arrays the
position of every field depends only on the lengths of its strings, so a batch of messages
whose strings have equal lengths is one numpy structured array: encoding is field
assignment plus one ``view``, decoding one ``view`` and field reads. No Python loop runs over
messages; batches with different string lengths (or byte orders) are split into groups.

The field list comes from the message definition (:func:`flat_fields` takes the nested
layout of :func:`agvpm_bringup.tools.bagio.msgdef.layout`), so the byte layout follows the
installed ``.msg`` files rather than a second hand-written copy. Messages with sequences,
arrays or ``wstring`` fields are refused (``ValueError``); none of the suite's commands and
controller outputs has one. Padding bytes are written as zeros (Fast CDR leaves them
undefined; readers ignore them). Pure numpy and the standard library.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ['ENCAPSULATION_LE', 'MessageLayout', 'flat_fields', 'group_rows']

#: Encapsulation header of little-endian plain CDR, as rclpy writes it.
ENCAPSULATION_LE = bytes((0, 1, 0, 0))

# primitive type -> (numpy kind code, size and alignment [B])
_PRIMITIVES: dict[str, tuple[str, int]] = {
    'bool': ('u1', 1), 'byte': ('u1', 1), 'char': ('u1', 1), 'octet': ('u1', 1),
    'uint8': ('u1', 1), 'int8': ('i1', 1), 'uint16': ('u2', 2), 'int16': ('i2', 2),
    'uint32': ('u4', 4), 'int32': ('i4', 4), 'float32': ('f4', 4), 'uint64': ('u8', 8),
    'int64': ('i8', 8), 'float64': ('f8', 8),
}
_ENCAP = '_encapsulation'


def flat_fields(layout: Sequence[tuple[str, str, Any]], prefix: str = '') -> list[tuple[str,
                                                                                         str]]:
    """Dotted path and primitive type of every leaf field, in serialization order.

    Parameters
    ----------
    layout : sequence of (name, type, sub-layout)
        Nested layout as :func:`agvpm_bringup.tools.bagio.msgdef.layout` returns it
        (``sub-layout`` is ``''`` for primitives).
    prefix : str
        Prepended to every path (used in the recursion).

    Returns
    -------
    list of (path, type)
        E.g. ``('header.stamp.sec', 'int32')``, ``('header.frame_id', 'string')``.

    Raises
    ------
    ValueError
        On arrays, sequences, ``wstring`` or unknown primitive types.
    """
    out: list[tuple[str, str]] = []
    for name, type_name, sub in layout:
        path = prefix + name
        if '[' in type_name:
            raise ValueError(f'field {path} ({type_name}): arrays and sequences are not '
                             'supported by the batch CDR codec')
        if sub:
            out.extend(flat_fields(sub, path + '.'))
            continue
        base = type_name.split('<=', 1)[0]
        if base == 'string':
            out.append((path, 'string'))
        elif base in _PRIMITIVES:
            out.append((path, base))
        else:
            raise ValueError(f'field {path}: type {type_name} is not supported by the batch '
                             'CDR codec')
    return out


def _align(offset: int, size: int) -> int:
    return (offset + size - 1) // size * size


@dataclasses.dataclass(frozen=True)
class MessageLayout:
    """CDR byte layout of one flat message type (see the module docstring).

    Parameters
    ----------
    type_name : str
        ``pkg/msg/Name``, for messages.
    fields : sequence of (path, type)
        From :func:`flat_fields`.
    """

    type_name: str
    fields: tuple[tuple[str, str], ...]

    @classmethod
    def from_layout(cls, type_name: str, layout: Sequence[tuple[str, str, Any]]
                    ) -> MessageLayout:
        """Build from the nested layout of ``bagio.msgdef.layout``/``installed_layout``."""
        return cls(type_name, tuple(flat_fields(layout)))

    @property
    def strings(self) -> tuple[str, ...]:
        """Paths of the string fields, in order."""
        return tuple(p for p, t in self.fields if t == 'string')

    @property
    def numeric(self) -> tuple[str, ...]:
        """Paths of the primitive (non-string) fields, in order."""
        return tuple(p for p, t in self.fields if t != 'string')

    def offsets(self, string_lengths: Sequence[int]) -> tuple[dict[str, int], int]:
        """Byte offset of every field after the encapsulation header, and the payload size.

        Parameters
        ----------
        string_lengths : sequence of int
            Length of each string field in bytes, without the NUL, in the order of
            :attr:`strings`.

        Returns
        -------
        offsets : dict
            ``path -> offset`` [B], counted from the end of the 4-byte header; a string's
            entry is the offset of its length word.
        size : int
            Payload size (without the header, without trailing padding) [B].
        """
        if len(string_lengths) != len(self.strings):
            raise ValueError(f'{self.type_name}: {len(self.strings)} string lengths needed, '
                             f'got {len(string_lengths)}')
        lengths = iter(string_lengths)
        out: dict[str, int] = {}
        pos = 0
        for path, kind in self.fields:
            if kind == 'string':
                pos = _align(pos, 4)
                out[path] = pos
                pos += 4 + int(next(lengths)) + 1
            else:
                size = _PRIMITIVES[kind][1]
                pos = _align(pos, size)
                out[path] = pos
                pos += size
        return out, pos

    def dtype(self, string_lengths: Sequence[int], byteorder: str = '<',
              itemsize: int | None = None) -> np.dtype[Any]:
        """Structured dtype of one serialized message, header included.

        Field names are the paths; a string field ``p`` is two fields, ``p + '#len'``
        (``uint32``) and ``p`` (``S<n + 1>``, NUL included).

        Parameters
        ----------
        string_lengths : sequence of int
            As for :meth:`offsets`.
        byteorder : str
            ``'<'`` (little endian) or ``'>'``.
        itemsize : int, optional
            Total size per message [B] (header included); default: header plus payload.
        """
        offsets, size = self.offsets(string_lengths)
        names: list[str] = [_ENCAP]
        formats: list[Any] = [('u1', (4,))]
        offs: list[int] = [0]
        lengths = iter(string_lengths)
        for path, kind in self.fields:
            if kind == 'string':
                n = int(next(lengths))
                names += [path + '#len', path]
                formats += [byteorder + 'u4', f'S{n + 1}']
                offs += [4 + offsets[path], 4 + offsets[path] + 4]
            else:
                names.append(path)
                formats.append(byteorder + _PRIMITIVES[kind][0])
                offs.append(4 + offsets[path])
        total = 4 + size if itemsize is None else int(itemsize)
        if total < 4 + size:
            raise ValueError(f'{self.type_name}: itemsize {total} below the message size '
                             f'{4 + size}')
        return np.dtype({'names': names, 'formats': formats, 'offsets': offs,
                         'itemsize': total})

    # -- encoding ----------------------------------------------------------------------------

    def string_dtype(self, strings: Mapping[str, str | bytes] | None = None
                     ) -> tuple[np.dtype[Any], dict[str, bytes]]:
        """Little-endian dtype for messages with the given string fields, and the strings
        as bytes (see :meth:`encode` for ``strings``)."""
        strings = {} if strings is None else dict(strings)
        unknown = set(strings) - set(self.strings)
        if unknown:
            raise ValueError(f'{self.type_name} has no string field(s) {sorted(unknown)}')
        raw = {p: v.encode('utf-8') if isinstance(v, str) else bytes(v)
               for p, v in strings.items()}
        if any(b'\0' in v for v in raw.values()):
            raise ValueError(f'{self.type_name}: a string field holds a NUL byte')
        return self.dtype([len(raw.get(p, b'')) for p in self.strings]), raw

    def fill(self, arr: NDArray[Any], values: Mapping[str, ArrayLike],
             strings: Mapping[str, bytes] | None = None) -> None:
        """Set the header, the given fields and the strings of messages in ``arr`` (a
        zeroed array of a dtype from :meth:`string_dtype`, possibly a field of a larger
        structured array)."""
        unknown = set(values) - set(self.numeric)
        if unknown:
            raise ValueError(f'{self.type_name} has no field(s) {sorted(unknown)}')
        arr[_ENCAP] = np.frombuffer(ENCAPSULATION_LE, dtype=np.uint8)
        for path, value in values.items():
            arr[path] = value
        strings = {} if strings is None else strings
        for path in self.strings:
            value = strings.get(path, b'')
            arr[path + '#len'] = len(value) + 1
            if value:
                arr[path] = value

    def encode(self, n: int, values: Mapping[str, ArrayLike],
               strings: Mapping[str, str | bytes] | None = None) -> NDArray[np.uint8]:
        """Serialize ``n`` messages whose string fields are the same for all of them.

        Parameters
        ----------
        n : int
            Number of messages.
        values : mapping
            ``path -> array_like`` broadcastable to ``(n,)`` for primitive fields; fields not
            given are zero (``False``, ``0``).
        strings : mapping, optional
            ``path -> str or bytes`` for string fields (UTF-8); fields not given are empty.

        Returns
        -------
        ndarray of uint8, shape (n, size)
            Row k holds the CDR bytes of message k (little endian, header included).

        Raises
        ------
        ValueError
            On an unknown field path or a string holding a NUL.
        """
        dt, raw = self.string_dtype(strings)
        arr = np.zeros(int(n), dtype=dt)
        self.fill(arr, values, raw)
        return arr.view(np.uint8).reshape(int(n), dt.itemsize)

    # -- decoding ----------------------------------------------------------------------------

    def decode(self, groups: Sequence[tuple[NDArray[np.intp], NDArray[np.uint8]]], n: int
               ) -> dict[str, NDArray[Any]]:
        """Deserialize messages given as groups of rows of equal length.

        Parameters
        ----------
        groups : sequence of (index, rows)
            ``index`` (m,) positions of the messages in the output, ``rows`` (m, L) uint8 their
            bytes (header included; trailing padding allowed). Every position in
            ``range(n)`` must appear exactly once.
        n : int
            Number of messages.

        Returns
        -------
        dict
            ``path -> ndarray (n,)`` for every field: native-endian numbers for primitives
            (``bool`` fields as ``numpy.bool_``), ``bytes_`` arrays for strings.

        Raises
        ------
        ValueError
            When a message is not plain CDR, is shorter than its fields, or holds a string
            length that runs past its end.
        """
        out: dict[str, NDArray[Any]] = {}
        kinds = dict(self.fields)
        for path, kind in self.fields:
            if kind != 'string':
                out[path] = np.zeros(n, dtype=np.bool_ if kind == 'bool'
                                     else np.dtype(_PRIMITIVES[kind][0]))
        str_parts: dict[str, list[tuple[NDArray[np.intp], NDArray[Any]]]] = {
            p: [] for p in self.strings}
        for index, rows in groups:
            for sub_index, sub_rows, order, lengths in self._split(index, rows):
                dt = self.dtype(lengths, order, itemsize=sub_rows.shape[1])
                view = np.ascontiguousarray(sub_rows).view(dt).reshape(len(sub_index))
                for path in self.numeric:
                    value = view[path]
                    out[path][sub_index] = value != 0 if kinds[path] == 'bool' else value
                for path in self.strings:
                    str_parts[path].append((sub_index, view[path]))
        for path, parts in str_parts.items():
            width = max((p[1].dtype.itemsize for p in parts), default=1)
            arr = np.zeros(n, dtype=f'S{width}')
            for index, value in parts:
                arr[index] = value
            out[path] = arr
        return out

    def _split(self, index: NDArray[np.intp], rows: NDArray[np.uint8]
               ) -> list[tuple[NDArray[np.intp], NDArray[np.uint8], str, list[int]]]:
        """Split rows of equal length into groups of equal byte order and string lengths."""
        if rows.ndim != 2 or rows.shape[0] != len(index):
            raise ValueError('rows must have shape (len(index), L)')
        if rows.shape[0] == 0:
            return []
        if rows.shape[1] < 4:
            raise ValueError(f'{self.type_name}: message of {rows.shape[1]} bytes has no CDR '
                             'header')
        kind = rows[:, 0].astype(np.uint16) << 8 | rows[:, 1]
        if np.any((kind != 0) & (kind != 1)):
            bad = int(kind[(kind != 0) & (kind != 1)][0])
            raise ValueError(f'{self.type_name}: CDR encapsulation 0x{bad:04x} is not plain '
                             'CDR (0x0000 / 0x0001)')
        if np.all(kind == kind[0]):  # the usual case: no copy
            return self._split_strings(index, rows, '<' if kind[0] == 1 else '>', [])
        out = []
        for little in (True, False):
            sel = np.flatnonzero(kind == (1 if little else 0))
            if sel.size:
                out += self._split_strings(index[sel], rows[sel], '<' if little else '>', [])
        return out

    def _split_strings(self, index: NDArray[np.intp], rows: NDArray[np.uint8], order: str,
                       known: list[int]
                       ) -> list[tuple[NDArray[np.intp], NDArray[np.uint8], str, list[int]]]:
        length = rows.shape[1]
        if len(known) == len(self.strings):
            _, size = self.offsets(known)
            if 4 + size > length:
                raise ValueError(f'{self.type_name}: message of {length} bytes is shorter '
                                 f'than its fields ({4 + size} bytes)')
            return [(index, rows, order, known)]
        # offset of the next string's length word, given the lengths found so far
        probe = [*known] + [0] * (len(self.strings) - len(known))
        offsets, _ = self.offsets(probe)
        at = 4 + offsets[self.strings[len(known)]]
        if at + 4 > length:
            raise ValueError(f'{self.type_name}: message of {length} bytes ends inside its '
                             'fields')
        word = np.ascontiguousarray(rows[:, at:at + 4]).view(order + 'u4')[:, 0]
        if np.any(word == 0) or np.any(word.astype(np.int64) > length - at - 4):
            raise ValueError(f'{self.type_name}: string length out of range (corrupt message)')
        if np.all(word == word[0]):  # the usual case: no copy
            return self._split_strings(index, rows, order, [*known, int(word[0]) - 1])
        out = []
        for value in np.unique(word):
            sel = np.flatnonzero(word == value)
            out += self._split_strings(index[sel], rows[sel], order, [*known, int(value) - 1])
        return out


def group_rows(data: Sequence[bytes]) -> list[tuple[NDArray[np.intp], NDArray[np.uint8]]]:
    """Messages given one ``bytes`` each, as groups of equal length for :meth:`decode`.

    Parameters
    ----------
    data : sequence of bytes
        Serialized messages.

    Returns
    -------
    list of (index, rows)
        ``index`` (m,) positions in ``data``, ``rows`` (m, L) uint8.
    """
    lengths = np.fromiter((len(d) for d in data), dtype=np.int64, count=len(data))
    out = []
    for value in np.unique(lengths):
        index = np.flatnonzero(lengths == value)
        rows = np.frombuffer(b''.join(data[i] for i in index.tolist()), dtype=np.uint8)
        out.append((index, rows.reshape(len(index), int(value))))
    return out
