"""Hierarchical GRPO post-training of the executor (the HiRoC paper, RL Tuning; Appendix).

One epoch is one policy update:
1. **Gather.** Every rank rolls out batches of its `num_envs` envs (G envs of a group share a task
   and a fresh training init state) with the frozen planner in the loop, computes the variant's
   advantage and keeps the groups dynamic sampling accepts. It gathers `rollout_epochs` batches,
   and more while the kept groups fall short of rollout_epochs x groups (DAPO's refill), up to
   `max_rollout_batches`; kept groups past the target are left out.
2. **Update.** `ppo_epochs` passes over the kept policy calls, each in `minibatches` PPO-clip
   steps. A token counts where its action ran (a chunk cut short by success or the step limit
   trains only what was executed), weighted per token or per trajectory (`loss_weighting`).
   Under torchrun DDP averages gradients and each rank's loss is rescaled by its share of the
   global weight, so N ranks take exactly the step one process would take on the whole batch.

A checkpoint (`OUT/checkpoint/`, the executor plus optimizer, epoch and history) is written after
every epoch, so a killed run resumes losing at most the epoch in flight. Each epoch's row logs the
trust region: the mean approx KL and clip fractions of its PPO steps.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist

from hiroc import _core
from hiroc.evaluation import fixed_state_episodes
from hiroc.models.executor import TrainedExecutor
from hiroc.models.planner import TrainedPlanner
from hiroc.rl.config import RlConfig
from hiroc.rl.credit import kept_groups, variant_advantages
from hiroc.rl.loss import ppo_clip_loss
from hiroc.rl.rollout import Rollout, RolloutWorker
from hiroc.sim.init_states import training_seed
from hiroc.tasks import normalize_suite
from hiroc.train.loop import adamw, owns_folder, rank_and_world, resume_state, save_checkpoint
from hiroc.train.trained import executor_fields
from hiroc.utils.metrics import MetricsLogger


def _all_sum(values: np.ndarray) -> np.ndarray:
    """Element-wise sum over ranks (identity in one process)."""
    if rank_and_world()[1] == 1:
        return values
    t = torch.tensor(np.asarray(values, np.float64))  # a copy: the caller's array stays local
    dist.all_reduce(t)
    return t.numpy()


def batch_groups(
    suite: str, cfg: RlConfig, task_ids: Sequence[int], epoch: int, batch: int, world: int
) -> list[tuple[int, int]]:
    """(task, init seed) of every group of one rollout batch, over all ranks: `task_ids` in turn,
    each group from a fresh init state of the "rl" stream (never an evaluation state); the state
    index runs on over batches and epochs, offset by the config's seed. Rank r takes the r-th
    block of cfg.groups."""
    total = cfg.groups * world
    first = (epoch * cfg.batch_cap + batch) * total
    out = []
    for g in range(total):
        task = task_ids[(first + g) % len(task_ids)]
        out.append((task, training_seed(suite, task, cfg.seed * 1_000_003 + first + g, "rl")))
    return out


@dataclass
class Part:
    """One gathered rollout batch, its advantages (one (N, C) array per loss term) and the
    trajectories dynamic sampling kept."""

    rollout: Rollout
    advantages: list[np.ndarray]
    keep: np.ndarray
    stats: dict[str, float]


def gather(
    worker: RolloutWorker, suite: str, cfg: RlConfig, task_ids: Sequence[int], epoch: int, seed: int
) -> tuple[list[Part], float]:
    """This rank's batches for one update (module docstring, step 1), and the seconds taken."""
    rank, world = rank_and_world()
    target = cfg.rollout_epochs * cfg.groups
    g = cfg.group_size
    parts: list[Part] = []
    kept = 0
    t0 = time.perf_counter()
    for b in range(cfg.batch_cap):
        groups = batch_groups(suite, cfg, task_ids, epoch, b, world)[
            rank * cfg.groups : (rank + 1) * cfg.groups
        ]
        tasks = [t for t, _ in groups for _ in range(g)]
        inits = [k for _, k in groups for _ in range(g)]
        r = worker.collect(tasks, init_seeds=inits, seed=seed + b)
        adv, stats = variant_advantages(r, cfg)
        keep = kept_groups(r, adv, cfg)
        room = max(0, target - kept)  # groups past the target are left out
        group_keep = keep.reshape(-1, g)[:, 0]
        over = np.flatnonzero(group_keep)[room:]
        group_keep[over] = False
        keep = np.repeat(group_keep, g)
        kept += int(group_keep.sum())
        parts.append(Part(r, adv, keep, stats))
        if b + 1 >= cfg.rollout_epochs and kept >= target:
            break
    return parts, time.perf_counter() - t0


@dataclass
class Samples:
    """The kept policy calls of an update, flattened: model inputs, sampled bins and old
    log-probs (S, tokens), one advantage array (S,) per loss term, and token weights (S, tokens)
    (0 where the action did not run)."""

    obs: dict[str, np.ndarray]
    texts: list[str]
    bins: np.ndarray
    old_logp: np.ndarray
    advantages: list[np.ndarray]
    weights: np.ndarray
    count: int  # calls kept (with none kept, one call of weight 0 stands in: see `samples`)


