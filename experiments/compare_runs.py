"""Imitation.py runs of one suite that differ in one thing (the expert that recorded the demos, a
preset edit, the SFT seed), compared on the same episodes: for each giver (the run's planner, the
oracle subgoal), every run's success with its Wilson 95% interval, the exact McNemar test of each
run against the first, the spread over the runs, and the per-task table. Reads imitation.py's
cached evaluations; evaluates nothing. Writes docs/results/NAME.{md,json}.

    python experiments/imitation.py --suites object --runs runs/before       # each run first
    python experiments/imitation.py --suites object --runs runs/after
    python experiments/compare_runs.py --runs runs/before/object runs/after/object \\
        --labels "15-step stall" "4-step blocked grasp" --givers planner oracle

Draws of one recipe (`imitation.py --set executor.seed=K`, one run folder each) give the spread
that a single training's result carries beyond its Wilson interval. With `--paired` the runs are
(reference, variant) pairs, one pair per seed: each variant is tested against the reference of
its own seed (the same batches), and the mean difference is taken over the pairs. Protocol
(docs/method.md): greedy, the 50 fixed init states of every task, LIBERO's 10 no-op steps on top
of the step limit, success with its Wilson 95% interval; demos from seeded training init states
only.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from imitation import imitation_result, task_table
from sft_curve import GIVERS, ROOT, counts, paired, write_page


def gather(args) -> dict:
    """Every run's evaluations for each giver, on the same episodes (SystemExit where one lacks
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
        "paired": args.paired,
        "executor_seeds": [r.executor_cfg.seed for r in runs],
        "executor_sft_seconds": [s.get("train_seconds", s["seconds"]) for s in sft],
        "results": results,
    }


def page(data: dict) -> list[str]:
    from hiroc.utils.stats import rate_with_interval

    labels = data["labels"]
    lines = [f"| giver | {' | '.join(labels)} |", "|---|" + "---:|" * len(labels)]
    for giver, runs in data["results"].items():
        cells = " | ".join(rate_with_interval(*counts(r)) for r in runs)
        lines.append(f"| {GIVERS[giver]} | {cells} |")
    lines.append("")
    if data.get("paired"):
        lines += pair_lines(data)
    else:
        for giver, (first, *others) in data["results"].items():
            for label, r in zip(labels[1:], others):
                lines.append(f"- {giver}, {label} against {labels[0]}: " + paired(r, first))
        if len(labels) > 2:
            lines += [spread_line(giver, runs) for giver, runs in data["results"].items()]
    columns = [
        (f"{g}, {label}", r)
        for g, runs in data["results"].items()
        for label, r in zip(labels, runs)
    ]
    lines += ["", *task_table(data["suite"], data["tasks"], columns)]
    return lines + [""]


def pair_lines(data: dict) -> list[str]:
    """Each (reference, variant) pair's exact McNemar test, then the mean success of either side
    and the mean of the pairs' differences; with two pairs or more, each side's spread."""
    labels, lines = data["labels"], []
    for giver, runs in data["results"].items():
        rates = [k / n for k, n in map(counts, runs)]
        diffs = []
        for a in range(0, len(runs), 2):
            b = a + 1
            diffs.append(rates[b] - rates[a])
            lines.append(f"- {giver}, {labels[b]} against {labels[a]}: " + paired(runs[b], runs[a]))
        lines.append(
            f"- {giver}, over the {len(diffs)} pairs: references {100 * np.mean(rates[::2]):.1f}%, "
            f"variants {100 * np.mean(rates[1::2]):.1f}%, mean difference "
            f"{100 * np.mean(diffs):+.1f} points ("
            + ", ".join(f"{100 * d:+.1f}" for d in diffs)
            + ")"
        )
        if len(diffs) > 1:  # the spread of each side over the seeds
            lines.append(spread_line(f"{giver}, references", runs[::2]))
            lines.append(spread_line(f"{giver}, variants", runs[1::2]))
    return lines


def spread_line(giver: str, runs: list[dict]) -> str:
    """The mean and spread of success over the runs, beside the binomial standard deviation of
    one run's measurement at that mean: a spread far above it is the training's, not the
    episodes'."""
    rates = np.array([k / n for k, n in map(counts, runs)])
    n = counts(runs[0])[1]
    mean = rates.mean()
    binomial = np.sqrt(mean * (1 - mean) / n)
    return (
        f"- {giver}, over the {len(runs)} runs: mean {100 * mean:.1f}%, standard deviation "
        f"{100 * rates.std(ddof=1):.1f} points, range {100 * rates.min():.1f}-"
        f"{100 * rates.max():.1f}%; one run's {n} episodes alone would give a standard "
        f"deviation of {100 * binomial:.1f} points"
    )


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--runs",
        nargs="+",
        required=True,
        metavar="RUN",
        help="two or more imitation.py suite run folders (run.json), the reference first",
    )
    p.add_argument(
        "--labels", nargs="+", required=True, metavar="LABEL", help="what each run is, in order"
    )
    p.add_argument(
        "--paired", action="store_true",
        help="the runs are (reference, variant) pairs, one per seed: each variant against its "
        "own seed's reference",
    )  # fmt: skip
    p.add_argument("--givers", nargs="+", choices=list(GIVERS), default=["planner", "oracle"])
    p.add_argument("--trials", type=int, default=50, help="fixed init states per task")
    p.add_argument("--name", default="compare_runs", help="results name: NAME.{md,json}")
    p.add_argument("--results", default=str(ROOT / "docs" / "results"))
    p.add_argument("--notes", help="a markdown file put under the tables (the reading of them)")
    args = p.parse_args()
    if len(args.runs) < 2 or len(args.labels) != len(args.runs):
        p.error(
            f"--runs: two or more, and as many --labels ({len(args.runs)} runs, "
            f"{len(args.labels)} labels)"
        )
    if args.paired and len(args.runs) % 2:
        p.error(f"--paired: (reference, variant) pairs, got {len(args.runs)} runs")
    data = gather(args)
    results = Path(args.results)
    results.mkdir(parents=True, exist_ok=True)
    (results / f"{args.name}.json").write_text(json.dumps(data, indent=1))
    intro = (
        f"{data['suite']}, tasks {data['tasks']}: {len(args.runs)} runs of the same preset that "
        f"differ in one thing ({'; '.join(data['labels'])}"
        + ("; (reference, variant) pairs of one seed each" if args.paired else "")
        + "), the subgoal-aligned executor of each "
        f"evaluated on the same episodes. Greedy, {args.trials} fixed init states per task, "
        "LIBERO's 10 no-op steps on top of the step limit, success with its Wilson 95% interval; "
        "demos from seeded training init states only (docs/method.md)."
    )
    labels = " ".join(f'"{label}"' for label in args.labels)
    runs = " ".join(f"RUN{k + 1}" for k in range(len(args.runs)))
    command = (
        f"python experiments/compare_runs.py --runs {runs} --labels {labels} "
        f"--givers {' '.join(args.givers)}" + (" --paired" if args.paired else "")
    )
    sft = ", ".join(
        f"{label}: {s / 60:.0f} min" for label, s in zip(args.labels, data["executor_sft_seconds"])
    )
    seeds = f"executor SFT seeds {', '.join(map(str, data['executor_seeds']))}"
    wall = f"executor SFT {sft}"
    write_page(results, args, intro, command, data["preset"], seeds, wall, page(data))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
