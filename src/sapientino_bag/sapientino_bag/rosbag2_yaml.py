"""A YAML emitter in the block style yaml-cpp gives rosbag2's ``metadata.yaml`` and QoS strings.

No ROS here. PyYAML would produce equivalent YAML, but a different layout (unindented sequences,
other quoting); files that look like rosbag2's are easier to diff against a real recording.
Reading goes through ``yaml.safe_load`` (any YAML 1.1 reader understands this output).
"""

from __future__ import annotations

import json
import re

# Plain scalars that a YAML reader would not read back as the same string.
_NEEDS_QUOTES = re.compile(
    r'^$|^[\s\-?:,\[\]{}#&*!|>\'"%@`~]|[:#]\s|\s$|: |^(true|false|yes|no|on|off|null|~)$'
    r'|^[-+]?(\d|\.\d)', re.IGNORECASE)


def _scalar(value) -> str:
    if value is None:
        return '~'
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, (int, float)):
        return repr(value)
    text = str(value)
    if _NEEDS_QUOTES.search(text) or '\n' in text:
        return json.dumps(text)
    return text


def _emit(value, indent: int, lines: list[str], prefix: str) -> None:
    """Append ``prefix`` + value; ``prefix`` is '' or a key/dash already placed on the line."""
    pad = ' ' * indent
    if isinstance(value, dict) and value:
        first = True
        for key, item in value.items():
            head = prefix if first else pad
            first = False
            if isinstance(item, (dict, list)) and item:
                lines.append(f'{head}{key}:')
                if isinstance(item, dict):
                    _emit(item, indent + 2, lines, ' ' * (indent + 2))
                else:
                    _emit(item, indent + 2, lines, ' ' * (indent + 2))
            else:
                lines.append(f'{head}{key}: {_scalar_or_empty(item)}')
    elif isinstance(value, list) and value:
        for i, item in enumerate(value):
            head = (prefix if i == 0 else pad) + '- '
            if isinstance(item, (dict, list)) and item:
                _emit(item, indent + 2, lines, head)
            else:
                lines.append(f'{head}{_scalar_or_empty(item)}')
    else:
        lines.append(f'{prefix}{_scalar_or_empty(value)}')


def _scalar_or_empty(value) -> str:
    if isinstance(value, dict):
        return '~' if not value else '{}'
    if isinstance(value, list):
        return '[]'
    return _scalar(value)


def dump(value) -> str:
    """YAML text of nested dicts/lists/scalars, without a trailing newline (like YAML::Dump)."""
    lines: list[str] = []
    _emit(value, 0, lines, '')
    return '\n'.join(lines)