def samples(parts: list[Part], cfg: RlConfig, action_dim: int) -> Samples:
    """The kept calls of `parts`. A rank that kept none still takes part in every DDP step, so it
    gets its first call with weight 0."""
    obs: dict[str, list] = {"agentview": [], "eye_in_hand": [], "proprio": []}
    texts, bins, old, weights = [], [], [], []
    advantages: list[list] = [[] for _ in parts[0].advantages]
    count = int(sum((p.rollout.call_mask & p.keep[:, None]).sum() for p in parts))
    for n, p in enumerate(parts):
        r = p.rollout
        kept = r.call_mask & p.keep[:, None]
        if count == 0 and n == 0:
            kept = np.zeros_like(kept)
            kept[0, 0] = True
        i, c = np.nonzero(kept)
        for k in obs:
            obs[k].append(getattr(r, k)[i, c])
        texts += [r.texts[a][b] for a, b in zip(i, c)]
        tokens = r.bins.shape[2] * r.bins.shape[3]
        bins.append(r.bins[i, c].reshape(len(i), tokens))
        old.append(r.log_probs[i, c].reshape(len(i), tokens))
        for k, a in enumerate(p.advantages):
            advantages[k].append(a[i, c])
        w = np.repeat(r.executed[i, c], action_dim, axis=1).astype(np.float32)
        if cfg.loss_weighting == "trajectory":
            per_traj = np.repeat(r.executed, action_dim, axis=2).sum((1, 2))
            w /= np.maximum(per_traj[i], 1)[:, None]
        weights.append(w if count else np.zeros_like(w))
    w = np.concatenate(weights)
    if w.max() > 0:
        w /= w[w > 0].mean()  # mean 1 over the executed tokens: the loss keeps its scale
    return Samples(
        {k: np.concatenate(v) for k, v in obs.items()},
        texts,
        np.concatenate(bins),
        np.concatenate(old),
        [np.concatenate(a) for a in advantages],
        w,
        count,
    )


def _update(
    model: torch.nn.Module,
    ddp: torch.nn.Module,
    opt: torch.optim.Optimizer,
    executor: TrainedExecutor,
    s: Samples,
    cfg: RlConfig,
    rng: np.random.Generator,
) -> dict[str, float]:
    count = _all_sum(np.array([s.count], np.float64))[0]
    if count == 0:
        return {"update/samples": 0.0, "update/steps": 0.0}
    _, world = rank_and_world()
    device = next(model.parameters()).device
    sums: dict[str, float] = {}
    steps = 0
    for _ in range(cfg.ppo_epochs):
        chunks = np.array_split(rng.permutation(len(s.texts)), cfg.minibatches)
        local = np.array([s.weights[c].sum() for c in chunks], np.float64)
        for chunk, w_local, w_global in zip(chunks, local, _all_sum(local)):
            if w_global == 0:
                continue
            # a rank with no samples in this minibatch still joins DDP's gradient sync, with
            # one sample weighted 0
            scale = w_local * world / w_global
            sel = chunk if len(chunk) else np.zeros(1, int)
            batch = model.encode_inputs(
                {k: v[sel] for k, v in s.obs.items()}, [s.texts[k] for k in sel], executor.tokenizer
            )
            logits = ddp({k: v.to(device) for k, v in batch.items()})

            def t(x: np.ndarray, dtype=torch.float32, sel=sel) -> torch.Tensor:
                return torch.as_tensor(x[sel], dtype=dtype, device=device)

            weights = t(s.weights) * float(len(chunk) > 0)
            loss = 0.0
            for a in s.advantages:
                term, metrics = ppo_clip_loss(
                    logits,
                    t(s.bins, torch.int64),
                    t(s.old_logp),
                    t(a),
                    weights,
                    temperature=cfg.temperature,
                    clip_low=cfg.clip_low,
                    clip_high=cfg.clip_high,
                )
                loss = loss + term
            opt.zero_grad(set_to_none=True)
            (loss * scale).backward()
            grad_norm = torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
            opt.step()
            steps += 1
            for k, v in metrics.items():
                sums[f"loss/{k}"] = sums.get(f"loss/{k}", 0.0) + v
            sums["loss/pg"] = sums.get("loss/pg", 0.0) + float(loss.detach())
            sums["loss/grad_norm"] = sums.get("loss/grad_norm", 0.0) + float(grad_norm)
    out = {k: v / max(1, steps) for k, v in sums.items() if k != "loss/num_tokens"}
    out["update/samples"] = float(count)
    out["update/steps"] = float(steps)
    return out


