# Ours on the synthetic benchmark, sized for CPU training (see README).
model:
  kind: ours
  backbone: resnet18
  weights: none
  image_width: 800
  image_height: 448
  feature_channels: 64
  output_stride: 8
  aggregation: max
  bev_resolution_m: 0.5
  bev_downsample: 4
  d_model: 128
  n_heads: 4
  ffn_dim: 256
  n_encoder: 2
  n_decoder: 3
  n_queries: 40
  dropout: 0.1
data:
  train: synthetic:train
  val: synthetic:val
  val_limit: 10
  past: 1
  future: 1
  window_s: 2.0
  eval_spacing_s: 2.0
optim:
  lr: 2.0e-4
  weight_decay: 1.0e-4
  grad_clip: 1.0
  batch_size: 2
  steps: 20000
  aux_loss: true
  centerline_loss_weight: 1.0
seed: 0
val_every: 1000
checkpoint_every: 200
log_every: 20
