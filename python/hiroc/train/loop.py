"""The supervised training loop both built-in models share: AdamW with warm-up and cosine decay,
gradient clipping, a seeded batch draw per step, and checkpoints that a killed run resumes from.

A checkpoint is a folder, `RUN/checkpoint/`: `model.safetensors`, `optimizer.pt`, `trainer.json`
(step, losses, config) and, when the config keeps an exponential moving average of the weights
(`ema` > 0), `ema.safetensors`: those are the weights a trained model is loaded with. It is written
whole under a temporary name, fsynced, and renamed in as the next generation
(`hiroc.utils.io.write_folder_atomically`), so a kill at any instant leaves a complete checkpoint,
which the next run finds and resumes from. A checkpoint records the settings it was made with (the
config, the tokenizer, the data's digest, ...): resuming with other ones is refused, naming them.
With `keep_every` the checkpoint of those steps is kept (hard links) as
`RUN/snapshots/step_NNNNNN/`, itself a run folder (`load_executor` reads it): the model along its
training, for a curve of success against SFT steps.
Batches depend on (seed, step) only, so a resumed run continues exactly as the uninterrupted one
would have. The run folder is locked while a run writes it."""

from __future__ import annotations

# torch.distributed pieces and the metrics writer load where used (start-up of a plain run).
import copy
import functools
import inspect
import json
import math
import numbers
import os
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, is_dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from hiroc.utils.devices import to_device
from hiroc.utils.io import lock_folder, recover_folder, resolve_folder, write_folder_atomically
from hiroc.utils.settings import check_settings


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
    ema: float = 0.0  # decay of the weights' moving average (0: none); evaluation uses it

    def __post_init__(self) -> None:
        if isinstance(self.steps, bool) or not isinstance(self.steps, int) or self.steps < 1:
            raise ValueError(f"steps must be a positive integer, got {self.steps!r}")
        if not isinstance(self.batch_size, int) or self.batch_size < 1:
            raise ValueError(f"batch_size must be a positive integer, got {self.batch_size!r}")
        if not (isinstance(self.lr, (int, float)) and self.lr > 0):
            raise ValueError(f"lr must be a positive number, got {self.lr!r}")
        if not 0 <= self.ema < 1:
            raise ValueError(f"ema must be in [0, 1), got {self.ema!r}")
        for name in ("warmup", "seed", "weight_decay"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        if not self.grad_clip > 0:
            raise ValueError(f"grad_clip must be > 0, got {self.grad_clip!r}")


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
    ema: dict[str, torch.Tensor] | None = None,
) -> Path:
    state = {
        "step": step,
        "losses": losses,
        "config": asdict(config) if is_dataclass(config) else config,
        **(extra or {}),
    }
    return _write_checkpoint(run_dir, model.state_dict(), opt.state_dict(), state, ema)


def _write_checkpoint(
    run_dir: str | os.PathLike,
    weights: dict[str, torch.Tensor],
    optimizer: dict,
    state: dict,
    ema: dict[str, torch.Tensor] | None,
) -> Path:
    from safetensors.torch import save_file

    def write(tmp: Path) -> None:
        save_file({k: v.contiguous() for k, v in weights.items()}, str(tmp / "model.safetensors"))
        if ema is not None:
            save_file({k: v.contiguous() for k, v in ema.items()}, str(tmp / "ema.safetensors"))
        torch.save(optimizer, tmp / "optimizer.pt")
        (tmp / "trainer.json").write_text(json.dumps(state))

    return write_folder_atomically(Path(run_dir) / "checkpoint", write)


def snapshot_folder(run_dir: str | os.PathLike, step: int) -> Path:
    """The run folder `fit(keep_every=...)` keeps the checkpoint of `step` in."""
    return Path(run_dir) / "snapshots" / f"step_{step:06d}"


