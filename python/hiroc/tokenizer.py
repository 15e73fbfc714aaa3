"""Action tokenizer with OpenVLA semantics, running in the C++ core
(docs/reference/action_tokens.md).

Each action dimension is normalized with the dataset's 1st/99th percentiles to [-1, 1]
(`2 (x - q01) / (q99 - q01 + 1e-8) - 1`, clipped; a dimension with q01 == q99 maps to 0), except
masked-out dimensions (the gripper), which pass through and are only clipped: OpenVLA-OFT's
`bounds_q99` normalization. Its `bounds` (`normalization="bounds"`) takes the dataset's min and
max in their place, so no action of the data is clipped (`NormalizationType` in OpenVLA-OFT's
prismatic/vla/constants.py). The normalized value is binned with np.digitize over
`linspace(-1, 1, 256)` and the token is `vocab_end - bin`, so the 256 action tokens are
`[vocab_end - 256, vocab_end)`. With the default `vocab_end=256` tokens are 0..255 and index a
256-way action head directly. Decoding maps a token to the centre of its bin (255 centres) and
un-normalizes: it inverts encoding up to one bin width.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hiroc import _core
from hiroc.utils.io import atomic_write_json, read_json

NUM_BINS: int = _core.NUM_BINS
# OpenVLA-OFT's names: the bounds an action dimension is normalized with to [-1, 1]
NORMALIZATIONS = {"bounds_q99": ("q01", "q99"), "bounds": ("min", "max")}
_STAT_KEYS = ("q01", "q99", "mean", "std", "min", "max")


def check_normalization(value: str, name: str = "normalization") -> None:
    """Raises a ValueError naming `name` unless `value` is a key of NORMALIZATIONS."""
    if value not in NORMALIZATIONS:
        raise ValueError(f"{name} must be one of {', '.join(NORMALIZATIONS)}, got {value!r}")


def default_mask(dim: int) -> np.ndarray:
    """OpenVLA's mask: normalize every dimension but the last (the gripper)."""
    mask = np.ones(dim, dtype=bool)
    mask[-1] = False
    return mask


@dataclass(frozen=True, eq=False)
class ActionStats:
    """Per-dimension action statistics (each a float32 array of shape (dim,)); `mask` is bool."""

    q01: np.ndarray
    q99: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    min: np.ndarray
    max: np.ndarray
    mask: np.ndarray
    num_transitions: int = 0

    def __post_init__(self) -> None:
        for key in _STAT_KEYS:
            values = np.asarray(getattr(self, key))
            if values.dtype.kind not in "fiu":  # "1.0" or true would convert silently
                raise ValueError(f"stats '{key}' must hold numbers, got {getattr(self, key)!r}")
            object.__setattr__(self, key, values.astype(np.float32))
        mask = np.asarray(self.mask)
        if mask.dtype != bool:  # np.asarray(["false"], bool) is True
            raise ValueError(f"stats 'mask' must hold booleans (true/false), got {self.mask!r}")
        object.__setattr__(self, "mask", mask)
        dim = self.q01.shape
        for key in (*_STAT_KEYS, "mask"):
            arr = getattr(self, key)
            if arr.ndim != 1 or arr.shape != dim:
                raise ValueError(f"stats '{key}' has shape {arr.shape}, expected {dim} like q01")
            if key != "mask" and not np.all(np.isfinite(arr)):
                bad = int(np.flatnonzero(~np.isfinite(arr))[0])
                raise ValueError(f"stats '{key}' is not finite at dimension {bad}")
        if dim[0] == 0:
            raise ValueError("stats have zero dimensions")
        span = np.flatnonzero(~np.isfinite(self.q99 - self.q01))
        if span.size:
            raise ValueError(f"q99 - q01 overflows float32 at dimension {int(span[0])}")
        for low, high in (("q01", "q99"), ("min", "max")):
            lo, hi = getattr(self, low), getattr(self, high)
            wrong = np.flatnonzero(hi < lo)
            if wrong.size:
                d = int(wrong[0])
                raise ValueError(f"{high} < {low} at dimension {d} ({low}={lo[d]}, {high}={hi[d]})")
        negative = np.flatnonzero(self.std < 0)
        if negative.size:
            d = int(negative[0])
            raise ValueError(f"stats 'std' is negative at dimension {d} ({self.std[d]})")

    @property
    def dim(self) -> int:
        return int(self.q01.shape[0])

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ActionStats):
            return NotImplemented
        return self.num_transitions == other.num_transitions and all(
            np.array_equal(getattr(self, k), getattr(other, k)) for k in (*_STAT_KEYS, "mask")
        )

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {k: [float(v) for v in getattr(self, k)] for k in _STAT_KEYS}
        out["mask"] = [bool(v) for v in self.mask]
        return out


