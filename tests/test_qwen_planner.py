"""The Qwen2.5-VL + LoRA planner backend on a tiny random Qwen2.5-VL built offline."""

import json
import re
import shutil
import warnings

import numpy as np
import pytest
import torch

with warnings.catch_warnings():  # peft warns (FutureWarning) about an older transformers
    warnings.simplefilter("ignore", FutureWarning)
    pytest.importorskip("transformers")
    pytest.importorskip("peft")

from hiroc.data.planner_data import PlanSample  # noqa: E402
from hiroc.models import hf  # noqa: E402
from hiroc.models import qwen_planner as qp  # noqa: E402
from hiroc.models.planner import TrainedPlanner  # noqa: E402
from hiroc.models.prompts import planner_prompt  # noqa: E402
from hiroc.train import qwen_planner_sft as qsft  # noqa: E402
from hiroc.train.loop import checkpoint_backend  # noqa: E402
from hiroc.train.trained import load_qwen_planner  # noqa: E402

LABELS = ("approach the black bowl", "lift the black bowl")
INSTRUCTION = "pick up the black bowl and place it on the plate"
STEPS = 8


def make_samples(n=4, size=32, seed=0):
    rng = np.random.default_rng(seed)
    return [
        PlanSample(
            rng.integers(0, 256, (2, size, size, 3), dtype=np.uint8),
            planner_prompt(INSTRUCTION, None if i % 2 == 0 else LABELS[0]),
            LABELS[i % 2],
            f"t/demo_{i}",
        )
        for i in range(n)
    ]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    return hf.build_tiny_qwen(tmp_path_factory.mktemp("tiny") / "qwen")


@pytest.fixture(scope="module")
def trained(tiny, tmp_path_factory):
    run = tmp_path_factory.mktemp("run")
    planner = qsft.train_qwen_planner(make_samples(), tiny, run, steps=STEPS, lr=1e-2, batch_size=4)
    return planner, run


def views_of(samples):
    return torch.as_tensor(np.stack([s.image for s in samples]))


def test_tiny_model_matches_reference_recipe(tiny):
    from transformers import AutoTokenizer, Qwen2_5_VLConfig

    config = Qwen2_5_VLConfig.from_pretrained(tiny, local_files_only=True)
    tok = AutoTokenizer.from_pretrained(tiny, local_files_only=True)
    assert config.image_token_id == tok.convert_tokens_to_ids("<|image_pad|>")
    assert config.video_token_id == tok.convert_tokens_to_ids("<|video_pad|>")
    assert config.vision_start_token_id == tok.convert_tokens_to_ids("<|vision_start|>")
    text, vision = config.text_config, config.vision_config
    assert (text.num_hidden_layers, text.hidden_size, text.num_attention_heads) == (2, 16, 4)
    assert text.num_key_value_heads == 2 and text.vocab_size == len(tok)
    assert (vision.depth, vision.hidden_size, vision.out_hidden_size) == (2, 16, 16)
    assert list(vision.fullatt_block_indexes) == [1]
    for special in hf.QWEN_SPECIAL_TOKENS:  # one token each
        assert len(tok(special, add_special_tokens=False)["input_ids"]) == 1


def test_build_is_deterministic(tiny, tmp_path):
    again = hf.build_tiny_qwen(tmp_path / "again")
    for name in ("model.safetensors", "tokenizer.json", "config.json"):
        assert (again / name).read_bytes() == (tiny / name).read_bytes(), name


def test_lora_targets_only_language_attention(trained):
    planner, _ = trained
    counts = qp.trainable_parameters(planner)
    assert counts["vision_trainable"] == 0
    assert 0 < counts["trainable"] < counts["total"]
    for name, p in planner.model.named_parameters():
        if "visual" in name or "lora_" not in name:
            assert not p.requires_grad, name
    adapted = {n for n, m in planner.model.named_modules() if hasattr(m, "lora_A")}
    assert len(adapted) == 2 * 4  # 2 layers x q/k/v/o
    for name in adapted:
        assert "visual" not in name and "language_model" in name, name
        assert re.search(r"\.self_attn\.[qkvo]_proj$", name), name
    # rank 8 on a 16-wide model: q/o 16->16, k/v 16->8 (2 kv heads x head_dim 4)
    per_layer = 2 * 8 * (16 + 16) + 2 * 8 * (16 + 8)
    assert counts["trainable"] == 2 * per_layer


