"""SFT throughput: training samples/s of the executor, the whole step (batch from the dataset,
augmentation, forward, backward, AdamW, the moving average), against the reference measured in the
same run: the previous executor design and data path (benchmarks/reference_executor.py) at the
`small` size. Also the planner's training samples/s at each preset's size.

    python benchmarks/sft.py                  # tiny and small at 64 px
    python benchmarks/sft.py --quick          # a smoke run (32 px, few steps)
    python benchmarks/sft.py --json docs/results/benchmarks/sft.json  # the record

The demos are made once in a temporary folder (one Object task, 64 px) unless --data gives a
`hiroc data generate` folder.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import results
import torch
from reference_executor import ReferenceExecutor, reference_batch

from hiroc.config import load_preset
from hiroc.data import ExecutorDataset, generate, task_path
from hiroc.models.executor import ExecutorModel
from hiroc.models.planner import PlannerModel, encode_batch
from hiroc.models.prompts import planner_prompt
from hiroc.models.text import TextTokenizer
from hiroc.tasks import list_tasks
from hiroc.tokenizer import ActionTokenizer
from hiroc.train.executor_sft import BatchMaker
from hiroc.train.loop import adamw, update_ema
from hiroc.utils.machine import describe

REFERENCE = "previous executor, small size"
PROMPT = planner_prompt(list_tasks("object")[0].language, "approach the alphabet soup")


def interleaved(steps_of: dict, steps: int, rounds: int) -> dict[str, float]:
    """Median samples/s of each (step, batch size) over `rounds` rounds that time them in turn,
    `steps` calls each, so that a slow spell of a shared machine falls on all of them alike
    (two warm-up calls each first)."""
    for step, _ in steps_of.values():
        step(0), step(0)
    got: dict[str, list[float]] = {name: [] for name in steps_of}
    k = 1
    for _ in range(rounds):
        for name, (step, batch_size) in steps_of.items():
            t0 = time.perf_counter()
            for _ in range(steps):
                step(k)
                k += 1
            got[name].append(steps * batch_size / (time.perf_counter() - t0))
    return {name: statistics.median(v) for name, v in got.items()}


def executor_step(dataset, tok, action_tok, sft):
    """The current SFT step, as `train_executor` takes it."""
    torch.manual_seed(0)
    model = ExecutorModel(sft.model, tok.vocab_size).train()
    opt = adamw(model, sft.lr, sft.weight_decay)
    ema = {k: v.detach().clone() for k, v in model.state_dict().items()}
    make = BatchMaker(dataset, model, tok, action_tok, sft)

    def step(k: int) -> None:
        loss = model.loss(make(np.random.default_rng(k)), label_sigma=sft.augment.label_sigma)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), sft.grad_clip)
        opt.step()
        update_ema(ema, model, sft.ema or 0.999, k)

    return step


def reference_step(dataset, tok, action_tok, batch_size: int):
    torch.manual_seed(0)
    model = ReferenceExecutor(tok.vocab_size).train()
    opt = torch.optim.AdamW(model.parameters(), 5e-4)

    def step(k: int) -> None:
        idx = np.random.default_rng(k).choice(len(dataset), batch_size, replace=False)
        loss = model.loss(reference_batch(dataset, idx, tok, action_tok))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    return step


def planner_step(tok, sft, size: int):
    torch.manual_seed(0)
    model = PlannerModel(sft.model, tok.vocab_size).train()
    opt = adamw(model, sft.lr, sft.weight_decay)  # the planner's SFT takes `fit`'s optimizer
    rng = np.random.default_rng(0)
    b = sft.batch_size
    images = rng.integers(0, 255, (b, 2, size, size, 3), dtype=np.uint8)
    batch = encode_batch(images, [PROMPT] * b, ["lift the alphabet soup"] * b, tok, sft.model)

    def step(k: int) -> None:
        loss = model.loss(batch)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), sft.grad_clip)
        opt.step()

    return step


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="32 px, 3 steps, one round: a smoke run")
    p.add_argument("--steps", type=int, default=15, help="timed steps per model and round")
    p.add_argument(
        "--rounds", type=int, default=3,
        help="rounds that time every model in turn; each rate is the median over them",
    )  # fmt: skip
    p.add_argument("--data", help="a `hiroc data generate` folder with object task 1")
    p.add_argument("--json", metavar="PATH", help="also write the record here (results.py)")
    args = p.parse_args()
    size, steps, rounds = (32, 3, 1) if args.quick else (64, args.steps, args.rounds)
    tok = TextTokenizer.train()
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(args.data or tmp)
        if not args.data:
            generate("object", 2 if args.quick else 10, data, task_ids=[1], camera_size=size)
        path = task_path(data, "object", 1)
        dataset = ExecutorDataset([path], "subgoal")
        action_tok = ActionTokenizer.load(path.parent / "action_stats.json")
        host = f"{describe(f'torch {torch.__version__}')}, {torch.get_num_threads()} threads"
        print(f"machine: {host}\n{len(dataset)} samples at {dataset.image_size} px\n")
        small = load_preset("small", "executor")
        executors = {REFERENCE: (reference_step(dataset, tok, action_tok, small.batch_size),
                                 small.batch_size)}  # fmt: skip
        for preset in ("tiny", "small"):
            sft = load_preset(preset, "executor")
            executors[preset] = (executor_step(dataset, tok, action_tok, sft), sft.batch_size)
        got = interleaved(executors, steps, rounds)
        ref = got.pop(REFERENCE)
        rows = [["executor", REFERENCE, str(small.batch_size), f"{ref:.0f}", "-"]]
        ratios = []
        for preset, r in got.items():
            batch = str(executors[preset][1])
            rows.append(["executor", preset, batch, f"{r:.0f}", f"{r / ref:.2f}x"])
            target = ">= 2x" if preset == "small" else None
            ratios.append(
                results.ratio(
                    f"executor {preset} {size} px, train", r / ref, REFERENCE, target,
                    r / ref >= 2 if target else None,
                )
            )  # fmt: skip
        planners = {}
        for preset in ("tiny", "small"):
            sft = load_preset(preset, "planner")
            planners[preset] = (planner_step(tok, sft, size), sft.batch_size)
        for preset, r in interleaved(planners, steps, rounds).items():
            rows.append(["planner", preset, str(planners[preset][1]), f"{r:.0f}", "-"])
    columns = ["model", "preset", "batch", "train samples/s", "vs reference"]
    print(" | ".join(columns))
    for row in rows:
        print(" | ".join(row))
    if args.json:
        results.write(
            args.json,
            "sft",
            title="SFT throughput (`benchmarks/sft.py`)",
            about="Training samples/s of the executor's whole SFT step (batch from the dataset, "
            "augmentation, forward, backward, AdamW, moving average) against the previous "
            "executor design and data path at the `small` size, measured in the same run (each "
            "rate the median of rounds that time the models in turn); the planner's training "
            "samples/s beside.",
            machine=host,
            quick=args.quick,
            columns=columns,
            rows=rows,
            ratios=ratios,
            references={REFERENCE: {"value": ref, "unit": "samples/s"}},
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
