"""The built-in executor: OFT-style parallel decoding of 8 x 7 action tokens, its RL interface
(log_prob, entropy, sampling) and SFT that learns."""

import numpy as np
import pytest
import torch

from hiroc import ActionTokenizer
from hiroc.data import ExecutorDataset, generate, task_path
from hiroc.models.executor import (
    Augment,
    ExecutorConfig,
    ExecutorModel,
    augment_images,
    encode_training_batch,
    proprio_features,
    soft_targets,
    spatial_softmax,
    to_float_images,
)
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
    cfg = ExecutorConfig(d_model=32, n_layers=1, n_heads=2, channels=16, keypoints=8)
    model = ExecutorModel(cfg, tok.vocab_size).eval()
    samples = [ds[0], ds[5], ds[len(ds) - 1]]
    batch = encode_training_batch(model, samples, tok, atok)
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
    # a planner's overlong subgoal is read up to max_text tokens; an SFT text is checked
    long = "word " * 80
    batch = model.encode_inputs(obs_of(samples[:1]), [long], tok)
    assert batch["text"][0].tolist() == tok.encode(long)[: model.config.max_text]
    assert model.predict_action_chunk(obs_of(samples[:1]), [long], tok, atok)["tokens"].shape
    with pytest.raises(ValueError, match="max_text"):
        model.encode_texts([long], tok)


@pytest.mark.slow
def test_executor_sft_learns_the_demo_actions(data, tok):
    ds, atok = data
    cfg = ExecutorSftConfig(
        model=ExecutorConfig(d_model=64, n_layers=2), steps=200, ema=0.9, augment=Augment(shift=0)
    )
    model, tok, losses = train_executor(ds, atok, cfg, tok)
    assert np.mean(losses[-10:]) < 0.5 * np.mean(losses[:5])
    samples = [ds[i] for i in range(0, len(ds), 5)]
    batch = encode_training_batch(model, samples, tok, atok)
    out = model.predict_action_chunk(
        obs_of(samples), [s["text"] for s in samples], tok, atok, greedy=True
    )
    mask = batch["mask"].numpy()
    error = np.abs(out["actions"] - np.stack([s["actions"] for s in samples]))[mask].mean()
    assert error < 0.1  # actions span [-1, 1]


def test_augmentation_is_drawn_from_the_callers_generator():
    aug = Augment(shift=0.125, brightness=0.2, contrast=0.2)
    a, b = aug.draw(np.random.default_rng(3), 5, 32), aug.draw(np.random.default_rng(3), 5, 32)
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert a["aug_shift"].shape == (2, 5, 2) and a["aug_shift"].abs().max() <= 4
    x = torch.rand(5, 3, 32, 32) * 2 - 1
    same = augment_images(x, torch.zeros(5, 2, dtype=torch.long), torch.ones(5), torch.zeros(5))
    assert torch.allclose(same, x)
    # a shift of (dy, dx) = (2, -1) moves the content up by 2 and right by 1 pixel
    moved = augment_images(x[:1], torch.tensor([[2, -1]]), torch.ones(1), torch.zeros(1))
    assert torch.allclose(moved[0, :, :-2, 1:], x[0, :, 2:, :-1], atol=1e-6)
    with pytest.raises(ValueError, match="shift"):
        Augment(shift=0.6)


def test_subgoal_jitter_shifts_each_samples_text_by_at_most_its_reach(data, tok, monkeypatch):
    from hiroc.train.executor_sft import BatchMaker

    ds, atok = data
    asked = []
    real = ds.batch
    monkeypatch.setattr(
        ds, "batch", lambda idx, text_shift=None: asked.append(text_shift) or real(idx, text_shift)
    )
    model = ExecutorModel(ExecutorConfig(d_model=32, n_layers=1), tok.vocab_size)

    def batch(jitter: int, seed: int) -> dict:
        cfg = ExecutorSftConfig(batch_size=64, augment=Augment(subgoal_jitter=jitter))
        return BatchMaker(ds, model, tok, atok, cfg)(np.random.default_rng(seed))

    a, b = batch(8, 1), batch(8, 1)
    assert all(torch.equal(a[k], b[k]) for k in a)  # drawn from the caller's generator
    assert asked[0].min() >= -8 and asked[0].max() <= 8 and np.abs(asked[0]).max() > 0
    batch(0, 1)
    assert asked[-1] is None  # no jitter: each sample's own step
    with pytest.raises(ValueError, match="subgoal_jitter"):
        Augment(subgoal_jitter=-1)