def copy_checkpoint(source_run: str | os.PathLike, dest_run: str | os.PathLike) -> None:
    """Puts `source_run`'s newest complete checkpoint at `dest_run`/checkpoint (atomically, as a
    new generation). Its files are hard links where the filesystem allows: a checkpoint
    generation is never written again once complete, so a copy that takes no room is safe."""
    import shutil

    source = resolve_folder(Path(source_run) / "checkpoint")
    if source is None:
        raise FileNotFoundError(f"{source_run}: no checkpoint to copy")

    def link_or_copy(src: str, dst: str) -> None:
        try:
            os.link(src, dst)
        except OSError:  # another filesystem, or one without hard links
            shutil.copy2(src, dst)

    write_folder_atomically(
        Path(dest_run) / "checkpoint",
        lambda tmp: shutil.copytree(source, tmp, copy_function=link_or_copy, dirs_exist_ok=True),
    )


def keep_snapshot(run_dir: str | os.PathLike, step: int) -> None:
    """Puts the run's current checkpoint at snapshot_folder(run_dir, step)."""
    copy_checkpoint(run_dir, snapshot_folder(run_dir, step))


def snapshots(run_dir: str | os.PathLike) -> dict[int, Path]:
    """{step: run folder} of the snapshots `fit(keep_every=...)` kept in `run_dir`, by step."""
    root = Path(run_dir) / "snapshots"
    found = {}
    for d in root.glob("step_*") if root.is_dir() else ():
        if d.name[5:].isdigit() and resolve_folder(d / "checkpoint") is not None:
            found[int(d.name[5:])] = d
    return dict(sorted(found.items()))


def read_trainer_json(run_dir: str | os.PathLike) -> dict | None:
    """A run folder's checkpoint/trainer.json without the weights; None if there is none."""
    folder = resolve_folder(Path(run_dir) / "checkpoint")
    path = None if folder is None else folder / "trainer.json"
    if path is None or not path.is_file():
        return None
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise ValueError(f"{path}: unreadable ({e})") from e


def checkpoint_backend(run_dir: str | os.PathLike) -> str | None:
    """The "backend" a run folder's checkpoint names (None for a built-in model's checkpoint or
    no checkpoint), read without loading weights."""
    state = read_trainer_json(run_dir)
    return None if state is None else state.get("backend")


def load_checkpoint(run_dir: str | os.PathLike) -> dict | None:
    """The newest complete checkpoint's trainer.json plus `model` (state dict), `optimizer` and
    `ema` (the moving-average state dict, or None); None if there is no checkpoint. A damaged
    file is a ValueError naming it."""
    for _ in range(3):
        path = resolve_folder(Path(run_dir) / "checkpoint")
        if path is None:
            return None
        try:
            return _read_checkpoint(path, Path(run_dir) / "checkpoint")
        except ValueError:
            if path.is_dir():
                raise
            # a writer replaced this generation while it was read: read the new one
    raise ValueError(f"{run_dir}/checkpoint: replaced while being read, three times over")


def _read_checkpoint(path: Path, shown: Path) -> dict:
    from safetensors.torch import load_file

    def read(name: str, reader: Callable[[Path], Any]) -> Any:
        try:
            return reader(path / name)
        # a damaged file fails in whatever way its reader does (safetensors' SafetensorError,
        # pickle's UnpicklingError, EOFError, ...): all of them mean the same here
        except Exception as e:
            raise ValueError(
                f"{shown / name}: damaged or unreadable ({type(e).__name__}: {e}); remove "
                f"{shown.parent} to start that training afresh"
            ) from e

    state = read("trainer.json", lambda p: json.loads(p.read_text()))
    if not isinstance(state, dict) or "step" not in state:
        raise ValueError(f"{shown / 'trainer.json'}: not a checkpoint's trainer state")
    state["model"] = read("model.safetensors", lambda p: load_file(str(p)))
    state["optimizer"] = read("optimizer.pt", lambda p: torch.load(p, weights_only=True))
    ema = path / "ema.safetensors"
    state["ema"] = read(ema.name, lambda p: load_file(str(p))) if ema.is_file() else None
    return state


def recover_checkpoint(run_dir: str | os.PathLike) -> None:
    """Puts back the newest complete checkpoint a killed save left in `run_dir` and removes the
    rest (`hiroc.utils.io.recover_folder`); under torchrun rank 0 does it, the others wait."""
    import torch.distributed as dist

    rank, world = rank_and_world()
    if rank == 0:
        recover_folder(Path(run_dir) / "checkpoint")
    if world > 1:
        dist.barrier()


