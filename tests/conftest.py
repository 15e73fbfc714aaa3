import faulthandler
import os
import sys

import numpy as np
import pytest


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
      eval_trials: 2, perturbations: ["light:2"]}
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
