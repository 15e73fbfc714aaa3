"""`hiroc serve`: a full env episode over localhost gives the in-process actions, bad requests get
clear errors and the server keeps serving, sessions keep their own planner cadence, the stats
are logged, and the wire format round-trips arrays."""

import logging
import subprocess
import sys
import time

import numpy as np
import pytest

from hiroc.client import PolicyClient, ServerError, pack, run_episode, unpack
from hiroc.data import ExecutorDataset, generate, load_task_demos, planner_samples, task_path
from hiroc.envs import make_env
from hiroc.models.executor import ExecutorConfig
from hiroc.models.planner import PlannerConfig
from hiroc.serve import Policy, PolicyServer, PolicySession, run_folders
from hiroc.tokenizer import ActionTokenizer
from hiroc.train import ExecutorSftConfig, PlannerSftConfig, train_executor, train_planner
from hiroc.train.trained import load_executor, load_planner

SMALL = dict(d_model=32, n_layers=1, n_heads=2)
MAX_STEPS = 40


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """A planner and a subgoal executor, briefly trained on 32px demos of task 0."""
    root = tmp_path_factory.mktemp("serve")
    generate("spatial", 1, root / "data", task_ids=[0], camera_size=32)
    demos = task_path(root / "data", "spatial", 0)
    samples = planner_samples(load_task_demos(demos), replan_every=2)
    train_planner(samples, PlannerSftConfig(model=PlannerConfig(**SMALL), steps=2),
                  run_dir=root / "planner")  # fmt: skip
    train_executor(
        ExecutorDataset([demos], "subgoal"),
        ActionTokenizer.load(demos.parent / "action_stats.json"),
        ExecutorSftConfig(model=ExecutorConfig(**SMALL), steps=2),
        run_dir=root / "executor",
    )
    return root


@pytest.fixture(scope="module")
def policy(runs):
    executor, planner = load_executor(runs / "executor"), load_planner(runs / "planner")
    return Policy(executor, planner, replan_every=2, temperature=1.6, greedy=False)


@pytest.fixture(scope="module")
def server(policy):
    with PolicyServer(policy, port=0, log_every=0.05) as s:
        yield s


def observation(seed=0, size=32):
    rng = np.random.default_rng(seed)
    return {
        "agentview": rng.integers(0, 256, (size, size, 3), dtype=np.uint8),
        "eye_in_hand": rng.integers(0, 256, (size, size, 3), dtype=np.uint8),
        "proprio": rng.normal(size=8).astype(np.float32),
        "instruction": "pick up the black bowl and place it on the plate",
    }


def test_a_full_episode_over_localhost_gives_the_in_process_actions(policy, server):
    env = make_env("spatial", task_id=0, camera_size=32)
    local = run_episode(env, PolicySession(policy), init_state=2, seed=5, max_steps=MAX_STEPS)
    with PolicyClient(server.url) as client:
        assert client.metadata["image_size"] == 32 and client.metadata["planner"]
        remote = client.run_episode(env, init_state=2, seed=5, max_steps=MAX_STEPS)
    assert remote["steps"] == local["steps"] > 0
    np.testing.assert_array_equal(remote["actions"], local["actions"])
    assert remote["subgoals"] == local["subgoals"]
    assert remote["success"] == local["success"]


def test_bad_requests_get_clear_errors_and_the_server_keeps_serving(server):
    cases = {
        "missing field(s): proprio": {k: v for k, v in observation().items() if k != "proprio"},
        "agentview must be a uint8 array of shape (32, 32, 3), got uint8 (64, 64, 3)": {
            **observation(),
            "agentview": observation(size=64)["agentview"],
        },
        "eye_in_hand must be a uint8 array": {
            **observation(),
            "eye_in_hand": observation()["eye_in_hand"].astype(np.float32),
        },
        "NaN or inf": {**observation(), "proprio": np.full(8, np.nan, np.float32)},
        "instruction must be a non-empty string": {**observation(), "instruction": ""},
        "an observation is a map": [1, 2, 3],
    }
    with PolicyClient(server.url) as client:
        for message, request in cases.items():
            reply = client.request(request)
            assert set(reply) == {"error"} and message in reply["error"], reply
        client._ws.send(b"\xc1 not msgpack")  # undecodable bytes
        assert "error" in unpack(client._ws.recv(timeout=30))
        with pytest.raises(ServerError, match="missing field"):
            client.act({"instruction": "x"})
        reply = client.act(observation())  # the session is still served
        assert reply["actions"].shape == (8, 7) and reply["actions"].dtype == np.float32


