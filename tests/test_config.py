"""One config: presets read into the stages' dataclasses, `SECTION.KEY=VALUE` overrides on top,
`hiroc config show`, and the CLI taking its defaults from the preset instead of its own."""

import pytest
import yaml

from hiroc.cli import main
from hiroc.config import SECTIONS, load_preset, parse_override, resolved


def test_overrides_reach_the_dataclasses_and_leave_the_rest():
    base = load_preset("small", "rl")
    rl = load_preset("small", "rl", ["rl.lr=1e-4", "rl.variant=no-global", "planner.steps=7"])
    assert rl.lr == 1e-4 and rl.variant == "no-global" and rl.group_size == base.group_size
    ex = load_preset("tiny", "executor", ["executor.model.d_model=48", "executor.augment.shift=0"])
    assert ex.model.d_model == 48 and ex.augment.shift == 0.0
    assert load_preset("tiny", "planner", ["planner.steps=7"]).steps == 7


@pytest.mark.parametrize(
    "item, message",
    [
        ("lr=1e-4", "an override is SECTION.KEY=VALUE"),
        ("rl.lr", "an override is SECTION.KEY=VALUE"),
        ("exe.lr=1", "no section 'exe'"),
        ("rl.lrr=1", r"unknown keys \['lrr'\]"),
        ("rl.lr=fast", "rl.lr: 'fast' is not a number"),
        ("rl.lr.x=1", "lr is a setting, not a section"),
        ("rl.group_size=[1", "not valid YAML"),
        ("run.planner_dagger_rounds=-1", "planner_dagger_rounds must be >= 0"),
        ("run.planner_dagger_steps=0", "planner_dagger_steps must be >= 1"),
    ],
)
def test_a_bad_override_is_named(item, message):
    with pytest.raises(ValueError, match=message):
        load_preset("tiny", "run" if item.startswith("run.") else "rl", [item])


def test_yaml_numbers_without_a_dot_are_numbers():
    assert parse_override("rl.lr=1e-4") == (["rl", "lr"], 1e-4)
    assert parse_override("rl.epochs=3") == (["rl", "epochs"], 3)
    assert parse_override("rl.variant=tgrpo") == (["rl", "variant"], "tgrpo")


def test_config_show_prints_every_resolved_section(capsys):
    assert main(["config", "show", "--preset", "small", "--set", "rl.lr=3e-5"]) == 0
    shown = yaml.safe_load(capsys.readouterr().out)
    assert list(shown) == list(SECTIONS)
    assert shown == resolved("small", ["rl.lr=3e-5"]) and shown["rl"]["lr"] == 3e-5
    assert main(["config", "show", "--section", "run"]) == 0
    assert list(yaml.safe_load(capsys.readouterr().out)) == ["run"]
    assert main(["config", "show", "--set", "rl.nope=1"]) == 2
    assert "unknown keys ['nope']" in capsys.readouterr().err


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    from hiroc.data import generate

    out = tmp_path_factory.mktemp("demos")
    generate("spatial", 1, out, task_ids=[0], camera_size=32)
    return out


def test_data_plan_takes_the_presets_cadence(demos, tmp_path, capsys):
    def samples(*args: str) -> int:
        out = tmp_path / str(len(list(tmp_path.iterdir())))
        assert main(["data", "plan", "--demos", str(demos), "--out", str(out), *args]) == 0
        return int(capsys.readouterr().out.split()[0])

    assert load_preset("tiny", "rl").replan_every != load_preset("paper", "rl").replan_every
    every_call, paper = samples("--config", "tiny"), samples("--config", "paper")
    assert every_call > paper  # asked at every call: more queries to learn from
    assert samples("--replan-every", "20") == paper


def test_a_run_records_its_overrides(tmp_path):
    from hiroc.pipeline import Run

    run = Run(tmp_path / "run", "spatial", "tiny", overrides=["rl.lr=1e-4", "eval.trials=5"])
    assert run.rl.lr == 1e-4 and run.eval.trials == 5
    assert run.settings["overrides"] == ["rl.lr=1e-4", "eval.trials=5"]
    assert run.settings["config"]["rl"]["lr"] == 1e-4


def test_a_setting_that_moved_section_says_where_it_went():
    with pytest.raises(ValueError, match=r"run.eval_trials is now eval.trials"):
        load_preset("tiny", "run", ["run.eval_trials=5"])
    with pytest.raises(ValueError, match=r"rl.task_ids is now run.task_ids"):
        load_preset("tiny", "rl", ["rl.task_ids=[0]"])
    assert load_preset("tiny", "eval", ["eval.trials=5"]).trials == 5
    with pytest.raises(ValueError, match="eval: perturbations"):
        load_preset("tiny", "eval", ["eval.perturbations=[wind:3]"])
    with pytest.raises(ValueError, match="eval: trials must be in 1..50"):
        load_preset("tiny", "eval", ["eval.trials=51"])
