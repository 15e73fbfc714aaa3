"""Every setting in one place. A preset (`tiny`, `small`, `paper`, or a YAML file of the same
shape) has five sections, each read into the dataclass its stage takes:

    run       RunConfig           demos, camera size, the tasks (the one list every stage uses)
    planner   PlannerSftConfig    the planner's model and its SFT
    executor  ExecutorSftConfig   the executor's model, augmentation and SFT
    rl        RlConfig            hierarchical GRPO (every setting documented in docs/rl.md)
    eval      EvalConfig          LIBERO's protocol after SFT and after RL, perturbations, videos

Overrides `SECTION.KEY=VALUE` (`rl.lr=1e-4`, `executor.model.d_model=64`; the value is read as
YAML) apply on top, as `hiroc ... --set` gives them. Unknown keys and values of the wrong type are
errors naming the key, so a typo cannot pass silently. `hiroc config show` prints the resolved
settings; a `hiroc run` folder records them in run.json."""

from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import yaml

from hiroc import _core
from hiroc.envs.perturb import parse_perturbations
from hiroc.rl.config import RlConfig
from hiroc.sim.task_env import NO_NOISE, check_demo_noise

if TYPE_CHECKING:
    from hiroc.train.executor_sft import ExecutorSftConfig
    from hiroc.train.planner_sft import PlannerSftConfig

PRESET_DIR = Path(__file__).resolve().parent / "assets" / "presets"
PRESETS = ("tiny", "small", "paper")


# settings that moved between sections, named in the error a preset of the old shape gets
MOVED = {
    "run.eval_trials": "eval.trials",
    "run.eval_sampled": "eval.sampled",
    "run.perturbations": "eval.perturbations",
    "run.videos": "eval.videos",
    "rl.task_ids": "run.task_ids",
}
# settings added since, with the value that does what an older hiroc did (a run folder it made
# records none of them)
ADDED = {
    "run.planner_dagger_rounds": 0,
    "run.planner_dagger_episodes": 64,
    "run.planner_dagger_steps": 300,
    "run.demo_noise": list(NO_NOISE),
    "executor.action_normalization": "bounds_q99",
}


def _build(cls, values: dict, where: str):
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(values) - names
    if unknown:
        section = where.rpartition(": ")[2]
        moved = [f"{section}.{k} is now {MOVED[f'{section}.{k}']}" for k in sorted(unknown)
                 if f"{section}.{k}" in MOVED]  # fmt: skip
        hint = f" ({'; '.join(moved)})" if moved else ""
        raise ValueError(f"{where}: unknown keys {sorted(unknown)}{hint}; known: {sorted(names)}")
    hints = typing.get_type_hints(cls)
    for key, value in values.items():
        if not _fits(value, hints[key]):
            raise ValueError(f"{where}.{key}: {value!r} is not {_describe(hints[key])}")
    try:
        return cls(**values)
    except ValueError as e:
        raise ValueError(f"{where}: {e}") from e


def _fits(value, hint) -> bool:
    """Whether a YAML value has the field's type (int, float, bool, str, list[...], X | None;
    a dataclass field is built and checked on its own)."""
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        return any(_fits(value, h) for h in typing.get_args(hint))
    if origin is list:
        (item,) = typing.get_args(hint)
        return isinstance(value, list) and all(_fits(v, item) for v in value)
    if hint is type(None):
        return value is None
    if hint is bool:
        return isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if hint is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if hint is str:
        return isinstance(value, str)
    return True


def _describe(hint) -> str:
    names = {bool: "true or false", int: "a whole number", float: "a number", str: "a string"}
    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        return " or ".join(_describe(h) for h in typing.get_args(hint))
    if origin is list:
        return f"a list of {_describe(typing.get_args(hint)[0]).removeprefix('a ')}s"
    if hint is type(None):
        return "null"
    return names.get(hint, getattr(hint, "__name__", str(hint)))


@dataclass
class RunConfig:
    """The `run` section: the suite's tasks every stage works on (demos, RL groups,
    evaluation), the demos and the camera."""

    demos_per_task: int = 50
    camera_size: int = 128
    # DART's noise on the commands the demos execute (position, rotation std; hiroc.data.demos)
    demo_noise: list[float] = field(default_factory=lambda: list(NO_NOISE))
    task_ids: list[int] = field(default_factory=lambda: list(range(_core.TASKS_PER_SUITE)))
    planner_cv_folds: int = 5  # 0: skip the cross-validation
    # the planner's on-policy refinement after the executor's SFT (hiroc.train.planner_dagger):
    # rounds of rollouts of the system, labelled by the tracker, then fine-tuning; 0: none
    planner_dagger_rounds: int = 0
    planner_dagger_episodes: int = 64  # rollouts per round, over the tasks
    planner_dagger_steps: int = 300  # fine-tuning steps per round

    def __post_init__(self) -> None:
        if self.demos_per_task < 1 or self.camera_size < 16:
            raise ValueError("run: demos_per_task must be >= 1 and camera_size >= 16")
        try:
            self.demo_noise = list(check_demo_noise(self.demo_noise))
        except ValueError as e:
            raise ValueError(f"run: {e}") from e
        if self.planner_dagger_rounds < 0:
            raise ValueError(
                f"run: planner_dagger_rounds must be >= 0, got {self.planner_dagger_rounds}"
            )
        if self.planner_dagger_episodes < 1 or self.planner_dagger_steps < 1:
            raise ValueError("run: planner_dagger_episodes and planner_dagger_steps must be >= 1")
        last = _core.TASKS_PER_SUITE - 1
        if not self.task_ids or any(not 0 <= t <= last for t in self.task_ids):
            raise ValueError(f"run: task_ids must be ids in 0..{last}, got {self.task_ids}")


