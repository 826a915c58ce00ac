"""The reference optimum with a clearance margin: how much of the optimum is grazing walls.

    bash -c 'source scripts/setup_env.sh && sapi_setup && python bench/clearance_optima.py'

For each seed map and task, the planner's fewest steps from the fixed start when every state
but the last must keep the robot's centre at least ``c`` cells from walls and the border
(:func:`sapientino_sim.planner.plan`'s ``clearance``; ``c = 0`` is the yardstick of the
benchmark). A learner whose fixed-start path is much longer than even the clearance optimum
takes a worse route, not merely a less precise one. Prints a markdown table (a diagnostic).
"""

from __future__ import annotations

import argparse
import sys
import time


def main(argv: list[str] | None = None) -> int:
    from automaton_monitor.task import Task
    from sapientino_contract.maps import SEED_TASKS, load_map
    from sapientino_sim.planner import plan

    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--maps', default=','.join(SEED_TASKS), help='comma-separated maps')
    parser.add_argument('--clearances', default='0,0.1,0.2,0.3',
                        help='comma-separated clearances, cells')
    parser.add_argument('--resolution', type=float, default=0.05,
                        help='planner position resolution, cells')
    args = parser.parse_args(argv)
    clearances = [float(c) for c in args.clearances.split(',')]
    print('| map | ' + ' | '.join(f'clearance {c:g}' for c in clearances) + ' | wall s |')
    print('|---|' + '---|' * (len(clearances) + 1))
    for name in args.maps.split(','):
        grid, task = load_map(name), Task.from_task_string(','.join(SEED_TASKS[name]))
        started = time.monotonic()
        steps = [plan(grid, task, resolution=args.resolution, clearance=c).steps
                 for c in clearances]
        cells = ' | '.join('unreachable' if s is None else str(s) for s in steps)
        print(f'| {name} | {cells} | {time.monotonic() - started:.0f} |', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
