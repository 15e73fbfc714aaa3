"""Planner SFT on D_plan samples with token cross-entropy (Eq. 1), through the shared loop
(AdamW, warm-up + cosine, clipping, resumable checkpoints).

    model, tok, history = train_planner(samples, PlannerSftConfig(steps=300))
    accuracy = evaluate_planner(model, tok, held_out)
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import torch

from hiroc.data.planner_data import PlanSample, samples_digest
from hiroc.models.planner import PlannerConfig, PlannerModel, encode_batch
from hiroc.models.text import TextTokenizer
from hiroc.train.loop import CHECKPOINT_EVERY, SftConfig, fit

PLANNER_BACKENDS = ("builtin", "qwen2_5_vl")


@dataclass
class PlannerSftConfig(SftConfig):
    model: PlannerConfig = field(default_factory=PlannerConfig)  # the built-in model's sizes
    backend: str = "builtin"  # or "qwen2_5_vl": Qwen2.5-VL + LoRA from a local folder

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.backend not in PLANNER_BACKENDS:
            raise ValueError(
                f"planner backend must be one of {', '.join(PLANNER_BACKENDS)}, "
                f"got {self.backend!r}"
            )


def train_planner(
    samples: list[PlanSample],
    cfg: PlannerSftConfig | None = None,
    tokenizer: TextTokenizer | None = None,
    run_dir: str | os.PathLike | None = None,
    checkpoint_every: int = CHECKPOINT_EVERY,
    progress: Callable[[int, float], None] | None = None,
    device: str = "cpu",
    init: PlannerModel | None = None,
    keep_every: int = 0,
) -> tuple[PlannerModel, TextTokenizer, list[float]]:
    """Trains a planner on `samples` (resuming from `run_dir`'s checkpoint if there is one),
    from a fresh model or, fine-tuning, from `init`'s weights (give its tokenizer too);
    returns it, its tokenizer and every step's loss. `keep_every` keeps snapshots along the way
    (`hiroc.train.loop.fit`)."""
    cfg = cfg or PlannerSftConfig()
    if not samples:
        raise ValueError("no planner samples to train on")
    tok = tokenizer or TextTokenizer.train()
    torch.manual_seed(cfg.seed)
    model = PlannerModel(cfg.model, tok.vocab_size)
    if init is not None:
        model.load_state_dict(init.state_dict())
    images = np.stack([s.image for s in samples])

    def make_batch(rng: np.random.Generator) -> dict:
        idx = rng.choice(len(samples), size=min(cfg.batch_size, len(samples)), replace=False)
        return encode_batch(
            images[idx],
            [samples[i].prompt for i in idx],
            [samples[i].label for i in idx],
            tok,
            cfg.model,
        )

    losses = fit(
        model,
        make_batch,
        cfg,
        run_dir,
        checkpoint_every,
        progress=progress,
        device=device,
        extra={
            "kind": "planner",
            "tokenizer": tok.to_json(),
            "image_size": int(images.shape[-2]),
            "data": samples_digest(samples),
        },
        keep_every=keep_every,
    )
    return model, tok, losses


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
