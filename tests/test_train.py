"""Training runs: presets, checkpoints written whole, and a killed run that resumes exactly."""

import itertools
import json
import os
import re
import shutil
import signal

import numpy as np
import pytest
import torch
from conftest import end_spawned_rank, start_spawned_rank

from hiroc.cli import build_parser, main
from hiroc.config import PRESETS, load_preset
from hiroc.data import generate, load_task_demos, planner_samples, task_path
from hiroc.models.planner import PlannerConfig
from hiroc.train import PlannerSftConfig, train_planner
from hiroc.train.loop import CHECKPOINT_EVERY, load_checkpoint, snapshots
from hiroc.train.trained import load_executor, load_planner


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
    before = state["train_seconds"]
    resumed, _, losses = train_planner(samples, cfg, tok, run_dir=run, checkpoint_every=4)
    assert losses == whole_losses
    assert load_checkpoint(run)["train_seconds"] > before > 0  # summed over both invocations
    for a, b in zip(whole.state_dict().values(), resumed.state_dict().values()):
        assert torch.equal(a, b)
    assert not list(tmp_path.glob("*/.checkpoint.tmp*"))  # no temp folders left
    assert [p.name for p in run.glob(".checkpoint*")] == [(run / "checkpoint").resolve().name]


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


def test_keep_every_keeps_loadable_snapshots_along_the_run(demos, tmp_path, capsys):
    out = tmp_path / "e"
    argv = ["train", "executor", "--data", str(demos), "--out", str(out), "--steps", "4",
            "--checkpoint-every", "100", "--keep-every", "2"]  # fmt: skip
    assert main(argv) == 0
    kept = snapshots(out)
    assert list(kept) == [2, 4]  # kept on its own schedule, not the checkpoints' (every 100)
    assert [load_checkpoint(f)["step"] for f in kept.values()] == [2, 4]
    first, last = load_executor(kept[2]), load_executor(out)  # out: step 4
    assert first.conditioning == "subgoal"
    assert not all(
        torch.equal(a, b)
        for a, b in zip(first.model.state_dict().values(), last.model.state_dict().values())
    )
    # hard links to the checkpoint's files: a snapshot of the last step shares them
    files = sorted((out / "checkpoint").resolve().iterdir())
    assert all(f.stat().st_nlink == 2 for f in files)
    for bad in ("-1", "5"):  # a clear error, not a traceback
        assert main([*argv[:-1], bad]) == 2
        assert "--keep-every must be in [0, 4]" in capsys.readouterr().err


def test_a_killed_run_keeps_every_snapshot_it_resumes_through(demos, tmp_path):
    samples = planner_samples(load_task_demos(task_path(demos, "spatial", 0)), replan_every=2)
    cfg = PlannerSftConfig(model=PlannerConfig(d_model=32, n_layers=1, n_heads=2), steps=6)
    train_planner(samples, cfg, run_dir=tmp_path / "whole", keep_every=2)

    def kill_at_step_3(step, loss):
        if step == 3:
            raise KeyboardInterrupt

    run = tmp_path / "killed"
    with pytest.raises(KeyboardInterrupt):
        train_planner(samples, cfg, run_dir=run, keep_every=2, progress=kill_at_step_3)
    # the kill came between step 2's checkpoint and its snapshot: the resumed run copies it
    shutil.rmtree(snapshots(run)[2])
    assert load_checkpoint(run)["step"] == 2
    train_planner(samples, cfg, run_dir=run, keep_every=2)
    assert list(snapshots(run)) == list(snapshots(tmp_path / "whole")) == [2, 4, 6]
    for step, folder in snapshots(run).items():  # the same weights as the uninterrupted run's
        a, b = load_planner(folder).model, load_planner(snapshots(tmp_path / "whole")[step]).model
        assert all(
            torch.equal(x, y) for x, y in zip(a.state_dict().values(), b.state_dict().values())
        )
    with pytest.raises(ValueError, match="give run_dir"):
        train_planner(samples, cfg, keep_every=1)
    with pytest.raises(ValueError, match="keep_every must be an integer"):
        train_planner(samples, cfg, run_dir=run, keep_every=True)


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
    # the all-reduce itself, against the formula: rank r's gradients are all r + 1
    from hiroc.train.loop import average_gradients

    toy = torch.nn.Linear(2, 3)
    for p in toy.parameters():
        p.grad = torch.full_like(p, rank + 1.0)
    average_gradients(toy, world)
    torch.save([p.grad for p in toy.parameters()], f"{out}/grad{rank}.pt")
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
    for rank in (0, 1):  # the mean of 1 and 2, in every parameter's shape
        grads = torch.load(tmp_path / f"grad{rank}.pt")
        assert [g.shape for g in grads] == [(3, 2), (3,)]
        assert all(torch.equal(g, torch.full_like(g, 1.5)) for g in grads)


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
    assert sorted(p.name for p in tmp_path.iterdir()) == [".checkpoint.1", "checkpoint"]
    write_folder_atomically(final, lambda d: (d / "b.txt").write_text("second"))
    assert sorted(p.name for p in final.iterdir()) == ["b.txt"]  # replaced whole
    assert sorted(p.name for p in tmp_path.iterdir()) == [".checkpoint.2", "checkpoint"]


