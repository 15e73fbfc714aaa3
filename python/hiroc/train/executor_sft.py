"""Executor SFT on D_exe (subgoal-conditioned for HiRoC's alignment stage, instruction-conditioned
for the flat baselines): token cross-entropy over the 56 action tokens (Eq. 2), through the shared
loop (AdamW, warm-up + cosine, clipping, resumable checkpoints).

    model, tok, history = train_executor(dataset, action_tokenizer, ExecutorSftConfig(steps=300))
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch

from hiroc.data.executor_data import ExecutorDataset
from hiroc.models.executor import ExecutorConfig, ExecutorModel, encode_training_batch
from hiroc.models.text import TextTokenizer
from hiroc.tokenizer import ActionTokenizer
from hiroc.train.loop import CHECKPOINT_EVERY, SftConfig, fit
from hiroc.train.trained import TrainedExecutor, executor_fields


@dataclass
class ExecutorSftConfig(SftConfig):
    model: ExecutorConfig = field(default_factory=ExecutorConfig)


def train_executor(
    dataset: ExecutorDataset,
    action_tokenizer: ActionTokenizer,
    cfg: ExecutorSftConfig | None = None,
    tokenizer: TextTokenizer | None = None,
    run_dir: str | os.PathLike | None = None,
    checkpoint_every: int = CHECKPOINT_EVERY,
    progress: Callable[[int, float], None] | None = None,
    device: str = "cpu",
) -> tuple[ExecutorModel, TextTokenizer, list[float]]:
    cfg = cfg or ExecutorSftConfig()
    if len(dataset) == 0:
        raise ValueError("no executor samples to train on")
    tok = tokenizer or TextTokenizer.train()
    torch.manual_seed(cfg.seed)
    model = ExecutorModel(cfg.model, tok.vocab_size)

    def make_batch(rng: np.random.Generator) -> dict:
        idx = rng.choice(len(dataset), size=min(cfg.batch_size, len(dataset)), replace=False)
        return encode_training_batch(
            [dataset[int(i)] for i in idx], tok, action_tokenizer, cfg.model
        )

    losses = fit(
        model,
        make_batch,
        cfg,
        run_dir,
        checkpoint_every,
        progress=progress,
        device=device,
        extra=executor_fields(
            TrainedExecutor(model, tok, action_tokenizer, dataset.conditioning, dataset.image_size)
        ),
    )
    return model, tok, losses