def resume_state(
    run_dir: str | os.PathLike, settings: dict, ignore: tuple[str, ...] = ()
) -> dict | None:
    """What a run that writes `run_dir` resumes from: puts back the newest complete checkpoint a
    killed save left (and removes the rest), loads it, and refuses it if it was made with other
    `settings` (keys of trainer.json; `ignore` names those that may change: "config.epochs")."""
    recover_checkpoint(run_dir)
    state = load_checkpoint(run_dir)
    if state is not None:
        check_settings(
            _with_added({k: state[k] for k in settings if k in state}, settings),
            settings,
            f"{run_dir}/checkpoint",
            "train into another folder, or remove this one to start afresh",
            ignore,
        )
    return state


# settings a checkpoint records that older hiroc did not, with the value that does what it did
ADDED_TO_CHECKPOINTS = {
    ("config", "action_normalization"): "bounds_q99",
    ("action_stats", "tokenizer", "normalization"): "bounds_q99",
}


def _with_added(recorded: dict, wanted: dict) -> dict:
    """`recorded` (a copy) with each of ADDED_TO_CHECKPOINTS filled in where `wanted` has the
    setting and `recorded` has its section but not the setting."""
    recorded = copy.deepcopy(recorded)
    for path, value in ADDED_TO_CHECKPOINTS.items():
        have, want = recorded, wanted
        for key in path[:-1]:
            have, want = have.get(key), want.get(key)
            if not isinstance(have, dict) or not isinstance(want, dict):
                break
        else:
            if path[-1] in want:
                have.setdefault(path[-1], value)
    return recorded


def load_weights(module: torch.nn.Module, weights: dict, where: str) -> None:
    """`module.load_state_dict(weights)`, with a mismatch named as the checkpoint's problem."""
    try:
        module.load_state_dict(weights)
    except RuntimeError as e:
        first = str(e).strip().splitlines()[-1].strip()
        raise ValueError(f"{where}: the weights do not fit the model ({first})") from e


def owns_folder(arg: str) -> Callable:
    """Decorator: rank 0 runs the call holding the lock of the folder passed as argument `arg`
    (`hiroc.utils.io.lock_folder`), so that a second process writing it is refused."""

    def wrap(fn: Callable) -> Callable:
        signature = inspect.signature(fn)

        @functools.wraps(fn)
        def call(*args, **kwargs):
            folder = signature.bind(*args, **kwargs).arguments.get(arg)
            if folder is None or rank_and_world()[0] != 0:
                return fn(*args, **kwargs)
            with lock_folder(folder):
                return fn(*args, **kwargs)

        return call

    return wrap


def rank_and_world() -> tuple[int, int]:
    """(rank, world size) under torch.distributed, (0, 1) in a plain process."""
    import torch.distributed as dist

    if dist.is_available() and dist.is_initialized():
        return dist.get_rank(), dist.get_world_size()
    return 0, 1


LOG_EVERY = 10  # steps between metrics.jsonl / TensorBoard rows
# steps between checkpoints (and at the end): a killed run loses at most this many
CHECKPOINT_EVERY = 100


