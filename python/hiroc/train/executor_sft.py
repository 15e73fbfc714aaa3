"""Executor SFT on D_exe (subgoal-conditioned for HiRoC's alignment stage, instruction-conditioned
for the flat baselines): token cross-entropy over the 56 action tokens (Eq. 2), through the shared
loop (AdamW, warm-up + cosine, clipping, a moving average of the weights, resumable checkpoints).

    model, tok, history = train_executor(dataset, action_tokenizer, ExecutorSftConfig(steps=300))
    cfg = ExecutorSftConfig(backend="hf")                  # a transformers VLM (hiroc[hf])
    model, tok, history = train_executor(dataset, action_tokenizer, cfg, model_path="models/qwen")

A batch is drawn, augmented and tokenized from a generator seeded by (seed, step), so a resumed
run sees the batches the uninterrupted one would have.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from hiroc.data.executor_data import ExecutorDataset
from hiroc.models import hf, hf_executor
from hiroc.models.executor import (
    ActionChunkPolicy,
    Augment,
    ExecutorConfig,
    ExecutorModel,
    TrainedExecutor,
)
from hiroc.models.hf_executor import HfExecutorConfig
from hiroc.models.text import TextTokenizer
from hiroc.tokenizer import ActionTokenizer, check_normalization
from hiroc.train.loop import CHECKPOINT_EVERY, SftConfig, fit, rank_and_world, read_trainer_json
from hiroc.train.trained import executor_fields, load_executor

BACKENDS = ("builtin", hf_executor.BACKEND)


@dataclass
class ExecutorSftConfig(SftConfig):
    model: ExecutorConfig = field(default_factory=ExecutorConfig)  # the built-in model's sizes
    augment: Augment = field(default_factory=Augment)
    backend: str = "builtin"  # or "hf": a transformers VLM from a local folder (model_path)
    hf: HfExecutorConfig = field(default_factory=HfExecutorConfig)
    # the bounds of the action bins (hiroc.tokenizer): OpenVLA-OFT's bounds_q99 clips the 1% of
    # actions beyond q01/q99; bounds keeps the data's whole range
    action_normalization: str = "bounds_q99"

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.backend not in BACKENDS:
            raise ValueError(
                f"executor backend must be one of {', '.join(BACKENDS)}, got {self.backend!r}"
            )
        check_normalization(self.action_normalization, "executor action_normalization")


class BatchMaker:
    """Training batches of an ExecutorDataset: the conditioning texts are encoded once (by the
    model, with its tokenizer), the action chunks binned in one C++ call per batch."""

    def __init__(
        self,
        dataset: ExecutorDataset,
        model: ActionChunkPolicy,
        tok,
        action_tok: ActionTokenizer,
        cfg: ExecutorSftConfig,
    ) -> None:
        if dataset.chunk != model.config.chunk:
            raise ValueError(
                f"the dataset's chunks have {dataset.chunk} actions, the model's "
                f"{model.config.chunk}"
            )
        self.dataset, self.action_tok, self.cfg = dataset, action_tok, cfg
        self.text_rows = model.encode_texts(dataset.texts, tok)

    def __call__(self, rng: np.random.Generator) -> dict:
        n = len(self.dataset)
        idx = rng.choice(n, size=min(self.cfg.batch_size, n), replace=False)
        jitter = self.cfg.augment.subgoal_jitter
        shift = rng.integers(-jitter, jitter + 1, len(idx)) if jitter else None
        s = self.dataset.batch(idx, text_shift=shift)
        rows = torch.as_tensor(s["text_index"])
        bins = self.action_tok.encode(s["actions"]) - self.action_tok.vocab_start
        batch = {
            "agentview": torch.as_tensor(s["agentview"]),
            "eye_in_hand": torch.as_tensor(s["eye_in_hand"]),
            "proprio": torch.as_tensor(s["proprio"]),
            **{k: v[rows] for k, v in self.text_rows.items()},
            "bins": torch.as_tensor(bins),
            "mask": torch.as_tensor(s["mask"]),
        }
        return {**batch, **self.cfg.augment.draw(rng, len(idx), self.dataset.image_size)}


def train_executor(
    dataset: ExecutorDataset,
    action_tokenizer: ActionTokenizer,
    cfg: ExecutorSftConfig | None = None,
    tokenizer: TextTokenizer | None = None,
    run_dir: str | os.PathLike | None = None,
    checkpoint_every: int = CHECKPOINT_EVERY,
    progress: Callable[[int, float], None] | None = None,
    device: str = "cpu",
    model_path: str | os.PathLike | None = None,
    keep_every: int = 0,
) -> tuple[ActionChunkPolicy, object, list[float]]:
    """SFT of the executor `cfg.backend` names: the built-in model (its text tokenizer:
    `tokenizer`, or one trained on the task corpus) or the hf executor built from the local VLM
    at `model_path` (its own tokenizer; the action tokens become the vocabulary's last 256 ids).
    Under torchrun the hf executor is sharded with FSDP2; it then comes back reloaded whole
    from the checkpoint. `keep_every` keeps snapshots along the way (`hiroc.train.loop.fit`).
    Returns (model, tokenizer, this rank's losses)."""
    cfg = cfg or ExecutorSftConfig()
    if len(dataset) == 0:
        raise ValueError("no executor samples to train on")
    _check_resumable(run_dir, cfg.backend, model_path)
    sharded = False
    vocab_end = action_tokenizer.vocab_end
    if cfg.backend == hf_executor.BACKEND:
        model, tok = hf_executor.build_hf_executor(model_path, cfg.hf, device, seed=cfg.seed)
        vocab_end = model.vocab_size
        if rank_and_world()[1] > 1:
            hf.shard(model)
            sharded = True
    else:
        tok = tokenizer or TextTokenizer.train()
        torch.manual_seed(cfg.seed)
        model = ExecutorModel(cfg.model, tok.vocab_size)
    action_tokenizer = ActionTokenizer(action_tokenizer.stats, vocab_end, cfg.action_normalization)
    sigma = cfg.augment.label_sigma
    losses = fit(
        model,
        BatchMaker(dataset, model, tok, action_tokenizer, cfg),
        cfg,
        run_dir,
        checkpoint_every,
        progress=progress,
        device=device,
        extra={
            **executor_fields(
                TrainedExecutor(
                    model, tok, action_tokenizer, dataset.conditioning, dataset.image_size
                )
            ),
            "data": dataset.fingerprint,
        },
        loss_fn=lambda m, b: m.loss(b, label_sigma=sigma),
        keep_every=keep_every,
    )
    if sharded and run_dir is not None:  # a sharded model cannot run on one rank's shards
        model = load_executor(run_dir, device).model
    return model, tok, losses


def _check_resumable(run_dir, backend: str, model_path) -> None:
    """`model_path` goes with the hf backend only, and a run folder's checkpoint must be of the
    same backend (and base model) to resume."""
    if backend == hf_executor.BACKEND and model_path is None:
        raise ValueError("the hf executor needs model_path: a local model folder")
    if backend != hf_executor.BACKEND and model_path is not None:
        raise ValueError(f"model_path is for the hf executor, not the {backend} one")
    state = read_trainer_json(run_dir) if run_dir is not None else None
    if state is None:
        return
    held = state.get("backend") or "builtin"
    if state.get("kind") != "executor" or held != backend:
        raise ValueError(
            f"{run_dir}: holds a {held} {state.get('kind')} checkpoint, not a {backend} "
            "executor; train in another folder"
        )
    if model_path is not None and state.get("model_path") != str(Path(model_path).resolve()):
        raise ValueError(
            f"{run_dir}: its checkpoint adapts {state.get('model_path')}, not {model_path}"
        )