class ActionTokenizer:
    """Continuous actions (..., dim) float32 <-> action tokens (..., dim) int64.

    Build it from data with `ActionTokenizer.from_actions(actions)` or from saved statistics with
    `ActionTokenizer.load(path)`. `encode` and `decode` accept NumPy arrays or CPU torch tensors,
    read them in place (no copy) and release the GIL; large batches use the core's threads.
    """

    def __init__(
        self, stats: ActionStats, vocab_end: int = NUM_BINS, normalization: str = "bounds_q99"
    ) -> None:
        if not isinstance(stats, ActionStats):
            raise TypeError("stats must be an ActionStats")
        if int(vocab_end) < NUM_BINS:
            raise ValueError(f"vocab_end must be >= {NUM_BINS}, got {vocab_end}")
        check_normalization(normalization)
        self.stats = stats
        self.normalization = normalization
        core_stats = _core.ActionStats()
        for key in _STAT_KEYS:
            setattr(core_stats, key, getattr(stats, key).tolist())
        # the core normalizes with its q01 and q99: they carry the bounds chosen
        low, high = NORMALIZATIONS[normalization]
        core_stats.q01, core_stats.q99 = getattr(stats, low).tolist(), getattr(stats, high).tolist()
        core_stats.mask = stats.mask.astype(np.uint8).tolist()
        self._core = _core.ActionTokenizer(core_stats, int(vocab_end))

    # construction ---------------------------------------------------------------------------
    @classmethod
    def from_actions(
        cls, actions: Any, mask: Any = None, vocab_end: int = NUM_BINS
    ) -> ActionTokenizer:
        """Tokenizer with the statistics of `actions` (..., dim) float32, computed in C++:
        np.quantile's linear q01/q99, mean, population std, min, max. `mask` defaults to every
        dimension but the last (the gripper)."""
        arr = _as_array(actions, np.float32, "actions")
        if arr.ndim < 2 or arr.shape[-1] == 0 or arr.size == 0:
            raise ValueError(f"actions must be (N, dim) with N >= 1, got shape {arr.shape}")
        dim = arr.shape[-1]
        mask = default_mask(dim) if mask is None else np.asarray(mask, dtype=bool)
        if mask.shape != (dim,):
            raise ValueError(f"mask must have shape ({dim},), got {mask.shape}")
        s = _core.compute_action_stats(arr, mask.astype(np.uint8).tolist())
        stats = ActionStats(
            **{k: getattr(s, k) for k in _STAT_KEYS}, mask=mask, num_transitions=arr.size // dim
        )
        return cls(stats, vocab_end)

    # properties -----------------------------------------------------------------------------
    @property
    def dim(self) -> int:
        return self.stats.dim

    @property
    def vocab_end(self) -> int:
        return self._core.vocab_end

    @property
    def vocab_start(self) -> int:
        """First action token id; token - vocab_start indexes a 256-way head."""
        return self._core.vocab_start

    @property
    def bin_edges(self) -> np.ndarray:
        return np.asarray(self._core.edges)

    @property
    def bin_centers(self) -> np.ndarray:
        return np.asarray(self._core.centers)

    # encode / decode ------------------------------------------------------------------------
    def encode(self, actions: Any, out: Any = None) -> Any:
        """actions (..., dim) float32 -> tokens (..., dim) int64 (same type as the input)."""
        arr = _as_array(actions, np.float32, "actions")
        self._check_last_dim(arr, "actions")
        res = _output(out, arr.shape, np.int64, "out")
        self._core.encode(arr, res)
        return _like(actions, res, out)

    def decode(self, tokens: Any, out: Any = None) -> Any:
        """tokens (..., dim) int64 -> actions (..., dim) float32 at bin centres."""
        arr = _as_array(tokens, np.int64, "tokens")
        self._check_last_dim(arr, "tokens")
        res = _output(out, arr.shape, np.float32, "out")
        self._core.decode(arr, res)
        return _like(tokens, res, out)

    def _check_last_dim(self, arr: np.ndarray, name: str) -> None:
        if arr.ndim == 0 or arr.shape[-1] != self.dim:
            raise ValueError(f"{name} must have shape (..., {self.dim}), got {arr.shape}")

    # persistence ----------------------------------------------------------------------------
    def save(self, path: str | os.PathLike, name: str = "actions") -> Path:
        """Write OpenVLA-style statistics JSON `{name: {"action": {...}, ...}}`, atomically."""
        return atomic_write_json(path, {name: self.to_dict()})

    def to_dict(self) -> dict:
        """One named entry of the statistics file (what a checkpoint embeds)."""
        return {
            "action": self.stats.to_dict(),
            "num_transitions": int(self.stats.num_transitions),
            "tokenizer": {
                "num_bins": NUM_BINS,
                "vocab_end": self.vocab_end,
                "normalization": self.normalization,
            },
        }

    @classmethod
    def load(cls, path: str | os.PathLike, name: str | None = None) -> ActionTokenizer:
        """Read a file written by `save` (or OpenVLA's dataset_statistics.json; pick `name`)."""
        data = read_json(path)
        if not isinstance(data, dict) or not data:
            raise ValueError(f"{path}: expected a JSON object of named statistics")
        if name is None:
            if len(data) != 1:
                raise ValueError(f"{path}: holds {sorted(data)}; pass name= to choose one")
            name = next(iter(data))
        if name not in data:
            raise ValueError(f"{path}: no statistics named '{name}' (has {sorted(data)})")
        return cls.from_dict(data[name], f"{path}: '{name}'")

    @classmethod
    def from_dict(cls, entry: Any, where: str = "statistics") -> ActionTokenizer:
        """The inverse of `to_dict`; errors name `where`."""
        action = entry.get("action") if isinstance(entry, dict) else None
        if not isinstance(action, dict):
            raise ValueError(f"{where} has no 'action' statistics")
        for key in (*_STAT_KEYS, "mask"):
            if key not in action:
                raise ValueError(f"{where}.action is missing key '{key}'")
        try:
            stats = ActionStats(
                **{k: action[k] for k in _STAT_KEYS},
                mask=action["mask"],
                num_transitions=int(entry.get("num_transitions", 0)),
            )
        except (TypeError, ValueError) as e:
            raise ValueError(f"{where}.action: {e}") from e
        tokenizer = entry.get("tokenizer", {})
        # files without the field (OpenVLA's, older hiroc's) are bounds_q99
        normalization = tokenizer.get("normalization", "bounds_q99")
        check_normalization(normalization, f"{where}.tokenizer.normalization")
        return cls(stats, int(tokenizer.get("vocab_end", NUM_BINS)), normalization)

    def __repr__(self) -> str:
        return (
            f"ActionTokenizer(dim={self.dim}, bins={NUM_BINS}, "
            f"tokens=[{self.vocab_start}, {self.vocab_end}), {self.normalization})"
        )