@owns_folder("run_dir")
def fit(
    model: torch.nn.Module,
    make_batch: Callable[[np.random.Generator], dict],
    cfg: SftConfig,
    run_dir: str | os.PathLike | None = None,
    checkpoint_every: int = CHECKPOINT_EVERY,
    extra: dict | None = None,
    progress: Callable[[int, float], None] | None = None,
    device: str = "cpu",
    loss_fn: Callable[[torch.nn.Module, dict], torch.Tensor] | None = None,
    keep_every: int = 0,
) -> list[float]:
    """Trains `model` for cfg.steps, resuming from `run_dir`'s checkpoint when there is one;
    returns every step's loss (this rank's). `loss_fn(model, batch)` defaults to
    `model.loss(batch)`. With cfg.ema the model ends holding the moving average (the weights
    evaluation uses). On CUDA the forward runs under bf16 autocast.
    Under torchrun every rank draws its own batch and the gradients are averaged over ranks
    (DDP's semantics), so N ranks train on N times the batch; rank 0 writes the checkpoints
    and the logs (RUN/metrics.jsonl, RUN/tb/). `extra` goes into the checkpoint, and with the
    config makes the settings a resumed run must match. A model sharded with FSDP2 before the
    call (DTensor parameters) has its gradients averaged by FSDP itself; its checkpoints hold the
    gathered tensors, so they resume under any number of ranks. `keep_every` > 0 also keeps the
    checkpoint of every keep_every-th step under RUN/snapshots/ (module docstring)."""
    import torch.distributed as dist

    from hiroc.utils.metrics import MetricsLogger

    if (
        isinstance(keep_every, bool)
        or not isinstance(keep_every, numbers.Integral)
        or keep_every < 0
    ):
        raise ValueError(f"keep_every must be an integer >= 0, got {keep_every!r}")
    if keep_every and run_dir is None:
        raise ValueError("keep_every keeps snapshots in the run folder: give run_dir")
    rank, world = rank_and_world()
    torch.manual_seed(cfg.seed)
    model.to(device)
    sharded = _sharded(model)
    opt = adamw(model, cfg.lr, cfg.weight_decay)
    losses: list[float] = []
    start = 0
    # training time over every invocation up to the last checkpoint (trainer.json's
    # train_seconds): a resumed run reports what an uninterrupted one would have taken
    clock, trained = time.perf_counter(), 0.0
    ema = {k: v.detach().clone() for k, v in model.state_dict().items()} if cfg.ema else None
    settings = {"config": asdict(cfg), **(extra or {})}
    if run_dir is not None and (state := resume_state(run_dir, settings)) is not None:
        load_weights(
            model, _placed_like(state["model"], model.state_dict()), f"{run_dir}/checkpoint"
        )
        opt.load_state_dict(state["optimizer"])
        _reshard_optimizer(opt)
        start, losses = int(state["step"]), list(state["losses"])
        trained = float(state.get("train_seconds", 0.0))
        if ema is not None:
            if state["ema"] is None:
                raise ValueError(f"{run_dir}: the checkpoint has no ema.safetensors (ema is on)")
            ema = _placed_like(state["ema"], ema)
        # a kill between the checkpoint and its snapshot's copy: the copy is made now
        if keep_every and start % keep_every == 0 and rank == 0:
            if resolve_folder(snapshot_folder(run_dir, start) / "checkpoint") is None:
                keep_snapshot(run_dir, start)
    loss_fn = loss_fn or (lambda m, b: m.loss(b))
    history = [{"step": k + 1, "loss": v} for k, v in enumerate(losses) if (k + 1) % LOG_EVERY == 0]
    logger = MetricsLogger(run_dir or ".", history, enabled=rank == 0 and run_dir is not None)
    cuda = device.startswith("cuda")
    model.train()
    for step in range(start, cfg.steps):
        seed = [cfg.seed, step] if world == 1 else [cfg.seed, step, rank]
        batch = make_batch(np.random.default_rng(seed))
        batch = to_device(batch, device)
        lr = cosine_lr(step, cfg.lr, cfg.warmup, cfg.steps)
        for group in opt.param_groups:
            group["lr"] = lr
        with torch.autocast("cuda", dtype=torch.bfloat16, enabled=cuda):
            loss = loss_fn(model, batch)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        if world > 1 and not sharded:
            average_gradients(model, world)
        torch.nn.utils.clip_grad_norm_(model.parameters(), cfg.grad_clip)
        opt.step()
        if ema is not None:
            update_ema(ema, model, cfg.ema, step)
        losses.append(loss.item())
        if progress:
            progress(step, losses[-1])
        done = step + 1
        if done % LOG_EVERY == 0:
            logger.log({"step": done, "loss": losses[-1], "lr": lr})
        keep = keep_every and done % keep_every == 0
        if run_dir is not None and (
            keep or done == cfg.steps or (checkpoint_every and done % checkpoint_every == 0)
        ):
            kept = {**(extra or {}), "train_seconds": trained + time.perf_counter() - clock}
            if sharded:  # every rank takes part in gathering the shards
                state = {"step": done, "losses": losses, "config": asdict(cfg), **kept}
                weights, optimizer = _whole(model.state_dict()), _whole_optimizer(opt)
                whole_ema = None if ema is None else _whole(ema)
                if rank == 0:
                    _write_checkpoint(run_dir, weights, optimizer, state, whole_ema)
                dist.barrier()  # no rank reads the checkpoint before it is whole
            elif rank == 0:
                save_checkpoint(run_dir, model, opt, done, losses, cfg, kept, ema)
            if keep and rank == 0:
                keep_snapshot(run_dir, done)
    logger.close()
    if ema is not None:
        model.load_state_dict(ema)
    model.eval()
    return losses


