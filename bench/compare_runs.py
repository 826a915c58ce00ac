"""Two benchmark folders side by side: the same maps and seeds, before -> after (a change to the
learner measured the way BENCHMARKS.md reports it). Not a test.

    bash -c 'source scripts/setup_env.sh && sapi_setup && python bench/compare_runs.py \\
        bench_out_before bench_out_after'

Reads ``runs/<map>_crm_s<seed>.json`` and ``planner.json`` of each folder (what ``bench.py
--out`` writes) and prints, for every (map, seed) run in both, one markdown row: episodes to
solved (strict: >= 95 % at an evaluation and at every later one), the first evaluation >= 95 %,
the final fixed-start length as a multiple of the planner's optimum, the final greedy success
and the failure-state entries of the final evaluation (tasks with a failure state), then the
counts the notes quote: runs solved, runs solved sooner / later / at the same episode where
both solve, maps within 1.3 x of the optimum at seed 0, runs whose final policy entered a
failure state. ``--config`` picks the configuration (default crm).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from report import run_summary  # bench/ is a folder of scripts: run as one, it is on sys.path

#: The fixed-start length target of the generated suite (issue 21), a multiple of the optimum.
LENGTH_TARGET = 1.3


def load_runs(out: Path, config: str) -> dict[tuple[str, int], dict]:
    runs = {}
    for path in sorted((out / 'runs').glob(f'*_{config}_s*.json')):
        run = json.loads(path.read_text())
        runs[(run['map'], int(run['seed']))] = run
    if not runs:
        raise SystemExit(f'compare_runs: no {config} runs in {out / "runs"}')
    return runs


def load_optima(out: Path) -> dict[str, int]:
    path = out / 'planner.json'
    if not path.exists():
        return {}
    return {entry['map']: int(entry['steps']) for entry in json.loads(path.read_text()).values()}


def summary(run: dict, optimum: int | None) -> dict:
    """The row's numbers, by the benchmark's own reading of a run (:func:`report.run_summary`)
    plus the final evaluation's count of failure-state entries."""
    numbers = run_summary(run)
    length = numbers['final_fixed_length']
    return {'solved': numbers['solved_episode'], 'first': numbers['first_solved_episode'],
            'ratio': length / optimum if length is not None and optimum else None,
            'success': numbers['final_success'],
            'failures': run['evaluations'][-1].get('failures') if run['evaluations'] else None}


def fmt_episode(value) -> str:
    return 'not solved' if value is None else str(value)


def fmt_ratio(value) -> str:
    return 'fixed start failed' if value is None else f'{value:.2f}'


def compare(before: dict, after: dict, optima: dict[str, int], failure_maps: set[str]) -> str:
    keys = sorted(set(before) & set(after))
    lines = ['| map | seed | episodes to solved (strict): before -> after | first >= 95 % '
             '| fixed-start length / optimum (final) | final success | failure-state entries '
             '(final, before -> after) |', '|---|---|---|---|---|---|---|']
    counts = {'solved_before': 0, 'solved_after': 0, 'sooner': 0, 'later': 0, 'same': 0,
              'within_before': 0, 'within_after': 0, 'seed0_maps': 0,
              'entered_before': 0, 'entered_after': 0, 'failure_runs': 0}
    for key in keys:
        map_name, seed = key
        b, a = summary(before[key], optima.get(map_name)), summary(after[key], optima.get(map_name))
        fail = map_name in failure_maps
        entries = f'{b["failures"] or 0} -> {a["failures"] or 0}' if fail else '-'
        lines.append(f'| {map_name} | {seed} | {fmt_episode(b["solved"])} -> '
                     f'**{fmt_episode(a["solved"])}** | {fmt_episode(b["first"])} -> '
                     f'{fmt_episode(a["first"])} | {fmt_ratio(b["ratio"])} -> '
                     f'{fmt_ratio(a["ratio"])} | {round(100 * (b["success"] or 0))} -> '
                     f'{round(100 * (a["success"] or 0))} % | {entries} |')
        counts['solved_before'] += b['solved'] is not None
        counts['solved_after'] += a['solved'] is not None
        if b['solved'] is not None and a['solved'] is not None:
            order = 'sooner' if a['solved'] < b['solved'] else (
                'later' if a['solved'] > b['solved'] else 'same')
            counts[order] += 1
        if seed == 0:
            counts['seed0_maps'] += 1
            for side, s in (('before', b), ('after', a)):
                counts[f'within_{side}'] += s['ratio'] is not None and s['ratio'] <= LENGTH_TARGET
        if fail:
            counts['failure_runs'] += 1
            counts['entered_before'] += bool(b['failures'])
            counts['entered_after'] += bool(a['failures'])
    n = len(keys)
    lines += ['', f'- Solved: {counts["solved_before"]} -> {counts["solved_after"]} of {n} runs; '
              f'where both solve, sooner on {counts["sooner"]}, later on {counts["later"]}, '
              f'the same on {counts["same"]}.',
              f'- Fixed-start length <= {LENGTH_TARGET} x the optimum (seed 0): '
              f'{counts["within_before"]} -> {counts["within_after"]} of '
              f'{counts["seed0_maps"]} maps.',
              f'- Final policies that entered a failure state: {counts["entered_before"]} -> '
              f'{counts["entered_after"]} of {counts["failure_runs"]} failure-state runs.']
    return '\n'.join(lines)


def failure_maps_of(runs: dict) -> set[str]:
    """Maps whose task has a failure state (the DFA cached on disk: fast after the first)."""
    from automaton_monitor.task import Task
    tasks = {run['map']: run['task'] for run in runs.values()}
    return {name for name, task in tasks.items() if Task.from_task_string(task).dfa.failure}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='compare_runs', description=__doc__.splitlines()[0])
    parser.add_argument('before', type=Path)
    parser.add_argument('after', type=Path)
    parser.add_argument('--config', default='crm')
    args = parser.parse_args(argv)
    before, after = load_runs(args.before, args.config), load_runs(args.after, args.config)
    optima = {**load_optima(args.before), **load_optima(args.after)}
    print(compare(before, after, optima, failure_maps_of({**before, **after})))
    return 0


if __name__ == '__main__':
    sys.exit(main())
