"""Success against SFT steps: the subgoal-aligned executor of an imitation run trained for longer
than its preset says, its checkpoint kept every K steps, each kept checkpoint evaluated as the
hiroc system before RL (the run's planner in the loop) and, with `--givers oracle`, with the
oracle subgoal. Where a success target is out of reach, the curve says how it moves with the SFT
budget. Writes docs/results/NAME.{md,json,png}.

    python experiments/imitation.py --suites spatial --runs runs/imitation     # the run first
    python experiments/sft_curve.py --run runs/imitation/spatial --steps 4500 --keep-every 1500

The snapshots come from one run on one cosine schedule over `--steps`: the one at step k has
seen k batches, but at a learning rate that has not yet decayed to 0 (with the preset's `ema`,
its weights are the moving average, which smooths that). The run's own executor (the preset's
steps, its schedule complete) is shown beside them where imitation.py has evaluated it on the
same episodes. Protocol (docs/method.md): greedy, the
50 fixed init states of every task, LIBERO's 10 no-op steps on top of the step limit, success
with its Wilson 95% interval; demos from seeded training init states only.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import torch
from imitation import TARGETS, cached_evaluation, episodes, imitation_result

from hiroc.utils.machine import describe

ROOT = Path(__file__).resolve().parent.parent
# who gives the subgoal: the run's (refined) planner, the tracker; as the pages name them
GIVERS = {"planner": "hiroc (planner)", "oracle": "oracle subgoal"}


def evaluate_snapshots(args) -> dict:
    """Trains (resuming) and evaluates every kept checkpoint; {giver: {step: result}}."""
    from hiroc.pipeline import Run
    from hiroc.rl.rollout import ORACLE
    from hiroc.train.loop import read_trainer_json, snapshots

    run = Run.open(args.run)
    if args.steps == run.executor_cfg.steps:
        raise SystemExit(
            f"--steps {args.steps} is the preset's: that executor is trained already (without "
            "snapshots); give another step count"
        )
    log = lambda msg: print(f"[{run.suite}] {msg}", flush=True)  # noqa: E731
    run.execute(log=log, until="planner_dagger")  # the planner the system runs with
    t0 = time.perf_counter()
    run.train_executor("subgoal", steps=args.steps, keep_every=args.keep_every)
    folder = run.executor_folder("subgoal", args.steps)
    train_seconds = (read_trainer_json(folder) or {}).get("train_seconds")
    log(f"SFT to {args.steps} steps: {train_seconds or time.perf_counter() - t0:.0f} s")
    wanted = range(args.keep_every, args.steps + 1, args.keep_every)
    kept = snapshots(folder)
    if missing := [k for k in wanted if k not in kept]:
        raise SystemExit(
            f"{folder}: no snapshot of steps {missing} (trained before with another "
            "--keep-every?); train into a fresh folder"
        )
    cfg = dataclasses.replace(run.rl, group_size=1)
    curves = {}
    for giver in args.givers:
        curves[giver] = {}
        who = run.loop_planner() if giver == "planner" else ORACLE
        for step in wanted:
            name = f"curve_{args.steps}_{step}_{giver}_{args.trials}trials.json"
            curves[giver][step] = cached_evaluation(
                Path(args.run) / "eval" / name, run.suite, kept[step], who, cfg,
                run.run.task_ids, args.trials,
            )  # fmt: skip
            log(f"step {step}, {giver}: {100 * curves[giver][step]['average']:.1f}%")
    # the run's own executor (the preset's steps), as imitation.py evaluated it, where it ran
    # the same episodes (tasks and init states) as the curve
    reference = {}
    for g in args.givers:
        ref = imitation_result(Path(args.run), g, episodes(curves[g][args.steps]))
        if ref is not None:
            reference[g] = ref
        else:
            log(f"{g}: imitation.py has not evaluated the preset's run on these episodes")
    return {
        "suite": run.suite,
        "preset": run.preset,
        "seed": run.executor_cfg.seed,
        "tasks": run.run.task_ids,
        "steps": args.steps,
        "preset_steps": run.executor_cfg.steps,
        "keep_every": args.keep_every,
        "train_seconds": train_seconds,
        "curves": {g: {str(k): v for k, v in c.items()} for g, c in curves.items()},
        "reference": reference,
    }


def counts(result: dict) -> tuple[int, int]:
    return (
        sum(t["successes"] for t in result["tasks"]),
        sum(t["trials"] for t in result["tasks"]),
    )


def crossing(points: list[tuple[int, float]], target: float) -> int | None:
    """The step where a least-squares line of success against log2(steps) through `points`
    reaches `target`; None with fewer than two points, a slope that is not positive, or a
    crossing beyond 2^40 steps (a flat line)."""
    import numpy as np

    if len(points) < 2:
        return None
    x = np.log2([p[0] for p in points])
    slope, intercept = np.polyfit(x, [p[1] for p in points], 1)
    if slope <= 0 or (exponent := (target - intercept) / slope) > 40:
        return None
    return int(round(2**exponent))


def paired(a: dict, b: dict) -> str:
    """The exact McNemar test of `a` against `b` on the same episodes, in words."""
    from hiroc.evaluation import episode_outcomes
    from hiroc.utils.stats import mcnemar

    t = mcnemar(episode_outcomes(a), episode_outcomes(b))
    noise = "" if t["p_value"] < 0.05 else " (within noise)"
    gained = f"{t['only_a']} episodes gained, {t['only_b']} lost"
    return f"{gained}; exact McNemar p = {t['p_value']:.2g}{noise}"


def page(data: dict) -> list[str]:
    from hiroc.utils.stats import rate_with_interval

    target = TARGETS[data["suite"]]
    header = " | ".join(GIVERS[g] for g in data["curves"])
    rows = [f"| SFT steps | {header} |", "|---:|" + "---:|" * len(data["curves"])]
    steps = sorted({int(s) for c in data["curves"].values() for s in c})
    for s in steps:
        cells = [
            rate_with_interval(*counts(c[str(s)])) if str(s) in c else "-"
            for c in data["curves"].values()
        ]
        rows.append(f"| {s} (of {data['steps']}) | " + " | ".join(cells) + " |")
    if data["reference"]:
        cells = [
            rate_with_interval(*counts(data["reference"][g])) if g in data["reference"] else "-"
            for g in data["curves"]
        ]
        rows.append(f"| {data['preset_steps']} (the preset's run) | " + " | ".join(cells) + " |")
    lines = [*rows, ""]
    for giver, curve in data["curves"].items():
        ordered = sorted((int(s), r) for s, r in curve.items())
        for (sa, a), (sb, b) in zip(ordered, ordered[1:]):
            lines.append(f"- {giver}, step {sb} against step {sa}: " + paired(b, a))
        ref = data["reference"].get(giver)
        if ref is not None and ordered:
            lines.append(
                f"- {giver}, step {ordered[-1][0]} against the preset's {data['preset_steps']}-"
                "step run: " + paired(ordered[-1][1], ref)
            )
    if "planner" in data["curves"]:
        curve = data["curves"]["planner"]
        points = sorted((int(s), counts(r)[0] / counts(r)[1]) for s, r in curve.items())
        at = crossing(points, target)
        if points[-1][1] >= target:
            reading = f"reached at step {points[-1][0]}"
        elif at is None:
            reading = "these points give no upward trend to extrapolate"
        else:
            reading = (
                f"a line through these points against log2(steps) reaches it at about {at} "
                "steps, an extrapolation from one seed, not a measurement"
            )
        lines.append(f"- The target ({100 * target:.0f}%): {reading}")
    return lines + [""]


def run_arguments(doc: str, name: str, outputs: str) -> argparse.ArgumentParser:
    """The options of a script that measures one imitation.py suite run: --run, --givers,
    --trials, --name (default `name`, writing `outputs`), --results and --notes."""
    p = argparse.ArgumentParser(description=doc.split("\n\n")[0])
    p.add_argument("--run", required=True, help="an imitation.py suite run folder (run.json)")
    p.add_argument("--givers", nargs="+", choices=list(GIVERS), default=["planner"])
    p.add_argument("--trials", type=int, default=50, help="fixed init states per task")
    p.add_argument("--name", default=name, help=f"results name: {outputs}")
    p.add_argument("--results", default=str(ROOT / "docs" / "results"))
    p.add_argument("--notes", help="a markdown file put under the tables (the reading of them)")
    return p


def write_page(
    results: Path, args, intro: str, command: str, preset: str, seed: str, wall: str, body
):
    """results/NAME.md: the title, what was measured, the command that made it (with --name
    and --notes), the preset, seed, machine and wall-clock, the body, then the notes file; the
    page is printed too."""
    notes = f" --notes {args.notes}" if args.notes else ""
    machine = describe(f"torch {torch.__version__}")
    lines = [
        f"# {args.name}", "", intro, "", f"    {command} --name {args.name}{notes}", "",
        f"Preset `{preset}`, {seed}; machine: {machine}; {wall}.", "", *body,
    ]  # fmt: skip
    if args.notes:
        lines += [Path(args.notes).read_text().rstrip("\n"), ""]
    (results / f"{args.name}.md").write_text("\n".join(lines))
    print("\n".join(lines))


def plot(data: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from hiroc.utils.stats import wilson

    fig, ax = plt.subplots(figsize=(6, 4))
    for giver, curve in data["curves"].items():
        steps = sorted(int(s) for s in curve)
        rates, lows, highs = [], [], []
        for s in steps:
            k, n = counts(curve[str(s)])
            lo, hi = wilson(k, n)
            rates.append(k / n), lows.append(k / n - lo), highs.append(hi - k / n)
        ax.errorbar(steps, rates, yerr=[lows, highs], marker="o", capsize=3, label=GIVERS[giver])
    ax.axhline(TARGETS[data["suite"]], color="grey", ls="--", label="target")
    ax.set_xlabel(f"SFT steps (one cosine schedule over {data['steps']})")
    ax.set_ylabel("greedy success")
    ax.set_ylim(0, 1)
    ax.set_title(f"{data['suite']}: success against SFT steps")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main() -> int:
    p = run_arguments(__doc__, "sft_curve", "NAME.{md,json,png}")
    p.add_argument("--steps", type=int, required=True, help="SFT steps of the longer run")
    p.add_argument("--keep-every", type=int, required=True, help="steps between snapshots")
    args = p.parse_args()
    if args.keep_every < 1 or args.steps % args.keep_every:
        p.error(f"--keep-every must divide --steps ({args.steps}), got {args.keep_every}")
    data = evaluate_snapshots(args)
    results = Path(args.results)
    results.mkdir(parents=True, exist_ok=True)
    (results / f"{args.name}.json").write_text(json.dumps(data, indent=1))
    plot(data, results / f"{args.name}.png")
    minutes = f"{data['train_seconds'] / 60:.0f} min" if data["train_seconds"] else "not recorded"
    intro = (
        f"{data['suite']}, tasks {data['tasks']}: the subgoal-aligned executor trained for "
        f"{data['steps']} steps (the preset's: {data['preset_steps']}), its checkpoint kept "
        f"every {data['keep_every']} steps; each evaluated greedy on {args.trials} fixed init "
        "states per task, LIBERO's 10 no-op steps on top of the step limit, success with its "
        "Wilson 95% interval; demos from seeded training init states only (docs/method.md). "
        "The snapshots share one cosine schedule over all the steps."
    )
    command = (
        f"python experiments/sft_curve.py --run RUN --steps {data['steps']} "
        f"--keep-every {data['keep_every']} --givers {' '.join(args.givers)}"
    )
    body = [f"![curve]({args.name}.png)", "", *page(data)]
    seed = f"executor SFT seed {data['seed']}"
    write_page(
        results, args, intro, command, data["preset"], seed, f"SFT wall-clock {minutes}", body
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