# ---- a save killed at every step of the protocol -------------------------------------------------
_OS_STEPS = ("mkdir", "rename", "replace", "symlink", "fsync", "unlink", "rmdir")


def _toy_fit(run, steps, progress=None):
    from hiroc.train.loop import SftConfig, fit

    torch.manual_seed(0)
    model = torch.nn.Linear(3, 2)

    def batch(rng):
        return {"x": torch.as_tensor(rng.normal(size=(4, 3)), dtype=torch.float32)}

    cfg = SftConfig(steps=steps, batch_size=4, warmup=1)
    loss = lambda m, b: m(b["x"]).pow(2).mean()  # noqa: E731
    return fit(model, batch, cfg, run, checkpoint_every=4, progress=progress, loss_fn=loss)


def _with_os_calls(monkeypatch, on_call):
    """Every call of the os functions a save makes goes through on_call(name, args) first."""
    for name in _OS_STEPS:
        real = getattr(os, name)

        def wrapped(*args, _real=real, _name=name, **kwargs):
            on_call(_name, args)
            return _real(*args, **kwargs)

        monkeypatch.setattr(os, name, wrapped)


def _killer(kill_at):
    made = itertools.count()

    def maybe_kill(name, args):
        if next(made) == kill_at:
            os.kill(os.getpid(), signal.SIGKILL)

    return maybe_kill


def test_a_save_killed_at_any_step_resumes_from_the_newest_complete_checkpoint(
    tmp_path, monkeypatch
):
    import shutil

    torch.set_num_threads(1)  # forked children below: no OpenMP pool to inherit
    whole = _toy_fit(tmp_path / "whole", 12)

    def stop_at(n):
        def progress(step, loss):
            if step == n:  # steps 0..n-1 are done, and so is a save after step n - 1
                raise KeyboardInterrupt

        return progress

    base = tmp_path / "base"
    with pytest.raises(KeyboardInterrupt):
        _toy_fit(base, 12, stop_at(5))
    assert load_checkpoint(base)["step"] == 4

    # the os calls of a resume that trains steps 4..7 and saves at 8, and which one commits it
    calls = []
    shutil.copytree(base, tmp_path / "count", symlinks=True)
    with monkeypatch.context() as m, pytest.raises(KeyboardInterrupt):
        _with_os_calls(m, lambda name, args: calls.append((name, str(args[-1]) if args else "")))
        _toy_fit(tmp_path / "count", 12, stop_at(8))
    commit = next(
        i
        for i, (name, dst) in enumerate(calls)
        if name == "rename" and re.search(r"/\.checkpoint\.\d+$", dst)
    )
    assert len(calls) > 10

    for kill_at in range(len(calls) + 1):
        run = tmp_path / f"killed{kill_at}"
        shutil.copytree(base, run, symlinks=True)
        pid = os.fork()
        if pid == 0:  # the child: killed just before its kill_at-th os call
            _with_os_calls(monkeypatch, _killer(kill_at))
            try:
                _toy_fit(run, 12, stop_at(8))
            finally:
                os._exit(0)
        _, status = os.waitpid(pid, 0)
        assert os.WIFSIGNALED(status) == (kill_at < len(calls)), kill_at
        assert load_checkpoint(run)["step"] == (8 if kill_at > commit else 4), kill_at
        assert _toy_fit(run, 12) == whole, kill_at  # resumed exactly
        left = sorted(p.name for p in run.iterdir() if p.name.startswith(".checkpoint"))
        assert len(left) == 1 and (run / "checkpoint").resolve().name == left[0], (kill_at, left)
        assert not [p.name for p in run.iterdir() if ".tmp" in p.name], kill_at


