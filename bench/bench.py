"""The benchmark of issue 7: ours with CRM, ours without CRM and SB3 DQN, per seed map.

    bash -c 'source scripts/setup_env.sh && sapi_setup && python bench/bench.py --quick'
    bash -c 'source scripts/setup_env.sh && sapi_setup && \
        python bench/bench.py --maps map1_easy,map2_easy --seeds 3 --out bench_out'

For every map and configuration it trains ``--seeds`` runs (seeds 0, 1, ...), evaluating the
greedy policy every ``--eval-every`` training episodes on :mod:`sapientino_train.evaluation`'s protocol
(100 random starts + the fixed start). It writes into ``--out``:

- ``runs/<map>_<config>_s<seed>.json``: each run's evaluations (``--resume`` skips runs whose
  file exists, so a long benchmark can be run in pieces);
- ``planner.json``: the reference optimum per map (:mod:`sapientino_sim.planner`);
- ``results.md``: BENCHMARKS.md-ready tables (mean and spread over seeds, targets met or not);
- ``curves_<map>.png``: success rate and greedy episode length against training episodes and
  against environment steps, one line per configuration (mean over seeds, band = min..max).

"Solved" is issue 7's strict form: the first evaluation with >= 95 % greedy success *from which
every later evaluation of the run is also solved* (a run whose last evaluation fails is not
solved). The best evaluation (whose checkpoint the trainer keeps as ``best.pt``) is reported
alongside.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path

BENCH_DIR = Path(__file__).resolve().parent
if str(BENCH_DIR) not in sys.path:
    sys.path.insert(0, str(BENCH_DIR))

import report  # noqa: E402  (bench/ is a folder of scripts, not a package)

CONFIGS = ('crm', 'nocrm', 'sb3')
CONFIG_LABELS = {'crm': 'ours + CRM', 'nocrm': 'ours, no CRM', 'sb3': 'SB3 DQN'}


@dataclass(frozen=True)
class Job:
    """One training run."""

    map: str
    config: str
    seed: int
    episodes: int
    eval_every: int
    eval_starts: int
    max_episode_steps: int
    out: str
    dqn: tuple = ()
    """DQNConfig overrides of our runs as (field, value) pairs (``--dqn``; SB3 ignores them)"""
    random_start_speed: float = 0.0
    """share of our training episodes that start moving (``--random-start-speed``)"""

    @property
    def name(self) -> str:
        return f'{self.map}_{self.config}_s{self.seed}'

    @property
    def path(self) -> Path:
        return Path(self.out) / 'runs' / f'{self.name}.json'


def target_episodes(map_name: str) -> int:
    """Issue 7's episode target: a tenth of the seed's (100 for 1-2 colours, 200 for 3-4)."""
    from sapientino_contract.maps import SEED_TASKS

    return 100 if len(SEED_TASKS[map_name]) <= 2 else 200


def run_job(job: Job) -> dict:
    """Train one run and write its JSON (called in a worker process or in-process)."""
    import torch

    from crm_agent.dqn import DQNConfig
    from sapientino_train.headless_trainer import TrainerOptions, seed_task_string, train

    torch.set_num_threads(1)
    task_string = seed_task_string(job.map)
    start = time.monotonic()
    if job.config == 'sb3':
        from sb3_baseline import train_sb3

        result = train_sb3(job.map, task_string, job.seed, job.episodes, job.eval_every,
                           job.eval_starts, job.max_episode_steps)
    else:
        options = TrainerOptions(
            map=job.map, episodes=job.episodes, seed=job.seed, crm=job.config == 'crm',
            max_episode_steps=job.max_episode_steps, eval_every=job.eval_every,
            eval_starts=job.eval_starts, run_dir=str(Path(job.out) / 'runs' / job.name),
            random_start_speed=job.random_start_speed, tensorboard=False, quiet=True)
        config = DQNConfig.from_dict(dict(job.dqn))
        result = train(options, config).to_dict()
        result['hyperparameters'] = config.to_dict()
        result['random_start_speed'] = job.random_start_speed
    record = {'map': job.map, 'config': job.config, 'seed': job.seed, 'task': task_string,
              'budget_episodes': job.episodes, 'eval_every': job.eval_every,
              'eval_starts': job.eval_starts, 'max_episode_steps': job.max_episode_steps,
              'bench_wall_s': round(time.monotonic() - start, 1), **result}
    job.path.parent.mkdir(parents=True, exist_ok=True)
    job.path.write_text(json.dumps(record, indent=1, default=_json_default))
    return record


def _json_default(value):
    if hasattr(value, 'item'):
        return value.item()
    if isinstance(value, float) and math.isnan(value):
        return None
    return str(value)


def planner_optima(maps: list[str], out: Path, resolution: float) -> dict[str, dict]:
    """Reference optimum from the fixed start per map (cached in ``out/planner.json``)."""
    from automaton_monitor.task import Task
    from sapientino_contract.maps import SEED_TASKS, load_map
    from sapientino_sim.planner import plan

    path = out / 'planner.json'
    cache = json.loads(path.read_text()) if path.is_file() else {}
    for name in maps:
        key = f'{name}@{resolution}'
        if key in cache:
            continue
        start = time.monotonic()
        result = plan(load_map(name), Task.from_task_string(','.join(SEED_TASKS[name])),
                      resolution=resolution)
        cache[key] = {'map': name, 'steps': result.steps, 'lower_bound': result.lower_bound,
                      'exact': result.exact, 'resolution': resolution,
                      'actions': [int(a) for a in result.actions],
                      'wall_s': round(time.monotonic() - start, 2)}
    out.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(cache, indent=1))
    return {name: cache[f'{name}@{resolution}'] for name in maps}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='bench', description=__doc__.split('\n\n')[0])
    parser.add_argument('--quick', action='store_true',
                        help='smoke mode: first map of --maps, 1 seed, tiny budgets, 5 evaluation starts')
    parser.add_argument('--maps', default='map1_easy,map2_easy,map2_hard,map3_easy,map3_hard,'
                        'map4_easy', help='comma-separated seed maps')
    parser.add_argument('--configs', default=','.join(CONFIGS),
                        help=f'comma-separated subset of {",".join(CONFIGS)}')
    parser.add_argument('--seeds', type=int, default=3, help='runs per configuration')
    parser.add_argument('--episodes-factor', type=float, default=2.0,
                        help="our budget = factor x the map's episode target (default 2)")
    parser.add_argument('--sb3-factor', type=float, default=3.0,
                        help="SB3's budget = factor x the map's episode target (default 3)")
    parser.add_argument('--eval-every', type=int, default=10)
    parser.add_argument('--eval-starts', type=int, default=100)
    parser.add_argument('--max-episode-steps', type=int, default=500)
    parser.add_argument('--planner-resolution', type=float, default=0.05,
                        help='position resolution of the planner key, cells')
    parser.add_argument('--workers', type=int, default=1,
                        help='parallel training processes (1 torch thread each)')
    parser.add_argument('--out', default='bench_out', help='output folder')
    parser.add_argument('--resume', action='store_true',
                        help='keep runs whose JSON exists in --out/runs')
    parser.add_argument('--report-only', action='store_true',
                        help='train nothing: tables and curves from the runs in --out')
    parser.add_argument('--dqn', action='append', default=[], metavar='FIELD=VALUE',
                        help='a DQNConfig field of our runs other than its default, e.g. '
                             'epsilon_end=0.15 (repeatable; stored in each run\'s JSON)')
    parser.add_argument('--random-start-speed', type=float, default=None, metavar='SHARE',
                        help='share of our training episodes that start moving (default: the '
                             'headless trainer\'s, TrainerOptions.random_start_speed)')
    return parser


def parse_dqn_overrides(items: list[str]) -> tuple:
    """``['epsilon_end=0.15']`` -> ``(('epsilon_end', 0.15),)``; ValueError names a bad item."""
    from crm_agent.dqn import DQNConfig

    pairs = []
    for item in items:
        name, sep, value = item.partition('=')
        if not sep or not name.strip():
            raise ValueError(f'--dqn {item!r}: expected FIELD=VALUE')
        pairs.append((name.strip(), value.strip()))
    config = DQNConfig.from_dict(dict(pairs))  # unknown fields and bad values raise here
    return tuple((name, getattr(config, name)) for name, _ in pairs)


def kept_run_matches(job: Job) -> bool:
    """Whether an existing run file was made with this job's DQN configuration and share of
    moving starts (a run stored without the share started every episode at rest)."""
    from crm_agent.dqn import DQNConfig

    if job.config == 'sb3':
        return True
    record = json.loads(job.path.read_text())
    if record.get('random_start_speed', 0.0) != job.random_start_speed:
        return False
    stored = record.get('hyperparameters')
    if stored is None:
        return True
    try:  # a field added since the run was made counts as what the run did (from_stored)
        stored_config = DQNConfig.from_stored(stored)
    except ValueError:
        return False
    return stored_config.to_dict() == DQNConfig.from_dict(dict(job.dqn)).to_dict()


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from sapientino_contract.maps import SEED_TASKS

    maps = [m.strip() for m in args.maps.split(',') if m.strip()]
    configs = [c.strip() for c in args.configs.split(',') if c.strip()]
    for name in maps:
        if name not in SEED_TASKS:
            print(f'bench: --maps: {name!r} is not a seed map ({", ".join(SEED_TASKS)})',
                  file=sys.stderr)
            return 2
    for config in configs:
        if config not in CONFIGS:
            print(f'bench: --configs: {config!r} is not one of {", ".join(CONFIGS)}',
                  file=sys.stderr)
            return 2
    if args.seeds < 1 or args.workers < 1:
        print('bench: --seeds and --workers must be >= 1', file=sys.stderr)
        return 2
    from sapientino_train.headless_trainer import TrainerOptions

    share = TrainerOptions().random_start_speed if args.random_start_speed is None else \
        args.random_start_speed
    if not 0.0 <= share <= 1.0:
        print(f'bench: --random-start-speed must be a share in [0, 1], got {share}',
              file=sys.stderr)
        return 2
    try:
        dqn = parse_dqn_overrides(args.dqn)
    except ValueError as err:
        print(f'bench: {err}', file=sys.stderr)
        return 2
    if args.quick:
        maps, seeds = maps[:1], 1  # the first map of --maps (default map1_easy)
        episodes = {m: 10 for m in maps}
        sb3_episodes = {m: 3 for m in maps}
        eval_every, eval_starts, max_steps, resolution = 5, 5, 100, 0.1
    else:
        seeds = args.seeds
        episodes = {m: round(args.episodes_factor * target_episodes(m)) for m in maps}
        sb3_episodes = {m: round(args.sb3_factor * target_episodes(m)) for m in maps}
        eval_every, eval_starts = args.eval_every, args.eval_starts
        max_steps, resolution = args.max_episode_steps, args.planner_resolution
    out = Path(args.out)
    (out / 'runs').mkdir(parents=True, exist_ok=True)

    optima = planner_optima(maps, out, resolution)
    jobs = [Job(m, c, s, sb3_episodes[m] if c == 'sb3' else episodes[m], eval_every,
                eval_starts, max_steps, str(out), dqn, share)
            for c in configs for m in maps for s in range(seeds)]  # ours first: SB3 is slowest
    if not args.report_only:
        if args.resume:
            stale = [str(j.path) for j in jobs if j.path.is_file() and not kept_run_matches(j)]
            if stale:
                print(f'bench: --resume: {stale[0]} (and {len(stale) - 1} more) was trained '
                      'with other DQN hyperparameters (--dqn) or another share of moving '
                      'starts (--random-start-speed) than this command\'s: use another --out',
                      file=sys.stderr)
                return 2
        todo = [j for j in jobs if not (args.resume and j.path.is_file())]
        print(f'bench: {len(todo)} runs ({len(jobs) - len(todo)} kept) into {out}', flush=True)
        if args.workers == 1:
            for job in todo:
                _announce(run_job(job))
        else:
            with ProcessPoolExecutor(args.workers, mp_context=get_context('spawn')) as pool:
                for record in pool.map(run_job, todo):
                    _announce(record)
    records = [json.loads(j.path.read_text()) for j in jobs if j.path.is_file()]
    markdown = report.results_markdown(records, optima, maps, configs, CONFIG_LABELS,
                                       {m: target_episodes(m) for m in maps}, argv_line(argv))
    (out / 'results.md').write_text(markdown)
    for name in maps:
        report.plot_curves([r for r in records if r['map'] == name], name, optima[name],
                           CONFIG_LABELS, out / f'curves_{name}.png')
    print(markdown)
    print(f'bench: wrote {out / "results.md"} and {len(maps)} curves_<map>.png', flush=True)
    return 0


def argv_line(argv: list[str] | None) -> str:
    args = sys.argv[1:] if argv is None else argv
    return 'python bench/bench.py ' + ' '.join(args)


def _announce(record: dict) -> None:
    summary = report.run_summary(record)
    solved = summary['solved_episode']
    print(f"  {record['map']:10s} {record['config']:5s} seed {record['seed']}: "
          f"solved at episode {solved if solved is not None else '-'} "
          f"(env steps {summary['solved_env_steps'] or '-'}), best success "
          f"{summary['best_success']:.0%}, fixed-start length "
          f"{summary['final_fixed_length'] or 'fail'}, {record['bench_wall_s']:.0f} s",
          flush=True)


if __name__ == '__main__':
    sys.exit(main())
