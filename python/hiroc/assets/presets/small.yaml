# small: the CPU experiments (tens of minutes per model on a 2-core CPU)
planner:
  model: {d_model: 128, n_layers: 3, n_heads: 4}
  steps: 2000
  batch_size: 64
  lr: 1.0e-3
executor:
  model: {d_model: 128, n_layers: 3, n_heads: 4}
  steps: 4000
  batch_size: 64
  lr: 5.0e-4
rl:
  epochs: 40
  num_envs: 32
  group_size: 8
  replan_every: 4  # not the paper's 20: CPU episodes are 27-65 calls long
  temperature: 1.0  # the built-in executor's bins are broad: 1.6 (SimpleVLA-RL) samples noise
  lr: 5.0e-5
  minibatches: 4
  eval_every: 5
  eval_trials: 5
run:
  demos_per_task: 50
  camera_size: 64
  planner_cv_folds: 5
  eval_trials: 20
  perturbations: [camera:3, robot_init:3, language:3, light:3, background:3, sensor_noise:3, layout:3]
