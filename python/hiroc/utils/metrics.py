"""Scalar logs of a training run: one JSON object per line in `metrics.jsonl` (what reports and
notebooks read) and, when the `tensorboard` package is installed, TensorBoard event files in
`tb/`. A resumed run rewrites the JSON lines from its checkpoint's history and purges the
TensorBoard steps after it, so neither holds the lost epoch twice."""

from __future__ import annotations

import json
import os
from pathlib import Path

from hiroc.utils.io import atomic_write_bytes


class MetricsLogger:
    def __init__(self, run_dir: str | os.PathLike, history: list[dict], enabled: bool = True):
        self.path = Path(run_dir) / "metrics.jsonl"
        self.enabled = enabled
        self._tb = None
        if not enabled:
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_bytes(self.path, "".join(json.dumps(h) + "\n" for h in history).encode())
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:  # tensorboard is optional
            return
        start = _index(history[-1]) + 1 if history else 0
        self._tb = SummaryWriter(str(Path(run_dir) / "tb"), purge_step=start)

    def log(self, row: dict) -> None:
        """row: {"epoch" or "step": int, "<group>/<name>": float, ...}."""
        if not self.enabled:
            return
        key = "step" if "step" in row else "epoch"  # SFT rows count steps, RL rows epochs
        with open(self.path, "a") as f:
            f.write(json.dumps(row) + "\n")
        if self._tb is not None:
            for name, value in row.items():
                if name != key and isinstance(value, (int, float)):
                    self._tb.add_scalar(name, value, _index(row))
            self._tb.flush()

    def close(self) -> None:
        if self._tb is not None:
            self._tb.close()


def _index(row: dict) -> int:
    return int(row["step"] if "step" in row else row["epoch"])
