# Ours on the synthetic benchmark, sized for CPU training: the first stage of the shipped
# model (lanegraph/shipped/synthetic; then configs/synthetic-finetune.yaml and configs/synthetic-assoc.yaml).
# `lanegraph bench paper` trains the same architecture from configs/paper-ours.yaml.
# Run from the repository root with ../shared beside it (the ImageNet MobileNetV2 weights).
model:
  kind: ours
  backbone: mobilenet_v2
  weights: ../shared/weights/mobilenet_v2-b0353104.pth
  image_width: 400          # frames are resized to this (and K scaled) inside the model
  image_height: 224
  feature_channels: 64
  output_stride: 8
  aggregation: max
  alignment: resample       # per-frame maps in their own BEV: cacheable for streaming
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
  scenes_at_once: 8
optim:
  lr: 3.0e-4
  weight_decay: 1.0e-4
  grad_clip: 1.0
  batch_size: 2
  steps: 3000
  schedule: cosine
  warmup_steps: 200
  backbone_lr_scale: 0.5
  aux_loss: true
  centerline_loss_weight: 1.0
seed: 0
val_every: 1000
checkpoint_every: 200
log_every: 20
