"""The experiment scripts run end to end at micro sizes and write their results pages (into a
temporary folder, not docs/results)."""

import json
import subprocess
import sys

import pytest
from conftest import ROOT

from hiroc.cli import main


def run_script(name: str, *args: str) -> str:
    cmd = [sys.executable, str(ROOT / "experiments" / name), *args]
    res = subprocess.run(cmd, capture_output=True, text=True)
    assert res.returncode == 0, res.stderr[-3000:]
    return res.stdout


@pytest.mark.slow
def test_ablations_compare_variants_from_one_run(tmp_path, micro_preset):
    run = tmp_path / "run"
    argv = ["run", "--suite", "spatial", "--preset", str(micro_preset), "--out", str(run)]
    assert main([*argv, "--until", "executor"]) == 0
    out = run_script(
        "ablations.py", "--run", str(run), "--name", "micro", "--results", str(tmp_path / "res"),
        "--variants", "hiroc", "no-planner", "--epochs", "1", "--eval-every", "1",
    )  # fmt: skip
    assert "| hiroc |" in out and "| no-planner |" in out
    curves = json.loads((tmp_path / "res" / "micro.json").read_text())
    for variant in ("hiroc", "no-planner"):
        first, *epochs = curves[variant]
        assert first["env_steps"] == 0 and "eval/success" in first  # the SFT starting point
        assert len(epochs) == 1 and "rollout/success" in epochs[0]
    assert (run / "executor_flat" / "checkpoint").is_dir()  # no-planner's flat executor
    assert (tmp_path / "res" / "micro.png").stat().st_size > 0
    assert "![curves](micro.png)" in (tmp_path / "res" / "micro.md").read_text()
    # --epochs 0: the SFT starting points alone (cached from the run above), no RL
    out = run_script(
        "ablations.py", "--run", str(run), "--name", "start", "--results", str(tmp_path / "res"),
        "--variants", "no-align", "--epochs", "0",
    )  # fmt: skip
    assert "| no-align | - | - | - |" in out
    (start,) = json.loads((tmp_path / "res" / "start.json").read_text())["no-align"]
    assert start["env_steps"] == 0 and "eval/success" in start


@pytest.mark.slow
def test_planner_accuracy_reports_every_suite_asked(tmp_path, micro_preset):
    out = run_script(
        "planner_accuracy.py", "--suites", "spatial", "--tasks", "0", "1",
        "--demos-per-task", "2", "--size", "32", "--config", str(micro_preset), "--folds", "2",
        "--work", str(tmp_path / "work"), "--results", str(tmp_path / "res"), "--name", "cv",
    )  # fmt: skip
    assert "| spatial | 4 |" in out  # 2 tasks x 2 demos held out across the folds
    result = json.loads((tmp_path / "res" / "cv.json").read_text())
    assert result["spatial"]["folds"] == 2 and result["spatial"]["tasks_without_demos"] == []
    page = (tmp_path / "res" / "cv.md").read_text()
    assert "## spatial" in page and "--tasks 0 1" in page


@pytest.mark.slow
def test_rl_lift_pairs_every_run_with_its_start(tmp_path, micro_preset):
    run = tmp_path / "run"
    # made with an override: the script must reopen the run with it
    argv = ["run", "--suite", "spatial", "--preset", str(micro_preset), "--out", str(run),
            "--set", "rl.clip_high=0.3"]  # fmt: skip
    assert main([*argv, "--until", "executor"]) == 0
    notes = tmp_path / "notes.md"
    notes.write_text("Reading: within noise at this size.\n")
    res = tmp_path / "res"
    common = ["--run", str(run), "--name", "lift", "--results", str(res), "--env-steps", "10",
              "--trials", "1", "--notes", str(notes)]  # fmt: skip
    run_script("rl_lift.py", *common, "--variants", "hiroc", "no-global", "--seeds", "0")
    run_script("rl_lift.py", *common, "--variants", "hiroc", "--seeds", "1")  # adds to the page
    run_script("rl_lift.py", *common, "--variants", "hiroc", "--seeds", "0",
               "--set", "temperature=0.5", "--label", "T=0.5")  # fmt: skip
    page = (res / "lift.md").read_text()
    assert "| hiroc |" in page and "| no-global |" in page
    assert "--variants hiroc --seeds 0 1" in page and "--variants no-global --seeds 0" in page
    assert "| no-global | " in page.split("Each variant against hiroc")[1]  # the paired test
    assert "Reading: within noise at this size." in page
    summary = json.loads((res / "lift.json").read_text())
    assert sorted(summary["runs"]) == ["T=0.5_s0", "hiroc_s0", "hiroc_s1", "no-global_s0"]
    # the start's sampled rate at each run's temperature: one more start for T=0.5
    assert sorted(summary["starts"]) == ["executor_planner", "executor_planner_T0.5"]
    assert summary["starts"]["executor_planner_T0.5"]["temperature"] == 0.5
    assert "| T=0.5 |" in page
    for r in summary["runs"].values():
        assert r["history"][-1]["env_steps"] >= 10  # the budget, not the preset's epochs
        assert 0 <= r["mcnemar"]["p_value"] <= 1
    assert (res / "lift.png").stat().st_size > 0


