"""The built-in executor: OFT-style parallel decoding of 8 x 7 action tokens, its RL interface
(log_prob, entropy, sampling) and SFT that learns."""

import numpy as np
import pytest
import torch

from hiroc import ActionTokenizer
from hiroc.data import ExecutorDataset, generate, task_path
from hiroc.models.executor import ExecutorConfig, ExecutorModel, encode_training_batch
from hiroc.models.text import TextTokenizer
from hiroc.train import ExecutorSftConfig, train_executor

SIZE = 32


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    out = tmp_path_factory.mktemp("exe")
    generate("spatial", 2, out, task_ids=[0], camera_size=SIZE)
    path = task_path(out, "spatial", 0)
    return ExecutorDataset([path]), ActionTokenizer.load(path.parent / "action_stats.json")


@pytest.fixture(scope="module")
def tok():
    return TextTokenizer.train()


def obs_of(samples):
    return {k: np.stack([s[k] for s in samples]) for k in ("agentview", "eye_in_hand", "proprio")}


def test_one_forward_pass_gives_56_token_distributions(data, tok):
    ds, atok = data
    torch.manual_seed(0)
    cfg = ExecutorConfig(d_model=32, n_layers=1, n_heads=2)
    model = ExecutorModel(cfg, tok.vocab_size).eval()
    samples = [ds[0], ds[5], ds[len(ds) - 1]]
    batch = encode_training_batch(samples, tok, atok, cfg)
    assert model(batch).shape == (3, 56, 256)
    texts = [s["text"] for s in samples]
    out = model.predict_action_chunk(obs_of(samples), texts, tok, atok, greedy=True)
    assert out["tokens"].shape == out["log_probs"].shape == out["actions"].shape == (3, 8, 7)
    assert (out["tokens"] >= atok.vocab_start).all() and (out["tokens"] < atok.vocab_end).all()
    assert np.allclose(out["actions"], atok.decode(out["tokens"]))
    # log_prob of the chosen bins equals what predict reported; entropy is in (0, ln 256]
    lp = model.log_prob(batch, torch.as_tensor(out["bins"]))
    assert np.allclose(lp.detach().numpy().reshape(3, 8, 7), out["log_probs"], atol=1e-5)
    ent = model.entropy(batch).detach()
    assert ((ent > 0) & (ent <= np.log(256) + 1e-4)).all()
    # sampling at a temperature is seeded by its generator
    runs = [
        model.predict_action_chunk(
            obs_of(samples),
            texts,
            tok,
            atok,
            temperature=1.6,
            generator=torch.Generator().manual_seed(3),
        )["tokens"]
        for _ in range(2)
    ]
    assert np.array_equal(runs[0], runs[1])
    # masked steps do not count in the loss
    full = model.loss(batch).item()
    batch["bins"][:, 4:] = 0
    batch["mask"][:, 4:] = False
    assert model.loss(batch).item() != full
    with pytest.raises(ValueError, match="max_text"):
        model.predict_action_chunk(obs_of(samples[:1]), ["word " * 80], tok, atok)


@pytest.mark.slow
def test_executor_sft_learns_the_demo_actions(data, tok):
    ds, atok = data
    cfg = ExecutorSftConfig(model=ExecutorConfig(d_model=64, n_layers=2), steps=200)
    model, tok, losses = train_executor(ds, atok, cfg, tok)
    assert np.mean(losses[-10:]) < 0.5 * np.mean(losses[:5])
    samples = [ds[i] for i in range(0, len(ds), 5)]
    batch = encode_training_batch(samples, tok, atok, cfg.model)
    out = model.predict_action_chunk(
        obs_of(samples), [s["text"] for s in samples], tok, atok, greedy=True
    )
    mask = batch["mask"].numpy()
    error = np.abs(out["actions"] - np.stack([s["actions"] for s in samples]))[mask].mean()
    assert error < 0.1  # actions span [-1, 1]