def test_training_lowers_loss_and_writes_checkpoint(trained, tiny):
    _, run = trained
    ckpt = run / "checkpoint"
    state = json.loads((ckpt / "trainer.json").read_text())
    assert state["kind"] == "planner" and state["backend"] == qp.BACKEND
    assert state["model_path"] == str(tiny.resolve())
    assert state["image_size"] == 32 and state["step"] == STEPS
    losses = state["losses"]
    assert len(losses) == STEPS and all(np.isfinite(losses))
    assert losses[-1] < losses[0] - 0.05  # every step sees the same 4 samples
    assert (ckpt / "adapter_config.json").is_file()
    assert (ckpt / "adapter_model.safetensors").is_file()
    assert not list(run.glob(".checkpoint.tmp*"))  # the temporary folder was renamed in
    assert [p.name for p in run.glob(".checkpoint.*")] == [ckpt.readlink().name]  # one generation
    assert checkpoint_backend(run) == qp.BACKEND


def test_loss_masks_the_prompt(trained):
    planner, _ = trained
    samples = make_samples(2)
    batch = planner.encode(views_of(samples), [s.prompt for s in samples], LABELS)
    for row, label in zip(batch["labels"], LABELS):
        answer = planner.tokenizer(label, add_special_tokens=False)["input_ids"]
        assert row[row != -100].tolist() == [*answer, planner.im_end_id]
    # 32x32 frames -> 28x28 -> 2x2 patches -> 1 image token per frame, 2 frames a prompt
    assert ((batch["input_ids"] == planner.image_token_id).sum(1) == 2).all()


def test_generate_returns_one_string_per_prompt(trained):
    planner, _ = trained
    samples = make_samples(3, seed=1)
    views = views_of(samples)
    assert views.shape == (3, 2, 32, 32, 3) and views.dtype == torch.uint8
    texts = planner.generate(views, [s.prompt for s in samples], None)
    assert isinstance(texts, list) and len(texts) == 3
    assert all(isinstance(t, str) for t in texts)
    assert planner.generate(views[:0], []) == []


def test_save_load_round_trip_gives_same_greedy_outputs(trained):
    planner, run = trained
    samples = make_samples(3, seed=2)
    prompts = [s.prompt for s in samples]
    before = planner.generate(views_of(samples), prompts)
    loaded = load_qwen_planner(run)
    assert isinstance(loaded, TrainedPlanner)
    assert loaded.tokenizer is None and loaded.image_size == 32
    assert loaded.model.generate(views_of(samples), prompts, loaded.tokenizer) == before
    with torch.no_grad():
        batch = {"views": views_of(samples), "prompts": prompts, "labels": [LABELS[0]] * 3}
        assert torch.allclose(loaded.model.loss(batch), planner.loss(batch))


def test_resume_continues_the_run(trained, tiny, tmp_path):
    _, run = trained
    shutil.copytree(run / "checkpoint", tmp_path / "checkpoint")
    qsft.train_qwen_planner(make_samples(), tiny, tmp_path, steps=STEPS + 2, lr=1e-2, batch_size=4)
    state = json.loads((tmp_path / "checkpoint" / "trainer.json").read_text())
    first = json.loads((run / "checkpoint" / "trainer.json").read_text())["losses"]
    assert state["step"] == STEPS + 2 and state["losses"][:STEPS] == first


def test_missing_model_path_is_named(tmp_path):
    missing = tmp_path / "no-such-model"
    with pytest.raises(FileNotFoundError, match=re.escape(str(missing))):
        qsft.train_qwen_planner(make_samples(), missing, tmp_path / "run", steps=1)
    with pytest.raises(FileNotFoundError, match="no checkpoint"):
        load_qwen_planner(tmp_path / "run")


