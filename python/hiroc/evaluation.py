"""Evaluating trained policies: LIBERO's protocol (greedy decoding from the fixed init states,
the no-op steps, the suite's step limit) with the planner in the loop, the zero-shot LIBERO-Plus
evaluation per perturbation family, and pictures of episodes (videos, the case-study strip).

Results are JSON-able dicts in the layout `hiroc.report` reads:
    {"suite", "kind", "trials_per_task", "average",
     "tasks": [{"task_id", "instruction", "trials", "successes", "success_rate",
                "subgoal_completion", "episodes": [bool per init state]}]}
"""

from __future__ import annotations

# matplotlib loads where a figure is made (seconds of start-up).
import io
import textwrap
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hiroc import _core
from hiroc.models.executor import TrainedExecutor
from hiroc.models.planner import TrainedPlanner
from hiroc.rl.config import RlConfig
from hiroc.rl.rollout import RolloutWorker
from hiroc.tasks import get_task, normalize_suite
from hiroc.utils.io import atomic_write_bytes
from hiroc.utils.stats import wilson


def fixed_state_episodes(
    worker: RolloutWorker,
    task_ids: list[int],
    trials: int,
    seed: int = 0,
    greedy: bool = True,
) -> dict[int, dict]:
    """Episodes from fixed init states 0..trials-1 of each task (LIBERO's protocol; greedy
    unless `greedy=False`, then sampled at the config's temperature): per task successes,
    trials, mean subgoal completion and each episode's success."""
    jobs = [(t, k) for t in task_ids for k in range(trials)]
    out = {
        t: {"successes": 0, "trials": 0, "subgoal_completion": 0.0, "episodes": []}
        for t in task_ids
    }
    for first in range(0, len(jobs), worker.num_envs):
        chunk = jobs[first : first + worker.num_envs]
        r = worker.collect(
            [t for t, _ in chunk],
            init_states=[k for _, k in chunk],
            seed=seed + first,
            greedy=greedy,
            record=False,
        )
        for (t, _), ok, score in zip(chunk, r.success, r.subgoal_score):
            out[t]["episodes"].append(bool(ok))
            out[t]["successes"] += int(ok)
            out[t]["trials"] += 1
            out[t]["subgoal_completion"] += float(score)
    for t in task_ids:
        out[t]["success_rate"] = out[t]["successes"] / max(1, out[t]["trials"])
        out[t]["subgoal_completion"] /= max(1, out[t]["trials"])
    return out


def episode_outcomes(result: dict) -> list[bool]:
    """Every episode's success in an evaluate_policy result, task by task in id order: two
    results on the same tasks and init states pair up entry by entry (a McNemar test's input)."""
    return [e for t in sorted(result["tasks"], key=lambda t: t["task_id"]) for e in t["episodes"]]


def evaluate_policy(
    suite: str,
    executor: TrainedExecutor,
    planner: TrainedPlanner | str | None,
    cfg: RlConfig,
    task_ids: list[int],
    trials: int = 50,
    perturbations: list[str] | None = None,
    num_envs: int | None = None,
    sampled: bool = False,
) -> dict:
    """Success per task over fixed init states 0..trials-1 (greedy), with its Wilson 95%
    interval, and the suite average (pooled over every episode, with its interval). With
    `sampled`, the same episodes are run again sampling at the config's temperature (the
    rollout policy RL trains), reported as `sampled_average`."""
    suite = normalize_suite(suite)
    worker = RolloutWorker(
        suite, executor, planner, cfg, num_envs=num_envs, perturbations=perturbations
    )
    res = fixed_state_episodes(worker, task_ids, trials, seed=cfg.seed)
    tasks = [
        {
            "task_id": t,
            "instruction": get_task(suite, t).language,
            **{k: res[t][k] for k in ("trials", "successes", "success_rate")},
            "wilson95": wilson(res[t]["successes"], res[t]["trials"]),
            "subgoal_completion": res[t]["subgoal_completion"],
            "episodes": res[t]["episodes"],
        }
        for t in task_ids
    ]
    k, n = sum(t["successes"] for t in tasks), sum(t["trials"] for t in tasks)
    out = {
        "suite": suite,
        "kind": "system" if planner is not None else "executor",
        "trials_per_task": trials,
        "perturbations_applied": list(perturbations or []),
        "tasks": tasks,
        "average": k / max(n, 1),
        "wilson95": wilson(k, n),
    }
    if sampled:
        again = fixed_state_episodes(worker, task_ids, trials, seed=cfg.seed, greedy=False)
        out["temperature"] = cfg.temperature
        out["sampled_average"] = sum(v["successes"] for v in again.values()) / max(n, 1)
    return out


