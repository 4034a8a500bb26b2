# Ours on Argoverse 2 (ring_front_center, the official train/val logs), sized like the paper's models — a GPU run.
# Data: the folder `lanegraph prepare av2 --out data/av2-lanegraph` writes (DESIGN 4.2).
# Recipe and cost: docs/training.md. Multi-GPU: torchrun --nproc_per_node N -m lanegraph train ...
model:
  kind: ours
  backbone: resnet50
  weights: torchvision        # ImageNet weights (downloaded once); or a local .pth / .safetensors
  image_width: 448            # ring_front_center is portrait (1550x2048): keep its aspect ratio
  image_height: 592
  feature_channels: 128
  output_stride: 8
  aggregation: max
  bev_resolution_m: 0.25
  bev_downsample: 4
  d_model: 256
  n_heads: 4
  ffn_dim: 512
  n_encoder: 4
  n_decoder: 4
  n_queries: 100
  dropout: 0.1
  norm: group               # 1-2 samples per GPU: no batch statistics
  backbone_norm: frozen     # keep ImageNet's statistics, as DETR does
data:
  train: data/av2-lanegraph
  val: data/av2-lanegraph
  past: 1
  future: 1
  window_s: 4.0             # the paper trains with frames sampled within 4 s
  eval_spacing_s: 2.0       # and tests with 2 s between frames
  scenes_at_once: 8
optim:
  lr: 1.0e-4
  weight_decay: 1.0e-4
  grad_clip: 0.1
  batch_size: 2             # per process
  steps: 150000
  schedule: cosine
  warmup_steps: 2000
  backbone_lr_scale: 0.1
  aux_loss: true
  centerline_loss_weight: 1.0
  amp: true
seed: 0
val_every: 5000
checkpoint_every: 1000
log_every: 50