@dataclass
class EvalConfig:
    """The `eval` section: the evaluation of the SFT'd executor and of the RL'd system (LIBERO's
    protocol: the fixed init states, greedy, 10 no-op steps on top of the step limit), the
    LIBERO-Plus perturbations they also run under, and the videos. The episode settings
    (temperature, planner cadence, step limit) are the rl section's, so the evaluation sees the
    policy RL trained."""

    trials: int = 50  # fixed init states per task (LIBERO: all 50)
    sampled: bool = True  # also evaluate sampling at the RL temperature
    perturbations: list[str] = field(default_factory=list)  # e.g. ["camera:3", "light:3"]
    videos: bool = True  # a success and a failure of the RL'd system as captioned mp4s

    def __post_init__(self) -> None:
        if not 1 <= self.trials <= 50:
            raise ValueError(
                f"eval: trials must be in 1..50 (the fixed init states), got {self.trials}"
            )
        try:
            parse_perturbations(self.perturbations)
        except (TypeError, ValueError) as e:
            raise ValueError(f"eval: perturbations: {e}") from e


SECTIONS = ("planner", "executor", "rl", "run", "eval")
SECTION_CLASSES = {"rl": RlConfig, "run": RunConfig, "eval": EvalConfig}


def parse_override(item: str) -> tuple[list[str], object]:
    """`SECTION.KEY=VALUE` -> (["SECTION", "KEY"], VALUE read as YAML)."""
    key, sep, value = item.partition("=")
    path = key.strip().split(".")
    if not sep or len(path) < 2 or not all(path):
        raise ValueError(f"an override is SECTION.KEY=VALUE (e.g. rl.lr=1e-4), got {item!r}")
    if path[0] not in SECTIONS:
        raise ValueError(f"{item!r}: no section {path[0]!r} (sections: {', '.join(SECTIONS)})")
    try:
        parsed = yaml.safe_load(value)
    except yaml.YAMLError as e:
        raise ValueError(f"{item!r}: the value is not valid YAML ({e})") from e
    if isinstance(parsed, str):  # YAML 1.1 reads 1e-4 (no dot) as a string
        for number in (int, float):
            try:
                return path, number(parsed)
            except ValueError:
                pass
    return path, parsed


def _read(name_or_path: str, overrides: Sequence[str]) -> tuple[dict, str]:
    """The preset's YAML document with the overrides applied, and its name for messages."""
    path = PRESET_DIR / f"{name_or_path}.yaml" if name_or_path in PRESETS else Path(name_or_path)
    if not path.is_file():
        raise FileNotFoundError(
            f"no preset {name_or_path!r} (choose {', '.join(PRESETS)} or a YAML file)"
        )
    try:
        doc = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as e:
        raise ValueError(f"{path}: not valid YAML ({e})") from e
    for item in overrides:
        keys, value = parse_override(item)
        node = doc.setdefault(keys[0], {})
        for k in keys[1:-1]:
            node = node.setdefault(k, {})
            if not isinstance(node, dict):
                raise ValueError(f"{item!r}: {k} is a setting, not a section")
        node[keys[-1]] = value
    where = f"{path} with --set {' '.join(overrides)}" if overrides else str(path)
    return doc, where


class MissingSectionError(ValueError):
    """A preset YAML without the section a command needs (a caller may have another source)."""


def load_preset(
    name_or_path: str, kind: str, overrides: Sequence[str] = ()
) -> PlannerSftConfig | ExecutorSftConfig | RlConfig | RunConfig | EvalConfig:
    """The `kind` section (one of SECTIONS) of a preset name or YAML, with
    `SECTION.KEY=VALUE` overrides (those of other sections are checked, then left)."""
    if kind not in SECTIONS:
        raise ValueError(f"kind must be one of {', '.join(SECTIONS)}, got {kind!r}")
    doc, path = _read(name_or_path, overrides)
    if kind not in doc:
        raise MissingSectionError(f"{path}: no '{kind}' section")
    section = dict(doc[kind])
    if kind in SECTION_CLASSES:
        return _build(SECTION_CLASSES[kind], section, f"{path}: {kind}")
    # local: the model sections need torch, which the CLI's --help and parser do not load
    from hiroc.models.executor import Augment, ExecutorConfig
    from hiroc.models.hf_executor import HfExecutorConfig
    from hiroc.models.planner import PlannerConfig
    from hiroc.train.executor_sft import ExecutorSftConfig
    from hiroc.train.planner_sft import PlannerSftConfig

    model_cls, sft_cls = (
        (PlannerConfig, PlannerSftConfig)
        if kind == "planner"
        else (ExecutorConfig, ExecutorSftConfig)
    )
    model = _build(model_cls, section.pop("model", {}), f"{path}: {kind}.model")
    if kind == "executor":
        section["augment"] = _build(
            Augment, section.pop("augment", {}), f"{path}: executor.augment"
        )
        section["hf"] = _build(HfExecutorConfig, section.pop("hf", {}), f"{path}: executor.hf")
    return _build(sft_cls, {**section, "model": model}, f"{path}: {kind}")


def resolved(name_or_path: str, overrides: Sequence[str] = ()) -> dict:
    """Every section of a preset as plain data, defaults filled in: what `hiroc config show`
    prints and a run records."""
    for item in overrides:  # an override of a section the preset lacks is still an error
        parse_override(item)
    return {
        kind: dataclasses.asdict(load_preset(name_or_path, kind, overrides)) for kind in SECTIONS
    }