def _is_tensor(x: Any) -> bool:
    mod = type(x).__module__
    return mod.startswith("torch") and hasattr(x, "numpy")


def _as_array(x: Any, dtype: type, name: str) -> np.ndarray:
    """A NumPy view of `x` (no copy) after checking dtype and layout."""
    want = np.dtype(dtype)
    if _is_tensor(x):
        if x.device.type != "cpu":
            raise ValueError(f"{name} must be on the CPU, got a tensor on {x.device}")
        if str(x.dtype) != f"torch.{want.name}":
            raise ValueError(f"{name} must be {want.name}, got {x.dtype}")
        x = x.detach().numpy()
    elif not isinstance(x, np.ndarray):
        # Python lists: convert when the kind matches (no caller buffer to preserve)
        x = np.asarray(x)
        if x.dtype.kind == want.kind or (want.kind == "f" and x.dtype.kind in "iu"):
            x = x.astype(want)
    if x.dtype != dtype:
        raise ValueError(
            f"{name} must be {np.dtype(dtype).name}, got {x.dtype}; convert with "
            f".astype(np.{np.dtype(dtype).name})"
        )
    if not x.flags.c_contiguous:
        raise ValueError(f"{name} must be C-contiguous; pass np.ascontiguousarray({name})")
    return x


def _output(out: Any, shape: tuple, dtype: type, name: str) -> np.ndarray:
    if out is None:
        return np.empty(shape, dtype=dtype)
    if not (isinstance(out, np.ndarray) or _is_tensor(out)):
        raise ValueError(f"{name} must be a NumPy array or a CPU tensor, got {type(out).__name__}")
    arr = _as_array(out, dtype, name)
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    if not arr.flags.writeable:
        raise ValueError(f"{name} is read-only")
    return arr


def _like(original: Any, result: np.ndarray, out: Any) -> Any:
    if out is not None:
        return out
    if _is_tensor(original):
        import torch

        return torch.from_numpy(result)
    return result
