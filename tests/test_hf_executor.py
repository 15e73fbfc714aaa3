"""The hf executor backend on tiny random Qwen2.5-VL and PaliGemma models built offline: OFT's
parallel decoding over the vocabulary's last 256 ids, SFT, one RL epoch, save/load, the CLI,
clear errors, FSDP2 on two gloo ranks, and the CUDA path where a GPU exists."""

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

from hiroc.data import ExecutorDataset, generate, task_path  # noqa: E402
from hiroc.models import hf  # noqa: E402
from hiroc.models.executor import NUM_BINS, Augment  # noqa: E402
from hiroc.models.hf_executor import HfExecutorConfig, build_hf_executor  # noqa: E402
from hiroc.tokenizer import ActionTokenizer  # noqa: E402
from hiroc.train import ExecutorSftConfig, train_executor  # noqa: E402
from hiroc.train.trained import load_executor  # noqa: E402

FAMILIES = ("qwen2_5_vl", "paligemma")
STEPS = 8
NO_AUGMENT = Augment(shift=0, brightness=0, contrast=0, label_sigma=0)


def sft_config(family, **kw):
    hf_cfg = HfExecutorConfig(vision_size=28 if family == "qwen2_5_vl" else None)
    base = dict(backend="hf", hf=hf_cfg, steps=STEPS, batch_size=8, lr=1e-2, warmup=0,
                augment=NO_AUGMENT)  # fmt: skip
    return ExecutorSftConfig(**{**base, **kw})


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    root = tmp_path_factory.mktemp("vlm")
    return {
        "qwen2_5_vl": hf.build_tiny_qwen(root / "qwen"),
        "paligemma": hf.build_tiny_paligemma(root / "paligemma"),
    }


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    data = tmp_path_factory.mktemp("data")
    generate("spatial", 1, data, task_ids=[0], camera_size=32)
    return task_path(data, "spatial", 0)


@pytest.fixture(scope="module")
def trained(models, demos, tmp_path_factory):
    """Each family SFT'd for STEPS steps on the demo, instruction-conditioned (for the flat RL
    variant), and its run folder."""
    out = {}
    for family, path in models.items():
        run = tmp_path_factory.mktemp(f"run_{family}")
        model, tok, losses = train_executor(
            ExecutorDataset([demos], "instruction"),
            ActionTokenizer.load(demos.parent / "action_stats.json"),
            sft_config(family),
            run_dir=run,
            model_path=path,
        )
        out[family] = (model, tok, losses, run)
    return out


def sample_batch(model, tok, demos, n=3, texts=None):
    ds = ExecutorDataset([demos], "subgoal")
    b = ds.batch(range(n))
    obs = {k: b[k] for k in ("agentview", "eye_in_hand", "proprio")}
    texts = texts or [ds.texts[i] for i in b["text_index"]]
    return obs, texts, model.encode_inputs(obs, texts, tok)


@pytest.mark.parametrize("family", FAMILIES)
def test_action_tokens_are_the_last_256_ids_of_the_vocabulary(models, trained, family):
    model, tok, _, run = trained[family]
    head = model.vlm.get_base_model().get_output_embeddings().weight
    vocab = head.shape[0]
    assert model.vocab_size == vocab
    fresh, _ = build_hf_executor(models[family], sft_config(family).hf)
    torch.testing.assert_close(fresh.action_head, head[-NUM_BINS:].float())  # copied rows
    action_tok = load_executor(run).action_tokenizer
    assert (action_tok.vocab_start, action_tok.vocab_end) == (vocab - NUM_BINS, vocab)


@pytest.mark.parametrize("family", FAMILIES)
def test_one_pass_decodes_56_slots_that_see_each_other(models, demos, family):
    model, tok = build_hf_executor(models[family], sft_config(family).hf)
    obs, texts, batch = sample_batch(model, tok, demos)
    calls = []
    head = model.vlm.get_base_model().get_output_embeddings()
    hook = head.register_forward_hook(lambda *a: calls.append(1))
    with torch.no_grad():
        logits = model(batch)
        assert logits.shape == (3, 56, NUM_BINS) and logits.dtype == torch.float32
        # the last slot's input reaches the first slot's output: attention is bidirectional
        model.action_slots[-1] += 1.0
        assert not torch.allclose(model(batch)[:, 0], logits[:, 0])
    hook.remove()
    assert calls == []  # the full-vocabulary LM head is never run
    mask = model.attention_mask(batch["attention_mask"])[0, 0]
    slots = slice(-57, None)  # the proprio token and the 56 action slots
    assert mask[slots, slots].all()
    assert not mask[:-57, -57:].any()  # the prompt never reads the slots
    assert mask[-57:, batch["attention_mask"][0].bool()].all()


