"""``./run.sh``: train through the ROS graph, each node its own process (what a launch file does).

Starts ``sim_node`` (lockstep), ``monitor_node`` and ``recorder_node`` for each robot namespace and
one ``agent_node`` on an isolated ROS domain, shows the agent's progress, and at the end prints a
summary (episodes, success rate, mean greedy steps, wall time) with the checkpoint, learning curve
and bag paths. Ctrl-C stops every child cleanly (the agent saves its checkpoint first); if a node
dies, this says which and stops the rest -- or, with ``--respawn``, starts it again with the same
command line (the agent restarts the episode it cut, the recorder continues the bag in a new
split). ``--resume RUN_DIR`` starts a stopped or killed run again from its last checkpoint, with
the settings it stored in ``RUN_DIR/launch.json``. docs/sapientino_launch.md.

No rclpy here: nodes talk to each other, the launcher only manages processes.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

import yaml

from crm_agent.agent_options import AgentOptions
from crm_agent.options import add_arguments
from sapientino_contract.maps import SEED_TASKS, load_map
from sapientino_launch.process_group import ProcessGroup, find_executable, tail
from sapientino_launch.ros_domain import reserve_domain
from sapientino_sim.simulator import SimConfig

DEFAULT_MAP = 'map2_easy'
#: ./run.sh flags that are agent_node parameters: name, default and help are AgentOptions'
#: fields (crm_agent.options), a boolean is --x / --no-x.
AGENT_FLAGS = ('seed', 'crm', 'max_episode_steps', 'episodes')
#: ./run.sh flags that are sim_node parameters (run.sh hands them to every simulator), defined
#: once in SimConfig.
START_FLAGS = ('random_start', 'random_start_speed')
#: The share of moving random starts (a test keeps it the headless trainer's).
RANDOM_START_SPEED = SimConfig().random_start_speed
#: launch.json of runs stored before the booleans were --x / --no-x: old key -> new key (the
#: old one is its negation).
NEGATED_KEYS = {'no_crm': 'crm', 'no_record': 'record'}
#: --respawn: a node that died more often than this stops the run (a crash loop is a bug).
RESPAWN_LIMIT = 10
#: --respawn: seconds between a death and the restart (as ros2 launch's respawn_delay).
RESPAWN_DELAY_S = 1.0
#: What ./run.sh was asked to do, in the run folder: what --resume starts again.
LAUNCH_FILE = 'launch.json'
#: The processes that write the bag: stopped last, so that they see everything.
RECORDERS = ('recorder_node', 'recorder_viewer_node')
#: --resume: the simulators' seeds move on by this much per resume (their random starts do not
#: repeat the first episodes'; the learner's own generators continue from the checkpoint).
RESUME_SEED_STRIDE = 1000


@dataclass
class Layout:
    """Where a run writes: ``run_dir`` (checkpoints, logs, curves) and ``bag_dir`` (MCAP)."""

    run_dir: Path
    bag_dir: Path | None

    @property
    def log_dir(self) -> Path:
        return self.run_dir / 'logs'

    @property
    def params_dir(self) -> Path:
        return self.run_dir / 'params'


def build_parser() -> argparse.ArgumentParser:
    """./run.sh's flags: its own, and the agent's and simulator's options it passes on."""
    parser = argparse.ArgumentParser(
        prog='./run.sh',
        description='Train the gated-expert DQN with CRM through the ROS graph: sim_node, '
                    'monitor_node, agent_node and the recorder, each its own process.')
    parser.add_argument('--map', default=DEFAULT_MAP,
                        help='seed map name or path to a map file (default: %(default)s)')
    parser.add_argument('--task', default=None,
                        help="LDLf/LTLf formula or colour list such as 'blue,green' "
                             "(default: the seed task of the map)")
    add_arguments(parser, AgentOptions, only=AGENT_FLAGS)
    parser.add_argument('--robots', type=int, default=1,
                        help='simulated robots /robot1../robotN feeding one learner (default: 1)')
    add_arguments(parser, SimConfig, only=START_FLAGS)
    parser.add_argument('--bag-dir', type=Path, default=Path('bags'),
                        help='folder that receives the MCAP recording (default: %(default)s)')
    parser.add_argument('--record', action=argparse.BooleanOptionalAction, default=True,
                        help='record every topic into an MCAP bag under --bag-dir (default: '
                             '%(default)s)')
    parser.add_argument('--run-dir', type=Path, default=None,
                        help='output folder (default: runs/<date>_<time>_<map>)')
    parser.add_argument('--view', nargs='?', type=int, const=8765, default=None, metavar='PORT',
                        help='watch it live in Foxglove: start viewer_node, a Foxglove '
                             'WebSocket server on ws://127.0.0.1:PORT (default port 8765)')
    parser.add_argument('--agent-param', action='append', default=[], metavar='NAME:=VALUE',
                        help='extra agent_node parameter, repeatable (e.g. hidden:=128)')
    parser.add_argument('--respawn', action=argparse.BooleanOptionalAction, default=False,
                        help='restart a sim, monitor or recorder node that dies, with the same '
                             'parameters (the agent restarts the episode it cut; the recorder '
                             'continues the bag in a new split); without it a dying node stops '
                             'the run (default: %(default)s)')
    parser.add_argument('--resume', type=Path, default=None, metavar='RUN_DIR',
                        help='continue the run in RUN_DIR (killed, interrupted or crashed) from '
                             'its last checkpoint: the same map, task, robots and parameters '
                             '(RUN_DIR/launch.json; other flags but --respawn are not used), '
                             'the remaining episodes, the recording in a new split of the same '
                             'bag; at most checkpoint_every episodes of work are lost')
    parser.add_argument('--respawn-limit', type=int, default=RESPAWN_LIMIT, metavar='N',
                        help='with --respawn: stop the run when one node has died more than N '
                             'times (default: %(default)s)')
    return parser


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    return build_parser().parse_args(argv)


