"""What every program of the Sapientino system shares, simulator and deployable agent alike.

No simulator and no learner here: the robot model a robot and the agent's lookahead agree on,
and the formats on the wire.

* :mod:`~sapientino_contract.maps`: the ASCII grid map format (walls, colours), the seed maps;
* :mod:`~sapientino_contract.dynamics`: the robot dynamics contract, one robot, and its REP-103
  frames (``to_ros`` / ``from_ros``);
* :mod:`~sapientino_contract.vector_sim`: the same dynamics for many robots at once (numpy),
  what the simulator's headless trainer and the agent's lookahead step;
* :mod:`~sapientino_contract.dfa_step`: the ``dfa/step`` array layout, one encoder and one
  decoder for the monitor, the agent and the recorder's tools.
"""
