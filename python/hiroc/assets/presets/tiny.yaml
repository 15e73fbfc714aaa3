# tiny: the embedded default, minutes on a 2-core CPU (the end-to-end smoke preset)
planner:
  model: {d_model: 64, n_layers: 2, n_heads: 4}
  steps: 400
  batch_size: 32
  lr: 1.0e-3
executor:
  model: {d_model: 64, n_layers: 2, n_heads: 4}
  steps: 3000
  batch_size: 32
  lr: 1.0e-3
rl:
  # a few short epochs: enough to see the loop run end to end, not to move success much
  epochs: 4
  num_envs: 16
  group_size: 8
  replan_every: 4  # not the paper's 20: CPU episodes are 27-65 calls long
  temperature: 1.0  # the built-in executor's bins are broad: 1.6 (SimpleVLA-RL) samples noise
  lr: 1.0e-4
  minibatches: 2
  eval_every: 0
run:
  # two tasks of the suite at 64 px: the whole pipeline in about a quarter of an hour
  demos_per_task: 30
  camera_size: 64
  task_ids: [0, 1]
  planner_cv_folds: 5
  eval_trials: 10
