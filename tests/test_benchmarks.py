"""The benchmark scripts run at smoke sizes and write `--json` records whose numbers mean what the
page says: every ratio is positive and finite and was taken against a reference measured in the
same run. docs/results/benchmarks.md is what the committed records give. No timing is asserted."""

import json
import math
import subprocess
import sys

import pytest
from conftest import ROOT

from hiroc.tasks import SUITES


def quick_record(script: str, tmp_path, *args: str) -> dict:
    """The record `benchmarks/<script> --quick --json PATH` writes (raises if the script fails)."""
    path = tmp_path / "record.json"
    cmd = [sys.executable, str(ROOT / "benchmarks" / script), "--quick", "--json", str(path), *args]
    subprocess.run(cmd, capture_output=True, text=True, check=True)
    record = json.loads(path.read_text())
    assert record["quick"] is True and record["machine"] and record["date"]
    columns, rows = record["table"]["columns"], record["table"]["rows"]
    assert rows and all(len(row) == len(columns) for row in rows)
    return record


def assert_measured_ratios(record: dict) -> None:
    """Each ratio is positive and finite, and its reference ran: a positive, finite measurement
    of it is in the same record."""
    assert record["ratios"]
    for ratio in record["ratios"]:
        assert math.isfinite(ratio["value"]) and ratio["value"] > 0, ratio
        reference = record["references"][ratio["reference"]]
        assert math.isfinite(reference["value"]) and reference["value"] > 0, ratio


@pytest.mark.slow
def test_kernel_benchmark_ratios(tmp_path):
    record = quick_record("kernels.py", tmp_path)
    assert_measured_ratios(record)
    names = [r["name"] for r in record["ratios"]]
    assert names[0] == "tokenizer, 1 thread(s)" and "ppo loss fwd+bwd time" in names
    # the fused kernel computes the reference's loss and gradient
    assert record["loss_rel_err"] < 1e-5 and record["grad_rel_err"] < 1e-5


@pytest.mark.slow
def test_sim_benchmark_ratios_are_rates_over_targets(tmp_path):
    record = quick_record("sim.py", tmp_path)
    rows = record["rows_by_suite"]
    assert [r["suite"] for r in rows] == list(SUITES)
    for r in rows:
        for key in ("random_steps_per_s", "expert_steps_per_s", "world_step_per_s"):
            assert math.isfinite(r[key]) and r[key] > 0, (r["suite"], key)
        assert r["expert_episodes"] > 0
    ratios = {r["name"]: r["value"] for r in record["ratios"]}
    targets = {r["suite"]: r for r in rows if r["target"]}
    assert set(targets) == {"spatial", "long"}
    for suite, r in targets.items():
        assert ratios[f"{suite} random steps/s"] == r["random_steps_per_s"] / r["target"]


@pytest.mark.slow
def test_env_throughput_benchmark_ratios(tmp_path):
    record = quick_record("env_throughput.py", tmp_path)
    assert_measured_ratios(record)
    # --quick leaves LIBERO out, and then claims no ratio against it
    assert record["reference"] is None and "skipped" in record["reference_skipped"]
    assert [r["reference"] for r in record["ratios"]] == ["the same pool on 1 thread"]
    assert {(r["envs"], r["threads"]) for r in record["rates"]} == {
        (n, t) for n in (1, 8, 32) for t in (1, 2)
    }
    assert 0 < record["memory"]["VmRSS"] <= record["memory"]["VmHWM"]


@pytest.mark.slow
def test_rollout_benchmark_ratios(tmp_path):
    record = quick_record("rollout.py", tmp_path)
    assert_measured_ratios(record)
    assert record["references"].keys() == {"bare env pool, same envs and renders"}
    shares = record["shares"]
    assert shares.keys() == {"env", "planner", "executor"}
    assert all(0 < s < 1 for s in shares.values()) and sum(shares.values()) <= 1


@pytest.mark.slow
def test_rollout_overlap_probe_times_both_loops(tmp_path):
    record = quick_record("rollout.py", tmp_path, "--overlap")
    assert_measured_ratios(record)
    assert record["benchmark"] == "rollout_overlap" and record["calls"] >= 2
    assert record["serial_seconds"] > 0 and record["pipelined_seconds"] > 0


@pytest.mark.slow
def test_sft_benchmark_ratios(tmp_path):
    record = quick_record("sft.py", tmp_path)
    assert_measured_ratios(record)
    assert [r["name"] for r in record["ratios"]] == [
        "executor tiny 32 px, train",
        "executor small 32 px, train",
    ]


def test_results_page_is_what_the_records_give():
    done = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "page.py"), "--check"],
        capture_output=True,
        text=True,
    )
    assert done.returncode == 0, done.stderr
    records = sorted((ROOT / "docs" / "results" / "benchmarks").glob("*.json"))
    assert {json.loads(p.read_text())["benchmark"] for p in records} == {
        "kernels",
        "sim",
        "env_throughput",
        "rollout",
        "rollout_overlap",
        "sft",
        "two_jobs",
    }


@pytest.mark.slow
def test_serve_benchmark_ratio(tmp_path):
    record = quick_record("serve.py", tmp_path)
    assert_measured_ratios(record)
    assert [r["name"] for r in record["ratios"]] == ["latency p50, localhost / in process"]


@pytest.mark.slow
def test_hf_memory_benchmark_runs(tmp_path):
    pytest.importorskip("transformers")
    record = quick_record("hf_memory.py", tmp_path)
    phases = [row[0] for row in record["table"]["rows"]]
    assert phases == ["weights", "rollout call (peak)", "update step (peak)", "+ frozen planner"]


@pytest.mark.slow
def test_two_jobs_benchmark_ratio(tmp_path):
    record = quick_record("two_jobs.py", tmp_path)
    assert_measured_ratios(record)
    assert [r["name"] for r in record["ratios"]] == ["two at once / alone (now)"]


def test_the_machine_line_names_the_cpu_generation_and_its_vector_units():
    from hiroc import __version__
    from hiroc.utils.machine import cpu_name, describe

    epyc = "processor\t: 0\nvendor_id\t: AuthenticAMD\ncpu family\t: 26\nmodel\t\t: 2\n"
    epyc += "model name\t: AMD EPYC\nflags\t\t: fpu avx2 avx512f avx512_bf16\n\nprocessor\t: 1\n"
    assert cpu_name(epyc) == "AMD EPYC (family 26, model 2; AVX-512, bf16)"
    older = "cpu family\t: 23\nmodel\t\t: 49\nmodel name\t: AMD EPYC\nflags\t\t: fpu avx2\n"
    assert cpu_name(older) == "AMD EPYC (family 23, model 49; AVX2)"
    assert cpu_name("model name\t: Some CPU\n") == "Some CPU"
    assert cpu_name("processor\t: 0\n") is None
    assert describe("torch x").endswith(f"cores, torch x, hiroc {__version__}")
