"""The benchmark scripts run (at smoke sizes) and print their table; no timing is asserted."""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_kernel_benchmark_quick_runs():
    res = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "kernels.py"), "--quick"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert "hiroc fused C++ fwd+bwd" in res.stdout
    assert "tokenizer" in res.stdout and "memcpy" in res.stdout


@pytest.mark.slow
def test_sim_benchmark_quick_runs():
    res = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "sim.py"), "--quick"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert "random steps/s" in res.stdout and "machine:" in res.stdout
    for suite in ("spatial", "object", "goal", "long"):
        assert suite in res.stdout


@pytest.mark.slow
def test_env_throughput_benchmark_quick_runs():
    res = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "env_throughput.py"), "--quick"],
        capture_output=True,
        text=True,
        check=True,
    )
    out = res.stdout
    assert "machine:" in out and "LP_NUM_THREADS" in out
    for row in ("physics only", "render only", "step + render", "thread scaling", "RSS, 64-env"):
        assert row in out, row
    assert "LIBERO OffScreenRenderEnv" in out and "reference: skipped" in out


@pytest.mark.slow
def test_rollout_benchmark_quick_runs():
    res = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "rollout.py"), "--quick"],
        capture_output=True,
        text=True,
        check=True,
    )
    out = res.stdout
    for row in ("env: physics + rendering", "planner", "executor", "reference: bare env pool"):
        assert row in out, row
    assert "env + render share" in out


@pytest.mark.slow
def test_sft_benchmark_quick_runs():
    res = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "sft.py"), "--quick"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert "train samples/s" in res.stdout
    assert "planner" in res.stdout and "executor" in res.stdout
