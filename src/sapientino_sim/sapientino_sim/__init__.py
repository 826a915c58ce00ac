"""Sapientino grid simulator: maps, robot dynamics, gymnasium env, vector stepper, sim_node.

Importing the package registers the gymnasium environment ``Sapientino-v0`` by entry-point
string, so neither gymnasium's env module nor numpy-heavy code is imported until ``make``.
"""

try:
    from gymnasium.envs.registration import register, registry
except ImportError:  # gymnasium is optional for the ROS node
    pass
else:
    if 'Sapientino-v0' not in registry:
        register(id='Sapientino-v0', entry_point='sapientino_sim.env:SapientinoEnv')
