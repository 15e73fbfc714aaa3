"""The planner's on-policy refinement (DAgger, `hiroc.train.planner_dagger`) measured on a finished
run's SFT checkpoints: the run's subgoal executor with its SFT planner, with the refined planner
(one per seed) and with the oracle subgoal, greedy on the same (task, fixed init state) episodes,
with Wilson 95% intervals and the exact McNemar test of each refined planner against the SFT one.
Writes docs/results/NAME.md and NAME.json.

    python experiments/planner_dagger.py --run runs/goal --name dagger_goal_tiny \\
        --rounds 3 --episodes 64 --steps 300 --seeds 0 1

The settings are those the run recorded in run.json (the executor, the planner's SFT, the rl
section's episode settings), so a run made before a preset changed is measured as it was made.
Seed k fine-tunes with seed k; the rollouts start from the training init states of the
"planner" stream, never the evaluation states. Each refinement lives in RUN/dagger/NAME/s<seed>/
and each evaluation is cached beside it, so a killed command resumes.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import torch

from hiroc.utils.io import read_json
from hiroc.utils.machine import describe

ROOT = Path(__file__).resolve().parent.parent


def recorded(run_dir: Path) -> tuple[dict, object, object]:
    """The run's recorded state, its planner SFT settings and its rl settings."""
    from hiroc.models.planner import PlannerConfig
    from hiroc.rl.config import RlConfig
    from hiroc.train.planner_sft import PlannerSftConfig

    state = read_json(run_dir / "run.json")
    config = state["config"]
    planner = dict(config["planner"])
    planner_cfg = PlannerSftConfig(**{**planner, "model": PlannerConfig(**planner["model"])})
    return state, planner_cfg, RlConfig(**config["rl"])


def cached(path: Path, make) -> dict:
    if not path.exists():
        t0 = time.perf_counter()
        res = {**make(), "seconds": time.perf_counter() - t0}
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(res))
    return json.loads(path.read_text())


