# tiny: the embedded default, the whole pipeline on two tasks in about 30 minutes on a 2-core CPU
planner:
  model: {d_model: 64, n_layers: 2, n_heads: 4}
  steps: 400
  batch_size: 32
  lr: 1.0e-3
executor:
  model: {d_model: 64, n_layers: 2, n_heads: 4, channels: 32, keypoints: 16, patch_grid: 4}
  steps: 1500
  batch_size: 32
  lr: 1.0e-3
  warmup: 100
  ema: 0.995
rl:
  # updates inside PPO's trust region (64 envs, lr 2e-4, 2 passes of 4 minibatches): enough to
  # move greedy success measurably in a few minutes
  epochs: 6
  num_envs: 64
  group_size: 8
  replan_every: 1  # the built-in planner is cheap: asked at every call, the subgoal never lags
  # sampled near the argmax, the rollouts improve the policy the greedy evaluation runs: at 0.5
  # greedy success rose in every seed on Goal and Object, at 1.0 it fell in some
  # (docs/results/temperature_goal_tiny.md, temperature_object_tiny.md)
  temperature: 0.5
  lr: 2.0e-4
  ppo_epochs: 2
  minibatches: 4
  eval_every: 0
run:
  # two tasks of the suite at 64 px
  demos_per_task: 30
  camera_size: 64
  task_ids: [0, 1]
  planner_cv_folds: 3
eval:
  trials: 50  # all 50 fixed init states of each task
