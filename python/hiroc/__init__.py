"""HiRoC: hierarchical post-training of vision-language-action robot policies.

A frozen planner (VLM) writes the next language subgoal; an executor (VLA, OpenVLA-OFT style
8x7 action chunks over 256 bins) is aligned to those subgoals by SFT and then trained online with
hierarchical GRPO. The hot paths (tokenizer, GRPO advantage and loss) run in the C++ core.
"""

from importlib.metadata import PackageNotFoundError, version

from hiroc import envs
from hiroc._core import get_num_threads, set_num_threads
from hiroc.envs import make_env, make_vec_env
from hiroc.tokenizer import ActionTokenizer

try:
    __version__ = version("hiroc")
except PackageNotFoundError:  # running from a source tree without installing
    __version__ = "0.0.0+unknown"

__all__ = [
    "ActionTokenizer",
    "__version__",
    "envs",
    "get_num_threads",
    "make_env",
    "make_vec_env",
    "set_num_threads",
]
