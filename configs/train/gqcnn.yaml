# GQ-CNN (Dex-Net 2.0 design, sized for a laptop CPU) on the default dataset.
# Budget: <= 20 minutes on 2 cores (max_minutes stops the fit at the budget; the best checkpoint is kept).
kind: gqcnn
out: runs/gqcnn
seed: 0
max_minutes: 18.0
data:
  root: data/default
  label:                 # the label report's best predictor of physics success (docs/labels.md): holds 1x the loads
    combine: all
    rules:
      analytic/gfo_margin: {">=": 1.0}
  balance: pos_weight
  augment:
    rotate_180: 0.5
    depth_noise_std: 0.0005
  cache_max_mb: 512.0
  stream_shards: 8
model:
  im_size: 32
  conv_channels: [16, 16, 32, 32]
  conv_kernels: [5, 3, 3, 3]
  conv_strides: [2, 1, 1, 1]
  pool: [1, 2, 1, 2]
  image_fc: 128
  pose_fc: 16
  merge_fc: 128
  dropout: 0.2
  normalisation: grasp_depth
trainer:
  max_epochs: 40
  batch_size: 128
  lr: 0.001
  weight_decay: 0.0001
  early_stopping_patience: 6
  monitor: val/loss
  monitor_mode: min
  threads: 2
  log_every_n_steps: 20
  progress_bar: true
  resume: true
