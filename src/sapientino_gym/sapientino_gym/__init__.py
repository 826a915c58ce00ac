"""Gymnasium environments over the ROS graph (``SapientinoRos-v0``, ``SapientinoRosVector-v0``).

Registered on import: ``gymnasium.make('SapientinoRos-v0', namespace='', mode='lockstep')``.
"""

from gymnasium.envs.registration import register

register(id='SapientinoRos-v0', entry_point='sapientino_gym.env:SapientinoRosEnv',
         disable_env_checker=False)
register(id='SapientinoRosVector-v0', entry_point=None,
         vector_entry_point='sapientino_gym.env:SapientinoRosVectorEnv')
