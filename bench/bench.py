"""The benchmark of issues 7 and 21: ours with CRM, ours without CRM and SB3 DQN, per map.

    bash -c 'source scripts/setup_env.sh && sapi_setup && python bench/bench.py --quick'
    bash -c 'source scripts/setup_env.sh && sapi_setup && \
        python bench/bench.py --maps map1_easy,map2_easy --seeds 3 --out bench_out'
    bash -c 'source scripts/setup_env.sh && sapi_setup && \
        python bench/bench.py --suite generated --seeds 1 --configs crm --out bench_out_gen'

Two suites (``--suite``): ``seed`` (default), the six seed maps with their seed tasks (issue 7:
solved within 100 episodes for 1-2 colours, 200 for 3-4, fixed-start length <= 1.25 x the
planner's optimum); ``generated``, the maps of ``bench/generated_suite`` (``suite.json``: map
file and task per map, made by :mod:`sapientino_sim.map_generator` from fixed seeds), with
colour sequences and tasks that have failure states (issue 21: solved within 300 episodes up to
12 x 10 with up to 4 colours, 600 otherwise, length <= 1.3 x, no failure state entered by the
greedy policy; its planner runs at 0.1 cells by default, the 16 x 12 maps need it).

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
import signal
import sys
import time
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
    map_file: str = ''
    """map file of a generated-suite map (empty: ``map`` is a seed map name)"""
    task: str = ''
    """task string (empty: the seed map's seed task)"""
    later_starts: float = 0.0
    """share of our training episodes that start in a later DFA state (``--later-starts``)"""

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


@dataclass(frozen=True)
class SuiteMap:
    """One map of a suite: name, what the trainer loads, task, episode target."""

    name: str
    map: str
    task: str
    target: int


SUITES = ('seed', 'generated')
GENERATED_SUITE_DIR = BENCH_DIR / 'generated_suite'


def generated_target(cols: int, rows: int, colours: int) -> int:
    """Issue 21's episode target: 300 up to 12 x 10 with up to 4 colours, else 600."""
    return 300 if cols <= 12 and rows <= 10 and colours <= 4 else 600


def suite_maps(suite: str, suite_dir: Path = GENERATED_SUITE_DIR) -> list[SuiteMap]:
    """The maps of a suite, in order."""
    from sapientino_contract.maps import SEED_TASKS

    if suite == 'seed':
        return [SuiteMap(name, name, ','.join(colours), target_episodes(name))
                for name, colours in SEED_TASKS.items()]
    entries = json.loads((suite_dir / 'suite.json').read_text())['maps']
    return [SuiteMap(e['name'], str((suite_dir / e['map']).resolve()), e['task'],
                     generated_target(e['size'][0], e['size'][1], e['colours']))
            for e in entries]


def start_shares(random_start_speed: float | None, later_starts: float | None
                 ) -> tuple[float, float]:
    """``--random-start-speed`` and ``--later-starts`` (None: the headless trainer's default),
    each checked to be a share in [0, 1] (ValueError naming the flag otherwise)."""
    from sapientino_train.headless_trainer import TrainerOptions

    defaults = TrainerOptions()
    shares = (defaults.random_start_speed if random_start_speed is None else random_start_speed,
              defaults.later_starts if later_starts is None else later_starts)
    for flag, share in zip(('--random-start-speed', '--later-starts'), shares):
        if not 0.0 <= share <= 1.0:
            raise ValueError(f'{flag} must be a share in [0, 1], got {share}')
    return shares


def trainer_options(job: Job, run_dir: str):
    """The headless trainer's options for one of our runs (``run_dir`` empty: write nothing)."""
    from sapientino_train.headless_trainer import TrainerOptions, seed_task_string

    return TrainerOptions(
        map=job.map_file or job.map, task=job.task or seed_task_string(job.map),
        episodes=job.episodes, seed=job.seed, crm=job.config == 'crm',
        max_episode_steps=job.max_episode_steps, eval_every=job.eval_every,
        eval_starts=job.eval_starts, run_dir=run_dir,
        random_start_speed=job.random_start_speed, later_starts=job.later_starts,
        tensorboard=False, quiet=True)


def run_job(job: Job) -> dict:
    """Train one run and write its JSON (called in a worker process or in-process)."""
    import torch

    from crm_agent.dqn import DQNConfig
    from sapientino_train.headless_trainer import seed_task_string, train

    torch.set_num_threads(1)
    task_string = job.task or seed_task_string(job.map)
    map_arg = job.map_file or job.map
    start = time.monotonic()
    if job.config == 'sb3':
        from sb3_baseline import train_sb3

        result = train_sb3(map_arg, task_string, job.seed, job.episodes, job.eval_every,
                           job.eval_starts, job.max_episode_steps)
    else:
        options = trainer_options(job, str(Path(job.out) / 'runs' / job.name))
        config = DQNConfig.from_dict(dict(job.dqn))
        result = train(options, config).to_dict()
        result['hyperparameters'] = config.to_dict()
        result['random_start_speed'] = job.random_start_speed
        result['later_starts'] = job.later_starts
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


def planner_optima(maps: list[SuiteMap], out: Path, resolution: float) -> dict[str, dict]:
    """Reference optimum from the fixed start per map (cached in ``out/planner.json``)."""
    from automaton_monitor.task import Task
    from sapientino_contract.maps import load_map
    from sapientino_sim.planner import plan

    path = out / 'planner.json'
    cache = json.loads(path.read_text()) if path.is_file() else {}
    for entry in maps:
        name = entry.name
        key = f'{name}@{resolution}'
        if key in cache and cache[key].get('task', entry.task) == entry.task:
            continue
        start = time.monotonic()
        result = plan(load_map(entry.map), Task.from_task_string(entry.task),
                      resolution=resolution)
        cache[key] = {'map': name, 'task': entry.task, 'steps': result.steps,
                      'lower_bound': result.lower_bound,
                      'exact': result.exact, 'resolution': resolution,
                      'actions': [int(a) for a in result.actions],
                      'wall_s': round(time.monotonic() - start, 2)}
    out.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(cache, indent=1))
    return {m.name: cache[f'{m.name}@{resolution}'] for m in maps}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='bench', description=__doc__.split('\n\n')[0])
    parser.add_argument('--quick', action='store_true',
                        help='smoke mode: first map of --maps, 1 seed, tiny budgets, 5 '
                             'evaluation starts')
    parser.add_argument('--suite', choices=SUITES, default='seed',
                        help='seed: the six seed maps; generated: bench/generated_suite '
                             '(default: %(default)s)')
    parser.add_argument('--suite-dir', default=str(GENERATED_SUITE_DIR),
                        help='folder of the generated suite (suite.json and map files)')
    parser.add_argument('--maps', default='',
                        help='comma-separated subset of the suite\'s maps (default: all)')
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
    parser.add_argument('--planner-resolution', type=float, default=None,
                        help='position resolution of the planner key, cells (default: 0.05 '
                             'for the seed suite, 0.1 for the generated one)')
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
    parser.add_argument('--later-starts', type=float, default=None, metavar='SHARE',
                        help='share of our training episodes that start in a later DFA state '
                             '(default: the headless trainer\'s, TrainerOptions.later_starts)')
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
    """Whether an existing run file was made with this job's DQN configuration and shares of
    moving and later-state starts (a run stored without a share had none)."""
    from crm_agent.dqn import DQNConfig

    if job.config == 'sb3':
        return True
    record = json.loads(job.path.read_text())
    if record.get('random_start_speed', 0.0) != job.random_start_speed:
        return False
    if record.get('later_starts', 0.0) != job.later_starts:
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
    try:
        suite = {m.name: m for m in suite_maps(args.suite, Path(args.suite_dir))}
    except (OSError, ValueError, KeyError) as err:
        print(f'bench: --suite {args.suite}: cannot read {args.suite_dir}/suite.json: {err}',
              file=sys.stderr)
        return 2
    maps = [m.strip() for m in args.maps.split(',') if m.strip()] or list(suite)
    configs = [c.strip() for c in args.configs.split(',') if c.strip()]
    for name in maps:
        if name not in suite:
            print(f'bench: --maps: {name!r} is not a map of the {args.suite} suite '
                  f'({", ".join(suite)})', file=sys.stderr)
            return 2
    for config in configs:
        if config not in CONFIGS:
            print(f'bench: --configs: {config!r} is not one of {", ".join(CONFIGS)}',
                  file=sys.stderr)
            return 2
    if args.seeds < 1 or args.workers < 1:
        print('bench: --seeds and --workers must be >= 1', file=sys.stderr)
        return 2
    try:
        share, later = start_shares(args.random_start_speed, args.later_starts)
    except ValueError as err:
        print(f'bench: {err}', file=sys.stderr)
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
        episodes = {m: round(args.episodes_factor * suite[m].target) for m in maps}
        sb3_episodes = {m: round(args.sb3_factor * suite[m].target) for m in maps}
        eval_every, eval_starts = args.eval_every, args.eval_starts
        max_steps = args.max_episode_steps
        resolution = args.planner_resolution or (0.05 if args.suite == 'seed' else 0.1)
    out = Path(args.out)
    (out / 'runs').mkdir(parents=True, exist_ok=True)

    optima = planner_optima([suite[m] for m in maps], out, resolution)
    generated = args.suite == 'generated'
    jobs = [Job(m, c, s, sb3_episodes[m] if c == 'sb3' else episodes[m], eval_every,
                eval_starts, max_steps, str(out), dqn, share,
                suite[m].map if generated else '', suite[m].task if generated else '', later)
            for c in configs for m in maps for s in range(seeds)]  # ours first: SB3 is slowest
    if not args.report_only:
        if args.resume:
            stale = [str(j.path) for j in jobs if j.path.is_file() and not kept_run_matches(j)]
            if stale:
                print(f'bench: --resume: {stale[0]} (and {len(stale) - 1} more) was trained '
                      'with other DQN hyperparameters (--dqn) or another share of moving starts '
                      'or of later-state starts (--random-start-speed, --later-starts) than '
                      'this command\'s: use another --out',
                      file=sys.stderr)
                return 2
        todo = [j for j in jobs if not (args.resume and j.path.is_file())]
        print(f'bench: {len(todo)} runs ({len(jobs) - len(todo)} kept) into {out}', flush=True)
        if args.workers == 1:
            for job in todo:
                _announce(run_job(job))
        else:
            # A SIGTERM (kill PID) ends the runs as Ctrl-C does: leaving the ``with`` block
            # terminates the pool's workers, who would otherwise train their runs to the end.
            signal.signal(signal.SIGTERM, _exit_on_sigterm)
            with get_context('spawn').Pool(args.workers) as pool:
                for record in pool.imap(run_job, todo):
                    _announce(record)
    records = [json.loads(j.path.read_text()) for j in jobs if j.path.is_file()]
    markdown = report.results_markdown(
        records, optima, maps, configs, CONFIG_LABELS, {m: suite[m].target for m in maps},
        argv_line(argv), tasks={m: suite[m].task for m in maps},
        length_limit=1.3 if generated else 1.25,
        issue='Issue 21 targets' if generated else 'Issue 7 targets')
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


def _exit_on_sigterm(signum, frame) -> None:
    raise SystemExit(128 + signum)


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