@pytest.mark.parametrize("family", FAMILIES)
def test_padding_leaves_the_logits_unchanged(models, demos, family):
    model, tok = build_hf_executor(models[family], sft_config(family).hf)
    texts = ["lift the bowl", "pick up the black bowl between the plate and the ramekin"]
    obs, _, batch = sample_batch(model, tok, demos, n=2, texts=texts)
    assert (batch["attention_mask"][0] == 0).any()  # the short text is left-padded
    alone = model.encode_inputs({k: v[:1] for k, v in obs.items()}, texts[:1], tok)
    with torch.no_grad():
        torch.testing.assert_close(model(alone), model(batch)[:1], atol=1e-5, rtol=1e-4)


def test_qwen_pixels_are_the_image_processors(models):
    from hiroc.models.executor import to_float_images

    model, _ = build_hf_executor(models["qwen2_5_vl"], HfExecutorConfig(vision_size=56))
    frames = np.random.default_rng(0).integers(0, 256, (2, 56, 56, 3), dtype=np.uint8)
    ours = model.pixel_inputs(to_float_images(torch.as_tensor(frames)))
    processor = hf.qwen_image_processor_class()(min_pixels=56 * 56, max_pixels=56 * 56)
    ref = processor(images=list(frames), return_tensors="pt")
    assert torch.equal(ours["image_grid_thw"], ref["image_grid_thw"])
    torch.testing.assert_close(ours["pixel_values"], ref["pixel_values"], atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("family", FAMILIES)
def test_lora_trains_the_language_model_and_the_action_parts_only(trained, family):
    model = trained[family][0]
    trainable = [n for n, p in model.named_parameters() if p.requires_grad]
    lora = [n for n in trainable if "lora_" in n]
    assert lora and all(re.search(r"\.self_attn\.[qkvo]_proj\.lora_[AB]\.", n) for n in lora)
    assert not any("visual" in n or "vision" in n for n in trainable)
    assert {n.split(".")[0] for n in trainable if "lora_" not in n} == {
        "proprio", "action_slots", "action_head"
    }  # fmt: skip
    # the state dict (and so every checkpoint) holds only what trains
    assert set(model.state_dict()) == set(trainable)


@pytest.mark.parametrize("family", FAMILIES)
def test_sft_lowers_the_loss_and_a_reload_gives_identical_log_probs(trained, demos, family):
    model, tok, losses, run = trained[family]
    assert len(losses) == STEPS and all(np.isfinite(losses))
    assert losses[-1] < losses[0] - 0.05
    state = json.loads((run / "checkpoint" / "trainer.json").read_text())
    assert state["backend"] == "hf" and state["family"] == family
    assert (run / "checkpoint" / "model.safetensors").stat().st_size < 200_000
    loaded = load_executor(run)
    assert loaded.conditioning == "instruction" and loaded.image_size == 32
    obs, texts, batch = sample_batch(model, tok, demos)
    out = model.predict_action_chunk(
        obs, texts, tok, loaded.action_tokenizer, 1.6, generator=torch.Generator().manual_seed(0)
    )
    again = loaded.model.predict_action_chunk(
        obs, texts, loaded.tokenizer, loaded.action_tokenizer, 1.6,
        generator=torch.Generator().manual_seed(0),
    )  # fmt: skip
    assert np.array_equal(out["tokens"], again["tokens"])
    assert np.array_equal(out["log_probs"], again["log_probs"])
    bins = torch.as_tensor(out["bins"])
    with torch.no_grad():
        torch.testing.assert_close(
            loaded.model.log_prob(batch, bins, 1.6), model.log_prob(batch, bins, 1.6)
        )
        assert loaded.model.entropy(batch).shape == (3, 56)


def test_a_resumed_run_keeps_its_losses_and_its_settings(trained, models, demos, tmp_path):
    from hiroc.utils.settings import SettingsMismatch

    _, _, losses, run = trained["paligemma"]
    shutil.copytree(run / "checkpoint", tmp_path / "checkpoint", symlinks=False)

    def resume(steps: int) -> list[float]:
        return train_executor(
            ExecutorDataset([demos], "instruction"),
            ActionTokenizer.load(demos.parent / "action_stats.json"),
            sft_config("paligemma", steps=steps),
            run_dir=tmp_path,
            model_path=models["paligemma"],
        )[2]

    assert resume(STEPS) == losses  # a finished run loads back and trains no further
    with pytest.raises(SettingsMismatch, match=f"config.steps: {STEPS} there, {STEPS + 2} now"):
        resume(STEPS + 2)  # the cosine schedule would differ: another folder, not a resume


@pytest.mark.parametrize("family", FAMILIES)
def test_one_rl_epoch_trains_the_hf_executor(trained, family, tmp_path):
    from hiroc.rl.config import RlConfig
    from hiroc.rl.trainer import train_rl

    run = trained[family][3]
    executor = load_executor(run)
    before = {k: v.clone() for k, v in executor.model.state_dict().items()}
    cfg = RlConfig(
        variant="no-planner", epochs=1, num_envs=2, group_size=2,
        rollout_epochs=2, max_steps=16, num_noop=2, minibatches=1, eval_every=0,
        dynamic_sampling="off", lr=1e-2,
    )  # fmt: skip
    history = train_rl("spatial", executor, None, cfg, [0], tmp_path / "rl")
    assert len(history) == 1 and history[0]["update/samples"] > 0
    assert history[0]["rollout/episode_steps"] > 0
    after = executor.model.state_dict()
    assert any(not torch.equal(before[k], after[k]) for k in before)
    rl = load_executor(tmp_path / "rl")  # the RL checkpoint loads like an SFT one
    for k, v in after.items():
        torch.testing.assert_close(rl.model.state_dict()[k], v)


def test_rollout_records_log_probs_the_update_recomputes(trained):
    from hiroc.rl.config import RlConfig
    from hiroc.rl.rollout import RolloutWorker

    executor = load_executor(trained["qwen2_5_vl"][3])
    cfg = RlConfig(variant="no-planner", num_envs=2, group_size=2, max_steps=16,
                   num_noop=2, temperature=1.6)  # fmt: skip
    r = RolloutWorker("spatial", executor, None, cfg).collect([0, 0], [1, 1], seed=3)
    i, c = np.nonzero(r.call_mask)
    obs = {"agentview": r.agentview[i, c], "eye_in_hand": r.eye_in_hand[i, c],
           "proprio": r.proprio[i, c]}  # fmt: skip
    batch = executor.model.encode_inputs(obs, [r.texts[a][b] for a, b in zip(i, c)],
                                         executor.tokenizer)  # fmt: skip
    with torch.no_grad():
        logp = executor.model.log_prob(batch, torch.as_tensor(r.bins[i, c]), 1.6)
    torch.testing.assert_close(logp, torch.as_tensor(r.log_probs[i, c]).flatten(1))


def test_evaluation_and_serving_take_the_hf_executor(trained):
    from hiroc.client import PolicyClient
    from hiroc.evaluation import evaluate_policy
    from hiroc.rl.config import RlConfig
    from hiroc.serve import Policy, PolicyServer, PolicySession

    executor = load_executor(trained["paligemma"][3])
    cfg = RlConfig(variant="no-planner", num_envs=2, group_size=2, max_steps=16,
                   num_noop=2)  # fmt: skip
    result = evaluate_policy("spatial", executor, None, cfg, [0], trials=2)
    assert result["tasks"][0]["trials"] == 2 and 0 <= result["average"] <= 1
    policy = Policy(executor, None, temperature=1.6, greedy=False)
    rng = np.random.default_rng(0)
    obs = {
        "agentview": rng.integers(0, 256, (32, 32, 3), dtype=np.uint8),
        "eye_in_hand": rng.integers(0, 256, (32, 32, 3), dtype=np.uint8),
        "proprio": rng.normal(size=8).astype(np.float32),
        "instruction": "pick up the black bowl and place it on the plate",
    }
    local = PolicySession(policy, seed=4)
    expected = [local.act(obs)["actions"] for _ in range(2)]
    with PolicyServer(policy, port=0) as server, PolicyClient(server.url) as client:
        client.reset(4)
        for want in expected:
            reply = client.act(obs)
            np.testing.assert_array_equal(reply["actions"], want)
            assert reply["subgoal"] == obs["instruction"]  # no planner: the instruction


PRESET = """
executor: {steps: 3, batch_size: 4, lr: 1.0e-2, augment: {shift: 0}, hf: {vision_size: 28}}
rl: {epochs: 1, num_envs: 2, group_size: 2, max_steps: 16, num_noop: 2, minibatches: 1,
     eval_every: 0, dynamic_sampling: "off"}
run: {task_ids: [0]}
"""


@pytest.mark.parametrize("family", FAMILIES)
def test_cli_trains_sft_then_rl(models, demos, family, tmp_path):
    from hiroc.cli import main

    preset = tmp_path / "preset.yaml"
    preset.write_text(
        PRESET if family == "qwen2_5_vl" else PRESET.replace(", hf: {vision_size: 28}", "")
    )
    data = str(demos.parent)
    argv = ["train", "executor", "--config", str(preset), "--data", data, "--backend", "hf",
            "--conditioning", "instruction", "--out", str(tmp_path / "sft")]  # fmt: skip
    assert main([*argv, "--model-path", str(models[family])]) == 0
    state = json.loads((tmp_path / "sft" / "checkpoint" / "trainer.json").read_text())
    assert state["backend"] == "hf" and state["family"] == family and state["step"] == 3
    rl = ["rl", "--suite", "spatial", "--config", str(preset), "--variant", "no-planner",
          "--executor", str(tmp_path / "sft"), "--out", str(tmp_path / "rl")]  # fmt: skip
    assert main(rl) == 0
    assert json.loads((tmp_path / "rl" / "checkpoint" / "trainer.json").read_text())["step"] == 1


def test_cli_refuses_what_would_train_the_wrong_model(models, demos, tmp_path, capsys):
    from hiroc.cli import main

    data = str(demos.parent)
    base = ["train", "executor", "--data", data, "--out", str(tmp_path / "run"), "--steps", "1"]
    assert main([*base, "--backend", "qwen2_5_vl", "--model-path", str(models["qwen2_5_vl"])]) == 2
    assert "executor's backends are builtin, hf, not qwen2_5_vl" in capsys.readouterr().err
    assert main([*base, "--backend", "hf"]) == 2
    assert "needs --model-path" in capsys.readouterr().err
    assert main([*base, "--model-path", str(models["qwen2_5_vl"])]) == 2  # builtin by default
    assert "--model-path is for the Hugging Face backends" in capsys.readouterr().err
    missing = tmp_path / "no-such-model"
    assert main([*base, "--backend", "hf", "--model-path", str(missing)]) == 2
    assert f"{missing}: no Hugging Face model there" in capsys.readouterr().err
    assert not (tmp_path / "run").exists()  # nothing was trained


def test_a_folder_with_another_model_is_a_clear_error(models, demos, tmp_path):
    other = tmp_path / "llama"
    other.mkdir()
    (other / "config.json").write_text(json.dumps({"model_type": "llama"}))
    with pytest.raises(ValueError, match="holds a 'llama' model; the hf executor takes"):
        build_hf_executor(other)
    # a run folder of the built-in executor does not resume as an hf one
    ds = ExecutorDataset([demos], "instruction")
    action_tok = ActionTokenizer.load(demos.parent / "action_stats.json")
    from hiroc.models.executor import ExecutorConfig

    small = ExecutorSftConfig(model=ExecutorConfig(d_model=32, n_layers=1, n_heads=2), steps=1)
    train_executor(ds, action_tok, small, run_dir=tmp_path / "builtin")
    with pytest.raises(ValueError, match="holds a builtin executor checkpoint, not a hf"):
        train_executor(ds, action_tok, sft_config("paligemma"), run_dir=tmp_path / "builtin",
                       model_path=models["paligemma"])  # fmt: skip


def test_paper_preset_names_the_papers_backends_and_settings():
    from hiroc.config import load_preset
    from hiroc.pipeline import Run

    assert load_preset("paper", "planner").backend == "qwen2_5_vl"
    executor = load_preset("paper", "executor")
    assert executor.backend == "hf" and executor.hf.vision_size == 224
    rl = load_preset("paper", "rl")
    assert (rl.replan_every, rl.temperature, rl.group_size, rl.num_envs) == (20, 1.6, 8, 64)
    assert (rl.lr, rl.max_steps, rl.rollout_epochs) == (2e-5, 512, 16)
    assert rl.rollout_epochs * rl.groups == 128  # groups a rank gathers per update
    with pytest.raises(ValueError, match="hiroc run trains the built-in models"):
        Run("unused", "spatial", "paper")


FSDP_BODY = """
from test_hf_executor import sft_config, ExecutorDataset, ActionTokenizer
from hiroc.train import train_executor
from pathlib import Path
demos = Path({demos!r})
model, _, _ = train_executor(ExecutorDataset([demos], "instruction"),
                             ActionTokenizer.load(demos.parent / "action_stats.json"),
                             sft_config("paligemma", batch_size=10_000), run_dir={run!r},
                             model_path={model!r})
assert not any(type(p).__name__ == "DTensor" for p in model.parameters())  # reloaded whole
"""


@pytest.mark.slow
def test_fsdp_on_two_gloo_ranks_matches_one_process(models, demos, tmp_path):
    """Every rank's batch is the whole demo, so FSDP's averaged gradient is the one process's:
    the gathered weights must match, and the checkpoint resumes in one process."""
    from fsdp_ranks import run_on_two_ranks
    from safetensors.torch import load_file

    ds = ExecutorDataset([demos], "instruction")
    action_tok = ActionTokenizer.load(demos.parent / "action_stats.json")
    one = tmp_path / "one"
    whole = sft_config("paligemma", batch_size=10_000)  # every sample in every batch
    train_executor(ds, action_tok, whole, run_dir=one, model_path=models["paligemma"])
    body = FSDP_BODY.format(demos=str(demos), run=str(tmp_path / "two"),
                            model=str(models["paligemma"]))  # fmt: skip
    run_on_two_ranks(body, tmp_path)
    two = load_file(tmp_path / "two" / "checkpoint" / "model.safetensors")
    ref = load_file(one / "checkpoint" / "model.safetensors")
    assert two.keys() == ref.keys()
    for k in ref:  # the ranks sum the samples in another order; AdamW magnifies the rounding
        torch.testing.assert_close(two[k], ref[k], atol=1e-3, rtol=1e-2)  # where a grad is ~0
    _, _, losses = train_executor(ds, action_tok, whole, run_dir=tmp_path / "two",
                                  model_path=models["paligemma"])  # fmt: skip
    assert len(losses) == STEPS  # the sharded checkpoint loads back in one process


@pytest.mark.cuda
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
@pytest.mark.parametrize("family", FAMILIES)
def test_cuda_path_places_everything_on_the_gpu_in_bf16(models, demos, family):
    from hiroc.models.hf_executor import default_dtype

    model, tok = build_hf_executor(models[family], sft_config(family).hf, "cuda")
    frozen = [p for p in model.parameters() if not p.requires_grad]
    assert all(p.device.type == "cuda" for p in model.parameters())
    assert {p.dtype for p in frozen} == {default_dtype("cuda")}
    cpu, _ = build_hf_executor(models[family], sft_config(family).hf, "cpu")
    action_tok = ActionTokenizer.load(demos.parent / "action_stats.json")
    action_tok = ActionTokenizer(action_tok.stats, vocab_end=model.vocab_size)
    obs, texts, batch = sample_batch(model, tok, demos)
    gpu_batch = {k: v.pin_memory().cuda(non_blocking=True) for k, v in batch.items()}
    with torch.no_grad():
        torch.testing.assert_close(model(gpu_batch).float().cpu(), cpu(batch), atol=0.1, rtol=0.1)
        if family == "paligemma":  # Qwen's vision tower reads the image grid on the host
            torch.cuda.set_sync_debug_mode("error")
            try:
                model(gpu_batch)
            finally:
                torch.cuda.set_sync_debug_mode("default")
    out = model.predict_action_chunk(obs, texts, tok, action_tok, 1.6,
                                     generator=torch.Generator().manual_seed(0))  # fmt: skip
    assert out["tokens"].shape == (3, 8, 7) and np.isfinite(out["log_probs"]).all()
    # one SFT step on the GPU
    batch = {**gpu_batch, "bins": torch.as_tensor(out["bins"]).cuda(),
             "mask": torch.ones(3, 8, dtype=torch.bool).cuda()}  # fmt: skip
    with torch.autocast("cuda", dtype=torch.bfloat16):
        loss = model.loss(batch)
    loss.backward()
    assert torch.isfinite(loss) and model.action_head.grad is not None
