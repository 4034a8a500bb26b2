# STETR (three frames as one token sequence with temporal embeddings) for `lanegraph bench paper`: the same backbone, transformer and
# schedule as Ours in configs/synthetic.yaml, so that the comparison is about how frames are used.
# The schedule here is the benchmark's: 2,000 steps, validated every 500 (bench paper also sets it for Ours, whose
# configs/synthetic.yaml is the shipped model's first stage, through paper_benchmark.PAPER_OVERRIDES).
model:
  kind: stetr
  backbone: mobilenet_v2
  weights: ../shared/weights/mobilenet_v2-b0353104.pth
  image_width: 400
  image_height: 224
  output_stride: 16          # 3 x 25x14 tokens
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
  steps: 2000
  schedule: cosine
  warmup_steps: 200
  backbone_lr_scale: 0.5
  aux_loss: true
seed: 0
val_every: 500
checkpoint_every: 200
log_every: 20
