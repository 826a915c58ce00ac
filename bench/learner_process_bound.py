#!/usr/bin/env python3
"""The best case of a learner in a process of its own (issue 18), measured before building one.

    bash -c 'source scripts/setup_env.sh && sapi_setup && python bench/learner_process_bound.py'

Per round: gradient steps of the default learner alone (a second process, flat out, a buffer of
20,000 random experiences, the numpy step; updates/s), ``./run.sh`` without learning alone
(``bench/throughput.py``'s ``measure_graph``: map2_easy, 1 robot, no recorder, 3,000 env steps),
the same beside that gradient-step process (both rates), and the default learning run. If the
graph's rate halves beside the gradient steps, the graph is CPU-bound and a learner process can
only share the same cores: docs/experiments.md (2026-12-24) turns the numbers into the bound.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / 'bench'))


def gradient_steps(stop, out) -> None:
    """Gradient steps flat out until ``stop``; puts the rate (updates/s) on ``out``."""
    import numpy as np
    import torch

    from crm_agent.dqn import DQNConfig
    from crm_agent.learner import Learner
    from crm_agent.replay_buffer import Transitions

    torch.set_num_threads(1)
    learner = Learner(6, 3, DQNConfig(map_prior=0.0), seed=0)
    rng, k = np.random.default_rng(0), 20000
    learner.store(Transitions(
        rng.standard_normal((k, 6)).astype(np.float32), rng.integers(0, 3, k),
        rng.integers(0, 5, k), rng.standard_normal(k).astype(np.float32),
        rng.standard_normal((k, 6)).astype(np.float32), rng.integers(0, 3, k),
        np.zeros(k, np.float32)), env_steps=k)
    learner.train(100)
    done, start = 0, time.perf_counter()
    while not stop.is_set():
        learner.train(10)
        done += 10
    out.put(done / (time.perf_counter() - start))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--rounds', type=int, default=2)
    parser.add_argument('--steps', type=int, default=3000)
    args = parser.parse_args(argv)
    from throughput import NO_LEARNING, measure_graph

    work = Path(tempfile.mkdtemp(prefix='learner_process_bound_'))

    def graph(label: str, params: list[str]) -> float:
        return measure_graph(work, label, 'map2_easy', 1, args.steps, 200, 0, False,
                             params)['steps_per_s']

    def beside_gradient_steps(run=None, seconds: float = 8.0):
        stop, out = mp.Event(), mp.Queue()
        proc = mp.Process(target=gradient_steps, args=(stop, out))
        proc.start()
        try:
            time.sleep(2.0 if run else seconds)
            rate = run() if run else None
        finally:
            stop.set()
            proc.join()
        return rate, out.get()

    print('| round | gradient steps alone (updates/s) | graph, no learning, alone | graph, no '
          'learning, beside the gradient steps | gradient steps meanwhile | graph, learning |')
    print('|---|---|---|---|---|---|')
    for r in range(args.rounds):
        _, alone = beside_gradient_steps()
        no_learning = graph(f'no_learning_r{r}', [NO_LEARNING])
        beside, meanwhile = beside_gradient_steps(
            lambda: graph(f'no_learning_beside_r{r}', [NO_LEARNING]))
        learning = graph(f'learning_r{r}', [])
        print(f'| {r + 1} | {alone:,.0f} | {no_learning} | {beside} | {meanwhile:,.0f} | '
              f'{learning} |', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
