# The notebooks' training run in CI: the `tiny` preset's stages at a size that keeps the suite
# short (the real `tiny` run is the README's main job: docs/results/tiny_object.md).
planner:
  model: {d_model: 32, n_layers: 1, n_heads: 2}
  steps: 60
  batch_size: 16
  lr: 1.0e-3
executor:
  model: {d_model: 32, n_layers: 1, n_heads: 2, channels: 16, keypoints: 8, patch_grid: 2}
  steps: 120
  batch_size: 16
  lr: 1.0e-3
  ema: 0.9
rl:
  epochs: 2
  num_envs: 8
  group_size: 4
  replan_every: 1
  temperature: 1.0
  lr: 2.0e-4
  minibatches: 2
  eval_every: 0
run:
  demos_per_task: 4
  camera_size: 32
  task_ids: [0, 1]
  planner_cv_folds: 2
eval:
  trials: 3
