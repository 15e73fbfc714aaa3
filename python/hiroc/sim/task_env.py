"""One LIBERO task in the ODE world, for policies and the scripted expert.

The C++ core (`cpp/tasks/task_env.h`, `cpp/expert/expert.h`) does the physics, the goal
predicates and the subgoal tracker; this module checks inputs and shapes the outputs. Actions are
LIBERO's 7-dim OSC_POSE deltas at 20 Hz: (dx, dy, dz, rx, ry, rz) scaled by 0.05 m / 0.5 rad and
clipped to [-1, 1], then the gripper (< 0 opens, > 0 closes).

    >>> from hiroc.sim import TaskEnv, ScriptedExpert
    >>> world = TaskEnv("object", 1)
    >>> obs = world.reset(init_state=0)
    >>> obs["proprio"].shape
    (8,)
    >>> expert = ScriptedExpert(world)
    >>> action, subgoal = expert.act()
    >>> obs, info = world.step(action)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from hiroc import _core
from hiroc.sim.init_states import init_state as _fixed_init_state
from hiroc.sim.init_states import load_init_states
from hiroc.tasks import BDDL_ROOT, TaskSpec, get_task

Observation = dict[str, np.ndarray]


@dataclass(frozen=True)
class StepInfo:
    """What one step did. `subgoal_done_steps[i]` is the episode step at which plan subgoal i was
    completed, -1 while it is not."""

    success: bool  # every goal predicate holds
    truncated: bool  # the step limit was reached, or a physics fault
    physics_error: bool  # the world must be reset before the next step
    subgoal_index: int  # the first subgoal not yet complete (== len(plan) when all are)
    subgoal: str | None  # that subgoal's text, None when all are complete
    subgoal_done_steps: list[int]

    @property
    def done(self) -> bool:
        """The episode is over: success or truncation."""
        return self.success or self.truncated


class TaskEnv:
    """One LIBERO task (`suite` in spatial / object / goal / long, `task_id` 0..9) in ODE.

    `reset` returns an observation dict of float64 arrays:

        eef_pos         (3,)             grip site position (m, world frame)
        eef_axis_angle  (3,)             grip site orientation, axis * angle, angle in [0, pi]
        gripper_qpos    (2,)             finger joints: left in [0, 0.04], right in [-0.04, 0]
        proprio         (8,)             eef_pos, eef_axis_angle, gripper_qpos (OpenVLA-OFT's)
        joint_pos       (7,)             arm joint angles (rad)
        object_poses    (num_objects, 7) position + quaternion (w, x, y, z) of each object
                                         origin, in `object_names` order (fixtures included)
        fixture_qpos    (num_joints,)    drawer slides (m, negative = out), door and knob angles
                                         (rad), in `fixture_joint_names` order

    and `step(action)` returns `(obs, StepInfo)`. One TaskEnv is used by one thread at a time;
    separate Worlds step in parallel (the core releases the GIL).
    """

    def __init__(self, suite: str, task_id: int) -> None:
        self._spec = get_task(suite, task_id)
        self._env = _core.TaskEnv(self._spec.suite, self._spec.task_id, str(BDDL_ROOT))
        self._object_names = tuple(self._env.object_names)
        self._needs_reset = True
        self._ended: str | None = None  # why the last episode ended, once it has
        self._last_obs: Observation | None = None

    # ---- properties -----------------------------------------------------------------------
    @property
    def spec(self) -> TaskSpec:
        return self._spec

    @property
    def max_steps(self) -> int:
        """The episode limit (OpenVLA-OFT's: 220 / 280 / 300 / 520 by suite)."""
        return self._spec.max_steps

    @property
    def num_init_states(self) -> int:
        """How many fixed init states `reset(init_state=i)` accepts (50 as shipped)."""
        return len(load_init_states(self._spec.suite, self._spec.task_id, self.init_state_size))

    @property
    def object_names(self) -> tuple[str, ...]:
        """BDDL names of the rows of `obs["object_poses"]`."""
        return self._object_names

    @property
    def fixture_joint_names(self) -> tuple[str, ...]:
        """Names of the entries of `obs["fixture_qpos"]` as object/joint, e.g.
        wooden_cabinet_1/top_level."""
        return tuple(self._env.fixture_joint_names)

    @property
    def episode_step(self) -> int:
        """Control steps taken since the last reset."""
        return self._env.episode_step

    @property
    def table_z(self) -> float:
        """Height of the surface the task's objects start on (m; 0 for the floor scenes)."""
        return self._env.table_z

    @property
    def robot_base(self) -> np.ndarray:
        """Robot base (link0) position: (3,) float64, world frame."""
        return self._env.robot_base

    @property
    def state_size(self) -> int:
        """Length of `get_state()`: the world's state plus the subgoal tracker's."""
        return self._env.state_size

    @property
    def init_state_size(self) -> int:
        """Length of an init state (the world's state alone)."""
        return self._env.init_state_size

    # ---- episodes -------------------------------------------------------------------------
    def init_state(self, index: int) -> np.ndarray:
        """Fixed init state `index`: (init_state_size,) float64, read-only."""
        return _fixed_init_state(self._spec.suite, self._spec.task_id, index, self.init_state_size)

    def reset(self, init_state: int | None = None, *, seed: int | None = None) -> Observation:
        """Start an episode from fixed init state `init_state` (0..num_init_states-1) or from a
        state freshly sampled with `seed` (an integer in [0, 2**64)); give exactly one."""
        if (init_state is None) == (seed is None):
            raise ValueError("reset takes exactly one of init_state=INDEX or seed=SEED")
        if seed is not None:
            if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
                raise ValueError(f"seed must be an integer, got {seed!r}")
            if not 0 <= seed < 2**64:
                raise ValueError(f"seed must be in [0, 2**64), got {seed}")
            self._needs_reset = True  # a failed sample leaves no half-built episode behind
            state = self._env.sample_init_state(int(seed))
        else:
            state = self.init_state(init_state)
        self._env.reset(state)
        return self._start()

    def step(self, action: Any) -> tuple[Observation, StepInfo]:
        """Apply one 20 Hz control step. `action`: (7,) real numbers (float64 is used as is;
        lists and other real dtypes are converted), finite. On a physics fault the episode ends
        (truncated, physics_error) and `obs` is the last finite observation. Once an episode is
        done (success or truncation) the next step raises until reset() or set_state()."""
        if self._ended is not None:
            raise RuntimeError(f"the episode is over ({self._ended}); call reset() or set_state()")
        if self._needs_reset:
            raise RuntimeError("call reset() (or set_state()) before step()")
        success, truncated, physics_error, index = self._env.step(_as_action(action))
        if physics_error:
            self._needs_reset = True
            obs = self._last_obs
        else:
            obs = self._last_obs = self._observe()
        info = self._info(success, truncated, physics_error, index)
        self._end_if_done(success, truncated, physics_error)
        return obs, info

    def _end_if_done(self, success: bool, truncated: bool, physics_error: bool) -> None:
        step = self.episode_step
        if success:
            self._ended = f"success at step {step}"
        elif physics_error:
            self._ended = f"a physics fault at step {step}"
        elif truncated:
            self._ended = f"truncated at the step limit, step {step}"

    def observe(self) -> Observation:
        """The current observation (as `reset` and `step` return it), a copy."""
        if self._last_obs is None:
            raise RuntimeError("call reset() first")
        return {k: v.copy() for k, v in self._last_obs.items()}

    def get_state(self) -> np.ndarray:
        """The full state: (state_size,) float64; `set_state` restores it bit for bit."""
        return self._env.get_state()

    def set_state(self, state: Any) -> Observation:
        """Restore a state from `get_state()` of this task; returns its observation."""
        arr = np.asarray(state)
        if arr.dtype != np.float64:
            raise ValueError(f"state must be float64 (from get_state()), got {arr.dtype}")
        self._env.set_state(np.ascontiguousarray(arr))
        return self._start()

    def _start(self) -> Observation:
        self._needs_reset = False
        self._ended = None
        self._last_obs = self._observe()
        return self._last_obs

    def _observe(self) -> Observation:
        obs = self._env.observe()
        obs["proprio"] = np.concatenate(
            [obs["eef_pos"], obs["eef_axis_angle"], obs["gripper_qpos"]]
        )
        return obs

    def _info(self, success: bool, truncated: bool, physics_error: bool, index: int) -> StepInfo:
        plan = self._spec.subgoals
        return StepInfo(
            success=success,
            truncated=truncated,
            physics_error=physics_error,
            subgoal_index=index,
            subgoal=plan[index] if index < len(plan) else None,
            subgoal_done_steps=list(self._env.subgoal_done_steps),
        )

    def __repr__(self) -> str:
        return f"TaskEnv({self._spec.suite!r}, {self._spec.task_id}): {self._spec.language}"


def _as_action(action: Any) -> np.ndarray:
    arr = np.asarray(action)
    if arr.dtype.kind not in "fiu":
        raise ValueError(
            f"action must hold real numbers (float64 preferred), got dtype {arr.dtype}"
        )
    if arr.shape != (7,):
        raise ValueError(
            f"action must have shape (7,) (dx dy dz rx ry rz gripper), got {arr.shape}"
        )
    arr = np.ascontiguousarray(arr, dtype=np.float64)
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"action[{i}] is {arr[i]}: every action value must be finite")
    return arr


NO_NOISE = (0.0, 0.0)  # demo_noise: none (demo files from before the setting were made so)


def perturbed(action: np.ndarray, noise: tuple[float, float], rng: np.random.Generator):
    """DART's executed command: `action` with Gaussian noise of std noise[0] on its translation
    and noise[1] on its rotation commands, clipped to the action range (the gripper's kept)."""
    out = np.array(action, np.float64)
    out[:3] += rng.normal(0.0, noise[0], 3)
    out[3:6] += rng.normal(0.0, noise[1], 3)
    return np.clip(out, -1.0, 1.0)


def check_demo_noise(noise) -> tuple[float, float]:
    """`noise` as (position std, rotation std), or a ValueError naming what is wrong."""
    values = tuple(noise) if isinstance(noise, (list, tuple)) else (noise,)
    if len(values) != 2 or not all(
        isinstance(v, (int, float)) and not isinstance(v, bool) and 0 <= v < np.inf for v in values
    ):
        raise ValueError(f"demo_noise is two finite stds >= 0 (position, rotation), got {noise!r}")
    return float(values[0]), float(values[1])


class ScriptedExpert:
    """The scripted expert of `world`'s task: motion primitives over the subgoal plan, grasps
    picked by NLopt IK. `action_noise` is the std of Gaussian noise on the 6 motion dims, drawn
    from `seed`. Call `reset()` after every `world.reset()`."""

    def __init__(self, world: TaskEnv, action_noise: float = 0.0, seed: int = 0) -> None:
        if not isinstance(world, TaskEnv):
            raise TypeError("world must be a hiroc.sim.TaskEnv")
        self._world = world
        self._core = _core.ScriptedExpert(world._env, float(action_noise), int(seed))
        self._done = False

    @property
    def done(self) -> bool:
        """The plan is finished; `act` then holds still with the gripper open."""
        return self._done

    def reset(self) -> None:
        self._core.reset()
        self._done = False

    def act(self) -> tuple[np.ndarray, int]:
        """The next action, (7,) float64, and the index of the plan subgoal it serves
        (== len(plan) once the plan is finished)."""
        action, subgoal, active = self._core.act()
        self._done = not active
        return action, subgoal


@dataclass(frozen=True)
class EpisodeResult:
    success: bool
    steps: int
    physics_error: bool
    subgoal_done_steps: list[int]  # per plan subgoal, -1 = never completed

    @property
    def subgoals_completed(self) -> int:
        return sum(s >= 0 for s in self.subgoal_done_steps)


def run_expert_episode(world: TaskEnv, expert: ScriptedExpert, init_state: int) -> EpisodeResult:
    """One whole expert episode from fixed init state `init_state`, run in C++ without the GIL
    until success or truncation. The world is left at the episode's last state."""
    if expert._world is not world:
        raise ValueError("the expert was built for another TaskEnv")
    state = world.init_state(init_state)
    out = _core.run_expert_episode(world._env, expert._core, state)
    world._needs_reset = out["physics_error"]
    world._last_obs = None if out["physics_error"] else world._observe()
    world._end_if_done(out["success"], not out["success"], out["physics_error"])
    return EpisodeResult(
        success=out["success"],
        steps=out["steps"],
        physics_error=out["physics_error"],
        subgoal_done_steps=list(out["subgoal_done_steps"]),
    )
