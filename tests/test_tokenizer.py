"""hiroc.ActionTokenizer against OpenVLA's formula written in NumPy, and its error handling."""

import json
import threading

import numpy as np
import pytest
import torch

import hiroc
from hiroc import ActionTokenizer
from hiroc.tokenizer import ActionStats


def reference_encode(actions, q01, q99, mask, vocab_end):
    """OpenVLA: q01/q99 normalization (masked), clip to [-1, 1], np.digitize, vocab_end - bin."""
    norm = np.where(mask, np.clip(2 * (actions - q01) / (q99 - q01 + 1e-8) - 1, -1, 1), actions)
    norm = np.where(mask & (q01 == q99), 0.0, norm)
    return vocab_end - np.digitize(np.clip(norm, -1, 1), np.linspace(-1, 1, 256))


def reference_decode(tokens, q01, q99, mask, vocab_end):
    bins = np.linspace(-1, 1, 256)
    centers = (bins[:-1] + bins[1:]) / 2
    x = centers[np.clip(vocab_end - tokens - 1, 0, 254)]
    return np.where(mask, 0.5 * (x + 1) * (q99 - q01 + 1e-8) + q01, x).astype(np.float32)


def libero_like(rng, n):
    a = rng.normal(0, 0.3, size=(n, 7)).astype(np.float32)
    a[:, 6] = np.where(rng.random(n) < 0.5, -1.0, 1.0)
    return a


@pytest.mark.parametrize("vocab_end", [256, 32000])
@pytest.mark.parametrize("shape", [(1, 7), (1000, 7), (4, 5, 7), (2, 3, 8, 7)])
def test_encode_decode_match_openvla_formula(rng, shape, vocab_end):
    train = libero_like(rng, 5000)
    tok = ActionTokenizer.from_actions(train, vocab_end=vocab_end)
    s = tok.stats
    x = (rng.normal(0, 0.4, size=shape)).astype(np.float32)  # includes values past q01/q99
    tokens = tok.encode(x)
    assert tokens.dtype == np.int64 and tokens.shape == shape
    np.testing.assert_array_equal(tokens, reference_encode(x, s.q01, s.q99, s.mask, vocab_end))
    assert tokens.min() >= tok.vocab_start and tokens.max() < tok.vocab_end
    decoded = tok.decode(tokens)
    assert decoded.dtype == np.float32 and decoded.shape == shape
    np.testing.assert_allclose(
        decoded, reference_decode(tokens, s.q01, s.q99, s.mask, vocab_end), rtol=0, atol=1e-7
    )


def test_decode_inverts_encode_within_one_bin(rng):
    train = libero_like(rng, 20000)
    tok = ActionTokenizer.from_actions(train)
    s = tok.stats
    x = rng.uniform(s.q01, s.q99, size=(3000, 7)).astype(np.float32)
    x[:, 6] = np.clip(x[:, 6], -1, 1)
    width = np.where(s.mask, (s.q99 - s.q01) / 255, 2 / 255)  # one bin in action units
    err = np.abs(tok.decode(tok.encode(x)) - x)
    assert np.all(err <= width + 1e-6)


def test_bounds_normalization_is_the_formula_on_min_and_max(rng):
    """OpenVLA-OFT's `bounds`: the same formula with the data's min and max for q01 and q99, so
    the actions beyond q01/q99 (clipped by the default, `bounds_q99`) keep their values."""
    train = libero_like(rng, 5000)
    train[:20, 3] = 0.95  # a rare large rotation, beyond q99
    q99 = ActionTokenizer.from_actions(train)
    tok = ActionTokenizer(q99.stats, 32000, normalization="bounds")
    s = tok.stats
    x = rng.uniform(s.min, s.max, size=(2000, 7)).astype(np.float32)
    x[:, 6] = np.clip(x[:, 6], -1, 1)
    np.testing.assert_array_equal(tok.encode(x), reference_encode(x, s.min, s.max, s.mask, 32000))
    back = tok.decode(tok.encode(x))
    np.testing.assert_allclose(
        back, reference_decode(tok.encode(x), s.min, s.max, s.mask, 32000), rtol=0, atol=1e-7
    )
    width = np.where(s.mask, (s.max - s.min) / 255, 2 / 255)
    assert np.all(np.abs(back - x) <= width + 1e-6)
    big = np.zeros((1, 7), np.float32)
    big[0, 3] = 0.95
    assert abs(tok.decode(tok.encode(big))[0, 3] - 0.95) <= width[3]
    assert q99.decode(q99.encode(big))[0, 3] <= s.q99[3] + 1e-6  # the default clips it
    assert q99.normalization == "bounds_q99" and "bounds)" in repr(tok)