def test_drives_the_rl_rollout_in_place_of_the_builtin_planner(tiny, tmp_path):
    from hiroc.data import ExecutorDataset, generate, load_task_demos, planner_samples, task_path
    from hiroc.models.executor import ExecutorConfig
    from hiroc.rl.config import RlConfig
    from hiroc.rl.rollout import RolloutWorker
    from hiroc.tokenizer import ActionTokenizer
    from hiroc.train import ExecutorSftConfig, train_executor
    from hiroc.train.trained import load_executor

    generate("spatial", 1, tmp_path / "data", task_ids=[0], camera_size=32)
    demos = task_path(tmp_path / "data", "spatial", 0)
    samples = planner_samples(load_task_demos(demos), replan_every=2)
    qsft.train_qwen_planner(samples, tiny, tmp_path / "planner", steps=2)
    train_executor(
        ExecutorDataset([demos], "subgoal"),
        ActionTokenizer.load(demos.parent / "action_stats.json"),
        ExecutorSftConfig(model=ExecutorConfig(d_model=32, n_layers=1, n_heads=2), steps=2),
        run_dir=tmp_path / "executor",
    )
    cfg = RlConfig(
        epochs=1, num_envs=2, group_size=2, replan_every=2, max_steps=26,
        num_noop=2, minibatches=1, eval_every=0, dynamic_sampling="off",
    )  # fmt: skip
    planner = load_qwen_planner(tmp_path / "planner")
    worker = RolloutWorker("spatial", load_executor(tmp_path / "executor"), planner, cfg)
    r = worker.collect([0, 0], [1, 1], seed=0)
    assert (r.num_subgoals >= 1).all() and r.timings["planner"] > 0
    assert all(isinstance(t, str) for row in r.texts for t in row)


def test_cli_trains_a_qwen_planner_that_loads_as_the_planner(tmp_path):
    from hiroc.cli import main
    from hiroc.data import generate
    from hiroc.models.hf import build_tiny_qwen
    from hiroc.train.trained import load_planner

    data = tmp_path / "data"
    generate("spatial", 1, data, task_ids=[0], camera_size=32)
    model = build_tiny_qwen(tmp_path / "tiny-qwen")
    argv = ["train", "planner", "--backend", "qwen2_5_vl", "--data", str(data), "--steps", "2",
            "--out", str(tmp_path / "run")]  # fmt: skip
    assert main([*argv, "--model-path", str(model), "--lr", "3e-3", "--batch-size", "2"]) == 0
    trainer = json.loads((tmp_path / "run" / "checkpoint" / "trainer.json").read_text())
    assert trainer["config"]["lr"] == 3e-3 and trainer["config"]["batch_size"] == 2
    planner = load_planner(tmp_path / "run")
    assert planner.image_size == 32 and planner.tokenizer is None
    assert main(argv) == 2  # no --model-path: a clear error


FSDP_BODY = """
from test_qwen_planner import STEPS, make_samples
from hiroc.train import qwen_planner_sft as qsft
planner = qsft.train_qwen_planner(make_samples(), {model!r}, {run!r}, steps=STEPS, lr=1e-2,
                                  batch_size=4)
assert not any(type(p).__name__ == "DTensor" for p in planner.parameters())  # reloaded whole
"""


@pytest.mark.slow
def test_fsdp_on_two_gloo_ranks_matches_one_process(trained, tiny, tmp_path):
    """Every rank's batch is the whole sample set, so FSDP's averaged gradient is the one
    process's: the gathered adapter must match, and the checkpoint resumes in one process."""
    from fsdp_ranks import run_on_two_ranks
    from safetensors.torch import load_file

    run_on_two_ranks(FSDP_BODY.format(model=str(tiny), run=str(tmp_path / "run")), tmp_path)
    _, one = trained
    two = load_file(tmp_path / "run" / "checkpoint" / "adapter_model.safetensors")
    ref = load_file(one / "checkpoint" / "adapter_model.safetensors")
    assert two.keys() == ref.keys()
    for k in ref:
        torch.testing.assert_close(two[k], ref[k], atol=1e-4, rtol=1e-3)
    qsft.train_qwen_planner(make_samples(), tiny, tmp_path / "run", steps=STEPS + 1, lr=1e-2,
                          batch_size=4)  # fmt: skip
    state = json.loads((tmp_path / "run" / "checkpoint" / "trainer.json").read_text())
    assert state["step"] == STEPS + 1
