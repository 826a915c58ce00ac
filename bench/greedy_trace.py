"""Print a checkpoint's greedy episode step by step with its Q-values (a diagnostic, not a test).

    bash -c 'source scripts/setup_env.sh && sapi_setup && \\
        python bench/greedy_trace.py bench_out_al02/runs/map2_hard_crm_s0/checkpoints/last.pt \\
            --map map2_hard --start 0 --steps 40'

``--start`` indexes the evaluation starts of :func:`sapientino_train.evaluation.evaluation_starts`
(0 = the map's fixed start, 1..100 = the random ones). One line per step: position, heading,
speed, DFA state, the five Q-values (LEFT, FORWARD, RIGHT, BACKWARD, NOP) and the greedy action.
``--follow-plan`` steps the planner's shortest action sequence from that start instead (the
reference optimum, :mod:`sapientino_sim.planner`) and prints the planner's action after the
greedy one: where the two differ and how the network values the optimal route.
``--failures`` runs every evaluation start instead and lists the greedy episodes that fail,
with how many of them end *dithering*: the last 10 steps at rest on one spot, turning LEFT
and RIGHT only (the time-out that the idle penalty does not see, since the heading changes).
It also prints the largest greedy Q-value met along the way against the task's return bounds
(crm_agent.return_bounds): values above them are a runaway no policy can realise.
``--coverage TOL`` (a checkpoint that holds its replay buffer: ``train_headless --save-buffer``)
adds ``buf N/M`` to every step: N stored experiences of the step's DFA state lie within TOL of
its features in every feature, M of them took the step's action -- whether the data ever taught
the network about the states along a path (with ``--follow-plan``: the optimal one). This is how
docs/crm_agent.md's diagnoses were made (a robot at rest whose idle actions tie with the
moving ones; Q-values inflated above any possible return).
"""

from __future__ import annotations

import argparse
import sys

import numpy as np


def main(argv: list[str] | None = None) -> int:
    from automaton_monitor.task import Task
    from crm_agent.checkpoint import load_checkpoint
    from sapientino_train.evaluation import evaluation_starts
    from sapientino_contract.features import map_state_features
    from sapientino_contract.dynamics import Dynamics
    from sapientino_contract.maps import load_map
    from sapientino_contract.vector_sim import VectorSim

    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('checkpoint')
    parser.add_argument('--map', required=True, help='seed map name or map file')
    parser.add_argument('--start', type=int, default=0, help='evaluation start index (0 = fixed)')
    parser.add_argument('--steps', type=int, default=60)
    parser.add_argument('--follow-plan', action='store_true',
                        help="step the planner's shortest path instead of the greedy actions")
    parser.add_argument('--resolution', type=float, default=0.05,
                        help='planner position resolution, cells (with --follow-plan)')
    parser.add_argument('--failures', action='store_true',
                        help='list the failing evaluation starts and how many end dithering')
    parser.add_argument('--coverage', type=float, default=None, metavar='TOL',
                        help='per step, the stored experiences of its DFA state within TOL in '
                             'every feature (a checkpoint saved with --save-buffer)')
    args = parser.parse_args(argv)
    import torch
    # the trainer's one thread: at another count greedy choices between near-equal Q-values
    # can flip (docs/experiments.md, 2026-12-24)
    torch.set_num_threads(1)

    checkpoint = load_checkpoint(args.checkpoint)
    stored = None
    if args.coverage is not None:
        stored = checkpoint.learner.buffer.transitions()
        if stored.size == 0:
            parser.error(f'--coverage: {args.checkpoint} holds no replay buffer (train with '
                         '--save-buffer)')
    task = Task.from_description(checkpoint.dfa_description)
    grid, dyn = load_map(args.map), Dynamics()
    x, y, theta = evaluation_starts(grid, dyn)
    if args.failures:
        return report_failures(checkpoint, task, grid, dyn, x, y, theta)
    if not 0 <= args.start < x.shape[0]:
        parser.error(f'--start must be in 0..{x.shape[0] - 1}')
    pick = slice(args.start, args.start + 1)
    planned = None
    if args.follow_plan:
        from sapientino_contract.dynamics import RobotState
        from sapientino_sim.planner import plan

        start_state = RobotState(float(x[args.start]), float(y[args.start]),
                                 float(theta[args.start]), 0.0)
        result = plan(grid, task, start_state, dyn, resolution=args.resolution)
        if result.steps is None:
            print('the planner finds no path from this start')
            return 1
        planned = [int(a) for a in result.actions]
        print(f'planner: {result.steps} steps from this start')
    sim = VectorSim(grid, dyn, 1)
    symbol_of_code = np.append(task.symbol_index_for_colours(grid.colour_names), 0)  # -1 -> 0
    code = sim.reset(np.arange(1), x[pick], y[pick], theta[pick])
    # Step 0 as the monitor does it: the start cell's colour event from the initial state.
    start = (np.full(1, task.initial), symbol_of_code[code])
    u = task.next_state[start]
    if task.terminal[start][0]:
        print('the start is already terminal')
        return 0
    for step in range(args.steps):
        obs = map_state_features(sim.x, sim.y, sim.theta_deg, sim.v, checkpoint.extent)
        q = checkpoint.learner.policy_values(obs, u)[0]
        action = int(q.argmax())
        line = (f'{step:4d} x={sim.x[0]:5.2f} y={sim.y[0]:5.2f} theta={sim.theta_deg[0]:4.0f} '
                f'v={sim.v[0]:.2f} u={int(u[0])} q={np.round(q, 3)} -> {action}')
        if planned is not None:
            if step >= len(planned):
                break
            line += f' plan {planned[step]}' + ('' if planned[step] == action else ' *')
            action = planned[step]
        if stored is not None:
            near = ((np.abs(stored.obs - obs[0]).max(axis=1) <= args.coverage)
                    & (stored.dfa_state == u[0]))
            line += f' buf {int(near.sum())}/{int((near & (stored.action == action)).sum())}'
        print(line)
        symbol = symbol_of_code[sim.step(np.array([action]))]
        done = bool(task.terminal[u[0], symbol[0]])
        success = bool(task.success[u[0], symbol[0]])
        u = task.next_state[u, symbol]
        if done:
            print(f'episode over after {step + 1} steps: {"goal" if success else "failure"}')
            break
    return 0


