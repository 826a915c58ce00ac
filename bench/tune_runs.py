"""Hyperparameter probes for the headless trainer (the runs behind docs/crm_agent.md's
"Choosing the defaults" table). Not a test; one JSON line per run on stdout.

    bash -c 'source scripts/setup_env.sh && sapi_setup && python bench/tune_runs.py \\
        "{\\"map\\": \\"map2_easy\\", \\"episodes\\": 100, \\"seeds\\": [0, 1, 2], \\
          \\"opts\\": {\\"robots\\": 8}, \\"cfg\\": {\\"gradient_steps\\": 2}}"'

``opts`` are TrainerOptions fields, ``cfg`` DQNConfig fields on top of DQNConfig's defaults
(the defaults of every path since the idle-penalty benchmark; to rerun an older row of the
table, give the fields that changed since their values of then: gradient_steps 1,
advantage_learning 0, idle_penalty 0, plus what the row names). Printed per run: first
evaluation >= 95 % (``first``), strict solved-from episode (``sfrom``), best success %, env
steps, updates, wall time, env steps/s, every evaluation's success % and fixed-start length.
"""

from __future__ import annotations

import json
import sys

import torch

from crm_agent.dqn import DQNConfig
from sapientino_train.headless_trainer import TrainerOptions, train


def run(map_name: str, seed: int, episodes: int, opts: dict, cfg: dict) -> dict:
    options = TrainerOptions(map=map_name, episodes=episodes, seed=seed, quiet=True,
                             tensorboard=False, **opts)
    result = train(options, DQNConfig(**cfg))
    return {'map': map_name, 'seed': seed, 'opts': opts, 'cfg': cfg,
            'first': result.first_solved_episode, 'sfrom': result.solved_from_episode,
            'best': round(result.best['success_rate'] * 100), 'steps': result.env_steps,
            'upd': result.updates, 'wall': result.wall_s, 'sps': result.sps,
            'evals': [round(e['success_rate'] * 100) for e in result.evaluations],
            'fixed_len': [e['fixed_start_length'] for e in result.evaluations]}


def main(argv: list[str]) -> int:
    torch.set_num_threads(1)
    spec = json.loads(argv[0])
    for seed in spec.get('seeds', [0]):
        print(json.dumps(run(spec['map'], seed, spec['episodes'], spec.get('opts', {}),
                             spec.get('cfg', {}))), flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1:]))