def test_the_normalization_is_saved_and_checked(tmp_path, rng):
    tok = ActionTokenizer(ActionTokenizer.from_actions(libero_like(rng, 500)).stats, 256, "bounds")
    back = ActionTokenizer.load(tok.save(tmp_path / "s.json"))
    assert back.normalization == "bounds"
    x = libero_like(rng, 40)
    np.testing.assert_array_equal(back.encode(x), tok.encode(x))
    entry = tok.to_dict()
    del entry["tokenizer"]["normalization"]  # a file of OpenVLA's or an older hiroc's
    assert ActionTokenizer.from_dict(entry).normalization == "bounds_q99"
    entry["tokenizer"]["normalization"] = "normal"
    with pytest.raises(
        ValueError, match=r"s\.json\.tokenizer\.normalization must be one of bounds_q99, bounds"
    ):
        ActionTokenizer.from_dict(entry, "s.json")
    with pytest.raises(ValueError, match="normalization must be one of"):
        ActionTokenizer(tok.stats, normalization="q99")


def test_edges_are_numpy_linspace():
    tok = ActionTokenizer.from_actions(np.zeros((2, 7), np.float32))
    np.testing.assert_array_equal(tok.bin_edges, np.linspace(-1, 1, 256))
    assert tok.bin_centers.shape == (255,)