def perturbation_eval(
    suite: str,
    executor: TrainedExecutor,
    planner: TrainedPlanner | None,
    cfg: RlConfig,
    task_ids: list[int],
    trials: int,
    perturbations: list[str],
) -> dict:
    """The zero-shot LIBERO-Plus evaluation: one protocol run per perturbation ("family" or
    "family:level"); `perturbations` maps each spec, as given, to its average success."""
    runs = {
        p: evaluate_policy(suite, executor, planner, cfg, task_ids, trials, [p])
        for p in perturbations
    }
    return {
        "suite": normalize_suite(suite),
        "trials_per_task": trials,
        "kind": "system_perturb",
        "tasks": [],
        "perturbations": {p: r["average"] for p, r in runs.items()},
        "runs": {p: {"average": r["average"], "tasks": r["tasks"]} for p, r in runs.items()},
    }


@dataclass
class Episode:
    frames: np.ndarray  # (T, H, W, 3) agentview
    captions: list[str]  # the executor's text at each frame
    success: bool
    instruction: str


def record_episode(
    suite: str,
    executor: TrainedExecutor,
    planner: TrainedPlanner | None,
    cfg: RlConfig,
    task_id: int,
    init_state: int,
    path: str | Path,
    scale: int = 4,
    fps: float = 20.0,
) -> Episode:
    """Replays one greedy evaluation episode and writes it as an mp4 (frames scaled up
    `scale` times, the current subgoal as the caption); returns its frames."""
    worker = RolloutWorker(suite, executor, planner, cfg, num_envs=1)
    r = worker.collect([task_id], init_states=[init_state], seed=cfg.seed, greedy=True, video=True)
    steps = int(r.steps[0]) + 1
    frames = r.frames[0, :steps]
    # an undertrained planner can write stray bytes; captions keep the printable text
    captions = ["".join(ch for ch in c if ch.isprintable()) for c in r.captions[0][:steps]]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    h, w = frames.shape[1] * scale, frames.shape[2] * scale
    writer = _core.VideoWriter(str(path), h, w, fps)
    for frame, caption in zip(frames, captions):
        big = np.ascontiguousarray(frame.repeat(scale, 0).repeat(scale, 1))
        writer.write(big, caption)
    writer.close()
    return Episode(frames, captions, bool(r.success[0]), worker.pool.instructions[0])


def case_study(episode: Episode, path: str | Path, max_frames: int = 6) -> Path:
    """The paper's case-study figure: a strip of frames, one where each new subgoal begins and
    the last, with the planner's subgoal written under each (PNG, written atomically)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    caps = episode.captions
    starts = [k for k in range(1, len(caps)) if caps[k] and caps[k] != caps[k - 1]]
    picks = (starts + [len(episode.frames) - 1])[:max_frames]
    fig = Figure(figsize=(2.4 * len(picks), 3.2))
    FigureCanvasAgg(fig)
    outcome = "success" if episode.success else "failure"
    fig.suptitle(f"{episode.instruction} ({outcome})", fontsize=9)
    for n, k in enumerate(picks):
        ax = fig.add_subplot(1, len(picks), n + 1)
        ax.imshow(episode.frames[k])
        ax.set_axis_off()
        ax.set_title(f"step {k}", fontsize=8)
        caption = "\n".join(textwrap.wrap(caps[k], 24))
        ax.text(0.5, -0.06, caption, transform=ax.transAxes, ha="center", va="top", fontsize=8)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, bbox_inches="tight")
    return atomic_write_bytes(path, buf.getvalue())
