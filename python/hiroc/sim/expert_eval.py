"""Scripted-expert evaluation on the fixed init states: success rate, episode length and subgoal
progress per task. Each episode runs whole in C++ without the GIL, so a thread pool of `workers`
threads keeps every core busy; results do not depend on the worker count (each episode has its
own TaskEnv and an expert seeded from (seed, suite, task, trial))."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from hiroc import _core
from hiroc.sim.init_states import load_init_states
from hiroc.sim.task_env import EpisodeResult, ScriptedExpert, TaskEnv, run_expert_episode
from hiroc.tasks import SUITES, get_task, normalize_suite
from hiroc.utils.threads import thread_map


@dataclass(frozen=True)
class TaskReport:
    suite: str
    task_id: int
    language: str
    num_subgoals: int
    episodes: tuple[EpisodeResult, ...]  # trial i started from fixed init state i

    @property
    def trials(self) -> int:
        return len(self.episodes)

    @property
    def successes(self) -> int:
        return sum(e.success for e in self.episodes)

    @property
    def success_rate(self) -> float:
        return self.successes / self.trials

    @property
    def mean_steps(self) -> float:
        return float(np.mean([e.steps for e in self.episodes]))

    @property
    def mean_subgoals_completed(self) -> float:
        return float(np.mean([e.subgoals_completed for e in self.episodes]))

    @property
    def physics_errors(self) -> int:
        return sum(e.physics_error for e in self.episodes)

    def summary(self) -> dict[str, Any]:
        return {
            "trials": self.trials,
            "successes": self.successes,
            "success_rate": self.success_rate,
            "mean_steps": self.mean_steps,
            "mean_subgoals_completed": self.mean_subgoals_completed,
            "physics_errors": self.physics_errors,
        }

    def to_dict(self) -> dict[str, Any]:
        return {
            "suite": self.suite,
            "task_id": self.task_id,
            "language": self.language,
            "num_subgoals": self.num_subgoals,
            **self.summary(),
            "episodes": [
                {
                    "init_state": i,
                    "success": e.success,
                    "steps": e.steps,
                    "physics_error": e.physics_error,
                    "subgoal_done_steps": e.subgoal_done_steps,
                }
                for i, e in enumerate(self.episodes)
            ],
        }


@dataclass(frozen=True)
class SuiteReport:
    suite: str
    action_noise: float
    seed: int
    tasks: tuple[TaskReport, ...]

    @property
    def total(self) -> dict[str, Any]:
        """The summary over every episode of every task evaluated."""
        episodes = [e for t in self.tasks for e in t.episodes]
        merged = TaskReport(self.suite, -1, "", 0, tuple(episodes))
        return merged.summary()

    def to_dict(self) -> dict[str, Any]:
        return {
            "suite": self.suite,
            "action_noise": self.action_noise,
            "seed": self.seed,
            "tasks": [t.to_dict() for t in self.tasks],
            "total": self.total,
        }


def _episode(suite: str, task_id: int, trial: int, action_noise: float, seed: int) -> EpisodeResult:
    world = TaskEnv(suite, task_id)
    # the expert's noise stream: a hash of (seed, suite, task, trial), apart from the samplers'
    key = [seed, SUITES.index(suite), task_id, trial]
    expert_seed = int(np.random.SeedSequence(key, spawn_key=(1,)).generate_state(1, np.uint64)[0])
    expert = ScriptedExpert(world, action_noise=action_noise, seed=expert_seed)
    return run_expert_episode(world, expert, trial)


def evaluate_expert(
    suite: str,
    task_ids: Sequence[int] | None = None,
    trials: int = 50,
    action_noise: float = 0.0,
    seed: int = 0,
    workers: int | None = None,
    progress: Callable[[int], None] | None = None,
) -> SuiteReport:
    """Run the scripted expert on fixed init states 0..trials-1 of each task in `task_ids`
    (default: all ten). `progress(1)` is called after each episode."""
    suite = normalize_suite(suite)
    task_ids = list(range(_core.TASKS_PER_SUITE)) if task_ids is None else list(task_ids)
    specs = [get_task(suite, t) for t in task_ids]
    if not (np.isfinite(action_noise) and action_noise >= 0):
        raise ValueError(f"action noise must be a finite value >= 0, got {action_noise}")
    if isinstance(seed, bool) or int(seed) != seed or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    workers = _core.get_num_threads() if workers is None else int(workers)
    for spec in specs:  # every file problem surfaces here, before any thread starts
        available = len(load_init_states(suite, spec.task_id))
        if isinstance(trials, bool) or int(trials) != trials or not 1 <= trials <= available:
            raise ValueError(f"trials must be an integer in 1..{available}, got {trials!r}")
    jobs = [(spec.task_id, i) for spec in specs for i in range(int(trials))]

    def run(job: tuple[int, int]) -> EpisodeResult:
        result = _episode(suite, job[0], job[1], float(action_noise), int(seed))
        if progress is not None:
            progress(1)
        return result

    results = dict(zip(jobs, thread_map(run, jobs, workers)))
    reports = tuple(
        TaskReport(
            suite=suite,
            task_id=spec.task_id,
            language=spec.language,
            num_subgoals=len(spec.plan),
            episodes=tuple(results[(spec.task_id, i)] for i in range(int(trials))),
        )
        for spec in specs
    )
    return SuiteReport(suite, float(action_noise), int(seed), reports)