@pytest.mark.slow
def test_imitation_and_the_scripts_that_read_its_runs_report_on_one_run(tmp_path, micro_preset):
    res = tmp_path / "res"
    notes = tmp_path / "notes.md"
    notes.write_text("What the table shows.\n")
    out = run_script(
        "imitation.py", "--suites", "spatial", "--preset", str(micro_preset), "--trials", "1",
        "--runs", str(tmp_path / "runs"), "--results", str(res), "--name", "imit",
        "--notes", str(notes), "--tasks", "0", "1", "--set", "executor.seed=1",
    )  # fmt: skip
    page = (res / "imit.md").read_text()
    assert "What the table shows." in page
    assert "--tasks 0 1 --set executor.seed=1 --name imit --notes" in page
    # the override reaches the run (recorded there, so the scripts below open it with it)
    run_json = json.loads((tmp_path / "runs" / "spatial" / "run.json").read_text())
    assert run_json["overrides"] == ["executor.seed=1"]
    assert "--policies" not in page  # all of them: the default
    for policy in ("hiroc", "SFT planner", "oracle", "flat"):
        assert policy in page, policy
    assert "spatial" in out and (res / "imit.json").is_file()
    # the micro preset refines its planner: the SFT one is measured beside, and each round shown
    spatial = json.loads((res / "imit.json").read_text())["spatial"]
    assert set(spatial["results"]) == {"hiroc", "sft-planner", "oracle", "flat"}
    assert [r["round"] for r in spatial["dagger"]] == [0]
    assert "closed-loop accuracy" in page
    assert "hiroc against sft-planner" in page and "exact McNemar p" in page
    # the flat executor alone, on another run of the same demos: only the demos and its SFT
    # run, and its evaluation joins the page beside the others
    flat_runs = tmp_path / "flat_runs"
    run_script(
        "imitation.py", "--suites", "spatial", "--preset", str(micro_preset), "--trials", "1",
        "--runs", str(flat_runs), "--data", str(tmp_path / "runs" / "spatial" / "data"),
        "--results", str(res), "--name", "imit", "--tasks", "0", "1", "--policies", "flat",
    )  # fmt: skip
    assert sorted(p.name for p in (flat_runs / "spatial").iterdir() if p.is_dir()) == [
        "data", "eval", "executor_flat"
    ]  # fmt: skip
    again = json.loads((res / "imit.json").read_text())["spatial"]
    assert set(again["results"]) == {"hiroc", "sft-planner", "oracle", "flat"}
    assert again["results"]["hiroc"] == spatial["results"]["hiroc"]
    assert again["dagger"] == spatial["dagger"]
    assert "flat executor SFT" in again["seconds"] and "planner SFT" in again["seconds"]
    # the curve of success against SFT steps, on the same run: 4 steps (the preset's 3), kept
    # every 2, each snapshot evaluated with the planner and the oracle; the preset's run beside
    run_script(
        "sft_curve.py", "--run", str(tmp_path / "runs" / "spatial"), "--steps", "4",
        "--keep-every", "2", "--givers", "planner", "oracle", "--trials", "1",
        "--results", str(res), "--name", "curve",
    )  # fmt: skip
    curve = json.loads((res / "curve.json").read_text())
    assert {g: sorted(c, key=int) for g, c in curve["curves"].items()} == {
        "planner": ["2", "4"], "oracle": ["2", "4"]
    }  # fmt: skip
    assert sorted(curve["reference"]) == ["oracle", "planner"]
    assert curve["preset_steps"] == 3 and curve["train_seconds"] > 0
    page = (res / "curve.md").read_text()
    assert "| 2 (of 4) |" in page and "| 3 (the preset's run) |" in page
    assert "executor SFT seed 1;" in page  # the run's own seed, not the default 0
    assert "planner, step 4 against step 2" in page and "exact McNemar p" in page
    assert (tmp_path / "runs" / "spatial" / "executor_4" / "snapshots" / "step_000002").is_dir()
    assert (res / "curve.png").stat().st_size > 0
    with pytest.raises(AssertionError, match="must divide"):
        run_script("sft_curve.py", "--run", str(tmp_path), "--steps", "5", "--keep-every", "2")
    # closed-loop chunk use on the same run: the whole chunk is imitation.py's own evaluation
    run_script(
        "chunk_execution.py", "--run", str(tmp_path / "runs" / "spatial"), "--actions", "8", "3",
        "--givers", "planner", "oracle", "--trials", "1", "--results", str(res), "--name", "chunk",
    )  # fmt: skip
    chunk = json.loads((res / "chunk.json").read_text())
    assert {g: sorted(c, key=int) for g, c in chunk["runs"].items()} == {
        "planner": ["3", "8"], "oracle": ["3", "8"]
    }  # fmt: skip
    assert chunk["runs"]["oracle"]["8"] == spatial["results"]["oracle"]
    page = (res / "chunk.md").read_text()
    assert "| 8 (the whole chunk) |" in page and "oracle, 3 actions per call against" in page
    assert "executor SFT seed 1;" in page
    with pytest.raises(AssertionError, match="1..8"):
        run_script(
            "chunk_execution.py", "--run", str(tmp_path / "runs" / "spatial"), "--actions", "9"
        )
    # runs compared on the same episodes: here the run against itself, nothing gained or lost,
    # and no spread over the three
    three = [str(tmp_path / "runs" / "spatial")] * 3
    run_script(
        "compare_runs.py", "--runs", *three, "--labels", "first", "second", "third",
        "--trials", "1", "--results", str(res), "--name", "cmp",
    )  # fmt: skip
    cmp = json.loads((res / "cmp.json").read_text())
    assert cmp["results"]["oracle"] == [spatial["results"]["oracle"]] * 3
    assert cmp["executor_seeds"] == [1, 1, 1]
    page = (res / "cmp.md").read_text()
    assert "oracle, second against first: 0 episodes gained, 0 lost" in page
    assert "oracle, third against first: 0 episodes gained, 0 lost" in page
    assert "oracle, over the 3 runs: mean" in page and "standard deviation 0.0 points" in page
    assert "| spatial task | planner, first |" in page and "| planner, third |" in page
    assert '--labels "first" "second" "third"' in page and "executor SFT seeds 1, 1, 1" in page
    with pytest.raises(AssertionError, match="as many --labels"):
        run_script("compare_runs.py", "--runs", *three, "--labels", "a", "b")
    # (reference, variant) pairs, one per seed: each variant against its own reference
    run_script(
        "compare_runs.py", "--runs", *three, three[0], "--labels", "a0", "b0", "a1", "b1",
        "--paired", "--trials", "1", "--results", str(res), "--name", "pairs",
    )  # fmt: skip
    page = (res / "pairs.md").read_text()
    assert "oracle, b0 against a0: 0 episodes gained" in page and "oracle, b1 against a1" in page
    assert "oracle, over the 2 pairs: references" in page and "(+0.0, +0.0)" in page
    assert "oracle, variants, over the 2 runs: mean" in page  # each side's spread
    assert "b0 against a1" not in page and " --paired --name pairs" in page
    with pytest.raises(AssertionError, match="pairs, got 3 runs"):
        run_script("compare_runs.py", "--runs", *three, "--labels", "a", "b", "c", "--paired")
    with pytest.raises(AssertionError, match="has not evaluated the planner on 2 init states"):
        run_script("compare_runs.py", "--runs", *three[:2], "--labels", "a", "b", "--trials", "2")