def test_leftovers_of_the_previous_save_protocol_are_recovered(tmp_path):
    from hiroc.utils.io import recover_folder, resolve_folder

    # the old protocol, killed between its two renames: only .old (complete) and .tmp are left
    old, tmp = tmp_path / ".checkpoint.old99999999", tmp_path / ".checkpoint.tmp99999999"
    old.mkdir()
    (old / "a.txt").write_text("previous")
    tmp.mkdir()
    assert resolve_folder(tmp_path / "checkpoint") == old
    recover_folder(tmp_path / "checkpoint")
    assert (tmp_path / "checkpoint" / "a.txt").read_text() == "previous"
    assert sorted(p.name for p in tmp_path.iterdir()) == [".checkpoint.0", "checkpoint"]


def test_a_plain_checkpoint_folder_is_read_and_taken_over(tmp_path):
    from hiroc.utils.io import recover_folder, write_folder_atomically

    (tmp_path / "checkpoint").mkdir()  # copied by hand, or written by an older hiroc
    (tmp_path / "checkpoint" / "a.txt").write_text("plain")
    recover_folder(tmp_path / "checkpoint")
    assert (tmp_path / "checkpoint").is_symlink()
    assert (tmp_path / "checkpoint" / "a.txt").read_text() == "plain"
    write_folder_atomically(tmp_path / "checkpoint", lambda d: (d / "b.txt").write_text("new"))
    assert sorted(p.name for p in tmp_path.iterdir()) == [".checkpoint.1", "checkpoint"]


def test_a_resume_with_other_settings_is_refused_naming_them(demos, tmp_path, capsys):
    base = ["train", "executor", "--data", str(demos), "--out", str(tmp_path / "e"), "--steps"]
    assert main([*base, "2"]) == 0
    capsys.readouterr()
    assert main([*base, "2", "--conditioning", "instruction"]) == 2
    err = capsys.readouterr().err
    assert 'conditioning: "subgoal" there, "instruction" now' in err
    assert load_checkpoint(tmp_path / "e")["conditioning"] == "subgoal"  # not relabelled
    assert main([*base, "3"]) == 2
    assert "config.steps: 2 there, 3 now" in capsys.readouterr().err
    assert main([*base, "2", "--config", "small"]) == 2  # another preset's model
    assert "checkpoint was made with other settings (config." in capsys.readouterr().err


def test_the_action_normalization_reaches_the_checkpoint_and_older_ones_resume(
    demos, tmp_path, capsys
):
    def train(out: str, *more: str) -> int:
        argv = ["train", "executor", "--data", str(demos), "--out", str(tmp_path / out)]
        return main([*argv, "--steps", "2", *more])

    assert train("e", "--set", "executor.action_normalization=bounds") == 0
    assert load_executor(tmp_path / "e").action_tokenizer.normalization == "bounds"
    capsys.readouterr()
    assert train("e") == 2  # the default, bounds_q99, is another setting
    assert 'config.action_normalization: "bounds" there, "bounds_q99" now' in (
        capsys.readouterr().err
    )
    # a checkpoint of an older hiroc records neither field: it was made with bounds_q99
    assert train("old") == 0
    trainer = tmp_path / "old" / "checkpoint" / "trainer.json"
    state = json.loads(trainer.read_text())
    del state["config"]["action_normalization"], state["action_stats"]["tokenizer"]["normalization"]
    trainer.write_text(json.dumps(state))
    assert train("old") == 0
    assert load_executor(tmp_path / "old").action_tokenizer.normalization == "bounds_q99"
    with pytest.raises(ValueError, match="action_normalization must be one of bounds_q99, bounds"):
        load_preset("tiny", "executor", ["executor.action_normalization=q99"])


