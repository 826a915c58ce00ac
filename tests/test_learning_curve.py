"""The learning curve plots training episodes only, in order, and writes a PNG."""

import csv

from crm_agent.learning_curve import plot_learning_curve, read_csv, training_rows

FIELDS = ['episode', 'robot', 'env_steps', 'updates', 'length', 'return', 'success', 'epsilon',
          'greedy', 'wall_s']


def write_episodes(path, rows):
    with path.open('w', newline='') as handle:
        writer = csv.DictWriter(handle, FIELDS)
        writer.writeheader()
        for row in rows:
            writer.writerow({**dict.fromkeys(FIELDS, 0), **row})


def test_greedy_rows_are_left_out_of_the_training_curve(tmp_path):
    write_episodes(tmp_path / 'episodes.csv', [
        {'episode': 1, 'length': 500, 'success': 0, 'greedy': 0},
        {'episode': 2, 'length': 40, 'success': 1, 'greedy': 0},
        {'episode': 1, 'length': 37, 'success': 1, 'greedy': 1},
        {'episode': 3, 'length': 38, 'success': 1, 'greedy': 0},
    ])
    rows = training_rows(read_csv(tmp_path / 'episodes.csv'))
    assert [int(r['episode']) for r in rows] == [1, 2, 3]
    png = plot_learning_curve(tmp_path, title='t')
    assert png is not None and png.stat().st_size > 1000


def test_headless_rows_without_a_greedy_column_are_all_training():
    rows = [{'episode': '1'}, {'episode': '2'}]
    assert training_rows(rows) == rows