def test_shifts_are_replicate_padding_then_a_crop(rng):
    # the reference written from the definition (DrQ): pad each frame by its edge pixels, then
    # crop the window the shift names
    x = torch.as_tensor(rng.random((6, 3, 16, 16)), dtype=torch.float32) * 2 - 1
    shift = torch.as_tensor(rng.integers(-3, 4, (6, 2)))
    padded = torch.nn.functional.pad(x, (3, 3, 3, 3), mode="replicate")
    want = torch.stack(
        [padded[i, :, 3 + dy : 3 + dy + 16, 3 + dx : 3 + dx + 16] for i, (dy, dx) in
         enumerate(shift.tolist())]
    )  # fmt: skip
    got = augment_images(x, shift, torch.ones(6), torch.zeros(6))
    torch.testing.assert_close(got, want)  # the contrast step adds and takes the mean
    # frames from uint8 (B, H, W, 3) keep their channels-last layout through the augmentation
    frames = to_float_images(torch.as_tensor(rng.integers(0, 256, (6, 16, 16, 3), np.uint8)))
    out = augment_images(frames, shift, torch.full((6,), 1.1), torch.full((6,), 0.05))
    assert out.is_contiguous(memory_format=torch.channels_last)


def test_the_last_layer_computes_only_the_step_queries(rng, tok, monkeypatch):
    # the logits equal those of the whole body run over every row, then cut to the queries
    cfg = ExecutorConfig(d_model=32, n_layers=2, n_heads=2, channels=16, keypoints=4)
    model = ExecutorModel(cfg, tok.vocab_size)
    obs = {
        "agentview": rng.integers(0, 256, (3, 16, 16, 3), np.uint8),
        "eye_in_hand": rng.integers(0, 256, (3, 16, 16, 3), np.uint8),
        "proprio": rng.standard_normal((3, 8)).astype(np.float32),
    }
    batch = model.encode_inputs(obs, ["lift the bowl", "open the drawer", "lift the bowl"], tok)
    got = model(batch)
    chunk = model.config.chunk
    monkeypatch.setattr(model, "_queries_out", lambda x: model.body(x)[:, -chunk:])
    torch.testing.assert_close(got, model(batch))


def test_soft_targets_spread_over_neighbouring_bins():
    q = soft_targets(torch.tensor([0, 100, 255]), 1.0)
    assert torch.allclose(q.sum(-1), torch.ones(3))
    assert q.argmax(-1).tolist() == [0, 100, 255]
    assert q[1, 101] == q[1, 99] and 0 < q[1, 101] < q[1, 100] and q[1, 104] == 0


@pytest.mark.parametrize("sigma", [0.5, 1.0, 2.5])
def test_soft_targets_match_the_formula(sigma, rng):
    # the table's rows against the Gaussian written out per target, cut at 3 sigma, on (B, 56)
    target = torch.as_tensor(rng.integers(0, 256, (4, 56)))
    d = np.arange(256)[None, None] - target.numpy()[..., None]
    q = np.exp(-0.5 * (d / sigma) ** 2) * (np.abs(d) <= 3 * sigma)
    want = q / q.sum(-1, keepdims=True)
    assert np.allclose(soft_targets(target, sigma).numpy(), want, atol=1e-7)


def test_spatial_softmax_finds_the_peak():
    maps = torch.full((1, 2, 9, 9), -1e4)
    maps[0, 0, 0, 8] = 0  # top right: x = 1, y = -1
    maps[0, 1, 4, 4] = 0  # centre
    assert torch.allclose(spatial_softmax(maps), torch.tensor([[1.0, -1.0, 0.0, 0.0]]))


def test_proprio_orientation_is_continuous_across_the_axis_angle_flip():
    # a gripper pointing down is a rotation of about pi: axis-angle flips sign across it
    a = torch.tensor([[0.4, 0.0, 1.0, np.pi - 1e-3, 0, 0, 0.04, 0.04]])
    b = torch.tensor([[0.4, 0.0, 1.0, -(np.pi - 1e-3), 0, 0, 0.04, 0.04]])
    fa, fb = proprio_features(a), proprio_features(b)
    assert fa.shape == (1, 14) and torch.allclose(fa, fb, atol=3e-3)
    rot = proprio_features(torch.tensor([[0, 0, 0, 0, 0, np.pi / 2, 0, 0]]))[0, 3:12].view(3, 3)
    assert torch.allclose(rot, torch.tensor([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]]), atol=1e-6)


def test_config_errors():
    with pytest.raises(ValueError, match="multiple of n_heads"):
        ExecutorConfig(d_model=30, n_heads=4)
    with pytest.raises(ValueError, match="channels"):
        ExecutorConfig(channels=12)
