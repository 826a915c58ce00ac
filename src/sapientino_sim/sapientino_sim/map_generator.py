"""Seeded random maps with a task the planner proves solvable, and the generated benchmark suite.

No ROS here. A map is drawn from a :class:`MapSpec` (size, wall density, colours, task kind,
seed):

1. walls: straight segments (2 to ``max(cols, rows) // 3 + 1`` cells, horizontal or vertical)
   at random places until the wall share reaches ``wall_density``; the start cell
   (:data:`sapientino_contract.maps.DEFAULT_INITIAL_CELL`, the start every map file gets) and its
   four neighbours stay free; free cells that are not 4-connected to the start become walls;
2. colours: one cell per colour of the task, at random free cells at least 3 cells (Manhattan)
   from the start and 2 from each other. The colour a task forbids (``never``, ``until``:
   always yellow) is a *barrier* instead: a straight line of cells of that colour (0.6 of the
   map's side along it) placed between the start and the first colour where it fits, so that
   avoiding it matters;
3. the task string of the kind (:func:`task_string`);
4. the planner (:func:`sapientino_sim.planner.plan`) must find a path from the start that
   reaches the goal without a failure state; otherwise the next attempt is drawn (attempt k
   uses the generator ``numpy.random.default_rng([seed, k])``), so the result depends only on
   the spec.

Task kinds, with the ``n`` colours of the spec (``c1, c2, ...`` = blue, red, green, pink,
orange; for ``until`` and ``never`` ``cn`` is yellow, the forbidden colour):

- ``sequence``: ``c1,c2,...,cn`` (the colour-list shorthand);
- ``either``: ``F c1 & F c2 & ... & F cn`` (every colour, in any order);
- ``until``: avoid ``cn`` until ``c1``, and visit ``c1 .. c(n-1)`` in order:
  ``(!cn U c1) & F(c1 & X F(c2 ...))``;
- ``never``: never ``cn``, and visit ``c1 .. c(n-1)`` in order:
  ``G(!cn) & F(c1 & X F(c2 ...))``.

    python -m sapientino_sim.map_generator --cols 12 --rows 8 --walls 0.15 --colours 3 \\
        --kind never --seed 4 --out mymap.txt
    python -m sapientino_sim.map_generator --suite generated --out-dir bench/generated_suite
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import deque
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from automaton_monitor.task import Task
from sapientino_contract.maps import (
    BLANK, COLOUR_LEGEND, DEFAULT_INITIAL_CELL, WALL, GridMap, parse_map)
from sapientino_sim.planner import plan

#: Colours to visit, in the order specs use them (c1, c2, ...).
COLOUR_ORDER: tuple[str, ...] = ('blue', 'red', 'green', 'pink', 'orange', 'yellow')
#: The colour a task with a failure state forbids (the sixth colour of the map format).
FORBIDDEN_COLOUR = 'yellow'
LETTER_OF: dict[str, str] = {name: letter for letter, name in COLOUR_LEGEND.items()}
TASK_KINDS = ('sequence', 'either', 'until', 'never')
#: Attempts per spec before giving up (each is a fresh draw).
MAX_ATTEMPTS = 200


class GenerationError(ValueError):
    """A spec that cannot give a solvable map (bad parameters, or no attempt was solvable)."""


@dataclass(frozen=True)
class MapSpec:
    """What to generate. ``colours`` = number of colours (2..6) of the task."""

    name: str
    cols: int
    rows: int
    wall_density: float
    colours: int
    kind: str
    seed: int

    def check(self) -> None:
        col, row = DEFAULT_INITIAL_CELL
        if self.cols < col + 3 or self.rows < row + 2:
            raise GenerationError(f'{self.name}: {self.cols} x {self.rows} is too small (at '
                                  f'least {col + 3} x {row + 2}: the start is column {col}, '
                                  f'row {row})')
        if not 0.0 <= self.wall_density <= 0.4:
            raise GenerationError(f'{self.name}: wall density {self.wall_density} is not in '
                                  '[0, 0.4]')
        if self.kind not in TASK_KINDS:
            raise GenerationError(f'{self.name}: task kind {self.kind!r} is not one of '
                                  f'{", ".join(TASK_KINDS)}')
        if not 2 <= self.colours <= len(COLOUR_ORDER):
            raise GenerationError(f'{self.name}: {self.colours} colours: give 2 to '
                                  f'{len(COLOUR_ORDER)}')

    @property
    def forbidden(self) -> str | None:
        """The colour the task forbids (a barrier on the map), None for sequence/either."""
        return FORBIDDEN_COLOUR if self.kind in ('until', 'never') else None

    @property
    def colour_names(self) -> tuple[str, ...]:
        """The task's colours: those to visit in order, then the forbidden one (if any)."""
        if self.forbidden is None:
            return COLOUR_ORDER[:self.colours]
        visit = tuple(c for c in COLOUR_ORDER if c != self.forbidden)[:self.colours - 1]
        return visit + (self.forbidden,)