def report_failures(checkpoint, task, grid, dyn, x, y, theta, max_steps: int = 500,
                    tail: int = 10) -> int:
    """Every evaluation start at once; print the failing ones and classify their ends."""
    from sapientino_train.evaluation import rollouts

    n = x.shape[0]
    history = np.zeros((max_steps, n, 6))  # x, y, v, dfa state, action, greedy Q of every step
    greedy_q = {}

    def policy(obs, u):
        q = checkpoint.learner.policy_values(obs, u)
        greedy_q['now'] = q.max(axis=1)
        return q.argmax(axis=1)

    def record(step, sim, u, action, active):
        history[step] = np.stack([sim.x, sim.y, sim.v, u, action, greedy_q['now']], axis=1)

    success, steps, _ = rollouts(policy, grid, task, x, y, theta, dyn, max_steps, record)
    failed = np.flatnonzero(~success)
    dithering, states = 0, set()
    for i in failed:
        last = history[max(steps[i] - tail, 0):steps[i], i]
        states.add(int(last[-1, 3]))
        at_rest_on_one_spot = ((last[:, 2] == 0).all()
                               and len({(a, b) for a, b in last[:, :2]}) == 1)
        if at_rest_on_one_spot and set(last[:, 4].astype(int)) == {0, 2}:
            dithering += 1
    print(f'failing starts: {failed.tolist()} ({failed.size} of {n}; 0 = the fixed start)')
    print(f'dithering (last {tail} steps at rest on one spot, LEFT/RIGHT only): {dithering} of '
          f'{failed.size}; DFA states at the end: {sorted(states)}')
    acting = np.arange(max_steps)[:, None] < steps[None, :]  # the steps each episode took
    print(value_report([(history[..., 5][acting], history[..., 3][acting])],
                       checkpoint.learner.return_bounds))
    return 0


def value_report(values: list[tuple[np.ndarray, np.ndarray]], bounds) -> str:
    """The largest greedy Q-value met along the evaluation against the task's return bounds:
    a value above the high bound of its DFA state is one no policy can realise (runaway)."""
    q = np.concatenate([v for v, _ in values])
    u = np.concatenate([s for _, s in values]).astype(np.int64)
    top = int(q.argmax())
    line = f'largest greedy Q along the evaluation: {q[top]:.3g} (DFA state {u[top]})'
    if bounds is None:
        return line + '; the task gives no return bounds'
    excess = q - bounds.high[u]
    above = excess > 1e-6
    return (line + f', its return bound {bounds.high[u[top]]:.3g}; {int(above.sum())} of '
            f'{q.size} steps valued above their DFA state\'s bound'
            + (f' (by at most {excess.max():.3g})' if above.any() else ''))


if __name__ == '__main__':
    sys.exit(main())
