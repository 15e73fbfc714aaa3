"""Planner SFT on D_plan samples: AdamW with warm-up and cosine decay, gradient clipping, token
cross-entropy (Eq. 1), seeded. The full command-line trainer (presets, checkpoints, logs) builds
on this loop.

    model, tok, history = train_planner(samples, PlannerSftConfig(steps=300))
    accuracy = evaluate_planner(model, tok, held_out)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import torch

from hiroc.data.planner_data import PlanSample
from hiroc.models.planner import PlannerConfig, PlannerModel, encode_batch
from hiroc.models.text import TextTokenizer


@dataclass
class PlannerSftConfig:
    model: PlannerConfig = field(default_factory=PlannerConfig)
    steps: int = 300
    batch_size: int = 32
    lr: float = 1e-3
    weight_decay: float = 0.01
    warmup: int = 20
    grad_clip: float = 1.0
    seed: int = 0


def cosine_lr(step: int, lr: float, warmup: int, steps: int) -> float:
    """Linear warm-up over `warmup` steps, then cosine decay to 0 at `steps`."""
    if step < warmup:
        return lr * (step + 1) / warmup
    t = (step - warmup) / max(1, steps - warmup)
    return lr * 0.5 * (1 + math.cos(math.pi * min(t, 1.0)))


def train_planner(
    samples: list[PlanSample],
    cfg: PlannerSftConfig | None = None,
    tokenizer: TextTokenizer | None = None,
) -> tuple[PlannerModel, TextTokenizer, list[float]]:
    """Trains a planner from scratch on `samples`; returns it, its tokenizer and the losses."""
    cfg = cfg or PlannerSftConfig()
    if not samples:
        raise ValueError("no planner samples to train on")
    torch.manual_seed(cfg.seed)
    rng = np.random.default_rng(cfg.seed)
    tok = tokenizer or TextTokenizer.train()
    model = PlannerModel(cfg.model, tok.vocab_size)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    images = np.stack([s.image for s in samples])
    history = []
    model.train()
    for step in range(cfg.steps):
        idx = rng.choice(len(samples), size=min(cfg.batch_size, len(samples)), replace=False)
        batch = encode_batch(
            images[idx],
            [samples[i].prompt for i in idx],
            [samples[i].label for i in idx],
            tok,
            cfg.model,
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


def evaluate_planner(
    model: PlannerModel, tok: TextTokenizer, samples: list[PlanSample], batch_size: int = 64
) -> float:
    """Exact-match next-subgoal accuracy over `samples`."""
    right = 0
    for first in range(0, len(samples), batch_size):
        chunk = samples[first : first + batch_size]
        images = torch.as_tensor(np.stack([s.image for s in chunk]))
        texts = model.generate(images, [s.prompt for s in chunk], tok)
        right += sum(t == s.label for t, s in zip(texts, chunk))
    return right / len(samples)
