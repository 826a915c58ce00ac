"""An on-disk cache of translated task DFAs, shared by every node and trainer on a machine.

No ROS here, no flloat. flloat's formula -> automaton translation takes seconds to minutes for
longer formulas and every process (monitor, agent, each trainer) would pay it at start-up; the
result is small, so it is stored once per formula and read back in milliseconds.

Where. ``$SAPIENTINO_DFA_CACHE`` if set (a directory; the empty string or ``off`` disables the
cache), else ``$XDG_CACHE_HOME/sapientino/dfa``, else ``~/.cache/sapientino/dfa``.

Key. The SHA-256 of the formula text, the grammar that parses it (``ldlf``/``ltlf``), flloat's
installed version and :data:`TRANSLATION_VERSION` (bumped whenever our conversion of flloat's
automaton changes: the alphabet of one-proposition labels, the merging of terminal states, the
numbering). A different flloat or a changed conversion therefore never reads an old entry.

Entries are JSON files written atomically (a temporary file in the same directory, then
``os.replace``), so concurrent writers of the same entry and a crash mid-write leave either no
entry or a whole one. An entry that cannot be read, is not valid JSON, belongs to another key
or does not decode to a DFA is reported with a :class:`DfaCacheWarning` and rebuilt; a cache
directory that cannot be created or written only warns: the cache is never the reason a task
fails to start.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import warnings
from importlib import metadata
from pathlib import Path
from typing import Any, Callable, TypeVar

#: Environment variable naming the cache directory ('' or 'off' = no cache).
CACHE_ENV = 'SAPIENTINO_DFA_CACHE'
#: Version of our flloat-automaton -> Dfa conversion (part of every key).
TRANSLATION_VERSION = 3
#: Format tag of an entry file.
ENTRY_FORMAT = 'sapientino-dfa-cache/1'

T = TypeVar('T')


class DfaCacheWarning(UserWarning):
    """The DFA cache could not be used for one entry (it is rebuilt or skipped)."""


def cache_directory() -> Path | None:
    """The cache directory from the environment (see the module docstring); None = disabled."""
    configured = os.environ.get(CACHE_ENV)
    if configured is not None:
        if configured.strip() in ('', 'off'):
            return None
        return Path(configured).expanduser()
    base = os.environ.get('XDG_CACHE_HOME') or str(Path.home() / '.cache')
    return Path(base) / 'sapientino' / 'dfa'


def translator_version() -> str:
    """flloat's installed version (read from its metadata; flloat is not imported)."""
    try:
        return metadata.version('flloat')
    except metadata.PackageNotFoundError:
        return 'none'


def cache_key(formula_text: str, parser_kind: str) -> dict[str, Any]:
    """What identifies an entry: formula, grammar, translator and conversion versions."""
    return {'formula': formula_text, 'parser': parser_kind, 'flloat': translator_version(),
            'translation': TRANSLATION_VERSION}


def _entry_path(directory: Path, key: dict[str, Any]) -> Path:
    digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode('utf-8')).hexdigest()
    return directory / f'{digest}.json'


def load(key: dict[str, Any], decode: Callable[[Any], T],
         directory: Path | None = None) -> T | None:
    """The cached value for ``key`` decoded by ``decode`` (which raises ValueError/TypeError/
    KeyError on bad data), or None when there is no usable entry (a bad one warns)."""
    directory = cache_directory() if directory is None else directory
    if directory is None:
        return None
    path = _entry_path(directory, key)
    try:
        text = path.read_text(encoding='utf-8')
    except (FileNotFoundError, NotADirectoryError):
        return None  # no entry yet (a directory that cannot exist warns when storing)
    except (OSError, UnicodeDecodeError) as error:
        _warn(f'cannot read DFA cache entry {path}: {error}; rebuilding it')
        return None
    try:
        entry = json.loads(text)
        if not isinstance(entry, dict) or entry.get('format') != ENTRY_FORMAT:
            raise ValueError(f'not a {ENTRY_FORMAT} entry')
        if entry.get('key') != key:
            raise ValueError(f'the entry is for {entry.get("key")!r}, not {key!r}')
        return decode(entry['dfa'])
    except (ValueError, TypeError, KeyError) as error:
        _warn(f'corrupt DFA cache entry {path} ({error}); rebuilding it')
        return None


def store(key: dict[str, Any], value: Any, directory: Path | None = None) -> Path | None:
    """Write ``value`` (JSON-ready) for ``key`` atomically; the entry's path, None if not
    written (disabled, or the directory is not writable: that warns)."""
    directory = cache_directory() if directory is None else directory
    if directory is None:
        return None
    path = _entry_path(directory, key)
    text = json.dumps({'format': ENTRY_FORMAT, 'key': key, 'dfa': value}, indent=1)
    try:
        directory.mkdir(parents=True, exist_ok=True)
        handle, temporary = tempfile.mkstemp(prefix=path.stem, suffix='.tmp', dir=directory)
        try:
            with os.fdopen(handle, 'w', encoding='utf-8') as stream:
                stream.write(text)
            os.replace(temporary, path)
        except BaseException:
            Path(temporary).unlink(missing_ok=True)
            raise
    except OSError as error:
        _warn(f'cannot write DFA cache entry in {directory}: {error} (set {CACHE_ENV} to a '
              'writable directory, or to "off")')
        return None
    return path


def _warn(message: str) -> None:
    warnings.warn(message, DfaCacheWarning, stacklevel=3)
