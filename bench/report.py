"""Tables and learning curves of the benchmark (bench/bench.py) from its run records.

A run record is the JSON bench.py writes per run: ``map``, ``config``, ``seed``,
``budget_episodes``, ``episodes``, ``env_steps`` and ``evaluations`` (rows with ``episode``,
``env_steps``, ``success_rate``, ``mean_length``, ``fixed_start_success``, ``fixed_start_length``,
``solved``).
"""

from __future__ import annotations

import math
import statistics
from pathlib import Path


def run_summary(record: dict) -> dict:
    """Per-run numbers. ``solved_*`` use the strict definition: the first evaluation from
    which every later one is solved (None when the last evaluation is not solved)."""
    evals = record['evaluations']
    solved_at = None
    for i in range(len(evals) - 1, -1, -1):
        if not evals[i]['solved']:
            break
        solved_at = i
    first = next((row for row in evals if row['solved']), None)
    best = max(evals, key=lambda row: (row['success_rate'], -row['mean_length'])) if evals \
        else None
    last = evals[-1] if evals else None
    return {
        # share of greedy evaluation episodes that ended in a failure state (records made
        # before failures were counted have none: 0)
        'final_failure_rate': last.get('failure_rate', 0.0) if last else 0.0,
        'best_failure_rate': best.get('failure_rate', 0.0) if best else 0.0,
        'max_failure_rate': max((row.get('failure_rate', 0.0) for row in evals), default=0.0),
        'solved_episode': evals[solved_at]['episode'] if solved_at is not None else None,
        'solved_env_steps': evals[solved_at]['env_steps'] if solved_at is not None else None,
        'first_solved_episode': first['episode'] if first else None,
        'first_solved_env_steps': first['env_steps'] if first else None,
        # wall time from the start of training to the end of that evaluation (the runs'
        # own clock: two runs shared the machine's two cores in the benchmarks)
        'first_solved_wall_s': first.get('wall_s') if first else None,
        'best_success': best['success_rate'] if best else 0.0,
        'best_episode': best['episode'] if best else None,
        'final_success': last['success_rate'] if last else 0.0,
        'final_fixed_length': (last['fixed_start_length']
                               if last and last['fixed_start_success'] else None),
        'best_fixed_length': (best['fixed_start_length']
                              if best and best['fixed_start_success'] else None),
        'episodes': record['episodes'],
        'env_steps': record['env_steps'],
        'wall_s': record.get('bench_wall_s', record.get('wall_s', 0.0)),
    }


def _spread(values: list[float], digits: int = 0) -> str:
    """'mean ± sd [min..max]' (sample sd), or the value alone for one run."""
    fmt = f'{{:.{digits}f}}'
    if not values:
        return '-'
    mean = statistics.fmean(values)
    if len(values) == 1:
        return fmt.format(mean)
    sd = statistics.stdev(values)
    return (f'{fmt.format(mean)} ± {fmt.format(sd)} '
            f'[{fmt.format(min(values))}..{fmt.format(max(values))}]')


def _censored(summaries: list[dict], key: str, budget_key: str) -> tuple[str, float, bool]:
    """Cell text, mean (unsolved runs counted at their budget) and whether every run solved."""
    values = [s[key] for s in summaries if s[key] is not None]
    n, k = len(summaries), len(values)
    if n == 0:
        return '-', math.nan, False
    censored = [s[key] if s[key] is not None else s[budget_key] for s in summaries]
    mean = statistics.fmean(censored)
    if k == n:
        return _spread(values), mean, True
    unsolved = f'> {max(s[budget_key] for s in summaries if s[key] is None)}'
    if k == 0:
        return f'not solved ({unsolved}, 0/{n})', mean, False
    return f'{k}/{n} solved: {_spread(values)}; others {unsolved}', mean, False


