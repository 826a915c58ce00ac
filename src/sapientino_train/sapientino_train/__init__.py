"""Trainers: where the simulator, the recordings and the learner meet (no ROS here).

The deployable agent (``crm_agent``) knows only the contract; training it fast needs more:

* :mod:`~sapientino_train.headless_trainer` (``train_headless``): many simulated robots at
  once, no DDS in between;
* :mod:`~sapientino_train.offline_trainer` (``train_offline``): learning from recorded bags;
* :mod:`~sapientino_train.evaluation`: the greedy evaluation protocol both use (100 random
  starts plus the fixed start, on the simulator's vectorised stepper).
"""
