"""Two gloo ranks under torchrun, for the FSDP tests of the Hugging Face backends: the body of a
script runs in each rank between a preamble that spies on `hf.shard` and a check that the run
really was sharded (not two replicas that happen to agree)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

TESTS = str(Path(__file__).resolve().parent)

PREAMBLE = f"""
import sys, torch.distributed as dist
sys.path.insert(0, {TESTS!r})
from hiroc.models import hf
dist.init_process_group("gloo")
shard, sharded = hf.shard, []
def spy(model):
    shard(model)
    sharded.append(any(type(p).__name__ == "DTensor" for p in model.parameters()))
hf.shard = spy
"""

EPILOGUE = """
assert sharded == [True], sharded
dist.destroy_process_group()
"""


def run_on_two_ranks(body: str, tmp_path: Path) -> None:
    """Runs `body` on two CPU ranks (one thread each); fails the test with the ranks' stderr."""
    script = tmp_path / "fsdp.py"
    script.write_text(PREAMBLE + body + EPILOGUE)
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node", "2",
           str(script)]  # fmt: skip
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    res = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
