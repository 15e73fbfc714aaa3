"""The built-in planner: its BPE text tokenizer, the prefix-LM model, and SFT that learns."""

import numpy as np
import pytest
import torch

from hiroc.data import generate, load_task_demos, planner_samples, task_path
from hiroc.models.planner import PlannerConfig, PlannerModel, encode_batch
from hiroc.models.text import TextTokenizer, task_corpus
from hiroc.train import PlannerSftConfig, evaluate_planner, train_planner


@pytest.fixture(scope="module")
def tok():
    return TextTokenizer.train()


def test_tokenizer_round_trips_the_task_corpus(tok, tmp_path):
    assert (tok.pad_id, tok.bos_id, tok.eos_id) == (0, 1, 2)
    corpus = task_corpus()
    assert len(corpus) > 400
    for line in corpus:
        assert tok.decode(tok.encode(line)) == line
    # trained on the task words: a subgoal is a handful of tokens, not bytes
    assert len(tok.encode("place the cream cheese in the basket")) <= 8
    assert TextTokenizer.train().to_json() == tok.to_json()  # deterministic
    path = tok.save(tmp_path / "tok.json")
    assert TextTokenizer.load(path).encode("lift the moka pot") == tok.encode("lift the moka pot")
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(ValueError, match="bad.json"):
        TextTokenizer.load(tmp_path / "bad.json")
    with pytest.raises(FileNotFoundError):
        TextTokenizer.load(tmp_path / "absent.json")


def test_planner_writes_left_to_right(tok):
    torch.manual_seed(0)
    cfg = PlannerConfig(d_model=32, n_layers=1, n_heads=2)
    model = PlannerModel(cfg, tok.vocab_size).eval()
    images = torch.randint(0, 255, (2, 32, 32, 3), dtype=torch.uint8)
    batch = encode_batch(
        images,
        ["Task: a. Previous subgoal: none.", "Task: b."],
        ["lift the black bowl", "approach the plate"],
        tok,
        cfg,
    )
    logits = model(batch["images"], batch["prompt"], batch["prompt_pad"], batch["label_in"])
    assert logits.shape == (2, batch["label_in"].shape[1], tok.vocab_size)
    # a later subgoal token cannot change the predictions before it
    changed = batch["label_in"].clone()
    changed[:, -1] = 5
    again = model(batch["images"], batch["prompt"], batch["prompt_pad"], changed)
    assert torch.allclose(logits[:, :-1], again[:, :-1], atol=1e-6)
    # but the image does
    other = model(torch.zeros_like(images), batch["prompt"], batch["prompt_pad"], changed)
    assert not torch.allclose(other[:, 0], again[:, 0])
    assert model.loss(batch).item() > 0
    with pytest.raises(ValueError, match="max_prompt"):
        encode_batch(images, ["word " * 100] * 2, ["x", "y"], tok, cfg)


def greedy_by_forward(model, images, prompts, tok):
    """The reference decoder: a full forward pass over the whole sequence per token."""
    from hiroc.models.planner import encode_prompts

    batch = encode_prompts(prompts, tok, model.config, truncate=True)
    out = torch.full((len(prompts), 1), tok.bos_id, dtype=torch.long)
    done = torch.zeros(len(prompts), dtype=torch.bool)
    steps = []
    for _ in range(model.config.max_label - 1):
        logits = model(images, batch["prompt"], batch["prompt_pad"], out)[:, -1]
        steps.append(logits)
        nxt = logits.argmax(-1).masked_fill(done, tok.pad_id)
        out = torch.cat([out, nxt[:, None]], 1)
        done |= nxt == tok.eos_id
    return out[:, 1:], steps


def test_cached_decoding_matches_full_forward_passes(tok):
    torch.manual_seed(0)
    cfg = PlannerConfig(d_model=32, n_layers=2, n_heads=2, max_label=10)
    model = PlannerModel(cfg, tok.vocab_size).eval()
    images = torch.randint(0, 255, (3, 2, 32, 32, 3), dtype=torch.uint8)
    # prompts of different lengths: the padded keys must stay out of the cached attention
    prompts = ["Task: pick up the black bowl.", "Task: a.", "Task: lift it. Previous: none."]
    ref, _ = greedy_by_forward(model, images, prompts, tok)
    texts = []
    for row in ref.tolist():
        texts.append(tok.decode(row[: row.index(tok.eos_id)] if tok.eos_id in row else row))
    assert model.generate(images, prompts, tok) == texts
    # the step logits themselves agree, not just their argmax
    from hiroc.models.planner import encode_prompts

    batch = encode_prompts(prompts, tok, cfg)
    prefix = model._prefix(images, batch["prompt"])
    p = batch["prompt"].shape[1]
    keep = torch.cat(
        [torch.ones(3, prefix.shape[1] - p, dtype=torch.bool), ~batch["prompt_pad"]], 1
    )
    caches = [[] for _ in model.body.layers]
    x = prefix
    with torch.no_grad():
        for layer, cache in zip(model.body.layers, caches):
            x = model._cached_layer(layer, x, cache, keep)
        label = torch.tensor([[tok.bos_id, 7, 9]] * 3)
        full = model(images, batch["prompt"], batch["prompt_pad"], label)
        for i in range(3):
            keep = torch.cat([keep, torch.ones(3, 1, dtype=torch.bool)], 1)
            x = model._label(label[:, i : i + 1], p + i)
            for layer, cache in zip(model.body.layers, caches):
                x = model._cached_layer(layer, x, cache, keep)
            step = model.head(model.norm(x[:, -1]))
            torch.testing.assert_close(step, full[:, i], atol=1e-5, rtol=1e-4)


@pytest.mark.slow
def test_planner_sft_learns_the_next_subgoal_on_held_out_episodes(tmp_path, tok):
    generate("spatial", 3, tmp_path, task_ids=[0, 1], camera_size=32)
    train, test = [], []
    for task_id in (0, 1):
        demos = load_task_demos(task_path(tmp_path, "spatial", task_id))
        for s in planner_samples(demos, replan_every=2):  # dense queries: more samples
            (test if s.episode.endswith("demo_2") else train).append(s)
    cfg = PlannerSftConfig(model=PlannerConfig(d_model=64, n_layers=2), steps=400)
    model, tok, losses = train_planner(train, cfg, tok)
    assert np.mean(losses[-20:]) < 0.05 * np.mean(losses[:5])
    assert evaluate_planner(model, tok, test) >= 0.9
