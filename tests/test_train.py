"""Training runs: presets, checkpoints written whole, and a killed run that resumes exactly."""

import json

import numpy as np
import pytest
import torch
from conftest import end_spawned_rank, start_spawned_rank

from hiroc.cli import build_parser, main
from hiroc.data import generate, load_task_demos, planner_samples, task_path
from hiroc.models.planner import PlannerConfig
from hiroc.train import PlannerSftConfig, train_planner
from hiroc.train.loop import CHECKPOINT_EVERY, load_checkpoint
from hiroc.train.presets import PRESETS, load_preset


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    out = tmp_path_factory.mktemp("train")
    generate("spatial", 1, out, task_ids=[0], camera_size=32)
    return out


def test_presets_load_and_reject_typos(tmp_path):
    for name in PRESETS:
        for kind in ("planner", "executor"):
            cfg = load_preset(name, kind)
            assert cfg.steps > 0 and cfg.model.d_model > 0
    assert (
        load_preset("tiny", "planner").model.d_model < load_preset("paper", "planner").model.d_model
    )
    bad = tmp_path / "bad.yaml"
    bad.write_text("planner:\n  stepz: 3\n")
    with pytest.raises(ValueError, match="unknown keys.*stepz"):
        load_preset(str(bad), "planner")
    with pytest.raises(FileNotFoundError, match="huge"):
        load_preset("huge", "planner")


def test_a_killed_run_resumes_exactly(demos, tmp_path):
    samples = planner_samples(load_task_demos(task_path(demos, "spatial", 0)), replan_every=2)
    cfg = PlannerSftConfig(
        model=PlannerConfig(d_model=32, n_layers=1, n_heads=2), steps=12, warmup=3
    )
    whole, tok, whole_losses = train_planner(samples, cfg, run_dir=tmp_path / "whole")

    def kill_at_step_9(step, loss):
        if step == 9:
            raise KeyboardInterrupt

    run = tmp_path / "killed"
    with pytest.raises(KeyboardInterrupt):
        train_planner(samples, cfg, tok, run_dir=run, checkpoint_every=4, progress=kill_at_step_9)
    state = load_checkpoint(run)
    assert state["step"] == 8 and state["kind"] == "planner"
    assert state["config"]["model"]["d_model"] == 32
    resumed, _, losses = train_planner(samples, cfg, tok, run_dir=run, checkpoint_every=4)
    assert losses == whole_losses
    for a, b in zip(whole.state_dict().values(), resumed.state_dict().values()):
        assert torch.equal(a, b)
    assert not list(tmp_path.glob("*/.checkpoint*"))  # no temp folders left


def test_cli_trains_both_models(demos, tmp_path, capsys):
    assert (
        main(
            ["train", "planner", "--data", str(demos), "--out", str(tmp_path / "p"), "--steps", "3"]
        )
        == 0
    )
    assert "planner: 3 steps" in capsys.readouterr().out
    argv = ["train", "planner", "--data", str(demos), "--out", str(tmp_path / "p2"), "--steps",
            "2", "--lr", "5e-4", "--batch-size", "3"]  # fmt: skip
    assert main(argv) == 0
    config = load_checkpoint(tmp_path / "p2")["config"]
    assert config["lr"] == 5e-4 and config["batch_size"] == 3
    assert (
        main(
            [
                "train",
                "executor",
                "--data",
                str(demos),
                "--out",
                str(tmp_path / "e"),
                "--steps",
                "3",
                "--conditioning",
                "instruction",
            ]
        )
        == 0
    )
    assert load_checkpoint(tmp_path / "e")["conditioning"] == "instruction"
    assert (
        main(["train", "planner", "--data", str(tmp_path / "none"), "--out", str(tmp_path / "x")])
        == 2
    )
    assert np.isfinite(load_checkpoint(tmp_path / "p")["losses"]).all()


def test_sft_logs_metrics_and_tensorboard(demos, tmp_path):
    samples = planner_samples(load_task_demos(task_path(demos, "spatial", 0)), replan_every=2)
    cfg = PlannerSftConfig(model=PlannerConfig(d_model=32, n_layers=1, n_heads=2), steps=20)
    train_planner(samples, cfg, run_dir=tmp_path)
    rows = [json.loads(x) for x in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows] == [10, 20] and all("loss" in r and "lr" in r for r in rows)
    assert list((tmp_path / "tb").glob("events.*"))


def _sft_rank(rank: int, world: int, port: int, demos: str, out: str) -> None:
    import os

    import torch.distributed as dist

    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    torch.set_num_threads(1)
    start_spawned_rank()
    dist.init_process_group("gloo", rank=rank, world_size=world)
    samples = planner_samples(load_task_demos(task_path(demos, "spatial", 0)), replan_every=2)
    cfg = PlannerSftConfig(model=PlannerConfig(d_model=32, n_layers=1, n_heads=2), steps=4)
    model, _, _ = train_planner(samples, cfg)
    torch.save(torch.cat([p.detach().flatten() for p in model.parameters()]), f"{out}/{rank}.pt")
    dist.destroy_process_group()
    end_spawned_rank()


@pytest.mark.slow
def test_sft_under_two_gloo_ranks_keeps_the_ranks_in_step(demos, tmp_path):
    import socket

    import torch.multiprocessing as mp

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    mp.spawn(_sft_rank, args=(2, port, str(demos), str(tmp_path)), nprocs=2)
    assert torch.equal(torch.load(tmp_path / "0.pt"), torch.load(tmp_path / "1.pt"))


def test_a_failed_folder_write_leaves_the_previous_folder_whole(tmp_path):
    from hiroc.utils.io import write_folder_atomically

    final = tmp_path / "checkpoint"
    write_folder_atomically(final, lambda d: (d / "a.txt").write_text("first"))

    def broken(d):
        (d / "a.txt").write_text("half")
        raise RuntimeError("killed mid-write")

    with pytest.raises(RuntimeError, match="killed"):
        write_folder_atomically(final, broken)
    assert (final / "a.txt").read_text() == "first"
    assert [p.name for p in tmp_path.iterdir()] == ["checkpoint"]  # no half-written folder left
    write_folder_atomically(final, lambda d: (d / "b.txt").write_text("second"))
    assert sorted(p.name for p in final.iterdir()) == ["b.txt"]  # replaced whole
    assert [p.name for p in tmp_path.iterdir()] == ["checkpoint"]


def test_cli_checkpoint_default_is_the_library_default():
    args = build_parser().parse_args(["train", "executor", "--data", "d", "--out", "o"])
    assert args.checkpoint_every == CHECKPOINT_EVERY
