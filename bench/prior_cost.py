#!/usr/bin/env python3
"""What the map prior costs a headless run (issue 21): the same short training three ways.

``off`` = ``map_prior`` 0; ``cached`` = the default (each stored experience's prior computed
once, crm_agent.prior_cache); ``uncached`` = the prior of every batch computed afresh, as
before the cache. ``cached`` and ``uncached`` train identically (same env steps, updates and
evaluations: checked and printed); ``off`` is another training, so compare it per update.
Modes alternate, ``--rounds`` times, in one process.

    bash -c 'source scripts/setup_env.sh && sapi_setup && python bench/prior_cost.py'
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

MODES = ('cached', 'uncached', 'off')


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--map', default='bench/generated_suite/gen08_12x10_until3.txt')
    parser.add_argument('--task', default='(!yellow U blue) & F(blue & X F red)')
    parser.add_argument('--episodes', type=int, default=40)
    parser.add_argument('--rounds', type=int, default=2)
    args = parser.parse_args(argv)

    import torch

    from crm_agent import learner as learner_module
    from crm_agent.dqn import DQNConfig
    from crm_agent.prior_cache import batch_prior
    from sapientino_train.headless_trainer import TrainerOptions, train

    torch.set_num_threads(1)
    cached = learner_module.Learner._batch_prior

    def uncached(self, index):
        return None if self.prior is None else batch_prior(self.prior, self.buffer.take(index))

    times: dict[str, list[float]] = {mode: [] for mode in MODES}
    outcome: dict[str, tuple] = {}
    for round_ in range(args.rounds):
        for mode in MODES:
            learner_module.Learner._batch_prior = uncached if mode == 'uncached' else cached
            options = TrainerOptions(map=args.map, task=args.task, episodes=args.episodes,
                                     seed=0, crm=True, eval_every=args.episodes // 2,
                                     eval_starts=20, tensorboard=False, quiet=True)
            config = DQNConfig(map_prior=0.0 if mode == 'off' else 1.0)
            start = time.perf_counter()
            result = train(options, config).to_dict()
            wall = time.perf_counter() - start
            times[mode].append(wall)
            outcome[mode] = (result['env_steps'], result['updates'],
                             [e['success_rate'] for e in result['evaluations']])
            print(f'round {round_} {mode:9s} {wall:6.1f} s  env steps {result["env_steps"]}  '
                  f'updates {result["updates"]}  {1e3 * wall / max(result["updates"], 1):.2f} '
                  f'ms per update', flush=True)
    learner_module.Learner._batch_prior = cached
    same = outcome['cached'] == outcome['uncached']
    print(f'cached and uncached trained identically: {same}')
    for mode in MODES:
        print(f'{mode:9s} median {statistics.median(times[mode]):6.1f} s '
              f'({", ".join(f"{t:.1f}" for t in times[mode])})')
    return 0 if same else 1


if __name__ == '__main__':
    sys.exit(main())
