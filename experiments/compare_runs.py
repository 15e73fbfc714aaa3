"""Two imitation.py runs of one suite that differ in one thing (the expert that recorded the demos,
a preset edit), compared on the same episodes: for each giver (the run's planner, the oracle
subgoal), both runs' success with its Wilson 95% interval, the exact McNemar test of the second
against the first, and the per-task table. Reads imitation.py's cached evaluations; evaluates
nothing. Writes docs/results/NAME.{md,json}.

    python experiments/imitation.py --suites object --runs runs/before       # each run first
    python experiments/imitation.py --suites object --runs runs/after
    python experiments/compare_runs.py --runs runs/before/object runs/after/object \\
        --labels "15-step stall" "4-step blocked grasp" --givers planner oracle

Protocol (docs/method.md): greedy, the 50 fixed init states of every task, LIBERO's 10 no-op
steps on top of the step limit, success with its Wilson 95% interval; demos from seeded training
init states only.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from imitation import imitation_result, task_table
from sft_curve import GIVERS, ROOT, counts, paired, write_page


def gather(args) -> dict:
    """Both runs' evaluations for each giver, on the same episodes (SystemExit where one lacks
    it, or the runs are of different suites or tasks)."""
    from hiroc.pipeline import Run

    runs = [Run.open(path) for path in args.runs]
    if len({(r.suite, tuple(r.run.task_ids)) for r in runs}) != 1:
        raise SystemExit(f"--runs {args.runs}: not the same suite and tasks")
    wanted = [(t, args.trials) for t in runs[0].run.task_ids]
    results: dict[str, list[dict]] = {}
    for giver in args.givers:
        results[giver] = []
        for path in args.runs:
            if (res := imitation_result(Path(path), giver, wanted)) is None:
                raise SystemExit(
                    f"{path}: imitation.py has not evaluated the {giver} on {args.trials} init "
                    "states of each task; run it there first"
                )
            results[giver].append(res)
    sft = [r.state["stages"]["executor"] for r in runs]
    return {
        "suite": runs[0].suite,
        "preset": runs[0].preset,
        "tasks": runs[0].run.task_ids,
        "labels": args.labels,
        "executor_sft_seconds": [s.get("train_seconds", s["seconds"]) for s in sft],
        "results": results,
    }


def page(data: dict) -> list[str]:
    from hiroc.utils.stats import rate_with_interval

    first, second = data["labels"]
    lines = [f"| giver | {first} | {second} |", "|---|---:|---:|"]
    for giver, (a, b) in data["results"].items():
        lines.append(
            f"| {GIVERS[giver]} | {rate_with_interval(*counts(a))} | "
            f"{rate_with_interval(*counts(b))} |"
        )
    lines.append("")
    for giver, (a, b) in data["results"].items():
        lines.append(f"- {giver}, {second} against {first}: " + paired(b, a))
    columns = [
        (f"{g}, {data['labels'][k]}", data["results"][g][k])
        for g in data["results"]
        for k in (0, 1)
    ]
    lines += ["", *task_table(data["suite"], data["tasks"], columns)]
    return lines + [""]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--runs",
        nargs=2,
        required=True,
        metavar=("FIRST", "SECOND"),
        help="two imitation.py suite run folders (run.json), the reference first",
    )
    p.add_argument(
        "--labels",
        nargs=2,
        required=True,
        metavar=("FIRST", "SECOND"),
        help="what each run is, for the tables",
    )
    p.add_argument("--givers", nargs="+", choices=list(GIVERS), default=["planner", "oracle"])
    p.add_argument("--trials", type=int, default=50, help="fixed init states per task")
    p.add_argument("--name", default="compare_runs", help="results name: NAME.{md,json}")
    p.add_argument("--results", default=str(ROOT / "docs" / "results"))
    p.add_argument("--notes", help="a markdown file put under the tables (the reading of them)")
    args = p.parse_args()
    data = gather(args)
    results = Path(args.results)
    results.mkdir(parents=True, exist_ok=True)
    (results / f"{args.name}.json").write_text(json.dumps(data, indent=1))
    intro = (
        f"{data['suite']}, tasks {data['tasks']}: two runs of the same preset that differ in one "
        f"thing ({data['labels'][0]}; {data['labels'][1]}), the subgoal-aligned executor of each "
        f"evaluated on the same episodes. Greedy, {args.trials} fixed init states per task, "
        "LIBERO's 10 no-op steps on top of the step limit, success with its Wilson 95% interval; "
        "demos from seeded training init states only (docs/method.md)."
    )
    labels = " ".join(f'"{label}"' for label in args.labels)
    command = (
        f"python experiments/compare_runs.py --runs FIRST SECOND --labels {labels} "
        f"--givers {' '.join(args.givers)}"
    )
    sft = ", ".join(
        f"{label}: {s / 60:.0f} min" for label, s in zip(args.labels, data["executor_sft_seconds"])
    )
    write_page(results, args, intro, command, data["preset"], f"executor SFT {sft}", page(data))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
