"""crm_agent.torch_start: building and training a learner never imports torch._dynamo."""

import subprocess
import sys
import textwrap


def test_training_and_checkpoints_do_not_import_the_compiler(tmp_path):
    """In a fresh process (this one may have imported it already): a headless run with
    updates and evaluations, a checkpoint written and loaded, the optimiser's marked methods
    called; torch._dynamo never imported, and the run is the same as with it imported."""
    script = textwrap.dedent(f'''
        import sys, torch
        from crm_agent.dqn import DQNConfig
        from crm_agent.checkpoint import load_checkpoint
        from sapientino_train.headless_trainer import TrainerOptions, train
        if sys.argv[1] == 'with':
            import torch._dynamo
        result = train(TrainerOptions(map='map2_easy', episodes=3, robots=2,
                                      max_episode_steps=60, eval_every=2, eval_starts=4,
                                      run_dir=r'{tmp_path}/' + sys.argv[1], tensorboard=False,
                                      quiet=True, seed=3),
                       DQNConfig(hidden=16, learning_starts=10, batch_size=16))
        learner = load_checkpoint(result.last_checkpoint).learner
        learner.optimizer.zero_grad()
        learner.optimizer.load_state_dict(learner.optimizer.state_dict())
        torch.save(learner.q_net.state_dict(), r'{tmp_path}/' + sys.argv[1] + '.pt')
        print(result.updates, 'torch._dynamo' in sys.modules)
    ''')
    runs = {}
    for mode in ('without', 'with'):
        done = subprocess.run([sys.executable, '-c', script, mode], capture_output=True,
                              text=True, timeout=300)
        assert done.returncode == 0, done.stderr
        runs[mode] = done.stdout.split()
    assert runs['without'][1] == 'False' and runs['with'][1] == 'True'
    assert int(runs['without'][0]) > 0 and runs['without'][0] == runs['with'][0]
    import torch
    a, b = (torch.load(tmp_path / f'{mode}.pt') for mode in ('without', 'with'))
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
