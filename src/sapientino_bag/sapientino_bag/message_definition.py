"""Complete message definitions (``ros2msg``) and type hashes, read from the packages' share dirs.

No ROS client library here, only ``ament_index_python`` to find ``share/<pkg>/msg/<Type>.msg``.
The text is laid out exactly as rosbag2's LocalMessageDefinitionSource builds it (see
rosbag2/docs/message_definition_encoding.md): the type's own ``.msg`` text, then for every
dependency, depth first in sorted order and each once, a newline, a line of 80 ``=``, a line
``MSG: <pkg>/<Type>`` (the name as written in the field) and that type's ``.msg`` text.
If a type has no ``.msg`` file rosbag2 falls back to ``.idl`` (``ros2idl``); so do we.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

DELIMITER = '=' * 80 + '\n'
# First token of each line (the field type); same expression as rosbag2's MSG_FIELD_TYPE_REGEX.
_MSG_FIELD_TYPE = re.compile(r'(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+')
_IDL_INCLUDE = re.compile(r'(?:^|\n)#include\s+(?:"|<)([a-zA-Z0-9_/]+)\.idl(?:"|>)')
_PRIMITIVES = frozenset({
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16', 'int32',
    'uint32', 'int64', 'uint64', 'string', 'wstring'})
_ROS_NAME = r'[a-zA-Z][a-zA-Z0-9_]*'
_TYPE_NAME = re.compile(rf'^({_ROS_NAME})/(?:({_ROS_NAME})/)?({_ROS_NAME})$')


class DefinitionNotFound(LookupError):
    """No .msg/.idl file for a type (its package is not installed or the name is wrong)."""


@dataclass(frozen=True)
class MessageDefinition:
    type_name: str      # e.g. 'nav_msgs/msg/Odometry'
    encoding: str       # 'ros2msg', 'ros2idl' or '' (no definition found)
    text: str


def _split(type_name: str) -> tuple[str, str, str]:
    match = _TYPE_NAME.match(type_name)
    if not match:
        raise DefinitionNotFound(f'message type name {type_name!r} not understood')
    package, namespace, name = match.groups()
    return package, namespace or 'msg', name


def definition_file(type_name: str, extension: str) -> Path:
    """Path of ``share/<pkg>/<msg>/<Type><extension>``; DefinitionNotFound if missing."""
    package, namespace, name = _split(type_name)
    try:
        share = Path(get_package_share_directory(package))
    except (PackageNotFoundError, ValueError) as exc:
        raise DefinitionNotFound(f'package {package!r} of {type_name} not found') from exc
    path = share / namespace / f'{name}{extension}'
    if not path.is_file():
        raise DefinitionNotFound(f'no {extension} file for {type_name} ({path})')
    return path


@lru_cache(maxsize=None)
def _load(type_name: str, extension: str) -> tuple[str, tuple[str, ...]]:
    text = definition_file(type_name, extension).read_text()
    package = _split(type_name)[0]
    if extension == '.msg':
        deps = set()
        for field_type in _MSG_FIELD_TYPE.findall(text):
            if field_type in _PRIMITIVES:
                continue
            deps.add(field_type if '/' in field_type else f'{package}/{field_type}')
    else:
        deps = set(_IDL_INCLUDE.findall(text))
    return text, tuple(sorted(deps))


def _full_text(root: str, extension: str, tag: str) -> str:
    seen: set[str] = set()

    def append(type_name: str, depth: int) -> str:
        if depth <= 0:
            raise DefinitionNotFound(f'dependencies of {root} nest too deep')
        text, deps = _load(type_name, extension)
        for dep in deps:
            if dep not in seen:
                seen.add(dep)
                text += '\n' + DELIMITER + f'{tag}: {dep}\n' + append(dep, depth - 1)
        return text

    return append(root, 50)


@lru_cache(maxsize=None)
def full_definition(type_name: str) -> MessageDefinition:
    """The complete definition of ``type_name`` ('pkg/msg/Type'), as rosbag2 stores it."""
    try:
        return MessageDefinition(type_name, 'ros2msg', _full_text(type_name, '.msg', 'MSG'))
    except DefinitionNotFound:
        pass
    try:
        text = DELIMITER + f'IDL: {type_name}\n' + _full_text(type_name, '.idl', 'IDL')
        return MessageDefinition(type_name, 'ros2idl', text)
    except DefinitionNotFound:
        return MessageDefinition(type_name, '', '')


@lru_cache(maxsize=None)
def type_description_hash(type_name: str) -> str:
    """The RIHS01 type hash from ``share/<pkg>/msg/<Type>.json`` ('' if not available)."""
    try:
        data = json.loads(definition_file(type_name, '.json').read_text())
    except (DefinitionNotFound, OSError, ValueError):
        return ''
    for entry in data.get('type_hashes', []):
        if entry.get('type_name') == type_name:
            return str(entry.get('hash_string', ''))
    return ''
