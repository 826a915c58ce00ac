"""Checkpoints: everything needed to resume training exactly or to drive a robot greedily.

No ROS here. One ``.pt`` file written by ``torch.save`` and read with
``torch.load(weights_only=True)`` (no pickled code runs on load): tensors, plain numbers and
JSON strings only. Contents:

* ``learner``: online and target networks, Adam state, counters (env steps, updates, episodes),
  the DQN configuration, numpy and torch random-generator states, and optionally the replay
  buffer (needed for an exact resume, not for evaluation);
* ``dfa_description``: the monitor's DFA description JSON the agent was trained on (the task);
* ``extent``: the map's width and height in cells and ``v_max`` (the feature scale);
* ``map_name`` and ``metadata``: where it came from (free-form JSON);
* ``dynamics``: the robot's dynamics constants it was trained with
  (:class:`sapientino_contract.dynamics.Dynamics`: turn, acceleration, speed range, step); the
  lookahead and the agent's Twists use them. A checkpoint written before the field existed
  loads with the contract's defaults;
* ``map_model`` (when the trainer kept one): the walls and the task symbol of every cell a
  robot entered, JSON (``crm_agent.lookahead.MapModel``), what greedy actions with
  ``lookahead`` > 0 look ahead through.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

import torch

from automaton_monitor.task import Task
from crm_agent.learner import Learner
from crm_agent.lookahead import MapModel, attach_lookahead
from crm_agent.return_bounds import return_bounds
from sapientino_contract.dynamics import DEFAULT_DYNAMICS, Dynamics
from sapientino_contract.features import Extent

FORMAT = 'crm_agent-checkpoint/1'


class CheckpointError(RuntimeError):
    """A checkpoint file that cannot be used (the message names the file and the problem)."""


@dataclass
class Checkpoint:
    """A loaded checkpoint: the learner plus the task and map it was trained on."""

    learner: Learner
    dfa_description: dict
    extent: Extent
    map_name: str
    metadata: dict
    path: Path | None = None
    map_model: MapModel | None = None
    dynamics: Dynamics = DEFAULT_DYNAMICS


def state_digest(learner: Learner) -> str:
    """A short hash of everything a checkpoint stores of ``learner`` (networks, optimiser,
    counters, random generators, replay buffer): two learners with the same digest resume
    identically. Logged by a resuming agent_node."""
    digest = hashlib.sha256()

    def feed(value) -> None:
        if isinstance(value, torch.Tensor):
            digest.update(value.detach().cpu().contiguous().numpy().tobytes())
        elif isinstance(value, dict):
            for key in sorted(value, key=str):
                digest.update(str(key).encode())
                feed(value[key])
        elif isinstance(value, (list, tuple)):
            for item in value:
                feed(item)
        else:
            digest.update(repr(value).encode())

    feed(learner.state_dict(include_buffer=True))
    return digest.hexdigest()[:16]


def task_key(description: dict) -> tuple:
    """What must agree between a checkpoint's task and the one it resumes on: the DFA itself
    (states, transitions, accepting and failure states), not just the number of states."""
    return (int(description.get('n_states', -1)), json.dumps(description.get('transitions'),
                                                             sort_keys=True),
            tuple(description.get('accepting', ())), tuple(description.get('failure', ())))


def save_checkpoint(path: str | Path, learner: Learner, dfa_description: dict, extent: Extent,
                    map_name: str = '', metadata: dict | None = None,
                    include_buffer: bool = True, map_model: MapModel | None = None,
                    dynamics: Dynamics = DEFAULT_DYNAMICS) -> Path:
    """Write atomically (temporary file, then rename) so a crash never leaves half a file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        'format': FORMAT,
        'learner': learner.state_dict(include_buffer=include_buffer),
        'dfa_description': json.dumps(dfa_description, sort_keys=True),
        'extent': json.dumps(extent.to_dict()),
        'map_name': str(map_name),
        'metadata': json.dumps(metadata or {}, sort_keys=True),
        'dynamics': json.dumps(dynamics.to_dict()),
    }
    if map_model is not None:
        payload['map_model'] = json.dumps(map_model.to_dict())
    tmp = path.with_name(path.name + '.tmp')
    torch.save(payload, tmp)
    os.replace(tmp, path)
    return path


def load_checkpoint(path: str | Path, device: str | torch.device = 'cpu',
                    config=None) -> Checkpoint:
    """Load with ``weights_only=True``; CheckpointError naming the file on any problem."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f'checkpoint {path}: no such file')
    try:
        payload = torch.load(path, map_location=device, weights_only=True)
    except Exception as exc:  # torch raises several types for corrupt / foreign files
        first_line = str(exc).splitlines()[0][:200]
        raise CheckpointError(f'checkpoint {path}: cannot be read as a weights-only torch file '
                              f'({type(exc).__name__}: {first_line})') from None
    if not isinstance(payload, dict) or payload.get('format') != FORMAT:
        found = payload.get('format') if isinstance(payload, dict) else type(payload).__name__
        raise CheckpointError(f'checkpoint {path}: not a {FORMAT} file (format {found!r})')
    try:
        learner = Learner.from_state_dict(payload['learner'], device=device, config=config)
        description = json.loads(payload['dfa_description'])
        extent = Extent.from_dict(json.loads(payload['extent']))
        metadata = json.loads(payload['metadata'])
        learner.set_return_bounds(return_bounds(description, learner.config.gamma))
        map_model = (MapModel.from_dict(json.loads(payload['map_model']))
                     if 'map_model' in payload else None)
        dynamics = (Dynamics.from_dict(json.loads(payload['dynamics']))
                    if 'dynamics' in payload else DEFAULT_DYNAMICS)
        learner.extent = extent      # the loop breaker's poses, with or without a map model
        if map_model is not None and (learner.config.lookahead > 0
                                      or learner.config.map_prior > 0):
            attach_lookahead(learner, map_model, Task.from_description(description), extent,
                             dynamics)
    except (KeyError, ValueError, RuntimeError, TypeError) as exc:
        raise CheckpointError(f'checkpoint {path}: inconsistent contents ({exc})') from None
    return Checkpoint(learner, description, extent, str(payload.get('map_name', '')), metadata,
                      path, map_model, dynamics)
