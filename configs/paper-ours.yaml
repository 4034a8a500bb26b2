# Ours for `lanegraph bench paper`: the architecture of configs/synthetic.yaml (the shipped model's first
# stage) trained as the paper trains it — a random 1 to 3 frames per sample within ±3 s, unseen BEV tokens
# masked — for 18,000 samples from 904 scenes, validated on all 50 val sequences. The benchmark's ablation
# rows turn random_frames, mask_unseen and the ±3 s window off again (paper_plan.ABLATION_ROWS).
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
  mask_unseen: true         # BEV tokens no frame saw kept out of attention
  bev_resolution_m: 0.5
  bev_downsample: 4
  d_model: 128
  n_heads: 4
  ffn_dim: 256
  n_encoder: 2
  n_decoder: 3
  n_queries: 40
  dropout: 0.1
  attention_dropout: 0.0    # the fused attention kernel (training speed; docs/training.md)
  frozen_stem: true         # ImageNet stem kept as loaded (training speed; docs/training.md)
data:
  train: synthetic:train
  val: synthetic:val
  val_frames_per_sequence: 6  # all 50 val sequences, 6 keyframes each: every road kind and terrain
  val_in_memory: true
  past: 1
  future: 1
  window_s: 3.0            # the test's ±2 s inside the training offsets, not at their edge
  random_frames: true      # 1 to 3 frames, the reference always: one checkpoint for every window
  eval_spacing_s: 2.0
  scenes_at_once: 8
  samples_per_scene: 20    # 18,000 samples visit 904 scenes (groups of 8 shuffled together)
optim:
  lr: 3.0e-4
  weight_decay: 1.0e-4
  grad_clip: 1.0
  batch_size: 2
  steps: 9000             # 18,000 samples at batch 2
  schedule: cosine
  warmup_steps: 200
  backbone_lr_scale: 0.5
  aux_loss: true
  centerline_loss_weight: 1.0
seed: 0
val_every: 2250
checkpoint_every: 200
log_every: 20
