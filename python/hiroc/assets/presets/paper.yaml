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
