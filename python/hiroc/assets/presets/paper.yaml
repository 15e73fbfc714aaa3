# paper: the paper's setting, for GPUs. The planner is Qwen2.5-VL with LoRA (backend qwen2_5_vl),
# the executor an OpenVLA-OFT-style VLA on a transformers VLM (backend hf); both load from local
# folders (`hiroc train ... --model-path DIR`). `model:` gives the built-in models' sizes at
# their largest, used with `--backend builtin`.
planner:
  backend: qwen2_5_vl
  model: {d_model: 256, n_layers: 6, n_heads: 8}
  steps: 20000
  batch_size: 128
  lr: 5.0e-4
executor:
  backend: hf
  # OpenVLA-OFT's LIBERO fine-tuning: 224 px frames, LoRA rank 32, lr 5e-4, batch 8 per GPU
  hf: {vision_size: 224, lora_rank: 32, lora_alpha: 16}
  model: {d_model: 384, n_layers: 6, n_heads: 8, patch_grid: 6}
  steps: 50000
  batch_size: 8
  lr: 5.0e-4
rl:
  # the paper's Appendix and RLinf's OpenVLA-OFT LIBERO recipe: group 8, 64 envs per worker,
  # 16 rollout batches per update, lr 2e-5, temperature 1.6, replanning every 20 calls,
  # 512 steps per episode
  epochs: 200
  num_envs: 64
  group_size: 8
  rollout_epochs: 16
  replan_every: 20
  temperature: 1.6
  max_steps: 512
  lr: 2.0e-5
  minibatches: 4
  eval_every: 10
  eval_trials: 50
run:
  demos_per_task: 50
  camera_size: 128
  planner_cv_folds: 5
eval:
  trials: 50
  perturbations: [camera:3, robot_init:3, language:3, light:3, background:3, sensor_noise:3, layout:3]