def check_map(map_arg: str) -> None:
    """Fail before any node starts if the map does not load (the message names file and line)."""
    try:
        load_map(map_arg)
    except (OSError, ValueError) as error:
        raise SystemExit(f'./run.sh: --map {map_arg}: {error}') from None


def seed_task(map_arg: str) -> str:
    if map_arg in SEED_TASKS:
        return ','.join(SEED_TASKS[map_arg])
    raise SystemExit(f'./run.sh: --task is required for map {map_arg!r} (not a seed map)')


def write_params(path: Path, params: dict) -> Path:
    """A ROS 2 parameter file that applies to the node whatever its name or namespace."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(yaml.safe_dump({'/**': {'ros__parameters': params}}, sort_keys=True))
    return path


def parse_agent_params(items: list[str]) -> dict:
    params = {}
    for item in items:
        if ':=' not in item:
            raise SystemExit(f'./run.sh: --agent-param {item!r} must look like NAME:=VALUE')
        name, value = item.split(':=', 1)
        params[name] = yaml.safe_load(value)
    return params


def robot_namespaces(count: int) -> list[str]:
    if count < 1:
        raise SystemExit('./run.sh: --robots must be at least 1')
    return [''] if count == 1 else [f'robot{i}' for i in range(1, count + 1)]


def save_launch(layout: Layout, args: argparse.Namespace, task: str) -> Path:
    """``launch.json``: the run's settings, so that ``--resume`` starts the same graph."""
    stored = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()
              if k not in ('resume', 'respawn_limit')}
    stored.update(task=task, bag=str(layout.bag_dir) if layout.bag_dir else None,
                  run_dir=str(layout.run_dir))
    path = layout.run_dir / LAUNCH_FILE
    path.write_text(json.dumps(stored, indent=2, sort_keys=True) + '\n')
    return path


def resumed_args(cli: argparse.Namespace) -> tuple[argparse.Namespace, Path, Layout]:
    """The stored settings of the run in ``cli.resume``, its last checkpoint and its layout."""
    run_dir = cli.resume.resolve()
    launch = run_dir / LAUNCH_FILE
    if not launch.is_file():
        raise SystemExit(f'./run.sh: --resume {cli.resume}: no {launch.name} there (not a '
                         f'folder ./run.sh trained into)')
    checkpoint = run_dir / 'checkpoints' / 'last.pt'
    if not checkpoint.is_file():
        raise SystemExit(f'./run.sh: --resume {cli.resume}: no checkpoint {checkpoint} yet (the '
                         f'run stopped before its first one): start the run again instead')
    try:
        stored = json.loads(launch.read_text())
        for old, new in NEGATED_KEYS.items():
            if old in stored:
                stored[new] = not stored.pop(old)
        args = argparse.Namespace(**{**vars(parse_args([])), **stored})
    except (ValueError, TypeError) as error:
        raise SystemExit(f'./run.sh: --resume: {launch}: unreadable ({error})') from None
    args.resumes = int(stored.get('resumes', 0)) + 1
    args.respawn = bool(cli.respawn or stored.get('respawn'))
    args.respawn_limit = cli.respawn_limit
    args.resume = run_dir
    bag = Path(stored['bag']) if stored.get('bag') else None
    return args, checkpoint, Layout(run_dir, bag)


