"""`hiroc run` end to end on a micro preset, resuming after a stop, and `hiroc eval`."""

import json

import pytest

from hiroc.cli import main
from hiroc.pipeline import STAGES, Run


@pytest.fixture(scope="module")
def micro_run(tmp_path_factory, micro_preset):
    root = tmp_path_factory.mktemp("run")
    preset = micro_preset
    out = root / "run"
    argv = ["run", "--suite", "spatial", "--preset", str(preset), "--out", str(out)]
    assert main([*argv, "--until", "planner"]) == 0  # a run stopped part-way ...
    state = json.loads((out / "run.json").read_text())
    assert list(state["stages"]) == ["demos", "planner_data", "planner"]
    assert main(argv) == 0  # ... continues where it stopped
    return preset, out, argv


def test_every_stage_runs_and_leaves_its_outputs(micro_run):
    _, out, _ = micro_run
    state = json.loads((out / "run.json").read_text())
    assert list(state["stages"]) == list(STAGES)
    assert all(s["done"] for s in state["stages"].values())
    # recorded, rounded to 0.1 s: a micro SFT on a fast machine can round to 0.0
    assert all(state["stages"][s]["train_seconds"] >= 0 for s in ("planner", "executor"))
    for path in ("data", "plan/plan.json", "planner/checkpoint", "planner_cv.json",
                 "executor/checkpoint", "planner_dagger/checkpoint", "rl/checkpoint",
                 "rl/metrics.jsonl", "eval/executor.json", "eval/system.json",
                 "eval/system_perturb.json", "case_study.png", "report.md",
                 "report.html"):  # fmt: skip
        assert (out / path).exists(), path
    system = json.loads((out / "eval/system.json").read_text())
    assert [t["trials"] for t in system["tasks"]] == [2, 2]
    assert 0 <= system["average"] <= 1
    perturbed = json.loads((out / "eval/system_perturb.json").read_text())
    assert list(perturbed["perturbations"]) == ["light:2"] and perturbed["suite"] == "spatial"
    videos = sorted(p.name for p in (out / "videos").glob("*.mp4"))
    assert videos and all(v.startswith("spatial_task") for v in videos)
    report = (out / "report.md").read_text()
    assert "spatial" in report and "case_study.png" in report
    for stage in STAGES:  # the stage table lists every stage, the report's own included
        assert f"| {stage} | yes |" in report, stage


def test_a_finished_run_skips_every_stage(micro_run, capsys):
    _, out, argv = micro_run
    before = (out / "run.json").read_text()
    assert main(argv) == 0
    assert capsys.readouterr().out.count("done already, skipped") == len(STAGES)
    assert (out / "run.json").read_text() == before