def cell(res: dict, task: int) -> str:
    return next(f"{x['successes']}/{x['trials']}" for x in res["tasks"] if x["task_id"] == task)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--run", required=True, help="a hiroc run folder, finished up to 'executor'")
    p.add_argument("--name", required=True, help="results name: NAME.{md,json}")
    p.add_argument("--rounds", type=int, default=2, help="DAgger rounds")
    p.add_argument("--episodes", type=int, default=64, help="rollouts per round, over the tasks")
    p.add_argument("--steps", type=int, default=300, help="fine-tuning steps per round")
    p.add_argument("--seeds", nargs="+", type=int, default=[0], help="fine-tuning seeds")
    p.add_argument("--tasks", nargs="+", type=int, help="task ids (default: the run's)")
    p.add_argument("--trials", type=int, default=50, help="fixed init states per task")
    p.add_argument("--results", default=str(ROOT / "docs" / "results"), help="results folder")
    p.add_argument("--notes", help="a markdown file put under the tables (the reading of them)")
    args = p.parse_args()

    from hiroc.data import load_demo_set, planner_samples, task_path
    from hiroc.evaluation import episode_outcomes, evaluate_policy
    from hiroc.rl.rollout import ORACLE
    from hiroc.train.planner_dagger import DaggerSettings, refine_planner
    from hiroc.train.trained import load_executor, load_planner
    from hiroc.utils.stats import mcnemar, rate_with_interval

    run = Path(args.run)
    state, planner_cfg, rl = recorded(run)
    suite = state["suite"]
    tasks = args.tasks or state["config"]["run"]["task_ids"]
    cfg = dataclasses.replace(rl, group_size=1)
    dagger = DaggerSettings(args.rounds, args.episodes, args.steps)
    work = run / "dagger" / args.name
    executor = load_executor(run / "executor")
    sft_planner = load_planner(run / "planner")
    files = [f for t in tasks if (f := task_path(run / "data", suite, t)).exists()]
    demos = [s for t in load_demo_set(files) for s in planner_samples(t, rl.replan_every)]

    def evaluate(planner) -> dict:
        return evaluate_policy(suite, executor, planner, cfg, tasks, args.trials)

    sft = cached(work / "eval_sft.json", lambda: evaluate(sft_planner))
    oracle = cached(work / "eval_oracle.json", lambda: evaluate(ORACLE))
    refined = {}
    for seed in args.seeds:
        folder = work / f"s{seed}"
        t0 = time.perf_counter()
        planner = refine_planner(
            suite, executor, sft_planner, demos, dataclasses.replace(planner_cfg, seed=seed),
            cfg, tasks, dagger, folder, log=lambda m, s=seed: print(f"[s{s}] {m}", flush=True),
        )  # fmt: skip
        timing = folder / "dagger_seconds.json"
        if not timing.exists():  # the first invocation's time, not a resume's
            timing.write_text(json.dumps({"seconds": time.perf_counter() - t0}))
        res = cached(folder / "eval.json", lambda planner=planner: evaluate(planner))
        refined[seed] = {
            "eval": res,
            "rounds": read_json(folder / "rounds.json"),
            "dagger_seconds": json.loads(timing.read_text())["seconds"],
            "mcnemar": mcnemar(episode_outcomes(res), episode_outcomes(sft)),
        }
        print(f"seed {seed}: {100 * res['average']:.1f}% (SFT planner "
              f"{100 * sft['average']:.1f}%)", flush=True)  # fmt: skip

    n = len(episode_outcomes(sft))

    def rate(res: dict) -> str:
        return rate_with_interval(sum(episode_outcomes(res)), n)

    rows = [
        "| planner in the loop | greedy success | only this / only SFT planner | McNemar p "
        "| closed-loop accuracy per round | DAgger min |",
        "|---|---:|---:|---:|---:|---:|",
        f"| SFT planner | {rate(sft)} | - | - | - | - |",
    ]
    for seed, r in refined.items():
        test = r["mcnemar"]
        accuracy = " -> ".join(f"{100 * x['closed_loop_accuracy']:.0f}%" for x in r["rounds"])
        rows.append(
            f"| refined, seed {seed} | {rate(r['eval'])} | "
            f"{test['only_a']} / {test['only_b']} | {test['p_value']:.2g} | {accuracy} | "
            f"{r['dagger_seconds'] / 60:.0f} |"
        )
    rows.append(f"| oracle subgoal (the tracker's) | {rate(oracle)} | - | - | - | - |")
    per_task = ["| task | SFT planner | " + " | ".join(f"seed {s}" for s in refined)
                + " | oracle |", "|---|---:|" + "---:|" * len(refined) + "---:|"]  # fmt: skip
    for t in tasks:
        per_task.append(
            f"| {t} | {cell(sft, t)} | "
            + " | ".join(cell(r["eval"], t) for r in refined.values())
            + f" | {cell(oracle, t)} |"
        )
    command = (
        f"python experiments/planner_dagger.py --run RUN --name {args.name} --rounds "
        f"{args.rounds} --episodes {args.episodes} --steps {args.steps} --seeds "
        + " ".join(map(str, args.seeds))
        + (f" --notes {args.notes}" if args.notes else "")
    )
    lines = [
        f"# {args.name}",
        "",
        f"The planner refined on the system's own rollouts (DAgger) against its SFT version, on "
        f"{suite} tasks {tasks}: the run's subgoal executor with each planner in the loop, greedy, "
        f"{args.trials} fixed init states per task (LIBERO's 10 no-op steps on top of the step "
        "limit), Wilson 95% intervals, exact McNemar against the SFT planner on the same "
        f"episodes. Each round: {args.episodes} greedy rollouts from training init states (the "
        f"planner stream, never the evaluation states), every planner query labelled with the "
        f"tracker's subgoal, then {args.steps} fine-tuning steps on the demos' samples and every "
        "round's. Closed-loop accuracy: the round's queries the planner got right.",
        "",
        f"    {command}",
        "",
        f"Run: preset `{state['preset']}` as recorded in its run.json; machine: "
        f"{describe(f'torch {torch.__version__}')}.",
        "",
        *rows,
        "",
        *per_task,
        "",
        *([Path(args.notes).read_text().rstrip("\n"), ""] if args.notes else []),
    ]
    results = Path(args.results)
    results.mkdir(parents=True, exist_ok=True)
    (results / f"{args.name}.md").write_text("\n".join(lines))
    summary = {"sft": sft, "oracle": oracle, "refined": refined, "command": command}
    (results / f"{args.name}.json").write_text(json.dumps(summary, indent=1))
    print("\n".join(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
