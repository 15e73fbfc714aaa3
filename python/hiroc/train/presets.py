"""Training presets (`tiny`, `small`, `paper`, or a YAML file of the same shape) as the SFT
config dataclasses; unknown keys are errors, so a typo in a preset cannot pass silently."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import yaml

from hiroc.models.executor import ExecutorConfig
from hiroc.models.planner import PlannerConfig
from hiroc.rl.config import RlConfig
from hiroc.train.executor_sft import ExecutorSftConfig
from hiroc.train.planner_sft import PlannerSftConfig

PRESET_DIR = Path(__file__).resolve().parent.parent / "assets" / "presets"
PRESETS = ("tiny", "small", "paper")


def _build(cls, values: dict, where: str):
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = set(values) - names
    if unknown:
        raise ValueError(f"{where}: unknown keys {sorted(unknown)}; known: {sorted(names)}")
    return cls(**values)


def load_preset(name_or_path: str, kind: str) -> PlannerSftConfig | ExecutorSftConfig | RlConfig:
    """The `kind` ("planner", "executor" or "rl") section of a preset name or YAML path."""
    if kind not in ("planner", "executor", "rl"):
        raise ValueError(f"kind must be planner, executor or rl, got {kind!r}")
    path = PRESET_DIR / f"{name_or_path}.yaml" if name_or_path in PRESETS else Path(name_or_path)
    if not path.is_file():
        raise FileNotFoundError(
            f"no preset {name_or_path!r} (choose {', '.join(PRESETS)} or a YAML file)"
        )
    try:
        doc = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as e:
        raise ValueError(f"{path}: not valid YAML ({e})") from e
    if kind not in doc:
        raise ValueError(f"{path}: no '{kind}' section")
    section = dict(doc[kind])
    if kind == "rl":
        return _build(RlConfig, section, f"{path}: rl")
    model_cls, sft_cls = (
        (PlannerConfig, PlannerSftConfig)
        if kind == "planner"
        else (ExecutorConfig, ExecutorSftConfig)
    )
    model = _build(model_cls, section.pop("model", {}), f"{path}: {kind}.model")
    return _build(sft_cls, {**section, "model": model}, f"{path}: {kind}")