def test_a_run_folder_keeps_its_settings(micro_run, tmp_path, capsys):
    from conftest import MICRO

    from hiroc.utils.io import atomic_write_json
    from hiroc.utils.settings import SettingsMismatch

    preset, out, _ = micro_run
    with pytest.raises(SettingsMismatch, match='suite: "spatial" there, "goal" now'):
        Run(out, "goal", str(preset))
    assert main(["run", "--suite", "goal", "--preset", str(preset), "--out", str(out)]) == 2
    assert 'suite: "spatial" there, "goal" now' in capsys.readouterr().err
    # a preset file edited between two runs into one folder
    edited = tmp_path / "edited.yaml"
    edited.write_text(MICRO)
    atomic_write_json(
        tmp_path / "run" / "run.json", Run(tmp_path / "run", "spatial", str(edited)).settings
    )
    edited.write_text(
        MICRO.replace("steps: 3, batch_size: 8}\nexecutor", "steps: 4, batch_size: 8}\nexecutor")
    )
    with pytest.raises(SettingsMismatch, match="config.planner.steps: 3 there, 4 now"):
        Run(tmp_path / "run", "spatial", str(edited))
    # a run.json from before runs recorded their settings: taken with a warning, then recorded
    legacy = tmp_path / "legacy"
    legacy.mkdir()
    atomic_write_json(
        legacy / "run.json", {"suite": "spatial", "preset": str(edited), "stages": {}}
    )
    with pytest.warns(UserWarning, match="records no settings"):
        run = Run(legacy, "spatial", str(edited))
    assert run.state["config"] == run.settings["config"]
    # a run.json of the shape before settings moved section (MOVED) opens as today's
    older = tmp_path / "older"
    settings = Run(older, "spatial", str(edited)).settings
    settings["config"]["rl"]["task_ids"] = settings["config"]["run"]["task_ids"]
    settings["config"]["run"].update(eval_trials=2, videos=True)  # eval: not part of a run's id
    atomic_write_json(older / "run.json", {**settings, "stages": {}})
    run = Run(older, "spatial", str(edited))
    assert run.state["config"] == run.settings["config"]
    settings["config"]["rl"]["task_ids"] = [1]  # RL ran on other tasks than the run names
    atomic_write_json(older / "run.json", {**settings, "stages": {}})
    with pytest.raises(SettingsMismatch, match=r"config.rl.task_ids: \[1\] there"):
        Run(older, "spatial", str(edited))
    # a run.json from before a setting existed (ADDED) records the value that did what it did:
    # no DAgger rounds, which a preset that refines the planner does not match
    unrefined = ["run.planner_dagger_rounds=0", "run.planner_dagger_episodes=64",
                 "run.planner_dagger_steps=300"]  # fmt: skip
    for overrides, error in (([], "planner_dagger_rounds: 0 there, 1 now"), (unrefined, None)):
        before = tmp_path / f"before{len(overrides)}"
        settings = Run(before, "spatial", str(edited), None, overrides).settings
        for key in ("planner_dagger_rounds", "planner_dagger_episodes", "planner_dagger_steps",
                    "demo_noise"):  # fmt: skip
            del settings["config"]["run"][key]
        atomic_write_json(before / "run.json", {**settings, "stages": {}})
        if error:
            with pytest.raises(SettingsMismatch, match=error):
                Run(before, "spatial", str(edited), None, overrides)
        else:
            run = Run(before, "spatial", str(edited), None, overrides)
            assert run.state["config"]["run"]["planner_dagger_rounds"] == 0
            assert run.state["config"]["run"]["demo_noise"] == [0.0, 0.0]  # demos without noise


def test_eval_commands(micro_run, capsys):
    _, out, _ = micro_run
    assert main(["eval", "system", "--run", str(out), "--trials", "1"]) == 0
    table = capsys.readouterr().out
    assert "| system |" in table and "task 1" in table
    assert json.loads((out / "eval/system.json").read_text())["trials_per_task"] == 1
    # another suite: zero-shot, written beside the run's own results
    assert main(["eval", "executor", "--run", str(out), "--suite", "goal", "--trials", "1"]) == 0
    assert "| executor_goal |" in capsys.readouterr().out
    assert json.loads((out / "eval/executor_goal.json").read_text())["suite"] == "goal"
    assert main(["eval", "planner", "--data", str(out / "data"), "--folds", "2",
                 "--config", str(micro_run[0]), "--replan-every", "2"]) == 0  # fmt: skip
    assert "mix" in capsys.readouterr().out
    assert main(["eval", "executor", "--run", str(out / "nothing")]) == 2
    assert main(["eval", "system", "--run", str(out), "--trials", "0"]) == 2
    assert "trials must be a whole number >= 1, got 0" in capsys.readouterr().err


def test_the_eval_stage_keeps_results_made_with_the_same_settings(micro_run, monkeypatch):
    import hiroc.evaluation

    preset, out, _ = micro_run
    assert not (out / "planner_cv").exists()  # the folds' work is gone once the result is in
    run = Run(out, "spatial", str(preset))
    ran_again = lambda *a, **k: pytest.fail("ran again")  # noqa: E731
    monkeypatch.setattr(hiroc.evaluation, "evaluate_policy", ran_again)
    (before,) = run.evaluate("executor", reuse=True)
    assert before == json.loads((out / "eval/executor.json").read_text())
    settings = {"suite": "spatial", "tasks": [0, 1], "trials": 2, "sampled": True}
    assert before["settings"] == settings
