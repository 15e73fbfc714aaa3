"""RL from the SFT checkpoints of a `hiroc run` folder, measured as a paired lift: every variant and
seed trains for the same env-step budget, then the SFT start and the RL'd executor are evaluated
greedily on the same (task, fixed init state) episodes (all 50 per task), with Wilson 95%
intervals and the exact McNemar test; success sampled at the training temperature is reported
beside. Writes docs/results/NAME.md, NAME.json and NAME.png (curves against env steps).

    python experiments/rl_lift.py --run runs/imitation/long --tasks 0 1 2 4 --name lift_long \\
        --variants hiroc --seeds 0 --env-steps 400000
    python experiments/rl_lift.py --run runs/tiny --name ablation_object \\
        --variants hiroc loss-sum no-local no-global no-planner tgrpo --seeds 0 1 2 \\
        --env-steps 60000
    ... --set local_weight=0.5 --label w_s=0.5     # one setting changed, under its own label

Each (variant, seed) trains in RUN/lift/<NAME>/<label>_s<seed>/ and resumes when killed; the
evaluations are cached beside, so running the command again only does what is missing.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time
from pathlib import Path

import numpy as np
import torch

from hiroc.utils.machine import describe

ROOT = Path(__file__).resolve().parent.parent


def parse_set(items: list[str]) -> dict:
    """`key=value` pairs for the rl section (values parsed as YAML scalars)."""
    import yaml

    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise SystemExit(f"--set takes key=value, got {item!r}")
        out[key.strip()] = yaml.safe_load(value)
    return out


def evaluation(path: Path, run, executor_dir: Path, cfg, tasks, trials: int) -> dict:
    """Greedy and sampled evaluation on the fixed init states, cached at `path`."""
    from hiroc.evaluation import evaluate_policy
    from hiroc.train.trained import load_executor

    if path.exists():
        return json.loads(path.read_text())
    planner = run.loop_planner() if cfg.uses_planner else None
    t0 = time.perf_counter()
    res = evaluate_policy(
        run.suite, load_executor(executor_dir), planner, cfg, tasks, trials, sampled=True
    )
    res["seconds"] = time.perf_counter() - t0
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(res))
    return res


# the 97.5% quantile of Student's t by degrees of freedom (2..6 seeds); more seeds: normal
T975 = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571}


def t_interval(values: list[float]) -> tuple[float, float]:
    """The 95% Student-t interval of a mean over seeds (the value itself for one seed)."""
    if len(values) < 2:
        return values[0], values[0]
    m, s = float(np.mean(values)), float(np.std(values, ddof=1))
    h = T975.get(len(values) - 1, 1.96) * s / math.sqrt(len(values))
    return m - h, m + h


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--run", required=True, help="a `hiroc run` folder (up to 'executor' at least)")
    p.add_argument("--name", required=True, help="results name: NAME.{md,json,png}")
    p.add_argument("--variants", nargs="+", default=["hiroc"])
    p.add_argument("--seeds", nargs="+", type=int, default=[0])
    p.add_argument("--tasks", nargs="+", type=int, help="task ids (default: the run's)")
    p.add_argument("--env-steps", type=int, required=True, help="RL env-step budget per run")
    p.add_argument("--trials", type=int, default=50, help="fixed init states per task")
    p.add_argument("--set", nargs="*", default=[], metavar="KEY=VALUE", help="rl settings")
    p.add_argument("--label", help="names the setting changed by --set (default: the variant)")
    p.add_argument("--results", default=str(ROOT / "docs" / "results"))
    p.add_argument("--notes", help="a markdown file put under the table (the reading of it)")
    args = p.parse_args()

    from hiroc.evaluation import episode_outcomes
    from hiroc.pipeline import Run
    from hiroc.rl.trainer import train_rl
    from hiroc.train.loop import read_trainer_json
    from hiroc.train.trained import load_executor
    from hiroc.utils.stats import mcnemar, rate_with_interval

    run = Run.open(args.run)
    tasks = args.tasks or list(run.run.task_ids)
    overrides = parse_set(args.set)
    work = run.out / "lift" / args.name
    out: dict = {"runs": {}, "starts": {}}
    if (work / "summary.json").exists():
        out = json.loads((work / "summary.json").read_text())
    for variant in args.variants:
        label = args.label or variant
        cfg = dataclasses.replace(
            run.rl, variant=variant, epochs=10**6, eval_every=0,
            env_step_budget=args.env_steps, **overrides,
        )  # fmt: skip
        start_dir = run.executor_folder(cfg.executor_conditioning)
        sft = read_trainer_json(start_dir)
        if sft is None or sft["step"] < run.executor_cfg.steps:  # e.g. no-align's flat start
            run.train_executor(cfg.executor_conditioning)
        start_key = f"{start_dir.name}{'_planner' if cfg.uses_planner else ''}"
        if cfg.temperature != run.rl.temperature:  # its sampled rate is at this temperature
            start_key += f"_T{cfg.temperature:g}"
        start = evaluation(
            work / f"start_{start_key}.json", run, start_dir, cfg, tasks, args.trials
        )
        out["starts"][start_key] = start
        for seed in args.seeds:
            folder = work / f"{label}_s{seed}"
            seeded = dataclasses.replace(cfg, seed=seed)
            t0 = time.perf_counter()
            planner = run.loop_planner() if cfg.uses_planner else None
            history = train_rl(run.suite, load_executor(start_dir), planner, seeded, tasks, folder)
            seconds = time.perf_counter() - t0
            timing = folder / "rl_seconds.json"
            if not timing.exists():  # the first invocation's time, not a resume's
                timing.write_text(json.dumps({"seconds": seconds}))
            final = evaluation(folder / "eval.json", run, folder, seeded, tasks, args.trials)
            test = mcnemar(episode_outcomes(start), episode_outcomes(final))
            out["runs"][f"{label}_s{seed}"] = {
                "label": label, "variant": variant, "seed": seed, "start": start_key,
                "settings": overrides, "history": history, "eval": final, "mcnemar": test,
                "rl_seconds": json.loads(timing.read_text())["seconds"],
            }  # fmt: skip
            k, n0 = sum(episode_outcomes(final)), sum(episode_outcomes(start))
            print(f"{label} seed {seed}: {k}/{len(episode_outcomes(final))} (start {n0}), "
                  f"McNemar p = {test['p_value']:.3g}", flush=True)  # fmt: skip
            work.mkdir(parents=True, exist_ok=True)
            (work / "summary.json").write_text(json.dumps(out))

    # ---- the page ----
    results = Path(args.results)
    results.mkdir(parents=True, exist_ok=True)
    labels = list(dict.fromkeys(r["label"] for r in out["runs"].values()))
    rows = [
        "| variant | SFT start (greedy) | after RL, per seed (greedy) | lift, mean [95% t] "
        "| McNemar p per seed | sampled: start -> RL | env steps | RL min |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for label in labels:
        rs = sorted(
            (r for r in out["runs"].values() if r["label"] == label), key=lambda r: r["seed"]
        )
        start = out["starts"][rs[0]["start"]]
        s_eps = episode_outcomes(start)
        n = len(s_eps)
        lifts = [100 * (sum(episode_outcomes(r["eval"])) - sum(s_eps)) / n for r in rs]
        lo, hi = t_interval(lifts)
        per_seed = ", ".join(rate_with_interval(sum(episode_outcomes(r["eval"])), n) for r in rs)
        ps = ", ".join(f"{r['mcnemar']['p_value']:.2g}" for r in rs)
        sampled = ", ".join(f"{100 * r['eval']['sampled_average']:.1f}" for r in rs)
        steps = ", ".join(str(r["history"][-1]["env_steps"]) for r in rs)
        minutes = ", ".join(f"{r['rl_seconds'] / 60:.0f}" for r in rs)
        rows.append(
            f"| {label} | {rate_with_interval(sum(s_eps), n)} | {per_seed} | "
            f"{np.mean(lifts):+.1f} "
            + (f"[{lo:+.1f}, {hi:+.1f}]" if len(lifts) > 1 else "(one seed)")
            + f" | {ps} | "
            f"{100 * start['sampled_average']:.1f} -> {sampled} | {steps} | {minutes} |"
        )
    base = [r for r in out["runs"].values() if r["label"] == "hiroc"]
    header = [
        "",
        "Each variant against hiroc on the same episodes, seed k against seed k pooled (exact "
        "McNemar): episodes only the variant solved / only hiroc solved, p.",
        "",
        "| variant | only the variant | only hiroc | McNemar p |",
        "|---|---:|---:|---:|",
    ]
    vs = []
    for label in labels:
        if label == "hiroc" or not base:
            continue
        a, b = [], []
        for r in (r for r in out["runs"].values() if r["label"] == label):
            twin = next((h for h in base if h["seed"] == r["seed"]), None)
            if twin is not None:
                a += episode_outcomes(r["eval"])
                b += episode_outcomes(twin["eval"])
        if a:
            test = mcnemar(b, a)
            vs.append(f"| {label} | {test['only_b']} | {test['only_a']} | {test['p_value']:.2g} |")
    rows += header + vs if vs else []
    plot(out, results / f"{args.name}.png")
    settings = dataclasses.asdict(run.rl)  # before any --set
    lines = [
        f"# {args.name}",
        "",
        f"RL from the SFT checkpoints of a `{run.preset}` run on {run.suite}, tasks {tasks}; every "
        f"run stops after {args.env_steps} env steps (the epoch in flight finishes). Evaluation: "
        f"greedy on the {args.trials} fixed init states of each task ({len(tasks) * args.trials} "
        "episodes, the same for the start and the RL'd executor), LIBERO's 10 no-op steps on "
        "top of the step limit; success with its Wilson 95% interval; exact McNemar test of "
        "each RL'd executor against its start; RL groups start from fresh training init "
        "states only (docs/method.md).",
        "",
        *[
            "    python experiments/rl_lift.py --run RUN --name "
            + args.name
            + f" {options} --tasks {' '.join(map(str, tasks))} --env-steps {args.env_steps}"
            for options in commands(out)
        ],
        "",
        f"Wall-clock: {sum(r['rl_seconds'] for r in out['runs'].values()) / 60:.0f} min of RL "
        f"over {len(out['runs'])} runs, plus the evaluations "
        f"({sum(r['eval'].get('seconds', 0) for r in out['runs'].values()) / 60:.0f} min).",
        "",
        f"Machine: {describe(f'torch {torch.__version__}')}. RL settings (a --set run changes "
        f"the one it names): {json.dumps(settings)}.",
        "",
        f"![curves]({args.name}.png)",
        "",
        *rows,
        "",
        *([Path(args.notes).read_text().rstrip("\n"), ""] if args.notes else []),
    ]
    (results / f"{args.name}.md").write_text("\n".join(lines))
    (results / f"{args.name}.json").write_text(json.dumps(out))
    print("\n".join(rows))
    return 0


def commands(out: dict) -> list[str]:
    """The options of the invocations that made the summary: runs of one seed list and no
    --set share one `--variants`; a --set run keeps its own label."""
    seeds: dict[tuple, list[int]] = {}
    for r in out["runs"].values():
        sets = tuple(f"{k}={v}" for k, v in r["settings"].items())
        seeds.setdefault((r["label"], r["variant"], sets), []).append(r["seed"])
    groups: dict[tuple, list[str]] = {}
    for (label, variant, sets), s in seeds.items():
        seed_list = " ".join(map(str, sorted(s)))
        if sets:
            groups[(seed_list, label)] = [f"{variant} --set {' '.join(sets)} --label {label}"]
        else:
            groups.setdefault((seed_list, ""), []).append(variant)
    return [f"--variants {' '.join(v)} --seeds {k[0]}" for k, v in groups.items()]


def plot(out: dict, path: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 3.6))
    FigureCanvasAgg(fig)
    keys = (("rollout/success", "rollout success (%)"), ("loss/approx_kl", "approx KL per step"))
    for n, (key, label) in enumerate(keys):
        ax = fig.add_subplot(1, 2, n + 1)
        for name, r in out["runs"].items():
            pts = [(h["env_steps"], h[key] * (100 if "success" in key else 1))
                   for h in r["history"] if key in h]  # fmt: skip
            if pts:
                ax.plot(*zip(*pts), marker="o", ms=2, label=name)
        ax.set_xlabel("env steps")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    fig.axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    raise SystemExit(main())
