"""The supervised training loop both built-in models share: AdamW with warm-up and cosine decay,
gradient clipping, a seeded batch draw per step, and checkpoints that a killed run resumes from.

A checkpoint is a folder, `RUN/checkpoint/`: `model.safetensors`, `optimizer.pt` and
`trainer.json` (step, losses, config). It is written whole under a temporary name and then swapped
in, so a kill leaves the previous checkpoint intact. Batches depend on (seed, step) only, so a
resumed run continues exactly as the uninterrupted one would have.
"""

from __future__ import annotations

import json
import math
import os
import shutil
from collections.abc import Callable
from dataclasses import asdict, dataclass, is_dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch


@dataclass
class SftConfig:
    """The optimisation settings every SFT run has; each model's config adds its `model`."""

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


def save_checkpoint(
    run_dir: str | os.PathLike,
    model: torch.nn.Module,
    opt,
    step: int,
    losses: list[float],
    config: Any,
    extra: dict | None = None,
) -> Path:
    from safetensors.torch import save_file

    final = Path(run_dir) / "checkpoint"
    tmp = Path(run_dir) / f".checkpoint.tmp{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    save_file(
        {k: v.contiguous() for k, v in model.state_dict().items()}, str(tmp / "model.safetensors")
    )
    torch.save(opt.state_dict(), tmp / "optimizer.pt")
    state = {
        "step": step,
        "losses": losses,
        "config": asdict(config) if is_dataclass(config) else config,
        **(extra or {}),
    }
    (tmp / "trainer.json").write_text(json.dumps(state))
    old = Path(run_dir) / f".checkpoint.old{os.getpid()}"
    if final.exists():
        final.rename(old)
    tmp.rename(final)
    shutil.rmtree(old, ignore_errors=True)
    return final


def load_checkpoint(run_dir: str | os.PathLike) -> dict | None:
    """The checkpoint's trainer.json plus `model` (state dict) and `optimizer`; None if absent."""
    from safetensors.torch import load_file

    path = Path(run_dir) / "checkpoint"
    if not path.is_dir():
        return None
    try:
        state = json.loads((path / "trainer.json").read_text())
        state["model"] = load_file(str(path / "model.safetensors"))
        state["optimizer"] = torch.load(path / "optimizer.pt", weights_only=True)
    except (OSError, ValueError, RuntimeError) as e:
        raise ValueError(f"{path}: unreadable checkpoint ({e})") from e
    return state


def fit(
    model: torch.nn.Module,
    make_batch: Callable[[np.random.Generator], dict],
    cfg: SftConfig,
    run_dir: str | os.PathLike | None = None,
    checkpoint_every: int = 0,
    extra: dict | None = None,
    progress: Callable[[int, float], None] | None = None,
) -> list[float]:
    """Trains `model` for cfg.steps, resuming from `run_dir`'s checkpoint when there is one;
    returns every step's loss."""
    torch.manual_seed(cfg.seed)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    losses: list[float] = []
    start = 0
    if run_dir is not None and (state := load_checkpoint(run_dir)) is not None:
        model.load_state_dict(state["model"])
        opt.load_state_dict(state["optimizer"])
        start, losses = int(state["step"]), list(state["losses"])
    model.train()
    for step in range(start, cfg.steps):
        batch = make_batch(np.random.default_rng([cfg.seed, step]))
        for group in opt.param_groups:
            group["lr"] = cosine_lr(step, cfg.lr, cfg.warmup, cfg.steps)
        loss = model.loss(batch)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
        opt.step()
        losses.append(loss.item())
        if progress:
            progress(step, losses[-1])
        done = step + 1
        if run_dir is not None and (
            done == cfg.steps or (checkpoint_every and done % checkpoint_every == 0)
        ):
            save_checkpoint(run_dir, model, opt, done, losses, cfg, extra)
    model.eval()
    return losses
