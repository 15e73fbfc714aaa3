"""Planner-in-the-loop rollouts on one env pool (hiroc-paper.tex, Figure 1 (a) and RL Tuning).

Every env runs one episode: LIBERO's no-op steps, then policy calls until success or the suite's
step limit. At the first call and every `replan_every` calls the frozen planner reads each live
env's agentview frame and writes its next subgoal, in one batch; every call the executor samples
one 8-action chunk for all live envs, in one batch, and the pool steps only the live envs.

Recorded per trajectory i (the quantities of the paper's advantage):
    R_i  success (0/1: LIBERO's sparse reward summed over the episode)
    S_i  subgoal score: the fraction of the task's subgoals the tracker saw completed (1 on
         success)
    K_i  subgoals recorded: distinct consecutive subgoals the planner issued (without a planner:
         the subgoals completed)
    L_i  length in policy calls (the unit the RL config fixes for the weights)
and per call: both frames, proprio, the conditioning text, the sampled action bins, their
log-probs at the sampling temperature, and the subgoals completed during the call.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import torch

from hiroc.data.planner_data import CHUNK, PLANNER_CAMERAS, planner_prompt
from hiroc.envs.pool import EnvPool
from hiroc.rl.config import RlConfig
from hiroc.train.trained import TrainedExecutor, TrainedPlanner

ORACLE = "oracle"  # in place of a planner: the tracker's current subgoal (an upper bound)
NOOP = np.array([0, 0, 0, 0, 0, 0, -1], np.float64)  # LIBERO's dummy action: stay, gripper open


@dataclass
class Rollout:
    """N trajectories (consecutive groups share a task and init state); per-call arrays (N, C)."""

    task_ids: np.ndarray  # (N,)
    init_states: np.ndarray  # (N,)
    success: np.ndarray  # (N,) bool
    subgoal_score: np.ndarray  # (N,) float
    num_subgoals: np.ndarray  # (N,) K_i
    calls: np.ndarray  # (N,) L_i
    steps: np.ndarray  # (N,) env steps including the no-ops
    call_mask: np.ndarray  # (N, C) bool
    call_progress: np.ndarray  # (N, C) subgoals completed during each call (+1 on success)
    texts: list[list[str]]  # (N, C) the executor's conditioning text per call
    agentview: np.ndarray | None = None  # (N, C, H, W, 3) uint8 (record=True)
    eye_in_hand: np.ndarray | None = None
    proprio: np.ndarray | None = None  # (N, C, 8)
    bins: np.ndarray | None = None  # (N, C, 8, 7) int64 in [0, 256)
    log_probs: np.ndarray | None = None  # (N, C, 8, 7) float32
    timings: dict[str, float] = field(default_factory=dict)  # seconds: env, planner, executor
    frames: np.ndarray | None = None  # (N, steps, H, W, 3) agentview every env step (video=True)
    captions: list[list[str]] | None = None  # the conditioning text of every frame

    @property
    def num_trajectories(self) -> int:
        return len(self.task_ids)

    @property
    def env_steps(self) -> int:
        return int(self.steps.sum())


class RolloutWorker:
    """Runs batches of episodes with a frozen planner (None: the instruction is the text;
    ORACLE: the tracker's subgoal, at the planner's cadence) and the executor on one pool of up
    to `num_envs` envs of `suite`, re-tasked as each batch needs."""

    def __init__(
        self,
        suite: str,
        executor: TrainedExecutor,
        planner: TrainedPlanner | str | None,
        cfg: RlConfig,
        num_envs: int | None = None,
        perturbations: Sequence[str] | None = None,
        perturbation_seed: int = 0,
    ) -> None:
        if planner not in (None, ORACLE) and planner.image_size != executor.image_size:
            raise ValueError(
                f"the planner was trained on {planner.image_size}px frames and the executor "
                f"on {executor.image_size}px; train both on the same demos"
            )
        self.suite, self.executor, self.planner, self.cfg = suite, executor, planner, cfg
        self.num_envs = num_envs or cfg.num_envs
        self.pool = EnvPool(
            suite,
            [cfg.task_ids[0]] * self.num_envs,
            camera_size=executor.image_size,
            autoreset="disabled",
            perturbations=perturbations,
            perturbation_seed=perturbation_seed,
        )

    def step_limit(self) -> int:
        """Env steps an episode may take (the suite's, unless the config sets one)."""
        return self.cfg.max_steps or self.pool.specs[0].max_steps

    def max_calls(self) -> int:
        return max(1, math.ceil((self.step_limit() - self.cfg.num_noop) / CHUNK))

    def collect(
        self,
        task_ids: Sequence[int],
        init_states: Sequence[int],
        seed: int = 0,
        greedy: bool = False,
        record: bool = True,
        video: bool = False,
    ) -> Rollout:
        """One episode per (task, init state) pair, at most num_envs of them, sampled with a
        generator seeded by `seed` (greedy: the argmax bins, as evaluation does). `record`
        keeps what the update needs; `video` every env step's agentview frame and caption."""
        n = len(task_ids)
        if n != len(init_states) or not 0 < n <= self.num_envs:
            raise ValueError(f"{n} tasks / {len(init_states)} init states for {self.num_envs} envs")
        pad = self.num_envs - n  # a short batch parks the spare envs, inactive
        self.pool.set_tasks([*task_ids, *[task_ids[0]] * pad])
        starts = [*init_states, *[init_states[0]] * pad]
        if self.pool.fixed_init_states:
            obs, info = self.pool.reset(init_state=starts)
        else:  # layout perturbation: the index seeds a fresh init state
            obs, info = self.pool.reset(seed=starts)
        tracked = list(info["subgoal"][:n])
        specs = self.pool.specs[:n]
        instructions = self.pool.instructions[:n]
        cfg, ex = self.cfg, self.executor
        calls = self.max_calls()
        gen = torch.Generator().manual_seed(int(seed))
        t_env = t_plan = t_exec = 0.0

        alive = np.zeros(self.num_envs, bool)
        alive[:n] = True
        success = np.zeros(n, bool)
        steps = np.zeros(n, np.int64)
        done_count = np.zeros(n, np.int64)

        limit = self.step_limit()
        frames = (
            np.zeros((n, limit + 1, *obs["agentview_image"].shape[1:]), np.uint8) if video else None
        )
        captions: list[list[str]] = [[] for _ in range(n)]
        current = list(instructions)

        def step(actions: np.ndarray, looked_at: bool) -> None:
            """One env step; the cameras render only where the next policy or planner call (or
            the video) looks: the other steps of a chunk keep the last images."""
            nonlocal obs, t_env
            t0 = time.perf_counter()
            new, _, term, trunc, info = self.pool.step(
                actions, active=alive, render=looked_at or video
            )
            obs = {**obs, **new}
            t_env += time.perf_counter() - t0
            live = alive[:n].copy()
            if video:
                for i in np.flatnonzero(live):
                    frames[i, steps[i] + 1] = obs["agentview_image"][i]
                    captions[i].append(current[i] if acting else "")  # no text in the no-ops
            steps[live] += 1
            success[live & term[:n]] = True
            done_count[:] = (info["subgoal_done_steps"][:n] >= 0).sum(1)
            tracked[:] = [t or "" for t in info["subgoal"][:n]]
            alive[:n] &= ~(term[:n] | trunc[:n]) & (steps < limit)  # cfg.max_steps ends it too

        if video:
            frames[:, 0] = obs["agentview_image"][:n]
            for c in captions:
                c.append("")
        noop = np.tile(NOOP, (self.num_envs, 1))
        acting = False
        for k in range(cfg.num_noop):
            if alive.any():
                step(noop, looked_at=k == cfg.num_noop - 1)
        acting = True

        h = ex.image_size
        call_mask = np.zeros((n, calls), bool)
        progress = np.zeros((n, calls), np.float32)
        texts = [[""] * calls for _ in range(n)]
        rec = {}
        if record:
            rec = dict(
                agentview=np.zeros((n, calls, h, h, 3), np.uint8),
                eye_in_hand=np.zeros((n, calls, h, h, 3), np.uint8),
                proprio=np.zeros((n, calls, 8), np.float32),
                bins=np.zeros((n, calls, CHUNK, 7), np.int64),
                log_probs=np.zeros((n, calls, CHUNK, 7), np.float32),
            )
        issued: list[list[str]] = [[] for _ in range(n)]
        for c in range(calls):
            idx = np.flatnonzero(alive[:n])
            if idx.size == 0:
                break
            if self.planner is not None and c % cfg.replan_every == 0:
                t0 = time.perf_counter()
                if self.planner == ORACLE:
                    said = [tracked[i] for i in idx]
                else:
                    prompts = [
                        planner_prompt(instructions[i], issued[i][-1] if issued[i] else None)
                        for i in idx
                    ]
                    views = torch.as_tensor(
                        np.stack([obs[f"{cam}_image"][idx] for cam in PLANNER_CAMERAS], 1)
                    )
                    said = self.planner.model.generate(views, prompts, self.planner.tokenizer)
                for i, text in zip(idx, said):
                    current[i] = text
                    if not issued[i] or issued[i][-1] != text:
                        issued[i].append(text)
                t_plan += time.perf_counter() - t0
            t0 = time.perf_counter()
            batch_obs = {
                "agentview": obs["agentview_image"][idx],
                "eye_in_hand": obs["eye_in_hand_image"][idx],
                "proprio": obs["state"][idx],
            }
            out = ex.model.predict_action_chunk(
                batch_obs,
                [current[i] for i in idx],
                ex.tokenizer,
                ex.action_tokenizer,
                temperature=cfg.temperature,
                greedy=greedy,
                generator=gen,
            )
            t_exec += time.perf_counter() - t0
            call_mask[idx, c] = True
            for i in idx:
                texts[i][c] = current[i]
            if record:
                rec["agentview"][idx, c] = batch_obs["agentview"]
                rec["eye_in_hand"][idx, c] = batch_obs["eye_in_hand"]
                rec["proprio"][idx, c] = batch_obs["proprio"]
                rec["bins"][idx, c] = out["bins"]
                rec["log_probs"][idx, c] = out["log_probs"]
            before = done_count[idx] + success[idx]
            actions = np.zeros((self.num_envs, 7))
            for k in range(CHUNK):
                if not alive.any():
                    break
                actions[idx] = out["actions"][:, k]
                step(actions, looked_at=k == CHUNK - 1)
            progress[idx, c] = done_count[idx] + success[idx] - before

        n_sub = np.array([len(s.subgoals) for s in specs], np.float64)
        k = [len(s) for s in issued] if self.planner is not None else done_count
        return Rollout(
            task_ids=np.asarray(task_ids, np.int64),
            init_states=np.asarray(init_states, np.int64),
            success=success,
            subgoal_score=np.where(success, 1.0, done_count / n_sub),
            num_subgoals=np.asarray(k, np.float64),
            calls=call_mask.sum(1),
            steps=steps,
            call_mask=call_mask,
            call_progress=progress,
            texts=texts,
            timings={"env": t_env, "planner": t_plan, "executor": t_exec},
            frames=frames,
            captions=captions if video else None,
            **rec,
        )


def evaluate(
    worker: RolloutWorker, task_ids: list[int], trials: int, seed: int = 0
) -> dict[int, dict]:
    """Greedy episodes from fixed init states 0..trials-1 of each task (LIBERO's protocol):
    per task successes, trials, mean subgoal completion and each episode's success."""
    jobs = [(t, k) for t in task_ids for k in range(trials)]
    out = {
        t: {"successes": 0, "trials": 0, "subgoal_completion": 0.0, "episodes": []}
        for t in task_ids
    }
    for first in range(0, len(jobs), worker.num_envs):
        chunk = jobs[first : first + worker.num_envs]
        r = worker.collect(
            [t for t, _ in chunk], [k for _, k in chunk], seed=seed, greedy=True, record=False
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
