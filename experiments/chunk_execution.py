"""Closed-loop use of the action chunk: the subgoal-aligned executor of an imitation run evaluated
as the hiroc system before RL while it runs only the first N actions of each 8-action chunk
before the next call (`rl.actions_per_call`), with the run's planner and, with `--givers oracle`,
the oracle subgoal. Where the planner is asked at every call (`replan_every: 1`, as in the tiny
and small presets), a shorter step between calls also asks it more often; the oracle line has no
planner to ask. Writes docs/results/NAME.{md,json}.

    python experiments/imitation.py --suites spatial --runs runs/imitation     # the run first
    python experiments/chunk_execution.py --run runs/imitation/spatial --actions 8 4 2

The full chunk's results are imitation.py's own where it evaluated the same episodes (the same
computation: `actions_per_call` unset runs the whole chunk). Protocol (docs/method.md): greedy,
the 50 fixed init states of every task, LIBERO's 10 no-op steps on top of the step limit, success
with its Wilson 95% interval; demos from seeded training init states only.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from imitation import cached_evaluation, imitation_result, task_table
from sft_curve import GIVERS, counts, paired, run_arguments, write_page


def evaluate(args) -> dict:
    """{giver: {actions per call: result}} for the run's subgoal executor."""
    from hiroc.pipeline import Run
    from hiroc.rl.rollout import ORACLE
    from hiroc.train.trained import load_executor

    run = Run.open(args.run)
    folder = run.executor_folder("subgoal")
    if not (folder / "checkpoint").exists():
        raise SystemExit(f"{folder}: no trained executor; run experiments/imitation.py first")
    chunk = load_executor(folder).model.config.chunk
    if bad := [n for n in args.actions if not 1 <= n <= chunk]:
        raise SystemExit(f"--actions {bad}: each must be in 1..{chunk} (the executor's chunk)")
    log = lambda msg: print(f"[{run.suite}] {msg}", flush=True)  # noqa: E731
    wanted = [(t, args.trials) for t in run.run.task_ids]
    runs = {}
    for giver in args.givers:
        runs[giver] = {}
        who = run.loop_planner() if giver == "planner" else ORACLE
        for n in args.actions:
            if n == chunk and (own := imitation_result(Path(args.run), giver, wanted)):
                runs[giver][n] = own
                log(f"{n} actions per call, {giver}: imitation.py's evaluation")
                continue
            cache = Path(args.run) / "eval" / f"chunk_{giver}_{n}_{args.trials}trials.json"
            cfg = dataclasses.replace(run.rl, group_size=1, actions_per_call=n)
            runs[giver][n] = cached_evaluation(
                cache, run.suite, folder, who, cfg, run.run.task_ids, args.trials
            )
            log(f"{n} actions per call, {giver}: {100 * runs[giver][n]['average']:.1f}%")
    return {
        "suite": run.suite,
        "preset": run.preset,
        "seed": run.executor_cfg.seed,
        "tasks": run.run.task_ids,
        "chunk": chunk,
        "replan_every": run.rl.replan_every,
        "runs": {g: {str(n): r for n, r in c.items()} for g, c in runs.items()},
    }


def page(data: dict) -> list[str]:
    from hiroc.utils.stats import rate_with_interval

    givers = list(data["runs"])
    header = " | ".join(GIVERS[g] for g in givers)
    lines = [f"| actions per call | {header} |", "|---:|" + "---:|" * len(givers)]
    actions = sorted({int(n) for c in data["runs"].values() for n in c}, reverse=True)
    for n in actions:
        cells = [
            rate_with_interval(*counts(data["runs"][g][str(n)])) if str(n) in data["runs"][g]
            else "-" for g in givers
        ]  # fmt: skip
        whole = " (the whole chunk)" if n == data["chunk"] else ""
        lines.append(f"| {n}{whole} | " + " | ".join(cells) + " |")
    lines.append("")
    full = str(data["chunk"])
    for g in givers:
        for n in actions:
            if str(n) != full and full in data["runs"][g] and str(n) in data["runs"][g]:
                lines.append(
                    f"- {g}, {n} actions per call against the whole chunk: "
                    + paired(data["runs"][g][str(n)], data["runs"][g][full])
                )
    columns = [
        (f"{g} {n}", data["runs"][g][str(n)])
        for g in givers
        for n in actions
        if str(n) in data["runs"][g]
    ]
    lines += ["", *task_table(data["suite"], data["tasks"], columns)]
    return lines + [""]


def main() -> int:
    p = run_arguments(__doc__, "chunk_execution", "NAME.{md,json}")
    p.add_argument(
        "--actions", nargs="+", type=int, default=[8, 4, 2],
        help="actions of each chunk run before the next call (default: 8 4 2)",
    )  # fmt: skip
    args = p.parse_args()
    data = evaluate(args)
    results = Path(args.results)
    results.mkdir(parents=True, exist_ok=True)
    (results / f"{args.name}.json").write_text(json.dumps(data, indent=1))
    seconds = {
        f"{g} {n}": r["seconds"] for g, c in data["runs"].items() for n, r in c.items()
        if "seconds" in r
    }  # fmt: skip
    timing = ", ".join(f"{k}: {v / 60:.1f} min" for k, v in seconds.items())
    intro = (
        f"{data['suite']}, tasks {data['tasks']}: the subgoal-aligned executor (chunks of "
        f"{data['chunk']} actions) running the first N actions of each chunk before its next "
        f"call; the planner is asked every {data['replan_every']} call(s). Greedy, "
        f"{args.trials} fixed init states per task, LIBERO's 10 no-op steps on top of the step "
        "limit, success with its Wilson 95% interval; demos from seeded training init states "
        "only (docs/method.md)."
    )
    command = (
        f"python experiments/chunk_execution.py --run RUN --actions "
        f"{' '.join(map(str, args.actions))} --givers {' '.join(args.givers)}"
    )
    wall = f"evaluation wall-clock {timing or 'not recorded'}"
    seed = f"executor SFT seed {data['seed']}"
    write_page(results, args, intro, command, data["preset"], seed, wall, page(data))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
