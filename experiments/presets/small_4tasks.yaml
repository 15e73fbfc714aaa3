# The issue-6 experiments (Long ablations, Goal cold start): the `small` preset's models, SFT and
# RL settings, on four tasks of the suite (0, 1, 2, 4: the expert did not solve Long's tasks 3 and
# 9 when these runs were made) so that the RL variants fit in about an hour of a 2-core CPU. The planner takes 800 steps,
# not 2000: its loss is flat by then.
planner:
  model: {d_model: 128, n_layers: 3, n_heads: 4}
  steps: 800
  batch_size: 64
  lr: 1.0e-3
executor:
  model: {d_model: 128, n_layers: 3, n_heads: 4}
  steps: 4000
  batch_size: 64
  lr: 5.0e-4
rl:
  epochs: 12
  num_envs: 16
  group_size: 8
  replan_every: 4  # not the paper's 20: CPU episodes are 27-65 calls long
  temperature: 1.0
  lr: 5.0e-5
  minibatches: 4
  eval_every: 4
  eval_trials: 5
run:
  demos_per_task: 50
  camera_size: 64
  task_ids: [0, 1, 2, 4]
  planner_cv_folds: 0  # measured separately (tiny planner, all suites)
eval:
  trials: 20
  videos: false
