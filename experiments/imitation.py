"""How well the SFT'd executors imitate, per suite: the hiroc system before RL (the subgoal-aligned
executor with the built-in planner in the loop) beside the same executor with the oracle subgoal
(the tracker's; the gap is the planner's cost) and the flat executor on the instruction (the start
of the no-planner baseline). Where the preset refines the planner on-policy
(run.planner_dagger_rounds), the SFT planner before it is measured too. Writes
docs/results/NAME.md and NAME.json.

    python experiments/imitation.py --suites spatial object goal long --name imitation_small
    python experiments/imitation.py --suites object --tasks 0 1 --preset tiny --name quick

Protocol (docs/method.md): demos from seeded training init states only; evaluation greedy on
LIBERO's 50 fixed init states of every task, the 10 no-op steps on top of the suite's step limit;
success with its Wilson 95% interval. Each suite's stages run in RUN_ROOT/<suite> through
`hiroc run`'s pipeline (demos, planner, executor, planner DAgger), so a killed run resumes;
`--data DIR` reuses demo files made with `hiroc data generate` instead of making them again.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
from pathlib import Path

import torch

from hiroc.utils.io import read_json
from hiroc.utils.machine import describe

ROOT = Path(__file__).resolve().parent.parent
TARGETS = {"spatial": 0.85, "object": 0.90, "goal": 0.80, "long": 0.65}
POLICIES = (  # (name, the executor's conditioning, who gives it the subgoal)
    ("hiroc", "subgoal", "planner"),  # the run's planner: refined on-policy when the preset says
    ("sft-planner", "subgoal", "sft planner"),  # before that refinement (runs that have one)
    ("oracle", "subgoal", "oracle"),
    ("flat", "instruction", None),
)


def suite_run(suite: str, args) -> dict:
    """Trains what the asked policies need (resuming) and evaluates them."""
    from hiroc.pipeline import SFT_STAGES, Run
    from hiroc.rl.rollout import ORACLE
    from hiroc.train.loop import read_trainer_json
    from hiroc.train.trained import load_planner

    out = Path(args.runs) / suite
    run = Run(out, suite, args.preset, overrides=args.set)
    if args.tasks:
        run.run = dataclasses.replace(run.run, task_ids=args.tasks)
    if args.data and not (out / "data").exists():
        out.mkdir(parents=True, exist_ok=True)
        os.symlink(Path(args.data).resolve(), out / "data")
    log = lambda msg: print(f"[{suite}] {msg}", flush=True)  # noqa: E731
    # the flat executor alone needs only the demos, not the subgoal executor and the planner
    subgoal = any(who is not None for name, _, who in POLICIES if name in args.policies)
    run.execute(log=log, until="planner_dagger" if subgoal else "demos")
    stages = run.state["stages"]
    seconds = {}
    refined = subgoal and run.planner_folder != out / "planner"
    if subgoal:
        # an SFT's training time summed over its invocations (train_seconds) where the run has it
        sft = {k: stages[k].get("train_seconds", stages[k]["seconds"]) for k in SFT_STAGES}
        seconds = {"subgoal executor SFT": sft["executor"], "planner SFT": sft["planner"]}
    if refined:
        seconds["planner DAgger"] = stages["planner_dagger"]["seconds"]
    if "flat" in args.policies:
        flat_state = out / "executor_flat" / "sft_seconds.json"
        t0 = time.perf_counter()
        run.train_executor("instruction")
        # the first invocation's time: what checkpoints made before train_seconds give
        if not flat_state.exists():
            flat_state.write_text(json.dumps({"seconds": time.perf_counter() - t0}))
        trainer = read_trainer_json(run.executor_folder("instruction")) or {}
        seconds["flat executor SFT"] = trainer.get(
            "train_seconds", json.loads(flat_state.read_text())["seconds"]
        )
    cfg = dataclasses.replace(run.rl, num_envs=args.num_envs or run.rl.num_envs, group_size=1)
    givers = {  # made only where asked: loading a planner costs seconds
        "planner": run.loop_planner,
        "sft planner": lambda: load_planner(out / "planner"),
        "oracle": lambda: ORACLE,
        None: lambda: None,
    }
    results = {}
    for name, conditioning, who in POLICIES:
        if name not in args.policies or (who == "sft planner" and not refined):
            continue
        results[name] = cached_evaluation(
            out / "eval" / f"imitation_{name}.json",
            suite,
            run.executor_folder(conditioning),
            givers[who](),
            cfg,
            run.run.task_ids,
            args.trials,
        )
        log(f"{name}: {100 * results[name]['average']:.1f}%")
    dagger = read_json(out / "planner_dagger" / "rounds.json") if refined else []
    return {"seconds": seconds, "results": results, "tasks": run.run.task_ids, "dagger": dagger}


def cached_evaluation(cache: Path, suite, executor_dir, giver, cfg, task_ids, trials) -> dict:
    """`evaluate_policy` of the executor in `executor_dir` (with its wall-clock as "seconds"),
    read from `cache` when an earlier invocation wrote it there, else run and written (whole)."""
    from hiroc.evaluation import evaluate_policy
    from hiroc.train.trained import load_executor
    from hiroc.utils.io import atomic_write_json

    if not cache.exists():
        t0 = time.perf_counter()
        res = evaluate_policy(suite, load_executor(executor_dir), giver, cfg, task_ids, trials)
        atomic_write_json(cache, {**res, "seconds": time.perf_counter() - t0})
    return read_json(cache)


def episodes(result: dict) -> list[tuple[int, int]]:
    """(task id, trials) of every task an evaluation ran: equal lists, the same episodes."""
    return [(t["task_id"], t["trials"]) for t in result["tasks"]]


def imitation_result(run_dir: Path, giver: str, wanted: list[tuple[int, int]]) -> dict | None:
    """This script's evaluation of a suite run's subgoal executor with `giver` ("planner": the
    run's planner, "oracle"), where it ran exactly the episodes `wanted` ((task id, trials) per
    task); None where it has not."""
    (name,) = [n for n, conditioning, who in POLICIES if conditioning == "subgoal" and who == giver]
    path = Path(run_dir) / "eval" / f"imitation_{name}.json"
    result = read_json(path) if path.exists() else None
    return result if result is not None and episodes(result) == wanted else None


def table(suites: dict[str, dict]) -> list[str]:
    from hiroc.utils.stats import rate_with_interval

    rows = [
        "| suite | target | hiroc (planner) | SFT planner | oracle subgoal | flat (instruction) "
        "| SFT min: subgoal / flat / planner (+ DAgger) |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for suite, s in suites.items():
        cells = []
        for name, _, _ in POLICIES:
            r = s["results"].get(name)
            if r is None:
                cells.append("-" if name == "sft-planner" else "not run")
                continue
            k = sum(t["successes"] for t in r["tasks"])
            n = sum(t["trials"] for t in r["tasks"])
            cells.append(rate_with_interval(k, n))
        sec = s["seconds"]
        minutes = " / ".join(
            f"{sec[k] / 60:.0f}" if k in sec else "-"
            for k in ("subgoal executor SFT", "flat executor SFT", "planner SFT")
        )
        if "planner DAgger" in sec:
            minutes += f" (+ {sec['planner DAgger'] / 60:.0f})"
        target = f">= {100 * TARGETS[suite]:.0f}%"
        rows.append(f"| {suite} | {target} | " + " | ".join(cells) + f" | {minutes} |")
    return rows


def task_table(suite: str, tasks: list[int], columns: list[tuple[str, dict | None]]) -> list[str]:
    """The per-task "successes/trials" table of evaluations on the same tasks: one column per
    (header, evaluation), "-" where an evaluation is missing."""
    rows = [
        f"| {suite} task | " + " | ".join(h for h, _ in columns) + " |",
        "|---:|" + "---:|" * len(columns),
    ]
    by = [{t["task_id"]: t for t in r["tasks"]} if r else {} for _, r in columns]
    for t in tasks:
        cells = [f"{b[t]['successes']}/{b[t]['trials']}" if t in b else "-" for b in by]
        rows.append(f"| {t} | " + " | ".join(cells) + " |")
    return rows


def per_task(suite: str, s: dict) -> list[str]:
    headers = {"hiroc": "hiroc", "sft-planner": "SFT planner", "oracle": "oracle", "flat": "flat"}
    columns = [(headers[name], s["results"].get(name)) for name, _, _ in POLICIES]
    return task_table(suite, s["tasks"], columns)


PAIRS = (  # (a, b, what a against b measures), on the same episodes
    ("hiroc", "sft-planner", "the planner's on-policy refinement"),
    ("oracle", "hiroc", "the planner's cost"),
    ("flat", "oracle", "the instruction against the oracle subgoal"),
    ("hiroc", "flat", "the hierarchy against the no-planner start"),
)


def paired_lines(suites: dict[str, dict]) -> list[str]:
    """Exact McNemar tests of the policies measured on the same init states."""
    from hiroc.evaluation import episode_outcomes
    from hiroc.utils.stats import mcnemar

    lines = []
    for suite, s in suites.items():
        r = s["results"]
        for a, b, what in PAIRS:
            if a in r and b in r:
                t = mcnemar(episode_outcomes(r[a]), episode_outcomes(r[b]))
                verdict = "" if t["p_value"] < 0.05 else " (within noise)"
                lines.append(
                    f"- {suite}, {a} against {b} ({what}): {t['only_a']} episodes only {a} "
                    f"solves, {t['only_b']} only {b}; exact McNemar p = {t['p_value']:.2g}"
                    f"{verdict}"
                )
    return lines + [""] if lines else []


def dagger_lines(suites: dict[str, dict]) -> list[str]:
    """The planner's closed-loop accuracy (its queries that matched the tracker) per round of
    its on-policy refinement, for the suites that had one."""
    lines = []
    for suite, s in suites.items():
        rounds = s.get("dagger") or []
        if rounds:
            steps = ", ".join(
                f"round {r['round']}: {100 * r['closed_loop_accuracy']:.1f}% of "
                f"{r['queries']} queries (rollout success {100 * r['rollout_success']:.0f}%)"
                for r in rounds
            )
            lines.append(
                f"- {suite}, the planner's closed-loop accuracy before each round: {steps}"
            )
    return lines + [""] if lines else []


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--suites", nargs="+", default=["spatial", "object", "goal", "long"])
    p.add_argument("--tasks", nargs="+", type=int, help="task ids (default: the preset's)")
    p.add_argument("--preset", default="small")
    p.add_argument(
        "--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
        help="override one setting of the preset, as `hiroc run --set` (repeatable), e.g. "
        "executor.seed=1: another draw of the same recipe",
    )  # fmt: skip
    p.add_argument("--runs", default="runs/imitation", help="RUN_ROOT: one run folder per suite")
    p.add_argument("--data", help="a `hiroc data generate` folder to reuse (one per suite run)")
    p.add_argument("--trials", type=int, default=50, help="fixed init states per task")
    p.add_argument("--num-envs", type=int, help="envs of the evaluation pool (the preset's)")
    p.add_argument("--name", default="imitation", help="results name: NAME.{md,json}")
    every = [n for n, _, _ in POLICIES]
    p.add_argument(
        "--policies", nargs="+", choices=every, default=every,
        help="which of the policies to train and evaluate (default: all)",
    )  # fmt: skip
    p.add_argument("--results", default=str(ROOT / "docs" / "results"))
    p.add_argument("--notes", help="a markdown file put under the tables (the reading of them)")
    args = p.parse_args()
    results_json = Path(args.results) / f"{args.name}.json"
    # suites measured by earlier invocations stay on the page
    suites = json.loads(results_json.read_text()) if results_json.exists() else {}
    for suite in args.suites:
        previous = suites.get(suite, {"results": {}, "seconds": {}})
        now = suite_run(suite, args)
        now["results"] = {**previous["results"], **now["results"]}
        now["seconds"] = {**previous["seconds"], **now["seconds"]}
        now["dagger"] = now["dagger"] or previous.get("dagger", [])  # a flat-only call has none
        suites[suite] = now
        results = Path(args.results)
        results.mkdir(parents=True, exist_ok=True)
        (results / f"{args.name}.json").write_text(json.dumps(suites, indent=1))
        chosen = (  # the options that change what the page holds, where given
            (f" --tasks {' '.join(map(str, args.tasks))}" if args.tasks else "")
            + "".join(f" --set {item}" for item in args.set)
            + (f" --policies {' '.join(args.policies)}" if args.policies != every else "")
        )
        lines = [
            f"# {args.name}",
            "",
            "The hiroc system before RL (subgoal-aligned executor + built-in planner), the same "
            "executor with the SFT planner before its on-policy refinement (where the preset "
            "has one) and with the oracle subgoal, and the flat executor on the instruction. "
            "Greedy, "
            f"{args.trials} fixed init states per task, LIBERO's 10 no-op steps on top of the "
            "step limit, success with its Wilson 95% interval; demos from seeded training init "
            "states only (docs/method.md).",
            "",
            f"    python experiments/imitation.py --suites {' '.join(suites)} "
            f"--preset {args.preset}{chosen} --name {args.name}"
            + (f" --notes {args.notes}" if args.notes else ""),
            "",
            f"Preset `{args.preset}`; machine: {describe(f'torch {torch.__version__}')}.",
            "",
            *table(suites),
            "",
            *paired_lines(suites),
            *dagger_lines(suites),
        ]
        for name, s in suites.items():
            lines += per_task(name, s) + [""]
        if args.notes:
            lines += [Path(args.notes).read_text().rstrip("\n"), ""]
        (results / f"{args.name}.md").write_text("\n".join(lines))
    print("\n".join(table(suites)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
