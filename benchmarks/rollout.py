"""Rollout benchmark: env steps/s of planner-in-the-loop rollouts with the built-in executor, and
where the time goes (env physics + rendering, planner, executor, the rest).

    python benchmarks/rollout.py                    # 64 envs, the small preset (64 px)
    python benchmarks/rollout.py --preset paper     # the largest built-in models (128 px)
    python benchmarks/rollout.py --quick            # 8 envs, 32 px, a smoke run
    python benchmarks/rollout.py --json docs/results/benchmarks/rollout_small.json  # the record
    python benchmarks/rollout.py --overlap          # could physics overlap the models? (below)

The models have random weights (speed does not depend on them), sized by the preset; the camera
size and the planner's replan interval are the preset's too, as `hiroc run` would use them. The
reference, measured in the same run, is the bare env pool stepping the same envs with random
actions and rendering where a rollout does (one step in eight); its steps/s over the rollout's
is the price of the models in the loop. Target: the env and renderer take at most a third of
rollout time.

`--overlap` asks whether EnvPool-style async send/recv would pay: the pool split in two halves,
one half stepping its chunk on a thread (the pool releases the GIL) while the planner and the
executor run on the other half, against the same policy calls and steps done one after the
other on the whole pool. A ratio near 1 means the models and the physics already share the
cores, and an async pool would not shorten rollouts on this machine.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import results
import torch

from hiroc.config import load_preset
from hiroc.data.planner_data import CHUNK
from hiroc.envs.pool import EnvPool
from hiroc.models.executor import ExecutorModel, TrainedExecutor
from hiroc.models.planner import PlannerModel, TrainedPlanner
from hiroc.models.text import TextTokenizer
from hiroc.rl.config import RlConfig
from hiroc.rl.rollout import RolloutWorker
from hiroc.tokenizer import ActionTokenizer
from hiroc.utils.machine import describe


def build(preset: str, size: int) -> tuple[TrainedExecutor, TrainedPlanner]:
    tok = TextTokenizer.train()
    torch.manual_seed(0)
    ex_cfg = load_preset(preset, "executor").model
    pl_cfg = load_preset(preset, "planner").model
    actions = np.random.default_rng(0).uniform(-1, 1, (1000, 7)).astype(np.float32)
    executor = TrainedExecutor(
        ExecutorModel(ex_cfg, tok.vocab_size).eval(),
        tok,
        ActionTokenizer.from_actions(actions),
        "subgoal",
        size,
    )
    return executor, TrainedPlanner(PlannerModel(pl_cfg, tok.vocab_size).eval(), tok, size)


def bare_pool(suite: str, n: int, size: int, steps: int) -> float:
    """Steps/s of the same pool stepping random actions, both cameras rendered on the last step
    of every 8-action chunk as in a rollout."""
    pool = EnvPool(suite, [0] * n, camera_size=size)
    pool.reset(seed=0)
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, n, 7))
    t0 = time.perf_counter()
    for k, a in enumerate(actions):
        pool.step(a, render=k % CHUNK == CHUNK - 1)
    return steps * n / (time.perf_counter() - t0)


def overlap(
    suite: str, n: int, size: int, calls: int, replan_every: int, executor, planner
) -> tuple[float, float]:
    """Seconds of `calls` policy calls (the planner every `replan_every` calls, the executor at
    each, then 8 env steps) on n envs: done one after the other on one pool, and pipelined over
    two pools of n / 2 (physics of one half while the models run on the other). Same envs,
    actions and renders in both."""
    import threading

    from hiroc.models.prompts import PLANNER_CAMERAS, planner_prompt

    said: dict[int, list[str]] = {}  # each pool's current subgoals

    def policy(obs: dict, pool: EnvPool, call: int) -> np.ndarray:
        if call % replan_every == 0:
            views = torch.as_tensor(np.stack([obs[f"{c}_image"] for c in PLANNER_CAMERAS], 1))
            prompts = [planner_prompt(s, None) for s in pool.instructions]
            said[id(pool)] = planner.model.generate(views, prompts, planner.tokenizer)
        texts = said[id(pool)]
        inputs = {"agentview": obs["agentview_image"], "eye_in_hand": obs["eye_in_hand_image"],
                  "proprio": obs["proprio"]}  # fmt: skip
        out = executor.model.predict_action_chunk(
            inputs, texts, executor.tokenizer, executor.action_tokenizer, greedy=True
        )
        return out["actions"]

    def run_chunk(pool: EnvPool, chunk: np.ndarray, box: list) -> None:
        for k in range(CHUNK):
            obs, *_ = pool.step(chunk[:, k], render=k == CHUNK - 1)
        box[0] = obs

    def fresh(m: int) -> tuple[EnvPool, dict]:
        pool = EnvPool(suite, [0] * m, camera_size=size, autoreset="disabled")
        obs, _ = pool.reset(seed=list(range(m)))
        return pool, obs

    with torch.inference_mode():
        pool, obs = fresh(n)
        policy(obs, pool, 0)  # warm-up
        t0 = time.perf_counter()
        for call in range(calls):
            box = [None]
            run_chunk(pool, policy(obs, pool, call), box)
            obs = box[0]
        serial = time.perf_counter() - t0
        (a, obs_a), (b, obs_b) = fresh(n // 2), fresh(n // 2)
        t0 = time.perf_counter()
        act_a = policy(obs_a, a, 0)
        for call in range(calls):
            box_a = [None]
            worker = threading.Thread(target=run_chunk, args=(a, act_a, box_a))
            worker.start()
            act_b = policy(obs_b, b, call)  # the models on B while A steps
            worker.join()
            box_b = [None]
            worker = threading.Thread(target=run_chunk, args=(b, act_b, box_b))
            worker.start()
            obs_a = box_a[0]
            act_a = policy(obs_a, a, call + 1)  # ... and on A while B steps
            worker.join()
            obs_b = box_b[0]
        pipelined = time.perf_counter() - t0
    return serial, pipelined


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--preset", default="small", help="model sizes (default small)")
    p.add_argument("--suite", default="spatial")
    p.add_argument("--num-envs", type=int, default=64)
    p.add_argument("--size", type=int, help="camera side (default: the preset's camera_size)")
    p.add_argument("--max-steps", type=int, default=120, help="env steps per episode")
    p.add_argument("--quick", action="store_true", help="8 envs, 32 px, 40 steps")
    p.add_argument("--json", help="also write the record here (results.py)")
    p.add_argument("--overlap", action="store_true", help="measure the async-pool question only")
    args = p.parse_args()
    if args.quick:
        args.num_envs, args.size, args.max_steps = 8, 32, 40
    if args.size is None:
        args.size = load_preset(args.preset, "run").camera_size
    executor, planner = build(args.preset, args.size)
    if args.overlap:
        calls = max(2, args.max_steps // CHUNK)
        every = load_preset(args.preset, "rl").replan_every
        serial, pipelined = overlap(
            args.suite, args.num_envs, args.size, calls, every, executor, planner
        )
        print(f"machine: {describe(f'torch {torch.__version__}')}")
        print(f"{calls} policy calls x {args.num_envs} envs, {args.size} px, {args.preset} models, "
              f"planner every {every} calls")  # fmt: skip
        print(f"one after the other, one pool:        {serial:7.2f} s")
        print(f"pipelined, two half pools (threads):  {pipelined:7.2f} s")
        print(f"speed-up of overlapping: {serial / pipelined:.2f}x")
        if args.json:
            reference = "the same calls one after the other"
            results.write(
                args.json,
                "rollout_overlap",
                title="Overlapping physics and models (`benchmarks/rollout.py --overlap`)",
                about="Whether an async env pool (send / recv on half the envs) would pay: the "
                "pool split in two halves, one stepping its 8-action chunk on a thread while the "
                "planner and executor run on the other, against the same policy calls and steps "
                "one after the other on the whole pool; random-weight models of the preset's "
                "sizes. A ratio near 1 or below: the models and the physics already fill the "
                "cores, and the pool stays synchronous.",
                machine=describe(f"torch {torch.__version__}"),
                quick=args.quick,
                columns=["models", "planner every", "envs x calls", "one after the other (s)",
                         "pipelined (s)", "speed-up"],
                rows=[[f"`{args.preset}` preset sizes, {args.size} px", f"{every} calls",
                       f"{args.num_envs} x {calls}", f"{serial:.2f}", f"{pipelined:.2f}",
                       f"{serial / pipelined:.2f}x"]],
                ratios=[results.ratio("speed-up of overlapping", serial / pipelined, reference)],
                references={reference: {"value": serial, "unit": "s"}},
                preset=args.preset, num_envs=args.num_envs, camera_size=args.size, calls=calls,
                replan_every=every,
                serial_seconds=serial, pipelined_seconds=pipelined,
            )  # fmt: skip
        return 0
    cfg = RlConfig(
        num_envs=args.num_envs,
        group_size=args.num_envs,
        max_steps=args.max_steps,
        replan_every=load_preset(args.preset, "rl").replan_every,
    )
    worker = RolloutWorker(args.suite, executor, planner, cfg)
    worker.collect([0] * args.num_envs, [0] * args.num_envs, seed=0)  # warm-up
    t0 = time.perf_counter()
    r = worker.collect([0] * args.num_envs, [k % 50 for k in range(args.num_envs)], seed=1)
    total = time.perf_counter() - t0
    rate = r.env_steps / total
    ref = bare_pool(args.suite, args.num_envs, args.size, max(2 * CHUNK, args.max_steps // 4))

    host = describe(f"torch {torch.__version__}")
    print(f"machine: {host}")
    print(
        f"rollout: {args.num_envs} envs x {args.max_steps} steps, {args.size}px, "
        f"{args.preset} preset models (random weights), planner every {cfg.replan_every} calls"
    )
    print(f"\n{'part':<34} {'seconds':>9} {'share':>7}")
    print("-" * 52)
    parts = dict(r.timings)
    parts["other (Python, recording)"] = total - sum(parts.values())
    names = {"env": "env: physics + rendering", "planner": "planner", "executor": "executor"}
    for key, sec in parts.items():
        print(f"{names.get(key, key):<34} {sec:>9.2f} {100 * sec / total:>6.1f}%")
    print(f"{'total':<34} {total:>9.2f} {100.0:>6.1f}%")
    print(f"\n{'throughput':<34} {'steps/s':>9} {'ratio':>7}")
    print("-" * 52)
    print(f"{'rollout (models in the loop)':<34} {rate:>9.0f} {rate / ref:>6.2f}x")
    print(f"{'reference: bare env pool':<34} {ref:>9.0f} {1.0:>6.2f}x")
    share = r.timings["env"] / total
    verdict = "met" if share <= 1 / 3 else "NOT met"
    print(f"\nenv + render share {100 * share:.0f}% of rollout time (target <= 33%: {verdict})")
    if args.json:
        shares = {key: sec / total for key, sec in r.timings.items()}
        pct = {key: f"{100 * shares[key]:.0f}%" if key in shares else "-" for key in names}
        reference = "bare env pool, same envs and renders"
        results.write(
            args.json,
            "rollout",
            title="Rollouts (`benchmarks/rollout.py`)",
            about=f"Planner-in-the-loop rollouts of {args.num_envs} envs x {args.max_steps} steps "
            "with random-weight models of a preset's sizes, the camera size and replan interval "
            "the preset's; where the time goes; the reference is the bare env pool stepping the "
            "same envs with random actions, rendering where a rollout does (one step in eight). "
            "Target: the env and renderer take at most a third of the rollout time.",
            machine=host,
            quick=args.quick,
            columns=[
                "models in the loop",
                "camera, replan",
                "rollout steps/s",
                "env + render share (target <= 33%)",
                "planner share",
                "executor share",
            ],
            rows=[
                [
                    f"`{args.preset}` preset sizes",
                    f"{args.size} px, every {cfg.replan_every} calls",
                    f"{rate:.0f}",
                    pct["env"],
                    pct["planner"],
                    pct["executor"],
                ]
            ],
            ratios=[results.ratio("rollout steps/s over the bare pool's", rate / ref, reference)],
            references={reference: {"value": ref, "unit": "steps/s"}},
            preset=args.preset,
            num_envs=args.num_envs,
            camera_size=args.size,
            max_steps=args.max_steps,
            replan_every=cfg.replan_every,
            rollout_steps_per_s=rate,
            shares=shares,
            env_share_met=share <= 1 / 3,
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