@dataclass(frozen=True)
class GeneratedMap:
    """A generated map, its task and the planner's optimum from the start (steps)."""

    spec: MapSpec
    grid: GridMap
    task: str
    optimum: int
    attempt: int

    def entry(self, map_file: str) -> dict:
        """The suite file's record of this map."""
        return {'name': self.spec.name, 'map': map_file, 'task': self.task,
                'kind': self.spec.kind, 'size': [self.spec.cols, self.spec.rows],
                'colours': self.spec.colours, 'planner_steps': self.optimum,
                'spec': asdict(self.spec), 'attempt': self.attempt}


def ltlf_sequence(colours: tuple[str, ...] | list[str]) -> str:
    """``F(c1 & X F(c2 & X F c3))``: visit the colours in this order."""
    formula = f'F {colours[-1]}'
    for colour in reversed(colours[:-1]):
        formula = f'F({colour} & X {formula})'
    return formula


def task_string(kind: str, colours: tuple[str, ...]) -> str:
    """The task of a kind over ``colours`` (see the module docstring)."""
    if kind == 'sequence':
        return ','.join(colours)
    if kind == 'either':
        return ' & '.join(f'F {c}' for c in colours)
    avoid, visit = colours[-1], colours[:-1]
    if kind == 'until':
        return f'(!{avoid} U {visit[0]}) & {ltlf_sequence(visit)}'
    if kind == 'never':
        return f'G(!{avoid}) & {ltlf_sequence(visit)}'
    raise GenerationError(f'unknown task kind {kind!r}')


def _connected_to(free: np.ndarray, start: tuple[int, int]) -> np.ndarray:
    """4-connected component of ``free`` (rows x cols) containing ``start`` (col, row)."""
    rows, cols = free.shape
    seen = np.zeros_like(free)
    queue = deque([start])
    seen[start[1], start[0]] = True
    while queue:
        c, r = queue.popleft()
        for dc, dr in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            nc, nr = c + dc, r + dr
            if 0 <= nc < cols and 0 <= nr < rows and free[nr, nc] and not seen[nr, nc]:
                seen[nr, nc] = True
                queue.append((nc, nr))
    return seen