def test_a_damaged_checkpoint_is_named(demos, tmp_path, capsys):
    run = tmp_path / "p"
    argv = ["train", "planner", "--data", str(demos), "--out", str(run), "--steps", "2"]
    assert main(argv) == 0
    ckpt = run / "checkpoint"
    weights = (ckpt / "model.safetensors").read_bytes()
    (ckpt / "model.safetensors").write_bytes(weights[: len(weights) // 2])
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert f"{ckpt / 'model.safetensors'}: damaged or unreadable" in err
    (ckpt / "model.safetensors").write_bytes(weights)
    (ckpt / "optimizer.pt").write_bytes(b"garbage")
    assert main(argv) == 2
    assert f"{ckpt / 'optimizer.pt'}: damaged or unreadable" in capsys.readouterr().err


@pytest.mark.parametrize(
    "section, message",
    [
        ("steps: abc", "planner.steps: 'abc' is not a whole number"),
        ("steps: -5", "steps must be a positive integer, got -5"),
        ("lr: [1]", "planner.lr: [1] is not a number"),
        ("warmup: -1", "warmup must be >= 0"),
        ("model: {d_model: 3.5}", "planner.model.d_model: 3.5 is not a whole number"),
    ],
)
def test_bad_preset_values_are_named(tmp_path, section, message):
    bad = tmp_path / "bad.yaml"
    bad.write_text(f"planner:\n  {section}\n")
    with pytest.raises(ValueError, match=re.escape(message)):
        load_preset(str(bad), "planner")


def test_cli_rejects_bad_steps_devices_and_outputs(demos, tmp_path, capsys):
    base = ["train", "planner", "--data", str(demos)]
    assert main([*base, "--out", str(tmp_path / "a"), "--steps", "-3"]) == 2
    assert "steps must be a positive integer, got -3" in capsys.readouterr().err
    if not torch.cuda.is_available():
        assert main([*base, "--out", str(tmp_path / "b"), "--device", "cuda"]) == 2
        assert "--device cuda: CUDA is not available" in capsys.readouterr().err
    assert main([*base, "--out", str(tmp_path / "c"), "--device", "gpu0"]) == 2
    assert "not a torch device" in capsys.readouterr().err
    (tmp_path / "file").touch()
    assert main([*base, "--out", str(tmp_path / "file" / "run"), "--steps", "1"]) == 2
    assert "cannot write there" in capsys.readouterr().err


def test_a_second_writer_of_a_run_folder_is_refused(demos, tmp_path, capsys):
    from hiroc.utils.io import lock_folder

    code = (
        "import sys, time\n"
        "from hiroc.utils.io import lock_folder\n"
        f"with lock_folder({str(tmp_path / 'p')!r}):\n"
        "    print('holding', flush=True)\n"
        "    sys.stdin.read()\n"
    )
    import subprocess
    import sys

    holder = subprocess.Popen(
        [sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    try:
        assert holder.stdout.readline().strip() == "holding"
        argv = ["train", "planner", "--data", str(demos), "--out", str(tmp_path / "p")]
        assert main([*argv, "--steps", "1"]) == 2
        assert f"in use by another hiroc process (pid {holder.pid})" in capsys.readouterr().err
    finally:
        holder.communicate("")
    with lock_folder(tmp_path / "p"):  # released with its holder
        pass


def test_the_optimizer_is_pytorchs_fused_adamw():
    from hiroc.train.loop import adamw

    opt = adamw(torch.nn.Linear(3, 2), 1e-3, 0.01)
    assert isinstance(opt, torch.optim.AdamW) and opt.defaults["fused"]
    assert opt.defaults["lr"] == 1e-3 and opt.defaults["weight_decay"] == 0.01


def test_cli_checkpoint_default_is_the_library_default():
    args = build_parser().parse_args(["train", "executor", "--data", "d", "--out", "o"])
    assert args.checkpoint_every == CHECKPOINT_EVERY
