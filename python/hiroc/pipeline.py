"""`hiroc run`: the whole framework on one suite, stage by stage (the HiRoC paper, Figure 1):

    demos         scripted-expert demos, LIBERO's HDF5 layout         RUN/data/
    planner_data  D_plan in LlamaFactory's format                     RUN/plan/
    planner       planner SFT (Eq. 1)                                 RUN/planner/
    planner_cv    5-fold cross-validation of the planner (Table 2)   RUN/planner_cv.json
    executor      executor alignment SFT on subgoal text (Eq. 2)      RUN/executor/
    planner_dagger the planner refined on the system's own rollouts    RUN/planner_dagger/
                  (DAgger; when run.planner_dagger_rounds > 0)
    rl            hierarchical GRPO with the planner in the loop      RUN/rl/
    eval          LIBERO protocol before (executor) and after RL      RUN/eval/
                  (system), and the LIBERO-Plus perturbations
    media         a success and a failure video, the case study       RUN/videos/, case_study.png
    report        report.md and report.html                          RUN/report.*

RUN/run.json records the settings (suite, preset, variant and every section of the preset as
resolved) and each finished stage and its time (an SFT stage also its `train_seconds`, summed
over the invocations a resumed one took); a finished stage is skipped, and an unfinished one
resumes from what it left (demo files are complete or absent, checkpoints are renamed in
whole, the cross-validation keeps each fold's scores, the evaluation each result file), so
running the same command again continues a killed run. A rerun with other settings is refused,
naming them, and the folder is locked while a run writes it.
"""

from __future__ import annotations

# The stages import their modules when they run: `hiroc --help` imports this file (STAGES).
import shutil
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import asdict, replace
from pathlib import Path

from hiroc.tasks import normalize_suite
from hiroc.utils.io import atomic_write_json, lock_folder, read_json
from hiroc.utils.settings import check_settings

STAGES = (
    "demos",
    "planner_data",
    "planner",
    "planner_cv",
    "executor",
    "planner_dagger",
    "rl",
    "eval",
    "media",
    "report",
)

SFT_STAGES = ("planner", "executor")  # each trains into RUN/<stage>/ through the shared loop
Progress = Callable[[str, int, int], None]  # (stage, done, total)
EVAL_FOLDERS = {"executor": "executor", "system": "rl"}  # which checkpoint each kind evaluates