def draw_layout(spec: MapSpec, rng: np.random.Generator) -> list[list[str]] | None:
    """One random layout (cells[row][col]) for ``spec``; None when the colours do not fit."""
    cols, rows = spec.cols, spec.rows
    start = DEFAULT_INITIAL_CELL
    protected = {start, *((start[0] + dc, start[1] + dr)
                          for dc, dr in ((1, 0), (-1, 0), (0, 1), (0, -1)))}
    cells = [[BLANK] * cols for _ in range(rows)]
    target = round(spec.wall_density * cols * rows)
    longest = max(cols, rows) // 3 + 1
    walls = 0
    for _ in range(50 * cols * rows):
        if walls >= target:
            break
        length = int(rng.integers(2, longest + 1))
        horizontal = bool(rng.integers(2))
        c0, r0 = int(rng.integers(cols)), int(rng.integers(rows))
        for i in range(length):
            c, r = (c0 + i, r0) if horizontal else (c0, r0 + i)
            if 0 <= c < cols and 0 <= r < rows and (c, r) not in protected \
                    and cells[r][c] != WALL and walls < target:
                cells[r][c] = WALL
                walls += 1
    free = np.array([[cell != WALL for cell in row] for row in cells])
    reachable = _connected_to(free, start)
    for r in range(rows):
        for c in range(cols):
            if not reachable[r, c]:
                cells[r][c] = WALL

    def candidates(min_start: int, taken: list[tuple[int, int]], gap: int):
        return [(c, r) for r in range(rows) for c in range(cols)
                if cells[r][c] == BLANK and abs(c - start[0]) + abs(r - start[1]) >= min_start
                and all(abs(c - tc) + abs(r - tr) >= gap for tc, tr in taken)]

    placed: list[tuple[int, int]] = []
    targets = [name for name in spec.colour_names if name != spec.forbidden]
    for name in targets:
        options = candidates(3, placed, 2)
        if not options:
            return None
        c, r = options[int(rng.integers(len(options)))]
        cells[r][c] = LETTER_OF[name]
        placed.append((c, r))
    if spec.forbidden is not None:
        if not _place_barrier(cells, spec, placed, rng):
            return None
    return cells


def _place_barrier(cells: list[list[str]], spec: MapSpec, targets: list[tuple[int, int]],
                   rng: np.random.Generator) -> bool:
    """A line of the forbidden colour on blank cells, crossing the way from the start to the
    first target where possible (a few random lines are tried; the one with most cells between
    start and target wins)."""
    cols, rows = spec.cols, spec.rows
    start = DEFAULT_INITIAL_CELL
    letter = LETTER_OF[spec.forbidden]
    first = targets[0]
    best: tuple[float, list[tuple[int, int]]] | None = None
    for _ in range(30):
        vertical = bool(rng.integers(2))
        length = max(2, round(0.6 * (rows if vertical else cols)))
        if vertical:
            c = int(rng.integers(cols))
            r0 = int(rng.integers(max(rows - length, 0) + 1))
            line = [(c, r) for r in range(r0, min(r0 + length, rows))]
        else:
            r = int(rng.integers(rows))
            c0 = int(rng.integers(max(cols - length, 0) + 1))
            line = [(c, r) for c in range(c0, min(c0 + length, cols))]
        line = [(c, r) for c, r in line if cells[r][c] == BLANK
                and abs(c - start[0]) + abs(r - start[1]) >= 2]
        if len(line) < 2:
            continue
        # Score: cells lying inside the box spanned by the start and the first target.
        lo_c, hi_c = sorted((start[0], first[0]))
        lo_r, hi_r = sorted((start[1], first[1]))
        score = sum(lo_c <= c <= hi_c and lo_r <= r <= hi_r for c, r in line) + 0.01 * len(line)
        if best is None or score > best[0]:
            best = (score, line)
    if best is None:
        return False
    for c, r in best[1]:
        cells[r][c] = letter
    return True


def generate(spec: MapSpec, resolution: float = 0.1, max_steps: int = 400) -> GeneratedMap:
    """The first attempt of ``spec`` whose task the planner solves from the start.

    Raises :class:`GenerationError` when the spec is invalid or no attempt is solvable.
    """
    spec.check()
    task = task_string(spec.kind, spec.colour_names)
    tables = Task.from_task_string(task)
    for attempt in range(MAX_ATTEMPTS):
        rng = np.random.default_rng([spec.seed, attempt])
        layout = draw_layout(spec, rng)
        if layout is None:
            continue
        grid = parse_map(''.join(f'|{"".join(row)}|\n' for row in layout), source=spec.name)
        try:
            result = plan(grid, tables, resolution=resolution, max_steps=max_steps)
        except ValueError as error:  # a map too large for the planner's key space
            raise GenerationError(f'{spec.name}: {error}') from None
        if result.steps is not None:
            return GeneratedMap(spec, grid, task, result.steps, attempt)
    raise GenerationError(f'{spec.name}: no solvable map in {MAX_ATTEMPTS} attempts (fewer '
                          'walls or colours, or a larger map)')