def adamw(model: torch.nn.Module, lr: float, weight_decay: float) -> torch.optim.AdamW:
    """AdamW over the model's parameters, fused (one kernel over all of them, a quarter of the
    per-parameter loop's time on the small executor) unless FSDP2 shards them."""
    return torch.optim.AdamW(
        model.parameters(), lr=lr, weight_decay=weight_decay, fused=not _sharded(model)
    )


def _sharded(model: torch.nn.Module) -> bool:
    """Whether FSDP2 shards the model's parameters (they are DTensors)."""
    from torch.distributed.tensor import DTensor

    return any(isinstance(p, DTensor) for p in model.parameters())


def _whole(tensors: dict) -> dict:
    """The tensors of a state dict whole and on the CPU: FSDP's shards are gathered, a collective
    that every rank must join."""
    from torch.distributed.tensor import DTensor

    return {
        k: (v.full_tensor() if isinstance(v, DTensor) else v).detach().cpu()
        for k, v in tensors.items()
    }


def _whole_optimizer(opt: torch.optim.Optimizer) -> dict:
    """The optimizer's state dict with every state tensor whole (`_whole`)."""
    saved = opt.state_dict()
    return {**saved, "state": {i: _whole(s) for i, s in saved["state"].items()}}


def _placed_like(tensors: dict, layout: dict) -> dict:
    """Whole `tensors` placed as `layout`'s are: on its device, as FSDP shards where it has
    them."""
    from torch.distributed.tensor import DTensor, distribute_tensor

    out = {}
    for k, v in tensors.items():
        ref = layout.get(k)
        if isinstance(ref, DTensor):
            out[k] = distribute_tensor(v.to(ref.device), ref.device_mesh, ref.placements)
        else:
            out[k] = v.to(ref.device) if ref is not None else v
    return out


def _reshard_optimizer(opt: torch.optim.Optimizer) -> None:
    """After loading whole optimizer state into a sharded model's optimizer: each parameter's
    moments become shards laid out as the parameter is."""
    from torch.distributed.tensor import DTensor, distribute_tensor

    for p, state in opt.state.items():
        if isinstance(p, DTensor):
            for k, v in state.items():
                if torch.is_tensor(v) and not isinstance(v, DTensor) and v.shape == p.shape:
                    state[k] = distribute_tensor(v.to(p.device), p.device_mesh, p.placements)


@torch.no_grad()
def average_gradients(model: torch.nn.Module, world: int) -> None:
    """The gradients averaged over the ranks in one all-reduce of them all, flattened: one
    call per parameter costs gloo more than the step itself on a small model."""
    import torch.distributed as dist

    grads = [p.grad for p in model.parameters() if p.grad is not None]
    flat = torch.cat([g.reshape(-1) for g in grads])
    dist.all_reduce(flat)
    flat /= world
    for g, avg in zip(grads, flat.split([g.numel() for g in grads])):
        g.copy_(avg.view_as(g))


@torch.no_grad()
def update_ema(ema: dict[str, torch.Tensor], model: torch.nn.Module, decay: float, step: int):
    """ema <- d ema + (1 - d) weights, with d = min(decay, (1 + step) / (10 + step)) so that the
    average forgets the random initialisation quickly; buffers are copied."""
    d = min(decay, (1 + step) / (10 + step))
    for k, v in model.state_dict().items():
        if v.dtype.is_floating_point:
            ema[k].mul_(d).add_(v.detach(), alpha=1 - d)
        else:
            ema[k].copy_(v)
