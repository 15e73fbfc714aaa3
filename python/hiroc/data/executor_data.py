"""The executor dataset D_exe: for every step of every demo, both camera frames, the proprio, the
conditioning text and the next 8 actions with a padding mask (REFERENCE.md §3, OpenVLA-OFT).

    ds = ExecutorDataset(files, conditioning="subgoal")     # HiRoC: the current subgoal
    ds = ExecutorDataset(files, conditioning="instruction") # the flat baseline
    sample = ds[0]  # dict: agentview (H, W, 3) uint8, eye_in_hand, proprio (8,) float32,
                    #       text str, actions (8, 7) float32, mask (8,) bool

Subgoal conditioning pads a chunk where its segment ends (the actions after the subgoal changes
belong to the next subgoal's text), and both pad at the episode end. Frames are read from the
demo files lazily, one demo at a time.
"""

from __future__ import annotations

import os
from bisect import bisect_right

import numpy as np

from hiroc.data.demos import Demo, load_task_demos

CHUNK = 8


class ExecutorDataset:
    def __init__(self, demo_files: list[str | os.PathLike], conditioning: str = "subgoal") -> None:
        if conditioning not in ("subgoal", "instruction"):
            raise ValueError(f"conditioning must be subgoal or instruction, got {conditioning!r}")
        self.conditioning = conditioning
        self.tasks = [load_task_demos(p) for p in demo_files]
        self._demos: list[tuple[int, Demo]] = [
            (k, d) for k, t in enumerate(self.tasks) for d in t.demos
        ]
        lengths = [d.num_samples for _, d in self._demos]
        self._starts = np.concatenate([[0], np.cumsum(lengths)]).astype(int)

    @property
    def image_size(self) -> int:
        """Height (= width) of the camera frames."""
        return int(self._demos[0][1].agentview_rgb.shape[1]) if self._demos else 0

    def __len__(self) -> int:
        return int(self._starts[-1])

    def __getitem__(self, index: int) -> dict:
        if not 0 <= index < len(self):
            raise IndexError(f"sample {index} out of range [0, {len(self)})")
        j = bisect_right(self._starts, index) - 1
        t = index - int(self._starts[j])
        task_index, demo = self._demos[j]
        task = self.tasks[task_index]
        n = demo.num_samples
        end = min(t + CHUNK, n)
        if self.conditioning == "subgoal":
            # stop at the segment's end: later actions serve the next subgoal
            same = demo.subgoal_index[t:end] == demo.subgoal_index[t]
            end = t + int(np.argmin(same)) if not same.all() else end
            text = task.subgoals[int(demo.subgoal_index[t])]
        else:
            text = task.language
        actions = np.zeros((CHUNK, 7), np.float32)
        actions[: end - t] = demo.actions[t:end]
        mask = np.zeros(CHUNK, bool)
        mask[: end - t] = True
        proprio = np.concatenate([demo.ee_states[t], demo.gripper_states[t]]).astype(np.float32)
        return {
            "agentview": demo.agentview_rgb[t],
            "eye_in_hand": demo.eye_in_hand_rgb[t],
            "proprio": proprio,
            "text": text,
            "actions": actions,
            "mask": mask,
        }
