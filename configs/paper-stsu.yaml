# STSU (one frame, image-plane features) for `lanegraph bench paper`: the same backbone, transformer and
# schedule as Ours in configs/paper-ours.yaml, so that the comparison is about how frames are used.
model:
  kind: stsu
  backbone: mobilenet_v2
  weights: ../shared/weights/mobilenet_v2-b0353104.pth
  image_width: 400
  image_height: 224
  output_stride: 16          # STSU's 50x28 tokens at 800x448 become 25x14 at 400x224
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
  past: 0
  future: 0
  window_s: 2.0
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
seed: 0
val_every: 2250
checkpoint_every: 200
log_every: 20
