"""RL variants from the same SFT checkpoints, and their learning curves (the paper's ablation and
cold-start figures). Reuses a `hiroc run` folder's demos, planner and executor, trains the flat
(instruction) executor where a variant needs it, runs each variant's RL into
RUN/ablations/<variant>/, and writes docs/results/<name>.md and <name>.png.

    python experiments/ablations.py --run runs/tiny --name object_tiny \\
        --variants hiroc no-planner no-local no-global --epochs 8
    python experiments/ablations.py --run runs/spatial --name coldstart_spatial \\
        --variants hiroc no-align

Each variant uses the run's preset (`rl` section) with --epochs and --eval-every overriding it;
--epochs 0 evaluates only each variant's starting checkpoint (the SFT executors, no RL).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def start_eval(run, cfg, folder: Path, planner) -> dict:
    """The greedy evaluation (the RL run's own trials) of the SFT checkpoint a variant starts
    from, as a history row at 0 env steps; cached per (executor, planner) pair, since several
    variants share their starting point."""
    from hiroc.evaluation import evaluate_policy
    from hiroc.train.trained import load_executor
    from hiroc.utils.io import atomic_write_json, read_json

    path = run.out / "ablations" / f"start_{folder.name}{'_planner' if planner else ''}.json"
    if not path.exists():
        res = evaluate_policy(
            run.suite, load_executor(folder), planner, cfg, run.run.task_ids, cfg.eval_trials
        )
        completion = sum(t["subgoal_completion"] for t in res["tasks"]) / len(res["tasks"])
        atomic_write_json(
            path, {"env_steps": 0, "eval/success": res["average"],
                   "eval/subgoal_completion": completion, "tasks": res["tasks"]},
        )  # fmt: skip
    row = read_json(path)
    row.pop("tasks")
    return row


def run_variant(run, variant: str, epochs: int, eval_every: int) -> list[dict]:
    """The variant's history, led by the greedy evaluation of its starting checkpoint."""
    from hiroc.rl.trainer import train_rl
    from hiroc.train.trained import load_executor

    cfg = dataclasses.replace(run.rl, variant=variant, epochs=max(1, epochs), eval_every=eval_every)
    folder = run.executor_folder(cfg.executor_conditioning)
    run.train_executor(cfg.executor_conditioning)  # a finished SFT returns at once
    planner = run.loop_planner() if cfg.uses_planner else None
    first = start_eval(run, cfg, folder, planner) if eval_every or epochs == 0 else None
    t0 = time.perf_counter()

    def progress(epoch: int, row: dict) -> None:
        print(
            f"  {variant} epoch {epoch}: rollout success {row['rollout/success']:.3f}", flush=True
        )

    if epochs == 0:  # the starting point alone
        return [first]
    out = run.out / "ablations" / variant
    history = train_rl(
        run.suite, load_executor(folder), planner, cfg, run.run.task_ids, out, progress=progress
    )
    print(f"{variant}: {time.perf_counter() - t0:.0f} s")
    history = history[:epochs]  # a run folder may hold a longer run of the variant
    return [first, *history] if first else history


def plot(curves: dict[str, list[dict]], path: Path, title: str) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 3.6))
    FigureCanvasAgg(fig)
    for n, (key, label) in enumerate(
        (
            ("rollout/success", "rollout success"),
            ("rollout/subgoal_completion", "subgoal completion"),
            ("eval/success", "eval success (greedy)"),
        )  # fmt: skip
    ):
        ax = fig.add_subplot(1, 3, n + 1)
        for variant, hist in curves.items():
            pts = [(h["env_steps"], 100 * h[key]) for h in hist if key in h]
            if pts:
                ax.plot(*zip(*pts), marker="o", ms=3, label=variant)
        ax.set_xlabel("env steps")
        ax.set_ylabel(f"{label} (%)")
        ax.grid(alpha=0.3)
    next(ax for ax in fig.axes if ax.lines).legend(fontsize=8)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--run", required=True, help="a finished (at least up to 'executor') hiroc run")
    p.add_argument("--name", required=True, help="results name: NAME.{md,png,json}")
    p.add_argument("--results", default=str(ROOT / "docs" / "results"), help="results folder")
    p.add_argument(
        "--variants", nargs="+", default=["hiroc", "no-planner", "no-local", "no-global"]
    )
    p.add_argument("--epochs", type=int, default=8, help="RL epochs (0: SFT start points only)")
    p.add_argument("--eval-every", type=int, default=4)
    args = p.parse_args()
    if args.epochs < 0:
        p.error(f"--epochs must be >= 0, got {args.epochs}")
    from hiroc.pipeline import Run

    run = Run.open(args.run)
    curves = {v: run_variant(run, v, args.epochs, args.eval_every) for v in args.variants}
    results = Path(args.results)
    results.mkdir(parents=True, exist_ok=True)
    title = (f"{run.suite}, tasks {run.run.task_ids}, preset {run.preset}: "
             f"{run.rl.num_envs} envs x {args.epochs} epochs")  # fmt: skip
    plot(curves, results / f"{args.name}.png", title)
    rows = ["| variant | first rollout success | last rollout success | last subgoal completion "
            "| eval success (SFT -> last) | env steps |", "|---|---|---|---|---|---|"]  # fmt: skip
    for v, hist in curves.items():
        evals = [f"{100 * h['eval/success']:.1f}%" for h in hist if "eval/success" in h]
        epochs = [h for h in hist if "rollout/success" in h] or [{}]
        first, last = epochs[0], epochs[-1]

        def pct(row: dict, key: str) -> str:
            return f"{100 * row[key]:.1f}%" if key in row else "-"

        rows.append(
            f"| {v} | {pct(first, 'rollout/success')} | {pct(last, 'rollout/success')} "
            f"| {pct(last, 'rollout/subgoal_completion')} "
            f"| {' -> '.join(evals) if evals else '-'} | {last.get('env_steps', 0)} |"
        )
    (results / f"{args.name}.json").write_text(json.dumps(curves, indent=1))
    (results / f"{args.name}.md").write_text(
        f"# {args.name}\n\n{title}.\n\n![curves]({args.name}.png)\n\n" + "\n".join(rows) + "\n"
    )
    print("\n".join(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
