"""Message definitions for MCAP schemas: built from the installed ``.msg`` files, and compared.

:func:`full_definition` reproduces rosbag2's ``MessageDefinitionCache::get_full_text``
(rosbag2_storage_mcap): the text of the root ``.msg`` file, then, depth first and in sorted
order of the dependencies each file names, ``\\n`` + 80 ``=`` + ``\\nMSG: pkg/Name\\n`` + the
text of that dependency, each type once. Dependencies are the non-primitive field types,
unqualified ones taken from the package of the file that names them. This is the schema text
rosbag2 records (encoding ``ros2msg``), and what Foxglove and ``rosbags`` parse.

:func:`layout` reduces such a text to what decides the CDR byte layout (field names and
types, recursively; no comments, constants or defaults), so that a definition recorded by
another tool (``rosbags`` regenerates its text without comments) can be checked against the
installed one before raw bytes are replayed.
"""

from __future__ import annotations

import functools
import json
import os
import pathlib
import re

SEPARATOR = '=' * 80

# Types that are not messages (the rosidl primitive types; rosbag2 lists all but wstring).
PRIMITIVE_TYPES = frozenset({
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
    'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring', 'octet'})

# One serialized size and alignment, different spellings.
_PRIMITIVE_ALIASES = {'byte': 'uint8', 'char': 'uint8', 'octet': 'uint8'}

# The field-type pattern of rosbag2_storage_mcap (MSG_FIELD_TYPE_REGEX).
_MSG_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_TYPE_NAME = re.compile(r'^([a-zA-Z][a-zA-Z0-9_]*)/(?:(msg|srv)/)?([a-zA-Z][a-zA-Z0-9_]*)$')


def split_type_name(type_name: str) -> tuple[str, str, str]:
    """``pkg/msg/Name`` or ``pkg/Name`` -> ``(pkg, 'msg', Name)``; ValueError otherwise."""
    match = _TYPE_NAME.match(type_name)
    if not match:
        raise ValueError(f'not a message type name: {type_name!r}')
    return match.group(1), match.group(2) or 'msg', match.group(3)


def short_type_name(type_name: str) -> str:
    """``pkg/msg/Name`` -> ``pkg/Name`` (the spelling of ``MSG:`` lines)."""
    pkg, _, name = split_type_name(type_name)
    return f'{pkg}/{name}'


def _prefixes() -> list[pathlib.Path]:
    return [pathlib.Path(p) for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep)
            if p]


@functools.cache
def interface_file(type_name: str, suffix: str = '.msg') -> pathlib.Path:
    """Path of ``share/<pkg>/<msg|srv>/<Name><suffix>`` in the first ament prefix that has it.

    Raises
    ------
    LookupError
        When no prefix of ``AMENT_PREFIX_PATH`` holds the file.
    """
    pkg, namespace, name = split_type_name(type_name)
    for prefix in _prefixes():
        path = prefix / 'share' / pkg / namespace / f'{name}{suffix}'
        if path.is_file():
            return path
    raise LookupError(f'no {namespace}/{name}{suffix} of package {pkg} in AMENT_PREFIX_PATH')


def _dependencies(text: str, package: str) -> set[str]:
    deps: set[str] = set()
    for match in _MSG_FIELD_TYPE.finditer(text):
        field_type = match.group(1)
        if field_type in PRIMITIVE_TYPES:
            continue
        deps.add(field_type if '/' in field_type else f'{package}/{field_type}')
    return deps


@functools.cache
def full_definition(type_name: str) -> str:
    """The ``ros2msg`` schema text rosbag2 records for ``type_name`` (see module docstring).

    Parameters
    ----------
    type_name : str
        ``pkg/msg/Name`` or ``pkg/Name``.

    Raises
    ------
    LookupError
        When a ``.msg`` file of the type or of one of its nested types is not installed.
    """
    seen: set[str] = set()

    def append(name: str, depth: int) -> str:
        if depth <= 0:
            raise LookupError(f'nesting of {type_name} too deep')
        pkg, _, _ = split_type_name(name)
        text = interface_file(name).read_text(encoding='utf-8')
        result = text
        for dep in sorted(_dependencies(text, pkg)):
            if dep not in seen:
                seen.add(dep)
                result += f'\n{SEPARATOR}\nMSG: {dep}\n' + append(dep, depth - 1)
        return result

    return append(type_name, 50)


