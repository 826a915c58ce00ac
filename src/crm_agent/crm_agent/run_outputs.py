"""What an ``agent_node`` run leaves behind, episode by episode and at its end (no ROS here).

:class:`RunOutputs` takes every finished episode (lockstep or real time) and writes it through
the run's :class:`crm_agent.run_report.RunReport`: the episode row, an evaluation row after a
greedy episode of a training run (from the latest greedy episodes), the checkpoint every
``checkpoint_every`` training episodes, the progress line and the TensorBoard scalars. At the
end, :meth:`RunOutputs.finish` saves the checkpoint (``run_dir/checkpoints/last.pt``), closes
``transitions.csv`` and writes ``summary.json`` and the learning curve.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

from crm_agent.agent_options import AgentOptions
from crm_agent.agent_setup import AgentRun, agent_summary
from crm_agent.checkpoint import Checkpoint, save_checkpoint
from crm_agent.latched_inputs import LatchedInputs
from crm_agent.realtime_learning import TickClock
from crm_agent.run_report import evaluation_row_from_greedy


class RunOutputs:
    """The outputs of one run built by :func:`crm_agent.agent_setup.build_agent`.

    ``inputs``: the task and the map the run started on (saved with the checkpoint);
    ``checkpoint``: the one the run started from (its path is the summary's when nothing new
    is saved); ``clock``: the real-time control timing (reported after each real-time
    training episode and in the summary); ``info``: a line for the log.
    """

    def __init__(self, options: AgentOptions, run: AgentRun, inputs: LatchedInputs,
                 checkpoint: Checkpoint | None, clock: TickClock,
                 info: Callable[[str], None]) -> None:
        self.o, self.inputs, self.checkpoint, self.clock, self.info = (
            options, inputs, checkpoint, clock, info)
        self.learner, self.report, self.map_model = run.learner, run.report, run.map_model
        self.lockstep, self.realtime = run.lockstep, run.realtime
        self.transition_file = run.transition_file
        self.start_env_steps = run.learner.env_steps

    @property
    def finished_train(self) -> int:
        """Training episodes finished (lockstep or real time)."""
        if self.o.lockstep:
            return self.lockstep.finished_train
        return self.realtime.schedule.finished_train

    def episode_over(self, row: dict) -> None:
        """One finished episode (a row of ``episodes.csv``)."""
        report, learner = self.report, self.learner
        report.episode(row)
        if row['greedy'] and self.o.train:
            recent = report.greedy_rows[-max(self.o.eval_episodes, 1):]
            report.evaluation(evaluation_row_from_greedy(
                recent, self.finished_train, learner.env_steps, learner.updates))
        elif not row['greedy']:
            every = self.o.checkpoint_every
            if every and self.finished_train % every == 0:
                self.save()
        sps = (learner.env_steps - self.start_env_steps) / max(report.elapsed, 1e-9)
        report.episode_progress(row, self.o.episodes, len(learner.buffer), sps)
        if not self.o.lockstep and self.o.train:
            timing = self.clock.summary()
            self.info(
                f"control: {timing['control_ticks']} ticks, {timing['missed_deadlines']} "
                f"missed deadlines ({timing['missed_deadlines_after_learning']} after "
                f"learning), longest interval {timing['max_tick_interval_s']} s, "
                f"{learner.updates} updates")
        report.scalar('charts/SPS', sps, learner.env_steps)
        if learner.last_update is not None:
            report.scalar('losses/td_loss', learner.last_update.td_loss, learner.env_steps)

    def save(self) -> Path | None:
        """Save the checkpoint of a training run with a run folder; its path, else None."""
        if not self.o.run_dir or not self.o.train:
            return None
        return save_checkpoint(
            self.report.run_dir / 'checkpoints' / 'last.pt', self.learner,
            self.inputs.description, self.inputs.extent,
            metadata={'source': 'agent_node', 'crm': self.o.crm, 'robots': self.o.robot_names,
                      'episodes': self.learner.episodes,
                      'schedule': self.lockstep.schedule_state()},
            include_buffer=self.o.save_buffer, map_model=self.map_model,
            dynamics=self.o.dynamics)

    def finish(self, interrupted: bool, aborted: int) -> dict:
        """Save the checkpoint, write summary.json and the learning curve; the summary.
        ``aborted``: episodes the lockstep watchdog restarted."""
        path = self.save() if self.o.train else None
        if path is None and self.checkpoint is not None:
            path = self.checkpoint.path
        episodes = self.finished_train if self.o.train else len(self.report.greedy_rows)
        misaligned = self.lockstep.misaligned if self.o.lockstep else self.realtime.misaligned
        summary = agent_summary(self.o, self.report, self.learner, self.inputs.description,
                                episodes, misaligned, aborted, self.lockstep.peer_restarts,
                                self.start_env_steps, interrupted, path)
        if not self.o.lockstep:
            summary['control'] = self.clock.summary()
            summary['dropped_records'] = self.realtime.dropped_records
            summary['predicted_ticks'] = self.realtime.predicted
        if self.transition_file is not None:
            self.transition_file.close()
            self.transition_file = None
        self.report.finish(summary, f'agent_node {self.o.mode}: {summary["task"]}')
        return summary