class Run:
    """A run folder and its presets: `Run(out, suite, preset).execute()`."""

    def __init__(
        self,
        out: str | Path,
        suite: str,
        preset: str = "tiny",
        variant: str | None = None,
        overrides: Sequence[str] = (),
    ) -> None:
        from hiroc.config import load_preset

        self.out = Path(out)
        self.suite = normalize_suite(suite)
        self.preset = preset
        self.overrides = list(overrides)  # SECTION.KEY=VALUE on top of the preset
        self.run = load_preset(preset, "run", overrides)
        self.eval = load_preset(preset, "eval", overrides)
        self.planner_cfg = load_preset(preset, "planner", overrides)
        self.executor_cfg = load_preset(preset, "executor", overrides)
        hf_backends = {self.planner_cfg.backend, self.executor_cfg.backend} - {"builtin"}
        if hf_backends:
            raise ValueError(
                f"preset {preset!r} names the {' and '.join(sorted(hf_backends))} backends; "
                "hiroc run trains the built-in models: run the stages one by one (hiroc train "
                "--model-path DIR, hiroc rl) or take a preset with the built-in backends"
            )
        rl = load_preset(preset, "rl", overrides)
        self.rl = replace(rl, variant=variant or rl.variant)
        self.state = self._load_state()

    @classmethod
    def open(cls, out: str | Path) -> Run:
        """The run recorded in OUT/run.json, with its suite, preset, variant and overrides."""
        path = Path(out) / "run.json"
        if not path.is_file():
            raise FileNotFoundError(f"{out}: no run.json (not a 'hiroc run' folder)")
        state = read_json(path)
        return cls(
            out, state["suite"], state["preset"], state["variant"], state.get("overrides", [])
        )

    # ---- bookkeeping ----
    @property
    def settings(self) -> dict:
        """What the run's results depend on: the suite, the preset's name and every section as
        resolved (a preset file edited between two runs differs here)."""
        return {
            "suite": self.suite,
            "preset": self.preset,
            "overrides": self.overrides,
            "variant": self.rl.variant,
            "config": {
                "run": asdict(self.run),
                "planner": asdict(self.planner_cfg),
                "executor": asdict(self.executor_cfg),
                "rl": asdict(self.rl),
            },
        }

    def _load_state(self) -> dict:
        path = self.out / "run.json"
        want = self.settings
        if not path.exists():
            return {**want, "stages": {}, "created": time.strftime("%Y-%m-%d %H:%M:%S")}
        state = read_json(path)
        if "config" not in state:  # made before runs recorded their settings: nothing to check
            warnings.warn(
                f"{path} records no settings (an older hiroc made it); taking today's", stacklevel=2
            )
        else:
            _upgrade(state["config"])
        state = {**want, **state}  # what an older hiroc did not record (overrides: none)
        check_settings(
            {k: state[k] for k in want if k in state},
            want,
            f"the run in {self.out}",
            "choose another --out for these settings",
        )
        return state

    def _save_state(self) -> None:
        atomic_write_json(self.out / "run.json", self.state)

    def done(self, stage: str) -> bool:
        return bool(self.state["stages"].get(stage, {}).get("done"))

    def execute(
        self,
        progress: Progress | None = None,
        log: Callable[[str], None] = print,
        until: str | None = None,
    ) -> dict:
        """Runs every stage not yet done (up to and including `until`); returns run.json."""
        if until is not None and until not in STAGES:
            raise ValueError(f"unknown stage {until!r}; stages: {', '.join(STAGES)}")
        with lock_folder(self.out):
            return self._execute(progress, log, until)

    def _execute(
        self, progress: Progress | None, log: Callable[[str], None], until: str | None
    ) -> dict:
        self._save_state()
        for stage in STAGES:
            if self.done(stage):
                log(f"[{stage}] done already, skipped")
            else:
                t0 = time.perf_counter()
                log(f"[{stage}] ...")
                note = getattr(self, f"_stage_{stage}")(progress or (lambda *_: None))
                seconds = time.perf_counter() - t0
                record = {"done": True, "seconds": round(seconds, 1)}
                if stage in SFT_STAGES:  # its training time over every invocation
                    from hiroc.train.loop import read_trainer_json

                    trainer = read_trainer_json(self.out / stage) or {}
                    if "train_seconds" in trainer:
                        record["train_seconds"] = round(trainer["train_seconds"], 1)
                self.state["stages"][stage] = record
                self._save_state()
                if stage == "report":  # once more, so that its stage table lists the report too
                    from hiroc.report import write_report

                    write_report(self.out)
                log(f"[{stage}] {note} ({seconds:.0f} s)")
            if stage == until:
                break
        return self.state

    # ---- stages ----
    def demo_files(self) -> list[Path]:
        from hiroc.data import task_path

        files = [task_path(self.out / "data", self.suite, t) for t in self.run.task_ids]
        return [f for f in files if f.exists()]

    def _stage_demos(self, progress: Progress) -> str:
        from hiroc.data import generate

        total = self.run.demos_per_task * len(self.run.task_ids)
        made = [0]

        def advance(k: int) -> None:
            made[0] += k
            progress("demos", made[0], total)

        report = generate(
            self.suite,
            self.run.demos_per_task,
            self.out / "data",
            self.run.task_ids,
            self.run.camera_size,
            progress=advance,
            noise=self.run.demo_noise,
        )
        if not self.demo_files():
            raise RuntimeError("the expert solved none of the tasks; no demos to train on")
        short = [t for t, v in report.tasks.items() if v["demos"] < self.run.demos_per_task]
        return f"{report.demos} demos" + (f" (tasks {short} fell short)" if short else "")

    def _plan_samples(self) -> list:
        from hiroc.data import load_demo_set, planner_samples

        return [
            s
            for t in load_demo_set(self.demo_files())
            for s in planner_samples(t, self.rl.replan_every)
        ]

    def _stage_planner_data(self, progress: Progress) -> str:
        from hiroc.data import build_planner_dataset

        counts = build_planner_dataset(self.demo_files(), self.out / "plan", self.rl.replan_every)
        return f"{counts['samples']} planner samples"

    def _stage_planner(self, progress: Progress) -> str:
        from hiroc.train import train_planner

        cfg = self.planner_cfg
        _, _, losses = train_planner(
            self._plan_samples(),
            cfg,
            run_dir=self.out / "planner",
            progress=lambda step, loss: progress("planner", step + 1, cfg.steps),
        )
        return f"loss {losses[0]:.3f} -> {losses[-1]:.3f}" if losses else "trained"

    def _stage_planner_cv(self, progress: Progress) -> str:
        from hiroc.train.planner_eval import cross_validate_files

        folds = self.run.planner_cv_folds
        if folds == 0:
            return "skipped (planner_cv_folds: 0)"
        steps = self.planner_cfg.steps
        work = self.out / "planner_cv"  # each fold's checkpoints and scores, until all are done
        result = cross_validate_files(
            self.demo_files(),
            self.planner_cfg,
            folds,
            self.rl.replan_every,
            progress=lambda fold, step, loss: progress(
                "planner_cv", fold * steps + step, folds * steps
            ),
            work_dir=work,
        )
        atomic_write_json(self.out / "planner_cv.json", result)
        shutil.rmtree(work)
        mix = result["buckets"]["mix"]
        return f"next-subgoal accuracy {100 * mix['exact_accuracy']:.1f}% over {folds} folds"

    def _stage_executor(self, progress: Progress) -> str:
        cond = self.rl.executor_conditioning
        losses = self.train_executor(cond, progress)
        return f"{cond}-conditioned, loss {losses[0]:.3f} -> {losses[-1]:.3f}"

    @property
    def planner_folder(self) -> Path:
        """The planner the loop runs: RUN/planner_dagger once refined on-policy (the run's
        planner_dagger_rounds), else the SFT'd one in RUN/planner."""
        return self.out / ("planner_dagger" if self.run.planner_dagger_rounds else "planner")

    def loop_planner(self):
        """The planner the loop runs (`planner_folder`), refined first if the run asks for it
        and stopped before (`--until executor`)."""
        from hiroc.train.trained import load_planner

        if self.run.planner_dagger_rounds and not self.done("planner_dagger"):
            self.execute(until="planner_dagger")
        return load_planner(self.planner_folder)

    def _stage_planner_dagger(self, progress: Progress) -> str:
        from hiroc.train.planner_dagger import DaggerSettings, refine_planner
        from hiroc.train.trained import load_executor, load_planner

        rounds = self.run.planner_dagger_rounds
        if rounds == 0:
            return "skipped (planner_dagger_rounds: 0)"
        if not self.rl.uses_planner:
            return f"skipped (the {self.rl.variant} variant runs no planner)"
        settings = DaggerSettings(
            rounds, self.run.planner_dagger_episodes, self.run.planner_dagger_steps
        )
        notes = []

        def log(message: str) -> None:
            notes.append(message)
            progress("planner_dagger", len(notes), rounds)

        refine_planner(
            self.suite,
            load_executor(self.out / "executor"),
            load_planner(self.out / "planner"),
            self._plan_samples(),
            self.planner_cfg,
            self.rl,
            self.run.task_ids,
            settings,
            self.out / "planner_dagger",
            log=log,
        )
        return "; ".join(notes)

    def executor_folder(self, conditioning: str, steps: int | None = None) -> Path:
        """Where the SFT'd executor of a conditioning lives: RUN/executor for the one the
        run's variant starts from, RUN/executor_flat or RUN/executor_subgoal for the other;
        trained for `steps` other than the preset's, that folder's name ends in _STEPS."""
        if conditioning == self.rl.executor_conditioning:
            name = "executor"
        else:
            name = "executor_flat" if conditioning == "instruction" else "executor_subgoal"
        if steps is not None and steps != self.executor_cfg.steps:
            name += f"_{steps}"
        return self.out / name

    def train_executor(
        self,
        conditioning: str,
        progress: Progress | None = None,
        steps: int | None = None,
        keep_every: int = 0,
    ) -> list[float]:
        """SFT of the executor on `conditioning` text (the preset's settings) into its folder;
        resumes a killed run, and a finished one returns its losses without training. `steps`
        other than the preset's trains into a folder of its own (`executor_folder`);
        `keep_every` keeps snapshots along the way (`hiroc.train.loop.fit`)."""
        from hiroc.data import ExecutorDataset
        from hiroc.tokenizer import ActionTokenizer
        from hiroc.train import train_executor

        files = self.demo_files()
        action_tok = ActionTokenizer.load(files[0].parent / "action_stats.json")
        cfg = replace(self.executor_cfg, steps=self.executor_cfg.steps if steps is None else steps)
        _, _, losses = train_executor(
            ExecutorDataset(files, conditioning, cfg.model.chunk),
            action_tok,
            cfg,
            run_dir=self.executor_folder(conditioning, cfg.steps),
            progress=lambda step, loss: progress and progress("executor", step + 1, cfg.steps),
            keep_every=keep_every,
        )
        return losses

    def models(self, executor_dir: Path):
        """The executor in `executor_dir` and, when the variant uses one, the planner."""
        from hiroc.train.trained import load_executor

        planner = self.loop_planner() if self.rl.uses_planner else None
        return load_executor(executor_dir), planner

    def _stage_rl(self, progress: Progress) -> str:
        from hiroc.rl.trainer import train_rl

        executor, planner = self.models(self.out / "executor")
        history = train_rl(
            self.suite,
            executor,
            planner,
            self.rl,
            self.run.task_ids,
            self.out / "rl",
            progress=lambda epoch, row: progress("rl", epoch + 1, self.rl.epochs),
        )
        last = history[-1]
        return f"{len(history)} epochs, rollout success {100 * last['rollout/success']:.1f}%"

    def evaluate(
        self,
        kind: str,
        suite: str | None = None,
        trials: int | None = None,
        perturbations: list[str] | None = None,
        reuse: bool = False,
    ) -> list[dict]:
        """LIBERO's protocol on the `kind` executor ("executor": SFT'd, "system": RL'd), on the
        run's suite or another one (zero-shot); writes eval/<kind>[_<suite>].json, and with
        `perturbations` eval/<same>_perturb.json, each with the settings it was made with.
        `reuse` keeps a file already made with the same settings (how the eval stage resumes).
        Returns what it wrote."""
        from hiroc.evaluation import evaluate_policy, perturbation_eval

        if kind not in EVAL_FOLDERS:
            raise ValueError(f"kind must be one of {', '.join(EVAL_FOLDERS)}, got {kind!r}")
        if trials is None:
            trials = self.eval.trials
        elif isinstance(trials, bool) or not isinstance(trials, int) or trials < 1:
            raise ValueError(f"trials must be a whole number >= 1, got {trials!r}")
        suite = normalize_suite(suite or self.suite)
        name = kind if suite == self.suite else f"{kind}_{suite}"
        tasks = self.run.task_ids
        sampled = self.eval.sampled
        settings = {"suite": suite, "tasks": list(tasks), "trials": trials, "sampled": sampled}
        executor, planner = self.models(self.out / EVAL_FOLDERS[kind])

        def made(part: str, wanted: dict, run: Callable[..., dict]) -> dict:
            path = self.out / "eval" / f"{part}.json"
            if reuse and path.is_file() and (old := read_json(path)).get("settings") == wanted:
                return old
            result = run(suite, executor, planner, self.rl, tasks, trials)
            result = {**result, "kind": part, "settings": wanted}
            atomic_write_json(path, result)
            return result

        results = [made(name, settings, lambda *a: evaluate_policy(*a, sampled=sampled))]
        if perturbations:
            wanted = {**settings, "perturbations": list(perturbations)}
            results.append(
                made(
                    f"{name}_perturb",
                    wanted,
                    lambda *a: perturbation_eval(*a, list(perturbations)),
                )
            )
        return results

    def _stage_eval(self, progress: Progress) -> str:
        (before,) = self.evaluate("executor", reuse=True)
        progress("eval", 1, 2)
        after, *perturbed = self.evaluate(
            "system", perturbations=self.eval.perturbations, reuse=True
        )
        progress("eval", 2, 2)
        notes = [
            f"executor {100 * before['average']:.1f}%",
            f"system {100 * after['average']:.1f}%",
        ]
        if perturbed:
            notes.append(f"{len(self.eval.perturbations)} perturbations")
        return ", ".join(notes)

    def _stage_media(self, progress: Progress) -> str:
        from hiroc.evaluation import case_study, record_episode

        if not self.eval.videos:
            return "skipped (eval.videos: false)"
        executor, planner = self.models(self.out / "rl")
        system = read_json(self.out / "eval" / "system.json")
        written = []
        picks = {}
        for task in system["tasks"]:
            for init, ok in enumerate(task["episodes"]):
                picks.setdefault("success" if ok else "failure", (task["task_id"], init))
        for outcome, (task_id, init) in sorted(picks.items()):
            path = self.out / "videos" / f"{self.suite}_task{task_id}_{outcome}.mp4"
            episode = record_episode(self.suite, executor, planner, self.rl, task_id, init, path)
            written.append(path.name)
            if outcome == "success" or "success" not in picks:
                case_study(episode, self.out / "case_study.png")
        return ", ".join(written)

    def _stage_report(self, progress: Progress) -> str:
        from hiroc.report import write_report

        return str(write_report(self.out))


def _upgrade(config: dict) -> None:
    """A run.json of an older hiroc, in place: a setting that has since moved section (MOVED)
    is dropped where the run records its new place with the same value, or does not record that
    section (eval, which a run's identity leaves out); a moved setting that disagrees stays, so
    the check names it. A setting added since (ADDED) is filled in with the value that does
    what the older hiroc did."""
    from hiroc.config import ADDED, MOVED

    for name, value in ADDED.items():
        section, key = name.split(".")
        if section in config:
            config[section].setdefault(key, value)

    for old, new in MOVED.items():
        (section, key), (new_section, new_key) = old.split("."), new.split(".")
        if key not in config.get(section, {}):
            continue
        if new_section not in config or config[new_section].get(new_key) == config[section][key]:
            del config[section][key]
