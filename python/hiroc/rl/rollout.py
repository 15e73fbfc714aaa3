"""Planner-in-the-loop rollouts on one env pool (the HiRoC paper, Figure 1 (a) and RL Tuning).

Every env runs one episode: LIBERO's no-op steps, then policy calls until success or the suite's
step limit, which counts the steps after the no-ops (OpenVLA-OFT's `run_libero_eval.py` runs
while t < max_steps + num_steps_wait). `collect` is one loop over four named steps:

    plan     at the first call and every `replan_every` calls, the frozen planner reads each
             live env's frames and writes its subgoal (one batch)
    act      the executor samples one chunk of 8 actions for every live env (one batch)
    execute  the pool steps the live envs through the first `actions_per_call` actions
    record   what the update needs (Recorder) and, for videos, every frame (VideoRecorder)

Recorded per trajectory i (the quantities of the paper's advantage):
    R_i  success (0/1: LIBERO's sparse reward summed over the episode)
    S_i  subgoal score: the fraction of the task's subgoals the tracker saw completed (the RL
         config may count a success as 1, `credit.subgoal_scores`)
    K_i  subgoals recorded: distinct consecutive subgoals the planner issued (without a planner:
         the subgoals completed)
    L_i  length in policy calls (the unit the RL config fixes for the weights)
and per call: both frames, proprio, the conditioning text, the sampled action bins, their
log-probs at the sampling temperature, which of the chunk's actions ran, and the subgoals
completed during the call. With `plan_queries`, also every planner query: the frames and prompt
it read, what it said, and the tracker's subgoal at that moment (the planner's on-policy data,
`hiroc.train.planner_dagger`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import torch

from hiroc.envs.pool import EnvPool
from hiroc.models.executor import TrainedExecutor
from hiroc.models.planner import TrainedPlanner
from hiroc.models.prompts import PLANNER_CAMERAS, planner_prompt
from hiroc.rl.config import RlConfig

ORACLE = "oracle"  # in place of a planner: the tracker's current subgoal (an upper bound)
NOOP = np.array([0, 0, 0, 0, 0, 0, -1], np.float64)  # LIBERO's dummy action: stay, gripper open


@dataclass
class PlanQuery:
    """One planner query of a rollout: what the planner read and said, and what the tracker
    (which knows the true progress) had as the current subgoal."""

    episode: int  # the trajectory's index in the rollout
    call: int
    views: np.ndarray  # (cameras, H, W, 3) uint8, PLANNER_CAMERAS
    prompt: str
    said: str
    tracked: str  # "" once every subgoal is done


@dataclass
class Rollout:
    """N trajectories (consecutive groups share a task and init state); per-call arrays (N, C)."""

    task_ids: np.ndarray  # (N,)
    init_states: np.ndarray  # (N,) fixed init-state index, or -1 for a sampled one
    init_seeds: np.ndarray  # (N,) the sampler seed of a sampled init state, or -1
    success: np.ndarray  # (N,) bool
    subgoal_score: np.ndarray  # (N,) float: the fraction of the plan completed
    num_subgoals: np.ndarray  # (N,) K_i
    calls: np.ndarray  # (N,) L_i
    steps: np.ndarray  # (N,) env steps including the no-ops
    call_mask: np.ndarray  # (N, C) bool
    executed: np.ndarray  # (N, C, chunk) bool: the chunk's actions that ran
    call_progress: np.ndarray  # (N, C) subgoals completed during each call (+1 on success)
    texts: list[list[str]]  # (N, C) the executor's conditioning text per call
    agentview: np.ndarray | None = None  # (N, C, H, W, 3) uint8 (record=True)
    eye_in_hand: np.ndarray | None = None
    proprio: np.ndarray | None = None  # (N, C, 8)
    bins: np.ndarray | None = None  # (N, C, chunk, 7) int64 in [0, 256)
    log_probs: np.ndarray | None = None  # (N, C, chunk, 7) float32
    timings: dict[str, float] = field(default_factory=dict)  # seconds: env, planner, executor
    frames: np.ndarray | None = None  # (N, steps, H, W, 3) agentview every env step (video=True)
    captions: list[list[str]] | None = None  # the conditioning text of every frame
    plan_queries: list[PlanQuery] | None = None  # every planner query (plan_queries=True)

    @property
    def num_trajectories(self) -> int:
        return len(self.task_ids)

    @property
    def env_steps(self) -> int:
        return int(self.steps.sum())


class Recorder:
    """What the update trains on, per (trajectory, call): frames, proprio, bins, log-probs."""

    def __init__(self, n: int, calls: int, size: int, chunk: int) -> None:
        self.arrays = dict(
            agentview=np.zeros((n, calls, size, size, 3), np.uint8),
            eye_in_hand=np.zeros((n, calls, size, size, 3), np.uint8),
            proprio=np.zeros((n, calls, 8), np.float32),
            bins=np.zeros((n, calls, chunk, 7), np.int64),
            log_probs=np.zeros((n, calls, chunk, 7), np.float32),
        )

    def record(self, idx: np.ndarray, call: int, obs: dict, out: dict) -> None:
        a = self.arrays
        a["agentview"][idx, call] = obs["agentview"]
        a["eye_in_hand"][idx, call] = obs["eye_in_hand"]
        a["proprio"][idx, call] = obs["proprio"]
        a["bins"][idx, call] = out["bins"]
        a["log_probs"][idx, call] = out["log_probs"]


class VideoRecorder:
    """Every env step's agentview frame of each episode, captioned with the executor's text
    (empty during the no-ops)."""

    def __init__(self, n: int, limit: int, first: np.ndarray) -> None:
        self.frames = np.zeros((n, limit + 1, *first.shape[1:]), np.uint8)
        self.frames[:, 0] = first[:n]
        self.captions: list[list[str]] = [[""] for _ in range(n)]

    def record(self, live: np.ndarray, steps: np.ndarray, images: np.ndarray, texts) -> None:
        for i in np.flatnonzero(live):
            self.frames[i, steps[i]] = images[i]
            self.captions[i].append(texts[i])


class _Episodes:
    """The batch's running state: observation, which envs still run, and the tallies."""

    def __init__(self, n: int, num_envs: int, obs: dict, info: dict, instructions: list[str]):
        self.n, self.obs = n, obs
        self.alive = np.zeros(num_envs, bool)
        self.alive[:n] = True
        self.success = np.zeros(n, bool)
        self.steps = np.zeros(n, np.int64)
        self.done_count = np.zeros(n, np.int64)
        self.tracked = [t or "" for t in info["subgoal"][:n]]
        self.text = list(instructions)  # the executor's conditioning text
        self.issued: list[list[str]] = [[] for _ in range(n)]
        self.queries: list[PlanQuery] | None = None  # kept when collect is asked for them

    def live(self) -> np.ndarray:
        return np.flatnonzero(self.alive[: self.n])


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
        self.chunk = executor.model.config.chunk
        self.actions_per_call = cfg.actions_per_call or self.chunk
        if self.actions_per_call > self.chunk:
            raise ValueError(
                f"actions_per_call ({self.actions_per_call}) exceeds the executor's chunk "
                f"({self.chunk})"
            )
        self.num_envs = num_envs or cfg.num_envs
        self.pool = EnvPool(
            suite,
            [0] * self.num_envs,  # every collect sets its tasks before the reset
            camera_size=executor.image_size,
            autoreset="disabled",
            perturbations=perturbations,
            perturbation_seed=perturbation_seed,
            extra_steps=cfg.num_noop,
        )
        self.timings: dict[str, float] = {}

    def step_limit(self) -> int:
        """Policy steps an episode may take after its no-ops (the suite's, unless the config
        sets one)."""
        return self.cfg.max_steps or self.pool.specs[0].max_steps

    def max_calls(self) -> int:
        return max(1, math.ceil(self.step_limit() / self.actions_per_call))

    def collect(
        self,
        task_ids: Sequence[int],
        init_states: Sequence[int] | None = None,
        init_seeds: Sequence[int] | None = None,
        seed: int = 0,
        greedy: bool = False,
        record: bool = True,
        video: bool = False,
        plan_queries: bool = False,
    ) -> Rollout:
        """One episode per task, starting from fixed init state `init_states[i]` or from a
        state sampled with `init_seeds[i]` (give one of the two), at most num_envs episodes.
        Actions are sampled with a generator seeded by `seed` (greedy: the argmax bins, as
        evaluation does). `record` keeps what the update needs; `video` every env step's
        agentview frame and caption; `plan_queries` every planner query (PlanQuery)."""
        if plan_queries and self.planner is None:
            raise ValueError("plan_queries needs a planner (or ORACLE) in the loop")
        ep = self._begin(task_ids, init_states, init_seeds)
        ep.queries = [] if plan_queries else None
        calls = self.max_calls()
        self.timings = {"env": 0.0, "planner": 0.0, "executor": 0.0}
        gen = torch.Generator().manual_seed(int(seed))
        n = ep.n
        limit = self._episode_limit()
        videos = VideoRecorder(n, limit, ep.obs["agentview_image"]) if video else None
        self._noops(ep, videos)
        call_mask = np.zeros((n, calls), bool)
        executed = np.zeros((n, calls, self.chunk), bool)
        progress = np.zeros((n, calls), np.float32)
        texts = [[""] * calls for _ in range(n)]
        recorder = Recorder(n, calls, self.executor.image_size, self.chunk) if record else None
        for c in range(calls):
            idx = ep.live()
            if idx.size == 0:
                break
            if self.planner is not None and c % self.cfg.replan_every == 0:
                self._plan(ep, idx, c)
            inputs, out = self._act(ep, idx, greedy, gen)
            before = ep.done_count[idx] + ep.success[idx]
            executed[idx, c] = self._execute(ep, idx, out["actions"], videos)
            progress[idx, c] = ep.done_count[idx] + ep.success[idx] - before
            call_mask[idx, c] = True
            for i in idx:
                texts[i][c] = ep.text[i]
            if recorder is not None:
                recorder.record(idx, c, inputs, out)
        specs = self.pool.specs[:n]
        n_sub = np.array([len(s.subgoals) for s in specs], np.float64)
        k = [len(s) for s in ep.issued] if self.planner is not None else ep.done_count
        fixed = init_states is not None
        starts = np.asarray(init_states if fixed else init_seeds, np.int64)
        return Rollout(
            task_ids=np.asarray(task_ids, np.int64),
            init_states=starts if fixed else np.full(n, -1, np.int64),
            init_seeds=np.full(n, -1, np.int64) if fixed else starts,
            success=ep.success,
            subgoal_score=ep.done_count / n_sub,
            num_subgoals=np.asarray(k, np.float64),
            calls=call_mask.sum(1),
            steps=ep.steps,
            call_mask=call_mask,
            executed=executed,
            call_progress=progress,
            texts=texts,
            timings=dict(self.timings),
            frames=videos.frames if videos else None,
            captions=videos.captions if videos else None,
            plan_queries=ep.queries,
            **(recorder.arrays if recorder else {}),
        )

    # ---- the named steps ----
    def _episode_limit(self) -> int:
        return self.cfg.num_noop + self.step_limit()

    def _begin(self, task_ids, init_states, init_seeds) -> _Episodes:
        """Re-tasks and resets the pool (a short batch parks the spare envs, inactive)."""
        if (init_states is None) == (init_seeds is None):
            raise ValueError("collect takes exactly one of init_states and init_seeds")
        starts = list(init_states if init_states is not None else init_seeds)
        n = len(task_ids)
        if n != len(starts) or not 0 < n <= self.num_envs:
            raise ValueError(f"{n} tasks / {len(starts)} init states for {self.num_envs} envs")
        pad = self.num_envs - n
        self.pool.set_tasks([*task_ids, *[task_ids[0]] * pad])
        starts += [starts[0]] * pad
        if init_seeds is not None or not self.pool.fixed_init_states:
            # (with the layout perturbation a fixed index seeds a fresh init state)
            obs, info = self.pool.reset(seed=starts)
        else:
            obs, info = self.pool.reset(init_state=starts)
        return _Episodes(n, self.num_envs, obs, info, self.pool.instructions[:n])

    def _step(self, ep: _Episodes, actions: np.ndarray, render: bool, videos, captions) -> None:
        """One env step of the live envs; the cameras render only when asked (the next policy
        or planner call, or the video, looks at the images)."""
        t0 = time.perf_counter()
        new, _, term, trunc, info = self.pool.step(actions, active=ep.alive, render=render)
        ep.obs = {**ep.obs, **new}
        self.timings["env"] += time.perf_counter() - t0
        n = ep.n
        live = ep.alive[:n].copy()
        ep.steps[live] += 1
        if videos is not None:
            videos.record(live, ep.steps, ep.obs["agentview_image"], captions)
        ep.success[live & term[:n]] = True
        ep.done_count[:] = (info["subgoal_done_steps"][:n] >= 0).sum(1)
        ep.tracked[:] = [t or "" for t in info["subgoal"][:n]]
        ep.alive[:n] &= ~(term[:n] | trunc[:n]) & (ep.steps < self._episode_limit())

    def _noops(self, ep: _Episodes, videos) -> None:
        noop = np.tile(NOOP, (self.num_envs, 1))
        blank = [""] * ep.n
        for k in range(self.cfg.num_noop):
            if ep.alive.any():
                last = k == self.cfg.num_noop - 1
                self._step(ep, noop, last or videos is not None, videos, blank)

    def _plan(self, ep: _Episodes, idx: np.ndarray, call: int) -> None:
        t0 = time.perf_counter()
        # The ORACLE reads neither the prompt nor the frames: they are built for a model or a
        # recorded query only.
        needs_inputs = self.planner != ORACLE or ep.queries is not None
        prompts, views = self._planner_inputs(ep, idx) if needs_inputs else (None, None)
        if self.planner == ORACLE:
            said = [ep.tracked[i] for i in idx]
        else:
            said = self.planner.model.generate(
                torch.as_tensor(views), prompts, self.planner.tokenizer
            )
        if ep.queries is not None:
            ep.queries += [
                PlanQuery(int(i), call, views[j], prompts[j], said[j], ep.tracked[i])
                for j, i in enumerate(idx)
            ]
        for i, text in zip(idx, said):
            ep.text[i] = text
            if not ep.issued[i] or ep.issued[i][-1] != text:
                ep.issued[i].append(text)
        self.timings["planner"] += time.perf_counter() - t0

    def _planner_inputs(self, ep: _Episodes, idx: np.ndarray) -> tuple[list[str], np.ndarray]:
        """The planner's prompts (instruction, previous subgoal) and views (B, cameras, H, W, 3)
        for the envs `idx`."""
        prompts = [
            planner_prompt(self.pool.instructions[i], ep.issued[i][-1] if ep.issued[i] else None)
            for i in idx
        ]
        return prompts, np.stack([ep.obs[f"{cam}_image"][idx] for cam in PLANNER_CAMERAS], 1)

    def _act(self, ep: _Episodes, idx: np.ndarray, greedy: bool, gen) -> tuple[dict, dict]:
        t0 = time.perf_counter()
        inputs = {
            "agentview": ep.obs["agentview_image"][idx],
            "eye_in_hand": ep.obs["eye_in_hand_image"][idx],
            "proprio": ep.obs["proprio"][idx],
        }
        ex = self.executor
        out = ex.model.predict_action_chunk(
            inputs,
            [ep.text[i] for i in idx],
            ex.tokenizer,
            ex.action_tokenizer,
            temperature=self.cfg.temperature,
            greedy=greedy,
            generator=gen,
        )
        self.timings["executor"] += time.perf_counter() - t0
        return inputs, out

    def _execute(self, ep: _Episodes, idx: np.ndarray, chunk: np.ndarray, videos) -> np.ndarray:
        """Steps the envs `idx` through the first actions_per_call actions of their chunks
        (B, chunk, 7); returns (B, chunk) bool, the actions each env ran."""
        ran = np.zeros((len(idx), self.chunk), bool)
        actions = np.zeros((self.num_envs, 7))
        last = self.actions_per_call - 1
        for k in range(self.actions_per_call):
            live = ep.alive[idx]
            if not live.any():
                break
            ran[:, k] = live
            actions[idx] = chunk[:, k]
            self._step(ep, actions, k == last or videos is not None, videos, ep.text)
        return ran