def start_graph(group: ProcessGroup, args: argparse.Namespace, task: str,
                layout: Layout, checkpoint: Path | None = None) -> None:
    """Every node of the run; ``checkpoint``: a resumed run's agent continues from it."""
    namespaces = robot_namespaces(args.robots)
    seed = args.seed + RESUME_SEED_STRIDE * getattr(args, 'resumes', 0)
    for index, ns in enumerate(namespaces):
        suffix = f'_{ns}' if ns else ''
        ns_args = ['-r', f'__ns:=/{ns}'] if ns else []
        sim_params = write_params(layout.params_dir / f'sim{suffix}.yaml', {
            'map': args.map, 'mode': 'lockstep', 'random_start': bool(args.random_start),
            'random_start_speed': float(args.random_start_speed), 'seed': seed + index})
        group.start_node(f'sim_node{suffix}', 'sapientino_sim', 'sim_node',
                         ['--ros-args', '--params-file', str(sim_params), *ns_args])
        mon_params = write_params(layout.params_dir / f'monitor{suffix}.yaml', {
            'task': task, 'mode': 'lockstep'})
        group.start_node(f'monitor_node{suffix}', 'automaton_monitor', 'monitor_node',
                         ['--ros-args', '--params-file', str(mon_params), *ns_args])
    params = []
    if layout.bag_dir is not None:
        # append: a respawned recorder (or a resumed run) continues the bag in a new split.
        params.append(write_params(layout.params_dir / 'recorder.yaml',
                                   {'output': str(layout.bag_dir), 'append': True}))
    if args.view is not None:
        params.append(write_params(layout.params_dir / 'viewer.yaml', {'port': args.view}))
    # Recording and viewing: one process, the viewer forwarding the bytes the recorder takes
    # (no second reader of every topic for the publishers to serve).
    package, name = {(True, False): ('sapientino_bag', 'recorder_node'),
                     (False, True): ('sapientino_viewer', 'viewer_node'),
                     (True, True): ('sapientino_viewer', 'recorder_viewer_node')}.get(
        (layout.bag_dir is not None, args.view is not None), (None, None))
    if name is not None:
        group.start_node(name, package, name,
                         ['--ros-args', *(a for p in params for a in ('--params-file', str(p)))])
    if args.view is not None:
        print(f'run.sh: Foxglove viewer on ws://127.0.0.1:{args.view} (layout: '
              f'foxglove/sapientino_layout.json; log {layout.log_dir / f"{name}.log"})',
              flush=True)
    agent = {
        'mode': 'train', 'episodes': args.episodes, 'max_episode_steps': args.max_episode_steps,
        'seed': args.seed, 'crm': bool(args.crm), 'run_dir': str(layout.run_dir),
        'robots': [ns for ns in namespaces if ns] or [''],
    }
    if layout.bag_dir is not None:
        # the bag from the run's first step: the recorder must have found the step topics
        # ('recorder': RecorderNode's node name, in recorder_node and recorder_viewer_node)
        agent['wait_for_recorder'] = 'recorder'

    agent.update(parse_agent_params(args.agent_param))
    if checkpoint is not None:
        agent.update(checkpoint=str(checkpoint), resume=True)
    agent_params = write_params(layout.params_dir / 'agent.yaml', agent)
    group.start_node('agent_node', 'crm_agent', 'agent_node',
                     ['--ros-args', '--params-file', str(agent_params)], inherit_output=True)


def respawn(group: ProcessGroup, dead: list, limit: int) -> bool:
    """Restart every dead node (same command line); False when one died too often."""
    if any(proc.restarts >= limit for proc in dead):
        return False
    time.sleep(RESPAWN_DELAY_S)
    for proc in dead:
        code = proc.popen.returncode
        print(f'run.sh: {proc.name} died (exit code {code}); restarting it with the same '
              f'parameters (restart {proc.restarts + 1} of at most {limit}). Last lines of '
              f'{proc.log_path}:\n{tail(proc.log_path, 5)}', file=sys.stderr, flush=True)
        group.restart(proc)
        print(f'run.sh: {proc.name} restarted (pid {proc.popen.pid})', file=sys.stderr,
              flush=True)
    return True


