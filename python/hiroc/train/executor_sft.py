"""Executor SFT on D_exe (subgoal-conditioned for HiRoC's alignment stage, instruction-conditioned
for the flat baselines): token cross-entropy over the 56 action tokens (Eq. 2), AdamW with
warm-up and cosine decay, gradient clipping, seeded.

    model, tok, history = train_executor(dataset, action_tokenizer, ExecutorSftConfig(steps=300))
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from hiroc.data.executor_data import ExecutorDataset
from hiroc.models.executor import ExecutorConfig, ExecutorModel, encode_training_batch
from hiroc.models.text import TextTokenizer
from hiroc.tokenizer import ActionTokenizer
from hiroc.train.planner_sft import cosine_lr


@dataclass
class ExecutorSftConfig:
    model: ExecutorConfig = field(default_factory=ExecutorConfig)
    steps: int = 300
    batch_size: int = 32
    lr: float = 1e-3
    weight_decay: float = 0.01
    warmup: int = 20
    grad_clip: float = 1.0
    seed: int = 0


def train_executor(
    dataset: ExecutorDataset,
    action_tokenizer: ActionTokenizer,
    cfg: ExecutorSftConfig | None = None,
    tokenizer: TextTokenizer | None = None,
) -> tuple[ExecutorModel, TextTokenizer, list[float]]:
    cfg = cfg or ExecutorSftConfig()
    if len(dataset) == 0:
        raise ValueError("no executor samples to train on")
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    tok = tokenizer or TextTokenizer.train()
    model = ExecutorModel(cfg.model, tok.vocab_size)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    history = []
    model.train()
    for step in range(cfg.steps):
        idx = rng.choice(len(dataset), size=min(cfg.batch_size, len(dataset)), replace=False)
        batch = encode_training_batch(
            [dataset[int(i)] for i in idx], tok, action_tokenizer, cfg.model
        )
        for group in opt.param_groups:
            group["lr"] = cosine_lr(step, cfg.lr, cfg.warmup, cfg.steps)
        loss = model.loss(batch)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
        opt.step()
        history.append(loss.item())
    model.eval()
    return model, tok, history