def test_each_session_keeps_its_own_planner_cadence(server):
    with PolicyClient(server.url) as a, PolicyClient(server.url) as b:
        a.reset(1)
        b.reset(1)
        replans = [a.act(observation())["replanned"] for _ in range(3)]
        assert replans == [True, False, True]  # replan_every 2
        assert b.act(observation())["replanned"]  # b's first call, whatever a did


def test_requests_per_second_and_latency_are_logged(server, caplog):
    with caplog.at_level(logging.INFO, logger="hiroc.serve"), PolicyClient(server.url) as client:
        for _ in range(3):
            client.act(observation())
        for _ in range(200):  # the stats thread logs every 0.05 s
            if any("req/s" in r.getMessage() for r in caplog.records):
                break
            time.sleep(0.05)
    line = next(r.getMessage() for r in caplog.records if "req/s" in r.getMessage())
    assert "latency p50" in line and "ms" in line


def test_the_wire_format_round_trips_arrays():
    message = {"a": np.arange(6, dtype=np.int64).reshape(2, 3), "b": np.float32(1.5), "s": "x"}
    back = unpack(pack(message))
    np.testing.assert_array_equal(back["a"], message["a"])
    assert back["a"].dtype == np.int64 and back["b"] == 1.5 and back["s"] == "x"
    with pytest.raises(TypeError, match="numbers only"):
        pack({"o": np.array(["text"], dtype=object)})


def test_a_subgoal_executor_needs_a_planner(runs):
    with pytest.raises(ValueError, match="needs a planner"):
        Policy(load_executor(runs / "executor"))


def test_a_run_folder_serves_its_rl_executor_and_planner(runs, tmp_path):
    import json
    import shutil

    from hiroc.pipeline import Run

    run = tmp_path / "run"

    def record(variant: str, overrides: list[str]) -> None:  # the run.json `hiroc run` writes
        (run / "run.json").unlink(missing_ok=True)  # a Run checks an existing record
        settings = Run(run, "spatial", "tiny", variant, overrides).settings
        (run / "run.json").write_text(json.dumps({**settings, "stages": {}}))

    shutil.copytree(runs / "executor", run / "executor")
    shutil.copytree(runs / "planner", run / "planner")
    record("hiroc", ["rl.replan_every=4", "run.planner_dagger_rounds=1"])
    with pytest.raises(ValueError, match="planner_dagger stage has not run yet"):
        run_folders(run)  # the refined planner the loop runs is not there yet
    record("hiroc", ["rl.replan_every=4"])
    executor, planner, replan_every = run_folders(run)
    assert (executor, planner) == (run / "executor", run / "planner")
    assert replan_every == 4  # the run's override, not the preset's 1
    shutil.copytree(runs / "executor", run / "rl")  # RL has run: its executor is served
    assert run_folders(run)[0] == run / "rl"
    record("no-planner", [])
    assert run_folders(run)[1:] == (None, 1)


def test_cli_serve_refuses_a_folder_that_is_not_a_run(tmp_path, capsys):
    from hiroc.cli import main

    assert main(["serve", "--run", str(tmp_path)]) == 2
    assert "no run.json" in capsys.readouterr().err
    assert main(["serve"]) == 2
    assert "nothing to serve" in capsys.readouterr().err


def test_cli_serves_a_trained_system(runs):
    cmd = [sys.executable, "-m", "hiroc", "serve", "--executor", str(runs / "executor"),
           "--planner", str(runs / "planner"), "--port", "0", "--replan-every", "3"]  # fmt: skip
    with subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) as proc:
        try:
            line = proc.stdout.readline()
            assert " on ws://" in line, line + proc.stderr.read()
            with PolicyClient(line.rsplit(" on ", 1)[1].strip()) as client:
                assert client.metadata["replan_every"] == 3 and client.metadata["greedy"]
                first, second = client.act(observation()), client.act(observation())
            np.testing.assert_array_equal(first["actions"], second["actions"])  # greedy
        finally:
            proc.terminate()
