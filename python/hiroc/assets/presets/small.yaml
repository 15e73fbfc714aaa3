# small: the CPU experiments. On a 2-core CPU, all 10 tasks of a suite with 50 demos per task:
# planner SFT and its refinement a few minutes each, executor SFT 21-26 minutes.
planner:
  model: {d_model: 64, n_layers: 2, n_heads: 4}
  steps: 1500
  batch_size: 32
  lr: 1.0e-3
executor:
  model: {d_model: 128, n_layers: 3, n_heads: 4, channels: 64, keypoints: 32, patch_grid: 4}
  # 6000 against 3000 (docs/results/sft_curve_*): the system gained on Spatial at all three
  # pairs (two seeds of DART demos: 77.1% -> 85.0%) and on Goal at two of four, and lost
  # significantly at none; results pages before 2026-12-25 16:15 UTC trained 3000
  steps: 6000
  batch_size: 64
  lr: 1.0e-3
  warmup: 100
  ema: 0.999
  augment: {shift: 0.0625, brightness: 0.1, contrast: 0.1, label_sigma: 1.0}
rl:
  epochs: 16
  num_envs: 64
  group_size: 8
  replan_every: 1  # the built-in planner is cheap: asked at every call, the subgoal never lags
  # the built-in executor's bins are broad: 1.6 (SimpleVLA-RL) samples noise; 0.5 lifted greedy
  # success more steadily at the tiny size (the tiny preset), not yet measured at this one
  temperature: 1.0
  lr: 2.0e-4
  ppo_epochs: 2
  minibatches: 4
  eval_every: 4
  eval_trials: 50
run:
  demos_per_task: 50
  camera_size: 64
  planner_cv_folds: 0  # measured on its own: experiments/planner_accuracy.py
  # the planner refined on the system's own rollouts (DAgger, docs/run.md): on Spatial's ten
  # tasks these two rounds took greedy success from 38.8% to 58.0% (the oracle subgoal's: 66.6%;
  # docs/results/imitation_spatial_small.md), 7 minutes on 2 cores
  planner_dagger_rounds: 2
  planner_dagger_episodes: 128
  planner_dagger_steps: 300
eval:
  trials: 50
  perturbations: [camera:3, robot_init:3, language:3, light:3, background:3, sensor_noise:3, layout:3]
