# Second stage of the shipped model (lanegraph/shipped/synthetic): configs/synthetic.yaml trained first (into
# runs/synthetic), then 3,000 more steps from its best weights with a fresh warm-up and cosine decay
# (a warm restart) and other batches (seed 1).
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
  lr: 2.0e-4
  weight_decay: 1.0e-4
  grad_clip: 1.0
  batch_size: 2
  steps: 3000
  schedule: cosine
  warmup_steps: 100
  init_from: runs/synthetic/best.json
  backbone_lr_scale: 0.5
  aux_loss: true
  centerline_loss_weight: 1.0
seed: 1
val_every: 1000
checkpoint_every: 200
log_every: 20
