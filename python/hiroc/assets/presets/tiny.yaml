# tiny: the embedded default, minutes on a 2-core CPU (the end-to-end smoke preset)
planner:
  model: {d_model: 64, n_layers: 2, n_heads: 4}
  steps: 400
  batch_size: 32
  lr: 1.0e-3
executor:
  model: {d_model: 64, n_layers: 2, n_heads: 4}
  steps: 400
  batch_size: 32
  lr: 1.0e-3
