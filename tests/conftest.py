"""Fixtures, helpers and name lists that several test files share (import them with
`from conftest import ...`)."""

import faulthandler
import os
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]  # the repository


# ---- LIBERO's task instructions, in its task order (docs/reference/libero.md) ---------------
SPATIAL_PLACES = [
    "between the plate and the ramekin",
    "next to the ramekin",
    "from table center",
    "on the cookie box",
    "in the top drawer of the wooden cabinet",
    "on the ramekin",
    "next to the cookie box",
    "on the stove",
    "next to the plate",
    "on the wooden cabinet",
]
OBJECT_ITEMS = [
    "alphabet soup",
    "cream cheese",
    "salad dressing",
    "bbq sauce",
    "ketchup",
    "tomato sauce",
    "butter",
    "milk",
    "chocolate pudding",
    "orange juice",
]
GOAL_INSTRUCTIONS = [
    "open the middle drawer of the cabinet",
    "put the bowl on the stove",
    "put the wine bottle on top of the cabinet",
    "open the top drawer and put the bowl inside",
    "put the bowl on top of the cabinet",
    "push the plate to the front of the stove",
    "put the cream cheese in the bowl",
    "turn on the stove",
    "put the bowl on the plate",
    "put the wine bottle on the rack",
]
LONG_INSTRUCTIONS = [
    "put both the alphabet soup and the tomato sauce in the basket",
    "put both the cream cheese box and the butter in the basket",
    "turn on the stove and put the moka pot on it",
    "put the black bowl in the bottom drawer of the cabinet and close it",
    "put the white mug on the left plate and put the yellow and white mug on the right plate",
    "pick up the book and place it in the back compartment of the caddy",
    "put the white mug on the plate and put the chocolate pudding to the right of the plate",
    "put both the alphabet soup and the cream cheese box in the basket",
    "put both moka pots on the stove",
    "put the yellow and white mug in the microwave and close it",
]
INSTRUCTIONS = {
    "spatial": [f"pick up the black bowl {x} and place it on the plate" for x in SPATIAL_PLACES],
    "object": [f"pick up the {x} and place it in the basket" for x in OBJECT_ITEMS],
    "goal": GOAL_INSTRUCTIONS,
    "long": LONG_INSTRUCTIONS,
}


# ---- env pool helpers -----------------------------------------------------------------------
IMAGE_KEYS = ("agentview_image", "eye_in_hand_image")
ROBOT, SCENERY = -1, -2  # segmentation ids of the robot and of the scenery


def random_actions(n, num_envs, seed=0):
    """(n, num_envs, 7) actions uniform in [-1, 1]."""
    return np.random.default_rng(seed).uniform(-1, 1, (n, num_envs, 7))


def rss_mib():
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    raise RuntimeError("no VmRSS in /proc/self/status")


def snapshot(result):
    """A deep copy of a step's (obs, reward, terminated, truncated, info) arrays."""
    obs, reward, terminated, truncated, info = result
    out = {k: v.copy() for k, v in obs.items()}
    out.update(reward=reward.copy(), terminated=terminated.copy(), truncated=truncated.copy())
    for key in ("success", "physics_error", "subgoal_index", "subgoal_done_steps", "episode_step"):
        out[key] = info[key].copy()
    return out


def rollout(pool, actions, seed):
    """The reset observation and a snapshot of every step of `actions` from reset(seed)."""
    obs, _ = pool.reset(seed=seed)
    steps = [{k: v.copy() for k, v in obs.items()}]
    for a in actions:
        steps.append(snapshot(pool.step(a)))
    return steps


def assert_same_steps(a, b):
    assert len(a) == len(b)
    for t, (x, y) in enumerate(zip(a, b)):
        assert x.keys() == y.keys()
        for key in x:
            assert np.array_equal(x[key], y[key]), (t, key)


# ---- fixtures -------------------------------------------------------------------------------


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


# a preset whose every `hiroc run` stage takes seconds (pipeline and notebook tests)
MICRO = """
planner: {model: {d_model: 32, n_layers: 1, n_heads: 2}, steps: 3, batch_size: 8}
executor: {model: {d_model: 32, n_layers: 1, n_heads: 2}, steps: 3, batch_size: 8}
rl: {epochs: 1, num_envs: 4, group_size: 2, replan_every: 2, max_steps: 34, num_noop: 2,
     minibatches: 1, eval_every: 1, eval_trials: 1, dynamic_sampling: "off"}
run: {demos_per_task: 2, camera_size: 32, task_ids: [0, 1], planner_cv_folds: 2,
      planner_dagger_rounds: 1, planner_dagger_episodes: 2, planner_dagger_steps: 2}
eval: {trials: 2, perturbations: ["light:2"]}
"""


@pytest.fixture(scope="session")
def micro_preset(tmp_path_factory):
    path = tmp_path_factory.mktemp("preset") / "micro.yaml"
    path.write_text(MICRO)
    return path


def start_spawned_rank() -> None:
    """First call in an mp.spawn worker: a fatal signal prints every thread's Python stack."""
    faulthandler.enable(all_threads=True)


def end_spawned_rank() -> None:
    """Last call in an mp.spawn worker, once its results are saved: exit without interpreter
    teardown. A CI run once saw a rank abort with 'terminate called without an active exception'
    (torch's gloo and store threads; 85 local repeats did not reproduce it), and what a rank does
    after its work is no part of these tests: `test_torchrun_two_ranks_runs_the_cli` checks a real
    run's whole exit."""
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)
