# paper: sized for a GPU (the built-in models at their largest; the paper's own runs use
# Qwen2.5-VL and OpenVLA-OFT)
planner:
  model: {d_model: 256, n_layers: 6, n_heads: 8}
  steps: 20000
  batch_size: 128
  lr: 5.0e-4
executor:
  model: {d_model: 384, n_layers: 6, n_heads: 8, patch_grid: 6}
  steps: 50000
  batch_size: 128
  lr: 3.0e-4
rl:
  # the paper's Appendix: group 8, 64 envs per worker, lr 2e-5, replanning every 20 calls
  epochs: 200
  num_envs: 64
  group_size: 8
  replan_every: 20
  lr: 2.0e-5
  minibatches: 4
  eval_every: 10
  eval_trials: 50
run:
  demos_per_task: 50
  camera_size: 128
  planner_cv_folds: 5
  eval_trials: 50
  perturbations: [camera:3, robot_init:3, language:3, light:3, background:3, sensor_noise:3, layout:3]
