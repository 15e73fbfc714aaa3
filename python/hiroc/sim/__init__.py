"""The simulator: LIBERO's 40 tasks in an ODE world, the scripted expert and the fixed init states.

    >>> from hiroc.sim import TaskEnv
    >>> world = TaskEnv("spatial", 0)
    >>> obs = world.reset(init_state=0)                # one of the 50 fixed init states
    >>> obs, info = world.step([0, 0, -1, 0, 0, 0, -1])  # 7-dim OSC_POSE delta + gripper
    >>> info.subgoal
    'approach the black bowl between the plate and the ramekin'

`hiroc expert --suite S` evaluates the scripted expert; `hiroc sim init-states` regenerates the
fixed init states (`hiroc/assets/init_states/<suite>.npz`) after a change to the simulator.
"""

from hiroc.sim.expert_eval import SuiteReport, TaskReport, evaluate_expert
from hiroc.sim.init_states import (
    NUM_INIT_STATES,
    generate_init_states,
    init_state,
    load_init_states,
    training_seed,
    write_init_states,
)
from hiroc.sim.task_env import (
    NO_NOISE,
    EpisodeResult,
    Observation,
    ScriptedExpert,
    StepInfo,
    TaskEnv,
    check_demo_noise,
    perturbed,
    run_expert_episode,
)

__all__ = [
    "NO_NOISE",
    "NUM_INIT_STATES",
    "EpisodeResult",
    "Observation",
    "ScriptedExpert",
    "StepInfo",
    "SuiteReport",
    "TaskReport",
    "TaskEnv",
    "check_demo_noise",
    "evaluate_expert",
    "generate_init_states",
    "init_state",
    "load_init_states",
    "perturbed",
    "run_expert_episode",
    "training_seed",
    "write_init_states",
]