def test_statistics_match_numpy(rng):
    a = rng.normal(size=(4321, 7)).astype(np.float32) * np.arange(1, 8, dtype=np.float32)
    s = ActionTokenizer.from_actions(a).stats
    a64 = a.astype(np.float64)
    np.testing.assert_allclose(s.q01, np.quantile(a64, 0.01, axis=0), rtol=1e-6)
    np.testing.assert_allclose(s.q99, np.quantile(a64, 0.99, axis=0), rtol=1e-6)
    np.testing.assert_allclose(s.mean, a64.mean(0), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(s.std, a64.std(0), rtol=1e-5)
    np.testing.assert_array_equal(s.min, a.min(0))
    np.testing.assert_array_equal(s.max, a.max(0))
    np.testing.assert_array_equal(s.mask, [True] * 6 + [False])
    assert s.num_transitions == 4321


def test_constant_dimension_maps_to_bin_of_zero():
    a = np.zeros((10, 7), np.float32)
    a[:, 0] = 0.3
    tok = ActionTokenizer.from_actions(a)
    t = tok.encode(np.full((1, 7), 0.9, np.float32))
    assert t[0, 0] == 256 - np.digitize(0.0, np.linspace(-1, 1, 256))
    assert tok.decode(t)[0, 0] == pytest.approx(0.3, abs=1e-6)


def test_torch_tensors_in_and_out(rng):
    tok = ActionTokenizer.from_actions(libero_like(rng, 100))
    x = torch.randn(6, 8, 7) * 0.3
    t = tok.encode(x)
    assert isinstance(t, torch.Tensor) and t.dtype == torch.int64 and t.shape == (6, 8, 7)
    np.testing.assert_array_equal(t.numpy(), tok.encode(x.numpy()))
    back = tok.decode(t)
    assert isinstance(back, torch.Tensor) and back.dtype == torch.float32


def test_out_arrays_are_written_in_place(rng):
    tok = ActionTokenizer.from_actions(libero_like(rng, 100))
    x = libero_like(rng, 50)
    out = np.zeros((50, 7), np.int64)
    assert tok.encode(x, out=out) is out
    np.testing.assert_array_equal(out, tok.encode(x))
    dec = np.zeros((50, 7), np.float32)
    assert tok.decode(out, out=dec) is dec


def test_threads_give_identical_results(rng):
    tok = ActionTokenizer.from_actions(libero_like(rng, 1000))
    x = libero_like(rng, 300_000)
    n = hiroc.get_num_threads()
    try:
        hiroc.set_num_threads(1)
        one = tok.encode(x)
        hiroc.set_num_threads(4)
        four = tok.encode(x)
    finally:
        hiroc.set_num_threads(n)
    np.testing.assert_array_equal(one, four)


def test_concurrent_python_threads(rng):
    tok = ActionTokenizer.from_actions(libero_like(rng, 1000))
    x = libero_like(rng, 200_000)
    expected = tok.encode(x)
    results, errors = [], []

    def work():
        try:
            for _ in range(5):
                results.append(np.array_equal(tok.encode(x), expected))
        except Exception as e:  # pragma: no cover - reported below
            errors.append(e)

    threads = [threading.Thread(target=work) for _ in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors and all(results) and len(results) == 15


def test_save_load_round_trip(tmp_path, rng):
    tok = ActionTokenizer.from_actions(libero_like(rng, 500), vocab_end=32000)
    path = tok.save(tmp_path / "libero_spatial_stats.json", name="libero_spatial")
    assert list(tmp_path.iterdir()) == [path]  # no temp file left behind
    data = json.loads(path.read_text())
    assert set(data["libero_spatial"]["action"]) == {
        "q01",
        "q99",
        "mean",
        "std",
        "min",
        "max",
        "mask",
    }
    back = ActionTokenizer.load(path)
    assert back.vocab_end == 32000 and back.stats == tok.stats
    x = libero_like(rng, 40)
    np.testing.assert_array_equal(back.encode(x), tok.encode(x))


def test_load_errors_name_the_problem(tmp_path, rng):
    with pytest.raises(FileNotFoundError, match="missing.json"):
        ActionTokenizer.load(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ValueError, match="bad.json: not valid JSON"):
        ActionTokenizer.load(bad)
    tok = ActionTokenizer.from_actions(libero_like(rng, 50))
    good = tok.save(tmp_path / "s.json")
    data = json.loads(good.read_text())
    del data["actions"]["action"]["q99"]
    good.write_text(json.dumps(data))
    with pytest.raises(ValueError, match="missing key 'q99'"):
        ActionTokenizer.load(good)
    two = tmp_path / "two.json"
    two.write_text(json.dumps({"a": {}, "b": {}}))
    with pytest.raises(ValueError, match="pass name="):
        ActionTokenizer.load(two)


def test_q99_below_q01_is_rejected():
    z = np.zeros(7)
    q99 = np.ones(7)
    q99[2] = -1
    with pytest.raises(ValueError, match="q99 < q01 at dimension 2"):
        ActionStats(q01=z, q99=q99, mean=z, std=z, min=z, max=z, mask=np.ones(7, bool))


def test_a_malformed_stats_file_is_rejected(tmp_path, rng):
    tok = ActionTokenizer.from_actions(libero_like(rng, 50))
    good = json.loads(tok.save(tmp_path / "s.json").read_text())
    for key, value, message in [
        ("mask", ["false"] * 7, "'mask' must hold booleans"),
        ("mask", [1] * 7, "'mask' must hold booleans"),
        ("q01", ["0.1"] * 7, "'q01' must hold numbers"),
        ("std", [-1.0] + [0.1] * 6, "'std' is negative at dimension 0"),
        ("min", [5.0] * 7, "max < min at dimension 0"),
    ]:
        data = json.loads(json.dumps(good))
        data["actions"]["action"][key] = value
        path = tmp_path / "bad.json"
        path.write_text(json.dumps(data))
        with pytest.raises(ValueError, match=message):
            ActionTokenizer.load(path)


def test_bad_actions_raise_value_error_with_index(rng):
    tok = ActionTokenizer.from_actions(libero_like(rng, 50))
    x = libero_like(rng, 10).reshape(2, 5, 7)
    x[1, 2, 4] = np.nan
    with pytest.raises(ValueError, match=r"NaN or inf at index \(1, 2, 4\)"):
        tok.encode(x)
    x[1, 2, 4] = 0
    x[0, 3, 0] = np.inf
    with pytest.raises(ValueError, match=r"\(0, 3, 0\)"):
        tok.encode(x)
    with pytest.raises(ValueError, match=r"shape \(\.\.\., 7\)"):
        tok.encode(np.zeros((3, 6), np.float32))
    with pytest.raises(ValueError, match="must be float32, got float64"):
        tok.encode(np.zeros((3, 7)))
    with pytest.raises(ValueError, match="C-contiguous"):
        tok.encode(np.zeros((7, 3), np.float32).T)
    nan_train = libero_like(rng, 20)
    nan_train[4, 1] = np.nan
    with pytest.raises(ValueError, match=r"index \(4, 1\)"):
        ActionTokenizer.from_actions(nan_train)


def test_bad_tokens_raise_value_error_with_index(rng):
    tok = ActionTokenizer.from_actions(libero_like(rng, 50), vocab_end=1000)
    t = np.full((3, 7), 900, np.int64)
    t[2, 5] = 999 + 1
    msg = r"token 1000 at index \(2, 5\) is outside .*\[744, 1000\)"
    with pytest.raises(ValueError, match=msg):
        tok.decode(t)
    t[2, 5] = 743
    with pytest.raises(ValueError, match="token 743"):
        tok.decode(t)
    with pytest.raises(ValueError, match="must be int64, got int32"):
        tok.decode(t.astype(np.int32))


def test_lists_and_foreign_dtypes(rng):
    tok = ActionTokenizer.from_actions(libero_like(rng, 50))
    x = [[0.1, -0.2, 0.0, 0.05, 0.0, 0.3, 1.0]]
    np.testing.assert_array_equal(tok.encode(x), tok.encode(np.asarray(x, np.float32)))
    with pytest.raises(ValueError, match="tokens must be int64, got float64"):
        tok.decode([[1.9] * 7])
    with pytest.raises(ValueError, match="out must be a NumPy array or a CPU tensor"):
        tok.encode(np.zeros((1, 7), np.float32), out=[[0] * 7])
    with pytest.raises(ValueError, match="actions must be float32, got torch.bfloat16"):
        tok.encode(torch.zeros(2, 7, dtype=torch.bfloat16))


@pytest.mark.filterwarnings("ignore:.*fork.*:DeprecationWarning")
def test_pool_works_in_a_forked_child(rng):
    """DataLoader workers fork: the child must rebuild the thread pool, not wait on dead threads."""
    import os
    import select

    tok = ActionTokenizer.from_actions(libero_like(rng, 100))
    x = libero_like(rng, 200_000)
    expected = tok.encode(x)  # starts the pool in the parent
    r, w = os.pipe()
    pid = os.fork()
    if pid == 0:  # child: encode with the (rebuilt) pool and report
        ok = np.array_equal(tok.encode(x), expected)
        os.write(w, b"1" if ok else b"0")
        os._exit(0)
    os.close(w)
    ready, _, _ = select.select([r], [], [], 60)
    result = os.read(r, 1) if ready else b""
    os.close(r)
    if not ready:
        os.kill(pid, 9)
    os.waitpid(pid, 0)
    assert result == b"1", "the forked child hung or gave different tokens"
