"""The ASCII map parser, the seed maps and their error messages (sapientino_contract.maps)."""

import pytest

from sapientino_contract.maps import (COLOUR_LEGEND, COLOUR_NAMES, SEED_MAPS, SEED_TASKS, GridMap,
                                 MapError, load_map, parse_map)


def test_seed_maps_parse_with_their_sizes_and_colours():
    sizes = {'map1_easy': (8, 4), 'map2_easy': (9, 4), 'map2_hard': (9, 4),
             'map3_easy': (9, 4), 'map4_easy': (9, 4), 'map3_hard': (11, 6)}
    assert set(SEED_MAPS) == set(sizes) == set(SEED_TASKS)
    for name, (cols, rows) in sizes.items():
        grid = load_map(name)
        assert (grid.cols, grid.rows) == (cols, rows), name
        assert grid.initial_cell == (2, 2)
        assert not grid.is_blocked(2, 2)
        assert set(grid.colours) == set(SEED_TASKS[name]), name


def test_seed_map_cells_are_the_brief_exactly():
    grid = load_map('map3_hard')
    assert grid.colour_at(5, 1) == 'blue'
    assert grid.colour_at(2, 3) == 'red'
    assert grid.colour_at(7, 3) == 'green'
    assert [grid.is_blocked(5, r) for r in range(6)] == [False, False, True, True, True, True]
    assert all(grid.is_blocked(c, 5) for c in range(11))
    grid = load_map('map4_easy')
    assert grid.cells_of('yellow') == [(7, 1)]
    assert grid.cells_of('green') == [(8, 3)]
    assert load_map('map2_hard').cells_of('blue') == [(0, 0)]
    assert load_map('map1_easy').cells_of('blue') == [(7, 0)]


def test_helpers_outside_the_grid():
    grid = load_map('map1_easy')
    assert grid.is_blocked(-1, 0) and grid.is_blocked(8, 0) and grid.is_blocked(0, 4)
    assert grid.colour_at(-1, 0) is None and grid.colour_at(2, 2) is None
    assert len(grid.free_cells()) == 32


def test_colour_legend_and_codes_are_map_independent():
    assert COLOUR_LEGEND == {'r': 'red', 'g': 'green', 'b': 'blue', 'y': 'yellow',
                             'p': 'pink', 'o': 'orange'}
    assert COLOUR_NAMES == ('blue', 'green', 'orange', 'pink', 'red', 'yellow')
    grid = parse_map('|po  |\n|    |\n|    |\n')
    assert grid.colours == ('orange', 'pink')
    assert grid.colour_names == COLOUR_NAMES
    assert grid.colour_code_grid[0, 0] == COLOUR_NAMES.index('pink')
    assert grid.colour_code_grid[0, 2] == -1


def test_round_trip_text_indentation_and_blank_lines():
    text = '\n   |b  |\n\n   |  #|  \n   |   |\n'
    grid = parse_map(text)
    assert grid.cells == ('b  ', '  #', '   ')
    assert parse_map(grid.to_text()) == grid


def test_load_map_from_file(tmp_path):
    path = tmp_path / 'mine.txt'
    path.write_text('|g   |\n|    |\n|   r|\n')
    grid = load_map(path, initial_cell=(1, 1))
    assert grid.initial_cell == (1, 1)
    assert grid.colours == ('green', 'red')
    assert isinstance(grid, GridMap)


def test_unknown_name_is_refused():
    with pytest.raises(MapError, match='no_such_map: neither a seed map'):
        load_map('no_such_map')


@pytest.mark.parametrize('text, cell, expected', [
    ('|  b |\n|  x |\n|    |\n', (2, 2), r"f\.txt:2:4: unknown cell character 'x'"),
    ('|    |\n|   |\n|    |\n', (2, 2), r'f\.txt:2:1: ragged rows: this row has 3 cells, line 1'),
    ('', (2, 2), r'f\.txt:1:1: empty map'),
    ('\n||\n', (2, 2), r'f\.txt:2:1: empty map'),
    ('|    |\n   b   |\n', (2, 2), r"f\.txt:2:4: row must start with '\|', found 'b'"),
    ('|    |\n  |  b \n', (2, 0), r"f\.txt:2:7: row must end with '\|'"),
    ('|    |\n|    |\n|    |\n', (4, 1), r'f\.txt:1:1: start cell \(column 4, row 1\) is outside'),
    ('|    |\n|    |\n|  # |\n', (2, 2), r'f\.txt:3:4: start cell \(column 2, row 2\) is a wall'),
    ('|    |\n', (0.5, 0), r'f\.txt: start cell must be two integers'),
])
def test_parse_errors_name_file_line_and_column(text, cell, expected):
    with pytest.raises(MapError, match=expected):
        parse_map(text, source='f.txt', initial_cell=cell)


def test_file_errors_name_the_path(tmp_path):
    path = tmp_path / 'bad.txt'
    path.write_text('|  |\n|   |\n')
    with pytest.raises(MapError, match=rf'{path}:2:1: ragged'):
        load_map(path, initial_cell=(0, 0))
    assert issubclass(MapError, ValueError)


def test_shipped_map_files_are_the_seed_maps():
    from pathlib import Path

    folder = Path(__file__).parents[1] / 'src' / 'sapientino_sim' / 'maps'
    assert sorted(p.stem for p in folder.glob('*.txt')) == sorted(SEED_MAPS)
    for name in SEED_MAPS:
        assert load_map(folder / f'{name}.txt') == load_map(name)