def test_crossing_extrapolates_on_log_steps():
    sys.path.insert(0, str(ROOT / "experiments"))
    from sft_curve import crossing

    assert crossing([(1000, 0.5), (2000, 0.6)], 0.8) == 8000  # +10 points per doubling
    assert crossing([(1000, 0.6), (2000, 0.5)], 0.8) is None and crossing([(1, 0.5)], 0.8) is None
    assert crossing([(1500, 0.5), (3000, 0.5), (4500, 0.502)], 0.85) is None  # nearly flat


@pytest.mark.slow
def test_planner_dagger_measures_the_refined_planner_against_the_sft_one(tmp_path, micro_preset):
    run = tmp_path / "run"
    argv = ["run", "--suite", "spatial", "--preset", str(micro_preset), "--out", str(run)]
    assert main([*argv, "--until", "executor"]) == 0
    res = tmp_path / "res"
    notes = tmp_path / "notes.md"
    notes.write_text("What the table shows.\n")
    args = [
        "--run", str(run), "--name", "dag", "--rounds", "1", "--episodes", "2", "--steps", "2",
        "--trials", "1", "--results", str(res), "--notes", str(notes),
    ]  # fmt: skip
    out = run_script("planner_dagger.py", *args)
    assert "| SFT planner |" in out and "| refined, seed 0 |" in out and "| oracle" in out
    summary = json.loads((res / "dag.json").read_text())
    (rounds,) = summary["refined"]["0"]["rounds"]
    assert rounds["episodes"] == 2 and rounds["queries"] > 0
    assert (run / "dagger" / "dag" / "s0" / "checkpoint").exists()
    page = (res / "dag.md").read_text()
    assert "McNemar" in page and "--rounds 1" in page and "What the table shows." in page
    before = (run / "dagger" / "dag" / "s0" / "eval.json").read_text()
    run_script("planner_dagger.py", *args)  # a rerun reads every result back
    assert (run / "dagger" / "dag" / "s0" / "eval.json").read_text() == before
