"""The Sapientino grid map: the ASCII format, the six seed maps and the seed tasks.

No ROS here. A map is a block of lines, each row of cells enclosed by ``|`` characters::

    |       b|
    |   #    |

Row 0 is the top line, column 0 the first character after the opening ``|``. Cell centres are
at integer map coordinates (column, row). Cell characters are ``' '`` (blank), ``'#'`` (wall)
and the colour letters of :data:`COLOUR_LEGEND`. Blank lines (only whitespace) are ignored,
as is whitespace outside the enclosing bars, so maps can be indented in a file.

Errors raise :class:`MapError` with ``file:line:column: problem`` (line and column 1-based,
counted in the original text).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

WALL = '#'
BLANK = ' '

#: Cell letter -> colour name. ``r g b y`` come from the brief, ``p o`` are our additions.
COLOUR_LEGEND: dict[str, str] = {
    'r': 'red',
    'g': 'green',
    'b': 'blue',
    'y': 'yellow',
    'p': 'pink',
    'o': 'orange',
}

#: Every colour name the format knows, sorted alphabetically. ``GridMap.colour_names`` is this
#: tuple for every map, so integer colour codes (``VectorSim``) mean the same on every map.
COLOUR_NAMES: tuple[str, ...] = tuple(sorted(COLOUR_LEGEND.values()))

#: Start cell (column, row) of the seed maps and the default of every parsed map.
DEFAULT_INITIAL_CELL: tuple[int, int] = (2, 2)

#: The six seed maps of the design brief, exactly (rows enclosed by ``|``).
SEED_MAPS: dict[str, str] = {
    'map1_easy': (
        '|       b|\n'
        '|        |\n'
        '|        |\n'
        '|        |\n'
    ),
    'map2_easy': (
        '|b        |\n'
        '|         |\n'
        '|         |\n'
        '|        g|\n'
    ),
    'map2_hard': (
        '|b        |\n'
        '|         |\n'
        '|    #    |\n'
        '|    #   g|\n'
    ),
    'map3_easy': (
        '|   b     |\n'
        '|         |\n'
        '| r       |\n'
        '|        g|\n'
    ),
    'map4_easy': (
        '|  b      |\n'
        '|       y |\n'
        '| r       |\n'
        '|        g|\n'
    ),
    'map3_hard': (
        '|           |\n'
        '|     b     |\n'
        '|     #     |\n'
        '|  r  # g   |\n'
        '|     #     |\n'
        '|###########|\n'
    ),
}

#: Seed map name -> the colours to visit, in order (the seed's tasks).
SEED_TASKS: dict[str, tuple[str, ...]] = {
    'map1_easy': ('blue',),
    'map2_easy': ('blue', 'green'),
    'map2_hard': ('blue', 'green'),
    'map3_easy': ('blue', 'red', 'green'),
    'map3_hard': ('blue', 'red', 'green'),
    'map4_easy': ('blue', 'red', 'yellow', 'green'),
}


class MapError(ValueError):
    """A map that cannot be used; the message names file, line and column."""


@dataclass(frozen=True)
class GridMap:
    """A parsed map. Coordinates are (column, row); row 0 is the top line.

    ``cells[row][col]`` is the cell character. The numpy views (``blocked_grid``,
    ``colour_code_grid``) are derived in ``__post_init__`` for the vectorised stepper.
    """

    cells: tuple[str, ...]
    cols: int
    rows: int
    initial_cell: tuple[int, int] = DEFAULT_INITIAL_CELL
    legend: dict[str, str] = field(default_factory=lambda: dict(COLOUR_LEGEND), compare=False)
    source: str = field(default='<string>', compare=False)
    #: True where the cell is a wall; shape (rows, cols).
    blocked_grid: np.ndarray = field(init=False, repr=False, compare=False)
    #: Index into ``colour_names`` per cell, -1 for blank or wall; shape (rows, cols).
    colour_code_grid: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        blocked = np.array([[c == WALL for c in row] for row in self.cells], dtype=bool)
        codes = np.array(
            [[self.colour_names.index(self.legend[c]) if c in self.legend else -1 for c in row]
             for row in self.cells], dtype=np.int64)
        blocked.setflags(write=False)
        codes.setflags(write=False)
        # frozen dataclass: derived fields are set once here.
        object.__setattr__(self, 'blocked_grid', blocked.reshape(self.rows, self.cols))
        object.__setattr__(self, 'colour_code_grid', codes.reshape(self.rows, self.cols))

    @property
    def colour_names(self) -> tuple[str, ...]:
        """Colour code -> name: all legend colours, sorted alphabetically (map-independent)."""
        return tuple(sorted(set(self.legend.values())))

    @property
    def colours(self) -> tuple[str, ...]:
        """The colour names present on this map, sorted alphabetically."""
        return tuple(sorted({self.legend[c] for row in self.cells for c in row
                             if c in self.legend}))

    def in_grid(self, col: int, row: int) -> bool:
        return 0 <= col < self.cols and 0 <= row < self.rows

    def is_blocked(self, col: int, row: int) -> bool:
        """True for a wall cell or a cell outside the grid."""
        return not self.in_grid(col, row) or self.cells[row][col] == WALL

    def colour_at(self, col: int, row: int) -> str | None:
        """The colour name of a cell, None for blank, wall or outside the grid."""
        if not self.in_grid(col, row):
            return None
        return self.legend.get(self.cells[row][col])

    def free_cells(self) -> list[tuple[int, int]]:
        """Every non-wall cell (column, row), row by row."""
        return [(c, r) for r in range(self.rows) for c in range(self.cols)
                if self.cells[r][c] != WALL]

    def cells_of(self, colour: str) -> list[tuple[int, int]]:
        """The cells (column, row) of one colour."""
        return [(c, r) for r in range(self.rows) for c in range(self.cols)
                if self.legend.get(self.cells[r][c]) == colour]

    def to_text(self) -> str:
        """The map in the ASCII format (parses back to an equal map)."""
        return ''.join(f'|{row}|\n' for row in self.cells)


def parse_map(text: str, source: str = '<string>',
              initial_cell: tuple[int, int] = DEFAULT_INITIAL_CELL,
              legend: dict[str, str] | None = None) -> GridMap:
    """Parse the ASCII map format; ``source`` names the file in error messages.

    ``initial_cell`` is (column, row) and must be a free cell of the grid.
    """
    legend = dict(COLOUR_LEGEND if legend is None else legend)
    allowed = {BLANK, WALL, *legend}
    rows: list[str] = []
    first_row_line = 0
    lines = text.splitlines()
    for line_no, line in enumerate(lines, start=1):
        stripped = line.strip()
        if not stripped:
            continue
        indent = len(line) - len(line.lstrip())
        if not stripped.startswith('|'):
            raise MapError(f"{source}:{line_no}:{indent + 1}: row must start with '|', "
                           f'found {stripped[0]!r}')
        if len(stripped) < 2 or not stripped.endswith('|'):
            raise MapError(f"{source}:{line_no}:{indent + len(stripped) + 1}: row must end "
                           f"with '|'")
        body = stripped[1:-1]
        for i, char in enumerate(body):
            if char not in allowed:
                known = ', '.join(repr(c) for c in sorted(allowed))
                raise MapError(f'{source}:{line_no}:{indent + 2 + i}: unknown cell character '
                               f'{char!r} (known: {known})')
        if rows and len(body) != len(rows[0]):
            raise MapError(f'{source}:{line_no}:{indent + 1}: ragged rows: this row has '
                           f'{len(body)} cells, line {first_row_line} has {len(rows[0])}')
        if not rows:
            first_row_line = line_no
        rows.append(body)
    if not rows or not rows[0]:
        where = first_row_line or max(len(lines), 1)
        raise MapError(f'{source}:{where}:1: empty map (no cells between | characters)')
    grid = GridMap(tuple(rows), len(rows[0]), len(rows), _check_cell(initial_cell, source),
                   legend, source)
    col, row = grid.initial_cell
    if not grid.in_grid(col, row):
        raise MapError(f'{source}:{first_row_line}:1: start cell (column {col}, row {row}) is '
                       f'outside the {grid.cols} x {grid.rows} grid')
    if grid.is_blocked(col, row):
        raise MapError(f'{source}:{first_row_line + row}:{col + 2}: start cell (column {col}, '
                       f'row {row}) is a wall')
    return grid


def _check_cell(cell, source: str) -> tuple[int, int]:
    try:
        col, row = cell
        if int(col) != col or int(row) != row:
            raise ValueError
        return int(col), int(row)
    except (TypeError, ValueError):
        raise MapError(f'{source}: start cell must be two integers (column, row), '
                       f'got {cell!r}') from None


def load_map(name_or_path: str | Path,
             initial_cell: tuple[int, int] | None = None) -> GridMap:
    """A seed map by name (``map1_easy`` ...) or a map file by path.

    ``initial_cell`` (column, row) defaults to :data:`DEFAULT_INITIAL_CELL`.
    """
    cell = DEFAULT_INITIAL_CELL if initial_cell is None else initial_cell
    name = str(name_or_path)
    if name in SEED_MAPS:
        return parse_map(SEED_MAPS[name], source=name, initial_cell=cell)
    path = Path(name)
    if not path.is_file():
        raise MapError(f'{name}: neither a seed map ({", ".join(SEED_MAPS)}) nor a map file')
    try:
        text = path.read_text(encoding='utf-8')
    except (OSError, UnicodeDecodeError) as err:
        raise MapError(f'{name}: cannot read map file: {err}') from None
    return parse_map(text, source=str(path), initial_cell=cell)