def print_summary(layout: Layout, wall_s: float) -> None:
    summary_path = layout.run_dir / 'summary.json'
    print()
    if summary_path.exists():
        summary = json.loads(summary_path.read_text())
        print('Summary')
        for key, value in summary.items():
            print(f'  {key:<24} {value}')
    else:
        print(f'no summary was written ({summary_path} missing)')
    print(f'  {"launcher wall time (s)":<24} {wall_s:.1f}')
    curve = layout.run_dir / 'learning_curve.png'
    if curve.exists():
        print(f'  {"learning curve":<24} {curve}')
    if layout.bag_dir is not None:
        print(f'  {"recording":<24} {layout.bag_dir}')
    print(f'  {"logs":<24} {layout.log_dir}')


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    checkpoint = None
    if args.resume is not None:
        args, checkpoint, layout = resumed_args(args)
    check_map(args.map)
    if Path(args.map).is_file():
        args.map = str(Path(args.map).resolve())  # the nodes may run from another directory
    robot_namespaces(args.robots)
    if not 0.0 <= args.random_start_speed <= 1.0:
        raise SystemExit(f'./run.sh: --random-start-speed must be a share in [0, 1], got '
                         f'{args.random_start_speed}')
    task = args.task or seed_task(args.map)
    if checkpoint is None:
        stamp = datetime.now().strftime('%Y%m%d_%H%M%S')
        map_label = Path(args.map).stem
        run_dir = (args.run_dir or Path('runs') / f'{stamp}_{map_label}').resolve()
        bag_dir = None if not args.record else (
            Path(args.bag_dir) / f'{stamp}_{map_label}').resolve()
        layout = Layout(run_dir, bag_dir)
    layout.run_dir.mkdir(parents=True, exist_ok=True)
    save_launch(layout, args, task)
    for pkg, exe in (('sapientino_sim', 'sim_node'), ('automaton_monitor', 'monitor_node'),
                     ('crm_agent', 'agent_node'), ('sapientino_bag', 'recorder_node'),
                     *([('sapientino_viewer', 'viewer_node'),
                        ('sapientino_viewer', 'recorder_viewer_node')]
                       if args.view is not None else [])):
        find_executable(pkg, exe)  # fail before starting anything if one is missing

    lease = reserve_domain()
    group = ProcessGroup(log_dir=layout.log_dir, append_logs=checkpoint is not None)
    group.env.update(lease.env())
    print(f'run.sh: map {args.map}, task {task!r}, {args.episodes} episodes, seed {args.seed}, '
          f'CRM {"on" if args.crm else "off"}, {args.robots} robot(s), '
          f'ROS domain {lease.domain_id}; outputs in {layout.run_dir}', flush=True)
    if checkpoint is not None:
        print(f'run.sh: resuming from {checkpoint} (resume {args.resumes}); the recording '
              f'continues in {layout.bag_dir}', flush=True)

    interrupted = False

    def on_signal(signum, _frame):
        nonlocal interrupted
        interrupted = True

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    started = time.monotonic()
    status = 0
    try:
        start_graph(group, args, task, layout, checkpoint)
        agent = next(p for p in group.processes if p.name == 'agent_node')
        while not interrupted:
            if not agent.alive():
                if agent.popen.returncode != 0:
                    print(f'run.sh: agent_node exited with code {agent.popen.returncode}',
                          file=sys.stderr)
                    status = 1
                break
            dead = [p for p in group.dead() if p is not agent]
            if dead and not (args.respawn and respawn(group, dead, args.respawn_limit)):
                for proc in dead:
                    print(f'run.sh: {proc.name} died (exit code {proc.popen.returncode}); '
                          f'stopping the rest. Last lines of {proc.log_path}:\n'
                          f'{tail(proc.log_path)}', file=sys.stderr)
                status = 1
                break
            time.sleep(0.2)
        if interrupted:
            print('\nrun.sh: interrupted; stopping nodes (the agent saves its checkpoint)',
                  file=sys.stderr)
            status = 130
    finally:
        # Agent first (it saves), then the robots, the recorder last so it sees everything.
        order = sorted(group.processes, key=lambda p: (p.name != 'agent_node',
                                                       p.name in RECORDERS))
        for proc in order:
            single = ProcessGroup(processes=[proc])
            single.stop(timeout=20.0 if proc.name in ('agent_node', *RECORDERS) else 5.0)
        lease.release()
    print_summary(layout, time.monotonic() - started)
    return status


if __name__ == '__main__':
    sys.exit(main())