@functools.cache
def type_hash(type_name: str) -> str:
    """RIHS01 type hash of an installed type, from its ``.json`` type description ('' if none)."""
    try:
        data = json.loads(interface_file(type_name, '.json').read_text(encoding='utf-8'))
    except (LookupError, OSError, ValueError):
        return ''
    wanted = '{}/{}/{}'.format(*split_type_name(type_name))
    for entry in data.get('type_hashes', []):
        if entry.get('type_name') == wanted:
            return str(entry.get('hash_string', ''))
    return ''


# -- comparing definitions ---------------------------------------------------------------------

Layout = tuple[tuple[str, str, object], ...]


def _sections(text: str, root: str) -> dict[str, str]:
    """Split a full ``ros2msg`` text into ``{pkg/Name: body}``."""
    sections: dict[str, str] = {}
    name = short_type_name(root)
    body: list[str] = []
    lines = text.splitlines()
    i = 0
    while i < len(lines):
        line = lines[i]
        if line.startswith('===') and set(line.strip()) == {'='}:
            sections.setdefault(name, '\n'.join(body))
            nxt = lines[i + 1].strip() if i + 1 < len(lines) else ''
            if not nxt.startswith('MSG:'):
                raise ValueError(f'definition section without "MSG:" line in {root}')
            name = short_type_name(nxt[4:].strip())
            body = []
            i += 2
            continue
        body.append(line)
        i += 1
    sections.setdefault(name, '\n'.join(body))
    return sections


def _fields(body: str, package: str) -> list[tuple[str, str, str]]:
    """``(name, base_type, array_suffix)`` of every field of one section (constants dropped)."""
    fields = []
    for raw in body.splitlines():
        line = raw.strip()
        if not line or line.startswith('#'):
            continue
        head = line.split('#', 1)[0] if "'" not in line and '"' not in line else line
        parts = head.split()
        if len(parts) < 2:
            continue
        if '=' in parts[1] or (len(parts) > 2 and parts[2].startswith('=')):
            continue  # a constant: not part of the serialized data
        field_type, name = parts[0], parts[1]
        array = ''
        if '[' in field_type:
            field_type, rest = field_type.split('[', 1)
            array = '[' + rest
        bound = ''
        if '<=' in field_type:
            field_type, bound = field_type.split('<=', 1)
            bound = '<=' + bound
        if field_type in PRIMITIVE_TYPES:
            base = _PRIMITIVE_ALIASES.get(field_type, field_type) + bound
        elif field_type == 'Header':
            base = 'std_msgs/Header'
        elif '/' in field_type:
            base = short_type_name(field_type)
        else:
            base = f'{package}/{field_type}'
        fields.append((name, base, array))
    return fields


def layout(text: str, root: str) -> Layout:
    """What decides the CDR layout of ``root`` given its full ``ros2msg`` definition ``text``.

    Returns a nested tuple ``((field, type, sub-layout or ''), ...)``; two definitions whose
    layouts are equal serialize identically.

    Raises
    ------
    ValueError
        When a nested type has no section in ``text`` or the text is malformed.
    """
    sections = _sections(text, root)

    def build(name: str, depth: int) -> Layout:
        if depth <= 0:
            raise ValueError(f'nesting of {root} too deep')
        if name not in sections:
            raise ValueError(f'definition of {root} lacks the nested type {name}')
        pkg = name.split('/', 1)[0]
        out = []
        for field, base, array in _fields(sections[name], pkg):
            sub: object = '' if '/' not in base else build(base, depth - 1)
            out.append((field, base + array, sub))
        return tuple(out)

    return build(short_type_name(root), 50)


def installed_layout(type_name: str) -> Layout:
    """:func:`layout` of the installed definition of ``type_name``."""
    return layout(full_definition(type_name), type_name)