def results_markdown(records: list[dict], optima: dict[str, dict], maps: list[str],
                     configs: list[str], labels: dict[str, str], targets: dict[str, int],
                     command: str, tasks: dict[str, str] | None = None,
                     length_limit: float = 1.25, issue: str = 'Issue 7 targets') -> str:
    """BENCHMARKS.md-ready tables: per-configuration results and the targets (``tasks``:
    task string per map, default the seed tasks; ``length_limit``: fixed-start length target
    as a multiple of the planner's optimum)."""
    if tasks is None:
        from sapientino_contract.maps import SEED_TASKS
        tasks = {name: ','.join(SEED_TASKS[name]) for name in maps}
    by_key: dict[tuple[str, str], list[dict]] = {}
    for record in records:
        by_key.setdefault((record['map'], record['config']), []).append(record)
    lines = [f'Command: `{command}`', '',
             '### Results per map and configuration', '',
             '"Solved" = >= 95 % greedy success on 100 random starts + the fixed start, held at '
             'every later evaluation of the run. Cells: mean ± sample sd [min..max] over seeds.',
             '',
             '| map | configuration | seeds | episodes to solved | env steps to solved | '
             'first >= 95 % (episode) | best success | final success | fixed-start length '
             '(final) | / optimum | greedy failures % (final; max) | wall s to first >= 95 % | '
             'wall s / run |',
             '|---|---|---|---|---|---|---|---|---|---|---|---|---|']
    summaries: dict[tuple[str, str], list[dict]] = {}
    for name in maps:
        optimum = optima[name]['steps']
        for config in configs:
            runs = sorted(by_key.get((name, config), []), key=lambda r: r['seed'])
            if not runs:
                continue
            ss = []
            for r in runs:
                s = run_summary(r)
                s['budget_episodes'] = r['budget_episodes']
                s['budget_env_steps'] = r['env_steps']
                ss.append(s)
            summaries[(name, config)] = ss
            episodes, _, _ = _censored(ss, 'solved_episode', 'budget_episodes')
            steps, _, _ = _censored(ss, 'solved_env_steps', 'budget_env_steps')
            firsts = [s['first_solved_episode'] for s in ss if s['first_solved_episode']]
            first_walls = [s['first_solved_wall_s'] for s in ss
                           if s['first_solved_wall_s'] is not None]
            lengths = [s['final_fixed_length'] for s in ss if s['final_fixed_length']]
            ratio = [x / optimum for x in lengths] if optimum else []
            fails = len(ss) - len(lengths)
            length_cell = _spread(lengths, 1) + (f' ({fails} failed)' if fails else '')
            lines.append(
                f'| {name} | {labels[config]} | {len(ss)} | {episodes} | {steps} | '
                f'{_spread(firsts) if firsts else "-"} ({len(firsts)}/{len(ss)}) | '
                f'{_spread([100 * s["best_success"] for s in ss])} % | '
                f'{_spread([100 * s["final_success"] for s in ss])} % | {length_cell} | '
                f'{_spread(ratio, 2)} | '
                f'{_spread([100 * s["final_failure_rate"] for s in ss])}; '
                f'{_spread([100 * s["max_failure_rate"] for s in ss])} | '
                f'{_spread(first_walls, 1)} | {_spread([s["wall_s"] for s in ss])} |')
    lines += ['', '### Reference optimum (planner)', '',
              '| map | task | fewest steps from the fixed start (upper bound) | '
              'kinematic lower bound | exact | resolution (cells) |', '|---|---|---|---|---|---|']
    for name in maps:
        o = optima[name]
        lines.append(f'| {name} | `{tasks[name]}` | {o["steps"]} | '
                     f'{o["lower_bound"]} | {"yes" if o["exact"] else "no"} | '
                     f'{o["resolution"]} |')
    lines += ['', f'### {issue}', '',
              'Two readings of "solved", as issue 7 allows: **strict** = >= 95 % at an '
              'evaluation and at every later one of the run; **best checkpoint** = an '
              'evaluation >= 95 % (the trainer keeps the best evaluation\'s checkpoint as '
              '`best.pt`). Ratios: means over seeds, unsolved runs counted at their budget.',
              '',
              '| map | solved within target episodes (ours + CRM): strict | best checkpoint | '
              f'fixed-start length <= {length_limit} x optimum: final | best checkpoint | '
              'CRM env steps <= 1/2 no-CRM: strict | best checkpoint | '
              'ours episodes <= 1/3 SB3: strict | best checkpoint | '
              'no failure state entered (greedy, ours + CRM): final | best checkpoint |',
              '|---|---|---|---|---|---|---|---|---|---|---|']
    for name in maps:
        lines.append(
            f'| {name} | {_target_solved(summaries, name, targets[name])} | '
            f'{_target_solved(summaries, name, targets[name], "first_solved_episode")} | '
            f'{_target_length(summaries, name, optima[name]["steps"], limit=length_limit)} | '
            f'{_target_length(summaries, name, optima[name]["steps"], "best_fixed_length", length_limit)} | '  # noqa: E501
            f'{_target_ratio(summaries, name, "crm", "nocrm", "solved_env_steps", "budget_env_steps", 0.5)} | '  # noqa: E501
            f'{_target_ratio(summaries, name, "crm", "nocrm", "first_solved_env_steps", "budget_env_steps", 0.5)} | '  # noqa: E501
            f'{_target_ratio(summaries, name, "crm", "sb3", "solved_episode", "budget_episodes", 1 / 3)} | '  # noqa: E501
            f'{_target_ratio(summaries, name, "crm", "sb3", "first_solved_episode", "budget_episodes", 1 / 3)} | '  # noqa: E501
            f'{_target_no_failure(summaries, name)} | '
            f'{_target_no_failure(summaries, name, "best_failure_rate")} |')
    lines.append('')
    return '\n'.join(lines)