@owns_folder("out_dir")
def train_rl(
    suite: str,
    executor: TrainedExecutor,
    planner: TrainedPlanner | None,
    cfg: RlConfig,
    task_ids: Sequence[int],
    out_dir: str | os.PathLike,
    progress: Callable[[int, dict], None] | None = None,
    device: str = "cpu",
) -> list[dict]:
    """Runs (or resumes) cfg.epochs epochs of the variant on `task_ids` of `suite` (groups from
    fresh training init states, evaluations on the fixed ones); returns the per-epoch metrics. The
    executor's model is trained in place; the planner is frozen. A checkpoint made with other
    settings (but epochs) is refused; `out_dir` is locked meanwhile."""
    suite = normalize_suite(suite)
    rank, world = rank_and_world()
    out = Path(out_dir)
    if cfg.uses_planner and planner is None:
        raise ValueError(f"variant {cfg.variant!r} needs a planner")
    if executor.conditioning != cfg.executor_conditioning:
        raise ValueError(
            f"variant {cfg.variant!r} starts from the {cfg.executor_conditioning}-conditioned "
            f"executor; this one was trained on {executor.conditioning} text"
        )
    model = executor.model.to(device)
    opt = adamw(model, cfg.lr, cfg.weight_decay)
    history: list[dict] = []
    start = 0
    task_ids = [int(t) for t in task_ids]
    if not task_ids or any(not 0 <= t < _core.TASKS_PER_SUITE for t in task_ids):
        raise ValueError(f"task_ids must be ids in 0..{_core.TASKS_PER_SUITE - 1}, got {task_ids}")
    extra = {**executor_fields(executor), "variant": cfg.variant, "suite": suite,
             "task_ids": task_ids}  # fmt: skip
    # a resumed run may ask for more epochs: the ones done are those an uninterrupted run does
    settings = {"config": asdict(cfg), **extra}
    if (state := resume_state(out, settings, ignore=("config.epochs",))) is not None:
        model.load_state_dict(state["model"])
        opt.load_state_dict(state["optimizer"])
        start, history = int(state["step"]), list(state["history"])
    ddp = model
    if world > 1:
        ddp = torch.nn.parallel.DistributedDataParallel(model)
    worker = RolloutWorker(suite, executor, planner if cfg.uses_planner else None, cfg)
    logger = MetricsLogger(out, history, enabled=rank == 0)
    env_steps = int(history[-1]["env_steps"]) if history else 0
    g = cfg.group_size
    for epoch in range(start, cfg.epochs):
        if cfg.env_step_budget is not None and env_steps >= cfg.env_step_budget:
            break
        model.eval()
        seed = int(np.random.default_rng([cfg.seed, epoch, rank]).integers(2**62))
        parts, t_roll = gather(worker, suite, cfg, task_ids, epoch, seed)
        model.train()
        t1 = time.perf_counter()
        upd = _update(
            model, ddp, opt, executor, samples(parts, cfg, model.config.action_dim), cfg,
            np.random.default_rng([cfg.seed, epoch, rank]),
        )  # fmt: skip
        t_upd = time.perf_counter() - t1
        rs = [p.rollout for p in parts]
        totals = _all_sum(
            np.array(
                [
                    sum(r.num_trajectories for r in rs),
                    sum(r.success.sum() for r in rs),
                    sum(r.subgoal_score.sum() for r in rs),
                    sum(r.env_steps for r in rs),
                    sum(p.keep.sum() for p in parts) / g,
                    sum(r.calls.sum() for r in rs),
                    len(parts),
                ],
                np.float64,
            )
        )
        env_steps += int(totals[3])
        timings = {k: sum(r.timings[k] for r in rs) for k in rs[0].timings}
        row = {
            "epoch": epoch,
            "env_steps": env_steps,
            "rollout/success": totals[1] / totals[0],
            "rollout/subgoal_completion": totals[2] / totals[0],
            "rollout/episode_steps": totals[3] / totals[0],
            "rollout/policy_calls": totals[5] / totals[0],
            "rollout/batches": totals[6],
            "rollout/groups_kept": totals[4],
            **{k: float(np.mean([p.stats[k] for p in parts])) for k in parts[0].stats},
            **upd,
            "time/rollout": t_roll,
            "time/update": t_upd,
            **{f"time/{k}": v for k, v in timings.items()},
            "perf/env_steps_per_s": sum(r.env_steps for r in rs) / max(t_roll, 1e-9),
        }
        if cfg.eval_every and ((epoch + 1) % cfg.eval_every == 0 or epoch + 1 == cfg.epochs):
            model.eval()
            if rank == 0:
                res = fixed_state_episodes(worker, task_ids, cfg.eval_trials, seed=cfg.seed)
                trials = sum(v["trials"] for v in res.values())
                row["eval/success"] = sum(v["successes"] for v in res.values()) / trials
                row["eval/subgoal_completion"] = (
                    sum(v["subgoal_completion"] * v["trials"] for v in res.values()) / trials
                )
            if world > 1:
                dist.barrier()
        row = {k: v if isinstance(v, int) else float(v) for k, v in row.items()}
        history.append(row)
        if rank == 0:
            save_checkpoint(out, model, opt, epoch + 1, [], cfg, {**extra, "history": history})
        logger.log(row)
        if world > 1:
            dist.barrier()
        if progress:
            progress(epoch, row)
    logger.close()
    model.eval()
    return history
