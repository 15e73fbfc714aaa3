"""The planner's on-policy refinement, DAgger (Ross, Gordon and Bagnell, AISTATS 2011): the SFT'd
planner has read expert frames only, but in the loop it reads the frames the executor makes,
where a grasp that missed or a hover beside the object looks like nothing in the demos, and there
it switches subgoal too early or too late. Each round runs the system (the executor with the
current planner in the loop, greedy, as it is evaluated) on seeded training init states,
labels every planner query with the tracker's subgoal at that moment (the simulator knows the
true progress), adds those samples to the demos' and fine-tunes the planner on the union.

    planner = refine_planner(suite, executor, planner, demo_samples, planner_cfg, rl_cfg,
                             task_ids, DaggerSettings(rounds=2), run_dir="RUN/planner_dagger")

RUN/planner_dagger holds the refined planner (checkpoint/, as `load_planner` reads it),
rounds.json (per round: the rollouts' success and the planner's closed-loop accuracy against the
tracker) and rounds/<k>/ (each round's query samples and fine-tuning), from which a killed run
resumes. The init states come from their own training stream, never the evaluation states.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hiroc.data.planner_data import PlanSample
from hiroc.models.executor import TrainedExecutor
from hiroc.models.planner import TrainedPlanner
from hiroc.rl.config import RlConfig
from hiroc.sim.init_states import training_seed
from hiroc.train.loop import copy_checkpoint
from hiroc.train.planner_sft import PlannerSftConfig, train_planner
from hiroc.utils.io import atomic_write_json, atomic_write_npz


@dataclass
class DaggerSettings:
    rounds: int = 2
    episodes: int = 64  # rollouts per round, spread over the tasks
    steps: int = 300  # fine-tuning steps per round (the planner's batch size, lr, schedule)

    def __post_init__(self) -> None:
        for name in ("rounds", "episodes", "steps"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"dagger {name} must be a positive integer, got {value!r}")


def query_samples(
    suite: str,
    executor: TrainedExecutor,
    planner: TrainedPlanner,
    cfg: RlConfig,
    task_ids: Sequence[int],
    episodes: int,
    first_index: int = 0,
) -> tuple[list[PlanSample], dict]:
    """Runs `episodes` greedy rollouts of the system (tasks in turn, training init states
    `first_index`, `first_index + 1`, ... of each task's "planner" stream) and returns every
    planner query with a subgoal left as a sample labelled with the tracker's subgoal, and the
    round's statistics (rollout success, closed-loop accuracy: the queries the planner got
    right)."""
    from hiroc.rl.rollout import RolloutWorker

    worker = RolloutWorker(suite, executor, planner, dataclasses.replace(cfg, group_size=1))
    tasks = [task_ids[k % len(task_ids)] for k in range(episodes)]
    inits = [
        training_seed(suite, t, first_index + k // len(task_ids), "planner")
        for k, t in enumerate(tasks)
    ]
    samples, successes, right = [], 0, 0
    for b in range(0, episodes, worker.num_envs):
        batch = slice(b, b + worker.num_envs)
        r = worker.collect(
            tasks[batch], init_seeds=inits[batch], greedy=True, record=False, plan_queries=True
        )
        successes += int(r.success.sum())
        for q in r.plan_queries:
            if q.tracked:
                episode = f"dagger/{suite}_{tasks[b + q.episode]}/{inits[b + q.episode]}"
                samples.append(PlanSample(q.views, q.prompt, q.tracked, episode))
                right += q.said == q.tracked
    stats = {
        "episodes": episodes,
        "rollout_success": successes / episodes,
        "queries": len(samples),
        "closed_loop_accuracy": right / max(len(samples), 1),
    }
    return samples, stats


def _save_round(path: Path, samples: list[PlanSample], stats: dict) -> None:
    atomic_write_npz(
        path,
        views=np.stack([s.image for s in samples]),
        prompts=np.array([s.prompt for s in samples]),
        labels=np.array([s.label for s in samples]),
        episodes=np.array([s.episode for s in samples]),
        stats=np.array(json.dumps(stats)),
    )


def _load_round(path: Path) -> tuple[list[PlanSample], dict]:
    with np.load(path) as f:
        samples = [
            PlanSample(v, str(p), str(label), str(e))
            for v, p, label, e in zip(f["views"], f["prompts"], f["labels"], f["episodes"])
        ]
        return samples, json.loads(str(f["stats"]))


def refine_planner(
    suite: str,
    executor: TrainedExecutor,
    planner: TrainedPlanner,
    demo_samples: list[PlanSample],
    planner_cfg: PlannerSftConfig,
    cfg: RlConfig,
    task_ids: Sequence[int],
    dagger: DaggerSettings,
    run_dir: str | os.PathLike,
    log: Callable[[str], None] = lambda _: None,
) -> TrainedPlanner:
    """`dagger.rounds` rounds of rollouts and fine-tuning (module docstring) into `run_dir`;
    returns the refined planner. A round already done is read back, not rerun."""
    from hiroc.train.trained import load_planner

    if planner.tokenizer is None:
        raise ValueError("the planner's on-policy refinement trains the built-in planner only")
    out = Path(run_dir)
    tune = dataclasses.replace(
        planner_cfg, steps=dagger.steps, warmup=min(planner_cfg.warmup, dagger.steps - 1)
    )
    gathered: list[PlanSample] = []
    rounds = []
    for k in range(dagger.rounds):
        folder = out / "rounds" / str(k)
        if (folder / "queries.npz").is_file():
            samples, stats = _load_round(folder / "queries.npz")
            if stats["episodes"] != dagger.episodes:
                raise ValueError(
                    f"{folder}: this round ran {stats['episodes']} episodes, not "
                    f"{dagger.episodes}; refine into another folder for other settings"
                )
        else:
            per_task = math.ceil(dagger.episodes / len(task_ids))  # init states a round takes
            samples, stats = query_samples(
                suite, executor, planner, cfg, task_ids, dagger.episodes, k * per_task
            )
            _save_round(folder / "queries.npz", samples, stats)
        rounds.append({"round": k, **stats})
        atomic_write_json(out / "rounds.json", rounds)
        log(
            f"round {k}: rollout success {100 * stats['rollout_success']:.0f}%, closed-loop "
            f"accuracy {100 * stats['closed_loop_accuracy']:.1f}% over {stats['queries']} "
            "queries; fine-tuning"
        )
        gathered += samples
        train_planner(
            demo_samples + gathered, tune, planner.tokenizer, run_dir=folder, init=planner.model
        )
        planner = load_planner(folder)
    copy_checkpoint(out / "rounds" / str(dagger.rounds - 1), out)
    return load_planner(out)