#: The generated benchmark suite (issue 21): fixed specs, so the maps are the same everywhere.
#: 6 x 4 to 16 x 12, 2 to 6 colours, sequences and tasks with failure states.
GENERATED_SUITE: tuple[MapSpec, ...] = (
    MapSpec('gen01_6x4_seq2', 6, 4, 0.0, 2, 'sequence', 101),
    MapSpec('gen02_8x5_either2', 8, 5, 0.05, 2, 'either', 102),
    MapSpec('gen03_9x5_never3', 9, 5, 0.0, 3, 'never', 103),
    MapSpec('gen04_10x6_until3', 10, 6, 0.05, 3, 'until', 104),
    MapSpec('gen05_10x8_seq3', 10, 8, 0.1, 3, 'sequence', 105),
    MapSpec('gen06_12x8_seq4', 12, 8, 0.12, 4, 'sequence', 106),
    MapSpec('gen07_12x10_never3', 12, 10, 0.1, 3, 'never', 107),
    MapSpec('gen08_12x10_until3', 12, 10, 0.1, 3, 'until', 108),
    MapSpec('gen09_14x10_seq4', 14, 10, 0.12, 4, 'sequence', 109),
    MapSpec('gen10_14x10_either3', 14, 10, 0.1, 3, 'either', 110),
    MapSpec('gen11_16x12_seq5', 16, 12, 0.12, 5, 'sequence', 111),
    MapSpec('gen12_16x12_seq6', 16, 12, 0.1, 6, 'sequence', 112),
    MapSpec('gen13_16x12_never4', 16, 12, 0.1, 4, 'never', 113),
    MapSpec('gen14_14x12_until4', 14, 12, 0.1, 4, 'until', 114),
)


def write_suite(directory: Path, specs: tuple[MapSpec, ...] = GENERATED_SUITE) -> list[dict]:
    """Generate every spec into ``directory``: ``<name>.txt`` maps and ``suite.json``."""
    directory.mkdir(parents=True, exist_ok=True)
    entries = []
    for spec in specs:
        generated = generate(spec)
        path = directory / f'{spec.name}.txt'
        path.write_text(generated.grid.to_text())
        entries.append(generated.entry(path.name))
    (directory / 'suite.json').write_text(json.dumps({'maps': entries}, indent=1) + '\n')
    return entries


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='generate_map', description='A seeded random map whose task the planner solves '
        '(the map goes to --out or stdout, the task string to stderr).')
    parser.add_argument('--cols', type=int, default=12)
    parser.add_argument('--rows', type=int, default=8)
    parser.add_argument('--walls', type=float, default=0.1, help='wall share of the cells')
    parser.add_argument('--colours', type=int, default=3, help='colours of the task (2..6)')
    parser.add_argument('--kind', default='sequence', choices=TASK_KINDS)
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--out', default='', help='map file to write (default: stdout)')
    parser.add_argument('--suite', choices=('generated',), default=None,
                        help='write the whole generated benchmark suite to --out-dir instead')
    parser.add_argument('--out-dir', default='generated_suite')
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.suite:
            entries = write_suite(Path(args.out_dir))
            print(f'generate_map: {len(entries)} maps and suite.json in {args.out_dir}',
                  file=sys.stderr)
            return 0
        spec = MapSpec(Path(args.out).stem or 'generated', args.cols, args.rows, args.walls,
                       args.colours, args.kind, args.seed)
        generated = generate(spec)
    except GenerationError as error:
        print(f'generate_map: {error}', file=sys.stderr)
        return 2
    if args.out:
        Path(args.out).write_text(generated.grid.to_text())
    else:
        sys.stdout.write(generated.grid.to_text())
    print(f'task: {generated.task}\nplanner optimum from the start: {generated.optimum} steps',
          file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