def _target_solved(summaries: dict, name: str, target: int, key: str = 'solved_episode'
                   ) -> str:
    ss = summaries.get((name, 'crm'))
    if not ss:
        return 'not run'
    ok = [s[key] is not None and s[key] <= target for s in ss]
    return f'{"met" if all(ok) else "NOT met"} ({sum(ok)}/{len(ss)} seeds <= {target})'


def _target_length(summaries: dict, name: str, optimum: int | None,
                   key: str = 'final_fixed_length', limit: float = 1.25) -> str:
    ss = summaries.get((name, 'crm'))
    if not ss or not optimum:
        return 'not run'
    lengths = [s[key] for s in ss]
    if any(x is None for x in lengths):
        return f'NOT met ({sum(x is None for x in lengths)}/{len(ss)} fail from the fixed start)'
    ratio = statistics.fmean(lengths) / optimum
    return f'{"met" if ratio <= limit else "NOT met"} ({ratio:.2f} x {optimum})'


def _target_no_failure(summaries: dict, name: str, key: str = 'final_failure_rate') -> str:
    ss = summaries.get((name, 'crm'))
    if not ss:
        return 'not run'
    clean = [s[key] == 0.0 for s in ss]
    worst = max(s[key] for s in ss)
    return (f'{"met" if all(clean) else "NOT met"} ({sum(clean)}/{len(ss)} seeds; worst '
            f'{100 * worst:.0f} %)')


def _target_ratio(summaries: dict, name: str, ours: str, other: str, key: str,
                  budget_key: str, limit: float) -> str:
    """mean(ours) / mean(other), unsolved runs counted at their budget (so the ratio is an
    upper bound when the other side has unsolved runs, a lower bound when ours has)."""
    a, b = summaries.get((name, ours)), summaries.get((name, other))
    if not a or not b:
        return 'not run'
    _, mean_a, all_a = _censored(a, key, budget_key)
    _, mean_b, all_b = _censored(b, key, budget_key)
    ratio = mean_a / mean_b
    if not all_a:
        return f'NOT met (ours not solved in every seed; ratio >= {ratio:.2f})'
    bound = '' if all_b else '<= '
    return f'{"met" if ratio <= limit else "NOT met"} ({bound}{ratio:.2f})'


def plot_curves(records: list[dict], name: str, optimum: dict, labels: dict[str, str],
                path: Path) -> None:
    """2 x 2 PNG: success rate and mean greedy length vs episodes and vs env steps."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    import numpy as np

    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharey='row')
    colours = {'crm': 'tab:blue', 'nocrm': 'tab:orange', 'sb3': 'tab:green'}
    for config in labels:
        runs = [r for r in records if r['config'] == config and r['evaluations']]
        if not runs:
            continue
        n = min(len(r['evaluations']) for r in runs)
        table = {k: np.array([[row[k] for row in r['evaluations'][:n]] for r in runs],
                             dtype=float)
                 for k in ('episode', 'env_steps', 'success_rate', 'mean_length')}
        for col, xkey in enumerate(('episode', 'env_steps')):
            x = table[xkey].mean(axis=0)
            for row, ykey in enumerate(('success_rate', 'mean_length')):
                y = table[ykey] * (100.0 if ykey == 'success_rate' else 1.0)
                ax = axes[row, col]
                ax.plot(x, y.mean(axis=0), color=colours.get(config), label=
                        f'{labels[config]} ({len(runs)} seeds)')
                ax.fill_between(x, y.min(axis=0), y.max(axis=0), color=colours.get(config),
                                alpha=0.15)
    axes[0, 0].axhline(95, color='grey', linestyle=':', label='solved (95 %)')
    axes[0, 1].axhline(95, color='grey', linestyle=':')
    for ax in axes[1]:
        if optimum.get('steps'):
            ax.axhline(optimum['steps'], color='black', linestyle='--', linewidth=0.8,
                       label=f'planner optimum, fixed start ({optimum["steps"]})')
        ax.set_yscale('log')
    axes[0, 0].set_ylabel('greedy success, %')
    axes[1, 0].set_ylabel('mean greedy episode length, steps')
    axes[1, 0].set_xlabel('training episodes')
    axes[1, 1].set_xlabel('environment steps')
    axes[0, 0].legend(fontsize=8, loc='lower right')
    axes[1, 0].legend(fontsize=8, loc='upper right')
    for ax in axes.flat:
        ax.grid(alpha=0.3)
    fig.suptitle(f'{name}: evaluation on 100 random starts + fixed start '
                 '(mean over seeds, band = min..max)')
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
