"""The task: ``EscortSpec`` (a scenario with its overrides, episode length, reward and
termination, built once), ``EscortTask`` (observations, rewards, terminations and metrics over
a world) and the episode history.

The names of the former module ``escort_env.task`` are re-exported here."""

from .escort_task import OBSERVATION_BOUND, TERMINATION_REASONS, EscortTask, StepResult

__all__ = ["EscortTask", "StepResult", "TERMINATION_REASONS", "OBSERVATION_BOUND"]
